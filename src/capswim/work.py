"""Bounded work: what a run will cost, estimated before it starts.

A configuration can be valid key by key and still ask for absurd work:
``run.dt = 1e-300`` means 1e301 steps, a squirmer at mesh level 7 a dense
body-frame matrix of 1.9 TB (docs/model.md section 3: the system has
``3 N_s + 7`` unknowns for ``N_s`` squirmer nodes). :func:`check_work`
refuses such a run with the estimate in the message and returns a warning
for work that is large but possible.

The estimates are deliberately rough (within a factor of a few on the
2-core x86 machine of docs/studies.md: a paper step 0.42 s on one core, a
quick step about 8 times less):

- steps ``ceil(t_end / dt)`` (the remaining ones on resume): with the
  adaptive integrators an upper bound, since they step by at least ``dt``
  unless a check fails (docs/model.md section 7.8);
- memory: the dense squirmer matrix ``(3 N_s + 7)^2`` float64, twice (the
  assembled matrix and its LU factors while they are formed);
- time on one core: the LU factorisation ``2/3 (3 N_s + 7)^3`` flops at
  :data:`FLOPS` plus, per step, a fixed cost, a cost per node and a cost
  per pair of the two RK2 stages' Stokeslet sums (``N_c^2 + 2 N_c N_s``).

Bounds (docs/config.md, "Bounded work"): more than :data:`MAX_STEPS` steps,
more memory than the machine has, or more than :data:`MAX_CORE_SECONDS`
of estimated one-core time is refused; more than :data:`WARN_CORE_SECONDS`
or half the machine's memory is warned about.
"""

from __future__ import annotations

import dataclasses
import math
import os

from .config import Config, ConfigError

__all__ = ["WorkEstimate", "estimate_work", "check_work", "cores", "check_threads", "MAX_STEPS", "MAX_CORE_SECONDS",
           "WARN_CORE_SECONDS", "FLOPS"]

MAX_STEPS = 10**8                      #: more steps than this are refused
MAX_CORE_SECONDS = 365 * 86400.0       #: one core-year: refused beyond
WARN_CORE_SECONDS = 86400.0            #: one core-day: warned beyond
FLOPS = 5e9                            #: dense LU rate of one core (flop/s), measured ~6e9
_STEP_FIXED_S = 0.02                   #: per-step overhead (s)
_NODE_S = 2e-5                         #: per node and step: near field, membrane, contact (s)
_PAIR_S = 2e-9                         #: per Stokeslet pair (s), two RK2 stages counted apart


@dataclasses.dataclass(frozen=True)
class WorkEstimate:
    """Estimated cost of a run: ``steps``, ``memory_bytes`` (peak), ``core_seconds`` (one core)."""

    steps: int | float
    memory_bytes: float
    core_seconds: float
    step_seconds: float


def _steps_by_cause(config: Config, *, t_start: float = 0.0) -> dict[str, float]:
    """The steps from ``t_start`` to ``run.t_end`` by what asks for them: ``"run.dt"``
    (``min(dt, dt_max)`` for the error-controlled integrators) and, for those, which
    shorten a step to land on every output, snapshot and checkpoint time, one step more
    per such time (``"run.output_interval"``, ...)."""
    r = config.run
    span = max(r.t_end - t_start, 0.0)
    if r.integrator == "midpoint":
        return {"run.dt": span / r.dt}
    h = r.dt if r.dt_max is None else min(r.dt, r.dt_max)
    out = {"run.dt_max" if h < r.dt else "run.dt": span / h}
    for key in ("output_interval", "snapshot_interval", "checkpoint_interval"):
        out[f"run.{key}"] = span / getattr(r, key)
    return out


def _nodes(level: int) -> int:
    """Nodes of the icosphere of subdivision level ``level`` (docs/model.md section 4)."""
    return 10 * 4 ** level + 2


def estimate_work(config: Config, *, t_start: float = 0.0) -> WorkEstimate:
    """The estimated steps, peak memory and one-core time of a run from ``t_start`` to ``run.t_end``."""
    by_cause = _steps_by_cause(config, t_start=t_start)
    remaining = by_cause.get("run.dt", by_cause.get("run.dt_max"))
    steps = math.ceil(remaining - 1e-6) if remaining < 1e18 else remaining
    n_c = _nodes(config.capsule.mesh_level) if config.capsule.enabled else 0
    n_s = _nodes(config.squirmer.mesh_level) if config.squirmer.enabled else 0
    unknowns = 3 * n_s + 7 if n_s else 0
    memory = 2.0 * 8.0 * unknowns ** 2
    pairs = 2 * (n_c ** 2 + 2 * n_c * n_s + unknowns ** 2)
    step_s = _STEP_FIXED_S + _NODE_S * (n_c + n_s) + _PAIR_S * pairs
    setup_s = (2.0 / 3.0) * unknowns ** 3 / FLOPS
    return WorkEstimate(steps=steps, memory_bytes=memory, core_seconds=setup_s + steps * step_s,
                        step_seconds=step_s)


def _memory_available() -> float:
    """Physical memory of this machine (bytes), or inf where it cannot be read."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return math.inf


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "forever"
    for unit, size in (("years", 365 * 86400.0), ("days", 86400.0), ("hours", 3600.0),
                       ("minutes", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} core-{unit}"
    return f"{seconds:.3g} core-seconds"


def check_work(config: Config, *, t_start: float = 0.0) -> str | None:
    """Refuse absurd work (:class:`ConfigError` with the estimate); a warning text for large work, else None."""
    w = estimate_work(config, t_start=t_start)
    r = config.run
    causes = _steps_by_cause(config, t_start=t_start)
    cause = max(causes, key=causes.get)
    if sum(causes.values()) > MAX_STEPS and cause != "run.dt":
        steps = sum(causes.values())
        value = getattr(r, cause.split(".", 1)[1])
        landing = cause != "run.dt_max"
        raise ConfigError(
            f"{cause} = {value!r} with run.integrator = {r.integrator!r} and run.t_end = "
            f"{r.t_end!r} is {steps:.3g} steps"
            + (" (a step lands on every such time)" if landing else "")
            + f", more than the bound of {MAX_STEPS:.0e}: raise {cause}"
            + (" or lower run.t_end" if landing else " or unset it"))
    if w.steps > MAX_STEPS:
        raise ConfigError(
            f"run.t_end = {r.t_end!r} with run.dt = {r.dt!r} is {w.steps:.3g} steps, more than "
            f"the bound of {MAX_STEPS:.0e}: raise run.dt or lower run.t_end")
    ram = _memory_available()
    gb = w.memory_bytes / 1e9
    if w.memory_bytes > ram:
        raise ConfigError(
            f"squirmer.mesh_level = {config.squirmer.mesh_level} needs about {gb:.3g} GB for its "
            f"dense body-frame matrix, more than this machine's {ram / 1e9:.3g} GB: lower "
            f"squirmer.mesh_level")
    if w.core_seconds > MAX_CORE_SECONDS:
        raise ConfigError(
            f"this run would take about {_duration(w.core_seconds)} ({w.steps} steps of about "
            f"{w.step_seconds:.3g} s at capsule.mesh_level = {config.capsule.mesh_level}, "
            f"squirmer.mesh_level = {config.squirmer.mesh_level}), more than the bound of one "
            f"core-year: lower the mesh levels or run.t_end, or raise run.dt")
    notes = []
    if w.core_seconds > WARN_CORE_SECONDS:
        note = (f"this run is estimated at {_duration(w.core_seconds)} ({w.steps} steps "
                f"of about {w.step_seconds:.3g} s on one core)")
        if r.integrator != "midpoint":
            note += (f", an upper bound for run.integrator = {r.integrator!r}, whose steps are "
                     f"not shorter than run.dt = {r.dt!r} and were 3 (a long head-on contact) to "
                     f"40 times (sliding contact) longer in docs/validation.md's runs, longer still "
                     f"away from contact")
        notes.append(note)
    if w.memory_bytes > 0.5 * ram:
        notes.append(f"the squirmer's dense matrix needs about {gb:.3g} GB of this machine's "
                     f"{ram / 1e9:.3g} GB")
    return "; ".join(notes) or None


def cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):       # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_threads(threads: int, workers: int | None = None, *, threads_name: str = "--threads",
                  available: int | None = None, where: str = "this machine") -> None:
    """ConfigError when ``threads`` per run (or ``workers`` runs of ``threads`` each) ask
    for more cores than ``available`` (default: this machine's, :func:`cores`): more
    threads than cores fail (Numba refuses a pool larger than its cores in a worker) or
    only slow every run down, and more worker processes than cores start processes that
    wait. ``threads_name`` names the option (``--threads``, ``NUMBA_NUM_THREADS``)."""
    n = cores() if available is None else available
    if threads > n:
        raise ConfigError(f"{threads_name} = {threads} is more than the {n} cores of {where}: "
                          f"expected at most {n}")
    if workers is not None and workers > n:
        raise ConfigError(f"--workers = {workers} is more than the {n} cores of {where}: "
                          f"expected at most {n} (one run per core)")
    if workers is not None and workers * threads > n:
        raise ConfigError(f"--workers = {workers} with --threads = {threads} asks for "
                          f"{workers * threads} cores, more than the {n} of {where}: expected "
                          f"--workers x --threads <= {n}")

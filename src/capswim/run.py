"""One simulation run: the loop around the stepper, with its observers.

:func:`run` builds the simulation (``capswim.stepper.make_simulation``),
steps it to ``run.t_end`` (or to rupture) and, as it goes, writes the run
directory described in :mod:`capswim.io`: a time-series row every
``run.output_interval``, a snapshot every ``run.snapshot_interval``, a
checkpoint (and a refreshed ``summary.json``) every
``run.checkpoint_interval``, all in simulated time, the first of each at
t = 0. The outer Python loop exists only for these outputs, the progress bar
and the checkpoints; the physics is the stepper's.

Output times are ``k * interval``; an output is due at the first step whose
time reaches ``k * interval`` (to within ``1e-6 dt``), so with intervals that
are multiples of ``dt`` the rows fall exactly on the grid. The final state
always gets a row and a snapshot (a run stopped by rupture ends between two
output times).

Resume: ``checkpoint.npz`` holds the state bit for bit and the loop's
bookkeeping (next output indices, rows and snapshots written so far, rupture
time, running minimum gap, ...); :func:`run` with ``resume=True`` truncates
the time series and drops the snapshots written after the checkpoint, then
continues, so an interrupted and resumed run produces the same final state
and the same time series as an uninterrupted one. Nothing random is drawn.

Testing hook: if the environment variable ``CAPSWIM_SIMULATION_FACTORY`` is
set to ``"module:function"``, that function is called instead of
``make_simulation`` (same signature). It exists for the tests of the loop
mechanics (a fake simulation in a subprocess); do not use it otherwise.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import logging
import math
import os
import platform
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
from tqdm.auto import tqdm

from . import io
from .kernels import check_backend
from .config import Config, ConfigError, config_from_dict, config_to_dict, config_to_toml, load_config

__all__ = ["run", "RunResult", "RunFailed", "membrane_state", "SIMULATION_FACTORY_ENV"]

SIMULATION_FACTORY_ENV = "CAPSWIM_SIMULATION_FACTORY"

_log = logging.getLogger("capswim.run")
_log_lock = threading.Lock()
_active_logs = 0                 # runs logging now (the level is INFO while any is)
_saved_level = logging.NOTSET


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What :func:`run` returns: the run directory, ``summary.json`` as a dict, the time series."""

    out_dir: Path
    summary: dict
    timeseries: dict


class RunFailed(RuntimeError):
    """The run stopped on a numerical failure; the run directory keeps everything written so far.

    ``reason`` is the one-line reason (also in ``summary.json``).
    """

    def __init__(self, reason: str, out_dir: Path, summary: dict):
        super().__init__(reason)
        self.reason = reason
        self.out_dir = out_dir
        self.summary = summary


def membrane_state(d_max: float, rupture_damage: float = 0.9) -> str:
    """The membrane state from the largest element damage (MODEL.md section 7).

    "undamaged" for ``d_max == 0`` (or no capsule: ``d_max`` NaN), "ruptured"
    for ``d_max >= rupture_damage``, "damaged" in between.
    """
    if not math.isfinite(d_max) or d_max <= 0.0:
        return "undamaged"
    return "ruptured" if d_max >= rupture_damage else "damaged"


# ---------------------------------------------------------------------------
# bookkeeping: what a checkpoint must know besides the state
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Bookkeeping:
    """The loop's record (JSON-serialisable, stored in the checkpoint).

    ``next_*``: index k of the next output of each kind, due at ``k * interval``;
    ``n_rows``, ``n_snapshots``: written so far; ``last_*_t``: time of the last
    row / snapshot; ``t_rupture``: first time ``d_max >= rupture_damage``;
    ``min_gap``, ``volume_first``, ``volume_last``: from the rows;
    ``wall_seconds``: wall time of the run up to this record; ``sessions``:
    how many times the run was started or resumed.
    """

    next_output: int = 0
    next_snapshot: int = 0
    next_checkpoint: int = 0
    n_rows: int = 0
    n_snapshots: int = 0
    last_row_t: float | None = None
    last_snapshot_t: float | None = None
    t_rupture: float | None = None
    min_gap: float | None = None
    volume_first: float | None = None
    volume_last: float | None = None
    wall_seconds: float = 0.0
    sessions: int = 1


def _next_index(t: float, interval: float, tol: float) -> int:
    """Index of the first output time ``k * interval`` strictly after ``t``."""
    return int(math.floor((t + tol) / interval)) + 1


def _finite_or_none(v: Any) -> float | None:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# ---------------------------------------------------------------------------
# set-up: config, directory, simulation
# ---------------------------------------------------------------------------

def _as_config(config: Any) -> Config:
    if isinstance(config, Config):
        return config
    if isinstance(config, Mapping):
        return config_from_dict(config)
    if isinstance(config, (str, os.PathLike)):
        return load_config(config)
    raise ValueError(f"config: expected a Config, a dict or a path to a TOML file, "
                     f"got {type(config).__name__}")


def _default_out_dir() -> Path:
    base = Path("capswim-runs") / time.strftime("%Y%m%d-%H%M%S")
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def _config_differences(a: Config, b: Config) -> list[str]:
    """``section.key`` names whose values differ (the preset name alone does not count)."""
    da, db = config_to_dict(a), config_to_dict(b)
    diffs = []
    for section in da:
        if section == "preset":
            continue
        for key in sorted(set(da[section]) | set(db[section])):
            va, vb = da[section].get(key), db[section].get(key)
            if va != vb:
                diffs.append(f"{section}.{key} ({vb!r} in the directory, {va!r} given)")
    return diffs


def _resume_config(config: Any, out: Path) -> Config:
    if not (out / io.CONFIG_FILE).is_file():
        raise io.RunDirectoryError(f"cannot resume {str(out)!r}: it has no {io.CONFIG_FILE} "
                                   f"(not a capswim run directory)")
    try:
        stored = load_config(out / io.CONFIG_FILE)
    except ConfigError as exc:
        raise io.RunDirectoryError(f"cannot resume {str(out)!r}: its {io.CONFIG_FILE} is "
                                   f"not valid: {exc}") from None
    if config is None:
        return stored
    given = _as_config(config)
    diffs = _config_differences(given, stored)
    if diffs:
        raise io.RunDirectoryError(f"cannot resume {str(out)!r} with a different configuration: "
                                   + "; ".join(diffs))
    return stored


def _make_simulation(config: Config, field_protocol: Callable | None):
    hook = os.environ.get(SIMULATION_FACTORY_ENV)
    if hook:
        module, _, name = hook.partition(":")
        factory = getattr(importlib.import_module(module), name)
    else:
        from .stepper import make_simulation as factory
    return factory(config, field_protocol=field_protocol)


def _numerical_errors() -> tuple[type[BaseException], ...]:
    try:
        from .stepper import NumericalError
    except ImportError:  # no stepper (a test double drives the loop)
        return ()
    return (NumericalError,)


def _platform() -> dict[str, Any]:
    import numba

    return {"python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "machine": platform.machine(),
            "system": platform.platform(), "cores": os.cpu_count()}


def _version() -> str:
    from . import __version__

    return __version__


@contextlib.contextmanager
def _run_log(out: Path) -> Iterator[None]:
    """Log this run's events to ``run.log`` in the run directory.

    Only records from the calling thread reach the file, so that runs in
    several threads of one process (Dask workers) keep their logs apart.
    """
    handler = logging.FileHandler(out / io.LOG_FILE, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    thread = threading.get_ident()
    handler.addFilter(lambda record: record.thread == thread)
    global _active_logs, _saved_level
    with _log_lock:
        if _active_logs == 0:
            _saved_level = _log.level
            _log.setLevel(logging.INFO)
        _active_logs += 1
        _log.addHandler(handler)
    try:
        yield
    finally:
        with _log_lock:
            _log.removeHandler(handler)
            _active_logs -= 1
            if _active_logs == 0:
                _log.setLevel(_saved_level)
        handler.close()


# ---------------------------------------------------------------------------
# the session: one start or resume of a run, with its observers
# ---------------------------------------------------------------------------

class _Session:
    """Drives one start or resume of a run: steps, outputs, checkpoints, summary.

    Holds the latest ``state``, ``info`` and bookkeeping so that a failure at
    any point can still write an honest summary.
    """

    def __init__(self, out: Path, config: Config, sim: Any, progress: bool, wall_start: float):
        self.out, self.config, self.sim = out, config, sim
        self.dt = float(getattr(sim, "dt", config.run.dt))
        self.tol = 1e-6 * self.dt
        self.wall_start = wall_start      # perf_counter() when this session began (set-up included)
        self.io_seconds = 0.0
        self.steps_here = 0
        self.show_progress = progress
        self.writer: io.TimeseriesWriter | None = None
        self.state: Any = None
        self.info: Any = None
        self.book = _Bookkeeping()
        self.wall_before = 0.0          # wall time of the earlier sessions (resume)

    # -- start -------------------------------------------------------------
    def start_fresh(self) -> None:
        self.state = self.sim.initial_state()
        self.book = _Bookkeeping()
        row = dict(self.sim.observe(self.state, None))
        self.writer = io.TimeseriesWriter(self.out / io.TIMESERIES_FILE, columns=list(row))
        self._write_row(row)
        self._snapshot()
        self._checkpoint()
        _log.info("started at t = 0 in %s", self.out)

    def start_resumed(self) -> None:
        initial = self.sim.initial_state()
        fields, book = io.load_checkpoint(self.out / io.CHECKPOINT_FILE)
        self._check_state_fields(initial, fields)
        self.state = dataclasses.replace(initial, **fields)
        self.book = dataclasses.replace(_Bookkeeping(**book), sessions=book["sessions"] + 1)
        self.wall_before = self.book.wall_seconds
        io.truncate_timeseries(self.out / io.TIMESERIES_FILE, self.book.n_rows)
        io.remove_snapshots(self.out, self.book.n_snapshots)
        io.write_xdmf(self.out)
        self.writer = io.TimeseriesWriter(self.out / io.TIMESERIES_FILE)
        _log.info("resumed at t = %r (step %d) in %s", self.state.t, self.state.step, self.out)

    def _check_state_fields(self, initial: Any, fields: Mapping[str, Any]) -> None:
        names = {f.name for f in dataclasses.fields(initial)}
        if set(fields) != names:
            raise io.RunDirectoryError(f"cannot resume {str(self.out)!r}: its checkpoint holds "
                                       f"{sorted(fields)}, the simulation needs {sorted(names)}")
        for name in names:
            a, b = getattr(initial, name), fields[name]
            if isinstance(a, np.ndarray) and (not isinstance(b, np.ndarray) or a.shape != b.shape):
                raise io.RunDirectoryError(
                    f"cannot resume {str(self.out)!r}: checkpoint field {name} has shape "
                    f"{getattr(b, 'shape', None)}, the simulation has {a.shape}")

    # -- the loop ------------------------------------------------------------
    def _done(self) -> bool:
        stopped = self.book.t_rupture is not None and self.config.run.stop_on_rupture
        return stopped or self.state.t >= self.config.run.t_end - self.tol

    def advance(self) -> None:
        """Step until ``t_end`` or rupture, with the outputs that fall due."""
        rupture = self.config.capsule.rupture_damage
        self.loop_start = time.perf_counter()
        with self._progress() as bar:
            while not self._done():
                self.state, self.info = self.sim.step(self.state)
                self.steps_here += 1
                d_max = float(self.sim.d_max(self.state))
                if self.book.t_rupture is None and d_max >= rupture:
                    self.book = dataclasses.replace(self.book, t_rupture=float(self.state.t))
                    _log.info("rupture: d_max = %.4g >= %g at t = %r", d_max, rupture, self.state.t)
                self._outputs_due()
                self._tick(bar, d_max)
        self.final_outputs()

    def _due(self, index: int, interval: float) -> bool:
        return self.state.t >= index * interval - self.tol

    def _outputs_due(self) -> None:
        r = self.config.run
        if self._due(self.book.next_output, r.output_interval):
            self._write_row(dict(self.sim.observe(self.state, self.info)))
        if self._due(self.book.next_snapshot, r.snapshot_interval):
            self._snapshot()
        if self._due(self.book.next_checkpoint, r.checkpoint_interval):
            self._checkpoint()

    def final_outputs(self) -> None:
        """A row and a snapshot of the last state (unless already written), and a checkpoint."""
        if self.book.last_row_t != self.state.t:
            self._write_row(dict(self.sim.observe(self.state, self.info)))
        if self.book.last_snapshot_t != self.state.t:
            self._snapshot()
        self._checkpoint()

    # -- observers -----------------------------------------------------------
    def _write_row(self, row: dict[str, float]) -> None:
        t0 = time.perf_counter()
        self.writer.write_row(row)
        b, t = self.book, float(self.state.t)
        gap = _finite_or_none(row.get("min_gap"))
        vol = _finite_or_none(row.get("volume"))
        self.book = dataclasses.replace(
            b, n_rows=b.n_rows + 1, last_row_t=t,
            next_output=max(b.next_output, _next_index(t, self.config.run.output_interval, self.tol)),
            min_gap=gap if b.min_gap is None or (gap is not None and gap < b.min_gap) else b.min_gap,
            volume_first=vol if b.n_rows == 0 else b.volume_first,
            volume_last=vol)
        self.io_seconds += time.perf_counter() - t0

    def _snapshot(self) -> None:
        t0 = time.perf_counter()
        b, t = self.book, float(self.state.t)
        snap = self.sim.snapshot(self.state, self.info)
        io.write_snapshot(self.out, b.n_snapshots, time=t, step=int(self.state.step), snapshot=snap)
        io.write_xdmf(self.out)
        self.book = dataclasses.replace(
            b, n_snapshots=b.n_snapshots + 1, last_snapshot_t=t,
            next_snapshot=max(b.next_snapshot,
                              _next_index(t, self.config.run.snapshot_interval, self.tol)))
        self.io_seconds += time.perf_counter() - t0

    def _checkpoint(self) -> None:
        t0 = time.perf_counter()
        b = self.book
        self.book = dataclasses.replace(
            b, wall_seconds=self.wall_seconds(),
            next_checkpoint=max(b.next_checkpoint,
                                _next_index(float(self.state.t), self.config.run.checkpoint_interval,
                                            self.tol)))
        self.writer.sync()
        io.save_checkpoint(self.out / io.CHECKPOINT_FILE, self.state, dataclasses.asdict(self.book))
        self.write_summary("running")
        self.io_seconds += time.perf_counter() - t0

    def wall_seconds(self) -> float:
        """Wall time of the whole run: earlier sessions plus this one so far."""
        return self.wall_before + (time.perf_counter() - self.wall_start)

    def summary(self, status: str, reason: str | None = None) -> dict[str, Any]:
        """``summary.json``'s content for the current state (MODEL.md section 7 states)."""
        b, c = self.book, self.config
        d_max = _finite_or_none(self.sim.d_max(self.state)) if self.state is not None else None
        drift = None
        if b.volume_first and b.volume_last is not None:
            drift = (b.volume_last - b.volume_first) / b.volume_first
        timing = dict(getattr(self.sim, "timing", {}) or {})
        timing["output_io"] = self.io_seconds
        return {
            "status": status, "failure_reason": reason,
            "state": membrane_state(d_max if d_max is not None else math.nan, c.capsule.rupture_damage),
            "d_max": d_max, "t_rupture": b.t_rupture,
            "t_end": float(self.state.t) if self.state is not None else None,
            "t_end_requested": c.run.t_end,
            "steps": int(self.state.step) if self.state is not None else 0,
            "wall_seconds": self.wall_seconds(), "sessions": b.sessions,
            "min_gap": b.min_gap, "volume_drift": drift, "rows": b.n_rows,
            "snapshots": b.n_snapshots, "preset": c.preset, "timing": timing,
            "capswim_version": _version(), "platform": _platform(),
        }

    def write_summary(self, status: str, reason: str | None = None) -> dict[str, Any]:
        summary = self.summary(status, reason)
        io.write_json(self.out / io.SUMMARY_FILE, summary)
        return io.json_safe(summary)

    # -- progress --------------------------------------------------------------
    @contextlib.contextmanager
    def _progress(self):
        t_end = self.config.run.t_end
        # on a terminal the bar redraws often; into a log file (a batch job) every 30 s
        interactive = bool(getattr(sys.stderr, "isatty", lambda: False)())
        bar = tqdm(total=t_end, initial=min(float(self.state.t), t_end), unit="t",
                   disable=not self.show_progress, dynamic_ncols=True, leave=True,
                   mininterval=0.5 if interactive else 30.0,
                   bar_format="{l_bar}{bar}| t={n:.3f}/{total:.3f} [{elapsed}<{remaining}{postfix}]")
        self._bar_t = float(self.state.t)
        try:
            yield bar
        finally:
            bar.close()

    def _tick(self, bar, d_max: float) -> None:
        if bar.disable:
            return
        t = min(float(self.state.t), self.config.run.t_end)
        elapsed = time.perf_counter() - self.loop_start
        bar.set_postfix(steps_per_s=f"{self.steps_here / max(elapsed, 1e-9):.1f}",
                        d_max=f"{d_max:.3g}", refresh=False)
        bar.update(t - self._bar_t)
        self._bar_t = t

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _one_line(exc: BaseException) -> str:
    text = str(getattr(exc, "reason", None) or exc).strip()
    line = text.splitlines()[0] if text else ""
    return line or type(exc).__name__


def _plots(out: Path) -> None:
    """Make the run's figures; a failure is a warning in the log, never a failed run."""
    try:
        from .plots import plot_run

        paths = plot_run(out)
        _log.info("plots: %s", ", ".join(p.name for p in paths))
    except Exception as exc:  # plotting must never lose a run
        _log.warning("plotting failed (the run itself is fine): %s: %s", type(exc).__name__, exc)


# ---------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------

def run(config: Config | Mapping | str | os.PathLike | None, out_dir: str | os.PathLike | None = None,
        *, resume: bool = False, progress: bool = True,
        field_protocol: Callable[[float], np.ndarray] | None = None) -> RunResult:
    """Run one simulation and write its run directory.

    Parameters
    ----------
    config : a :class:`~capswim.config.Config`, a dict (as from TOML) or a
        path to a TOML file; with ``resume=True`` it may be None (the
        directory's ``config.toml`` is used) and otherwise must equal it.
    out_dir : the run directory; default ``capswim-runs/<timestamp>``. A
        new run refuses an existing non-empty directory.
    resume : continue the run in ``out_dir`` from its ``checkpoint.npz``
        (rows and snapshots after the checkpoint are dropped first). A run
        killed before its first checkpoint starts again from t = 0.
    progress : show a tqdm bar over simulated time (steps/s, d_max, ETA).
    field_protocol : callable ``t -> (3,)`` magnetic field direction,
        passed to the stepper instead of the config's (not stored: give the
        same one on resume).

    Returns a :class:`RunResult`. Raises :class:`RunFailed` on a numerical
    failure (``summary.json`` then has ``status = "failed"`` and the
    reason), :class:`~capswim.io.RunDirectoryError` or
    :class:`~capswim.config.ConfigError` (both ``ValueError``) on bad input.
    """
    wall_start = time.perf_counter()
    if resume:
        if out_dir is None:
            raise ValueError("out_dir: required with resume=True (the run directory to continue)")
        out = Path(out_dir)
        cfg = _resume_config(config, out)
    else:
        if config is None:
            raise ValueError("config: required unless resume=True")
        cfg = _as_config(config)
        check_backend(cfg.numerics.backend, cfg.numerics.device)    # before the directory exists
        out = io.create_run_directory(out_dir if out_dir is not None else _default_out_dir())
        io.atomic_write_text(out / io.CONFIG_FILE, config_to_toml(cfg))
    with _run_log(out):
        return _execute(cfg, out, resume=resume, progress=progress, field_protocol=field_protocol,
                        wall_start=wall_start)


def _execute(cfg: Config, out: Path, *, resume: bool, progress: bool,
             field_protocol: Callable | None, wall_start: float) -> RunResult:
    sim = _make_simulation(cfg, field_protocol)
    session = _Session(out, cfg, sim, progress, wall_start)
    numerical = _numerical_errors()
    try:
        if resume and (out / io.CHECKPOINT_FILE).is_file():
            session.start_resumed()
        else:
            if resume:
                _log.info("no checkpoint in %s: starting again from t = 0", out)
                io.remove_outputs(out)
            session.start_fresh()
        session.advance()
    except numerical as exc:
        reason = _one_line(exc)
        _log.info("numerical failure at t = %r: %s", getattr(session.state, "t", None), reason)
        with contextlib.suppress(Exception):
            session.final_outputs()
        summary = session.write_summary("failed", reason)
        session.close()
        _plots(out)
        raise RunFailed(reason, out, summary) from exc
    except KeyboardInterrupt:
        if session.state is not None:
            session.write_summary("interrupted", "interrupted (KeyboardInterrupt); "
                                                 "continue with --resume")
        session.close()
        raise
    except Exception as exc:
        if session.state is not None:
            with contextlib.suppress(Exception):
                session.write_summary("failed", f"internal error: {type(exc).__name__}: "
                                                f"{_one_line(exc)}")
        session.close()
        raise
    summary = session.write_summary("completed")
    session.close()
    _log.info("completed at t = %r: %s, d_max = %s", session.state.t, summary["state"], summary["d_max"])
    _plots(out)
    return RunResult(out_dir=out, summary=summary, timeseries=io.read_timeseries(out / io.TIMESERIES_FILE))

"""Parameter studies at scale: sweeps and the critical capillary number, on Dask.

A *sweep* runs one simulation per point of a parameter grid; the *critical
search* brackets the capillary number ``Ca_0`` that separates membranes that
do not rupture from membranes that do (MODEL.md sections 7 and 9.8). Both
hand every run to ``capswim.run.run`` inside a Dask worker process and keep
one run directory per case, so an interrupted study resumes where it stopped.

The sweep file (TOML)::

    preset = "quick"                 # or base = "config.toml" (relative to this file)
    [fixed]                          # overrides applied to every case
    "squirmer.theta_deg" = 30
    [vary]                           # the product of every entry
    "capsule.Ca" = [0.05, 0.1, 0.15]                  # a list
    "squirmer.beta" = {start = -3, stop = 3, num = 3} # linspace, stop included
    "field.omega" = {start = 0.5, stop = 2, step = 0.5}  # stop included
    [zip]                            # lists varied together (same length);
    "field.amplitude" = [10, 20]     # [[zip]] for several groups
    "field.t_on" = [5, 15]

Every case's configuration is built with ``capswim.config.config_from_dict``
before any run starts, so an unknown key, an empty list or a value out of
range stops the sweep with the reason. Values from range tables are rounded
to 12 significant digits (so that ``0.1 + 0.2`` is stored as ``0.3`` and the
case names stay readable).

A sweep directory::

    DIR/sweep.toml     the effective sweep (the file, with --preset/--set applied)
    DIR/cases.csv      the plan: name and varied parameters of every case
    DIR/results.csv    one row per case (RESULT_COLUMNS), rewritten atomically
                       each time a case finishes; cases not run yet are "pending"
    DIR/cases/<name>/  the run directory of each case (see capswim.run)

A case is *finished* when its ``summary.json`` says ``status = "completed"``
(or ``"failed"``: a numerical failure is a result, re-run with
``retry_failed``); anything else is resumed from its checkpoint. Threads:
each case runs with ``threads`` threads (1 by default), set through
``NUMBA_NUM_THREADS``/``OMP_NUM_THREADS``/... in the local workers' environment
and through ``numba.set_num_threads`` inside every task (which also bounds
the threads on an external Dask cluster).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import sys
import tempfile
import uuid
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import tomli_w

__all__ = [
    "SweepError",
    "BracketError",
    "CriticalRunFailed",
    "Case",
    "SweepPlan",
    "SweepResult",
    "CriticalResult",
    "RESULT_COLUMNS",
    "expand_values",
    "format_value",
    "case_names",
    "parse_sweep",
    "load_sweep",
    "read_summary",
    "read_results",
    "run_case",
    "open_client",
    "run_sweep",
    "critical_search",
    "find_critical",
    "add_sweep_parser",
    "add_critical_parser",
]

#: Columns of results.csv after the name and the varied parameters.
RESULT_COLUMNS = ("state", "d_max", "t_rupture", "t_end", "steps", "min_gap",
                  "wall_seconds", "status", "reason")

_TOP_KEYS = {"base", "preset", "fixed", "vary", "zip", "description"}
_NAME_MAX = 80
_SIG_DIGITS = 12
_THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                     "MKL_NUM_THREADS")


class SweepError(ValueError):
    """A sweep file or sweep directory that cannot be used; the message says why."""


class BracketError(ValueError):
    """The end points of a critical search do not bracket the threshold."""


class CriticalRunFailed(RuntimeError):
    """A run of the critical search failed numerically, so its state is unknown."""


# ---------------------------------------------------------------------------
# values and names
# ---------------------------------------------------------------------------

def _round(x: float) -> float:
    return float(f"{x:.{_SIG_DIGITS}g}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def expand_values(key: str, spec: Any) -> list:
    """The list of values that one ``[vary]``/``[zip]`` entry stands for.

    ``spec`` is a non-empty list, or a range table ``{start, stop, num}``
    (``num`` values from ``start`` to ``stop`` inclusive, like
    ``numpy.linspace``) or ``{start, stop, step}`` (``start, start + step,
    ...`` up to ``stop`` inclusive, within 1e-9 step). Range values are
    rounded to 12 significant digits; an integer start/step range gives ints.
    Raises :class:`SweepError` naming ``key``.
    """
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{key}: empty list of values")
        return list(spec)
    if not isinstance(spec, dict):
        raise SweepError(f"{key}: expected a list of values or a range table "
                         f"{{start, stop, num}} / {{start, stop, step}}, got {spec!r}")
    keys = set(spec)
    if keys not in ({"start", "stop", "num"}, {"start", "stop", "step"}):
        raise SweepError(f"{key}: a range table takes start, stop and exactly one of "
                         f"num or step, got keys {sorted(keys)}")
    start, stop = spec["start"], spec["stop"]
    if not (_is_number(start) and _is_number(stop)):
        raise SweepError(f"{key}: start and stop must be numbers, got {start!r}, {stop!r}")
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            raise SweepError(f"{key}: num must be an integer >= 1, got {num!r}")
        if num == 1:
            return [start]
        return [_round(start + (stop - start) * i / (num - 1)) for i in range(num)]
    step = spec["step"]
    if not _is_number(step) or step == 0 or (stop - start) * step < 0:
        raise SweepError(f"{key}: step must be a non-zero number going from start "
                         f"to stop, got step={step!r} for start={start!r}, stop={stop!r}")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > 100_000:
        raise SweepError(f"{key}: {n} values: is the step {step!r} meant?")
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + i * step for i in range(n)]
    return [_round(start + i * step) for i in range(n)]


def format_value(value: Any) -> str:
    """Short text of a parameter value for a case name: ``0.1``, ``-3``, ``1,0,0``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)
    if isinstance(value, (list, tuple)):
        return ",".join(format_value(v) for v in value)
    return str(value)


def _sanitise(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=,+-]+", "-", text)


def _short_labels(keys: Sequence[str]) -> dict[str, str]:
    """Label of each dotted key in a name: its last part unless two keys share it."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def _digest(params: Mapping[str, Any]) -> str:
    text = json.dumps(params, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def case_names(cases: Sequence[Mapping[str, Any]]) -> list[str]:
    """Stable directory names, one per case, from the varied parameters.

    ``{"capsule.Ca": 0.1, "squirmer.beta": -3.0}`` -> ``"Ca=0.1_beta=-3"``;
    labels are the last part of the key unless two varied keys share it
    (then the whole key). Characters outside ``[A-Za-z0-9._=,+-]`` become
    ``-``. A name longer than 80 characters, or one that two different cases
    would share, gets ``_`` and an 8-digit hash of the parameters appended.
    """
    keys = list(dict.fromkeys(k for c in cases for k in c))
    labels = _short_labels(keys)
    names = [_sanitise("_".join(f"{labels[k]}={format_value(v)}" for k, v in c.items()))
             for c in cases]
    out = []
    for name, params in zip(names, cases):
        if len(name) > _NAME_MAX:
            name = f"{name[:_NAME_MAX - 9]}_{_digest(params)}"
        elif names.count(name) > 1 or not name:
            name = f"{name}_{_digest(params)}" if name else _digest(params)
        out.append(name)
    if len(set(out)) != len(out):
        raise SweepError("two cases of the sweep have the same parameters")
    return out


# ---------------------------------------------------------------------------
# the plan
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Case:
    """One run of a study.

    name: its directory name; params: the varied ``"section.key" -> value``;
    config: the validated ``capswim.config.Config``.
    """

    name: str
    params: Mapping[str, Any]
    config: Any


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: every case's configuration already built.

    ``effective`` is the sweep as a TOML-ready dict (``base`` made absolute,
    command-line ``preset`` and ``--set`` applied), written to ``sweep.toml``.
    """

    source: Path | None
    varied: tuple[str, ...]
    cases: tuple[Case, ...]
    effective: Mapping[str, Any]


def _set_dotted(d: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        sub = d.setdefault(p, {})
        if not isinstance(sub, dict):
            raise SweepError(f"{key}: {p!r} is not a section")
        d = sub
    d[parts[-1]] = value


def _check_key(where: str, key: Any) -> str:
    if not isinstance(key, str) or not re.fullmatch(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)+", key):
        raise SweepError(f"{where}: keys are 'section.key' strings, got {key!r}")
    return key


def parse_set(item: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)``, parsed as
    ``capswim.config.parse_override`` does (a TOML value, or a bare word taken
    as a string); raises ConfigError for bad syntax or an unknown key."""
    from capswim.config import parse_override

    section, key, value = parse_override(item)
    return f"{section}.{key}", value


def _zip_groups(data: Any) -> list[dict]:
    if data is None:
        return []
    groups = [data] if isinstance(data, dict) else data
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        raise SweepError("zip: expected a table [zip] or an array of tables [[zip]]")
    return groups


def _grid(vary: Mapping[str, Any], zips: list[dict]) -> list[dict]:
    """All cases: the product of every [vary] entry and every [zip] group."""
    axes: list[list[dict]] = []
    for key, spec in vary.items():
        axes.append([{key: v} for v in expand_values(f"vary.{key}", spec)])
    for i, group in enumerate(zips):
        if not group:
            raise SweepError(f"zip group {i + 1}: empty")
        columns = {k: expand_values(f"zip.{k}", spec) for k, spec in group.items()}
        lengths = {k: len(v) for k, v in columns.items()}
        if len(set(lengths.values())) != 1:
            raise SweepError(f"zip: lists of unequal length {lengths}; "
                             "zipped parameters take one value each per case")
        n = next(iter(lengths.values()))
        axes.append([{k: columns[k][j] for k in columns} for j in range(n)])
    if not axes:
        raise SweepError("nothing to vary: give at least one parameter in [vary] or [zip]")
    return [{k: v for part in combo for k, v in part.items()} for combo in itertools.product(*axes)]


def parse_sweep(data: Mapping[str, Any], *, base_dir: Path | str = ".",
                source: Path | str | None = None, preset: str | None = None,
                sets: Iterable[str] = ()) -> SweepPlan:
    """Validate a sweep (the parsed TOML) and build every case's configuration.

    base_dir: folder that a relative ``base`` is read from. preset, sets:
    command-line overrides of the file's ``preset`` and additions to its
    ``[fixed]`` (``"section.key=value"`` strings). Raises :class:`SweepError`
    for a malformed sweep and ``capswim.config.ConfigError`` (prefixed by the
    case name) for a configuration that the config module rejects.
    """
    from capswim.config import ConfigError, config_from_dict

    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise SweepError(f"unknown sweep key(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    preset = preset if preset is not None else data.get("preset")
    base_cfg: dict = {}
    base_path = None
    if "base" in data:
        if not isinstance(data["base"], str):
            raise SweepError(f"base: expected a path string, got {data['base']!r}")
        base_path = (Path(base_dir) / data["base"]).resolve()
        try:
            base_cfg = tomllib.loads(base_path.read_text())
        except OSError as exc:
            raise SweepError(f"base: cannot read {base_path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise SweepError(f"base: {base_path} is not valid TOML: {exc}") from None
    fixed = dict(data.get("fixed", {}))
    for item in sets:
        key, value = parse_set(item)
        fixed[key] = value
    vary = dict(data.get("vary", {}))
    zips = _zip_groups(data.get("zip"))
    for k in fixed:
        _check_key("fixed", k)
    varied: list[str] = []
    for where, keys in [("vary", vary)] + [("zip", g) for g in zips]:
        for k in keys:
            _check_key(where, k)
            if k in varied:
                raise SweepError(f"{k}: varied twice (in [vary] and [zip], or in two groups)")
            if k in fixed:
                raise SweepError(f"{k}: both fixed and varied")
            varied.append(k)
    grid = _grid(vary, zips)
    grid = [{k: c[k] for k in varied} for c in grid]
    names = case_names(grid)
    cases, errors = [], {}
    for name, params in zip(names, grid):
        d = copy.deepcopy(base_cfg)
        for key, value in itertools.chain(fixed.items(), params.items()):
            _set_dotted(d, key, value)
        try:
            cases.append(Case(name, params, config_from_dict(d, preset=preset)))
        except ConfigError as exc:
            errors.setdefault(str(exc), name)
    if errors:
        lines = [f"case {name}: {msg}" for msg, name in errors.items()]
        raise ConfigError("invalid sweep, no case was run:\n  " + "\n  ".join(lines))
    effective = {k: v for k, v in data.items() if k in ("description",)}
    if preset is not None:
        effective["preset"] = preset
    if base_path is not None:
        effective["base"] = str(base_path)
    if fixed:
        effective["fixed"] = fixed
    if vary:
        effective["vary"] = vary
    if zips:
        effective["zip"] = zips
    return SweepPlan(source=Path(source) if source else None, varied=tuple(varied),
                     cases=tuple(cases), effective=effective)


def load_sweep(path: Path | str, *, preset: str | None = None,
               sets: Iterable[str] = ()) -> SweepPlan:
    """Read and validate a sweep file (see :func:`parse_sweep`)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SweepError(f"cannot read sweep file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep file {path} is not valid TOML: {exc}") from None
    return parse_sweep(data, base_dir=path.parent, source=path, preset=preset, sets=sets)


# ---------------------------------------------------------------------------
# run directories and records
# ---------------------------------------------------------------------------

def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def read_summary(run_dir: Path | str) -> dict | None:
    """The ``summary.json`` of a run directory, or None when there is none (yet)."""
    return _read_json(Path(run_dir) / "summary.json")


def _record(summary: Mapping[str, Any] | None, *, status: str | None = None,
            reason: str | None = None) -> dict:
    s = dict(summary or {})
    rec = {k: s.get(k) for k in RESULT_COLUMNS}
    rec["reason"] = reason if reason is not None else s.get("failure_reason")
    if status is not None:
        rec["status"] = status
    return rec


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow(["" if row.get(c) is None else _csv_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _csv_cell(value: Any) -> str:
    if isinstance(value, (list, tuple, bool)):
        return format_value(value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def read_results(sweep_dir: Path | str) -> list[dict]:
    """Rows of ``results.csv`` (or of ``cases.csv`` when no case has finished),
    numbers parsed back to int/float, empty cells to None."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / "results.csv"
    if not path.exists():
        path = sweep_dir / "cases.csv"
    with open(path, newline="") as fh:
        return [{k: _parse_cell(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _parse_cell(text: str) -> Any:
    if text == "":
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


# ---------------------------------------------------------------------------
# execution on Dask
# ---------------------------------------------------------------------------

def thread_environment(threads: int) -> dict[str, str]:
    """Environment that limits a worker process to ``threads`` threads."""
    return {v: str(threads) for v in _THREAD_VARIABLES}


def _limit_threads(threads: int) -> None:
    for v in _THREAD_VARIABLES[1:]:
        os.environ.setdefault(v, str(threads))
    try:
        import numba
    except ImportError:  # pragma: no cover
        return
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def _default_runner(config, out_dir, *, resume, progress):
    from capswim.run import run

    return run(config, out_dir, resume=resume, progress=progress)


def run_case(config: Any, case_dir: str, *, threads: int = 1,
             runner: Callable | None = None, retry_failed: bool = False) -> dict:
    """Run one case in its directory (the Dask task); never raises.

    Returns the case's record (RESULT_COLUMNS). A finished directory
    (summary status "completed", or "failed" unless ``retry_failed``) is
    read, not recomputed; an existing unfinished one is resumed
    (``resume=True``). Any exception is caught and recorded as
    ``status = "failed"`` with its reason, so one case never stops the others.
    ``runner(config, out_dir, *, resume, progress)`` defaults to
    ``capswim.run.run``.
    """
    _limit_threads(threads)
    case_dir = Path(case_dir)
    done = _finished(read_summary(case_dir), retry_failed)
    if done is not None:
        return _record(done)
    runner = runner or _default_runner
    try:
        result = runner(config, case_dir, resume=_resumable(case_dir), progress=False)
    except Exception as exc:  # noqa: BLE001 - every failure is a result here
        return _record(read_summary(case_dir), status="failed",
                       reason=f"{type(exc).__name__}: {exc}")
    summary = getattr(result, "summary", None) or read_summary(case_dir)
    return _record(summary)


def _resumable(case_dir: Path) -> bool:
    """Whether ``case_dir`` holds a run to resume (it has its ``config.toml``).

    A directory killed before its configuration was written holds nothing
    but empty folders: those are removed so that the run starts afresh.
    """
    if (case_dir / "config.toml").exists():
        return True
    if case_dir.is_dir():
        for sub in sorted(case_dir.rglob("*"), reverse=True):
            if sub.is_dir() and not any(sub.iterdir()):
                sub.rmdir()
        if not any(case_dir.iterdir()):
            case_dir.rmdir()
    return False


def _finished(summary: Mapping | None, retry_failed: bool) -> Mapping | None:
    if summary is None:
        return None
    status = summary.get("status")
    if status == "completed" or (status == "failed" and not retry_failed):
        return summary
    return None


@contextlib.contextmanager
def open_client(scheduler: str | None = None, *, workers: int | None = None,
                threads: int = 1):
    """A ``dask.distributed.Client``: on ``scheduler`` (an address such as
    ``tcp://host:8786``, or a scheduler JSON file) if given, else on a
    ``LocalCluster`` of ``workers`` processes (default cpu_count // threads)
    with one Dask thread each and ``threads`` compute threads per process.
    Closed (and the local cluster shut down) on exit.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if scheduler.endswith(".json") and Path(scheduler).exists():
            client = Client(scheduler_file=scheduler)
        else:
            client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    if workers is None:
        workers = max(1, (os.cpu_count() or 1) // threads)
    # One task per worker at a time (the default 1.1 lets a worker hold two),
    # so that a worker that dies takes no other case down with it. Without a
    # dashboard the scheduler still serves /health on 8787, or on a free port
    # with a warning when another cluster holds 8787: that warning is noise.
    with warnings.catch_warnings(), \
            dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=thread_environment(threads))
    with cluster, Client(cluster) as client:
        yield client


def n_workers(client) -> int:
    """Number of workers (each one runs one case at a time) the client sees."""
    return max(1, len(client.scheduler_info().get("workers", {})))


def _run_futures(client, jobs: Mapping[str, tuple], *, on_done: Callable[[str, dict], None],
                 progress: bool, desc: str, initial: int = 0, total: int | None = None,
                 threads: int = 1, runner=None, retry_failed: bool = False) -> dict[str, dict]:
    """Submit ``jobs`` (name -> (config, case_dir)) and collect their records.

    A task whose worker died (``KilledWorker`` after the scheduler's retries)
    or that fails to deserialise becomes a failed record; ``on_done`` is
    called on the client as each job finishes.
    """
    from distributed import TimeoutError as DaskTimeoutError, wait
    from tqdm.auto import tqdm

    futures = {}
    for name, (config, case_dir) in jobs.items():
        fut = client.submit(run_case, config, str(case_dir), threads=threads, runner=runner,
                            retry_failed=retry_failed, pure=False,
                            key=("capswim", name, uuid.uuid4().hex))
        futures[fut] = name
    records: dict[str, dict] = {}
    failed = 0
    total = total if total is not None else len(jobs)
    with tqdm(total=total, initial=initial, desc=desc, unit="run", disable=not progress,
              dynamic_ncols=True, file=sys.stderr) as bar:
        pending = set(futures)
        while pending:
            try:
                done, pending = wait(pending, timeout=2.0, return_when="FIRST_COMPLETED")
            except DaskTimeoutError:
                done = set()
            for fut in done:
                name = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker is a result
                    rec = _record(read_summary(jobs[name][1]), status="failed",
                                  reason=f"{type(exc).__name__}: {exc}")
                records[name] = rec
                failed += rec.get("status") != "completed"
                on_done(name, rec)
                bar.update(1)
            running = _count_running(client, {f.key for f in pending})
            bar.set_postfix(running=running, failed=failed, refresh=True)
    return records


def _count_running(client, keys: set) -> int:
    try:
        processing = client.processing()
    except Exception:  # noqa: BLE001 - only a progress figure
        return 0
    return sum(1 for ks in processing.values() for k in ks if k in keys)


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """What a sweep left: its directory, and one record per case (by name)."""

    out_dir: Path
    records: Mapping[str, Mapping[str, Any]]
    reused: int

    @property
    def n_completed(self) -> int:
        return sum(r.get("status") == "completed" for r in self.records.values())

    @property
    def n_failed(self) -> int:
        return sum(r.get("status") == "failed" for r in self.records.values())


def _check_reusable(case: Case, case_dir: Path) -> None:
    """Refuse a case directory that holds a run of another configuration."""
    path = case_dir / "config.toml"
    if not path.exists():
        return
    from capswim.config import config_to_dict, load_config

    try:
        old = config_to_dict(load_config(path))
    except ValueError as exc:
        raise SweepError(f"{case_dir}: unreadable config.toml ({exc}); "
                         "use another output directory") from None
    new = config_to_dict(case.config)
    old.pop("preset", None), new.pop("preset", None)   # the values decide, not the preset's name
    if old != new:
        raise SweepError(f"{case_dir} holds a run of another configuration than case "
                         f"{case.name}; use another output directory or remove it")


def write_plan(plan: SweepPlan, out_dir: Path) -> None:
    """Write ``sweep.toml`` and ``cases.csv`` of a sweep directory."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "cases").mkdir(exist_ok=True)
    head = f"# effective sweep{f' from {plan.source}' if plan.source else ''}; " \
           "re-run with: capswim sweep <this file> --out <this folder>\n"
    _write_atomic(out_dir / "sweep.toml", head + tomli_w.dumps(dict(plan.effective)))
    rows = [{"name": c.name, **c.params} for c in plan.cases]
    _write_atomic(out_dir / "cases.csv", _csv_text(("name",) + plan.varied, rows))


def run_sweep(plan: SweepPlan, out_dir: Path | str, *, client=None, scheduler: str | None = None,
              workers: int | None = None, threads: int = 1, progress: bool = True,
              retry_failed: bool = False, runner: Callable | None = None) -> SweepResult:
    """Run every case of ``plan`` under ``out_dir/cases/<name>`` on Dask.

    client: an existing ``distributed.Client``; else one is opened with
    :func:`open_client` (``scheduler``, ``workers``, ``threads``). Finished
    cases are read, not recomputed; the others run (or resume) in parallel.
    ``results.csv`` is rewritten atomically as each case finishes. Failed
    cases are recorded with their reason and never stop the others.
    ``runner`` replaces ``capswim.run.run`` (for tests).
    """
    out_dir = Path(out_dir).resolve()        # workers on other hosts get absolute paths
    for case in plan.cases:
        _check_reusable(case, out_dir / "cases" / case.name)
    write_plan(plan, out_dir)
    records: dict[str, dict] = {}
    jobs = {}
    for case in plan.cases:
        case_dir = out_dir / "cases" / case.name
        done = _finished(read_summary(case_dir), retry_failed)
        if done is not None:
            records[case.name] = _record(done)
        else:
            jobs[case.name] = (case.config, case_dir)
    reused = len(records)

    def write_results(name=None, rec=None):
        if name is not None:
            records[name] = rec
        rows = [{"name": c.name, **c.params,
                 **records.get(c.name, {"status": "pending"})} for c in plan.cases]
        _write_atomic(out_dir / "results.csv",
                      _csv_text(("name",) + plan.varied + RESULT_COLUMNS, rows))

    write_results()
    if jobs:
        with contextlib.ExitStack() as stack:
            if client is None:
                client = stack.enter_context(open_client(scheduler, workers=workers,
                                                         threads=threads))
            _run_futures(client, jobs, on_done=write_results, progress=progress, desc="sweep",
                         initial=reused, total=len(plan.cases), threads=threads,
                         runner=runner, retry_failed=retry_failed)
    return SweepResult(out_dir=out_dir, records=dict(records), reused=reused)


# ---------------------------------------------------------------------------
# the critical capillary number
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class CriticalResult:
    """A bracket ``low < Ca_0 <= high`` of the rupture threshold.

    low: largest value seen not to rupture below the lowest rupture; high:
    lowest value seen to rupture; estimate: the midpoint; evaluations:
    ``(value, state, round)`` of every run used (round 0: the end points);
    non_monotone: human-readable notes of states that contradict a monotone
    threshold (a value above the lowest rupture that did not rupture).
    """

    low: float
    high: float
    evaluations: tuple[tuple[float, str, int], ...]
    rounds: int
    non_monotone: tuple[str, ...] = ()

    @property
    def estimate(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def width(self) -> float:
        return self.high - self.low


def critical_search(evaluate: Callable[[list[float]], Sequence[str]], low: float, high: float,
                    *, tol: float = 0.01, parallel: int = 2,
                    on_round: Callable[[CriticalResult], None] | None = None) -> CriticalResult:
    """Bracket the threshold between "not ruptured" and "ruptured" by k-section.

    evaluate: ``evaluate(values) -> states`` runs (in parallel) one case per
    value and returns each state ("undamaged", "damaged", "ruptured"). The
    end points are checked first: ``low`` must not rupture and ``high`` must
    (else :class:`BracketError` says which); bad arguments raise
    :class:`SweepError` (a ValueError). Each round evaluates ``parallel``
    = K equally spaced interior values and keeps the sub-interval in which
    the state first changes to ruptured, so the bracket shrinks by K + 1 per
    round until ``high - low <= tol`` (absolute, in the units of the value).
    Rupture is assumed monotone (more Ca, softer membrane, more damage); a
    round that contradicts it is noted in ``non_monotone`` and the lowest
    rupture is kept. Values are rounded to 12 significant digits.
    ``on_round`` is called with the bracket after every round.
    """
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise SweepError(f"low, high: need finite low < high, got {low!r}, {high!r}")
    if not (tol > 0 and math.isfinite(tol)):
        raise SweepError(f"tol: must be a positive number, got {tol!r}")
    if tol < 1e-9 * max(abs(low), abs(high)):
        raise SweepError(f"tol: {tol!r} is below the resolution of the values")
    if not (isinstance(parallel, int) and parallel >= 1):
        raise SweepError(f"parallel: must be an integer >= 1, got {parallel!r}")
    evaluations: list[tuple[float, str, int]] = []
    notes: list[str] = []

    def ask(values, rnd):
        states = list(evaluate(values))
        if len(states) != len(values):
            raise RuntimeError(f"evaluate returned {len(states)} states for {len(values)} values")
        evaluations.extend((v, s, rnd) for v, s in zip(values, states))
        return [s == "ruptured" for s in states]

    low, high = _round(low), _round(high)
    lo_rup, hi_rup = ask([low, high], 0)
    if lo_rup:
        raise BracketError(f"low end {low!r} already ruptures: lower --low")
    if not hi_rup:
        raise BracketError(f"high end {high!r} does not rupture: raise --high")
    rnd = 0
    result = CriticalResult(low, high, tuple(evaluations), rnd)
    # each round divides the bracket by K + 1: a guard against a search that stalls
    max_rounds = math.ceil(math.log((high - low) / tol) / math.log(parallel + 1)) + 3
    while high - low > tol:
        rnd += 1
        if rnd > max_rounds:
            raise RuntimeError(f"critical search did not narrow to {tol!r} in {max_rounds} rounds")
        k = parallel
        inner = [_round(low + (high - low) * i / (k + 1)) for i in range(1, k + 1)]
        inner = [v for v in dict.fromkeys(inner) if low < v < high]
        if not inner:
            break
        rup = ask(inner, rnd)
        points, flags = [low] + inner + [high], [False] + rup + [True]
        j = flags.index(True)
        above = [f"{v!r}" for v, r in zip(points[j:], flags[j:]) if not r]
        if above:
            notes.append(f"round {rnd}: {', '.join(above)} did not rupture above the "
                         f"rupture at {points[j]!r}; kept the lowest rupture")
        low, high = points[j - 1], points[j]
        result = CriticalResult(low, high, tuple(evaluations), rnd, tuple(notes))
        if on_round is not None:
            on_round(result)
    return result


def _critical_json(result: CriticalResult | None, *, param: str, low: float, high: float,
                   tol: float, status: str, base: Mapping, runs: Mapping[str, Mapping],
                   message: str | None = None) -> str:
    doc = {
        "parameter": param,
        "status": status,
        "requested": {"low": low, "high": high, "tol": tol},
        "message": message,
        "bracket": [result.low, result.high] if result else None,
        "estimate": result.estimate if result else None,
        "width": result.width if result else None,
        "rounds": result.rounds if result else 0,
        "non_monotone": list(result.non_monotone) if result else [],
        "runs": [dict(r) for r in runs.values()],
        "config": base,
    }
    return json.dumps(doc, indent=2, default=str) + "\n"


def find_critical(*, base: Mapping[str, Any], preset: str | None, low: float, high: float,
                  out_dir: Path | str, tol: float = 0.01, parallel: int | None = None,
                  param: str = "capsule.Ca", client=None, scheduler: str | None = None,
                  workers: int | None = None, threads: int = 1, progress: bool = True,
                  runner: Callable | None = None) -> CriticalResult:
    """The critical value of ``param`` (Ca_0 by default) for a configuration.

    base: the configuration as a nested dict (without ``param``'s value, which
    each run sets); preset: passed to ``config_from_dict``. Runs live in
    ``out_dir/runs/<label>=<value>`` and are reused when finished, so a
    re-run resumes; ``out_dir/critical.json`` is rewritten after every round
    (bracket, estimate = midpoint, every run used with its state and round,
    the base configuration); a request that fails (bad end points, a failed
    run) writes it with ``status = "failed"`` and the reason, unless it holds
    a completed search, which is kept. parallel: candidates per round (default: the number of
    Dask workers). Raises ConfigError for a bad configuration,
    :class:`BracketError` when the ends do not bracket the threshold and
    :class:`CriticalRunFailed` when a run fails (its state is unknown).
    """
    from capswim.config import config_from_dict, config_to_dict

    out_dir = Path(out_dir).resolve()        # workers on other hosts get absolute paths
    label = param.rsplit(".", 1)[-1]

    def make(value):
        d = copy.deepcopy(dict(base))
        _set_dotted(d, param, value)
        return config_from_dict(d, preset=preset)

    base_dict = config_to_dict(make(low))
    make(high)                                    # validate both ends before running
    runs: dict[str, dict] = {}
    state = {"result": None}

    def save(status, message=None):
        path = out_dir / "critical.json"
        if status == "failed" and (_read_json(path) or {}).get("status") == "completed":
            return                  # a failed request never hides a finished search
        _write_atomic(path, _critical_json(
            state["result"], param=param, low=low, high=high, tol=tol, status=status,
            base=base_dict, runs=runs, message=message))

    def on_round(result):
        state["result"] = result
        save("running")

    def evaluate_on(client, k):
        calls = itertools.count()

        def evaluate(values):
            rnd = next(calls)
            jobs, names = {}, []
            for v in values:
                name = _sanitise(f"{label}={format_value(v)}")
                cfg = make(v)
                case_dir = out_dir / "runs" / name
                _check_reusable(Case(name, {param: v}, cfg), case_dir)
                jobs[name] = (cfg, case_dir)
                names.append(name)
            recs = _run_futures(client, jobs, on_done=lambda n, r: None, progress=progress,
                                desc=f"critical {label}", threads=threads, runner=runner)
            for name, v in zip(names, values):
                runs[name] = {"name": name, param: v, "round": rnd, **recs[name]}
            bad = [n for n in names if recs[n].get("status") != "completed"]
            if bad:
                reasons = "; ".join(f"{n}: {recs[n].get('reason')}" for n in bad)
                raise CriticalRunFailed(f"run(s) failed, state unknown: {reasons}")
            return [recs[n]["state"] for n in names]
        return evaluate

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "runs").mkdir(exist_ok=True)
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(open_client(scheduler, workers=workers, threads=threads))
        k = parallel if parallel is not None else n_workers(client)
        try:
            result = critical_search(evaluate_on(client, k), low, high, tol=tol, parallel=k,
                                     on_round=on_round)
        except (BracketError, CriticalRunFailed) as exc:
            save("failed", str(exc))
            raise
    state["result"] = result
    save("completed")
    return result


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------

_INTERRUPTED = "capswim: interrupted; run the same command again to resume"


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


def _add_cluster_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Dask cluster")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786) or its "
                        "scheduler JSON file; default: a local cluster")
    g.add_argument("--workers", type=_positive_int, metavar="N",
                   help="worker processes of the local cluster (default: cores // threads)")
    g.add_argument("--threads", type=_positive_int, default=1, metavar="T",
                   help="compute threads per run (default 1: one run per core)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim sweep SWEEP.toml`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep on Dask",
        description="Run one simulation per case of a sweep file on a Dask cluster; "
                    "re-running the same command skips finished cases and resumes "
                    "unfinished ones. Exit 0 when the sweep ran (failed cases are "
                    "recorded in results.csv), 2 on bad input.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--out", metavar="DIR",
                   help="sweep directory (default: the sweep file's name without .toml)")
    p.add_argument("--preset", help="replace the sweep file's preset (quick, paper)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="add a fixed override, section.key=TOML value (repeatable)")
    p.add_argument("--retry-failed", action="store_true",
                   help="re-run cases whose run failed numerically")
    _add_cluster_options(p)
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``capswim sweep``: exit 0 when the sweep ran; bad input raises ValueError."""
    plan = load_sweep(args.sweep_file, preset=args.preset, sets=args.sets)
    out = Path(args.out) if args.out else Path(Path(args.sweep_file).stem)
    try:
        result = run_sweep(plan, out, scheduler=args.scheduler, workers=args.workers,
                           threads=args.threads, progress=not args.quiet,
                           retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        print(_INTERRUPTED, file=sys.stderr)
        return 130
    n = len(plan.cases)
    print(f"sweep: {n} cases, {result.n_completed} completed, {result.n_failed} failed, "
          f"{result.reused} reused; results in {out / 'results.csv'}")
    return 0


def add_critical_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim critical`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "critical", help="bracket the critical capillary number Ca_0",
        description="Bracket the critical capillary number Ca_0 (not ruptured below, "
                    "ruptured above) by k-section on a Dask cluster. Rupture is assumed "
                    "monotone in Ca. Writes DIR/critical.json and DIR/runs/Ca=<value>; "
                    "re-running reuses finished runs. Exit 2 when --low ruptures or "
                    "--high does not, 3 when a run fails.")
    p.add_argument("config", nargs="?", metavar="CONFIG", help="configuration file (TOML)")
    p.add_argument("--preset", help="preset (quick, paper)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override, section.key=TOML value (repeatable)")
    p.add_argument("--low", type=float, required=True, metavar="CA_LO",
                   help="a value that does not rupture")
    p.add_argument("--high", type=float, required=True, metavar="CA_HI",
                   help="a value that ruptures")
    p.add_argument("--tol", type=float, default=0.01, help="bracket width to reach (0.01)")
    p.add_argument("--parallel", type=_positive_int, metavar="K",
                   help="candidates per round (default: the number of workers)")
    p.add_argument("--param", default="capsule.Ca",
                   help="the parameter searched (default capsule.Ca)")
    p.add_argument("--out", metavar="DIR", default="critical",
                   help="output directory (default ./critical)")
    _add_cluster_options(p)
    p.set_defaults(func=cmd_critical)
    return p


def cmd_critical(args: argparse.Namespace) -> int:
    """``capswim critical``: 0 when bracketed, 2 on bad input/bracket, 3 on a failed run."""
    base: dict = {}
    if args.config:
        path = Path(args.config)
        try:
            base = tomllib.loads(path.read_text())
        except OSError as exc:
            raise SweepError(f"cannot read config {path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise SweepError(f"config {path} is not valid TOML: {exc}") from None
    for item in args.sets:
        key, value = parse_set(item)
        _set_dotted(base, key, value)
    try:
        res = find_critical(base=base, preset=args.preset, low=args.low, high=args.high,
                            out_dir=args.out, tol=args.tol, parallel=args.parallel,
                            param=args.param, scheduler=args.scheduler, workers=args.workers,
                            threads=args.threads, progress=not args.quiet)
    except CriticalRunFailed as exc:
        print(f"capswim: error: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(_INTERRUPTED, file=sys.stderr)
        return 130
    for note in res.non_monotone:
        print(f"capswim: warning: non-monotone states: {note}", file=sys.stderr)
    print(f"critical {args.param}: {res.low!r} < {args.param.rsplit('.', 1)[-1]}_0 <= "
          f"{res.high!r}, estimate {res.estimate:.6g} (width {res.width:.3g}, "
          f"{len(res.evaluations)} runs, {res.rounds} rounds); "
          f"{Path(args.out) / 'critical.json'}")
    return 0

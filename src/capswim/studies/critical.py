"""The critical capillary number on Dask: a search's runs, its folder and ``critical.json``.

:func:`find_critical` runs one of the searches of :mod:`capswim.studies.search`
(eager bisection or k-section) on Dask, one run directory per value under
``DIR/runs/``, keeps ``DIR/critical.json`` up to date, and continues a search
stopped in the same folder (its runs resume from their checkpoints).
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .. import io, locks
from ..errors import BracketError, CriticalRunFailed, SweepError
from .checks import check_cluster_options, check_remote_threads
from .cluster import cuda_gpus, n_workers, open_client
from .pool import RunPool, run_cases
from .sweep import check_reusable
from .plan import Case, round_value, sanitise_name, set_dotted, format_value
from .results import check_summary, read_summary
from .search import (CriticalResult, check_bracket, check_criterion, check_schedule,
                     critical_search, eager_search)

__all__ = ["find_critical", "check_critical_directory"]

def _critical_json(result: CriticalResult | None, *, param: str, low: float, high: float,
                   tol: float, status: str, base: Mapping, runs: Mapping[str, Mapping],
                   criterion: str, schedule: str, message: str | None = None) -> str:
    doc = {
        "parameter": param,
        "criterion": criterion,
        "schedule": schedule,
        "status": status,
        "requested": {"low": low, "high": high, "tol": tol},
        "message": message,
        "bracket": [result.low, result.high] if result else None,
        "estimate": result.estimate if result else None,
        "width": result.width if result else None,
        "rounds": result.rounds if result else 0,
        "non_monotone": list(result.non_monotone) if result else [],
        "stopped": list(result.stopped) if result else [],
        "runs": [dict(r) for r in runs.values()],
        "config": base,
    }
    return json.dumps(doc, indent=2, default=str) + "\n"


def _finished_search(path: Path, *, param: str, criterion: str, low: float, high: float,
                     tol: float, base: Mapping) -> CriticalResult | None:
    """The result in ``path`` (a ``critical.json``) when it holds a completed search of this
    very request (parameter, criterion, ends, tolerance and base configuration), else None.

    A finished search is then not searched again: with another number of candidates per
    round (``--workers``) the search would try other values and run them anew.
    """
    doc = io.read_json_if_present(path)
    if not isinstance(doc, dict) or doc.get("status") != "completed":
        return None
    request = {"low": low, "high": high, "tol": tol}
    same_base = json.loads(json.dumps(base, default=str)) == doc.get("config")
    if (doc.get("parameter"), doc.get("criterion"), doc.get("requested")) != (
            param, criterion, request) or not same_base:
        return None
    try:
        lo, hi = (float(v) for v in doc["bracket"])
        evaluations = tuple((float(r[param]), str(r["state"]), int(r["round"]))
                            for r in doc["runs"] if r.get("status") != "stopped")
        return CriticalResult(low=lo, high=hi, evaluations=evaluations, rounds=int(doc["rounds"]),
                              non_monotone=tuple(doc.get("non_monotone") or ()),
                              criterion=criterion, schedule=str(doc.get("schedule", "rounds")),
                              stopped=tuple(float(v) for v in doc.get("stopped") or ()))
    except (KeyError, TypeError, ValueError):
        return None                               # an unreadable record: search again


def _check_same_search(path: Path, *, param: str, criterion: str, base: Mapping) -> None:
    """SweepError when ``path`` (a ``critical.json``) records a search of another parameter,
    criterion or base configuration: one search per folder (other ends or another ``tol``
    continue it, reusing its runs)."""
    doc = io.read_json_if_present(path)
    if not isinstance(doc, dict) or "parameter" not in doc:
        return
    def without_param(config):            # the searched value is each run's own
        config = copy.deepcopy(config) if isinstance(config, dict) else {}
        section, _, key = str(doc.get("parameter", param)).rpartition(".")
        if isinstance(config.get(section), dict):
            config[section].pop(key, None)
        return config

    same_base = without_param(json.loads(json.dumps(base, default=str))) == \
        without_param(doc.get("config"))
    differs = [what for what, same in (("parameter", doc.get("parameter") == param),
                                       ("criterion", doc.get("criterion", "ruptured") == criterion),
                                       ("configuration", same_base)) if not same]
    if differs:
        raise SweepError(f"{str(path.parent)!r} holds another critical search (its "
                         f"{io.CRITICAL_FILE} has another {', '.join(differs)}: "
                         f"{doc.get('parameter')!r}, {doc.get('criterion')!r}); search there "
                         f"with the same ones, or choose another --out")


def _begun_values(out_dir: Path, label: str, job: Callable) -> list[float]:
    """Values of the runs already begun under ``out_dir/runs`` (a name ``<label>=<value>``
    this search would give the value, and the configuration this search would run: ``job``
    raises SweepError otherwise), finished or not; not those that failed (a numerical
    failure is a result there, and the search would stop on it)."""
    found = []
    for path in sorted((out_dir / io.RUNS_DIR).glob(f"{label}=*")):
        try:
            v = round_value(float(path.name.split("=", 1)[1]))
            failed = (read_summary(path) or {}).get("status") == "failed"
            if job(v)[0] == path.name and (path / io.CONFIG_FILE).is_file() and not failed:
                found.append(v)
        except (ValueError, SweepError):
            continue                      # another value's spelling or configuration
    return found


def check_critical_directory(out_dir: Path) -> None:
    """Refuse to write a critical search into a run directory, a sweep directory or a
    folder of other files (SweepError); an empty folder, a folder of an earlier search
    (its ``critical.json``, its ``runs/``) or none at all is fine."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise SweepError(f"critical-search directory {str(out_dir)!r} exists and is not a "
                         f"directory; choose another --out")
    names = {p.name for p in out_dir.iterdir()}
    if io.CONFIG_FILE in names or io.CHECKPOINT_FILE in names:
        raise SweepError(f"{str(out_dir)!r} is a run directory, not a critical-search "
                         f"directory; choose another --out")
    if io.SWEEP_FILE in names or io.CASES_FILE in names or io.CASES_DIR in names:
        raise SweepError(f"{str(out_dir)!r} is a sweep directory, not a critical-search "
                         f"directory; choose another --out (a search beside a sweep's cases: "
                         f"--out <sweep folder>/critical_<name>)")
    leftovers = names - {io.CRITICAL_FILE, io.tmp_name(Path(io.CRITICAL_FILE)).name, io.RUNS_DIR, io.PLOTS_DIR,
                         io.LOCK_FILE}
    if leftovers:
        raise SweepError(f"{str(out_dir)!r} exists and holds other files "
                         f"({', '.join(sorted(leftovers)[:3])}), not a critical search; "
                         f"choose another --out")
    doc_path = out_dir / io.CRITICAL_FILE
    doc = io.read_json_if_present(doc_path)
    if doc_path.exists() and doc is not None and not isinstance(doc, dict):
        raise SweepError(f"{str(doc_path)!r} is not a capswim {io.CRITICAL_FILE} (a JSON "
                         f"{type(doc).__name__}, expected an object); delete it or choose "
                         f"another --out")
    runs = out_dir / io.RUNS_DIR
    if runs.exists() and not runs.is_dir():
        raise SweepError(f"{str(runs)!r} is not a directory; choose another --out")


def find_critical(*, base: Mapping[str, Any], preset: str | None, low: float, high: float,
                  out_dir: Path | str, tol: float = 0.01, parallel: int | None = None,
                  param: str = "capsule.Ca", client=None, scheduler: str | None = None,
                  workers: int | None = None, threads: int = 1, progress: bool = True,
                  runner: Callable | None = None,
                  make_problem: Callable | None = None,
                  scheduler_timeout: float = 10.0,
                  criterion: str = "ruptured", schedule: str = "eager") -> CriticalResult:
    """The critical value of ``param`` (Ca_0 by default) for a configuration.

    criterion: the state that defines the threshold, "ruptured" (default:
    Ca_0, the rupture threshold) or "damaged" (the onset of damage: any
    element with ``d > 0``); recorded in ``critical.json``.

    base: the configuration as a nested dict (without ``param``'s value, which
    each run sets); preset: passed to ``config_from_dict``. Runs live in
    ``out_dir/runs/<label>=<value>`` and are reused when finished, so a
    re-run resumes, and a completed search of the same request (ends, tol,
    criterion, base configuration) is returned as it stands, whatever
    ``parallel``; ``out_dir/critical.json`` is rewritten after every round
    (bracket, estimate = midpoint, every run used with its state and round,
    the base configuration); a request that fails (bad end points, a failed
    run) writes it with ``status = "failed"`` and the reason, unless it holds
    a completed search, which is kept. parallel: runs at a time (eager) or
    candidates per round (rounds); default: the number of Dask workers.
    schedule: "eager" (default,
    :func:`eager_search`: a candidate starts whenever a worker is free, a run
    whose value the bracket has left is stopped (a file ``STOP`` in its
    folder: it checkpoints and is recorded with ``status = "stopped"`` and in
    ``critical.json``'s ``stopped``), and runs already begun in
    ``out_dir/runs`` are preferred as candidates, so that their checkpoints
    resume) or "rounds" (:func:`critical_search`:
    ``parallel`` candidates a round). With one worker both try the same
    values. A run that fails, or an end that does not bracket, stops an eager
    search at once: the runs still going stop with a local cluster (on an
    external one they run on) and resume from their checkpoints next time.
    runner, make_problem: as for
    :func:`capswim.studies.run_sweep`. Raises ConfigError for a bad configuration,
    :class:`BracketError` when the ends do not bracket the threshold and
    :class:`CriticalRunFailed` when a run fails (its state is unknown).
    """
    from ..config import config_from_dict, config_to_dict
    from ..work import check_work

    check_bracket(low, high, tol)                 # before any directory or cluster exists
    check_cluster_options(client=client, scheduler=scheduler, workers=workers, threads=threads)
    check_criterion(criterion)
    check_schedule(schedule)
    out_dir = Path(out_dir).resolve()        # workers on other hosts get absolute paths
    label = param.rsplit(".", 1)[-1]

    def make(value):
        d = copy.deepcopy(dict(base))
        set_dotted(d, param, value)
        return config_from_dict(d, preset=preset)

    check_critical_directory(out_dir)             # never into a run, a sweep or other files
    base_dict = config_to_dict(make(low))
    make(high)                                    # validate both ends before running
    for end in (low, high):                       # the work bound each run applies, up front
        check_work(make(end))
    if (out_dir / io.RUNS_DIR).is_dir():
        for run_dir in sorted((out_dir / io.RUNS_DIR).iterdir()):
            if run_dir.is_dir():
                check_summary(run_dir)
    _check_same_search(out_dir / io.CRITICAL_FILE, param=param, criterion=criterion,
                       base=base_dict)
    done = _finished_search(out_dir / io.CRITICAL_FILE, param=param, criterion=criterion,
                            low=low, high=high, tol=tol, base=base_dict)
    if done is not None:
        return done
    runs: dict[str, dict] = {}
    state = {"result": None}

    def save(status, message=None):
        path = out_dir / io.CRITICAL_FILE
        old = io.read_json_if_present(path)
        if status == "failed" and isinstance(old, dict) and old.get("status") == "completed":
            return                  # a failed request never hides a finished search
        io.atomic_write_text(path, _critical_json(
            state["result"], param=param, low=low, high=high, tol=tol, status=status,
            base=base_dict, runs=runs, criterion=criterion, schedule=schedule,
            message=message))

    def on_round(result):
        state["result"] = result
        save("running")

    def job(v):
        name = sanitise_name(f"{label}={format_value(v)}")
        cfg = make(v)
        case_dir = out_dir / io.RUNS_DIR / name
        check_reusable(Case(name, {param: v}, cfg), case_dir)
        return name, cfg, case_dir

    def failed_runs(names, recs):
        bad = [n for n in names if recs[n].get("status") not in ("completed", "stopped")]
        if bad:
            reasons = "; ".join(f"{n}: {recs[n].get('reason')}" for n in bad)
            raise CriticalRunFailed(f"run(s) failed, state unknown: {reasons}")

    def evaluate_on(client):
        calls = itertools.count()

        def evaluate(values):
            rnd = next(calls)
            jobs, names = {}, []
            for v in values:
                name, cfg, case_dir = job(v)
                jobs[name] = (cfg, case_dir)
                names.append(name)
            recs = run_cases(client, jobs, on_done=lambda n, r: None, progress=progress,
                             desc=f"critical {label}", threads=threads, runner=runner,
                             make_problem=make_problem)
            for name, v in zip(names, values):
                runs[name] = {"name": name, param: v, "round": rnd, **recs[name]}
            failed_runs(names, recs)
            return [recs[n]["state"] for n in names]
        return evaluate

    def eager_on(pool):
        values, rounds = {}, {}

        def start(v, rnd):
            name, cfg, case_dir = job(v)
            values[name], rounds[name] = v, rnd
            pool.submit(name, cfg, case_dir)

        def finished():
            done = dict(pool.next_done())
            for name, rec in done.items():
                runs[name] = {"name": name, param: values[name], "round": rounds[name], **rec}
            failed_runs(list(done), done)
            return [(values[n], None if rec.get("status") == "stopped" else rec["state"])
                    for n, rec in done.items()]

        def stop(v):
            pool.stop(next(n for n, value in values.items() if value == v))
        return start, finished, stop

    with contextlib.ExitStack() as stack:
        if client is None and scheduler is not None:     # a bad address: nothing written
            client = stack.enter_context(open_client(scheduler, timeout=scheduler_timeout))
            check_remote_threads(client, threads, scheduler)
        out_dir.mkdir(parents=True, exist_ok=True)
        stack.enter_context(locks.hold(out_dir, "critical-search directory"))
        check_critical_directory(out_dir)                # again, now that it is ours
        (out_dir / io.RUNS_DIR).mkdir(exist_ok=True)
        if client is None:
            gpus = cuda_gpus([make(low)])
            client = stack.enter_context(open_client(workers=workers, threads=threads, gpus=gpus))
        k = parallel if parallel is not None else n_workers(client)
        try:
            if schedule == "rounds":
                result = critical_search(evaluate_on(client), low, high, tol=tol, parallel=k,
                                         on_round=on_round, criterion=criterion)
            else:
                pool = stack.enter_context(RunPool(
                    client, progress=progress, desc=f"critical {label}", threads=threads,
                    runner=runner, make_problem=make_problem))
                start, finished, stop = eager_on(pool)
                result = eager_search(start, finished, low, high, tol=tol, parallel=k,
                                      on_round=on_round, criterion=criterion,
                                      preferred=_begun_values(out_dir, label, job), stop=stop)
        except (BracketError, CriticalRunFailed) as exc:
            save("failed", str(exc))
            raise
    state["result"] = result
    save("completed")
    return result

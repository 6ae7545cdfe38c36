"""Execution of studies on Dask: one run per case, in its own run directory.

Every case is handed to ``capswim.run.run`` inside a Dask worker process
(:func:`run_case`, the task) and keeps its run directory, so an interrupted
study resumes where it stopped. A case is *finished* when its
``summary.json`` says ``status = "completed"`` (or ``"failed"``: a numerical
failure is a result, re-run with ``retry_failed``); anything else is resumed
from its checkpoint.

Threads: each case runs with ``threads`` threads (1 by default), set through
``NUMBA_NUM_THREADS``/``OMP_NUM_THREADS``/... in the local workers'
environment (given to each worker process as it is spawned) and through
``numba.set_num_threads`` inside every task (thread-local; it also bounds the
threads on an external Dask cluster). Each local worker re-reads Numba's
configuration as it starts, before any task: a spawned worker imports numba
before its environment is set (:class:`NumbaThreads`). No task writes
``os.environ``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import logging
import math
import sys
import time
import uuid
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import tomli_w

from .. import checkpoints, io, locks
from ..errors import SweepError
from ..timing import LOG_REDRAW_EVERY, stderr_is_terminal
from .checks import check_cluster_options, check_remote_threads, check_sweep_work
from .scheduler import connect
from .plan import Case, SweepPlan
from .progress import PROGRESS_READ_EVERY, count_running, redraw_due, simulated_progress
from .results import check_summary, read_summary, record, write_plan, write_results
from .shutdown import quiet_local_cluster, quiet_worker

__all__ = ["SweepResult", "RunPool", "thread_environment", "run_case", "open_client",
           "check_cluster_options", "check_remote_threads", "check_sweep_work",
           "cuda_gpus", "n_workers", "run_cases", "check_reusable", "run_sweep"]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_log = logging.getLogger("capswim.studies")

_THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                     "MKL_NUM_THREADS")


def thread_environment(threads: int) -> dict[str, str]:
    """Environment that limits a worker process to ``threads`` threads."""
    return {v: str(threads) for v in _THREAD_VARIABLES}


def limit_threads(threads: int) -> None:
    """Bound the calling thread's Numba kernels to ``threads`` threads (the first act of every
    task; at most the pool's size). Thread-local: no environment variable is written."""
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def _run_with(make_problem: Callable | None) -> Callable:
    """``capswim.run.run`` with the problem factory ``make_problem`` (None: the stepper's)."""
    from ..run import run

    return functools.partial(run, make_problem=make_problem)


def run_case(config: Any, case_dir: str, *, threads: int = 1,
             runner: Callable | None = None, retry_failed: bool = False,
             make_problem: Callable | None = None) -> dict:
    """Run one case in its directory (the Dask task); never raises.

    Returns the case's record (RESULT_COLUMNS). A finished directory
    (summary status "completed", or "failed" unless ``retry_failed``) is
    read, not recomputed; an existing unfinished one is resumed
    (``resume=True``). Any exception is caught and recorded as
    ``status = "failed"`` with its reason, so one case never stops the others.
    ``runner(config, out_dir, *, resume, progress)`` defaults to
    ``capswim.run.run`` with ``make_problem`` (the factory of the problem
    the run drives, see :func:`capswim.run.run`; None: the stepper's). On a
    Dask cluster both must be picklable (module-level functions).
    """
    limit_threads(threads)
    quiet_worker()
    case_dir = Path(case_dir)
    done = _finished(read_summary(case_dir), retry_failed)
    if done is not None:
        return record(done)
    runner = runner or _run_with(make_problem)
    resume = _resumable(case_dir)
    if resume and retry_failed and not (case_dir / io.CHECKPOINT_FILE).exists() and \
            (read_summary(case_dir) or {}).get("status") == "failed":
        io.remove_outputs(case_dir)          # --retry-failed without a checkpoint: from t = 0
    if resume and (case_dir / io.CHECKPOINT_FILE).exists():
        try:
            from ..resume import check_state_fields     # NaN or negative fields: unusable too

            check_state_fields(checkpoints.read_checkpoint(case_dir / io.CHECKPOINT_FILE).fields,
                               case_dir / io.CHECKPOINT_FILE)
        except checkpoints.CheckpointError as exc:
            if not retry_failed:
                return record(read_summary(case_dir), status="failed",
                              reason=f"unreadable checkpoint {str(exc.path)!r} ({exc.why}); "
                                     f"re-run the sweep with --retry-failed to restart this "
                                     f"case from t = 0")
            io.remove_outputs(case_dir)                 # --retry-failed: from the beginning
    try:
        result = runner(config, case_dir, resume=resume, progress=False)
    except Exception as exc:  # noqa: BLE001 - every failure is a result here
        return record(read_summary(case_dir), status="failed",
                       reason=f"{type(exc).__name__}: {exc}")
    summary = getattr(result, "summary", None) or read_summary(case_dir)
    return record(summary)


def _resumable(case_dir: Path) -> bool:
    """Whether ``case_dir`` holds a run to resume (it has its ``config.toml``).

    A directory killed before its configuration was written holds nothing
    but empty folders: those are removed so that the run starts afresh.
    """
    if (case_dir / io.CONFIG_FILE).exists():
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


def cuda_gpus(configs) -> list[str] | None:
    """The GPUs to share out among local workers when any of ``configs`` uses the CUDA backend.

    ``None`` when none does (or no GPU is visible): then the local cluster is
    the CPU one (:mod:`capswim.studies.gpus`, docs/cluster.md).
    """
    if not any(c.numerics.backend == "cuda" for c in configs):
        return None
    from .gpus import visible_gpus

    return visible_gpus() or None


@contextlib.contextmanager
def open_client(scheduler: str | None = None, *, workers: int | None = None,
                threads: int = 1, gpus=None, timeout: float = 10.0):
    """A ``dask.distributed.Client``: on ``scheduler`` (an address such as
    ``tcp://host:8786``, or a scheduler JSON file; :func:`connect`, waiting at
    most ``timeout`` seconds) if given, else on a ``LocalCluster`` of
    ``workers`` processes (default cpu_count // threads) with one Dask thread
    each and ``threads`` compute threads per process.
    ``gpus`` (``CUDA_VISIBLE_DEVICES`` entries, local clusters only): worker
    ``i`` sees only ``gpus[i % len(gpus)]``, and ``workers`` defaults to
    ``len(gpus)`` (:class:`capswim.studies.gpus.OneGpuPerWorker`).
    Closed (and the local cluster shut down) on exit.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = connect(scheduler, timeout=timeout)
        try:
            yield client
        finally:
            client.close()
        return
    if workers is None:
        workers = len(gpus) if gpus else max(1, (os.cpu_count() or 1) // threads)
    # One task per worker at a time (the default 1.1 lets a worker hold two),
    # so that a worker that dies takes no other case down with it. Without a
    # dashboard the scheduler still serves /health on 8787, or on a free port
    # with a warning when another cluster holds 8787: that warning is noise.
    with warnings.catch_warnings(), \
            dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=thread_environment(threads))
    with quiet_local_cluster(), cluster, Client(cluster) as client:
        from .threads import NumbaThreads

        client.register_plugin(NumbaThreads())
        if gpus:
            from .gpus import OneGpuPerWorker

            client.register_plugin(OneGpuPerWorker(gpus))
        yield client


def n_workers(client) -> int:
    """Number of workers (each one runs one case at a time) the client sees."""
    return max(1, len(client.nthreads()))


class RunPool:
    """Runs handed to a Dask client one at a time and collected as each finishes.

    :func:`run_cases` submits a whole batch; the eager critical search
    (:func:`capswim.studies.critical.eager_search`) submits a run whenever a
    worker is free. A run whose directory holds a finished run is not sent to
    the cluster: its record is ready at once, so runs reused together are
    collected together. The progress bar counts finished runs against ``total``
    (default: the runs submitted so far) and shows how many run and how far
    in simulated time. A task whose worker died (``KilledWorker`` after the
    scheduler's retries) or that fails to deserialise becomes a failed record.
    Use as a context manager (it closes the bar).
    """

    def __init__(self, client, *, progress: bool, desc: str, initial: int = 0,
                 total: int | None = None, threads: int = 1, runner=None,
                 retry_failed: bool = False, make_problem: Callable | None = None):
        from tqdm.auto import tqdm

        self._client = client
        self._options = dict(threads=threads, runner=runner, retry_failed=retry_failed,
                             make_problem=make_problem)
        self._futures: dict[Any, str] = {}
        self._ready: list[tuple[str, dict]] = []
        self._jobs: dict[str, tuple] = {}
        self._grow = total is None
        self._progress = progress
        self._interactive = stderr_is_terminal()
        self._simulated: dict[str, str] = {}
        self._read_at = self._drawn_at = -math.inf
        self.failed = 0
        self._bar = tqdm(total=initial if total is None else total, initial=initial, desc=desc,
                         unit="run", disable=not progress, dynamic_ncols=True, file=sys.stderr,
                         mininterval=0.1 if self._interactive else LOG_REDRAW_EVERY)

    def __enter__(self) -> "RunPool":
        return self

    def __exit__(self, *exc) -> None:
        self._bar.close()
        if self._futures:                       # a search stopped early: release its runs
            with contextlib.suppress(Exception):
                self._client.cancel(list(self._futures), force=True)

    @property
    def pending(self) -> int:
        """Runs submitted and not yet collected."""
        return len(self._futures) + len(self._ready)

    def submit(self, name: str, config: Any, case_dir: Path) -> None:
        """Start (or resume) the run of ``config`` in ``case_dir`` on the cluster."""
        self._jobs[name] = (config, case_dir)
        if self._grow:
            self._bar.total += 1
            self._bar.refresh()
        done = _finished(read_summary(case_dir), self._options["retry_failed"])
        if done is not None:
            self._ready.append((name, record(done)))
            return
        fut = self._client.submit(run_case, config, str(case_dir), **self._options, pure=False,
                                  key=("capswim", name, uuid.uuid4().hex))
        self._futures[fut] = name

    def next_done(self) -> list[tuple[str, dict]]:
        """Block until a submitted run finishes; ``(name, record)`` of every run that has
        (ValueError when none is pending)."""
        from distributed import TimeoutError as DaskTimeoutError, wait

        if self._ready:
            finished, self._ready = self._ready, []
            self.failed += sum(rec.get("status") != "completed" for _, rec in finished)
            self._bar.update(len(finished))
            self._redraw(True)
            return finished
        if not self._futures:
            raise ValueError("no run is pending")
        # a finished run ends the wait at once; the timeout only paces the bar's redraws
        timeout = 2.0 if self._interactive else LOG_REDRAW_EVERY / 3
        while True:
            try:
                done, _ = wait(list(self._futures), timeout=timeout, return_when="FIRST_COMPLETED")
            except DaskTimeoutError:
                done = set()
            finished = []
            for fut in done:
                name = self._futures.pop(fut)
                try:
                    rec = fut.result()
                except Exception as exc:  # noqa: BLE001 - a dead worker is a result
                    rec = record(read_summary(self._jobs[name][1]), status="failed",
                                 reason=f"{type(exc).__name__}: {exc}")
                self.failed += rec.get("status") != "completed"
                self._bar.update(1)
                finished.append((name, rec))
            self._redraw(bool(done))
            if finished:
                return finished

    def _redraw(self, finished: bool) -> None:
        """Redraw the bar when it is due (its figures cost the scheduler two requests and a
        read of every pending run's time series, so only then)."""
        now = time.monotonic()
        if not (self._progress and redraw_due(self._interactive, finished, now - self._drawn_at)):
            return
        running = count_running(self._client, {f.key for f in self._futures})
        if finished:
            self._read_at = -math.inf             # the pending runs changed: read them again
        if now - self._read_at >= PROGRESS_READ_EVERY:
            self._simulated = simulated_progress(
                {name: self._jobs[name] for name in self._futures.values()})
            self._read_at = now
        self._bar.set_postfix(running=running, failed=self.failed, **self._simulated,
                              refresh=True)
        self._drawn_at = now


def run_cases(client, jobs: Mapping[str, tuple], *, on_done: Callable[[str, dict], None],
              progress: bool, desc: str, initial: int = 0, total: int | None = None,
              threads: int = 1, runner=None, retry_failed: bool = False,
              make_problem: Callable | None = None) -> dict[str, dict]:
    """Submit ``jobs`` (name -> (config, case_dir)) and collect their records.

    A task whose worker died or that fails to deserialise becomes a failed
    record (:class:`RunPool`); ``on_done`` is called on the client as each
    job finishes.
    """
    records: dict[str, dict] = {}
    with RunPool(client, progress=progress, desc=desc, initial=initial,
                 total=total if total is not None else len(jobs), threads=threads,
                 runner=runner, retry_failed=retry_failed, make_problem=make_problem) as pool:
        for name, (config, case_dir) in jobs.items():
            pool.submit(name, config, case_dir)
        while pool.pending:
            for name, rec in pool.next_done():
                records[name] = rec
                on_done(name, rec)
    return records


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


def check_reusable(case: Case, case_dir: Path) -> None:
    """Refuse a case directory that holds a run of another configuration."""
    path = case_dir / io.CONFIG_FILE
    if not path.exists():
        return
    from ..config import config_to_dict, load_config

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


def run_sweep(plan: SweepPlan, out_dir: Path | str, *, client=None, scheduler: str | None = None,
              workers: int | None = None, threads: int = 1, progress: bool = True,
              retry_failed: bool = False, runner: Callable | None = None,
              make_problem: Callable | None = None,
              scheduler_timeout: float = 10.0) -> SweepResult:
    """Run every case of ``plan`` under ``out_dir/cases/<name>`` on Dask.

    client: an existing ``distributed.Client``; else one is opened with
    :func:`open_client` (``scheduler``, ``workers``, ``threads``). Finished
    cases are read, not recomputed; the others run (or resume) in parallel.
    ``results.csv`` is rewritten atomically as each case finishes. Failed
    cases are recorded with their reason and never stop the others.
    ``make_problem``: the factory of the problem each run drives (see
    :func:`capswim.run.run`; None: the stepper's); ``runner`` replaces
    ``capswim.run.run`` itself (see :func:`run_case`).
    """
    check_cluster_options(client=client, scheduler=scheduler, workers=workers, threads=threads)
    out_dir = Path(out_dir).resolve()        # workers on other hosts get absolute paths
    check_sweep_directory(plan, out_dir)
    for case in plan.cases:
        check_reusable(case, out_dir / io.CASES_DIR / case.name)
        check_summary(out_dir / io.CASES_DIR / case.name)
    check_sweep_work(plan)
    with contextlib.ExitStack() as stack:
        if client is None and scheduler is not None:     # a bad address: nothing written
            client = stack.enter_context(open_client(scheduler, timeout=scheduler_timeout))
            check_remote_threads(client, threads, scheduler)
        out_dir.mkdir(parents=True, exist_ok=True)
        stack.enter_context(locks.hold(out_dir, "sweep directory"))   # one sweep writes here
        check_sweep_directory(plan, out_dir)             # again, now that it is ours
        write_plan(plan, out_dir)
        records: dict[str, dict] = {}
        jobs = {}
        for case in plan.cases:
            case_dir = out_dir / io.CASES_DIR / case.name
            summary = read_summary(case_dir)
            if summary is None and (case_dir / io.SUMMARY_FILE).exists():
                _log.warning("case %s: its %s cannot be read; the case is run again (resumed "
                             "from its checkpoint)", case.name, io.SUMMARY_FILE)
            done = _finished(summary, retry_failed)
            if done is not None:
                records[case.name] = record(done)
            else:
                jobs[case.name] = (case.config, case_dir)
        reused = len(records)

        def case_done(name, rec):
            records[name] = rec
            write_results(plan, out_dir, records)

        write_results(plan, out_dir, records)
        if jobs:
            if client is None:
                gpus = cuda_gpus(c for c, _ in jobs.values())
                client = stack.enter_context(open_client(workers=workers, threads=threads,
                                                         gpus=gpus))
            run_cases(client, jobs, on_done=case_done, progress=progress, desc="sweep",
                      initial=reused, total=len(plan.cases), threads=threads,
                      runner=runner, retry_failed=retry_failed, make_problem=make_problem)
    return SweepResult(out_dir=out_dir, records=dict(records), reused=reused)


def check_sweep_directory(plan: SweepPlan, out_dir: Path) -> None:
    """Refuse to write a sweep into a run directory, another sweep's directory or a
    folder of other files; the same sweep (equal ``sweep.toml``) continues there."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise SweepError(f"sweep directory {str(out_dir)!r} exists and is not a directory; "
                         f"choose another --out")
    stored = out_dir / io.SWEEP_FILE
    if stored.is_file():
        try:
            old = tomllib.loads(stored.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise SweepError(f"{str(stored)!r} cannot be read ({type(exc).__name__}); "
                             f"choose another --out") from None
        new = tomllib.loads(tomli_w.dumps(dict(plan.effective)))
        if old != new:
            raise SweepError(f"{str(out_dir)!r} holds another sweep (its {io.SWEEP_FILE} "
                             f"differs: another configuration of the cases); re-run that "
                             f"sweep there, or choose another --out")
        return
    if (out_dir / io.CONFIG_FILE).exists() or (out_dir / io.CHECKPOINT_FILE).exists():
        raise SweepError(f"{str(out_dir)!r} is a run directory, not a sweep directory; "
                         f"choose another --out")
    leftovers = {p.name for p in out_dir.iterdir()} - {io.CASES_DIR, f".{io.SWEEP_FILE}.tmp",
                                                       io.LOCK_FILE}
    if leftovers or any((out_dir / io.CASES_DIR).glob("*")):
        raise SweepError(f"{str(out_dir)!r} exists and holds other files "
                         f"({', '.join(sorted(leftovers)[:3]) or io.CASES_DIR}), not a sweep; "
                         f"choose another --out")


# ---------------------------------------------------------------------------

"""The run pool: one run per case, handed to a Dask client and collected as each finishes.

Every case is handed to ``capswim.run.run`` inside a Dask worker process
(:func:`run_case`, the task) and keeps its run directory, so an interrupted
study resumes where it stopped. A case is *finished* when its
``summary.json`` says ``status = "completed"`` (or ``"failed"``: a numerical
failure is a result, re-run with ``retry_failed``); anything else is resumed
from its checkpoint. :class:`RunPool` submits runs one at a time (the eager
critical search) or a batch (:func:`run_cases`, a sweep) and collects them as
they finish.

Threads: each case runs with ``threads`` threads (1 by default), set in the
local workers' environment as they are spawned
(:func:`capswim.studies.cluster.thread_environment`) and through
``numba.set_num_threads`` inside every task (thread-local; it also bounds the
threads on an external Dask cluster, :func:`limit_threads`). No task writes
``os.environ``.
"""

from __future__ import annotations

import contextlib
import functools
import math
import sys
import time
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .. import checkpoints, io
from ..timing import LOG_REDRAW_EVERY, stderr_is_terminal
from .progress import PROGRESS_READ_EVERY, count_running, redraw_due, simulated_progress
from .results import read_summary, record
from .shutdown import quiet_worker

__all__ = ["run_case", "limit_threads", "finished", "RunPool", "run_cases", "STOP_GRACE_SECONDS"]

#: After Ctrl-C or an early stop, how long (s) a study waits for its runs to stop at a
#: checkpoint of their own.
STOP_GRACE_SECONDS = 10.0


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
    done = finished(read_summary(case_dir), retry_failed)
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


def _clear_stop(case_dir: Path) -> None:
    """Remove a stop request (:data:`capswim.io.STOP_FILE`) from ``case_dir``, if it holds one
    (a folder of that name is no request, and is left)."""
    path = case_dir / io.STOP_FILE
    if path.is_file():
        path.unlink(missing_ok=True)


def finished(summary: Mapping | None, retry_failed: bool) -> Mapping | None:
    if summary is None:
        return None
    status = summary.get("status")
    if status == "completed" or (status == "failed" and not retry_failed):
        return summary
    return None


class RunPool:
    """Runs handed to a Dask client one at a time and collected as each finishes.

    :func:`run_cases` submits a whole batch; the eager critical search
    (:func:`capswim.studies.search.eager_search`) submits a run whenever a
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
        self._stops: set[str] = set()           # asked to stop, not yet told (queued runs)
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

    def __exit__(self, exc_type, *exc) -> None:
        self._bar.close()
        if self._futures:          # Ctrl-C, or a search stopped early: release its runs
            if exc_type is not None:
                self._stop_running()
            with contextlib.suppress(Exception):
                self._client.cancel(list(self._futures), force=True)

    def _stop_running(self) -> None:
        """Ask every begun run to stop, so that each checkpoints the step it has reached
        (on an external cluster too, where a cancelled run would go on), and wait up to
        ``STOP_GRACE_SECONDS`` for them (a second Ctrl-C ends the wait); the runs still
        queued are cancelled."""
        from distributed import wait

        begun = [fut for fut, name in self._futures.items()
                 if (Path(self._jobs[name][1]) / io.CONFIG_FILE).exists()]
        self._stops.update(self._futures[fut] for fut in begun)
        self._send_stops()
        with contextlib.suppress(Exception, KeyboardInterrupt):
            wait(begun, timeout=STOP_GRACE_SECONDS)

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
        done = finished(read_summary(case_dir), self._options["retry_failed"])
        if done is not None:
            self._ready.append((name, record(done)))
            return
        _clear_stop(Path(case_dir))                     # an old request: not this search's
        fut = self._client.submit(run_case, config, str(case_dir), **self._options, pure=False,
                                  key=("capswim", name, uuid.uuid4().hex))
        self._futures[fut] = name

    def stop(self, name: str) -> None:
        """Ask the run ``name`` to stop (:data:`capswim.io.STOP_FILE` in its directory): it
        checkpoints within about a second and a step and is collected with ``status =
        "stopped"``; one that finishes first is collected as it ends. A run still queued
        has no directory to hold the file (a file there would make it refuse to start): it
        gets the file once it has written its ``config.toml`` (:meth:`next_done` looks
        every second meanwhile)."""
        if name in self._futures.values():
            self._stops.add(name)
            self._send_stops()

    def _send_stops(self) -> None:
        """Write the STOP file of each run asked to stop that has begun its directory."""
        for name in list(self._stops):
            case_dir = Path(self._jobs[name][1])
            if name not in self._futures.values():
                self._stops.discard(name)                 # collected meanwhile
            elif (case_dir / io.CONFIG_FILE).exists():
                with contextlib.suppress(OSError):        # a run that has just ended
                    (case_dir / io.STOP_FILE).touch()
                self._stops.discard(name)

    def next_done(self) -> list[tuple[str, dict]]:
        """Block until a submitted run finishes; ``(name, record)`` of every run that has
        (ValueError when none is pending)."""
        from distributed import TimeoutError as DaskTimeoutError, wait

        if self._ready:
            finished, self._ready = self._ready, []
            self.failed += sum(rec.get("status") not in ("completed", "stopped")
                               for _, rec in finished)
            self._bar.update(len(finished))
            self._redraw(True)
            return finished
        if not self._futures:
            raise ValueError("no run is pending")
        # a finished run ends the wait at once; the timeout only paces the bar's redraws
        timeout = 2.0 if self._interactive else LOG_REDRAW_EVERY / 3
        while True:
            self._send_stops()
            try:
                done, _ = wait(list(self._futures), timeout=min(timeout, 1.0) if self._stops
                               else timeout, return_when="FIRST_COMPLETED")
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
                _clear_stop(Path(self._jobs[name][1]))  # came too late for a run that ended
                self.failed += rec.get("status") not in ("completed", "stopped")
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

"""A sweep: every case of a plan run in its own directory under ``DIR/cases/<name>``.

:func:`run_sweep` checks the sweep directory and every case's before anything
is started (:func:`check_sweep_directory`, :func:`check_reusable`, the
cluster options and the work bound), holds the directory's lock, writes
``sweep.toml`` and ``cases.csv``, reads the finished cases, runs the others
on the pool (:func:`capswim.studies.pool.run_cases`) and rewrites
``results.csv`` as each finishes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import tomli_w

from .. import io, locks
from .. import tomlfile
from ..errors import SweepError
from .checks import check_cluster_options, check_remote_threads, check_sweep_work
from .cluster import cuda_gpus, open_client
from .plan import Case, SweepPlan
from .pool import finished, run_cases
from .results import check_summary, read_summary, record, write_plan, write_results

__all__ = ["SweepResult", "check_reusable", "check_sweep_directory", "run_sweep"]

_log = logging.getLogger("capswim.studies")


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

    @property
    def n_stopped(self) -> int:
        """Cases stopped on request (a file STOP in their folder); the same sweep resumes them."""
        return sum(r.get("status") == "stopped" for r in self.records.values())


def check_reusable(case: Case, case_dir: Path) -> None:
    """Refuse a case directory that holds a run of another configuration."""
    path = case_dir / io.CONFIG_FILE
    if not path.exists():
        return
    from ..config import config_to_dict, load_config

    try:
        old = config_to_dict(load_config(path))
    except ValueError as exc:
        raise SweepError(f"{case_dir}: unreadable {io.CONFIG_FILE} ({exc}); "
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
            done = finished(summary, retry_failed)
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
        old = tomlfile.read_toml(stored, repr(str(stored)), error=SweepError,
                                 advice="choose another --out")
        new = tomlfile.loads(tomli_w.dumps(dict(plan.effective)))
        if old != new:
            raise SweepError(f"{str(out_dir)!r} holds another sweep (its {io.SWEEP_FILE} "
                             f"differs: another configuration of the cases); re-run that "
                             f"sweep there, or choose another --out")
        return
    if (out_dir / io.CONFIG_FILE).exists() or (out_dir / io.CHECKPOINT_FILE).exists():
        raise SweepError(f"{str(out_dir)!r} is a run directory, not a sweep directory; "
                         f"choose another --out")
    leftovers = {p.name for p in out_dir.iterdir()} - {io.CASES_DIR, io.tmp_name(Path(io.SWEEP_FILE)).name,
                                                       io.LOCK_FILE}
    if leftovers or any((out_dir / io.CASES_DIR).glob("*")):
        raise SweepError(f"{str(out_dir)!r} exists and holds other files "
                         f"({', '.join(sorted(leftovers)[:3]) or io.CASES_DIR}), not a sweep; "
                         f"choose another --out")

"""What a study checks before it starts: cluster options against the cores, the work bound.

:func:`check_cluster_options` (``--threads``, ``--workers``, ``--scheduler``) and
:func:`check_sweep_work` run before anything is written or started;
:func:`check_remote_threads` once an external scheduler answers. Each raises a
bad-input error (exit status 2) whose one line says what is allowed.
"""

from __future__ import annotations

from ..errors import SweepError
from .plan import SweepPlan

__all__ = ["check_cluster_options", "check_remote_threads", "check_sweep_work"]


def check_cluster_options(*, client, scheduler: str | None, workers: int | None,
                          threads: int) -> None:
    """Refuse up front (ConfigError, SweepError) cluster options that cannot be honoured:
    on a local cluster more ``threads`` per run or ``workers`` (times ``threads``) than
    this machine's cores (:func:`capswim.work.check_threads`); ``workers`` with an
    external ``scheduler`` (whose workers are its own: the option would be ignored)."""
    from ..work import check_threads

    if not (isinstance(threads, int) and threads >= 1):
        raise SweepError(f"--threads = {threads!r} is not allowed: expected an integer >= 1")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise SweepError(f"--workers = {workers!r} is not allowed: expected an integer >= 1")
    if scheduler is not None and workers is not None:
        raise SweepError(f"--workers = {workers} is not allowed with --scheduler: it sizes the "
                         f"local cluster, and the scheduler's workers are its own (start as many "
                         f"as you need there)")
    if client is None and scheduler is None:
        check_threads(threads, workers)


def check_remote_threads(client, threads: int, scheduler: str) -> None:
    """ConfigError when ``threads`` per run is more than the cores of the smallest worker
    of an external cluster (every run there would fail as it sets its threads)."""
    from ..work import check_threads, cores

    try:
        counts = client.run(cores)
    except Exception:  # noqa: BLE001 - a cluster that cannot tell: the runs will say
        return
    if counts:
        check_threads(threads, available=min(counts.values()),
                      where=f"the smallest worker of the Dask scheduler at {scheduler}")


def check_sweep_work(plan: SweepPlan) -> None:
    """ConfigError before anything runs when the work bound (:func:`capswim.work.check_work`,
    which each run applies) refuses cases of the sweep, naming them (the first three)."""
    from ..config import ConfigError
    from ..work import check_work

    refused = {}
    for case in plan.cases:
        try:
            check_work(case.config)
        except ConfigError as exc:
            refused.setdefault(str(exc), []).append(case.name)
    if refused:
        n = sum(len(v) for v in refused.values())
        every = "every case" if n == len(plan.cases) else f"{n} of its {len(plan.cases)} cases"
        lines = [f"case {', '.join(names[:3])}{' ...' if len(names) > 3 else ''}: {msg}"
                 for msg, names in refused.items()]
        raise ConfigError(f"the work bound refuses {every} of the sweep, no case was run: "
                          + "; ".join(lines[:3]))

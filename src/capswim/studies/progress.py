"""The progress bar of sweeps and critical searches: what it shows, and how often it redraws.

Helpers of :class:`capswim.studies.pool.RunPool`: how many of a study's
runs are running now, how far the pending ones are in simulated time (read
from their ``timeseries.csv``), and when to redraw into a log file.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..timing import LOG_REDRAW_EVERY
from .results import simulated_time

__all__ = ["PROGRESS_READ_EVERY", "redraw_due", "simulated_progress", "count_running"]


def redraw_due(interactive: bool, finished: bool, since: float) -> bool:
    """Whether the progress bar redraws now: always on a terminal; into a log file when a
    run has just finished or :data:`LOG_REDRAW_EVERY` seconds after the last redraw
    (``since``, seconds)."""
    return interactive or finished or since >= LOG_REDRAW_EVERY


#: Seconds between two readings of the pending runs' simulated time by the progress bar.
PROGRESS_READ_EVERY = 20.0


def simulated_progress(jobs: Mapping[str, tuple]) -> dict[str, str]:
    """The progress bar's simulated time of pending ``jobs`` (name -> (config, case_dir)):
    ``{"t": "34.2/150"}`` for one run (the time of its last row against ``run.t_end``),
    ``{"simulated": "23%"}`` for several (their rows' times over their ``t_end``), ``{}``
    before any has a row. A long run (hours per unit of time in a head-on contact) shows
    where it is."""
    done = span = 0.0
    seen = False
    for config, case_dir in jobs.values():
        t, t_end = simulated_time(case_dir), float(config.run.t_end)
        seen |= t is not None
        done, span = done + min(max(t or 0.0, 0.0), t_end), span + t_end
    if not seen or span <= 0:
        return {}
    if len(jobs) == 1:
        return {"t": f"{done:.4g}/{span:.4g}"}
    return {"simulated": f"{100.0 * done / span:.0f}%"}


def count_running(client, keys: set) -> int:
    """How many of ``keys`` are running now: per worker, its tasks among ``keys``, at most its
    thread count (the scheduler hands a worker a little more than it can run, queued there)."""
    try:
        processing = client.processing()
        nthreads = client.nthreads()
    except Exception:  # noqa: BLE001 - only a progress figure
        return 0
    return sum(min(sum(1 for k in ks if k in keys), nthreads.get(addr, 1))
               for addr, ks in processing.items())

"""Wall-clock accounting of one computation, by named part.

A :class:`Clock` is made by the caller of one computation (a velocity
evaluation, a time step), handed down to the functions that do the work and
read back as a frozen mapping; nothing is shared between computations and
nothing lives at module level. The run loop sums the mappings.
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from types import MappingProxyType
from typing import Iterator, Mapping

__all__ = ["Clock", "add_timings", "LOG_REDRAW_EVERY", "stderr_is_terminal"]


class Clock:
    """Wall seconds per part of one computation: ``with clock.part("far_field"): ...``."""

    def __init__(self) -> None:
        self._seconds: dict[str, float] = {}

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        """Add the wall time of the ``with`` block to ``name``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._seconds[name] = self._seconds.get(name, 0.0) + time.perf_counter() - t0

    def totals(self) -> Mapping[str, float]:
        """A read-only copy of the seconds so far, per part."""
        return MappingProxyType(dict(self._seconds))


def add_timings(total: Mapping[str, float], more: Mapping[str, float]) -> dict[str, float]:
    """``total + more`` part by part (a new dict; parts missing on one side count 0)."""
    out = dict(total)
    for k, v in more.items():
        out[k] = out.get(k, 0.0) + float(v)
    return out


#: Seconds between two redraws of a progress bar when stderr is not a terminal (a batch
#: job's log file, where every redraw is a new line): the run's bar and the sweep's.
LOG_REDRAW_EVERY = 30.0


def stderr_is_terminal() -> bool:
    """Whether stderr, where the progress bars draw, is a terminal (not a log file)."""
    return bool(getattr(sys.stderr, "isatty", lambda: False)())

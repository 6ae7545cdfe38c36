"""What a study stopped with runs in flight prints: capswim's line, not Dask's shutdown noise.

When a sweep is interrupted (Ctrl-C) or a critical search stops early (a bad
bracket, a failed run), capswim cancels the runs still going and closes its
local cluster. Those runs resume from their last checkpoints the next time
the same command runs (docs/studies.md). A run's thread cannot be
interrupted, so closing a worker that holds one makes three kinds of
expected messages, which came before capswim's own line and read like
failures:

- each worker logs ``Async instruction for <Task cancelled
  name="execute(('capswim', ...))" ...> ended with CancelledError``
  (logger ``distributed.worker.state_machine``);
- each nanny of the local cluster logs ``Worker process still alive after
  4.0 seconds, killing`` (``distributed.nanny``);
- Python's resource tracker warns of ``leaked semaphore objects`` at exit:
  the multiprocessing write lock that tqdm creates for its first bar, here
  the run's disabled progress bar, in a worker process that is then killed.

:func:`quiet_worker` (the first act of every capswim task) drops the first
kind for capswim's own tasks only and gives tqdm a thread lock in the
worker; :func:`quiet_local_cluster` drops the second while capswim's own
local cluster is open and closing. Every other message, the workers' memory
warnings included, still reaches the terminal.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator

__all__ = ["quiet_worker", "quiet_local_cluster"]

#: Loggers and the messages dropped from them (substrings that must all occur).
WORKER_LOGGER = "distributed.worker.state_machine"
WORKER_MESSAGE = ("ended with CancelledError", "('capswim', ")
NANNY_LOGGER = "distributed.nanny"
NANNY_MESSAGE = ("Worker process still alive after", "killing")


class DropMessages(logging.Filter):
    """Drops the records whose message contains every one of ``parts``."""

    def __init__(self, parts: tuple[str, ...]):
        super().__init__()
        self.parts = parts

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not all(part in message for part in self.parts)


_worker_quiet = threading.Lock()
_worker_filter: DropMessages | None = None


def quiet_worker() -> None:
    """In a worker process: drop the cancellation warnings of capswim's tasks and give tqdm a
    thread lock (no multiprocessing semaphore to leak). Idempotent."""
    global _worker_filter
    with _worker_quiet:
        if _worker_filter is not None:
            return
        from tqdm import tqdm
        from tqdm.auto import tqdm as auto_tqdm         # the run's bar: a subclass, which
                                                        # keeps a lock of its own once it has one
        lock = threading.RLock()
        for cls in (tqdm, auto_tqdm):
            cls.set_lock(lock)
        _worker_filter = DropMessages(WORKER_MESSAGE)
        logging.getLogger(WORKER_LOGGER).addFilter(_worker_filter)


@contextlib.contextmanager
def quiet_local_cluster() -> Iterator[None]:
    """While open: the local cluster's nannies do not log that they kill a busy worker."""
    log = logging.getLogger(NANNY_LOGGER)
    drop = DropMessages(NANNY_MESSAGE)
    log.addFilter(drop)
    try:
        yield
    finally:
        log.removeFilter(drop)

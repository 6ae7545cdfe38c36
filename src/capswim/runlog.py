"""The log of one run: its own logger writing ``run.log``, and Python warnings routed to it.

No logger is registered and no handler of another logger changes, so runs in
several threads of one process keep their logs apart (:mod:`capswim.run`);
the warnings are recorded in the run's own scope (:func:`warnings_to`).
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path
from typing import Iterator

from . import io

__all__ = ["LOGGER_NAME", "run_logger", "warnings_to"]

#: Name of the logger that every run's records are passed on to.
LOGGER_NAME = "capswim.run"


@contextlib.contextmanager
def run_logger(out: Path) -> Iterator[logging.Logger]:
    """A logger of this run alone: INFO and above to ``run.log`` in ``out``.

    It is not registered with :mod:`logging` (no global logger is created,
    and no level or handler of another logger changes); its records also go
    to the handlers of the :data:`LOGGER_NAME` logger and its parents.
    """
    log = logging.Logger(LOGGER_NAME, logging.INFO)
    log.parent = logging.getLogger(LOGGER_NAME)
    handler = logging.FileHandler(out / io.LOG_FILE, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    try:
        yield log
    finally:
        log.removeHandler(handler)
        handler.close()


@contextlib.contextmanager
def warnings_to(log: logging.Logger, level: int = logging.INFO) -> Iterator[None]:
    """Python warnings raised in this scope (NumPy's RuntimeWarning of a
    failing step, ...) go to ``log`` at ``level``, not to stderr, so that an
    exit 3 prints its one-line reason alone.

    The warnings are recorded by :func:`warnings.catch_warnings` (each
    location once, the ``"default"`` action) and written to ``log`` when the
    scope ends, however it ends; ``warnings.showwarning`` is not replaced and
    the filters are restored on exit. Like every use of the ``warnings``
    machinery it is not thread-safe: a warning raised in another thread of
    the process while this scope is open is recorded here too.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            yield
        finally:
            for w in caught:
                log.log(level, "%s: %s (%s:%s)", w.category.__name__, w.message, w.filename,
                        w.lineno)

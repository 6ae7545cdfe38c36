"""The log of one run: its own logger writing ``run.log``, and Python warnings routed to it.

Nothing global is set or changed, so runs in several threads of one process
keep their logs apart (:mod:`capswim.run`).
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
def warnings_to(log: logging.Logger) -> Iterator[None]:
    """Python warnings raised during the run (NumPy's RuntimeWarning of a
    failing step, ...) go to the run's ``run.log``, not to stderr, so that an
    exit 3 prints its one-line reason alone."""
    def show(message, category, filename, lineno, file=None, line=None):
        log.info("%s: %s (%s:%s)", category.__name__, message, filename, lineno)

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        yield

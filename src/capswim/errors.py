"""The errors of the command line and the studies that mean bad input or an unknown outcome.

They live here, below every module that raises or catches them, so that
:mod:`capswim.cli` and :mod:`capswim.studies` import them without importing
each other. The other bad-input errors stay with their concept:
``capswim.config.ConfigError`` and ``capswim.io.RunDirectoryError``.
"""

from __future__ import annotations

__all__ = ["CliError", "SweepError", "BracketError", "CriticalRunFailed"]


class CliError(ValueError):
    """Bad command-line input found by a handler (exit status 2)."""


class SweepError(ValueError):
    """A sweep file or sweep directory that cannot be used; the message says why."""


class BracketError(ValueError):
    """The end points of a critical search do not bracket the threshold."""


class CriticalRunFailed(RuntimeError):
    """A run of the critical search failed numerically, so its state is unknown."""

"""Parameter studies at scale: sweeps and the critical capillary number, on Dask.

- :mod:`~capswim.studies.plan`: the sweep file and its plan (values, case
  names, every case's configuration built before any run);
- :mod:`~capswim.studies.sweep`: a sweep, every case in its own run directory,
  resumable (:func:`run_sweep`);
- :mod:`~capswim.studies.pool`: the run pool, one run per case on Dask,
  collected as each finishes (:func:`run_case`, :class:`RunPool`);
- :mod:`~capswim.studies.cluster`: the cluster connection, a local cluster or
  an external scheduler (:func:`open_client`);
- :mod:`~capswim.studies.progress`: the progress bar's figures and cadence;
- :mod:`~capswim.studies.search`: the search for a threshold alone, eager
  bisection or k-section (:func:`eager_search`, :func:`critical_search`);
- :mod:`~capswim.studies.critical`: a search's runs on Dask, its folder and
  ``critical.json`` (:func:`find_critical`);
- :mod:`~capswim.studies.gpus`: one GPU per local worker for cases on the
  CUDA backend;
- :mod:`~capswim.studies.results`: the sweep directory's tables
  (``cases.csv``, ``results.csv``, :data:`RESULT_COLUMNS`).

The command line (``capswim sweep``, ``capswim critical``) is in :mod:`capswim.cli`.
"""

from ..errors import BracketError, CriticalRunFailed, SweepError
from .critical import find_critical
from .search import CriticalResult, critical_search, eager_search
from .cluster import n_workers, open_client, thread_environment
from .pool import run_case
from .sweep import SweepResult, run_sweep
from .plan import (Case, SweepPlan, case_names, expand_values, format_value, load_sweep,
                   parse_set, parse_sweep)
from .results import RESULT_COLUMNS, read_results, read_summary, write_plan

__all__ = [
    "SweepError", "BracketError", "CriticalRunFailed",
    "Case", "SweepPlan", "SweepResult", "CriticalResult", "RESULT_COLUMNS",
    "expand_values", "format_value", "case_names", "parse_set", "parse_sweep", "load_sweep",
    "read_summary", "read_results", "write_plan",
    "run_case", "open_client", "n_workers", "thread_environment", "run_sweep",
    "critical_search", "eager_search", "find_critical",
]

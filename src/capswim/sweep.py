"""Compatibility module: sweeps and the critical search now live in :mod:`capswim.studies`
(plan, execution, critical, results) and their commands in :mod:`capswim.cli`.
Every public name is re-exported here."""

from .cli import add_critical_parser, add_sweep_parser
from .studies import (RESULT_COLUMNS, BracketError, Case, CriticalResult, CriticalRunFailed,
                      SweepError, SweepPlan, SweepResult, case_names, critical_search,
                      expand_values, find_critical, format_value, load_sweep, open_client,
                      parse_sweep, read_results, read_summary, run_case, run_sweep)

__all__ = [
    "SweepError", "BracketError", "CriticalRunFailed", "Case", "SweepPlan", "SweepResult",
    "CriticalResult", "RESULT_COLUMNS", "expand_values", "format_value", "case_names",
    "parse_sweep", "load_sweep", "read_summary", "read_results", "run_case", "open_client",
    "run_sweep", "critical_search", "find_critical", "add_sweep_parser", "add_critical_parser",
]

"""The sweep directory's tables: the plan (``cases.csv``) and the results (``results.csv``).

A sweep directory::

    DIR/sweep.toml     the effective sweep (the file, with --preset/--set applied)
    DIR/cases.csv      the plan: name and varied parameters of every case
    DIR/results.csv    one row per case (RESULT_COLUMNS), rewritten atomically
                       each time a case finishes; cases not run yet are "pending"
    DIR/cases/<name>/  the run directory of each case (see capswim.run)

A case's *record* is the row of ``results.csv`` after its name and varied
parameters, read from the case's ``summary.json``. Every file is written
through :func:`capswim.io.atomic_write_text`, so a reader never sees half a
table. The file names are :mod:`capswim.io`'s.
"""

from __future__ import annotations

import csv
import io as _text_io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w

from .. import io
from .plan import SweepPlan, format_value

__all__ = ["RESULT_COLUMNS", "read_summary", "check_summary", "read_results", "write_plan", "write_results",
           "drift_warnings", "simulated_time"]

#: Columns of results.csv after the name and the varied parameters.
RESULT_COLUMNS = ("state", "d_max", "t_rupture", "t_end", "steps", "min_gap",
                  "wall_seconds", "status", "reason", "volume_drift", "min_surface_gap")


def read_summary(run_dir: Path | str) -> dict | None:
    """The ``summary.json`` of a run directory, or None when there is none (yet), or it
    is unreadable or not a JSON object (:func:`check_summary` refuses that up front)."""
    doc = io.read_json_if_present(Path(run_dir) / io.SUMMARY_FILE)
    return doc if isinstance(doc, dict) else None


#: The fields of a summary.json that a study reads to decide what to do, and their types.
_SUMMARY_FIELDS = {"status": (str,), "state": (str,), "failure_reason": (str,)}


def check_summary(run_dir: Path | str) -> None:
    """SweepError naming the file and the field when a run's ``summary.json`` is valid
    JSON but not a capswim summary (not an object, or a field a study reads of another
    type); a missing or undecodable one is left alone (the run is resumed)."""
    from ..errors import SweepError

    path = Path(run_dir) / io.SUMMARY_FILE
    doc = io.read_json_if_present(path)
    if doc is None:
        return
    if not isinstance(doc, dict):
        raise SweepError(f"{str(path)!r} is not a capswim summary: a JSON "
                         f"{type(doc).__name__}, expected an object; delete it to run that "
                         f"case again (from its checkpoint)")
    for field, types in _SUMMARY_FIELDS.items():
        value = doc.get(field)
        if value is not None and not isinstance(value, types):
            raise SweepError(f"{str(path)!r}: field {field} = {value!r} is not a text; delete "
                             f"the file to run that case again (from its checkpoint)")


def simulated_time(run_dir: Path | str) -> float | None:
    """The time ``t`` (a_s/U0) of the last complete row of a run's ``timeseries.csv``, or None
    where it has no row yet; reads only the file's last kilobytes, so it is cheap for any run
    length and safe while the run appends (a line without its newline is not complete)."""
    path = Path(run_dir) / io.TIMESERIES_FILE
    try:
        with open(path, "rb") as fh:
            size = fh.seek(0, 2)
            fh.seek(max(0, size - 4096))
            lines = fh.read().split(b"\n")[:-1]        # the part after the last newline: partial
    except OSError:
        return None
    for line in reversed(lines[1:] if size > 4096 else lines):     # the first may be cut
        try:
            t = float(line.split(b",", 1)[0])
        except ValueError:                             # the header, or not a row
            continue
        if math.isfinite(t):
            return t
    return None


def record(summary: Mapping[str, Any] | None, *, status: str | None = None,
           reason: str | None = None) -> dict:
    """A case's row (RESULT_COLUMNS) from its summary; ``status``/``reason`` override it."""
    s = dict(summary or {})
    rec = {k: s.get(k) for k in RESULT_COLUMNS}
    rec["reason"] = reason if reason is not None else s.get("failure_reason")
    if status is not None:
        rec["status"] = status
    return rec


def drift_warnings(records: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """``"NAME: sentence"`` for each run (records by name) whose ``volume_drift``
    reaches :data:`capswim.diagnostics.VOLUME_DRIFT_WARNING`."""
    from ..diagnostics import VOLUME_DRIFT_WARNING
    from ..notes import drift_warning

    def number(v):
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    out = []
    for name, rec in records.items():
        change = number(rec.get("volume_drift"))
        if change is not None and abs(change) >= VOLUME_DRIFT_WARNING:
            out.append(f"{name}: {drift_warning(change, number(rec.get('t_end')))}")
    return out


def _csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    buf = _text_io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow(["" if row.get(c) is None else _csv_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _csv_cell(value: Any) -> str:
    if isinstance(value, (list, tuple, bool)):
        return format_value(value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_plan(plan: SweepPlan, out_dir: Path) -> None:
    """Write ``sweep.toml`` and ``cases.csv`` of a sweep directory."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / io.CASES_DIR).mkdir(exist_ok=True)
    # the source path is JSON-escaped: a file name with a newline cannot end the comment
    source = f" from {json.dumps(str(plan.source))}" if plan.source else ""
    head = f"# effective sweep{source}; re-run with: capswim sweep <this file> --out <this folder>\n"
    io.atomic_write_text(out_dir / io.SWEEP_FILE, head + tomli_w.dumps(dict(plan.effective)))
    rows = [{"name": c.name, **c.params} for c in plan.cases]
    io.atomic_write_text(out_dir / io.CASES_FILE, _csv_text(("name",) + plan.varied, rows))


def write_results(plan: SweepPlan, out_dir: Path, records: Mapping[str, Mapping]) -> None:
    """Rewrite ``results.csv``: one row per case of ``plan``, "pending" where no record is."""
    rows = [{"name": c.name, **c.params, **records.get(c.name, {"status": "pending"})}
            for c in plan.cases]
    io.atomic_write_text(out_dir / io.RESULTS_FILE,
                         _csv_text(("name",) + plan.varied + RESULT_COLUMNS, rows))


def read_results(sweep_dir: Path | str) -> list[dict]:
    """Rows of ``results.csv`` (or of ``cases.csv`` when no case has finished),
    numbers parsed back to int/float, empty cells to None."""
    sweep_dir = Path(sweep_dir)
    path = sweep_dir / io.RESULTS_FILE
    if not path.exists():
        path = sweep_dir / io.CASES_FILE
    with open(path, newline="") as fh:
        return [{k: _parse_cell(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _parse_cell(text: str) -> Any:
    if text == "":
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text

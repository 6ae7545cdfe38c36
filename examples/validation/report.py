"""The tables of docs/validation.md, from the data kept in the repository or from live runs.

    python examples/validation/report.py          (the kept data: examples/validation/results)
    python examples/validation/report.py OUT      (the campaigns' run folders, e.g. runs/validation)
    python examples/validation/report.py --site RUN_DIR      (the record keep.sh keeps: below)

Prints Markdown, one table per campaign of examples/validation/run.sh (the shear benchmark's
thresholds per level, Ca_0 per level and mode with the rupture time, smallest gap and rupture
site of the lowest rupture, the theta dependence, the rows of the sweeps, the sphere law's
first contacts and its integrators against the fixed reference step). Each table stands
between the markers ``<!-- report: NAME -->`` and ``<!-- /report -->`` that frame it in
docs/validation.md, where tests/test_validation_tables.py compares the two. A row whose runs
are not there is left out of its table and named below it; the docs keep such a row only
marked ``(no data kept)``.

The kept data (``examples/validation/results/<campaign>/``, written by ``results/keep.sh``):
a sweep's cases as ``<case>/``, a critical search as ``critical.json`` and ``runs/<run>/``,
each run with ``summary.json``, ``config.toml``, ``timeseries.csv.gz`` and, where its membrane
was damaged, ``damage_site.json``. A campaigns folder of live runs has a sweep's cases under
``cases/<case>/`` and the runs' snapshots; given one, the report adds the finished runs whose
damage grew again after staying flat and the runs in progress (where their rows and their
checkpoints are).

Where the rupture starts: the centroid of the most damaged element of the last snapshot, as
an angle seen from the capsule's centroid, from the squirmer's centre (coupled runs) or from
the vorticity axis z (shear); ``--site RUN_DIR`` prints it as the JSON that keep.sh keeps
(``{"angle_deg": ..., "from": "squirmer" or "z axis", "t": ...}``, nothing where the last
snapshot has no damage), since snapshots are not kept.
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
import io as _io
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from capswim import checkpoints, io
from capswim.errors import SweepError
from capswim.studies import load_sweep
from capswim.studies.results import simulated_time

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"                 # the kept data (no argument)
EXAMPLES = HERE.parent
SITE_FILE = "damage_site.json"             # the most damaged element, kept instead of snapshots
NO_DATA = "(no data kept)"                 # how docs/validation.md marks a row without data


def _summary(run_dir: Path) -> dict:
    s = io.read_json_if_present(run_dir / io.SUMMARY_FILE)
    return s if isinstance(s, dict) else {}          # missing, torn or not a table: none


def timeseries(run_dir: Path) -> np.ndarray | None:
    """A run's time series (``timeseries.csv`` or the kept ``timeseries.csv.gz``) as a
    structured array with one field per column, or None where it has neither (or no row)."""
    plain, packed = run_dir / io.TIMESERIES_FILE, run_dir / (io.TIMESERIES_FILE + ".gz")
    try:
        if plain.is_file():
            text = plain.read_text(encoding="utf-8")
        elif packed.is_file():
            text = gzip.decompress(packed.read_bytes()).decode("utf-8")
        else:
            return None
        data = np.genfromtxt(_io.StringIO(text), delimiter=",", names=True)
    except (OSError, ValueError, EOFError, gzip.BadGzipFile):
        return None
    return np.atleast_1d(data) if data.dtype.names else None


# ---------------------------------------------------------------------------
# where the membrane is most damaged
# ---------------------------------------------------------------------------

def site_record(run_dir: Path) -> dict | None:
    """The most damaged element of a run's last snapshot: ``{"angle_deg": degrees, "from":
    "squirmer" or "z axis", "t": the snapshot's time in a_s/U0}``, the angle seen from the
    capsule's centroid between the element's centroid and the squirmer's centre (coupled runs)
    or the z axis (a capsule alone, folded to 0-90 deg); None where the run has no snapshot or
    no damage. Raises ValueError for a snapshot that cannot be read."""
    try:
        records = io.list_snapshots(run_dir)
        if not records:
            return None
        snap = io.read_snapshot(records[-1].path)
    except (OSError, KeyError, ValueError) as exc:       # a torn or foreign snapshot file
        raise ValueError(f"unreadable snapshot in {run_dir}: {exc}") from None
    cap = snap.get("capsule")
    if cap is None or float(np.max(cap["cell_data"]["damage"])) <= 0.0:
        return None
    points, cells = np.asarray(cap["points"]), np.asarray(cap["cells"])
    site = points[cells[int(np.argmax(cap["cell_data"]["damage"]))]].mean(axis=0)
    r = site - points.mean(axis=0)
    if "squirmer" in snap:
        what = "squirmer"
        towards = np.asarray(snap["squirmer"]["points"]).mean(axis=0) - points.mean(axis=0)
    else:
        what, towards = "z axis", np.array([0.0, 0.0, 1.0])
    c = float((r @ towards) / (np.linalg.norm(r) * np.linalg.norm(towards)))
    if what == "z axis":
        c = abs(c)                   # the two ends of the vorticity axis are alike
    return {"angle_deg": math.degrees(math.acos(max(-1.0, min(1.0, c)))), "from": what,
            "t": records[-1].time}


def damage_site(run_dir: Path) -> str:
    """The column "most damaged element": "-" for a membrane without damage, else the angle
    from the kept ``damage_site.json`` or from the last snapshot, "no snapshot" where neither
    is there."""
    d_max = _summary(run_dir).get("d_max")
    if isinstance(d_max, (int, float)) and d_max <= 0.0:
        return "-"
    rec = io.read_json_if_present(run_dir / SITE_FILE)
    if not isinstance(rec, dict):
        try:
            if not io.list_snapshots(run_dir):
                return "no snapshot"
            rec = site_record(run_dir)
        except (OSError, ValueError):                # a torn or foreign snapshot file
            return "unreadable snapshot"
        if rec is None:
            return "-"
    return f"{rec['angle_deg']:.0f} deg from the {rec['from']}"


# ---------------------------------------------------------------------------
# formatting and the table blocks
# ---------------------------------------------------------------------------

def _fmt(v, spec=".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec) if isinstance(v, (int, float)) else str(v)


def _sci(v: float) -> str:
    """Two significant digits in the docs' exponent form: 3.5e-6."""
    mant, exp = f"{v:.1e}".split("e")
    return f"{mant}e{int(exp)}"


def _exp(v: float) -> str:
    """One significant digit in exponent form: 1e-3."""
    mant, exp = f"{v:.0e}".split("e")
    return f"{mant}e{int(exp)}"


def _count(n: int) -> str:
    """An integer with thin groups of three, as the docs write them: 48 001."""
    return f"{n:,}".replace(",", " ")


@dataclasses.dataclass
class Table:
    """One table: ``head`` the column names, ``rows`` the cells, ``missing`` the rows left
    out (no data), named below the table."""

    name: str
    title: str
    head: list[str]
    rows: list[list[str]]
    missing: list[str] = dataclasses.field(default_factory=list)
    note: str = ""

    def markdown(self) -> str:
        lines = [f"### {self.title}", "", f"<!-- report: {self.name} -->",
                 "| " + " | ".join(self.head) + " |", "|" + "---|" * len(self.head)]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        lines.append("<!-- /report -->")
        if self.note:
            lines += ["", self.note]
        if self.missing:
            lines += ["", "no data: " + "; ".join(self.missing)]
        return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# critical searches
# ---------------------------------------------------------------------------

def _wall(summaries) -> float:
    return sum(w for s in summaries
               if isinstance(w := s.get("wall_seconds"), (int, float)) and math.isfinite(w))


def runs_row(folder: Path) -> list[str] | None:
    """The row of :func:`critical_row` from the runs alone (``folder/runs/Ca=<value>``), for a
    search without its record (single runs started by hand, or a search stopped before its
    first record): the bracket between the highest value that ended without rupturing and the
    lowest that ruptured, each end only where one has finished; unfinished runs are named."""
    runs = {}
    for path in sorted((folder / io.RUNS_DIR).glob("Ca=*")):
        try:
            value = float(path.name.split("=", 1)[1])
        except ValueError:
            continue
        if math.isfinite(value):                  # "Ca=nan", "Ca=inf": no value of a search
            runs[value] = (path, _summary(path))
    if not runs:
        return None
    done = {v: s for v, (_, s) in runs.items() if s.get("status") == "completed"}
    ruptured = sorted(v for v, s in done.items() if s.get("state") == "ruptured")
    below = [v for v, s in done.items() if s.get("state") != "ruptured"]
    open_runs = sorted(v for v in runs if v not in done)
    hi = ruptured[0] if ruptured else None
    lo = max((v for v in below if hi is None or v < hi), default=None)
    shown = (f"({lo:.4g}, {hi:.4g}]" if lo is not None and hi is not None
             else f"Ca_0 <= {hi:.4g}" if hi is not None
             else f"Ca_0 > {lo:.4g}" if lo is not None else "-")
    if open_runs:
        shown += " (not finished: " + ", ".join(f"{v:.4g}" for v in open_runs) + ")"
    first = done.get(hi, {}) if hi is not None else {}
    site = damage_site(runs[hi][0]) if hi is not None else "-"
    wall = _wall(s for _, s in runs.values())
    return [shown + " (single runs)", str(len(runs)), f"{wall / 60:.0f}",
            _fmt(first.get("t_rupture")), _fmt(first.get("min_gap")), _fmt(first.get("d_max")),
            site]


def critical_row(folder: Path) -> list[str] | None:
    """Bracket, runs, core time; t_rupture, min_gap and site of the lowest rupture."""
    doc = io.read_json_if_present(folder / io.CRITICAL_FILE)
    if not isinstance(doc, dict):
        return runs_row(folder)
    runs = [r for r in doc.get("runs", [])
            if isinstance(r, dict) and isinstance(r.get("name"), str)]
    wall = _wall(_summary(folder / io.RUNS_DIR / r["name"]) for r in runs)
    bracket = doc.get("bracket")
    param = doc.get("parameter", "capsule.Ca")
    hi = [r for r in runs if bracket and r.get(param) == bracket[1]]
    first = _summary(folder / io.RUNS_DIR / hi[0]["name"]) if hi else {}
    site = damage_site(folder / io.RUNS_DIR / hi[0]["name"]) if hi else "-"
    shown = f"({bracket[0]:.4g}, {bracket[1]:.4g}]" if bracket else "-"
    status = doc.get("status")
    if status != "completed":
        shown += f" ({status}: {doc.get('message') or 'in progress'})"
    return [shown, str(len(runs)), f"{wall / 60:.0f}", _fmt(first.get("t_rupture")),
            _fmt(first.get("min_gap")), _fmt(first.get("d_max")), site]


CRIT_HEAD = ["case", "bracket", "runs", "core-min", "t at the high end", "min_gap", "d_max",
             "most damaged element"]


def critical_table(name: str, title: str, folders: list[tuple[str, str]]) -> Callable:
    """A table of critical searches, one row per ``(label, campaign folder)``."""
    def build(root: Path) -> Table:
        table = Table(name, title, CRIT_HEAD, [])
        for label, folder in folders:
            row = critical_row(root / folder)
            if row is None:
                table.missing.append(label)
            else:
                table.rows.append([label] + row)
        return table
    return build


# ---------------------------------------------------------------------------
# sweeps
# ---------------------------------------------------------------------------

def case_dir(folder: Path, case: str) -> Path:
    """A sweep case's run folder: ``cases/<case>`` in a sweep's own folder, ``<case>`` in the
    kept data."""
    live = folder / io.CASES_DIR / case
    return live if live.is_dir() or (folder / io.SWEEP_FILE).is_file() else folder / case


def sweep_cases(campaign: str):
    """The cases of ``examples/validation/<campaign>.toml``, in the sweep's order."""
    return load_sweep(HERE / f"{campaign}.toml").cases


def sweep_row(name: str, run: Path, *, clearance: bool) -> list[str]:
    s = _summary(run)
    state = s.get("state") if s.get("status") == "completed" else \
        f"{s.get('status')}, stopped at t = {_fmt(s.get('t_end'))}"
    gaps = [_fmt(s.get("min_gap"), ".3f")]
    gaps += [_fmt(s.get("min_surface_gap"), ".4f")] if clearance else []
    return [name, _fmt(state), _fmt(s.get("d_max"), ".4g"), _fmt(s.get("t_rupture")),
            _fmt(s.get("t_end")), *gaps, _fmt(s.get("volume_drift"), ".2e"),
            _fmt(s.get("rhs_evaluations")), _fmt((s.get("wall_seconds") or 0) / 60, ".1f"),
            damage_site(run)]


def sweep_table(name: str, title: str, *, clearance: bool = False) -> Callable:
    """A sweep's cases, one row each; with ``clearance``, ``min_surface_gap`` beside ``min_gap``
    (the clearance of the squirmer's sphere, recorded since the tenth session)."""
    gap_columns = ["min_gap", "min_surface_gap"] if clearance else ["min_gap"]
    head = ["case", "state", "d_max", "t_rupture", "t_end", *gap_columns, "volume drift",
            "right-hand sides", "wall min", "most damaged element"]

    def build(root: Path) -> Table:
        table = Table(name, title, head, [])
        folder = root / name
        for case in sweep_cases(name):
            run = case_dir(folder, case.name)
            if _summary(run):
                table.rows.append(sweep_row(case.name, run, clearance=clearance))
            else:
                table.missing.append(case.name)
        return table
    return build


SWIMMER = {-3.0: "pusher", 0.0: "neutral", 3.0: "puller"}


def outcome(s: dict) -> str:
    """A run's end in words: "ruptures at t = 4.32", "damaged, `d_max` 0.208 at t = 10"."""
    if s.get("state") == "ruptured":
        return f"ruptures at t = {_fmt(s.get('t_rupture'))}"
    stop = "" if s.get("status") == "completed" else " (stopped)"
    if s.get("state") == "damaged":
        return f"damaged, `d_max` {_fmt(s.get('d_max'))} at t = {_fmt(s.get('t_end'))}{stop}"
    return f"{_fmt(s.get('state'))} to t = {_fmt(s.get('t_end'))}{stop}"


def sphere_contacts(name: str, levels: str, load: str = "nodal"):
    """The table builder of a campaign of the sphere law's first contacts at ``levels``
    ("(4, 3)") with its ``load`` (``repulsion.sphere_load``): per case its outcome and
    ``min_gap`` (with this law the smallest distance of a capsule node to the sphere, a_s)."""
    law = "sphere" if load == "nodal" else f"sphere, {load} load"
    title = f"The sphere law's first contacts at levels {levels}" + (
        "" if load == "nodal" else f", {load} load")

    def build(root: Path) -> Table:
        table = Table(name, title, ["swimmer, Ca", f"{levels}, {law}", "clearance (sphere)"], [])
        for case in sweep_cases(name):
            label = f"{SWIMMER[case.config.squirmer.beta]}, {case.config.capsule.Ca:g}"
            s = _summary(case_dir(root / name, case.name))
            if s:
                table.rows.append([label, outcome(s), _fmt(s.get("min_gap"), ".3f")])
            else:
                table.missing.append(label)
        return table
    return build


def _deviations(run: np.ndarray, ref: np.ndarray, radius: float) -> tuple[float, float, float]:
    """Largest deviations of a time series from the reference's at the same output times:
    the squirmer's path over ``radius`` (a_c), ``w_max`` over the reference's largest ``w_max``,
    and ``surface_gap`` (a_s). ValueError where the output times differ."""
    if run.shape != ref.shape or not np.allclose(run["t"], ref["t"], rtol=0, atol=1e-9):
        raise ValueError("the runs have other output times")
    path = np.sqrt(sum((run[k] - ref[k]) ** 2 for k in ("x", "y", "z"))).max() / radius
    w = np.abs(run["w_max"] - ref["w_max"]).max() / np.abs(ref["w_max"]).max()
    gap = np.abs(run["surface_gap"] - ref["surface_gap"]).max()
    return float(path), float(w), float(gap)


INTEGRATOR = {"adaptive": "adaptive (Bogacki-Shampine 3(2), {tol})", "rkc": "rkc ({tol})"}


def sphere_stall(root: Path) -> Table:
    """The error-controlled integrators of campaign sphere_stall against its fixed-step case
    (the midpoint rule), output time by output time."""
    table = Table("sphere_stall", "The sphere law's stall: error-controlled steps against the "
                  "fixed reference step", ["integrator", "right-hand sides",
                  "squirmer path, max deviation / `a_c`", "`w_max`: max deviation / max",
                  "clearance (`surface_gap`): max deviation"], [])
    cases = {c.config.run.integrator: c for c in sweep_cases("sphere_stall")}
    ref = timeseries(case_dir(root / "sphere_stall", cases.pop("midpoint").name))
    for integrator, case in cases.items():
        run = case_dir(root / "sphere_stall", case.name)
        data, s = timeseries(run), _summary(run)
        if ref is None or data is None or s.get("status") != "completed":
            table.missing.append(case.name)
            continue
        path, w, gap = _deviations(data, ref, case.config.capsule.radius)
        label = INTEGRATOR[integrator].format(tol=_exp(case.config.run.tolerance))
        table.rows.append([label, _count(int(s["rhs_evaluations"])), _sci(path),
                           f"{100 * w:.2g} %", _sci(gap)])
    return table


# ---------------------------------------------------------------------------
# the audit of the open choices, the shear benchmark, the near-singular radius
# ---------------------------------------------------------------------------

def audit_choices() -> list[tuple[str, str]]:
    """``(name, overrides)`` of the audit's choices, read from run.sh's AUDIT array (one home)."""
    text = (HERE / "run.sh").read_text(encoding="utf-8")
    block = text.split("AUDIT=(", 1)[1].split("\n)", 1)[0]
    items = [ln.strip() for ln in block.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    return [(it.split(":")[0], it.split(":", 3)[3]) for it in items]


def _bracket(folder: Path) -> tuple[str, dict]:
    """A search's bracket in words and the summary of its lowest rupture (or onset)."""
    row = critical_row(folder)
    if row is None:
        return "not run", {}
    doc = io.read_json_if_present(folder / io.CRITICAL_FILE)
    if isinstance(doc, dict) and doc.get("bracket"):
        return row[0], _summary(folder / io.RUNS_DIR / f"Ca={doc['bracket'][1]!r}")
    ruptured = {}                                          # single runs: the lowest rupture
    for path in (folder / io.RUNS_DIR).glob("Ca=*"):
        s = _summary(path)
        if s.get("status") == "completed" and s.get("state") == "ruptured":
            ruptured[float(path.name.split("=", 1)[1])] = s
    return row[0], ruptured[min(ruptured)] if ruptured else {}


def _onset_of_runs(folder: Path) -> str:
    """The onset of damage as far as a rupture search's own runs bracket it: above its
    highest undamaged value below the lowest damaged (or ruptured) one, at most that."""
    doc = io.read_json_if_present(folder / io.CRITICAL_FILE)
    runs = doc.get("runs", []) if isinstance(doc, dict) else []
    hit = [r["capsule.Ca"] for r in runs if r.get("state") in ("damaged", "ruptured")]
    if not hit:
        return "-"
    high = min(hit)
    below = [r["capsule.Ca"] for r in runs if r.get("state") == "undamaged" and r["capsule.Ca"] < high]
    where = f"({max(below):.4g}, {high:.4g}]" if below else f"<= {high:.4g}"
    return f"{where} (its runs)"


def audit_43(root: Path) -> Table:
    """The pusher's Ca_0 at (4, 3) with each open choice changed alone (campaign audit_43):
    the bracket, the rupture time and smallest clearance of the lowest rupture, and the onset
    bracket where it was searched (else as far as the search's own runs bracket it)."""
    table = Table("audit_43", "The open choices: the pusher's Ca_0 at levels (4, 3)",
                  ["choice", "changed from the paper preset", "Ca_0", "t_rupture at the high end",
                   "smallest clearance there", "onset of damage"], [])
    for name, sets in audit_choices():
        if name.startswith("onset_"):
            continue
        folder = root / f"audit_43_{name}"
        shown, hi = _bracket(folder)
        if shown == "not run":
            table.missing.append(name)
            continue
        onset = root / f"audit_43_onset_{name}"
        onset_shown = _bracket(onset)[0] if onset.is_dir() else _onset_of_runs(folder)
        table.rows.append([name, f"`{sets}`" if sets else "(none)", shown,
                           _fmt(hi.get("t_rupture")), _fmt(hi.get("min_surface_gap"), ".3f"),
                           onset_shown])
    return table


#: Steady Taylor deformation of a neo-Hookean capsule in shear (viscosity ratio 1, no
#: bending): Doddi & Bagchi (2008), as digitised from their D(t) curves in the Basilisk
#: sandbox of D. Huet (tests/lagrangian_caps/data/nh_shear_3d/bagchi_ca*.csv, the last
#: point), at their Ca = mu gammadot a / E_s with E_s = 3 G_s, so Ca_shear = 3 Ca.
PUBLISHED_D12 = {0.0375: 0.083, 0.075: 0.163, 0.15: 0.279, 0.3: 0.392, 0.6: 0.496}
#: The shear rate of the campaigns (``shear_rate``, 1 / time unit) and the time of the
#: comparison, gammadot t = 8.
SHEAR_RATE = 0.25
SHEAR_T = 8.0 / SHEAR_RATE


def _d12_at(run: Path, t: float) -> tuple[float, float] | None:
    """``(D12, volume change)`` at the row nearest ``t``, or None without a time series
    reaching it."""
    ts = timeseries(run)
    if ts is None or ts["t"][-1] < t - 1e-9:
        return None
    i = int(np.argmin(np.abs(ts["t"] - t)))
    return float(ts["D12"][i]), float(ts["volume_change"][i])


def _d12_cell(run: Path, t: float = SHEAR_T) -> str:
    got = _d12_at(run, t)
    return "-" if got is None else f"{got[0]:.3f} ({100 * got[1]:+.1f} %)"


def shear_d12(root: Path) -> Table:
    """D12 at gammadot t = 8 against the published steady values, by level, with the volume
    correction off and on (the volume change in brackets)."""
    head = ["Ca_shear", "published"] + [f"level {L}{c}" for L in (3, 4, 5)
                                        for c in ("", ", corrected")]
    table = Table("shear_d12", "The Taylor deformation D12 at gammadot t = 8", head, [])
    for ca in (0.0375, 0.075, 0.15, 0.3, 0.6, 1.2):
        row = [f"{ca:g}", _fmt(PUBLISHED_D12.get(ca))]
        for level in (3, 4, 5):
            for vc in ("false", "true"):
                case = f"mesh_level={level}_volume_correction={vc}_Ca={ca:g}"
                run = case_dir(root / "shear_d12", case)
                if not _summary(run):
                    run = case_dir(root / "shear_d12_conv",
                                   f"Ca={ca:g}_mesh_level={level}_volume_correction={vc}"
                                   f"_tolerance=0.001_t_end=32")
                row.append(_d12_cell(run))
        if all(c == "-" for c in row[2:]):
            table.missing.append(f"Ca_shear = {ca:g}")
        else:
            table.rows.append(row)
    return table


def shear_d12_conv(root: Path) -> Table:
    """The level-4 step and span checks of shear_d12_conv: D12 at gammadot t = 8 and 16."""
    table = Table("shear_d12_conv", "D12 in the step and the span at level 4",
                  ["case", "D12 at gammadot t = 8", "D12 at gammadot t = 16",
                   "largest D12 (at t)", "right-hand sides"], [])
    for case in sweep_cases("shear_d12_conv"):
        run = case_dir(root / "shear_d12_conv", case.name)
        ts = timeseries(run)
        if ts is None or not _summary(run):
            table.missing.append(case.name)
            continue
        k = int(np.argmax(ts["D12"]))
        table.rows.append([case.name, _d12_cell(run), _d12_cell(run, 2 * SHEAR_T),
                           f"{ts['D12'][k]:.3f} ({ts['t'][k]:.1f})",
                           _fmt(_summary(run).get("rhs_evaluations"))])
    return table


#: D12(gammadot t) at Ca_shear = 0.6 (their Ca = 0.2) from the same sandbox, rounded to
#: three digits: Eggleton & Popel (1998), immersed boundary (eggleton1998_ca_0.2.csv, its
#: five points to gammadot t = 1.3), and Doddi & Bagchi (2008), front tracking
#: (bagchi2008_ca_0.2.csv, interpolated linearly at those times and later ones).
PUBLISHED_D12_T = {0.49: (0.221, 0.222), 0.692: (0.289, 0.294), 0.891: (0.344, 0.348),
                   1.093: (0.389, 0.392), 1.293: (0.423, 0.424), 2.0: (None, 0.481),
                   2.5: (None, 0.494), 3.0: (None, 0.497), 4.0: (None, 0.495),
                   6.0: (None, 0.493), 8.0: (None, 0.497)}


def shear_d12_transient(root: Path) -> Table:
    """D12 against gammadot t at Ca_shear = 0.6 (the volume correction on, levels 4 and 5)
    beside the published transients, to show where the two part."""
    runs = {4: case_dir(root / "shear_d12", "mesh_level=4_volume_correction=true_Ca=0.6"),
            5: case_dir(root / "shear_d12_conv", "Ca=0.6_mesh_level=5_volume_correction=true"
                        "_tolerance=0.001_t_end=32")}
    series = {L: timeseries(r) for L, r in runs.items()}
    table = Table("shear_d12_transient", "D12(t) at Ca_shear = 0.6 against the published transients",
                  ["gammadot t", "Eggleton & Popel 1998", "Doddi & Bagchi 2008",
                   "level 4, corrected", "level 5, corrected"], [])
    for L, ts in series.items():
        if ts is None:
            table.missing.append(f"level {L}")
    if table.missing:
        return table
    for g, (ep, db) in PUBLISHED_D12_T.items():
        ours = [f"{np.interp(g / SHEAR_RATE, ts['t'], ts['D12']):.3f}" for ts in series.values()]
        table.rows.append([f"{g:g}", _fmt(ep), _fmt(db)] + ours)
    return table


RADIUS_STATES = {"stall_43": "neutral stall, Ca 0.05, (4, 3), sphere law",
                 "stall_53": "puller stall, Ca 0.15, (5, 3), sphere law",
                 "pusher_43": "pusher sliding, Ca 0.175, (4, 3), node law"}


def radius(root: Path) -> Table:
    """The rates at three contact states against numerics.near_singular_radius (radius.py):
    the largest error of a capsule node's velocity relative to the largest speed, and the
    squirmer's velocity error, against every face by subdivision."""
    table = Table("radius", "The near-singular radius in contact",
                  ["state (t)", "radius (edges)", "max node velocity error / max speed",
                   "squirmer velocity error", "wall s per evaluation"], [])
    for name, label in RADIUS_STATES.items():
        path = root / "radius" / f"{name}.csv"
        if not path.is_file():
            table.missing.append(label)
            continue
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        ref = float(rows[-1]["max_u"])
        for r in rows[:-1]:
            table.rows.append([f"{label} ({float(r['t']):g})", f"{float(r['radius']):g}",
                               f"{float(r['max_du']) / ref:.3f}", f"{float(r['dU']):.2g}",
                               f"{float(r['wall_s']):.2f}"])
    return table


# ---------------------------------------------------------------------------
# every table, in the order of docs/validation.md
# ---------------------------------------------------------------------------

def _levels(level: str, tag: str = "", label: str = "") -> list[tuple[str, str]]:
    return [(f"beta = {b}{label}", f"ca0_{level}{tag}_beta{b}") for b in (-3, 0, 3)]


TABLES: list[Callable[[Path], Table]] = [
    critical_table("shear", "Capsule in shear: onset of damage and rupture (Ca_shear)",
                   [(f"{what}, level {L}", f"shear_{what}_L{L}")
                    for L in (3, 4, 5) for what in ("onset", "rupture")]),
    shear_d12,
    shear_d12_conv,
    shear_d12_transient,
    critical_table("ca0_32", "Ca_0 at levels (3, 2), theta = 30 deg", _levels("32")),
    critical_table("ca0_32_vc", "Ca_0 at levels (3, 2) with the volume correction",
                   _levels("32", "_vc", ", corrected")),
    critical_table("ca0_43", "Ca_0 at levels (4, 3), theta = 30 deg", _levels("43")),
    critical_table("ca0_53", "Ca_0 at levels (5, 3), theta = 30 deg", _levels("53")),
    critical_table("ca0_43_vc", "Ca_0 at levels (4, 3) with the volume correction",
                   _levels("43", "_vc", ", corrected")[1:]),
    critical_table("theta_43", "Ca_0 against theta at levels (4, 3)",
                   [(f"beta = {b}, theta = {t}",
                     f"ca0_43_beta{b}" if t == 30 else f"theta_43_beta{b}_theta{t}")
                    for b in (-3, 0, 3) for t in (10, 30, 45)]),
    sweep_table("fields", "Magnetic fields at levels (4, 3)"),
    sweep_table("sensitivity", "Sensitivity at levels (4, 3)"),
    sweep_table("tolerance", "The adaptive tolerance 1e-2 at levels (4, 3)"),
    sweep_table("contact_43", "The squirmer's clearance at levels (4, 3)", clearance=True),
    sweep_table("contact_53", "The contact model at levels (5, 3)", clearance=True),
    sphere_contacts("sphere_43", "(4, 3)"),
    sweep_table("sphere_53", "The sphere law at levels (5, 3)", clearance=True),
    sphere_contacts("sphere_53_contacts", "(5, 3)"),
    sphere_contacts("sphere_load_43", "(4, 3)", "consistent"),
    sphere_contacts("sphere_load_53", "(5, 3)", "consistent"),
    sweep_table("sphere_load_53_stall", "A (5, 3) stall to t = 150: the puller at Ca = 0.15, "
                "sphere law, consistent load", clearance=True),
    critical_table("ca0_43_sphere", "The pusher's Ca_0 with the sphere law at levels (4, 3)",
                   [("beta = -3, sphere", "ca0_43_sphere_beta-3")]),
    sphere_stall,
    radius,
    audit_43,
    sweep_table("midpoint_43", "The pusher's Ca_0 low end at levels (4, 3): adaptive and fixed step"),
    sweep_table("audit_53", "The bending length at levels (5, 3): the first contacts"),
    sweep_table("audit_53_bending", "The bending modulus zero at levels (5, 3): the first contacts"),
    sweep_table("bending", "Bending schemes and modulus at levels (4, 3)"),
    critical_table("ca0_32_fit", "Ca_0 of the pusher at levels (3, 2) with the fit bending scheme",
                   [("beta = -3, fit", "ca0_32_fit_beta-3")]),
    sweep_table("sensitivity_fixed", "The fixed step at levels (4, 3)"),
    sweep_table("stall_fixed", "A head-on stall at levels (4, 3): adaptive and fixed step"),
    sweep_table("step_53", "A first contact at levels (5, 3): adaptive and fixed step"),
]


# ---------------------------------------------------------------------------
# live campaigns only: late damage, runs in progress
# ---------------------------------------------------------------------------

#: Time units the damage history must stay flat for :func:`late_damage_table` to list a run.
PLATEAU = 10.0


def longest_plateau(t: np.ndarray, w: np.ndarray, *, rel: float = 1e-3) -> tuple[float, float, float]:
    """The longest stretch ``(start, end)`` over which the damage history ``w`` (``w_max``,
    non-decreasing, at the times ``t``) stayed within ``rel`` of its value at the start and
    after which it grew again, with the factor ``w[-1] / w(end)`` it grew by after it;
    ``(nan, nan, 1.0)`` where it never grew after a flat stretch."""
    best, length, start = (math.nan, math.nan, 1.0), 0.0, 0
    for k in range(1, len(t)):
        if w[k] > w[start] * (1.0 + rel) + 1e-12:          # it grows again at t[k]
            if t[k - 1] - t[start] > length:
                length = t[k - 1] - t[start]
                best = (float(t[start]), float(t[k - 1]), float(w[-1] / max(w[k - 1], 1e-300)))
            start = k
    return best


def _plain_table(title: str, head: list[str], rows: list[list[str]]) -> str:
    if not rows:
        return f"### {title}\n\nnone\n"
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"


def late_damage_table(out: Path) -> str:
    """Every finished run whose damage history stayed flat for at least :data:`PLATEAU` time
    units and then grew again by 1 % or more: why a flat damage history is no reason to stop a
    run early."""
    rows = []
    for run in sorted(p.parent for p in out.glob("*/*/*/" + io.SUMMARY_FILE)):
        s = _summary(run)
        data = timeseries(run) if s.get("status") == "completed" else None
        if data is None or "w_max" not in data.dtype.names:
            continue                     # unfinished, or no rows or no damage column
        start, end, growth = longest_plateau(data["t"], data["w_max"])
        if not (end - start >= PLATEAU and growth >= 1.01):
            continue
        rows.append([str(run.relative_to(out)), str(s.get("state", "-")),
                     f"{start:.1f}-{end:.1f}", _fmt(growth, ".3g"),
                     _fmt(float(data["t"][-1]), ".4g"), _fmt(s.get("volume_drift"), ".2e")])
    return _plain_table(f"Damage that grew again after staying flat for {PLATEAU:g} time units "
                        f"or more", ["run", "state", "w_max flat from t to t",
                                     "w_max grew after by", "t_end", "volume drift"], rows)


def in_progress_table(out: Path) -> str:
    """Every started run of every campaign under ``out`` that has not finished: where its rows
    and its checkpoint are in simulated time (what the next session continues from)."""
    rows = []
    for run in sorted(p.parent for p in out.glob("*/*/*/" + io.CONFIG_FILE)):
        s, t = _summary(run), simulated_time(run)
        if s.get("status") in ("completed", "failed") or t is None:
            continue                        # finished, or never started
        try:
            fields, _ = checkpoints.load_checkpoint(run / io.CHECKPOINT_FILE)
            saved = _fmt(float(fields["t"]), ".4g")
        except Exception:  # noqa: BLE001 - a missing or torn checkpoint: none to resume from
            saved = "none"
        rows.append([str(run.relative_to(out)), _fmt(t, ".4g"), saved,
                     _fmt(s.get("d_max"), ".3g"), _fmt(s.get("volume_drift"), ".2e")])
    return _plain_table("Runs in progress", ["run", "last row at t", "checkpoint at t", "d_max",
                                             "volume drift"], rows)


# ---------------------------------------------------------------------------

def report(root: Path, *, live: bool) -> str:
    """Every table from ``root`` (the kept data, or a campaigns folder of live runs with
    ``live``, which adds the late-damage and in-progress tables)."""
    parts = [build(root).markdown() for build in TABLES]
    if live:
        parts += [late_damage_table(root), in_progress_table(root)]
    return "\n".join(parts)


def _error(message: str) -> int:
    print(f"report.py: {message}", file=sys.stderr)
    return 2


def main(argv: list[str]) -> int:
    if argv[:1] == ["--site"]:
        if len(argv) != 2 or not Path(argv[1]).is_dir():
            return _error("--site takes one run directory")
        try:
            rec = site_record(Path(argv[1]))
        except ValueError as exc:
            return _error(str(exc))
        if rec is not None:
            print(json.dumps(rec))
        return 0
    if len(argv) > 1 or (argv and argv[0].startswith("-")):
        return _error("usage: report.py [OUT] | --site RUN_DIR")
    root = Path(argv[0]) if argv else RESULTS
    try:
        if root.exists() and not root.is_dir():
            raise OSError("not a directory")
    except OSError as exc:                         # a file, or a name the system refuses
        return _error(f"OUT must be a campaigns directory (or one not made yet): "
                      f"{str(root)[:80]!r}: {exc.strerror or exc}")
    try:
        print(report(root, live=bool(argv)))
    except (SweepError, ValueError) as exc:        # a sweep file or a kept run that cannot be read
        return _error(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

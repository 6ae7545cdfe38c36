"""The tables of docs/validation.md from the campaigns of examples/validation/run.sh.

    python examples/validation/report.py [OUT]        (OUT: default runs/validation)

Prints Markdown: the shear benchmark's thresholds per level, Ca_0 per level and
mode with the rupture time, smallest gap and rupture site of the lowest
rupture, the theta dependence, and the rows of the sweeps (sensitivity,
fields, bending). A campaign not run yet is listed as missing; one still running shows
what has finished (a search folder without its record: the bracket of its finished runs),
and the last table lists the runs in progress with the times of their last row and of their
checkpoint; the one before lists the finished runs whose damage
grew again after staying flat for 10 time units or more. Where the rupture starts: the
centroid of the most damaged element of the last snapshot, as an angle seen from the
capsule's centroid, from the squirmer's centre (coupled runs) or from the vorticity axis z
(shear).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from capswim import checkpoints, io
from capswim.studies import read_results
from capswim.studies.results import simulated_time


def _summary(run_dir: Path) -> dict:
    s = io.read_json_if_present(run_dir / io.SUMMARY_FILE)
    return s if isinstance(s, dict) else {}          # missing, torn or not a table: none


def damage_site(run_dir: Path) -> str:
    """Angle of the most damaged element: from the squirmer (coupled), from z (shear)."""
    try:
        records = io.list_snapshots(run_dir)
        if not records:
            return "-"
        snap = io.read_snapshot(records[-1].path)
    except (OSError, KeyError, ValueError):          # a torn or foreign snapshot file
        return "unreadable snapshot"
    cap = snap.get("capsule")
    if cap is None or float(np.max(cap["cell_data"]["damage"])) <= 0.0:
        return "-"
    points, cells = np.asarray(cap["points"]), np.asarray(cap["cells"])
    site = points[cells[int(np.argmax(cap["cell_data"]["damage"]))]].mean(axis=0)
    r = site - points.mean(axis=0)
    if "squirmer" in snap:
        towards = np.asarray(snap["squirmer"]["points"]).mean(axis=0) - points.mean(axis=0)
        what = "from the squirmer"
    else:
        towards, what = np.array([0.0, 0.0, 1.0]), "from the z axis"
    c = (r @ towards) / (np.linalg.norm(r) * np.linalg.norm(towards))
    if "squirmer" not in snap:
        c = abs(c)                   # the two ends of the vorticity axis are alike
    return f"{math.degrees(math.acos(max(-1.0, min(1.0, c)))):.0f} deg {what}"


def _fmt(v, spec=".3g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec) if isinstance(v, (int, float)) else str(v)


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
    wall = sum(w for _, s in runs.values()
               if isinstance(w := s.get("wall_seconds"), (int, float)) and math.isfinite(w))
    return [shown + " (single runs)", str(len(runs)), f"{wall / 60:.0f}",
            _fmt(first.get("t_rupture")), _fmt(first.get("min_gap")), _fmt(first.get("d_max")),
            site]


def critical_row(folder: Path) -> list[str] | None:
    """Bracket, runs, core time; t_rupture, min_gap and site of the lowest rupture."""
    doc = io.read_json_if_present(folder / io.CRITICAL_FILE)
    if doc is None:
        return runs_row(folder)
    runs = doc.get("runs", [])
    wall = sum(_summary(folder / io.RUNS_DIR / r["name"]).get("wall_seconds") or 0 for r in runs)
    bracket = doc.get("bracket")
    hi = [r for r in runs if bracket and r.get("capsule.Ca") == bracket[1]]
    first = _summary(folder / io.RUNS_DIR / hi[0]["name"]) if hi else {}
    site = damage_site(folder / io.RUNS_DIR / hi[0]["name"]) if hi else "-"
    shown = f"({bracket[0]:.4g}, {bracket[1]:.4g}]" if bracket else "-"
    status = doc.get("status")
    if status != "completed":
        shown += f" ({status}: {doc.get('message') or 'in progress'})"
    return [shown, str(len(runs)), f"{wall / 60:.0f}", _fmt(first.get("t_rupture")),
            _fmt(first.get("min_gap")), _fmt(first.get("d_max")), site]


def table(title: str, head: list[str], rows: list[list[str]]) -> str:
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


CRIT_HEAD = ["bracket", "runs", "core-min", "t at the high end", "min_gap", "d_max",
             "most damaged element"]


def critical_table(out: Path, title: str, names: list[tuple[str, str]]) -> str:
    rows = []
    for label, name in names:
        row = critical_row(out / name)
        rows.append([label] + (row if row else ["not run"] + ["-"] * 6))
    return table(title, ["case"] + CRIT_HEAD, rows)


def sweep_table(out: Path, name: str, title: str, *, clearance: bool = False) -> str:
    """A sweep's cases, one row each; with ``clearance``, ``min_surface_gap`` beside ``min_gap``
    (the clearance of the squirmer's sphere, recorded since the tenth session)."""
    folder = out / name
    if not (folder / io.CASES_FILE).exists():
        return f"### {title}\n\nnot run\n"
    try:
        results = read_results(folder)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:     # a torn or foreign table
        return f"### {title}\n\nunreadable: {folder} ({type(exc).__name__}: {str(exc)[:80]})\n"
    rows = []
    for r in results:
        if not isinstance(r.get("name"), str) or not r["name"]:
            continue                                            # a row without a case name
        run = folder / "cases" / r["name"]
        s = _summary(run)
        if not s:
            rows.append([r["name"], "not run"] + ["-"] * 8)
            continue
        state = s.get("state") if s.get("status") == "completed" else \
            f"{s.get('status')}, stopped at t = {_fmt(s.get('t_end'))}"
        gaps = [_fmt(s.get("min_gap"), ".3f")]
        gaps += [_fmt(s.get("min_surface_gap"), ".4f")] if clearance else []
        rows.append([r["name"], _fmt(state), _fmt(s.get("d_max"), ".4g"),
                     _fmt(s.get("t_rupture")), _fmt(s.get("t_end")), *gaps,
                     _fmt(s.get("volume_drift"), ".2e"), _fmt(s.get("rhs_evaluations")),
                     _fmt((s.get("wall_seconds") or 0) / 60, ".1f"), damage_site(run)])
    gap_columns = ["min_gap", "min_surface_gap"] if clearance else ["min_gap"]
    return table(title, ["case", "state", "d_max", "t_rupture", "t_end", *gap_columns,
                         "volume drift", "right-hand sides", "wall min", "most damaged element"],
                 rows)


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


def late_damage_table(out: Path) -> str:
    """Every finished run whose damage history stayed flat for at least :data:`PLATEAU` time
    units and then grew again by 1 % or more: why a flat damage history is no reason to stop a
    run early."""
    rows = []
    for run in sorted(p.parent for p in out.glob("*/*/*/" + io.SUMMARY_FILE)):
        s = _summary(run)
        if s.get("status") != "completed":
            continue
        try:
            d = np.genfromtxt(run / io.TIMESERIES_FILE, delimiter=",", names=True)
            t, w = np.atleast_1d(d["t"]), np.atleast_1d(d["w_max"])
        except Exception:  # noqa: BLE001 - no rows or no damage column: nothing to show
            continue
        start, end, growth = longest_plateau(t, w)
        if not (end - start >= PLATEAU and growth >= 1.01):
            continue
        rows.append([str(run.relative_to(out)), str(s.get("state", "-")),
                     f"{start:.1f}-{end:.1f}", _fmt(growth, ".3g"), _fmt(float(t[-1]), ".4g"),
                     _fmt(s.get("volume_drift"), ".2e")])
    title = f"Damage that grew again after staying flat for {PLATEAU:g} time units or more"
    if not rows:
        return f"### {title}\n\nnone\n"
    return table(title, ["run", "state", "w_max flat from t to t", "w_max grew after by",
                         "t_end", "volume drift"], rows)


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
    if not rows:
        return "### Runs in progress\n\nnone\n"
    return table("Runs in progress", ["run", "last row at t", "checkpoint at t", "d_max",
                                      "volume drift"], rows)


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "runs/validation")
    try:
        if out.exists() and not out.is_dir():
            raise OSError("not a directory")
    except OSError as exc:                         # a file, or a name the system refuses
        print(f"report.py: OUT must be a campaigns directory (or one not made yet): "
              f"{str(out)[:80]!r}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    parts = [critical_table(out, "Capsule in shear: onset of damage and rupture (Ca_shear)",
                            [(f"{what}, level {L}", f"shear_{what}_L{L}")
                             for L in (3, 4, 5) for what in ("onset", "rupture")])]
    for level in ("32", "43", "53"):
        parts.append(critical_table(out, f"Ca_0 at levels ({level[0]}, {level[1]}), theta = 30 deg",
                                    [(f"beta = {b}", f"ca0_{level}_beta{b}") for b in (-3, 0, 3)]))
    parts.append(critical_table(out, "Ca_0 against theta at levels (4, 3)",
                                [(f"beta = {b}, theta = {t}",
                                  f"ca0_43_beta{b}" if t == 30 else f"theta_43_beta{b}_theta{t}")
                                 for b in (-3, 0, 3) for t in (10, 30, 45)]))
    parts.append(sweep_table(out, "sensitivity", "Sensitivity at levels (4, 3)"))
    parts.append(sweep_table(out, "contact_43", "The squirmer's clearance at levels (4, 3)",
                             clearance=True))
    parts.append(sweep_table(out, "contact_53", "The contact model at levels (5, 3)",
                             clearance=True))
    parts.append(sweep_table(out, "sensitivity_fixed", "The fixed step at levels (4, 3)"))
    parts.append(sweep_table(out, "tolerance", "The adaptive tolerance 1e-2 at levels (4, 3)"))
    parts.append(sweep_table(out, "stall_fixed", "A head-on stall at levels (4, 3): adaptive and fixed step"))
    parts.append(sweep_table(out, "step_53", "A first contact at levels (5, 3): adaptive and fixed step"))
    parts.append(sweep_table(out, "fields", "Magnetic fields at levels (4, 3)"))
    parts.append(sweep_table(out, "bending", "Bending schemes and modulus at levels (4, 3)"))
    parts.append(critical_table(out, "Ca_0 of the pusher at levels (3, 2) with the fit bending scheme",
                                [("beta = -3, fit", "ca0_32_fit_beta-3")]))
    parts.append(critical_table(out, "Ca_0 at levels (3, 2) with the volume correction",
                                [(f"beta = {b}, corrected", f"ca0_32_vc_beta{b}") for b in (-3, 0, 3)]))
    parts.append(critical_table(out, "Ca_0 at levels (4, 3) with the volume correction",
                                [(f"beta = {b}, corrected", f"ca0_43_vc_beta{b}") for b in (0, 3)]))
    parts.append(late_damage_table(out))
    parts.append(in_progress_table(out))
    print("\n".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

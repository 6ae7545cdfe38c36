"""Figures of studies: phase diagrams, damage histories, trajectories, critical searches.

Every function reads directories only (run, sweep and critical-search
directories written by :mod:`capswim.run` and :mod:`capswim.studies`), never
live state, and writes PNG and PDF files, by default under the directory's
``plots/`` folder. :func:`plot_directory` (``capswim plot DIR``) dispatches
on what ``DIR`` is:

- a run directory (``summary.json``): :func:`capswim.plots.plot_run`, plus
  damage-field panels (:func:`~capswim.plots.run.damage_fields`) when
  ``times`` is given;
- a sweep directory (``cases.csv``): the phase diagram of the final states
  over two swept parameters (one panel per value of the other swept
  parameters; Ca or omega_m along x by default), ``d_max(t)`` and
  trajectories of its cases, the damage maps of each case at its end
  (rupture) when it has at most :data:`MAX_MAPS` chosen cases, and damage
  fields at ``times``;
- a critical-search directory (``critical.json``): the states of its runs
  against the searched parameter with the bracket, and their ``d_max(t)``.

Units: see :mod:`capswim.plots.drawing`.

One module: the figures of a study folder (a sweep's phase diagrams,
histories, trajectories and damage maps, a search's states) share their
reading of ``results.csv``, ``critical.json`` and the cases' directories.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import io
from ..studies.results import RESULT_COLUMNS, read_results
from .drawing import (FORMATS, MAX_LINES, STATE_STYLE, axis_label, colors, config_value,
                      field_directions, new_figure, quantity_label, rupture_level, run_config,
                      save_figure, state_handles, state_of, symbol, timeseries)
from .run import damage_fields, plot_run

__all__ = ["phase_points", "phase_diagram", "critical_marks", "damage_histories", "trajectories",
           "critical_plot", "plot_sweep", "plot_directory", "default_axes", "case_label",
           "final_damage_maps", "MAX_MAPS"]


# ---------------------------------------------------------------------------
# reading directories
# ---------------------------------------------------------------------------

def _kind(path: Path) -> str:
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"DIR: {str(path)!r} is a file, not a run, sweep or critical-search "
                         f"directory")
    if not path.is_dir():
        raise ValueError(f"DIR: directory {str(path)!r} does not exist")
    if (path / io.CASES_FILE).exists():
        return "sweep"
    if (path / io.CRITICAL_FILE).exists():
        return "critical"
    if (path / io.SUMMARY_FILE).exists() or (path / io.TIMESERIES_FILE).exists():
        return "run"
    raise ValueError(f"DIR: {str(path)!r} is not a run, sweep or critical-search directory "
                     "(no summary.json, cases.csv or critical.json)")


def _sweep_rows(sweep_dir: Path) -> tuple[list[str], list[dict]]:
    """Varied parameter names and rows (results.csv, else the plan)."""
    rows = read_results(sweep_dir)
    with open(sweep_dir / io.CASES_FILE) as fh:
        header = fh.readline().strip().split(",")
    varied = [c for c in header[1:] if c not in RESULT_COLUMNS]
    for r in rows:
        r.setdefault("status", "pending")
        r["_state"] = state_of(r)
    return varied, rows


def _critical_docs(sweep_dir: Path, extra: Iterable[Path]) -> list[dict]:
    paths = [sweep_dir / io.CRITICAL_FILE, *sorted(sweep_dir.glob(f"*/{io.CRITICAL_FILE}"))]
    given = []
    for p in extra:
        p = Path(p)
        p = p / io.CRITICAL_FILE if p.is_dir() else p
        if not p.is_file():
            raise ValueError(f"--critical: {str(p)!r} does not exist")
        given.append(p)
    docs = []
    for p in dict.fromkeys(paths + given):
        doc = io.read_json_if_present(p) if p.exists() else None
        if p in given and not isinstance(doc, dict):
            raise ValueError(f"--critical: {str(p)!r} is not a critical.json (unreadable JSON)")
        if isinstance(doc, dict) and doc.get("bracket"):
            docs.append(doc)
    return docs


# ---------------------------------------------------------------------------
# phase diagram
# ---------------------------------------------------------------------------

def _numeric(values: Iterable[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _use_log(values: Sequence[float]) -> bool:
    vals = [v for v in values if v is not None]
    return bool(vals) and min(vals) > 0 and max(vals) / min(vals) >= 20


def phase_points(rows: Sequence[Mapping[str, Any]], *, x: str, y: str | None,
                 facets: Sequence[str] = ()) -> dict[tuple, dict[str, list[tuple]]]:
    """Group sweep rows into ``{facet values: {state: [(x, y), ...]}}``.

    The state of a row is its final state when it completed, "failed" or
    "pending" otherwise; ``y`` None puts every point at 0 (a strip).
    """
    out: dict[tuple, dict[str, list[tuple]]] = {}
    for r in rows:
        group = out.setdefault(tuple(r[k] for k in facets), {})
        group.setdefault(state_of(r), []).append((r[x], r[y] if y else 0.0))
    return out


#: Default abscissae and ordinates of a phase diagram, in order of preference (the reference
#: work's layout: Ca, or the field's frequency, along x).
X_PREFERENCE = ("capsule.Ca", "field.omega")
Y_PREFERENCE = ("squirmer.theta_deg", "field.amplitude", "squirmer.beta")


def default_axes(varied: Sequence[str], x: str | None, y: str | None) -> tuple[str, str | None]:
    """The phase diagram's axes: ``x`` and ``y`` where given, else the first swept of
    :data:`X_PREFERENCE` (else the first swept) and of :data:`Y_PREFERENCE` (else the
    next swept); with one swept parameter, ``y`` None (a strip)."""
    if x is None:
        free = [k for k in varied if k != y] or list(varied)
        x = next((k for k in X_PREFERENCE if k in free), free[0])
    if y is None and len(varied) > 1:
        free = [k for k in varied if k != x]
        y = next((k for k in Y_PREFERENCE if k in free), free[0])
    return x, y


def phase_diagram(sweep_dir: Path | str, *, x: str | None = None, y: str | None = None,
                  critical: Iterable[Path | str] = (), out_dir: Path | str | None = None,
                  formats: Sequence[str] = FORMATS) -> list[Path]:
    """The final state of every case over two swept parameters.

    x, y: ``section.key`` names among the swept ones (default :func:`default_axes`:
    Ca or omega_m along x, theta, A_m or beta along y; with one swept
    parameter, a strip over x). Each combination of the other
    swept parameters gets its own panel. One marker shape and colour per
    state (:data:`STATE_STYLE`). The bracketed critical value of every
    ``critical.json`` found in the sweep directory (or its sub-folders, or
    given in ``critical``) whose searched parameter is x or y is drawn as an
    interval with its midpoint, in the panel and at the other coordinate its
    configuration has (:func:`critical_marks`). Returns the files written
    (``plots/phase_<x>_<y>.png`` and ``.pdf``; with the default axes the name
    is that of the first two swept parameters in the sweep's order, as
    before the reference layout became the default, so that scripts find it).
    """
    sweep_dir = Path(sweep_dir)
    varied, rows = _sweep_rows(sweep_dir)
    if not varied:
        raise ValueError(f"{sweep_dir}: cases.csv lists no swept parameter")
    named = (x, y) if x is not None else (varied[0], varied[1] if len(varied) > 1 else None)
    x, y = default_axes(varied, x, y)
    for name, key in (("--x", x), ("--y", y)):
        if key is not None and key not in varied:
            raise ValueError(f"{name} {key}: not a swept parameter of this sweep; "
                             f"swept: {', '.join(varied)}")
    if x == y:
        raise ValueError(f"--x and --y: the same parameter {x!r}")
    facets = [k for k in varied if k not in (x, y)]
    points = phase_points(rows, x=x, y=y, facets=facets)
    xcats = None if _numeric([r[x] for r in rows]) else list(dict.fromkeys(str(r[x]) for r in rows))
    ycats = None if y is None or _numeric([r[y] for r in rows]) else \
        list(dict.fromkeys(str(r[y]) for r in rows))

    def pos(v, cats):
        return float(cats.index(str(v))) if cats is not None else float(v)

    ncols = min(3, len(points))
    nrows = math.ceil(len(points) / ncols)
    fig, axes = new_figure(ncols, nrows, sharex=True, sharey=True,
                           size=(4.8, 3.8) if y else (5.6, 2.0))
    docs = _critical_docs(sweep_dir, critical)
    seen_states, any_mark = set(), False
    for ax, (group, by_state) in zip(axes.flat, points.items()):
        for state, style in STATE_STYLE.items():
            pts = by_state.get(state)
            if pts:
                seen_states.add(state)
                ax.scatter([pos(a, xcats) for a, _ in pts], [pos(b, ycats) if y else 0.0 for _, b in pts],
                           s=70, marker=style["marker"], color=style["color"], edgecolors="black",
                           linewidths=0.5, zorder=3)
        if xcats is None and (y is None or ycats is None):
            for axis, at, lo, mid, hi in critical_marks(docs, x=x, y=y, facets=dict(zip(facets, group))):
                any_mark = True
                if axis == "x":
                    ax.errorbar([mid], [at], xerr=[[mid - lo], [hi - mid]], fmt="|", color="black",
                                markersize=14, lw=2, capsize=4, zorder=4)
                else:
                    ax.errorbar([at], [mid], yerr=[[mid - lo], [hi - mid]], fmt="_", color="black",
                                markersize=14, lw=2, capsize=4, zorder=4)
        if y is None and xcats is None:
            _annotate_strip(ax, [r for r in rows if tuple(r[k] for k in facets) == group], x)
        ax.margins(0.1)
        if facets:
            ax.set_title(", ".join(f"${symbol(k)}$ = {v}" for k, v in zip(facets, group)),
                         fontsize=10)
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(points):]:
        ax.set_visible(False)
    for ax in axes[-1, :]:
        ax.set_xlabel(axis_label(x))
    for ax in axes[:, 0]:
        ax.set_ylabel(axis_label(y) if y else "")
    ax0 = axes.flat[0]
    if xcats is not None:
        ax0.set_xticks(range(len(xcats)), xcats)
    elif _use_log([float(r[x]) for r in rows]):
        ax0.set_xscale("log")
    if y is None:
        ax0.set_yticks([])
    elif ycats is not None:
        ax0.set_yticks(range(len(ycats)), ycats)
    elif _use_log([float(r[y]) for r in rows]):
        ax0.set_yscale("log")
    handles = state_handles([s for s in STATE_STYLE if s in seen_states
                              or s in ("undamaged", "damaged", "ruptured")])
    if any_mark:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], color="black", marker="|", markersize=12, lw=2,
                              label="critical bracket, midpoint"))
    fig.legend(handles=handles, loc="outside right upper", frameon=False)
    nx, ny = named if named[0] is not None else (x, y)
    stem = f"phase_{nx.rsplit('.', 1)[-1]}" + (f"_{ny.rsplit('.', 1)[-1]}" if ny else "")
    return save_figure(fig, (Path(out_dir) if out_dir else sweep_dir / io.PLOTS_DIR) / stem, formats)


def _annotate_strip(ax, rows: Sequence[Mapping[str, Any]], x: str) -> None:
    """Under each case of a one-parameter strip: its d_max, or its rupture time."""
    for r in rows:
        if r.get("status") != "completed" or r.get("d_max") is None:
            continue
        text = (f"$t_r$ = {float(r['t_rupture']):.3g}" if r.get("t_rupture") not in (None, "")
                else f"$d_{{max}}$ = {float(r['d_max']):.2g}")
        ax.annotate(text, (float(r[x]), 0.0), xytext=(0, -14), textcoords="offset points",
                    ha="center", va="top", fontsize=8, gid="strip note")


def critical_marks(docs: Iterable[Mapping[str, Any]], *, x: str, y: str | None,
                   facets: Mapping[str, Any]) -> list[tuple[str, float, float, float, float]]:
    """The critical brackets that belong in one phase-diagram panel.

    docs: parsed ``critical.json`` files. A document belongs when it
    brackets the rupture threshold (``criterion`` "ruptured", the default;
    an onset-of-damage search is not Ca_0), its searched parameter is x or
    y and its configuration has the panel's facet values. Returns ``(axis, at, low, mid, high)``: the bracket runs
    along ``axis`` ("x" or "y") at the other coordinate ``at`` (the
    document's configuration value; 0 on a strip).
    """
    marks = []
    for doc in docs:
        param, cfg = doc.get("parameter"), doc.get("config", {})
        if not doc.get("bracket") or param not in (x, y):
            continue
        if doc.get("criterion", "ruptured") != "ruptured":
            continue
        if not all(config_value(cfg, k) == v for k, v in facets.items()):
            continue
        lo, hi = (float(v) for v in doc["bracket"])
        other = y if param == x else x
        at = config_value(cfg, other) if other else 0.0
        if at is None or not _numeric([at]):
            continue
        marks.append(("x" if param == x else "y", float(at), lo, 0.5 * (lo + hi), hi))
    return marks


# ---------------------------------------------------------------------------
# damage histories and trajectories of several runs
# ---------------------------------------------------------------------------

def _labelled_runs(run_dirs: Sequence[Path], labels: Sequence[str] | None):
    run_dirs = [Path(p) for p in run_dirs]
    labels = list(labels) if labels is not None else [p.name for p in run_dirs]
    if len(labels) != len(run_dirs):
        raise ValueError("labels: one per run directory")
    return list(zip(run_dirs, labels))


def damage_histories(run_dirs: Sequence[Path | str], *, labels: Sequence[str] | None = None,
                     out_dir: Path | str, stem: str = "damage_histories",
                     formats: Sequence[str] = FORMATS) -> list[Path]:
    """``d_max(t)`` of several runs on one axis, with the rupture level.

    The rupture level is each run's ``capsule.rupture_damage`` (0.9 in the
    paper); a run that ruptured ends with a cross at ``t_rupture``.
    """
    runs = _labelled_runs(run_dirs, labels)
    fig, axes = new_figure(size=(6.0, 4.0))
    ax = axes[0, 0]
    levels = set()
    for (run, label), color in zip(runs, colors(len(runs))):
        ts = timeseries(run)
        if ts is None or "d_max" not in ts:
            continue
        ax.plot(ts["t"], ts["d_max"], color=color, label=label)
        levels.add(rupture_level(run_config(run)))
        summary = io.read_json_if_present(run / io.SUMMARY_FILE) or {}
        if summary.get("t_rupture") is not None:
            ax.plot([summary["t_rupture"]], [summary.get("d_max") or ts["d_max"][-1]],
                    marker="X", color=color, markeredgecolor="black", ls="")
    for level in sorted(levels):
        ax.axhline(level, color="#d62728", ls="--", lw=1)
    if levels:
        ax.text(ax.get_xlim()[1], max(levels), "rupture ", color="#d62728", va="bottom",
                ha="right", fontsize=9)
    ax.set_xlabel(quantity_label("t"))
    ax.set_ylabel(quantity_label("d_max"))
    ax.set_ylim(-0.02, 1.05)
    ax.grid(True, alpha=0.3)
    if len(runs) <= MAX_LINES:
        ax.legend(fontsize=8, frameon=False, loc="upper left")
    return save_figure(fig, Path(out_dir) / stem, formats)


#: Kept for callers of the former private name (now :func:`capswim.plots.drawing.field_directions`).
_field_directions = field_directions


def _has_field(cfg: Mapping) -> bool:
    """Whether a run's configuration has a field that acts (a kind and ``A_m > 0``)."""
    return (config_value(cfg, "field.kind") in ("static", "rotating")
            and float(config_value(cfg, "field.amplitude") or 0.0) > 0.0)


def _switch_row(cfg: Mapping, t: np.ndarray) -> int | None:
    """The first row at or after ``field.t_on`` where a field is switched on after the
    start (None without a field, or with one on from the first row)."""
    if not _has_field(cfg):
        return None
    t_on = float(config_value(cfg, "field.t_on") or 0.0)
    rows = np.flatnonzero(t >= t_on)
    return int(rows[0]) if rows.size and t_on > t[0] and rows[0] > 0 else None


def _marker_handles():
    """Legend entries of the marks that every run shares: start, field on, e and b."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], ls="", marker="+", color="0.3", ms=9, label="start"),
            Line2D([], [], ls="", marker="D", color="0.6", mec="black", mew=0.5, ms=6,
                   label="field on ($t_{on}$)"),
            Line2D([], [], color="0.3", lw=1.6, label="e (arrows)"),
            Line2D([], [], color="0.3", lw=0.8, ls="--", alpha=0.6, label="b (thin arrows)")]


def trajectories(run_dirs: Sequence[Path | str], *, labels: Sequence[str] | None = None,
                 out_dir: Path | str, stem: str = "trajectories", arrows: int = 8,
                 formats: Sequence[str] = FORMATS) -> list[Path]:
    """Squirmer paths of several runs projected on the x-y, x-z and y-z planes.

    Arrows show the orientation ``e`` at ``arrows`` instants of each run (and
    the field direction ``b``, dashed, where the run has a field on); the
    dotted circle is the undeformed capsule (radius ``capsule.radius``, at
    the origin); a cross marks the start and a diamond (``gid = "field on"``) the
    position where the field switches on (``field.t_on`` after the start); a run
    with ``field.amplitude = 0`` has no field drawn.
    """
    runs = _labelled_runs(run_dirs, labels)
    planes = [("x", "y"), ("x", "z"), ("y", "z")]
    fig, axes = new_figure(3, 1, size=(4.2, 4.2))
    radius = None
    for (run, label), color in zip(runs, colors(len(runs))):
        ts = timeseries(run)
        if ts is None or not all(k in ts for k in "xyz") or not np.isfinite(ts["x"]).any():
            continue
        cfg = run_config(run)
        radius = radius or config_value(cfg, "capsule.radius")
        picks = np.unique(np.linspace(0, len(ts["t"]) - 1, arrows).astype(int))
        b = field_directions(cfg, ts["t"][picks]) if _has_field(cfg) else None
        on = _switch_row(cfg, ts["t"])
        for ax, (a, c) in zip(axes.flat, planes):
            ax.plot(ts[a], ts[c], color=color, lw=1.2, label=label)
            ax.plot(ts[a][:1], ts[c][:1], marker="+", color=color, ms=9)
            if on is not None:
                ax.plot(ts[a][on], ts[c][on], marker="D", color=color, ms=6, mec="black",
                        mew=0.5, gid="field on")
            if f"e{a}" in ts:
                ax.quiver(ts[a][picks], ts[c][picks], ts[f"e{a}"][picks], ts[f"e{c}"][picks],
                          color=color, angles="xy", scale_units="xy", scale=1.2, width=0.006)
            if b is not None:
                ia, ic = "xyz".index(a), "xyz".index(c)
                ax.quiver(ts[a][picks], ts[c][picks], b[:, ia], b[:, ic], color=color,
                          angles="xy", scale_units="xy", scale=1.2, width=0.003,
                          linestyle="--", alpha=0.6, headwidth=4)
    for ax, (a, c) in zip(axes.flat, planes):
        if radius:
            phi = np.linspace(0, 2 * np.pi, 200)
            ax.plot(radius * np.cos(phi), radius * np.sin(phi), ":", color="grey", lw=1)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(quantity_label(a))
        ax.set_ylabel(quantity_label(c))
        ax.grid(True, alpha=0.3)
    if len(runs) <= MAX_LINES:
        axes[0, 0].legend(handles=axes[0, 0].get_legend_handles_labels()[0] + _marker_handles(),
                          fontsize=8, frameon=False, loc="best")
    return save_figure(fig, Path(out_dir) / stem, formats)


#: A sweep's final damage maps are drawn for at most this many cases (one row each).
MAX_MAPS = 6


def final_damage_maps(run_dirs: Sequence[Path | str], *, labels: Sequence[str] | None = None,
                      out_dir: Path | str, stem: str = "damage_maps",
                      formats: Sequence[str] = FORMATS) -> list[Path]:
    """Where each run's membrane is damaged at its end (at rupture for a run that stopped
    there): one row per run, the (x, y) and (y, z) views and the oblique cutaway of its
    last snapshot (:func:`~capswim.plots.surface.draw_damage_maps`), on one colour scale
    fitted to the largest damage of them all; the row's title gives the run's label,
    state, ``d_max`` and time (``t_rupture`` where it ruptured). Runs without a
    snapshot with a capsule are left out; nothing is written when none is left.
    """
    from matplotlib.figure import Figure

    from .surface import damage_scale, damage_scale_bar, draw_damage_maps, orientation_at

    rows = []
    for run, label in _labelled_runs(run_dirs, labels):
        recs = io.list_snapshots(run)
        snap = io.read_snapshot(recs[-1].path) if recs else {}
        if "capsule" in snap:
            rows.append((run, label, snap))
    if not rows:
        return []
    cfgs = [run_config(run) for run, _, _ in rows]
    top = max(float(np.max(_damage(snap), initial=0.0)) for _, _, snap in rows)
    scale = damage_scale(top, rupture_level(cfgs[0]))
    fig = Figure(figsize=(11.5, 3.5 * len(rows) + 0.4), layout="constrained")
    axes = fig.subplots(len(rows), 3, squeeze=False)
    for ax_row, (run, label, snap), cfg in zip(axes, rows, cfgs):
        draw_damage_maps(ax_row, snap, cfg, scale, orientation_at(timeseries(run), snap["time"]))
        ax_row[0].set_title(_final_title(run, label, snap), fontsize=10, loc="left")
    damage_scale_bar(fig, scale, ax=list(axes.flat))
    return save_figure(fig, Path(out_dir) / stem, formats)


def _damage(snap: Mapping[str, Any]) -> np.ndarray:
    from .drawing import damage_of

    return damage_of(snap["capsule"])


def _final_title(run: Path, label: str, snap: Mapping[str, Any]) -> str:
    summary = io.read_json_if_present(run / io.SUMMARY_FILE) or {}
    d = _damage(snap)
    when = (f"ruptured at t = {summary['t_rupture']:.4g}" if summary.get("t_rupture") is not None
            else f"{summary.get('state', 'no summary')} at t = {snap['time']:.4g}")
    return f"{label}: {when}, $d_{{max}}$ = {d.max():.3g}, {int((d > 0).sum())} elements damaged"


# ---------------------------------------------------------------------------
# critical search
# ---------------------------------------------------------------------------

def critical_plot(critical_dir: Path | str, *, out_dir: Path | str | None = None,
                  formats: Sequence[str] = FORMATS) -> list[Path]:
    """The runs of a critical search: state against the searched value, by round
    (top: the end points, then each round of K candidates; with the eager
    schedule each batch of values started together).

    The shaded band is the final bracket, the vertical line its midpoint.
    """
    critical_dir = Path(critical_dir)
    doc = io.read_json_if_present(critical_dir / io.CRITICAL_FILE)
    if doc is None:
        raise ValueError(f"{critical_dir}: no readable critical.json")
    param = doc["parameter"]
    fig, axes = new_figure(size=(6.0, 3.6))
    ax = axes[0, 0]
    runs = doc.get("runs", [])
    seen = set()
    for k, r in enumerate(runs):
        state = state_of(r)
        seen.add(state)
        st = STATE_STYLE[state]
        ax.scatter([r[param]], [r.get("round", k)], marker=st["marker"], color=st["color"],
                   s=60, edgecolors="black", linewidths=0.5, zorder=3)
    if doc.get("bracket"):
        lo, hi = doc["bracket"]
        ax.axvspan(lo, hi, color="grey", alpha=0.25, lw=0)
        ax.axvline(0.5 * (lo + hi), color="black", lw=1)
        what = {"damaged": "onset of damage: "}.get(doc.get("criterion", "ruptured"), "")
        ax.set_title(f"{what}${symbol(param)}_0$ in ({lo:.4g}, {hi:.4g}], "
                     f"estimate {0.5 * (lo + hi):.4g}", fontsize=10)
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel(axis_label(param))
    ax.set_ylabel("batch started in (0: end points)" if doc.get("schedule") == "eager"
                  else "round of the search (0: end points)")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    last = max((r.get("round", k) for k, r in enumerate(runs)), default=0)
    ax.set_ylim(last + 0.5, -0.5)                   # top down, whole rounds only
    ax.grid(True, alpha=0.3)
    fig.legend(handles=state_handles([s for s in STATE_STYLE if s in seen]), fontsize=8,
               frameon=False, loc="outside right upper")
    out = Path(out_dir) if out_dir else critical_dir / io.PLOTS_DIR
    paths = save_figure(fig, out / "critical", formats)
    dirs = [critical_dir / io.RUNS_DIR / r["name"] for r in sorted(runs, key=lambda r: r[param])]
    dirs = [d for d in dirs if d.is_dir()]
    if dirs:
        paths += damage_histories(dirs, out_dir=out, formats=formats)
    return paths


# ---------------------------------------------------------------------------
# every figure of a directory
# ---------------------------------------------------------------------------

def _select_cases(sweep_dir: Path, rows: list[dict], names: Sequence[str] | None) -> list[dict]:
    if names:
        by = {r["name"]: r for r in rows}
        missing = [n for n in names if n not in by]
        if missing:
            raise ValueError(f"--cases: no case {', '.join(missing)} in {sweep_dir}")
        return [by[n] for n in names]
    done = [r for r in rows if (sweep_dir / io.CASES_DIR / r["name"] / io.TIMESERIES_FILE).exists()]
    if len(done) > MAX_LINES:
        picks = np.unique(np.linspace(0, len(done) - 1, MAX_LINES).astype(int))
        done = [done[i] for i in picks]
    return done


def case_label(row: Mapping[str, Any], varied: Sequence[str]) -> str:
    """Legend text of a case: its swept values with their symbols (``$\\beta$ = -3, $Ca$ = 0.1``)."""
    return ", ".join(f"${symbol(k)}$ = {row[k]:g}" if _numeric([row[k]]) else f"${symbol(k)}$ = {row[k]}"
                     for k in varied)


def plot_sweep(sweep_dir: Path | str, *, x: str | None = None, y: str | None = None,
               cases: Sequence[str] | None = None, times: Sequence[float] | None = None,
               critical: Iterable[Path | str] = (), out_dir: Path | str | None = None,
               formats: Sequence[str] = FORMATS) -> list[Path]:
    """All figures of a sweep directory (see the module docstring)."""
    sweep_dir = Path(sweep_dir)
    out = Path(out_dir) if out_dir else sweep_dir / io.PLOTS_DIR
    paths = phase_diagram(sweep_dir, x=x, y=y, critical=critical, out_dir=out, formats=formats)
    varied, rows = _sweep_rows(sweep_dir)
    chosen = _select_cases(sweep_dir, rows, cases)
    if chosen:
        dirs = [sweep_dir / io.CASES_DIR / r["name"] for r in chosen]
        labels = [case_label(r, varied) for r in chosen]
        paths += damage_histories(dirs, labels=labels, out_dir=out, formats=formats)
        swimming = [(d, lab) for d, lab in zip(dirs, labels)
                    if config_value(run_config(d), "squirmer.enabled") is not False]
        if swimming:
            paths += trajectories([d for d, _ in swimming], labels=[lab for _, lab in swimming],
                                  out_dir=out, formats=formats)
        if len(dirs) <= MAX_MAPS:
            paths += final_damage_maps(dirs, labels=labels, out_dir=out, formats=formats)
        if times:
            for d in dirs:
                paths += damage_fields(d, times=times, out_dir=out, strict=False,
                                       stem=f"damage_field_{d.name}", formats=formats)
    return paths


def plot_directory(path: Path | str, *, x: str | None = None, y: str | None = None,
                   cases: Sequence[str] | None = None, times: Sequence[float] | None = None,
                   critical: Iterable[Path | str] = (), out_dir: Path | str | None = None,
                   formats: Sequence[str] = FORMATS) -> list[Path]:
    """Every figure of a run, sweep or critical-search directory; the files written."""
    path = Path(path)
    kind = _kind(path)
    if critical:
        _critical_docs(path, critical)            # every --critical PATH exists and reads
    if kind == "sweep":
        return plot_sweep(path, x=x, y=y, cases=cases, times=times, critical=critical,
                          out_dir=out_dir, formats=formats)
    if kind == "critical":
        return critical_plot(path, out_dir=out_dir, formats=formats)
    fields = damage_fields(path, times=times, out_dir=out_dir, formats=formats) if times else []
    return list(plot_run(path, out_dir=out_dir, times=times)) + fields

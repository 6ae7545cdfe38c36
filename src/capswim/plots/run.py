"""Figures of one run, made from its run directory only (never from live state).

Each ``*_figure(run_dir)`` returns a :class:`matplotlib.figure.Figure`
built from ``config.toml``, ``summary.json``, ``timeseries.csv`` and the
snapshots; :func:`plot_run` saves them all under ``plots/`` as PNG and PDF.
:func:`damage_fields` draws the damage on the membrane at chosen times.

Lengths in squirmer radii a_s, time in a_s / U0 (docs/model.md section 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .. import io
from ..config import load_config
from .drawing import (FORMATS, colors, cross_section, damage_colorbar, damage_of, draw_damage,
                      field_directions, new_figure, opposite_view, run_config, save_figure,
                      view_towards_damage)

__all__ = ["plot_run", "trajectory_figure", "damage_figure", "capsule_figure", "damage_fields",
           "damage_fields_figure"]


def _has_column(ts: dict, *names: str) -> bool:
    return all(n in ts and np.isfinite(ts[n]).any() for n in names)


def _nearest_snapshots(records: Sequence[io.SnapshotRecord], times: Sequence[float] | None,
                       default: int = 3) -> list[io.SnapshotRecord]:
    """The snapshots nearest to ``times`` (each once, in time order); ``default`` evenly
    spread ones (first and last included) when ``times`` is None."""
    if not records:
        return []
    if times is None:
        picks = np.unique(np.linspace(0, len(records) - 1, min(default, len(records))).round())
        return [records[int(i)] for i in picks]
    chosen = {min(records, key=lambda r: abs(r.time - t)).index: None for t in times}
    return [r for r in records if r.index in chosen]


def _outlines(run_dir: Path, times: Sequence[float] | None) -> list[tuple[float, dict]]:
    """``(time, {"capsule": (points, cells), "squirmer": (points, cells)})`` of the
    snapshots nearest ``times`` (bodies absent from a snapshot left out)."""
    out = []
    for rec in _nearest_snapshots(io.list_snapshots(run_dir), times):
        snap = io.read_snapshot(rec.path)
        out.append((rec.time, {b: (snap[b]["points"], snap[b]["cells"]) for b in io.BODIES
                               if b in snap}))
    return out


def trajectory_figure(run_dir: str | Path, *, arrows: int = 12,
                      outline_times: Sequence[float] | None = None) -> Figure:
    """Squirmer centre projected on the x-y, x-z and y-z planes, with orientation arrows
    and the capsule's cross-sections at a few times.

    The path is ``(x, y, z)`` of the time series; ``arrows`` evenly spaced
    rows draw ``e = (ex, ey, ez)`` (length 1 a_s) and, where the run has a
    field on, the field direction ``b`` (dashed, docs/model.md section 6);
    the grey circle is the reference capsule (radius ``capsule.radius``,
    centred at the origin), and the dashed line the capsule centroid
    ``(cx, cy, cz)`` when present. The capsule (and squirmer) outlines are
    their cross-sections by each panel's plane through the squirmer centre
    (the capsule centroid without a squirmer), from the snapshots nearest
    ``outline_times`` (default: the first, middle and last snapshots),
    coloured by time; each outline line has ``gid = "outline <body> <t>"``.
    """
    from matplotlib.collections import LineCollection

    run_dir = Path(run_dir)
    config = load_config(run_dir / io.CONFIG_FILE)
    ts = io.read_timeseries(run_dir / io.TIMESERIES_FILE)
    if not _has_column(ts, "x", "y", "z"):
        raise ValueError(f"run_dir: {str(run_dir)!r} has no squirmer trajectory (x, y, z)")
    fig = Figure(figsize=(13.5, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    pos = np.column_stack([ts["x"], ts["y"], ts["z"]])
    ori = np.column_stack([ts[c] if c in ts else np.zeros(len(pos)) for c in ("ex", "ey", "ez")])
    pick = np.unique(np.linspace(0, len(pos) - 1, max(2, arrows)).round().astype(int))
    b = field_directions(run_config(run_dir), ts["t"][pick])
    centroid = (np.column_stack([ts["cx"], ts["cy"], ts["cz"]])
                if _has_column(ts, "cx", "cy", "cz") else None)
    outlines = _outlines(run_dir, outline_times)
    shades = colors(len(outlines))
    a_c = config.capsule.radius
    circle = np.linspace(0.0, 2.0 * np.pi, 200)
    for ax, (i, j), names in zip(axes, [(0, 1), (0, 2), (1, 2)], [("x", "y"), ("x", "z"), ("y", "z")]):
        if config.capsule.enabled:
            ax.plot(a_c * np.cos(circle), a_c * np.sin(circle), color="0.6", lw=1.0,
                    label="capsule (reference)")
        if centroid is not None:
            ax.plot(centroid[:, i], centroid[:, j], "--", color="tab:green", lw=1.0,
                    label="capsule centroid")
        axis = 3 - i - j                                  # the axis normal to this panel
        for (t, bodies), shade in zip(outlines, shades):
            centre = bodies["squirmer" if "squirmer" in bodies else "capsule"][0].mean(axis=0)
            for body, (pts, cells) in bodies.items():
                segs = cross_section(pts, cells, axis=axis, level=float(centre[axis]))
                ax.add_collection(LineCollection(segs, colors=[shade], lw=1.0 if body == "capsule"
                                                 else 0.8, gid=f"outline {body} {t!r}"))
        ax.plot(pos[:, i], pos[:, j], color="tab:blue", lw=1.5, label="squirmer centre")
        ax.plot(pos[0, i], pos[0, j], "o", color="tab:blue", ms=4)
        ax.quiver(pos[pick, i], pos[pick, j], ori[pick, i], ori[pick, j], angles="xy",
                  scale_units="xy", scale=1.0, width=0.006, color="tab:red", label="e")
        if b is not None:
            ax.quiver(pos[pick, i], pos[pick, j], b[:, i], b[:, j], angles="xy", scale_units="xy",
                      scale=1.0, width=0.004, color="tab:purple", alpha=0.7, label="b (field)")
        ax.set_xlabel(f"{names[0]} / a_s")
        ax.set_ylabel(f"{names[1]} / a_s")
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
    if outlines:
        from matplotlib.lines import Line2D

        handles, _ = axes[0].get_legend_handles_labels()
        handles += [Line2D([], [], color=c, lw=1.0, label=f"outline at t = {t:.3g}")
                    for (t, _), c in zip(outlines, shades)]
    else:
        handles, _ = axes[0].get_legend_handles_labels()
    fig.legend(handles=handles, loc="outside right upper", fontsize="small", frameon=False)
    fig.suptitle(f"Squirmer trajectory, t = 0 to {ts['t'][-1]:.3g}")
    return fig


def damage_figure(run_dir: str | Path) -> Figure:
    """Largest element damage ``d_max(t)``, with the rupture level and the rupture time.

    The dotted horizontal line is ``capsule.rupture_damage``; the dashed
    vertical line (``gid = "t_rupture"``) and the cross on it mark
    ``t_rupture`` of ``summary.json``; the dash-dotted vertical line
    (``gid = "t_damage"``) the first row with ``d_max > 0`` (the onset of
    damage, where ``w`` first exceeds ``Y_D``; docs/model.md section 7).
    """
    run_dir = Path(run_dir)
    config = load_config(run_dir / io.CONFIG_FILE)
    ts = io.read_timeseries(run_dir / io.TIMESERIES_FILE)
    if not _has_column(ts, "t", "d_max"):
        raise ValueError(f"run_dir: {str(run_dir)!r} has no damage history (d_max)")
    summary_path = run_dir / io.SUMMARY_FILE
    t_rupture = io.read_json(summary_path).get("t_rupture") if summary_path.is_file() else None
    level = config.capsule.rupture_damage
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    ax.plot(ts["t"], ts["d_max"], color="tab:red", lw=1.5, label="d_max")
    ax.axhline(level, color="0.4", ls=":", lw=1.0, label=f"rupture (d = {level:g})")
    damaged = np.flatnonzero(np.nan_to_num(ts["d_max"]) > 0.0)
    if damaged.size:
        t_damage = float(ts["t"][damaged[0]])
        ax.axvline(t_damage, color="tab:orange", ls="-.", lw=1.0, gid="t_damage",
                   label=f"first row with d_max > 0: t = {t_damage:.4g}")
    if t_rupture is not None:
        ax.axvline(t_rupture, color="0.4", ls="--", lw=1.0, gid="t_rupture",
                   label=f"t_rupture = {t_rupture:.4g}")
        ax.plot([t_rupture], [level], marker="X", ms=9, color="tab:red", markeredgecolor="black",
                ls="")
    ax.set_xlabel("t U0 / a_s")
    ax.set_ylabel("d_max")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="upper left", fontsize="small")
    return fig


def capsule_figure(run_dir: str | Path, *, snapshot: int = -1) -> Figure:
    """The capsule at a snapshot (default the last) coloured by element damage, with the squirmer."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    run_dir = Path(run_dir)
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError(f"run_dir: {str(run_dir)!r} has no snapshots")
    snap = io.read_snapshot(records[snapshot].path)
    if "capsule" not in snap:
        raise ValueError(f"run_dir: {str(run_dir)!r} has no capsule in its snapshots")
    cap = snap["capsule"]
    damage = cap["cell_data"].get("damage", np.zeros(len(cap["cells"])))
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    tris = cap["points"][cap["cells"]]
    draw_damage(ax, cap["points"], cap["cells"], damage, edgecolors="0.3", linewidths=0.1,
                alpha=0.55)
    if "squirmer" in snap:
        sq = snap["squirmer"]
        ax.add_collection3d(Poly3DCollection(sq["points"][sq["cells"]], facecolors="tab:blue",
                                             edgecolors="none", alpha=0.9))
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    mid, half = (lo + hi) / 2.0, (hi - lo).max() / 2.0
    ax.set(xlim=(mid[0] - half, mid[0] + half), ylim=(mid[1] - half, mid[1] + half),
           zlim=(mid[2] - half, mid[2] + half), xlabel="x / a_s", ylabel="y / a_s", zlabel="z / a_s")
    ax.set_box_aspect((1.0, 1.0, 1.0))
    damage_colorbar(fig, ax, label="damage d")
    ax.set_title(f"Capsule at t = {snap['time']:.4g} (max d = {float(np.max(damage, initial=0.0)):.3g})")
    return fig


def plot_run(run_dir: str | Path, *, out_dir: str | Path | None = None,
             times: Sequence[float] | None = None) -> list[Path]:
    """Make every figure the run directory has data for, under ``out_dir`` (default ``<run_dir>/plots/``).

    ``trajectory`` (needs the squirmer; capsule outlines at the snapshots
    nearest ``times``, default first, middle and last), ``damage`` and
    ``capsule`` (need the capsule), each as PNG and PDF. Returns the paths
    written.
    """
    run_dir = Path(run_dir)
    if not (run_dir / io.CONFIG_FILE).is_file():
        raise ValueError(f"run_dir: {str(run_dir)!r} is not a capswim run directory "
                         f"(no {io.CONFIG_FILE})")
    config = load_config(run_dir / io.CONFIG_FILE)
    makers = []
    if config.squirmer.enabled:
        makers.append(("trajectory", lambda d: trajectory_figure(d, outline_times=times)))
    if config.capsule.enabled:
        makers += [("damage", damage_figure), ("capsule", capsule_figure)]
    paths: list[Path] = []
    for name, make in makers:
        paths += save_figure(make(run_dir), Path(out_dir or run_dir / io.PLOTS_DIR) / name)
    return paths


def damage_fields_figure(run_dir: Path | str, *, times: Sequence[float]) -> Figure:
    """The damage ``d_e`` on the membrane at chosen times, in two views (docs/model.md section 9.2).

    One column per time: the snapshot nearest the requested time (its time
    in the title), coloured by element damage from 0 to 1. Top row: seen
    from the side of the most damaged element of the most damaged snapshot
    (where rupture starts; the contact side in a swimming run); bottom row:
    from the opposite side (:func:`~capswim.plots.drawing.opposite_view`).
    """
    run_dir = Path(run_dir)
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError(f"{run_dir}: no snapshots to draw the damage field from")
    times = list(times)
    if not times:
        raise ValueError("times: give at least one time")
    chosen = [min(records, key=lambda r: abs(r.time - t)) for t in times]
    fig, axes = new_figure(len(chosen), 2, size=(3.8, 3.6), subplot_kw={"projection": "3d"})
    bodies = []
    for rec in chosen:
        body = io.read_snapshot(rec.path).get("capsule")
        if body is None:
            raise ValueError(f"{rec.path}: no capsule in this snapshot")
        bodies.append((body["points"], body["cells"], damage_of(body)))
    # one view for every panel of a row: towards the most damaged element of the most damaged one
    worst = max(bodies, key=lambda b: b[2].max())
    views = [view_towards_damage(*worst)]
    views.append(opposite_view(*views[0]))
    for row, (elev, azim), side in zip(axes, views, ("damaged side", "opposite side")):
        for ax, rec, (pts, cells, d) in zip(row, chosen, bodies):
            centroid = pts.mean(axis=0)
            draw_damage(ax, pts, cells, d, edgecolors=(0, 0, 0, 0.15), linewidths=0.2)
            r = float(np.abs(pts - centroid).max())
            for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centroid):
                setlim(c - r, c + r)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=elev, azim=azim)
            ax.set_title(f"t = {rec.time:.3g}, $d_{{max}}$ = {d.max():.2f} ({side})", fontsize=9)
            ax.set_axis_off()
    damage_colorbar(fig, list(axes.flat))
    return fig


def damage_fields(run_dir: Path | str, *, times: Sequence[float], out_dir: Path | str | None = None,
                  stem: str = "damage_field", formats: Sequence[str] = FORMATS) -> list[Path]:
    """:func:`damage_fields_figure` saved as ``<out_dir>/<stem>.png`` and ``.pdf``
    (default ``out_dir``: ``<run_dir>/plots``); the paths written."""
    run_dir = Path(run_dir)
    fig = damage_fields_figure(run_dir, times=times)
    return save_figure(fig, Path(Path(out_dir) if out_dir else run_dir / "plots") / stem, formats)

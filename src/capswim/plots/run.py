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
from .drawing import (FORMATS, damage_colorbar, damage_of, draw_damage, new_figure, save_figure,
                      view_towards_damage)

__all__ = ["plot_run", "trajectory_figure", "damage_figure", "capsule_figure", "damage_fields"]


def _has_column(ts: dict, *names: str) -> bool:
    return all(n in ts and np.isfinite(ts[n]).any() for n in names)


def trajectory_figure(run_dir: str | Path, *, arrows: int = 12) -> Figure:
    """Squirmer centre projected on the x-y, x-z and y-z planes, with orientation arrows.

    The path is ``(x, y, z)`` of the time series; ``arrows`` evenly spaced
    rows draw ``e = (ex, ey, ez)`` (length 1 a_s); the circle is the
    reference capsule (radius ``capsule.radius``, centred at the origin),
    and the dashed line the capsule centroid ``(cx, cy, cz)`` when present.
    """
    run_dir = Path(run_dir)
    config = load_config(run_dir / io.CONFIG_FILE)
    ts = io.read_timeseries(run_dir / io.TIMESERIES_FILE)
    if not _has_column(ts, "x", "y", "z"):
        raise ValueError(f"run_dir: {str(run_dir)!r} has no squirmer trajectory (x, y, z)")
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    pos = np.column_stack([ts["x"], ts["y"], ts["z"]])
    ori = np.column_stack([ts[c] if c in ts else np.zeros(len(pos)) for c in ("ex", "ey", "ez")])
    pick = np.unique(np.linspace(0, len(pos) - 1, max(2, arrows)).round().astype(int))
    centroid = (np.column_stack([ts["cx"], ts["cy"], ts["cz"]])
                if _has_column(ts, "cx", "cy", "cz") else None)
    a_c = config.capsule.radius
    circle = np.linspace(0.0, 2.0 * np.pi, 200)
    for ax, (i, j), names in zip(axes, [(0, 1), (0, 2), (1, 2)], [("x", "y"), ("x", "z"), ("y", "z")]):
        if config.capsule.enabled:
            ax.plot(a_c * np.cos(circle), a_c * np.sin(circle), color="0.6", lw=1.0,
                    label="capsule (reference)")
        if centroid is not None:
            ax.plot(centroid[:, i], centroid[:, j], "--", color="tab:green", lw=1.0,
                    label="capsule centroid")
        ax.plot(pos[:, i], pos[:, j], color="tab:blue", lw=1.5, label="squirmer centre")
        ax.plot(pos[0, i], pos[0, j], "o", color="tab:blue", ms=4)
        ax.quiver(pos[pick, i], pos[pick, j], ori[pick, i], ori[pick, j], angles="xy",
                  scale_units="xy", scale=1.0, width=0.006, color="tab:red", label="e")
        ax.set_xlabel(f"{names[0]} / a_s")
        ax.set_ylabel(f"{names[1]} / a_s")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(loc="upper left", fontsize="small")
    fig.suptitle(f"Squirmer trajectory, t = 0 to {ts['t'][-1]:.3g}")
    return fig


def damage_figure(run_dir: str | Path) -> Figure:
    """Largest element damage ``d_max(t)``, with the rupture level and the rupture time."""
    run_dir = Path(run_dir)
    config = load_config(run_dir / io.CONFIG_FILE)
    ts = io.read_timeseries(run_dir / io.TIMESERIES_FILE)
    if not _has_column(ts, "t", "d_max"):
        raise ValueError(f"run_dir: {str(run_dir)!r} has no damage history (d_max)")
    summary_path = run_dir / io.SUMMARY_FILE
    t_rupture = io.read_json(summary_path).get("t_rupture") if summary_path.is_file() else None
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    ax.plot(ts["t"], ts["d_max"], color="tab:red", lw=1.5, label="d_max")
    ax.axhline(config.capsule.rupture_damage, color="0.4", ls=":", lw=1.0,
               label=f"rupture (d = {config.capsule.rupture_damage:g})")
    if t_rupture is not None:
        ax.axvline(t_rupture, color="0.4", ls="--", lw=1.0, label=f"t_rupture = {t_rupture:.4g}")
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


def plot_run(run_dir: str | Path, *, out_dir: str | Path | None = None) -> list[Path]:
    """Make every figure the run directory has data for, under ``out_dir`` (default ``<run_dir>/plots/``).

    ``trajectory`` (needs the squirmer), ``damage`` and ``capsule`` (need the
    capsule), each as PNG and PDF. Returns the paths written.
    """
    run_dir = Path(run_dir)
    if not (run_dir / io.CONFIG_FILE).is_file():
        raise ValueError(f"run_dir: {str(run_dir)!r} is not a capswim run directory "
                         f"(no {io.CONFIG_FILE})")
    config = load_config(run_dir / io.CONFIG_FILE)
    makers = []
    if config.squirmer.enabled:
        makers.append(("trajectory", trajectory_figure))
    if config.capsule.enabled:
        makers += [("damage", damage_figure), ("capsule", capsule_figure)]
    paths: list[Path] = []
    for name, make in makers:
        paths += save_figure(make(run_dir), Path(out_dir or run_dir / io.PLOTS_DIR) / name)
    return paths


def damage_fields(run_dir: Path | str, *, times: Sequence[float], out_dir: Path | str | None = None,
                  stem: str = "damage_field", formats: Sequence[str] = FORMATS) -> list[Path]:
    """The damage ``d_e`` on the membrane at chosen times, one panel per time.

    Each panel shows the snapshot nearest the requested time (its time in
    the title), coloured by element damage from 0 to 1; every panel is seen
    from the side of the most damaged element of the most damaged snapshot
    (where rupture starts).
    """
    run_dir = Path(run_dir)
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError(f"{run_dir}: no snapshots to draw the damage field from")
    times = list(times)
    if not times:
        raise ValueError("times: give at least one time")
    chosen = [min(records, key=lambda r: abs(r.time - t)) for t in times]
    fig, axes = new_figure(len(chosen), 1, size=(3.8, 3.8), subplot_kw={"projection": "3d"})
    bodies = []
    for rec in chosen:
        body = io.read_snapshot(rec.path).get("capsule")
        if body is None:
            raise ValueError(f"{rec.path}: no capsule in this snapshot")
        bodies.append((body["points"], body["cells"], damage_of(body)))
    # one view for every panel: towards the most damaged element of the most damaged one
    worst = max(bodies, key=lambda b: b[2].max())
    elev, azim = view_towards_damage(*worst)
    for ax, rec, (pts, cells, d) in zip(axes.flat, chosen, bodies):
        centroid = pts.mean(axis=0)
        draw_damage(ax, pts, cells, d, edgecolors=(0, 0, 0, 0.15), linewidths=0.2)
        r = float(np.abs(pts - centroid).max())
        for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centroid):
            setlim(c - r, c + r)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(f"t = {rec.time:.3g}, $d_{{max}}$ = {d.max():.2f}", fontsize=10)
        ax.set_axis_off()
    damage_colorbar(fig, list(axes.flat))
    return save_figure(fig, Path(Path(out_dir) if out_dir else run_dir / "plots") / stem, formats)

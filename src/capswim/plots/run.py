"""Figures of one run, made from its run directory only (never from live state).

Each ``*_figure(run_dir)`` returns a :class:`matplotlib.figure.Figure`
built from ``config.toml``, ``summary.json``, ``timeseries.csv`` and the
snapshots; :func:`plot_run` saves them all under ``plots/`` as PNG and PDF.
:func:`damage_fields` draws the damage maps (:mod:`~capswim.plots.surface`) at chosen times.

Lengths in squirmer radii a_s, time in a_s / U0 (docs/model.md section 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .. import io
from ..config import load_config
from ..membrane import membrane_state
from .drawing import (FORMATS, colors, cross_section, damage_of, field_directions, quantity_label,
                      run_config, save_figure, timeseries)
from .surface import (damage_scale_bar, draw_damage_maps, map_views, orientation_at, run_scale,
                      w_ratio_of)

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
        ax.set_xlabel(quantity_label(names[0]))
        ax.set_ylabel(quantity_label(names[1]))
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
    ax.set_xlabel(quantity_label("t"))
    ax.set_ylabel(quantity_label("d_max"))
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="upper left", fontsize="small")
    return fig


def capsule_figure(run_dir: str | Path, *, snapshot: int = -1) -> Figure:
    """Damage maps of the capsule at a snapshot (default the last): the (x, y) and (y, z)
    views and the oblique cutaway (:func:`~capswim.plots.surface.map_views`).

    Colours: :class:`~capswim.plots.surface.DamageScale` fitted to the run
    (undamaged elements grey by ``w_max / Y_D``, damage from 0 to a round
    number >= the run's ``d_max``, the rupture level on the colour bar); the
    damaged patch outlined; the squirmer and its swimming direction ``e``.
    """
    run_dir = Path(run_dir)
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError(f"run_dir: {str(run_dir)!r} has no snapshots")
    rec = records[snapshot]
    snap = io.read_snapshot(rec.path)
    if "capsule" not in snap:
        raise ValueError(f"run_dir: {str(run_dir)!r} has no capsule in its snapshots")
    cfg = run_config(run_dir)
    scale = run_scale(records, cfg)
    fig = Figure(figsize=(12.0, 4.3), layout="constrained")
    axes = fig.subplots(1, 3)
    e = orientation_at(timeseries(run_dir), rec.time)
    draw_damage_maps(axes, snap, cfg, scale, e)
    damage_scale_bar(fig, scale, ax=list(axes), ratio=w_ratio_of(snap["capsule"], cfg) is not None)
    fig.suptitle(_map_title(snap, scale, cfg), fontsize=11)
    return fig


def _map_title(snap: dict, scale, cfg: dict) -> str:
    """Time, state, d_max and damaged elements; undamaged: how close to the onset it came."""
    d = damage_of(snap["capsule"])
    state = membrane_state(float(d.max(initial=0.0)), rupture_damage=scale.rupture)
    title = (f"Capsule at t = {snap['time']:.4g} a_s/U0: {state}, $d_{{max}}$ = "
             f"{float(d.max(initial=0.0)):.3g}, {int((d > 0).sum())} of {d.size} elements damaged")
    ratio = w_ratio_of(snap["capsule"], cfg)
    if state == "undamaged" and ratio is not None:
        title += f" (largest $w_{{max}} / Y_D$ = {float(ratio.max(initial=0.0)):.2f})"
    return title


def plot_run(run_dir: str | Path, *, out_dir: str | Path | None = None,
             times: Sequence[float] | None = None) -> list[Path]:
    """Make every figure the run directory has data for, under ``out_dir`` (default ``<run_dir>/plots/``).

    ``trajectory`` (needs the squirmer; capsule outlines at the snapshots
    nearest ``times``, default first, middle and last), ``damage``
    (``d_max(t)``) and ``capsule`` (the damage maps of the last snapshot,
    :func:`capsule_figure`; both need the capsule), each as PNG and PDF.
    Returns the paths written.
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


def _check_times(times: Sequence[float], records: Sequence[io.SnapshotRecord]) -> None:
    """ValueError (one line) for a time that is not a number or lies outside the snapshots."""
    lo, hi = records[0].time, records[-1].time
    slack = 0.5 * (hi - lo) / max(1, len(records) - 1)
    for t in times:
        if not (isinstance(t, (int, float)) and math.isfinite(t)):
            raise ValueError(f"--times: {t!r} is not a number; give times in a_s/U0 from "
                             f"{lo:.4g} to {hi:.4g}")
        if not lo - slack <= t <= hi + slack:
            raise ValueError(f"--times: {t:g} is outside the run's snapshots; give times from "
                             f"{lo:.4g} to {hi:.4g} (a_s/U0)")


def damage_fields_figure(run_dir: Path | str, *, times: Sequence[float],
                         strict: bool = True) -> Figure:
    """Damage maps of the membrane at chosen times (docs/model.md section 9.2).

    One row per time (the snapshot nearest it, its time and ``d_max`` in the
    row's title): the (x, y) view, the (y, z) view and the oblique cutaway
    (seen from the side opposite the most damaged element of the last chosen
    snapshot, the same for every row), coloured on one
    :class:`~capswim.plots.surface.DamageScale` fitted to the run, the
    damaged patch outlined, the squirmer and its swimming direction drawn.
    strict: a time outside the snapshots (by more than half their spacing)
    is a ValueError; else the nearest snapshot is drawn (a sweep's cases
    that ruptured early).
    """
    run_dir = Path(run_dir)
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError(f"{run_dir}: no snapshots to draw the damage field from")
    times = list(times)
    if not times:
        raise ValueError("times: give at least one time")
    if strict:
        _check_times(times, records)
    chosen = _nearest_snapshots(records, times)
    snaps = [io.read_snapshot(rec.path) for rec in chosen]
    for rec, snap in zip(chosen, snaps):
        if "capsule" not in snap:
            raise ValueError(f"{rec.path}: no capsule in this snapshot")
    cfg, ts = run_config(run_dir), timeseries(run_dir)
    scale = run_scale(records, cfg)
    worst = snaps[-1]["capsule"]
    views = map_views(worst["points"], worst["cells"], damage_of(worst))
    fig = Figure(figsize=(11.5, 3.6 * len(snaps) + 0.4), layout="constrained")
    axes = fig.subplots(len(snaps), 3, squeeze=False)
    for row, rec, snap in zip(axes, chosen, snaps):
        draw_damage_maps(row, snap, cfg, scale, orientation_at(ts, rec.time), views)
        d = damage_of(snap["capsule"])
        row[1].set_title(f"t = {rec.time:.4g}: $d_{{max}}$ = {d.max():.3g}, "
                         f"{int((d > 0).sum())} elements damaged", fontsize=10)
    damage_scale_bar(fig, scale, ax=list(axes.flat),
                     ratio=w_ratio_of(snaps[0]["capsule"], cfg) is not None)
    return fig


def damage_fields(run_dir: Path | str, *, times: Sequence[float], out_dir: Path | str | None = None,
                  stem: str = "damage_field", formats: Sequence[str] = FORMATS,
                  strict: bool = True) -> list[Path]:
    """:func:`damage_fields_figure` saved as ``<out_dir>/<stem>.png`` and ``.pdf``
    (default ``out_dir``: ``<run_dir>/plots``); the paths written."""
    run_dir = Path(run_dir)
    fig = damage_fields_figure(run_dir, times=times, strict=strict)
    return save_figure(fig, Path(Path(out_dir) if out_dir else run_dir / io.PLOTS_DIR) / stem, formats)

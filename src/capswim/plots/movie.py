"""Movies of a run: the damage maps of the capsule, the squirmer, e and b, and d_max(t) growing.

:func:`write_movie` (``capswim movie RUN_DIR``) renders one frame per
snapshot (every ``every``-th; frames = ceil(snapshots / every)), each a
:func:`frame_figure` of the snapshot, and encodes them as an MP4 through
imageio-ffmpeg (H.264), or as a GIF (imageio's pillow plugin) where no
ffmpeg encoder is present or the output name ends in ``.gif``. The movie is
written to a temporary file in the output folder and renamed when complete,
so an interrupted render never leaves a truncated movie under its name.

Frames read the run directory only (snapshots, ``config.toml``,
``timeseries.csv``), never live state. Units: lengths in a_s, time in
a_s/U0 (docs/model.md section 1). Colours: one
:class:`~capswim.plots.surface.DamageScale` fitted to the run (its last
snapshot's d_max) for every frame, and one set of views (those of the last
snapshot), so that the patch is seen to grow. The quick demo (11 snapshots)
gives 11 frames; one frame per output row needs a snapshot per row
(``run.snapshot_interval = run.output_interval``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from .. import io
from ..membrane import membrane_state
from .drawing import (damage_of, field_directions, quantity_label, run_config, rupture_level,
                      timeseries)
from .surface import (VIEWS, DamageScale, View, damage_scale, damage_scale_bar, draw_arrow,
                      draw_damage_maps, map_views, run_scale, w_ratio_of)

__all__ = ["write_movie", "frame_figure", "frame_title", "map_views_of", "figure_pixels",
           "ffmpeg_available", "movie_records", "default_fps", "FRAME_SIZE", "MOVIE_FILE"]

#: Default movie file, under the run directory.
MOVIE_FILE = f"{io.PLOTS_DIR}/movie.mp4"
#: Frame size in inches at 100 dpi (1120 x 640 pixels: multiples of H.264's 16-pixel blocks).
FRAME_SIZE = (11.2, 6.4)
_FIELD = "#9467bd"                 # tab:purple, the field direction b
_SQUIRMER_LINE = "#3a6ea5"
_DPI = 100
_log = logging.getLogger("capswim.movie")


def ffmpeg_available() -> bool:
    """Whether imageio-ffmpeg finds an ffmpeg executable (its bundled one or the system's)."""
    try:
        import imageio_ffmpeg

        return bool(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError, OSError):
        return False


def movie_records(run_dir: str | Path, *, every: int = 1) -> list[io.SnapshotRecord]:
    """The snapshots a movie of ``run_dir`` shows: every ``every``-th, from the first.

    ValueError (one line, naming what is wrong) for a directory that is not
    a run directory, one without snapshots, or ``every < 1``.
    """
    run_dir = Path(run_dir)
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        raise ValueError(f"--every: expected an integer >= 1, got {every!r}")
    if not (run_dir / io.CONFIG_FILE).is_file():
        raise ValueError(f"RUN_DIR: {str(run_dir)!r} is not a capswim run directory "
                         f"(no {io.CONFIG_FILE})")
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError(f"RUN_DIR: {str(run_dir)!r} has no snapshots to make a movie of "
                         f"(run.snapshot_interval sets how often a run writes them)")
    return records[::every]


def frame_figure(snap: Mapping[str, Any], *, e: np.ndarray | None = None, b: np.ndarray | None = None,
                 title: str = "", scale: DamageScale | None = None, cfg: Mapping | None = None,
                 ts: Mapping[str, np.ndarray] | None = None, views: list[View] | None = None) -> Figure:
    """One movie frame: the damage maps of the snapshot (the (x, y) and (y, z) views and the
    oblique cutaway, :func:`~capswim.plots.surface.draw_damage_maps`), the squirmer, its
    swimming direction ``e`` (red) and the unit field direction ``b`` (purple) from the
    squirmer centre; underneath, ``d_max(t)`` and the gap of the whole run (faint) with the
    part up to the frame's time drawn over it, and the rupture level.

    snap: a :func:`capswim.io.read_snapshot` result. e, b: (3,) or None (not
    drawn; nor is a zero ``b``, a field not yet on). scale: the colour scale
    (default fitted to this snapshot); cfg: the run's configuration (for
    ``w_max / Y_D``); ts: its time series (no history panel without it);
    views: fixed views (default :func:`~capswim.plots.surface.map_views` of
    this snapshot; they are framed on the capsule). Size :data:`FRAME_SIZE`.
    """
    cfg = cfg or {}
    fig = Figure(figsize=FRAME_SIZE, dpi=_DPI, layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=(3.0, 1.25))
    axes = [fig.add_subplot(grid[0, k]) for k in range(3)]
    if scale is None:
        d0 = damage_of(snap["capsule"]).max(initial=0.0) if "capsule" in snap else 0.0
        scale = damage_scale(float(d0), rupture_level(cfg))
    if "capsule" in snap or "squirmer" in snap:
        draw_damage_maps(axes, snap, cfg, scale, e, views)
        ratio = "capsule" in snap and w_ratio_of(snap["capsule"], cfg) is not None
        damage_scale_bar(fig, scale, ax=axes, ratio=ratio)
    if b is not None and np.linalg.norm(b) > 0 and "squirmer" in snap:
        x = snap["squirmer"]["points"].mean(axis=0)
        for ax, view in zip(axes, views or map_views_of(snap)):
            draw_arrow(ax, view, x, 2.0 * np.asarray(b) / np.linalg.norm(b), _FIELD, "b")
    _history_panel(fig.add_subplot(grid[1, :]), ts, float(snap.get("time", 0.0)), scale.rupture)
    fig.suptitle(title, fontsize=11)
    return fig


def map_views_of(snap: Mapping[str, Any]) -> list[View]:
    """:func:`~capswim.plots.surface.map_views` of a snapshot's capsule (the axis views
    alone without a capsule)."""
    if "capsule" not in snap:
        return list(VIEWS.values())
    cap = snap["capsule"]
    return map_views(cap["points"], cap["cells"], damage_of(cap))


def _history_panel(ax, ts: Mapping[str, np.ndarray] | None, t: float, rupture: float) -> None:
    """``d_max(t)`` (and the gap, right axis) of the run: faint in full, solid up to ``t``."""
    if ts is None or "d_max" not in ts:
        ax.set_axis_off()
        return
    now = ts["t"] <= t + 1e-9
    ax.plot(ts["t"], ts["d_max"], color="#b3001b", alpha=0.2, lw=1.0)
    ax.plot(ts["t"][now], ts["d_max"][now], color="#b3001b", lw=1.8, label="$d_{max}$",
            gid="d_max now")
    top = float(np.nanmax(ts["d_max"], initial=0.0))
    if rupture <= 1.5 * max(top, 1e-12):
        ax.axhline(rupture, color="black", ls="--", lw=0.8, label=f"rupture (d = {rupture:g})")
    ax.set_ylim(0.0, 1.08 * max(top, rupture if rupture <= 1.5 * top else top, 1e-3))
    ax.axvline(t, color="0.3", lw=0.8)
    ax.set_xlim(float(ts["t"][0]), float(ts["t"][-1]))
    ax.set_xlabel(quantity_label("t"))
    ax.set_ylabel(quantity_label("d_max"), color="#b3001b")
    gap = next((g for g in ("surface_gap", "min_gap") if g in ts and np.isfinite(ts[g]).any()), None)
    if gap is not None:
        ax2 = ax.twinx()
        ax2.plot(ts["t"], ts[gap], color=_SQUIRMER_LINE, alpha=0.2, lw=1.0)
        ax2.plot(ts["t"][now], ts[gap][now], color=_SQUIRMER_LINE, lw=1.4)
        ax2.set_ylabel(quantity_label(gap), color=_SQUIRMER_LINE)
        ax2.set_ylim(bottom=0.0)
    ax.tick_params(labelsize=8)


def figure_pixels(fig: Figure) -> np.ndarray:
    """The rendered RGB pixels of ``fig``, ``(H, W, 3) uint8`` (H, W = size x dpi)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _nearest_rows(ts: Mapping[str, np.ndarray] | None, t: float, names: Sequence[str]):
    if ts is None or not all(n in ts for n in names):
        return None
    k = int(np.argmin(np.abs(ts["t"] - t)))
    v = np.array([ts[n][k] for n in names], dtype=float)
    return v if np.all(np.isfinite(v)) else None


def _output_path(run_dir: Path, out: str | Path | None) -> Path:
    path = Path(out) if out is not None else run_dir / MOVIE_FILE
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"--out: {str(path)!r} must end in .mp4 or .gif")
    blocked = next((q for q in path.parents if q.exists() and not q.is_dir()), None)
    if blocked is not None:
        raise ValueError(f"--out: cannot write {str(path)!r}: {str(blocked)!r} is a file, "
                         f"not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out: cannot write {str(path)!r}: {exc.strerror or exc}") from None
    if path.is_dir() or not os.access(path.parent, os.W_OK):
        raise ValueError(f"--out: cannot write {str(path)!r} (a folder, or its folder is not "
                         f"writable)")
    probe = path.parent / f".{path.stem}.write-test.tmp"    # root passes os.access (/proc)
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out: cannot write {str(path)!r}: {exc.strerror or exc}") from None
    return path


#: Frames per second the encoders take: ffmpeg parses the rate as a fraction (1e300 is
#: refused mid-stream), a GIF frame lasts at most 655.35 s (fps >= 0.01).
FPS_RANGE = (0.01, 1000.0)


def _writer(path: Path, fps: float):
    import imageio.v2 as iio

    if path.suffix.lower() == ".gif":
        return iio.get_writer(path, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
    return iio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                          pixelformat="yuv420p", macro_block_size=16, ffmpeg_log_level="error")


def frame_title(snap: Mapping[str, Any], scale: DamageScale) -> str:
    """"t = ... a_s/U0: <state>, d_max = ..., <n> elements damaged" of a snapshot."""
    title = f"t = {float(snap.get('time', 0.0)):.4g} a_s/U0"
    if "capsule" not in snap:
        return title
    d = damage_of(snap["capsule"])
    d_max = float(d.max(initial=0.0))
    return (f"{title}: {membrane_state(d_max, rupture_damage=scale.rupture)}, d_max = "
            f"{d_max:.3g}, {int((d > 0).sum())} elements damaged")


def default_fps(frames: int) -> float:
    """10 frames per second, fewer (down to 2) so that a movie of few frames lasts 5 s."""
    return float(min(10.0, max(2.0, frames / 5.0)))


def write_movie(run_dir: str | Path, *, every: int = 1, fps: float | None = None,
                out: str | Path | None = None, progress: bool = True) -> Path:
    """Render the movie of a run directory; returns the file written.

    every: show every ``every``-th snapshot (>= 1); fps: frames per second
    (> 0; default :func:`default_fps`: 10, fewer for a short movie); out: an ``.mp4`` or ``.gif`` file (default ``RUN_DIR/plots/movie.mp4``;
    an ``.mp4`` becomes a ``.gif`` beside it, with a one-line warning, when
    :func:`ffmpeg_available` is false); progress: a tqdm bar on stderr.
    ValueError (one line) for bad input, before anything is rendered.
    """
    from tqdm import tqdm

    run_dir = Path(run_dir)
    records = movie_records(run_dir, every=every)
    fps = default_fps(len(records)) if fps is None else fps
    if not (isinstance(fps, (int, float)) and FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        raise ValueError(f"--fps: expected a number in [{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}] "
                         f"(what the encoders take), got {fps!r}")
    path = _output_path(run_dir, out)
    if path.suffix.lower() == ".mp4" and not ffmpeg_available():
        path = path.with_suffix(".gif")
        _log.warning("no ffmpeg encoder found (imageio-ffmpeg): writing a GIF instead, %s", path)
    cfg, ts = run_config(run_dir), timeseries(run_dir)
    scale = run_scale(records, cfg)
    views = map_views_of(io.read_snapshot(records[-1].path))
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    writer = _writer(tmp, fps)
    try:
        for rec in tqdm(records, desc="movie", unit="frame", disable=not progress,
                        file=sys.stderr, leave=False):
            snap = io.read_snapshot(rec.path)
            b = field_directions(cfg, np.array([rec.time]))
            e = _nearest_rows(ts, rec.time, ("ex", "ey", "ez"))
            fig = frame_figure(snap, e=e,
                               b=None if b is None else b[0], title=frame_title(snap, scale),
                               scale=scale, cfg=cfg, ts=ts, views=views)
            writer.append_data(figure_pixels(fig))
        writer.close()
        os.replace(tmp, path)
    finally:
        # imageio's `with` closes a writer only when its block succeeds; on an error or
        # Ctrl-C, close it here, so that ffmpeg has stopped before its file is removed
        # (a running ffmpeg can create the file after the removal)
        with contextlib.suppress(Exception):
            writer.close()
        tmp.unlink(missing_ok=True)
    return path

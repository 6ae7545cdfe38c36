"""Movies of a run: the capsule coloured by element damage, the squirmer, the field direction.

:func:`write_movie` (``capswim movie RUN_DIR``) renders one frame per
snapshot (every ``every``-th; frames = ceil(snapshots / every)), each a
:func:`frame_figure` of the snapshot, and encodes them as an MP4 through
imageio-ffmpeg (H.264), or as a GIF (imageio's pillow plugin) where no
ffmpeg encoder is present or the output name ends in ``.gif``. The movie is
written to a temporary file in the output folder and renamed when complete,
so an interrupted render never leaves a truncated movie under its name.

Frames read the run directory only (snapshots, ``config.toml``,
``timeseries.csv``), never live state. Units: lengths in a_s, time in
a_s/U0 (docs/model.md section 1). Colours: :data:`~capswim.plots.drawing.DAMAGE_CMAP`
from 0 to 1, as the damage figures.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from matplotlib.figure import Figure

from .. import io
from .drawing import (damage_colorbar, damage_of, draw_damage, field_directions, run_config,
                      timeseries)

__all__ = ["write_movie", "frame_figure", "figure_pixels", "ffmpeg_available", "movie_records",
           "FRAME_SIZE", "MOVIE_FILE"]

#: Default movie file, under the run directory.
MOVIE_FILE = f"{io.PLOTS_DIR}/movie.mp4"
#: Frame size in inches at 100 dpi (640 x 640 pixels: a multiple of H.264's 16-pixel blocks).
FRAME_SIZE = (6.4, 6.4)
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


def _limits(records: Sequence[io.SnapshotRecord]) -> tuple[np.ndarray, float]:
    """Centre (3,) and half-width of a cube holding every body of every frame (a_s)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for rec in records:
        with h5py.File(rec.path, "r") as h5:
            for body in io.BODIES:
                if body in h5:
                    pts = h5[body]["points"][()]
                    lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
    return (lo + hi) / 2.0, 0.55 * float((hi - lo).max())


def frame_figure(snap: Mapping[str, Any], *, centre: np.ndarray, half: float,
                 e: np.ndarray | None = None, b: np.ndarray | None = None,
                 title: str = "") -> Figure:
    """One movie frame: the capsule coloured by element damage (0 to 1), the squirmer,
    its orientation ``e`` (red) and the unit field direction ``b`` (purple), both drawn
    from the squirmer centre, in a fixed cube (``centre`` (3,), ``half`` in a_s).

    snap: a :func:`capswim.io.read_snapshot` result. e, b: (3,) or None (not
    drawn; nor is a zero ``b``, a field not yet on). Size :data:`FRAME_SIZE`.
    """
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = Figure(figsize=FRAME_SIZE, dpi=_DPI)
    ax = fig.add_axes((0.0, 0.04, 0.84, 0.88), projection="3d")
    handles = []
    if "capsule" in snap:
        cap = snap["capsule"]
        draw_damage(ax, cap["points"], cap["cells"], damage_of(cap), edgecolors=(0, 0, 0, 0.15),
                    linewidths=0.2, alpha=0.6)
    if "squirmer" in snap:
        sq = snap["squirmer"]
        ax.add_collection3d(Poly3DCollection(sq["points"][sq["cells"]], facecolors="tab:blue",
                                             edgecolors="none", alpha=0.9))
        x = sq["points"].mean(axis=0)
        for vec, color, label in ((e, "tab:red", "e (swimming direction)"),
                                  (b, "tab:purple", "b (field direction)")):
            if vec is not None and np.linalg.norm(vec) > 0:
                v = 0.45 * half * np.asarray(vec) / np.linalg.norm(vec)
                ax.quiver(*x, *v, color=color, linewidth=2.0, arrow_length_ratio=0.25)
                handles.append(Line2D([], [], color=color, lw=2.0, label=label))
    for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setlim(c - half, c + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set(xlabel="x / a_s", ylabel="y / a_s", zlabel="z / a_s")
    ax.tick_params(labelsize=7)
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize=8, frameon=False)
    cax = fig.add_axes((0.86, 0.2, 0.03, 0.6))
    damage_colorbar(fig, None, cax=cax)
    fig.suptitle(title, fontsize=11)
    return fig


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


def write_movie(run_dir: str | Path, *, every: int = 1, fps: float = 10.0,
                out: str | Path | None = None, progress: bool = True) -> Path:
    """Render the movie of a run directory; returns the file written.

    every: show every ``every``-th snapshot (>= 1); fps: frames per second
    (> 0); out: an ``.mp4`` or ``.gif`` file (default ``RUN_DIR/plots/movie.mp4``;
    an ``.mp4`` becomes a ``.gif`` beside it, with a one-line warning, when
    :func:`ffmpeg_available` is false); progress: a tqdm bar on stderr.
    ValueError (one line) for bad input, before anything is rendered.
    """
    from tqdm import tqdm

    run_dir = Path(run_dir)
    records = movie_records(run_dir, every=every)
    if not (isinstance(fps, (int, float)) and FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        raise ValueError(f"--fps: expected a number in [{FPS_RANGE[0]:g}, {FPS_RANGE[1]:g}] "
                         f"(what the encoders take), got {fps!r}")
    path = _output_path(run_dir, out)
    if path.suffix.lower() == ".mp4" and not ffmpeg_available():
        path = path.with_suffix(".gif")
        _log.warning("no ffmpeg encoder found (imageio-ffmpeg): writing a GIF instead, %s", path)
    cfg, ts = run_config(run_dir), timeseries(run_dir)
    centre, half = _limits(records)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        with _writer(tmp, fps) as writer:
            for rec in tqdm(records, desc="movie", unit="frame", disable=not progress,
                            file=sys.stderr, leave=False):
                snap = io.read_snapshot(rec.path)
                b = field_directions(cfg, np.array([rec.time]))
                e = _nearest_rows(ts, rec.time, ("ex", "ey", "ez"))
                d = float(damage_of(snap["capsule"]).max()) if "capsule" in snap else None
                title = f"t = {rec.time:.4g} a_s/U0" + (f", d_max = {d:.3f}" if d is not None else "")
                fig = frame_figure(snap, centre=centre, half=half, e=e,
                                   b=None if b is None else b[0], title=title)
                writer.append_data(figure_pixels(fig))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path

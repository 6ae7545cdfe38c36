"""``capswim movie``: an MP4 (or a GIF without an encoder) with one frame per used snapshot,
written atomically; bad input exits 2 with one line."""

from __future__ import annotations

import logging
import math

import imageio.v2 as iio
import numpy as np
import pytest

from capswim import io
from capswim.cli import EXIT_BAD_INPUT, EXIT_OK, main
from capswim.plots import movie
from figure_runs import tiny_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("movie") / "run"
    tiny_run(out, "field.kind=static", "field.amplitude=30", "field.direction=[0.0, 1.0, 0.0]",
             "field.t_on=0.2")
    return out


def frames(path):
    with iio.get_reader(path) as reader:
        return reader.count_frames() if path.suffix == ".mp4" else len(list(reader))


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


@pytest.mark.parametrize("every", [1, 3])
def test_movie_has_one_frame_per_used_snapshot(run_dir, capsys, every):
    n = len(io.list_snapshots(run_dir))
    assert n == 8                                              # t = 0, 0.1, ..., 0.6 and 0.67
    args = ["movie", str(run_dir), "--every", str(every), "--fps", "5"]
    assert main(args) == EXIT_OK
    out, err = capsys.readouterr()
    path = run_dir / "plots" / "movie.mp4"
    assert out.strip() == str(path) and "frame" in err           # the path, and a progress bar
    assert path.read_bytes()[4:8] == b"ftyp" and path.stat().st_size > 10_000
    assert frames(path) == math.ceil(n / every)
    assert leftovers(path.parent) == []
    with iio.get_reader(path) as reader:
        assert reader.get_meta_data()["fps"] == pytest.approx(5.0)
        assert reader.get_data(0).shape == (640, 1120, 3)


def test_a_gif_where_no_encoder_is_present(run_dir, tmp_path, monkeypatch, capsys, caplog):
    monkeypatch.setattr(movie, "ffmpeg_available", lambda: False)
    with caplog.at_level(logging.WARNING, logger="capswim"):
        assert main(["movie", str(run_dir), "--out", str(tmp_path / "m.mp4"), "--quiet",
                     "--every", "2"]) == EXIT_OK
    out, err = capsys.readouterr()
    gif = tmp_path / "m.gif"
    assert out.strip() == str(gif) and not (tmp_path / "m.mp4").exists()
    assert gif.read_bytes()[:6] == b"GIF89a" and frames(gif) == 4
    assert [r.getMessage() for r in caplog.records] == [
        f"no ffmpeg encoder found (imageio-ffmpeg): writing a GIF instead, {gif}"]
    assert "frame" not in err                                   # --quiet: no progress bar


def test_frames_show_damage_squirmer_and_field(run_dir):
    recs = io.list_snapshots(run_dir)
    before, after = (io.read_snapshot(recs[k].path) for k in (1, -1))
    px = [movie.figure_pixels(movie.frame_figure(s, e=np.array([1.0, 0, 0]),
                                                 b=b, title="t"))
          for s, b in ((before, np.zeros(3)), (after, np.array([0.0, 1.0, 0.0])))]
    assert px[0].shape == px[1].shape == (640, 1120, 3) and px[0].dtype == np.uint8
    purple = np.array([148, 103, 189])                          # tab:purple, the b arrow
    has = [np.any(np.all(np.abs(p.astype(int) - purple) < 6, axis=-1)) for p in px]
    assert has == [False, True]                                 # b drawn once the field is on


@pytest.mark.parametrize("name", ["old.mp4", "old.gif"])
def test_an_interrupted_render_leaves_no_movie(run_dir, tmp_path, monkeypatch, name):
    calls, writers = [], []
    real, real_writer = movie.frame_figure, movie._writer

    def failing(*args, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kw)

    def recorded(*args, **kw):
        writers.append(real_writer(*args, **kw))
        return writers[-1]

    monkeypatch.setattr(movie, "frame_figure", failing)
    monkeypatch.setattr(movie, "_writer", recorded)
    target = tmp_path / name
    target.write_bytes(b"the previous movie")
    with pytest.raises(KeyboardInterrupt):
        movie.write_movie(run_dir, out=target, progress=False)
    # the writer is closed (its ffmpeg stopped) before the unfinished file is removed:
    # an open writer's ffmpeg could create the file after the removal
    assert len(writers) == 1 and writers[0].closed
    assert target.read_bytes() == b"the previous movie" and leftovers(tmp_path) == []


@pytest.mark.parametrize("args, message", [
    (["{missing}"], "is not a capswim run directory (no config.toml)"),
    (["{empty}"], "has no snapshots to make a movie of"),
    (["{run}", "--every", "0"], "argument --every: expected an integer >= 1, got '0'"),
    (["{run}", "--every", "two"], "argument --every: expected an integer >= 1, got 'two'"),
    (["{run}", "--fps", "0"], "argument --fps: expected a number > 0, got '0'"),
    (["{run}", "--out", "{file}/movie.mp4"], "is a file, not a folder"),
    (["{run}", "--out", "{tmp}/movie.avi"], "must end in .mp4 or .gif"),
])
def test_bad_input_exits_2_with_one_line(run_dir, tmp_path, capsys, args, message):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / io.CONFIG_FILE).write_text((run_dir / io.CONFIG_FILE).read_text())
    (tmp_path / "file").write_text("x")
    names = dict(missing=tmp_path / "missing", empty=empty, run=run_dir, file=tmp_path / "file",
                 tmp=tmp_path)
    try:
        status = main(["movie", *(a.format(**names) for a in args)])
    except SystemExit as exc:                                  # argparse's own errors
        status = exc.code
    err = capsys.readouterr().err
    assert status == EXIT_BAD_INPUT
    last = err.strip().splitlines()[-1]
    assert last.startswith("capswim: error: ") and message in last, err
    assert "Traceback" not in err


def test_frames_show_the_patch_grow_over_the_history(run_dir):
    from capswim.plots.drawing import run_config, timeseries
    from capswim.plots.surface import run_scale

    recs = io.list_snapshots(run_dir)
    cfg, ts = run_config(run_dir), timeseries(run_dir)
    scale = run_scale(recs, cfg)
    views = movie.map_views_of(io.read_snapshot(recs[-1].path))
    damaged, titles = [], []
    for rec in recs[:5]:                                        # t = 0, 0.1, ..., 0.4
        snap = io.read_snapshot(rec.path)
        title = movie.frame_title(snap, scale)
        fig = movie.frame_figure(snap, title=title, scale=scale,
                                 cfg=cfg, ts=ts, views=views)
        surfaces = [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == "surface"]
        assert len(surfaces) == 3
        rgb = np.concatenate([c.get_facecolor()[:, :3] for c in surfaces[:2]])
        damaged.append(int((rgb[:, 0] > rgb[:, 2] + 0.1).sum()))      # red, not grey: damaged
        (now,) = [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == "d_max now"]
        assert now.get_xdata()[-1] == pytest.approx(rec.time, abs=1e-9)   # history up to t
        titles.append(title)
    assert damaged[0] == 0 and all(b > a for a, b in zip(damaged[:3], damaged[1:3]))
    assert titles[0].startswith("t = 0 a_s/U0: undamaged, d_max = 0,")
    assert titles[2].startswith("t = 0.2 a_s/U0: damaged, d_max = 0.2")
    assert movie.default_fps(8) == pytest.approx(2.0) and movie.default_fps(201) == 10.0
    assert movie.default_fps(30) == pytest.approx(6.0)


def test_frame_labels_are_documented(run_dir):
    from capswim.plots.drawing import run_config, timeseries
    from figure_runs import undocumented_labels

    snap = io.read_snapshot(io.list_snapshots(run_dir)[3].path)
    fig = movie.frame_figure(snap, cfg=run_config(run_dir),
                             ts=timeseries(run_dir))
    labels = {ax.get_ylabel() for ax in fig.axes}
    assert {r"$d_{max}$", r"surface gap ($a_s$)", r"$y$ ($a_s$)", r"$z$ ($a_s$)"} <= labels
    assert undocumented_labels(fig) == []

"""The figures of one run, from a tiny real run directory (tests/figure_runs.py): the rupture
time marked, capsule outlines at chosen times, e and b arrows, the damage maps in three views
on a colour scale fitted to the run, bad --times."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from capswim import io, plots
from capswim.mesh import icosphere
from figure_runs import tiny_run


@pytest.fixture(scope="module")
def ruptured(tmp_path_factory):
    out = tmp_path_factory.mktemp("figs") / "ruptured"
    result = tiny_run(out)
    assert result.summary["state"] == "ruptured"
    return out


@pytest.fixture(scope="module")
def rotating(tmp_path_factory):
    out = tmp_path_factory.mktemp("figs") / "rotating"
    tiny_run(out, "field.kind=rotating", "field.amplitude=40", "field.omega=2.0",
             "field.t_on=0.3", rate=0.1)
    return out


def by_gid(fig, prefix):
    return [a for ax in fig.axes for a in ax.get_children()
            if (a.get_gid() or "").startswith(prefix)]


def test_cross_section_of_a_sphere_is_its_circle():
    mesh = icosphere(4, radius=4.0)
    for axis, level in ((2, 1.0), (0, -2.5), (1, 0.0)):      # level 0 passes through vertices
        segs = cross_section_of(mesh, axis, level)
        r = math.sqrt(16.0 - level ** 2)
        radii = np.linalg.norm(segs.reshape(-1, 2), axis=1)
        assert radii.max() <= r * (1 + 1e-12) and radii.min() > 0.99 * r, (axis, level)
        length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
        assert np.all(length > 0)
        assert length.sum() == pytest.approx(2 * math.pi * r, rel=3e-3)   # one closed loop
    assert cross_section_of(mesh, 2, 4.5).shape == (0, 2, 2)


def cross_section_of(mesh, axis, level):
    return plots.cross_section(mesh.nodes, mesh.faces, axis=axis, level=level)


def test_the_rupture_time_of_the_summary_is_marked(ruptured):
    s = json.loads((ruptured / io.SUMMARY_FILE).read_text())
    fig = plots.damage_figure(ruptured)
    (line,) = by_gid(fig, "t_rupture")
    assert list(line.get_xdata()) == [s["t_rupture"], s["t_rupture"]]
    assert s["t_rupture"] == pytest.approx(0.67, abs=1e-9)
    ts = io.read_timeseries(ruptured / io.TIMESERIES_FILE)
    (onset,) = by_gid(fig, "t_damage")
    assert onset.get_xdata()[0] == ts["t"][np.flatnonzero(ts["d_max"] > 0)[0]]


def test_no_rupture_marker_without_rupture(rotating):
    fig = plots.damage_figure(rotating)
    assert by_gid(fig, "t_rupture") == [] and by_gid(fig, "t_damage") == []


def test_trajectory_outlines_at_the_chosen_times(ruptured):
    fig = plots.trajectory_figure(ruptured, outline_times=[0.0, 0.31, 9.0])
    snaps = {r.time: r for r in io.list_snapshots(ruptured)}
    want = [0.0, min(snaps, key=lambda t: abs(t - 0.31)), max(snaps)]
    outlines = by_gid(fig, "outline capsule")
    assert sorted({float(o.get_gid().split()[-1]) for o in outlines}) == pytest.approx(want)
    assert len(outlines) == 3 * 3 and len(by_gid(fig, "outline squirmer")) == 3 * 3
    # the x-y panel cuts the capsule at the squirmer's height: the outline of the sphere of
    # radius 4 (breathing by < 1 %) at z = z_squirmer
    snap = io.read_snapshot(snaps[0.0].path)
    z = snap["squirmer"]["points"].mean(axis=0)[2]
    first = next(o for o in outlines if o.axes is fig.axes[0] and o.get_gid().endswith(" 0.0"))
    radii = np.linalg.norm(np.concatenate(first.get_segments()), axis=1)
    assert 0.95 * math.sqrt(16 - z ** 2) < radii.min() <= radii.max() < 1.01 * math.sqrt(16 - z ** 2)
    # each panel's squirmer outline (its circle of radius 1) sits at the squirmer's projection
    centre = snap["squirmer"]["points"].mean(axis=0)
    for ax, (i, j) in zip(fig.axes[:3], [(0, 1), (0, 2), (1, 2)]):
        sq = next(o for o in by_gid(fig, "outline squirmer") if o.axes is ax
                  and o.get_gid().endswith(" 0.0"))
        ends = np.concatenate(sq.get_segments())
        np.testing.assert_allclose(ends.mean(axis=0), centre[[i, j]], atol=0.05)
        assert 0.85 < np.linalg.norm(ends - centre[[i, j]], axis=1).min()
    # default: first, middle, last snapshot
    default = by_gid(plots.trajectory_figure(ruptured), "outline capsule")
    assert len({o.get_gid() for o in default}) == 3


def test_field_arrows_follow_the_rotating_field(rotating):
    fig = plots.trajectory_figure(rotating, arrows=6)
    ts = io.read_timeseries(rotating / io.TIMESERIES_FILE)
    pick = np.unique(np.linspace(0, len(ts["t"]) - 1, 6).round().astype(int))
    t = ts["t"][pick]
    (quiver,) = [c for c in fig.axes[0].collections if c.get_label() == "b (field)"]
    on = t >= 0.3
    np.testing.assert_allclose(quiver.U, np.where(on, np.cos(2.0 * t), 0.0), atol=1e-12)
    np.testing.assert_allclose(quiver.V, np.where(on, -np.sin(2.0 * t), 0.0), atol=1e-12)
    assert not [c for c in plots.trajectory_figure(
        tiny_run_dir_without_field(rotating)).axes[0].collections if c.get_label() == "b (field)"]


def tiny_run_dir_without_field(rotating):
    out = rotating.parent / "no_field"
    if not out.exists():
        tiny_run(out, rate=0.1)
    return out


def grey(rgba):
    """Which faces have an undamaged colour (a grey, neutral or bluish: blue >= red, shaded
    or not; every damaged colour has red > blue + 0.2)."""
    rgb = np.asarray(rgba)[:, :3]
    return rgb[:, 2] >= rgb[:, 0] - 1e-9


def test_damage_maps_one_row_per_time_in_three_views(ruptured):
    fig = plots.damage_fields_figure(ruptured, times=[0.0, 0.1, 0.6])
    surfaces = by_gid(fig, "surface")
    assert len(surfaces) == 9                                   # 3 times x 3 views
    maps = [c.axes for c in surfaces]
    assert [(a.get_xlabel(), a.get_ylabel()) for a in maps[:2]] == [
        (r"$x$ ($a_s$)", r"$y$ ($a_s$)"), (r"$y$ ($a_s$)", r"$z$ ($a_s$)")]
    # t = 0: nothing damaged, every face grey; t = 0.1: the elements with g > 2/3 are damaged
    # (d = (0.3 g - 0.2) / 2 > 0), coloured, and the others grey; t = 0.6: all damaged
    at0, at1, at6 = surfaces[:3], surfaces[3:6], surfaces[6:]
    assert all(grey(c.get_facecolor()).all() for c in at0[:2])  # the squirmer hidden inside
    assert grey(at0[2].get_facecolor()).all()                   # the cutaway, squirmer (blue)
    xy = at1[0].get_facecolor()               # from +z: damaged towards +x, undamaged towards -x
    assert 0 < (~grey(xy)).sum() < len(xy)
    assert not grey(at1[1].get_facecolor()).any()               # from +x: all damaged
    assert not any(grey(c.get_facecolor()).any() for c in at6[:2])
    # the damaged patch outlined at t = 0.1 only (at t = 0.6 every element is damaged)
    patches = by_gid(fig, "patch")
    assert {p.axes for p in patches} <= set(maps[3:6]) and len(patches) >= 2
    # the oblique cutaway looks from the side opposite the damage (-x) and down on it
    assert by_gid(fig, "squirmer outline") and len(by_gid(fig, "e")) == 9


def test_the_colour_scale_is_fitted_to_the_run(ruptured, rotating):
    from capswim.plots import surface

    for run, top, ratio_max in ((ruptured, 1.0, 3 * 0.67 / 0.2), (rotating, 0.9, 0.1 * 1.0 / 0.2)):
        recs = io.list_snapshots(run)
        scale = surface.run_scale(recs, plots.drawing.run_config(run))
        assert scale.d_top == pytest.approx(top) and scale.rupture == pytest.approx(0.9)
        cap = io.read_snapshot(recs[-1].path)["capsule"]
        ratio = surface.w_ratio_of(cap, plots.drawing.run_config(run))
        assert ratio.max() == pytest.approx(ratio_max, rel=1e-6)
    # an undamaged element: grey, lighter the farther from the onset; damaged: not grey
    scale = surface.damage_scale(0.0886)
    assert scale.d_top == pytest.approx(0.1)
    c = scale.colours(np.array([0.0, 0.0, 0.0, 1e-6, 0.05, 0.0886]),
                      np.array([0.0, 0.5, 0.999, 1.0, 1.3, 1.9]))
    assert grey(c[:3]).all() and not grey(c[3:]).any()
    assert np.ptp(c[0, :3]) == 0 and c[0, 0] == pytest.approx(0.86, abs=0.01)   # neutral
    assert c[2, :3] == pytest.approx([0.42, 0.50, 0.62], abs=0.01)     # near the onset
    assert (c[3:, 0] - c[3:, 2] > 0.2).all()
    assert c[0, 0] > c[1, 0] > c[2, 0]
    assert np.abs(c[3, :3] - c[2, :3]).max() > 0.3            # the least damage stands out
    assert c[5, 2] < c[4, 2] or c[5, 1] < c[4, 1]               # darker with more damage


def test_the_colour_bar_marks_onset_and_rupture(ruptured, rotating):
    for run in (ruptured, rotating):
        fig = plots.capsule_figure(run)
        assert len(by_gid(fig, "surface")) == 3
        bar = next(ax for ax in fig.axes if ax.get_label() == "<colorbar>")
        assert bar.get_ylim() == pytest.approx((-1.0, 1.0))
        labels = [t.get_text() for t in bar.get_yticklabels()]
        assert labels[2] == "onset" and float(labels[-1]) == pytest.approx(
            1.0 if run is ruptured else 0.9)
        (mark,) = by_gid(fig, "rupture level")
        assert mark.get_ydata()[0] == pytest.approx(0.9 if run is ruptured else 1.0)
    fig = plots.capsule_figure(ruptured)
    assert "ruptured" in fig._suptitle.get_text()
    title = plots.capsule_figure(rotating)._suptitle.get_text()
    assert "undamaged" in title and title.endswith(r"(largest $w_{max} / Y_D$ = 0.50)")


@pytest.mark.parametrize("times, message", [
    ("5", "--times: 5 is outside the run's snapshots; give times from 0 to 0.67 (a_s/U0)"),
    ("-1", "--times: -1 is outside the run's snapshots"),
    ("0.1,abc", "expected numbers such as 5,10,20, got '0.1,abc'"),
    (",", "expected at least one time"),
    ("nan", "expected finite numbers"),
])
def test_bad_times_exit_2_with_one_line(ruptured, tmp_path, capsys, times, message):
    from capswim.cli import EXIT_BAD_INPUT, main

    try:
        status = main(["plot", str(ruptured), "--times", times, "--out", str(tmp_path)])
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err
    assert status == EXIT_BAD_INPUT and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("capswim: error: ") and message in last, err


def test_plot_of_a_run_directory_with_times(ruptured, tmp_path):
    paths = plots.plot_directory(ruptured, times=[0.1, 0.5], out_dir=tmp_path)
    assert sorted(p.name for p in paths) == sorted(
        f"{s}.{e}" for s in ("trajectory", "damage", "capsule", "damage_field") for e in ("png", "pdf"))
    assert all(p.stat().st_size > 5000 for p in paths)


def test_every_axis_label_is_documented(ruptured, rotating):
    from figure_runs import undocumented_labels

    figs = [plots.trajectory_figure(ruptured), plots.damage_figure(ruptured),
            plots.capsule_figure(ruptured), plots.damage_fields_figure(ruptured, times=[0.3]),
            plots.trajectory_figure(rotating)]
    for fig in figs:
        labelled = [ax for ax in fig.axes if ax.get_xlabel() and ax.get_ylabel()]
        assert labelled and undocumented_labels(fig) == []
    assert plots.damage_figure(ruptured).axes[0].get_xlabel() == r"$t$ ($a_s / U_0$)"


def test_the_patch_outline_is_the_boundary_of_the_damaged_elements():
    from capswim.plots.surface import patch_edges

    mesh = icosphere(2, radius=4.0)
    d = np.zeros(mesh.n_faces)
    d[7] = 0.3
    edges = patch_edges(mesh.faces, d)
    assert sorted(map(tuple, edges)) == sorted(tuple(sorted(e)) for e in (
        mesh.faces[7][[0, 1]], mesh.faces[7][[1, 2]], mesh.faces[7][[2, 0]]))
    ring = np.flatnonzero(np.isin(mesh.faces, mesh.faces[7]).any(axis=1))   # 7 and round it
    d[ring] = 0.1
    edges = patch_edges(mesh.faces, d)
    inner = {tuple(sorted(e)) for f in mesh.faces[ring] for e in (f[[0, 1]], f[[1, 2]], f[[2, 0]])}
    counts = {e: sum(1 for f in mesh.faces[ring] if set(e) <= set(f)) for e in inner}
    assert {tuple(e) for e in edges} == {e for e, n in counts.items() if n == 1}  # the rim only
    assert len(patch_edges(mesh.faces, np.zeros(mesh.n_faces))) == 0
    assert len(patch_edges(mesh.faces, np.ones(mesh.n_faces))) == 0


def test_an_interrupted_save_keeps_the_previous_figure_and_no_temporary(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from capswim.plots import drawing

    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    old = tmp_path / "fig.png"
    old.write_bytes(b"the previous figure")
    real = Figure.savefig

    def half_then_interrupt(self, fname, *args, **kw):
        real(self, fname, *args, **kw)
        with open(fname, "r+b") as fh:                           # a file cut short by Ctrl-C
            fh.truncate(100)
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        drawing.save_figure(fig, tmp_path / "fig", formats=("png",))
    assert old.read_bytes() == b"the previous figure"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]
    monkeypatch.setattr(Figure, "savefig", real)
    assert drawing.save_figure(fig, tmp_path / "fig", formats=("png", "pdf")) == [
        tmp_path / "fig.png", tmp_path / "fig.pdf"]
    assert old.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "fig.pdf").read_bytes()[:5] == b"%PDF-"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.pdf", "fig.png"]

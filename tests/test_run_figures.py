"""The figures of one run, from a tiny real run directory (tests/figure_runs.py): the rupture
time marked, capsule outlines at chosen times, e and b arrows, the damage field in two views."""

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


def test_damage_field_in_two_opposite_views(ruptured):
    fig = plots.damage_fields_figure(ruptured, times=[0.2, 0.6])
    axes = [ax for ax in fig.axes if hasattr(ax, "elev")]
    assert len(axes) == 4
    top, bottom = axes[:2], axes[2:]
    assert {(a.elev, a.azim) for a in top} == {(top[0].elev, top[0].azim)}
    for a, b in zip(top, bottom):
        assert b.elev == pytest.approx(-a.elev)
        assert (b.azim - a.azim) % 360 == pytest.approx(180)
    # the fake problem damages most the element nearest +x: the top row looks from +x
    assert abs(top[0].azim) < 30 and abs(top[0].elev) < 30


def test_plot_of_a_run_directory_with_times(ruptured, tmp_path):
    paths = plots.plot_directory(ruptured, times=[0.1, 0.5], out_dir=tmp_path)
    assert sorted(p.name for p in paths) == sorted(
        f"{s}.{e}" for s in ("trajectory", "damage", "capsule", "damage_field") for e in ("png", "pdf"))
    assert all(p.stat().st_size > 5000 for p in paths)

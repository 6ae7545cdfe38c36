"""Figures of studies, from directories: phase diagrams, histories, trajectories, fields.

The directories are synthetic (written with capswim.io and a stand-in runner
on an in-process Dask client), so every figure is checked against data whose
content is known: which state sits where, which bracket belongs to which
panel, from where the damage is seen.
"""

from __future__ import annotations

import json
import math
import types
from pathlib import Path

import numpy as np
import pytest

from capswim import io, studies
from capswim import plots
from capswim.plots import studies as plot_studies
from capswim.config import config_to_toml
from capswim.mesh import icosphere
from matplotlib.colors import to_rgb


def state_of(ca: float, beta: float) -> tuple[str, float]:
    """A synthetic phase diagram: pushers (beta < 0) rupture at lower Ca."""
    d = min(1.0, max(0.0, 12.0 * (ca - 0.06) - 0.1 * beta))
    return ("ruptured" if d >= 0.9 else "damaged" if d > 0 else "undamaged"), d


def write_run(config, out_dir, *, resume=False, progress=False):
    """A stand-in for capswim.run.run that writes a complete run directory."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(config_to_toml(config))
    state, d = state_of(config.capsule.Ca, config.squirmer.beta)
    t = np.linspace(0.0, 4.0, 41)
    with io.TimeseriesWriter(out / "timeseries.csv", columns=["t", "x", "y", "z", "ex", "ey", "ez",
                                                              "d_max"]) as w:
        for s in t:
            phi = 0.3 * s
            w.write_row({"t": s, "x": 2 * math.sin(phi), "y": 2 * math.cos(phi), "z": 0.1 * s,
                         "ex": math.cos(phi), "ey": -math.sin(phi), "ez": 0.0,
                         "d_max": d * s / 4.0})
    mesh = icosphere(1, radius=config.capsule.radius)
    for k, s in enumerate((0.0, 2.0, 4.0)):
        dmg = np.zeros(mesh.n_faces)
        dmg[np.argmax(mesh.face_centroids[:, 1])] = d * s / 4.0    # damage at +y
        io.write_snapshot(out, k, time=s, step=k, snapshot={"capsule": {
            "points": mesh.nodes, "cells": mesh.faces, "cell_data": {"damage": dmg}}})
    summary = {"status": "completed", "state": state, "d_max": d, "steps": 40, "t_end": 4.0,
               "t_rupture": 4.0 if state == "ruptured" else None, "min_gap": 0.2,
               "wall_seconds": 0.01, "failure_reason": None}
    io.write_json(out / "summary.json", summary)
    return types.SimpleNamespace(summary=summary)


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    # ":0": the scheduler's HTTP routes on a free port (None still takes 8787, which the
    # session's cluster holds, and warns)
    with Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=":0") as c:
        yield c


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory, client):
    out = tmp_path_factory.mktemp("phase")
    plan = studies.parse_sweep({"vary": {"squirmer.beta": [-3, 0, 3],
                                       "capsule.Ca": [0.05, 0.1, 0.15],
                                       "squirmer.theta_deg": [20, 30]}})
    studies.run_sweep(plan, out, client=client, runner=write_run, progress=False)
    return out


def is_png(p: Path) -> bool:
    return p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def is_pdf(p: Path) -> bool:
    return p.read_bytes()[:5] == b"%PDF-" and p.stat().st_size > 5_000


def test_phase_points_put_each_case_under_its_state(sweep_dir):
    varied, rows = plot_studies._sweep_rows(sweep_dir)
    assert varied == ["squirmer.beta", "capsule.Ca", "squirmer.theta_deg"]
    pts = plots.phase_points(rows, x="capsule.Ca", y="squirmer.beta",
                                   facets=["squirmer.theta_deg"])
    assert sorted(pts) == [(20,), (30,)]
    for panel in pts.values():
        assert sum(len(v) for v in panel.values()) == 9
        for state, xy in panel.items():
            for ca, beta in xy:
                assert state_of(ca, beta)[0] == state
    # the synthetic diagram has all three states, ruptured at the largest Ca only
    assert sorted(pts[(30,)]) == ["damaged", "ruptured", "undamaged"]
    assert {ca for ca, _ in pts[(30,)]["ruptured"]} == {0.15}
    assert sorted(pts[(30,)]["undamaged"]) == [(0.05, 0.0), (0.05, 3)]


def test_phase_diagram_files(sweep_dir):
    paths = plots.phase_diagram(sweep_dir, x="capsule.Ca", y="squirmer.beta")
    assert [p.name for p in paths] == ["phase_Ca_beta.png", "phase_Ca_beta.pdf"]
    # the default axes (the reference layout) keep the file name of the sweep's order, a
    # name that scripts rely on
    varied = [k.rsplit(".", 1)[-1] for k in plots.studies._sweep_rows(sweep_dir)[0][:2]]
    default = plots.phase_diagram(sweep_dir)
    assert [p.name for p in default] == [f"phase_{varied[0]}_{varied[1]}.{e}" for e in ("png", "pdf")]
    assert is_png(paths[0]) and is_pdf(paths[1])
    with pytest.raises(ValueError, match="--y field.omega: not a swept parameter"):
        plots.phase_diagram(sweep_dir, x="capsule.Ca", y="field.omega")
    with pytest.raises(ValueError, match="the same parameter"):
        plots.phase_diagram(sweep_dir, x="capsule.Ca", y="capsule.Ca")


def test_critical_brackets_go_in_their_panel_at_their_coordinate():
    def doc(beta, theta, lo, hi, param="capsule.Ca"):
        return {"parameter": param, "bracket": [lo, hi],
                "config": {"squirmer": {"beta": beta, "theta_deg": theta}, "capsule": {"Ca": 0.1}}}

    docs = [doc(-3.0, 30.0, 0.08, 0.09), doc(3.0, 30.0, 0.12, 0.13), doc(0.0, 20.0, 0.1, 0.11),
            {"parameter": "capsule.Ca", "bracket": None, "config": {}}]
    marks = plots.critical_marks(docs, x="capsule.Ca", y="squirmer.beta",
                                       facets={"squirmer.theta_deg": 30.0})
    assert marks == [("x", -3.0, 0.08, pytest.approx(0.085), 0.09),
                     ("x", 3.0, 0.12, pytest.approx(0.125), 0.13)]
    # transposed axes: the bracket runs along y
    marks = plots.critical_marks(docs, x="squirmer.beta", y="capsule.Ca",
                                       facets={"squirmer.theta_deg": 20.0})
    assert marks == [("y", 0.0, 0.1, pytest.approx(0.105), 0.11)]
    # a bracket of a parameter on neither axis is not drawn
    assert plots.critical_marks([doc(0.0, 20.0, 1.0, 2.0, param="field.amplitude")],
                                      x="capsule.Ca", y="squirmer.beta", facets={}) == []
    # an onset-of-damage search is not Ca_0: not drawn on the phase diagram
    onset = doc(-3.0, 30.0, 0.05, 0.06) | {"criterion": "damaged"}
    rupture = doc(-3.0, 30.0, 0.08, 0.09) | {"criterion": "ruptured"}
    assert plots.critical_marks([onset, rupture], x="capsule.Ca", y="squirmer.beta",
                                facets={}) == [("x", -3.0, 0.08, pytest.approx(0.085), 0.09)]


def test_phase_diagram_draws_a_critical_json_of_the_sweep_folder(sweep_dir, tmp_path):
    crit = sweep_dir / "crit_beta-3"
    crit.mkdir(exist_ok=True)
    (crit / "critical.json").write_text(json.dumps({
        "parameter": "capsule.Ca", "bracket": [0.0875, 0.0917],
        "config": {"squirmer": {"beta": -3.0, "theta_deg": 30.0}}}))
    docs = plot_studies._critical_docs(sweep_dir, ())
    assert len(docs) == 1 and docs[0]["bracket"] == [0.0875, 0.0917]
    paths = plots.phase_diagram(sweep_dir, out_dir=tmp_path)
    # Ca along x, theta along y, a panel per beta; the name is the sweep order's, as before
    assert paths[0].name == "phase_beta_Ca.png" and is_png(paths[0])


def test_view_looks_at_the_most_damaged_element():
    mesh = icosphere(2, radius=4.0)
    for target, (elev, azim) in [((0, 1, 0), (0, 90)), ((-1, 0, 0), (0, 180)), ((0, 0, 1), (90, None))]:
        d = np.zeros(mesh.n_faces)
        d[np.argmax(mesh.face_centroids @ np.array(target, float))] = 0.5
        e, a = plots.view_towards_damage(mesh.nodes, mesh.faces, d)
        assert abs(e - elev) < 12, (target, e)
        if azim is not None:
            assert abs((a - azim + 180) % 360 - 180) < 12, (target, a)
    assert plots.view_towards_damage(mesh.nodes, mesh.faces, np.zeros(mesh.n_faces)) == (20, -60)


def test_damage_fields_histories_and_trajectories(sweep_dir, tmp_path):
    run = sweep_dir / "cases" / "beta=-3_Ca=0.15_theta_deg=30"
    paths = plots.damage_fields(run, times=[0, 2.2, 4], out_dir=tmp_path)
    assert is_png(paths[0]) and is_pdf(paths[1])
    with pytest.raises(ValueError, match="--times: 9 is outside the run's snapshots; give times "
                                         "from 0 to 4"):
        plots.damage_fields(run, times=[0, 9], out_dir=tmp_path)
    assert is_png(plots.damage_fields(run, times=[9], out_dir=tmp_path, strict=False)[0])
    with pytest.raises(ValueError, match="at least one time"):
        plots.damage_fields(run, times=[], out_dir=tmp_path)
    with pytest.raises(ValueError, match="no snapshots"):
        plots.damage_fields(tmp_path, times=[1.0])
    runs = sorted((sweep_dir / "cases").iterdir())[:4]
    assert all(is_png(p) for p in plots.damage_histories(runs, out_dir=tmp_path)[:1])
    assert all(is_png(p) for p in plots.trajectories(runs, out_dir=tmp_path)[:1])
    with pytest.raises(ValueError, match="one per run"):
        plots.trajectories(runs, labels=["a"], out_dir=tmp_path)


def test_field_direction_of_a_rotating_field_follows_the_config():
    cfg = {"field": {"kind": "rotating", "omega": 0.5, "t_on": 0.0, "amplitude": 40.0}}
    t = np.array([0.0, 1.0, math.pi])
    b = plot_studies._field_directions(cfg, t)
    np.testing.assert_allclose(b, np.c_[np.cos(0.5 * t), -np.sin(0.5 * t), 0 * t], atol=1e-15)
    static = {"field": {"kind": "static", "direction": [math.sqrt(3), 1, 0], "t_on": 15.0}}
    b = plot_studies._field_directions(static, np.array([14.0, 15.0]))
    np.testing.assert_allclose(b, [[0, 0, 0], [math.sqrt(3) / 2, 0.5, 0]], atol=1e-15)
    assert plot_studies._field_directions({"field": {"kind": "none"}}, t) is None


def test_plot_directory_dispatches_on_the_kind_of_directory(sweep_dir, tmp_path):
    paths = plots.plot_directory(sweep_dir, x="squirmer.beta", y="capsule.Ca",
                                       cases=["beta=0_Ca=0.1_theta_deg=20"], times=[4.0],
                                       out_dir=tmp_path / "s")
    names = sorted(p.name for p in paths)
    assert names == sorted(f"{s}.{e}" for s in ("phase_beta_Ca", "damage_histories", "trajectories",
                                                 "damage_maps",
                                                 "damage_field_beta=0_Ca=0.1_theta_deg=20")
                           for e in ("png", "pdf"))
    with pytest.raises(ValueError, match="--cases: no case nope"):
        plots.plot_directory(sweep_dir, cases=["nope"], out_dir=tmp_path / "s")
    with pytest.raises(ValueError, match="not a run, sweep or critical-search directory"):
        plots.plot_directory(tmp_path / "s")
    crit = tmp_path / "crit"
    (crit / "runs").mkdir(parents=True)
    write_run(studies.parse_sweep({"vary": {"capsule.Ca": [0.15]}}).cases[0].config,
              crit / "runs" / "Ca=0.15")
    (crit / "critical.json").write_text(json.dumps({
        "parameter": "capsule.Ca", "bracket": [0.1, 0.15], "status": "completed",
        "runs": [{"name": "Ca=0.05", "capsule.Ca": 0.05, "state": "undamaged", "status": "completed"},
                 {"name": "Ca=0.15", "capsule.Ca": 0.15, "state": "ruptured", "status": "completed"}]}))
    paths = plots.plot_directory(crit)
    assert sorted(p.name for p in paths) == ["critical.pdf", "critical.png",
                                             "damage_histories.pdf", "damage_histories.png"]
    assert all(p.parent == crit / "plots" for p in paths)


def test_phase_diagram_draws_each_bracket_as_the_interval_low_high(sweep_dir, tmp_path, monkeypatch):
    crit = sweep_dir / "crit_beta3"
    crit.mkdir(exist_ok=True)
    (crit / "critical.json").write_text(json.dumps({
        "parameter": "capsule.Ca", "bracket": [0.11, 0.13],
        "config": {"squirmer": {"beta": 3.0, "theta_deg": 20.0}}}))
    figs = []
    monkeypatch.setattr(plot_studies, "save_figure", lambda fig, base, formats=(): figs.append(fig) or [])
    plots.phase_diagram(sweep_dir, x="capsule.Ca", y="squirmer.beta", out_dir=tmp_path)
    (crit / "critical.json").unlink()
    panel = next(ax for ax in figs[0].axes if ax.get_title() == r"$\theta$ = 20")
    from matplotlib.collections import LineCollection

    spans = [seg for c in panel.collections if isinstance(c, LineCollection)
             for seg in c.get_segments()]
    assert len(spans) == 1, spans                  # one bracket in its panel, drawn as a segment
    (x0, y0), (x1, y1) = spans[0]
    assert (min(x0, x1), max(x0, x1)) == pytest.approx((0.11, 0.13)) and y0 == y1 == 3.0


def captured(monkeypatch):
    """The figures that the study plots save, in order, instead of files."""
    figs = []

    def keep(fig, base, formats=()):
        figs.append((Path(base).name, fig))
        return []
    monkeypatch.setattr(plot_studies, "save_figure", keep)
    return figs


def test_study_figures_panels_symbols_and_labels(sweep_dir, tmp_path, monkeypatch):
    from figure_runs import undocumented_labels

    figs = captured(monkeypatch)
    chosen = ["beta=-3_Ca=0.15_theta_deg=30", "beta=0_Ca=0.05_theta_deg=30",
              "beta=3_Ca=0.1_theta_deg=20"]
    plots.plot_sweep(sweep_dir, cases=chosen, out_dir=tmp_path)
    by = dict(figs)
    assert list(by) == ["phase_beta_Ca", "damage_histories", "trajectories", "damage_maps"]
    # the phase diagram: one panel per beta, Ca along x and theta along y, one symbol per state
    phase = [ax for ax in by["phase_beta_Ca"].axes if ax.get_visible()]
    assert [ax.get_title() for ax in phase] == [r"$\beta$ = -3", r"$\beta$ = 0", r"$\beta$ = 3"]
    assert phase[0].get_xlabel() == r"$Ca = \mu U_0 / G_s$"
    assert phase[0].get_ylabel() == r"incidence angle $\theta$ (deg)"
    _, rows = plot_studies._sweep_rows(sweep_dir)
    for ax, beta in zip(phase, (-3, 0, 3)):
        want = {s: sum(1 for r in rows if r["squirmer.beta"] == beta and r["state"] == s)
                for s in ("undamaged", "damaged", "ruptured")}
        dots = [c for c in ax.collections if len(c.get_facecolor()) and len(c.get_offsets())]
        got = {s: sum(len(c.get_offsets()) for c in dots if c.get_facecolor()[0][:3].tolist()
                      == list(to_rgb(plots.STATE_STYLE[s]["color"]))) for s in want}
        assert got == want and sum(got.values()) == 6
    # the damage maps: one row of three views per case, damaged elements coloured
    maps = by["damage_maps"]
    surfaces = [a for ax in maps.axes for a in ax.get_children() if a.get_gid() == "surface"]
    assert len(surfaces) == 3 * len(chosen)
    titles = [ax.get_title(loc="left") for ax in maps.axes if ax.get_title(loc="left")]
    assert titles[0].startswith(r"$\beta$ = -3, $Ca$ = 0.15, $\theta$ = 30: ruptured at t = 4")
    assert "undamaged at t = 4" in titles[1]
    for name, fig in figs:
        assert undocumented_labels(fig) == [], name
    hist = by["damage_histories"].axes[0]
    assert [t.get_text() for t in hist.get_legend().get_texts()][0] == \
        r"$\beta$ = -3, $Ca$ = 0.15, $\theta$ = 30"


def critical_dir(tmp_path, runs, **extra):
    """A critical-search folder whose critical.json brackets (0.1, 0.15] with ``runs``
    ``(name, Ca, state, status)``, the last one started in round 1; ``extra`` keys added."""
    crit = tmp_path / "crit"
    crit.mkdir()
    records = [{"name": n, "capsule.Ca": ca, "state": st, "status": status}
               for n, ca, st, status in runs]
    records[-1]["round"] = 1
    (crit / "critical.json").write_text(json.dumps({
        "parameter": "capsule.Ca", "bracket": [0.1, 0.15], "status": "completed", **extra,
        "runs": records}))
    return crit


def test_critical_plot_labels_are_documented(tmp_path, monkeypatch):
    from figure_runs import undocumented_labels

    crit = critical_dir(tmp_path, [("a", 0.05, "undamaged", "completed"),
                                   ("b", 0.15, "ruptured", "completed"),
                                   ("c", 0.1, "damaged", "completed")])
    figs = captured(monkeypatch)
    plots.critical_plot(crit)
    ((name, fig),) = figs
    assert name == "critical" and undocumented_labels(fig) == []
    assert fig.axes[0].get_xlabel() == r"$Ca = \mu U_0 / G_s$"
    assert len(fig.axes[0].collections) == 3 and len(fig.axes[0].patches) == 1  # runs, bracket


def test_a_stopped_run_of_a_critical_search_is_drawn_as_stopped(tmp_path, monkeypatch):
    crit = critical_dir(tmp_path, [("a", 0.1, "damaged", "completed"),
                                   ("b", 0.15, "ruptured", "completed"),
                                   ("c", 0.2, "damaged", "stopped")],
                        schedule="eager", stopped=[0.2])
    figs = captured(monkeypatch)
    plots.critical_plot(crit)
    ((_, fig),) = figs
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["damaged", "ruptured", "stopped (no longer needed)"]


def test_a_one_parameter_strip_notes_each_case(client, tmp_path, monkeypatch):
    plan = studies.parse_sweep({"vary": {"capsule.Ca": [0.05, 0.15]}})
    studies.run_sweep(plan, tmp_path / "strip", client=client, runner=write_run, progress=False)
    figs = captured(monkeypatch)
    plots.phase_diagram(tmp_path / "strip")
    ((name, fig),) = figs
    notes = [a.get_text() for a in fig.axes[0].get_children() if a.get_gid() == "strip note"]
    assert name == "phase_Ca" and notes == [r"$d_{max}$ = 0.18", r"$t_r$ = 4"]   # beta = -3
    assert fig.axes[0].get_ylabel() == "" and fig.axes[0].get_xlabel() == r"$Ca = \mu U_0 / G_s$"


def test_trajectories_mark_the_field_switch_only_where_a_field_acts(client, tmp_path, monkeypatch):
    plan = studies.parse_sweep({"fixed": {"field.kind": "static", "field.t_on": 2.0},
                                "vary": {"field.amplitude": [0, 30]}})
    studies.run_sweep(plan, tmp_path / "field", client=client, runner=write_run, progress=False)
    runs = sorted((tmp_path / "field" / "cases").iterdir())
    assert [r.name for r in runs] == ["amplitude=0", "amplitude=30"]
    figs = captured(monkeypatch)
    plots.trajectories(runs, out_dir=tmp_path)
    ((_, fig),) = figs
    marks = [a for ax in fig.axes for a in ax.get_lines() if a.get_gid() == "field on"]
    assert len(marks) == 3                                       # one per plane, A_m = 30 only
    ts = io.read_timeseries(runs[1] / io.TIMESERIES_FILE)
    k = int(np.flatnonzero(ts["t"] >= 2.0)[0])
    assert (marks[0].get_xdata()[0], marks[0].get_ydata()[0]) == pytest.approx((ts["x"][k], ts["y"][k]))
    # e arrows for both runs, b arrows (the field's) for A_m = 30 only
    quivers = [c for c in fig.axes[0].collections if hasattr(c, "U")]
    assert len(quivers) == 2 + 1

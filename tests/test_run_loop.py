"""The run loop: files and their contents, intervals, rupture, failure, resume (also after SIGKILL).

The loop's mechanics are tested with a fake problem (tests/fakesim.py) that
follows the stepper's Problem protocol, given to ``capswim.run.run`` as its
``make_problem`` argument (:func:`run` below), and in a subprocess through
``python -m fakesim`` (the command line on the fake problem).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import meshio
import numpy as np
import pytest

import fakesim
from conftest import TINY_RUN
from fakesim import assert_same_run
from capswim import io
from capswim.config import config_to_toml, load_config
from capswim.run import RunFailed
from capswim.run import run as real_run

TESTS = Path(__file__).resolve().parent
REQUIRED_COLUMNS = ("t x y z ex ey ez Ux Uy Uz Ox Oy Oz d_max w_max min_gap volume area D12 "
                    "cx cy cz").split()
BASE = list(TINY_RUN)


@pytest.fixture(autouse=True)
def fake(fake_knobs):
    """Every test of this module runs the fake problem with its knobs cleared."""


@pytest.fixture
def with_plots():
    """Keep the real plotting (the other tests skip it: it dominates their time)."""


@pytest.fixture(autouse=True)
def skip_plots(request):
    if "with_plots" not in request.fixturenames:
        request.getfixturevalue("no_plots")


def run(*args, **kw):
    """``capswim.run.run`` on the fake problem."""
    return real_run(*args, make_problem=fakesim.make_problem, **kw)


def config(*extra):
    return load_config(overrides=[*BASE, *extra])


def go(cfg, out, **kw):
    return run(cfg, out, progress=False, **kw)


# ---------------------------------------------------------------------------
# a complete run
# ---------------------------------------------------------------------------

def test_run_directory_files_and_contents(tmp_path, with_plots):
    cfg = config()
    out = tmp_path / "run"
    result = go(cfg, out)
    assert result.out_dir == out
    names = {p.name for p in out.iterdir()}
    assert names == {"config.toml", "summary.json", "timeseries.csv", "timeseries_columns.csv",
                     "snapshots", "capsule.xdmf", "squirmer.xdmf", "checkpoint.npz", "plots", "run.log",
                     ".capswim.lock"}                 # the writer's lock (capswim.locks), not data
    assert load_config(out / "config.toml") == cfg
    assert (out / "config.toml").read_text() == config_to_toml(cfg)

    ts = io.read_timeseries(out)
    assert set(REQUIRED_COLUMNS) <= set(ts)
    assert ts["t"][0] == 0.0                                          # first row at t = 0
    np.testing.assert_allclose(ts["t"], 0.05 * np.arange(21), rtol=0, atol=1e-12)
    for k, v in result.timeseries.items():
        np.testing.assert_array_equal(v, ts[k])

    s = json.loads((out / "summary.json").read_text())
    assert s == result.summary
    assert s["status"] == "completed" and s["failure_reason"] is None
    assert s["state"] == "undamaged" and s["d_max"] == 0.0 and s["t_rupture"] is None
    assert s["t_end"] == pytest.approx(1.0, abs=1e-12) and s["steps"] == 100
    assert s["min_gap"] == pytest.approx(np.nanmin(ts["min_gap"]), rel=1e-15)
    assert s["min_surface_gap"] == pytest.approx(np.nanmin(ts["surface_gap"]), rel=1e-15)
    assert s["min_surface_gap"] == pytest.approx(ts["surface_gap"][-1], rel=1e-15)  # the last
    drift = (ts["volume"][-1] - ts["volume"][0]) / ts["volume"][0]
    assert s["volume_drift"] == pytest.approx(drift, rel=1e-12) and abs(drift) > 1e-4
    assert s["capswim_version"] and {"python", "numpy", "numba", "machine", "cores"} <= set(s["platform"])
    assert s["wall_seconds"] > 0 and "step" in s["timing"] and s["sessions"] == 1

    records = io.list_snapshots(out)
    np.testing.assert_allclose([r.time for r in records], [0.0, 0.25, 0.5, 0.75, 1.0], atol=1e-12)
    with meshio.xdmf.TimeSeriesReader(out / "capsule.xdmf") as reader:
        reader.read_points_cells()
        assert reader.num_steps == 5
        times = [reader.read_data(k)[0] for k in range(reader.num_steps)]
    assert times == [r.time for r in records]
    assert sorted(p.name for p in (out / "plots").iterdir()) == [
        "capsule.pdf", "capsule.png", "damage.pdf", "damage.png", "trajectory.pdf", "trajectory.png"]
    assert "completed" in (out / "run.log").read_text()


def test_output_times_when_intervals_are_not_multiples_of_dt(tmp_path):
    dt, interval = 0.01, 0.033
    result = go(config(f"run.output_interval={interval}", "run.snapshot_interval=0.3"), tmp_path / "r")
    t = result.timeseries["t"]
    k = np.arange(1, len(t) - 1)
    grid = k * interval
    # each row is the first step that reaches k * interval; the last row is the final state
    assert np.all(t[1:-1] >= grid - 1e-8) and np.all(t[1:-1] - dt < grid - 1e-8)
    assert len(t) == 1 + math.floor(1.0 / interval) + 1 and t[-1] == pytest.approx(1.0, abs=1e-12)
    snaps = [r.time for r in io.list_snapshots(tmp_path / "r")]
    np.testing.assert_allclose(snaps, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-9)


# ---------------------------------------------------------------------------
# membrane states and rupture
# ---------------------------------------------------------------------------

def test_rupture_stops_the_run_and_records_its_time(tmp_path, monkeypatch):
    # fake damage: d_max(t) = RATE t with zero threshold and unit hardening
    monkeypatch.setenv("FAKESIM_RATE", "1.0")
    extra = ("capsule.damage_threshold=0", "capsule.damage_hardening=1", "run.t_end=1.5")
    result = go(config(*extra), tmp_path / "stop")
    s = result.summary
    assert s["state"] == "ruptured" and s["status"] == "completed"
    assert 0.9 - 1e-12 <= s["t_rupture"] < 0.9 + 0.01 + 1e-12
    assert s["t_end"] == s["t_rupture"] and s["d_max"] >= 0.9
    assert result.timeseries["t"][-1] == s["t_rupture"]             # the final state has its row
    assert io.list_snapshots(tmp_path / "stop")[-1].time == s["t_rupture"]
    assert result.timeseries["d_max"][-2] < 0.9

    monkeypatch.setenv("FAKESIM_RATE", "1.0")
    going_on = go(config(*extra, "run.stop_on_rupture=false"), tmp_path / "go-on").summary
    assert going_on["t_rupture"] == s["t_rupture"]                  # recorded without stopping
    assert going_on["t_end"] == pytest.approx(1.5, abs=1e-12) and going_on["state"] == "ruptured"


def test_damaged_state(tmp_path, monkeypatch):
    monkeypatch.setenv("FAKESIM_RATE", "0.5")
    s = go(config("capsule.damage_threshold=0", "capsule.damage_hardening=1"), tmp_path / "d").summary
    assert s["state"] == "damaged" and s["t_rupture"] is None
    assert s["d_max"] == pytest.approx(0.5, rel=1e-9)


# ---------------------------------------------------------------------------
# numerical failure
# ---------------------------------------------------------------------------

def test_numerical_failure_keeps_the_files_and_raises(tmp_path, monkeypatch):
    monkeypatch.setenv("FAKESIM_FAIL_AT_STEP", "37")
    out = tmp_path / "fail"
    with pytest.raises(RunFailed) as caught:
        go(config(), out)
    exc = caught.value
    assert exc.reason == "fake blow-up at step 37: velocity not finite" and exc.out_dir == out
    s = json.loads((out / "summary.json").read_text())
    assert s == exc.summary
    assert s["status"] == "failed" and s["failure_reason"] == exc.reason
    assert s["steps"] == 36 and s["t_end"] == pytest.approx(0.36, abs=1e-12)
    t = io.read_timeseries(out)["t"]
    np.testing.assert_allclose(t, [*(0.05 * np.arange(8)), 0.36], atol=1e-12)   # kept, plus the last good state
    assert [r.index for r in io.list_snapshots(out)] == [0, 1, 2]                # t = 0, 0.25, last good
    assert (out / "config.toml").is_file() and (out / "checkpoint.npz").is_file()
    assert "numerical failure" in (out / "run.log").read_text()


def test_a_volume_drift_past_five_percent_is_logged_where_it_passes(tmp_path, monkeypatch, capsys):
    """The fake capsule's radius is ``4 + 0.12 sin t``, so its volume changes by
    ``(1 + 0.03 sin t)^3 - 1``: it passes +5 % at t = 0.581 and -5 % at t = 3.742,
    first seen by the rows (every 0.05) at t = 0.6 and 3.75; the default
    breathing (+-0.75 %) is never flagged."""
    monkeypatch.setenv("FAKESIM_BREATHE", "0.12")
    out = tmp_path / "drift"
    s = go(config("run.t_end=5"), out).summary
    warned = [line for line in (out / "run.log").read_text().splitlines()
              if "WARNING the enclosed volume has changed" in line]
    assert len(warned) == 2, warned
    assert "by +5.2 % at t = 0.6;" in warned[0] and "by -5.1 % at t = 3.75;" in warned[1]
    assert "numerics.volume_correction = true" in warned[0]
    assert s["volume_drift"] == pytest.approx((1 + 0.03 * math.sin(5.0)) ** 3 - 1, abs=2e-3)
    # the command line also says it on stderr
    from capswim.cli import main
    args = ["run", *[a for item in BASE for a in ("--set", item)], "--set", "run.t_end=1",
            "--out", str(tmp_path / "cli"), "--quiet"]
    assert main(args, make_problem=fakesim.make_problem) == 0
    err = capsys.readouterr().err
    assert err.count("capswim: WARNING: the enclosed volume has changed by +5.2 % at t = 0.6;") == 1
    monkeypatch.delenv("FAKESIM_BREATHE")
    go(config("run.t_end=5"), tmp_path / "small")
    assert "enclosed volume" not in (tmp_path / "small" / "run.log").read_text()


def test_node_to_node_repulsion_on_a_coarse_capsule_is_warned_at_start_and_resume(tmp_path):
    """TINY_RUN's capsule (level 1, radius 4) has triangles twice the squirmer's (level 0,
    radius 1): with the paper's node-to-node distance each session warns once, in run.log."""
    out = tmp_path / "nodes"
    go(config('repulsion.distance="nodes"'), out)
    run(None, out, resume=True, progress=False)
    warned = [line for line in (out / "run.log").read_text().splitlines()
              if 'WARNING repulsion.distance = "nodes"' in line]
    assert len(warned) == 2 and all("2 times the squirmer's (level 0)" in w for w in warned)
    go(config(), tmp_path / "surface")
    assert "repulsion.distance" not in (tmp_path / "surface" / "run.log").read_text()


def test_a_python_warning_of_a_run_goes_to_its_log_and_nothing_global_is_swapped(tmp_path):
    """A warning raised inside a run is written to its run.log; ``warnings.showwarning``
    stays the process's own while the run goes, and the filters are as they were after it."""
    import warnings

    seen, filters = [], list(warnings.filters)

    def warning_problem(config, *, field_protocol=None):
        problem = fakesim.make_problem(config, field_protocol=field_protocol)
        plain = problem.observe

        def observe(state, rates):
            seen.append(warnings.showwarning)
            warnings.warn("a loud step", RuntimeWarning)
            return plain(state, rates)

        problem.observe = observe
        return problem

    before = warnings.showwarning
    real_run(config(), tmp_path / "w", progress=False, make_problem=warning_problem)
    assert seen and all(show is before for show in seen)
    assert warnings.filters == filters
    log = (tmp_path / "w" / "run.log").read_text()
    assert log.count("RuntimeWarning: a loud step (") == 1, log       # each location once


def test_a_plot_failure_is_a_warning_not_a_failed_run(tmp_path, monkeypatch):
    import capswim.plots

    def broken(run_dir):
        raise RuntimeError("no display")

    monkeypatch.setattr(capswim.plots, "plot_run", broken)
    result = go(config(), tmp_path / "p")
    assert result.summary["status"] == "completed"
    log = (tmp_path / "p" / "run.log").read_text()
    assert "WARNING plotting failed (the run itself is fine): RuntimeError: no display" in log


# ---------------------------------------------------------------------------
# the directory is never overwritten; inputs
# ---------------------------------------------------------------------------

def test_existing_directory_is_refused_untouched(tmp_path):
    out = tmp_path / "r"
    go(config(), out)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    with pytest.raises(io.RunDirectoryError, match=r"is not empty; use --resume"):
        go(config(), out)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before


def test_config_as_dict_or_path_and_default_directory(tmp_path, monkeypatch):
    cfg = config()
    path = tmp_path / "c.toml"
    path.write_text(config_to_toml(cfg))
    monkeypatch.chdir(tmp_path)
    a = run(path, progress=False)
    b = run({"capsule": {"mesh_level": 1}, "squirmer": {"mesh_level": 0},
             "run": {"dt": 0.01, "t_end": 1.0, "output_interval": 0.05, "snapshot_interval": 0.25,
                     "checkpoint_interval": 0.5}}, progress=False)
    assert a.out_dir.parent == Path("capswim-runs") and b.out_dir.parent == Path("capswim-runs")
    assert a.out_dir != b.out_dir
    np.testing.assert_array_equal(a.timeseries["x"], b.timeseries["x"])
    with pytest.raises(ValueError, match="config: expected a Config, a dict or a path"):
        run(3, tmp_path / "x")
    with pytest.raises(ValueError, match="out_dir: required with resume=True"):
        run(cfg, resume=True)


# ---------------------------------------------------------------------------
# resume
# ---------------------------------------------------------------------------

def test_resume_after_a_kill_equals_the_uninterrupted_run(tmp_path, monkeypatch):
    cfg = config()
    go(cfg, tmp_path / "whole")
    monkeypatch.setenv("FAKESIM_KILL_AT_STEP", "73")                # dies at t = 0.73
    with pytest.raises(fakesim.SimulatedKill):
        go(cfg, tmp_path / "cut")
    cut = tmp_path / "cut"
    s = json.loads((cut / "summary.json").read_text())
    assert s["status"] == "running" and s["t_end"] == pytest.approx(0.5)   # the last checkpoint explains it
    assert len(io.read_timeseries(cut)["t"]) == 15                          # rows up to 0.70, past the checkpoint
    monkeypatch.delenv("FAKESIM_KILL_AT_STEP")
    resumed = run(None, cut, resume=True, progress=False)
    assert resumed.summary["sessions"] == 2
    assert_same_run(tmp_path / "whole", cut)
    assert "resumed at t = 0.5" in (cut / "run.log").read_text()


def test_resume_after_rupture_stop_and_of_a_finished_run(tmp_path, monkeypatch):
    monkeypatch.setenv("FAKESIM_RATE", "1.0")
    cfg = config("capsule.damage_threshold=0", "capsule.damage_hardening=1", "run.t_end=1.5",
                 "run.checkpoint_interval=0.3")
    go(cfg, tmp_path / "whole")
    monkeypatch.setenv("FAKESIM_KILL_AT_STEP", "80")
    with pytest.raises(fakesim.SimulatedKill):
        go(cfg, tmp_path / "cut")
    monkeypatch.delenv("FAKESIM_KILL_AT_STEP")
    run(cfg, tmp_path / "cut", resume=True, progress=False)
    assert_same_run(tmp_path / "whole", tmp_path / "cut")
    # resuming a finished run changes nothing but the session count
    again = run(cfg, tmp_path / "cut", resume=True, progress=False)
    assert again.summary["sessions"] == 3
    assert_same_run(tmp_path / "whole", tmp_path / "cut")


def test_interrupt_marks_the_summary_and_resume_continues(tmp_path, monkeypatch):
    cfg = config()
    go(cfg, tmp_path / "whole")

    original = fakesim.FakeProblem.checked_rates

    def interrupted(self, state, dt, clock, previous=None):
        if state.step == 61:                  # the step from step 60
            raise KeyboardInterrupt
        return original(self, state, dt, clock, previous)

    monkeypatch.setattr(fakesim.FakeProblem, "checked_rates", interrupted)
    with pytest.raises(KeyboardInterrupt):
        go(cfg, tmp_path / "cut")
    s = json.loads((tmp_path / "cut" / "summary.json").read_text())
    assert s["status"] == "interrupted" and "--resume" in s["failure_reason"]
    monkeypatch.setattr(fakesim.FakeProblem, "checked_rates", original)
    run(cfg, tmp_path / "cut", resume=True, progress=False)
    assert_same_run(tmp_path / "whole", tmp_path / "cut")


def _stop_at(monkeypatch, out, at_step):
    """The fake problem writes ``out/STOP`` when it checks the candidate of ``at_step``."""
    original = fakesim.FakeProblem.checked_rates

    def checked(self, state, dt, clock, previous=None):
        if state.step == at_step:
            (out / io.STOP_FILE).touch()
        return original(self, state, dt, clock, previous)

    monkeypatch.setattr(fakesim.FakeProblem, "checked_rates", checked)


def test_a_stop_request_checkpoints_the_step_and_resume_continues(tmp_path, monkeypatch):
    import capswim.session

    cfg = config()
    go(cfg, tmp_path / "whole")
    cut = tmp_path / "cut"
    monkeypatch.setattr(capswim.session, "STOP_LOOK_SECONDS", 0.0)      # look every step
    _stop_at(monkeypatch, cut, 61)
    res = go(cfg, cut)
    s = json.loads((cut / "summary.json").read_text())
    assert s == res.summary and s["status"] == "stopped" and "--resume" in s["failure_reason"]
    stopped_at = s["t_end"]
    assert 0.0 < stopped_at < cfg.run.t_end and not (cut / io.STOP_FILE).exists()
    from capswim.checkpoints import read_checkpoint
    assert read_checkpoint(cut / io.CHECKPOINT_FILE).fields["t"] == stopped_at   # that step
    assert "stopped on request" in (cut / "run.log").read_text()
    monkeypatch.undo()
    resumed = run(cfg, cut, resume=True, progress=False)
    assert resumed.summary["status"] == "completed" and resumed.summary["sessions"] == 2
    assert_same_run(tmp_path / "whole", cut)


def test_the_stop_request_is_looked_for_once_a_look_interval(tmp_path, monkeypatch):
    # a look every hour: the first look (after the first step) finds nothing, and a request
    # written later waits for the next look, which this short run never reaches
    import capswim.session

    monkeypatch.setattr(capswim.session, "STOP_LOOK_SECONDS", 3600.0)
    cut = tmp_path / "cut"
    _stop_at(monkeypatch, cut, 5)
    assert go(config(), cut).summary["status"] == "completed"
    assert (cut / io.STOP_FILE).exists()


def test_a_folder_named_stop_is_no_stop_request(tmp_path, monkeypatch):
    import capswim.session

    monkeypatch.setattr(capswim.session, "STOP_LOOK_SECONDS", 0.0)
    cut = tmp_path / "cut"
    original = fakesim.FakeProblem.checked_rates

    def checked(self, state, dt, clock, previous=None):
        if state.step == 5:
            (cut / io.STOP_FILE).mkdir(exist_ok=True)
        return original(self, state, dt, clock, previous)

    monkeypatch.setattr(fakesim.FakeProblem, "checked_rates", checked)
    assert go(config(), cut).summary["status"] == "completed"
    assert (cut / io.STOP_FILE).is_dir()


def test_resume_without_a_checkpoint_starts_again(tmp_path):
    cfg = config()
    go(cfg, tmp_path / "whole")
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "config.toml").write_text(config_to_toml(cfg))
    (cut / "timeseries.csv").write_text("t,x\n0.0,1.0\n0.05,")            # killed before its first checkpoint
    run(None, cut, resume=True, progress=False)
    assert_same_run(tmp_path / "whole", cut)


def test_resume_refuses_another_config(tmp_path):
    cfg = config()
    go(cfg, tmp_path / "r")
    with pytest.raises(io.RunDirectoryError,
                       match=r"different configuration: capsule\.Ca \(0\.15 in the directory, 0\.2 given\)"):
        run(config("capsule.Ca=0.2"), tmp_path / "r", resume=True, progress=False)
    with pytest.raises(io.RunDirectoryError, match="has no config.toml"):
        run(None, tmp_path / "nothing", resume=True, progress=False)
    # the same values under another preset name are the same run
    same = load_config(tmp_path / "r" / "config.toml", preset="paper", overrides=BASE)
    assert same.preset == "paper"
    run(same, tmp_path / "r", resume=True, progress=False)


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_sigkill_after_a_checkpoint_then_resume(tmp_path):
    """A real ``kill -9`` of ``capswim run`` (on the fake problem: ``python -m fakesim run``)
    after its first checkpoint, then --resume."""
    cfg = config("run.t_end=2.0")
    path = tmp_path / "c.toml"
    path.write_text(config_to_toml(cfg))
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
           "FAKESIM_SLEEP": "0.02"}
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "fakesim", "run", str(path), "--out", str(cut),
                             "--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:                          # wait for the checkpoint at t = 0.5
            try:
                t_ckpt = json.loads((cut / "summary.json").read_text())["t_end"]
            except (OSError, ValueError, KeyError):
                t_ckpt = 0.0
            if t_ckpt >= 0.5 or proc.poll() is not None:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.15)                                            # a few rows past the checkpoint
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert json.loads((cut / "summary.json").read_text())["status"] == "running"
    env.pop("FAKESIM_SLEEP")
    done = subprocess.run([sys.executable, "-m", "fakesim", "run", "--resume", str(cut), "--quiet"],
                          env=env, capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr
    go(cfg, tmp_path / "whole")
    assert_same_run(tmp_path / "whole", cut)


# ---------------------------------------------------------------------------
# progress, figures of one-body runs, runs side by side
# ---------------------------------------------------------------------------

def test_progress_bar_over_simulated_time(tmp_path, capsys):
    run(config(), tmp_path / "p", progress=True)
    err = capsys.readouterr().err
    assert "t=1.000/1.000" in err and "steps_per_s=" in err and "d_max=0" in err
    run(config(), tmp_path / "q", progress=False)
    assert capsys.readouterr().err == ""


def test_figures_of_one_body_runs(tmp_path, with_plots):
    free = go(config("capsule.enabled=false"), tmp_path / "free")
    assert sorted(p.name for p in (free.out_dir / "plots").iterdir()) == ["trajectory.pdf", "trajectory.png"]
    assert free.summary["state"] == "undamaged" and free.summary["d_max"] is None
    assert free.summary["min_gap"] is None and free.summary["min_surface_gap"] is None
    assert not (free.out_dir / "capsule.xdmf").exists()
    alone = go(config("squirmer.enabled=false"), tmp_path / "alone")
    assert sorted(p.name for p in (alone.out_dir / "plots").iterdir()) == [
        "capsule.pdf", "capsule.png", "damage.pdf", "damage.png"]
    assert not (alone.out_dir / "squirmer.xdmf").exists()


def test_runs_in_threads_keep_their_logs_apart(tmp_path):
    import threading

    outs = [tmp_path / "a", tmp_path / "b"]
    threads = [threading.Thread(target=go, args=(config(), out)) for out in outs]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for out, other in (outs, outs[::-1]):
        log = (out / "run.log").read_text()
        assert str(out) in log and str(other) not in log
        assert json.loads((out / "summary.json").read_text())["status"] == "completed"


@pytest.mark.parametrize("t_end, steps", [(0.05, 1), (0.0501, 1), (0.25, 3)])
def test_the_last_fixed_step_lands_on_t_end(tmp_path, t_end, steps):
    """A t_end that is not a multiple of run.dt: the last midpoint step is shortened to land on it
    (a free squirmer, whose centre then moves exactly U0 t_end along e)."""
    cfg = {"capsule": {"enabled": False}, "squirmer": {"mesh_level": 1},
           "run": {"dt": 0.1, "t_end": t_end, "output_interval": 0.1,
                   "snapshot_interval": 0.1, "checkpoint_interval": 0.1}}
    result = run(cfg, tmp_path / "r", progress=False)
    assert result.summary["t_end"] == pytest.approx(t_end, rel=1e-12, abs=1e-15)
    assert result.summary["steps"] == steps
    ts = result.timeseries
    assert ts["t"][-1] == pytest.approx(t_end, rel=1e-12, abs=1e-15)
    speed = (ts["x"][-1] - ts["x"][0]) / t_end            # U0 = 1 at this mesh within 5 %
    assert 0.9 < speed < 1.1


def test_the_integrators_record_is_named_so_and_stored_as_before():
    """"work" means the cost estimate alone (capswim.work): the loop's record of its
    integrator is ``Bookkeeping.integrator``, which checkpoints keep under their key
    ``work`` so that runs checkpointed before resume."""
    import dataclasses

    from capswim.session import Bookkeeping

    assert "work" not in {f.name for f in dataclasses.fields(Bookkeeping)}
    book = Bookkeeping(integrator={"rhs_evaluations": 3, "dt_next": None}, config_changes=("a",))
    stored = book.stored()
    assert stored["work"] == {"rhs_evaluations": 3, "dt_next": None} and "integrator" not in stored
    assert Bookkeeping.from_stored(stored) == book
    with pytest.raises(TypeError):
        Bookkeeping.from_stored({**stored, "unknown": 1})

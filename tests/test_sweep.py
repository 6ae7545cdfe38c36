"""Sweeps on Dask: the plan (values, names, its checks) and its execution.

The execution tests use a stand-in runner (cheap, deterministic, counts its
calls) on a local cluster of two worker processes; the end-to-end tests at
the bottom run the real ``capswim sweep`` command on tiny meshes.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
import types
from pathlib import Path

import cloudpickle
import numpy as np
import pytest

from capswim import io, studies
from capswim.config import ConfigError, config_to_toml, load_config
from conftest import CHEAP_SHEAR_CASE

# The stand-in runner below must reach spawned worker processes, which cannot
# import this test module: pickle its functions by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


# ---------------------------------------------------------------------------
# values and names
# ---------------------------------------------------------------------------

def test_range_tables_include_stop_and_round():
    assert studies.expand_values("k", {"start": 0.05, "stop": 0.15, "num": 5}) == \
        [0.05, 0.075, 0.1, 0.125, 0.15]
    # 0.1 + 2*0.1 is 0.30000000000000004 in floats: rounded to 12 digits
    assert studies.expand_values("k", {"start": 0.1, "stop": 0.3, "step": 0.1}) == [0.1, 0.2, 0.3]
    assert studies.expand_values("k", {"start": 0, "stop": 60, "step": 15}) == [0, 15, 30, 45, 60]
    assert studies.expand_values("k", {"start": 3, "stop": -3, "step": -3}) == [3, 0, -3]
    assert studies.expand_values("k", {"start": 0.2, "stop": 0.2, "num": 1}) == [0.2]
    # a stop that the step does not reach is not passed
    assert studies.expand_values("k", {"start": 0.0, "stop": 1.0, "step": 0.3}) == [0.0, 0.3, 0.6, 0.9]
    assert studies.expand_values("k", [1, "a"]) == [1, "a"]


@pytest.mark.parametrize("spec, match", [
    ([], "empty list"),
    ({"start": 0, "stop": 1}, "exactly one of num or step"),
    ({"start": 0, "stop": 1, "num": 2, "step": 1}, "exactly one of num or step"),
    ({"start": 0, "stop": 1, "num": 0}, r"num must be an integer in \[1, 100000\]"),
    ({"start": 0, "stop": 1, "step": -0.5}, "step must be a non-zero number"),
    ({"start": 0, "stop": 1, "step": 0}, "step must be a non-zero number"),
    ({"start": "a", "stop": 1, "num": 3}, "start and stop must be finite numbers"),
    (0.1, "expected a list of values or a range table"),
])
def test_bad_value_specs_name_the_key(spec, match):
    with pytest.raises(studies.SweepError, match=match) as info:
        studies.expand_values("vary.capsule.Ca", spec)
    assert "vary.capsule.Ca" in str(info.value)


def test_case_names_are_short_stable_and_unique():
    cases = [{"capsule.Ca": 0.1, "squirmer.beta": -3.0}, {"capsule.Ca": 0.05, "squirmer.beta": 3}]
    assert studies.case_names(cases) == ["Ca=0.1_beta=-3", "Ca=0.05_beta=3"]
    assert studies.case_names(cases) == studies.case_names([dict(c) for c in cases])
    # two keys with the same last part: whole keys
    assert studies.case_names([{"capsule.radius": 4.0, "squirmer.radius": 1.0}]) == \
        ["capsule.radius=4_squirmer.radius=1"]
    # values that sanitise to the same text get a hash each
    names = studies.case_names([{"field.kind": "a b"}, {"field.kind": "a/b"}])
    assert names[0].startswith("kind=a-b_") and names[1].startswith("kind=a-b_")
    assert names[0] != names[1] and all(len(n) == len("kind=a-b_") + 8 for n in names)
    # too long: cut and hashed, still unique
    long = [{"squirmer.position": [float(i), 1.2345678901234, 2.3456789012345]} for i in range(3)]
    names = studies.case_names([dict(c, **{"run.t_end": 1.23456789012}) for c in long])
    assert all(len(n) <= 80 for n in names) and len(set(names)) == 3
    assert studies.format_value([0, 2.0, 0]) == "0,2,0" and studies.format_value(True) == "true"


# ---------------------------------------------------------------------------
# the plan
# ---------------------------------------------------------------------------

def test_plan_is_the_product_of_vary_times_zip(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text('[squirmer]\nbeta = 1.0\n[run]\nt_end = 3.0\n')
    data = {
        "base": "base.toml",
        "fixed": {"squirmer.theta_deg": 20},
        "vary": {"capsule.Ca": [0.05, 0.1], "squirmer.beta": {"start": -3, "stop": 3, "num": 3}},
        "zip": {"field.amplitude": [10, 20], "field.t_on": [1, 2]},
    }
    plan = studies.parse_sweep(data, base_dir=tmp_path, sets=["run.dt=0.004"])
    assert plan.varied == ("capsule.Ca", "squirmer.beta", "field.amplitude", "field.t_on")
    assert len(plan.cases) == 2 * 3 * 2
    seen = {(c.params["capsule.Ca"], c.params["squirmer.beta"], c.params["field.amplitude"])
            for c in plan.cases}
    assert len(seen) == 12
    for c in plan.cases:
        cfg = c.config
        assert cfg.capsule.Ca == c.params["capsule.Ca"]
        assert cfg.squirmer.beta == c.params["squirmer.beta"]
        # zipped: amplitude 10 goes with t_on 1, 20 with 2
        assert cfg.field.t_on == {10: 1.0, 20: 2.0}[c.params["field.amplitude"]]
        assert cfg.squirmer.theta_deg == 20.0 and cfg.run.t_end == 3.0 and cfg.run.dt == 0.004
    assert plan.effective["base"] == str(base.resolve())
    assert plan.effective["fixed"] == {"squirmer.theta_deg": 20, "run.dt": 0.004}


def test_preset_of_the_command_line_wins(tmp_path):
    data = {"preset": "quick", "vary": {"capsule.Ca": [0.1]}}
    assert studies.parse_sweep(data).cases[0].config.capsule.mesh_level == 3
    assert studies.parse_sweep(data, preset="paper").cases[0].config.capsule.mesh_level == 5


@pytest.mark.parametrize("data, error, match", [
    ({"vary": {"capsule.Cx": [0.1]}}, ConfigError, r"capsule\.Cx"),
    ({"vary": {"capsule.Ca": []}}, studies.SweepError, "empty list"),
    ({"vary": {"capsule.Ca": [0.1, -0.1]}}, ConfigError, r"case Ca=-0\.1: capsule\.Ca = -0\.1"),
    ({"vary": {"squirmer.theta_deg": [10, 80]}}, ConfigError, "theta_deg = 80"),
    ({"zip": {"capsule.Ca": [0.1, 0.2], "squirmer.beta": [1]}}, studies.SweepError, "unequal length"),
    ({"vary": {"capsule.Ca": [0.1]}, "fixed": {"capsule.Ca": 0.2}}, studies.SweepError, "both fixed and varied"),
    ({"vary": {"capsule.Ca": [0.1]}, "zip": {"capsule.Ca": [0.2]}}, studies.SweepError, "varied twice"),
    ({"fixed": {"capsule.Ca": 0.2}}, studies.SweepError, "nothing to vary"),
    ({"vary": {"capsule.Ca": [0.1]}, "bogus": 1}, studies.SweepError, "unknown sweep key"),
    ({"vary": {"Ca": [0.1]}}, studies.SweepError, "'section.key'"),
    ({"vary": {"capsule.Ca": [0.1]}, "preset": "fast"}, ConfigError, "preset"),
])
def test_bad_sweeps_are_rejected_with_the_reason(data, error, match):
    with pytest.raises(error, match=match):
        studies.parse_sweep(data)


# ---------------------------------------------------------------------------
# execution with a stand-in runner on two local worker processes
# ---------------------------------------------------------------------------

def fake_run(config, out_dir, *, resume, progress):
    """A run that writes a run directory like capswim.run.run, in ~0.3 s.

    Its state depends on Ca; Ca = 0.13 raises (a numerical failure) and
    Ca = 0.17 kills its worker process. Every call appends to calls.log.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "calls.log", "a") as fh:
        fh.write(f"resume={resume} pid={os.getpid()}\n")
    (out / "config.toml").write_text(config_to_toml(config))
    ca = config.capsule.Ca
    if ca == 0.17:
        os._exit(1)
    time.sleep(0.3)
    if ca == 0.13:
        raise FloatingPointError("step 12: capsule crossed the squirmer")
    d_max = min(1.0, 10.0 * max(0.0, ca - 0.04))
    state = "ruptured" if d_max >= 0.9 else ("damaged" if d_max > 0 else "undamaged")
    summary = {"state": state, "d_max": d_max, "t_rupture": 1.5 if state == "ruptured" else None,
               "t_end": config.run.t_end, "steps": 7, "min_gap": 0.25, "wall_seconds": 0.3,
               "status": "completed", "failure_reason": None,
               "numba_threads": os.environ.get("NUMBA_NUM_THREADS")}
    (out / "summary.json").write_text(json.dumps(summary))
    return types.SimpleNamespace(summary=summary, timeseries={})


@pytest.fixture
def client(dask_client):
    return dask_client


def calls(case_dir: Path) -> int:
    path = case_dir / "calls.log"
    return len(path.read_text().splitlines()) if path.exists() else 0


def _plan(values):
    return studies.parse_sweep({"fixed": {"run.t_end": 2.0}, "vary": {"capsule.Ca": values}})


def test_every_case_runs_once_and_results_are_recorded(tmp_path, client):
    plan = _plan([0.05, 0.1, 0.13, 0.15])
    res = studies.run_sweep(plan, tmp_path, client=client, runner=fake_run, progress=False)
    rows = {r["name"]: r for r in studies.read_results(tmp_path)}
    assert list(rows) == ["Ca=0.05", "Ca=0.1", "Ca=0.13", "Ca=0.15"]
    for name, row in rows.items():
        assert calls(tmp_path / "cases" / name) == 1, name
    assert rows["Ca=0.05"]["state"] == "damaged" and rows["Ca=0.05"]["d_max"] == pytest.approx(0.1)
    assert rows["Ca=0.1"]["state"] == "damaged" and rows["Ca=0.1"]["status"] == "completed"
    assert rows["Ca=0.15"]["state"] == "ruptured" and rows["Ca=0.15"]["t_rupture"] == 1.5
    assert rows["Ca=0.13"]["status"] == "failed"
    assert rows["Ca=0.13"]["reason"] == "FloatingPointError: step 12: capsule crossed the squirmer"
    assert rows["Ca=0.05"]["capsule.Ca"] == 0.05 and rows["Ca=0.15"]["t_end"] == 2.0
    assert (res.n_completed, res.n_failed, res.reused) == (3, 1, 0)
    # one thread per case in the workers
    summary = studies.read_summary(tmp_path / "cases" / "Ca=0.1")
    assert summary["numba_threads"] == "1"
    # the plan and the sweep file are written beside the cases
    cases = (tmp_path / "cases.csv").read_text().splitlines()
    assert cases == ["name,capsule.Ca", "Ca=0.05,0.05", "Ca=0.1,0.1", "Ca=0.13,0.13", "Ca=0.15,0.15"]
    assert "capsule.Ca" in (tmp_path / "sweep.toml").read_text()

    # re-running: finished cases are read (the failed one too), nothing recomputed
    res2 = studies.run_sweep(plan, tmp_path, client=client, runner=fake_run, progress=False)
    assert res2.reused == 3
    assert all(calls(tmp_path / "cases" / n) == 1 for n in rows if n != "Ca=0.13")
    # the failure was an exception of the runner (no summary): run again, resumed
    assert calls(tmp_path / "cases" / "Ca=0.13") == 2
    assert "resume=True" in (tmp_path / "cases" / "Ca=0.13" / "calls.log").read_text()
    assert studies.read_results(tmp_path) == list(rows.values())


def stopped_once_run(config, out_dir, *, resume, progress):
    """fake_run, but Ca = 0.1 is stopped on request the first time (its user touched STOP)."""
    out = Path(out_dir)
    if config.capsule.Ca == 0.1 and not resume:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "calls.log", "a") as fh:
            fh.write("resume=False\n")
        (out / "config.toml").write_text(config_to_toml(config))
        summary = {"state": "undamaged", "d_max": 0.0, "t_rupture": None, "t_end": 1.0,
                   "steps": 3, "min_gap": 0.25, "wall_seconds": 0.1, "status": "stopped",
                   "failure_reason": "stopped on request"}
        (out / "summary.json").write_text(json.dumps(summary))
        return types.SimpleNamespace(summary=summary, timeseries={})
    return fake_run(config, out_dir, resume=resume, progress=progress)


def test_a_case_stopped_on_request_is_counted_and_resumed(tmp_path, client, monkeypatch, capsys):
    plan = _plan([0.05, 0.1])
    res = studies.run_sweep(plan, tmp_path, client=client, runner=stopped_once_run,
                            progress=False)
    assert (res.n_completed, res.n_failed, res.n_stopped) == (1, 0, 1)
    assert {r["name"]: r["status"] for r in studies.read_results(tmp_path)} == {
        "Ca=0.05": "completed", "Ca=0.1": "stopped"}
    again = studies.run_sweep(plan, tmp_path, client=client, runner=stopped_once_run,
                              progress=False)
    assert (again.n_completed, again.n_stopped, again.reused) == (2, 0, 1)
    assert (tmp_path / "cases" / "Ca=0.1" / "calls.log").read_text().splitlines()[-1].startswith(
        "resume=True")
    # the command's last line says so
    import capswim.cli

    monkeypatch.setattr(studies, "run_sweep", lambda *a, **k: res)
    sweep = tmp_path / "s.toml"
    sweep.write_text('[vary]\n"capsule.Ca" = [0.05, 0.1]\n')
    assert capswim.cli.main(["sweep", str(sweep), "--out", str(tmp_path), "--quiet"]) == 0
    assert ("sweep: 2 cases, 1 completed, 0 failed, 1 stopped on request (run the same command "
            "to resume them), 0 reused") in capsys.readouterr().out


def test_the_progress_bar_counts_running_cases_not_those_queued_on_a_worker(client):
    # the scheduler hands each one-thread worker two tasks (worker saturation 1.1): the
    # bar said running=2 with --workers 1; it must count one per worker thread
    from capswim.studies.progress import count_running

    futures = [client.submit(time.sleep, 4.0, pure=False) for _ in range(6)]
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            if sum(len(ks) for ks in client.processing().values()) >= 4:
                break
            time.sleep(0.05)
        assert sum(len(ks) for ks in client.processing().values()) >= 3   # queued ones exist
        assert count_running(client, {f.key for f in futures}) == 2
        assert count_running(client, set()) == 0
    finally:
        client.cancel(futures)


def test_the_progress_bar_shows_where_the_pending_runs_are_in_simulated_time(tmp_path):
    """A lone long run shows its time (hours per unit of time in a head-on stall);
    several, their share of their spans. Read from the rows' tail, a partial row skipped."""
    from capswim.studies.progress import simulated_progress
    from capswim.studies.results import simulated_time

    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b):
        d.mkdir()
    assert simulated_time(a) is None                                 # no time series yet
    (a / io.TIMESERIES_FILE).write_text("t,x\n")
    assert simulated_time(a) is None                                 # the header only
    rows = "t,x\n" + "".join(f"{0.2 * k:.1f},{k}\n" for k in range(2000)) + "400.2,3"
    (a / io.TIMESERIES_FILE).write_text(rows)                        # 30 kB, a row being written
    assert simulated_time(a) == pytest.approx(399.8)
    (b / io.TIMESERIES_FILE).write_text("t,x\n0.0,1\n25.0,2\n")
    span = lambda t_end: load_config(overrides=[f"run.t_end={t_end}"])
    assert simulated_progress({"b": (span(150.0), b)}) == {"t": "25/150"}
    assert simulated_progress({"b": (span(150.0), b), "c": (span(50.0), c)}) == {"simulated": "12%"}
    assert simulated_progress({"a": (span(150.0), a)}) == {"t": "150/150"}   # capped at t_end
    assert simulated_progress({"c": (span(150.0), c)}) == {}


def test_into_a_log_file_the_progress_bar_redraws_every_30_s_or_when_a_run_ends():
    """On a terminal the bar redraws at every poll (2 s); into a batch job's log each
    redraw is a line, so there it waits 30 s unless a run has just finished (at one
    line every 2 s, a 7-hour stall would write 12 600)."""
    from capswim.studies.progress import LOG_REDRAW_EVERY, redraw_due

    assert LOG_REDRAW_EVERY == 30.0
    assert redraw_due(True, False, 2.0)                          # terminal: every poll
    assert not redraw_due(False, False, 29.9)                    # log: not yet
    assert redraw_due(False, False, 30.0)
    assert redraw_due(False, True, 2.0)                          # a run has finished
    assert redraw_due(False, False, math.inf)                    # the first draw


# A script run like the ``capswim`` console script: it imports capswim (hence numba)
# at the top, so every spawned Dask worker, which re-imports the parent's __main__,
# has read numba's configuration before the Nanny sets NUMBA_NUM_THREADS.
_COMPILING_SCRIPT = """
import json, sys, types
from pathlib import Path
from capswim.cli import main  # noqa: F401 - what the console script imports
from capswim.studies import open_client, run_case

def compiling_run(config, out_dir, *, resume, progress):
    import numba
    numba.njit(lambda x: x + 1)(1)           # a fresh compilation re-reads numba's config
    summary = {"status": "completed", "threads": numba.get_num_threads(),
               "pool": numba.config.NUMBA_NUM_THREADS}
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "threads.json").write_text(json.dumps(summary))
    return types.SimpleNamespace(summary=summary)

if __name__ == "__main__":
    threads = int(sys.argv[2])
    with open_client(workers=1, threads=threads) as client:
        rec = client.submit(run_case, None, sys.argv[1], threads=threads,
                            runner=compiling_run, pure=False).result()
    print(json.dumps(rec))
"""


@pytest.mark.parametrize("threads", [1, 2])
def test_a_case_that_compiles_runs_with_threads_numba_threads(tmp_path, threads):
    """A worker whose numba was imported before its NUMBA_NUM_THREADS was set
    (the parent's value, 3, differs from --threads) compiles and runs with a
    pool of ``threads`` threads: it used to launch the pool at the stale size,
    and then every compilation raised RuntimeError (a non-editable install,
    whose Numba cache is empty, failed every case)."""
    import subprocess

    script = tmp_path / "study.py"
    script.write_text(_COMPILING_SCRIPT)
    env = dict(os.environ, NUMBA_NUM_THREADS="3")
    proc = subprocess.run([sys.executable, str(script), str(tmp_path / "case"), str(threads)],
                          env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rec = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (rec["status"], rec["reason"]) == ("completed", None), rec
    got = json.loads((tmp_path / "case" / "threads.json").read_text())
    assert got == {"status": "completed", "threads": threads, "pool": threads}


def test_a_pool_launched_earlier_keeps_its_size_and_compilations_work(tmp_path):
    """A worker whose Numba pool runs already (3 threads) when its environment
    says 1: as the pool is configured its Numba keeps that size, the task bounds
    the threads to 1 and later compilations agree with the pool instead of
    raising RuntimeError."""
    import subprocess

    code = ("import os, numba\n"
            "numba.set_num_threads(2)                      # launches the pool of 3\n"
            "os.environ['NUMBA_NUM_THREADS'] = '1'          # as a Nanny's env does\n"
            "from capswim.studies.threads import configure_numba_threads\n"
            "from capswim.studies.pool import limit_threads\n"
            "configure_numba_threads()\n"
            "limit_threads(1)\n"
            "numba.njit(lambda x: x + 1)(1)\n"
            "print(numba.get_num_threads(), numba.config.NUMBA_NUM_THREADS)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, NUMBA_NUM_THREADS="3"), timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.split() == ["1", "3"]


def test_a_task_writes_no_environment_variable(tmp_path, monkeypatch):
    """run_case (the task) bounds its threads without touching ``os.environ``: the
    environment is the pool's, set as it is configured."""
    from capswim.studies.pool import run_case

    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    before = dict(os.environ)
    rec = run_case(_plan([0.05]).cases[0].config, str(tmp_path / "c"), threads=1,
                   runner=fake_run)
    assert rec["status"] == "completed" and dict(os.environ) == before


def test_the_problem_factory_reaches_the_workers(tmp_path, client, no_plots):
    """run_sweep(make_problem=...) runs each case on that problem (fakesim's, pickled by
    reference to the workers): the same run directory as the fake run made here."""
    import fakesim
    from capswim.run import run

    fixed = {"capsule.mesh_level": 1, "squirmer.mesh_level": 0, "run.dt": 0.01, "run.t_end": 0.5}
    plan = studies.parse_sweep({"fixed": fixed, "vary": {"capsule.Ca": [0.1, 0.2]}})
    res = studies.run_sweep(plan, tmp_path / "sweep", client=client, progress=False,
                            make_problem=fakesim.make_problem)
    assert res.n_completed == 2
    for case in plan.cases:
        here = run(case.config, tmp_path / "here" / case.name, progress=False,
                   make_problem=fakesim.make_problem)
        assert here.summary["timing"].keys() == {"rates", "step", "output_io"}   # fake timings
        fakesim.assert_same_run(here.out_dir, tmp_path / "sweep" / "cases" / case.name)


def fake_problem_run(config, out_dir, *, resume, progress):
    """The real run loop on the fake problem of tests/fakesim.py."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import fakesim
    from capswim.run import run

    return run(config, out_dir, resume=resume, progress=False, make_problem=fakesim.make_problem)


def test_the_integrator_keys_pass_through_a_sweep(tmp_path, client):
    fixed = {"run.t_end": 0.3, "run.dt": 0.01, "run.tolerance": 1e-4, "run.dt_max": 0.02,
             "capsule.mesh_level": 1, "squirmer.mesh_level": 0}
    plan = studies.parse_sweep({"fixed": fixed, "vary": {"run.integrator": ["midpoint", "adaptive"]}})
    studies.run_sweep(plan, tmp_path, client=client, runner=fake_problem_run, progress=False)
    for integrator in ("midpoint", "adaptive"):
        case = tmp_path / "cases" / f"integrator={integrator}"
        summary = studies.read_summary(case)
        assert summary["status"] == "completed" and summary["integrator"] == integrator
        run_cfg = load_config(case / "config.toml").run
        assert (run_cfg.integrator, run_cfg.tolerance, run_cfg.dt_max) == (integrator, 1e-4, 0.02)
    steps = {i: studies.read_summary(tmp_path / "cases" / f"integrator={i}")["steps"]
             for i in ("midpoint", "adaptive")}
    assert steps["midpoint"] == 30 and steps["adaptive"] != 30


def test_a_dying_worker_is_a_failed_case_not_a_failed_sweep(tmp_path, client):
    plan = _plan([0.05, 0.17, 0.15])
    res = studies.run_sweep(plan, tmp_path, client=client, runner=fake_run, progress=False)
    rows = {r["name"]: r for r in studies.read_results(tmp_path)}
    assert rows["Ca=0.17"]["status"] == "failed" and "KilledWorker" in rows["Ca=0.17"]["reason"]
    assert rows["Ca=0.05"]["status"] == rows["Ca=0.15"]["status"] == "completed"
    assert res.n_failed == 1
    # the cluster is still usable after the death
    assert client.submit(sum, [1, 2], pure=False).result(timeout=60) == 3


def test_a_case_directory_of_another_configuration_is_refused(tmp_path, client):
    studies.run_sweep(_plan([0.05]), tmp_path, client=client, runner=fake_run, progress=False)
    other = studies.parse_sweep({"fixed": {"run.t_end": 3.0}, "vary": {"capsule.Ca": [0.05]}})
    with pytest.raises(studies.SweepError, match="another configuration"):
        studies.run_sweep(other, tmp_path, client=client, runner=fake_run, progress=False)
    assert calls(tmp_path / "cases" / "Ca=0.05") == 1


def test_results_csv_is_rewritten_as_cases_finish(tmp_path, client, monkeypatch):
    """Rows of unfinished cases say pending; the file is never half-written."""
    plan = _plan([0.05, 0.1, 0.15])
    seen = []
    original = io.atomic_write_text

    def spy(path, text):
        original(path, text)
        if path.name == "results.csv":
            seen.append([r["status"] for r in studies.read_results(tmp_path)])

    monkeypatch.setattr(io, "atomic_write_text", spy)
    studies.run_sweep(plan, tmp_path, client=client, runner=fake_run, progress=False)
    monkeypatch.undo()
    assert seen[0] == ["pending"] * 3
    assert [s.count("completed") for s in seen] == [0, 1, 2, 3]
    assert not list(tmp_path.glob(".results.csv*"))


# ---------------------------------------------------------------------------
# end to end: the real ``capswim sweep`` on a cheap case
# ---------------------------------------------------------------------------
# The cheap case of conftest.py (a capsule alone in shear, about a second a run).

CHEAP_SWEEP = """\
base = "cheap.toml"
[vary]
"capsule.Ca" = [0.05, 0.1, 0.2, 0.3]
"""

FIELDS = ("state", "d_max", "t_rupture", "t_end", "steps", "status")


def write_cheap(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cheap.toml").write_text(CHEAP_SHEAR_CASE)
    (folder / "sweep.toml").write_text(CHEAP_SWEEP)
    return folder / "sweep.toml"


def capswim(*args, cwd=None, **kw):
    import subprocess

    return subprocess.run([sys.executable, "-m", "capswim.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300, **kw)


def results(folder: Path) -> dict[str, dict]:
    return {r["name"]: r for r in studies.read_results(folder)}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The cheap sweep, uninterrupted, through the command line (2 workers)."""
    folder = tmp_path_factory.mktemp("reference")
    sweep_file = write_cheap(folder)
    proc = capswim("sweep", sweep_file, "--out", folder / "out", "--workers", 2, "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert "4 cases, 4 completed, 0 failed, 0 reused" in proc.stdout
    return folder / "out"


@pytest.mark.e2e
def test_real_sweep_runs_every_case_once(reference):
    rows = results(reference)
    assert list(rows) == ["Ca=0.05", "Ca=0.1", "Ca=0.2", "Ca=0.3"]
    states = [rows[n]["state"] for n in rows]
    assert states == ["damaged", "damaged", "ruptured", "ruptured"]
    d = [rows[n]["d_max"] for n in rows]
    assert 0.01 < d[0] < d[1] < 0.06 <= min(d[2:]) < 0.07, d     # more Ca, more damage
    assert rows["Ca=0.3"]["t_rupture"] < rows["Ca=0.2"]["t_rupture"] < 0.5   # and sooner
    for name, row in rows.items():
        s = studies.read_summary(reference / "cases" / name)
        assert s["sessions"] == 1 and s["status"] == "completed"   # computed once
        assert row["steps"] == s["steps"] and row["d_max"] == s["d_max"]
        assert row["wall_seconds"] == s["wall_seconds"]
    # not ruptured: ran to t_end; ruptured: stopped at the rupture, before t_end
    assert rows["Ca=0.05"]["steps"] == 50 and rows["Ca=0.05"]["t_rupture"] is None
    assert rows["Ca=0.3"]["t_rupture"] == pytest.approx(rows["Ca=0.3"]["t_end"])
    assert rows["Ca=0.3"]["steps"] < rows["Ca=0.2"]["steps"] < 50
    # a phase diagram of the one swept parameter
    from capswim.plots import plot_directory

    paths = plot_directory(reference, out_dir=reference / "figs")
    # no squirmer in this case: no trajectory figure; each case's membrane at its end
    assert sorted(p.name for p in paths) == ["damage_histories.pdf", "damage_histories.png",
                                             "damage_maps.pdf", "damage_maps.png",
                                             "phase_Ca.pdf", "phase_Ca.png"]


def _group_alive(pgid: int) -> list[int]:
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(stat.parent.name))
    return alive


def _kill_part_way(sweep_file: Path, out: Path) -> bool:
    """Run the sweep and SIGKILL its process group once a case has finished and another has
    checkpointed; True if, after the kill, one is still completed and another still
    part-way (a case can finish in the moment between the look and the kill)."""
    import signal
    import subprocess

    proc = subprocess.Popen([sys.executable, "-m", "capswim.cli", "sweep", str(sweep_file),
                             "--out", str(out), "--workers", "2", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            summaries = [studies.read_summary(d) for d in (out / "cases").glob("*")]
            status = [s["status"] for s in summaries if s]
            partial = [s for s in summaries if s and s["status"] == "running" and s["steps"] > 0]
            if "completed" in status and partial:
                break
            assert proc.poll() is None, "the sweep ended before it could be killed part-way"
            time.sleep(0.05)
        else:
            pytest.fail("no case finished within the deadline")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    for _ in range(100):
        if not _group_alive(proc.pid):
            break
        time.sleep(0.1)
    assert not _group_alive(proc.pid), "worker processes outlived the killed sweep"
    after = [studies.read_summary(d) or {} for d in (out / "cases").glob("*")]
    return (any(s.get("status") == "completed" for s in after)
            and any(s.get("status") == "running" and s.get("steps", 0) > 0 for s in after))


@pytest.mark.e2e
def test_killed_sweep_resumes_without_recomputing(tmp_path, reference):
    sweep_file = write_cheap(tmp_path)
    for attempt in range(3):                  # a lost race is retried in a fresh directory
        out = tmp_path / f"out{attempt}"
        if _kill_part_way(sweep_file, out):
            break
    else:
        pytest.fail("three kills in a row came after the part-way case had finished")

    done = {d.name: (d / "summary.json").stat().st_mtime_ns for d in (out / "cases").glob("*")
            if (studies.read_summary(d) or {}).get("status") == "completed"}
    walls = {n: studies.read_summary(out / "cases" / n)["wall_seconds"] for n in done}
    unfinished = [d.name for d in (out / "cases").glob("*") if d.name not in done]
    assert done and unfinished

    again = capswim("sweep", sweep_file, "--out", out, "--workers", 2, "--quiet")
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"{len(done)} reused" in again.stdout
    for name, mtime in done.items():   # finished cases were not touched
        assert (out / "cases" / name / "summary.json").stat().st_mtime_ns == mtime
        assert studies.read_summary(out / "cases" / name)["wall_seconds"] == walls[name]
    sessions = {n: studies.read_summary(out / "cases" / n)["sessions"] for n in unfinished}
    assert max(sessions.values()) == 2, sessions      # at least one resumed from its checkpoint
    ref, got = results(reference), results(out)
    assert list(got) == list(ref)
    for name in ref:
        for key in FIELDS:
            assert got[name][key] == ref[name][key], (name, key, got[name], ref[name])


@pytest.fixture
def dask_cluster():
    """A scheduler and two single-threaded workers as separate processes on 127.0.0.1."""
    import signal
    import socket
    import subprocess

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    procs = [subprocess.Popen(["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    procs.append(subprocess.Popen(["dask", "worker", address, "--nworkers", "2", "--nthreads", "1",
                                   "--no-dashboard", "--host", "127.0.0.1"], env=env,
                                  start_new_session=True, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL))
    try:
        from distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)


@pytest.mark.e2e
def test_sweep_on_an_external_scheduler(tmp_path, reference, dask_cluster):
    sweep_file = write_cheap(tmp_path)
    proc = capswim("sweep", sweep_file, "--out", tmp_path / "out", "--scheduler", dask_cluster,
                   "--quiet")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "4 cases, 4 completed, 0 failed, 0 reused" in proc.stdout, proc.stdout + proc.stderr
    ref, got = results(reference), results(tmp_path / "out")
    for name in ref:
        for key in FIELDS:
            assert got[name][key] == ref[name][key], (name, key, got[name], ref[name])
    # the four cases ran on that scheduler's workers, once each
    from distributed import Client

    with Client(dask_cluster, timeout="30s") as c:
        counts = c.run_on_scheduler(lambda dask_scheduler: {
            k: dict(v.state_counts) for k, v in dask_scheduler.task_prefixes.items()})
    assert counts["capswim"]["memory"] == 4, counts


@pytest.mark.parametrize("sweep_text, message", [
    ('base = "cheap.toml"\n[vary]\n"capsule.Cb" = [0.1]\n', "unknown key capsule.Cb"),
    ('base = "cheap.toml"\n[vary]\n"capsule.Ca" = []\n', "vary.capsule.Ca: empty list"),
    ('base = "cheap.toml"\n[vary]\n"capsule.Ca" = [0.1, 0.0]\n',
     "case Ca=0: capsule.Ca = 0.0 is not allowed: expected in [1e-50, 1e+50]"),
    ('base = "cheap.toml"\n[zip]\n"capsule.Ca" = [0.1, 0.2]\n"flow.shear_rate" = [1.0]\n',
     "unequal length"),
    ('base = "missing.toml"\n[vary]\n"capsule.Ca" = [0.1]\n', "base: cannot read"),
    ('[vary\n', "not valid TOML"),
])
def test_bad_sweep_file_exit_2_before_any_run(tmp_path, capsys, sweep_text, message):
    from capswim.cli import main

    write_cheap(tmp_path)
    (tmp_path / "bad.toml").write_text(sweep_text)
    code = main(["sweep", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("capswim: error: ") and message in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------
# the examples of docs/model.md section 9
# ---------------------------------------------------------------------------

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_every_example_is_valid_at_both_resolutions_and_documented():
    import re

    from capswim.config import load_config

    readme = (EXAMPLES / "README.md").read_text()
    files = sorted(EXAMPLES.glob("*.toml"))
    assert len(files) == 9
    for path in files:
        assert f"examples/{path.name}" in readme, path.name
        data = path.read_text()
        if "[vary]" in data or "[zip]" in data:
            quick = studies.load_sweep(path)
            paper = studies.load_sweep(path, preset="paper")
            assert [c.name for c in quick.cases] == [c.name for c in paper.cases]
            assert {c.config.capsule.mesh_level for c in quick.cases} == {3}
            assert {c.config.capsule.mesh_level for c in paper.cases} == {5}
            assert {c.config.run.dt for c in paper.cases} == {5e-4}
        else:
            assert load_config(path).capsule.mesh_level == 3
            assert load_config(path, preset="paper").capsule.mesh_level == 5
    for name in re.findall(r"examples/([\w.]+\.toml)", readme):
        assert (EXAMPLES / name).exists(), name
    # the case names that the comments tell to plot exist
    names = {c.name for c in studies.load_sweep(EXAMPLES / "07_rotating_field.toml").cases}
    assert {"amplitude=40_omega=0.2", "amplitude=40_omega=2", "amplitude=40_omega=20"} <= names
    assert len(names) == 32


def test_every_study_example_runs_long_enough_for_its_question():
    """The final-state studies run the reference work's span (a late rupture counts),
    with error-controlled steps; the trajectories run for laps; the shear benchmark for
    10 shear times; the quick demo run keeps the preset's short span."""
    from capswim.config import load_config

    def spans(name, preset=None):
        path = EXAMPLES / name
        if "[vary]" in path.read_text() or "[zip]" in path.read_text():
            cases = studies.load_sweep(path, preset=preset).cases
            return {(c.config.run.t_end, c.config.run.integrator) for c in cases}
        c = load_config(path, preset=preset)
        return {(c.run.t_end, c.run.integrator)}

    for name in ("02_damage_pusher.toml", "03_rupture_modes.toml", "04_phase_beta_ca.toml",
                 "05_phase_theta_ca.toml", "06_static_field.toml", "07_rotating_field.toml",
                 "08_critical.toml"):
        assert spans(name) == spans(name, "paper") == {(150.0, "adaptive")}, name
    assert spans("01_trajectories.toml") == {(60.0, "adaptive")}
    shear = load_config(EXAMPLES / "09_shear_damage.toml")
    assert (shear.run.t_end * shear.flow.shear_rate, shear.squirmer.enabled) == (10.0, False)
    assert shear.flow.shear_rate * shear.capsule.radius == 1.0      # capsule.Ca is Ca_shear
    assert load_config().run.t_end == 10.0                          # the quick demo run


def test_validation_campaign_files_plan_and_the_script_names_them(tmp_path):
    import subprocess

    folder = EXAMPLES / "validation"
    script = (folder / "run.sh").read_text()
    files = sorted(folder.glob("*.toml"))
    assert {p.name for p in files} == {"sensitivity.toml", "sensitivity_fixed.toml", "fields.toml",
                                       "bending.toml", "tolerance.toml", "stall_fixed.toml",
                                       "step_53.toml", "contact_43.toml", "contact_53.toml",
                                       "sphere_43.toml", "sphere_stall.toml", "sphere_53.toml",
                                       "shear_d12.toml", "shear_d12_conv.toml", "audit_53.toml",
                                       "audit_53_bending.toml", "midpoint_43.toml",
                                       "sphere_53_contacts.toml", "sphere_load_43.toml",
                                       "sphere_load_53.toml", "sphere_load_53_stall.toml"}
    for path in files:
        assert f'"$HERE/{path.name}"' in script, path.name
        plan = studies.load_sweep(path)
        if path.name.startswith("shear_"):          # the capsule alone: elastic, no bending
            assert all(not c.config.squirmer.enabled and c.config.flow.kind == "shear"
                       and c.config.capsule.bending == 0 and c.config.capsule.damage_threshold >= 1e50
                       for c in plan.cases), path.name
            levels = {c.config.capsule.mesh_level for c in plan.cases}
            assert levels == ({3, 4} if path.name == "shear_d12.toml" else {4, 5}), path.name
            continue
        levels = {(c.config.capsule.mesh_level, c.config.squirmer.mesh_level) for c in plan.cases}
        at_53 = path.name in ("step_53.toml", "contact_53.toml", "sphere_53.toml", "audit_53.toml",
                             "audit_53_bending.toml",
                             "sphere_53_contacts.toml", "sphere_load_53.toml",
                             "sphere_load_53_stall.toml")
        assert levels == ({(5, 3)} if at_53 else {(4, 3)}), path.name
        laws = {c.config.repulsion.distance for c in plan.cases}
        assert laws == {"sphere"} if path.name.startswith("sphere_") else laws >= {"nodes"}
        schemes = {c.config.capsule.bending_scheme for c in plan.cases}
        # the campaigns measured with the cotangent scheme (the default) keep it; "bending" compares
        assert schemes == ({"fit", "cotangent"} if path.name == "bending.toml" else {"cotangent"})
    assert "--set capsule.bending_scheme=cotangent" in script      # every critical search
    assert len(studies.load_sweep(folder / "sensitivity.toml").cases) == 12
    assert len(studies.load_sweep(folder / "bending.toml").cases) == 6
    stall = studies.load_sweep(folder / "stall_fixed.toml").cases      # campaign ca0_43's 0.05 run
    assert {c.config.run.integrator for c in stall} == {"adaptive", "midpoint"}
    assert {(c.config.capsule.Ca, c.config.squirmer.beta, c.config.run.dt) for c in stall} == {(0.05, 0.0, 5e-4)}
    low = studies.load_sweep(folder / "midpoint_43.toml").cases     # audit_43_base's low end
    assert {c.config.run.integrator for c in low} == {"adaptive", "midpoint"}
    assert {(c.config.capsule.Ca, c.config.squirmer.beta, c.config.run.dt, c.config.run.t_end)
            for c in low} == {(0.17875, -3.0, 5e-4, 16.0)}
    audit = studies.load_sweep(folder / "audit_53.toml").cases   # the runs of capswim critical
    assert {(c.config.run.integrator, c.config.run.output_interval, c.config.run.stop_on_rupture,
             c.config.numerics.precision) for c in audit} == {("adaptive", 0.2, True, "mixed")}
    assert {(c.config.capsule.bending_length, c.config.capsule.Ca) for c in audit} == {
        (b, ca) for b in ("squirmer", "capsule") for ca in (0.21, 0.23, 0.24, 0.25)}
    zero = studies.load_sweep(folder / "audit_53_bending.toml").cases   # as audit_53
    assert {(c.config.run.integrator, c.config.run.output_interval, c.config.run.stop_on_rupture,
             c.config.numerics.precision, c.config.run.t_end) for c in zero} == {
        ("adaptive", 0.2, True, "mixed", 8.0)}
    assert {(c.config.capsule.bending, c.config.capsule.Ca) for c in zero} == {
        (b, ca) for b in (0.01, 0.0) for ca in (0.15, 0.17, 0.19)} | {(0.0, 0.16), (0.0, 0.165)}
    contacts = studies.load_sweep(folder / "sphere_53_contacts.toml").cases   # as audit_53
    assert {(c.config.run.integrator, c.config.run.output_interval, c.config.run.t_end,
             c.config.numerics.precision) for c in contacts} == {("adaptive", 0.2, 10.0, "mixed")}
    assert sorted((c.config.squirmer.beta, c.config.capsule.Ca) for c in contacts) == [
        (0.0, 0.1), (0.0, 0.2), (0.0, 0.3), (0.0, 0.4), (3.0, 0.1), (3.0, 0.2)]
    loads = {p: {c.config.repulsion.sphere_load for c in studies.load_sweep(folder / p).cases}
             for p in ("sphere_43.toml", "sphere_load_43.toml", "sphere_load_53.toml")}
    assert loads == {"sphere_43.toml": {"nodal"}, "sphere_load_43.toml": {"consistent"},
                     "sphere_load_53.toml": {"consistent"}}
    paper = studies.load_sweep(folder / "step_53.toml").cases         # as campaign ca0_53: mixed
    assert {c.config.run.integrator for c in paper} == {"adaptive", "midpoint"}
    assert {(c.config.capsule.Ca, c.config.squirmer.beta, c.config.run.dt,
             c.config.numerics.precision) for c in paper} == {(0.15, -3.0, 5e-4, "mixed")}
    assert """--set 'numerics.precision="mixed"'""" in script                # ca0_53 and shear5
    # no campaign: the usage and exit 2; an unknown one: its name and exit 2
    none = subprocess.run(["bash", str(folder / "run.sh")], capture_output=True, text=True)
    assert none.returncode == 2 and "Campaigns:" in none.stdout
    bad = subprocess.run(["bash", str(folder / "run.sh"), "shear9"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown campaign 'shear9'" in bad.stderr
    # the report of campaigns not run yet lists every table, without rows, each case named
    report = subprocess.run([sys.executable, str(folder / "report.py"), str(folder / "none")],
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    assert report.stdout.count("### ") == 35 and report.stdout.count("\nno data: ") == 33
    assert report.stdout.count("<!-- report: ") == report.stdout.count("<!-- /report -->") == 33
    assert "no data: kind=none_Ca=0.07_amplitude=30_t_on=15_omega=1; kind=static_" in report.stdout
    assert report.stdout.endswith("### Runs in progress\n\nnone\n\n")
    # OUT that is a file: exit 2 and one line
    report = subprocess.run([sys.executable, str(folder / "report.py"), str(folder / "run.sh")],
                            capture_output=True, text=True)
    assert report.returncode == 2 and "OUT must be a campaigns directory" in report.stderr
    assert "Traceback" not in report.stderr and report.stdout == ""
    # a started, unfinished run is listed with where its rows and its checkpoint are
    started, idle = tmp_path / "ca0_x" / "runs" / "Ca=0.1", tmp_path / "ca0_x" / "runs" / "Ca=0.2"
    for run in (started, idle):
        run.mkdir(parents=True)
        (run / io.CONFIG_FILE).write_text("")
    (started / io.TIMESERIES_FILE).write_text("t,x\n0.0,1\n2.5,2\n")
    report = subprocess.run([sys.executable, str(folder / "report.py"), str(tmp_path)],
                            capture_output=True, text=True)
    assert "| ca0_x/runs/Ca=0.1 | 2.5 | none | - | - |" in report.stdout
    assert "ca0_x/runs/Ca=0.2" not in report.stdout                # never started
    # a search folder without its record: the bracket of its finished runs, unfinished ones named
    import json
    single = tmp_path / "ca0_43_beta0" / "runs"
    for value, state, t_rup, status in ((0.05, "damaged", None, "completed"),
                                        (0.065, "ruptured", 5.37, "completed"),
                                        (0.08, "ruptured", 4.82, "completed"),
                                        (0.0575, None, None, "running")):
        run = single / f"Ca={value}"
        run.mkdir(parents=True)
        (run / io.CONFIG_FILE).write_text("")
        (run / io.SUMMARY_FILE).write_text(json.dumps(
            {"status": status, "state": state, "t_rupture": t_rup, "min_gap": 0.128,
             "d_max": 0.97 if state == "ruptured" else 0.26, "wall_seconds": 120.0}))
    report = subprocess.run([sys.executable, str(folder / "report.py"), str(tmp_path)],
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    assert ("| beta = 0 | (0.05, 0.065] (not finished: 0.0575) (single runs) | 4 | 8 | 5.37 | "
            "0.128 | 0.97 | no snapshot |") in report.stdout
    # the clearance campaign's table has min_surface_gap beside min_gap ("-" where not recorded)
    plan = studies.load_sweep(folder / "contact_43.toml")
    studies.write_plan(plan, tmp_path / "contact_43")
    for case, clearance in zip(plan.cases[:2], (0.0014, None)):
        run = tmp_path / "contact_43" / "cases" / case.name
        run.mkdir()
        (run / io.SUMMARY_FILE).write_text(json.dumps(
            {"status": "completed", "state": "ruptured", "d_max": 0.94, "t_rupture": 4.78,
             "t_end": 4.78, "min_gap": 0.0852, "min_surface_gap": clearance}))
    report = subprocess.run([sys.executable, str(folder / "report.py"), str(tmp_path)],
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    assert "| t_end | min_gap | min_surface_gap | volume drift |" in report.stdout
    assert f"| {plan.cases[0].name} | ruptured | 0.94 | 4.78 | 4.78 | 0.085 | 0.0014 | -" in report.stdout
    assert f"| {plan.cases[1].name} | ruptured | 0.94 | 4.78 | 4.78 | 0.085 | - | -" in report.stdout
    section = report.stdout.split("### The squirmer's clearance")[1].split("###")[0]
    assert f"\nno data: {plan.cases[2].name}; {plan.cases[3].name}; " in section
    # a torn or foreign summary: the case is named as having no data, not a traceback
    plan = studies.load_sweep(folder / "contact_53.toml")
    studies.write_plan(plan, tmp_path / "contact_53")
    for case, content in zip(plan.cases, (b"\xff\xfe{", b"[1, 2]")):
        (tmp_path / "contact_53" / "cases" / case.name).mkdir()
        (tmp_path / "contact_53" / "cases" / case.name / io.SUMMARY_FILE).write_bytes(content)
    report = subprocess.run([sys.executable, str(folder / "report.py"), str(tmp_path)],
                            capture_output=True, text=True)
    assert report.returncode == 0, report.stderr
    section = report.stdout.split("### The contact model at levels (5, 3)")[1].split("###")[0]
    assert section.endswith(f"\nno data: {plan.cases[0].name}; {plan.cases[1].name}\n\n")
    # the longest flat stretch of a damage history that grew again after it
    sys.path.insert(0, str(folder))
    try:
        from report import longest_plateau
    finally:
        sys.path.remove(str(folder))
    t = np.linspace(0.0, 100.0, 501)
    w = np.interp(t, [0, 5, 10, 12, 40, 60, 100], [0, 2, 3, 3.002, 3.002, 6, 6])
    start, end, growth = longest_plateau(t, w)                     # 10-40, then 3 -> 6
    assert (start, end) == pytest.approx((10.0, 40.0), abs=1e-9)
    assert growth == pytest.approx(2.0, rel=1e-3)
    assert np.isnan(longest_plateau(t, np.minimum(t, 20.0))[0])    # flat only at the end

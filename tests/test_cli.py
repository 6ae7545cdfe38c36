"""The command line: exit statuses 0/2/3, messages without tracebacks, --resume rules, plot.

The loop runs on the fake problem of tests/fakesim.py (``main(argv,
make_problem=fakesim.make_problem)``), except the end-to-end tests at the
bottom, which run the real stepper on the coarsest meshes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import capswim
from capswim import io
from capswim.cli import COMMANDS, EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_OK, build_parser, main

TESTS = Path(__file__).resolve().parent
SETS = ["--set", "capsule.mesh_level=1", "--set", "squirmer.mesh_level=0", "--set", "run.dt=0.01",
        "--set", "run.t_end=0.5", "--set", "run.output_interval=0.05",
        "--set", "run.snapshot_interval=0.25", "--set", "run.checkpoint_interval=0.25"]


@pytest.fixture
def fake(fake_knobs, no_plots):                                # plots are tested elsewhere
    """The fake problem's knobs cleared and no figures (``cli`` always runs the fake problem)."""


def cli(capsys, *argv):
    """Run ``capswim *argv`` in-process on the fake problem: (status, stdout, stderr)."""
    import fakesim

    try:
        status = main(list(argv), make_problem=fakesim.make_problem)
    except SystemExit as exc:                      # argparse: --help, --version, usage errors
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


def assert_bad_input(status, err, fragment):
    assert status == EXIT_BAD_INPUT
    last = err.strip().splitlines()[-1]                  # argparse prints its usage line first
    assert last.startswith("capswim: error: ") and fragment in last, err
    assert "Traceback" not in err


# ---------------------------------------------------------------------------
# --version, --help
# ---------------------------------------------------------------------------

def test_version_and_help_of_every_command(capsys):
    status, out, _ = cli(capsys, "--version")
    assert status == 0 and out.strip() == f"capswim {capswim.__version__}"
    status, out, _ = cli(capsys, "--help")
    assert status == 0
    for name in ("run", "plot", "movie", "sweep", "critical"):
        assert name in out
        status, out_cmd, _ = cli(capsys, name, "--help")
        assert status == 0 and out_cmd.startswith(f"usage: capswim {name}")
    assert len(COMMANDS) == 5


def test_registry_builds_a_parser_from_any_register_functions():
    def add_hello(subparsers):
        p = subparsers.add_parser("hello")
        p.set_defaults(func=lambda args: 7)
        return p

    args = build_parser([add_hello]).parse_args(["hello"])
    assert args.func(args) == 7


# ---------------------------------------------------------------------------
# exit status 2: bad input, one line, no traceback
# ---------------------------------------------------------------------------

def test_bad_input_exits_2(capsys, tmp_path, fake):
    assert_bad_input(*cli(capsys, "run", "--set", "capsule.Ca")[::2],
                     "bad override 'capsule.Ca': expected section.key=value")
    assert_bad_input(*cli(capsys, "run", "--set", "capsule.ca=0.1")[::2],
                     "override 'capsule.ca=0.1': unknown key capsule.ca (did you mean 'Ca'?)")
    assert_bad_input(*cli(capsys, "run", "--set", "capsule.Ca=-1")[::2],
                     "capsule.Ca = -1 is not allowed: expected in [1e-50, 1e+50]")
    assert_bad_input(*cli(capsys, "run", str(tmp_path / "nope.toml"))[::2], "cannot read config file")
    bad = tmp_path / "bad.toml"
    bad.write_text("[capsule\n")
    assert_bad_input(*cli(capsys, "run", str(bad))[::2], "is not valid TOML")
    full = tmp_path / "full"
    full.mkdir()
    (full / "something").write_text("")
    assert_bad_input(*cli(capsys, "run", *SETS, "--out", str(full))[::2],
                     f"output directory '{full}' exists and is not empty; use --resume")
    assert_bad_input(*cli(capsys, "run", "--resume", str(tmp_path / "missing"))[::2],
                     "cannot resume")
    assert_bad_input(*cli(capsys, "plot", str(tmp_path / "missing"))[::2], "does not exist")
    # argparse's own errors take the same form
    assert_bad_input(*cli(capsys, "run", "--out", "a", "--resume", "b")[::2],
                     "argument --resume: not allowed with argument --out")
    assert_bad_input(*cli(capsys, "run", "--preset", "slow")[::2], "argument --preset: invalid choice")
    assert_bad_input(*cli(capsys, "frobnicate")[::2], "argument COMMAND: invalid choice")


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "capswim.cli", "run", "--set", "squirmer.theta_deg=80"],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [
        "capswim: error: squirmer.theta_deg = 80.0 is not allowed: the squirmer starting at "
        "(0, capsule.radius sin(theta), 0) would not fit inside the capsule with a gap of 0.1; "
        "expected |theta_deg| <= 46.4688 for these radii"]
    assert not (tmp_path / "capswim-runs").exists()


# ---------------------------------------------------------------------------
# exit status 0 and 3
# ---------------------------------------------------------------------------

def test_run_prints_the_outcome_and_exits_0(capsys, tmp_path, fake):
    out = tmp_path / "r"
    status, stdout, err = cli(capsys, "run", *SETS, "--out", str(out), "--quiet")
    assert status == EXIT_OK and err == ""
    lines = stdout.strip().splitlines()
    assert lines[0] == f"run directory: {out}"
    assert lines[1].startswith("state: undamaged   d_max = 0   t_end = 0.5   wall time = ")
    assert lines[1].endswith(" s")
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


def test_ruptured_run_exits_0(capsys, tmp_path, fake, monkeypatch):
    monkeypatch.setenv("FAKESIM_RATE", "3.0")
    status, stdout, _ = cli(capsys, "run", *SETS, "--set", "capsule.damage_threshold=0",
                            "--set", "capsule.damage_hardening=1", "--out", str(tmp_path / "r"), "--quiet")
    assert status == EXIT_OK
    assert "state: ruptured   d_max = 0.9" in stdout and "t_rupture = 0.3" in stdout


def test_numerical_failure_exits_3_with_one_line(capsys, tmp_path, fake, monkeypatch):
    monkeypatch.setenv("FAKESIM_FAIL_AT_STEP", "12")
    out = tmp_path / "r"
    status, stdout, err = cli(capsys, "run", *SETS, "--out", str(out), "--quiet")
    assert status == EXIT_NUMERICAL and stdout == ""
    assert err.strip().splitlines() == [
        f"capswim: numerical failure: fake blow-up at step 12: velocity not finite (run directory: {out})"]
    assert json.loads((out / "summary.json").read_text())["status"] == "failed"


# ---------------------------------------------------------------------------
# --resume rules
# ---------------------------------------------------------------------------

def test_resume_takes_the_directory_config(capsys, tmp_path, fake, monkeypatch):
    out = tmp_path / "r"
    monkeypatch.setenv("FAKESIM_FAIL_AT_STEP", "30")
    assert cli(capsys, "run", *SETS, "--out", str(out), "--quiet")[0] == EXIT_NUMERICAL
    monkeypatch.delenv("FAKESIM_FAIL_AT_STEP")
    # a differing --set or CONFIG is refused, naming the key
    status, _, err = cli(capsys, "run", "--resume", str(out), "--set", "capsule.Ca=0.2")
    assert_bad_input(status, err, f"cannot resume '{out}' with a different configuration: "
                                  "capsule.Ca (0.15 in the directory, 0.2 given)")
    other = tmp_path / "other.toml"
    other.write_text("[capsule]\nmesh_level = 2\n")
    status, _, err = cli(capsys, "run", str(other), "--resume", str(out))
    assert_bad_input(status, err, "capsule.mesh_level (1 in the directory, 2 given)")
    # an identical one is accepted; plain --resume uses DIR/config.toml
    status, stdout, _ = cli(capsys, "run", "--resume", str(out), "--set", "capsule.Ca=0.15", "--quiet")
    assert status == EXIT_OK and "t_end = 0.5" in stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["sessions"] == 2 and s["steps"] == 50


def test_plot_command_writes_the_figures(capsys, tmp_path, fake, monkeypatch):
    out = tmp_path / "r"
    assert cli(capsys, "run", *SETS, "--out", str(out), "--quiet")[0] == EXIT_OK
    monkeypatch.undo()                                          # the real plot_run again
    status, stdout, _ = cli(capsys, "plot", str(out))
    assert status == EXIT_OK
    written = [Path(line) for line in stdout.split()]
    assert sorted(p.name for p in written) == ["capsule.pdf", "capsule.png", "damage.pdf", "damage.png",
                                               "trajectory.pdf", "trajectory.png"]
    assert all(p.stat().st_size > 1000 for p in written)


# ---------------------------------------------------------------------------
# end to end with the real stepper (coarsest meshes, a few steps)
# ---------------------------------------------------------------------------

REAL = ["--set", "capsule.mesh_level=1", "--set", "squirmer.mesh_level=0", "--set", "run.dt=0.01",
        "--set", "run.t_end=0.06", "--set", "run.output_interval=0.01",
        "--set", "run.snapshot_interval=0.03", "--set", "run.checkpoint_interval=0.02"]


@pytest.fixture
def stepper():
    return pytest.importorskip("capswim.stepper")


def test_real_run_end_to_end(tmp_path, stepper):
    out = tmp_path / "real"
    env = dict(os.environ)
    done = subprocess.run([sys.executable, "-m", "capswim.cli", "run", *REAL, "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    assert "state: undamaged" in done.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["steps"] == 6
    ts = io.read_timeseries(out)
    np.testing.assert_allclose(ts["t"], 0.01 * np.arange(7), atol=1e-12)
    # the stepper's columns are the ones io declares, in its order, each with its unit
    assert list(ts) == list(io.TIMESERIES_COLUMNS)
    assert io.read_timeseries_columns(out) == dict(io.TIMESERIES_COLUMNS)
    # the squirmer swims along +x at about U0 = 1 (slowed by the capsule)
    assert 0.3 < ts["Ux"][0] < 1.1 and abs(ts["Uy"][0]) < 0.1
    assert 0.5 * 0.06 < ts["x"][-1] - ts["x"][0] < 1.1 * 0.06
    assert abs(s["volume_drift"]) < 1e-2 and s["min_gap"] > 0.5
    assert [r.time for r in io.list_snapshots(out)] == pytest.approx([0.0, 0.03, 0.06], abs=1e-12)
    assert len(list((out / "plots").glob("*.png"))) == 3


def test_real_run_resumes_bit_for_bit(tmp_path, stepper, monkeypatch, no_plots):
    from fakesim import assert_same_run

    from capswim.config import load_config
    from capswim.run import run

    cfg = load_config(overrides=[s for s in REAL if s != "--set"])
    run(cfg, tmp_path / "whole", progress=False)
    original = stepper.step

    def interrupted(problem, state, rates, **kw):
        if state.step == 5:
            raise KeyboardInterrupt
        return original(problem, state, rates, **kw)

    monkeypatch.setattr(stepper, "step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, tmp_path / "cut", progress=False)
    monkeypatch.setattr(stepper, "step", original)
    assert len(io.read_timeseries(tmp_path / "cut")["t"]) == 5 + 1      # rows past the checkpoint at 0.04
    run(None, tmp_path / "cut", resume=True, progress=False)
    assert_same_run(tmp_path / "whole", tmp_path / "cut")


def test_a_real_run_stopped_on_request_exits_130_and_resumes_bit_for_bit(
        tmp_path, stepper, monkeypatch, no_plots, capsys):
    import capswim.session
    from fakesim import assert_same_run

    assert main(["run", *REAL, "--quiet", "--out", str(tmp_path / "whole")]) == EXIT_OK
    cut = tmp_path / "cut"
    original = stepper.step

    def asked(problem, state, rates, **kw):
        if state.step == 3:
            (cut / io.STOP_FILE).touch()          # touch DIR/STOP during the step from 3
        return original(problem, state, rates, **kw)

    monkeypatch.setattr(stepper, "step", asked)
    monkeypatch.setattr(capswim.session, "STOP_LOOK_SECONDS", 0.0)
    capsys.readouterr()
    assert main(["run", *REAL, "--quiet", "--out", str(cut)]) == 130
    assert capsys.readouterr().err.strip().splitlines() == [
        f"capswim: stopped on request (STOP in '{cut}') at t = 0.04; continue with "
        f"'capswim run --resume {cut}'"]
    s = json.loads((cut / io.SUMMARY_FILE).read_text())
    assert s["status"] == "stopped" and s["t_end"] == pytest.approx(0.04)
    assert not (cut / io.STOP_FILE).exists()
    monkeypatch.undo()
    assert main(["run", "--resume", str(cut), "--quiet"]) == EXIT_OK
    assert_same_run(tmp_path / "whole", cut)


@pytest.mark.parametrize("argv, message", [
    (["run", "--out", "{tmp}/run"], "capswim: interrupted; continue with 'capswim run --resume DIR'"),
    (["plot", "{tmp}"], "capswim: interrupted; no file was left half-written: run the same command again"),
    (["movie", "{tmp}"], "capswim: interrupted; no file was left half-written: run the same command again"),
])
def test_ctrl_c_exits_130_with_the_advice_of_its_command(argv, message, tmp_path, monkeypatch, capsys):
    import capswim.cli as cli

    def interrupted(args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, f"cmd_{argv[0]}", interrupted)
    status = main([a.format(tmp=tmp_path) for a in argv])
    assert status == cli.EXIT_INTERRUPTED == 130
    assert capsys.readouterr().err.strip().splitlines() == [message]

"""End to end with the real physics: SIGKILL and resume, and the README's quick command.

These start ``capswim`` in subprocesses exactly as a user does. They are the
slow end-to-end tests (marker ``e2e``): selected by default and by CI, left
out of a quick local run with ``python -m pytest -m "not slow and not e2e"``.
"""

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fakesim import assert_same_run

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--set", "capsule.mesh_level=2", "--set", "squirmer.mesh_level=1",
        "--set", "squirmer.position=[2.0,0.5,0.0]", "--set", "capsule.Ca=0.3",
        "--set", "run.dt=0.01", "--set", "run.t_end=3.0", "--set", "run.output_interval=0.05",
        "--set", "run.snapshot_interval=0.5", "--set", "run.checkpoint_interval=0.25"]


def capswim(*args, **kw):
    return [sys.executable, "-m", "capswim.cli", *args]


def test_sigkill_of_a_real_run_then_resume_equals_the_uninterrupted_run(tmp_path):
    whole = subprocess.run(capswim("run", "--out", str(tmp_path / "whole"), "--quiet", *TINY),
                           capture_output=True, text=True, timeout=600)
    assert whole.returncode == 0, whole.stderr
    cut = tmp_path / "cut"
    proc = subprocess.Popen(capswim("run", "--out", str(cut), "--quiet", *TINY),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300
        t_ckpt = 0.0
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                t_ckpt = json.loads((cut / "summary.json").read_text())["t_end"]
            except (OSError, ValueError, KeyError):
                t_ckpt = 0.0
            if t_ckpt >= 0.5:                 # two checkpoints written, the run goes on
                break
            time.sleep(0.01)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    summary = json.loads((cut / "summary.json").read_text())
    assert summary["status"] == "running" and 0.5 <= summary["t_end"] < 3.0
    done = subprocess.run(capswim("run", "--resume", str(cut), "--quiet"),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert_same_run(tmp_path / "whole", cut)
    final = json.loads((cut / "summary.json").read_text())
    assert final["status"] == "completed" and final["t_end"] == pytest.approx(3.0)


def readme_quick_command():
    text = (ROOT / "README.md").read_text()
    block = text.split("Install and run the quick default job", 1)[1]
    line = next(ln.strip() for ln in block.splitlines() if ln.startswith("    "))
    install, run = (part.strip() for part in line.split("&&"))
    return shlex.split(install), shlex.split(run)


def test_readme_quick_command_in_a_fresh_virtual_environment(tmp_path):
    install, run = readme_quick_command()
    assert install[:4] == ["python", "-m", "pip", "install"] and run[:2] == ["capswim", "run"]
    venv = tmp_path / "venv"
    # the machine's packages are visible (no downloads of NumPy & co.); capswim itself is
    # installed into the new environment by the README's own command
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = str(bindir) + os.pathsep + env["PATH"]
    step = subprocess.run([str(bindir / "python"), *install[1:]], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert step.returncode == 0, step.stdout[-3000:] + step.stderr[-3000:]
    work = tmp_path / "work"
    work.mkdir()
    result = subprocess.run([str(bindir / run[0]), *run[1:]], cwd=work, env=env,
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    out = work / run[run.index("--out") + 1]
    for name in ("config.toml", "summary.json", "timeseries.csv", "checkpoint.npz",
                 "capsule.xdmf", "squirmer.xdmf"):
        assert (out / name).is_file(), name
    for fig in ("trajectory", "damage", "capsule"):
        assert (out / "plots" / f"{fig}.png").is_file() and (out / "plots" / f"{fig}.pdf").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["t_end"] == pytest.approx(10.0)
    # the quick default shows damage (docs/model.md section 7 states)
    assert summary["state"] in ("damaged", "ruptured") and summary["d_max"] > 0
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 201
    assert re.search(r"state: (damaged|ruptured)", result.stdout)


def test_a_real_blow_up_exits_3_with_a_one_line_reason_and_keeps_the_files(tmp_path):
    out = tmp_path / "r"
    res = subprocess.run(capswim(
        "run", "--out", str(out), "--quiet", "--set", "squirmer.enabled=false",
        "--set", "flow.kind=shear", "--set", "capsule.radius=1", "--set", "capsule.Ca=0.02",
        "--set", "capsule.bending=0.01", "--set", "run.dt=0.01", "--set", "run.t_end=5"),
        capture_output=True, text=True, timeout=600)
    assert res.returncode == 3, res.stderr
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "instability" in lines[0] and "Traceback" not in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "instability" in summary["failure_reason"]
    assert (out / "timeseries.csv").read_text().count("\n") > 2      # what was written is kept


def test_the_paper_preset_runs(tmp_path):
    # two steps at the reference resolution: capsule 10 242 nodes, squirmer 642
    out = tmp_path / "paper"
    res = subprocess.run(capswim("run", "--preset", "paper", "--out", str(out), "--quiet",
                                 "--set", "run.t_end=0.001", "--set", "run.output_interval=0.0005"),
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 2 and summary["state"] == "undamaged"
    assert "mesh_level = 5" in (out / "config.toml").read_text()

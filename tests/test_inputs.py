"""Every input answered (issue 10): hostile configurations, files and work, through the real CLI.

The contract: bad input is exit 2 with one ``capswim: error:`` line naming
what is wrong (the file, the key, the estimate); a numerical failure is
exit 3 with one line; a valid run is exit 0; never a traceback. Each class of
issue 10 has its cases here, run through :func:`capswim.cli.main` in-process
(or in a subprocess where the exit status and stderr of a real process
matter), and a Hypothesis fuzzer over config values and ``--set`` strings on
tiny real runs (squirmer alone or capsule alone at mesh level 1, two steps;
bounded: 40 + 60 derandomized examples, 60 s deadline each). The sweep case
test on real Dask workers is marked ``e2e`` (it shares the session cluster
of tests/conftest.py); the rest of the module runs in about 30 s on a busy
2-core machine.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import capswim.plots
from capswim import config as cfgmod
from capswim import checkpoints, io, work
from capswim.cli import EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_OK, main

SRC = str(Path(capswim.plots.__file__).resolve().parents[1])

#: two steps of the squirmer alone at mesh level 1 (about 0.3 s once compiled)
TINY = ["--set", "capsule.enabled=false", "--set", "squirmer.mesh_level=1",
        "--set", "run.dt=0.01", "--set", "run.t_end=0.02", "--set", "run.output_interval=0.01",
        "--set", "run.checkpoint_interval=0.01", "--quiet"]
#: the same for the capsule alone
TINY_CAPSULE = ["--set", "squirmer.enabled=false", "--set", "capsule.mesh_level=1",
                "--set", "run.dt=0.01", "--set", "run.t_end=0.02",
                "--set", "run.output_interval=0.01", "--quiet"]


@pytest.fixture(autouse=True)
def no_plots(monkeypatch):
    """Figures are tested elsewhere; here they only cost time."""
    monkeypatch.setattr(capswim.plots, "plot_run", lambda run_dir: [])


def cli(capsys, *argv):
    """``capswim *argv`` in-process: (status, stdout, stderr)."""
    try:
        status = main([str(a) for a in argv])
    except SystemExit as exc:                      # argparse usage errors
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


def assert_error(status, err, *fragments):
    """Exit 2, the last stderr line ``capswim: error: ...`` holding every fragment, no traceback."""
    assert status == EXIT_BAD_INPUT, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("capswim: error: "), err
    for fragment in fragments:
        assert fragment in last, (fragment, last)


def capswim_process(*argv, cwd=None, timeout=300):
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "capswim.cli", *map(str, argv)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=timeout)


def _finished(tmp_path_factory, folder, overrides):
    """A run of ``overrides`` finished under a fresh ``folder`` (no figures)."""
    out = tmp_path_factory.mktemp(folder) / "run"
    with mock.patch.object(capswim.plots, "plot_run", lambda run_dir: []):
        assert main(["run", *overrides, "--out", str(out)]) == EXIT_OK
    return out


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny run directory (copied by the tests that damage it)."""
    return _finished(tmp_path_factory, "base", TINY)


def copy_of(run_dir, tmp_path, name="copy"):
    dst = tmp_path / name
    shutil.copytree(run_dir, dst)
    return dst


# ---------------------------------------------------------------------------
# 1. values the docs allow must run; norms that under/overflow are refused
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("override, fragments", [
    ("squirmer.radius=1e-300", ["squirmer.radius = 1e-300 is not allowed", "[1e-06, 1e+06]"]),
    ("capsule.radius=1e300", ["capsule.radius = 1e+300 is not allowed", "[1e-06, 1e+06]"]),
    ("squirmer.orientation=[1e-300, 0, 0]", ["squirmer.orientation", "length is in [1e-100, 1e+100]"]),
    ("squirmer.orientation=[1e300, 1e300, 0]", ["squirmer.orientation", "length is in"]),
    ("field.direction=[1e-300, 0, 0]", ["field.direction", "length is in [1e-100, 1e+100]"]),
    ("field.direction=[0, 1e300, 1e300]", ["field.direction", "length is in"]),
    ("squirmer.position=[1e300, 0, 0]", ["squirmer.position", "length is at most 1e+06"]),
    ("squirmer.position=[3, 0, 0]", ["squirmer.position", "fit inside the capsule"]),
])
def test_norms_that_under_or_overflow_are_refused(capsys, tmp_path, override, fragments):
    status, _, err = cli(capsys, "run", "--set", override, "--out", tmp_path / "r", "--quiet")
    assert_error(status, err, *fragments)
    assert "RuntimeWarning" not in err and not (tmp_path / "r").exists()


def test_alpha1_zero_means_no_repulsion_and_runs(capsys, tmp_path):
    # docs/config.md: repulsion.alpha1 >= 0; both bodies, the coarsest meshes, two steps
    out = tmp_path / "r"
    status, stdout, err = cli(capsys, "run", "--set", "repulsion.alpha1=0",
                              "--set", "capsule.mesh_level=1", "--set", "squirmer.mesh_level=0",
                              "--set", "run.dt=0.01", "--set", "run.t_end=0.02",
                              "--set", "run.output_interval=0.01", "--quiet", "--out", out)
    assert status == EXIT_OK, err
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


# ---------------------------------------------------------------------------
# 7. messages that say what is wrong
# ---------------------------------------------------------------------------

def test_theta_limit_printed_is_itself_allowed(capsys, tmp_path):
    status, _, err = cli(capsys, "run", "--set", "squirmer.theta_deg=46.47", "--out", tmp_path / "r")
    assert_error(status, err, "squirmer.theta_deg = 46.47 is not allowed", "|theta_deg| <= 46.4688")
    cfgmod.load_config(overrides=["squirmer.theta_deg=46.4688"])          # the printed limit runs
    with pytest.raises(cfgmod.ConfigError, match="46.4688"):
        cfgmod.load_config(overrides=["squirmer.theta_deg=-46.4689"])


def test_capsule_too_small_is_blamed_on_the_radius_not_theta(capsys, tmp_path):
    status, _, err = cli(capsys, "run", "--set", "capsule.radius=1.05", "--out", tmp_path / "r")
    assert_error(status, err, "capsule.radius = 1.05 is not allowed with squirmer.radius = 1.0",
                 ">= squirmer.radius + 0.1")
    assert "theta" not in err


def test_a_finite_key_says_a_finite_number_once(capsys, tmp_path):
    status, _, err = cli(capsys, "run", "--set", "field.t_on=nan", "--out", tmp_path / "r")
    assert_error(status, err, "field.t_on = nan is not allowed: expected a finite number")
    assert "any finite value" not in err and err.strip().endswith("a finite number")


def test_exit_3_has_one_line_and_no_runtime_warning(capsys, tmp_path):
    # a membrane so stiff (Ca = 1e-50, the smallest allowed) that the first step blows up:
    # exit 3, numpy's overflow warnings go to run.log, stderr holds the one-line reason only
    out = tmp_path / "r"
    status, stdout, err = cli(capsys, "run", *TINY_CAPSULE, "--set", "capsule.Ca=1e-50",
                              "--out", out)
    assert status == EXIT_NUMERICAL and stdout == "", err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("capswim: numerical failure: unstable step")
    assert "RuntimeWarning" not in err and "numerical failure" in (out / "run.log").read_text()


# ---------------------------------------------------------------------------
# 2. files that cannot be written or read
# ---------------------------------------------------------------------------

def test_out_that_cannot_be_made(capsys, tmp_path):
    (tmp_path / "a_file").write_text("x")
    status, _, err = cli(capsys, "run", *TINY, "--out", tmp_path / "a_file" / "run")
    assert_error(status, err, "cannot create the output directory", "a_file/run", "Not a directory")
    status, _, err = cli(capsys, "run", *TINY, "--out", tmp_path / "a_file")
    assert_error(status, err, "exists and is not a directory")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    status, _, err = cli(capsys, "run", *TINY, "--out", tmp_path / "dangling")
    assert_error(status, err, "dangling symbolic link", "nowhere")
    status, _, err = cli(capsys, "run", *TINY, "--out", "/proc/capswim-run")
    assert_error(status, err, "cannot create the output directory '/proc/capswim-run'")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_out_in_a_read_only_directory(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    status, _, err = cli(capsys, "run", *TINY, "--out", ro / "run")
    assert_error(status, err, "cannot create the output directory", "Permission denied")


def test_non_utf8_config_names_the_file(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[capsule]\nCa = 0.1\n")
    status, _, err = cli(capsys, "run", bad, *TINY, "--out", tmp_path / "r")
    assert_error(status, err, f"cannot read config file '{bad}': not UTF-8 text")


def _truncated(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _bit_flipped(p):
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x10
    p.write_bytes(bytes(data))


def _object_array(p):
    with open(p, "wb") as fh:
        np.savez(fh, meta=np.array([{"format": 1}], dtype=object))


def _foreign(p):
    with open(p, "wb") as fh:
        np.savez(fh, a=np.arange(3))


def _bare_npy(p):
    with open(p, "wb") as fh:
        np.save(fh, np.arange(3))


def _foreign_bookkeeping(p):
    z = dict(np.load(p))
    meta = json.loads(str(z["meta"][()]))
    meta["bookkeeping"]["not_a_field"] = 1
    z["meta"] = np.array(json.dumps(meta))
    with open(p, "wb") as fh:
        np.savez(fh, **z)


@pytest.mark.parametrize("damage, why", [
    (_truncated, "not a complete NumPy archive"),
    (lambda p: p.write_bytes(b""), "not a complete NumPy archive"),
    (lambda p: p.write_bytes(np.random.default_rng(3).bytes(5000)), "not a NumPy archive"),
    (_bit_flipped, "Bad CRC-32"),
    (_foreign, "not a capswim checkpoint"),
    (_object_array, "object arrays"),
    (_bare_npy, "bare .npy array"),
    (_foreign_bookkeeping, "bookkeeping is not capswim's"),
], ids=["truncated", "empty", "random", "bit-flipped", "foreign", "object-array", "npy",
        "foreign-bookkeeping"])
def test_a_damaged_checkpoint_is_exit_2_naming_the_file(capsys, tmp_path, finished_run, damage, why):
    run_dir = copy_of(finished_run, tmp_path)
    path = run_dir / io.CHECKPOINT_FILE
    damage(path)
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--quiet")
    assert_error(status, err, f"checkpoint '{path}' cannot be read", why, "delete that file")
    assert "unsafely" not in err and "allow_pickle" not in err


def test_a_damaged_checkpoint_in_a_real_process(tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    _bit_flipped(run_dir / io.CHECKPOINT_FILE)
    res = capswim_process("run", "--resume", run_dir, "--quiet")
    assert res.returncode == EXIT_BAD_INPUT and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [res.stderr.strip()]        # one line
    # the advice works: without the checkpoint and the summary the run starts again from t = 0
    assert "delete that file and summary.json" in res.stderr
    (run_dir / io.CHECKPOINT_FILE).unlink()
    (run_dir / io.SUMMARY_FILE).unlink()
    with mock.patch.object(capswim.plots, "plot_run", lambda run_dir: []):
        assert main(["run", "--resume", str(run_dir), "--quiet"]) == EXIT_OK
    assert json.loads((run_dir / io.SUMMARY_FILE).read_text())["steps"] == 2


def test_a_checkpoint_that_is_a_folder_is_named(capsys, tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    (run_dir / io.CHECKPOINT_FILE).unlink()
    (run_dir / io.CHECKPOINT_FILE).mkdir()
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--quiet")
    assert_error(status, err, f"'{run_dir / io.CHECKPOINT_FILE}'", "Is a directory")


# ---------------------------------------------------------------------------
# 3. resume only what was started
# ---------------------------------------------------------------------------

def test_resume_after_an_edit_of_the_physics_names_the_keys(capsys, tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    toml = run_dir / io.CONFIG_FILE
    toml.write_text(toml.read_text().replace("beta = -3.0", "beta = 2.0")
                    .replace("dt = 0.01", "dt = 0.005"))
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--quiet")
    assert_error(status, err, "was changed since the checkpoint was made",
                 "squirmer.beta (-3.0 at the checkpoint, 2.0 now)",
                 "run.dt (0.01 at the checkpoint, 0.005 now)")


def test_resume_may_extend_the_run_and_change_intervals(capsys, tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    status, stdout, err = cli(capsys, "run", "--resume", run_dir, "--set", "run.t_end=0.04",
                              "--set", "run.output_interval=0.02", "--quiet")
    assert status == EXIT_OK, err
    summary = json.loads((run_dir / io.SUMMARY_FILE).read_text())
    assert summary["t_end"] == pytest.approx(0.04, abs=1e-12) and summary["sessions"] == 2
    assert summary["config_changes"] == ["run.output_interval: 0.01 -> 0.02",
                                         "run.t_end: 0.02 -> 0.04"]
    assert "t_end = 0.04" in (run_dir / io.CONFIG_FILE).read_text()
    t = io.read_timeseries(run_dir)["t"]
    np.testing.assert_allclose(t, [0.0, 0.01, 0.02, 0.04], atol=1e-12)   # rows on the new grid
    # a change of the physics on the command line is still refused, naming it
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--set", "capsule.Ca=0.2")
    assert_error(status, err, "capsule.Ca (0.15 in the directory, 0.2 given)",
                 "only run.t_end")


def test_a_checkpoint_without_a_key_added_since_counts_it_as_its_default(tmp_path):
    """A checkpoint of an earlier capswim lacks the keys added since; they default to what
    that version did (run.checkpoint_wall_interval: 600 s; capsule.law: neo-Hookean)."""
    from capswim.resume import config_fingerprint, fingerprint_changes
    cfg = cfgmod.load_config()
    old = {k: v for k, v in config_fingerprint(cfg).items()
           if k not in ("run.checkpoint_wall_interval", "capsule.law")}
    assert fingerprint_changes(old, cfg, tmp_path) == []
    faster = cfgmod.load_config(overrides=["run.checkpoint_wall_interval=60"])
    assert fingerprint_changes(old, faster, tmp_path) == ["run.checkpoint_wall_interval: 600.0 -> 60.0"]
    skalak = cfgmod.load_config(overrides=["capsule.law=skalak"])
    with pytest.raises(io.RunDirectoryError, match=r"capsule\.law \('neo-hookean' at the checkpoint"):
        fingerprint_changes(old, skalak, tmp_path)


def test_a_directory_left_by_a_kill_in_its_first_write_is_reused(capsys, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / ".config.toml.tmp").write_text("[capsule")                  # torn first write
    status, _, err = cli(capsys, "run", "--resume", out)
    assert_error(status, err, "killed while writing its first file", f"--out {out}")
    status, _, err = cli(capsys, "run", *TINY, "--out", out)
    assert status == EXIT_OK, err
    assert not (out / ".config.toml.tmp").exists() and (out / io.CONFIG_FILE).is_file()


# ---------------------------------------------------------------------------
# 4. bounded work
# ---------------------------------------------------------------------------

def test_absurd_step_counts_are_refused_with_the_estimate(capsys, tmp_path):
    status, _, err = cli(capsys, "run", *TINY, "--set", "run.dt=1e-40",
                         "--set", "run.output_interval=1e-40", "--out", tmp_path / "r")
    assert_error(status, err, "2e+38 steps", "more than the bound of 1e+08")
    assert not (tmp_path / "r").exists()


def test_a_dense_squirmer_matrix_beyond_the_machine_is_refused(capsys, tmp_path):
    status, _, err = cli(capsys, "run", *TINY, "--set", "squirmer.mesh_level=7",
                         "--out", tmp_path / "r")
    # (3 * 163842 + 7)^2 float64, twice: 3.87e3 GB
    assert_error(status, err, "squirmer.mesh_level = 7 needs about 3.87e+03 GB")


def test_time_beyond_a_core_year_is_refused_and_a_core_day_warned():
    paper = cfgmod.load_config(preset="paper")
    note = work.check_work(paper)
    assert note is not None and "core-days" in note and "300000 steps" in note
    assert "upper bound" not in note
    adaptive = work.check_work(cfgmod.load_config(preset="paper", overrides=["run.integrator=adaptive"]))
    assert adaptive.startswith(note) and "an upper bound for run.integrator = 'adaptive'" in adaptive
    with pytest.raises(cfgmod.ConfigError, match=r"about 1\.\d+ core-years .*capsule\.mesh_level = 7"):
        work.check_work(cfgmod.load_config(preset="paper", overrides=["capsule.mesh_level=7"]))
    quick = work.estimate_work(cfgmod.load_config(preset="quick"))
    assert work.check_work(cfgmod.load_config(preset="quick")) is None
    # docs/studies.md: a paper step 0.42 s on one core, a quick step about 8 times less
    assert 0.3 < work.estimate_work(paper).step_seconds < 1.5
    assert 0.02 < quick.step_seconds < 0.1


def test_large_work_is_warned_about_on_stderr(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(work, "WARN_CORE_SECONDS", 0.0)
    status, _, err = cli(capsys, "run", *TINY, "--out", tmp_path / "r")
    assert status == EXIT_OK
    assert "capswim: WARNING: this run is estimated at" in err and "2 steps" in err


# ---------------------------------------------------------------------------
# the fuzzer: config values and --set strings on tiny runs
# ---------------------------------------------------------------------------

#: keys whose valid values could make a run expensive: only cheap or invalid values
_COSTLY = {
    "capsule.enabled": st.sampled_from(["false", "1", "\"yes\""]),
    "squirmer.enabled": st.sampled_from(["false", "true", "0"]),
    "capsule.mesh_level": st.sampled_from(["0", "1", "-1", "8", "1.5", "\"1\"", "nan"]),
    "squirmer.mesh_level": st.sampled_from(["0", "1", "-1", "8", "2.0", "[1]"]),
    "run.dt": st.sampled_from(["0.01", "0.02", "0", "-0.01", "1e-300", "nan", "inf", "1e300"]),
    "run.t_end": st.sampled_from(["0.01", "0.02", "0", "-1", "1e300", "nan", "\"x\""]),
}
_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda v: "nan" if v != v else ("inf" if v == float("inf") else
                                        "-inf" if v == float("-inf") else repr(v))),
    st.integers(-10**20, 10**20).map(str),
    st.sampled_from(["1e-300", "-1e-300", "1e300", "5e-324", "0", "-0.0", "46.47", "90"]))
_VALUES = st.one_of(
    _NUMBERS,
    st.sampled_from(["true", "false", "\"static\"", "\"rotating\"", "\"shear\"", "\"nodes\"",
                     "static", "none", "[]", "[1, 2]", "\"\"", "{a = 1}", "[[1, 2, 3]]"]),
    st.lists(_NUMBERS, min_size=3, max_size=3).map(lambda xs: "[" + ", ".join(xs) + "]"),
    st.text(max_size=12))
_KEYS = sorted(f"{s}.{k}" for s, keys in cfgmod.SCHEMA.items() for k in keys)


_MAGNITUDES = st.builds(lambda sign, mantissa, exponent: repr(sign * mantissa * 10.0 ** exponent),
                        st.sampled_from([1.0, 1.0, 1.0, -1.0]), st.floats(1.0, 9.99),
                        st.integers(-300, 300) | st.integers(-3, 3))


def _typed(spec) -> st.SearchStrategy[str]:
    """Values of the key's own type, of every magnitude (most are valid, many are hostile)."""
    if spec.kind == "float":
        return _MAGNITUDES
    if spec.kind == "vec3":
        return st.lists(_MAGNITUDES | st.just("0"), min_size=3, max_size=3).map(
            lambda xs: "[" + ", ".join(xs) + "]")
    if spec.kind == "bool":
        return st.sampled_from(["true", "false"])
    if spec.kind == "str":
        return st.sampled_from([f'"{c}"' for c in spec.choices])
    return st.integers(-2, 40).map(str)


@st.composite
def _override(draw):
    key = draw(st.sampled_from(_KEYS))
    if key in _COSTLY:
        return f"{key}={draw(_COSTLY[key])}"
    section, name = key.split(".")
    spec = cfgmod.SCHEMA[section][name]
    return f"{key}={draw(_typed(spec) if draw(st.integers(0, 3)) else _VALUES)}"


_CHEAP_KEYS = [k for k in _KEYS if k not in _COSTLY]
_SET_TEXT = st.one_of(
    st.text(max_size=30),
    st.builds(lambda k, sep, v: f"{k}{sep}{v}", st.sampled_from(_CHEAP_KEYS),
              st.sampled_from(["=", " = ", "==", ":", "=="]), st.text(max_size=12)),
    st.builds(lambda k, v: f"{k}={v}", st.text(max_size=12), st.text(max_size=8)))


def _run_and_check(base, overrides, extra=()):
    """One tiny run in-process; exit 0, 2 or 3 and never an exception out of main."""
    with tempfile.TemporaryDirectory() as tmp:
        argv = ["run", *base, *extra, "--out", str(Path(tmp) / "r")]
        for text in overrides:
            argv += ["--set", text]
        with mock.patch.object(capswim.plots, "plot_run", lambda run_dir: []), \
                mock.patch("sys.stderr", new_callable=__import__("io").StringIO) as err, \
                mock.patch("sys.stdout", new_callable=__import__("io").StringIO):
            try:
                status = main(argv)
            except SystemExit as exc:
                status = exc.code
        assert status in (EXIT_OK, EXIT_BAD_INPUT, EXIT_NUMERICAL), (argv, err.getvalue())
        assert "Traceback" not in err.getvalue(), (argv, err.getvalue())
        if status != EXIT_OK:
            last = err.getvalue().strip().splitlines()[-1]
            assert last.startswith(("capswim: error: ", "capswim: numerical failure: ")), last


_FUZZ = settings(max_examples=40, deadline=60_000, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@_FUZZ
@given(body=st.sampled_from(["squirmer", "capsule"]),
       overrides=st.lists(_override(), min_size=1, max_size=2))
def test_fuzz_config_values_exit_0_2_or_3(body, overrides):
    _run_and_check(TINY if body == "squirmer" else TINY_CAPSULE, overrides)


@settings(max_examples=60, deadline=60_000, derandomize=True, database=None)
@given(texts=st.lists(_SET_TEXT, min_size=1, max_size=2))
def test_fuzz_set_strings_exit_0_2_or_3(texts):
    _run_and_check(TINY, texts)


# ---------------------------------------------------------------------------
# 4-6. sweeps, critical searches, scheduler addresses, plots
# ---------------------------------------------------------------------------

SWEEP = """\
[fixed]
"capsule.enabled" = false
"squirmer.mesh_level" = 1
"run.dt" = 0.01
"run.t_end" = 0.02
"run.output_interval" = 0.01
"run.checkpoint_interval" = 0.01
[vary]
"squirmer.beta" = [-1, 1]
"""


def sweep_file(tmp_path, text=SWEEP, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("vary, fragments", [
    ('{start = nan, stop = 1, num = 3}', ["start and stop must be finite numbers, got nan, 1"]),
    ('[nan, 1.0]', ["values must be finite, got nan"]),
    ('{start = 0, stop = 1, num = 1000000000000}', ["num must be an integer in [1, 100000]"]),
    ('{start = 0, stop = 1, step = 1e-300}', ["more than 100000 values"]),
])
def test_sweep_ranges_that_are_not_finite_or_too_long(capsys, tmp_path, vary, fragments):
    path = sweep_file(tmp_path, SWEEP.replace("[-1, 1]", vary))
    status, _, err = cli(capsys, "sweep", path, "--out", tmp_path / "s", "--quiet")
    assert_error(status, err, "vary.squirmer.beta: ", *fragments)
    assert not (tmp_path / "s").exists()


def test_a_sweep_of_more_cases_than_the_bound_asks_for_yes(capsys, tmp_path, monkeypatch):
    from capswim.studies import plan

    big = SWEEP.replace('"squirmer.beta" = [-1, 1]', '"squirmer.beta" = {start = -1, stop = 1, num = 1000}\n'
                        '"squirmer.B1" = {start = 1, stop = 2, num = 1000}')
    status, _, err = cli(capsys, "sweep", sweep_file(tmp_path, big), "--out", tmp_path / "s")
    assert_error(status, err, "the sweep has 1000000 cases, more than 100000: give --yes")
    monkeypatch.setattr(plan, "MAX_CASES", 1)
    with pytest.raises(plan.SweepError, match="2 cases, more than 1"):
        plan.load_sweep(sweep_file(tmp_path))
    assert len(plan.load_sweep(sweep_file(tmp_path), yes=True).cases) == 2


def test_case_names_take_linear_time():
    from capswim.studies.plan import case_names

    # 20 000 names: the quadratic names.count of 0.1.0 took about a minute here
    names = case_names([{"squirmer.beta": i * 1e-3} for i in range(20_000)])
    assert len(set(names)) == 20_000 and names[1] == "beta=0.001"


def test_non_utf8_sweep_base_and_critical_files_are_named(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[fixed]\n")
    status, _, err = cli(capsys, "sweep", bad, "--out", tmp_path / "s")
    assert_error(status, err, f"cannot read sweep file {bad}: not UTF-8 text")
    with_base = sweep_file(tmp_path, 'base = "bad.toml"\n' + SWEEP, "with_base.toml")
    status, _, err = cli(capsys, "sweep", with_base, "--out", tmp_path / "s")
    assert_error(status, err, f"base: cannot read {bad}: not UTF-8 text")
    status, _, err = cli(capsys, "critical", bad, "--low", "0.1", "--high", "0.2",
                         "--out", tmp_path / "c")
    assert_error(status, err, f"cannot read config {bad}: not UTF-8 text")


def test_a_sweep_never_writes_into_a_run_or_another_sweep(capsys, tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    before = sorted(p.name for p in run_dir.iterdir())
    status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", run_dir)
    assert_error(status, err, "is a run directory, not a sweep directory")
    assert sorted(p.name for p in run_dir.iterdir()) == before
    from capswim.studies import load_sweep
    from capswim.studies.results import write_plan

    other = tmp_path / "other"
    write_plan(load_sweep(sweep_file(tmp_path, SWEEP.replace("[-1, 1]", "[2, 3]"), "o.toml")), other)
    status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", other)
    assert_error(status, err, "holds another sweep")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", tmp_path / "foreign")
    assert_error(status, err, "holds other files (notes.txt), not a sweep")


def test_the_sweep_file_path_is_escaped_in_sweep_toml(tmp_path):
    import tomllib

    from capswim.studies import load_sweep
    from capswim.studies.results import write_plan

    path = sweep_file(tmp_path, name='evil\n"injected" = 1\n.toml')
    plan = load_sweep(path)
    write_plan(plan, tmp_path / "s")
    back = tomllib.loads((tmp_path / "s" / io.SWEEP_FILE).read_text())
    assert "injected" not in back and back == tomllib.loads(__import__("tomli_w").dumps(
        dict(plan.effective)))


def test_bad_scheduler_addresses_are_exit_2_at_once(capsys, tmp_path):
    import socket
    import time

    path = sweep_file(tmp_path)
    (tmp_path / "notjson.json").write_text("{")
    refused = socket.socket()
    refused.bind(("127.0.0.1", 0))
    port = refused.getsockname()[1]
    refused.close()                                         # nobody listens there now
    for address, fragment in [
        ("nonsense", "malformed address 'nonsense'"),
        ("tcp://127.0.0.1:99999", "malformed address"),
        (str(tmp_path / "missing.json"), "cannot read the scheduler file: No such file"),
        (str(tmp_path / "notjson.json"), "not a Dask scheduler file"),
        (f"tcp://127.0.0.1:{port}", "Connection refused"),
    ]:
        t0 = time.perf_counter()
        status, _, err = cli(capsys, "sweep", path, "--out", tmp_path / "s", "--scheduler", address)
        assert_error(status, err, fragment)
        assert time.perf_counter() - t0 < 10 and not (tmp_path / "s").exists()


def test_a_scheduler_that_never_answers_times_out(capsys, tmp_path):
    import socket
    import time

    mute = socket.socket()
    mute.bind(("127.0.0.1", 0))
    mute.listen(8)                                          # accepts, never answers
    try:
        t0 = time.perf_counter()
        status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", tmp_path / "s",
                             "--scheduler", f"tcp://127.0.0.1:{mute.getsockname()[1]}",
                             "--scheduler-timeout", "1")
        elapsed = time.perf_counter() - t0
    finally:
        mute.close()
    assert_error(status, err, "did not answer within 1 s (--scheduler-timeout)")
    assert elapsed < 30 and not (tmp_path / "s").exists()


@pytest.mark.parametrize("low, high, tol, fragment", [
    ("0.2", "0.1", "0.01", "need finite low < high, got 0.2, 0.1"),
    ("nan", "0.1", "0.01", "need finite low < high"),
    ("0.1", "0.2", "-1", "tol: must be a positive number"),
    ("0.1", "0.2", "1e-12", "below the resolution"),
])
def test_critical_checks_its_bracket_before_anything_starts(capsys, tmp_path, low, high, tol,
                                                            fragment):
    status, _, err = cli(capsys, "critical", "--set", "squirmer.enabled=false", "--low", low,
                         "--high", high, "--tol", tol, "--out", tmp_path / "c", "--quiet")
    assert_error(status, err, fragment)
    assert not (tmp_path / "c").exists()


def test_critical_criterion_names_the_allowed_states(capsys, tmp_path):
    status, _, err = cli(capsys, "critical", "--low", "0.1", "--high", "0.2", "--criterion",
                         "rupture", "--out", tmp_path / "c", "--quiet")
    assert_error(status, err, "--criterion: invalid choice: 'rupture' (choose from")
    assert "'ruptured', 'damaged'" in err or "ruptured, damaged" in err
    assert not (tmp_path / "c").exists()


@pytest.mark.e2e                                   # real runs on the session's Dask workers
def test_a_case_with_a_damaged_checkpoint_or_summary(capsys, tmp_path, dask_client):
    path = sweep_file(tmp_path, SWEEP.replace("[-1, 1]", "[-1]"))
    out = tmp_path / "s"
    address = dask_client.scheduler.address
    sweep = ["sweep", path, "--out", out, "--quiet", "--scheduler", address]
    status, stdout, err = cli(capsys, *sweep)
    assert status == EXIT_OK and "1 completed" in stdout, err
    case = out / io.CASES_DIR / "beta=-1"
    # killed while running (summary "running"), and its checkpoint damaged since
    summary = json.loads((case / io.SUMMARY_FILE).read_text())
    (case / io.SUMMARY_FILE).write_text(json.dumps({**summary, "status": "running"}))
    _bit_flipped(case / io.CHECKPOINT_FILE)
    status, stdout, err = cli(capsys, *sweep)
    assert status == EXIT_OK and "1 failed" in stdout, err
    rows = (out / io.RESULTS_FILE).read_text()
    assert "unreadable checkpoint" in rows and "--retry-failed to restart this case from t = 0" in rows
    status, stdout, err = cli(capsys, *sweep, "--retry-failed")
    assert status == EXIT_OK and "1 completed" in stdout, err
    again = json.loads((case / io.SUMMARY_FILE).read_text())
    assert again["status"] == "completed" and again["steps"] == 2 and again["sessions"] == 1
    # a summary.json replaced by garbage: the case is run again, and the sweep says so
    (case / io.SUMMARY_FILE).write_text("\x00garbage")
    status, stdout, err = cli(capsys, *sweep)
    assert status == EXIT_OK and "1 completed" in stdout, err
    assert "case beta=-1: its summary.json cannot be read; the case is run again" in err
    assert json.loads((case / io.SUMMARY_FILE).read_text())["status"] == "completed"


def test_plot_out_critical_and_bad_files(capsys, tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    status, stdout, err = cli(capsys, "plot", run_dir, "--out", tmp_path / "figs")
    assert status == EXIT_OK, err
    assert (tmp_path / "figs" / "trajectory.png").is_file() and not (run_dir / "plots").exists()
    status, _, err = cli(capsys, "plot", run_dir / io.CONFIG_FILE)
    assert_error(status, err, "is a file, not a run, sweep or critical-search directory")
    status, _, err = cli(capsys, "plot", run_dir, "--critical", tmp_path / "nope.json")
    assert_error(status, err, f"--critical: '{tmp_path / 'nope.json'}' does not exist")
    (run_dir / io.TIMESERIES_FILE).write_text("t,x\ngarbage,1\n")
    status, _, err = cli(capsys, "plot", run_dir)
    assert_error(status, err, f"'{run_dir / io.TIMESERIES_FILE}' is not a capswim time series")


NOT_TEXT = [
    (io.CONFIG_FILE, b"\x85\xff\x00", "cannot read config file '{path}': not UTF-8 text"),
    (io.CONFIG_FILE, b"capsule = [", "config file '{path}' is not valid TOML"),
    (io.TIMESERIES_FILE, b"\x85\xff\x00", "'{path}' is not a capswim time series: not UTF-8 text"),
    (io.SUMMARY_FILE, b"\x85\xff\x00", "'{path}' is not JSON: not UTF-8 text"),
    (io.SUMMARY_FILE, b"{", "'{path}' is not JSON"),
]


@pytest.fixture(scope="module")
def finished_both(tmp_path_factory):
    """A finished tiny run of both bodies (``TINY_BOTH``): every figure reads its files."""
    return _finished(tmp_path_factory, "both", TINY_BOTH)


@pytest.mark.parametrize("command, name, content, fragment",
                         [("plot", *case) for case in NOT_TEXT]
                         + [("movie", *case) for case in NOT_TEXT if case[0] != io.SUMMARY_FILE])
def test_a_run_file_that_is_not_text_names_itself(capsys, tmp_path, finished_both, command,
                                                   name, content, fragment):
    """Exit 2 naming the file, in both commands (a movie does not read summary.json); never
    the defaults in its place (a movie of a run whose config.toml is unreadable used to take
    the default rupture level)."""
    run_dir = copy_of(finished_both, tmp_path)
    status, _, err = cli(capsys, command, run_dir, *(["--quiet"] if command == "movie" else []))
    assert status == EXIT_OK, err                      # the run as written plots
    (run_dir / name).write_bytes(content)
    status, _, err = cli(capsys, command, run_dir, *(["--quiet"] if command == "movie" else []))
    assert_error(status, err, fragment.format(path=run_dir / name))


@pytest.mark.parametrize("value", ["0", "-1", "abc", "1e300", "86401"])
def test_scheduler_timeout_out_of_range_is_bad_input(capsys, tmp_path, value):
    """A time-out that is not a number of seconds in (0, 1 day] is exit 2 (1e300 used to
    overflow the thread wait with a traceback)."""
    status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", tmp_path / "s",
                         "--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", value)
    assert status == EXIT_BAD_INPUT and "Traceback" not in err
    assert "expected a number of seconds in (0, 86400]" in err.strip().splitlines()[-1]
    assert not (tmp_path / "s").exists()


# ===========================================================================
# issue 27: nothing lost when two processes meet, nothing accepted that cannot run
# ===========================================================================

import contextlib
import math
import re
import signal
import time

from capswim import locks

#: two steps of both bodies at the coarsest meshes
TINY_BOTH = ["--set", "capsule.mesh_level=1", "--set", "squirmer.mesh_level=0",
             "--set", "run.dt=0.01", "--set", "run.t_end=0.02",
             "--set", "run.output_interval=0.01", "--set", "run.checkpoint_interval=0.01",
             "--quiet"]


def one_line_error(res, *fragments, status=EXIT_BAD_INPUT):
    """A real process: the exit status, one stderr line ``capswim: ...`` holding every
    fragment (argparse's usage line aside), no traceback."""
    err = res.stderr.strip()
    assert res.returncode == status, (res.returncode, res.stdout, err)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("usage:")]
    assert len(lines) == 1 and lines[0].startswith("capswim: "), err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def tree(folder):
    """Every file under ``folder`` with its bytes (to show that nothing changed)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*"))
            if p.is_file() and p.name != locks.LOCK_FILE}


# -- 1. two processes on one directory ---------------------------------------

def test_two_real_processes_on_one_run_directory(tmp_path, finished_run):
    """A second ``run --resume`` of a directory that a running process writes exits 2 at
    once naming the directory and that process; SIGKILL leaves no stale lock."""
    run_dir = copy_of(finished_run, tmp_path)
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    first = subprocess.Popen([sys.executable, "-m", "capswim.cli", "run", "--resume", str(run_dir),
                              "--set", "run.t_end=1000", "--quiet"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while locks.holder(run_dir) != first.pid:           # it holds the lock once it writes
            assert first.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        t0 = time.monotonic()
        second = capswim_process("run", "--resume", run_dir, "--set", "run.t_end=1000", "--quiet")
        one_line_error(second, f"run directory '{run_dir}' is in use", f"process {first.pid}")
        assert time.monotonic() - t0 < 60
        again = capswim_process("run", "--resume", run_dir, "--quiet")        # no --set either
        one_line_error(again, f"process {first.pid} holds its lock")
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    # the kernel released the lock with the process: a resume goes on from the checkpoint
    reached = checkpoints.read_checkpoint(run_dir / io.CHECKPOINT_FILE).fields["t"]
    res = capswim_process("run", "--resume", run_dir, "--set", f"run.t_end={reached + 0.02!r}",
                          "--quiet")
    assert res.returncode == EXIT_OK, res.stderr
    summary = json.loads((run_dir / io.SUMMARY_FILE).read_text())
    assert summary["t_end"] == pytest.approx(reached + 0.02) and summary["sessions"] == 3


def test_a_fresh_run_never_writes_into_a_directory_another_holds(capsys, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    with locks.hold(out, "run directory"):                    # another writer, just starting
        status, _, err = cli(capsys, "run", *TINY, "--out", out)
    assert_error(status, err, f"run directory '{out}' is in use", f"process {os.getpid()}")
    assert [p.name for p in out.iterdir()] == [locks.LOCK_FILE]
    status, _, err = cli(capsys, "run", *TINY, "--out", out)    # the lock file is not data
    assert status == EXIT_OK, err


def test_sweeps_and_searches_lock_their_directories(capsys, tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    with locks.hold(out, "sweep directory"):
        status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", out, "--quiet")
        assert_error(status, err, f"sweep directory '{out}' is in use", f"process {os.getpid()}")
        status, _, err = cli(capsys, "critical", "--set", "squirmer.enabled=false", "--low", "0.1",
                             "--high", "0.2", "--out", out, "--quiet")
        assert_error(status, err, f"critical-search directory '{out}' is in use")
    assert [p.name for p in out.iterdir()] == [locks.LOCK_FILE]


@pytest.mark.e2e                                   # real runs on the session's Dask workers
def test_a_sweep_worker_locks_its_case_directory(capsys, tmp_path, dask_client):
    path = sweep_file(tmp_path)
    out = tmp_path / "s"
    sweep = ["sweep", path, "--out", out, "--quiet", "--scheduler", dask_client.scheduler.address]
    from capswim.studies import load_sweep
    from capswim.studies.results import write_plan

    write_plan(load_sweep(path), out)                         # the sweep's own directory
    case = out / io.CASES_DIR / "beta=-1"
    case.mkdir()
    with locks.hold(case, "run directory"):                   # a stray run --out of that case
        status, stdout, err = cli(capsys, *sweep)
    assert status == EXIT_OK and "1 completed, 1 failed" in stdout, err
    assert "is in use" in (out / io.RESULTS_FILE).read_text()
    status, stdout, err = cli(capsys, *sweep, "--retry-failed")
    assert status == EXIT_OK and "2 completed" in stdout, err


# -- 2. directories that are not yours ----------------------------------------

def test_critical_never_writes_into_a_run_a_sweep_or_other_files(capsys, tmp_path, finished_run):
    base = ["critical", "--set", "squirmer.enabled=false", "--low", "0.1", "--high", "0.2",
            "--quiet", "--out"]
    run_dir = copy_of(finished_run, tmp_path)
    from capswim.studies import load_sweep
    from capswim.studies.results import write_plan

    sweep_dir = tmp_path / "sweep"
    write_plan(load_sweep(sweep_file(tmp_path)), sweep_dir)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    for folder, fragment in [(run_dir, "is a run directory, not a critical-search directory"),
                             (sweep_dir, "is a sweep directory, not a critical-search directory"),
                             (foreign, "holds other files (notes.txt), not a critical search")]:
        before = tree(folder)
        status, _, err = cli(capsys, *base, folder)
        assert_error(status, err, fragment)
        assert tree(folder) == before and not (folder / io.CRITICAL_FILE).exists()
    (tmp_path / "list").mkdir()
    (tmp_path / "list" / io.CRITICAL_FILE).write_text("[1, 2]")
    status, _, err = cli(capsys, *base, tmp_path / "list")
    assert_error(status, err, "critical.json' is not a capswim critical.json (a JSON list")


def test_critical_with_a_bad_scheduler_leaves_nothing_behind(tmp_path):
    import socket

    refused = socket.socket()
    refused.bind(("127.0.0.1", 0))
    port = refused.getsockname()[1]
    refused.close()
    res = capswim_process("critical", "--set", "squirmer.enabled=false", "--low", "0.1",
                          "--high", "0.2", "--out", tmp_path / "c", "--quiet",
                          "--scheduler", f"tcp://127.0.0.1:{port}")
    one_line_error(res, "cannot reach the Dask scheduler", "Connection refused")
    assert not (tmp_path / "c").exists()


# -- 3. values the checks accept must run: the documented ranges, at their edges -----

def _documented_ranges() -> dict[str, tuple]:
    """``section.key -> (lo, hi, lo_open, hi_open)`` of every float key whose "allowed"
    cell in docs/config.md is a range (``in [a, b]``, ``in (a, b]``, ``in [a, b)``), or
    ``(-inf, inf, False, False)`` for "finite"; read from the document, the oracle of the
    test below."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "config.md").read_text()
    out, section = {}, None
    for line in text.splitlines():
        m = re.match(r"^## `\[(\w+)\]`", line)
        if m:
            section = m.group(1)
            continue
        m = re.match(r"^\| `(\w+)` \|.*\| ([^|]*) \|$", line)
        if not (m and section):
            continue
        key, allowed = f"{section}.{m.group(1)}", m.group(2).strip()
        if key not in _FLOAT_KEYS:
            continue
        r = re.match(r"^in ([\[(])(-?[\d.e+-]+), (-?[\d.e+-]+)([\])])", allowed)
        if r:
            out[key] = (float(r.group(2)), float(r.group(3)), r.group(1) == "(",
                        r.group(4) == ")")
        elif allowed == "finite":
            out[key] = (-math.inf, math.inf, False, False)
    return out


_FLOAT_KEYS = {f"{s}.{k}" for s, keys in cfgmod.SCHEMA.items() for k, spec in keys.items()
               if spec.kind == "float"}
#: keys whose range is bounded further by a check across keys, documented with it
_CROSS_CHECKED = {"squirmer.theta_deg"}
_RANGES = _documented_ranges()
_TINIEST, _LARGEST = 5e-324, 1.7976931348623157e308


def _edges(lo, hi, lo_open, hi_open):
    """Values at and just beyond the ends of a range (and just inside an open upper
    end), and the extreme floats."""
    values = {lo, hi, math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf),
              _TINIEST, -_TINIEST, _LARGEST, -_LARGEST, 0.0}
    if hi_open:
        values.add(math.nextafter(hi, -math.inf))
    return sorted(v for v in values if math.isfinite(v))


def _inside(v, lo, hi, lo_open, hi_open):
    return (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)


def _case(key, v, inside=True):
    """The --set options that run ``key = v`` on the tiniest run it can affect (with the
    times set around it when it is inside its range)."""
    section = key.split(".")[0]
    base = {"capsule": TINY_CAPSULE, "squirmer": TINY, "repulsion": TINY_BOTH,
            "field": TINY, "flow": TINY_CAPSULE, "run": TINY_CAPSULE,
            "numerics": TINY_CAPSULE}[section]
    if key == "numerics.near_singular_blend":     # it acts between the bodies
        base = TINY_BOTH
    sets = [f"{key}={v!r}"]
    if key.startswith("field."):
        sets += ["field.kind=rotating", "field.t_on=0"]
    if key == "flow.shear_rate":
        sets += ["flow.kind=shear"]
    if key == "capsule.skalak_C":
        sets += ["capsule.law=skalak"]
    if key in ("run.tolerance", "run.dt_max"):
        sets += ["run.integrator=adaptive"]
    if not inside:
        return base, sets
    if key == "run.dt":                     # one step of v, its outputs on the grid
        sets += [f"run.t_end={v!r}", f"run.output_interval={v!r}"]
    if key == "run.output_interval":
        dt = min(v, 0.01)
        sets = [f"run.dt={dt!r}", f"run.t_end={2 * dt!r}"] + sets
    if key == "run.t_end":
        sets += [f"run.dt={min(v, 0.01)!r}", f"run.output_interval={min(v, 0.01)!r}"]
    return base, sets


_EDGE_CASES = [(k, v) for k, bounds in sorted(_RANGES.items())
               if k not in _CROSS_CHECKED for v in _edges(*bounds)]


def test_the_documented_ranges_cover_every_float_key():
    assert set(_RANGES) | _CROSS_CHECKED >= _FLOAT_KEYS - {"squirmer.position"}, \
        _FLOAT_KEYS - set(_RANGES)
    assert _RANGES["capsule.Ca"] == (1e-50, 1e50, False, False)
    assert _RANGES["capsule.rupture_damage"] == (0.0, 1.0, True, False)
    assert _RANGES["numerics.near_singular_blend"] == (0.0, 1.0, False, True)


@settings(max_examples=200, deadline=60_000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(case=st.sampled_from(_EDGE_CASES))
def test_values_at_the_edges_of_every_documented_range(case):
    """Inside its documented range a value runs (exit 0), fails numerically with its
    reason (exit 3) or meets the work bound (exit 2 with the estimate); outside it is exit
    2 naming the key. Never a traceback (issue 27: Ca = 5e-324, bending = 1e308, ...)."""
    key, v = case
    bounds = _RANGES[key]
    base, sets = _case(key, v, _inside(v, *bounds))
    with tempfile.TemporaryDirectory() as tmp:
        argv = ["run", *base, "--out", str(Path(tmp) / "r")]
        for text in sets:
            argv += ["--set", text]
        with mock.patch.object(capswim.plots, "plot_run", lambda run_dir: []), \
                mock.patch("sys.stderr", new_callable=__import__("io").StringIO) as err, \
                mock.patch("sys.stdout", new_callable=__import__("io").StringIO):
            status = main(argv)
    text = err.getvalue().strip()
    assert "Traceback" not in text, (argv, text)
    last = text.splitlines()[-1] if text else ""
    if _inside(v, *bounds):
        assert status in (EXIT_OK, EXIT_NUMERICAL) or (
            status == EXIT_BAD_INPUT and "more than the bound of 1e+08" in last), (argv, last)
        if status == EXIT_NUMERICAL:
            assert last.startswith("capswim: numerical failure: "), last
    else:
        assert status == EXIT_BAD_INPUT and f"{key} = " in last and "is not allowed" in last, \
            (argv, last)


@pytest.mark.parametrize("override", ["capsule.Ca=5e-324", "capsule.bending=1e308",
                                      "squirmer.beta=1e308", "run.snapshot_interval=5e-324",
                                      "run.tolerance=5e-324", "flow.shear_rate=1e308"])
def test_the_values_of_the_issue_are_refused_in_a_real_process(tmp_path, override):
    key = override.split("=")[0]
    res = capswim_process("run", *TINY_CAPSULE, "--set", override, "--set",
                          "run.integrator=adaptive", "--out", tmp_path / "r")
    one_line_error(res, f"{key} = ", "is not allowed: expected")
    assert not (tmp_path / "r").exists()


def test_adaptive_steps_that_land_on_tiny_intervals_meet_the_work_bound(capsys, tmp_path):
    for extra, fragment in [("run.snapshot_interval=1e-50", "run.snapshot_interval = 1e-50"),
                            ("run.checkpoint_interval=1e-20", "run.checkpoint_interval = 1e-20"),
                            ("run.dt_max=1e-50", "run.dt_max = 1e-50")]:
        status, _, err = cli(capsys, "run", *TINY, "--set", "run.integrator=adaptive",
                             "--set", extra, "--out", tmp_path / "r")
        assert_error(status, err, fragment, "more than the bound of 1e+08")
        assert not (tmp_path / "r").exists()


# -- 4. resources ----------------------------------------------------------------

def test_threads_and_workers_beyond_the_cores_are_refused_up_front(capsys, tmp_path):
    n = work.cores()
    path = sweep_file(tmp_path)
    res = capswim_process("sweep", path, "--out", tmp_path / "s", "--threads", n + 1, "--quiet")
    one_line_error(res, f"--threads = {n + 1} is more than the {n} cores of this machine")
    for args, fragment in [(["--workers", 1000], f"--workers = 1000 is more than the {n} cores"),
                           (["--workers", n, "--threads", 2], "asks for"),
                           (["--workers", 2, "--scheduler", "tcp://127.0.0.1:1"],
                            "--workers = 2 is not allowed with --scheduler")]:
        if "asks for" in fragment and n < 2:
            continue
        status, _, err = cli(capsys, "sweep", path, "--out", tmp_path / "s", "--quiet", *args)
        assert_error(status, err, fragment)
        status, _, err = cli(capsys, "critical", "--set", "squirmer.enabled=false", "--low", "0.1",
                             "--high", "0.2", "--out", tmp_path / "c", "--quiet", *args)
        assert_error(status, err, fragment)
    env = dict(os.environ, NUMBA_NUM_THREADS=str(n + 1),
               PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-m", "capswim.cli", "run", *TINY,
                          "--out", str(tmp_path / "r")], env=env, capture_output=True, text=True,
                         timeout=300)
    one_line_error(res, f"NUMBA_NUM_THREADS (the environment variable) = {n + 1} is more than")
    assert not any((tmp_path / d).exists() for d in ("s", "c", "r"))


def test_a_sweep_the_work_bound_refuses_is_refused_up_front(capsys, tmp_path):
    for fixed, fragment in [('"run.t_end" = 1e9', "1e+11 steps"),
                            ('"squirmer.mesh_level" = 7', "squirmer.mesh_level = 7 needs")]:
        text = SWEEP.replace('"run.t_end" = 0.02', fixed) if "t_end" in fixed else \
            SWEEP.replace('"squirmer.mesh_level" = 1', fixed)
        status, _, err = cli(capsys, "sweep", sweep_file(tmp_path, text), "--out", tmp_path / "s")
        assert_error(status, err, "the work bound refuses every case of the sweep, no case was "
                                  "run", "case beta=-1, beta=1", fragment)
        assert not (tmp_path / "s").exists()
    status, _, err = cli(capsys, "critical", "--set", "squirmer.enabled=false", "--set",
                         "run.t_end=1e9", "--low", "0.1", "--high", "0.2",
                         "--out", tmp_path / "c", "--quiet")
    assert_error(status, err, "more than the bound of 1e+08")
    assert not (tmp_path / "c").exists()


# -- 5. malformed study and state files --------------------------------------------

@pytest.mark.parametrize("table, fragment", [
    ("fixed = 3\n", "fixed = 3 is not allowed: expected a table [fixed]"),
    ('vary = "ab"\n', "vary = 'ab' is not allowed: expected a table [vary]"),
    ("vary = [1, 2]\n", "vary = [1, 2] is not allowed: expected a table [vary]"),
    ("zip = 3\n", "zip = 3 is not allowed: expected a table [zip]"),
    ('description = 3\n[vary]\n"squirmer.beta" = [1]\n', "description = 3 is not allowed"),
    ('[vary]\n"preset.x" = [1, 2]\n', "'preset.x': preset is not a section"),
])
def test_sweep_tables_of_the_wrong_shape(tmp_path, table, fragment):
    path = sweep_file(tmp_path, table)
    res = capswim_process("sweep", path, "--out", tmp_path / "s", "--quiet")
    one_line_error(res, f"sweep file {path}: ", fragment)
    assert not (tmp_path / "s").exists()


def test_a_case_summary_that_is_not_an_object_is_named_before_any_work(capsys, tmp_path):
    out = tmp_path / "s"
    path = sweep_file(tmp_path)
    from capswim.studies import load_sweep
    from capswim.studies.results import write_plan

    write_plan(load_sweep(path), out)
    case = out / io.CASES_DIR / "beta=-1"
    case.mkdir()
    for text, fragment in [("[1, 2]", "is not a capswim summary: a JSON list, expected an object"),
                           ('"done"', "a JSON str"),
                           ('{"status": 3}', "field status = 3 is not a text")]:
        (case / io.SUMMARY_FILE).write_text(text)
        before = tree(out)
        status, _, err = cli(capsys, "sweep", path, "--out", out, "--quiet")
        assert_error(status, err, f"'{case / io.SUMMARY_FILE}'", fragment)
        assert tree(out) == before                               # nothing ran, nothing written


def _edit_checkpoint(path, *, meta=None, arrays=None):
    z = dict(np.load(path))
    m = json.loads(str(z["meta"][()]))
    if meta:
        meta(m)
    for name, value in (arrays or {}).items():
        z[name] = value
    z["meta"] = np.array(json.dumps(m, allow_nan=True))
    with open(path, "wb") as fh:
        np.savez(fh, **z)


@pytest.mark.parametrize("edit, fragment", [
    (dict(arrays={"state.t": np.array(float("nan"))}), "state field t = nan is not finite"),
    (dict(arrays={"state.squirmer_center": np.array([np.nan, 0, 0])}),
     "state field squirmer_center holds values that are not finite"),
    (dict(arrays={"state.squirmer_center": np.array(["a", "b", "c"])}),
     "state field squirmer_center holds <U1 values"),
    (dict(arrays={"state.step": np.array(-2)}), "state field step = -2 is negative"),
    (dict(meta=lambda m: m["bookkeeping"].update(next_output="3")),
     "bookkeeping field next_output = '3' is not an integer >= 0"),
    (dict(meta=lambda m: m["bookkeeping"].update(n_rows=1.5)),
     "bookkeeping field n_rows = 1.5 is not an integer >= 0"),
    (dict(meta=lambda m: m["bookkeeping"].update(min_gap=float("nan"))),
     "bookkeeping field min_gap = nan is not a finite number or null"),
    (dict(meta=lambda m: m["bookkeeping"].update(config_changes=[1])),
     "bookkeeping field config_changes = [1] is not a list of texts"),
    (dict(meta=lambda m: m["bookkeeping"]["work"].update(dt_next="x")),
     "bookkeeping field work.dt_next = 'x' is not a finite number or null"),
], ids=["t-nan", "centre-nan", "centre-text", "step-negative", "next-output-text",
        "rows-float", "gap-nan", "changes-ints", "work-text"])
def test_hand_edited_checkpoints_name_the_field(capsys, tmp_path, finished_run, edit, fragment):
    run_dir = copy_of(finished_run, tmp_path)
    path = run_dir / io.CHECKPOINT_FILE
    _edit_checkpoint(path, **edit)
    before = tree(run_dir)
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--set", "run.t_end=0.04", "--quiet")
    assert_error(status, err, f"checkpoint '{path}' cannot be read", fragment)
    assert tree(run_dir) == before                               # config.toml not rewritten


def test_a_hand_edited_checkpoint_in_a_real_process(tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    _edit_checkpoint(run_dir / io.CHECKPOINT_FILE,
                     meta=lambda m: m["bookkeeping"].update(next_snapshot=None))
    res = capswim_process("run", "--resume", run_dir, "--quiet")
    one_line_error(res, "bookkeeping field next_snapshot = None is not an integer >= 0")


@pytest.mark.parametrize("row, fragment", [
    ("garbage", "line 2 has 1 values, its header"),
    (None, "line 3, column x: 'oops' is not a number"),
])
def test_a_bad_row_of_the_time_series_is_found_before_the_resumed_run(tmp_path, finished_run,
                                                                      row, fragment):
    run_dir = copy_of(finished_run, tmp_path)
    ts = run_dir / io.TIMESERIES_FILE
    lines = ts.read_text().splitlines()
    if row is None:
        cells = lines[2].split(",")
        cells[1] = "oops"
        lines[2] = ",".join(cells)
    else:
        lines[1] = row
    ts.write_text("\n".join(lines) + "\n")
    before = tree(run_dir)
    res = capswim_process("run", "--resume", run_dir, "--set", "run.t_end=0.04", "--quiet")
    one_line_error(res, f"'{ts}'", fragment, "the run directory is damaged")
    assert tree(run_dir) == before                               # not run, not rewritten


# -- 6. inputs silently ignored or misapplied -----------------------------------------

@pytest.mark.parametrize("text, fragment", [
    ("capsule.Ca=0.1\nsquirmer.beta = 3", "holds the control character '\\n'"),
    ("squirmer.beta=3\r", "holds the control character '\\r'"),
    ("run.t_end=1\x00", "holds the control character '\\x00'"),
    ("preset.x=1", "preset is not a section but the top-level key"),
    ("preset.quick=true", "use --preset"),
])
def test_overrides_that_would_be_ignored_are_refused(capsys, tmp_path, text, fragment):
    for command in (["run", *TINY, "--out", tmp_path / "r"],
                    ["sweep", sweep_file(tmp_path), "--out", tmp_path / "s", "--quiet"],
                    ["critical", "--low", "0.1", "--high", "0.2", "--out", tmp_path / "c"]):
        status, _, err = cli(capsys, *command, "--set", text)
        assert_error(status, err, fragment)
    assert not any((tmp_path / d).exists() for d in ("r", "s", "c"))


def test_an_override_with_a_newline_in_a_real_process(tmp_path):
    res = capswim_process("run", *TINY, "--set", "capsule.Ca=0.1\nsquirmer.beta = 3",
                          "--out", tmp_path / "r")
    one_line_error(res, "bad override", "a newline?", "give each key its own --set")


@pytest.mark.parametrize("values, fragment", [
    ("[1, 1.0]", "squirmer.beta = 1 and squirmer.beta = 1.0"),
    ("[-1, 2, -1]", "squirmer.beta = -1 and squirmer.beta = -1"),
    ("{start = 1, stop = 1, num = 3}", "squirmer.beta = 1.0 and squirmer.beta = 1.0"),
])
def test_sweep_values_equal_but_for_their_type_are_refused(capsys, tmp_path, values, fragment):
    path = sweep_file(tmp_path, SWEEP.replace("[-1, 1]", values))
    status, _, err = cli(capsys, "sweep", path, "--out", tmp_path / "s", "--quiet")
    assert_error(status, err, "two cases of the sweep are the same run", fragment)
    assert not (tmp_path / "s").exists()
    zipped = SWEEP.replace('[vary]\n"squirmer.beta" = [-1, 1]',
                           '[zip]\n"squirmer.beta" = [1, 1.0]\n"squirmer.B1" = [2, 2]')
    status, _, err = cli(capsys, "sweep", sweep_file(tmp_path, zipped, "z.toml"),
                         "--out", tmp_path / "s", "--quiet")
    assert_error(status, err, "two cases of the sweep are the same run")
    # true is not 1 (a bool is never a number): no false alarm on a boolean key
    from capswim.studies.plan import _same_value_key
    assert _same_value_key(True) != _same_value_key(1)


def test_resume_below_the_time_reached_is_refused(tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    before = tree(run_dir)
    res = capswim_process("run", "--resume", run_dir, "--set", "run.t_end=0.01", "--quiet")
    one_line_error(res, "with run.t_end = 0.01: the run has reached t = 0.02",
                   "give run.t_end >= 0.02")
    assert tree(run_dir) == before                               # config.toml still says 0.02
    toml = run_dir / io.CONFIG_FILE                              # the same by editing the file
    toml.write_text(toml.read_text().replace("t_end = 0.02", "t_end = 0.015"))
    res = capswim_process("run", "--resume", run_dir, "--quiet")
    one_line_error(res, "with run.t_end = 0.015: the run has reached t = 0.02")


def test_resume_of_a_run_whose_checkpoint_is_missing_keeps_its_outputs(capsys, tmp_path,
                                                                    finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    (run_dir / io.CHECKPOINT_FILE).unlink()
    before = tree(run_dir)
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--quiet")
    assert_error(status, err, "checkpoint.npz is missing, yet its summary.json records a run "
                              "(status 'completed' at t = 0.02)", "would discard every output")
    assert tree(run_dir) == before
    # a run that failed in its very first rates (no step, no checkpoint) has nothing to lose
    summary = json.loads((run_dir / io.SUMMARY_FILE).read_text())
    (run_dir / io.SUMMARY_FILE).write_text(json.dumps({**summary, "status": "failed",
                                                       "steps": 0, "t_end": 0.0}))
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--quiet")
    assert status == EXIT_OK, err
    assert json.loads((run_dir / io.SUMMARY_FILE).read_text())["steps"] == 2


# -- 7. messages that mislead -----------------------------------------------------------

def test_a_non_finite_load_names_its_real_cause(capsys, tmp_path):
    """A squirmer node on a capsule node (a hand-moved checkpoint): the repulsion is
    infinite, and the message says so rather than blaming the 'fit' bending scheme."""
    from capswim.mesh import icosphere

    out = tmp_path / "r"
    status, _, err = cli(capsys, "run", *TINY_BOTH, "--out", out)
    assert status == EXIT_OK, err
    z = dict(np.load(out / io.CHECKPOINT_FILE))
    rot = z["state.squirmer_rotation"]
    body = icosphere(0).nodes[0]                               # squirmer radius 1
    z["state.squirmer_center"] = z["state.capsule_nodes"][0] - rot @ body
    with open(out / io.CHECKPOINT_FILE, "wb") as fh:
        np.savez(fh, **z)
    res = capswim_process("run", "--resume", out, "--set", "run.t_end=0.04", "--quiet")
    one_line_error(res, "numerical failure: a squirmer node lies exactly on the membrane",
                   "the repulsion is infinite there", status=EXIT_NUMERICAL)
    assert "fit" not in res.stderr


def test_a_non_finite_elastic_load_blames_the_scheme_in_use(tmp_path, finished_run):
    """A membrane blown up to 1e200 (a hand-edited checkpoint): the elastic and bending
    loads overflow; a cotangent run names its own scheme, never 'fit'."""
    out = tmp_path / "r"
    res = capswim_process("run", *TINY_CAPSULE, "--out", out)
    assert res.returncode == EXIT_OK, res.stderr
    z = dict(np.load(out / io.CHECKPOINT_FILE))
    z["state.capsule_nodes"] = z["state.capsule_nodes"] * 1e200
    with open(out / io.CHECKPOINT_FILE, "wb") as fh:
        np.savez(fh, **z)
    res = capswim_process("run", "--resume", out, "--set", "run.t_end=0.04", "--quiet")
    one_line_error(res, "non-finite membrane load at t = 0.02: the elastic forces",
                   "capsule.bending_scheme = 'cotangent'", status=EXIT_NUMERICAL)
    assert "'fit'" not in res.stderr


def _server(mode):
    """A TCP server on 127.0.0.1 that closes each connection at once, or answers garbage."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            with conn:
                if mode == "garbage":
                    with contextlib.suppress(OSError):
                        conn.sendall(b"HTTP/1.1 200 OK\r\n\r\n" + b"garbage" * 500)
                        time.sleep(0.5)

    threading.Thread(target=serve, daemon=True).start()
    return srv


@pytest.mark.parametrize("mode, fragment", [
    ("close", "accepted the connection and closed it without the Dask handshake"),
    ("garbage", "answered, but not as a Dask scheduler"),
])
def test_a_server_that_is_not_a_scheduler_is_named_so(capsys, tmp_path, mode, fragment):
    srv = _server(mode)
    try:
        t0 = time.perf_counter()
        status, _, err = cli(capsys, "sweep", sweep_file(tmp_path), "--out", tmp_path / "s",
                             "--scheduler", f"tcp://127.0.0.1:{srv.getsockname()[1]}",
                             "--scheduler-timeout", "60")      # room for a busy machine
        elapsed = time.perf_counter() - t0
    finally:
        srv.close()
    assert_error(status, err, fragment)
    assert "did not answer" not in err and len(err.strip().splitlines()) == 1
    assert elapsed < 50 and not (tmp_path / "s").exists()      # at once, not at the time-out


@pytest.mark.parametrize("address, fragment", [
    ("tls://127.0.0.1:8786", "a tls:// scheduler needs Dask's TLS security settings"),
    ("wss://127.0.0.1:8786", "a wss:// scheduler needs"),
    ("inproc://10.0.0.1/1234/1", "an inproc:// address names a scheduler inside one Python process"),
])
def test_tls_and_inproc_addresses_end_in_one_line(tmp_path, address, fragment):
    res = capswim_process("sweep", sweep_file(tmp_path), "--out", tmp_path / "s",
                          "--scheduler", address)
    one_line_error(res, fragment)
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("args, fragment", [
    (["--fps", "1e300"], "expected frames per second in [0.01, 1000], got '1e300'"),
    (["--fps", "1e-300"], "expected frames per second in [0.01, 1000]"),
    (["--out", "/proc/capswim-movie.mp4"], "--out: cannot write '/proc/capswim-movie.mp4'"),
    (["--out", "/proc/capswim-movie.gif"], "--out: cannot write '/proc/capswim-movie.gif'"),
])
def test_movie_encoder_failures_end_in_one_line(tmp_path, finished_run, args, fragment):
    run_dir = copy_of(finished_run, tmp_path)
    res = capswim_process("movie", run_dir, "--quiet", *args)
    one_line_error(res, fragment)
    assert not (run_dir / "plots" / "movie.mp4").exists()


def test_retry_failed_restarts_a_failed_case_whose_checkpoint_is_missing(tmp_path, finished_run):
    """--retry-failed means "from t = 0" for a failed case without a usable checkpoint; the
    missing-checkpoint refusal of --resume must not fail it for ever."""
    from capswim.studies.pool import run_case

    case = copy_of(finished_run, tmp_path)
    (case / io.CHECKPOINT_FILE).unlink()
    summary = json.loads((case / io.SUMMARY_FILE).read_text())
    (case / io.SUMMARY_FILE).write_text(json.dumps({**summary, "status": "failed"}))
    cfg = cfgmod.load_config(case / io.CONFIG_FILE)
    assert run_case(cfg, str(case))["status"] == "failed"                  # a result, kept
    rec = run_case(cfg, str(case), retry_failed=True)
    assert (rec["status"], rec["steps"], rec["reason"]) == ("completed", 2, None), rec


def test_critical_refuses_the_folder_of_another_search(capsys, tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    doc = {"parameter": "capsule.Ca", "criterion": "ruptured", "status": "completed",
           "config": cfgmod.config_to_dict(cfgmod.load_config(
               overrides=["squirmer.enabled=false", "capsule.Ca=0.1"]))}
    (out / io.CRITICAL_FILE).write_text(json.dumps(doc))
    base = ["critical", "--set", "squirmer.enabled=false", "--low", "0.1", "--high", "0.2",
            "--out", out, "--quiet"]
    for extra, fragment in [(["--criterion", "damaged"], "another criterion"),
                            (["--set", "capsule.bending=0.02"], "another configuration"),
                            (["--param", "squirmer.B1"], "another parameter")]:
        status, _, err = cli(capsys, *base, *extra)
        assert_error(status, err, f"'{out}' holds another critical search", fragment)
    assert sorted(p.name for p in out.iterdir()) == [io.CRITICAL_FILE]


def test_a_resume_the_work_bound_refuses_leaves_config_toml_alone(capsys, tmp_path, finished_run):
    run_dir = copy_of(finished_run, tmp_path)
    before = tree(run_dir)
    status, _, err = cli(capsys, "run", "--resume", run_dir, "--set", "run.t_end=1e9", "--quiet")
    assert_error(status, err, "more than the bound of 1e+08")
    assert tree(run_dir) == before


def test_a_sweep_case_with_a_nan_checkpoint_fails_until_retried_from_t0(tmp_path, finished_run):
    """A case whose checkpoint holds NaN is a failed case naming the file and the field, and
    --retry-failed restarts it from t = 0 (as for any unreadable checkpoint)."""
    from capswim.studies.pool import run_case

    case = copy_of(finished_run, tmp_path)
    summary = json.loads((case / io.SUMMARY_FILE).read_text())
    (case / io.SUMMARY_FILE).write_text(json.dumps({**summary, "status": "running"}))
    _edit_checkpoint(case / io.CHECKPOINT_FILE, arrays={"state.t": np.array(float("nan"))})
    cfg = cfgmod.load_config(case / io.CONFIG_FILE)
    rec = run_case(cfg, str(case))
    assert rec["status"] == "failed" and "state field t = nan is not finite" in rec["reason"]
    assert "--retry-failed to restart this case from t = 0" in rec["reason"]
    rec = run_case(cfg, str(case), retry_failed=True)
    assert (rec["status"], rec["steps"]) == ("completed", 2), rec

"""Adaptive time stepping (capswim.adaptive, run.integrator = "adaptive").

The pair's order and the error control on a smooth coupled case (coarse
meshes, squirmer far from the membrane, short time), rejected trials and
the damage history, the step floor, and the run loop with it (outputs on
their requested times, kill/resume bit for bit, the summary's counters)
with the fake problem of tests/fakesim.py.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import numpy as np
import pytest

import fakesim
from fakesim import assert_same_run
from capswim import adaptive, checkpoints, io, membrane, stepper
from capswim.config import load_config
from capswim.flat import Trial
from capswim.run import run as _run

SMOOTH = ["capsule.mesh_level=1", "squirmer.mesh_level=1", "squirmer.position=[0.0, 0.5, 0.0]",
          "run.dt=0.01"]


@pytest.fixture(scope="module")
def smooth():
    problem = stepper.make_problem(load_config(overrides=SMOOTH))
    state = problem.initial_state()
    return problem, state, problem.rates(state)


def _flat(s):
    return np.concatenate([s.capsule_nodes.ravel(), s.squirmer_center, s.squirmer_rotation.ravel()])


def _fixed(problem, state, rates, h, n, scheme):
    for _ in range(n):
        tr = adaptive.trial(problem, state, rates, dt=h, tolerance=1.0, scheme=scheme)
        state, rates = tr.state, tr.rates
    return state


@pytest.mark.parametrize("scheme, order", [(adaptive.BS32, 3), (adaptive.MIDPOINT_EULER, 2)])
def test_order_of_the_pair_on_a_smooth_coupled_case(smooth, scheme, order):
    problem, s0, r0 = smooth
    ends = [_flat(_fixed(problem, s0, r0, 0.4 / n, n, scheme)) for n in (4, 8, 16)]
    d1, d2 = np.abs(ends[1] - ends[0]).max(), np.abs(ends[2] - ends[1]).max()
    assert order - 0.3 < math.log2(d1 / d2) < order + 0.5


def _trial(problem, scheme=adaptive.BS32):
    return functools.partial(adaptive.trial, problem, scheme=scheme)


def _adaptive(problem, s, r, tol, t_end):
    ctrl = adaptive.Controller(tolerance=tol, dt_first=0.01, dt_floor=1e-6)
    cs, n = adaptive.ControllerState(0.01), 0
    while s.t < t_end:
        s, r, cs, rec = adaptive.advance(s, r, ctrl, cs, t_target=t_end, attempt=_trial(problem))
        n += rec.rhs
    return s, n


def test_global_error_follows_the_tolerance(smooth):
    problem, s0, r0 = smooth
    t_end = 0.8
    ref = _flat(_fixed(problem, s0, r0, t_end / 128, 128, adaptive.BS32))
    errors, counts = [], []
    for tol in (1e-3, 1e-4, 1e-5):
        s, n = _adaptive(problem, s0, r0, tol, t_end)
        assert s.t == t_end                               # landed exactly
        errors.append(np.abs(_flat(s) - ref).max())
        counts.append(n)
    errors = np.array(errors)
    assert np.all(errors < np.array([1e-3, 1e-4, 1e-5]) * t_end)    # below tolerance * t
    ratios = errors[:-1] / errors[1:]
    # ~ tol^1.5 (local extrapolation) once the step is error-controlled, less while it ramps up
    assert np.all((ratios > 3) & (ratios < 100)) and ratios[1] > 8
    assert counts[0] < counts[1] < counts[2]


def test_rejected_trials_leave_the_history_alone(smooth):
    problem, s0, r0 = smooth
    # a squeezed start so that the energies are large; the first trial (dt = 1) is rejected
    s = dataclasses.replace(s0, capsule_nodes=s0.capsule_nodes * np.array([1.15, 0.93, 0.93]))
    r = problem.rates(s)
    ctrl = adaptive.Controller(tolerance=1e-3, dt_first=1.0, dt_floor=1e-6)
    before = s.w_max.copy()
    new, _, cs, rec = adaptive.advance(s, r, ctrl, adaptive.ControllerState(1.0), t_target=5.0,
                                       attempt=_trial(problem))
    assert rec.rejected >= 1 and rec.dt < 1.0 and rec.rhs > 3
    np.testing.assert_array_equal(s.w_max, before)
    cap = problem.capsule
    _, w_nh = membrane.membrane_forces(cap.membrane, new.capsule_nodes, shear_modulus=cap.shear_modulus,
                                       law=cap.law, skalak_C=cap.skalak_C)
    np.testing.assert_array_equal(new.w_max, membrane.update_history(before, w_nh))
    assert new.w_max.max() > 0


def test_below_the_floor_the_run_stops(smooth):
    problem, s0, r0 = smooth
    ctrl = adaptive.Controller(tolerance=1e-12, dt_first=0.01, dt_floor=0.005)
    with pytest.raises(stepper.NumericalError, match="below its floor"):
        adaptive.advance(s0, r0, ctrl, adaptive.ControllerState(0.01), t_target=1.0,
                         attempt=_trial(problem))


def test_a_failed_check_is_a_rejection_not_a_failure(smooth):
    problem, s0, r0 = smooth
    # dt = 50 moves nodes many mesh lengths: the displacement check rejects it, the step shrinks
    ctrl = adaptive.Controller(tolerance=1.0, dt_first=50.0, dt_floor=1e-6)
    new, _, _, rec = adaptive.advance(s0, r0, ctrl, adaptive.ControllerState(50.0),
                                      t_target=100.0, attempt=_trial(problem))
    assert rec.rejected >= 1 and 0 < rec.dt < 50.0 and new.t == rec.dt


# ---------------------------------------------------------------------------
# the run loop with the adaptive integrator (fake problem)
# ---------------------------------------------------------------------------

BASE = ["capsule.mesh_level=1", "squirmer.mesh_level=0", "run.dt=0.01", "run.t_end=1.0",
        "run.output_interval=0.05", "run.snapshot_interval=0.25", "run.checkpoint_interval=0.5",
        "run.integrator=adaptive", "run.tolerance=1e-3"]


@pytest.fixture
def fake(fake_knobs, no_plots):
    """The fake problem's knobs cleared and plotting off (tests/conftest.py)."""


def run(config, out_dir, **kw):
    return _run(config, out_dir, make_problem=fakesim.make_problem, **kw)


def test_adaptive_outputs_land_on_their_times(tmp_path, fake):
    cfg = load_config(overrides=[*BASE, "run.output_interval=0.07", "run.snapshot_interval=0.3"])
    result = run(cfg, tmp_path / "r", progress=False)
    ts = result.timeseries
    np.testing.assert_array_equal(ts["t"][:-1], 0.07 * np.arange(len(ts["t"]) - 1))
    assert ts["t"][-1] == 1.0
    assert [r.time for r in io.list_snapshots(tmp_path / "r")] == [0.3 * k for k in range(4)] + [1.0]
    s = result.summary
    assert s["integrator"] == "adaptive" and s["steps_rejected"] > 0
    assert s["rhs_evaluations"] == 1 + 3 * (s["steps"] + s["steps_rejected"])
    assert 0 < s["dt_min"] < s["dt_mean"] == pytest.approx(1.0 / s["steps"])
    assert np.all(ts["dt"][1:] > 0) and np.all(ts["dt"] <= 0.07 + 1e-15)
    assert len(np.unique(ts["dt"])) > 5                     # the step size follows the error
    assert io.read_timeseries_columns(tmp_path / "r")["dt"][0] == "a_s/U0"


def test_adaptive_resume_after_a_kill_is_bit_identical(tmp_path, fake, monkeypatch):
    cfg = load_config(overrides=BASE)
    whole = run(cfg, tmp_path / "whole", progress=False)
    kill_at = whole.summary["steps"] * 3 // 4                           # past the t = 0.5 checkpoint
    monkeypatch.setenv("FAKESIM_KILL_AT_STEP", str(kill_at))
    with pytest.raises(fakesim.SimulatedKill):
        run(cfg, tmp_path / "cut", progress=False)
    assert json.loads((tmp_path / "cut" / "summary.json").read_text())["t_end"] == 0.5
    monkeypatch.delenv("FAKESIM_KILL_AT_STEP")
    resumed = run(None, tmp_path / "cut", resume=True, progress=False)
    assert_same_run(tmp_path / "whole", tmp_path / "cut")
    for key in ("rhs_evaluations", "steps_rejected", "dt_min", "dt_mean"):
        assert resumed.summary[key] == whole.summary[key], key


@pytest.mark.parametrize("integrator", ["adaptive", "midpoint"])
def test_a_checkpoint_by_wall_clock_time_resumes_bit_identical(tmp_path, fake, monkeypatch,
                                                                 integrator):
    """run.checkpoint_wall_interval: checkpoints at any step (here after every one), off the
    simulated-time grid, change no output, and a kill loses only the steps since the last."""
    over = [*BASE, f"run.integrator={integrator}", "run.checkpoint_interval=10.0"]
    whole = run(load_config(overrides=over), tmp_path / "whole", progress=False)
    kill_at = whole.summary["steps"] * 3 // 4
    monkeypatch.setenv("FAKESIM_KILL_AT_STEP", str(kill_at))
    every_step = load_config(overrides=[*over, "run.checkpoint_wall_interval=1e-9"])
    with pytest.raises(fakesim.SimulatedKill):
        run(every_step, tmp_path / "cut", progress=False)
    fields, book = checkpoints.load_checkpoint(tmp_path / "cut" / "checkpoint.npz")
    assert fields["step"] == kill_at - 1 and 0.5 < fields["t"] < 1.0      # the step before the kill
    assert book["next_checkpoint"] == 1                                   # the grid's, unchanged
    monkeypatch.delenv("FAKESIM_KILL_AT_STEP")
    resumed = run(None, tmp_path / "cut", resume=True, progress=False)
    assert_same_run(tmp_path / "whole", tmp_path / "cut")
    assert resumed.summary["steps"] == whole.summary["steps"]


def test_midpoint_rule_counts_and_fixed_dt(tmp_path, fake):
    cfg = load_config(overrides=[o for o in BASE if not o.startswith("run.integrator")])
    s = run(cfg, tmp_path / "m", progress=False).summary
    assert s["integrator"] == "midpoint" and s["steps"] == 100 and s["steps_rejected"] == 0
    assert s["rhs_evaluations"] == 1 + 2 * 100 and s["dt_min"] == 0.01
    assert s["dt_mean"] == pytest.approx(0.01, rel=1e-12)
    assert np.all(io.read_timeseries(tmp_path / "m")["dt"] == 0.01)


class _Jumpy:
    """A trial whose scaled error does not fall with the step (a jump of the rates at the start)."""

    def __init__(self, error):
        self.error, self.steps = error, []

    def trial(self, state, rates, *, dt, tolerance, t_new=None):
        self.steps.append(dt)
        new = dataclasses.replace(state, t=state.t + dt if t_new is None else t_new, step=state.step + 1)
        return Trial(new, rates, self.error(dt), 3)


def test_a_jump_of_the_rates_is_accepted_not_chased(smooth):
    _, s0, r0 = smooth
    ctrl = adaptive.Controller(tolerance=1e-3, dt_first=0.01, dt_floor=1e-6)
    jumpy = _Jumpy(lambda h: 3.0 + 1e4 * h ** 2)           # a floor of 3 times the tolerance
    new, _, cs, rec = adaptive.advance(s0, r0, ctrl, adaptive.ControllerState(0.01), t_target=1.0,
                                       attempt=jumpy.trial)
    assert rec.jump and rec.rejected == 1 and len(jumpy.steps) == 2 and jumpy.steps[1] <= 0.005
    assert new.t == rec.dt == jumpy.steps[1] and cs.dt_next == 0.01      # not walked down
    smooth_error = _Jumpy(lambda h: 3e4 * h ** 2)         # a truncation error: chased
    _, _, _, rec = adaptive.advance(s0, r0, ctrl, adaptive.ControllerState(0.01), t_target=1.0,
                                    attempt=smooth_error.trial)
    assert not rec.jump and rec.rejected == 1 and smooth_error.steps[-1] <= 0.005


def test_at_most_run_dt_a_step_is_accepted_whatever_its_error(smooth):
    _, s0, r0 = smooth
    noisy = _Jumpy(lambda h: 5.0 if h > 0.004 else 0.3 + 1e3 * h)   # noise can mimic truncation
    ctrl = adaptive.Controller(tolerance=1e-3, dt_first=0.01, dt_floor=1e-6, dt_accept=0.002)
    new, _, cs, rec = adaptive.advance(s0, r0, ctrl, adaptive.ControllerState(0.01), t_target=1.0,
                                       attempt=noisy.trial)
    assert rec.dt < 0.01 and cs.dt_next >= 0.002
    capped = _Jumpy(lambda h: 50.0)
    ctrl = adaptive.Controller(tolerance=1e-3, dt_first=0.01, dt_floor=1e-6, dt_accept=0.01)
    new, _, cs, rec = adaptive.advance(s0, r0, ctrl, adaptive.ControllerState(0.01), t_target=1.0,
                                       attempt=capped.trial)
    assert rec.dt == 0.01 and rec.rejected == 0 and cs.dt_next == 0.01
    loop = adaptive.Adaptive.from_run(load_config(overrides=["run.dt=0.004",
                                                             "run.integrator=adaptive"]).run).controller
    assert (loop.dt_first, loop.dt_accept, loop.dt_floor) == (0.004, 0.004, 4e-6)

"""Runge-Kutta-Chebyshev stepping (capswim.rkc, run.integrator = "rkc").

The stability polynomial and its real stability interval as pure functions
of arrays, the order of the scheme and the honesty of its error estimate on
a smooth coupled case, the spectral radius estimate, a short run through
contact against the fixed-step midpoint rule, and the run loop with it
(kill/resume bit for bit, the summary's counters) with the fake problem of
tests/fakesim.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import fakesim
from fakesim import assert_same_run
from capswim import adaptive, checkpoints, rkc, stepper
from capswim.config import load_config
from capswim.integrators import make_integrator
from capswim.run import run as _run

SMOOTH = ["capsule.mesh_level=1", "squirmer.mesh_level=1", "squirmer.position=[0.0, 0.5, 0.0]",
          "run.dt=0.01"]


# ---------------------------------------------------------------------------
# the stability polynomial (pure functions)
# ---------------------------------------------------------------------------

def _interval(s: int) -> float:
    """The largest ``beta`` with ``|R(z)| <= 1`` on all of ``[-beta, 0]``, on a fine grid."""
    z = np.linspace(-0.8 * s * s, 0.0, 400_001)
    unstable = z[np.abs(rkc.stability_function(s, z)) > 1.0 + 1e-12]
    return -float(unstable.max())


@pytest.mark.parametrize("s", [8, 16, 32])
def test_real_stability_interval_is_0_65_s_squared(s):
    beta = _interval(s)
    assert abs(beta / (0.653 * s * s) - 1.0) < 0.03, beta
    # the bound the stage count is chosen from is inside the interval, and close to it
    assert 0.98 * beta < rkc.stability_boundary(s) <= beta


def test_stability_polynomial_is_second_order_and_damped():
    for s in range(2, 12):
        z = np.array([1e-2, 2e-2, 4e-2]) * -1.0
        defect = np.abs(rkc.stability_function(s, z) - np.exp(z))
        slopes = np.log2(defect[1:] / defect[:-1])
        assert np.all((slopes > 2.8) & (slopes < 3.2)), (s, slopes)      # R - e^z = O(z^3)
        inside = np.linspace(-rkc.stability_boundary(s), -0.05 * s * s, 2001)
        assert np.abs(rkc.stability_function(s, inside)).max() < 0.97    # damped (eps = 2/13)


def test_stages_are_the_fewest_stable_ones():
    for h_rho in (0.0, 1.0, 1.9, 2.5, 10.0, 99.0, 400.0):
        s = rkc.stages_for(h_rho)
        assert rkc.stability_boundary(s) >= h_rho
        assert s == 2 or rkc.stability_boundary(s - 1) < h_rho
    assert rkc.stages_for(1e9) == rkc.S_MAX
    assert rkc.dt_stable(10.0) == pytest.approx(rkc.stability_boundary(rkc.S_MAX) / 10.0)
    # the stage times run from 0 to 1 (they follow the recursion with F = 1)
    c = rkc.coefficients(7).c
    assert c[0] == 0.0 and c[-1] == pytest.approx(1.0, abs=1e-12) and np.all(np.diff(c) > 0)


# ---------------------------------------------------------------------------
# the coupled problem
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def smooth():
    problem = stepper.make_problem(load_config(overrides=SMOOTH))
    state = problem.initial_state()
    return problem, state, problem.rates(state)


def _flat(s):
    return np.concatenate([s.capsule_nodes.ravel(), s.squirmer_center, s.squirmer_rotation.ravel()])


def _rho_for(s: int, h: float) -> float:
    """A spectral radius for which a step of ``h`` takes exactly ``s`` stages."""
    return 0.999 * rkc.stability_boundary(s) / h


def _fixed(problem, state, rates, h, n, s):
    for _ in range(n):
        tr = rkc.trial(problem, state, rates, dt=h, tolerance=1.0, rho=_rho_for(s, h))
        assert tr.rhs == s
        state, rates = tr.state, tr.rates
    return state


@pytest.mark.parametrize("s", [2, 5])
def test_order_two_on_a_smooth_coupled_case(smooth, s):
    problem, s0, r0 = smooth
    ends = [_flat(_fixed(problem, s0, r0, 0.4 / n, n, s)) for n in (4, 8, 16)]
    d1, d2 = np.abs(ends[1] - ends[0]).max(), np.abs(ends[2] - ends[1]).max()
    assert 1.7 < math.log2(d1 / d2) < 2.5
    rot = _fixed(problem, s0, r0, 0.1, 4, s).squirmer_rotation
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-13)    # R stays a rotation


def test_error_estimate_follows_the_local_error(smooth):
    """``(12 (y_n - y_n+1) + 6 h (F_n + F_n+1)) / 15`` against the error of one step
    (a reference of 32 BS 3(2) steps): 1.2-1.8 times it on y' = lambda y, asymptotically."""
    problem, s0, r0 = smooth
    n = problem.capsule.reference.n_nodes
    for h in (0.2, 0.1):
        ref, r = s0, r0
        for _ in range(32):
            tr = adaptive.trial(problem, ref, r, dt=h / 32, tolerance=1.0)
            ref, r = tr.state, tr.rates
        for s in (2, 4):
            tr = rkc.trial(problem, s0, r0, dt=h, tolerance=1e-3, rho=_rho_for(s, h))
            e = (tr.state.capsule_nodes - ref.capsule_nodes).ravel()
            true = max(np.sqrt((e ** 2).sum() / n),
                       np.linalg.norm(tr.state.squirmer_center - ref.squirmer_center))
            estimate = tr.error * 1e-3 * h
            assert 0.9 < estimate / true < 2.5, (h, s, estimate / true)


def test_spectral_radius_is_the_membranes(smooth):
    """The power iteration against the membrane's stiffest mode, ``1.45 G_s / (mu h)``
    (docs/model.md section 7.3): in units of U0/a_s, ``about 1.45 / (Ca h)``, and repeatable."""
    problem, s0, r0 = smooth
    rho, rhs = rkc.spectral_radius(problem, s0, r0)
    again, _ = rkc.spectral_radius(problem, s0, r0)
    assert again == rho and 2 <= rhs <= 12
    membrane = 1.45 / (0.15 * problem.capsule.edge)
    assert 0.7 * membrane < rho / rkc.RHO_SAFETY < 1.5 * membrane, (rho, membrane)


#: The pusher sliding along the membrane (gap 0.3 to 0.12), coarse meshes, a soft capsule.
CONTACT = ["capsule.mesh_level=2", "squirmer.mesh_level=1", "squirmer.position=[0.0, 2.7, 0.0]",
           "squirmer.orientation=[1.0, 0.0, 0.0]", "run.t_end=1.0", "run.output_interval=0.05",
           "run.snapshot_interval=1.0", "run.checkpoint_interval=1.0", "capsule.Ca=0.5"]


def test_a_run_through_contact_reproduces_the_fixed_step(tmp_path, monkeypatch):
    import capswim.plots

    monkeypatch.setattr(capswim.plots, "plot_run", lambda run_dir: [])
    fixed = _run(load_config(overrides=CONTACT), tmp_path / "fixed", progress=False)
    cheb = _run(load_config(overrides=[*CONTACT, "run.integrator=rkc"]), tmp_path / "rkc",
                progress=False)
    a, b = fixed.timeseries, cheb.timeseries
    np.testing.assert_allclose(a["t"], b["t"], rtol=0, atol=1e-9)                # the same rows
    assert np.nanmin(a["min_gap"]) < 0.15 and a["d_max"].max() > 0.01      # contact, damage
    path = np.sqrt((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2 + (a["z"] - b["z"]) ** 2)
    assert path.max() < 0.01 * 4.0, path.max()                              # 1 % of a_c
    assert np.abs(a["d_max"] - b["d_max"]).max() < 0.02 * a["d_max"].max()  # 2 % of d_max
    s = cheb.summary
    # measured: 781 right-hand sides (202 steps, 30 rejected) against the fixed step's 401:
    # on this coarse mesh in contact the steps sit at run.dt (docs/model.md section 7.8)
    print(f"rkc: {s['rhs_evaluations']} right-hand sides against {fixed.summary['rhs_evaluations']}")
    assert s["integrator"] == "rkc" and s["steps_rejected"] >= 0
    assert s["rhs_evaluations"] >= 1 + 2 * (s["steps"] + s["steps_rejected"])   # s >= 2 stages


# ---------------------------------------------------------------------------
# the run loop (fake problem)
# ---------------------------------------------------------------------------

BASE = ["capsule.mesh_level=1", "squirmer.mesh_level=0", "run.dt=0.01", "run.t_end=1.0",
        "run.output_interval=0.05", "run.snapshot_interval=0.25", "run.checkpoint_interval=0.5",
        "run.integrator=rkc", "run.tolerance=1e-3"]


@pytest.fixture
def fake(fake_knobs, no_plots):
    """The fake problem's knobs cleared and plotting off (tests/conftest.py)."""


def run(config, out_dir, **kw):
    return _run(config, out_dir, make_problem=fakesim.make_problem, **kw)


def test_rkc_counts_its_spectral_radius(tmp_path, fake, monkeypatch):
    """Every right-hand side is counted: the initial rates, each trial's stages and each
    spectral radius estimate; the estimate is the fake's stiffness times RHO_SAFETY and is
    renewed every RHO_EVERY accepted steps (and after rejections)."""
    spent = {"trial": 0, "rho": 0, "estimates": 0}
    real_trial, real_rho = rkc.trial, rkc.spectral_radius

    def counted_trial(*args, **kw):
        tr = real_trial(*args, **kw)
        spent["trial"] += tr.rhs
        return tr

    def counted_rho(*args, **kw):
        rho, rhs = real_rho(*args, **kw)
        spent["rho"] += rhs
        spent["estimates"] += 1
        return rho, rhs

    monkeypatch.setattr(rkc, "trial", counted_trial)
    monkeypatch.setattr(rkc, "spectral_radius", counted_rho)
    cfg = load_config(overrides=[*BASE, "run.output_interval=0.07", "run.snapshot_interval=0.3"])
    result = run(cfg, tmp_path / "r", progress=False)
    s = result.summary
    assert s["integrator"] == "rkc" and s["steps_rejected"] > 0
    assert s["rhs_evaluations"] == 1 + spent["trial"] + spent["rho"]
    assert 1 + s["steps"] // rkc.RHO_EVERY <= spent["estimates"] <= s["steps"]
    assert 2 * spent["estimates"] <= spent["rho"] <= 12 * spent["estimates"]
    _, book = checkpoints.load_checkpoint(tmp_path / "r" / "checkpoint.npz")
    work = book["work"]                         # the estimate travels with the checkpoint
    stiffness = 40.0                            # FAKESIM_STIFFNESS's default
    assert work["rho"] == pytest.approx(rkc.RHO_SAFETY * stiffness, rel=0.03)
    assert 0 <= work["rho_step"] <= s["steps"]


def test_rkc_resume_after_a_kill_is_bit_identical(tmp_path, fake, monkeypatch):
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


def test_rkc_is_a_config_choice():
    assert load_config(overrides=["run.integrator=rkc"]).run.integrator == "rkc"
    integrator = make_integrator(load_config(overrides=["run.integrator=rkc"]).run)
    assert isinstance(integrator, rkc.Rkc) and integrator.controller.order == 2
    assert integrator.name == "rkc"
    adaptive_one = make_integrator(load_config(overrides=["run.integrator=adaptive"]).run)
    assert isinstance(adaptive_one, adaptive.Adaptive) and adaptive_one.controller.order == 2

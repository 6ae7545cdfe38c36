"""Slow refinement studies (``pytest -m slow``), beyond the default suite.

- a capsule in simple shear at Ca_shear = 0.02 on levels 2, 3, 4: the Taylor
  deformation approaches the small-deformation theory monotonically and the
  volume drift falls with refinement. Measured at t = 1 shear time, when D12 is
  steady: without bending the membrane then starts to wrinkle where it is
  compressed (D12 drifts up from t = 1.1 at level 4, the same at dt = 1e-3 and
  5e-4, so not a time-step instability; docs/model.md section 7).
"""

import pytest

from capswim.config import config_from_dict
from capswim.stepper import make_problem

pytestmark = pytest.mark.slow


def shear_run(level, Ca, dt, t_end):
    cfg = config_from_dict({
        "capsule": {"radius": 1.0, "mesh_level": level, "Ca": Ca, "bending": 0.0},
        "squirmer": {"enabled": False}, "flow": {"kind": "shear", "shear_rate": 1.0},
        "run": {"dt": dt, "t_end": t_end, "output_interval": 0.1}})
    problem = make_problem(cfg)
    state = problem.initial_state()
    r = problem.rates(state)
    while state.t < t_end - 1e-12:
        state, r = problem.step(state, r)
    return problem.observe(state, r)


def test_taylor_deformation_converges_towards_small_deformation_theory():
    Ca = 0.02
    rows = {L: shear_run(L, Ca, dt, 1.0) for L, dt in ((2, 0.004), (3, 0.002), (4, 0.001))}
    ratio = {L: r["D12"] / (25 / 12 * Ca) for L, r in rows.items()}
    # finite Ca lowers D12 slightly below the linear theory; refinement approaches it
    assert 0.95 < ratio[2] < ratio[3] < ratio[4] < 1.01, ratio
    drift = {L: abs(r["volume_change"]) for L, r in rows.items()}
    assert drift[4] < drift[3] < drift[2], drift
    for r in rows.values():
        assert 40.0 < r["inclination_deg"] < 46.0

"""Mixed precision in the coupled problem (``numerics.precision``, docs/performance.md).

The far-field sums run in float32 with float64 accumulation; everything else
stays float64, so the velocities of a contact state change at float32
rounding (well below 1e-5 relative) and the state itself stays float64.
"""

import numpy as np
import pytest

from capswim.config import config_from_dict
from capswim.stepper import make_problem


def contact(precision, **squirmer):
    return config_from_dict({
        "capsule": {"mesh_level": 3, "Ca": 0.15},
        "squirmer": {"mesh_level": 2, "position": [0.0, 2.85, 0.0], "orientation": [1.0, 0.0, 0.0],
                     **squirmer},
        "run": {"dt": 5e-3, "t_end": 1.0}, "numerics": {"precision": precision}})


@pytest.fixture(scope="module")
def pair():
    out = {}
    for p in ("float64", "mixed"):
        problem = make_problem(contact(p))
        state = problem.initial_state()
        r = problem.rates(state)
        for _ in range(3):                      # a deformed membrane, not the sphere
            state, r = problem.step(state, r)
        out[p] = (problem, state)
    return out


def test_velocities_change_by_float32_rounding_only(pair):
    sim64, _ = pair["float64"]
    sim32, _ = pair["mixed"]
    _, state = pair["float64"]                   # the same state for both
    r64, r32 = sim64.rates(state), sim32.rates(state)
    u64, U64, O64 = r64.capsule_velocity, r64.U, r64.Omega
    u32, U32, O32 = r32.capsule_velocity, r32.U, r32.Omega
    assert r64.min_gap < 0.2                     # in contact: repulsion and near-singular rules
    rel = np.abs(u32 - u64).max() / np.abs(u64).max()
    assert 1e-10 < rel < 1e-5, rel                # really float32 sums, and within 1e-5
    for a, b in ((U32, U64), (O32, O64)):
        assert np.abs(a - b).max() < 1e-5 * np.abs(b).max(), (a, b)


def test_state_stays_float64_and_close(pair):
    _, s64 = pair["float64"]
    _, s32 = pair["mixed"]
    assert s32.capsule_nodes.dtype == np.float64 and s32.squirmer_center.dtype == np.float64
    d = np.abs(s32.capsule_nodes - s64.capsule_nodes).max()
    assert 0 < d < 1e-6, d                        # three steps of 5e-3 at O(1) velocities

"""The measurement scripts of examples/validation: their numerics on known operators, and
bad input as a one-line error with exit status 2."""

from __future__ import annotations

import dataclasses
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from capswim import stepper

HERE = Path(__file__).resolve().parent.parent / "examples" / "validation"


def _script(name: str):
    if str(HERE) not in sys.path:           # the scripts import each other, as when run
        sys.path.insert(0, str(HERE))
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclasses.dataclass
class _Rates:
    capsule_velocity: np.ndarray
    U: np.ndarray


class _Linear:
    """A right-hand side linear in the state: node velocities ``x @ B.T`` plus a pull to
    the squirmer, ``U = A (x_g - c)``; the exact Jacobians are known."""

    def __init__(self, rng, n):
        self.A = rng.normal(size=(3, 3))
        self.B = -np.diag([3.0, 5.0, 7.0]) + 0.1 * rng.normal(size=(3, 3))
        self.c = rng.normal(size=3)
        self.x0 = rng.normal(size=(n, 3))

    def rates(self, s):
        u = s.capsule_nodes @ self.B.T + 0.5 * (s.squirmer_center - self.c)
        return _Rates(u, self.A @ (s.squirmer_center - self.c))


def _state(model):
    return stepper.State(t=0.0, step=0, capsule_nodes=model.x0.copy(), w_max=None,
                         squirmer_center=np.zeros(3), squirmer_rotation=np.eye(3))


def test_stiffness_blocks_are_the_exact_jacobians_of_a_linear_field():
    stiffness = _script("stiffness")
    model = _Linear(np.random.default_rng(7), 20)
    state = _state(model)
    np.testing.assert_allclose(stiffness.block(model, state, None), model.A, rtol=1e-8,
                               atol=1e-8)
    np.testing.assert_allclose(stiffness.block(model, state, 4), model.B, rtol=1e-8, atol=1e-8)


def test_stiffness_power_iteration_finds_the_largest_eigenvalue():
    """The whole Jacobian: block-diagonal B per node, with a coupling to x_g and the 3 x 3
    A on x_g (block-triangular, so its eigenvalues are B's and A's)."""
    stiffness = _script("stiffness")
    model = _Linear(np.random.default_rng(11), 30)
    model.A = -np.diag([1.0, 2.0, 0.5])           # below B's spectrum
    state = _state(model)
    lam, change = stiffness.whole(model, state)
    largest = max(np.abs(np.linalg.eigvals(model.B)))
    assert abs(abs(lam) - largest) < 0.05 * largest
    assert lam.real < 0 and change < 0.05


@pytest.mark.parametrize("script, args", [
    ("stiffness", ["/nonexistent/run", "out.csv"]),
    ("stiffness", ["/nonexistent/run", "out.csv", "many"]),
    ("radius", ["/nonexistent/run", "out.csv"]),
    ("radius", ["/nonexistent/run", "out.csv", "wide"]),
    ("shear_profile", ["/nonexistent/run"]),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, script, args):
    out = subprocess.run([sys.executable, str(HERE / f"{script}.py"), *args], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and script in out.stderr

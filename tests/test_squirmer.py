"""The squirmer solver against the analytic checks of docs/model.md section 10."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from capswim import icosphere
from capswim.mesh import Mesh
from capswim.quadrature import single_layer, single_layer_matrix
from capswim.squirmer import make_squirmer, slip_velocity, squirmer_flow_analytic

B1 = 1.5


def jittered_sphere(level, amplitude=0.15, seed=0):
    """An icosphere whose nodes are moved along the surface (central symmetry broken)."""
    m = icosphere(level)
    rng = np.random.default_rng(seed)
    d = rng.normal(size=m.nodes.shape) * amplitude * m.mean_edge_length
    d -= (d * m.nodes).sum(1)[:, None] * m.nodes
    x = m.nodes + d
    return Mesh(x / np.linalg.norm(x, axis=1, keepdims=True), m.faces)


@pytest.fixture(scope="module", params=[-3.0, 0.0, 3.0], ids=["pusher", "neutral", "puller"])
def squirmers(request):
    beta = request.param
    return beta, make_squirmer(3, 1.0, B1=B1, beta=beta), \
        make_squirmer(B1=B1, beta=beta, mesh=jittered_sphere(3))


def test_free_squirmer_swims_at_2B1_over_3_without_rotating(squirmers):
    beta, ico, jit = squirmers
    R = Rotation.from_euler("zyx", [30, -50, 10], degrees=True).as_matrix()
    for s in (ico, jit):
        sol = s.solve(R)
        e = R[:, 0]
        np.testing.assert_allclose(sol.U, 2 * B1 / 3 * e, rtol=0, atol=1e-2 * 2 * B1 / 3)
        np.testing.assert_allclose(sol.Omega, 0.0, atol=1e-2)
        assert abs(sol.multiplier) < 1e-3


def test_free_squirmer_speed_converges():
    errs = [abs(np.linalg.norm(make_squirmer(L, B1=B1, beta=-3.0).solve(np.eye(3)).U) - 1.0)
            for L in (1, 2, 3)]
    h = [icosphere(L).mean_edge_length for L in (1, 2, 3)]
    slope = np.polyfit(np.log(h), np.log(errs), 1)[0]
    assert 1.5 < slope < 3.0, (slope, errs)


def test_free_squirmer_flow_field(squirmers):
    beta, ico, _ = squirmers
    rng = np.random.default_rng(1)
    R = Rotation.random(random_state=2).as_matrix()
    xg = np.array([0.3, -0.2, 0.5])
    sol = ico.solve(R)
    lab = ico.lab_mesh(xg, R)
    for r in (1.5, 2.0, 4.0):
        d = rng.normal(size=(60, 3))
        x = xg + r * d / np.linalg.norm(d, axis=1, keepdims=True)
        u = single_layer(lab, sol.density, x)
        ua = squirmer_flow_analytic(x, xg, R[:, 0], radius=1.0, B1=B1, B2=beta * B1)
        err = np.linalg.norm(u - ua, axis=1).max() / np.linalg.norm(ua, axis=1).max()
        assert err < 2e-2, (r, err)


def test_flow_field_error_falls_with_refinement():
    x = np.array([[2.0, 0.5, 0.0], [0.0, -1.6, 0.4], [-1.2, 0.9, 1.1]])
    errs = []
    for L in (2, 3):
        s = make_squirmer(L, B1=B1, beta=3.0)
        sol = s.solve(np.eye(3))
        u = single_layer(s.body_mesh, sol.density, x)
        ua = squirmer_flow_analytic(x, np.zeros(3), np.array([1.0, 0, 0]), radius=1.0, B1=B1, B2=4.5)
        errs.append(np.linalg.norm(u - ua, axis=1).max())
    assert errs[1] < 0.5 * errs[0], errs


def test_external_force_and_torque_give_stokes_drag_mobilities():
    s = make_squirmer(3, radius=1.0, B1=B1, beta=0.0)
    R = Rotation.random(random_state=3).as_matrix()
    F = np.array([2.0, -1.0, 0.5])
    T = np.array([-1.0, 3.0, 2.0])
    sol = s.solve(R, force=F, torque=T)
    np.testing.assert_allclose(sol.U, 2 * B1 / 3 * R[:, 0] + F / (6 * np.pi), rtol=0, atol=1e-2)
    np.testing.assert_allclose(sol.Omega, T / (8 * np.pi), rtol=0, atol=2e-3)


def test_balances_hold_for_the_density():
    s = make_squirmer(2, B1=B1, beta=-3.0)
    R = Rotation.random(random_state=4).as_matrix()
    F, T = np.array([0.3, 0.1, -0.2]), np.array([0.5, -0.5, 1.0])
    sol = s.solve(R, force=F, torque=T)
    w = s.weights
    x = s.body_mesh.nodes @ R.T
    np.testing.assert_allclose((w[:, None] * sol.density).sum(0), F, atol=1e-10)
    np.testing.assert_allclose((w[:, None] * np.cross(x, sol.density)).sum(0), T, atol=1e-10)
    n = s.normals @ R.T
    assert abs((w * (n * sol.density).sum(1)).sum()) < 1e-10


def test_background_translation_and_rotation_are_followed():
    s = make_squirmer(2, B1=B1, beta=3.0)
    R = Rotation.random(random_state=5).as_matrix()
    x = s.body_mesh.nodes @ R.T
    V, W = np.array([0.2, -0.4, 0.1]), np.array([0.0, 0.3, -0.6])
    sol = s.solve(R, u_external=V + np.cross(W, x))
    np.testing.assert_allclose(sol.U, V + 2 * B1 / 3 * R[:, 0], atol=2e-2)
    np.testing.assert_allclose(sol.Omega, W, atol=2e-2)


def test_squirmer_matrix_is_rotation_covariant():
    m = jittered_sphere(2)
    R = Rotation.random(random_state=6).as_matrix()
    a = single_layer_matrix(m)
    ar = single_layer_matrix(m.with_nodes(m.nodes @ R.T))
    n = m.n_nodes
    big = np.kron(np.eye(n), R)
    np.testing.assert_allclose(ar, big @ a @ big.T, atol=1e-12 * np.abs(a).max())


def test_solve_rotates_consistently():
    s = make_squirmer(2, B1=B1, beta=-3.0)
    R = Rotation.random(random_state=7).as_matrix()
    Q = Rotation.random(random_state=8).as_matrix()
    x = s.body_mesh.nodes @ R.T
    u_ext = np.column_stack([x[:, 1], np.zeros(len(x)), np.zeros(len(x))])       # a shear
    F, T = np.array([0.3, 0.2, 0.1]), np.array([0.1, -0.2, 0.4])
    a = s.solve(R, u_external=u_ext, force=F, torque=T)
    b = s.solve(Q @ R, u_external=u_ext @ Q.T, force=Q @ F, torque=Q @ T)
    np.testing.assert_allclose(b.U, Q @ a.U, atol=1e-12)
    np.testing.assert_allclose(b.Omega, Q @ a.Omega, atol=1e-12)
    np.testing.assert_allclose(b.density, a.density @ Q.T, atol=1e-11)


def test_slip_is_tangential_with_the_lighthill_blake_profile():
    rng = np.random.default_rng(9)
    r = rng.normal(size=(50, 3))
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    e = np.array([0.0, 0.0, 1.0])
    u = slip_velocity(r, e, B1=1.5, B2=-4.5)
    np.testing.assert_allclose((u * r).sum(1), 0.0, atol=1e-14)
    psi = np.arccos(r @ e)
    mag = np.abs(1.5 * np.sin(psi) - 4.5 * np.sin(psi) * np.cos(psi))
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), mag, atol=1e-13)


@pytest.mark.parametrize("kw,match", [
    (dict(radius=-1.0), "radius"), (dict(B1=0.0), "B1"), (dict(beta=np.nan), "beta"),
    (dict(mu=-2.0), "mu"), (dict(level=-1), "level"),
])
def test_bad_input(kw, match):
    with pytest.raises(ValueError, match=match):
        make_squirmer(**{"level": 1, **kw})

"""The single-layer operator against the analytic checks of docs/model.md section 10.

Translating sphere: a uniform density f on a sphere of radius a induces the
uniform velocity 2 a f / (3 mu) on and inside it and the Stokes solution
outside; rotating sphere: f = 3 mu (Omega x n) induces Omega x x on it.
"""

import numpy as np
import pytest

from capswim import icosphere
from capswim.kernels import stokeslet_sum
from capswim.quadrature import QuadratureSettings, corner_shares, single_layer, single_layer_matrix

MU = 1.3


def translating_error(level, radius=1.0, settings=QuadratureSettings()):
    m = icosphere(level, radius)
    f = np.tile([0.4, -1.0, 0.7], (m.n_nodes, 1))
    u = single_layer(m, f, mu=MU, settings=settings)
    exact = 2 * radius * f[0] / (3 * MU)
    return m.mean_edge_length, np.linalg.norm(u - exact, axis=1).max() / np.linalg.norm(exact)


def rotating_error(level, radius=1.0):
    m = icosphere(level, radius)
    omega = np.array([0.3, -0.5, 0.8])
    n = m.nodes / radius
    u = single_layer(m, 3 * MU * np.cross(omega, n), mu=MU)
    exact = np.cross(omega, m.nodes)
    return m.mean_edge_length, np.linalg.norm(u - exact, axis=1).max() / (np.linalg.norm(omega) * radius)


def stokes_outside(x, U, a):
    """Velocity outside a sphere of radius a translating with U (centre at origin)."""
    r = np.linalg.norm(x, axis=1)[:, None]
    n = x / r
    un = (n @ U)[:, None]
    return 0.75 * a / r * (U + un * n) + 0.25 * a**3 / r**3 * (U - 3 * un * n)


def test_translating_sphere_level3_within_1_percent_and_level5_within_02_percent():
    assert translating_error(3)[1] < 1e-2
    assert translating_error(3, radius=4.0)[1] < 1e-2
    assert translating_error(5)[1] < 2e-3


def test_rotating_sphere_level3_and_level5():
    assert rotating_error(3)[1] < 1e-2
    assert rotating_error(5)[1] < 2e-3


def test_on_surface_error_falls_with_refinement_at_a_fitted_rate():
    levels = [2, 3, 4]
    for fn in (translating_error, rotating_error):
        h, e = np.array([fn(L) for L in levels]).T
        slope = np.polyfit(np.log(h), np.log(e), 1)[0]
        assert 1.2 < slope < 3.0, (fn.__name__, slope, e)


def test_quadrature_beyond_the_one_ring_matters():
    # the near-field 7-point rule must beat the bare nodal rule outside the one-ring
    bare = translating_error(4, settings=QuadratureSettings(near_field_radius=0.0))[1]
    full = translating_error(4)[1]
    assert full < 0.6 * bare, (full, bare)


def volume_flux_error(level, near_field_radius=2.0):
    """The discrete volume rate ``sum_i g_i . u_i`` of the single layer of a smooth density on
    an ellipsoid (zero for the exact operator: the Stokeslet is divergence-free), relative to
    ``sum_i |g_i| . |u_i|`` (``g_i`` the exact gradient of the mesh's volume)."""
    from capswim.mesh import volume_gradient

    base = icosphere(level, 4.0)
    mesh = base.with_nodes(base.nodes * [1.2, 0.9, 1.0])
    x = base.nodes / 4.0
    monomials = np.stack([np.ones(len(x)), x[:, 0], x[:, 1], x[:, 2], x[:, 0] ** 2, x[:, 1] ** 2,
                          x[:, 0] * x[:, 1], x[:, 1] * x[:, 2], x[:, 0] * x[:, 2] ** 2], axis=1)
    f = monomials @ np.random.default_rng(0).standard_normal((3, monomials.shape[1])).T
    u = single_layer(mesh, f, mu=MU, weights="mixed",
                     settings=QuadratureSettings(near_field_radius=near_field_radius))
    g = volume_gradient(mesh.nodes, mesh.faces)
    return np.einsum("nd,nd->", g, u) / np.einsum("nd,nd->", np.abs(g), np.abs(u))


def test_volume_flux_of_the_single_layer_is_a_first_order_error():
    """docs/model.md sections 7.5 and 10.1: the flux through the closed surface, hence a
    capsule's volume drift, is the point-force rule's error beyond the near field, O(h / c)
    for a near field of c mean edges: first order in h, falling as c grows."""
    e = np.array([volume_flux_error(L) for L in (2, 3, 4)])
    h = np.array([icosphere(L, 4.0).mean_edge_length for L in (2, 3, 4)])
    slope = np.polyfit(np.log(h), np.log(np.abs(e)), 1)[0]
    assert 0.85 < slope < 1.2, (slope, e)
    assert 2.4e-4 < abs(e[-1]) < 3.8e-4, e    # level 4: 3.0e-4 (4.6e-4 with bare point forces)
    wider = volume_flux_error(4, near_field_radius=4.0)
    assert 0.35 < wider / e[-1] < 0.65, (wider, e[-1])    # 1.4e-4, 0.47 of it: about 1 / c


def normal_load_fluxes(level, n_nodes=8):
    """The discrete volume rate per unit force of outward normal loads on a sphere of radius
    4, zero for the exact operator: a unit force on one node (a contact's concentrated
    repulsion), averaged over ``n_nodes`` seeded nodes of valence 6, and a uniform pressure of
    total force 1 (an inflated membrane's tension). Returns ``(node_mean, uniform)``."""
    from capswim.mesh import volume_gradient

    mesh = icosphere(level, 4.0)
    g = volume_gradient(mesh.nodes, mesh.faces)
    normal = mesh.nodes / 4.0
    valence6 = np.flatnonzero(np.bincount(mesh.faces.ravel()) == 6)
    chosen = np.random.default_rng(1).choice(valence6, n_nodes, replace=False)

    def flux(f):
        return float(np.einsum("nd,nd->", g, single_layer(mesh, f, mu=1.0, weights="mixed")))

    node = []
    for j in chosen:
        f = np.zeros_like(mesh.nodes)
        f[j] = normal[j] / mesh.mixed_areas[j]
        node.append(flux(f))
    return float(np.mean(node)), flux(normal / mesh.mixed_areas.sum())


def test_a_concentrated_and_a_uniform_load_drift_the_volume_alike_at_first_order():
    """docs/model.md section 7.5: a head-on stall inflates the capsule until the spurious
    flux of its tension balances that of the contact force; both are first order in h, in a
    ratio that does not change with h, so the inflation it reaches does not fall with the
    mesh (only the time to reach it grows)."""
    levels = (2, 3, 4)
    node, uniform = np.array([normal_load_fluxes(L) for L in levels]).T
    h = np.array([icosphere(L, 4.0).mean_edge_length for L in levels])
    slopes = [np.polyfit(np.log(h), np.log(flux), 1)[0] for flux in (node, uniform)]
    assert np.all(node > 0) and np.all(uniform > 0), (node, uniform)
    assert 1.1 < slopes[0] < 1.5 and 0.9 < slopes[1] < 1.2, slopes   # 1.30, 1.04
    assert 2.2e-3 < uniform[-1] < 2.8e-3, uniform          # 2.51e-3 per unit force at level 4
    ratio = node / uniform            # 1.43, 1.16, 0.99 (1.02 at level 5: the slopes meet)
    assert 1.25 < ratio[0] < 1.6 and 0.85 < ratio[-1] < 1.15, ratio


@pytest.mark.parametrize("level,tol", [(2, 3e-2), (3, 1e-2)])
def test_off_surface_translating_sphere_inside_and_outside(level, tol):
    m = icosphere(level)
    h = m.mean_edge_length
    rng = np.random.default_rng(4)
    d = rng.normal(size=(150, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    f = np.tile([1.0, 0.5, -0.2], (m.n_nodes, 1))
    U = 2 * f[0] / (3 * MU)
    for dist in (2.0, 0.5, 0.1):
        xin, xout = d * (1 - dist * h), d * (1 + dist * h)
        ein = np.linalg.norm(single_layer(m, f, xin, mu=MU) - U, axis=1).max() / np.linalg.norm(U)
        eout = np.linalg.norm(single_layer(m, f, xout, mu=MU) - stokes_outside(xout, U, 1.0),
                              axis=1).max() / np.linalg.norm(U)
        assert ein < tol and eout < tol, (dist, ein, eout)


def test_off_surface_error_falls_with_refinement_close_to_the_surface():
    errs, hs = [], []
    rng = np.random.default_rng(5)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for level in (2, 3, 4):
        m = icosphere(level)
        h = m.mean_edge_length
        f = np.tile([0.0, 0.0, 1.0], (m.n_nodes, 1))
        x = d * (1 + 0.1 * h)
        u = single_layer(m, f, x)
        U = np.array([0, 0, 2 / 3])
        errs.append(np.linalg.norm(u - stokes_outside(x, U, 1.0), axis=1).max() / (2 / 3))
        hs.append(h)
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.2 < slope < 3.0, (slope, errs)


def test_near_singular_beats_point_forces_close_to_the_surface():
    m = icosphere(3)
    h = m.mean_edge_length
    x = np.array([[0.0, 0.0, 1.0 + 0.05 * h], [0.3, 0.4, 0.0]])
    x[1] *= (1 - 0.05 * h) / np.linalg.norm(x[1])
    f = np.tile([1.0, 0.0, 0.0], (m.n_nodes, 1))
    u = single_layer(m, f, x)
    bare = stokeslet_sum(m.nodes, f * m.barycentric_areas[:, None], x)
    exact = np.vstack([stokes_outside(x[:1], np.array([2 / 3, 0, 0]), 1.0), [[2 / 3, 0, 0]]])
    err = np.linalg.norm(u - exact, axis=1) / (2 / 3)
    err_bare = np.linalg.norm(bare - exact, axis=1) / (2 / 3)
    assert np.all(err < 1e-2) and np.all(err_bare > 5 * err), (err, err_bare)


def test_matrix_equals_operator():
    m = icosphere(2)
    rng = np.random.default_rng(6)
    f = rng.normal(size=(m.n_nodes, 3))
    for weights in ("barycentric", "mixed"):
        a = single_layer_matrix(m, mu=MU, weights=weights)
        u = single_layer(m, f, mu=MU, weights=weights)
        np.testing.assert_allclose(a @ f.ravel(), u.ravel(), rtol=0, atol=1e-12 * np.abs(u).max())


def test_mixed_weights_make_point_forces_the_nodal_forces():
    # with mixed weights the far field of density F/A_mixed is the Stokeslet sum of F itself
    m = icosphere(3)
    F = np.random.default_rng(7).normal(size=(m.n_nodes, 3))
    f = F / m.mixed_areas[:, None]
    far_targets = np.array([[10.0, 0.0, 0.0], [0.0, -30.0, 5.0]])
    u = single_layer(m, f, far_targets, weights="mixed")
    np.testing.assert_allclose(u, stokeslet_sum(m.nodes, F, far_targets), rtol=1e-12)
    np.testing.assert_allclose(corner_shares(m, "mixed").sum(1), m.face_areas, rtol=1e-12)


def test_rotation_covariance():
    from scipy.spatial.transform import Rotation
    m = icosphere(2)
    rng = np.random.default_rng(8)
    f = rng.normal(size=(m.n_nodes, 3))
    R = Rotation.random(random_state=9).as_matrix()
    mr = m.with_nodes(m.nodes @ R.T)
    u = single_layer(m, f)
    ur = single_layer(mr, f @ R.T)
    np.testing.assert_allclose(ur, u @ R.T, atol=1e-12)
    x = rng.normal(size=(20, 3)) * 1.2
    np.testing.assert_allclose(single_layer(mr, f @ R.T, x @ R.T), single_layer(m, f, x) @ R.T,
                               atol=1e-12)


def test_one_surface_on_another_by_targets():
    # velocity that a translating unit sphere induces on the nodes of a second sphere
    src = icosphere(3)
    tgt = icosphere(2, radius=0.5, center=(2.0, 0.0, 0.0))
    f = np.tile([1.0, 0, 0], (src.n_nodes, 1))
    u = single_layer(src, f, tgt.nodes)
    exact = stokes_outside(tgt.nodes, np.array([2 / 3, 0, 0]), 1.0)
    assert np.linalg.norm(u - exact, axis=1).max() / (2 / 3) < 5e-3


def test_bad_input_names_the_argument():
    m = icosphere(1)
    with pytest.raises(ValueError, match="density"):
        single_layer(m, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="density"):
        single_layer(m, np.full((m.n_nodes, 3), np.nan))
    with pytest.raises(ValueError, match="targets"):
        single_layer(m, np.zeros((m.n_nodes, 3)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="mu"):
        single_layer(m, np.zeros((m.n_nodes, 3)), mu=0.0)
    with pytest.raises(ValueError, match="weights"):
        single_layer(m, np.zeros((m.n_nodes, 3)), weights="thirds")
    with pytest.raises(ValueError, match="mesh"):
        single_layer(m.nodes, np.zeros((m.n_nodes, 3)))
    with pytest.raises(ValueError, match="singular_points"):
        QuadratureSettings(singular_points=1)


def _polar_reference(p0, p1, p2, f0, f1, f2):
    """int_T J(p0 - y) f(y) dS in polar coordinates about p0, by scipy's adaptive quad."""
    from scipy.integrate import quad
    e1, e2 = p1 - p0, p2 - p0
    n = np.cross(e1, e2)
    area2 = np.linalg.norm(n)
    a = e1 / np.linalg.norm(e1)
    b = np.cross(n / area2, a)
    phimax = np.arctan2(e2 @ b, e2 @ a)
    # barycentric coordinates of y = p0 + rho w(phi): solve [e1 e2] (l1, l2) = rho w
    E = np.stack([e1, e2], axis=1)
    pinv = np.linalg.pinv(E)
    out = np.zeros(3)
    for comp in range(3):
        def inner(phi):
            w = np.cos(phi) * a + np.sin(phi) * b
            l = pinv @ w                      # barycentric rates per unit rho
            rho_max = 1.0 / l.sum()           # where l1 + l2 = 1 (the far edge)
            J = np.eye(3) + np.outer(w, w)    # J(rho w) rho = J(w)
            # f(rho) = f0 + rho (l1 (f1 - f0) + l2 (f2 - f0)); integrate over rho exactly
            g = l[0] * (f1 - f0) + l[1] * (f2 - f0)
            return (J @ (f0 * rho_max + g * rho_max**2 / 2))[comp]
        out[comp] = quad(inner, 0.0, phimax, epsabs=1e-13, epsrel=1e-12)[0]
    return out


def test_duffy_rule_against_an_independent_polar_integral():
    from capswim.quadrature.rules import _gauss_legendre01
    from capswim.quadrature.singular import _duffy
    rng = np.random.default_rng(10)
    gv, gw = _gauss_legendre01(8)
    for _ in range(5):
        p0, p1, p2 = rng.normal(size=(3, 3))
        f0, f1, f2 = rng.normal(size=(3, 3))
        area = 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0))
        if area < 0.2:
            continue
        got = np.array(_duffy(p0, p1, p2, f0, f1, f2, area, gv, gw))
        ref = _polar_reference(p0, p1, p2, f0, f1, f2)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5 * np.abs(ref).max())


def wobbly_sphere(seed=11):
    """A level-3 sphere stretched and perturbed, a random density ``(N, 3)``, and targets
    ``(161, 3)`` from far inside to just off the surface on both sides, and one on a node."""
    rng = np.random.default_rng(seed)
    m = icosphere(3)
    m = m.with_nodes(m.nodes * [1.1, 0.9, 1.0] + 0.01 * rng.normal(size=m.nodes.shape))
    f = rng.normal(size=(m.n_nodes, 3))
    dirs = rng.normal(size=(120, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    x = np.vstack([dirs * rng.uniform(0.6, 1.4, (120, 1)), m.nodes[:20] * (1 + 1e-3),
                   m.nodes[20:40] * (1 - 1e-4), m.nodes[40:41]])
    return m, f, x


@pytest.mark.parametrize("weights", ["barycentric", "mixed"])
@pytest.mark.parametrize("ratio,depth", [(1.0, 8), (3.0, 8), (1.0, 0), (0.5, 3)])
def test_target_correction_equals_its_simple_twin(weights, ratio, depth):
    from capswim.quadrature import near_pairs, target_correction, target_correction_direct
    m, f, x = wobbly_sphere()
    settings = QuadratureSettings(subdivision_ratio=ratio, max_subdivision=depth)
    shares = corner_shares(m, weights)
    pairs = near_pairs(m, x, settings.near_singular_radius * m.mean_edge_length)
    assert len(pairs[1]) > 1000
    a = target_correction(m, f, shares, x, settings, pairs)
    b = target_correction_direct(m, f, shares, x, settings, pairs)
    assert np.all(np.isfinite(a)) and np.abs(b).max() > 0
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())


def test_mixed_precision_single_layer_within_1e5_of_float64():
    m = icosphere(4, 4.0)
    rng = np.random.default_rng(12)
    f = rng.normal(size=(m.n_nodes, 3))
    x = m.nodes[::7] * 0.95
    for targets in (None, x):
        u64 = single_layer(m, f, targets, weights="mixed")
        u32 = single_layer(m, f, targets, weights="mixed", precision="mixed")
        rel = np.abs(u32 - u64).max() / np.abs(u64).max()
        assert 1e-10 < rel < 1e-5, rel

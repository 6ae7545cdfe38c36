"""Helfrich bending by discrete differential geometry (docs/model.md sections 2 and 10).

Curvatures of a sphere, the 8 pi E_b energy, the vanishing bending force on a
sphere with fitted rates, the sign of the force against minus the
finite-difference gradient of the discrete energy, momentum balance and bad
input. Levels 2..4 only: the fast suite.
"""

import numpy as np
import pytest

from capswim import icosphere
from capswim.bending import (
    bending_force_density,
    bending_forces,
    cotangent_laplacian,
    gaussian_curvature,
    helfrich_energy,
    mean_curvature,
)

E_B = 0.01 / 0.15         # E_b / (G_s a_s^2) = 0.01 at Ca = 0.15 (G_s = 1/Ca)
COT = dict(scheme="cotangent")    # this file's first part tests the cotangent scheme
LEVELS = (2, 3, 4)


def slope(h, err):
    """Log-log slope of ``err`` against ``h``."""
    return np.polyfit(np.log(h), np.log(err), 1)[0]


def bumped_sphere(level, *, eps, shape, radius=1.0):
    """Sphere with ``r = R (1 + eps y(x))``: ``y`` one of "Y20", "Y30" or a seeded off-axis bump."""
    mesh = icosphere(level, radius=radius)
    u = mesh.nodes / radius
    c = u[:, 2]
    if shape == "Y20":
        y = 0.5 * (3 * c**2 - 1)
    elif shape == "Y30":
        y = 0.5 * (5 * c**3 - 3 * c)
    else:
        d = np.random.default_rng(11).standard_normal(3)
        d /= np.linalg.norm(d)
        y = np.exp(-np.sum((u - d) ** 2, axis=1) / 0.5)
    return mesh.with_nodes(mesh.nodes * (1 + eps * y)[:, None])


# ---------------------------------------------------------------------------
# curvatures and energy of a sphere
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("radius", [1.0, 4.0])
def test_sphere_curvatures_converge_at_second_order(radius):
    h, err_h, err_k = [], [], []
    for level in LEVELS:
        mesh = icosphere(level, radius=radius)
        H, K = mean_curvature(mesh), gaussian_curvature(mesh)
        assert np.all(H < 0), "H = -1/R with outward normals"
        h.append(mesh.mean_edge_length)
        err_h.append(np.abs(H * radius + 1).max())
        err_k.append(np.abs(K * radius**2 - 1).max())
        # Gauss-Bonnet holds exactly for the angle deficit
        np.testing.assert_allclose(np.sum(K * mesh.mixed_areas), 4 * np.pi, rtol=1e-12)
    # measured: max |H R + 1| = 1.1e-4, 2.9e-5, 7.2e-6; max |K R^2 - 1| = 2.0e-2, 5.5e-3, 1.4e-3
    assert 1.9 < slope(h, err_h) < 2.1, slope(h, err_h)
    assert 1.8 < slope(h, err_k) < 2.1, slope(h, err_k)
    assert 5e-6 < err_h[-1] < 1e-5


@pytest.mark.parametrize("radius", [1.0, 4.0])
def test_helfrich_energy_of_a_sphere_is_8_pi_e_b(radius):
    h, err = [], []
    for level in LEVELS:
        mesh = icosphere(level, radius=radius)
        energy = helfrich_energy(mesh, bending_modulus=E_B, **COT)
        h.append(mesh.mean_edge_length)
        err.append(abs(energy / (8 * np.pi * E_B) - 1))
    # measured: 1.87e-2, 4.75e-3, 1.19e-3 for every radius (scale invariance)
    assert 1.9 < slope(h, err) < 2.1, slope(h, err)
    assert 1.0e-3 < err[-1] < 1.5e-3, err


def test_helfrich_energy_is_scale_invariant_and_linear_in_modulus():
    small, big = icosphere(3, radius=1.0), icosphere(3, radius=4.0)
    e1 = helfrich_energy(small, bending_modulus=1.0, **COT)
    np.testing.assert_allclose(helfrich_energy(big, bending_modulus=1.0, **COT), e1, rtol=1e-12)
    np.testing.assert_allclose(helfrich_energy(small, bending_modulus=3.5, **COT), 3.5 * e1, rtol=1e-14)
    assert helfrich_energy(small, bending_modulus=0.0, **COT) == 0.0


# ---------------------------------------------------------------------------
# the force vanishes on a sphere
# ---------------------------------------------------------------------------

def test_bending_force_vanishes_on_a_sphere_with_refinement():
    """``max |q_b| R^3 / E_b`` = 8.8e-2, 2.6e-2, 1.2e-2 and RMS 7.7e-2, 2.0e-2, 5.9e-3 (L = 2..4).

    Beyond level 4 the maximum levels off (8.2e-3 at L = 5, 7.3e-3 at L = 6,
    along the seams of the projected icosahedron): the cotangent Laplacian of
    the pointwise H is not consistent on this mesh. The RMS keeps falling.
    """
    radius = 4.0
    h, err_max, err_rms = [], [], []
    for level in LEVELS:
        mesh = icosphere(level, radius=radius)
        q = np.linalg.norm(bending_force_density(mesh, bending_modulus=E_B, **COT), axis=1)
        q *= radius**3 / E_B
        h.append(mesh.mean_edge_length)
        err_max.append(q.max())
        err_rms.append(np.sqrt(np.mean(q**2)))
    assert 1.3 < slope(h, err_max) < 1.6, slope(h, err_max)
    assert 1.7 < slope(h, err_rms) < 2.0, slope(h, err_rms)
    assert 0.01 < err_max[-1] < 0.014, err_max


def test_force_density_scales_as_modulus_over_radius_cubed():
    q1 = bending_force_density(icosphere(3, radius=1.0), bending_modulus=1.0, **COT)
    q4 = bending_force_density(icosphere(3, radius=4.0), bending_modulus=2.0, **COT)
    np.testing.assert_allclose(q4 * 64 / 2.0, q1, rtol=0, atol=1e-10 * np.abs(q1).max())


def test_nodal_forces_are_density_times_mixed_areas():
    mesh = bumped_sphere(3, eps=0.1, shape="bump")
    q = bending_force_density(mesh, bending_modulus=E_B, **COT)
    np.testing.assert_allclose(bending_forces(mesh, bending_modulus=E_B, **COT),
                               q * mesh.mixed_areas[:, None], rtol=1e-15)
    # the force is along the outward vertex normal
    n = mesh.vertex_normals
    tangential = q - np.einsum("nd,nd->n", q, n)[:, None] * n
    assert np.abs(tangential).max() < 1e-14 * np.abs(q).max()


# ---------------------------------------------------------------------------
# sign: the force points down the gradient of the discrete energy
# ---------------------------------------------------------------------------

def minus_fd_gradient(mesh, bending_modulus):
    """Central finite differences of ``-helfrich_energy`` at every coordinate, ``(N, 3)``."""
    step = 1e-6 * mesh.mean_edge_length
    out = np.zeros_like(mesh.nodes)
    for i in range(mesh.n_nodes):
        for c in range(3):
            xp, xm = mesh.nodes.copy(), mesh.nodes.copy()
            xp[i, c] += step
            xm[i, c] -= step
            out[i, c] = -(helfrich_energy(mesh.with_nodes(xp), bending_modulus=bending_modulus, **COT)
                          - helfrich_energy(mesh.with_nodes(xm), bending_modulus=bending_modulus, **COT)
                          ) / (2 * step)
    return out


@pytest.mark.parametrize("shape, min_corr", [("Y20", 0.975), ("Y30", 0.99), ("bump", 0.98)])
def test_force_points_down_the_energy_gradient(shape, min_corr):
    """Measured at level 2, eps = 0.1: correlation 0.983 / 0.996 / 0.990, projection 1.12 / 1.09 / 1.11."""
    mesh = bumped_sphere(2, eps=0.1, shape=shape)
    forces = bending_forces(mesh, bending_modulus=E_B, **COT).ravel()
    reference = minus_fd_gradient(mesh, E_B).ravel()
    corr = forces @ reference / (np.linalg.norm(forces) * np.linalg.norm(reference))
    projection = forces @ reference / (reference @ reference)
    assert corr > min_corr, corr
    assert 0.9 < projection < 1.25, projection


def test_force_restores_an_outward_bump():
    """Linear theory: q_b . n = -E_b l(l+1)(l(l+1)-2) eps Y_l / R^4; for l = 3 it is inward where Y > 0."""
    eps = 0.01
    mesh = bumped_sphere(3, eps=eps, shape="Y30")
    qn = np.einsum("nd,nd->n", bending_force_density(mesh, bending_modulus=E_B, **COT),
                   mesh.vertex_normals)
    c = mesh.nodes[:, 2] / np.linalg.norm(mesh.nodes, axis=1)
    y = 0.5 * (5 * c**3 - 3 * c)
    theory = -E_B * 12 * 10 * eps * y
    # the strongest nodes of the mode: same sign, magnitude within tens of percent
    strong = np.abs(y) > 0.5 * np.abs(y).max()
    assert np.all(np.sign(qn[strong]) == np.sign(theory[strong]))
    ratio = np.median(qn[strong] / theory[strong])
    assert 0.8 < ratio < 1.2, ratio


# ---------------------------------------------------------------------------
# momentum balance (approximate: a different discretisation from the energy)
# ---------------------------------------------------------------------------

def test_net_bending_force_is_small_and_falls_with_refinement():
    """``|sum F| / sum |F|`` on the off-axis bump: 1.9e-3 at level 2, 3.7e-4 at level 3.

    Not zero to rounding: ``q_b n A`` is not the gradient of a translation-
    invariant energy. Tolerance 5e-3 at level 2, and a drop by a factor 3 to 10.
    """
    rel = []
    for level in (2, 3):
        f = bending_forces(bumped_sphere(level, eps=0.1, shape="bump"), bending_modulus=E_B, **COT)
        rel.append(np.linalg.norm(f.sum(axis=0)) / np.linalg.norm(f, axis=1).sum())
    assert rel[0] < 5e-3, rel
    assert 3.0 < rel[0] / rel[1] < 10.0, rel


# ---------------------------------------------------------------------------
# the Laplacian itself
# ---------------------------------------------------------------------------

def test_cotangent_laplacian_of_spherical_harmonics():
    """Unit sphere: L 1 = 0 exactly; L z = -2 z, max error 2.8e-2, 1.5e-2, 7.6e-3 (first order)."""
    h, err = [], []
    for level in LEVELS:
        mesh = icosphere(level)
        np.testing.assert_allclose(cotangent_laplacian(mesh, np.ones(mesh.n_nodes)), 0.0,
                                   atol=1e-12)
        z = mesh.nodes[:, 2]
        h.append(mesh.mean_edge_length)
        err.append(np.abs(cotangent_laplacian(mesh, z) + 2 * z).max())
        lx = cotangent_laplacian(mesh, mesh.nodes)
        np.testing.assert_allclose(lx[:, 2], cotangent_laplacian(mesh, z), rtol=1e-13)
    assert 0.85 < slope(h, err) < 1.1, slope(h, err)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("func", [helfrich_energy, bending_force_density, bending_forces])
@pytest.mark.parametrize("value", [-1.0, np.nan, np.inf, True, "0.1", None])
def test_bad_bending_modulus(func, value):
    with pytest.raises(ValueError, match="bending_modulus"):
        func(icosphere(1), bending_modulus=value)


@pytest.mark.parametrize("func", [mean_curvature, gaussian_curvature])
def test_bad_mesh(func):
    with pytest.raises(ValueError, match="mesh"):
        func(np.zeros((12, 3)))
    with pytest.raises(ValueError, match="mesh"):
        helfrich_energy(np.zeros((12, 3)), bending_modulus=1.0)


def test_bad_laplacian_values():
    mesh = icosphere(1)
    with pytest.raises(ValueError, match="values"):
        cotangent_laplacian(mesh, np.zeros(5))
    with pytest.raises(ValueError, match="values"):
        cotangent_laplacian(mesh, np.full(mesh.n_nodes, np.nan))


def test_fast_bending_kernel_equals_its_numpy_twin():
    from capswim.bending import bending_force_density, bending_force_density_direct
    m = icosphere(3, 2.0)
    x = m.nodes * (1 + 0.05 * np.random.default_rng(11).normal(size=(m.n_nodes, 1)))
    d = m.with_nodes(x)
    a = bending_force_density(d, bending_modulus=0.3, **COT)
    b = bending_force_density_direct(d, bending_modulus=0.3, **COT)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * np.abs(b).max())
    assert np.abs(b).max() > 1e-3                      # a real, non-zero force was compared


# ---------------------------------------------------------------------------
# the Loop-subdivision scheme: exact gradient of a convergent energy
# ---------------------------------------------------------------------------

SUB = dict(scheme="subdivision")


def y_l0(u, l):
    """Orthonormal zonal harmonic ``Y_l0`` at unit vectors ``u (N, 3)``."""
    from scipy.special import eval_legendre
    return np.sqrt((2 * l + 1) / (4 * np.pi)) * eval_legendre(l, u[:, 2])


def normal_response(level, radius, l, scheme):
    """``d(F_k . n_k)/d eps`` at ``eps = 0`` for nodes at ``r = R (1 + eps Y_l0)``, and ``Y_l0``."""
    mesh = icosphere(level, radius=radius)
    u = mesh.nodes / radius
    y = y_l0(u, l)
    eps = 1e-4

    def fn(e):
        f = bending_forces(mesh.with_nodes(mesh.nodes * (1 + e * y)[:, None]),
                           bending_modulus=1.0, scheme=scheme)
        return np.einsum("nd,nd->n", f, u)

    return (fn(eps) - fn(-eps)) / (2 * eps), y, mesh


@pytest.mark.parametrize("radius", [1.0, 4.0])
def test_subdivision_energy_of_a_sphere_is_8_pi_e_b(radius):
    """Measured ``|E / 8 pi E_b - 1|`` = 1.7e-3, 8.3e-4, 4.1e-4 (L = 2..4): first order,
    the limit surface of the projected icosphere is not a sphere (see below)."""
    h, err = [], []
    for level in LEVELS:
        mesh = icosphere(level, radius=radius)
        h.append(mesh.mean_edge_length)
        err.append(abs(helfrich_energy(mesh, bending_modulus=E_B, **SUB) / (8 * np.pi * E_B) - 1))
    assert err[-1] < 0.01, err                               # the target: 1 % at level 4
    assert 3e-4 < err[-1] < 5e-4, err
    assert 0.9 < slope(h, err) < 1.2, slope(h, err)


def test_subdivision_forces_are_minus_the_exact_energy_gradient():
    mesh = bumped_sphere(2, eps=0.1, shape="bump")
    x = mesh.nodes + 0.02 * mesh.mean_edge_length * np.random.default_rng(5).standard_normal(
        mesh.nodes.shape)
    mesh = mesh.with_nodes(x)
    forces = bending_forces(mesh, bending_modulus=E_B, **SUB)
    step = 1e-6 * mesh.mean_edge_length
    grad = np.zeros_like(x)
    for i in range(len(x)):
        for c in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, c] += step
            xm[i, c] -= step
            grad[i, c] = (helfrich_energy(mesh.with_nodes(xp), bending_modulus=E_B, **SUB)
                          - helfrich_energy(mesh.with_nodes(xm), bending_modulus=E_B, **SUB)
                          ) / (2 * step)
    err = np.abs(forces + grad).max() / np.abs(forces).max()
    assert err < 1e-7, err
    # the energy decreases along the forces at the rate -|F|^2
    tau = 1e-4 * mesh.mean_edge_length / np.abs(forces).max()
    e0, e_plus, e_minus = (helfrich_energy(mesh.with_nodes(x + s * tau * forces),
                                           bending_modulus=E_B, **SUB) for s in (0, 1, -1))
    assert e_plus < e0 < e_minus
    np.testing.assert_allclose((e_plus - e_minus) / (-2 * tau * np.sum(forces**2)), 1.0,
                               rtol=1e-6)


@pytest.mark.parametrize("scheme", ["subdivision", "fit"])
def test_net_force_and_torque_vanish_and_forces_rotate(scheme):
    """Subdivision by construction (an energy gradient), fit by its rigid correction."""
    from scipy.spatial.transform import Rotation
    mesh = icosphere(3, radius=4.0)
    rng = np.random.default_rng(12)
    x = mesh.nodes * [1.2, 0.9, 1.05] + 0.1 * mesh.mean_edge_length * rng.standard_normal(
        mesh.nodes.shape)
    f = bending_forces(mesh.with_nodes(x), bending_modulus=E_B, scheme=scheme)
    scale_f = np.abs(f).sum()
    scale_t = (np.linalg.norm(x, axis=1) * np.linalg.norm(f, axis=1)).sum()
    assert np.abs(f.sum(axis=0)).max() < 1e-13 * scale_f
    assert np.abs(np.cross(x, f).sum(axis=0)).max() < 1e-13 * scale_t
    rot = Rotation.random(random_state=13).as_matrix()
    moved = mesh.with_nodes(x @ rot.T + [1.0, 2.0, -3.0])
    np.testing.assert_allclose(bending_forces(moved, bending_modulus=E_B, scheme=scheme), f @ rot.T,
                               rtol=0, atol=1e-10 * np.abs(f).max())
    np.testing.assert_allclose(helfrich_energy(moved, bending_modulus=E_B, scheme=scheme),
                               helfrich_energy(mesh.with_nodes(x), bending_modulus=E_B, scheme=scheme),
                               rtol=1e-12)


def test_subdivision_kernel_equals_its_numpy_twin():
    from capswim.bending import bending_force_density_direct
    m = icosphere(3, 2.0)
    x = m.nodes * (1 + 0.05 * np.random.default_rng(14).normal(size=(m.n_nodes, 1)))
    d = m.with_nodes(x)
    a = bending_force_density(d, bending_modulus=0.3, **SUB)
    b = bending_force_density_direct(d, bending_modulus=0.3, **SUB)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())
    assert np.abs(b).max() > 1e-2
    np.testing.assert_allclose(bending_forces(d, bending_modulus=0.3, **SUB),
                               a * d.mixed_areas[:, None], rtol=1e-14)


@pytest.mark.parametrize("l, errors", [(2, (0.120, 0.0312, 0.0074)), (4, (0.356, 0.106, 0.0271))])
def test_subdivision_linear_response_converges_in_the_weak_sense(l, errors):
    """``sum_k (F_k . n_k) Y(x_k)`` against ``integral q_b . n Y dA = -E_b l(l+1)(l(l+1)-2) eps / R``.

    Measured relative errors (negative: the limit surface is smoother than the
    net) at L = 2, 3, 4 are in ``errors``, the same at R = 1 and R = 4:
    second order.
    """
    lam = l * (l + 1) * (l * (l + 1) - 2)
    h, err = [], []
    for level in LEVELS:
        for radius in (1.0, 4.0):
            resp, y, mesh = normal_response(level, radius, l, "subdivision")
            rel = (resp @ y) / (-lam / radius) - 1
            assert rel < 0
            if radius == 1.0:
                h.append(mesh.mean_edge_length)
                err.append(-rel)
            else:
                np.testing.assert_allclose(-rel, err[-1], rtol=1e-6)   # scale invariance
    np.testing.assert_allclose(err, errors, rtol=0.02)
    assert 1.7 < slope(h, err) < 2.1, slope(h, err)


def test_neither_scheme_is_pointwise_convergent_on_the_projected_icosphere():
    """The known limitation (docs/model.md section 2): nodal errors of the linear
    response grow from level 3 to level 4 for both schemes (measured largest
    error / largest exact value for l = 2: subdivision 1.00 -> 4.4, cotangent
    1.3 -> 5.2). The cause is the mesh: the Loop limit surface of the
    icosphere's nodes has curvature errors of ~6 % that do not fall with
    refinement, because the projected midpoint subdivision places the nodes
    with a spacing that kinks across the edges of every coarser level."""
    lam = 24
    for scheme, bounds3, bounds4 in (("subdivision", (0.8, 1.2), (3.5, 5.5)),
                                     ("cotangent", (1.0, 1.6), (4.0, 6.5))):
        worst = []
        for level in (3, 4):
            resp, y, mesh = normal_response(level, 1.0, 2, scheme)
            err = resp / mesh.mixed_areas + lam * y
            worst.append(np.abs(err).max() / (lam * np.abs(y).max()))
        assert bounds3[0] < worst[0] < bounds3[1], (scheme, worst)
        assert bounds4[0] < worst[1] < bounds4[1], (scheme, worst)


def test_loop_limit_surface_of_the_icosphere_has_non_vanishing_curvature_errors():
    from capswim.bending import _surface_derivatives
    from capswim.subdivision import loop_stencil
    worst = []
    for level in (3, 4):
        mesh = icosphere(level)
        st = loop_stencil(mesh.topology, order=3)
        a1, a2, a11, a12, a22 = np.moveaxis(_surface_derivatives(st, mesh.nodes), -2, 0)
        m = np.cross(a1, a2)
        J = np.linalg.norm(m, axis=-1)
        g11, g12, g22 = (np.einsum("...d,...d->...", p, q) for p, q in
                         ((a1, a1), (a1, a2), (a2, a2)))
        p = g22[..., None] * a11 - 2 * g12[..., None] * a12 + g11[..., None] * a22
        two_h = np.einsum("...d,...d->...", m, p) / J**3
        regular = st.table == 0
        worst.append(np.abs(two_h[regular] / 2 + 1).max())
    # measured 0.058 and 0.057: H = -1/R is not approached
    assert 0.05 < worst[0] < 0.065 and 0.05 < worst[1] < 0.065, worst


@pytest.mark.parametrize("func", [helfrich_energy, bending_force_density, bending_forces])
def test_bad_scheme(func):
    with pytest.raises(ValueError, match="scheme"):
        func(icosphere(1), bending_modulus=1.0, scheme="loop")


def _bench_layouts():
    """``benchmarks/bench_layouts.py`` as a module (the node layouts of docs/model.md section 11.1)."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_layouts.py"
    spec = importlib.util.spec_from_file_location("bench_layouts", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["subdivision", "cotangent"])
def test_smooth_layout_converges_pointwise_only_away_from_the_five_valent_nodes(scheme):
    """docs/model.md section 11.1: on the umbrella-relaxed icosphere (same topology,
    nodes moved on the sphere) the linear response (l = 2) converges pointwise at
    second order farther than 0.3 rad from the twelve five-valent nodes, while the
    largest error, next to those nodes, grows like h^-2.4 for both schemes.
    Measured (subdivision; cotangent) at L = 3, 4, 5: largest far error 0.071, 0.019,
    0.0051; 0.013, 0.0036, 0.0011. Largest error 3.7, 19, 101; 1.1, 5.5, 29."""
    bench = _bench_layouts()
    h, far_err, all_err = [], [], []
    for level in (3, 4, 5):
        mesh, res = bench.make_layout("umbrella", level)
        assert res < 1e-10, res                                   # relaxed to equilibrium
        assert mesh.topology.euler_characteristic == 2
        np.testing.assert_allclose(np.linalg.norm(mesh.nodes, axis=1), 1.0, rtol=1e-14)
        err = np.abs(bench.response_errors(mesh, 2, 1.0, scheme))
        far = bench.far_mask(mesh)
        h.append(mesh.mean_edge_length)
        far_err.append(err[far].max())
        all_err.append(err.max())
        assert not far[np.argmax(err)], "the largest error sits next to a five-valent node"
    assert 1.7 < slope(h, far_err) < 2.2, far_err
    assert far_err[-1] < 0.01, far_err
    assert -2.6 < slope(h, all_err) < -2.1, all_err
    # the projected midpoint icosphere converges nowhere, not even far from those nodes
    midpoint = [np.abs(bench.response_errors(icosphere(level), 2, 1.0, scheme))[
        bench.far_mask(icosphere(level))].max() for level in (3, 4)]
    assert midpoint[1] > 2.5 * midpoint[0], midpoint

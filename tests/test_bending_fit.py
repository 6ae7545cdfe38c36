"""Bending by local surface fits, ``scheme="fit"`` (docs/model.md sections 2.5 and 10.4).

The linear response of a perturbed sphere converges pointwise (the test a
bending discretisation must pass), the energy of a sphere is ``8 pi E_b``,
momentum balance holds to rounding and the forces rotate with the mesh
(``test_bending.py``, with the subdivision scheme), the Numba kernel equals
its NumPy twin, no mode grows, and a folded two-ring is reported.
"""

import numpy as np
import pytest

from capswim import icosphere
from capswim.bending import (bending_force_density, bending_force_density_direct,
                             bending_forces, helfrich_energy)
from capswim.bending_fit import MIN_NEIGHBOURS, fit_curvatures, ring_weights, two_ring
from test_bending import normal_response, y_l0

FIT = dict(scheme="fit")
E_B = 0.01 / 0.15


def slope(h, err):
    return np.polyfit(np.log(h), np.log(err), 1)[0]


def response_error(level, radius, l, scheme="fit"):
    """Nodal error of the normal linear response over the exact response's largest value.

    Nodes at ``r = R (1 + eps Y_l0)``, central difference in ``eps``
    (``test_bending.normal_response``); exact
    ``q_b . n = -E_b l(l+1)(l(l+1)-2) eps Y_l0 / R^3`` (docs/model.md 2.5).
    """
    resp, y, mesh = normal_response(level, radius, l, scheme)
    exact = -l * (l + 1) * (l * (l + 1) - 2) * y / radius**3
    err = (resp / mesh.mixed_areas - exact) / np.abs(exact).max()
    return float(np.sqrt(np.mean(err**2))), float(np.abs(err).max()), mesh.mean_edge_length


#: Measured RMS / largest nodal errors at level 5 (R = 1 and R = 4 alike),
#: and the orders fitted over levels 3-6 (RMS, largest).
LEVEL5 = {2: (6.9e-4, 3.63e-3), 3: (4.0e-4, 1.76e-3), 4: (6.3e-4, 1.94e-3), 6: (1.35e-3, 4.97e-3)}
ORDERS = {2: (1.56, 1.06), 3: (1.83, 1.34), 4: (1.98, 1.95), 6: (1.97, 1.95)}


@pytest.mark.parametrize("l", [2, 3, 4, 6])
@pytest.mark.parametrize("radius", [1.0, 4.0])
def test_linear_response_converges_pointwise(l, radius):
    """Issue targets: at level 5 RMS <= 3 % and largest <= 10 % of the exact
    response's largest value, both falling over levels 3-6 with a fitted
    order >= 1. Measured: second order except the largest error for l = 2,
    which is small (0.36 % at level 5) and falls at first order from level 4
    on (the O(h) error of the fits on unsymmetric two-rings), and l = 3's
    (order 1.3)."""
    rms, big, h = np.array([response_error(level, radius, l) for level in (3, 4, 5, 6)]).T
    assert rms[2] <= 0.03 and big[2] <= 0.10, (rms, big)
    np.testing.assert_allclose([rms[2], big[2]], LEVEL5[l], rtol=0.05)
    assert np.all(np.diff(rms) < 0) and np.all(np.diff(big) < 0), (rms, big)
    orders = slope(h, rms), slope(h, big)
    assert min(orders) >= 1.0, orders
    np.testing.assert_allclose(orders, ORDERS[l], atol=0.1)


def test_energy_of_a_sphere_is_8_pi_e_b_and_curvatures_converge():
    """Measured ``E / 8 pi E_b - 1`` = -1.23e-3 at level 4 (any radius); H and K of the fits."""
    for radius in (1.0, 4.0):
        mesh = icosphere(4, radius=radius)
        rel = helfrich_energy(mesh, bending_modulus=E_B, **FIT) / (8 * np.pi * E_B) - 1
        assert -1.4e-3 < rel < -1.1e-3, rel
    h, err = [], []
    for level in (2, 3, 4):
        mesh = icosphere(level, radius=2.0)
        H, K, n = fit_curvatures(mesh)
        h.append(mesh.mean_edge_length)
        err.append(max(np.abs(H * 2.0 + 1).max(), np.abs(K * 4.0 - 1).max()))
        np.testing.assert_allclose(np.einsum("nd,nd->n", n, mesh.nodes / 2.0), 1.0, atol=1e-3)
    assert err[-1] < 1e-3 and slope(h, err) > 2.5, (err, slope(h, err))


def deformed(level=3, radius=4.0, seed=12):
    mesh = icosphere(level, radius=radius)
    rng = np.random.default_rng(seed)
    x = mesh.nodes * [1.2, 0.9, 1.05] + 0.1 * mesh.mean_edge_length * rng.standard_normal(
        mesh.nodes.shape)
    return mesh.with_nodes(x)


def test_rigid_correction_is_small():
    """The net force and torque removed are discretisation errors: on the
    deformed mesh the correction is a small part of the load (measured 0.32 %
    at level 3, 0.17 % at 4, 0.086 % at 5)."""
    from capswim.bending_fit import raw_fit_forces
    mesh = deformed()
    raw = raw_fit_forces(mesh, bending_modulus=E_B)
    f = bending_forces(mesh, bending_modulus=E_B, **FIT)
    rel = np.linalg.norm(raw - f) / np.linalg.norm(f)
    assert 2e-3 < rel < 5e-3, rel


def linearised_density(mesh, scheme="fit"):
    """``d(F / A)/dx`` at ``mesh``, ``(3N, 3N)``, central differences (``mesh``'s mixed areas)."""
    x0 = mesh.nodes.ravel()
    jac = np.empty((x0.size, x0.size))
    step = 1e-6 * mesh.mean_edge_length
    for k in range(x0.size):
        xp, xm = x0.copy(), x0.copy()
        xp[k] += step
        xm[k] -= step
        fp, fm = (bending_forces(mesh.with_nodes(x.reshape(-1, 3)), bending_modulus=1.0,
                                 scheme=scheme).ravel() for x in (xp, xm))
        jac[:, k] = (fp - fm) / (2 * step)
    return jac / np.repeat(mesh.mixed_areas, 3)[:, None]


def test_no_mode_grows_on_a_sphere_and_the_grid_scale_is_stiff():
    """The linearised bending force of a sphere has no eigenvalue with a positive
    real part beyond the noise of the near-zero (tangential and rigid) modes:
    measured largest real part 1.5e-5 of the spectral radius at level 2. A fit
    of ``H`` with a free constant instead of through the node's value had 57 /
    72 at level 3: grid modes that grow whatever the time step. The spectral
    radius, the stiffness of the stiffest grid mode, is 23.3 (the cotangent
    scheme's: 20.7); with equal weights on both rings it was 5.35, and grid-scale
    kinks then grew in a compressed membrane (docs/model.md section 2.5)."""
    ev = np.linalg.eigvals(linearised_density(icosphere(2, radius=4.0)))
    radius = np.abs(ev).max()
    assert 21.0 < radius < 26.0, radius
    assert ev.real.max() < 1e-3 * radius, (ev.real.max(), radius)
    assert ev.real.min() < -0.99 * radius                                # restoring


def test_kernel_equals_its_numpy_twin():
    mesh = deformed(level=3, radius=2.0, seed=14)
    a = bending_force_density(mesh, bending_modulus=0.3, **FIT)
    b = bending_force_density_direct(mesh, bending_modulus=0.3, **FIT)
    assert np.abs(b).max() > 1e-2
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * np.abs(b).max())
    np.testing.assert_allclose(bending_forces(mesh, bending_modulus=0.3, **FIT),
                               a * mesh.mixed_areas[:, None], rtol=1e-14)


def test_force_restores_a_bump_and_vanishes_on_a_sphere():
    """On a sphere the force is zero up to a discretisation error: measured
    3.0e-3, 4.4e-4, 9.5e-5 of the l = 2 response scale ``24 E_b / R^3`` at
    levels 2-4, order 2.5."""
    h, err = [], []
    for level in (2, 3, 4):
        mesh = icosphere(level, radius=4.0)
        q = bending_force_density(mesh, bending_modulus=1.0, **FIT)
        h.append(mesh.mean_edge_length)
        err.append(np.abs(q).max() / (24 / 4**3))
    assert 7e-5 < err[-1] < 1.2e-4 and 2.2 < slope(h, err) < 2.7, (err, slope(h, err))
    u = mesh.nodes / 4.0
    y = y_l0(u, 2)
    bumped = mesh.with_nodes(mesh.nodes * (1 + 0.01 * y)[:, None])
    qn = np.einsum("nd,nd->n", bending_force_density(bumped, bending_modulus=1.0, **FIT), u)
    assert np.corrcoef(qn, -y)[0, 1] > 0.999            # restoring: opposite to the bump


def test_two_ring_sizes_and_a_too_coarse_mesh():
    ptr, _ = two_ring(icosphere(3).topology)
    sizes = np.diff(ptr)
    assert set(np.unique(sizes)) == {15, 17, 18}   # five-valent nodes, their neighbours, the rest
    with pytest.raises(ValueError, match=f"at least {MIN_NEIGHBOURS} nodes"):
        two_ring(icosphere(0).topology)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")   # its normals
def test_a_folded_two_ring_gives_non_finite_forces():
    """All of a node's two-ring on one line: the fit is singular, NaN rows, no exception."""
    mesh = icosphere(2)
    ptr, idx = two_ring(mesh.topology)
    x = mesh.nodes.copy()
    ring = idx[ptr[0]:ptr[1]]
    x[ring] = x[0] + np.linspace(0.1, 0.5, len(ring))[:, None] * [1.0, 0.0, 0.0]
    f = bending_forces(mesh.with_nodes(x), bending_modulus=1.0, **FIT)
    assert not np.isfinite(f).all()


@pytest.mark.parametrize("slope, finite", [(3.0, True), (4.5, False)])
def test_a_chord_steeper_than_the_limit_gives_non_finite_forces(slope, finite):
    """A second-ring node of node 0 lifted along node 0's normal until its
    chord rises at ``slope`` (tan 71.6 and 77.5 deg, about the limit
    ``MAX_CHORD_SLOPE`` = tan 75 deg): node 0's fits hold below it and give a
    NaN row above (nearer nodes see steeper chords to the lifted node and fail
    in both; any NaN row makes the forces non-finite, which stops a run)."""
    from capswim.bending_fit import MAX_CHORD_SLOPE, raw_fit_forces
    assert 3.0 < MAX_CHORD_SLOPE < 4.5
    mesh = icosphere(3, radius=4.0)
    ptr, idx = two_ring(mesh.topology)
    first = mesh.topology.neighbors[mesh.topology.neighbors_ptr[0]:mesh.topology.neighbors_ptr[1]]
    q = np.setdiff1d(idx[ptr[0]:ptr[1]], first)[0]
    n0 = mesh.vertex_normals[0]
    d = mesh.nodes[q] - mesh.nodes[0]
    tangential = np.linalg.norm(d - (d @ n0) * n0)
    x = mesh.nodes.copy()
    x[q] += (slope * tangential - d @ n0) * n0
    raw = raw_fit_forces(mesh.with_nodes(x), bending_modulus=1.0)
    assert np.isfinite(raw[0]).all() == finite
    assert not np.isfinite(bending_forces(mesh.with_nodes(x), bending_modulus=1.0, **FIT)).all()


def test_curvature_ignores_a_kinked_tangential_motion():
    """Nodes of a sphere twisted about z by ``0.3 max(0, z/R - 0.1)``: the
    surface is unchanged but the map from the reference has a derivative jump
    (like the strain jump at a damaged element's edge). The fits see only the
    surface: ``H`` stays at the untwisted error (2.18e-5 of ``1/R`` at level 4,
    measured 2.23e-5) and the force at the sphere's discretisation error
    (9.5e-5, measured 1.04e-4, of ``24 E_b / R^3``). A fit of the positions over
    the reference tangent coordinates errs by 1.05e-2 here
    (``benchmarks/bench_fit_chart.py``)."""
    mesh = icosphere(4, radius=4.0)
    phi = 0.3 * np.maximum(0.0, mesh.nodes[:, 2] / 4.0 - 0.1)
    c, s = np.cos(phi), np.sin(phi)
    x0, y0 = mesh.nodes[:, 0], mesh.nodes[:, 1]
    x = np.column_stack([c * x0 - s * y0, s * x0 + c * y0, mesh.nodes[:, 2]])
    assert np.abs(x - mesh.nodes).max() > 0.1 * mesh.mean_edge_length
    twisted = mesh.with_nodes(x)
    H, _, _ = fit_curvatures(twisted)
    assert 1.5e-5 < np.abs(4.0 * H + 1.0).max() < 3e-5
    q = bending_force_density(twisted, bending_modulus=1.0, **FIT)
    assert 7e-5 < np.abs(q).max() / (24 / 4**3) < 1.3e-4


def _random_shape(level, seed, noise):
    """A unit sphere's nodes moved radially by a seeded random polynomial of degrees 2-4
    in the unit normal (largest change 0.05), plus ``noise`` times that of grid-scale
    random noise."""
    rng = np.random.default_rng(seed)
    mesh = icosphere(level)
    p = mesh.nodes / np.linalg.norm(mesh.nodes, axis=1, keepdims=True)
    f = sum(rng.normal() * p[:, 0] ** a * p[:, 1] ** b * p[:, 2] ** c
            for a in range(5) for b in range(5) for c in range(5) if 2 <= a + b + c <= 4)
    f = 0.05 * f / np.abs(f).max()
    f += noise * 0.05 * rng.normal(size=mesh.n_nodes)
    return mesh.with_nodes(mesh.nodes * (1.0 + f)[:, None])


@pytest.mark.parametrize("noise, band", [(0.0, (-1.03, -0.97)), (0.01, (-1.7, -1.35))])
def test_fit_energy_falls_along_the_flow_its_forces_drive(noise, band):
    """docs/model.md 10.4: the forces are not the energy's gradient, but the energy falls
    along the Stokes flow they drive, ``u = S[F / A]`` (single layer, ``mu = 1``):
    ``dE/dt = grad E . u`` against ``-F . u`` (< 0, ``S`` is positive definite), which is
    what an exact gradient gives. Measured at level 3: -0.98 to -0.995 on smooth shapes,
    -1.50 to -1.53 with grid-scale noise (level 4: -0.997 to -0.999, -1.51 to -1.52)."""
    from capswim.bending_fit import fit_energy
    from capswim.quadrature import single_layer

    for seed in range(4):
        mesh = _random_shape(3, seed, noise)
        forces = bending_forces(mesh, bending_modulus=1.0, **FIT)
        u = single_layer(mesh, forces / mesh.mixed_areas[:, None]) / (8.0 * np.pi)
        h = 1e-6 / np.abs(u).max()
        rate = (fit_energy(mesh.with_nodes(mesh.nodes + h * u), bending_modulus=1.0)
                - fit_energy(mesh.with_nodes(mesh.nodes - h * u), bending_modulus=1.0)) / (2 * h)
        power = float(np.sum(forces * u))
        assert power > 0
        assert band[0] < rate / power < band[1], (seed, rate / power)

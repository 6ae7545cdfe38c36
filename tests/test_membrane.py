"""Neo-Hookean P1 membrane with damage (docs/model.md sections 2 and 10).

Analytic inflation, forces against finite differences of the energy,
momentum balance, rigid-motion invariance, the fast kernel against its NumPy
twin, the damage law and the rejection of bad input.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from capswim import icosphere
from capswim.mesh import Mesh
from capswim.membrane import (
    MembraneReference,
    damage,
    membrane_energy,
    membrane_forces,
    membrane_forces_direct,
    membrane_reference,
    membrane_state,
    principal_stretches,
    update_history,
)

G_S = 1.0 / 0.15          # shear modulus G_s = 1/Ca in the squirmer units


def random_deformation(mesh, seed, noise=0.03, stretch=(1.25, 0.85, 1.1)):
    """Anisotropic stretch plus a seeded random perturbation of every node, ``(N, 3)``."""
    rng = np.random.default_rng(seed)
    h = mesh.mean_edge_length
    return mesh.nodes * np.asarray(stretch) + noise * h * rng.standard_normal(mesh.nodes.shape)


@pytest.fixture(scope="module")
def sphere3():
    return icosphere(3, radius=4.0)


@pytest.fixture(scope="module")
def ref3(sphere3):
    return membrane_reference(sphere3)


# ---------------------------------------------------------------------------
# isotropic inflation: the analytic solution of docs/model.md section 10
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("level", [2, 3])
@pytest.mark.parametrize("lam", [0.9, 1.05, 1.3, 2.0])
def test_inflation_energy_and_load_are_analytic_at_every_node(level, lam):
    a = 4.0
    mesh = icosphere(level, radius=a)
    ref = membrane_reference(mesh)
    current = mesh.with_nodes(lam * mesh.nodes)
    forces, w = membrane_forces(ref, current.nodes, shear_modulus=G_S)

    # P1 triangles of a scaled mesh are exactly isotropically stretched
    w_exact = 0.5 * G_S * (2 * lam**2 - 3 + lam**-4)
    np.testing.assert_allclose(w, w_exact, rtol=1e-12,
                               err_msg="energy per reference area of isotropic stretch")
    np.testing.assert_allclose(principal_stretches(ref, current.nodes), lam, rtol=1e-12)
    np.testing.assert_allclose(membrane_energy(ref, current.nodes, shear_modulus=G_S),
                               w_exact * mesh.area, rtol=1e-12)

    # load density on the CURRENT mixed Voronoi areas: 2 T / (lam a), inward.
    # Its radial part is exact at every node (five-valent ones included); the
    # tangential residue of the irregular one-rings is O(h) (checked below).
    tension = G_S * (1 - lam**-6)
    exact = 2 * tension / (lam * a)
    r_hat = current.nodes / np.linalg.norm(current.nodes, axis=1, keepdims=True)
    load = forces / current.mixed_areas[:, None]
    radial = np.einsum("nd,nd->n", load, r_hat)
    np.testing.assert_allclose(radial, -exact, rtol=1e-12,
                               err_msg="radial mixed-area load density of an inflated sphere")
    tangential = np.linalg.norm(load - radial[:, None] * r_hat, axis=1)
    assert tangential.max() < 0.02 * abs(exact)


def test_inflation_tangential_residue_falls_at_first_order():
    """Tangential load of the inflated icosphere / exact load: 1.7e-2, 8.3e-3, 4.2e-3 (L = 2..4)."""
    lam, a = 1.3, 4.0
    exact = 2 * G_S * (1 - lam**-6) / (lam * a)
    h, err = [], []
    for level in (2, 3, 4):
        mesh = icosphere(level, radius=a)
        current = mesh.with_nodes(lam * mesh.nodes)
        forces, _ = membrane_forces(mesh, current.nodes, shear_modulus=G_S)
        load = forces / current.mixed_areas[:, None]
        r_hat = current.nodes / np.linalg.norm(current.nodes, axis=1, keepdims=True)
        tangential = load - np.einsum("nd,nd->n", load, r_hat)[:, None] * r_hat
        h.append(current.mean_edge_length)
        err.append(np.linalg.norm(tangential, axis=1).max() / exact)
    slope = np.polyfit(np.log(h), np.log(err), 1)[0]
    assert 0.9 < slope < 1.1, slope
    assert 3e-3 < err[-1] < 6e-3, err


def test_barycentric_areas_would_be_wrong_at_five_valent_nodes():
    """docs/model.md section 2: thirds are ~14 % off at the twelve five-valent nodes."""
    lam, a = 1.3, 4.0
    mesh = icosphere(3, radius=a)
    current = mesh.with_nodes(lam * mesh.nodes)
    forces, _ = membrane_forces(mesh, current.nodes, shear_modulus=G_S)
    exact = 2 * G_S * (1 - lam**-6) / (lam * a)
    ratio = np.linalg.norm(forces, axis=1) / current.barycentric_areas / exact
    five = mesh.topology.valence == 5
    assert np.all((ratio[five] > 1.10) & (ratio[five] < 1.18)), ratio[five]


# ---------------------------------------------------------------------------
# forces are minus the gradient of the energy
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("damaged", [False, True])
def test_forces_are_minus_the_energy_gradient(damaged):
    mesh = icosphere(2, radius=4.0)
    ref = membrane_reference(mesh)
    x = random_deformation(mesh, seed=1)
    rng = np.random.default_rng(2)
    d = rng.uniform(0.0, 0.95, mesh.n_faces) if damaged else None
    forces, _ = membrane_forces(ref, x, shear_modulus=G_S, damage=d)

    step = 1e-6 * mesh.mean_edge_length
    grad = np.zeros_like(x)
    for i in range(len(x)):
        for c in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, c] += step
            xm[i, c] -= step
            grad[i, c] = (membrane_energy(ref, xp, shear_modulus=G_S, damage=d)
                          - membrane_energy(ref, xm, shear_modulus=G_S, damage=d)) / (2 * step)
    err = np.abs(forces + grad).max() / np.abs(forces).max()
    assert err < 1e-7, err
    # the deformation is far from stress-free: the comparison is not of two zeros
    assert np.abs(forces).max() > 0.1 * G_S * mesh.mean_edge_length


# ---------------------------------------------------------------------------
# invariants
# ---------------------------------------------------------------------------

def test_zero_net_force_and_torque_with_damage(sphere3, ref3):
    x = random_deformation(sphere3, seed=3, noise=0.1)
    d = np.random.default_rng(4).uniform(0.0, 1.0, sphere3.n_faces)
    forces, _ = membrane_forces(ref3, x, shear_modulus=G_S, damage=d)
    scale_f = np.abs(forces).sum()
    scale_t = (np.linalg.norm(x, axis=1) * np.linalg.norm(forces, axis=1)).sum()
    assert np.abs(forces.sum(axis=0)).max() < 1e-13 * scale_f
    assert np.abs(np.cross(x, forces).sum(axis=0)).max() < 1e-13 * scale_t
    assert scale_f > 1.0     # a real load, not zeros


def test_rigid_motion_gives_no_force_and_no_energy(sphere3, ref3):
    rot = Rotation.random(random_state=5).as_matrix()
    shift = np.array([3.0, -1.0, 0.5])
    x = sphere3.nodes @ rot.T + shift
    forces, w = membrane_forces(ref3, x, shear_modulus=G_S)
    assert np.abs(w).max() < 1e-12 * G_S
    assert membrane_energy(ref3, x, shear_modulus=G_S) < 1e-12 * G_S * sphere3.area
    assert np.abs(forces).max() < 1e-12 * G_S * sphere3.mean_edge_length
    np.testing.assert_allclose(principal_stretches(ref3, x), 1.0, rtol=1e-12)


def test_rotating_a_deformed_state_rotates_the_forces(sphere3, ref3):
    x = random_deformation(sphere3, seed=6)
    rot = Rotation.random(random_state=7).as_matrix()
    f, w = membrane_forces(ref3, x, shear_modulus=G_S)
    f_rot, w_rot = membrane_forces(ref3, x @ rot.T + 2.0, shear_modulus=G_S)
    np.testing.assert_allclose(w_rot, w, rtol=1e-11)
    np.testing.assert_allclose(f_rot, f @ rot.T, rtol=0, atol=1e-11 * np.abs(f).max())


def test_flat_biaxial_stretch_has_analytic_stretches_and_energy():
    """A flat square of two triangles stretched by (sx, sy): stretches and w_NH exact."""
    nodes = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    ref = membrane_reference(Mesh(nodes, faces))
    sx, sy = 1.4, 0.8
    x = nodes * [sx, sy, 1.0]
    np.testing.assert_allclose(principal_stretches(ref, x), [[sx, sy], [sx, sy]], rtol=1e-14)
    _, w = membrane_forces(ref, x, shear_modulus=2.0)
    np.testing.assert_allclose(w, (sx**2 + sy**2 - 3 + 1 / (sx * sy) ** 2), rtol=1e-14)


# ---------------------------------------------------------------------------
# the fast kernel against its twin
# ---------------------------------------------------------------------------

def test_fast_kernel_equals_direct_twin(sphere3, ref3):
    x = random_deformation(sphere3, seed=8, noise=0.1)
    d = np.random.default_rng(9).uniform(0.0, 1.0, sphere3.n_faces)
    f_fast, w_fast = membrane_forces(ref3, x, shear_modulus=G_S, damage=d)
    f_dir, w_dir = membrane_forces_direct(ref3, x, shear_modulus=G_S, damage=d)
    np.testing.assert_allclose(w_fast, w_dir, rtol=1e-13)
    np.testing.assert_allclose(f_fast, f_dir, rtol=0, atol=1e-13 * np.abs(f_dir).max())
    # a Mesh as the reference builds the same reference on the fly
    f_mesh, _ = membrane_forces(sphere3, x, shear_modulus=G_S, damage=d)
    np.testing.assert_array_equal(f_mesh, f_fast)


def test_parallel_and_serial_kernels_agree_bitwise(sphere3, ref3, monkeypatch):
    """Below PARALLEL_MIN_FACES the serial build runs; both builds give the same bits
    (above it: tests/test_parallel_builds.py)."""
    from capswim.membrane import PARALLEL_MIN_FACES, _forces_kernel

    assert sphere3.n_faces < PARALLEL_MIN_FACES <= icosphere(6).n_faces
    x = random_deformation(sphere3, seed=12, noise=0.1)
    d = np.random.default_rng(13).uniform(0.0, 1.0, sphere3.n_faces)
    f_ser, w_ser = membrane_forces(ref3, x, shear_modulus=G_S, damage=d)
    monkeypatch.setattr(_forces_kernel, "serial", _forces_kernel.parallel)
    f_par, w_par = membrane_forces(ref3, x, shear_modulus=G_S, damage=d)
    np.testing.assert_array_equal(f_par, f_ser)
    np.testing.assert_array_equal(w_par, w_ser)
    f_dir, _ = membrane_forces_direct(ref3, x, shear_modulus=G_S, damage=d)
    np.testing.assert_allclose(f_par, f_dir, rtol=0, atol=1e-13 * np.abs(f_dir).max())


# ---------------------------------------------------------------------------
# damage
# ---------------------------------------------------------------------------

def test_damage_follows_the_law_and_never_heals():
    g = G_S
    y_d, y_c = 0.2 * g, 2.0 * g
    # three elements, energy ramps up to different peaks then back to zero
    ramp = np.concatenate([np.linspace(0, 1, 51), np.linspace(1, 0, 51)[1:]])
    peaks = np.array([0.1, 1.2, 3.0]) * g
    w_max = np.zeros(3)
    history = []
    for s in ramp:
        w_max = update_history(w_max, s * peaks)
        history.append(damage(w_max, threshold=y_d, hardening=y_c))
    history = np.array(history)
    assert np.all(np.diff(history, axis=0) >= 0.0), "damage decreased"
    # after unloading: d is the formula evaluated at the peak
    np.testing.assert_allclose(history[-1], [0.0, 0.5, 1.0], rtol=1e-14)
    # during loading: the formula at the running energy
    k = 25
    np.testing.assert_allclose(
        history[k], np.clip((ramp[k] * peaks - y_d) / y_c, 0.0, 1.0), rtol=1e-14)
    assert 0.0 < history[k, 1] < history[-1, 1]
    # explicit values of the law
    np.testing.assert_allclose(damage(np.array([0.0, 0.2, 1.2, 2.2, 5.0]) * g,
                                      threshold=y_d, hardening=y_c),
                               [0.0, 0.0, 0.5, 1.0, 1.0], rtol=1e-14, atol=1e-15)


def test_uniform_damage_scales_the_inflation_load():
    lam, a = 1.5, 4.0
    mesh = icosphere(2, radius=a)
    ref = membrane_reference(mesh)
    x = lam * mesh.nodes
    f0, w = membrane_forces(ref, x, shear_modulus=G_S)
    d = damage(update_history(np.zeros(mesh.n_faces), w),
               threshold=0.2 * G_S, hardening=2.0 * G_S)
    d_exact = (0.5 * (2 * lam**2 - 3 + lam**-4) - 0.2) / 2.0
    np.testing.assert_allclose(d, d_exact, rtol=1e-12)
    assert 0.1 < d_exact < 0.9
    f_d, w_d = membrane_forces(ref, x, shear_modulus=G_S, damage=d)
    np.testing.assert_allclose(w_d, w, rtol=0)          # w_nh is the UNDAMAGED energy
    np.testing.assert_allclose(f_d, (1 - d_exact) * f0, rtol=0, atol=1e-12 * np.abs(f0).max())
    np.testing.assert_allclose(membrane_energy(ref, x, shear_modulus=G_S, damage=d),
                               (1 - d_exact) * membrane_energy(ref, x, shear_modulus=G_S),
                               rtol=1e-12)


def test_fully_damaged_elements_carry_no_load():
    mesh = icosphere(2, radius=4.0)
    x = random_deformation(mesh, seed=10)
    f, _ = membrane_forces(mesh, x, shear_modulus=G_S, damage=np.ones(mesh.n_faces))
    assert np.abs(f).max() == 0.0


@pytest.mark.parametrize("d_max, state", [
    (0.0, "undamaged"), (1e-12, "damaged"), (0.5, "damaged"),
    (0.8999, "damaged"), (0.9, "ruptured"), (1.0, "ruptured"),
])
def test_membrane_state(d_max, state):
    assert membrane_state(d_max) == state


def test_membrane_state_custom_rupture():
    assert membrane_state(0.6, rupture_damage=0.5) == "ruptured"
    assert membrane_state(np.float64(0.4), rupture_damage=0.5) == "damaged"


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("func", [membrane_forces, membrane_forces_direct, membrane_energy])
@pytest.mark.parametrize("kwargs, name", [
    (dict(nodes=np.zeros((5, 3))), "nodes"),
    (dict(nodes=np.zeros((162, 2))), "nodes"),
    (dict(nodes=np.full((162, 3), np.nan)), "nodes"),
    (dict(shear_modulus=0.0), "shear_modulus"),
    (dict(shear_modulus=-1.0), "shear_modulus"),
    (dict(shear_modulus=np.nan), "shear_modulus"),
    (dict(shear_modulus=True), "shear_modulus"),
    (dict(shear_modulus="1"), "shear_modulus"),
    (dict(damage=np.zeros(7)), "damage"),
    (dict(damage=np.full(320, -0.1)), "damage"),
    (dict(damage=np.full(320, 1.1)), "damage"),
    (dict(damage=np.full(320, np.nan)), "damage"),
    (dict(reference=np.zeros((162, 3))), "reference"),
])
def test_bad_input_names_the_argument(func, kwargs, name):
    mesh = icosphere(2)
    args = dict(reference=mesh, nodes=mesh.nodes, shear_modulus=1.0, damage=None)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        func(args.pop("reference"), args.pop("nodes"), **args)


def test_bad_input_to_the_damage_law():
    with pytest.raises(ValueError, match="threshold"):
        damage(np.zeros(3), threshold=-0.1, hardening=1.0)
    with pytest.raises(ValueError, match="hardening"):
        damage(np.zeros(3), threshold=0.1, hardening=0.0)
    with pytest.raises(ValueError, match="w_max"):
        damage(np.array([np.nan]), threshold=0.1, hardening=1.0)
    with pytest.raises(ValueError, match="w_max"):
        update_history(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="d_max"):
        membrane_state(1.5)
    with pytest.raises(ValueError, match="rupture_damage"):
        membrane_state(0.5, rupture_damage=0.0)
    with pytest.raises(ValueError, match="mesh"):
        membrane_reference(np.zeros((4, 3)))


def test_reference_is_frozen_and_read_only(ref3):
    assert isinstance(ref3, MembraneReference)
    with pytest.raises(Exception):
        ref3.area0 = None
    with pytest.raises(ValueError):
        ref3.area0[0] = 1.0


# ---------------------------------------------------------------------------
# the Skalak law (docs/model.md section 2)
# ---------------------------------------------------------------------------

def skalak_tension(lam, C):
    """Isotropic Cauchy tension of the Skalak law, ``T = w'(lam) / (2 lam)``.

    ``w = (G/4)(I1^2 + 2 I1 - 2 I2 + C I2^2)``, ``I1 = 2 lam^2 - 2``,
    ``I2 = lam^4 - 1`` give ``T = G [lam^2 - 1 + C lam^2 (lam^4 - 1)]``.
    """
    return G_S * (lam**2 - 1 + C * lam**2 * (lam**4 - 1))


@pytest.mark.parametrize("C", [0.25, 1.0, 10.0])
@pytest.mark.parametrize("lam", [0.9, 1.05, 1.3])
def test_skalak_inflation_energy_and_load_are_analytic(lam, C):
    a = 4.0
    mesh = icosphere(3, radius=a)
    ref = membrane_reference(mesh)
    current = mesh.with_nodes(lam * mesh.nodes)
    law = dict(law="skalak", skalak_C=C)
    forces, w = membrane_forces(ref, current.nodes, shear_modulus=G_S, **law)
    i1, i2 = 2 * lam**2 - 2, lam**4 - 1
    w_exact = 0.25 * G_S * (i1**2 + 2 * i1 - 2 * i2 + C * i2**2)
    np.testing.assert_allclose(w, w_exact, rtol=1e-12)
    np.testing.assert_allclose(membrane_energy(ref, current.nodes, shear_modulus=G_S, **law),
                               w_exact * mesh.area, rtol=1e-12)
    exact = 2 * skalak_tension(lam, C) / (lam * a)
    r_hat = current.nodes / np.linalg.norm(current.nodes, axis=1, keepdims=True)
    radial = np.einsum("nd,nd->n", forces / current.mixed_areas[:, None], r_hat)
    np.testing.assert_allclose(radial, -exact, rtol=1e-12,
                               err_msg="radial mixed-area load of an inflated Skalak sphere")


def test_skalak_small_strain_moduli():
    """Small isotropic stretch: tension ~ K_s (J - 1) with K_s = G (1 + 2C); C = 1 is neo-Hookean's 3G."""
    for C in (0.25, 1.0, 10.0):
        eps = 1e-6
        area_strain = (1 + eps) ** 2 - 1
        np.testing.assert_allclose(skalak_tension(1 + eps, C) / area_strain,
                                   G_S * (1 + 2 * C), rtol=1e-5)
    np.testing.assert_allclose(G_S * (1 - (1 + eps) ** -6) / area_strain, 3 * G_S, rtol=1e-5)


@pytest.mark.parametrize("damaged", [False, True])
def test_skalak_forces_are_minus_the_energy_gradient(damaged):
    mesh = icosphere(2, radius=4.0)
    ref = membrane_reference(mesh)
    x = random_deformation(mesh, seed=21)
    d = np.random.default_rng(22).uniform(0.0, 0.95, mesh.n_faces) if damaged else None
    law = dict(law="skalak", skalak_C=3.0)
    forces, _ = membrane_forces(ref, x, shear_modulus=G_S, damage=d, **law)
    step = 1e-6 * mesh.mean_edge_length
    grad = np.zeros_like(x)
    for i in range(len(x)):
        for c in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, c] += step
            xm[i, c] -= step
            grad[i, c] = (membrane_energy(ref, xp, shear_modulus=G_S, damage=d, **law)
                          - membrane_energy(ref, xm, shear_modulus=G_S, damage=d, **law)) / (2 * step)
    err = np.abs(forces + grad).max() / np.abs(forces).max()
    assert err < 1e-7, err
    assert np.abs(forces).max() > 0.1 * G_S * mesh.mean_edge_length


def test_skalak_rigid_motions_and_invariants(sphere3, ref3):
    law = dict(law="skalak", skalak_C=2.0)
    rot = Rotation.random(random_state=23).as_matrix()
    x = sphere3.nodes @ rot.T + np.array([1.0, -2.0, 0.5])
    forces, w = membrane_forces(ref3, x, shear_modulus=G_S, **law)
    assert np.abs(w).max() < 1e-12 * G_S
    assert np.abs(forces).max() < 1e-12 * G_S * sphere3.mean_edge_length
    # a deformed state: rotation covariance, zero net force and torque
    y = random_deformation(sphere3, seed=24, noise=0.1)
    f, w = membrane_forces(ref3, y, shear_modulus=G_S, **law)
    f_rot, w_rot = membrane_forces(ref3, y @ rot.T + 2.0, shear_modulus=G_S, **law)
    np.testing.assert_allclose(w_rot, w, rtol=1e-11)
    np.testing.assert_allclose(f_rot, f @ rot.T, rtol=0, atol=1e-11 * np.abs(f).max())
    scale_f = np.abs(f).sum()
    assert np.abs(f.sum(axis=0)).max() < 1e-13 * scale_f
    assert np.abs(np.cross(y, f).sum(axis=0)).max() < 1e-13 * (
        np.linalg.norm(y, axis=1) * np.linalg.norm(f, axis=1)).sum()


def test_skalak_fast_kernel_equals_direct_twin_and_damage_acts_the_same(sphere3, ref3):
    law = dict(law="skalak", skalak_C=5.0)
    x = random_deformation(sphere3, seed=25, noise=0.1)
    d = np.random.default_rng(26).uniform(0.0, 1.0, sphere3.n_faces)
    f_fast, w_fast = membrane_forces(ref3, x, shear_modulus=G_S, damage=d, **law)
    f_dir, w_dir = membrane_forces_direct(ref3, x, shear_modulus=G_S, damage=d, **law)
    np.testing.assert_allclose(w_fast, w_dir, rtol=1e-13)
    np.testing.assert_allclose(f_fast, f_dir, rtol=0, atol=1e-13 * np.abs(f_dir).max())
    # w is the undamaged Skalak energy, different from the neo-Hookean one
    f0, w0 = membrane_forces(ref3, x, shear_modulus=G_S, **law)
    np.testing.assert_array_equal(w_fast, w0)
    _, w_nh = membrane_forces(ref3, x, shear_modulus=G_S)
    assert np.abs(w0 - w_nh).max() > 0.1 * np.abs(w_nh).max()
    # uniform damage scales the forces by (1 - d)
    f_half, _ = membrane_forces(ref3, x, shear_modulus=G_S, damage=np.full(sphere3.n_faces, 0.3),
                                **law)
    np.testing.assert_allclose(f_half, 0.7 * f0, rtol=0, atol=1e-12 * np.abs(f0).max())


@pytest.mark.parametrize("func", [membrane_forces, membrane_forces_direct, membrane_energy])
@pytest.mark.parametrize("kwargs, name", [
    (dict(law="mooney"), "law"),
    (dict(law=None), "law"),
    (dict(law="skalak"), "skalak_C"),
    (dict(law="skalak", skalak_C=0.0), "skalak_C"),
    (dict(law="skalak", skalak_C=-1.0), "skalak_C"),
    (dict(law="skalak", skalak_C=np.inf), "skalak_C"),
    (dict(law="skalak", skalak_C=True), "skalak_C"),
])
def test_bad_law_names_the_argument(func, kwargs, name):
    mesh = icosphere(1)
    with pytest.raises(ValueError, match=name):
        func(mesh, mesh.nodes, shear_modulus=1.0, **kwargs)

"""Every kernel's parallel build against its serial build and its simple twin.

Each case is sized above :data:`capswim.kernels.cpu.PARALLEL_MIN_PAIRS` by
the kernel's own size in pairs, and first checks that the dispatcher really
picks the parallel build there (a spy on it). The serial result comes from
the same public call with the parallel build swapped for the serial one.
The twins: the direct NumPy Stokeslet sum, the dense single-layer matrix,
the vectorised membrane forces, the exact flow of a translating sphere, a
brute-force closest point, the exact inside of a sphere.
"""

import numpy as np
import pytest

from capswim import closest, icosphere, membrane, quadrature
from capswim.kernels import cpu, stokeslet_sum, stokeslet_sum_direct
from capswim.quadrature import QuadratureSettings, self_plan, single_layer, single_layer_matrix


def both_builds(monkeypatch, kernel, call):
    """``call()`` on the parallel build (asserted to be the dispatcher's choice), then on the serial one."""
    used = []
    parallel = kernel.parallel

    def spy(*args):
        used.append(True)
        return parallel(*args)

    monkeypatch.setattr(kernel, "parallel", spy)
    a = call()
    assert used, "the dispatcher did not choose the parallel build at this size"
    monkeypatch.setattr(kernel, "parallel", kernel.serial)
    b = call()
    monkeypatch.setattr(kernel, "parallel", parallel)
    return a, b


def test_dispatcher_picks_by_the_size_in_pairs():
    k = cpu._stokeslet_soa
    small, large = np.zeros(100), np.zeros(30_000)
    assert k.build_for(small, *[small] * 5, small) is k.serial
    assert k.build_for(large, *[large] * 5, small) is k.parallel      # 3e6 pairs
    assert k.pairs(large, *[large] * 5, small) == 3_000_000
    assert membrane.PARALLEL_MIN_FACES * membrane._PAIRS_PER_FACE >= cpu.PARALLEL_MIN_PAIRS


def test_stokeslet_sum(monkeypatch):
    rng = np.random.default_rng(20)
    src, F, tgt = rng.normal(size=(2000, 3)), rng.normal(size=(2000, 3)), rng.normal(size=(1200, 3))
    par, ser = both_builds(monkeypatch, cpu._stokeslet_soa, lambda: stokeslet_sum(src, F, tgt))
    np.testing.assert_allclose(par, ser, rtol=0, atol=1e-14 * np.abs(ser).max())  # vectorised apart
    direct = stokeslet_sum_direct(src, F, tgt)
    np.testing.assert_allclose(par, direct, rtol=0, atol=1e-13 * np.abs(direct).max())


def test_membrane_forces(monkeypatch):
    sphere = icosphere(6)                         # 81 920 faces
    assert sphere.n_faces >= membrane.PARALLEL_MIN_FACES
    ref = membrane.membrane_reference(sphere)
    rng = np.random.default_rng(21)
    x = sphere.nodes * (1 + 0.05 * rng.normal(size=(sphere.n_nodes, 1)))
    d = rng.uniform(0.0, 1.0, sphere.n_faces)
    call = lambda: membrane.membrane_forces(ref, x, shear_modulus=3.0, damage=d)  # noqa: E731
    (f_par, w_par), (f_ser, w_ser) = both_builds(monkeypatch, membrane._forces_kernel, call)
    np.testing.assert_array_equal(f_par, f_ser)
    np.testing.assert_array_equal(w_par, w_ser)
    f_dir, w_dir = membrane.membrane_forces_direct(ref, x, shear_modulus=3.0, damage=d)
    np.testing.assert_allclose(f_par, f_dir, rtol=0, atol=1e-12 * np.abs(f_dir).max())
    np.testing.assert_allclose(w_par, w_dir, rtol=0, atol=1e-12 * np.abs(w_dir).max())


def test_self_correction_against_the_dense_matrix(monkeypatch):
    # level 4 with a wide near field: 10 near faces + 8 Duffy points per ring face > 2e6
    m = icosphere(4)
    settings = QuadratureSettings(near_field_radius=4.0)
    plan = self_plan(m, near_field_radius=4.0)
    assert 10 * len(plan.near_faces) + 8 * len(plan.ring_faces) >= cpu.PARALLEL_MIN_PAIRS
    f = np.random.default_rng(22).normal(size=(m.n_nodes, 3))
    call = lambda: single_layer(m, f, weights="mixed", plan=plan, settings=settings)  # noqa: E731
    par, ser = both_builds(monkeypatch, quadrature.singular._self_correction_kernel, call)
    np.testing.assert_allclose(par, ser, rtol=0, atol=1e-14 * np.abs(ser).max())
    matrix = single_layer_matrix(m, weights="mixed", plan=plan, settings=settings)
    twin = (matrix @ f.ravel()).reshape(-1, 3)
    np.testing.assert_allclose(par, twin, rtol=0, atol=1e-12 * np.abs(twin).max())


def test_face_quadrature_and_the_on_surface_operator_at_level_5(monkeypatch):
    # 20 480 faces: the per-face 7-point kernel (100 per face) and the corrections are parallel;
    # a rigidly translating sphere, f = 3 mu U / (2 a), has u = U on its surface
    m = icosphere(5)
    U = np.array([1.0, 0.5, -0.2])
    f = np.tile(1.5 * U, (m.n_nodes, 1))
    call = lambda: single_layer(m, f)             # noqa: E731
    par, ser = both_builds(monkeypatch, quadrature.rules._face_quadrature, call)
    np.testing.assert_allclose(par, ser, rtol=0, atol=1e-14 * np.abs(ser).max())  # fastmath builds
    err = np.linalg.norm(par - U, axis=1).max() / np.linalg.norm(U)
    assert 1e-6 < err < 2e-3, err                 # level 5: the mesh's own error, not zero


def test_target_correction_near_the_surface(monkeypatch):
    # 1 000 targets a tenth of an edge inside a level-4 sphere: ~60 pairs each, 40 per pair > 2e6
    m = icosphere(4)
    h = m.mean_edge_length
    rng = np.random.default_rng(23)
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = d * (1 - 0.1 * h)
    ptr, near = quadrature.near_pairs(m, x, 3.0 * h)
    assert 40 * len(near) >= cpu.PARALLEL_MIN_PAIRS
    U = np.array([1.0, 0.5, -0.2])
    f = np.tile(1.5 * U, (m.n_nodes, 1))
    par, ser = both_builds(monkeypatch, quadrature.near_singular._target_correction_kernel,
                           lambda: single_layer(m, f, x))
    np.testing.assert_allclose(par, ser, rtol=0, atol=1e-14 * np.abs(ser).max())  # fastmath builds
    err = np.linalg.norm(par - U, axis=1).max() / np.linalg.norm(U)
    assert err < 5e-3, err                        # the exact inside flow is U


def test_nearest_points_against_brute_force(monkeypatch):
    m = icosphere(4, 2.0)
    rng = np.random.default_rng(24)
    p = rng.normal(size=(1000, 3)) * 1.5
    call = lambda: closest.nearest_points_on_surface(p, m, max_distance=1.5)   # noqa: E731
    par, ser = both_builds(monkeypatch, closest._nearest_over_candidates, call)
    for a, b in zip(par, ser):
        np.testing.assert_array_equal(a, b)
    dist, _, _, _ = par
    for k in range(0, len(p), 100):                # brute force over every face
        q = np.array([closest.closest_point_on_triangle(p[k], *m.nodes[t])[0] for t in m.faces])
        r = np.linalg.norm(q - p[k], axis=1)
        if r.min() <= 1.5:
            assert dist[k] == pytest.approx(r.min(), rel=1e-12, abs=1e-14)
        else:
            assert dist[k] == np.inf


def test_min_gap_against_brute_force(monkeypatch):
    m = icosphere(4, 4.0)
    squirmer = icosphere(3).nodes        # concentric: no face pruned, 642 x 5 120 > 2e6
    rho = closest._face_radius(m)
    call = lambda: closest._min_gap_surface(squirmer, m, rho)      # noqa: E731
    par, ser = both_builds(monkeypatch, closest._min_distance_pruned, call)
    assert par == ser
    dist, *_ = closest.nearest_points_on_surface(squirmer, m)
    assert par == pytest.approx(dist.min(), rel=1e-12)
    assert par == pytest.approx(4.0 - 1.0, abs=2e-2)              # the exact spheres' gap


def test_winding_number_against_the_exact_sphere(monkeypatch):
    m = icosphere(4)                              # 5 120 faces x 200 points x 4 > 2e6
    rng = np.random.default_rng(25)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.0, 2.0, 200)
    r = np.where(np.abs(r - 1.0) < 0.05, 0.5, r)  # clear of the surface (the mesh is inscribed)
    p = d * r[:, None]
    par, ser = both_builds(monkeypatch, closest._winding, lambda: closest.winding_number(p, m))
    np.testing.assert_array_equal(par, ser)
    np.testing.assert_allclose(par, (r < 1.0).astype(float), rtol=0, atol=1e-12)

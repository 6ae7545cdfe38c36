"""Contact: closest points, repulsion, winding number (docs/model.md sections 5 and 7.7)."""

import numpy as np
import pytest

from capswim.closest import (
    _run_nearest,
    closest_point_on_triangle,
    inside,
    min_surface_distance,
    nearest_points_on_surface,
    winding_number,
)
from capswim.contact import (
    force_and_torque,
    NODE_DISTANCE_EDGE_RATIO,
    node_edge_ratio,
    repulsion,
    repulsion_magnitude,
)
from capswim.mesh import icosphere
from capswim.notes import node_distance_note

ALPHA = dict(alpha1=1000.0, alpha2=50.0)


def _brute_nearest(points, mesh):
    """Simple twin: every face is a candidate for every point."""
    k, m = len(points), mesh.n_faces
    ptr = np.arange(k + 1, dtype=np.int64) * m
    cand = np.tile(np.arange(m, dtype=np.int64), k)
    return _run_nearest(np.ascontiguousarray(points, dtype=float), mesh, ptr, cand, np.inf)


def _perturbed_sphere(level, radius, amplitude, seed):
    """Icosphere with every node moved radially by a random factor in 1 +- amplitude."""
    rng = np.random.default_rng(seed)
    m = icosphere(level, radius)
    factor = 1.0 + amplitude * rng.uniform(-1.0, 1.0, size=(m.n_nodes, 1))
    return m.with_nodes(m.nodes * factor)


# ---------------------------------------------------------------------------
# point-triangle closest point
# ---------------------------------------------------------------------------

def _region(bary):
    """Voronoi region label: 'a','b','c' (vertex), 'ab','bc','ca' (edge), 'face'."""
    nz = tuple(bool(w > 0.0) for w in bary)
    return {
        (True, False, False): "a", (False, True, False): "b", (False, False, True): "c",
        (True, True, False): "ab", (False, True, True): "bc", (True, False, True): "ca",
        (True, True, True): "face",
    }[nz]


def test_closest_point_on_triangle_against_dense_sampling_in_every_region():
    rng = np.random.default_rng(1)
    n = 300                                            # barycentric grid per side
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    grid = np.stack([i[keep], j[keep]], axis=1) / n    # (G, 2): weights of b and c
    regions = {}
    for _ in range(25):
        a, b, c = rng.normal(size=(3, 3))              # generic, often obtuse
        samples = a + grid[:, :1] * (b - a) + grid[:, 1:] * (c - a)
        longest = max(np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c))
        centre = (a + b + c) / 3.0
        for p in centre + 2.0 * longest * rng.uniform(-1.0, 1.0, size=(12, 3)):
            q, w = closest_point_on_triangle(p, a, b, c)
            regions[_region(w)] = regions.get(_region(w), 0) + 1
            # barycentric weights are a convex combination reproducing q
            assert np.all(w >= 0.0) and abs(w.sum() - 1.0) < 1e-12
            np.testing.assert_allclose(q, w[0] * a + w[1] * b + w[2] * c, atol=1e-13)
            # optimality certificate: (p - q).(v - q) <= 0 for every corner v
            for v in (a, b, c):
                assert np.dot(p - q, v - q) <= 1e-12 * longest ** 2
            # dense sampling brackets the exact distance from above
            d = np.linalg.norm(p - q)
            d_sampled = np.linalg.norm(samples - p, axis=1).min()
            assert d - 1e-12 <= d_sampled <= d + longest / n
    # every one of the 7 Voronoi regions was exercised, each several times
    assert set(regions) == {"a", "b", "c", "ab", "bc", "ca", "face"}
    assert min(regions.values()) >= 3, regions


def test_closest_point_of_a_point_in_the_plane_of_the_face_is_itself():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    p = np.array([0.2, 0.3, 0.0])
    q, w = closest_point_on_triangle(p, a, b, c)
    np.testing.assert_allclose(q, p, atol=1e-15)
    np.testing.assert_allclose(w, [0.5, 0.2, 0.3], atol=1e-15)
    q, w = closest_point_on_triangle([2.0, 2.0, 5.0], a, b, c)     # edge bc midpoint region
    np.testing.assert_allclose(q, [0.5, 0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(w, [0.0, 0.5, 0.5], atol=1e-15)


# ---------------------------------------------------------------------------
# closest points on a surface
# ---------------------------------------------------------------------------

def test_nearest_points_match_brute_force_inside_and_outside():
    mesh = _perturbed_sphere(2, 4.0, 0.05, seed=2)
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = dirs * rng.uniform(0.0, 8.0, size=(300, 1))
    d_ref, _, _, q_ref = _brute_nearest(points, mesh)
    dist, face, bary, closest = nearest_points_on_surface(points, mesh)
    np.testing.assert_allclose(dist, d_ref, rtol=0, atol=1e-12)
    # the closest point lies on the reported face with the reported weights
    corners = mesh.nodes[mesh.faces[face]]
    np.testing.assert_allclose(closest, np.einsum("kc,kcd->kd", bary, corners), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(points - closest, axis=1), dist, atol=1e-12)
    assert np.all(bary >= 0.0) and np.allclose(bary.sum(axis=1), 1.0, atol=1e-12)
    # with a finite max_distance: the same where within it, "not found" elsewhere
    dmax = 0.7
    dist2, face2, bary2, closest2 = nearest_points_on_surface(points, mesh, max_distance=dmax)
    near = d_ref <= dmax
    assert 20 < near.sum() < 280                        # both cases exercised
    np.testing.assert_allclose(dist2[near], d_ref[near], atol=1e-12)
    assert np.all(np.isinf(dist2[~near])) and np.all(face2[~near] == -1)
    assert np.all(np.isnan(bary2[~near])) and np.all(np.isnan(closest2[~near]))


def test_distance_from_inside_an_icosphere_is_the_nearest_face_plane():
    R = 4.0
    mesh = icosphere(3, R)
    n = mesh.face_normals
    h = np.einsum("md,md->m", n, mesh.face_centroids)     # face plane offsets
    r_in = h.min()
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rad = rng.uniform(0.0, 0.95 * r_in, size=(200, 1))
    points = dirs * rad
    dist, *_ = nearest_points_on_surface(points, mesh)
    # convex polyhedron, interior point: distance = min over face planes
    exact = (h[None, :] - points @ n.T).min(axis=1)
    np.testing.assert_allclose(dist, exact, rtol=0, atol=1e-12)
    # and R_inscribed - |x| <= d <= R - |x|: within the flat-facet error R - R_in
    assert np.all(dist >= r_in - rad[:, 0] - 1e-12)
    assert np.all(dist <= R - rad[:, 0] + 1e-12)
    assert 0.002 < (R - r_in) / R < 0.008                 # level 3 flat-facet error 0.45 %


def test_nearest_points_bad_arguments():
    mesh = icosphere(1)
    with pytest.raises(ValueError, match="points"):
        nearest_points_on_surface(np.zeros((3, 2)), mesh)
    with pytest.raises(ValueError, match="max_distance"):
        nearest_points_on_surface(np.zeros((3, 3)), mesh, max_distance=0.0)
    with pytest.raises(ValueError, match="mesh"):
        nearest_points_on_surface(np.zeros((3, 3)), mesh.nodes)


# ---------------------------------------------------------------------------
# repulsion
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("r", [0.02, 0.1, 0.25])
def test_repulsion_force_at_a_known_distance(r):
    mesh = icosphere(2, 4.0)
    f = 17
    c, n = mesh.face_centroids[f], mesh.face_normals[f]
    x = (c - r * n)[None, :]                             # inside, facing the centroid
    rep = repulsion(x, mesh, cutoff=0.5, **ALPHA)
    # F = alpha1 alpha2 exp(-alpha2 r) / (1 - exp(-alpha2 r)) * d, d = r (-n)
    expected = 1000.0 * 50.0 * np.exp(-50.0 * r) / (1.0 - np.exp(-50.0 * r)) * r * (-n)
    np.testing.assert_allclose(rep.on_squirmer[0], expected, rtol=1e-12, atol=0)
    assert rep.min_gap == pytest.approx(r, rel=1e-12)
    assert rep.n_pairs == 1
    # the centroid's weights are thirds: each corner gets -F/3, nothing elsewhere
    corners = mesh.faces[f]
    np.testing.assert_allclose(rep.on_capsule[corners], np.tile(-expected / 3.0, (3, 1)),
                               rtol=1e-10, atol=0)
    others = np.setdiff1d(np.arange(mesh.n_nodes), corners)
    assert np.all(rep.on_capsule[others] == 0.0)


def test_repulsion_magnitude_values():
    # alpha1 alpha2 / (e^{alpha2 r} - 1) at r = 0.1 (paper constants): 50000 / (e^5 - 1)
    assert repulsion_magnitude(0.1, **ALPHA) == pytest.approx(50000.0 / (np.exp(5.0) - 1.0),
                                                              rel=1e-14)
    # short range: the force norm falls by e^{-alpha2 dr} far from contact
    f1, f2 = (repulsion_magnitude(r, **ALPHA) * r for r in (0.3, 0.32))
    assert f2 / f1 == pytest.approx(np.exp(-1.0) * 0.32 / 0.3, rel=1e-5)


def test_barycentric_sharing_on_a_face_interior_point():
    mesh = _perturbed_sphere(2, 4.0, 0.03, seed=5)
    rng = np.random.default_rng(6)
    f = 100
    w = rng.dirichlet([4.0, 4.0, 4.0])
    q = w @ mesh.nodes[mesh.faces[f]]
    x = (q - 0.08 * mesh.face_normals[f])[None, :]
    rep = repulsion(x, mesh, cutoff=0.3, **ALPHA)
    F = rep.on_squirmer[0]
    np.testing.assert_allclose(F / np.linalg.norm(F), -mesh.face_normals[f], atol=1e-12)
    corners = mesh.faces[f]
    np.testing.assert_allclose(rep.on_capsule[corners], -w[:, None] * F[None, :],
                               rtol=1e-9, atol=1e-12 * np.linalg.norm(F))
    assert np.count_nonzero(np.abs(rep.on_capsule).sum(axis=1)) == 3


@pytest.mark.parametrize("distance", ["surface", "nodes"])
def test_repulsion_conserves_momentum_and_angular_momentum(distance):
    capsule = _perturbed_sphere(3, 4.0, 0.01, seed=7)
    squirmer = icosphere(2, 1.0, center=(0.1, 2.88, -0.05))
    rep = repulsion(squirmer.nodes, capsule, cutoff=0.4, distance=distance, **ALPHA)
    assert rep.n_pairs >= 10                             # a real contact patch
    scale = np.abs(rep.on_squirmer).sum()
    assert scale > 1.0
    F_s, T_s = force_and_torque(rep.on_squirmer, squirmer.nodes, np.zeros(3))
    F_c, T_c = force_and_torque(rep.on_capsule, capsule.nodes, np.zeros(3))
    np.testing.assert_allclose(F_s + F_c, 0.0, atol=1e-13 * scale)
    # the moment balances too, to rounding: p is the weighted mean of the corners
    np.testing.assert_allclose(T_s + T_c, 0.0, atol=1e-12 * 4.0 * scale)
    # and the squirmer is pushed away from the membrane (towards -y)
    assert F_s[1] < -0.5 * np.linalg.norm(F_s)


def test_nodes_and_surface_agree_when_the_nearest_point_is_a_node():
    base = icosphere(2, 4.0)
    i = 40
    u = base.nodes[i] / 4.0
    h = base.mean_edge_length
    # a dent: node i pushed inward, so from inside it is the nearest point
    dented = base.with_nodes(base.nodes - 0.5 * h * np.outer(np.arange(base.n_nodes) == i, u))
    inner = dented.nodes[i] - 0.1 * u
    # outside the undented sphere, radially above a node: its vertex region
    outer = base.nodes[i] + 0.12 * u
    for mesh, x in ((dented, inner), (base, outer)):
        _, face, bary, closest = nearest_points_on_surface(x[None, :], mesh)
        assert np.max(bary) == 1.0                       # vertex region: a node
        np.testing.assert_array_equal(closest[0], mesh.nodes[i])
        a = repulsion(x[None, :], mesh, cutoff=0.5, distance="surface", **ALPHA)
        b = repulsion(x[None, :], mesh, cutoff=0.5, distance="nodes", **ALPHA)
        np.testing.assert_allclose(a.on_squirmer, b.on_squirmer, rtol=1e-14, atol=0)
        np.testing.assert_allclose(a.on_capsule, b.on_capsule, rtol=1e-14, atol=0)
        assert a.min_gap == b.min_gap
        assert np.count_nonzero(np.abs(a.on_capsule).sum(axis=1)) == 1


@pytest.mark.parametrize("distance", ["surface", "nodes"])
def test_cutoff_and_min_gap_beyond_it(distance):
    capsule = _perturbed_sphere(2, 4.0, 0.02, seed=8)
    squirmer = icosphere(2, 1.0, center=(0.03, 2.7, -0.02))
    if distance == "surface":
        d_ref = _brute_nearest(squirmer.nodes, capsule)[0]
    else:
        d_ref = np.linalg.norm(squirmer.nodes[:, None] - capsule.nodes[None], axis=2).min(axis=1)
    ranked = np.sort(d_ref)
    assert ranked[8] - ranked[7] > 1e-6
    cutoff = 0.5 * (ranked[7] + ranked[8])             # exactly 8 nodes within
    rep = repulsion(squirmer.nodes, capsule, cutoff=cutoff, distance=distance, **ALPHA)
    assert rep.n_pairs == 8
    assert np.count_nonzero(np.abs(rep.on_squirmer).sum(axis=1)) == 8
    assert rep.min_gap == pytest.approx(d_ref.min(), abs=1e-12)
    # nothing within the cut-off: no force, but the gap is still reported exactly
    far = repulsion(squirmer.nodes, capsule, cutoff=0.5 * d_ref.min(), distance=distance, **ALPHA)
    assert far.n_pairs == 0
    assert np.all(far.on_squirmer == 0.0) and np.all(far.on_capsule == 0.0)
    assert far.min_gap == pytest.approx(d_ref.min(), abs=1e-12)
    # squirmer shrunk at the centre: gap ~ 4 - 0.5 (minus flat-facet error)
    small = icosphere(1, 0.5)
    deep = repulsion(small.nodes, capsule, cutoff=0.3, distance=distance, **ALPHA)
    if distance == "surface":
        d_deep = _brute_nearest(small.nodes, capsule)[0].min()
    else:
        d_deep = np.linalg.norm(small.nodes[:, None] - capsule.nodes[None], axis=2).min()
    assert deep.min_gap == pytest.approx(d_deep, abs=1e-12)
    assert 3.0 < deep.min_gap < 3.5


@pytest.mark.parametrize("distance", ["surface", "nodes"])
def test_repulsion_rejects_a_node_on_the_membrane(distance):
    capsule = icosphere(2, 4.0)
    x = np.vstack([capsule.nodes[5], [0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="r = 0"):
        repulsion(x, capsule, cutoff=0.3, distance=distance, **ALPHA)


@pytest.mark.parametrize("distance", ["surface", "nodes"])
def test_repulsion_alpha1_zero_is_no_repulsion(distance):
    # alpha1 = 0 (docs/config.md: >= 0) means no force, even for a node on the membrane;
    # the gap is still measured (the same as with a repulsion)
    capsule = icosphere(2, 4.0)
    x = np.array([[0.0, 3.8, 0.0], [0.0, 0.0, 0.0]])
    off = repulsion(x, capsule, alpha1=0.0, alpha2=50.0, cutoff=0.5, distance=distance)
    on = repulsion(x, capsule, alpha1=1000.0, alpha2=50.0, cutoff=0.5, distance=distance)
    assert on.n_pairs >= 1 and np.abs(on.on_squirmer).max() > 0
    assert off.n_pairs == 0
    assert np.all(off.on_squirmer == 0) and np.all(off.on_capsule == 0)
    assert off.min_gap == on.min_gap
    x_on = np.vstack([capsule.nodes[5], [0.0, 0.0, 0.0]])
    touching = repulsion(x_on, capsule, alpha1=0.0, alpha2=50.0, cutoff=0.3, distance=distance)
    assert touching.min_gap == 0.0 and np.all(touching.on_capsule == 0)


def test_repulsion_bad_arguments():
    capsule = icosphere(1, 4.0)
    x = np.zeros((2, 3))
    for kwargs, word in [
        (dict(alpha1=-1.0, alpha2=50.0, cutoff=0.3), "alpha1"),
        (dict(alpha1=np.inf, alpha2=50.0, cutoff=0.3), "alpha1"),
        (dict(alpha1=1.0, alpha2=-1.0, cutoff=0.3), "alpha2"),
        (dict(alpha1=1.0, alpha2=np.inf, cutoff=0.3), "alpha2"),
        (dict(alpha1=1.0, alpha2=50.0, cutoff=0.0), "cutoff"),
        (dict(alpha1=1.0, alpha2=50.0, cutoff=0.3, distance="edges"), "distance"),
    ]:
        with pytest.raises(ValueError, match=word):
            repulsion(x, capsule, **kwargs)
    with pytest.raises(ValueError, match="squirmer_nodes"):
        repulsion(np.zeros(3), capsule, cutoff=0.3, **ALPHA)
    with pytest.raises(ValueError, match="squirmer_nodes"):
        repulsion(np.full((2, 3), np.nan), capsule, cutoff=0.3, **ALPHA)


# ---------------------------------------------------------------------------
# winding number
# ---------------------------------------------------------------------------

def test_winding_number_of_a_sphere_inside_outside_and_near_the_surface():
    R = 2.0
    mesh = icosphere(2, R)
    rng = np.random.default_rng(9)
    dirs = rng.normal(size=(100, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pin = dirs * rng.uniform(0.0, 0.9 * R, size=(100, 1))
    pout = dirs * rng.uniform(1.1 * R, 50.0 * R, size=(100, 1))
    np.testing.assert_allclose(winding_number(pin, mesh), 1.0, atol=1e-12)
    np.testing.assert_allclose(winding_number(pout, mesh), 0.0, atol=1e-12)
    # 1e-7 h either side of the faces, at centroids, on edges and near nodes
    h = mesh.mean_edge_length
    f = rng.choice(mesh.n_faces, size=60, replace=False)
    w = np.vstack([rng.dirichlet([2.0, 2.0, 2.0], size=20),
                   [[0.5, 0.5, 0.0]] * 20, [[0.98, 0.01, 0.01]] * 20])
    on = np.einsum("kc,kcd->kd", w, mesh.nodes[mesh.faces[f]])
    n = mesh.face_normals[f]
    np.testing.assert_allclose(winding_number(on - 1e-7 * h * n, mesh), 1.0, atol=1e-9)
    np.testing.assert_allclose(winding_number(on + 1e-7 * h * n, mesh), 0.0, atol=1e-9)
    assert inside(on - 1e-7 * h * n, mesh).all() and not inside(on + 1e-7 * h * n, mesh).any()


def _ray_cast_inside(points, mesh):
    """Ground truth for a star-shaped (radially perturbed) sphere: compare |x| with
    the surface radius along the ray from the origin through x (Moller-Trumbore)."""
    a = mesh.nodes[mesh.faces[:, 0]]
    e1 = mesh.nodes[mesh.faces[:, 1]] - a
    e2 = mesh.nodes[mesh.faces[:, 2]] - a
    out = np.empty(len(points), dtype=bool)
    for k, x in enumerate(points):
        u = x / np.linalg.norm(x)
        pv = np.cross(u, e2)
        det = np.einsum("md,md->m", e1, pv)
        tv = -a
        s = np.einsum("md,md->m", tv, pv) / det
        qv = np.cross(tv, e1)
        t = (qv @ u) / det
        hit = (s >= 0) & (t >= 0) & (s + t <= 1)
        r_surface = np.einsum("md,md->m", e2, qv)[hit] / det[hit]
        out[k] = np.linalg.norm(x) < r_surface.max()
    return out


def test_winding_number_on_a_crumpled_mesh():
    mesh = _perturbed_sphere(2, 1.0, 0.35, seed=10)      # spiky, still embedded
    assert mesh.topology.is_consistently_oriented
    rng = np.random.default_rng(11)
    dirs = rng.normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = dirs * rng.uniform(0.6, 1.4, size=(400, 1))  # all within the crumpled band
    truth = _ray_cast_inside(points, mesh)
    assert 100 < truth.sum() < 300
    w = winding_number(points, mesh)
    np.testing.assert_allclose(w, truth.astype(float), atol=1e-10)
    np.testing.assert_array_equal(inside(points, mesh), truth)
    # the naive test by the nearest triangle's normal errs here (docs/model.md section 7.7)
    _, face, _, closest = nearest_points_on_surface(points, mesh)
    naive = np.einsum("kd,kd->k", points - closest, mesh.face_normals[face]) < 0.0
    assert np.count_nonzero(naive != truth) >= 1


def test_min_surface_distance_against_the_closest_points():
    """The pruned search equals the minimum of the exact closest points, inside and outside."""
    rng = np.random.default_rng(7)
    mesh = icosphere(3, 4.0)
    mesh = mesh.with_nodes(mesh.nodes * (1.0 + 0.05 * rng.standard_normal((mesh.n_nodes, 1))))
    for scale in (0.5, 3.7, 4.3, 9.0):              # deep inside, near, just outside, far
        pts = scale * rng.standard_normal((5, 3)) / np.sqrt(3.0)
        dist, *_ = nearest_points_on_surface(pts, mesh)
        assert min_surface_distance(pts, mesh) == pytest.approx(dist.min(), abs=1e-12)
        assert min_surface_distance(pts[2:3], mesh) == pytest.approx(dist[2], abs=1e-12)
    with pytest.raises(ValueError, match="at least one point"):
        min_surface_distance(np.empty((0, 3)), mesh)
    with pytest.raises(ValueError, match="NaN"):
        min_surface_distance([[0.0, np.nan, 0.0]], mesh)


def test_node_distance_note_flags_capsule_triangles_coarser_than_the_squirmers():
    # the closed form of the edge ratio it uses: an icosphere's mean edge is 1.207 R / 2^L
    for level in (2, 3, 4, 5, 6):
        edge = icosphere(level, 4.0).mean_edge_length
        assert edge * 2**level / 4.0 == pytest.approx(1.207, rel=1e-2)
    paper, coarse = ((5, 4.0), (3, 1.0)), ((4, 4.0), (3, 1.0))
    assert node_distance_note("nodes", *paper) is None                  # ratio 1: the paper preset
    assert node_distance_note("surface", *coarse) is None
    note = node_distance_note("nodes", *coarse)                          # levels (4, 3): ratio 2
    assert "level 4" in note and "2 times" in note and 'distance = "surface"' in note
    assert NODE_DISTANCE_EDGE_RATIO == 1.5
    assert node_edge_ratio(*paper) == 1.0 and node_edge_ratio(*coarse) == 2.0
    assert node_distance_note("sphere", *coarse) is None
    assert node_distance_note("nodes", (3, 3.0), (2, 1.0)) is None       # 1.5: at the bound
    assert "1.6 times" in node_distance_note("nodes", (3, 3.2), (2, 1.0))


# ---------------------------------------------------------------------------
# the sphere law (distance = "sphere", docs/model.md section 5)
# ---------------------------------------------------------------------------

from capswim.contact import (SPHERE_REFERENCE_AREA, sphere_repulsion,  # noqa: E402
                             sphere_repulsion_magnitude)

PAPER = {"alpha1": 1000.0, "alpha2": 50.0}


def _wobbly_capsule(level=3, radius=4.0, seed=7):
    """A capsule sphere with its nodes displaced radially by a smooth field (a deformed membrane)."""
    mesh = icosphere(level, radius)
    x = mesh.nodes
    rng = np.random.default_rng(seed)
    k = rng.standard_normal(3)
    bump = 1.0 + 0.01 * np.sin(x @ k / radius)
    return mesh.with_nodes(x * bump[:, None])


def test_sphere_law_is_the_pair_force_as_a_pressure_on_any_mesh():
    """The load density on each node is F(r_i) / A_ref along the sphere's normal, at every
    capsule resolution, and F is the reference pair force's magnitude."""
    for level in (2, 3, 4):
        mesh = _wobbly_capsule(level)
        centre, a = np.array([2.85, 0.2, -0.1]), 1.0
        rep = sphere_repulsion(mesh, centre, a, cutoff=0.5, **PAPER)
        rel = mesh.nodes - centre
        dist = np.linalg.norm(rel, axis=1)
        r = dist - a
        hit = r <= 0.5
        assert 3 <= hit.sum() < mesh.n_nodes and rep.n_pairs == hit.sum()
        density = rep.on_capsule / mesh.mixed_areas[:, None]
        expected = (sphere_repulsion_magnitude(r, **PAPER) / SPHERE_REFERENCE_AREA)[:, None] \
            * rel / dist[:, None]
        np.testing.assert_allclose(density[hit], expected[hit], rtol=1e-12, atol=0)
        np.testing.assert_array_equal(rep.on_capsule[~hit], 0.0)
        assert rep.min_gap == pytest.approx(r.min(), rel=1e-15)
    r = np.array([1e-3, 0.05, 0.2])
    np.testing.assert_allclose(sphere_repulsion_magnitude(r, **PAPER),
                               repulsion_magnitude(r, **PAPER) * r, rtol=1e-13)


def test_sphere_law_force_is_continuous_through_contact():
    """F(r) is smooth through r = 0 (F(0) = alpha1) and grows for r < 0."""
    eps = np.array([-1e-9, -1e-12, 0.0, 1e-12, 1e-9])
    np.testing.assert_allclose(sphere_repulsion_magnitude(eps, **PAPER), 1000.0, rtol=1e-7)
    f = sphere_repulsion_magnitude(np.linspace(-0.05, 0.3, 200), **PAPER)
    assert np.all(np.diff(f) < 0)                 # monotone: harder the closer
    slope = (sphere_repulsion_magnitude(1e-6, **PAPER) - 1000.0) / 1e-6
    assert slope == pytest.approx(-0.5 * 1000.0 * 50.0, rel=1e-4)    # F'(0) = -alpha1 alpha2 / 2


def test_sphere_law_balances_force_and_moment():
    mesh = _wobbly_capsule(3)
    centre = np.array([2.8, 0.5, 0.1])
    rep = sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, **PAPER)
    force, moment = rep.squirmer_load(np.zeros((0, 3)), centre)
    total = np.abs(rep.on_capsule).sum()
    assert total > 10.0
    np.testing.assert_allclose(force, -rep.on_capsule.sum(axis=0), rtol=0, atol=1e-12 * total)
    assert np.linalg.norm(moment) < 1e-13 * total            # radial forces: no moment
    # the capsule side's moment about the centre vanishes too (each force along its radius)
    np.testing.assert_allclose(np.cross(mesh.nodes - centre, rep.on_capsule).sum(axis=0), 0.0,
                               atol=1e-12 * total)


def test_sphere_law_changes_in_proportion_to_a_displacement():
    """The displacement test (docs/model.md 7.8): the change of the capsule load under a
    displacement eps of the squirmer falls like eps from 1e-2 to 1e-6, with no jump."""
    mesh = _wobbly_capsule(3)
    centre = np.array([2.85, 0.2, 0.1])
    direction = np.array([0.6, 0.7, -0.39])
    direction /= np.linalg.norm(direction)
    base = sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, **PAPER).on_capsule
    eps = np.logspace(-6, -2, 9)
    change = [np.abs(sphere_repulsion(mesh, centre + e * direction, 1.0, cutoff=0.5,
                                      **PAPER).on_capsule - base).max() for e in eps]
    slope = np.polyfit(np.log(eps), np.log(change), 1)[0]
    assert 0.97 < slope < 1.03
    ratio = np.array(change) / eps
    assert ratio.max() / ratio.min() < 1.2


def test_sphere_law_reference_area_is_the_paper_capsule_nodal_area():
    """At the reference resolution (capsule level 5, a_c = 4 a_s) the capsule's mean nodal
    area is A_ref to 0.3 %: each capsule node feels the reference work's pair force."""
    mesh = icosphere(5, 4.0)
    assert 1.002 < mesh.mixed_areas.mean() / SPHERE_REFERENCE_AREA < 1.003
    assert SPHERE_REFERENCE_AREA == pytest.approx(icosphere(3, 1.0).area / 642, rel=0.01)


def test_sphere_law_bad_arguments():
    mesh = icosphere(2, 4.0)
    with pytest.raises(ValueError, match="centre"):
        sphere_repulsion(mesh, mesh.nodes[0], 1.0, cutoff=0.5, **PAPER)
    with pytest.raises(ValueError, match="radius"):
        sphere_repulsion(mesh, np.zeros(3), 0.0, cutoff=0.5, **PAPER)
    rep = sphere_repulsion(mesh, np.zeros(3), 1.0, cutoff=0.5, alpha1=0.0, alpha2=50.0)
    assert rep.n_pairs == 0 and rep.min_gap == pytest.approx(3.0, rel=0.05)

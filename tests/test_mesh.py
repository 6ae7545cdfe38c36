"""Icosphere counts, topology, orientation and the convergence of area and volume."""

import numpy as np
import pytest

from capswim import icosphere
from capswim.mesh import Mesh, barycentric_areas, enclosed_volume, mixed_areas, volume_gradient


@pytest.mark.parametrize("level", range(0, 6))
def test_counts_closed_oriented_euler(level):
    m = icosphere(level)
    assert m.n_nodes == 10 * 4**level + 2
    assert m.n_faces == 20 * 4**level
    t = m.topology
    assert t.is_closed
    assert t.is_consistently_oriented
    assert t.euler_characteristic == 2
    assert len(t.edges) == 30 * 4**level
    # valence: twelve five-valent nodes, the rest six-valent
    assert np.sum(t.valence == 5) == 12
    assert np.all((t.valence == 5) | (t.valence == 6))


def test_paper_levels():
    assert (icosphere(3).n_nodes, icosphere(3).n_faces) == (642, 1280)
    assert (icosphere(5).n_nodes, icosphere(5).n_faces) == (10242, 20480)


def test_outward_orientation_and_nodes_on_sphere():
    m = icosphere(3, radius=2.5, center=(1.0, -2.0, 0.5))
    r = np.linalg.norm(m.nodes - [1.0, -2.0, 0.5], axis=1)
    np.testing.assert_allclose(r, 2.5, rtol=1e-14)
    outward = np.einsum("md,md->m", m.face_normals, m.face_centroids - [1.0, -2.0, 0.5])
    assert np.all(outward > 0)
    assert m.volume > 0
    np.testing.assert_allclose(m.centroid, [1.0, -2.0, 0.5], atol=1e-12)


def test_area_and_volume_converge_at_second_order():
    levels = np.arange(2, 6)
    h, ea, ev = [], [], []
    for L in levels:
        m = icosphere(int(L), radius=4.0)
        h.append(m.mean_edge_length)
        ea.append(abs(m.area - 4 * np.pi * 16) / (4 * np.pi * 16))
        ev.append(abs(m.volume - 4 / 3 * np.pi * 64) / (4 / 3 * np.pi * 64))
    slope_a = np.polyfit(np.log(h), np.log(ea), 1)[0]
    slope_v = np.polyfit(np.log(h), np.log(ev), 1)[0]
    assert 1.9 < slope_a < 2.1, slope_a
    assert 1.9 < slope_v < 2.1, slope_v
    assert ea[-1] < 5e-4 and ev[-1] < 1e-3


def test_nodal_areas_partition_the_surface():
    m = icosphere(3)
    np.testing.assert_allclose(m.barycentric_areas.sum(), m.area, rtol=1e-13)
    np.testing.assert_allclose(m.mixed_areas.sum(), m.area, rtol=1e-13)
    np.testing.assert_allclose(barycentric_areas(m.nodes, m.faces), m.barycentric_areas)
    np.testing.assert_allclose(mixed_areas(m.nodes, m.faces), m.mixed_areas)
    assert enclosed_volume(m.nodes, m.faces) == pytest.approx(m.volume)


def test_mixed_area_obtuse_rule():
    # a single obtuse triangle: the obtuse corner gets half the area, the others a quarter
    nodes = np.array([[0.0, 0, 0], [4.0, 0, 0], [2.0, 0.5, 0]])
    faces = np.array([[0, 1, 2]])
    from capswim.mesh import mixed_area_shares
    s = mixed_area_shares(nodes, faces)[0]
    area = 0.5 * 4 * 0.5
    np.testing.assert_allclose(s, [area / 4, area / 4, area / 2])
    # an equilateral triangle: thirds
    nodes = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    s = mixed_area_shares(nodes, faces)[0]
    np.testing.assert_allclose(s, np.full(3, np.sqrt(3) / 4 / 3), rtol=1e-13)


def test_one_rings_and_vertex_faces():
    m = icosphere(2)
    t = m.topology
    for i in [0, 5, 100]:
        faces = t.faces_of(i)
        assert np.all(np.any(m.faces[faces] == i, axis=1))
        ring = set(np.unique(m.faces[faces])) - {i}
        assert ring == set(t.one_ring(i))
        assert len(faces) == t.valence[i]
    # every edge's two faces contain both of its nodes
    ef = t.edge_faces
    for k in [0, 17, 300]:
        a, b = t.edges[k]
        for f in ef[k]:
            assert a in m.faces[f] and b in m.faces[f]


def test_with_nodes_shares_topology():
    m = icosphere(2)
    d = m.with_nodes(m.nodes * 2.0)
    assert d.topology is m.topology
    assert d.area == pytest.approx(4 * m.area)
    with pytest.raises(ValueError, match="nodes"):
        m.with_nodes(m.nodes[:-1])


@pytest.mark.parametrize("bad,match", [
    (dict(level=-1), "level"), (dict(level=2.5), "level"), (dict(level=True), "level"),
    (dict(level=2, radius=-1.0), "radius"), (dict(level=2, radius=float("nan")), "radius"),
    (dict(level=2, center=(0, 0)), "center"),
])
def test_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        icosphere(**bad)


def test_bad_mesh_arrays():
    with pytest.raises(ValueError, match="nodes"):
        Mesh(np.zeros((4, 2)), np.zeros((1, 3), dtype=int))
    with pytest.raises(ValueError, match="faces"):
        Mesh(np.zeros((4, 3)), np.array([[0, 1, 7]]))
    with pytest.raises(ValueError, match="NaN"):
        Mesh(np.full((4, 3), np.nan), np.array([[0, 1, 2]]))


def test_cached_geometry_kernels_equal_the_numpy_functions_on_a_distorted_mesh():
    from capswim.mesh import face_area_vectors, mixed_area_shares, scatter_corners
    m = icosphere(3)
    x = m.nodes + np.random.default_rng(3).normal(size=m.nodes.shape) * 0.4 * m.mean_edge_length
    d = m.with_nodes(x)
    shares = mixed_area_shares(x, m.faces)
    avec = face_area_vectors(x, m.faces)
    # the distortion makes many faces obtuse, so both branches are compared
    assert np.mean(np.isclose(shares.max(1), 0.5 * np.linalg.norm(avec, axis=1))) > 0.05
    np.testing.assert_allclose(d.mixed_area_shares, shares, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d.face_area_vectors, avec, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d.face_areas, np.linalg.norm(avec, axis=1), rtol=1e-13)
    np.testing.assert_allclose(d.face_centroids, x[m.faces].mean(axis=1), rtol=1e-13, atol=1e-15)
    # the node kernel: the corner sums of scatter_corners, and their normalised area vectors
    np.testing.assert_allclose(d.mixed_areas, scatter_corners(m.faces, shares, m.n_nodes),
                               rtol=1e-12)
    summed = scatter_corners(m.faces, np.repeat(avec[:, None, :], 3, axis=1), m.n_nodes)
    np.testing.assert_allclose(d.vertex_normals, summed / np.linalg.norm(summed, axis=1)[:, None],
                               rtol=1e-12, atol=1e-14)


def test_longest_edge():
    m = icosphere(2)
    x = m.nodes + np.random.default_rng(4).normal(size=m.nodes.shape) * 0.05
    d = m.with_nodes(x)
    assert d.longest_edge == pytest.approx(d.edge_lengths.max(), rel=1e-14)


def test_volume_gradient_is_the_exact_derivative_of_the_enclosed_volume():
    rng = np.random.default_rng(7)
    mesh = icosphere(2, radius=4.0)
    nodes = mesh.nodes * (1 + 0.2 * rng.standard_normal((mesh.n_nodes, 1))) \
        + 0.1 * rng.standard_normal(mesh.nodes.shape)
    g = volume_gradient(nodes, mesh.faces)
    # V is a cubic in x: the five-point difference along any direction is exact
    def vol(s):
        return enclosed_volume(nodes + s * v, mesh.faces)

    for _ in range(5):
        v = rng.standard_normal(nodes.shape)
        eps = 1e-3
        fd = (8 * (vol(eps) - vol(-eps)) - (vol(2 * eps) - vol(-2 * eps))) / (12 * eps)
        assert np.einsum("nd,nd->", g, v) == pytest.approx(fd, rel=1e-9)
    # a uniform translation does not change the volume; a dilation by s scales it by s^3
    assert np.abs(g.sum(axis=0)).max() < 1e-12 * np.abs(g).max()
    assert np.einsum("nd,nd->", g, nodes) == pytest.approx(3 * enclosed_volume(nodes, mesh.faces),
                                                           rel=1e-12)


def test_what_other_modules_build_once_lives_on_the_topology():
    """One cache mechanism: stencils and rings are kept in the topology's own store (shared by
    a mesh's deformed copies, gone with it), not in module-level dictionaries."""
    import ast
    from pathlib import Path

    import capswim
    from capswim.bending_fit import padded_two_ring, two_ring
    from capswim.subdivision import loop_stencil

    mesh = icosphere(2)
    moved = mesh.with_nodes(mesh.nodes * 1.1)
    assert two_ring(moved.topology) is two_ring(mesh.topology)
    assert loop_stencil(moved.topology) is loop_stencil(mesh.topology)
    padded_two_ring(mesh.topology)
    assert {("two_ring",), ("ring_weights",), ("padded_two_ring",), ("loop_stencil", 3)} \
        <= set(mesh.topology.derived)
    assert two_ring(icosphere(2).topology) is not two_ring(mesh.topology)
    for path in Path(capswim.__file__).parent.rglob("*.py"):
        names = {n.id if isinstance(n, ast.Name) else n.attr
                 for n in ast.walk(ast.parse(path.read_text()))
                 if isinstance(n, (ast.Name, ast.Attribute))}
        assert "WeakKeyDictionary" not in names, path

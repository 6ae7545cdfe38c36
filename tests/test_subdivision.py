"""Loop subdivision stencils (docs/model.md section 2).

Stam's regular basis (partition of unity, linear precision on the lattice
the control nodes are assumed to sit on, the limit mask at a corner), the
refinement identity that ties the basis to the Loop rules (a patch evaluated
directly equals its child patch after one Loop step), continuity of the
limit surface between a patch at a five-valent node (evaluated by
subdivision) and its regular neighbour, and the stencil of a whole icosphere.
"""

import numpy as np
import pytest

from capswim import icosphere
from capswim.mesh import Mesh
from capswim.subdivision import (
    _STAM_LATTICE,
    _child,
    _irregular_weights,
    _opposite,
    _regular_patch,
    _subdivide,
    loop_stencil,
    regular_basis,
)

RNG_POINTS = np.random.default_rng(3).uniform(0.0, 1.0, (20, 2))
POINTS = RNG_POINTS[RNG_POINTS.sum(axis=1) < 1.0]


def lattice_mesh(radius=5):
    """A flat hexagonal patch of the regular triangular lattice, ``(nodes, faces, index)``.

    ``index[(a, b)]`` is the node at lattice coordinates ``(a, b)``, position
    ``a e1 + b e2`` with ``e1 = (1, 0)``, ``e2 = (1/2, sqrt(3)/2)``.
    """
    keys = [(a, b) for a in range(-radius, radius + 1) for b in range(-radius, radius + 1)
            if abs(a + b) <= radius]
    index = {k: i for i, k in enumerate(keys)}
    faces = []
    for (a, b) in keys:
        for tri in (((a, b), (a + 1, b), (a, b + 1)), ((a + 1, b), (a + 1, b + 1), (a, b + 1))):
            if all(p in index for p in tri):
                faces.append(tuple(index[p] for p in tri))
    xy = np.array([[a + 0.5 * b, np.sqrt(3) / 2 * b] for a, b in keys])
    return xy, faces, index


def test_regular_basis_partition_of_unity_and_linear_precision():
    for v, w in POINTS:
        N = regular_basis(v, w)
        np.testing.assert_allclose(N[0].sum(), 1.0, rtol=0, atol=1e-14)
        np.testing.assert_allclose(N[1:].sum(axis=1), 0.0, atol=1e-13)
        # the lattice coordinates of the 12 control nodes reproduce (v, w) and its derivatives
        lat = np.array(_STAM_LATTICE, dtype=float)
        np.testing.assert_allclose(N[0] @ lat, [v, w], atol=1e-14)
        np.testing.assert_allclose(N[1] @ lat, [1, 0], atol=1e-13)
        np.testing.assert_allclose(N[2] @ lat, [0, 1], atol=1e-13)
        np.testing.assert_allclose(N[3:] @ lat, 0.0, atol=1e-13)


def test_regular_basis_at_a_corner_is_the_loop_limit_mask():
    """Limit position of a valence-6 node: 1/2 itself, 1/12 each neighbour (Loop 1987)."""
    N = regular_basis(0.0, 0.0)[0]
    lat = [tuple(p) for p in _STAM_LATTICE]
    expected = np.zeros(12)
    expected[lat.index((0, 0))] = 0.5
    for d in ((1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)):
        expected[lat.index(d)] = 1 / 12
    np.testing.assert_allclose(N, expected, atol=1e-15)


def test_regular_patch_follows_the_lattice():
    xy, faces, index = lattice_mesh(3)
    opp = _opposite(faces)
    patch = _regular_patch(opp, index[(0, 0)], index[(1, 0)], index[(0, 1)])
    assert patch == [index[k] for k in _STAM_LATTICE]
    # a corner on the rim has no closed ring: no regular patch
    assert _regular_patch(opp, index[(3, 0)], index[(3, -1)] if (3, -1) in index else
                          index[(2, 1)], index[(2, 0)]) is None


def test_a_patch_equals_its_children_after_one_loop_step():
    """The box-spline patch is the limit of Loop subdivision: evaluating the coarse
    patch at (u, v, w), or the child that holds the point after one Loop step at
    the mapped coordinates, gives the same position and derivatives (times the
    child's Jacobian +-2). Checks Stam's 12 polynomials, their order and the
    Loop rules of :func:`_subdivide` together."""
    xy, faces, index = lattice_mesh(5)
    rng = np.random.default_rng(7)
    x = np.column_stack([xy, rng.standard_normal(len(xy))]) + 0.1 * rng.standard_normal((len(xy), 3))
    tri = (index[(0, 0)], index[(1, 0)], index[(0, 1)])
    coarse = _regular_patch(_opposite(faces), *tri)
    fine_faces, weights, valid, mid = _subdivide(faces, np.eye(len(xy)), np.ones(len(xy), bool))
    fine_opp = _opposite(fine_faces)
    fine_x = weights @ x
    seen = set()
    for v, w in POINTS:
        uvw = (1 - v - w, v, w)
        child, (u2, v2, w2), scale = _child(tri, uvw, mid)
        seen.add(child)
        fine = _regular_patch(fine_opp, *child)
        assert fine is not None and valid[fine].all()
        direct = regular_basis(v, w) @ x[coarse]
        refined = regular_basis(v2, w2) @ fine_x[fine]
        factors = np.array([1, scale, scale, scale**2, scale**2, scale**2])[:, None]
        np.testing.assert_allclose(refined * factors, direct, rtol=0,
                                   atol=1e-12 * np.abs(direct).max())
    assert len(seen) == 4, "the points visit all four children"


def test_limit_surface_is_c1_across_an_edge_of_a_five_valent_patch():
    """Along the edge between a triangle at a five-valent node (evaluated by
    subdivision) and its regular neighbour, the tangent along the edge agrees
    and so do the normals: the two evaluations are of one C1 surface."""
    mesh = icosphere(2)
    rng = np.random.default_rng(8)
    x = mesh.nodes * (1 + 0.05 * rng.standard_normal((mesh.n_nodes, 1)))
    topo = mesh.topology
    faces = [tuple(int(p) for p in f) for f in mesh.faces]
    opp = _opposite(faces)
    node = int(np.flatnonzero(topo.valence == 5)[0])
    a, b, c = next(f for f in faces if f[0] == node or f[1] == node or f[2] == node)
    k = (a, b, c).index(node)
    tri = tuple((a, b, c)[(k + j) % 3] for j in range(3))          # starts at the node
    s = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    points = np.column_stack([np.zeros_like(s), s, 1 - s])           # on edge tri[1] -> tri[2]
    w, support = _irregular_weights(faces, topo, node, tri, points)
    d_irr = np.einsum("qrk,kd->qrd", w, x[support])                  # x_v, x_w, ...
    t_irr = d_irr[:, 0] - d_irr[:, 1]                                # d/ds along the edge
    n_irr = np.cross(d_irr[:, 0], d_irr[:, 1])
    # the neighbour across the edge, (tri[2], tri[1], far): the point has weights (1 - s, s, 0)
    far = opp[(tri[2], tri[1])]
    patch = _regular_patch(opp, tri[2], tri[1], far)
    for q, sq in enumerate(s):
        N = regular_basis(sq, 0.0)
        d1, d2 = N[1] @ x[patch], N[2] @ x[patch]
        np.testing.assert_allclose(d1, t_irr[q], rtol=0, atol=1e-12 * np.abs(d1).max())
        n_reg = np.cross(d1, d2)
        cos = n_reg @ n_irr[q] / (np.linalg.norm(n_reg) * np.linalg.norm(n_irr[q]))
        np.testing.assert_allclose(cos, 1.0, rtol=0, atol=1e-12)
    assert len(support) <= 11, "a valence-5 patch has N + 6 control nodes"


def test_stencil_of_an_icosphere():
    mesh = icosphere(3)
    st = loop_stencil(mesh.topology, order=3)
    assert loop_stencil(mesh.topology, order=3) is st, "cached per topology"
    assert st.nodes.shape == (mesh.n_faces, 12)
    assert st.weights.shape == (1 + 60, 3, 12, 5)                    # 5 patches at 12 nodes
    assert np.count_nonzero(st.table) == 60
    np.testing.assert_allclose(st.quad_weights.sum(), 0.5, rtol=1e-14)
    # a valence-5 patch has N + 6 = 11 control nodes, a regular one 12
    used = np.abs(st.weights).max(axis=(1, 3)) > 0
    assert used[0].all() and np.all(used[1:].sum(axis=1) == 11)
    # derivative weights sum to zero (translations move nothing)
    np.testing.assert_allclose(st.weights.sum(axis=2), 0.0, atol=1e-12)


def test_stencil_rejects_what_it_cannot_evaluate():
    with pytest.raises(ValueError, match="extraordinary corners"):
        loop_stencil(icosphere(0).topology)
    with pytest.raises(ValueError, match="order"):
        loop_stencil(icosphere(1).topology, order=2)
    xy, faces, _ = lattice_mesh(2)
    open_mesh = Mesh(np.column_stack([xy, np.zeros(len(xy))]), np.array(faces))
    with pytest.raises(ValueError, match="closed"):
        loop_stencil(open_mesh.topology)

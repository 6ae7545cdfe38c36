"""Loop subdivision surface of a closed triangle mesh: evaluation stencils.

docs/model.md section 2. The P1 mesh of the membrane is read as the control
net of a Loop subdivision surface (Loop 1987). Its limit surface is, on every
triangle, a smooth patch ``x(v, w) = sum_k N_k(v, w) x_k`` over the control
nodes ``x_k`` near the triangle, with ``(v, w)`` the barycentric weights of
the triangle's second and third corner (``u = 1 - v - w`` the first's):

- a *regular* triangle (its three corners have six neighbours each) is a
  quartic box-spline patch over the 12 nodes of its corners' one-rings, with
  the 12 basis functions of Stam (1998), appendix;
- a triangle touching an extraordinary node (valence other than 6; the twelve
  five-valent nodes of an icosphere) is evaluated by Loop subdivision of a
  local patch around that node until the evaluation point lies in a regular
  sub-triangle (Stam's exact evaluation, with the matrix powers applied
  explicitly: a point at a fixed distance from the node needs a fixed, small
  number of subdivisions).

Either way every evaluation point gets fixed weights on at most 12 control
nodes for the position derivatives ``x_v, x_w, x_vv, x_vw, x_ww`` (in the
parameters of the coarse triangle). :func:`loop_stencil` builds them once per
topology for a triangle quadrature rule; the limit surface never exists as a
mesh of its own. The control nodes are the P1 mesh's nodes, so forces
computed as gradients with respect to them act on the nodes the membrane and
the single layer use.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .mesh import Topology

__all__ = ["LoopStencil", "loop_stencil", "regular_basis", "QUADRATURE_RULES"]

# Stam (1998): the 12 box-spline basis functions of a regular patch, each
# (1/12) sum coef u^a v^b w^c, listed as (coef, a, b, c).
_STAM_TERMS = (
    ((1, 4, 0, 0), (2, 3, 1, 0)),
    ((1, 4, 0, 0), (2, 3, 0, 1)),
    ((1, 4, 0, 0), (2, 3, 0, 1), (6, 3, 1, 0), (6, 2, 1, 1), (12, 2, 2, 0), (6, 1, 2, 1),
     (6, 1, 3, 0), (2, 0, 3, 1), (1, 0, 4, 0)),
    ((6, 4, 0, 0), (24, 3, 0, 1), (24, 2, 0, 2), (8, 1, 0, 3), (1, 0, 0, 4), (24, 3, 1, 0),
     (60, 2, 1, 1), (36, 1, 1, 2), (6, 0, 1, 3), (24, 2, 2, 0), (36, 1, 2, 1), (12, 0, 2, 2),
     (8, 1, 3, 0), (6, 0, 3, 1), (1, 0, 4, 0)),
    ((1, 4, 0, 0), (6, 3, 0, 1), (12, 2, 0, 2), (6, 1, 0, 3), (1, 0, 0, 4), (2, 3, 1, 0),
     (6, 2, 1, 1), (6, 1, 1, 2), (2, 0, 1, 3)),
    ((2, 1, 3, 0), (1, 0, 4, 0)),
    ((1, 4, 0, 0), (6, 3, 0, 1), (12, 2, 0, 2), (6, 1, 0, 3), (1, 0, 0, 4), (8, 3, 1, 0),
     (36, 2, 1, 1), (36, 1, 1, 2), (8, 0, 1, 3), (24, 2, 2, 0), (60, 1, 2, 1), (24, 0, 2, 2),
     (24, 1, 3, 0), (24, 0, 3, 1), (6, 0, 4, 0)),
    ((1, 4, 0, 0), (8, 3, 0, 1), (24, 2, 0, 2), (24, 1, 0, 3), (6, 0, 0, 4), (6, 3, 1, 0),
     (36, 2, 1, 1), (60, 1, 1, 2), (24, 0, 1, 3), (12, 2, 2, 0), (36, 1, 2, 1), (24, 0, 2, 2),
     (6, 1, 3, 0), (8, 0, 3, 1), (1, 0, 4, 0)),
    ((2, 1, 0, 3), (1, 0, 0, 4)),
    ((2, 0, 3, 1), (1, 0, 4, 0)),
    ((2, 1, 0, 3), (1, 0, 0, 4), (6, 1, 1, 2), (6, 0, 1, 3), (6, 1, 2, 1), (12, 0, 2, 2),
     (2, 1, 3, 0), (6, 0, 3, 1), (1, 0, 4, 0)),
    ((1, 0, 0, 4), (2, 0, 1, 3)),
)

# Where Stam's 12 control nodes sit on the triangular lattice spanned by the
# patch's edges: corner u at (0, 0), corner v at (1, 0), corner w at (0, 1)
# (found from the linear precision of the basis, checked in the tests).
_STAM_LATTICE = ((0, -1), (-1, 0), (1, -1), (0, 0), (-1, 1), (2, -1),
                 (1, 0), (0, 1), (-1, 2), (2, 0), (1, 1), (0, 2))

#: Symmetric triangle rules on the reference triangle (area 1/2): barycentric
#: points (Q, 3) and weights (Q,) summing to 1/2 (Dunavant 1985).
QUADRATURE_RULES = {
    1: (np.array([[1 / 3, 1 / 3, 1 / 3]]), np.array([0.5])),
    3: (np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]]),
        np.full(3, 1 / 6)),
    6: (np.array([[0.108103018168070, 0.445948490915965, 0.445948490915965],
                  [0.445948490915965, 0.108103018168070, 0.445948490915965],
                  [0.445948490915965, 0.445948490915965, 0.108103018168070],
                  [0.816847572980459, 0.091576213509771, 0.091576213509771],
                  [0.091576213509771, 0.816847572980459, 0.091576213509771],
                  [0.091576213509771, 0.091576213509771, 0.816847572980459]]),
        0.5 * np.array([0.223381589678011] * 3 + [0.109951743655322] * 3)),
}


def regular_basis(v: float, w: float) -> np.ndarray:
    """Stam's 12 basis functions and their derivatives at ``(v, w)``, ``(6, 12)``.

    Rows: ``N, N_v, N_w, N_vv, N_vw, N_ww`` (``u = 1 - v - w`` eliminated);
    columns in the order of ``_STAM_LATTICE``.
    """
    u = 1.0 - v - w

    def mono(a, b, c, du, dv, dw):
        # d^(du+dv+dw) (u^a v^b w^c) / du^du dv^dv dw^dw, treating u, v, w as independent
        coef = 1.0
        for p, k in ((a, du), (b, dv), (c, dw)):
            for j in range(k):
                coef *= p - j
        if coef == 0.0:
            return 0.0
        return coef * u ** (a - du) * v ** (b - dv) * w ** (c - dw)

    # total derivatives with u = 1 - v - w: d/dv = D_v - D_u, d/dw = D_w - D_u
    first = {"v": ((0, 1, 0, 1), (1, 0, 0, -1)), "w": ((0, 0, 1, 1), (1, 0, 0, -1))}
    out = np.zeros((6, 12))
    for i, terms in enumerate(_STAM_TERMS):
        for coef, a, b, c in terms:
            out[0, i] += coef * mono(a, b, c, 0, 0, 0)
            for row, dirs in ((1, "v"), (2, "w")):
                for du, dv, dw, s in first[dirs]:
                    out[row, i] += s * coef * mono(a, b, c, du, dv, dw)
            for row, (d1, d2) in ((3, ("v", "v")), (4, ("v", "w")), (5, ("w", "w"))):
                for du1, dv1, dw1, s1 in first[d1]:
                    for du2, dv2, dw2, s2 in first[d2]:
                        out[row, i] += s1 * s2 * coef * mono(a, b, c, du1 + du2, dv1 + dv2,
                                                             dw1 + dw2)
    return out / 12.0


# ---------------------------------------------------------------------------
# topology walks
# ---------------------------------------------------------------------------

def _opposite(faces) -> dict:
    """``{(i, j): k}`` for every face ``(i, j, k)`` and its cyclic rotations."""
    opp = {}
    for a, b, c in faces:
        opp[(a, b)] = c
        opp[(b, c)] = a
        opp[(c, a)] = b
    return opp


def _rot60(d):
    """Lattice direction turned by +60 degrees (counter-clockwise seen from outside)."""
    return (-d[1], d[0] + d[1])


def _regular_patch(opp: dict, a: int, b: int, c: int):
    """The 12 control nodes of the regular triangle ``(a, b, c)`` in Stam's order, or None.

    None when a corner's one-ring is not a closed ring of six in ``opp``.
    """
    pos = {(0, 0): a, (1, 0): b, (0, 1): c}
    for p, node, q, d in (((0, 0), a, b, (1, 0)), ((1, 0), b, a, (-1, 0)),
                          ((0, 1), c, a, (0, -1))):
        for _ in range(6):
            key = (p[0] + d[0], p[1] + d[1])
            if pos.setdefault(key, q) != q:
                return None
            nxt = opp.get((node, q))
            if nxt is None:
                return None
            q, d = nxt, _rot60(d)
        if q != pos[(p[0] + d[0], p[1] + d[1])]:
            return None                                      # ring longer than six
    if len(pos) != 12 or len(set(pos.values())) != 12:
        return None
    return [pos[k] for k in _STAM_LATTICE]


def _valence(faces, n):
    return np.bincount(np.asarray(faces).ravel(), minlength=n)


# ---------------------------------------------------------------------------
# local Loop subdivision with weights on the original control nodes
# ---------------------------------------------------------------------------

def _loop_beta(n: int) -> float:
    return (0.625 - (0.375 + 0.25 * np.cos(2 * np.pi / n)) ** 2) / n


def _subdivide(faces, weights, valid):
    """One Loop step of a local (open) mesh, carrying weights on the original nodes.

    ``faces`` list of (a, b, c); ``weights (n, K)`` row ``i`` writes node ``i``
    in the original control nodes; ``valid (n,)`` whether that row is exact
    (its stencil lay inside the local mesh). Returns the refined faces,
    weights, validity and ``mid`` mapping an undirected edge to its new node.
    """
    opp = _opposite(faces)
    n = len(weights)
    ring = [[] for _ in range(n)]
    for (i, j) in opp:
        ring[i].append(j)
    rows, ok = [], []
    for i in range(n):
        nb = sorted(set(ring[i]))
        closed = all((j, i) in opp for j in nb)
        beta = _loop_beta(len(nb)) if nb else 0.0
        rows.append((1 - len(nb) * beta) * weights[i] + beta * sum(weights[j] for j in nb))
        ok.append(closed and valid[i] and all(valid[j] for j in nb))
    mid = {}
    for (i, j), k in opp.items():
        key = (min(i, j), max(i, j))
        if key in mid:
            continue
        l = opp.get((j, i))
        mid[key] = len(rows)
        if l is None:
            rows.append(0.5 * (weights[i] + weights[j]))
            ok.append(False)
        else:
            rows.append(0.375 * (weights[i] + weights[j]) + 0.125 * (weights[k] + weights[l]))
            ok.append(valid[i] and valid[j] and valid[k] and valid[l])
    new_faces = []
    for a, b, c in faces:
        ab, bc, ca = (mid[(min(p, q), max(p, q))] for p, q in ((a, b), (b, c), (c, a)))
        new_faces += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (bc, ca, ab)]
    return new_faces, np.array(rows), np.array(ok), mid


def _crop(faces, weights, valid, centre, rings):
    """Keep the faces whose nodes lie within ``rings`` edges of ``centre``; renumber."""
    nb = [set() for _ in range(len(weights))]
    for a, b, c in faces:
        nb[a] |= {b, c}
        nb[b] |= {a, c}
        nb[c] |= {a, b}
    dist = {centre: 0}
    frontier = [centre]
    for r in range(1, rings + 1):
        frontier = [j for i in frontier for j in nb[i] if j not in dist]
        for j in frontier:
            dist[j] = r
    keep = [f for f in faces if all(p in dist for p in f)]
    used = sorted({p for f in keep for p in f})
    new = {p: k for k, p in enumerate(used)}
    return ([tuple(new[p] for p in f) for f in keep], weights[used], valid[used], new)


def _child(tri, uvw, mid):
    """The sub-triangle of ``tri`` holding barycentric ``uvw``; its coordinates and Jacobian sign."""
    a, b, c = tri
    u, v, w = uvw
    ab, bc, ca = (mid[(min(p, q), max(p, q))] for p, q in ((a, b), (b, c), (c, a)))
    if u > 0.5:
        return (a, ab, ca), (2 * u - 1, 2 * v, 2 * w), 2.0
    if v >= 0.5:
        return (ab, b, bc), (2 * u, 2 * v - 1, 2 * w), 2.0
    if w >= 0.5:
        return (ca, bc, c), (2 * u, 2 * v, 2 * w - 1), 2.0
    return (bc, ca, ab), (1 - 2 * u, 1 - 2 * v, 1 - 2 * w), -2.0


_RINGS = 4          # local mesh kept around an extraordinary node at every depth
_MAX_DEPTH = 40


def _irregular_weights(faces_all, topology: Topology, node: int, tri, points):
    """Weights ``(Q, 5, K)`` and the ``K`` global nodes for a triangle at extraordinary ``node``.

    ``tri`` the triangle's corners starting at ``node``; ``points (Q, 3)``
    barycentric w.r.t. ``tri``. Rows ``x_v, x_w, x_vv, x_vw, x_ww``.
    """
    # the local mesh: the faces within _RINGS edges of the node
    nb_ptr, nb = topology.neighbors_ptr, topology.neighbors
    dist = {node: 0}
    frontier = [node]
    for r in range(1, _RINGS + 1):
        frontier = [int(j) for i in frontier for j in nb[nb_ptr[i]:nb_ptr[i + 1]]
                    if int(j) not in dist]
        for j in frontier:
            dist.setdefault(j, r)
    glob = sorted(dist)
    loc = {g: k for k, g in enumerate(glob)}
    faces = [tuple(loc[p] for p in f) for f in faces_all if all(p in dist for p in f)]
    weights = np.eye(len(glob))
    valid = np.ones(len(glob), dtype=bool)            # control nodes are exact by definition
    out = np.zeros((len(points), 5, len(glob)))
    pending = [(q, tuple(loc[p] for p in tri), tuple(points[q]), 1.0) for q in range(len(points))]
    centre = loc[node]
    for _ in range(_MAX_DEPTH):
        if not pending:
            break
        faces, weights, valid, mid = _subdivide(faces, weights, valid)
        opp = _opposite(faces)
        still = []
        for q, t, uvw, scale in pending:
            t2, uvw2, s = _child(t, uvw, mid)
            scale2 = scale * s
            if t2[0] == centre:
                still.append((q, t2, uvw2, scale2))
                continue
            patch = _regular_patch(opp, *t2)
            if patch is None or not valid[patch].all():
                raise RuntimeError("Loop evaluation: a regular sub-patch left the local mesh")
            basis = regular_basis(uvw2[1], uvw2[2])
            factors = np.array([scale2, scale2, scale2**2, scale2**2, scale2**2])
            out[q] = (basis[1:] * factors[:, None]) @ weights[patch]
        pending = still
        faces, weights, valid, remap = _crop(faces, weights, valid, centre, _RINGS + 1)
        centre = remap[centre]
        pending = [(q, tuple(remap[p] for p in t), uvw, sc) for q, t, uvw, sc in pending]
    if pending:
        raise RuntimeError("Loop evaluation: a quadrature point too close to an extraordinary node")
    support = np.flatnonzero(np.abs(out).max(axis=(0, 1)) > 1e-13 * np.abs(out).max())
    return out[:, :, support], np.asarray(glob)[support]


# ---------------------------------------------------------------------------
# the stencil of a whole mesh
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class LoopStencil:
    """Evaluation weights of the Loop limit surface at a quadrature rule, per triangle.

    Attributes
    ----------
    nodes : (M, 12) int64
        Control nodes of each triangle's patch (unused slots point at node 0
        with zero weight).
    table : (M,) int64
        Which weight table each triangle uses (0: regular).
    weights : (T, Q, 12, 5) float64
        ``weights[t, q, k]`` the coefficients of control node ``k`` in
        ``x_v, x_w, x_vv, x_vw, x_ww`` at quadrature point ``q`` (derivatives
        in the triangle's barycentric parameters ``v, w``).
    quad_weights : (Q,) float64
        Weights of the rule on the parameter triangle (sum 1/2).
    points : (Q, 3) float64
        Barycentric coordinates of the quadrature points.
    """

    nodes: np.ndarray
    table: np.ndarray
    weights: np.ndarray
    quad_weights: np.ndarray
    points: np.ndarray


def loop_stencil(topology: Topology, *, order: int = 3) -> LoopStencil:
    """The :class:`LoopStencil` of a closed mesh for the ``order``-point rule (cached per topology).

    Raises ValueError for an open mesh, a triangle with two extraordinary
    corners or no triangle rule of that order.
    """
    if order not in QUADRATURE_RULES:
        raise ValueError(f"order must be one of {sorted(QUADRATURE_RULES)}, got {order!r}")
    return topology.derive(("loop_stencil", order), lambda: _build_stencil(topology, order))


def _build_stencil(topology: Topology, order: int) -> LoopStencil:
    if not topology.is_closed:
        raise ValueError("Loop subdivision bending needs a closed mesh")
    points, qw = QUADRATURE_RULES[order]
    faces = topology.faces
    val = topology.valence
    opp = _opposite([tuple(int(p) for p in f) for f in faces])
    regular = np.stack([regular_basis(p[1], p[2])[1:].T for p in points])   # (Q, 12, 5)
    nodes = np.zeros((len(faces), 12), dtype=np.int64)
    table = np.zeros(len(faces), dtype=np.int64)
    tables = [regular]
    faces_list = [tuple(int(p) for p in f) for f in faces]
    for m, f in enumerate(faces_list):
        odd = [k for k in range(3) if val[f[k]] != 6]
        if not odd:
            patch = _regular_patch(opp, *f)
            if patch is None:
                raise ValueError(f"triangle {m} has no regular Loop patch")
            nodes[m] = patch
            continue
        if len(odd) > 1:
            raise ValueError(f"triangle {m} has {len(odd)} extraordinary corners; "
                             "refine the mesh once (Loop evaluation needs at most one)")
        k = odd[0]
        tri = (f[k], f[(k + 1) % 3], f[(k + 2) % 3])
        # the rule's points in the rotated corner order
        pts = np.roll(points, -k, axis=1)
        w, support = _irregular_weights(faces_list, topology, f[k], tri, pts)
        if len(support) > 12:
            raise ValueError(f"triangle {m}: Loop patch with {len(support)} > 12 control nodes")
        # derivatives are in the parameters of tri; turn them to those of the face
        w = _reparametrise(w, k)
        t = np.zeros((len(points), 12, 5))
        t[:, :len(support)] = np.transpose(w, (0, 2, 1))
        nodes[m, :len(support)] = support
        table[m] = len(tables)
        tables.append(t)
    return LoopStencil(nodes=nodes, table=table, weights=np.ascontiguousarray(np.stack(tables)),
                       quad_weights=np.ascontiguousarray(qw), points=np.ascontiguousarray(points))


def _reparametrise(w, k):
    """Derivative rows of a triangle taken from corner ``k``, in the face's own ``(v, w)``.

    The rotated triangle's parameters ``(v', w')`` are affine in the face's
    ``(v, w)``: rotating the corners by one is ``v' = w, w' = 1 - v - w``.
    """
    # J[i, j] = d p'_i / d p_j with p = (v, w)
    J = np.eye(2)
    one = np.array([[0.0, 1.0], [-1.0, -1.0]])
    for _ in range(k):
        J = one @ J
    d1 = w[:, 0:2]                       # (Q, 2, K) w.r.t. p'
    d2 = np.stack([np.stack([w[:, 2], w[:, 3]], 1), np.stack([w[:, 3], w[:, 4]], 1)], 1)
    # d/dp_j = sum_i J[i, j] d/dp'_i
    g1 = np.einsum("ij,qik->qjk", J, d1)
    g2 = np.einsum("ia,jb,qijk->qabk", J, J, d2)
    return np.stack([g1[:, 0], g1[:, 1], g2[:, 0, 0], g2[:, 0, 1], g2[:, 1, 1]], axis=1)

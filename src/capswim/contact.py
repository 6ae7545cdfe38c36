"""Contact between the squirmer and the membrane: distances, repulsion, penetration.

docs/model.md sections 5 and 7.7.

Distances. The gap is measured from each squirmer node to the capsule
surface, either to the exact closest point of the triangulated surface
(``distance="surface"``, robust on coarse capsule meshes where a squirmer
node could pass between capsule nodes) or to the nearest capsule node
(``distance="nodes"``, the reference work's variant); or from each capsule
node to the squirmer's exact sphere (``distance="sphere"``, continuous in
every position).

Repulsion (Brady & Bossis 1985, Ishikawa et al. 2006; docs/model.md section 5).
For a squirmer node ``x_k`` and its nearest capsule point ``p``,
``d = x_k - p``, ``r = |d|``:

    F_k = alpha1 * alpha2 * exp(-alpha2 r) / (1 - exp(-alpha2 r)) * d
        = alpha1 * alpha2 / expm1(alpha2 r) * d

``F_k`` acts on the squirmer node (it points away from the membrane) and
``-F_k`` on the capsule: on the nearest node (``"nodes"``) or shared among
the three corners of the nearest triangle with the barycentric weights of
``p`` (``"surface"``). Pairs with ``r > cutoff`` are skipped.

The sphere law (``distance="sphere"``, docs/model.md section 5). For each
capsule node ``x_i``, ``r_i = |x_i - x_g| - a_s`` (its distance to the
squirmer's exact sphere) and ``n_i = (x_i - x_g) / |x_i - x_g|``; the node
gets ``A_i F(r_i) / A_ref n_i`` with ``F(r) = alpha1 alpha2 r / expm1(alpha2 r)``
the magnitude of the pair force above (``F(0) = alpha1``, smooth through
``r = 0``), ``A_i`` its mixed Voronoi area and ``A_ref = 4 pi a_s^2 / 642``
(:data:`SPHERE_REFERENCE_AREA`, the nodal area of the reference work's
squirmer mesh): a pressure ``F(r) / A_ref`` on the membrane, whatever either
mesh. The squirmer gets the opposite total force; its moment about ``x_g``
(forces along radii) is zero to rounding. Nodes beyond ``cutoff`` are
skipped (``F(0.5) = 4e-7`` at the paper's ``alpha2``). With ``load="consistent"``
(``repulsion.sphere_load``) the pressure is instead integrated over the flat P1
triangles against the hat functions, ``F_i = int phi_i(y) F(r(y)) / A_ref n(y) dS``
(:func:`consistent_sphere_forces`): the load on the element where the pressure acts,
not lumped at one or two nodes of a coarse capsule.

The node laws are unsigned: a squirmer node that has crossed the membrane is
pushed on outwards, through it. Check penetration separately
(:func:`inside`).

Both variants conserve momentum exactly (the nodal forces add up to zero)
and angular momentum too, to rounding: ``p`` is the barycentric combination
of the corners that receive ``-F_k``, so ``x_k x F_k - sum_a w_a x_a x F_k =
d x F_k = 0``. These nodal forces are what each surface exerts on the fluid
(the package's sign convention); the capsule's enter ``f_c`` as ``F / A_i``.

Penetration (docs/model.md section 7.7) is tested by the generalised winding
number, :func:`capswim.closest.inside`; the closest-point searches are
:mod:`capswim.closest` too.

Units: lengths by the squirmer radius ``a_s``; ``alpha1`` in force per
length (``mu U0``), ``alpha2`` in inverse length, forces in ``mu U0 a_s``.

One module: the three laws share the pair force ``F(r)`` and its units, the
momentum bookkeeping (:func:`force_and_torque`) and the :class:`Contact`
component that picks one of them per run; a module per law would scatter one
formula over three files.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import numpy as np
from scipy.spatial import cKDTree

from .closest import _face_radius, _min_gap_surface, nearest_points_on_surface
from .mesh import Mesh
from .arguments import check_mesh, check_points, positive, real
from .quadrature.rules import GAUSS7_BARY, GAUSS7_WEIGHTS

__all__ = [
    "Repulsion",
    "sphere_repulsion",
    "sphere_repulsion_magnitude",
    "SPHERE_REFERENCE_AREA",
    "SPHERE_LOADS",
    "SPHERE_LOAD_SUBDIVISION",
    "subdivided_rule",
    "sphere_load_faces",
    "consistent_sphere_forces",
    "NODE_DISTANCE_EDGE_RATIO",
    "node_edge_ratio",
    "Contact",
    "PAIRS",
    "node_pairs",
    "repulsion",
    "repulsion_magnitude",
    "force_and_torque",
]


# ---------------------------------------------------------------------------
# repulsion
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Repulsion:
    """Nodal repulsion forces between the squirmer and the membrane (docs/model.md section 5).

    Attributes
    ----------
    on_squirmer : (K, 3) float64
        Force on each squirmer node, pointing away from the membrane
        (``mu U0 a_s``); the force that node exerts on the fluid.
    on_capsule : (N, 3) float64
        Force on each capsule node (the reaction, shared by barycentric
        weights for ``distance="surface"``); the force it exerts on the fluid.
    min_gap : float
        Smallest distance between a squirmer node and the capsule, measured
        like the repulsion's ``distance`` (``a_s``), reported also when it is
        beyond the cut-off (no force then; found by a pruned exact search).
    n_pairs : int
        Number of squirmer nodes (capsule nodes for ``distance="sphere"``)
        within the cut-off (that receive a force; with the consistent sphere load, the
        corners of the faces with a quadrature point within it).
    sphere_load : ((3,), (3,)) or None
        With ``distance="sphere"``: the net force on the squirmer and its
        moment about its centre (``on_squirmer`` is then zero: the law acts on
        the exact sphere, not on the squirmer's nodes); else None.
    """

    on_squirmer: np.ndarray
    on_capsule: np.ndarray
    min_gap: float
    n_pairs: int
    sphere_load: tuple[np.ndarray, np.ndarray] | None = None

    def squirmer_load(self, points, center) -> tuple[np.ndarray, np.ndarray]:
        """The net force on the squirmer and its moment about ``center (3,)``: from the
        nodal forces at ``points (K, 3)``, or the sphere law's own (``distance="sphere"``)."""
        if self.sphere_load is not None:
            return self.sphere_load
        return (self.on_squirmer.sum(axis=0),
                np.cross(np.asarray(points) - center, self.on_squirmer).sum(axis=0))


def repulsion_magnitude(r, *, alpha1: float, alpha2: float):
    """Force per unit separation ``alpha1 alpha2 exp(-alpha2 r) / (1 - exp(-alpha2 r))``.

    The force on a squirmer node is this factor times ``d`` (so its norm is
    the factor times ``r``); written ``alpha1 alpha2 / expm1(alpha2 r)`` for
    accuracy at small and large ``alpha2 r``. docs/model.md section 5.

    Parameters
    ----------
    r : float or (K,) float, > 0
        Separations (``a_s``).
    alpha1, alpha2 : float > 0
        Strength (``mu U0``) and inverse range (``1/a_s``).
    """
    return alpha1 * alpha2 / np.expm1(alpha2 * np.asarray(r, dtype=np.float64))


#: ``repulsion.distance = "nodes"`` is flagged where the capsule's triangles are more than this
#: many times the squirmer's (by mean edge): then squirmer nodes over the middles of capsule
#: triangles meet almost no normal repulsion (docs/model.md section 5).
NODE_DISTANCE_EDGE_RATIO = 1.5


def node_edge_ratio(capsule: tuple[int, float], squirmer: tuple[int, float]) -> float:
    """The capsule's mean edge over the squirmer's, from ``(icosphere level, radius)`` of each.

    An icosphere's mean edge is ``1.207 R / 2^L`` to 1 % from level 2 on (1.05 R at
    level 0), so the ratio is ``(R_c / R_s) 2^(L_s - L_c)``: 1 at the paper preset's
    levels (5, 3), 2 at (4, 3). Above :data:`NODE_DISTANCE_EDGE_RATIO`, node-to-node
    repulsion lets squirmer nodes over the middles of capsule triangles come close.
    """
    (lc, rc), (ls, rs) = capsule, squirmer
    return (rc / rs) * 2.0 ** (ls - lc)


#: ``A_ref``: the nodal area of the reference work's squirmer mesh (642 nodes on the
#: unit sphere, ``a_s = 1``), the area over which the sphere law's pair force acts.
SPHERE_REFERENCE_AREA = 4.0 * np.pi / 642.0


def sphere_repulsion_magnitude(r, *, alpha1: float, alpha2: float):
    """``F(r) = alpha1 alpha2 r / expm1(alpha2 r)``, the pair force's magnitude at separation
    ``r (any shape, a_s)``, continued smoothly through ``r <= 0`` (``F(0) = alpha1``)."""
    r = np.asarray(r, dtype=np.float64)
    x = alpha2 * r
    small = np.abs(x) < 1e-8
    safe = np.minimum(np.where(small, 1.0, x), 700.0)     # beyond, F is 0 to any precision
    return alpha1 * np.where(small, 1.0 - 0.5 * x, safe / np.expm1(safe))


def sphere_repulsion(capsule_mesh: Mesh, center, radius: float, *, alpha1: float,
                     alpha2: float, cutoff: float, load: str = "nodal") -> Repulsion:
    """The sphere law: repulsion between the capsule and the squirmer's exact sphere.

    Module docstring and docs/model.md section 5. ``load="nodal"``: node ``i`` gets
    ``A_i F(r_i) / A_ref n_i``, ``r_i = |x_i - x_g| - a_s``, ``n_i`` the
    sphere's outward normal at its nearest point; nodes with ``r_i > cutoff``
    get nothing. ``load="consistent"``: the pressure ``F(r) / A_ref`` integrated
    over the flat triangles against the hat functions
    (:func:`consistent_sphere_forces`). The squirmer gets minus the sum, with the
    moment of the reactions (applied at ``x_g + a_s n``) about ``x_g``, zero to rounding.

    capsule_mesh : Mesh (N nodes); center : (3,) ``x_g``; radius : ``a_s`` > 0;
    alpha1 >= 0 (``mu U0``), alpha2 > 0 (``1/a_s``), cutoff > 0 (``a_s``); load : one
    of :data:`SPHERE_LOADS`.
    Returns a :class:`Repulsion` whose ``min_gap`` is ``min_i r_i`` over the nodes
    (either load) and whose ``on_squirmer`` is ``(0, 3)`` (see ``sphere_load``).
    """
    if load not in SPHERE_LOADS:
        raise ValueError(f"load must be one of {SPHERE_LOADS}, got {load!r}")
    mesh = check_mesh("capsule_mesh", capsule_mesh)
    alpha1 = real("alpha1", alpha1, nonnegative=True)
    alpha2 = positive("alpha2", alpha2)
    cutoff = positive("cutoff", cutoff, allow_inf=True)
    radius = positive("radius", radius)
    center = np.asarray(center, dtype=np.float64)
    rel = mesh.nodes - center
    dist = np.linalg.norm(rel, axis=1)
    if np.any(dist == 0.0):
        raise ValueError("a capsule node lies at the squirmer's centre: the sphere law has no "
                         "direction there")
    r = dist - radius
    hit = r <= cutoff
    on_capsule = np.zeros((mesh.n_nodes, 3))
    zero = np.zeros(3)
    if load == "consistent" and alpha1 != 0.0:
        on_capsule, moment, loaded = consistent_sphere_forces(
            mesh, center, radius, alpha1=alpha1, alpha2=alpha2, cutoff=cutoff)
        return Repulsion(np.zeros((0, 3)), on_capsule, float(r.min()), loaded,
                         (-on_capsule.sum(axis=0), moment))
    if alpha1 == 0.0 or not hit.any():
        return Repulsion(np.zeros((0, 3)), on_capsule, float(r.min()), 0, (zero, zero.copy()))
    n = rel[hit] / dist[hit, None]
    mag = sphere_repulsion_magnitude(r[hit], alpha1=alpha1, alpha2=alpha2)
    forces = (mesh.mixed_areas[hit] * mag / (SPHERE_REFERENCE_AREA * radius ** 2))[:, None] * n
    on_capsule[hit] = forces
    moment = np.cross(radius * n, -forces).sum(axis=0)
    return Repulsion(np.zeros((0, 3)), on_capsule, float(r.min()), int(hit.sum()),
                     (-forces.sum(axis=0), moment))


#: The values of ``Contact.sphere_load`` (``repulsion.sphere_load``): how the sphere law's
#: pressure becomes nodal forces (docs/model.md section 5).
SPHERE_LOADS = ("nodal", "consistent")

#: ``k`` of the consistent sphere load: each face near the sphere is cut into ``4^k``
#: sub-triangles with the 7-point rule on each (docs/model.md section 5; its convergence at
#: ``alpha2 = 50`` on level-4 and level-5 capsules: tests/test_sphere_load.py).
SPHERE_LOAD_SUBDIVISION = 2


@functools.lru_cache(maxsize=None)
def subdivided_rule(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The 7-point rule (Dunavant, degree 5) on each of the ``4^k`` sub-triangles of the
    uniform midpoint subdivision of a triangle.

    Returns barycentric points ``(7 4^k, 3)`` and weights ``(7 4^k,)`` summing to 1 (the
    integral over a triangle of area ``A`` is ``A sum_q w_q f(y_q)``); read-only, cached.
    """
    corners = np.eye(3)[None]                                  # (T, 3 corners, 3 bary)
    for _ in range(int(k)):
        a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
        ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
        corners = np.concatenate([np.stack(t, axis=1) for t in
                                  ((a, ab, ca), (ab, b, bc), (ca, bc, c), (bc, ca, ab))])
    bary = np.einsum("qj,tjb->tqb", GAUSS7_BARY, corners).reshape(-1, 3)
    weights = np.tile(GAUSS7_WEIGHTS, len(corners)) / len(corners)
    bary.setflags(write=False)
    weights.setflags(write=False)
    return bary, weights


def sphere_load_faces(mesh: Mesh, center, radius: float, cutoff: float) -> np.ndarray:
    """Indices ``(M',)`` of the faces of ``mesh`` that can come within ``cutoff`` of the sphere
    (centre ``center (3,)``, ``radius``; lengths in ``a_s``).

    Two bounds on ``r(y)`` over a flat face, both from below: a point lies within the longest
    edge ``l_max`` of its nearest corner, ``r(y) >= min_a r_a - l_max`` (cheap, from the
    nodes' distances, for all faces); and within ``rho_t = max_a |x_a - c_t|`` of the
    centroid ``c_t``, ``r(y) >= |c_t - x_g| - rho_t - a_s`` (tighter, on the faces the first
    keeps). Faces where either bound exceeds ``cutoff`` are skipped.
    """
    r_nodes = np.sqrt(((mesh.nodes - center) ** 2).sum(axis=1)) - radius
    first = np.flatnonzero(r_nodes[mesh.faces].min(axis=1) - mesh.longest_edge <= cutoff)
    tri = mesh.nodes[mesh.faces[first]]                            # (M1, 3, 3)
    centroid = tri.mean(axis=1)
    rho = np.sqrt(((tri - centroid[:, None]) ** 2).sum(axis=2)).max(axis=1)
    bound = np.sqrt(((centroid - center) ** 2).sum(axis=1)) - rho - radius
    return first[bound <= cutoff]


def consistent_sphere_forces(mesh: Mesh, center, radius: float, *, alpha1: float,
                             alpha2: float, cutoff: float,
                             subdivision: int = SPHERE_LOAD_SUBDIVISION):
    """The sphere law's pressure as a consistent load on the flat P1 triangles
    (docs/model.md section 5, ``repulsion.sphere_load = "consistent"``):

        F_i = sum_t int_t phi_i(y) p(r(y)) n(y) dS(y),   p = F(r) / (A_ref a_s^2),

    ``r(y) = |y - x_g| - a_s``, ``n(y) = (y - x_g) / |y - x_g|``, ``phi_i`` the hat function
    of node ``i``; points with ``r > cutoff`` contribute nothing. Each face of
    :func:`sphere_load_faces` is integrated by :func:`subdivided_rule` (``subdivision``).

    mesh : Mesh (N nodes, ``a_s``); center : (3,) ``x_g``; radius ``a_s`` > 0; alpha1
    (``mu U0``), alpha2 (``1/a_s``), cutoff (``a_s``) as :func:`sphere_repulsion`.
    Returns ``forces (N, 3)`` on the capsule (``mu U0 a_s``); the moment about ``x_g`` of
    the reactions on the squirmer ``(3,)``, ``-sum_i (x_i - x_g) x F_i``, which is
    ``-sum_q (y_q - x_g) x dF_q`` (``sum_i phi_i(y) x_i = y`` on a flat P1 face), zero to
    rounding (radial forces); and the number of nodes loaded (the corners of faces with a
    quadrature point within ``cutoff``).
    """
    center = np.asarray(center, dtype=np.float64)
    near = sphere_load_faces(mesh, center, radius, cutoff)
    forces = np.zeros((mesh.n_nodes, 3))
    if len(near) == 0:
        return forces, np.zeros(3), 0
    bary, weights = subdivided_rule(subdivision)
    corners = mesh.faces[near]                                     # (M', 3)
    rel = np.matmul(bary, mesh.nodes[corners]) - center            # y_q - x_g (M', Q, 3)
    dist = np.sqrt(np.einsum("mqd,mqd->mq", rel, rel))
    if np.any(dist == 0.0):
        raise ValueError("a point of the capsule lies at the squirmer's centre: the sphere "
                         "law has no direction there")
    r = dist - radius
    hit = r <= cutoff
    pressure = np.where(hit, sphere_repulsion_magnitude(r, alpha1=alpha1, alpha2=alpha2), 0.0)
    scale = mesh.face_areas[near, None] * weights / (SPHERE_REFERENCE_AREA * radius ** 2)
    dF = (scale * pressure / dist)[..., None] * rel                # w_q A_t p n (M', Q, 3)
    shares = np.matmul(bary.T, dF)                                 # (M', 3 corners, 3)
    for d in range(3):
        forces[:, d] = np.bincount(corners.ravel(), shares[..., d].ravel(),
                                   minlength=mesh.n_nodes)
    loaded = np.unique(corners[hit.any(axis=1)])
    moment = -np.cross(mesh.nodes[loaded] - center, forces[loaded]).sum(axis=0)
    return forces, moment, int(len(loaded))


#: The values of ``Contact.pairs`` (``repulsion.pairs``): which node pairs the node-to-node
#: law forms (docs/model.md section 5).
PAIRS = ("squirmer", "capsule", "both", "all")


def node_pairs(squirmer_nodes: np.ndarray, capsule_nodes: np.ndarray, cutoff: float,
               pairs: str = "squirmer") -> tuple[np.ndarray, np.ndarray, float]:
    """The pairs ``(k, i)`` of squirmer node ``k`` and capsule node ``i`` that the
    node-to-node law forms, each at most once, with separation ``<= cutoff``.

    ``pairs``: ``"squirmer"`` each squirmer node with its nearest capsule node (the
    reference work's reading), ``"capsule"`` each capsule node with its nearest squirmer
    node, ``"both"`` the union of the two, ``"all"`` every pair within the cut-off.

    Parameters
    ----------
    squirmer_nodes : (K, 3) float64, capsule_nodes : (N, 3) float64 (``a_s``)
    cutoff : float > 0 (inf allowed; ``"all"`` needs it finite)

    Returns
    -------
    k, i : (P,) int64 the pairs (sorted by ``k``, then ``i``)
    min_gap : float, the smallest node-to-node distance, also beyond the cut-off
    """
    bound = cutoff * (1.0 + 1e-12) + 1e-300
    to_capsule = cKDTree(capsule_nodes)
    r_s, near_s = to_capsule.query(squirmer_nodes, distance_upper_bound=bound)
    hit = r_s <= cutoff
    min_gap = (float(r_s[hit].min()) if hit.any()
               else float(cKDTree(squirmer_nodes).query(capsule_nodes)[0].min()))
    if pairs == "squirmer":                    # each k once, in order: nothing to merge
        k = np.flatnonzero(hit)
        return k, near_s[k].astype(np.int64), min_gap
    chosen = []
    if pairs == "both":
        k = np.flatnonzero(hit)
        chosen.append((k, near_s[k]))
    if pairs in ("capsule", "both"):
        r_c, near_c = cKDTree(squirmer_nodes).query(capsule_nodes, distance_upper_bound=bound)
        i = np.flatnonzero(r_c <= cutoff)
        chosen.append((near_c[i], i))
    if pairs == "all":
        if not np.isfinite(cutoff):
            raise ValueError("pairs='all' needs a finite cutoff")
        lists = cKDTree(squirmer_nodes).query_ball_tree(to_capsule, cutoff)
        k = np.repeat(np.arange(len(lists)), [len(li) for li in lists])
        i = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=len(k))
        chosen.append((k, i))
    if not chosen:
        raise ValueError(f"pairs must be one of {PAIRS}, got {pairs!r}")
    k = np.concatenate([c[0] for c in chosen]).astype(np.int64)
    i = np.concatenate([c[1] for c in chosen]).astype(np.int64)
    key = np.unique(k * len(capsule_nodes) + i)          # each pair once, sorted
    return key // len(capsule_nodes), key % len(capsule_nodes), min_gap


def repulsion(squirmer_nodes, capsule_mesh: Mesh, *, alpha1: float, alpha2: float,
              cutoff: float, distance: str = "surface", pairs: str = "squirmer") -> Repulsion:
    """Short-range repulsion between the squirmer's nodes and the capsule (docs/model.md section 5).

    ``F_k = alpha1 alpha2 exp(-alpha2 r) / (1 - exp(-alpha2 r)) d``,
    ``d = x_k - p``, ``r = |d|``, on squirmer node ``k``; ``-F_k`` on the
    capsule node nearest to ``x_k`` (``distance="nodes"``) or shared among the
    corners of the nearest triangle by the barycentric weights of the closest
    point ``p`` (``distance="surface"``). Pairs with ``r > cutoff`` are
    skipped. Newton's third law and the balance of moments hold exactly
    (module docstring). With ``distance="nodes"``, ``pairs`` chooses the node
    pairs (:func:`node_pairs`; each pair ``(k, i)`` gets the force of the law,
    ``+F`` on ``k``, ``-F`` on ``i``).

    Parameters
    ----------
    squirmer_nodes : (K, 3) float
        Squirmer node positions (``a_s``).
    capsule_mesh : Mesh
        The deformed capsule (``N`` nodes).
    alpha1 : float >= 0, keyword-only
        Strength (``mu U0``; paper 1000); 0 means no repulsion (zero forces,
        the gap still measured, a node on the membrane allowed).
    alpha2 : float > 0, keyword-only
        Inverse range (``1/a_s``; paper 50).
    cutoff : float > 0 (inf allowed), keyword-only
        Largest separation that gets a force (``a_s``).
    distance : {"surface", "nodes"}, keyword-only
        How the separation is measured.
    pairs : one of :data:`PAIRS`, keyword-only
        Which node pairs ``distance="nodes"`` forms; ``"surface"`` takes only
        ``"squirmer"`` (its pairs are squirmer node and nearest surface point).

    Returns
    -------
    Repulsion

    Raises
    ------
    ValueError
        For bad arguments, and when a squirmer node lies exactly on the
        membrane (``r = 0``, where the force is infinite) with ``alpha1 > 0``.
    """
    x = check_points("squirmer_nodes", squirmer_nodes)
    mesh = check_mesh("capsule_mesh", capsule_mesh)
    alpha1 = real("alpha1", alpha1, nonnegative=True)
    alpha2 = positive("alpha2", alpha2)
    cutoff = positive("cutoff", cutoff, allow_inf=True)
    if distance not in ("surface", "nodes"):
        raise ValueError(f"distance must be 'surface' or 'nodes', got {distance!r}")
    if pairs not in PAIRS or (distance == "surface" and pairs != "squirmer"):
        raise ValueError(f"pairs must be one of {PAIRS} with distance='nodes' and 'squirmer' "
                         f"with distance='surface', got {pairs!r} with {distance!r}")
    on_squirmer = np.zeros_like(x)
    on_capsule = np.zeros((mesh.n_nodes, 3))
    if len(x) == 0:
        return Repulsion(on_squirmer, on_capsule, np.inf, 0)

    if distance == "nodes":
        k, i, min_gap = node_pairs(x, mesh.nodes, cutoff, pairs)
        if alpha1 == 0.0:
            return Repulsion(on_squirmer, on_capsule, min_gap, 0)
        if min_gap == 0.0:
            raise ValueError("a squirmer node lies exactly on the membrane (r = 0): "
                             "the repulsion is infinite there")
        d = x[k] - mesh.nodes[i]
        forces = repulsion_magnitude(np.linalg.norm(d, axis=1), alpha1=alpha1,
                                     alpha2=alpha2)[:, None] * d
        np.add.at(on_squirmer, k, forces)
        np.add.at(on_capsule, i, -forces)
        return Repulsion(on_squirmer, on_capsule, min_gap, int(len(np.unique(k))))

    r_all, face, bary, p_all = nearest_points_on_surface(x, mesh, max_distance=cutoff)
    hit = np.isfinite(r_all)
    min_gap = (float(r_all[hit].min()) if hit.any()
               else _min_gap_surface(x, mesh, _face_radius(mesh)))
    if alpha1 == 0.0:               # no repulsion: only the gap is measured
        return Repulsion(on_squirmer, on_capsule, min_gap, 0)
    if min_gap == 0.0:
        raise ValueError("a squirmer node lies exactly on the membrane (r = 0): "
                         "the repulsion is infinite there")
    d = x[hit] - p_all[hit]
    r = np.linalg.norm(d, axis=1)
    forces = repulsion_magnitude(r, alpha1=alpha1, alpha2=alpha2)[:, None] * d
    on_squirmer[hit] = forces
    corners = mesh.faces[face[hit]]                       # (P, 3)
    w = bary[hit]                                         # (P, 3)
    for a in range(3):
        np.add.at(on_capsule, corners[:, a], -w[:, a, None] * forces)
    return Repulsion(on_squirmer, on_capsule, min_gap, int(hit.sum()))


#: The values of ``Contact.distance`` (``repulsion.distance``).
DISTANCES = ("surface", "nodes", "sphere")


@dataclasses.dataclass(frozen=True)
class Contact:
    """The repulsion between the squirmer and the membrane, as a component of a problem
    (docs/model.md section 5): strength ``alpha1`` (``mu U0``), inverse range ``alpha2``
    (``1/a_s``), ``cutoff`` (``a_s``), the law ``distance`` (:data:`DISTANCES`), for
    ``"nodes"`` the node pairs it forms, ``pairs`` (:data:`PAIRS`), and for ``"sphere"`` how
    its pressure is loaded, ``sphere_load`` (:data:`SPHERE_LOADS`)."""

    alpha1: float
    alpha2: float
    cutoff: float
    distance: str
    pairs: str = "squirmer"
    sphere_load: str = "nodal"

    def __post_init__(self):
        if self.distance not in DISTANCES:
            raise ValueError(f"distance must be one of {DISTANCES}, got {self.distance!r}")
        if self.pairs not in PAIRS or (self.distance != "nodes" and self.pairs != "squirmer"):
            raise ValueError(f"pairs must be one of {PAIRS} with distance 'nodes', else "
                             f"'squirmer'; got {self.pairs!r} with {self.distance!r}")
        if self.sphere_load not in SPHERE_LOADS or (self.distance != "sphere"
                                                    and self.sphere_load != "nodal"):
            raise ValueError(f"sphere_load must be one of {SPHERE_LOADS} with distance "
                             f"'sphere', else 'nodal'; got {self.sphere_load!r} with "
                             f"{self.distance!r}")

    def repulsion(self, squirmer_nodes, capsule_mesh: Mesh, center, radius: float) -> Repulsion:
        """The repulsion by this component's law: :func:`sphere_repulsion` on the exact sphere
        (centre ``(3,)``, ``radius`` ``a_s``) or :func:`repulsion` on the squirmer's nodes."""
        if self.distance == "sphere":
            return sphere_repulsion(capsule_mesh, center, radius, alpha1=self.alpha1,
                                    alpha2=self.alpha2, cutoff=self.cutoff,
                                    load=self.sphere_load)
        return repulsion(squirmer_nodes, capsule_mesh, alpha1=self.alpha1, alpha2=self.alpha2,
                         cutoff=self.cutoff, distance=self.distance, pairs=self.pairs)


def force_and_torque(forces, points, center):
    """Net force and moment about ``center`` of nodal forces.

    Parameters
    ----------
    forces : (K, 3) float
        Nodal forces (e.g. :attr:`Repulsion.on_squirmer`).
    points : (K, 3) float
        Where they act.
    center : (3,) float
        Moment centre (e.g. the squirmer centre ``x_g``).

    Returns
    -------
    F : (3,) float64
        ``sum_k F_k`` (enters ``F_ext``, docs/model.md section 3).
    T : (3,) float64
        ``sum_k (x_k - center) x F_k`` (enters ``T_ext``).
    """
    forces = check_points("forces", forces)
    points = check_points("points", points)
    if forces.shape != points.shape:
        raise ValueError(f"forces {forces.shape} and points {points.shape} must have the same shape")
    center = np.asarray(center, dtype=np.float64)
    if center.shape != (3,) or not np.all(np.isfinite(center)):
        raise ValueError(f"center must be 3 finite numbers, got {center!r}")
    return forces.sum(axis=0), np.cross(points - center, forces).sum(axis=0)

"""Singular and near-singular quadrature of the single layer (docs/model.md section 4).

The single layer of a P1 density ``f`` (force per area exerted on the fluid)
over a triangulated surface S is

    u(x) = 1/(8 pi mu) integral_S J(x - y) f(y) dS_y,   J(r) = I/|r| + r r^T/|r|^3.

It is evaluated as a far field of nodal point forces ``F_j = f_j w_j`` (fast
Stokeslet sum, :mod:`capswim.kernels`) plus, for the triangles close to a
target, a correction that replaces their point-force contribution by an
accurate integral of the linearly interpolated density:

- singular (target at a corner of the triangle, the one-ring of an
  on-surface node): Duffy's transformation about that corner,
  ``y = P0 + u (P1 - P0 + v (P2 - P1))``, which turns ``J dS`` into the smooth
  ``2 A J(s(v)) du dv``; the density is linear in ``u`` so the ``u`` integral
  is exact, and ``v`` takes an n-point Gauss-Legendre rule;
- near field of an on-surface node (triangles within ``near_field_radius``
  mean edges): the 7-point degree-5 Gauss rule on each triangle;
- near-singular (an off-surface target within ``near_singular_radius``
  mean edges): adaptive subdivision of the triangle into four until each
  piece is smaller than ``subdivision_ratio`` times its distance to the
  target, then the 7-point rule on each piece.

Each correction subtracts exactly what the far field added for the same
triangle: the triangle's share ``w_{t,a}`` of each corner weight, with
``w_j = sum_t w_{t,j}`` (barycentric thirds or mixed Voronoi shares,
docs/model.md section 7.7), so nothing is counted twice.

All lengths in the caller's units; ``mu`` the viscosity. The functions here
return velocities *without* the background flow.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
from functools import cached_property

import numba
import numpy as np
from scipy.spatial import cKDTree

from .kernels import stokeslet_sum
from .kernels.cpu import dual_kernel
from .mesh import Mesh
from .validation import check_mesh

__all__ = [
    "QuadratureSettings",
    "SINGULAR_POINTS_RANGE",
    "MAX_SUBDIVISION_RANGE",
    "SelfPlan",
    "self_plan",
    "corner_shares",
    "nodal_weights",
    "self_correction",
    "target_correction",
    "target_correction_direct",
    "near_pairs",
    "single_layer",
    "single_layer_matrix",
    "GAUSS7_BARY",
    "GAUSS7_WEIGHTS",
]

# Dunavant's 7-point rule (degree 5): barycentric points, weights summing to 1.
_a1, _b1 = 0.0597158717897698, 0.4701420641051151
_a2, _b2 = 0.7974269853530873, 0.1012865073234563
GAUSS7_BARY = np.array([
    [1 / 3, 1 / 3, 1 / 3],
    [_a1, _b1, _b1], [_b1, _a1, _b1], [_b1, _b1, _a1],
    [_a2, _b2, _b2], [_b2, _a2, _b2], [_b2, _b2, _a2],
])
_FASTMATH = {"reassoc", "contract", "arcp", "nsz"}

GAUSS7_WEIGHTS = np.array([0.225] + [0.1323941527885062] * 3 + [0.1259391805448272] * 3)


#: The allowed ranges of ``singular_points`` and ``max_subdivision`` (the
#: configuration's ``[numerics]`` takes them, and the defaults, from here).
SINGULAR_POINTS_RANGE = (2, 32)
MAX_SUBDIVISION_RANGE = (0, 12)

#: The rules at off-surface targets (``QuadratureSettings.off_surface``).
OFF_SURFACE_RULES = ("corrected", "gauss")


@dataclasses.dataclass(frozen=True)
class QuadratureSettings:
    """Numerical settings of the single-layer quadrature (``[numerics]`` in the config).

    near_field_radius : float
        Radius, in mean edge lengths, of the triangles around an on-surface
        node that take the 7-point rule instead of point forces.
    near_singular_radius : float
        Radius, in mean edge lengths, of the triangles around an off-surface
        target that are integrated by adaptive subdivision.
    singular_points : int
        Gauss-Legendre points along the angular direction of the Duffy rule.
    max_subdivision : int
        Depth limit of the adaptive subdivision.
    subdivision_ratio : float
        A piece is a leaf once its size is below this times its distance.
    off_surface : {"corrected", "gauss"}
        The rule at off-surface targets (:func:`target_correction`): the
        near-singular triangles by adaptive subdivision (``"corrected"``), or
        every triangle by the plain 7-point Gauss rule, with no near-singular
        treatment (``"gauss"``: the subdivision depth is 0).
    """

    near_field_radius: float = 2.0
    near_singular_radius: float = 3.0
    singular_points: int = 8
    max_subdivision: int = 8
    subdivision_ratio: float = 1.0
    off_surface: str = "corrected"

    @property
    def off_surface_depth(self) -> int:
        """The subdivision depth at off-surface targets: 0 for the plain Gauss rule."""
        return 0 if self.off_surface == "gauss" else int(self.max_subdivision)

    def __post_init__(self):
        for name in ("near_field_radius", "near_singular_radius"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        for name, (lo, hi) in (("singular_points", SINGULAR_POINTS_RANGE),
                               ("max_subdivision", MAX_SUBDIVISION_RANGE)):
            if not (lo <= int(getattr(self, name)) <= hi):
                raise ValueError(f"{name} must be in {lo}..{hi}, got {getattr(self, name)!r}")
        if not (np.isfinite(self.subdivision_ratio) and self.subdivision_ratio > 0):
            raise ValueError(f"subdivision_ratio must be > 0, got {self.subdivision_ratio!r}")
        if self.off_surface not in OFF_SURFACE_RULES:
            raise ValueError(f"off_surface must be one of {OFF_SURFACE_RULES}, "
                             f"got {self.off_surface!r}")


def corner_shares(mesh: Mesh, weights: str) -> np.ndarray:
    """Share ``w_{t,a}`` of each face's corners in the nodal weights, ``(M, 3)``.

    ``weights`` is ``"barycentric"`` (a third of the face area: the exact
    integral of a P1 density) or ``"mixed"`` (mixed Voronoi shares: the
    membrane, whose load density is nodal force over mixed area).
    """
    if weights == "barycentric":
        return np.repeat(mesh.face_areas[:, None] / 3.0, 3, axis=1)
    if weights == "mixed":
        return mesh.mixed_area_shares
    raise ValueError(f"weights must be 'barycentric' or 'mixed', got {weights!r}")


def nodal_weights(mesh: Mesh, weights: str) -> np.ndarray:
    """Nodal weights ``w_j = sum_t w_{t,j}`` of the far-field point forces, ``(N,)``."""
    if weights == "barycentric":
        return mesh.barycentric_areas
    if weights == "mixed":
        return mesh.mixed_areas
    raise ValueError(f"weights must be 'barycentric' or 'mixed', got {weights!r}")


# ---------------------------------------------------------------------------
# neighbour lists
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class SelfPlan:
    """Which triangles take which rule around each node of a surface (built once).

    ring_ptr, ring_faces, ring_corner : CSR over nodes
        The faces around each node and the node's local corner index in each.
    near_ptr, near_faces : CSR over nodes
        Faces within ``near_field_radius`` mean edges of the node (by centroid,
        in the geometry the plan was built from), one-ring excluded.
    radius : float
        That radius in length units.
    """

    ring_ptr: np.ndarray
    ring_faces: np.ndarray
    ring_corner: np.ndarray
    near_ptr: np.ndarray
    near_faces: np.ndarray
    radius: float

    @cached_property
    def max_touch(self) -> int:
        """Upper bound of the distinct corner nodes of one node's listed faces."""
        per = 3 * (np.diff(self.ring_ptr) + np.diff(self.near_ptr))
        return int(per.max()) if len(per) else 0


def _csr_from_lists(lists, n):
    lengths = np.fromiter((len(x) for x in lists), dtype=np.int64, count=n)
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(lengths, out=ptr[1:])
    flat = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=int(ptr[-1]))
    return ptr, flat


def self_plan(mesh: Mesh, *, near_field_radius: float = 2.0) -> SelfPlan:
    """Neighbour lists for on-surface evaluation at the nodes of ``mesh``.

    Build it from the reference geometry of a deforming surface: the lists
    are Lagrangian (they follow the material), so a stretched region keeps
    more, a compressed one fewer, neighbours in length units. The plan is
    cached on the (frozen) mesh, one per radius: calling again with the same
    mesh returns the same object without rebuilding the lists.
    """
    key = ("self_plan", float(near_field_radius))
    plan = mesh.derived.get(key)
    if plan is None:
        plan = mesh.derived[key] = _build_self_plan(mesh, float(near_field_radius))
    return plan


def _build_self_plan(mesh: Mesh, near_field_radius: float) -> SelfPlan:
    topo = mesh.topology
    ptr = topo.vertex_faces_ptr
    ring_faces = topo.vertex_faces
    owner = np.repeat(np.arange(mesh.n_nodes), np.diff(ptr))
    ring_corner = np.argmax(mesh.faces[ring_faces] == owner[:, None], axis=1).astype(np.int64)
    radius = float(near_field_radius) * mesh.mean_edge_length
    if radius > 0:
        tree = cKDTree(mesh.face_centroids)
        lists = tree.query_ball_point(mesh.nodes, radius, return_sorted=True)
        near = []
        for i, faces in enumerate(lists):
            ring = ring_faces[ptr[i]:ptr[i + 1]]
            near.append(np.setdiff1d(np.asarray(faces, dtype=np.int64), ring, assume_unique=True))
        near_ptr, near_faces = _csr_from_lists(near, mesh.n_nodes)
    else:
        near_ptr = np.zeros(mesh.n_nodes + 1, dtype=np.int64)
        near_faces = np.zeros(0, dtype=np.int64)
    return SelfPlan(ptr.copy(), ring_faces.copy(), ring_corner, near_ptr, near_faces, radius)


@numba.njit(cache=True)
def _pairs_within(targets, cand_targets, centroids, cand_faces, radius):
    """CSR lists of the candidate faces within ``radius`` of each candidate target."""
    k = targets.shape[0]
    counts = np.zeros(k + 1, dtype=np.int64)
    r2 = radius * radius
    for a in range(cand_targets.shape[0]):
        i = cand_targets[a]
        for b in range(cand_faces.shape[0]):
            t = cand_faces[b]
            d = 0.0
            for c in range(3):
                d += (targets[i, c] - centroids[t, c]) ** 2
            if d <= r2:
                counts[i + 1] += 1
    ptr = np.cumsum(counts)
    faces = np.empty(ptr[-1], dtype=np.int64)
    fill = ptr[:-1].copy()
    for a in range(cand_targets.shape[0]):
        i = cand_targets[a]
        for b in range(cand_faces.shape[0]):
            t = cand_faces[b]
            d = 0.0
            for c in range(3):
                d += (targets[i, c] - centroids[t, c]) ** 2
            if d <= r2:
                faces[fill[i]] = t
                fill[i] += 1
    return ptr, faces


@numba.njit(cache=True)
def _near_bounds(points, others, radius):
    """Indices of ``points`` within ``radius`` of the bounding box and of the
    bounding sphere (about the mean) of ``others``."""
    n = others.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    centre = np.zeros(3)
    for c in range(3):
        lo[c] = np.inf
        hi[c] = -np.inf
    for k in range(n):
        for c in range(3):
            v = others[k, c]
            lo[c] = min(lo[c], v)
            hi[c] = max(hi[c], v)
            centre[c] += v / n
    reach = 0.0
    for k in range(n):
        d = 0.0
        for c in range(3):
            d += (others[k, c] - centre[c]) ** 2
        reach = max(reach, d)
    reach = np.sqrt(reach) + radius
    keep = np.empty(points.shape[0], dtype=np.int64)
    m = 0
    for i in range(points.shape[0]):
        d = 0.0
        inside = True
        for c in range(3):
            v = points[i, c]
            if v < lo[c] - radius or v > hi[c] + radius:
                inside = False
            d += (v - centre[c]) ** 2
        if inside and d <= reach * reach:
            keep[m] = i
            m += 1
    return keep[:m]


def near_pairs(mesh: Mesh, targets: np.ndarray, radius: float):
    """Faces of ``mesh`` whose centroid lies within ``radius`` of each target.

    Returns CSR arrays ``(ptr (K+1,), faces)``, faces in increasing order.
    Only the targets within ``radius`` of the faces' bounding box and the
    faces within ``radius`` of the targets' bounding box are compared (one
    surface near a small part of another: the squirmer near the membrane).
    """
    k = len(targets)
    if radius <= 0 or k == 0:
        return np.zeros(k + 1, dtype=np.int64), np.zeros(0, dtype=np.int64)
    c = mesh.face_centroids
    # each side keeps what lies within the radius of the other's bounding box and sphere
    cand_t = _near_bounds(targets, c, float(radius))
    cand_f = _near_bounds(c, targets[cand_t], float(radius)) if len(cand_t) else cand_t
    if len(cand_t) and len(cand_f) and len(cand_t) * len(cand_f) > 4_000_000:
        # large and overlapping: a k-d tree beats the brute-force scan
        tree = cKDTree(c)
        lists = [[] for _ in range(k)]
        for i, faces in zip(cand_t, tree.query_ball_point(targets[cand_t], radius,
                                                          return_sorted=True)):
            lists[i] = faces
        return _csr_from_lists(lists, k)
    return _pairs_within(targets, cand_t, c, cand_f, float(radius))


# ---------------------------------------------------------------------------
# Numba kernels
# ---------------------------------------------------------------------------

@numba.njit(inline="always", fastmath=_FASTMATH, error_model="numpy")
def _jf(dx, dy, dz, fx, fy, fz):
    """``J(d) f`` for one pair; ``d`` non-zero."""
    r2 = dx * dx + dy * dy + dz * dz
    rinv = 1.0 / np.sqrt(r2)
    fr = (dx * fx + dy * fy + dz * fz) * rinv * rinv
    return (fx + fr * dx) * rinv, (fy + fr * dy) * rinv, (fz + fr * dz) * rinv


@numba.njit(inline="always")
def _jf_safe(dx, dy, dz, fx, fy, fz):
    """``J(d) f``, zero when ``d`` is exactly zero (as the far-field kernel skips it)."""
    r2 = dx * dx + dy * dy + dz * dz
    if r2 == 0.0:
        return 0.0, 0.0, 0.0
    return _jf(dx, dy, dz, fx, fy, fz)


@numba.njit(inline="always", fastmath=_FASTMATH, error_model="numpy")
def _duffy(x, p1, p2, f0, f1, f2, area, gv, gw):
    """Singular integral ``int_T J(x - y) f(y) dS`` with ``x`` the corner P0 of T.

    ``A int_0^1 J(s(v)) [f0 + (1 - v) f1 + v f2] dv``, ``s(v) = P1 - P0 + v (P2 - P1)``.
    """
    ax = 0.0
    ay = 0.0
    az = 0.0
    e1x = p1[0] - x[0]
    e1y = p1[1] - x[1]
    e1z = p1[2] - x[2]
    e2x = p2[0] - p1[0]
    e2y = p2[1] - p1[1]
    e2z = p2[2] - p1[2]
    for q in range(gv.shape[0]):
        v = gv[q]
        gx = f0[0] + (1.0 - v) * f1[0] + v * f2[0]
        gy = f0[1] + (1.0 - v) * f1[1] + v * f2[1]
        gz = f0[2] + (1.0 - v) * f1[2] + v * f2[2]
        jx, jy, jz = _jf(e1x + v * e2x, e1y + v * e2y, e1z + v * e2z, gx, gy, gz)
        ax += gw[q] * jx
        ay += gw[q] * jy
        az += gw[q] * jz
    return area * ax, area * ay, area * az


def _self_correction_work(nodes, faces, f, shares, areas, ring_ptr, ring_faces, ring_corner,
                          near_ptr, near_faces, xq, fq, gv, *_):
    """~ ten pair equivalents per near face (7 points), one per Duffy point of a ring face."""
    return 10 * near_faces.shape[0] + gv.shape[0] * ring_faces.shape[0]


@dual_kernel(work=_self_correction_work, cache=True, fastmath=_FASTMATH, error_model="numpy")
def _self_correction_kernel(nodes, faces, f, shares, areas, ring_ptr, ring_faces, ring_corner,
                            near_ptr, near_faces, xq, fq, gv, gw, max_touch, nchunks):
    """Per node: Duffy on the one-ring, 7-point on the near faces, minus the
    point forces those faces contributed to the far field. The point forces
    to remove are gathered per source node first (each node's weight summed
    over the listed faces it is a corner of), so each is evaluated once."""
    n = nodes.shape[0]
    out = np.zeros((n, 3))
    nchunks = max(1, min(n, nchunks))
    for chunk in numba.prange(nchunks):
        coef = np.zeros(n)
        stamp = np.full(n, -1, dtype=np.int64)
        touched = np.empty(max_touch, dtype=np.int64)
        accx = np.empty(_NQ)
        accy = np.empty(_NQ)
        accz = np.empty(_NQ)
        for i in range(chunk * n // nchunks, (chunk + 1) * n // nchunks):
            x = nodes[i]
            ax = 0.0
            ay = 0.0
            az = 0.0
            nt = 0
            for k in range(ring_ptr[i], ring_ptr[i + 1]):
                t = ring_faces[k]
                c = ring_corner[k]
                b = faces[t, (c + 1) % 3]
                d = faces[t, (c + 2) % 3]
                sx, sy, sz = _duffy(x, nodes[b], nodes[d], f[i], f[b], f[d], areas[t], gv, gw)
                ax += sx
                ay += sy
                az += sz
                for a in ((c + 1) % 3, (c + 2) % 3):
                    j = faces[t, a]
                    if stamp[j] != i:
                        stamp[j] = i
                        coef[j] = 0.0
                        touched[nt] = j
                        nt += 1
                    coef[j] += shares[t, a]
            x0 = x[0]
            x1 = x[1]
            x2 = x[2]
            for q in range(_NQ):
                accx[q] = 0.0
                accy[q] = 0.0
                accz[q] = 0.0
            for k in range(near_ptr[i], near_ptr[i + 1]):
                t = near_faces[k]
                for q in range(_NQ):          # independent lanes: vectorised
                    dx = x0 - xq[t, 0, q]
                    dy = x1 - xq[t, 1, q]
                    dz = x2 - xq[t, 2, q]
                    gx = fq[t, 0, q]
                    gy = fq[t, 1, q]
                    gz = fq[t, 2, q]
                    rinv = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
                    fr = (dx * gx + dy * gy + dz * gz) * rinv * rinv
                    accx[q] += (gx + fr * dx) * rinv
                    accy[q] += (gy + fr * dy) * rinv
                    accz[q] += (gz + fr * dz) * rinv
                for a in range(3):
                    j = faces[t, a]
                    if stamp[j] != i:
                        stamp[j] = i
                        coef[j] = 0.0
                        touched[nt] = j
                        nt += 1
                    coef[j] += shares[t, a]
            for q in range(_NQ):
                ax += accx[q]
                ay += accy[q]
                az += accz[q]
            for k in range(nt):
                j = touched[k]
                w = coef[j]
                jx, jy, jz = _jf(x[0] - nodes[j, 0], x[1] - nodes[j, 1], x[2] - nodes[j, 2],
                                 w * f[j, 0], w * f[j, 1], w * f[j, 2])
                ax -= jx
                ay -= jy
                az -= jz
            out[i, 0] = ax
            out[i, 1] = ay
            out[i, 2] = az
    return out


@numba.njit(cache=True, fastmath=_FASTMATH)
def _adaptive(x, p0, p1, p2, f0, f1, f2, bary, wts, ratio, max_depth, stack, depth, pts, b):
    """``int_T J(x - y) f(y) dS`` by adaptive 4-way subdivision and the 7-point rule.

    A piece is a leaf when its longest edge is below ``ratio`` times the
    distance from ``x`` to its nearest corner or centroid, or at ``max_depth``.
    Pieces are kept as barycentric corner coordinates of the parent triangle;
    ``stack (4 max_depth + 8, 3, 3)``, ``depth``, ``pts (3, 3)`` and ``b (3, 3)`` are
    scratch (allocated once per thread by the caller, not per face).
    """
    area0 = 0.5 * np.sqrt(
        ((p1[1] - p0[1]) * (p2[2] - p0[2]) - (p1[2] - p0[2]) * (p2[1] - p0[1])) ** 2
        + ((p1[2] - p0[2]) * (p2[0] - p0[0]) - (p1[0] - p0[0]) * (p2[2] - p0[2])) ** 2
        + ((p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0])) ** 2)
    for a in range(3):
        for c in range(3):
            stack[0, a, c] = 1.0 if a == c else 0.0
    depth[0] = 0
    top = 1
    ax = 0.0
    ay = 0.0
    az = 0.0
    while top > 0:
        top -= 1
        b[:, :] = stack[top]
        dep = depth[top]
        for a in range(3):
            for c in range(3):
                pts[a, c] = b[a, 0] * p0[c] + b[a, 1] * p1[c] + b[a, 2] * p2[c]
        size2 = 0.0
        for a in range(3):
            e = 0.0
            for c in range(3):
                e += (pts[(a + 1) % 3, c] - pts[a, c]) ** 2
            size2 = max(size2, e)
        dist2 = 1e300
        for a in range(4):
            e = 0.0
            for c in range(3):
                y = pts[a, c] if a < 3 else (pts[0, c] + pts[1, c] + pts[2, c]) / 3.0
                e += (x[c] - y) ** 2
            dist2 = min(dist2, e)
        if dep >= max_depth or size2 <= ratio * ratio * dist2:
            area = area0 / 4.0 ** dep
            for q in range(bary.shape[0]):
                l0 = bary[q, 0] * b[0, 0] + bary[q, 1] * b[1, 0] + bary[q, 2] * b[2, 0]
                l1 = bary[q, 0] * b[0, 1] + bary[q, 1] * b[1, 1] + bary[q, 2] * b[2, 1]
                l2 = bary[q, 0] * b[0, 2] + bary[q, 1] * b[1, 2] + bary[q, 2] * b[2, 2]
                w = wts[q] * area
                jx, jy, jz = _jf_safe(
                    x[0] - (l0 * p0[0] + l1 * p1[0] + l2 * p2[0]),
                    x[1] - (l0 * p0[1] + l1 * p1[1] + l2 * p2[1]),
                    x[2] - (l0 * p0[2] + l1 * p1[2] + l2 * p2[2]),
                    w * (l0 * f0[0] + l1 * f1[0] + l2 * f2[0]),
                    w * (l0 * f0[1] + l1 * f1[1] + l2 * f2[1]),
                    w * (l0 * f0[2] + l1 * f1[2] + l2 * f2[2]))
                ax += jx
                ay += jy
                az += jz
        else:
            # the four children (corners, edge midpoints), written in place: no allocation
            for c in range(3):
                v0 = b[0, c]
                v1 = b[1, c]
                v2 = b[2, c]
                h01 = 0.5 * (v0 + v1)
                h12 = 0.5 * (v1 + v2)
                h20 = 0.5 * (v2 + v0)
                stack[top, 0, c], stack[top, 1, c], stack[top, 2, c] = v0, h01, h20
                stack[top + 1, 0, c], stack[top + 1, 1, c], stack[top + 1, 2, c] = h01, v1, h12
                stack[top + 2, 0, c], stack[top + 2, 1, c], stack[top + 2, 2, c] = h20, h12, v2
                stack[top + 3, 0, c], stack[top + 3, 1, c], stack[top + 3, 2, c] = h12, h20, h01
            for child in range(4):
                depth[top + child] = dep + 1
            top += 4
    return ax, ay, az


@dual_kernel(work=lambda targets, nodes, faces, f, shares, ptr, near_faces, *_:
             40 * near_faces.shape[0],             # ~ a few pieces of 7 points per pair
             cache=True, fastmath=_FASTMATH, error_model="numpy")
def _target_correction_kernel(targets, nodes, faces, f, shares, ptr, near_faces,
                              bary, wts, ratio, max_depth, active, max_touch, nchunks):
    """Per listed target: the faces that are leaves as they stand (longest edge
    within ``ratio`` times the distance to their nearest corner or centroid,
    :func:`_adaptive`'s first test) take the 7-point rule in 8 vector lanes,
    the others :func:`_adaptive`; the point forces to remove are gathered per
    source node first (each node's share summed over the listed faces it is a
    corner of), so each is evaluated once. ``active`` holds the targets with
    listed faces, dealt out cyclically to ``nchunks`` chunks: those close to
    the surface, which need deep subdivision, tend to be consecutive."""
    k = targets.shape[0]
    n = nodes.shape[0]
    out = np.zeros((k, 3))
    cap = 4 * max_depth + 8
    na = active.shape[0]
    nchunks = max(1, min(na, nchunks))
    r2max = ratio * ratio
    for chunk in numba.prange(nchunks):
        stack = np.empty((cap, 3, 3))
        depth = np.empty(cap, dtype=np.int64)
        pts = np.empty((3, 3))
        b = np.empty((3, 3))
        coef = np.zeros(n)
        stamp = np.full(n, -1, dtype=np.int64)
        touched = np.empty(max_touch, dtype=np.int64)
        accx = np.zeros(_NQ)
        accy = np.zeros(_NQ)
        accz = np.zeros(_NQ)
        qb = np.zeros((3, _NQ))
        qw = np.zeros(_NQ)
        for q in range(bary.shape[0]):
            qw[q] = wts[q]
            for a in range(3):
                qb[a, q] = bary[q, a]
        for a in range(3):
            qb[a, _NQ - 1] = 1.0 / 3.0
        for ia in range(chunk, na, nchunks):
            i = active[ia]
            x0 = targets[i, 0]
            x1 = targets[i, 1]
            x2 = targets[i, 2]
            ax = 0.0
            ay = 0.0
            az = 0.0
            for q in range(_NQ):
                accx[q] = 0.0
                accy[q] = 0.0
                accz[q] = 0.0
            nt = 0
            for m in range(ptr[i], ptr[i + 1]):
                t = near_faces[m]
                a0, a1, a2 = faces[t, 0], faces[t, 1], faces[t, 2]
                size2 = 0.0
                for a in range(3):
                    e = 0.0
                    for c in range(3):
                        e += (nodes[faces[t, (a + 1) % 3], c] - nodes[faces[t, a], c]) ** 2
                    size2 = max(size2, e)
                dist2 = 1e300
                for a in range(4):
                    e = 0.0
                    for c in range(3):
                        y = nodes[faces[t, a], c] if a < 3 else (
                            nodes[a0, c] + nodes[a1, c] + nodes[a2, c]) / 3.0
                        e += (targets[i, c] - y) ** 2
                    dist2 = min(dist2, e)
                if max_depth == 0 or size2 <= r2max * dist2:
                    p0 = nodes[a0]
                    p1 = nodes[a1]
                    p2 = nodes[a2]
                    g0 = f[a0]
                    g1 = f[a1]
                    g2 = f[a2]
                    cx = (p1[1] - p0[1]) * (p2[2] - p0[2]) - (p1[2] - p0[2]) * (p2[1] - p0[1])
                    cy = (p1[2] - p0[2]) * (p2[0] - p0[0]) - (p1[0] - p0[0]) * (p2[2] - p0[2])
                    cz = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0])
                    area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
                    for q in range(_NQ):          # independent lanes: vectorised
                        l0 = qb[0, q]
                        l1 = qb[1, q]
                        l2 = qb[2, q]
                        w = qw[q] * area
                        dx = x0 - (l0 * p0[0] + l1 * p1[0] + l2 * p2[0])
                        dy = x1 - (l0 * p0[1] + l1 * p1[1] + l2 * p2[1])
                        dz = x2 - (l0 * p0[2] + l1 * p1[2] + l2 * p2[2])
                        gx = w * (l0 * g0[0] + l1 * g1[0] + l2 * g2[0])
                        gy = w * (l0 * g0[1] + l1 * g1[1] + l2 * g2[1])
                        gz = w * (l0 * g0[2] + l1 * g1[2] + l2 * g2[2])
                        r2 = dx * dx + dy * dy + dz * dz
                        nz = r2 > 0.0
                        rinv = 1.0 / np.sqrt(r2 if nz else 1.0)
                        rinv = rinv if nz else 0.0
                        fr = (dx * gx + dy * gy + dz * gz) * rinv * rinv
                        accx[q] += (gx + fr * dx) * rinv
                        accy[q] += (gy + fr * dy) * rinv
                        accz[q] += (gz + fr * dz) * rinv
                else:
                    sx, sy, sz = _adaptive(targets[i], nodes[a0], nodes[a1], nodes[a2], f[a0],
                                           f[a1], f[a2], bary, wts, ratio, max_depth, stack,
                                           depth, pts, b)
                    ax += sx
                    ay += sy
                    az += sz
                for a in range(3):
                    j = faces[t, a]
                    if stamp[j] != i:
                        stamp[j] = i
                        coef[j] = 0.0
                        touched[nt] = j
                        nt += 1
                    coef[j] += shares[t, a]
            for q in range(_NQ):
                ax += accx[q]
                ay += accy[q]
                az += accz[q]
            for m in range(nt):
                j = touched[m]
                w = coef[j]
                jx, jy, jz = _jf_safe(x0 - nodes[j, 0], x1 - nodes[j, 1], x2 - nodes[j, 2],
                                      w * f[j, 0], w * f[j, 1], w * f[j, 2])
                ax -= jx
                ay -= jy
                az -= jz
            out[i, 0] = ax
            out[i, 1] = ay
            out[i, 2] = az
    return out


@numba.njit(cache=True, fastmath=_FASTMATH)
def _target_correction_simple(targets, nodes, faces, f, shares, ptr, near_faces,
                              bary, wts, ratio, max_depth):
    """Simple twin of :func:`_target_correction_kernel`: every listed face by
    :func:`_adaptive`, every corner's point force subtracted on its own."""
    k = targets.shape[0]
    out = np.zeros((k, 3))
    cap = 4 * max_depth + 8
    for i in range(k):
        if ptr[i + 1] == ptr[i]:
            continue
        stack = np.empty((cap, 3, 3))
        depth = np.empty(cap, dtype=np.int64)
        pts = np.empty((3, 3))
        b = np.empty((3, 3))
        x = targets[i]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for m in range(ptr[i], ptr[i + 1]):
            t = near_faces[m]
            a0, a1, a2 = faces[t, 0], faces[t, 1], faces[t, 2]
            sx, sy, sz = _adaptive(x, nodes[a0], nodes[a1], nodes[a2], f[a0], f[a1], f[a2],
                                   bary, wts, ratio, max_depth, stack, depth, pts, b)
            ax += sx
            ay += sy
            az += sz
            for a in range(3):
                j = faces[t, a]
                jx, jy, jz = _jf_safe(x[0] - nodes[j, 0], x[1] - nodes[j, 1], x[2] - nodes[j, 2],
                                      shares[t, a] * f[j, 0], shares[t, a] * f[j, 1],
                                      shares[t, a] * f[j, 2])
                ax -= jx
                ay -= jy
                az -= jz
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az
    return out



#: The 7-point rule padded to 8 points (the eighth at the centroid with zero
#: weight), so that the near-field loop over a face's points runs over a
#: contiguous block of 8 that LLVM vectorises.
_NQ = 8


@dual_kernel(work=lambda nodes, faces, *_: 100 * faces.shape[0], cache=True)
def _face_quadrature(nodes, faces, f, areas, bary, wts):
    """Per face: 7-point positions ``xq (M, 3, 8)`` and weighted densities
    ``fq = w_q A_t f(y_q) (M, 3, 8)``, padded with a zero-weight eighth point."""
    m = faces.shape[0]
    nq = bary.shape[0]
    xq = np.empty((m, 3, _NQ))
    fq = np.zeros((m, 3, _NQ))
    for t in numba.prange(m):
        for c in range(3):
            for q in range(nq):
                y = 0.0
                g = 0.0
                for a in range(3):
                    y += bary[q, a] * nodes[faces[t, a], c]
                    g += bary[q, a] * f[faces[t, a], c]
                xq[t, c, q] = y
                fq[t, c, q] = wts[q] * areas[t] * g
            xq[t, c, _NQ - 1] = (nodes[faces[t, 0], c] + nodes[faces[t, 1], c]
                                 + nodes[faces[t, 2], c]) / 3.0
    return xq, fq


# ---------------------------------------------------------------------------
# corrections (velocities times 8 pi mu)
# ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _gauss_legendre01(n):
    """Gauss-Legendre points and weights on [0, 1] (cached: read-only arrays)."""
    x, w = np.polynomial.legendre.leggauss(int(n))
    x, w = 0.5 * (x + 1.0), 0.5 * w
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def self_correction(mesh: Mesh, density: np.ndarray, shares: np.ndarray, plan: SelfPlan,
                    settings: QuadratureSettings) -> np.ndarray:
    """Singular and near-field correction at the nodes, ``(N, 3)``, times ``8 pi mu``.

    ``density (N, 3)`` P1 force per area; ``shares (M, 3)`` the far field's
    corner weights (:func:`corner_shares`).
    """
    nodes, faces = mesh.nodes, mesh.faces
    xq, fq = _face_quadrature(nodes, faces, density, mesh.face_areas, GAUSS7_BARY, GAUSS7_WEIGHTS)
    gv, gw = _gauss_legendre01(settings.singular_points)
    return _self_correction_kernel(nodes, faces, density, shares, mesh.face_areas,
                                   plan.ring_ptr, plan.ring_faces, plan.ring_corner,
                                   plan.near_ptr, plan.near_faces, xq, fq, gv, gw, plan.max_touch,
                                   8 * numba.get_num_threads())


def target_correction(mesh: Mesh, density: np.ndarray, shares: np.ndarray, targets: np.ndarray,
                      settings: QuadratureSettings, pairs=None) -> np.ndarray:
    """Near-singular correction at off-surface ``targets (K, 3)``, times ``8 pi mu``.

    ``pairs`` (optional): the lists of :func:`near_pairs`. Equals
    :func:`target_correction_direct` to rounding.
    """
    if pairs is None:
        pairs = near_pairs(mesh, targets, settings.near_singular_radius * mesh.mean_edge_length)
    ptr, near = pairs
    if len(near) == 0:
        return np.zeros((len(targets), 3))
    counts = np.diff(ptr)
    active = np.flatnonzero(counts)
    return _target_correction_kernel(
        targets, mesh.nodes, mesh.faces, density, shares, ptr, near, GAUSS7_BARY, GAUSS7_WEIGHTS,
        float(settings.subdivision_ratio), settings.off_surface_depth, active,
        3 * int(counts.max()), 8 * numba.get_num_threads())


def target_correction_direct(mesh: Mesh, density: np.ndarray, shares: np.ndarray,
                             targets: np.ndarray, settings: QuadratureSettings,
                             pairs=None) -> np.ndarray:
    """Simple twin of :func:`target_correction` (same signature and result):
    every listed face by adaptive subdivision, one thread."""
    if pairs is None:
        pairs = near_pairs(mesh, targets, settings.near_singular_radius * mesh.mean_edge_length)
    ptr, near = pairs
    return _target_correction_simple(targets, mesh.nodes, mesh.faces, density, shares, ptr, near,
                                     GAUSS7_BARY, GAUSS7_WEIGHTS, float(settings.subdivision_ratio),
                                     settings.off_surface_depth)


# ---------------------------------------------------------------------------
# dense matrix of the on-surface operator (the squirmer's system)
# ---------------------------------------------------------------------------

@numba.njit(inline="always")
def _add_block(mat, i, j, w, dx, dy, dz):
    """``mat[i, :, j, :] += w J(d)``."""
    r2 = dx * dx + dy * dy + dz * dz
    rinv = 1.0 / np.sqrt(r2)
    r3 = w * rinv * rinv * rinv
    d = (dx, dy, dz)
    for a in range(3):
        for b in range(3):
            mat[i, a, j, b] += r3 * d[a] * d[b]
        mat[i, a, j, a] += w * rinv


@numba.njit(parallel=True, cache=True)
def _self_matrix_kernel(nodes, faces, weights, shares, areas, ring_ptr, ring_faces, ring_corner,
                        near_ptr, near_faces, bary, wts, gv, gw):
    n = nodes.shape[0]
    mat = np.zeros((n, 3, n, 3))
    for i in numba.prange(n):
        x = nodes[i]
        for j in range(n):
            if j != i:
                _add_block(mat, i, j, weights[j], x[0] - nodes[j, 0], x[1] - nodes[j, 1],
                           x[2] - nodes[j, 2])
        for k in range(ring_ptr[i], ring_ptr[i + 1]):
            t = ring_faces[k]
            c = ring_corner[k]
            b = faces[t, (c + 1) % 3]
            d = faces[t, (c + 2) % 3]
            e1 = nodes[b] - x
            e2 = nodes[d] - nodes[b]
            for q in range(gv.shape[0]):
                v = gv[q]
                s0 = e1[0] + v * e2[0]
                s1 = e1[1] + v * e2[1]
                s2 = e1[2] + v * e2[2]
                w = gw[q] * areas[t]
                _add_block(mat, i, i, w, s0, s1, s2)
                _add_block(mat, i, b, w * (1.0 - v), s0, s1, s2)
                _add_block(mat, i, d, w * v, s0, s1, s2)
            for a in ((c + 1) % 3, (c + 2) % 3):
                j = faces[t, a]
                _add_block(mat, i, j, -shares[t, a], x[0] - nodes[j, 0], x[1] - nodes[j, 1],
                           x[2] - nodes[j, 2])
        for k in range(near_ptr[i], near_ptr[i + 1]):
            t = near_faces[k]
            for q in range(bary.shape[0]):
                y0 = 0.0
                y1 = 0.0
                y2 = 0.0
                for a in range(3):
                    j = faces[t, a]
                    y0 += bary[q, a] * nodes[j, 0]
                    y1 += bary[q, a] * nodes[j, 1]
                    y2 += bary[q, a] * nodes[j, 2]
                for a in range(3):
                    _add_block(mat, i, faces[t, a], wts[q] * areas[t] * bary[q, a],
                               x[0] - y0, x[1] - y1, x[2] - y2)
            for a in range(3):
                j = faces[t, a]
                _add_block(mat, i, j, -shares[t, a], x[0] - nodes[j, 0], x[1] - nodes[j, 1],
                           x[2] - nodes[j, 2])
    return mat


def single_layer_matrix(mesh: Mesh, *, mu: float = 1.0, weights: str = "barycentric",
                        plan: SelfPlan | None = None,
                        settings: QuadratureSettings = QuadratureSettings()) -> np.ndarray:
    """Dense matrix ``(3N, 3N)`` of the on-surface single layer at the nodes.

    ``(matrix @ density.ravel()).reshape(N, 3)`` equals
    ``single_layer(mesh, density, weights=weights, plan=plan, settings=settings)``
    (row ``3 i + alpha``, column ``3 j + beta``). Memory ``72 N^2`` bytes.
    """
    if plan is None:
        plan = self_plan(mesh, near_field_radius=settings.near_field_radius)
    shares = corner_shares(mesh, weights)
    w = nodal_weights(mesh, weights)
    gv, gw = _gauss_legendre01(settings.singular_points)
    mat = _self_matrix_kernel(mesh.nodes, mesh.faces, w, shares, mesh.face_areas,
                              plan.ring_ptr, plan.ring_faces, plan.ring_corner,
                              plan.near_ptr, plan.near_faces, GAUSS7_BARY, GAUSS7_WEIGHTS, gv, gw)
    n = mesh.n_nodes
    return mat.reshape(3 * n, 3 * n) / (8.0 * np.pi * mu)


# ---------------------------------------------------------------------------
# the operator
# ---------------------------------------------------------------------------

def _check_density(mesh, density):
    density = np.asarray(density, dtype=np.float64)
    if density.shape != (mesh.n_nodes, 3):
        raise ValueError(f"density must have shape ({mesh.n_nodes}, 3), got {density.shape}")
    if not np.all(np.isfinite(density)):
        raise ValueError("density contains NaN or infinite values")
    return density


def _reference_of(mesh: Mesh, reference: Mesh | None) -> Mesh:
    """The mesh whose geometry sizes the near-field lists: ``reference`` or ``mesh`` itself."""
    if reference is None:
        return mesh
    check_mesh("reference", reference)
    if reference.faces.shape != mesh.faces.shape or not (
            reference.topology is mesh.topology or np.array_equal(reference.faces, mesh.faces)):
        raise ValueError("reference must have the faces of mesh (the same surface undeformed)")
    return reference


def _part(clock, name: str):
    return clock.part(name) if clock is not None else contextlib.nullcontext()


def single_layer(mesh: Mesh, density, targets=None, *, mu: float = 1.0,
                 weights: str = "barycentric", plan: SelfPlan | None = None,
                 settings: QuadratureSettings = QuadratureSettings(), pairs=None,
                 reference: Mesh | None = None, clock=None,
                 precision: str = "float64", far_field=None) -> np.ndarray:
    """Velocity induced by the single layer of a P1 density (docs/model.md section 4).

    ``u(x) = 1/(8 pi mu) int_S J(x - y) f(y) dS_y``.

    Parameters
    ----------
    mesh : Mesh
        The source surface.
    density : (N, 3) float64
        Force per area exerted on the fluid at the nodes (P1 over the faces).
    targets : (K, 3) float64, optional
        Evaluation points off the surface (inside, outside, or close to it);
        the surface's own nodes when omitted (singular evaluation).
    mu : float
        Viscosity.
    weights : {"barycentric", "mixed"}
        Nodal weights of the far-field point forces ``F_j = f_j w_j``:
        barycentric thirds (the exact P1 integral) or mixed Voronoi areas
        (the membrane, whose density is nodal force over mixed area, so that
        the point forces are the nodal forces themselves).
    plan : SelfPlan, optional
        Prebuilt on-surface neighbour lists (:func:`self_plan`); when omitted,
        the plan of ``reference`` (cached on that mesh, built on first use).
    settings : QuadratureSettings
    pairs : (ptr, faces), optional
        Prebuilt near-singular lists for ``targets`` (:func:`near_pairs`).
    reference : Mesh, optional
        The same surface (same faces) in the geometry that sizes the near
        field: the on-surface lists are built from it and the near-singular
        radius is ``near_singular_radius`` times its mean edge. Pass a
        deforming body's reference mesh (the lists are then Lagrangian and
        the radii do not follow the deformation); default ``mesh`` itself.
    clock : capswim.timing.Clock, optional
        Receives the wall time of the far-field sum (``"far_field"``) and of
        the corrections with their neighbour lists (``"corrections"``).
    precision : {"float64", "mixed"}
        Precision of the far-field sum (:func:`capswim.kernels.stokeslet_sum`);
        the corrections are always float64.
    far_field : callable, optional
        The far-field sum, called as ``far_field(sources, forces, targets,
        mu=mu)`` like :func:`capswim.kernels.stokeslet_sum`: a problem's
        :class:`capswim.kernels.FarField` with its backend and precision
        (``precision`` is then not used); default the CPU sum.

    Returns
    -------
    (N, 3) or (K, 3) float64 velocity.
    """
    check_mesh("mesh", mesh)
    density = _check_density(mesh, density)
    if not (np.isfinite(mu) and mu > 0):
        raise ValueError(f"mu must be a positive finite number, got {mu!r}")
    sized = _reference_of(mesh, reference)
    shares = corner_shares(mesh, weights)
    forces = density * nodal_weights(mesh, weights)[:, None]
    if targets is None:
        if plan is None:
            plan = self_plan(sized, near_field_radius=settings.near_field_radius)
        with _part(clock, "far_field"):
            u = (stokeslet_sum(mesh.nodes, forces, mu=mu, precision=precision) if far_field is None
                 else far_field(mesh.nodes, forces, mu=mu))
        with _part(clock, "corrections"):
            corr = self_correction(mesh, density, shares, plan, settings)
        return u + corr / (8.0 * np.pi * mu)
    targets = np.asarray(targets, dtype=np.float64)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets must have shape (K, 3), got {targets.shape}")
    if not np.all(np.isfinite(targets)):
        raise ValueError("targets contain NaN or infinite values")
    with _part(clock, "far_field"):
        u = (stokeslet_sum(mesh.nodes, forces, targets, mu=mu, precision=precision)
             if far_field is None else far_field(mesh.nodes, forces, targets, mu=mu))
    with _part(clock, "corrections"):
        if pairs is None:
            pairs = near_pairs(mesh, targets, settings.near_singular_radius * sized.mean_edge_length)
        corr = target_correction(mesh, density, shares, targets, settings, pairs)
    return u + corr / (8.0 * np.pi * mu)

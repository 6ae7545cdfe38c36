"""Neighbour lists: which triangles take which rule around each target.

- :func:`self_plan` (a :class:`SelfPlan`, built once from a surface's
  reference geometry and kept in the mesh's own store): around every node,
  its one-ring (the singular rule) and the faces within
  ``near_field_radius`` mean edges (the near-field rule);
- :func:`near_pairs`: around off-surface targets, the faces whose centroid
  lies within a radius (the near-singular rule), as CSR lists.

Indices are ``int64``; lengths in the caller's units.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property

import numba
import numpy as np
from scipy.spatial import cKDTree

from ..mesh import Mesh

__all__ = ["SelfPlan", "self_plan", "near_pairs"]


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
    radius = float(near_field_radius)
    return mesh.derive(("self_plan", radius), lambda: _build_self_plan(mesh, radius))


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

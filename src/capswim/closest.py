"""Closest points and inside tests between a point set and a triangulated surface.

The geometry of contact (docs/model.md sections 5 and 7.7), apart from the
repulsion laws that use it (:mod:`capswim.contact`):

- the exact closest point of a triangle to a point, and of a surface to each of
  many points within a cut-off (:func:`nearest_points_on_surface`: a k-d tree
  of the face centroids, then the candidate faces in Numba);
- the smallest distance of a point set to a surface at any separation
  (:func:`min_surface_distance`: a pruned exact scan);
- the generalised winding number of a closed outward surface, the sum of the
  triangles' signed solid angles over ``4 pi`` (Van Oosterom & Strackee
  1983): 1 inside and 0 outside, and so on crumpled patches where a test by
  the nearest triangle's normal gives false alarms (:func:`inside`).

Lengths in any unit (the package's: ``a_s``).
"""

from __future__ import annotations

import itertools

import numba
import numpy as np
from scipy.spatial import cKDTree

from .arguments import check_mesh, check_points
from .kernels.cpu import dual_kernel
from .mesh import Mesh
from .quadrature import near_pairs

__all__ = ["closest_point_on_triangle", "nearest_points_on_surface", "min_surface_distance",
           "winding_number", "inside"]


# ---------------------------------------------------------------------------
# point-triangle closest point (Numba)
# ---------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=False)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p and its barycentric weights.

    Ericson, Real-Time Collision Detection (2005), section 5.1.5: the
    Voronoi region of p (three vertices, three edges, the face) is found
    from six dot products. Returns ``(u, v, w)`` with ``q = u a + v b + w c``.
    """
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0                                  # vertex a
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0                                  # vertex b
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return 1.0 - v, v, 0.0                                # edge ab
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0                                  # vertex c
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return 1.0 - w, 0.0, w                                # edge ac
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - w, w                                # edge bc
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return 1.0 - v - w, v, w                                  # face interior


def closest_point_on_triangle(p, a, b, c):
    """Closest point of the triangle ``abc`` to the point ``p``.

    Ericson, Real-Time Collision Detection (2005), section 5.1.5.

    Parameters
    ----------
    p, a, b, c : (3,) float
        The query point and the triangle's corners.

    Returns
    -------
    closest : (3,) float64
        The closest point ``q`` of the (closed) triangle.
    bary : (3,) float64
        Its barycentric weights ``(u, v, w)``, non-negative, summing to 1,
        ``q = u a + v b + w c``; exactly one 1 in a vertex region, one exact
        0 in an edge region.
    """
    p, a, b, c = (np.asarray(x, dtype=np.float64).reshape(3) for x in (p, a, b, c))
    u, v, w = _closest_on_triangle(p[0], p[1], p[2], a[0], a[1], a[2],
                                   b[0], b[1], b[2], c[0], c[1], c[2])
    bary = np.array([u, v, w])
    return bary[0] * a + bary[1] * b + bary[2] * c, bary


@dual_kernel(pairs=lambda points, nodes, faces, ptr, cand, *_: 8 * cand.shape[0],
             cache=True, fastmath=False)
def _nearest_over_candidates(points, nodes, faces, ptr, cand, max_distance,
                             dist, face, bary, closest):
    """For each point, the closest point over its candidate faces ``cand[ptr[k]:ptr[k+1]]``.

    Fills ``dist (K,)``, ``face (K,)``, ``bary (K, 3)``, ``closest (K, 3)``;
    a point with no candidate within ``max_distance`` gets ``inf``, ``-1``
    and NaN. Ties keep the first candidate in list order.
    """
    for k in numba.prange(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        best = np.inf
        bf = -1
        bu = np.nan
        bv = np.nan
        bw = np.nan
        for j in range(ptr[k], ptr[k + 1]):
            m = cand[j]
            i0, i1, i2 = faces[m, 0], faces[m, 1], faces[m, 2]
            ax, ay, az = nodes[i0, 0], nodes[i0, 1], nodes[i0, 2]
            bx, by, bz = nodes[i1, 0], nodes[i1, 1], nodes[i1, 2]
            cx, cy, cz = nodes[i2, 0], nodes[i2, 1], nodes[i2, 2]
            u, v, w = _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
            qx = u * ax + v * bx + w * cx
            qy = u * ay + v * by + w * cy
            qz = u * az + v * bz + w * cz
            r2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
            if r2 < best:
                best = r2
                bf = m
                bu, bv, bw = u, v, w
        r = np.sqrt(best)
        if bf >= 0 and r <= max_distance:
            dist[k] = r
            face[k] = bf
            bary[k, 0], bary[k, 1], bary[k, 2] = bu, bv, bw
            i0, i1, i2 = faces[bf, 0], faces[bf, 1], faces[bf, 2]
            for d in range(3):
                closest[k, d] = bu * nodes[i0, d] + bv * nodes[i1, d] + bw * nodes[i2, d]
        else:
            dist[k] = np.inf
            face[k] = -1
            for d in range(3):
                bary[k, d] = np.nan
                closest[k, d] = np.nan


def _run_nearest(points, mesh, ptr, cand, max_distance):
    k = len(points)
    dist = np.empty(k)
    face = np.empty(k, dtype=np.int64)
    bary = np.empty((k, 3))
    closest = np.empty((k, 3))
    _nearest_over_candidates(points, mesh.nodes, mesh.faces, ptr.astype(np.int64), cand.astype(np.int64),
           float(max_distance), dist, face, bary, closest)
    return dist, face, bary, closest


def _csr(lists):
    """CSR pointer and flat index array of a sequence of index lists."""
    lengths = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    ptr = np.zeros(len(lists) + 1, dtype=np.int64)
    np.cumsum(lengths, out=ptr[1:])
    flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(ptr[-1]))
    return ptr, flat


def _gather_rows(ptr, data, rows):
    """CSR (pointer, flat) of the rows ``rows`` of the CSR array ``(ptr, data)``."""
    lengths = ptr[rows + 1] - ptr[rows]
    out_ptr = np.zeros(len(rows) + 1, dtype=np.int64)
    np.cumsum(lengths, out=out_ptr[1:])
    offsets = np.arange(out_ptr[-1], dtype=np.int64) - np.repeat(out_ptr[:-1], lengths)
    return out_ptr, data[np.repeat(ptr[rows], lengths) + offsets]


def _face_radius(mesh: Mesh) -> float:
    """An upper bound of the faces' centroid-to-corner distances: 2/3 of the longest edge.

    (A centroid lies 2/3 of a median from its corner, and a median is no
    longer than the longest edge.) Cheaper than the exact maximum and as safe
    for a candidate search.
    """
    return 2.0 / 3.0 * mesh.longest_edge


def nearest_points_on_surface(points, mesh: Mesh, *, max_distance: float = np.inf):
    """Exact closest point of each point to a triangulated surface.

    Point-triangle closest point (Ericson 2005, section 5.1.5) over
    candidate triangles found by their centroids (a bounding-box filter and a
    scan, :func:`capswim.quadrature.near_pairs`): a triangle within
    ``max_distance`` of ``x`` has its centroid within ``max_distance + rho``
    of ``x``, ``rho`` the largest centroid-to-corner distance. With ``max_distance = inf`` the exact distance to the faces of
    the nearest node bounds the distance from above by ``D``, and the
    candidates are the faces with a centroid within ``D + rho``.

    Parameters
    ----------
    points : (K, 3) float
        Query points (length units of the mesh).
    mesh : Mesh
        The surface (any triangulation; closedness is not needed).
    max_distance : float > 0 or inf, keyword-only
        Points farther than this from every triangle are reported as
        "not found".

    Returns
    -------
    distance : (K,) float64
        Euclidean distance to the surface; ``inf`` where not found.
    face : (K,) int64
        Index of the face holding the closest point (the first in candidate
        order, i.e. the lowest index, on ties, e.g. a closest point at a node);
        ``-1`` where not found.
    bary : (K, 3) float64
        Barycentric weights of the closest point on ``face`` (corner order of
        ``mesh.faces[face]``); NaN where not found.
    closest : (K, 3) float64
        The closest points; NaN where not found.
    """
    points = check_points("points", points)
    mesh = check_mesh("mesh", mesh)
    max_distance = float(max_distance)
    if not (max_distance > 0.0):
        raise ValueError(f"max_distance must be > 0 (or inf), got {max_distance!r}")
    if len(points) == 0:
        return (np.empty(0), np.empty(0, dtype=np.int64), np.empty((0, 3)), np.empty((0, 3)))
    rho = _face_radius(mesh)
    if np.isfinite(max_distance):
        radius = max_distance + rho
    else:
        # upper bound: exact distance to the faces around the nearest node
        _, near = cKDTree(mesh.nodes).query(points)
        topo = mesh.topology
        ptr, cand = _gather_rows(topo.vertex_faces_ptr, topo.vertex_faces,
                                 np.asarray(near, dtype=np.int64))
        bound, *_ = _run_nearest(points, mesh, ptr, cand, np.inf)
        radius = bound + rho
    radius = radius * (1.0 + 1e-12) + 1e-12         # rounding margin
    if np.isfinite(max_distance):
        # one radius for all: a bounding-box filter and a scan beat a k-d tree
        ptr, cand = near_pairs(mesh, points, radius)
    else:
        lists = cKDTree(mesh.face_centroids).query_ball_point(points, radius, return_sorted=True)
        ptr, cand = _csr(lists)
    return _run_nearest(points, mesh, ptr, cand, max_distance)



@dual_kernel(pairs=lambda points, nodes, faces, *_: points.shape[0] * faces.shape[0],
             cache=True, fastmath=False)
def _min_distance_pruned(points, nodes, faces, centroids, rho, upper, out):
    """``out[k] = min(upper, distance of points[k] to the faces)``, skipping
    faces whose centroid is farther than ``out[k] + rho`` (they cannot be closer)."""
    for k in numba.prange(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        best = upper
        for m in range(faces.shape[0]):
            dx = px - centroids[m, 0]
            dy = py - centroids[m, 1]
            dz = pz - centroids[m, 2]
            reach = best + rho
            if dx * dx + dy * dy + dz * dz > reach * reach:
                continue
            i0, i1, i2 = faces[m, 0], faces[m, 1], faces[m, 2]
            ax, ay, az = nodes[i0, 0], nodes[i0, 1], nodes[i0, 2]
            bx, by, bz = nodes[i1, 0], nodes[i1, 1], nodes[i1, 2]
            cx, cy, cz = nodes[i2, 0], nodes[i2, 1], nodes[i2, 2]
            u, v, w = _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
            qx = u * ax + v * bx + w * cx
            qy = u * ay + v * by + w * cy
            qz = u * az + v * bz + w * cz
            r = np.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
            if r < best:
                best = r
        out[k] = best


def _min_gap_surface(points, mesh, rho):
    """Exact smallest point-to-surface distance over all points (any separation).

    ``U``, the distance from the squirmer nodes to the few capsule nodes
    nearest their centroid ``c``, bounds it from above. A face whose centroid
    is farther than ``U + rho`` from every point (by the bounding sphere of
    the points about ``c``) cannot attain it and is dropped; the rest are
    scanned per point with the running bound (Numba). No k-d tree: its
    queries are slowest exactly when the surfaces are far and concentric.
    """
    c = points.mean(axis=0)
    spread = float(np.sqrt(((points - c) ** 2).sum(axis=1).max()))
    to_c = np.sqrt(((mesh.nodes - c) ** 2).sum(axis=1))
    few = mesh.nodes[np.argsort(to_c)[:8]]
    upper = float(np.sqrt(((points[:, None, :] - few[None, :, :]) ** 2).sum(axis=2).min()))
    centroids = mesh.face_centroids
    reach = np.sqrt(((centroids - c) ** 2).sum(axis=1)) - spread
    keep = np.flatnonzero(reach <= (upper + rho) * (1.0 + 1e-12) + 1e-12)
    out = np.empty(len(points))
    _min_distance_pruned(points, mesh.nodes, np.ascontiguousarray(mesh.faces[keep]),
           np.ascontiguousarray(centroids[keep]), rho * (1.0 + 1e-12) + 1e-12, upper, out)
    return float(out.min())


def min_surface_distance(points, mesh: Mesh) -> float:
    """Exact smallest distance from any of ``points (K, 3)`` to the triangulated ``mesh``.

    The pruned exact search of :func:`_min_gap_surface` (no cut-off): about
    ten times cheaper than :func:`nearest_points_on_surface` for one point on
    a level-5 capsule, so a run can report it every output row.
    """
    x = check_points("points", points)
    if len(x) == 0:
        raise ValueError("points: expected at least one point, got none")
    mesh = check_mesh("mesh", mesh)
    return _min_gap_surface(x, mesh, _face_radius(mesh))



# ---------------------------------------------------------------------------
# winding number (penetration test)
# ---------------------------------------------------------------------------

@dual_kernel(pairs=lambda points, nodes, faces, out: 4 * points.shape[0] * faces.shape[0],
             cache=True, fastmath=False)
def _winding(points, nodes, faces, out):
    """Sum of signed solid angles / (4 pi), Van Oosterom & Strackee (1983).

    ``tan(Omega/2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)``
    with ``a, b, c`` the corners relative to the point.
    """
    m = faces.shape[0]
    for k in numba.prange(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        total = 0.0
        for f in range(m):
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            ax, ay, az = nodes[i0, 0] - px, nodes[i0, 1] - py, nodes[i0, 2] - pz
            bx, by, bz = nodes[i1, 0] - px, nodes[i1, 1] - py, nodes[i1, 2] - pz
            cx, cy, cz = nodes[i2, 0] - px, nodes[i2, 1] - py, nodes[i2, 2] - pz
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            det = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx)
                   + az * (bx * cy - by * cx))
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (ax * cx + ay * cy + az * cz) * lb + (bx * cx + by * cy + bz * cz) * la)
            total += 2.0 * np.arctan2(det, den)
        out[k] = total / (4.0 * np.pi)


def winding_number(points, mesh: Mesh) -> np.ndarray:
    """Generalised winding number of each point with respect to a closed surface.

    ``w(x) = (1 / 4 pi) sum_faces Omega_f(x)``, ``Omega_f`` the signed solid
    angle of face ``f`` seen from ``x`` (Van Oosterom & Strackee 1983). For a
    closed, outward-oriented (counter-clockwise seen from outside) surface
    ``w = 1`` inside and ``0`` outside, to rounding, however close to the
    surface and however crumpled it is; a point on the surface gets an
    intermediate value. docs/model.md section 7.7. Cost ``K x M`` (parallel
    over points).

    Parameters
    ----------
    points : (K, 3) float
    mesh : Mesh
        A closed, consistently outward-oriented surface.

    Returns
    -------
    (K,) float64
    """
    points = check_points("points", points)
    mesh = check_mesh("mesh", mesh)
    out = np.empty(len(points))
    if len(points):
        _winding(points, mesh.nodes, mesh.faces, out)
    return out


def inside(points, mesh: Mesh) -> np.ndarray:
    """``(K,) bool``: points inside the closed surface (winding number > 0.5)."""
    return winding_number(points, mesh) > 0.5

"""The off-surface correction: the near-singular rule at targets close to a surface.

For a target within ``near_singular_radius`` mean edges of a triangle
(docs/model.md section 4.6): adaptive subdivision of the triangle into four
until each piece is smaller than ``subdivision_ratio`` times its distance to
the target, then the 7-point rule on each piece (``"gauss"``: the 7-point
rule on the triangle itself); minus the point forces the triangle gave the
far field; the whole difference times the face's weight (:func:`blend_weights`,
``near_singular_blend``; 1 by default). :func:`target_correction` and its
simple twin :func:`target_correction_direct` agree to rounding. Velocities
times ``8 pi mu``.
"""

from __future__ import annotations

import numba
import numpy as np

from ..kernels.cpu import dual_kernel
from ..mesh import Mesh
from .neighbours import near_pairs
from .rules import _FASTMATH, _NQ, GAUSS7_BARY, GAUSS7_WEIGHTS, _jf_safe
from .settings import QuadratureSettings

__all__ = ["target_correction", "target_correction_direct", "blend_weights"]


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


@dual_kernel(pairs=lambda targets, nodes, faces, f, shares, ptr, near_faces, *_:
             40 * near_faces.shape[0],             # ~ a few pieces of 7 points per pair
             cache=True, fastmath=_FASTMATH, error_model="numpy")
def _target_correction_kernel(targets, nodes, faces, f, shares, ptr, near_faces, near_weights,
                              bary, wts, ratio, max_depth, active, max_touch, nchunks):
    """Per listed target: the faces that are leaves as they stand (longest edge
    within ``ratio`` times the distance to their nearest corner or centroid,
    :func:`_adaptive`'s first test) take the 7-point rule in 8 vector lanes,
    the others :func:`_adaptive`; the point forces to remove are gathered per
    source node first (each node's share summed over the listed faces it is a
    corner of), so each is evaluated once. ``active`` holds the targets with
    listed faces, dealt out cyclically to ``nchunks`` chunks: those close to
    the surface, which need deep subdivision, tend to be consecutive. Each
    pair's whole correction (its integral and its shares) is scaled by its
    weight ``near_weights[m]`` (:func:`blend_weights`); a pair of weight 0 is
    skipped. ``near_weights = None``: every weight 1, a build of its own in
    which Numba prunes the weighting away (the unblended rule, bit for bit)."""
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
                wm = 1.0 if near_weights is None else near_weights[m]   # model.md 4.6
                if wm == 0.0:
                    continue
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
                    area = wm * (0.5 * np.sqrt(cx * cx + cy * cy + cz * cz))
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
                    ax += wm * sx
                    ay += wm * sy
                    az += wm * sz
                for a in range(3):
                    j = faces[t, a]
                    if stamp[j] != i:
                        stamp[j] = i
                        coef[j] = 0.0
                        touched[nt] = j
                        nt += 1
                    coef[j] += wm * shares[t, a]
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
def _target_correction_simple(targets, nodes, faces, f, shares, ptr, near_faces, near_weights,
                              bary, wts, ratio, max_depth):
    """Simple twin of :func:`_target_correction_kernel`: every listed face by
    :func:`_adaptive`, every corner's point force subtracted on its own, each
    pair's integral and shares scaled by its weight ``near_weights[m]`` (None: 1)."""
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
            wm = 1.0 if near_weights is None else near_weights[m]
            if wm == 0.0:
                continue
            t = near_faces[m]
            a0, a1, a2 = faces[t, 0], faces[t, 1], faces[t, 2]
            sx, sy, sz = _adaptive(x, nodes[a0], nodes[a1], nodes[a2], f[a0], f[a1], f[a2],
                                   bary, wts, ratio, max_depth, stack, depth, pts, b)
            ax += wm * sx
            ay += wm * sy
            az += wm * sz
            for a in range(3):
                j = faces[t, a]
                c = wm * shares[t, a]
                jx, jy, jz = _jf_safe(x[0] - nodes[j, 0], x[1] - nodes[j, 1], x[2] - nodes[j, 2],
                                      c * f[j, 0], c * f[j, 1], c * f[j, 2])
                ax -= jx
                ay -= jy
                az -= jz
        out[i, 0] = ax
        out[i, 1] = ay
        out[i, 2] = az
    return out


def blend_weights(distance, radius: float, blend: float) -> np.ndarray:
    """The weight of each listed face's correction (docs/model.md section 4.6).

    ``distance (P,)``: each pair's target-to-centroid distance ``d``;
    ``radius``: the lists' radius ``R`` (length units); ``blend``: ``b`` in
    ``[0, 1)``. With ``b = 0`` every weight is 1 (every listed face fully
    corrected: the reference rule); with ``b > 0`` the C1 smoothstep

        w = 1 for d <= R (1 - b),   w = 0 for d >= R,
        w = s^2 (3 - 2 s),  s = (R - d) / (b R)  between them,

    so that a face's correction has faded out when it leaves the list.
    Returns ``(P,)`` float64.
    """
    d = np.asarray(distance, dtype=np.float64)
    if blend == 0:
        return np.ones_like(d)
    with np.errstate(over="ignore"):           # a tiny b: s overflows to inf, clipped to 1
        s = np.clip((1.0 - d / radius) / blend, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _pair_weights(mesh: Mesh, targets: np.ndarray, pairs, radius: float, blend: float):
    """``(P,)`` :func:`blend_weights` of the CSR ``pairs``, by the distance from each
    target to its listed faces' centroids (those :func:`near_pairs` compares); None
    for ``blend = 0``: every weight 1, which the kernels' build for None skips."""
    if blend == 0:
        return None
    ptr, near = pairs
    owner = np.repeat(np.arange(len(targets)), np.diff(ptr))
    d = np.linalg.norm(targets[owner] - mesh.face_centroids[near], axis=1)
    return blend_weights(d, radius, blend)


def _lists_and_weights(mesh: Mesh, targets: np.ndarray, settings: QuadratureSettings, pairs,
                       radius: float | None):
    """The lists (built when ``pairs`` is None) at ``radius`` (default
    ``near_singular_radius`` mean edges of ``mesh``) and their weights."""
    if radius is None:
        radius = settings.near_singular_radius * mesh.mean_edge_length
    if pairs is None:
        pairs = near_pairs(mesh, targets, radius)
    return pairs, _pair_weights(mesh, targets, pairs, float(radius),
                                float(settings.near_singular_blend))


def target_correction(mesh: Mesh, density: np.ndarray, shares: np.ndarray, targets: np.ndarray,
                      settings: QuadratureSettings, pairs=None, *,
                      radius: float | None = None) -> np.ndarray:
    """Near-singular correction at off-surface ``targets (K, 3)``, times ``8 pi mu``.

    ``pairs`` (optional): the lists of :func:`near_pairs`, built at ``radius``
    (length units; default ``settings.near_singular_radius`` times the mean
    edge of ``mesh``), the radius ``R`` across which ``settings.near_singular_blend``
    blends each face's correction out (:func:`blend_weights`). Equals
    :func:`target_correction_direct` to rounding.
    """
    (ptr, near), weights = _lists_and_weights(mesh, targets, settings, pairs, radius)
    if len(near) == 0:
        return np.zeros((len(targets), 3))
    counts = np.diff(ptr)
    active = np.flatnonzero(counts)
    return _target_correction_kernel(
        targets, mesh.nodes, mesh.faces, density, shares, ptr, near, weights, GAUSS7_BARY,
        GAUSS7_WEIGHTS, float(settings.subdivision_ratio), settings.off_surface_depth, active,
        3 * int(counts.max()), 8 * numba.get_num_threads())


def target_correction_direct(mesh: Mesh, density: np.ndarray, shares: np.ndarray,
                             targets: np.ndarray, settings: QuadratureSettings,
                             pairs=None, *, radius: float | None = None) -> np.ndarray:
    """Simple twin of :func:`target_correction` (same signature and result):
    every listed face by adaptive subdivision, one thread."""
    (ptr, near), weights = _lists_and_weights(mesh, targets, settings, pairs, radius)
    return _target_correction_simple(targets, mesh.nodes, mesh.faces, density, shares, ptr, near,
                                     weights, GAUSS7_BARY, GAUSS7_WEIGHTS,
                                     float(settings.subdivision_ratio), settings.off_surface_depth)

"""The on-surface correction: the singular and near-field rules at a surface's own nodes.

Around each node (docs/model.md sections 4.4-4.5): Duffy's transformation on
its one-ring, ``y = P0 + u (P1 - P0 + v (P2 - P1))``, which turns ``J dS``
into the smooth ``2 A J(s(v)) du dv`` (exact in ``u`` for a linear density,
``v`` by Gauss-Legendre), and the 7-point rule on the near faces; minus the
point forces those faces gave the far field. Velocities times ``8 pi mu``.
"""

from __future__ import annotations

import numba
import numpy as np

from ..kernels.cpu import dual_kernel
from ..mesh import Mesh
from .neighbours import SelfPlan
from .rules import (_FASTMATH, _NQ, GAUSS7_BARY, GAUSS7_WEIGHTS, _face_quadrature,
                    _gauss_legendre01, _jf)
from .settings import QuadratureSettings

__all__ = ["self_correction"]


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



def _self_correction_pairs(nodes, faces, f, shares, areas, ring_ptr, ring_faces, ring_corner,
                          near_ptr, near_faces, xq, fq, gv, *_):
    """~ ten pair equivalents per near face (7 points), one per Duffy point of a ring face."""
    return 10 * near_faces.shape[0] + gv.shape[0] * ring_faces.shape[0]


@dual_kernel(pairs=_self_correction_pairs, cache=True, fastmath=_FASTMATH, error_model="numpy")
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

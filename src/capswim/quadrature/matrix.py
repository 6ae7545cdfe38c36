"""The dense matrix of the on-surface single layer (the squirmer's system, docs/model.md 4.2).

:func:`single_layer_matrix` ``(3N, 3N)`` applies the same far field, Duffy
and near-field rules as :func:`capswim.quadrature.single_layer` at the nodes,
entry by entry, so that the squirmer's rigid-body system can be factorised
once; it is also the on-surface operator's twin in the tests.
"""

from __future__ import annotations

import numba
import numpy as np

from ..mesh import Mesh
from .neighbours import SelfPlan, self_plan
from .rules import GAUSS7_BARY, GAUSS7_WEIGHTS, _gauss_legendre01, corner_shares, nodal_weights
from .settings import QuadratureSettings

__all__ = ["single_layer_matrix"]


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

"""The quadrature rules the corrections share (docs/model.md sections 4.4-4.7).

- Dunavant's 7-point rule of degree 5 on a triangle (:data:`GAUSS7_BARY`,
  barycentric ``(7, 3)``; :data:`GAUSS7_WEIGHTS` ``(7,)``, summing to 1), and
  per face its points and weighted densities padded to 8 lanes
  (``_face_quadrature``: ``xq, fq (M, 3, 8)``);
- the n-point Gauss-Legendre rule on [0, 1] of the Duffy rule's angle
  (``_gauss_legendre01``);
- ``J(d) f`` for one pair (``_jf``; ``_jf_safe`` is zero at ``d = 0`` as the
  far field skips it), ``J(r) = I/|r| + r r^T/|r|^3``;
- the far field's corner shares and nodal weights (:func:`corner_shares`,
  :func:`nodal_weights`: barycentric thirds or mixed Voronoi shares, in
  length^2), which every correction subtracts again.

The Numba helpers here are compiled into the kernels that call them
(``inline="always"``), with the same fast-math flags (``_FASTMATH``).
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from ..kernels.cpu import dual_kernel
from ..mesh import Mesh

__all__ = ["GAUSS7_BARY", "GAUSS7_WEIGHTS", "corner_shares", "nodal_weights"]

#: LLVM's fast-math flags of the correction kernels and the helpers they inline.
_FASTMATH = {"reassoc", "contract", "arcp", "nsz"}

# Dunavant's 7-point rule (degree 5): barycentric points, weights summing to 1.
_a1, _b1 = 0.0597158717897698, 0.4701420641051151
_a2, _b2 = 0.7974269853530873, 0.1012865073234563
GAUSS7_BARY = np.array([
    [1 / 3, 1 / 3, 1 / 3],
    [_a1, _b1, _b1], [_b1, _a1, _b1], [_b1, _b1, _a1],
    [_a2, _b2, _b2], [_b2, _a2, _b2], [_b2, _b2, _a2],
])
GAUSS7_WEIGHTS = np.array([0.225] + [0.1323941527885062] * 3 + [0.1259391805448272] * 3)


#: The 7-point rule padded to 8 points (the eighth at the centroid with zero
#: weight), so that the near-field loop over a face's points runs over a
#: contiguous block of 8 that LLVM vectorises.
_NQ = 8


@dual_kernel(pairs=lambda nodes, faces, *_: 100 * faces.shape[0], cache=True)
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


@functools.lru_cache(maxsize=None)
def _gauss_legendre01(n):
    """Gauss-Legendre points and weights on [0, 1] (cached: read-only arrays)."""
    x, w = np.polynomial.legendre.leggauss(int(n))
    x, w = 0.5 * (x + 1.0), 0.5 * w
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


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

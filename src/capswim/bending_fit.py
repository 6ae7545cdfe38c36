"""Helfrich bending by local surface fits: a pointwise-convergent force density.

docs/model.md section 2.5 (``capsule.bending_scheme = "fit"``). The force
density on the fluid is the first variation of ``(E_b/2) integral (2H)^2 dS``,

    q_b = -2 E_b [ Laplace_Beltrami(H) + 2 H (H^2 - K) ] n,

evaluated at every node from least-squares polynomial fits over the node's
two-ring (the nodes within two edges; 19 on a six-valent node of the
icosphere, 16 on a five-valent one), in the spirit of Farutin, Biben &
Misbah (2014):

1. the surface is a height function ``h(u, v)`` over the tangent plane of
   the vertex normal ``n0`` (local coordinates ``u, v, w`` of the two-ring
   nodes relative to the node), fitted by the 14 monomials of degrees 1-4
   (through the node); its first and second derivatives at the node give
   the fitted normal ``n``, ``H`` and ``K`` (the sign of section 2.5:
   ``H = -1/R`` on a sphere of radius R);
2. ``H_j - H_i`` on the two-ring is fitted by the 9 monomials of degrees
   1-3 in the same coordinates (through the node's own value: a fit with a
   free constant smooths the node's ``H`` away and makes the force
   anti-restoring for grid-scale modes, which then grow in time whatever
   the step), and ``Laplace_Beltrami(H)`` at the node is
   ``g^ab (H_ab - Gamma^c_ab H_c)`` on the graph surface of step 1, with
   ``g_ab = delta_ab + h_a h_b`` and ``Gamma^c_ab = g^cd h_d h_ab``;
3. the nodal force is ``q_b A_i`` (mixed Voronoi area ``A_i``, the nodal
   area of every membrane load); its net force and torque, which are
   discretisation errors of order ``h^2``, are removed by the least
   area-weighted rigid correction ``F_i -= A_i (a + omega x (x_i - x_A))``.

Both fits are invariant under rotations of the tangent frame (the monomials of
each degree span a rotation-invariant space), so the forces rotate with the
mesh. Unlike the cotangent and subdivision schemes the nodal values are
consistent on any node layout: the fits reproduce the smooth surface that the
nodes sample whatever their spacing, and the two-ring of a five-valent node is
as good a stencil as any other. The linear response of section 10.4 converges
pointwise, at second order except the largest error for l = 2 and 3 (orders
1.1 and 1.3; 0.18-0.50 % of the exact response's largest value at level 5 for
l = 2-6), and
the linearised force on a sphere has no growing mode. The forces are not the
gradient of an energy: the energy of :func:`fit_energy` is ``8 pi E_b`` to
1.2e-3 at level 4 and its second variation converges, but its exact gradient
does not converge pointwise (section 11.1), so this scheme gives up the exact
energy identity for pointwise accuracy. The fits weigh the second ring by
:data:`SECOND_RING_WEIGHT` (0.01): with equal weights they were smooth over
the whole two-ring, resisted a kink one edge wide four times less than the
cotangent scheme, and let kinks grow in a compressed membrane
(docs/model.md section 2.5). Where a two-ring is no longer a graph over its
tangent plane the force is NaN (:data:`MAX_CHORD_SLOPE`) and the run stops
with a numerical error.

:func:`fit_forces` is a Numba kernel (normal equations with a Cholesky
factorisation per node); :func:`fit_forces_direct` its NumPy twin
(``numpy.linalg.lstsq`` per node).
"""

from __future__ import annotations

import weakref

import numba
import numpy as np

from .mesh import Mesh, Topology

__all__ = ["MIN_NEIGHBOURS", "SECOND_RING_WEIGHT", "two_ring", "ring_weights", "fit_curvatures",
           "fit_energy", "fit_forces", "fit_forces_direct"]

#: Monomials ``u^p v^q`` of the height fit (degrees 1-4) and of the
#: curvature fit (degrees 1-3; both through the node), in this order.
HEIGHT_POWERS = tuple((s - q, q) for s in range(1, 5) for q in range(s + 1))
FIELD_POWERS = tuple((s - q, q) for s in range(1, 4) for q in range(s + 1))
#: The two-ring must hold at least this many other nodes (more than the 14
#: coefficients of the height fit).
MIN_NEIGHBOURS = len(HEIGHT_POWERS) + 1

#: Least-squares weight of the second ring's nodes (the first ring's: 1). Small, so that the
#: fits follow the one-ring and resist a kink one edge wide as the cotangent scheme does
#: (spectral radius of the linearised force of a sphere at level 2: 23.3, cotangent 20.7; with
#: equal weights 5.35, too soft for a compressed membrane, docs/model.md section 2.5); the
#: second ring still fixes what the one-ring alone leaves free. Any positive weight keeps the
#: fits exact on polynomials, so the convergence of section 10.4 stays.
SECOND_RING_WEIGHT = 0.01
_CACHE: "weakref.WeakKeyDictionary[Topology, tuple]" = weakref.WeakKeyDictionary()
_WEIGHTS: "weakref.WeakKeyDictionary[Topology, np.ndarray]" = weakref.WeakKeyDictionary()


# ---------------------------------------------------------------------------
# stencil
# ---------------------------------------------------------------------------

def two_ring(topology: Topology) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(ptr (N+1,), idx)`` of each node's two-ring, without the node (cached per topology).

    Raises ValueError where a two-ring holds fewer than :data:`MIN_NEIGHBOURS`
    nodes (a mesh too coarse for the quartic fit: the icosahedron itself).
    """
    if topology not in _CACHE:
        _CACHE[topology] = _build_two_ring(topology)
    return _CACHE[topology]


def ring_weights(topology: Topology) -> np.ndarray:
    """Least-squares weights aligned with :func:`two_ring`'s ``idx``: 1 on the one-ring,
    :data:`SECOND_RING_WEIGHT` on the second ring (cached per topology)."""
    if topology not in _WEIGHTS:
        ptr, idx = two_ring(topology)
        p1, nb1 = topology.neighbors_ptr, topology.neighbors
        wts = np.full(len(idx), SECOND_RING_WEIGHT)
        for i in range(topology.n_nodes):
            ring = idx[ptr[i]:ptr[i + 1]]
            wts[ptr[i]:ptr[i + 1]][np.isin(ring, nb1[p1[i]:p1[i + 1]])] = 1.0
        _WEIGHTS[topology] = wts
    return _WEIGHTS[topology]


def _build_two_ring(topology: Topology) -> tuple[np.ndarray, np.ndarray]:
    ptr1, nb1 = topology.neighbors_ptr, topology.neighbors
    rings = []
    for i in range(topology.n_nodes):
        first = nb1[ptr1[i]:ptr1[i + 1]]
        second = np.concatenate([nb1[ptr1[j]:ptr1[j + 1]] for j in first])
        ring = np.union1d(first, second)
        rings.append(ring[ring != i])
    sizes = np.array([len(r) for r in rings])
    if sizes.min() < MIN_NEIGHBOURS:
        raise ValueError(f"bending_scheme 'fit' needs at least {MIN_NEIGHBOURS} nodes within two "
                         f"edges of every node, got {sizes.min()} (refine the mesh: level >= 1)")
    ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return ptr, np.concatenate(rings).astype(np.int64)


# ---------------------------------------------------------------------------
# NumPy twin
# ---------------------------------------------------------------------------

def _frame(n0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent vectors ``t1, t2`` (each ``(3,)``) completing the unit normal ``n0``."""
    a = np.zeros(3)
    a[np.argmin(np.abs(n0))] = 1.0
    t1 = np.cross(n0, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n0, t1)


def _local(x: np.ndarray, i: int, ring: np.ndarray, n0: np.ndarray):
    """Scaled coordinates ``u, v, w`` (each ``(m,)``) of the ring nodes, and the scale ``s``."""
    t1, t2 = _frame(n0)
    d = x[ring] - x[i]
    s = float(np.sqrt(np.mean(np.einsum("md,md->m", d, d))))
    return d @ t1 / s, d @ t2 / s, d @ n0 / s, s, t1, t2


def _monomials(u: np.ndarray, v: np.ndarray, powers) -> np.ndarray:
    return np.stack([u**p * v**q for p, q in powers], axis=-1)


def _height_geometry(c: np.ndarray, s: float):
    """``(h_u, h_v, h_uu, h_uv, h_vv)`` at the node from the height coefficients ``c (14,)``."""
    return c[0], c[1], 2.0 * c[2] / s, c[3] / s, 2.0 * c[4] / s


def _curvatures(hu, hv, huu, huv, hvv):
    """``H, K`` of the graph ``w = h(u, v)`` at a point (``w`` outward: ``H = -1/R`` on spheres)."""
    g = 1.0 + hu * hu + hv * hv
    H = ((1.0 + hv * hv) * huu - 2.0 * hu * hv * huv + (1.0 + hu * hu) * hvv) / (2.0 * g**1.5)
    K = (huu * hvv - huv * huv) / (g * g)
    return H, K


def fit_curvatures(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodal ``H (N,)``, ``K (N,)`` and fitted unit normals ``n (N, 3)`` (step 1; NumPy).

    ``H = -1/R``, ``K = 1/R^2`` on a sphere of radius R, to ``O(h^3)``.
    """
    ptr, idx = two_ring(mesh.topology)
    sw = np.sqrt(ring_weights(mesh.topology))
    x, n0 = mesh.nodes, mesh.vertex_normals
    H, K, n = np.empty(mesh.n_nodes), np.empty(mesh.n_nodes), np.empty((mesh.n_nodes, 3))
    for i in range(mesh.n_nodes):
        u, v, w, s, t1, t2 = _local(x, i, idx[ptr[i]:ptr[i + 1]], n0[i])
        if np.any(w * w > MAX_CHORD_SLOPE**2 * (u * u + v * v)):
            H[i], K[i], n[i] = np.nan, np.nan, np.nan           # not a graph: the fit breaks
            continue
        wi = sw[ptr[i]:ptr[i + 1]]
        c = np.linalg.lstsq(_monomials(u, v, HEIGHT_POWERS) * wi[:, None], w * wi, rcond=None)[0]
        hu, hv, huu, huv, hvv = _height_geometry(c, s)
        H[i], K[i] = _curvatures(hu, hv, huu, huv, hvv)
        n[i] = (n0[i] - hu * t1 - hv * t2) / np.sqrt(1.0 + hu * hu + hv * hv)
    return H, K, n


def fit_energy(mesh: Mesh, *, bending_modulus: float) -> float:
    """``(E_b/2) sum_i (2 H_i)^2 A_i`` with the fitted ``H_i`` and mixed areas ``A_i``.

    ``8 pi E_b`` on a sphere of any radius to 1.3e-3 at level 4 (the
    forces are not its gradient: module docstring).
    """
    H, _, _ = fit_curvatures(mesh)
    return float(0.5 * bending_modulus * np.sum(4.0 * H * H * mesh.mixed_areas))


def _laplace_beltrami(hu, hv, huu, huv, hvv, fu, fv, fuu, fuv, fvv) -> float:
    """``g^ab (f_ab - Gamma^c_ab f_c)`` on the graph surface, ``Gamma^c_ab = g^cd h_d h_ab``."""
    det = 1.0 + hu * hu + hv * hv
    g11, g12, g22 = (1.0 + hv * hv) / det, -hu * hv / det, (1.0 + hu * hu) / det   # inverse metric
    trace_f = g11 * fuu + 2.0 * g12 * fuv + g22 * fvv
    trace_h = g11 * huu + 2.0 * g12 * huv + g22 * hvv
    grad = (g11 * hu + g12 * hv) * fu + (g12 * hu + g22 * hv) * fv
    return trace_f - grad * trace_h


def _remove_rigid(nodes: np.ndarray, areas: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """``forces - A_i (a + omega x (x_i - x_A))`` with zero net force and torque (``(N, 3)``)."""
    total = areas.sum()
    xa = areas @ nodes / total
    r = nodes - xa
    a = forces.sum(axis=0) / total
    torque = np.cross(r, forces).sum(axis=0)
    inertia = (np.einsum("n,nd,nd->", areas, r, r) * np.eye(3)
               - np.einsum("n,nd,ne->de", areas, r, r))
    omega = np.linalg.solve(inertia, torque)
    return forces - areas[:, None] * (a + np.cross(omega, r))


def fit_forces_direct(mesh: Mesh, *, bending_modulus: float) -> np.ndarray:
    """NumPy twin of :func:`fit_forces`: nodal bending forces on the fluid, ``(N, 3)``."""
    ptr, idx = two_ring(mesh.topology)
    sw = np.sqrt(ring_weights(mesh.topology))
    x, n0, areas = mesh.nodes, mesh.vertex_normals, mesh.mixed_areas
    H, K, n = fit_curvatures(mesh)
    q = np.empty(mesh.n_nodes)
    for i in range(mesh.n_nodes):
        ring = idx[ptr[i]:ptr[i + 1]]
        wi = sw[ptr[i]:ptr[i + 1]]
        u, v, w, s, _, _ = _local(x, i, ring, n0[i])
        hu, hv, huu, huv, hvv = _height_geometry(np.linalg.lstsq(
            _monomials(u, v, HEIGHT_POWERS) * wi[:, None], w * wi, rcond=None)[0], s)
        f = np.linalg.lstsq(_monomials(u, v, FIELD_POWERS) * wi[:, None], (H[ring] - H[i]) * wi,
                            rcond=None)[0]
        lb = _laplace_beltrami(hu, hv, huu, huv, hvv, f[0] / s, f[1] / s,
                               2.0 * f[2] / s**2, f[3] / s**2, 2.0 * f[4] / s**2)
        q[i] = -2.0 * bending_modulus * (lb + 2.0 * H[i] * (H[i] * H[i] - K[i]))
    raw = (q * areas)[:, None] * n
    return _remove_rigid(x, areas, raw) if np.isfinite(raw).all() else raw


# ---------------------------------------------------------------------------
# Numba kernel
# ---------------------------------------------------------------------------

_HP = np.array(HEIGHT_POWERS, dtype=np.int64)
_FP = np.array(FIELD_POWERS, dtype=np.int64)
#: Highest degree of a moment ``sum_j u^a v^b`` the two fits need (twice the height fit's).
_MOMENT_DEGREE = 8


#: The fits hold where the two-ring is a graph over the tangent plane: a ring node whose
#: chord from the node is steeper than this (tan 75 deg) marks the fit as broken (NaN).
#: Measured: the cotangent runs of docs/validation.md reach 38 deg at levels (4, 3), 46 deg
#: in the quick demo and 57 deg in a long damaged contact on the level-3 capsule (a check at
#: 60 deg stopped the fit run of that case at t = 134); the kink of the first, unweighted fit
#: scheme reached 90 deg before its broken fits passed for a rupture.
MAX_CHORD_SLOPE = 2.0 + 3.0 ** 0.5           # tan 75 deg
#: Nodes per chunk of the parallel loops (each chunk allocates its scratch once).
_CHUNK = 64


@numba.njit(cache=True)
def _moments(u, v, wt, out, pv):
    """``out[a, b] = sum_j wt_j u_j^a v_j^b`` for ``a + b <= 8`` (``out (9, 9)``, the rest
    zero); ``pv (9,)`` scratch."""
    out[:, :] = 0.0
    for j in range(u.shape[0]):
        pv[0] = wt[j]
        for p in range(1, _MOMENT_DEGREE + 1):
            pv[p] = pv[p - 1] * v[j]
        pa = 1.0                                # u_j^a
        for a in range(_MOMENT_DEGREE + 1):
            for b in range(_MOMENT_DEGREE + 1 - a):
                out[a, b] += pa * pv[b]
            pa *= u[j]


@numba.njit(cache=True)
def _fit_moments(u, v, wt, values, moments, powers, out, g, r, pu, pv):
    """Weighted least-squares coefficients ``out (k,)`` of the monomials ``u^p v^q``, ``(p, q)``
    the rows of ``powers (k, 2)`` (no constant), through ``(u_j, v_j, values_j)`` (weights ``wt``);
    the normal matrix from the ``moments`` of :func:`_moments`. ``g (>= k, >= k)``,
    ``r (>= k)``, ``pu``, ``pv`` (``>= degree + 1``) scratch. False where it is singular."""
    k = powers.shape[0]
    for p in range(k):
        r[p] = 0.0
        for q in range(p + 1):
            g[p, q] = moments[powers[p, 0] + powers[q, 0], powers[p, 1] + powers[q, 1]]
    top = powers[k - 1, 1] + 1                # the highest degree + 1
    for j in range(u.shape[0]):
        pu[0], pv[0] = values[j] * wt[j], 1.0
        for p in range(1, top):
            pu[p], pv[p] = pu[p - 1] * u[j], pv[p - 1] * v[j]
        for p in range(k):
            r[p] += pu[powers[p, 0]] * pv[powers[p, 1]]
    return _solve_normal(g, r, k, out)


@numba.njit(cache=True)
def _solve_normal(g, r, k, out):
    """Solve ``g c = r`` (``g`` symmetric positive definite, lower triangle used, ``k x k``)
    by Cholesky in place; False where a pivot is not positive (a singular fit)."""
    for p in range(k):
        d = g[p, p]
        for q in range(p):
            d -= g[p, q] * g[p, q]
        if not d > 1e-12 * g[p, p]:
            return False
        d = np.sqrt(d)
        g[p, p] = d
        for t in range(p + 1, k):
            acc = g[t, p]
            for q in range(p):
                acc -= g[t, q] * g[p, q]
            g[t, p] = acc / d
    for p in range(k):
        acc = r[p]
        for q in range(p):
            acc -= g[p, q] * out[q]
        out[p] = acc / g[p, p]
    for p in range(k - 1, -1, -1):
        acc = out[p]
        for q in range(p + 1, k):
            acc -= g[q, p] * out[q]
        out[p] = acc / g[p, p]
    return True


@numba.njit(cache=True)
def _local_coordinates(x, i, ptr, idx, n0, uu, vv, ww, frame):
    """Node i's frame ``frame[i] = (t1, t2)`` and the scaled ``u, v, w`` of its ring; the scale,
    negative where a ring node's chord is steeper than :data:`MAX_CHORD_SLOPE`."""
    k = 0
    for d in range(1, 3):
        if abs(n0[i, d]) < abs(n0[i, k]):
            k = d
    nx, ny, nz = n0[i, 0], n0[i, 1], n0[i, 2]
    ax, ay, az = (1.0 if k == 0 else 0.0), (1.0 if k == 1 else 0.0), (1.0 if k == 2 else 0.0)
    t1x, t1y, t1z = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax   # n0 x axis
    norm = np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
    t1x, t1y, t1z = t1x / norm, t1y / norm, t1z / norm
    t2x, t2y, t2z = ny * t1z - nz * t1y, nz * t1x - nx * t1z, nx * t1y - ny * t1x
    frame[i, 0, 0], frame[i, 0, 1], frame[i, 0, 2] = t1x, t1y, t1z
    frame[i, 1, 0], frame[i, 1, 1], frame[i, 1, 2] = t2x, t2y, t2z
    ss = 0.0
    steep = False
    for j in range(ptr[i], ptr[i + 1]):
        d0, d1, d2 = x[idx[j], 0] - x[i, 0], x[idx[j], 1] - x[i, 1], x[idx[j], 2] - x[i, 2]
        uu[j] = d0 * t1x + d1 * t1y + d2 * t1z
        vv[j] = d0 * t2x + d1 * t2y + d2 * t2z
        ww[j] = d0 * nx + d1 * ny + d2 * nz
        ss += d0 * d0 + d1 * d1 + d2 * d2
        steep = steep or ww[j] * ww[j] > MAX_CHORD_SLOPE ** 2 * (uu[j] * uu[j] + vv[j] * vv[j])
    s = np.sqrt(ss / (ptr[i + 1] - ptr[i]))
    for j in range(ptr[i], ptr[i + 1]):
        uu[j] /= s
        vv[j] /= s
        ww[j] /= s
    return -s if steep else s


@numba.njit(cache=True, parallel=True)
def _fit_kernel(x, ptr, idx, wts, n0, areas, eb):
    """Nodal ``q_b A_i n_i`` before the rigid correction, ``(N, 3)``; NaN rows where a fit fails."""
    n = x.shape[0]
    nh, nf = _HP.shape[0], _FP.shape[0]
    uu, vv, ww = np.empty(idx.shape[0]), np.empty(idx.shape[0]), np.empty(idx.shape[0])
    scale = np.empty(n)
    frame = np.empty((n, 2, 3))
    geo = np.empty((n, 5))
    H, K = np.empty(n), np.empty(n)
    nrm = np.empty((n, 3))
    ok = np.ones(n, dtype=np.bool_)
    moments = np.empty((n, _MOMENT_DEGREE + 1, _MOMENT_DEGREE + 1))
    chunks = (n + _CHUNK - 1) // _CHUNK
    for ch in numba.prange(chunks):                             # step 1: height fits
        c, g, r = np.empty(nh), np.empty((nh, nh)), np.empty(nh)
        pu, pv = np.empty(_MOMENT_DEGREE + 1), np.empty(_MOMENT_DEGREE + 1)
        for i in range(ch * _CHUNK, min(n, (ch + 1) * _CHUNK)):
            s = _local_coordinates(x, i, ptr, idx, n0, uu, vv, ww, frame)
            steep = s < 0.0
            s = abs(s)
            scale[i] = s
            lo, hi = ptr[i], ptr[i + 1]
            _moments(uu[lo:hi], vv[lo:hi], wts[lo:hi], moments[i], pv)
            ok[i] = _fit_moments(uu[lo:hi], vv[lo:hi], wts[lo:hi], ww[lo:hi], moments[i], _HP,
                                 c, g, r, pu, pv) and not steep
            hu, hv, huu, huv, hvv = c[0], c[1], 2.0 * c[2] / s, c[3] / s, 2.0 * c[4] / s
            geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4] = hu, hv, huu, huv, hvv
            gg = 1.0 + hu * hu + hv * hv
            H[i] = ((1.0 + hv * hv) * huu - 2.0 * hu * hv * huv + (1.0 + hu * hu) * hvv) / (
                2.0 * gg ** 1.5)
            K[i] = (huu * hvv - huv * huv) / (gg * gg)
            sg = np.sqrt(gg)
            for d in range(3):
                nrm[i, d] = (n0[i, d] - hu * frame[i, 0, d] - hv * frame[i, 1, d]) / sg
    out = np.empty((n, 3))
    width = 0
    for i in range(n):
        width = max(width, ptr[i + 1] - ptr[i])
    for ch in numba.prange(chunks):                             # step 2: Laplace-Beltrami of H
        f, g, r = np.empty(nf), np.empty((nf, nf)), np.empty(nf)
        pu, pv, hring = np.empty(_MOMENT_DEGREE + 1), np.empty(_MOMENT_DEGREE + 1), np.empty(width)
        for i in range(ch * _CHUNK, min(n, (ch + 1) * _CHUNK)):
            lo, hi = ptr[i], ptr[i + 1]
            for j in range(lo, hi):
                hring[j - lo] = H[idx[j]] - H[i]
            good = ok[i] and _fit_moments(uu[lo:hi], vv[lo:hi], wts[lo:hi], hring[:hi - lo],
                                          moments[i], _FP, f, g, r, pu, pv)
            s = scale[i]
            hu, hv, huu, huv, hvv = geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4]
            fu, fv = f[0] / s, f[1] / s
            fuu, fuv, fvv = 2.0 * f[2] / (s * s), f[3] / (s * s), 2.0 * f[4] / (s * s)
            det = 1.0 + hu * hu + hv * hv
            g11, g12, g22 = (1.0 + hv * hv) / det, -hu * hv / det, (1.0 + hu * hu) / det
            lb = (g11 * fuu + 2.0 * g12 * fuv + g22 * fvv) - (
                (g11 * hu + g12 * hv) * fu + (g12 * hu + g22 * hv) * fv) * (
                g11 * huu + 2.0 * g12 * huv + g22 * hvv)
            q = -2.0 * eb * (lb + 2.0 * H[i] * (H[i] * H[i] - K[i])) * areas[i]
            for d in range(3):
                out[i, d] = q * nrm[i, d] if good else np.nan
    return out


def fit_forces(mesh: Mesh, *, bending_modulus: float) -> np.ndarray:
    """Nodal bending forces on the fluid, ``(N, 3)`` (units ``E_b`` / length; Numba).

    ``q_b A_i`` at every node by the two fits of the module docstring, with
    zero net force and torque. Where a two-ring is not a graph over its
    tangent plane (a chord steeper than :data:`MAX_CHORD_SLOPE`: a kinked
    or folded membrane) or a fit is singular, the fits do not hold: NaN rows,
    which the time loop reports as a non-finite membrane load (a numerical
    failure, never a rupture).
    """
    ptr, idx = two_ring(mesh.topology)
    raw = _fit_kernel(mesh.nodes, ptr, idx, ring_weights(mesh.topology), mesh.vertex_normals,
                      mesh.mixed_areas, float(bending_modulus))
    if not np.isfinite(raw).all():
        return raw
    return _remove_rigid(mesh.nodes, mesh.mixed_areas, raw)

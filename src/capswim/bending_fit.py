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

:func:`fit_forces` is a Numba kernel: normal equations from shared moment sums
and a Cholesky factorisation, for :data:`LANES` nodes at a time (the nodes of
a batch are the innermost, vectorised index of every loop; two-rings padded
to one width with zero weights), and the curvature fit, solved with the
leading block of the height fit's factor, folded into one row of weights per
node, so that ``Laplace_Beltrami(H)`` is a sparse product once every ``H`` is
known. :func:`fit_forces_direct` is its NumPy twin
(``numpy.linalg.lstsq`` per node). Cost at level 5: about 8 times the elastic
kernel (2.2 times less than fitting one node at a time), 2-4 % of a coupled
step at levels (4, 3) and (5, 3) (docs/model.md section 10.4).

One module: one bending scheme, its two-ring stencil, the fits and the
batched kernel with its NumPy twin; none of it serves another scheme.
"""

from __future__ import annotations


import numba
import numpy as np

from .mesh import Mesh, Topology

__all__ = ["MIN_NEIGHBOURS", "SECOND_RING_WEIGHT", "two_ring", "ring_weights", "padded_two_ring",
           "fit_curvatures", "fit_energy", "fit_forces", "raw_fit_forces", "fit_forces_direct"]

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


# ---------------------------------------------------------------------------
# stencil
# ---------------------------------------------------------------------------

def two_ring(topology: Topology) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(ptr (N+1,), idx)`` of each node's two-ring, without the node (cached per topology).

    Raises ValueError where a two-ring holds fewer than :data:`MIN_NEIGHBOURS`
    nodes (a mesh too coarse for the quartic fit: the icosahedron itself).
    """
    return topology.derive(("two_ring",), lambda: _build_two_ring(topology))


def ring_weights(topology: Topology) -> np.ndarray:
    """Least-squares weights aligned with :func:`two_ring`'s ``idx``: 1 on the one-ring,
    :data:`SECOND_RING_WEIGHT` on the second ring (cached per topology)."""
    return topology.derive(("ring_weights",), lambda: _build_ring_weights(topology))


def _build_ring_weights(topology: Topology) -> np.ndarray:
    ptr, idx = two_ring(topology)
    p1, nb1 = topology.neighbors_ptr, topology.neighbors
    wts = np.full(len(idx), SECOND_RING_WEIGHT)
    for i in range(topology.n_nodes):
        ring = idx[ptr[i]:ptr[i + 1]]
        wts[ptr[i]:ptr[i + 1]][np.isin(ring, nb1[p1[i]:p1[i + 1]])] = 1.0
    return wts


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
# The kernel solves the curvature fit with the leading block of the height fit's factor.
assert HEIGHT_POWERS[:len(FIELD_POWERS)] == FIELD_POWERS
#: Highest degree of a moment ``sum_j u^a v^b`` the two fits need (twice the height fit's).
_DEGREE = 8
#: The fits hold where the two-ring is a graph over the tangent plane: a ring node whose
#: chord from the node is steeper than this (tan 75 deg) marks the fit as broken (NaN).
#: Measured: the cotangent runs of docs/validation.md reach 38 deg at levels (4, 3), 46 deg
#: in the quick demo and 57 deg in a long damaged contact on the level-3 capsule (a check at
#: 60 deg stopped the fit run of that case at t = 134); the kink of the first, unweighted fit
#: scheme reached 90 deg before its broken fits passed for a rupture.
MAX_CHORD_SLOPE = 2.0 + 3.0 ** 0.5           # tan 75 deg
#: Nodes fitted together. Every loop of the kernel runs over such a batch innermost, so that
#: the small dense algebra of many nodes shares vector instructions and its dependency chains
#: interleave. The batch size reaches the kernel as an argument: with a trip count known at
#: compile time LLVM unrolls the loops and, unable to prove that the scratch arrays do not
#: alias, leaves them scalar. Measured at level 5 on one thread: 26, 13, 10, 8.9 and 9.0 ms
#: for 4, 8, 16, 32 and 64 nodes a batch (one node at a time: 23 ms).
LANES = 32


def padded_two_ring(topology: Topology) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`two_ring` as rows of one width (cached per topology).

    Returns ``ring (N, w)`` (node indices; a shorter ring is padded with the
    node itself), ``weights (N, w)`` (:func:`ring_weights`; zero on the
    padding, which then adds nothing to a fit) and ``counts (N,)`` (the true
    ring sizes, as floats).
    """
    return topology.derive(("padded_two_ring",), lambda: _build_padded_two_ring(topology))


def _build_padded_two_ring(topology: Topology) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ptr, idx = two_ring(topology)
    wts = ring_weights(topology)
    sizes = np.diff(ptr)
    ring = np.repeat(np.arange(topology.n_nodes), sizes.max()).reshape(topology.n_nodes, -1)
    weights = np.zeros(ring.shape)
    for i in range(topology.n_nodes):
        ring[i, :sizes[i]] = idx[ptr[i]:ptr[i + 1]]
        weights[i, :sizes[i]] = wts[ptr[i]:ptr[i + 1]]
    return ring.astype(np.int64), weights, sizes.astype(np.float64)


_JIT = dict(cache=True, fastmath={"contract"})


@numba.njit(**_JIT)
def _local_coordinates(x, n0, ring, counts, node, frame, U, V, W, inv_s, bad, nl):
    """For each lane ``b``: node ``node[b]``'s tangent frame ``frame[:, b] = (t1, t2, n0)``
    (9 values), its ring's coordinates ``U[j, 1, b], V[j, 1, b], W[j, b]`` (``u, v, w``, not yet
    scaled), the inverse scale ``inv_s[b]`` (1 / the RMS chord) and ``bad[b]`` where a chord is
    steeper than :data:`MAX_CHORD_SLOPE`."""
    slope2 = MAX_CHORD_SLOPE ** 2
    for b in range(nl):
        i = node[b]
        nx, ny, nz = n0[i, 0], n0[i, 1], n0[i, 2]
        k = 0
        if abs(ny) < abs(nx):
            k = 1
        if abs(nz) < abs(n0[i, k]):
            k = 2
        ax, ay, az = (1.0 if k == 0 else 0.0), (1.0 if k == 1 else 0.0), (1.0 if k == 2 else 0.0)
        t1x, t1y, t1z = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax   # n0 x axis
        norm = np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
        t1x, t1y, t1z = t1x / norm, t1y / norm, t1z / norm
        t2x, t2y, t2z = ny * t1z - nz * t1y, nz * t1x - nx * t1z, nx * t1y - ny * t1x
        frame[0, b], frame[1, b], frame[2, b] = t1x, t1y, t1z
        frame[3, b], frame[4, b], frame[5, b] = t2x, t2y, t2z
        frame[6, b], frame[7, b], frame[8, b] = nx, ny, nz
        ss = 0.0
        steep = False
        for j in range(ring.shape[1]):
            q = ring[i, j]
            d0, d1, d2 = x[q, 0] - x[i, 0], x[q, 1] - x[i, 1], x[q, 2] - x[i, 2]
            u = d0 * t1x + d1 * t1y + d2 * t1z
            v = d0 * t2x + d1 * t2y + d2 * t2z
            w = d0 * nx + d1 * ny + d2 * nz
            U[j, 1, b], V[j, 1, b], W[j, b] = u, v, w
            ss += d0 * d0 + d1 * d1 + d2 * d2
            steep = steep or w * w > slope2 * (u * u + v * v)
        inv_s[b] = 1.0 / np.sqrt(ss / counts[i])
        bad[b] = steep


@numba.njit(**_JIT)
def _moments(U, V, W, WT, inv_s, mom, r, nl):
    """Scale the coordinates by ``inv_s``, fill the powers ``U[j, p, b] = u_j^p`` (``V``: of
    ``v``), and accumulate the weighted moments ``mom[a, e, b] = sum_j wt_j u_j^a v_j^e``
    (``a + e <= 8``) and the height fit's right-hand side ``r[p, b]``."""
    mom[:, :, :] = 0.0
    r[:, :] = 0.0
    wu = np.empty(nl)
    for j in range(U.shape[0]):
        for b in range(nl):
            U[j, 1, b] *= inv_s[b]
            V[j, 1, b] *= inv_s[b]
            W[j, b] *= inv_s[b]
            U[j, 0, b] = 1.0
            V[j, 0, b] = 1.0
        for p in range(2, _DEGREE + 1):
            for b in range(nl):
                U[j, p, b] = U[j, p - 1, b] * U[j, 1, b]
                V[j, p, b] = V[j, p - 1, b] * V[j, 1, b]
        for a in range(_DEGREE + 1):
            for b in range(nl):
                wu[b] = WT[j, b] * U[j, a, b]
            for e in range(_DEGREE + 1 - a):
                for b in range(nl):
                    mom[a, e, b] += wu[b] * V[j, e, b]
        for p in range(_HP.shape[0]):
            pa, pe = _HP[p, 0], _HP[p, 1]
            for b in range(nl):
                r[p, b] += WT[j, b] * W[j, b] * U[j, pa, b] * V[j, pe, b]


@numba.njit(**_JIT)
def _normal_matrix(mom, powers, g, nl):
    """Lower triangle of the normal matrix of the monomials ``powers (k, 2)`` from the moments."""
    for p in range(powers.shape[0]):
        for q in range(p + 1):
            a, e = powers[p, 0] + powers[q, 0], powers[p, 1] + powers[q, 1]
            for b in range(nl):
                g[p, q, b] = mom[a, e, b]


@numba.njit(**_JIT)
def _cholesky(g, k, bad, nl):
    """Factor ``g[:k, :k, b] = L L^T`` in every lane (``g`` symmetric positive definite; its
    lower triangle is overwritten by ``L``, with the inverse pivots ``1 / L_pp`` on the
    diagonal); ``bad[b]`` set where a pivot is not positive (a singular fit). Row ``p`` of
    ``L`` depends only on ``g[:p + 1, :p + 1]``, so the factor's leading ``m x m`` block is
    the factor of the leading ``m x m`` block of ``g``."""
    d = np.empty(nl)
    for p in range(k):
        for b in range(nl):
            d[b] = g[p, p, b]
        for q in range(p):
            for b in range(nl):
                d[b] -= g[p, q, b] * g[p, q, b]
        for b in range(nl):
            bad[b] = bad[b] or not d[b] > 1e-12 * g[p, p, b]
            d[b] = 1.0 / np.sqrt(abs(d[b]) + 1e-300)
            g[p, p, b] = d[b]                               # the inverse pivot
        for t in range(p + 1, k):
            for q in range(p):
                for b in range(nl):
                    g[t, p, b] -= g[t, q, b] * g[p, q, b]
            for b in range(nl):
                g[t, p, b] *= d[b]


@numba.njit(**_JIT)
def _solve(g, r, k, out, nl):
    """Solve ``L L^T out[:k, b] = r[:k, b]`` in every lane with the factor of :func:`_cholesky`
    (its leading ``k x k`` block: ``k`` may be smaller than the factored size)."""
    for p in range(k):
        for b in range(nl):
            out[p, b] = r[p, b]
        for q in range(p):
            for b in range(nl):
                out[p, b] -= g[p, q, b] * out[q, b]
        for b in range(nl):
            out[p, b] *= g[p, p, b]
    for p in range(k - 1, -1, -1):
        for q in range(p + 1, k):
            for b in range(nl):
                out[p, b] -= g[q, p, b] * out[q, b]
        for b in range(nl):
            out[p, b] *= g[p, p, b]


@numba.njit(**_JIT)
def _geometry(c, frame, inv_s, node, H, rest, nrm, lb, nl):
    """From the height coefficients ``c (14, nl)``: ``H``, ``rest = 2 H (H^2 - K)`` and the
    fitted normal of each lane's node, and ``lb (9, nl)``, the functional that maps the
    curvature fit's coefficients to ``Laplace_Beltrami(H)`` (step 2 of the module docstring)."""
    for b in range(nl):
        i, s1 = node[b], inv_s[b]
        hu, hv = c[0, b], c[1, b]
        huu, huv, hvv = 2.0 * c[2, b] * s1, c[3, b] * s1, 2.0 * c[4, b] * s1
        gg = 1.0 + hu * hu + hv * hv
        h = ((1.0 + hv * hv) * huu - 2.0 * hu * hv * huv + (1.0 + hu * hu) * hvv) / (
            2.0 * gg ** 1.5)
        H[i] = h
        rest[i] = 2.0 * h * (h * h - (huu * hvv - huv * huv) / (gg * gg))
        sg = 1.0 / np.sqrt(gg)
        for d in range(3):
            nrm[i, d] = (frame[6 + d, b] - hu * frame[d, b] - hv * frame[3 + d, b]) * sg
        g11, g12, g22 = (1.0 + hv * hv) / gg, -hu * hv / gg, (1.0 + hu * hu) / gg   # g^ab
        trace = g11 * huu + 2.0 * g12 * huv + g22 * hvv
        # g^ab (f_ab - Gamma^c_ab f_c), f_u = f0 s1, f_uu = 2 f2 s1^2, f_uv = f3 s1^2, ...
        lb[0, b] = -(g11 * hu + g12 * hv) * trace * s1
        lb[1, b] = -(g12 * hu + g22 * hv) * trace * s1
        lb[2, b], lb[3, b], lb[4, b] = 2.0 * g11 * s1 * s1, 2.0 * g12 * s1 * s1, 2.0 * g22 * s1 * s1
        for p in range(5, lb.shape[0]):
            lb[p, b] = 0.0


@numba.njit(**_JIT)
def _laplacian_rows(y, U, V, WT, node, L, acc, nl):
    """``L[i, j] = wt_j sum_p y_p u_j^a v_j^e``: ``Laplace_Beltrami(H)_i = sum_j L_ij (H_j - H_i)``
    with ``y (9, nl)`` the solution of the curvature fit's normal equations for ``lb``."""
    for j in range(U.shape[0]):
        for b in range(nl):
            acc[b] = 0.0
        for p in range(_FP.shape[0]):
            pa, pe = _FP[p, 0], _FP[p, 1]
            for b in range(nl):
                acc[b] += y[p, b] * U[j, pa, b] * V[j, pe, b]
        for b in range(nl):
            L[node[b], j] = WT[j, b] * acc[b]


@numba.njit(cache=True, fastmath={"contract"}, parallel=True)
def _fit_kernel(x, ring, weights, counts, n0, areas, eb, nl):
    """Nodal ``q_b A_i n_i`` before the rigid correction, ``(N, 3)``; NaN rows where a fit
    fails. ``ring, weights, counts`` from :func:`padded_two_ring`; ``nl`` nodes per batch."""
    n, width = ring.shape
    nh, nf = _HP.shape[0], _FP.shape[0]
    H, rest = np.empty(n), np.empty(n)
    nrm = np.empty((n, 3))
    ok = np.empty(n, dtype=np.bool_)
    L = np.empty((n, width))
    for batch in numba.prange((n + nl - 1) // nl):
        node = np.empty(nl, dtype=np.int64)
        for b in range(nl):
            node[b] = min(batch * nl + b, n - 1)            # the last batch repeats node n - 1
        frame, inv_s, bad = np.empty((9, nl)), np.empty(nl), np.zeros(nl, dtype=np.bool_)
        U, V = np.empty((width, _DEGREE + 1, nl)), np.empty((width, _DEGREE + 1, nl))
        W, WT = np.empty((width, nl)), np.empty((width, nl))
        for j in range(width):
            for b in range(nl):
                WT[j, b] = weights[node[b], j]
        mom, g = np.empty((_DEGREE + 1, _DEGREE + 1, nl)), np.empty((nh, nh, nl))
        r, c, lb, y = np.empty((nh, nl)), np.empty((nh, nl)), np.empty((nf, nl)), np.empty((nf, nl))
        _local_coordinates(x, n0, ring, counts, node, frame, U, V, W, inv_s, bad, nl)
        _moments(U, V, W, WT, inv_s, mom, r, nl)
        _normal_matrix(mom, _HP, g, nl)                     # step 1: the height fit
        _cholesky(g, nh, bad, nl)
        _solve(g, r, nh, c, nl)
        _geometry(c, frame, inv_s, node, H, rest, nrm, lb, nl)
        # step 2: the curvature fit's rows. Its monomials are the height fit's first nf, with
        # the same weights, so its normal matrix is the leading block of step 1's and so is
        # its factor (:func:`_cholesky`).
        _solve(g, lb, nf, y, nl)
        _laplacian_rows(y, U, V, WT, node, L, np.empty(nl), nl)
        for b in range(nl):
            ok[node[b]] = not bad[b]
    out = np.empty((n, 3))
    for i in numba.prange(n):
        acc = 0.0
        for j in range(width):
            acc += L[i, j] * (H[ring[i, j]] - H[i])
        q = -2.0 * eb * (acc + rest[i]) * areas[i] if ok[i] else np.nan
        out[i, 0], out[i, 1], out[i, 2] = q * nrm[i, 0], q * nrm[i, 1], q * nrm[i, 2]
    return out


@numba.njit(cache=True)
def _rigid_correction(nodes, areas, forces):
    """Numba twin of :func:`_remove_rigid`: ``forces - A_i (a + omega x (x_i - x_A))``."""
    n = nodes.shape[0]
    total = areas.sum()
    xa = np.zeros(3)
    f = np.zeros(3)
    for i in range(n):
        for d in range(3):
            xa[d] += areas[i] * nodes[i, d]
            f[d] += forces[i, d]
    xa /= total
    a = f / total
    torque = np.zeros(3)
    inertia = np.zeros((3, 3))
    for i in range(n):
        r0, r1, r2 = nodes[i, 0] - xa[0], nodes[i, 1] - xa[1], nodes[i, 2] - xa[2]
        torque[0] += r1 * forces[i, 2] - r2 * forces[i, 1]
        torque[1] += r2 * forces[i, 0] - r0 * forces[i, 2]
        torque[2] += r0 * forces[i, 1] - r1 * forces[i, 0]
        rr = r0 * r0 + r1 * r1 + r2 * r2
        r = (r0, r1, r2)
        for d in range(3):
            inertia[d, d] += areas[i] * rr
            for e in range(3):
                inertia[d, e] -= areas[i] * r[d] * r[e]
    omega = np.linalg.solve(inertia, torque)
    out = np.empty_like(forces)
    for i in range(n):
        r0, r1, r2 = nodes[i, 0] - xa[0], nodes[i, 1] - xa[1], nodes[i, 2] - xa[2]
        out[i, 0] = forces[i, 0] - areas[i] * (a[0] + omega[1] * r2 - omega[2] * r1)
        out[i, 1] = forces[i, 1] - areas[i] * (a[1] + omega[2] * r0 - omega[0] * r2)
        out[i, 2] = forces[i, 2] - areas[i] * (a[2] + omega[0] * r1 - omega[1] * r0)
    return out


def raw_fit_forces(mesh: Mesh, *, bending_modulus: float) -> np.ndarray:
    """:func:`fit_forces` before the rigid correction, ``(N, 3)`` (Numba)."""
    ring, weights, counts = padded_two_ring(mesh.topology)
    return _fit_kernel(mesh.nodes, ring, weights, counts, mesh.vertex_normals, mesh.mixed_areas,
                       float(bending_modulus), LANES)


def fit_forces(mesh: Mesh, *, bending_modulus: float) -> np.ndarray:
    """Nodal bending forces on the fluid, ``(N, 3)`` (units ``E_b`` / length; Numba).

    ``q_b A_i`` at every node by the two fits of the module docstring, with
    zero net force and torque. Where a two-ring is not a graph over its
    tangent plane (a chord steeper than :data:`MAX_CHORD_SLOPE`: a kinked
    or folded membrane) or a fit is singular, the fits do not hold: NaN rows,
    which the time loop reports as a non-finite membrane load (a numerical
    failure, never a rupture).
    """
    raw = raw_fit_forces(mesh, bending_modulus=bending_modulus)
    if not np.isfinite(raw).all():
        return raw
    return _rigid_correction(mesh.nodes, mesh.mixed_areas, raw)

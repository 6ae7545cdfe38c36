"""Helfrich bending of the membrane: three discretisations.

docs/model.md section 2.5. Energy ``(E_b/2) integral (2H - c0)^2 dS`` with
``c0 = 0`` and ``E_b`` the bending modulus (units ``mu U0 a_s^2``); its first
variation gives the force density on the fluid

    q_b = -2 E_b [ Laplace_Beltrami(H) + 2 H (H^2 - K) ] n.

``scheme="fit"``: that formula with ``H``, ``K``, ``n`` and
``Laplace_Beltrami(H)`` from local least-squares surface fits on every
node's two-ring, :mod:`capswim.bending_fit`; the only scheme whose nodal
force converges pointwise on the icosphere (second order), not the gradient
of an energy (net force and torque removed exactly); about 8 times the
elastic kernel's cost at level 5, 2-4 % of a coupled step (docs/model.md
sections 2.5, 10.4).

``scheme="cotangent"`` (the default, the reference work's choice): that
formula by discrete differential geometry,

- ``n`` the outward vertex normal (area-weighted face normals,
  :attr:`capswim.mesh.Mesh.vertex_normals`);
- ``H = (1/2) n . Laplace_Beltrami(x)``, so ``H = -1/R`` on a sphere of
  radius ``R``; with it the force above is restoring;
- ``Laplace_Beltrami`` the cotangent Laplacian divided by the mixed Voronoi
  area (Meyer, Desbrun, Schroeder & Barr 2003):
  ``(L u)_i = (1 / (2 A_i)) sum_j (cot alpha_ij + cot beta_ij)(u_j - u_i)``;
- ``K_i = (2 pi - sum of the angles at i) / A_i`` (angle deficit);
- ``bending_forces = q_b * A_i`` with ``A_i`` the mixed Voronoi areas, the
  nodal areas of every membrane load.

``scheme="subdivision"``: Loop-subdivision thin-shell elements (Cirak,
Ortiz & Schroeder 2000). The mesh is the control net of a Loop limit surface
(:mod:`capswim.subdivision`); the energy is ``(E_b/2) integral (2H)^2 dA``
over that surface, by a 3-point rule on every patch, with
``2H = g^{ab} b_ab`` from the surface's first and second derivatives; the
nodal forces are its exact negative gradient with respect to the control
nodes, i.e. the P1 nodes that the membrane and the single layer use. Net
force and torque vanish to rounding and the energy decreases along the
forces. ``bending_force_density`` divides by the mixed Voronoi areas.

Accuracy of the cotangent and subdivision schemes (measured; icosphere,
``tests/test_bending.py``; the fit scheme: :mod:`capswim.bending_fit`): the energy of a
sphere is ``8 pi E_b`` to 1.2e-3 (cotangent, second order) and 4.1e-4
(subdivision, first order) at level 4; the linear response to a small
``Y_l0`` perturbation converges at second order in the weak sense (summed
against ``Y_l0``) for both. Neither force is pointwise convergent on the
projected icosphere: the nodal error against linear theory grows like
``h^-2``. The cause is the mesh, not the formulas: recursive midpoint
subdivision projected onto the sphere spaces the nodes with kinks across
the edges of every coarser level, so any surface built from the nodes (the
Loop limit surface has curvature errors of ~6 % that do not fall with
refinement) carries an O(h^2) grid-scale error whose fourth derivative is
O(h^-2). Minus the exact gradient of the cotangent ``helfrich_energy`` does
the same (measured). Relaxing the nodes on the sphere removes the kinks and
both forces then converge pointwise at second order away from the twelve
five-valent nodes, but not at and next to them, where Loop's limit surface
is only C1 and the cotangent Laplacian inconsistent
(``benchmarks/bench_layouts.py``). docs/model.md section 11.1.

All three forces are Numba kernels; ``bending_force_density_direct`` is
their NumPy twin (``benchmarks/bench_membrane.py`` for the cost).
"""

from __future__ import annotations

from numbers import Real

import numba
import numpy as np

from .bending_fit import fit_energy, fit_forces, fit_forces_direct
from .mesh import Mesh
from .subdivision import LoopStencil, loop_stencil

__all__ = [
    "SCHEMES",
    "DEFAULT_SCHEME",
    "cotangent_laplacian",
    "mean_curvature",
    "gaussian_curvature",
    "helfrich_energy",
    "bending_force_density",
    "bending_force_density_direct",
    "bending_forces",
]

#: Bending discretisations: "cotangent" (the discrete-differential-geometry
#: formula, the reference work's; the default), "fit" (the force density by
#: local surface fits, :mod:`capswim.bending_fit`; the only one pointwise
#: convergent on the icosphere, not an energy gradient) and "subdivision"
#: (Loop thin-shell, minus the exact gradient of a convergent energy).
SCHEMES = ("cotangent", "fit", "subdivision")
DEFAULT_SCHEME = "cotangent"
#: Points of the triangle rule of the subdivision energy (1, 3 or 6).
QUADRATURE_ORDER = 3


# ---------------------------------------------------------------------------
# per-face geometry and scatters
# ---------------------------------------------------------------------------

def _check_mesh(mesh) -> Mesh:
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh must be a capswim Mesh, got {type(mesh).__name__}")
    return mesh


def _check_modulus(bending_modulus) -> float:
    if isinstance(bending_modulus, bool) or not isinstance(bending_modulus, Real):
        raise ValueError(f"bending_modulus must be a real number >= 0, got {bending_modulus!r}")
    eb = float(bending_modulus)
    if not (np.isfinite(eb) and eb >= 0.0):
        raise ValueError(f"bending_modulus must be finite and >= 0, got {bending_modulus!r}")
    return eb


def _corner_geometry(mesh: Mesh):
    """Per-face opposite edges, cotangents and angles, each a tuple over corners ``k``.

    ``edges[k] (M, 3)`` is the edge opposite corner ``k``, from corner ``k+1``
    to corner ``k+2``; ``cot[k] (M,)`` and ``angle[k] (M,)`` are those of the
    angle at corner ``k``, which lies between ``-edges[k+1]`` and ``edges[k+2]``.
    """
    x0, x1, x2 = (mesh.nodes[mesh.faces[:, k]] for k in range(3))
    edges = (x2 - x1, x0 - x2, x1 - x0)
    twice_area = 2.0 * mesh.face_areas
    cot, angle = [], []
    for k in range(3):
        dot = -np.einsum("md,md->m", edges[(k + 1) % 3], edges[(k + 2) % 3])
        cot.append(dot / twice_area)
        angle.append(np.arctan2(twice_area, dot))
    return edges, tuple(cot), tuple(angle)


def _scatter(mesh: Mesh, values) -> np.ndarray:
    """Sum per-corner values (a tuple over corners of ``(M,)`` or ``(M, c)``) into nodes."""
    idx = mesh.faces.T.ravel()                               # corner-major order
    flat = np.concatenate(values)
    if flat.ndim == 1:
        return np.bincount(idx, weights=flat, minlength=mesh.n_nodes)
    columns = np.ascontiguousarray(flat.T)
    return np.stack([np.bincount(idx, weights=col, minlength=mesh.n_nodes)
                     for col in columns], axis=1)


def _laplacian(mesh: Mesh, cot, u: np.ndarray) -> np.ndarray:
    """Cotangent Laplace-Beltrami of nodal values ``u (N,)`` or ``(N, c)`` (mixed areas)."""
    u0, u1, u2 = (u[mesh.faces[:, k]] for k in range(3))
    # differences across the edge opposite each corner, u_{k+2} - u_{k+1}
    return _laplacian_from_edges(mesh, cot, (u2 - u1, u0 - u2, u1 - u0))


def _laplacian_from_edges(mesh: Mesh, cot, du) -> np.ndarray:
    """Cotangent Laplacian from the differences ``du[k]`` across the edge opposite corner ``k``.

    A face gives corner ``k`` the share
    ``(cot_{k+2} (u_{k+1} - u_k) + cot_{k+1} (u_{k+2} - u_k)) / 2`` (edge
    ``(k, k+1)`` is opposite corner ``k+2``); with ``w_k = cot_k du_k`` that is
    ``(w_{k+2} - w_{k+1}) / 2``.
    """
    vector = du[0].ndim == 2
    w = [(c[:, None] if vector else c) * d for c, d in zip(cot, du)]
    contrib = [0.5 * (w[(k + 2) % 3] - w[(k + 1) % 3]) for k in range(3)]
    area = mesh.mixed_areas
    return _scatter(mesh, contrib) / (area[:, None] if vector else area)


# ---------------------------------------------------------------------------
# public curvature operators
# ---------------------------------------------------------------------------

def cotangent_laplacian(mesh: Mesh, values: np.ndarray) -> np.ndarray:
    """Discrete Laplace-Beltrami of nodal ``values`` ``(N,)`` or ``(N, c)``.

    ``(L u)_i = (1 / (2 A_i)) sum_j (cot alpha_ij + cot beta_ij)(u_j - u_i)``,
    ``A_i`` the mixed Voronoi areas; units of ``values`` per length^2.
    """
    mesh = _check_mesh(mesh)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim not in (1, 2) or values.shape[0] != mesh.n_nodes:
        raise ValueError(
            f"values must have shape ({mesh.n_nodes},) or ({mesh.n_nodes}, c), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("values must be finite")
    _, cot, _ = _corner_geometry(mesh)
    return _laplacian(mesh, cot, values)


def _mean_curvature(mesh: Mesh, edges: np.ndarray, cot: np.ndarray) -> np.ndarray:
    lx = _laplacian_from_edges(mesh, cot, edges)
    return 0.5 * np.einsum("nd,nd->n", lx, mesh.vertex_normals)


def _gaussian_curvature(mesh: Mesh, angle: np.ndarray) -> np.ndarray:
    total = _scatter(mesh, angle)
    return (2.0 * np.pi - total) / mesh.mixed_areas


def mean_curvature(mesh: Mesh) -> np.ndarray:
    """Mean curvature ``H_i = (1/2) n_i . (L x)_i`` at the nodes, ``(N,)`` (1/length).

    ``n`` outward, so ``H = -1/R`` on a sphere of radius ``R`` (docs/model.md section 2).
    """
    mesh = _check_mesh(mesh)
    edges, cot, _ = _corner_geometry(mesh)
    return _mean_curvature(mesh, edges, cot)


def gaussian_curvature(mesh: Mesh) -> np.ndarray:
    """Gaussian curvature by angle deficit, ``K_i = (2 pi - sum angles) / A_i``, ``(N,)`` (1/length^2).

    ``A_i`` mixed Voronoi areas; ``sum_i K_i A_i = 2 pi chi`` exactly (Gauss-Bonnet).
    """
    mesh = _check_mesh(mesh)
    _, _, angle = _corner_geometry(mesh)
    return _gaussian_curvature(mesh, angle)


def helfrich_energy(mesh: Mesh, *, bending_modulus, scheme: str = DEFAULT_SCHEME) -> float:
    """Discrete Helfrich energy ``(E_b/2) integral (2H)^2 dA`` (units of ``E_b``).

    ``scheme="fit"``: ``(E_b/2) sum_i (2 H_i)^2 A_i`` with the fitted ``H_i``
    (:func:`capswim.bending_fit.fit_energy`; the fit forces are not its gradient).
    ``scheme="subdivision"``: the integral over the Loop limit surface of the
    mesh (control net), by the triangle rule of :data:`QUADRATURE_ORDER`
    points on every patch; its exact gradient is the subdivision force.
    ``scheme="cotangent"``: ``(E_b/2) sum_i (2 H_i)^2 A_i`` with the nodal
    :func:`mean_curvature` and mixed areas. Either is ``8 pi E_b`` on a
    sphere of any radius, to a discretisation error that falls with
    refinement. ``bending_modulus`` ``E_b >= 0`` (docs/model.md section 2).
    """
    mesh = _check_mesh(mesh)
    eb = _check_modulus(bending_modulus)
    if _check_scheme(scheme) == "subdivision":
        return _subdivision_energy(mesh, eb)
    if scheme == "fit":
        return fit_energy(mesh, bending_modulus=eb)
    H = mean_curvature(mesh)
    return float(0.5 * eb * np.sum(4.0 * H * H * mesh.mixed_areas))


@numba.njit(cache=True)
def _bending_kernel(nodes, faces, areas, normals, eb):
    """The fast twin of :func:`bending_force_density_direct`: the same cotangent
    formulas in two passes over the faces (Laplacian of x with the angle sums,
    then Laplacian of H), serial scatters."""
    n = nodes.shape[0]
    m = faces.shape[0]
    lx = np.zeros((n, 3))
    angles = np.zeros(n)
    cot = np.empty((m, 3))
    e = np.empty((3, 3))
    for t in range(m):
        for k in range(3):
            a = faces[t, (k + 1) % 3]
            b = faces[t, (k + 2) % 3]
            for c in range(3):
                e[k, c] = nodes[b, c] - nodes[a, c]           # edge opposite corner k
        cx = e[2, 1] * e[1, 2] - e[2, 2] * e[1, 1]
        cy = e[2, 2] * e[1, 0] - e[2, 0] * e[1, 2]
        cz = e[2, 0] * e[1, 1] - e[2, 1] * e[1, 0]
        twice_area = np.sqrt(cx * cx + cy * cy + cz * cz)
        for k in range(3):
            p = (k + 1) % 3
            q = (k + 2) % 3
            dot = -(e[p, 0] * e[q, 0] + e[p, 1] * e[q, 1] + e[p, 2] * e[q, 2])
            cot[t, k] = dot / twice_area
            angles[faces[t, k]] += np.arctan2(twice_area, dot)
        for k in range(3):
            i = faces[t, k]
            p = (k + 1) % 3
            q = (k + 2) % 3
            for c in range(3):
                lx[i, c] += 0.5 * (cot[t, q] * e[q, c] - cot[t, p] * e[p, c])
    H = np.empty(n)
    for i in range(n):
        H[i] = 0.5 * (lx[i, 0] * normals[i, 0] + lx[i, 1] * normals[i, 1]
                      + lx[i, 2] * normals[i, 2]) / areas[i]
    lh = np.zeros(n)
    for t in range(m):
        du = np.empty(3)
        for k in range(3):
            du[k] = H[faces[t, (k + 2) % 3]] - H[faces[t, (k + 1) % 3]]
        for k in range(3):
            p = (k + 1) % 3
            q = (k + 2) % 3
            lh[faces[t, k]] += 0.5 * (cot[t, q] * du[q] - cot[t, p] * du[p])
    out = np.empty((n, 3))
    for i in range(n):
        K = (2.0 * np.pi - angles[i]) / areas[i]
        s = -2.0 * eb * (lh[i] / areas[i] + 2.0 * H[i] * (H[i] * H[i] - K))
        for c in range(3):
            out[i, c] = s * normals[i, c]
    return out


# ---------------------------------------------------------------------------
# Loop-subdivision thin-shell scheme: the exact gradient of a convergent energy
# ---------------------------------------------------------------------------

def _check_scheme(scheme) -> str:
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")
    return scheme


def _surface_derivatives(stencil: LoopStencil, nodes: np.ndarray) -> np.ndarray:
    """``x_v, x_w, x_vv, x_vw, x_ww`` of the limit surface at every quadrature point, ``(M, Q, 5, 3)``."""
    W = stencil.weights[stencil.table]                       # (M, Q, 12, 5)
    return np.einsum("mqkr,mkd->mqrd", W, nodes[stencil.nodes])


def _energy_terms(D: np.ndarray):
    """Energy density ``h^2 J`` and its gradient w.r.t. ``D = (a1, a2, a11, a12, a22)``.

    ``D (..., 5, 3)``; ``m = a1 x a2``, ``J = |m|``, ``g_ab = a_a . a_b``,
    ``p = g22 a11 - 2 g12 a12 + g11 a22`` and ``Q = m . p``, so that
    ``2H = g^{ab} b_ab = Q / J^3`` and ``(2H)^2 J = Q^2 / J^5``.
    Returns ``(Q^2 / J^5 (...,), d/dD (..., 5, 3))``.
    """
    a1, a2, a11, a12, a22 = (D[..., r, :] for r in range(5))
    dot = lambda x, y: np.einsum("...d,...d->...", x, y)
    m = np.cross(a1, a2)
    J = np.sqrt(dot(m, m))
    n = m / J[..., None]
    g11, g12, g22 = dot(a1, a1), dot(a1, a2), dot(a2, a2)
    p = g22[..., None] * a11 - 2 * g12[..., None] * a12 + g11[..., None] * a22
    Q = dot(m, p)
    m11, m12, m22 = dot(m, a11), dot(m, a12), dot(m, a22)
    dq1 = 2 * m22[..., None] * a1 - 2 * m12[..., None] * a2 + np.cross(a2, p)
    dq2 = 2 * m11[..., None] * a2 - 2 * m12[..., None] * a1 + np.cross(p, a1)
    dj1, dj2 = np.cross(a2, n), np.cross(n, a1)
    e_q = (2 * Q / J**5)[..., None]                          # d(Q^2/J^5)/dQ
    e_j = (-5 * Q * Q / J**6)[..., None]                     # d(Q^2/J^5)/dJ
    grad = np.stack([e_q * dq1 + e_j * dj1, e_q * dq2 + e_j * dj2,
                     e_q * g22[..., None] * m, e_q * (-2 * g12[..., None]) * m,
                     e_q * g11[..., None] * m], axis=-2)
    return Q * Q / J**5, grad


def _subdivision_energy(mesh: Mesh, eb: float) -> float:
    stencil = loop_stencil(mesh.topology, order=QUADRATURE_ORDER)
    density, _ = _energy_terms(_surface_derivatives(stencil, mesh.nodes))
    return float(0.5 * eb * np.sum(density * stencil.quad_weights))


def _subdivision_forces_direct(mesh: Mesh, eb: float) -> np.ndarray:
    """NumPy twin: ``F_k = -(E_b/2) sum_q w_q sum_r W_qkr d(h^2 J)/dD_r``, scattered."""
    stencil = loop_stencil(mesh.topology, order=QUADRATURE_ORDER)
    _, grad = _energy_terms(_surface_derivatives(stencil, mesh.nodes))   # (M, Q, 5, 3)
    W = stencil.weights[stencil.table]
    corner = -0.5 * eb * np.einsum("q,mqkr,mqrd->mkd", stencil.quad_weights, W, grad)
    forces = np.zeros((mesh.n_nodes, 3))
    np.add.at(forces, stencil.nodes.ravel(), corner.reshape(-1, 3))
    return forces


@numba.njit(cache=True, fastmath=False)
def _subdivision_kernel(nodes, stencil_nodes, table, weights, quad_weights, eb):
    """Fast twin of :func:`_subdivision_forces_direct`: one pass over the faces, serial scatter.

    The same formulas as :func:`_energy_terms`, written out in scalars.
    """
    out = np.zeros(nodes.shape)
    m_faces, n_sten = stencil_nodes.shape
    n_q = quad_weights.shape[0]
    for f in range(m_faces):
        t = table[f]
        for q in range(n_q):
            a1x = a1y = a1z = a2x = a2y = a2z = 0.0
            bx = by = bz = cx = cy = cz = dx = dy = dz = 0.0       # a11, a12, a22
            for k in range(n_sten):
                i = stencil_nodes[f, k]
                x0, x1, x2 = nodes[i, 0], nodes[i, 1], nodes[i, 2]
                w0, w1, w2, w3, w4 = (weights[t, q, k, 0], weights[t, q, k, 1],
                                      weights[t, q, k, 2], weights[t, q, k, 3],
                                      weights[t, q, k, 4])
                a1x += w0 * x0
                a1y += w0 * x1
                a1z += w0 * x2
                a2x += w1 * x0
                a2y += w1 * x1
                a2z += w1 * x2
                bx += w2 * x0
                by += w2 * x1
                bz += w2 * x2
                cx += w3 * x0
                cy += w3 * x1
                cz += w3 * x2
                dx += w4 * x0
                dy += w4 * x1
                dz += w4 * x2
            mx = a1y * a2z - a1z * a2y
            my = a1z * a2x - a1x * a2z
            mz = a1x * a2y - a1y * a2x
            J = np.sqrt(mx * mx + my * my + mz * mz)
            nx, ny, nz = mx / J, my / J, mz / J
            g11 = a1x * a1x + a1y * a1y + a1z * a1z
            g12 = a1x * a2x + a1y * a2y + a1z * a2z
            g22 = a2x * a2x + a2y * a2y + a2z * a2z
            px = g22 * bx - 2.0 * g12 * cx + g11 * dx
            py = g22 * by - 2.0 * g12 * cy + g11 * dy
            pz = g22 * bz - 2.0 * g12 * cz + g11 * dz
            Q = mx * px + my * py + mz * pz
            m11 = mx * bx + my * by + mz * bz
            m12 = mx * cx + my * cy + mz * cz
            m22 = mx * dx + my * dy + mz * dz
            J2 = J * J
            s = -0.5 * eb * quad_weights[q]
            e_q = s * 2.0 * Q / (J2 * J2 * J)
            e_j = s * -5.0 * Q * Q / (J2 * J2 * J2)
            # gradient w.r.t. a1, a2 (see _energy_terms), then a11, a12, a22
            g0x = e_q * (2 * m22 * a1x - 2 * m12 * a2x + a2y * pz - a2z * py) + e_j * (a2y * nz - a2z * ny)
            g0y = e_q * (2 * m22 * a1y - 2 * m12 * a2y + a2z * px - a2x * pz) + e_j * (a2z * nx - a2x * nz)
            g0z = e_q * (2 * m22 * a1z - 2 * m12 * a2z + a2x * py - a2y * px) + e_j * (a2x * ny - a2y * nx)
            g1x = e_q * (2 * m11 * a2x - 2 * m12 * a1x + py * a1z - pz * a1y) + e_j * (ny * a1z - nz * a1y)
            g1y = e_q * (2 * m11 * a2y - 2 * m12 * a1y + pz * a1x - px * a1z) + e_j * (nz * a1x - nx * a1z)
            g1z = e_q * (2 * m11 * a2z - 2 * m12 * a1z + px * a1y - py * a1x) + e_j * (nx * a1y - ny * a1x)
            h2, h3, h4 = e_q * g22, -2.0 * e_q * g12, e_q * g11
            for k in range(n_sten):
                i = stencil_nodes[f, k]
                w0, w1, w2, w3, w4 = (weights[t, q, k, 0], weights[t, q, k, 1],
                                      weights[t, q, k, 2], weights[t, q, k, 3],
                                      weights[t, q, k, 4])
                c = w2 * h2 + w3 * h3 + w4 * h4                    # a11, a12, a22 terms are along m
                out[i, 0] += w0 * g0x + w1 * g1x + c * mx
                out[i, 1] += w0 * g0y + w1 * g1y + c * my
                out[i, 2] += w0 * g0z + w1 * g1z + c * mz
    return out


def _subdivision_forces(mesh: Mesh, eb: float) -> np.ndarray:
    stencil = loop_stencil(mesh.topology, order=QUADRATURE_ORDER)
    return _subdivision_kernel(mesh.nodes, stencil.nodes, stencil.table, stencil.weights,
                               stencil.quad_weights, eb)


# ---------------------------------------------------------------------------
# public forces
# ---------------------------------------------------------------------------

def bending_force_density(mesh: Mesh, *, bending_modulus, scheme: str = DEFAULT_SCHEME) -> np.ndarray:
    """Bending load on the fluid per area, ``(N, 3)`` (units ``E_b`` / length^3).

    :func:`bending_forces` divided by the mixed Voronoi areas of the mesh,
    the nodal areas of every membrane load (docs/model.md section 2).
    ``scheme="cotangent"`` evaluates ``q_b = -2 E_b [L H + 2 H (H^2 - K)] n``
    directly, ``L`` the cotangent Laplace-Beltrami, ``H`` and ``K`` from
    :func:`mean_curvature` and :func:`gaussian_curvature`, ``n`` the outward
    vertex normal. Numba kernels; :func:`bending_force_density_direct` is
    their NumPy twin.
    """
    return bending_forces(mesh, bending_modulus=bending_modulus,
                          scheme=scheme) / mesh.mixed_areas[:, None]


def bending_force_density_direct(mesh: Mesh, *, bending_modulus,
                                 scheme: str = DEFAULT_SCHEME) -> np.ndarray:
    """NumPy twin of :func:`bending_force_density` (same formulas, vectorised)."""
    mesh = _check_mesh(mesh)
    eb = _check_modulus(bending_modulus)
    if _check_scheme(scheme) == "subdivision":
        return _subdivision_forces_direct(mesh, eb) / mesh.mixed_areas[:, None]
    if scheme == "fit":
        return fit_forces_direct(mesh, bending_modulus=eb) / mesh.mixed_areas[:, None]
    edges, cot, angle = _corner_geometry(mesh)
    H = _mean_curvature(mesh, edges, cot)
    K = _gaussian_curvature(mesh, angle)
    lh = _laplacian(mesh, cot, H)
    return (-2.0 * eb * (lh + 2.0 * H * (H * H - K)))[:, None] * mesh.vertex_normals


def bending_forces(mesh: Mesh, *, bending_modulus, scheme: str = DEFAULT_SCHEME) -> np.ndarray:
    """Nodal bending forces on the fluid, ``(N, 3)`` (units ``E_b`` / length).

    ``scheme="fit"``: ``q_b * A_i`` with ``q_b`` from local surface
    fits and mixed Voronoi areas ``A_i``, minus the least area-weighted rigid
    field, so net force and torque vanish (:func:`capswim.bending_fit.fit_forces`).
    ``scheme="subdivision"``: ``-dE/dx_i`` of the subdivision
    :func:`helfrich_energy`, exactly; the mesh nodes are the control net of
    the Loop limit surface (:mod:`capswim.subdivision`), so the forces act on
    the P1 nodes. Net force and torque vanish to rounding; restoring.
    ``scheme="cotangent"`` (default): ``q_b * A_i`` with the cotangent ``q_b`` of
    :func:`bending_force_density` and mixed Voronoi areas ``A_i`` (not a
    gradient; not pointwise convergent, kept for comparison).
    What the time loop adds to the elastic nodal forces of
    :func:`capswim.membrane.membrane_forces` (docs/model.md section 2).
    """
    mesh = _check_mesh(mesh)
    eb = _check_modulus(bending_modulus)
    if _check_scheme(scheme) == "subdivision":
        return _subdivision_forces(mesh, eb)
    if scheme == "fit":
        return fit_forces(mesh, bending_modulus=eb)
    q = _bending_kernel(mesh.nodes, mesh.faces, mesh.mixed_areas, mesh.vertex_normals, eb)
    return q * mesh.mixed_areas[:, None]

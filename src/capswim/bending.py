"""Helfrich bending of the membrane by discrete differential geometry.

MODEL.md section 2. Energy ``(E_b/2) integral (2H - c0)^2 dS`` with ``c0 = 0``
and ``E_b`` the bending modulus (units ``mu U0 a_s^2``); its first variation
gives the force density on the fluid

    q_b = -2 E_b [ Laplace_Beltrami(H) + 2 H (H^2 - K) ] n.

Conventions:

- ``n`` is the outward vertex normal (area-weighted face normals,
  :attr:`capswim.mesh.Mesh.vertex_normals`).
- ``H = (1/2) n . Laplace_Beltrami(x)``, so ``H = -1/R`` on a sphere of
  radius ``R``; with it the force above is restoring (it points as minus the
  gradient of the energy).
- ``Laplace_Beltrami`` is the cotangent Laplacian divided by the mixed
  Voronoi area (Meyer, Desbrun, Schroeder & Barr 2003):
  ``(L u)_i = (1 / (2 A_i)) sum_j (cot alpha_ij + cot beta_ij)(u_j - u_i)``.
- ``K_i = (2 pi - sum of the angles at i) / A_i`` (angle deficit).
- ``A_i`` are the mixed Voronoi areas, the same nodal areas that turn nodal
  forces into load densities (MODEL.md section 2), so
  ``bending_forces = q_b * A_i`` and ``bending_forces / A_i = q_b``.

The force is a serial Numba kernel (two passes over the faces); the
curvatures, the energy and the force's twin are vectorised NumPy with
``np.bincount`` scatters, see ``benchmarks/bench_membrane.py``.

Accuracy (measured; icosphere, see ``tests/test_bending.py``): ``H`` and
``K`` of a sphere converge at second order and the energy of a sphere is
``8 pi E_b`` to 1.2e-3 at level 4. The force is a fourth derivative of the
positions and the cotangent Laplacian is only first-order consistent
pointwise on the projected icosphere (``L z = -2 z`` to O(h)), so ``q_b`` is
not pointwise convergent: on a sphere its maximum levels off near
``8e-3 E_b / R^3`` from level 5 (the RMS keeps falling), and for a small
``Y_2`` or ``Y_3`` perturbation the nodal error against linear theory grows
with refinement (median 10-13 %, maximum growing like ``h^-2``). Minus the
exact gradient of :func:`helfrich_energy` behaves the same way. The sign and
the size on smooth shapes are right at the resolutions tested (levels 2-3);
where bending matters quantitatively a better-consistent discretisation
(e.g. local surface fitting) would be needed.
"""

from __future__ import annotations

from numbers import Real

import numba
import numpy as np

from .mesh import Mesh

__all__ = [
    "cotangent_laplacian",
    "mean_curvature",
    "gaussian_curvature",
    "helfrich_energy",
    "bending_force_density",
    "bending_force_density_direct",
    "bending_forces",
]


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

    ``n`` outward, so ``H = -1/R`` on a sphere of radius ``R`` (MODEL.md section 2).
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


def helfrich_energy(mesh: Mesh, *, bending_modulus) -> float:
    """Discrete Helfrich energy ``(E_b/2) sum_i (2 H_i)^2 A_i`` (units of ``E_b``).

    ``8 pi E_b`` on a sphere of any radius, to a discretisation error that
    falls with refinement. ``bending_modulus`` ``E_b >= 0``.
    """
    mesh = _check_mesh(mesh)
    eb = _check_modulus(bending_modulus)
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


def bending_force_density(mesh: Mesh, *, bending_modulus) -> np.ndarray:
    """Bending load on the fluid per area, ``(N, 3)`` (units ``E_b`` / length^3).

    ``q_b = -2 E_b [L H + 2 H (H^2 - K)] n`` with ``L`` the cotangent
    Laplace-Beltrami, ``H`` and ``K`` from :func:`mean_curvature` and
    :func:`gaussian_curvature`, ``n`` the outward vertex normal (MODEL.md
    section 2). Restoring: it points as minus the gradient of
    :func:`helfrich_energy`. Vanishes on a sphere (to discretisation error).
    A Numba kernel; :func:`bending_force_density_direct` is its NumPy twin.
    """
    mesh = _check_mesh(mesh)
    eb = _check_modulus(bending_modulus)
    return _bending_kernel(mesh.nodes, mesh.faces, mesh.mixed_areas, mesh.vertex_normals, eb)


def bending_force_density_direct(mesh: Mesh, *, bending_modulus) -> np.ndarray:
    """NumPy twin of :func:`bending_force_density` (same formula, vectorised)."""
    mesh = _check_mesh(mesh)
    eb = _check_modulus(bending_modulus)
    edges, cot, angle = _corner_geometry(mesh)
    H = _mean_curvature(mesh, edges, cot)
    K = _gaussian_curvature(mesh, angle)
    lh = _laplacian(mesh, cot, H)
    return (-2.0 * eb * (lh + 2.0 * H * (H * H - K)))[:, None] * mesh.vertex_normals


def bending_forces(mesh: Mesh, *, bending_modulus) -> np.ndarray:
    """Nodal bending forces on the fluid, ``q_b * A_i``, ``(N, 3)`` (units ``E_b`` / length).

    What the time loop adds to the elastic nodal forces of
    :func:`capswim.membrane.membrane_forces`; ``A_i`` mixed Voronoi areas.
    """
    mesh = _check_mesh(mesh)
    return bending_force_density(mesh, bending_modulus=bending_modulus) * mesh.mixed_areas[:, None]

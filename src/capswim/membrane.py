"""Membrane mechanics: neo-Hookean P1 triangles with isotropic brittle damage.

docs/model.md section 2. The membrane is a closed triangulated surface whose
stress-free reference shape is the mesh it was built from. On each flat (P1)
triangle the in-plane deformation gradient maps reference edge vectors to
current ones,

    F = [x1 - x0, x2 - x0] D^{-1}                       (3x2)

with ``D`` the 2x2 matrix of the reference edge vectors written in an
orthonormal tangent basis of the reference triangle. From it

    C  = F^T F                                          (2x2, right Cauchy-Green)
    I1 = tr C - 2 = l1^2 + l2^2 - 2
    I2 = det C - 1 = l1^2 l2^2 - 1 = J_s^2 - 1
    w_NH = (G_s / 2) (I1 - 1 + 1 / (I2 + 1))            (energy per reference area)
    S  = 2 dw_NH/dC = G_s (Id - C^{-1} / det C)         (second Piola-Kirchhoff)

or, with ``law="skalak"`` and area-dilatation parameter ``C``,

    w_Sk = (G_s / 4) (I1^2 + 2 I1 - 2 I2 + C I2^2)
    S    = G_s [(I1 + 1) Id + (C I2 - 1) adj C]         (adj C = det C C^{-1})

(small-deformation shear modulus ``G_s``, area-dilatation modulus
``G_s (1 + 2C)``, surface Poisson ratio ``C / (1 + C)``; the neo-Hookean
law's are ``3 G_s`` and 1/2). ``w`` below is the chosen law's energy.

The total (damaged) energy is ``E = sum_e A0_e (1 - d_e) w_e`` and the
nodal force of corner ``a`` of element ``e`` is

    F_a = - dE/dx_a = - A0_e (1 - d_e) F S grad N_a,    grad N_a in the reference basis,

i.e. the force the membrane exerts ON THE FLUID (sign convention of the whole
package: loads are what a surface exerts on the fluid). The damage ``d_e`` is
held fixed in the derivative.

Damage law (Grandmaison, Brancherie & Salsac 2021; docs/model.md section 2):

    w_max_e(t) = max over tau <= t of w_e(tau)          (never decreases; undamaged w)
    d_e        = clip((w_max_e - Y_D) / Y_C, 0, 1)

so the Cauchy tension of a damaged element is ``(1 - d_e)`` times the
undamaged one. States from ``d_max = max_e d_e``: undamaged (0), damaged
(0 < d_max < 0.9), ruptured (d_max >= 0.9) (docs/model.md section 7).

Units: lengths by the squirmer radius, the shear modulus ``G_s`` in
``mu U0`` (``G_s = 1/Ca``), energies per area like ``G_s``, forces in
``mu U0 a_s``.

The fast path :func:`membrane_forces` is a Numba kernel over elements
(corner forces) and then over nodes (gather through a CSR
node -> (face, corner) list, race-free), parallel from
:data:`PARALLEL_MIN_FACES` elements and serial below (bit-identical; the
choice is :class:`capswim.kernels.cpu.dual_kernel`'s, as for every kernel);
:func:`membrane_forces_direct` is its vectorised NumPy twin with the same
signature, used by the tests.

One module: the P1 element's mechanics (the two laws' stresses and energies,
the damage law and its history) are one computation, done element by element
in one kernel, and its NumPy twin is kept beside it so that the two are read
and changed together.
"""

from __future__ import annotations

import dataclasses
from numbers import Real

import numba
import numpy as np

from .kernels.cpu import PARALLEL_MIN_PAIRS, dual_kernel
from .mesh import Mesh

__all__ = [
    "LAWS",
    "MembraneReference",
    "membrane_reference",
    "membrane_forces",
    "membrane_forces_direct",
    "membrane_energy",
    "principal_stretches",
    "update_history",
    "damage",
    "nodal_energy",
    "element_mean",
    "membrane_state",
    "RUPTURE_DAMAGE",
    "PARALLEL_MIN_FACES",
]


#: Constitutive laws of the membrane (docs/model.md section 2).
LAWS = ("neo-hookean", "skalak")
#: The damage ``d_max`` at which a membrane counts as ruptured unless told otherwise
#: (the default of ``capsule.rupture_damage``, which the key table takes from here).
RUPTURE_DAMAGE = 0.9


# ---------------------------------------------------------------------------
# reference geometry, built once
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class MembraneReference:
    """What the P1 elements need from the stress-free reference mesh.

    Attributes
    ----------
    faces : (M, 3) int64
        Corner indices (outward orientation).
    n_nodes : int
        Number of nodes ``N``.
    area0 : (M,) float64
        Reference area ``A0_e`` of each triangle (length^2).
    inv_edge_matrix : (M, 2, 2) float64
        ``D^{-1}``, the inverse of the reference edge matrix
        ``D = [[t1.(X1-X0), t1.(X2-X0)], [t2.(X1-X0), t2.(X2-X0)]]`` with
        ``(t1, t2)`` an orthonormal tangent basis of the reference triangle.
        Row ``k`` is the reference gradient of the shape function of corner
        ``k + 1``; corner 0 has minus their sum.
    node_ptr, node_face, node_corner : (N+1,), (3M,), (3M,) int64
        CSR list of the (face, corner) pairs at each node, for the race-free
        gather of corner forces.
    """

    faces: np.ndarray
    n_nodes: int
    area0: np.ndarray
    inv_edge_matrix: np.ndarray
    node_ptr: np.ndarray
    node_face: np.ndarray
    node_corner: np.ndarray

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def membrane_reference(mesh: Mesh) -> MembraneReference:
    """Build the :class:`MembraneReference` of the stress-free ``mesh`` (once per run).

    Parameters
    ----------
    mesh : Mesh
        The reference (stress-free) configuration; no degenerate triangles.
    """
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh must be a capswim Mesh, got {type(mesh).__name__}")
    X = mesh.nodes[mesh.faces]                               # (M, 3, 3)
    e1 = X[:, 1] - X[:, 0]
    e2 = X[:, 2] - X[:, 0]
    normal = np.cross(e1, e2)
    twice_area = np.linalg.norm(normal, axis=1)
    if np.any(~(twice_area > 0.0)):
        raise ValueError("mesh has degenerate (zero-area) triangles; no reference state")
    t1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    t2 = np.cross(normal / twice_area[:, None], t1)
    D = np.empty((len(X), 2, 2))
    D[:, 0, 0] = np.einsum("md,md->m", t1, e1)
    D[:, 0, 1] = np.einsum("md,md->m", t1, e2)
    D[:, 1, 0] = np.einsum("md,md->m", t2, e1)               # = 0 by construction
    D[:, 1, 1] = np.einsum("md,md->m", t2, e2)
    faces = mesh.faces
    order = np.argsort(faces.ravel(), kind="stable")
    ptr = np.zeros(mesh.n_nodes + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(np.bincount(faces.ravel(), minlength=mesh.n_nodes))
    return MembraneReference(
        faces=_readonly(faces.astype(np.int64)),
        n_nodes=int(mesh.n_nodes),
        area0=_readonly(0.5 * twice_area),
        inv_edge_matrix=_readonly(np.linalg.inv(D)),
        node_ptr=_readonly(ptr),
        node_face=_readonly((order // 3).astype(np.int64)),
        node_corner=_readonly((order % 3).astype(np.int64)),
    )


# ---------------------------------------------------------------------------
# input validation at the public boundary
# ---------------------------------------------------------------------------

def _as_reference(reference) -> MembraneReference:
    if isinstance(reference, MembraneReference):
        return reference
    if isinstance(reference, Mesh):
        return membrane_reference(reference)
    raise ValueError(
        f"reference must be a MembraneReference or a Mesh, got {type(reference).__name__}")


def _check_nodes(nodes, n_nodes: int) -> np.ndarray:
    nodes = np.asarray(nodes, dtype=np.float64)
    if nodes.shape != (n_nodes, 3):
        raise ValueError(f"nodes must have shape ({n_nodes}, 3), got {nodes.shape}")
    if not np.all(np.isfinite(nodes)):
        raise ValueError("nodes must be finite (found NaN or inf)")
    return np.ascontiguousarray(nodes)


def _check_modulus(shear_modulus) -> float:
    if isinstance(shear_modulus, bool) or not isinstance(shear_modulus, Real):
        raise ValueError(f"shear_modulus must be a real number > 0, got {shear_modulus!r}")
    g = float(shear_modulus)
    if not (np.isfinite(g) and g > 0.0):
        raise ValueError(f"shear_modulus must be finite and > 0, got {shear_modulus!r}")
    return g


def _check_law(law, skalak_C):
    """``(law code, C)``: 0 neo-Hookean, 1 Skalak; ``skalak_C`` finite and > 0 (Skalak only)."""
    if law not in LAWS:
        raise ValueError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
    if law == "neo-hookean":
        return 0, 0.0
    if isinstance(skalak_C, bool) or not isinstance(skalak_C, Real) or not (
            np.isfinite(skalak_C) and skalak_C > 0):
        raise ValueError(f"skalak_C must be a finite number > 0, got {skalak_C!r}")
    return 1, float(skalak_C)


def _check_damage(damage, n_faces: int) -> np.ndarray:
    if damage is None:
        return np.zeros(n_faces)
    d = np.asarray(damage, dtype=np.float64)
    if d.shape != (n_faces,):
        raise ValueError(f"damage must have shape ({n_faces},), got {d.shape}")
    if not np.all(np.isfinite(d)) or d.min(initial=0.0) < 0.0 or d.max(initial=0.0) > 1.0:
        raise ValueError("damage must be finite and within [0, 1]")
    return np.ascontiguousarray(d)


# ---------------------------------------------------------------------------
# kinematics and the direct (NumPy) twin
# ---------------------------------------------------------------------------

def _right_cauchy_green(ref: MembraneReference, nodes: np.ndarray):
    """Deformation gradient ``F (M, 3, 2)`` and ``C = F^T F (M, 2, 2)``."""
    x = nodes[ref.faces]                                     # (M, 3, 3)
    E = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=2)   # (M, 3, 2)
    F = E @ ref.inv_edge_matrix
    C = np.einsum("mia,mib->mab", F, F)
    return F, C


def _neo_hookean(C: np.ndarray, g: float):
    """``w_NH (M,)`` and ``S = 2 dw/dC (M, 2, 2)`` of right Cauchy-Green tensors ``C``."""
    tr = C[:, 0, 0] + C[:, 1, 1]
    det = C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] * C[:, 1, 0]
    w = 0.5 * g * (tr - 3.0 + 1.0 / det)
    # C^{-1} / det C = adj(C) / det^2
    adj = np.empty_like(C)
    adj[:, 0, 0] = C[:, 1, 1]
    adj[:, 1, 1] = C[:, 0, 0]
    adj[:, 0, 1] = -C[:, 0, 1]
    adj[:, 1, 0] = -C[:, 1, 0]
    S = g * (np.eye(2) - adj / (det * det)[:, None, None])
    return w, S


def _skalak(C: np.ndarray, g: float, c_sk: float):
    """``w_Sk (M,)`` and ``S = 2 dw/dC (M, 2, 2)``: ``G [(I1 + 1) Id + (C I2 - 1) adj C]``."""
    tr = C[:, 0, 0] + C[:, 1, 1]
    det = C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] * C[:, 1, 0]
    i1, i2 = tr - 2.0, det - 1.0
    w = 0.25 * g * (i1 * i1 + 2.0 * i1 - 2.0 * i2 + c_sk * i2 * i2)
    adj = np.empty_like(C)
    adj[:, 0, 0] = C[:, 1, 1]
    adj[:, 1, 1] = C[:, 0, 0]
    adj[:, 0, 1] = -C[:, 0, 1]
    adj[:, 1, 0] = -C[:, 1, 0]
    S = g * ((i1 + 1.0)[:, None, None] * np.eye(2) + (c_sk * i2 - 1.0)[:, None, None] * adj)
    return w, S


def _strain_energy(C: np.ndarray, g: float, law: int, c_sk: float):
    return _skalak(C, g, c_sk) if law == 1 else _neo_hookean(C, g)


def membrane_forces_direct(reference, nodes, *, shear_modulus, damage=None,
                           law="neo-hookean", skalak_C=None):
    """Vectorised NumPy twin of :func:`membrane_forces` (same signature and results).

    Scatters with ``np.add.at``; meant for tests and as the readable statement
    of the element formula.
    """
    ref = _as_reference(reference)
    nodes = _check_nodes(nodes, ref.n_nodes)
    g = _check_modulus(shear_modulus)
    d = _check_damage(damage, ref.n_faces)
    code, c_sk = _check_law(law, skalak_C)
    F, C = _right_cauchy_green(ref, nodes)
    w, S = _strain_energy(C, g, code, c_sk)
    B = ref.inv_edge_matrix                                  # rows: grad N_1, grad N_2
    grad_n = np.concatenate([-B.sum(axis=1, keepdims=True), B], axis=1)   # (M, 3, 2)
    P = F @ S                                                # (M, 3, 2) first Piola-Kirchhoff
    corner = -np.einsum("mia,mka->mki", P, grad_n) * (ref.area0 * (1.0 - d))[:, None, None]
    forces = np.zeros((ref.n_nodes, 3))
    np.add.at(forces, ref.faces.ravel(), corner.reshape(-1, 3))
    return forces, w


# ---------------------------------------------------------------------------
# the Numba fast path
# ---------------------------------------------------------------------------

#: Size of one element in pair-interaction equivalents (the dispatcher's unit).
_PAIRS_PER_FACE = 32

#: Elements from which the parallel build runs (derived from the dispatcher's
#: threshold). Below it the serial one is faster: at level 5 (20 480 faces)
#: the serial pass takes ~0.6 ms, while waking threads costs ~0.05 ms on an
#: idle machine and ~10 ms on a loaded one (measured: 2 shared cores, OpenMP).
PARALLEL_MIN_FACES = -(-PARALLEL_MIN_PAIRS // _PAIRS_PER_FACE)


@numba.njit(cache=True, fastmath=False, inline="always")
def _element_corner_forces(nodes, faces, inv_edge, area0, damage, g, law, c_sk, corner, w, m):
    """Corner forces ``corner[m] (3, 3)`` and energy ``w[m]`` of element ``m`` (in place)."""
    # all reads first, then all writes: lets LLVM keep everything in registers
    i0, i1, i2 = faces[m, 0], faces[m, 1], faces[m, 2]
    b00, b01 = inv_edge[m, 0, 0], inv_edge[m, 0, 1]
    b10, b11 = inv_edge[m, 1, 0], inv_edge[m, 1, 1]
    scale = -area0[m] * (1.0 - damage[m])
    ax = nodes[i1, 0] - nodes[i0, 0]
    ay = nodes[i1, 1] - nodes[i0, 1]
    az = nodes[i1, 2] - nodes[i0, 2]
    bx = nodes[i2, 0] - nodes[i0, 0]
    by = nodes[i2, 1] - nodes[i0, 1]
    bz = nodes[i2, 2] - nodes[i0, 2]
    # F = [x1 - x0, x2 - x0] D^{-1}, rows x, y, z; columns the reference basis
    fxa, fxb = ax * b00 + bx * b10, ax * b01 + bx * b11
    fya, fyb = ay * b00 + by * b10, ay * b01 + by * b11
    fza, fzb = az * b00 + bz * b10, az * b01 + bz * b11
    c00 = fxa * fxa + fya * fya + fza * fza                  # C = F^T F
    c11 = fxb * fxb + fyb * fyb + fzb * fzb
    c01 = fxa * fxb + fya * fyb + fza * fzb
    det = c00 * c11 - c01 * c01
    # S = G (alpha Id + beta adj C): neo-Hookean alpha = 1, beta = -1 / det^2
    # (C^{-1} / det C = adj(C) / det^2); Skalak alpha = I1 + 1, beta = C I2 - 1
    if law == 1:
        i1 = c00 + c11 - 2.0
        i2 = det - 1.0
        alpha = i1 + 1.0
        beta = c_sk * i2 - 1.0
        energy = 0.25 * g * (i1 * i1 + 2.0 * i1 - 2.0 * i2 + c_sk * i2 * i2)
    else:
        alpha = 1.0
        beta = -1.0 / (det * det)
        energy = 0.5 * g * (c00 + c11 - 3.0 + 1.0 / det)
    s00 = g * (alpha + beta * c11)
    s11 = g * (alpha + beta * c00)
    s01 = -g * beta * c01
    # P = F S; corner force -A0 (1 - d) P grad N_a with grad N_1, grad N_2 the
    # rows of D^{-1} and grad N_0 minus their sum
    pxa, pxb = fxa * s00 + fxb * s01, fxa * s01 + fxb * s11
    pya, pyb = fya * s00 + fyb * s01, fya * s01 + fyb * s11
    pza, pzb = fza * s00 + fzb * s01, fza * s01 + fzb * s11
    f1x, f2x = scale * (pxa * b00 + pxb * b01), scale * (pxa * b10 + pxb * b11)
    f1y, f2y = scale * (pya * b00 + pyb * b01), scale * (pya * b10 + pyb * b11)
    f1z, f2z = scale * (pza * b00 + pzb * b01), scale * (pza * b10 + pzb * b11)
    w[m] = energy
    corner[m, 1, 0] = f1x
    corner[m, 1, 1] = f1y
    corner[m, 1, 2] = f1z
    corner[m, 2, 0] = f2x
    corner[m, 2, 1] = f2y
    corner[m, 2, 2] = f2z
    corner[m, 0, 0] = -(f1x + f2x)
    corner[m, 0, 1] = -(f1y + f2y)
    corner[m, 0, 2] = -(f1z + f2z)


@numba.njit(cache=True, fastmath=False, inline="always")
def _node_gather(corner, node_ptr, node_face, node_corner, out, n):
    """Sum of the corner forces at node ``n`` into ``out[n] (3,)`` (in place)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for p in range(node_ptr[n], node_ptr[n + 1]):
        m = node_face[p]
        k = node_corner[p]
        s0 += corner[m, k, 0]
        s1 += corner[m, k, 1]
        s2 += corner[m, k, 2]
    out[n, 0] = s0
    out[n, 1] = s1
    out[n, 2] = s2


@dual_kernel(pairs=lambda nodes, faces, *_: _PAIRS_PER_FACE * faces.shape[0],
             cache=True, fastmath=False)
def _forces_kernel(nodes, faces, inv_edge, area0, damage, g, law, c_sk,
                   node_ptr, node_face, node_corner, corner, w, out):
    """Elements, then nodes (race-free CSR gather); serial and parallel builds are bit-identical."""
    for m in numba.prange(faces.shape[0]):
        _element_corner_forces(nodes, faces, inv_edge, area0, damage, g, law, c_sk, corner, w, m)
    for n in numba.prange(out.shape[0]):
        _node_gather(corner, node_ptr, node_face, node_corner, out, n)


def _forces_fast(ref: MembraneReference, nodes, g, d, *, law=0, c_sk=0.0):
    corner = np.empty((ref.n_faces, 3, 3))
    w = np.empty(ref.n_faces)
    forces = np.empty((ref.n_nodes, 3))
    _forces_kernel(nodes, ref.faces, ref.inv_edge_matrix, ref.area0, d, g, int(law), float(c_sk),
                   ref.node_ptr, ref.node_face, ref.node_corner, corner, w, forces)
    return forces, w


def membrane_forces(reference, nodes, *, shear_modulus, damage=None, law="neo-hookean",
                    skalak_C=None):
    """Elastic nodal forces on the fluid and undamaged energies (docs/model.md section 2).

    Parameters
    ----------
    reference : MembraneReference or Mesh
        The stress-free reference. A ``Mesh`` is turned into a reference on the
        fly (convenient, but it costs a pass over the mesh): callers in a time
        loop build :func:`membrane_reference` once and pass it.
    nodes : (N, 3) float64
        Current node positions (length units).
    shear_modulus : float > 0
        ``G_s`` (units ``mu U0``; ``G_s = 1/Ca``).
    damage : (M,) float64 in [0, 1], optional
        Per-element damage ``d_e``; None means undamaged.
    law : {"neo-hookean", "skalak"}
        Strain energy ``w_NH`` or ``w_Sk`` (module docstring).
    skalak_C : float > 0
        Area-dilatation parameter ``C`` of the Skalak law (required by it,
        ignored by the neo-Hookean law).

    Returns
    -------
    forces : (N, 3) float64
        Force each node exerts ON THE FLUID, ``-dE/dx_i`` with
        ``E = sum_e A0_e (1 - d_e) w_e`` (``d`` held fixed). They sum to
        zero and have zero net torque. Divide by the current mixed Voronoi
        areas for the load density (docs/model.md section 2).
    w : (M,) float64
        UNDAMAGED energy per reference area of each element (neo-Hookean:
        ``(G_s/2)(I1 - 1 + 1/(I2 + 1))``): what the damage history tracks.
    """
    ref = _as_reference(reference)
    nodes = _check_nodes(nodes, ref.n_nodes)
    g = _check_modulus(shear_modulus)
    d = _check_damage(damage, ref.n_faces)
    code, c_sk = _check_law(law, skalak_C)
    return _forces_fast(ref, nodes, g, d, law=code, c_sk=c_sk)


def membrane_energy(reference, nodes, *, shear_modulus, damage=None, law="neo-hookean",
                    skalak_C=None) -> float:
    """Total damaged elastic energy ``E = sum_e A0_e (1 - d_e) w_e`` (units ``mu U0 a_s^2``).

    Same arguments as :func:`membrane_forces`; the forces are ``-dE/dx``.
    """
    ref = _as_reference(reference)
    nodes = _check_nodes(nodes, ref.n_nodes)
    g = _check_modulus(shear_modulus)
    d = _check_damage(damage, ref.n_faces)
    code, c_sk = _check_law(law, skalak_C)
    _, C = _right_cauchy_green(ref, nodes)
    w, _ = _strain_energy(C, g, code, c_sk)
    return float(np.sum(ref.area0 * (1.0 - d) * w))


def principal_stretches(reference, nodes) -> np.ndarray:
    """Principal in-plane stretches ``(lambda_1, lambda_2)`` of every element, ``(M, 2)``.

    ``lambda_1 >= lambda_2 > 0``, the square roots of the eigenvalues of ``C``
    (dimensionless). ``reference`` is a :class:`MembraneReference` or a ``Mesh``.
    """
    ref = _as_reference(reference)
    nodes = _check_nodes(nodes, ref.n_nodes)
    _, C = _right_cauchy_green(ref, nodes)
    half_tr = 0.5 * (C[:, 0, 0] + C[:, 1, 1])
    half_diff = 0.5 * (C[:, 0, 0] - C[:, 1, 1])
    rad = np.hypot(half_diff, C[:, 0, 1])
    big = half_tr + rad
    det = C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] ** 2
    small = det / big                                        # stable for the small root
    return np.sqrt(np.stack([big, small], axis=1))


# ---------------------------------------------------------------------------
# damage law (Grandmaison, Brancherie & Salsac 2021)
# ---------------------------------------------------------------------------

def update_history(w_max, w_nh) -> np.ndarray:
    """New history ``max(w_max, w_nh)``, ``(M,)`` (or ``(N,)`` at the nodes): the largest
    undamaged energy seen so far.

    Called once per accepted time step (docs/model.md section 7); never decreases.
    """
    w_max = np.asarray(w_max, dtype=np.float64)
    w_nh = np.asarray(w_nh, dtype=np.float64)
    if w_max.shape != w_nh.shape:
        raise ValueError(f"w_max and w_nh must have the same shape, got {w_max.shape} and {w_nh.shape}")
    if not (np.all(np.isfinite(w_max)) and np.all(np.isfinite(w_nh))):
        raise ValueError("w_max and w_nh must be finite")
    return np.maximum(w_max, w_nh)


def damage(w_max, *, threshold, hardening) -> np.ndarray:
    """Damage ``d = clip((w_max - Y_D) / Y_C, 0, 1)`` of each element, ``(M,)``.

    Parameters
    ----------
    w_max : (M,) float64
        Energy history (energy per reference area, units of ``G_s``).
    threshold : float >= 0
        ``Y_D`` in energy per area (the caller multiplies ``Y_D/G_s = 0.2`` by ``G_s``).
    hardening : float > 0
        ``Y_C`` in energy per area (``Y_C/G_s = 2.0`` times ``G_s``).
    """
    w_max = np.asarray(w_max, dtype=np.float64)
    if not np.all(np.isfinite(w_max)):
        raise ValueError("w_max must be finite")
    for name, value, low_ok in (("threshold", threshold, True), ("hardening", hardening, False)):
        if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
            raise ValueError(f"{name} must be a finite real number, got {value!r}")
        if value < 0 or (value == 0 and not low_ok):
            raise ValueError(f"{name} must be {'>= 0' if low_ok else '> 0'}, got {value!r}")
    return np.clip((w_max - float(threshold)) / float(hardening), 0.0, 1.0)


def nodal_energy(reference: MembraneReference, w) -> np.ndarray:
    """Area-weighted energy of each node's elements, ``W_i = sum_e A0_e w_e / sum_e A0_e``
    over the elements ``e`` that have node ``i`` as a corner, ``(N,)`` (docs/model.md
    section 2.3, ``capsule.damage_at = "nodes"``).

    reference : MembraneReference; w : (M,) energy per reference area.
    """
    ref = _as_reference(reference)
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (ref.n_faces,):
        raise ValueError(f"w must have shape ({ref.n_faces},), got {w.shape}")
    a = ref.area0[ref.node_face]                             # (3M,) in node order
    sums = np.add.reduceat(a * w[ref.node_face], ref.node_ptr[:-1])
    return sums / np.add.reduceat(a, ref.node_ptr[:-1])


def element_mean(reference: MembraneReference, nodal) -> np.ndarray:
    """The mean of each element's three corner values, ``(M,)``: the element damage of
    ``capsule.damage_at = "nodes"`` (the P1 interpolant's mean over the element)."""
    ref = _as_reference(reference)
    nodal = np.asarray(nodal, dtype=np.float64)
    if nodal.shape != (ref.n_nodes,):
        raise ValueError(f"nodal values must have shape ({ref.n_nodes},), got {nodal.shape}")
    return nodal[ref.faces].mean(axis=1)


def membrane_state(d_max, *, rupture_damage=RUPTURE_DAMAGE) -> str:
    """``"undamaged"`` (d_max = 0), ``"damaged"`` (0 < d_max < rupture) or ``"ruptured"``.

    docs/model.md section 7; ``d_max = max_e d_e`` in [0, 1], ``rupture_damage`` in (0, 1].
    """
    if isinstance(d_max, bool) or not isinstance(d_max, Real) or not (0.0 <= d_max <= 1.0):
        raise ValueError(f"d_max must be a number in [0, 1], got {d_max!r}")
    if (isinstance(rupture_damage, bool) or not isinstance(rupture_damage, Real)
            or not (0.0 < rupture_damage <= 1.0)):
        raise ValueError(f"rupture_damage must be a number in (0, 1], got {rupture_damage!r}")
    if d_max >= rupture_damage:
        return "ruptured"
    if d_max > 0.0:
        return "damaged"
    return "undamaged"

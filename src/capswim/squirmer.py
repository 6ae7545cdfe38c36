"""The squirmer: a rigid sphere with a Lighthill-Blake tangential slip (docs/model.md sections 3-4).

Slip on the surface (body frame, swimming direction ``e``; ``r_hat`` the unit
radial vector from the centre):

    u_s = (B1 + B2 (e . r_hat)) ((e . r_hat) r_hat - e),   B2 = beta B1,

so a free squirmer swims with ``U = (2 B1 / 3) e`` (``beta < 0`` pusher,
``beta > 0`` puller). With ``f_s`` the force per area the squirmer exerts on
the fluid, the boundary condition at its nodes and the two balances are

    S[f_s](x_k) - U - Omega x (x_k - x_g) + lambda n_k = u_s(x_k) - u_ext(x_k)
    sum_j w_j f_j                 = F_ext
    sum_j w_j (x_j - x_g) x f_j   = T_ext
    sum_j w_j n_j . f_j           = 0

``S`` the single layer over the squirmer (barycentric weights), ``u_ext``
the velocity induced at its nodes by everything else (the capsule's load,
the background flow). The last row removes the single layer's null space
(a normal density ``c n`` induces no flow) and ``lambda`` is its Lagrange
multiplier (zero for the exact problem, small after discretisation).

Because the squirmer is rigid and ``J(R x, R y) = R J(x, y) R^T``, the
``3 N + 7`` system is assembled once in the body frame (``e`` along x) and
LU-factorised; every solve rotates the right-hand side into the body frame,
does two triangular solves and rotates the result back.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from .mesh import Mesh, icosphere
from .quadrature import QuadratureSettings, self_plan, single_layer_matrix

__all__ = ["Squirmer", "SquirmerSolution", "make_squirmer", "slip_velocity",
           "squirmer_flow_analytic"]


def slip_velocity(r_hat: np.ndarray, e: np.ndarray, *, B1: float, B2: float) -> np.ndarray:
    """Tangential slip ``u_s (K, 3)`` at unit radial vectors ``r_hat (K, 3)`` for orientation ``e (3,)``.

    ``u_s = (B1 + B2 c)(c r_hat - e)``, ``c = e . r_hat`` (docs/model.md section 3).
    """
    c = r_hat @ e
    return (B1 + B2 * c)[:, None] * (c[:, None] * r_hat - e[None, :])


def squirmer_flow_analytic(x: np.ndarray, center: np.ndarray, e: np.ndarray, *, radius: float,
                           B1: float, B2: float) -> np.ndarray:
    """Lab-frame flow ``(K, 3)`` of a free squirmer at points ``x (K, 3)`` outside it (docs/model.md section 10)."""
    d = x - center
    r = np.linalg.norm(d, axis=1)
    rh = d / r[:, None]
    c = rh @ e
    q = radius / r
    p2 = 0.5 * (3 * c**2 - 1)
    u = B1 * q[:, None] ** 3 * (c[:, None] * rh - e / 3.0)
    u += B2 * (((q**4 - q**2) * p2)[:, None] * rh + (q**4 * c)[:, None] * (c[:, None] * rh - e))
    return u


@dataclasses.dataclass(frozen=True)
class SquirmerSolution:
    """Result of a squirmer solve, lab frame.

    U : (3,) translational velocity; Omega : (3,) angular velocity;
    density : (N, 3) force per area the squirmer exerts on the fluid, at the
    lab-frame nodes; multiplier : the null-space Lagrange multiplier.
    """

    U: np.ndarray
    Omega: np.ndarray
    density: np.ndarray
    multiplier: float


@dataclasses.dataclass(frozen=True, eq=False)
class Squirmer:
    """A squirmer built once: body-frame mesh, slip and the factorised system.

    Attributes
    ----------
    body_mesh : Mesh
        Surface nodes relative to the centre, body frame (``e`` = x axis).
    radius, B1, beta, mu : float
    slip : (N, 3) body-frame slip velocity at the nodes.
    weights : (N,) barycentric nodal areas.
    normals : (N, 3) outward unit normals at the nodes (body frame).
    """

    body_mesh: Mesh
    radius: float
    B1: float
    beta: float
    mu: float
    settings: QuadratureSettings
    slip: np.ndarray
    weights: np.ndarray
    normals: np.ndarray
    _lu: tuple = dataclasses.field(repr=False)

    @property
    def B2(self) -> float:
        return self.beta * self.B1

    @property
    def n_nodes(self) -> int:
        return self.body_mesh.n_nodes

    @property
    def swimming_speed(self) -> float:
        """Free-swimming speed ``2 B1 / 3``."""
        return 2.0 * self.B1 / 3.0

    def lab_nodes(self, center: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Node positions ``(N, 3)`` in the lab frame: ``x_g + R x_body``."""
        return center + self.body_mesh.nodes @ rotation.T

    def lab_mesh(self, center: np.ndarray, rotation: np.ndarray) -> Mesh:
        """The surface in the lab frame (same topology as ``body_mesh``)."""
        return self.body_mesh.with_nodes(self.lab_nodes(center, rotation))

    def solve(self, rotation: np.ndarray, *, u_external=None, force=None, torque=None) -> SquirmerSolution:
        """Rigid-body motion and surface density for one configuration.

        Parameters
        ----------
        rotation : (3, 3)
            Body-to-lab rotation (``e = rotation[:, 0]``).
        u_external : (N, 3), optional
            Lab-frame velocity induced at the lab nodes by everything but the
            squirmer (capsule load, background flow); zero if omitted.
        force : (3,), optional
            External force on the squirmer (repulsion), force units.
        torque : (3,), optional
            External torque about the centre (magnetic + repulsion moment).
        """
        n = self.n_nodes
        rhs = np.zeros(3 * n + 7)
        u_rel = self.slip.copy()
        if u_external is not None:
            u_rel -= np.asarray(u_external) @ rotation          # R^T u, row-wise
        rhs[:3 * n] = u_rel.ravel()
        if force is not None:
            rhs[3 * n:3 * n + 3] = rotation.T @ np.asarray(force, dtype=float)
        if torque is not None:
            rhs[3 * n + 3:3 * n + 6] = rotation.T @ np.asarray(torque, dtype=float)
        z = scipy.linalg.lu_solve(self._lu, rhs, check_finite=False)
        f_body = z[:3 * n].reshape(n, 3)
        return SquirmerSolution(U=rotation @ z[3 * n:3 * n + 3], Omega=rotation @ z[3 * n + 3:3 * n + 6],
                                density=f_body @ rotation.T, multiplier=float(z[3 * n + 6]))


def _cross_matrix(x: np.ndarray) -> np.ndarray:
    """``[x]_x (K, 3, 3)`` with ``[x]_x v = x cross v``."""
    m = np.zeros((len(x), 3, 3))
    m[:, 0, 1], m[:, 0, 2] = -x[:, 2], x[:, 1]
    m[:, 1, 0], m[:, 1, 2] = x[:, 2], -x[:, 0]
    m[:, 2, 0], m[:, 2, 1] = -x[:, 1], x[:, 0]
    return m


def assemble_system(mesh: Mesh, *, mu: float, settings: QuadratureSettings) -> np.ndarray:
    """The bordered ``(3N + 7)`` body-frame matrix of the squirmer problem (module docstring)."""
    n = mesh.n_nodes
    plan = self_plan(mesh, near_field_radius=settings.near_field_radius)
    a = np.zeros((3 * n + 7, 3 * n + 7))
    a[:3 * n, :3 * n] = single_layer_matrix(mesh, mu=mu, weights="barycentric", plan=plan,
                                            settings=settings)
    w = mesh.barycentric_areas
    x = mesh.nodes
    nrm = mesh.vertex_normals
    cx = _cross_matrix(x)
    eye = np.eye(3)
    for k in range(n):
        rows = slice(3 * k, 3 * k + 3)
        a[rows, 3 * n:3 * n + 3] = -eye                 # - U
        a[rows, 3 * n + 3:3 * n + 6] = cx[k]            # - Omega x x_k = [x_k]_x Omega
        a[rows, 3 * n + 6] = nrm[k]                     # + lambda n_k
        cols = slice(3 * k, 3 * k + 3)
        a[3 * n:3 * n + 3, cols] = w[k] * eye           # sum w f
        a[3 * n + 3:3 * n + 6, cols] = w[k] * cx[k]     # sum w x x f
        a[3 * n + 6, cols] = w[k] * nrm[k]              # sum w n . f
    return a


#: Near-field radius (mean edges) of the squirmer's matrix. It is assembled
#: once, so it takes the accurate radius whatever the time loop uses: the free
#: speed then converges monotonically (errors 4.6e-2, 4.8e-3, 1.4e-3 at levels
#: 1-3, against 1.2e-2, 1.5e-3, 2.4e-3 with a radius of 2).
SQUIRMER_NEAR_FIELD_RADIUS = 4.0


def make_squirmer(level: int = 3, radius: float = 1.0, *, B1: float = 1.5, beta: float = 0.0,
                  mu: float = 1.0, settings: QuadratureSettings = QuadratureSettings(),
                  mesh: Mesh | None = None) -> Squirmer:
    """Build a squirmer: mesh, slip, and the LU-factorised body-frame system.

    Parameters
    ----------
    level : int
        Icosphere level of the surface mesh (3: 642 nodes, the paper's).
    radius : float > 0
        Squirmer radius ``a_s``.
    B1 : float > 0
        First squirming mode (free speed ``2 B1 / 3``).
    beta : float
        ``B2 / B1``.
    mu : float > 0
    settings : QuadratureSettings
        Quadrature of the matrix; its near-field radius is raised to at least
        :data:`SQUIRMER_NEAR_FIELD_RADIUS`.
    mesh : Mesh, optional
        A body-frame surface centred at the origin to use instead of the
        icosphere (e.g. a jittered one for tests); ``level`` is then ignored.
    """
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    if not (np.isfinite(B1) and B1 > 0):
        raise ValueError(f"B1 must be a positive finite number, got {B1!r}")
    if not np.isfinite(beta):
        raise ValueError(f"beta must be finite, got {beta!r}")
    if not (np.isfinite(mu) and mu > 0):
        raise ValueError(f"mu must be a positive finite number, got {mu!r}")
    if mesh is None:
        mesh = icosphere(level, radius)
    r_hat = mesh.nodes / np.linalg.norm(mesh.nodes, axis=1, keepdims=True)
    e = np.array([1.0, 0.0, 0.0])
    slip = slip_velocity(r_hat, e, B1=float(B1), B2=float(beta) * float(B1))
    settings = dataclasses.replace(
        settings, near_field_radius=max(settings.near_field_radius, SQUIRMER_NEAR_FIELD_RADIUS))
    a = assemble_system(mesh, mu=mu, settings=settings)
    lu = scipy.linalg.lu_factor(a, overwrite_a=True, check_finite=False)
    return Squirmer(body_mesh=mesh, radius=float(radius), B1=float(B1), beta=float(beta), mu=float(mu),
                    settings=settings, slip=slip, weights=mesh.barycentric_areas,
                    normals=mesh.vertex_normals, _lu=lu)

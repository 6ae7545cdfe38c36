"""The coupled capsule-squirmer problem: state, velocities, and one time step.

MODEL.md sections 3-7 and DESIGN.md "Data flow". One evaluation of the
velocities at a state (a Runge-Kutta stage):

1. membrane loads: elastic with damage held fixed + bending + repulsion,
   ``f_c = F_i / A_i`` with mixed Voronoi areas ``A_i`` (section 2);
2. velocity that ``f_c`` induces at the squirmer nodes (near-singular aware)
   plus the background flow there;
3. squirmer solve with the prefactorised body-frame matrix: ``f_s, U, Omega``,
   with the repulsion's force and moment and the magnetic torque
   ``T_m = e x B(t)`` as external loads (sections 3, 6);
4. velocity of the capsule nodes: background + capsule (singular) + squirmer
   (near-singular) single layers (section 4), optionally minus the uniform
   normal velocity that changes the enclosed volume (section 7,
   ``numerics.volume_correction``).

The step is the explicit midpoint rule (second-order Runge-Kutta) for the
capsule nodes, the squirmer centre and its rotation (updated by the exact
exponential of the angular velocity, so it stays orthonormal). The damage
``d_e`` is held fixed during a step, and the history ``w_max`` is updated
once per accepted step from the energies at the new state (section 7).

Units: lengths ``a_s``, velocities ``U0``, ``mu = 1``; ``G_s = 1/Ca``.
"""

from __future__ import annotations

import dataclasses
import time
from contextlib import contextmanager

import numpy as np

from . import bending, contact, diagnostics, fields, membrane, quadrature
from .kernels import make_far_field
from .mesh import Mesh, icosphere
from .squirmer import make_squirmer

__all__ = ["State", "StepInfo", "Simulation", "NumericalError", "make_simulation",
           "rotation_from_orientation", "rotation_exponential"]

MU = 1.0
_EIGHT_PI_MU = 8.0 * np.pi * MU

#: Sanity bounds of a membrane state: beyond them the run stops with a
#: NumericalError. A ruptured membrane stretches locally by a few times its
#: area; a hundred times is a blow-up. The flow conserves the volume up to
#: quadrature error (a few percent on coarse meshes).
MAX_AREA_RATIO = 100.0
MAX_VOLUME_CHANGE = 0.5


class NumericalError(RuntimeError):
    """A numerical failure (NaN, a squirmer leaving the capsule, a degenerate element).

    ``str(error)`` is a one-line reason.
    """


@dataclasses.dataclass(frozen=True, eq=False)
class State:
    """Everything that evolves in time (arrays are never modified in place).

    t : float                      simulated time (a_s / U0), ``step * dt``
    step : int                     accepted steps so far
    capsule_nodes : (N, 3) | None  membrane node positions
    w_max : (M,) | None            damage history: largest undamaged energy per reference area
    squirmer_center : (3,) | None  x_g
    squirmer_rotation : (3, 3) | None  body -> lab rotation, e = rotation[:, 0]
    """

    t: float
    step: int
    capsule_nodes: np.ndarray | None
    w_max: np.ndarray | None
    squirmer_center: np.ndarray | None
    squirmer_rotation: np.ndarray | None


@dataclasses.dataclass(frozen=True, eq=False)
class StepInfo:
    """What one velocity evaluation at a state found (for outputs).

    U, Omega : (3,) | None          squirmer velocities
    capsule_velocity : (N, 3) | None
    capsule_load : (N, 3) | None     f_c, force per area on the fluid
    squirmer_velocity : (K, 3) | None  surface velocity U + Omega x r + u_s
    squirmer_density : (K, 3) | None   f_s
    w_nh : (M,) | None               undamaged energy per reference area
    damage : (M,) | None             d_e used in the evaluation
    min_gap : float                  smallest squirmer-node-to-membrane distance
    repulsion_force : float          magnitude of the net repulsion on the squirmer
    multiplier : float               null-space multiplier of the squirmer solve
    """

    U: np.ndarray | None = None
    Omega: np.ndarray | None = None
    capsule_velocity: np.ndarray | None = None
    capsule_load: np.ndarray | None = None
    squirmer_velocity: np.ndarray | None = None
    squirmer_density: np.ndarray | None = None
    w_nh: np.ndarray | None = None
    damage: np.ndarray | None = None
    min_gap: float = float("nan")
    repulsion_force: float = 0.0
    multiplier: float = 0.0


def rotation_from_orientation(e) -> np.ndarray:
    """A body -> lab rotation ``(3, 3)`` whose first column is the unit vector ``e``.

    The second column is the lab axis least aligned with ``e`` made
    orthogonal to it (deterministic), the third completes a right-handed frame;
    ``e = (1, 0, 0)`` gives the identity.
    """
    e = np.asarray(e, dtype=float)
    e = e / np.linalg.norm(e)
    axes = np.eye(3)
    k = int(np.argmin(np.abs(e[1:]))) + 1 if abs(e[0]) >= max(abs(e[1]), abs(e[2])) \
        else int(np.argmin(np.abs(e)))
    b = axes[k] - (axes[k] @ e) * e
    b /= np.linalg.norm(b)
    return np.column_stack([e, b, np.cross(e, b)])


def rotation_exponential(omega_dt) -> np.ndarray:
    """``exp([omega dt]_x)`` by Rodrigues' formula, ``(3, 3)``: rotation by ``|omega dt|`` about it."""
    w = np.asarray(omega_dt, dtype=float)
    angle = float(np.linalg.norm(w))
    if angle < 1e-300:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


@contextmanager
def _timed(timing: dict, key: str):
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timing[key] = timing.get(key, 0.0) + time.perf_counter() - t0


def _field_protocol(config, field_protocol):
    if field_protocol is not None:
        return field_protocol if isinstance(field_protocol, fields.CustomField) \
            else fields.CustomField(field_protocol)
    fp = config.field
    if fp.kind == "static":
        return fields.StaticField(fp.amplitude, tuple(fp.direction), fp.t_on)
    if fp.kind == "rotating":
        return fields.RotatingField(fp.amplitude, fp.omega, fp.t_on)
    return fields.NoField()


def _background_flow(config):
    if config.flow.kind == "shear":
        return fields.ShearFlow(config.flow.shear_rate)
    return fields.NoFlow()


class Simulation:
    """The coupled problem built once from a config (meshes, references, factorised squirmer).

    Use :func:`make_simulation`. ``step(state) -> (state, info)`` is the only
    thing the time loop needs; ``observe`` and ``snapshot`` turn a state into
    outputs. ``timing`` accumulates wall seconds per part of the step.
    """

    def __init__(self, config, *, field_protocol=None):
        self.config = config
        num = config.numerics
        self.settings = quadrature.QuadratureSettings(
            near_field_radius=num.near_field_radius,
            near_singular_radius=num.near_singular_radius,
            singular_points=num.singular_points,
            max_subdivision=num.max_subdivision)
        self.dt = float(config.run.dt)
        self.field = _field_protocol(config, field_protocol)
        self.flow = _background_flow(config)
        self.timing: dict[str, float] = {}
        self._cache = None
        self._mesh_cache = None
        cap, sq = config.capsule, config.squirmer
        self.capsule_enabled = bool(cap.enabled)
        self.squirmer_enabled = bool(sq.enabled)
        if self.capsule_enabled:
            self.reference = icosphere(cap.mesh_level, cap.radius)
            self.membrane_ref = membrane.membrane_reference(self.reference)
            self.plan = quadrature.self_plan(self.reference,
                                             near_field_radius=self.settings.near_field_radius)
            self.shear_modulus = cap.shear_modulus
            self.bending_modulus = cap.bending_modulus
            self.bending_scheme = cap.bending_scheme
            self.law = {"law": cap.law, "skalak_C": cap.skalak_C}
            self.volume0 = self.reference.volume
            self.area0_faces = self.reference.face_areas
            self.reference_edge = self.reference.mean_edge_length
        if self.squirmer_enabled:
            self.squirmer = make_squirmer(sq.mesh_level, sq.radius, B1=sq.B1, beta=sq.beta, mu=MU,
                                          settings=self.settings)
            self.squirmer_edge = self.squirmer.body_mesh.mean_edge_length
        # the far-field sums' backend, chosen once (ConfigError when it cannot run here)
        self.far_field = make_far_field(
            num.backend, precision=num.precision, device=num.device,
            rigid_nodes=self.squirmer.body_mesh.nodes if self.squirmer_enabled else None)

    # ------------------------------------------------------------------ state
    def initial_state(self) -> State:
        """The state at t = 0: undeformed capsule, squirmer at its start pose."""
        cfg = self.config
        nodes = self.reference.nodes.copy() if self.capsule_enabled else None
        w_max = np.zeros(self.reference.n_faces) if self.capsule_enabled else None
        if self.squirmer_enabled:
            centre = np.asarray(cfg.initial_position(), dtype=float)
            rot = rotation_from_orientation(cfg.initial_orientation())
        else:
            centre = rot = None
        return State(0.0, 0, nodes, w_max, centre, rot)

    def capsule_mesh(self, state: State) -> Mesh:
        """The capsule surface at ``state`` (one Mesh per state, so its cached
        geometry serves the checks, the outputs and the next velocity evaluation)."""
        if self._mesh_cache is not None and self._mesh_cache[0] is state:
            return self._mesh_cache[1]
        mesh = self.reference.with_nodes(state.capsule_nodes)
        self._mesh_cache = (state, mesh)
        return mesh

    def damage_of(self, state: State) -> np.ndarray:
        """Element damage ``d_e (M,)`` from the state's history (MODEL.md section 2)."""
        cap = self.config.capsule
        return membrane.damage(state.w_max, threshold=cap.damage_threshold_energy,
                               hardening=cap.damage_hardening_energy)

    def d_max(self, state: State) -> float:
        """Largest element damage of the state (0 without a capsule)."""
        if not self.capsule_enabled:
            return 0.0
        return float(self.damage_of(state).max())

    # -------------------------------------------------------------- velocities
    def rates(self, state: State):
        """Velocities at a state: ``(capsule_velocity, U, Omega, info)``."""
        if self._cache is not None and self._cache[0] is state:
            return self._cache[1]
        out = self._evaluate(state)
        self._cache = (state, out)
        return out

    def _evaluate(self, state: State):
        timing = self.timing
        cfg = self.config
        t = state.t
        mesh = f_c = d = w_nh = None
        rep = None
        if self.capsule_enabled:
            mesh = self.capsule_mesh(state)
            d = self.damage_of(state)
            with _timed(timing, "membrane"):
                forces, w_nh = membrane.membrane_forces(self.membrane_ref, state.capsule_nodes,
                                                        shear_modulus=self.shear_modulus, damage=d,
                                                        **self.law)
                if self.bending_modulus > 0:
                    forces = forces + bending.bending_forces(mesh, bending_modulus=self.bending_modulus,
                                                             scheme=self.bending_scheme)
        if self.squirmer_enabled:
            sq = self.squirmer
            rot, centre = state.squirmer_rotation, state.squirmer_center
            s_nodes = sq.lab_nodes(centre, rot)
            force_ext = np.zeros(3)
            torque_ext = fields.magnetic_torque(rot[:, 0], self.field(t))
            u_ext = self.flow(s_nodes)
            if self.capsule_enabled:
                rp = cfg.repulsion
                with _timed(timing, "repulsion"):
                    rep = contact.repulsion(s_nodes, mesh, alpha1=rp.alpha1, alpha2=rp.alpha2,
                                            cutoff=rp.cutoff, distance=rp.distance)
                    forces = forces + rep.on_capsule
                    force_ext = rep.on_squirmer.sum(axis=0)
                    torque_ext = torque_ext + np.cross(s_nodes - centre, rep.on_squirmer).sum(axis=0)
                f_c = forces / mesh.mixed_areas[:, None]
                u_ext = u_ext + self._layer(mesh, f_c, "mixed", targets=s_nodes,
                                            edge=self.reference_edge,
                                            far=self.far_field.onto_rigid(centre, rot))
            with _timed(timing, "squirmer_solve"):
                sol = sq.solve(rot, u_external=u_ext, force=force_ext, torque=torque_ext)
            U, Omega = sol.U, sol.Omega
        else:
            U = Omega = sol = None
            if self.capsule_enabled:
                f_c = forces / mesh.mixed_areas[:, None]
        u_c = None
        if self.capsule_enabled:
            x = state.capsule_nodes
            u_c = self.flow(x) + self._layer(mesh, f_c, "mixed")
            if self.squirmer_enabled:
                u_c = u_c + self._layer(sq.lab_mesh(centre, rot), sol.density, "barycentric",
                                        targets=x, edge=self.squirmer_edge,
                                        far=self.far_field.from_rigid(centre, rot))
            if cfg.numerics.volume_correction:
                u_c = _remove_volume_change(mesh, u_c)
            if not np.all(np.isfinite(u_c)):
                raise NumericalError(f"non-finite membrane velocity at t = {t:.6g}")
        if self.squirmer_enabled:
            if not (np.all(np.isfinite(U)) and np.all(np.isfinite(Omega))):
                raise NumericalError(f"non-finite squirmer velocity at t = {t:.6g}")
            r_body = sq.body_mesh.nodes @ rot.T
            s_vel = U + np.cross(Omega, r_body) + sq.slip @ rot.T
        info = StepInfo(
            U=U, Omega=Omega, capsule_velocity=u_c, capsule_load=f_c,
            squirmer_velocity=s_vel if self.squirmer_enabled else None,
            squirmer_density=sol.density if sol is not None else None,
            w_nh=w_nh, damage=d,
            min_gap=float(rep.min_gap) if rep is not None else float("nan"),
            repulsion_force=float(np.linalg.norm(rep.on_squirmer.sum(axis=0))) if rep is not None else 0.0,
            multiplier=sol.multiplier if sol is not None else 0.0)
        return u_c, U, Omega, info

    def _layer(self, mesh: Mesh, density: np.ndarray, weights: str, targets=None,
               edge: float | None = None, far=None) -> np.ndarray:
        """Single layer of ``density`` on ``mesh``, at its nodes or at ``targets``, timed by part.

        ``edge`` is the mesh size that scales the near-singular radius: the
        reference mean edge of each body (Lagrangian, like the on-surface lists).
        ``far`` is the far-field sum (default the problem's ``far_field``).
        """
        far = self.far_field if far is None else far
        shares = quadrature.corner_shares(mesh, weights)
        w = quadrature.nodal_weights(mesh, weights)
        with _timed(self.timing, "far_field"):
            u = far(mesh.nodes, density * w[:, None], targets, mu=MU)
        with _timed(self.timing, "corrections"):
            if targets is None:
                corr = quadrature.self_correction(mesh, density, shares, self.plan, self.settings)
            else:
                pairs = quadrature.near_pairs(mesh, targets, self.settings.near_singular_radius * edge)
                corr = quadrature.target_correction(mesh, density, shares, targets, self.settings,
                                                    pairs)
        return u + corr / _EIGHT_PI_MU

    # -------------------------------------------------------------------- step
    def _advance(self, state: State, h: float, u_c, U, Omega, t_new: float, step_new: int) -> State:
        nodes = state.capsule_nodes + h * u_c if self.capsule_enabled else None
        if self.squirmer_enabled:
            centre = state.squirmer_center + h * U
            rot = rotation_exponential(h * Omega) @ state.squirmer_rotation
        else:
            centre = rot = None
        return State(t_new, step_new, nodes, state.w_max, centre, rot)

    def step(self, state: State):
        """One accepted explicit-midpoint step of ``dt``: ``(new_state, info_at_the_old_state)``.

        Raises NumericalError on non-finite values, a squirmer node outside
        the capsule (winding-number test) or an inverted/degenerate element.
        """
        dt = self.dt
        u1, U1, O1, info = self.rates(state)
        self._check_step_size(state, u1)
        half = self._advance(state, 0.5 * dt, u1, U1, O1, state.t + 0.5 * dt, state.step)
        u2, U2, O2, _ = self._evaluate(half)
        self._check_step_size(state, u2)
        new = self._advance(state, dt, u2, U2, O2, (state.step + 1) * dt, state.step + 1)
        if self.capsule_enabled:
            with _timed(self.timing, "membrane"):
                _, w_nh = membrane.membrane_forces(self.membrane_ref, new.capsule_nodes,
                                                   shear_modulus=self.shear_modulus, **self.law)
            new = dataclasses.replace(new, w_max=membrane.update_history(state.w_max, w_nh))
        with _timed(self.timing, "checks"):
            self._check(new)
        return new, info

    def _check_step_size(self, state: State, u_c):
        """Stop a step in which membrane nodes would move a mesh length relative to the capsule.

        Within the explicit stability limit (MODEL.md section 7) a node moves
        a small fraction of an element per step; an unstable step shows as
        velocities growing by a large factor each step, long before the
        membrane's damage or the element areas say anything is wrong (a
        blow-up would otherwise reach ``d = 1`` and pass for a rupture).
        """
        if u_c is None:
            return
        rel = np.sqrt(((u_c - u_c.mean(axis=0)) ** 2).sum(axis=1)).max() * self.dt
        h = self.reference_edge
        if rel > h:
            raise NumericalError(
                f"unstable step at t = {state.t:.6g}: membrane nodes would move {rel / h:.3g} mesh "
                "lengths in one step, a numerical instability (reduce run.dt)")

    def _check(self, state: State):
        t = state.t
        if self.capsule_enabled:
            x = state.capsule_nodes
            if not np.all(np.isfinite(x)):
                raise NumericalError(f"non-finite membrane position at t = {t:.6g}")
            mesh = self.capsule_mesh(state)
            ratio = mesh.face_areas / self.area0_faces
            if ratio.min() < 1e-6:
                raise NumericalError(f"degenerate membrane element (area ratio {ratio.min():.2e}) "
                                     f"at t = {t:.6g}")
            if ratio.max() > MAX_AREA_RATIO:
                raise NumericalError(f"membrane element stretched to {ratio.max():.3g} times its area "
                                     f"at t = {t:.6g}: a numerical instability (reduce run.dt)")
            change = mesh.volume / self.volume0 - 1.0
            if abs(change) > MAX_VOLUME_CHANGE:
                raise NumericalError(f"enclosed volume changed by {100 * change:+.0f} % at t = {t:.6g}: "
                                     "a numerical instability (reduce run.dt)")
            if self.squirmer_enabled:
                self._check_inside(state, mesh)
        if self.squirmer_enabled and not (np.all(np.isfinite(state.squirmer_center))
                                          and np.all(np.isfinite(state.squirmer_rotation))):
            raise NumericalError(f"non-finite squirmer position at t = {t:.6g}")

    def _check_inside(self, state: State, mesh: Mesh):
        """Winding-number test of the squirmer centre and of the nodes near the membrane.

        Checked every step, a node that crosses the membrane is still within a
        step's displacement of it (velocities are O(U0) = O(1)), so only the
        nodes within ``probe = max(0.05, 20 dt)`` (at most the repulsion's
        cut-off) need the (costly, exact) winding number.
        """
        sq = self.squirmer
        nodes = sq.lab_nodes(state.squirmer_center, state.squirmer_rotation)
        probe_radius = min(self.config.repulsion.cutoff, max(0.05, 20.0 * self.dt))
        dist, *_ = contact.nearest_points_on_surface(nodes, mesh, max_distance=probe_radius)
        probe = np.vstack([state.squirmer_center[None, :], nodes[np.isfinite(dist)]])
        if not np.all(contact.inside(probe, mesh)):
            raise NumericalError(f"the squirmer left the capsule at t = {state.t:.6g} "
                                 "(a squirmer node crossed the membrane)")

    # ----------------------------------------------------------------- outputs
    def observe(self, state: State, info: StepInfo | None = None) -> dict:
        """One time-series row at ``state`` (MODEL.md sections 7, 10); NaN for a disabled body.

        Velocities are those at ``state`` itself (evaluated once and reused by
        the next step).
        """
        _, U, Omega, info = self.rates(state)
        nan3 = [float("nan")] * 3
        row = {"t": state.t}
        if self.squirmer_enabled:
            x, e = state.squirmer_center, state.squirmer_rotation[:, 0]
            row.update(x=x[0], y=x[1], z=x[2], ex=e[0], ey=e[1], ez=e[2],
                       Ux=U[0], Uy=U[1], Uz=U[2], Ox=Omega[0], Oy=Omega[1], Oz=Omega[2])
        else:
            row.update(dict(zip(["x", "y", "z", "ex", "ey", "ez", "Ux", "Uy", "Uz", "Ox", "Oy", "Oz"],
                                nan3 * 4)))
        if self.capsule_enabled:
            mesh = self.capsule_mesh(state)
            d12, incl = diagnostics.taylor_deformation(mesh)
            c = mesh.centroid
            vol = mesh.volume
            row.update(d_max=float(info.damage.max()), w_max=float(state.w_max.max()),
                       min_gap=info.min_gap, volume=vol, area=mesh.area, D12=d12,
                       cx=c[0], cy=c[1], cz=c[2], inclination_deg=incl,
                       volume_change=vol / self.volume0 - 1.0,
                       damaged_fraction=float(np.mean(info.damage > 0)))
        else:
            row.update(d_max=0.0, w_max=float("nan"), min_gap=float("nan"), volume=float("nan"),
                       area=float("nan"), D12=float("nan"), cx=float("nan"), cy=float("nan"),
                       cz=float("nan"), inclination_deg=float("nan"), volume_change=float("nan"),
                       damaged_fraction=float("nan"))
        row.update(repulsion_force=info.repulsion_force, multiplier=info.multiplier)
        return {k: float(v) for k, v in row.items()}

    def snapshot(self, state: State, info: StepInfo | None = None) -> dict:
        """Surface fields at ``state`` for ParaView (see the run directory docs)."""
        _, _, _, info = self.rates(state)
        snap = {}
        if self.capsule_enabled:
            snap["capsule"] = {
                "points": state.capsule_nodes.copy(), "cells": self.reference.faces,
                "cell_data": {"damage": info.damage, "strain_energy": info.w_nh,
                              "w_max": state.w_max},
                "point_data": {"velocity": info.capsule_velocity, "load": info.capsule_load},
            }
        if self.squirmer_enabled:
            sq = self.squirmer
            snap["squirmer"] = {
                "points": sq.lab_nodes(state.squirmer_center, state.squirmer_rotation),
                "cells": sq.body_mesh.faces,
                "point_data": {"velocity": info.squirmer_velocity, "traction": info.squirmer_density},
            }
        return snap


def _remove_volume_change(mesh: Mesh, u: np.ndarray) -> np.ndarray:
    """Subtract the uniform normal velocity that changes the enclosed volume (MODEL.md 7).

    ``dV/dt = sum_i u_i . n_i A_i``; returns ``u - (dV/dt / area) n``.
    """
    n = mesh.vertex_normals
    a = mesh.mixed_areas
    rate = float(np.einsum("nd,nd,n->", u, n, a))
    return u - (rate / a.sum()) * n


def make_simulation(config, *, field_protocol=None) -> Simulation:
    """Build the coupled problem for a :class:`capswim.config.Config`.

    ``field_protocol`` (optional) is a Python function ``t -> B (3,)``, the
    field vector in torque units (``T_m = e x B``), replacing ``[field]``.
    """
    return Simulation(config, field_protocol=field_protocol)

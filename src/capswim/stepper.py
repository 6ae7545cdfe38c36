"""The coupled capsule-squirmer problem: state, velocities, and one time step.

A pure stepper: :func:`make_problem` builds a frozen :class:`Problem` once
(reference meshes, near-field plans, the factorised squirmer, field, flow,
numerical settings; the capsule and the squirmer are optional components),
:func:`rates` evaluates the velocities at a :class:`State` into a frozen
:class:`Evaluation` (the rates of the state's coordinates, and the loads,
energies, damage, gap and wall time their evaluation found), and :func:`step`
returns the new state with its own evaluation, which serves its output row and
the next step (no cache anywhere).

docs/model.md sections 3-7 and docs/design.md "One step, from state to state". One evaluation of the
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

The integrators (:mod:`capswim.integrators`) see a problem only through
the :class:`capswim.integrators.Steppable` protocol, which :class:`Problem`
implements with this module's public functions: :func:`evaluate` (the rates
of a stage), :func:`with_history` (a stage's damage history),
:func:`check_step_size` and :func:`check_state` (the safety checks of a
step and of a candidate state). :func:`step` itself is written against that
protocol, so the midpoint rule steps any problem that implements it.

Units: lengths ``a_s``, velocities ``U0``, ``mu = 1``; ``G_s = 1/Ca``.

One module: the problem, one evaluation of its right-hand side and the
midpoint step are docs/model.md section 7.1 read in order, and the safety
checks belong to the step; the integrators and the loop are apart
(:mod:`capswim.steppable`, :mod:`capswim.session`). The problem's
construction stays beside its evaluation because :class:`Problem`'s methods
are the :class:`~capswim.steppable.Steppable` protocol, each one line that
calls this module's function: split, the class and its functions would be
two files that import each other.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np

from . import bending, closest, contact, diagnostics, fields, membrane, quadrature
from .kernels import make_far_field
from .mesh import Mesh, icosphere, volume_gradient
from .outputs import observe, snapshot
from .squirmer import Squirmer, make_squirmer
from .timing import Clock

__all__ = ["State", "Evaluation", "Problem", "Capsule", "NumericalError", "make_problem", "rates",
           "step", "initial_state", "observe", "snapshot", "d_max", "evaluate", "with_history",
           "check_step_size", "check_state", "crossing_reach", "rotation_from_orientation",
           "rotation_exponential"]

MU = 1.0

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
    w_max : (M,) | (N,) | None     damage history: largest undamaged energy per reference area
                                   (per node with capsule.damage_at = "nodes")
    squirmer_center : (3,) | None  x_g
    squirmer_rotation : (3, 3) | None  body -> lab rotation, e = rotation[:, 0]
    """

    t: float
    step: int
    capsule_nodes: np.ndarray | None
    w_max: np.ndarray | None
    squirmer_center: np.ndarray | None
    squirmer_rotation: np.ndarray | None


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


# ---------------------------------------------------------------------------
# the problem, built once
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Capsule:
    """The capsule component of a :class:`Problem` (built once from ``[capsule]``).

    reference : Mesh                  stress-free sphere, radius ``a_c``
    membrane : MembraneReference      reference edge matrices and areas of the elements
    plan : SelfPlan                   on-surface neighbour lists (Lagrangian, from ``reference``)
    shear_modulus, bending_modulus    ``G_s = 1/Ca`` and ``E_b`` (docs/model.md section 2)
    law, skalak_C                     the membrane law and the Skalak area parameter
    bending_scheme                    the discretisation of the bending force
    damage_threshold, damage_hardening  ``Y_D``, ``Y_C`` (energies per area)
    damage_at                         where the damage law is evaluated: "elements" (the
                                      history ``w_max`` is ``(M,)``) or "nodes" (``(N,)``,
                                      from the area-weighted energy of each node's
                                      elements; an element's damage the mean of its corners')
    """

    reference: Mesh
    membrane: membrane.MembraneReference
    plan: quadrature.SelfPlan
    shear_modulus: float
    bending_modulus: float
    law: str
    skalak_C: float
    bending_scheme: str
    damage_threshold: float
    damage_hardening: float
    damage_at: str = "elements"

    @property
    def volume0(self) -> float:
        """Enclosed volume of the reference mesh."""
        return self.reference.volume

    @property
    def edge(self) -> float:
        """Reference mean edge: the mesh size of the checks and the near-singular radius."""
        return self.reference.mean_edge_length

    @property
    def history_size(self) -> int:
        """Length of the history ``w_max``: one per element, or one per node."""
        return self.reference.n_nodes if self.damage_at == "nodes" else self.reference.n_faces

    def history(self, w_nh: np.ndarray) -> np.ndarray:
        """The energy the history follows, from the element energies ``w_nh (M,)``: the
        elements' own, or each node's area-weighted mean (docs/model.md section 2.3)."""
        return membrane.nodal_energy(self.membrane, w_nh) if self.damage_at == "nodes" else w_nh

    def local_damage(self, w_max: np.ndarray) -> np.ndarray:
        """The damage law on the history: ``(M,)`` per element or ``(N,)`` per node."""
        return membrane.damage(w_max, threshold=self.damage_threshold,
                               hardening=self.damage_hardening)

    def damage(self, w_max: np.ndarray) -> np.ndarray:
        """Element damage ``d_e (M,)`` from the history ``w_max`` (docs/model.md section 2):
        the law per element, or the mean of the element's corners' damage."""
        d = self.local_damage(w_max)
        return self.per_element(d) if self.damage_at == "nodes" else d

    def per_element(self, nodal: np.ndarray) -> np.ndarray:
        """The mean of each element's corner values ``(N,) -> (M,)``."""
        return membrane.element_mean(self.membrane, nodal)


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """The coupled problem built once from a config; the time loop's only handle.

    Components are present or ``None``: ``capsule`` (:class:`Capsule`),
    ``squirmer`` (:class:`capswim.squirmer.Squirmer`, the factorised
    body-frame system), ``contact`` (:class:`capswim.contact.Contact`, the
    repulsion; with both bodies); ``start_position`` and
    ``start_orientation`` ``(3,)`` the squirmer's pose at t = 0 (None
    without a squirmer). ``field`` is ``t -> B (3,)``, ``flow`` is
    ``x (K, 3) -> u (K, 3)``; ``settings`` the quadrature, ``dt`` the default
    step (``run.dt``); ``precision`` that of the far-field sums (``numerics.precision``).
    The problem keeps no configuration: what it needs of one is built into
    these components once, by :func:`make_problem`.
    The methods delegate to the module's pure functions; ``squirmer_radius``,
    ``stage_rates``, ``checked_rates``, ``check_step`` and ``with_history``
    are the :class:`capswim.integrators.Steppable` protocol.
    """

    capsule: Capsule | None
    squirmer: Squirmer | None
    contact: contact.Contact | None
    start_position: np.ndarray | None
    start_orientation: np.ndarray | None
    field: Callable
    flow: Callable
    settings: quadrature.QuadratureSettings
    dt: float
    volume_correction: bool
    precision: str = "float64"
    far_field: Any = None

    def initial_state(self) -> State:
        return initial_state(self)

    def rates(self, state: State) -> "Evaluation":
        return rates(self, state)

    def step(self, state: State, rates: "Evaluation", *, dt: float | None = None):
        return step(self, state, rates, dt=dt)

    # -- the Steppable protocol of the integrators (capswim.integrators) --------
    @property
    def squirmer_radius(self) -> float:
        """``a_s`` (0 without a squirmer): the lever of the orientation's error."""
        return self.squirmer.radius if self.squirmer is not None else 0.0

    def stage_rates(self, state: State, clock: Clock) -> "Evaluation":
        return evaluate(self, state, clock)

    def checked_rates(self, state: State, dt: float, clock: Clock,
                      previous: State | None = None) -> "Evaluation":
        with clock.part("checks"):
            mesh = check_state(self, state, dt, previous)
        return evaluate(self, state, clock, mesh)

    def check_step(self, state: State, rates: "Evaluation", dt: float) -> None:
        check_step_size(self, state, rates.capsule_velocity, dt)

    def with_history(self, state: State, w_max: np.ndarray | None, clock: Clock) -> State:
        return with_history(self, state, w_max, clock)

    def observe(self, state: State, rates: "Evaluation") -> dict[str, float]:
        return observe(self, state, rates)

    def snapshot(self, state: State, rates: "Evaluation") -> dict:
        return snapshot(self, state, rates)

    def d_max(self, state: State) -> float:
        return d_max(self, state)


def make_problem(config, *, field_protocol=None) -> Problem:
    """Build the coupled problem for a :class:`capswim.config.Config`.

    ``field_protocol`` (optional) is a Python function ``t -> B (3,)``, the
    field vector in torque units (``T_m = e x B``), replacing ``[field]``.
    """
    num = config.numerics
    settings = quadrature.QuadratureSettings(
        near_field_radius=num.near_field_radius, near_singular_radius=num.near_singular_radius,
        near_singular_blend=num.near_singular_blend, singular_points=num.singular_points,
        max_subdivision=num.max_subdivision, off_surface=num.off_surface)
    cap, sq = config.capsule, config.squirmer
    capsule = squirmer = None
    if cap.enabled:
        reference = icosphere(cap.mesh_level, cap.radius)
        capsule = Capsule(
            reference=reference, membrane=membrane.membrane_reference(reference),
            plan=quadrature.self_plan(reference, near_field_radius=settings.near_field_radius),
            shear_modulus=cap.shear_modulus, bending_modulus=cap.bending_modulus,
            law=cap.law, skalak_C=cap.skalak_C, bending_scheme=cap.bending_scheme,
            damage_threshold=cap.damage_threshold_energy,
            damage_hardening=cap.damage_hardening_energy, damage_at=cap.damage_at)
    if sq.enabled:
        squirmer = make_squirmer(sq.mesh_level, sq.radius, B1=sq.B1, beta=sq.beta, mu=MU,
                                 settings=settings)
    # the far-field sums' backend, chosen once (ConfigError when it cannot run here)
    far_field = make_far_field(num.backend, precision=num.precision, device=num.device,
                               rigid_nodes=squirmer.body_mesh.nodes if squirmer is not None else None)
    rp = config.repulsion
    pair = (contact.Contact(alpha1=rp.strength(cap.Ca), alpha2=rp.alpha2, cutoff=rp.cutoff,
                            distance=rp.distance, pairs=rp.pairs,
                            sphere_load=rp.sphere_load)
            if capsule is not None and squirmer is not None else None)
    return Problem(capsule=capsule, squirmer=squirmer, contact=pair,
                   start_position=(np.asarray(config.initial_position(), dtype=float)
                                   if squirmer is not None else None),
                   start_orientation=(np.asarray(config.initial_orientation(), dtype=float)
                                      if squirmer is not None else None),
                   field=_field_protocol(config, field_protocol), flow=_background_flow(config),
                   settings=settings, dt=float(config.run.dt),
                   volume_correction=bool(num.volume_correction), precision=num.precision,
                   far_field=far_field)


def initial_state(problem: Problem) -> State:
    """The state at t = 0: undeformed capsule, squirmer at its start pose."""
    cap = problem.capsule
    nodes = cap.reference.nodes.copy() if cap is not None else None
    w_max = np.zeros(cap.history_size) if cap is not None else None
    if problem.squirmer is not None:
        centre = problem.start_position.copy()
        rot = rotation_from_orientation(problem.start_orientation)
    else:
        centre = rot = None
    return State(0.0, 0, nodes, w_max, centre, rot)


def d_max(problem: Problem, state: State) -> float:
    """Largest damage of the state, per element or per node as the law is evaluated
    (``capsule.damage_at``; 0 without a capsule)."""
    if problem.capsule is None:
        return 0.0
    return diagnostics.max_damage(problem.capsule.local_damage(state.w_max))


# ---------------------------------------------------------------------------
# velocities at a state
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Evaluation:
    """One evaluation of the right-hand side at a state: the rates and what computing them found.

    The rates (what an integrator reads, :class:`capswim.steppable.StageRates`)
    are ``capsule_velocity``, ``U`` and ``Omega``; the loads ``capsule_load``,
    ``squirmer_density``, ``repulsion_force``, ``multiplier``; the membrane's
    ``w_nh``, ``damage`` and surface ``capsule_mesh``; the contact's
    ``min_gap``; and ``timing``, the wall time the evaluation took.

    capsule_velocity : (N, 3) | None   dx/dt of the membrane nodes
    U, Omega : (3,) | None             squirmer translational and angular velocity
    capsule_load : (N, 3) | None       f_c, force per area on the fluid
    w_nh : (M,) | None                 undamaged energy per reference area
    damage : (M,) | None               d_e used in the evaluation
    min_gap : float                    smallest squirmer-node-to-membrane distance
    repulsion_force : float            magnitude of the net repulsion on the squirmer
    multiplier : float                 null-space multiplier of the squirmer solve
    squirmer_velocity : (K, 3) | None  surface velocity U + Omega x r + u_s
    squirmer_density : (K, 3) | None   f_s
    capsule_mesh : Mesh | None         the state's capsule surface (its cached
                                       geometry serves the checks and the outputs)
    timing : Mapping[str, float]       wall seconds per part of the evaluation
                                       (for :func:`step`, of the whole step)
    """

    capsule_velocity: np.ndarray | None = None
    U: np.ndarray | None = None
    Omega: np.ndarray | None = None
    capsule_load: np.ndarray | None = None
    w_nh: np.ndarray | None = None
    damage: np.ndarray | None = None
    min_gap: float = float("nan")
    repulsion_force: float = 0.0
    multiplier: float = 0.0
    squirmer_velocity: np.ndarray | None = None
    squirmer_density: np.ndarray | None = None
    capsule_mesh: Mesh | None = None
    timing: Mapping[str, float] = dataclasses.field(default_factory=dict)


def rates(problem: Problem, state: State) -> Evaluation:
    """Velocities at ``state`` (one Runge-Kutta stage, module docstring), timed by part."""
    return evaluate(problem, state, Clock())


def evaluate(problem: Problem, state: State, clock: Clock, mesh: Mesh | None = None) -> Evaluation:
    """Velocities at ``state`` (one Runge-Kutta stage, module docstring), timed into ``clock``.

    ``mesh`` (optional) is the state's capsule surface when the caller has
    built it already (:func:`check_state` returns it), so that its cached
    geometry is computed once. Raises NumericalError on non-finite values.
    """
    cap, sq = problem.capsule, problem.squirmer
    t = state.t
    f_c = d = w_nh = rep = sol = None
    if cap is not None:
        mesh = cap.reference.with_nodes(state.capsule_nodes) if mesh is None else mesh
        d = cap.damage(state.w_max)
        with clock.part("membrane"):
            forces, w_nh = membrane.membrane_forces(cap.membrane, state.capsule_nodes,
                                                    shear_modulus=cap.shear_modulus, damage=d,
                                                    law=cap.law, skalak_C=cap.skalak_C)
            parts = {"elastic": forces}          # what a non-finite load is blamed on
            if cap.bending_modulus > 0:
                parts["bending"] = bending.bending_forces(mesh, bending_modulus=cap.bending_modulus,
                                                          scheme=cap.bending_scheme)
                forces = forces + parts["bending"]
    if sq is not None:
        rot, centre = state.squirmer_rotation, state.squirmer_center
        s_nodes = sq.lab_nodes(centre, rot)
        force_ext = np.zeros(3)
        torque_ext = fields.magnetic_torque(rot[:, 0], problem.field(t))
        u_ext = problem.flow(s_nodes)
        if cap is not None:
            with clock.part("repulsion"):
                pair = problem.contact
                try:
                    rep = pair.repulsion(s_nodes, mesh, centre, sq.radius)
                except ValueError as exc:   # a node on the membrane: a state, not an input
                    raise NumericalError(f"{exc} at t = {t:.6g} (repulsion.alpha1 = "
                                         f"{pair.alpha1!r})") from None
                forces = forces + rep.on_capsule
                parts["repulsion"] = rep.on_capsule
                force_ext, rep_torque = rep.squirmer_load(s_nodes, centre)
                torque_ext = torque_ext + rep_torque
            f_c = _load_density(forces, mesh, t, parts, problem)
            u_ext = u_ext + quadrature.single_layer(
                mesh, f_c, s_nodes, mu=MU, weights="mixed", settings=problem.settings,
                reference=cap.reference, clock=clock, precision=problem.precision,
                far_field=_far(problem, "onto_rigid", centre, rot))
        with clock.part("squirmer_solve"):
            sol = sq.solve(rot, u_external=u_ext, force=force_ext, torque=torque_ext)
    elif cap is not None:
        f_c = _load_density(forces, mesh, t, parts, problem)
    u_c = None
    if cap is not None:
        x = state.capsule_nodes
        u_c = problem.flow(x) + quadrature.single_layer(
            mesh, f_c, mu=MU, weights="mixed", plan=cap.plan, settings=problem.settings,
            reference=cap.reference, clock=clock, precision=problem.precision,
            far_field=problem.far_field)
        if sq is not None:
            u_c = u_c + quadrature.single_layer(
                sq.lab_mesh(centre, rot), sol.density, x, mu=MU, weights="barycentric",
                settings=problem.settings, reference=sq.body_mesh, clock=clock,
                precision=problem.precision, far_field=_far(problem, "from_rigid", centre, rot))
        if problem.volume_correction:
            u_c = _remove_volume_change(mesh, u_c)
        if not np.all(np.isfinite(u_c)):
            raise NumericalError(f"non-finite membrane velocity at t = {t:.6g}")
    s_vel = None
    if sq is not None:
        if not (np.all(np.isfinite(sol.U)) and np.all(np.isfinite(sol.Omega))):
            raise NumericalError(f"non-finite squirmer velocity at t = {t:.6g}")
        r_body = sq.body_mesh.nodes @ rot.T
        s_vel = sol.U + np.cross(sol.Omega, r_body) + sq.slip @ rot.T
    return Evaluation(
        capsule_velocity=u_c, U=sol.U if sol is not None else None,
        Omega=sol.Omega if sol is not None else None, capsule_load=f_c, w_nh=w_nh, damage=d,
        min_gap=float(rep.min_gap) if rep is not None else float("nan"),
        repulsion_force=float(np.linalg.norm(force_ext)) if rep is not None else 0.0,
        multiplier=sol.multiplier if sol is not None else 0.0,
        squirmer_velocity=s_vel, squirmer_density=sol.density if sol is not None else None,
        capsule_mesh=mesh, timing=clock.totals())


def _far(problem: Problem, which: str, centre, rot):
    """The far-field sum with the squirmer at its pose as sources or targets
    (``which``: ``"from_rigid"`` / ``"onto_rigid"``), or None for the default."""
    ff = problem.far_field
    return None if ff is None else getattr(ff, which)(centre, rot)


def _load_density(forces: np.ndarray, mesh: Mesh, t: float, parts=None,
                  problem: Problem | None = None) -> np.ndarray:
    """``f_c = F_i / A_i`` with the mixed Voronoi areas (docs/model.md section 2); a
    NumericalError naming the part of ``parts`` (name -> nodal forces) that is not finite."""
    f_c = forces / mesh.mixed_areas[:, None]
    if not np.all(np.isfinite(f_c)):
        raise NumericalError(f"non-finite membrane load at t = {t:.6g}: "
                             + _load_cause(parts or {}, problem))
    return f_c


def _load_cause(parts, problem: Problem | None) -> str:
    """Which part of the membrane load is not finite, with the parameters it depends on
    (named by their configuration keys, as the user set them)."""
    bad = [name for name, f in parts.items() if not np.all(np.isfinite(f))]
    if problem is None or problem.capsule is None or not bad:
        return "a degenerate element (a zero area)"
    c, pair = problem.capsule, problem.contact
    why = {"elastic": f"the elastic forces (an element degenerate or inverted; "
                      f"capsule.Ca = {1.0 / c.shear_modulus:.6g}, capsule.law = {c.law!r})",
           "bending": f"the bending forces (E_b = {c.bending_modulus!r} mu U0 a_s^2, "
                      f"capsule.bending_scheme = {c.bending_scheme!r}"
                      + (", which cannot fit a kinked membrane" if c.bending_scheme == "fit"
                         else "") + ")",
           "repulsion": (f"the repulsion (repulsion.alpha1 = {pair.alpha1!r}, repulsion.alpha2 = "
                         f"{pair.alpha2!r}: a squirmer node on or too near the membrane)"
                         if pair is not None else "the repulsion")}
    return "; ".join(why[name] for name in bad)


def _remove_volume_change(mesh: Mesh, u: np.ndarray) -> np.ndarray:
    """Remove the part of ``u (N, 3)`` that changes the discrete volume (docs/model.md section 7.5).

    With ``g_i = dV/dx_i`` the exact gradient of the enclosed volume of the
    mesh (:func:`capswim.mesh.volume_gradient`) and ``A_i`` the barycentric
    nodal areas, ``dV/dt = sum_i g_i . u_i`` and the corrected velocity
    ``u_i - lam g_i / A_i``, ``lam = (sum_i g_i . u_i) / (sum_i |g_i|^2 / A_i)``,
    has ``dV/dt = 0`` to rounding; ``g_i / A_i`` is the area-averaged unit
    normal, so the correction is a nearly uniform normal velocity (the
    smallest one in the area-weighted norm).
    """
    g = volume_gradient(mesh.nodes, mesh.faces)
    a = mesh.barycentric_areas
    lam = float(np.einsum("nd,nd->", g, u)) / float(np.einsum("nd,nd,n->", g, g, 1.0 / a))
    return u - lam * g / a[:, None]


# ---------------------------------------------------------------------------
# the step
# ---------------------------------------------------------------------------

def _advance(state: State, h: float, r: Evaluation, t_new: float, step_new: int) -> State:
    nodes = state.capsule_nodes + h * r.capsule_velocity if state.capsule_nodes is not None else None
    if state.squirmer_center is not None:
        centre = state.squirmer_center + h * r.U
        rot = rotation_exponential(h * r.Omega) @ state.squirmer_rotation
    else:
        centre = rot = None
    return State(t_new, step_new, nodes, state.w_max, centre, rot)


def step(problem, state: State, rates, *, dt: float | None = None):
    """One explicit-midpoint step: ``(new_state, rates_at_new_state)``.

    ``problem`` is any :class:`capswim.integrators.Steppable` (a
    :class:`Problem`, or a test double); ``rates`` are those at ``state``
    (from :func:`rates` or the previous step); ``dt`` defaults to ``run.dt``
    (then ``t = step * dt`` exactly, else ``t + dt``). The damage is held
    fixed during the step and the history updated from the energies at the
    new state, whose rates (with that damage) are returned, timed for the
    whole step (docs/model.md section 7).

    Raises NumericalError on non-finite values, an unstable step, a
    squirmer node outside the capsule or a capsule node inside the squirmer
    (winding numbers), or an inverted/degenerate element.
    """
    h = problem.dt if dt is None else float(dt)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    clock = Clock()
    problem.check_step(state, rates, h)
    half = _advance(state, 0.5 * h, rates, state.t + 0.5 * h, state.step)
    mid = problem.stage_rates(half, clock)
    problem.check_step(state, mid, h)
    t_new = (state.step + 1) * problem.dt if dt is None else state.t + h
    new = problem.with_history(_advance(state, h, mid, t_new, state.step + 1), state.w_max, clock)
    return new, problem.checked_rates(new, h, clock, state)


def with_history(problem: Problem, state: State, w_max: np.ndarray | None, clock: Clock) -> State:
    """``state`` with the history ``max(w_max, w_NH(its nodes))`` (no capsule: unchanged).

    w_max : (M,) or (N,) energy per reference area, the history before the step
    (docs/model.md section 2: it never decreases). Raises NumericalError on
    non-finite positions or energies.
    """
    cap = problem.capsule
    if cap is None:
        return state
    if not np.all(np.isfinite(state.capsule_nodes)):
        raise NumericalError(f"non-finite membrane position at t = {state.t:.6g}")
    with clock.part("membrane"):
        _, w_nh = membrane.membrane_forces(cap.membrane, state.capsule_nodes,
                                           shear_modulus=cap.shear_modulus, law=cap.law,
                                           skalak_C=cap.skalak_C)
    if not np.all(np.isfinite(w_nh)):
        raise NumericalError(f"non-finite membrane energy at t = {state.t:.6g}")
    return dataclasses.replace(state, w_max=membrane.update_history(w_max, cap.history(w_nh)))


def check_step_size(problem: Problem, state: State, u_c, dt: float) -> None:
    """Stop a step in which membrane nodes would move a mesh length relative to the capsule.

    Within the explicit stability limit (docs/model.md section 7) a node moves
    a small fraction of an element per step; an unstable step shows as
    velocities growing by a large factor each step, long before the
    membrane's damage or the element areas say anything is wrong (a
    blow-up would otherwise reach ``d = 1`` and pass for a rupture).
    """
    if u_c is None:
        return
    rel = np.sqrt(((u_c - u_c.mean(axis=0)) ** 2).sum(axis=1)).max() * dt
    h = problem.capsule.edge
    if rel > h:
        raise NumericalError(
            f"unstable step at t = {state.t:.6g}: membrane nodes would move {rel / h:.3g} mesh "
            "lengths in one step, a numerical instability (reduce run.dt)")


def check_state(problem: Problem, state: State, dt: float,
                previous: State | None = None) -> Mesh | None:
    """Sanity of a candidate new state reached by a step of ``dt`` from ``previous``; returns
    its capsule mesh (None without a capsule). Raises NumericalError on non-finite positions,
    a degenerate or over-stretched element, a volume change past ``MAX_VOLUME_CHANGE``, or
    bodies that crossed each other (:func:`_check_apart`). ``previous`` (a state that passed
    these checks) bounds which squirmer nodes can have crossed the membrane; without it every
    node is tested. ``dt`` is not needed for that bound and is kept for callers."""
    t = state.t
    cap, sq = problem.capsule, problem.squirmer
    if sq is not None and not (np.all(np.isfinite(state.squirmer_center))
                               and np.all(np.isfinite(state.squirmer_rotation))):
        raise NumericalError(f"non-finite squirmer position at t = {t:.6g}")
    if cap is None:
        return None
    if not np.all(np.isfinite(state.capsule_nodes)):
        raise NumericalError(f"non-finite membrane position at t = {t:.6g}")
    mesh = cap.reference.with_nodes(state.capsule_nodes)
    ratio = mesh.face_areas / cap.reference.face_areas
    if ratio.min() < 1e-6:
        raise NumericalError(f"degenerate membrane element (area ratio {ratio.min():.2e}) "
                             f"at t = {t:.6g}")
    if ratio.max() > MAX_AREA_RATIO:
        raise NumericalError(f"membrane element stretched to {ratio.max():.3g} times its area "
                             f"at t = {t:.6g}: a numerical instability (reduce run.dt)")
    change = diagnostics.volume_drift(mesh, cap.volume0)
    if abs(change) > MAX_VOLUME_CHANGE:
        raise NumericalError(f"enclosed volume changed by {100 * change:+.0f} % at t = {t:.6g}: "
                             "a numerical instability (reduce run.dt)")
    if sq is not None:
        _check_apart(problem, state, mesh, previous)
    return mesh


def crossing_reach(problem: Problem, state: State, previous: State) -> float:
    """How far from the new membrane a squirmer node that crossed it in the step can lie.

    Move both bodies linearly from ``previous`` to ``state``: a node that
    was inside and ends outside lies on the moving membrane at some
    fraction ``s`` of the step, and from there both it and the membrane
    move at most ``(1 - s)`` of their largest displacements. So its distance
    to the new membrane is at most ``max |x_1 - x_0|`` (squirmer nodes) plus
    ``max |y_1 - y_0|`` (capsule nodes), in ``a_s`` (docs/model.md section 7.6).
    """
    sq = problem.squirmer
    before = sq.lab_nodes(previous.squirmer_center, previous.squirmer_rotation)
    after = sq.lab_nodes(state.squirmer_center, state.squirmer_rotation)
    node_step = np.sqrt(((after - before) ** 2).sum(axis=1)).max()
    membrane_step = np.sqrt(((state.capsule_nodes - previous.capsule_nodes) ** 2).sum(axis=1)).max()
    return float(node_step + membrane_step)


def _check_apart(problem: Problem, state: State, mesh: Mesh, previous: State | None) -> None:
    """The squirmer inside the capsule and the membrane outside the squirmer (winding numbers).

    Checked every step, a squirmer node that crossed the membrane in the
    step lies within :func:`crossing_reach` of it, so only those nodes (and
    the centre) need the costly, exact winding number; without ``previous``
    all of them get it. Capsule nodes can enter the squirmer only within its
    circumscribed sphere (its mesh is inscribed in it): those are tested.
    """
    sq = problem.squirmer
    centre, rot = state.squirmer_center, state.squirmer_rotation
    nodes = sq.lab_nodes(centre, rot)
    if previous is not None:
        # the rounding margin covers a node that ends exactly on the bound
        reach = crossing_reach(problem, state, previous) * (1.0 + 1e-9) + 1e-12
        dist, *_ = closest.nearest_points_on_surface(nodes, mesh, max_distance=reach)
        nodes = nodes[np.isfinite(dist)]
    probe = np.vstack([centre[None, :], nodes])
    if not np.all(closest.inside(probe, mesh)):
        raise NumericalError(f"the squirmer left the capsule at t = {state.t:.6g} "
                             "(a squirmer node crossed the membrane)")
    x = state.capsule_nodes
    reach = np.sqrt(((sq.body_mesh.nodes) ** 2).sum(axis=1)).max()
    close = ((x - centre) ** 2).sum(axis=1) <= reach * reach
    if np.any(close) and np.any(closest.inside(x[close], sq.lab_mesh(centre, rot))):
        raise NumericalError(f"the membrane entered the squirmer at t = {state.t:.6g} "
                             "(a capsule node crossed the squirmer's surface)")

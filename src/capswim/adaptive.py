"""Adaptive time stepping: an embedded Runge-Kutta pair with error control.

``run.integrator = "adaptive"`` (docs/model.md section 7). One *trial*
(:func:`trial`) advances the state by ``h`` with an embedded pair and
returns the candidate state, its rates and the scaled error estimate; the
driver (:func:`advance`) accepts it when the error is at most 1, else redoes
the step shorter, and proposes the next step with a PI controller.

The state is advanced in flat coordinates relative to the step's start,
``y = (capsule nodes, squirmer centre, phi)`` with the rotation
``R = exp([phi]_x) R_0``; ``phi' = dexp^{-1}_phi(Omega)
= Omega - phi x Omega / 2 + phi x (phi x Omega) / 12`` (Munthe-Kaas), so any
Runge-Kutta tableau applies and ``R`` stays a rotation. Each stage sees
the damage of its own geometry, ``d(max(w_max_n, w_NH(Y_i)))``, without
committing it: the history ``w_max`` of the run is updated only at the
accepted state, ``w_max_n+1 = max(w_max_n, w_NH(y_n+1))``, and a rejected
trial's candidate is dropped, so it never touches the history. (Holding the
damage of the start state through the step, as the midpoint rule does, is
a first-order splitting: at the adaptive steps of contact, 0.05-0.1, it put
d_max 2 % below the fixed-step reference.)

Error norm (local error per unit step, "EPUS"): the largest of the
root-mean-square over the capsule nodes of their error estimates' Euclidean
norms, that of the squirmer centre and that of its surface
(``|e_phi| a_s``), divided by ``tolerance * h``; its sum over a run bounds
the global position error by about ``tolerance * t`` (a_s). With error per
unit step the estimate scales as ``h^q`` with ``q`` the order of the
embedded (lower-order) solution.

The right-hand side is only piecewise smooth near contact: the adaptive
near-singular quadrature switches its subdivision as nodes move, and in
close contact a switch changes one node's velocity by up to about 10 % (a
jump ``delta`` in ``f`` puts ``|b - b_hat| delta ~ delta / 8`` into the
error per unit step, however short the step). The controller does not chase
such jumps: the capsule's error is a mean over its nodes (one node's jump
counts ``1 / sqrt(N)``), and a rejected step whose halved (or shorter) retry
does not bring the scaled error below ``JUMP_RATIO = 0.3`` of the rejected
one, as a truncation error would (by ``(h'/h)^q <= 1/4``), is taken as
jump-dominated and accepted (``StepRecord.jump``), and the next step
goes back to the rejected step's size (halving it again at every jump would
walk the step down to the floor). Jumps can mimic a truncation error,
though, and where they reach the tolerance the controller would still walk
the step down; so a step of at most ``run.dt`` (the preset's fixed step,
stable for the midpoint rule) is accepted whatever its error estimate, and
the controller never asks for less (``Controller.dt_accept``).

The safety checks of the stepper (node displacement per step, element
areas, enclosed volume, penetration) apply to every trial; a trial that
fails them counts as rejected (the step is quartered) and the run stops
with a :class:`~capswim.stepper.NumericalError` only when even the
smallest allowed step ``dt_floor`` fails.

The integrator of ``run.integrator = "adaptive"`` is :class:`Adaptive`
(a value with ``init`` and ``step``, :class:`capswim.steppable.Integrator`);
it needs of the problem only :class:`capswim.steppable.Steppable`.
``run.integrator = "rkc"`` (:mod:`capswim.rkc`) steps with the same flat
coordinates, :class:`~capswim.flat.Trial`, controller and :func:`advance`;
only its trial and its spectral radius are its own.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable, ClassVar, Mapping

from .flat import Layout, Trial
from .stepper import NumericalError, State
from .steppable import StageRates, Steppable, StepRecord
from .timing import Clock

__all__ = ["Tableau", "BS32", "MIDPOINT_EULER", "SCHEMES", "Controller", "ControllerState",
           "trial", "advance", "controller_for", "Adaptive"]


@dataclasses.dataclass(frozen=True)
class Tableau:
    """An explicit embedded Runge-Kutta pair.

    a : (s, s) stage coefficients (strictly lower triangular); c : (s,) nodes;
    b : (s,) weights of the propagated solution (order ``order``);
    b_hat : (s,) weights of the embedded solution (order ``order_hat``).
    ``fsal``: the last stage is the new state (``b == a[-1]``), whose rates
    the step returns anyway, so a step costs ``s - 1`` evaluations.
    """

    name: str
    a: tuple[tuple[float, ...], ...]
    c: tuple[float, ...]
    b: tuple[float, ...]
    b_hat: tuple[float, ...]
    order: int
    order_hat: int
    fsal: bool

    @property
    def rhs_per_step(self) -> int:
        """Right-hand sides per trial (the rates at the new state included)."""
        return len(self.c) - 1 if self.fsal else len(self.c)


#: Bogacki-Shampine 3(2), FSAL: three evaluations per step.
BS32 = Tableau(
    name="bs32",
    a=((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.75, 0.0, 0.0),
       (2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0, 0.0)),
    c=(0.0, 0.5, 0.75, 1.0),
    b=(2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0, 0.0),
    b_hat=(7.0 / 24.0, 0.25, 1.0 / 3.0, 0.125),
    order=3, order_hat=2, fsal=True)

#: The explicit midpoint rule with the explicit Euler step embedded, 2(1):
#: two evaluations per step (the midpoint and the new state).
MIDPOINT_EULER = Tableau(
    name="midpoint_euler",
    a=((0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 1.0, 0.0)),
    c=(0.0, 0.5, 1.0),
    b=(0.0, 1.0, 0.0),
    b_hat=(1.0, 0.0, 0.0),
    order=2, order_hat=1, fsal=True)

SCHEMES = {t.name: t for t in (BS32, MIDPOINT_EULER)}

#: The scheme behind ``run.integrator = "adaptive"`` (docs/model.md section 7).
DEFAULT_SCHEME = BS32

#: A retry at half the step (or less) whose scaled error stays above this
#: fraction of the rejected one's is jump-dominated: a truncation error would
#: fall to 1/4 or less, a jump of the rates inside the step keeps between
#: 0.55 and 1.8 of it (the weights ``|sum (b - b_hat)|`` past the jump).
JUMP_RATIO = 0.3


# ---------------------------------------------------------------------------
# one trial
# ---------------------------------------------------------------------------

def trial(problem: Steppable, state: State, rates: StageRates, *, dt: float, tolerance: float,
          t_new: float | None = None, scheme: Tableau = DEFAULT_SCHEME) -> Trial:
    """Attempt one step of ``dt`` from ``state`` (whose ``rates`` are given) with ``scheme``.

    ``t_new`` (default ``state.t + dt``) is the new state's time, given
    exactly when the step lands on an output time. ``error`` is the local
    error estimate's norm divided by ``tolerance * dt`` (module docstring).
    The candidate's history is ``max(w_max, w_nh(new nodes))`` and its
    rates are evaluated with the damage that follows (those of the next step).
    """
    h = float(dt)
    lay = Layout.of(state)
    t_new = state.t + h if t_new is None else float(t_new)
    clock = Clock()
    y0 = lay.pack(state)
    k = [lay.velocity(rates, None)]
    rhs = 0
    a, c = scheme.a, scheme.c
    try:
        problem.check_step(state, rates, h)
        for i in range(1, len(c) - (1 if scheme.fsal else 0)):
            y = y0 + h * sum(a[i][j] * k[j] for j in range(i) if a[i][j] != 0.0)
            stage = problem.with_history(lay.state(state, y, state.t + c[i] * h, state.step),
                                         state.w_max, clock)
            r = problem.stage_rates(stage, clock)
            rhs += 1
            problem.check_step(state, r, h)
            k.append(lay.velocity(r, lay.phi(y)))
        y_new = y0 + h * sum(bj * kj for bj, kj in zip(scheme.b, k) if bj != 0.0)
        new = problem.with_history(lay.state(state, y_new, t_new, state.step + 1), state.w_max,
                                   clock)
        r_new = problem.checked_rates(new, h, clock, state)
        rhs += 1
    except NumericalError as exc:
        return Trial(None, None, math.inf, rhs, str(exc).strip().splitlines()[0])
    if scheme.fsal:
        k.append(lay.velocity(r_new, lay.phi(y_new)))
    e = h * sum((bj - bh) * kj for bj, bh, kj in zip(scheme.b, scheme.b_hat, k) if bj != bh)
    err = lay.error(e, problem.squirmer_radius) / (tolerance * h)
    r_new = dataclasses.replace(r_new, timing=clock.totals())
    return Trial(new, r_new, err, rhs)


# ---------------------------------------------------------------------------
# the controller
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Controller:
    """Step-size control: a PI controller on the scaled error (docs/model.md section 7).

    After an accepted step ``h_new = h * clip(safety * err^-k_I * err_prev^k_P,
    shrink, grow)`` with ``k_I = 0.7 / q``, ``k_P = 0.4 / q`` (Gustafsson), no
    growth right after a rejection; after a rejected one ``h * clip(safety *
    err^(-1/q), shrink, 0.9)`` (a failed check: ``h / 4``). ``dt_max`` caps
    the step (None: no cap); below ``dt_floor`` the run stops. A trial of at
    most ``dt_accept`` with a finite error is accepted whatever its error, and
    the controller never proposes less (the jumps of the rates, module
    docstring, are not resolved by shorter steps); only a failed check
    shrinks a step below it, down to ``dt_floor``. ``order``: the ``q`` of
    the error per unit step, ``O(h^q)`` (2 for Bogacki-Shampine 3(2) and RKC).
    """

    tolerance: float
    dt_first: float
    dt_floor: float
    dt_max: float | None = None
    dt_accept: float = 0.0
    order: int = DEFAULT_SCHEME.order_hat
    safety: float = 0.9
    grow: float = 5.0
    shrink: float = 0.2

    def cap(self, h: float) -> float:
        return h if self.dt_max is None else min(h, self.dt_max)

    def after_accept(self, h: float, err: float, err_prev: float, rejected: bool) -> float:
        q = self.order
        err = max(err, 1e-10)
        fac = self.safety * err ** (-0.7 / q) * max(err_prev, 1e-10) ** (0.4 / q)
        fac = min(self.grow, max(self.shrink, fac))
        return self.cap(h * (min(fac, 1.0) if rejected else fac))

    def after_reject(self, h: float, err: float) -> float:
        if not math.isfinite(err):
            return 0.25 * h
        return h * min(0.5, max(self.shrink, self.safety * err ** (-1.0 / self.order)))


@dataclasses.dataclass(frozen=True)
class ControllerState:
    """What the controller carries from step to step (checkpointed): the next step and the last error."""

    dt_next: float
    err_prev: float = 1.0

    @classmethod
    def restore(cls, record: Mapping[str, Any], dt_first: float) -> "ControllerState":
        """From a checkpoint's JSON record (``dt_next`` None or absent: ``dt_first``)."""
        dt_next = record.get("dt_next")
        return cls(dt_first if dt_next is None else float(dt_next),
                   float(record.get("err_prev", 1.0)))


def controller_for(run_params, *, order: int = DEFAULT_SCHEME.order_hat) -> Controller:
    """The controller of a ``[run]`` section: first and smallest error-controlled step
    ``min(dt, dt_max)`` (accepted whatever its error), floor ``1e-3 dt``, error order ``order``."""
    first = run_params.dt if run_params.dt_max is None else min(run_params.dt, run_params.dt_max)
    return Controller(tolerance=run_params.tolerance, dt_first=first, dt_floor=1e-3 * run_params.dt,
                      dt_max=run_params.dt_max, order=order, dt_accept=first)


def advance(state: State, rates: Any, ctrl: Controller, cstate: ControllerState, *,
            t_target: float, attempt: Callable[..., Trial]):
    """One accepted step, never past ``t_target`` (landing on it exactly when it is within reach).

    ``attempt(state, rates, *, dt, tolerance, t_new) -> Trial`` tries one
    step (:func:`trial` or :func:`capswim.rkc.trial` with their problem
    bound). Returns ``(state, rates, ControllerState, StepRecord)``; raises
    NumericalError when a trial at ``dt_floor`` is rejected.
    """
    proposal = ctrl.cap(cstate.dt_next)
    remaining = t_target - state.t
    h, landing = proposal, False
    if remaining <= proposal:
        h, landing = remaining, True
    elif remaining < 2.0 * proposal:
        h = 0.5 * remaining                 # two equal steps rather than a sliver
    rejected, rhs, jump, last = 0, 0, False, None
    while True:
        tr = attempt(state, rates, dt=h, tolerance=ctrl.tolerance,
                     t_new=t_target if landing else None)
        rhs += tr.rhs
        if tr.error <= 1.0 or (math.isfinite(tr.error) and h <= ctrl.dt_accept):
            break
        if last is not None and math.isfinite(tr.error) and math.isfinite(last[1]) \
                and h <= 0.5 * last[0] and tr.error > JUMP_RATIO * last[1]:
            jump = True                     # not a truncation error: a jump of the rates
            break
        rejected += 1
        last = (h, tr.error)
        if h <= ctrl.dt_floor:
            why = tr.reason or f"error estimate {tr.error:.3g} times the tolerance"
            raise NumericalError(f"adaptive step below its floor {ctrl.dt_floor:.3g} at "
                                 f"t = {state.t:.6g}: {why}")
        h = max(ctrl.after_reject(h, tr.error), ctrl.dt_floor)
        landing = False
    h_next = ctrl.after_accept(h, tr.error, cstate.err_prev, rejected > 0)
    if landing and h < proposal:
        h_next = max(h_next, proposal)      # a step shortened to land says little about the next
    if jump:
        h_next = last[0]                    # the error does not depend on the step: keep it
    h_next = max(h_next, ctrl.cap(ctrl.dt_accept))
    return (tr.state, tr.rates, ControllerState(h_next, min(tr.error, 1.0)),
            StepRecord(h, rejected, rhs, jump))


@dataclasses.dataclass(frozen=True)
class Adaptive:
    """``run.integrator = "adaptive"``: error-controlled steps of ``scheme`` (Bogacki-Shampine
    3(2)) under ``controller``; carries a :class:`ControllerState` (module docstring)."""

    controller: Controller
    scheme: Tableau = DEFAULT_SCHEME
    name: ClassVar[str] = "adaptive"

    @classmethod
    def from_run(cls, run_params) -> "Adaptive":
        return cls(controller_for(run_params, order=DEFAULT_SCHEME.order_hat))

    @property
    def dt_first(self) -> float:
        return self.controller.dt_first

    def init(self, problem: Steppable, state: State, rates: StageRates) -> ControllerState:
        return ControllerState(self.controller.dt_first)

    def restore(self, record: Mapping[str, Any]) -> ControllerState:
        return ControllerState.restore(record, self.controller.dt_first)

    def step(self, problem: Steppable, state: State, rates: StageRates, carry: ControllerState,
             *, t_target: float, t_end: float | None = None):
        attempt = functools.partial(trial, problem, scheme=self.scheme)
        return advance(state, rates, self.controller, carry, t_target=t_target, attempt=attempt)

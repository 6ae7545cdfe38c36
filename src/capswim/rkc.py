"""Runge-Kutta-Chebyshev time stepping: a stabilised explicit scheme with error control.

``run.integrator = "rkc"`` (docs/model.md section 7.8). The second-order
damped Runge-Kutta-Chebyshev method of Sommeijer, Shampine & Verwer (1998,
"RKC: an explicit solver for parabolic PDEs"), with ``s`` stages chosen
per step from an estimate of the spectral radius ``rho`` of the rates'
Jacobian, so that ``h rho`` lies inside its real stability interval
``beta(s) ~ 0.653 s^2`` (damping ``eps = 2/13``). Where the membrane's
viscously damped stiff modes (eigenvalues near the negative real axis,
docs/model.md section 7.3), not the accuracy, set the step, a step of
``s`` right-hand sides is about ``0.65 s^2 / 2.5`` times longer than one of
Bogacki-Shampine 3(2) (stability interval 2.5, three right-hand sides).

One step from ``Y_0 = y_n`` (``F_0 = F(y_n)``, the rates the step is given)::

    Y_1 = Y_0 + mu~_1 h F_0
    Y_j = (1 - mu_j - nu_j) Y_0 + mu_j Y_j-1 + nu_j Y_j-2 + mu~_j h F(Y_j-1) + gamma~_j h F_0
    y_n+1 = Y_s

with ``w0 = 1 + eps / s^2``, ``w1 = T_s'(w0) / T_s''(w0)``,
``b_j = T_j''(w0) / T_j'(w0)^2`` (``b_0 = b_1 = b_2``), ``a_j = 1 - b_j T_j(w0)``,
``mu~_1 = b_1 w1``, ``mu_j = 2 b_j w0 / b_j-1``, ``nu_j = -b_j / b_j-2``,
``mu~_j = 2 b_j w1 / b_j-1``, ``gamma~_j = -a_j-1 mu~_j`` (``T_j`` the
Chebyshev polynomials). The local error estimate (their eq. 2.10) is
``est = (12 (y_n - y_n+1) + 6 h (F_n + F_n+1)) / 15``, which needs the rates
at the new state, which the step returns anyway: a step costs ``s``
right-hand sides.

The integrator is :class:`Rkc` (a value with ``init`` and ``step``,
:class:`capswim.steppable.Integrator`); it needs of the problem only
:class:`capswim.steppable.Steppable`. Everything else is shared with
:mod:`capswim.adaptive`: the flat
coordinates of a step (:mod:`capswim.flat`) (capsule nodes, squirmer centre and ``phi`` with
``R = exp([phi]_x) R_n``, so ``R`` stays a rotation), each stage's damage
from its own geometry with the history committed at the accepted state
only, the error norm per unit step, the PI controller (``q = 2``: the
estimate is ``O(h^3)``), the jump rule, the accepted ``run.dt`` and the
safety checks per trial.

The spectral radius: a nonlinear power iteration on
``(F(y + v) - F(y)) / |v|`` (:func:`spectral_radius`), from a fixed seeded
start, every ``RHO_EVERY`` accepted steps and after a step with rejections,
times ``RHO_SAFETY``. It sees every stiffness the rates have (membrane
elasticity, bending, repulsion in contact) without a constant to calibrate
per law and resolution, as an analytic bound ``rho ~ c / (Ca h)`` would
need; it costs a few right-hand sides every ``RHO_EVERY`` steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, ClassVar, Mapping

import numpy as np

from .adaptive import ControllerState, Controller, advance, controller_for
from .flat import Layout, Trial
from .stepper import NumericalError, State
from .steppable import StageRates, Steppable
from .timing import Clock

__all__ = ["EPS", "RHO_EVERY", "RHO_SAFETY", "S_MAX", "Coefficients", "coefficients",
           "stability_boundary", "stages_for", "dt_stable", "stability_function",
           "spectral_radius", "trial", "RkcState", "Rkc"]

#: Damping of the Chebyshev polynomials (Sommeijer et al. 1998): ``w0 = 1 + EPS / s^2``.
EPS = 2.0 / 13.0
#: The spectral radius is re-estimated every this many accepted steps (and after a rejection).
RHO_EVERY = 25
#: Factor on the power iteration's estimate (a lower bound of the spectral radius).
RHO_SAFETY = 1.2
#: Most stages per step (beyond, the step is shortened: ``beta(S_MAX) ~ 1600``).
S_MAX = 50


@dataclasses.dataclass(frozen=True)
class Coefficients:
    """The recursion of an ``s``-stage step, each a ``(s + 1,)`` array indexed by stage
    ``j`` (entries not used by the recursion are 0): ``mu``, ``nu``, ``mu_t`` (mu~),
    ``gamma_t`` (gamma~) and the stage times ``c`` (``c_s = 1``)."""

    s: int
    mu: np.ndarray
    nu: np.ndarray
    mu_t: np.ndarray
    gamma_t: np.ndarray
    c: np.ndarray


def _chebyshev(s: int, w0: float):
    """``T_j(w0), T_j'(w0), T_j''(w0)`` for ``j = 0..s``, each ``(s + 1,)``."""
    T, dT, ddT = np.zeros(s + 1), np.zeros(s + 1), np.zeros(s + 1)
    T[0], T[1], dT[1] = 1.0, w0, 1.0
    for j in range(2, s + 1):
        T[j] = 2.0 * w0 * T[j - 1] - T[j - 2]
        dT[j] = 2.0 * T[j - 1] + 2.0 * w0 * dT[j - 1] - dT[j - 2]
        ddT[j] = 4.0 * dT[j - 1] + 2.0 * w0 * ddT[j - 1] - ddT[j - 2]
    return T, dT, ddT


def coefficients(s: int, eps: float = EPS) -> Coefficients:
    """The damped second-order RKC coefficients of ``s >= 2`` stages (module docstring)."""
    if s < 2:
        raise ValueError(f"RKC needs at least 2 stages, got {s}")
    w0 = 1.0 + eps / s ** 2
    T, dT, ddT = _chebyshev(s, w0)
    w1 = dT[s] / ddT[s]
    b = np.zeros(s + 1)
    b[2:] = ddT[2:] / dT[2:] ** 2
    b[0] = b[1] = b[2]
    a = 1.0 - b * T
    mu, nu, mu_t, gamma_t, c = (np.zeros(s + 1) for _ in range(5))
    mu_t[1] = b[1] * w1
    c[1] = mu_t[1]
    for j in range(2, s + 1):
        mu[j] = 2.0 * b[j] * w0 / b[j - 1]
        nu[j] = -b[j] / b[j - 2]
        mu_t[j] = 2.0 * b[j] * w1 / b[j - 1]
        gamma_t[j] = -a[j - 1] * mu_t[j]
        c[j] = mu[j] * c[j - 1] + nu[j] * c[j - 2] + mu_t[j] + gamma_t[j]
    return Coefficients(s, mu, nu, mu_t, gamma_t, c)


def stability_boundary(s: int, eps: float = EPS) -> float:
    """``beta(s) = (1 + w0) T_s''(w0) / T_s'(w0)``: the step is stable for
    ``h lambda`` in ``[-beta, 0]`` (there ``w0 + w1 h lambda`` lies in
    ``[-1, w0]``); about ``2/3 (s^2 - 1)(1 - 2 eps / 15) ~ 0.653 s^2``."""
    w0 = 1.0 + eps / s ** 2
    _, dT, ddT = _chebyshev(s, w0)
    return (1.0 + w0) * ddT[s] / dT[s]


def stability_function(s: int, z: np.ndarray, eps: float = EPS) -> np.ndarray:
    """``R(z) = y_n+1 / y_n`` of one step on ``y' = lambda y``, ``z = h lambda``
    (any shape), by running the recursion itself on the array ``z``."""
    k = coefficients(s, eps)
    z = np.asarray(z, dtype=float)
    y0 = np.ones_like(z)
    prev, cur = y0, y0 + k.mu_t[1] * z * y0
    for j in range(2, s + 1):
        prev, cur = cur, ((1.0 - k.mu[j] - k.nu[j]) * y0 + k.mu[j] * cur + k.nu[j] * prev
                          + k.mu_t[j] * z * cur + k.gamma_t[j] * z * y0)
    return cur


def stages_for(h_rho: float) -> int:
    """The fewest stages (at least 2, at most ``S_MAX``) with ``beta(s) >= h rho``."""
    s = min(S_MAX, max(2, int(math.ceil(math.sqrt(max(h_rho, 0.0) / 0.653))) - 1))
    while s < S_MAX and stability_boundary(s) < h_rho:
        s += 1
    return s


def dt_stable(rho: float) -> float:
    """The longest step ``S_MAX`` stages keep stable at spectral radius ``rho``."""
    return stability_boundary(S_MAX) / rho if rho > 0 else math.inf


def spectral_radius(problem: Steppable, state: State, rates: StageRates, *, iterations: int = 12,
                    rtol: float = 0.02, seed: int = 20261216) -> tuple[float, int]:
    """Estimate of the spectral radius of ``dF/dy`` at ``state``: ``(rho, rhs)``, rho in
    ``U0 / a_s``, ``rhs`` the evaluations spent.

    Nonlinear power iteration ``v <- (F(y + v) - F(y)) * |v| / |F(y + v) - F(y)|``
    in the flat coordinates of a step, from a seeded normal vector (fixed, so
    that a resumed run repeats it), with ``|v|`` an RMS displacement of
    ``1e-4 a_s`` per node (small for the mechanics, large against the rates'
    jumps, docs/model.md section 7.8); stops when two estimates agree within
    ``rtol`` or after ``iterations``. Returns ``RHO_SAFETY`` times the last
    estimate (the iteration approaches the radius from below).
    """
    lay = Layout.of(state)
    clock = Clock()
    y0 = lay.pack(state)
    f0 = lay.velocity(rates, None)
    n_body = max(lay.n_nodes, 1)
    delta = 1e-4 * math.sqrt(n_body)
    v = np.random.default_rng(seed).standard_normal(y0.shape)
    v *= delta / np.linalg.norm(v)
    rho, rhs = 0.0, 0
    for _ in range(iterations):
        y = y0 + v
        stage = problem.with_history(lay.state(state, y, state.t, state.step), state.w_max, clock)
        r = problem.stage_rates(stage, clock)
        rhs += 1
        w = lay.velocity(r, lay.phi(y)) - f0
        norm = float(np.linalg.norm(w))
        if not (math.isfinite(norm) and norm > 0):
            raise NumericalError(f"spectral radius estimate failed at t = {state.t:.6g}")
        est = norm / delta
        done = rho > 0 and abs(est - rho) <= rtol * est
        rho = est
        if done:
            break
        v = w * (delta / norm)
    return RHO_SAFETY * rho, rhs


def trial(problem: Steppable, state: State, rates: StageRates, *, dt: float, tolerance: float,
          t_new: float | None = None, rho: float) -> Trial:
    """Attempt one RKC step of ``dt`` from ``state`` (whose ``rates`` are given), with as many
    stages as the spectral radius ``rho`` asks for (:func:`stages_for`).

    Same contract as :func:`capswim.adaptive.trial`: the candidate state
    (history ``max(w_max, w_NH(new nodes))``), its rates, the error estimate
    (module docstring) in the norm per unit step divided by
    ``tolerance * dt``, the evaluations spent (``s``), the failed check's
    reason.
    """
    h = float(dt)
    lay = Layout.of(state)
    t_new = state.t + h if t_new is None else float(t_new)
    k = coefficients(stages_for(h * rho))
    clock = Clock()
    y0 = lay.pack(state)
    f0 = lay.velocity(rates, None)
    rhs = 0
    try:
        problem.check_step(state, rates, h)
        prev, cur = y0, y0 + k.mu_t[1] * h * f0
        for j in range(2, k.s + 1):
            stage = problem.with_history(lay.state(state, cur, state.t + k.c[j - 1] * h, state.step),
                                         state.w_max, clock)
            r = problem.stage_rates(stage, clock)
            rhs += 1
            problem.check_step(state, r, h)
            f = lay.velocity(r, lay.phi(cur))
            prev, cur = cur, ((1.0 - k.mu[j] - k.nu[j]) * y0 + k.mu[j] * cur + k.nu[j] * prev
                              + h * (k.mu_t[j] * f + k.gamma_t[j] * f0))
        new = problem.with_history(lay.state(state, cur, t_new, state.step + 1), state.w_max, clock)
        r_new = problem.checked_rates(new, h, clock, state)
        rhs += 1
    except NumericalError as exc:
        return Trial(None, None, math.inf, rhs, str(exc).strip().splitlines()[0])
    f_new = lay.velocity(r_new, lay.phi(cur))
    e = (12.0 * (y0 - cur) + 6.0 * h * (f0 + f_new)) / 15.0
    err = lay.error(e, problem.squirmer_radius) / (tolerance * h)
    return Trial(new, dataclasses.replace(r_new, timing=clock.totals()), err, rhs)


@dataclasses.dataclass(frozen=True)
class RkcState:
    """What RKC carries from step to step (checkpointed): the controller's ``dt_next`` and
    ``err_prev``, the spectral radius ``rho`` (U0/a_s) and the step ``rho_step`` it was
    estimated at (None: renew it at the next step)."""

    dt_next: float
    err_prev: float = 1.0
    rho: float | None = None
    rho_step: int | None = None


@dataclasses.dataclass(frozen=True)
class Rkc:
    """``run.integrator = "rkc"``: error-controlled RKC steps (module docstring), each capped
    at what ``S_MAX`` stages keep stable at the estimated spectral radius."""

    controller: Controller
    name: ClassVar[str] = "rkc"

    @classmethod
    def from_run(cls, run_params) -> "Rkc":
        return cls(controller_for(run_params, order=2))

    @property
    def dt_first(self) -> float:
        return self.controller.dt_first

    def init(self, problem: Steppable, state: State, rates: StageRates) -> RkcState:
        return RkcState(self.controller.dt_first)

    def restore(self, record: Mapping[str, Any]) -> RkcState:
        cs, at = ControllerState.restore(record, self.controller.dt_first), record.get("rho_step")
        return RkcState(cs.dt_next, cs.err_prev,
                        None if record.get("rho") is None else float(record["rho"]),
                        None if at is None else int(at))

    def step(self, problem: Steppable, state: State, rates: StageRates, carry: RkcState, *,
             t_target: float, t_end: float | None = None):
        """One accepted step; the spectral radius is re-estimated when none is known,
        ``RHO_EVERY`` accepted steps after the last estimate, and after a step with
        rejections (its evaluations count in the step's ``rhs``)."""
        rho, at, rhs = carry.rho, carry.rho_step, 0
        if rho is None or at is None or state.step - at >= RHO_EVERY:
            rho, rhs = spectral_radius(problem, state, rates)
            at = state.step
        ctrl = self.controller
        cap = min(ctrl.dt_max if ctrl.dt_max is not None else math.inf, dt_stable(rho))
        ctrl = dataclasses.replace(ctrl, dt_max=cap if math.isfinite(cap) else None)
        start = state.step
        new, r, cs, rec = advance(state, rates, ctrl, ControllerState(carry.dt_next, carry.err_prev),
                                  t_target=t_target,
                                  attempt=functools.partial(trial, problem, rho=rho))
        if rec.rejected and at != start:
            at = None                       # rejected with an old estimate: renew it
        return new, r, RkcState(cs.dt_next, cs.err_prev, rho, at), \
            dataclasses.replace(rec, rhs=rec.rhs + rhs)

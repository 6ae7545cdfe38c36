"""The time integrators, one value per ``run.integrator`` (docs/model.md section 7).

- ``"midpoint"``: :class:`Midpoint`, the reference method, the explicit
  midpoint rule at the fixed step ``run.dt`` (:func:`capswim.stepper.step`);
- ``"adaptive"``: :class:`capswim.adaptive.Adaptive`, error-controlled
  Bogacki-Shampine 3(2) steps;
- ``"rkc"``: :class:`capswim.rkc.Rkc`, error-controlled
  Runge-Kutta-Chebyshev steps.

Each is a frozen value with ``init`` and ``step``
(:class:`capswim.steppable.Integrator`) that needs of the problem only
:class:`capswim.steppable.Steppable`; :func:`make_integrator` builds the
one a ``[run]`` section names.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Mapping

from . import stepper
from .adaptive import Adaptive
from .rkc import Rkc
from .stepper import State
from .steppable import Integrator, StageRates, Steppable, StepRecord

__all__ = ["Midpoint", "MidpointState", "INTEGRATORS", "make_integrator"]


@dataclasses.dataclass(frozen=True)
class MidpointState:
    """The midpoint rule carries nothing from step to step."""


@dataclasses.dataclass(frozen=True)
class Midpoint:
    """``run.integrator = "midpoint"``: fixed steps of ``dt`` (two right-hand sides each),
    the last one shortened so that it lands on ``run.t_end``."""

    dt: float
    name: ClassVar[str] = "midpoint"

    @classmethod
    def from_run(cls, run_params) -> "Midpoint":
        return cls(float(run_params.dt))

    @property
    def dt_first(self) -> float:
        return self.dt

    def init(self, problem: Steppable, state: State, rates: StageRates) -> MidpointState:
        return MidpointState()

    def restore(self, record: Mapping[str, Any]) -> MidpointState:
        return MidpointState()

    def step(self, problem: Steppable, state: State, rates: StageRates, carry: MidpointState, *,
             t_target: float, t_end: float | None = None):
        h = self.dt
        if t_end is not None and t_end - state.t < h * (1.0 - 1e-9):
            h = t_end - state.t            # the last step lands on run.t_end
        new, r = stepper.step(problem, state, rates, dt=None if h == self.dt else h)
        return new, r, carry, StepRecord(h, 0, 2)


#: The integrator class of each ``run.integrator`` value.
INTEGRATORS = {cls.name: cls for cls in (Midpoint, Adaptive, Rkc)}


def make_integrator(run_params) -> Integrator:
    """The integrator that ``run_params.integrator`` names, built from the ``[run]`` section."""
    return INTEGRATORS[run_params.integrator].from_run(run_params)

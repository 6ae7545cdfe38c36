"""The seam between the integrators and what they step (docs/design.md "The integrator seam").

An integrator (``run.integrator``: ``"midpoint"``, ``"adaptive"``,
``"rkc"``; :mod:`capswim.integrators`) is a frozen value with ``init`` and
``step`` (:class:`Integrator`). It sees the problem it steps only through
:class:`Steppable`: the rates of a stage, the rates of a candidate new
state after its safety checks, the check of a step's size, and a stage's
damage history. :class:`capswim.stepper.Problem` implements it; so does the
run loop's test double (``tests/fakesim.py``), with nothing else.

Each accepted step returns a :class:`StepRecord` (its size, the rejected
trials before it, the right-hand sides spent); the run loop sums them
(:class:`capswim.run.Tally`). What an integrator carries from step to step
(its controller's state) is a frozen record of its own, written into the
checkpoint as JSON (``dataclasses.asdict``) and read back with
``integrator.restore``, so that a resumed run repeats the steps bit for bit.

Units: times in ``a_s / U0``, lengths in ``a_s``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Protocol

import numpy as np

from .stepper import State
from .timing import Clock

__all__ = ["StageRates", "Steppable", "StepRecord", "Integrator"]


class StageRates(Protocol):
    """What an integrator reads of the rates at a state."""

    capsule_velocity: np.ndarray | None      # (N, 3) dx/dt of the capsule nodes, U0
    U: np.ndarray | None                     # (3,) squirmer velocity, U0
    Omega: np.ndarray | None                 # (3,) squirmer angular velocity, U0 / a_s
    timing: Mapping[str, float]              # wall seconds per part of the evaluation


class Steppable(Protocol):
    """What an integrator needs of a problem.

    ``dt``: the fixed step ``run.dt``; ``squirmer_radius``: ``a_s`` (0
    without a squirmer), the lever of the orientation's error. Every method
    raises :class:`capswim.stepper.NumericalError` on a state or step it
    refuses, and adds the wall seconds it takes to ``clock``.
    """

    dt: float
    squirmer_radius: float

    def stage_rates(self, state: State, clock: Clock) -> StageRates:
        """The rates at an intermediate stage (no checks of the state)."""

    def checked_rates(self, state: State, dt: float, clock: Clock,
                      previous: State | None = None) -> StageRates:
        """The safety checks of a candidate new state reached by a step of ``dt`` from
        ``previous`` (None: unknown, every check in full), then its rates."""

    def check_step(self, state: State, rates: StageRates, dt: float) -> None:
        """Refuse a step of ``dt`` from ``state`` with ``rates`` that moves the membrane too far."""

    def with_history(self, state: State, w_max: np.ndarray | None, clock: Clock) -> State:
        """``state`` with the damage history ``max(w_max, w_NH(state))``."""


@dataclasses.dataclass(frozen=True)
class StepRecord:
    """What one accepted step took: its size ``dt``, the ``rejected`` trials before it,
    the right-hand sides ``rhs`` spent (a spectral radius estimate's included), and whether
    it was accepted as jump-dominated (:mod:`capswim.adaptive`)."""

    dt: float
    rejected: int
    rhs: int
    jump: bool = False


class Integrator(Protocol):
    """A time integrator: a frozen value built from the ``[run]`` section.

    ``name`` is its ``run.integrator`` value (also the summary's
    ``integrator``); ``dt_first`` the first step it takes.
    ``init(problem, state, rates)`` gives the record it carries at the start,
    ``restore(mapping)`` the same from a checkpoint's JSON, and
    ``step(problem, state, rates, carry, *, t_target, t_end)`` one accepted
    step that never passes ``t_target``: ``(state, rates, carry, StepRecord)``.
    """

    name: str

    @property
    def dt_first(self) -> float: ...

    def init(self, problem: Steppable, state: State, rates: StageRates) -> Any: ...

    def restore(self, record: Mapping[str, Any]) -> Any: ...

    def step(self, problem: Steppable, state: State, rates: StageRates, carry: Any, *,
             t_target: float, t_end: float) -> tuple[State, StageRates, Any, StepRecord]: ...

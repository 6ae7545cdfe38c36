"""The search for a threshold: eager bisection or k-section over values whose runs say a state.

The *critical search* brackets the value (the capillary number ``Ca_0``) that
separates membranes that do not rupture from membranes that do (docs/model.md
sections 7 and 9); with ``criterion="damaged"`` it brackets the onset of
damage instead (undamaged below, damaged or ruptured above).
:func:`eager_search` (a new value whenever a worker is free, placed by
:func:`eager_candidates`) and :func:`critical_search` (k-section by rounds)
are the searches alone: they decide which values to run and read the states
the runs report, and know nothing of Dask or directories (that is
:func:`capswim.studies.critical.find_critical`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ..errors import BracketError, SweepError
from .plan import round_value

__all__ = ["CRITERIA", "SCHEDULES", "CriticalResult", "critical_search", "eager_search",
           "eager_candidates", "check_bracket", "check_criterion", "check_schedule"]


#: The membrane states that count as "above the threshold", per criterion.
CRITERIA: dict[str, frozenset[str]] = {
    "ruptured": frozenset({"ruptured"}),
    "damaged": frozenset({"damaged", "ruptured"}),
}

#: Words for messages: (reaches it, does not reach it), per criterion.
_WORDS = {"ruptured": ("already ruptures", "does not rupture"),
          "damaged": ("is already damaged", "is not damaged")}


@dataclasses.dataclass(frozen=True)
class CriticalResult:
    """A bracket ``low < Ca_0 <= high`` of the rupture (or damage) threshold.

    low: largest value seen below the threshold under the lowest value above
    it; high: lowest value seen above it ("above": the state is in
    ``CRITERIA[criterion]``); estimate: the midpoint; evaluations:
    ``(value, state, round)`` of every run used (round 0: the end points; with
    the eager schedule the batch a run was started in, in the order they finished);
    rounds: the rounds (eager: batches started after the first);
    non_monotone: human-readable notes of states that contradict a monotone
    threshold (a value above the lowest one above it that is below it);
    criterion: "ruptured" or "damaged"; schedule: "rounds" or "eager", the search
    that chose the values; stopped: the values whose runs the eager search
    stopped before their end, once the bracket had left them (no state).
    """

    low: float
    high: float
    evaluations: tuple[tuple[float, str, int], ...]
    rounds: int
    non_monotone: tuple[str, ...] = ()
    criterion: str = "ruptured"
    schedule: str = "rounds"
    stopped: tuple[float, ...] = ()

    @property
    def estimate(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def width(self) -> float:
        return self.high - self.low


def check_bracket(low: float, high: float, tol: float) -> None:
    """SweepError unless ``low < high`` are finite and ``tol`` a usable positive width."""
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise SweepError(f"low, high: need finite low < high, got {low!r}, {high!r}")
    if round_value(low) == round_value(high):
        raise SweepError(f"low, high: {low!r} and {high!r} are equal to 12 significant digits "
                         f"(the resolution of the values searched)")
    if not (tol > 0 and math.isfinite(tol)):
        raise SweepError(f"tol: must be a positive number, got {tol!r}")
    if tol < 1e-9 * max(abs(low), abs(high)):
        raise SweepError(f"tol: {tol!r} is below the resolution of the values")


def _check_choice(key: str, value: Any, allowed) -> str:
    """``value`` itself when it is one of ``allowed``, else SweepError naming them."""
    if not isinstance(value, str) or value not in allowed:
        raise SweepError(f"{key}: {value!r} is not allowed: expected one of "
                         + ", ".join(repr(a) for a in allowed))
    return value


def check_criterion(criterion: Any) -> str:
    """The criterion itself, or SweepError naming the allowed ones."""
    return _check_choice("criterion", criterion, CRITERIA)


def critical_search(evaluate: Callable[[list[float]], Sequence[str]], low: float, high: float,
                    *, tol: float = 0.01, parallel: int = 2,
                    on_round: Callable[[CriticalResult], None] | None = None,
                    criterion: str = "ruptured") -> CriticalResult:
    """Bracket the threshold between "not ruptured" and "ruptured" by k-section.

    With ``criterion="damaged"`` the threshold is between "undamaged" and
    "damaged or ruptured" (the onset of damage); the words below read
    "rupture" as "reach the criterion's states".

    evaluate: ``evaluate(values) -> states`` runs (in parallel) one case per
    value and returns each state ("undamaged", "damaged", "ruptured"). The
    end points are checked first: ``low`` must not rupture and ``high`` must
    (else :class:`BracketError` says which); bad arguments raise
    :class:`SweepError` (a ValueError). Each round evaluates ``parallel``
    = K equally spaced interior values and keeps the sub-interval in which
    the state first changes to ruptured, so the bracket shrinks by K + 1 per
    round until ``high - low <= tol`` (absolute, in the units of the value).
    Rupture is assumed monotone (more Ca, softer membrane, more damage); a
    round that contradicts it is noted in ``non_monotone`` and the lowest
    rupture is kept. Values are rounded to 12 significant digits.
    ``on_round`` is called with the bracket after every round.
    """
    check_bracket(low, high, tol)
    above_states = CRITERIA[check_criterion(criterion)]
    reaches, misses = _WORDS[criterion]
    if not (isinstance(parallel, int) and parallel >= 1):
        raise SweepError(f"parallel: must be an integer >= 1, got {parallel!r}")
    evaluations: list[tuple[float, str, int]] = []
    notes: list[str] = []

    def ask(values, rnd):
        states = list(evaluate(values))
        if len(states) != len(values):
            raise RuntimeError(f"evaluate returned {len(states)} states for {len(values)} values")
        evaluations.extend((v, s, rnd) for v, s in zip(values, states))
        return [s in above_states for s in states]

    low, high = round_value(low), round_value(high)
    lo_rup, hi_rup = ask([low, high], 0)
    if lo_rup:
        raise BracketError(f"low end {low!r} {reaches}: lower --low")
    if not hi_rup:
        raise BracketError(f"high end {high!r} {misses}: raise --high")
    rnd = 0
    result = CriticalResult(low, high, tuple(evaluations), rnd, criterion=criterion)
    # each round divides the bracket by K + 1: a guard against a search that stalls
    max_rounds = math.ceil(math.log((high - low) / tol) / math.log(parallel + 1)) + 3
    while high - low > tol:
        rnd += 1
        if rnd > max_rounds:
            raise RuntimeError(f"critical search did not narrow to {tol!r} in {max_rounds} rounds")
        k = parallel
        inner = [round_value(low + (high - low) * i / (k + 1)) for i in range(1, k + 1)]
        inner = [v for v in dict.fromkeys(inner) if low < v < high]
        if not inner:
            break
        rup = ask(inner, rnd)
        points, flags = [low] + inner + [high], [False] + rup + [True]
        j = flags.index(True)
        above = [f"{v!r}" for v, r in zip(points[j:], flags[j:]) if not r]
        if above:
            what = "rupture" if criterion == "ruptured" else "damage"
            notes.append(f"round {rnd}: {', '.join(above)} did not {what} above the "
                         f"{what} at {points[j]!r}; kept the lowest {what}")
        low, high = points[j - 1], points[j]
        result = CriticalResult(low, high, tuple(evaluations), rnd, tuple(notes), criterion)
        if on_round is not None:
            on_round(result)
    return result


#: How a search chooses its runs: "eager" (default) starts a candidate whenever a worker is
#: free; "rounds" runs K candidates a round and waits for the round's slowest run.
SCHEDULES = ("eager", "rounds")


def check_schedule(schedule: Any) -> str:
    """The schedule itself, or SweepError naming the allowed ones."""
    return _check_choice("schedule", schedule, SCHEDULES)


def eager_candidates(low: float, high: float, pending: Sequence[float], tol: float, slots: int,
                     preferred: Sequence[float] = ()) -> list[float]:
    """The values to start now, at most ``slots``, in the bracket ``low < Ca_0 <= high``.

    The runs in progress (``pending``, those inside the bracket) cut it into
    gaps, one of which is the bracket once they have finished. Each new value
    splits the widest gap wider than ``tol`` at its midpoint, or at the value
    of ``preferred`` (runs already begun: their checkpoints resume) nearest to
    it in the gap's middle half. Of equal gaps the upper one goes first: a
    value that turns out not to be needed is then above the threshold, where
    a run stops at its rupture, rather than below it, where it runs to
    ``t_end``. One worker gives the values of bisection. Values are rounded to
    12 significant digits.
    """
    cuts = sorted({v for v in pending if low < v < high})
    taken = set(pending)
    out: list[float] = []
    for _ in range(max(0, slots)):
        points = [low] + cuts + [high]
        # widths to 9 digits: gaps equal but for rounding count as equal
        width, a, b = max(((y - x, x, y) for x, y in zip(points, points[1:])),
                          key=lambda g: (float(f"{g[0]:.9g}"), g[1]))
        if width <= tol:
            break
        mid = 0.5 * (a + b)
        near = [v for v in preferred if a + 0.25 * width <= v <= b - 0.25 * width
                and v not in taken]
        v = min(near, key=lambda p: (abs(p - mid), p)) if near else round_value(mid)
        if not a < v < b:
            break                                   # the gap is below the values' resolution
        out.append(v)
        taken.add(v)
        cuts = sorted(cuts + [v])
    return out


def _bracket(known: Mapping[float, bool], low: float, high: float, criterion: str):
    """``(lo, hi, notes)``: the bracket of the results ``known`` (value -> above the
    threshold), the ends assumed until known, and the values that contradict a monotone
    threshold (below it, yet above the lowest value above it: the lowest is kept)."""
    hi = min((v for v, up in known.items() if up), default=high)
    lo = max((v for v, up in known.items() if not up and v < hi), default=low)
    what = "rupture" if criterion == "ruptured" else "damage"
    notes = tuple(f"{v!r} did not {what} above the {what} at {hi!r}; kept the lowest {what}"
                  for v in sorted(v for v, up in known.items() if not up and v > hi))
    return lo, hi, notes


def eager_search(start: Callable[[float, int], None],
                 finished: Callable[[], Sequence[tuple[float, str | None]]], low: float,
                 high: float, *, tol: float = 0.01, parallel: int = 2,
                 on_round: Callable[[CriticalResult], None] | None = None,
                 criterion: str = "ruptured", preferred: Sequence[float] = (),
                 stop: Callable[[float], None] | None = None) -> CriticalResult:
    """Bracket the threshold as :func:`critical_search` does, without rounds.

    ``start(value, round)`` begins a run; ``finished()`` blocks until at least one
    run has ended and returns ``(value, state)`` of each that has. Both ends
    start first (``low`` must not reach the criterion's states and ``high``
    must, else :class:`BracketError` at once); then, whenever fewer than
    ``parallel`` runs are in progress, :func:`eager_candidates` fills the free
    workers, assuming the ends bracket the threshold until they are known.
    So a fast run (a rupture, minutes) never waits for a slow one (a run that
    does not rupture goes to ``t_end``, hours), as a round of k-section
    does. A run in progress whose value the bracket has left (a run nearer
    the threshold, on the same side of it, has finished) can no longer
    narrow it: with ``stop``, ``stop(value)`` asks it to stop (never an end),
    its worker takes the next candidate, and ``finished()`` reports it with
    the state None once it has stopped (in ``stopped``; its state is not
    known, so it can note no contradiction). Without ``stop`` such a run is
    waited for, its state counts and a contradiction is noted as in
    ``non_monotone``. The search ends once the ends are known, ``high - low
    <= tol`` and no run is in progress, stopping ones included (no run is left
    going in a directory that a later search could start again). A run's
    ``round`` is the batch it was started in (0: the ends and, with more than
    two workers, the first interior values); ``rounds`` counts the batches.
    ``on_round`` gets the bracket after every result.
    """
    check_bracket(low, high, tol)
    above_states = CRITERIA[check_criterion(criterion)]
    reaches, misses = _WORDS[criterion]
    if not (isinstance(parallel, int) and parallel >= 1):
        raise SweepError(f"parallel: must be an integer >= 1, got {parallel!r}")
    low, high = round_value(low), round_value(high)
    known: dict[float, bool] = {}
    started: dict[float, int] = {}
    stopping: set[float] = set()
    stopped: list[float] = []
    evaluations: list[tuple[float, str, int]] = []
    batch = 0

    def begin(values, rnd):
        for v in values:
            if v in stopped:                # a contradiction opened its gap again: resumed
                stopped.remove(v)
                stopping.discard(v)
            started[v] = rnd
            start(v, rnd)

    begin([low, high], 0)
    begin(eager_candidates(low, high, [low, high], tol, parallel - 2, preferred), 0)
    while True:
        for v, state in finished():
            if v not in started or v in known or v in stopped:
                raise RuntimeError(f"finished() returned {v!r}, which is not in progress")
            if state is None:
                if v not in stopping:
                    raise RuntimeError(f"finished() returned no state for {v!r}, which was "
                                       f"not asked to stop")
                stopped.append(v)
                continue
            known[v] = state in above_states
            evaluations.append((v, state, started[v]))
            if v == low and known[v]:
                raise BracketError(f"low end {low!r} {reaches}: lower --low")
            if v == high and not known[v]:
                raise BracketError(f"high end {high!r} {misses}: raise --high")
        lo, hi, notes = _bracket(known, low, high, criterion)
        pending = [v for v in started if v not in known and v not in stopped]
        if stop is not None:
            for v in pending:
                if v not in stopping and v not in (low, high) and not lo < v < hi:
                    stopping.add(v)
                    stop(v)
        result = CriticalResult(lo, hi, tuple(evaluations), batch, notes, criterion, "eager",
                                tuple(stopped))
        if on_round is not None:
            on_round(result)
        if not pending and low in known and high in known and hi - lo <= tol:
            return result
        # a stopping run frees its worker, but its value is not started again until it has
        # stopped (then it resumes from its checkpoint): it still cuts its gap meanwhile
        going = [v for v in pending if v not in stopping]
        new = eager_candidates(lo, hi, pending, tol, parallel - len(going), preferred)
        if new:
            batch += 1
            begin(new, batch)
        elif not pending:
            return result                           # the gap is below the values' resolution

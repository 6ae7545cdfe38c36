"""The flat coordinates of one explicit step, and what one attempted step returns.

Shared by the error-controlled integrators (:mod:`capswim.adaptive`'s
Bogacki-Shampine 3(2), :mod:`capswim.rkc`; docs/model.md section 7.8). The
layout is read off the state (which bodies it has, how many nodes), so an
integrator needs nothing of the problem for it. A
step advances ``y = (capsule nodes, squirmer centre, phi)`` relative to its
start, with the rotation ``R = exp([phi]_x) R_0`` and
``phi' = dexp^{-1}_phi(Omega) = Omega - phi x Omega / 2 + phi x (phi x Omega) / 12``
(Munthe-Kaas), so that any Runge-Kutta recursion applies and ``R`` stays a
rotation. Lengths in a_s, times in a_s/U0.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .stepper import State, rotation_exponential

__all__ = ["Layout", "Trial"]


# ---------------------------------------------------------------------------
# flat coordinates of a step
# ---------------------------------------------------------------------------

def _dexpinv(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``dexp^{-1}_phi(omega)`` to third order: ``omega - phi x omega / 2 + phi x (phi x omega) / 12``."""
    c = np.cross(phi, omega)
    return omega - 0.5 * c + np.cross(phi, c) / 12.0


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where each body's coordinates sit in the flat vector of a step: ``3 n_nodes``
    capsule coordinates, then (with a squirmer) its centre and ``phi``."""

    n_nodes: int            # capsule nodes (0 without a capsule)
    squirmer: bool

    @classmethod
    def of(cls, state: State) -> "Layout":
        """The layout of ``state``'s bodies."""
        nodes = state.capsule_nodes
        return cls(n_nodes=len(nodes) if nodes is not None else 0,
                   squirmer=state.squirmer_center is not None)

    def pack(self, state: State) -> np.ndarray:
        parts = []
        if self.n_nodes:
            parts.append(state.capsule_nodes.ravel())
        if self.squirmer:
            parts += [state.squirmer_center, np.zeros(3)]
        return np.concatenate(parts)

    def velocity(self, r, phi: np.ndarray | None) -> np.ndarray:
        """``dy/dt`` from rates ``r`` (``capsule_velocity``, ``U``, ``Omega``) at ``phi``."""
        parts = []
        if self.n_nodes:
            parts.append(r.capsule_velocity.ravel())
        if self.squirmer:
            parts += [r.U, r.Omega if phi is None else _dexpinv(phi, r.Omega)]
        return np.concatenate(parts)

    def phi(self, y: np.ndarray) -> np.ndarray | None:
        return y[-3:] if self.squirmer else None

    def state(self, start: State, y: np.ndarray, t: float, step: int) -> State:
        nodes = y[:3 * self.n_nodes].reshape(-1, 3) if self.n_nodes else None
        centre = rot = None
        if self.squirmer:
            centre = y[-6:-3].copy()
            rot = rotation_exponential(y[-3:]) @ start.squirmer_rotation
        return State(t, step, nodes, start.w_max, centre, rot)

    def error(self, e: np.ndarray, radius: float) -> float:
        """Displacement error (a_s): the largest of the capsule's RMS, the centre's and the surface's."""
        worst = 0.0
        if self.n_nodes:
            worst = float(np.sqrt((e[:3 * self.n_nodes] ** 2).sum() / self.n_nodes))
        if self.squirmer:
            worst = max(worst, float(np.linalg.norm(e[-6:-3])), radius * float(np.linalg.norm(e[-3:])))
        return worst


@dataclasses.dataclass(frozen=True, eq=False)
class Trial:
    """One attempted step: candidate ``state`` and its ``rates`` (None if it failed),
    ``error`` (scaled: accept if <= 1; inf on a failed check), ``rhs`` (evaluations
    spent) and ``reason`` (the failed check's message, else None)."""

    state: State | None
    rates: object | None
    error: float
    rhs: int
    reason: str | None = None

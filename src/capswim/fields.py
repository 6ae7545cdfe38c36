"""External fields: magnetic field protocols and background flows.

Magnetic steering (docs/model.md section 6). The squirmer carries a
magnetisation along its orientation ``e``; a field of amplitude ``A_m`` and
unit direction ``b(t)`` exerts the torque

    T_m = A_m e x b(t) = e x B(t),     B(t) = A_m b(t).

A protocol is a small frozen object called with the time ``t`` (units
``a_s / U0``) that returns ``B (3,)`` in torque units (``mu a_s^2 U0``), so
the torque is simply ``e x B``. Presets: no field, a static field switched on
at ``t_on``, a field rotating clockwise seen from ``+z``; any other protocol
wraps a Python function (:class:`CustomField`).

A freely rotating sphere of radius ``a`` under torque ``T`` turns at
``Omega = T / (8 pi mu a^3)``, so the orientation can follow a rotating field
only up to the step-out frequency ``omega_c = A_m / (8 pi mu a^3)``.

Background flows (docs/model.md section 4): ``u_inf(x)``, called with points
``(K, 3)``, returning velocities ``(K, 3)`` in ``U0``. Presets: none, and the
simple shear ``u_inf = gammadot (y, 0, 0)`` (flow along x, gradient along y,
vorticity along ``-z``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from .arguments import real

__all__ = [
    "NoField",
    "StaticField",
    "RotatingField",
    "CustomField",
    "magnetic_torque",
    "step_out_frequency",
    "NoFlow",
    "ShearFlow",
]


def _time(t):
    return real("t", t)


# ---------------------------------------------------------------------------
# magnetic field protocols (docs/model.md section 6)
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class NoField:
    """No magnetic field: ``B(t) = 0``."""

    def __call__(self, t: float) -> np.ndarray:
        """``B (3,)``, zero at every time."""
        _time(t)
        return np.zeros(3)


_DEFAULT_DIRECTION = (math.sqrt(3.0) / 2.0, 0.5, 0.0)


@dataclasses.dataclass(frozen=True)
class StaticField:
    """A uniform, constant field switched on at ``t_on`` (docs/model.md section 6).

    ``B(t) = 0`` for ``t < t_on`` and ``A_m b`` for ``t >= t_on``.

    Parameters
    ----------
    amplitude : float >= 0
        ``A_m`` in ``mu a_s^2 U0`` (paper 30).
    direction : (3,) float, nonzero
        Field direction ``b``; normalised on construction (stored as a tuple).
        Default ``(sqrt 3, 1, 0) / 2``.
    t_on : float
        Switch-on time in ``a_s / U0`` (default 15).
    """

    amplitude: float
    direction: tuple = _DEFAULT_DIRECTION
    t_on: float = 15.0

    def __post_init__(self):
        object.__setattr__(self, "amplitude", real("amplitude", self.amplitude, nonnegative=True))
        object.__setattr__(self, "t_on", real("t_on", self.t_on))
        b = np.asarray(self.direction, dtype=np.float64)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise ValueError(f"direction must be 3 finite numbers, got {self.direction!r}")
        norm = float(np.linalg.norm(b))
        if norm == 0.0:
            raise ValueError("direction must be a nonzero vector, got (0, 0, 0)")
        object.__setattr__(self, "direction", tuple(float(c) for c in b / norm))

    def __call__(self, t: float) -> np.ndarray:
        """``B (3,)`` at time ``t`` (torque units)."""
        if _time(t) < self.t_on:
            return np.zeros(3)
        return self.amplitude * np.array(self.direction)


@dataclasses.dataclass(frozen=True)
class RotatingField:
    """A field rotating in the x-y plane, clockwise seen from ``+z`` (docs/model.md section 6).

    ``B(t) = A_m (cos(omega t), -sin(omega t), 0)`` for ``t >= t_on`` (the
    phase is ``omega t``, absolute time, as in docs/model.md section 6), zero before. Its
    angular velocity is ``-omega e_z``.

    Parameters
    ----------
    amplitude : float >= 0
        ``A_m`` in ``mu a_s^2 U0`` (paper 40).
    omega : float
        Angular frequency ``omega_m`` in ``U0 / a_s`` (paper 0.2 - 50); a
        negative value turns the field counter-clockwise.
    t_on : float
        Switch-on time (default 0).
    """

    amplitude: float
    omega: float
    t_on: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "amplitude", real("amplitude", self.amplitude, nonnegative=True))
        object.__setattr__(self, "omega", real("omega", self.omega))
        object.__setattr__(self, "t_on", real("t_on", self.t_on))

    def __call__(self, t: float) -> np.ndarray:
        """``B (3,)`` at time ``t`` (torque units)."""
        t = _time(t)
        if t < self.t_on:
            return np.zeros(3)
        phase = self.omega * t
        return self.amplitude * np.array([math.cos(phase), -math.sin(phase), 0.0])


@dataclasses.dataclass(frozen=True)
class CustomField:
    """A user protocol: ``B(t) = func(t)``, in torque units (``A_m b(t)``).

    The value is checked at every call (shape ``(3,)``, finite) and a bad one
    raises ``ValueError`` naming the time. ``func`` must be a pure function of
    ``t`` (the integrator evaluates it at stage times, possibly more than once).

    Parameters
    ----------
    func : callable ``t -> (3,)``
    """

    func: Callable[[float], np.ndarray]

    def __post_init__(self):
        if not callable(self.func):
            raise ValueError(f"func must be callable t -> (3,), got {type(self.func).__name__}")

    def __call__(self, t: float) -> np.ndarray:
        """``B (3,)`` at time ``t`` (torque units)."""
        t = _time(t)
        value = self.func(t)
        try:
            B = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"func({t!r}) must return 3 real numbers, got {value!r}") from None
        if B.shape != (3,):
            raise ValueError(f"func({t!r}) must return shape (3,), got shape {B.shape}")
        if not np.all(np.isfinite(B)):
            raise ValueError(f"func({t!r}) returned non-finite values {B!r}")
        return B


def magnetic_torque(e, B) -> np.ndarray:
    """Magnetic torque on the squirmer, ``T_m = e x B`` (docs/model.md section 6).

    Parameters
    ----------
    e : (3,) float
        Squirmer orientation (unit vector, the magnetisation direction).
    B : (3,) float
        Field in torque units, ``A_m b`` (``mu a_s^2 U0``).

    Returns
    -------
    (3,) float64
        Torque in ``mu U0 a_s^2``; it turns ``e`` towards ``B``.
    """
    e = np.asarray(e, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if e.shape != (3,) or B.shape != (3,):
        raise ValueError(f"e and B must have shape (3,), got {e.shape} and {B.shape}")
    return np.cross(e, B)


def step_out_frequency(amplitude: float, radius: float = 1.0, mu: float = 1.0) -> float:
    """Step-out frequency ``omega_c = A_m / (8 pi mu a^3)`` of a free magnetic sphere.

    Below it a sphere alone in the fluid follows a rotating field in phase
    lag; above it the orientation slips. (The balance ``A_m sin(lag) =
    8 pi mu a^3 omega``.)

    Parameters
    ----------
    amplitude : float >= 0
        ``A_m`` (``mu a_s^2 U0`` in capswim units).
    radius : float > 0
        Sphere radius (``a_s``; default 1).
    mu : float > 0
        Viscosity (default 1).
    """
    amplitude = real("amplitude", amplitude, nonnegative=True)
    radius = real("radius", radius, positive=True)
    mu = real("mu", mu, positive=True)
    return amplitude / (8.0 * math.pi * mu * radius ** 3)


# ---------------------------------------------------------------------------
# background flows (docs/model.md section 4)
# ---------------------------------------------------------------------------

def _check_x(x):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"x must have shape (K, 3), got {x.shape}")
    return x


@dataclasses.dataclass(frozen=True)
class NoFlow:
    """No background flow: ``u_inf = 0``."""

    def __call__(self, x) -> np.ndarray:
        """``(K, 3)`` zeros for points ``x (K, 3)``."""
        return np.zeros_like(_check_x(x))

    @property
    def velocity_gradient(self) -> np.ndarray:
        """``(3, 3)`` zeros."""
        return np.zeros((3, 3))


@dataclasses.dataclass(frozen=True)
class ShearFlow:
    """Simple shear ``u_inf = gammadot (y, 0, 0)`` (docs/model.md section 4).

    Parameters
    ----------
    rate : float
        Shear rate ``gammadot`` in ``U0 / a_s``.
    """

    rate: float

    def __post_init__(self):
        object.__setattr__(self, "rate", real("rate", self.rate))

    def __call__(self, x) -> np.ndarray:
        """Velocities ``(K, 3)`` at points ``x (K, 3)`` (``U0``)."""
        x = _check_x(x)
        u = np.zeros_like(x)
        u[:, 0] = self.rate * x[:, 1]
        return u

    @property
    def velocity_gradient(self) -> np.ndarray:
        """``(3, 3)`` ``G[i, j] = du_i/dx_j``: ``rate`` at ``(0, 1)``, zero elsewhere."""
        G = np.zeros((3, 3))
        G[0, 1] = self.rate
        return G

"""The shared checks of the physics functions' arguments (one home for them).

Each check returns the value in the form the caller computes with (a
float, a contiguous float64 array, the :class:`~capswim.mesh.Mesh`) or
raises ``ValueError`` with one line that names the argument, the value and
what is allowed. Booleans are never numbers here. Checks specific to one
module (shapes tied to a mesh, a damage in [0, 1]) stay in that module.
"""

from __future__ import annotations

import math

import numpy as np

from .mesh import Mesh

__all__ = ["check_mesh", "check_points", "real", "positive"]


def check_mesh(name: str, mesh) -> Mesh:
    """``mesh`` itself if it is a :class:`~capswim.mesh.Mesh`."""
    if not isinstance(mesh, Mesh):
        raise ValueError(f"{name} must be a capswim.mesh.Mesh, got {type(mesh).__name__}")
    return mesh


def check_points(name: str, points) -> np.ndarray:
    """Finite points as a contiguous ``(K, 3) float64`` array."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (K, 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(points)


def _float(name: str, value, what: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what}, got {value!r}") from None


def real(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A finite real number, optionally ``> 0`` or ``>= 0``."""
    v = _float(name, value, "a real number")
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and not v > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonnegative and v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def positive(name: str, value, *, allow_inf: bool = False) -> float:
    """A number ``> 0``: finite, or also ``inf`` with ``allow_inf``."""
    v = _float(name, value, "a positive number")
    if not (v > 0.0) or (math.isinf(v) and not allow_inf):
        allowed = "> 0 (inf allowed)" if allow_inf else "finite and > 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return v

"""Diagnostics of a run: deformation, damage, volume and area drift, gaps.

Taylor deformation (docs/model.md section 10; Barthes-Biesel & Rallison 1981).
The capsule is replaced by the ellipsoid that has the same inertia tensor
as the homogeneous volume it encloses. The centred second-moment tensor

    M = integral_V (x - c)(x - c)^T dV

is computed exactly for the polyhedron by the divergence theorem, summing
the signed tetrahedra (origin, x0, x1, x2) of the outward faces:

    integral_tet x x^T dV = (V_t / 20) (sum_i x_i x_i^T + s s^T),  s = sum_i x_i

(the origin is the fourth vertex and contributes nothing). An ellipsoid of
semi-axes ``a_i`` has ``M = (V / 5) diag(a_i^2)`` in its principal frame, so
``a_i = sqrt(5 lambda_i / V)`` from the eigenvalues ``lambda_i`` of ``M``. In
the shear plane (x-y) the long and short axes ``L``, ``B`` come from the 2x2
x-y block of ``M``, ``D12 = (L - B) / (L + B)``, and the inclination is the
angle of the long axis to the flow direction x.

Units: lengths in the mesh's units (``a_s``), angles in degrees.
The membrane state from ``d_max`` is :func:`capswim.membrane.membrane_state`.
"""

from __future__ import annotations

import math

import numpy as np

from .closest import min_surface_distance
from .mesh import Mesh
from .arguments import check_mesh, positive

__all__ = [
    "volume_moments",
    "ellipsoid_axes",
    "taylor_deformation",
    "max_damage",
    "volume_drift",
    "VOLUME_DRIFT_WARNING",
    "drift_passed",
    "area_drift",
    "sphere_gap",
]


def volume_moments(mesh: Mesh):
    """Volume, centroid and centred second moments of the enclosed homogeneous volume.

    Exact for the polyhedron (divergence theorem on the tetrahedra from the
    origin, module docstring). The mesh must be closed and outward oriented.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    volume : float
        ``V > 0`` for an outward surface.
    centroid : (3,) float64
        ``c = (1/V) integral x dV``.
    moments : (3, 3) float64
        ``M = integral (x - c)(x - c)^T dV`` (length^5), symmetric.
    """
    mesh = check_mesh("mesh", mesh)
    x = mesh.nodes[mesh.faces]                                     # (M, 3, 3)
    vt = np.einsum("md,md->m", x[:, 0], np.cross(x[:, 1], x[:, 2])) / 6.0
    volume = float(vt.sum())
    if not volume > 0.0:
        raise ValueError(f"mesh must enclose a positive volume (closed, outward), got {volume!r}")
    s = x.sum(axis=1)                                              # (M, 3)
    centroid = (vt[:, None] * s).sum(axis=0) / 4.0 / volume
    raw = (np.einsum("m,mkd,mke->de", vt, x, x) + np.einsum("m,md,me->de", vt, s, s)) / 20.0
    moments = raw - volume * np.outer(centroid, centroid)
    return volume, centroid, 0.5 * (moments + moments.T)


def ellipsoid_axes(mesh: Mesh) -> np.ndarray:
    """Semi-axes of the ellipsoid with the mesh volume's inertia tensor, ``(3,)`` descending.

    ``a_i = sqrt(5 lambda_i / V)`` with ``lambda_i`` the eigenvalues of the
    centred second moments (:func:`volume_moments`). Exact for an ellipsoid;
    a sphere of radius R gives R three times.
    """
    volume, _, moments = volume_moments(mesh)
    lam = np.linalg.eigvalsh(moments)[::-1]
    return np.sqrt(5.0 * np.clip(lam, 0.0, None) / volume)


def taylor_deformation(mesh: Mesh):
    """Taylor deformation parameter and inclination in the shear plane.

    ``D12 = (L - B) / (L + B)`` with ``L >= B`` the semi-axes, in the x-y
    plane, of the ellipsoid that has the enclosed volume's inertia tensor
    (from the 2x2 x-y block of the centred second moments, module
    docstring); docs/model.md section 10 (small-deformation theory ``D12 ~
    (25/12) Ca_shear``, inclination 45 deg).

    Parameters
    ----------
    mesh : Mesh
        Closed, outward-oriented capsule surface.

    Returns
    -------
    D12 : float
        In [0, 1); 0 for a shape that is round in the x-y plane.
    inclination_deg : float
        Angle of the long axis to the x (flow) direction, counter-clockwise
        about +z, in degrees in (-90, 90]; 0 when ``L = B`` to a relative
        1e-12 of the moments (so that rounding noise picks no axis).
    """
    volume, _, moments = volume_moments(mesh)
    mxx, myy, mxy = moments[0, 0], moments[1, 1], moments[0, 1]
    mean = 0.5 * (mxx + myy)
    half_diff = math.hypot(0.5 * (mxx - myy), mxy)
    lam_long, lam_short = mean + half_diff, max(mean - half_diff, 0.0)
    L = math.sqrt(5.0 * lam_long / volume)
    B = math.sqrt(5.0 * lam_short / volume)
    D12 = (L - B) / (L + B)
    if half_diff <= 1e-12 * mean:          # round in the plane: no long axis
        return float(D12), 0.0
    angle = 0.5 * math.degrees(math.atan2(2.0 * mxy, mxx - myy))
    if angle <= -90.0:                     # atan2 = -pi exactly (rounding)
        angle += 180.0
    return float(D12), float(angle)


def max_damage(d) -> float:
    """``d_max = max_e d_e`` of the element damage ``d (M,)`` in [0, 1] (docs/model.md section 7).

    Feed it to :func:`capswim.membrane.membrane_state` for the state.
    """
    d = np.asarray(d, dtype=np.float64)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"d must be a non-empty (M,) array, got shape {d.shape}")
    if not np.all(np.isfinite(d)) or d.min() < 0.0 or d.max() > 1.0:
        raise ValueError("d must hold finite values in [0, 1]")
    return float(d.max())


#: ``|V / V_0 - 1|`` from which a run says that its volume drift biases it
#: (docs/model.md section 7.5): the flow conserves the volume, so the change is
#: quadrature error, and in a long head-on stall it inflates the capsule by tens
#: of per cent and raises the membrane's strains.
VOLUME_DRIFT_WARNING = 0.05


def drift_passed(v0: float | None, before: float | None, now: float | None) -> float | None:
    """``now / v0 - 1`` when the volume's relative change reaches
    :data:`VOLUME_DRIFT_WARNING` between the volumes ``before`` and ``now``
    (from below), else None (also when a volume is missing)."""
    if not v0 or before is None or now is None:
        return None
    change = now / v0 - 1.0
    return change if abs(before / v0 - 1.0) < VOLUME_DRIFT_WARNING <= abs(change) else None


def volume_drift(mesh: Mesh, v0: float) -> float:
    """Relative change of the enclosed volume, ``(V - v0) / v0`` (docs/model.md section 7).

    Parameters
    ----------
    mesh : Mesh
        The deformed capsule.
    v0 : float > 0
        Reference volume (of the initial mesh, not of the exact sphere).
    """
    return (check_mesh("mesh", mesh).volume - positive("v0", v0)) / float(v0)


def area_drift(mesh: Mesh, a0: float) -> float:
    """Relative change of the surface area, ``(A - a0) / a0``.

    Parameters
    ----------
    mesh : Mesh
    a0 : float > 0
        Reference area.
    """
    return (check_mesh("mesh", mesh).area - positive("a0", a0)) / float(a0)


def sphere_gap(center, radius: float, mesh: Mesh) -> float:
    """Gap between a sphere (the exact squirmer) and a triangulated surface.

    ``min_x |x - center| - radius`` over the surface (exact closest point,
    :func:`capswim.closest.min_surface_distance`). Negative when the
    surface cuts into the sphere. Unlike ``Repulsion.min_gap`` (from the
    squirmer's nodes, measured like the repulsion) it depends on neither the
    squirmer mesh nor ``repulsion.distance``: the ``surface_gap`` of every
    time-series row (docs/model.md section 5).

    Parameters
    ----------
    center : (3,) float
        Sphere centre (``x_g``).
    radius : float > 0
        Sphere radius (``a_s = 1``).
    mesh : Mesh
        The capsule.
    """
    center = np.asarray(center, dtype=np.float64)
    if center.shape != (3,) or not np.all(np.isfinite(center)):
        raise ValueError(f"center must be 3 finite numbers, got {center!r}")
    radius = positive("radius", radius)
    return min_surface_distance(center[None, :], check_mesh("mesh", mesh)) - radius

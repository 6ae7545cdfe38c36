"""The settings of the single-layer quadrature (``[numerics]`` of the configuration).

:class:`QuadratureSettings` holds its own defaults and the ranges it allows
(:data:`SINGULAR_POINTS_RANGE`, :data:`MAX_SUBDIVISION_RANGE`,
:data:`NEAR_SINGULAR_BLEND_RANGE`, :data:`OFF_SURFACE_RULES`), which the
configuration takes from here. Radii are in mean edge lengths of the surface
that sizes the near field.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["QuadratureSettings", "SINGULAR_POINTS_RANGE", "MAX_SUBDIVISION_RANGE",
           "NEAR_SINGULAR_BLEND_RANGE", "OFF_SURFACE_RULES"]

#: The allowed ranges of ``singular_points`` and ``max_subdivision`` (the
#: configuration's ``[numerics]`` takes them, and the defaults, from here).
SINGULAR_POINTS_RANGE = (2, 32)
MAX_SUBDIVISION_RANGE = (0, 12)
#: The allowed range of ``near_singular_blend``: ``lo <= b < hi`` (half open:
#: ``b = 1`` would blend from the target itself, and ``b = 0`` is no blend).
NEAR_SINGULAR_BLEND_RANGE = (0.0, 1.0)

#: The rules at off-surface targets (``QuadratureSettings.off_surface``).
OFF_SURFACE_RULES = ("corrected", "gauss")


@dataclasses.dataclass(frozen=True)
class QuadratureSettings:
    """Numerical settings of the single-layer quadrature (``[numerics]`` in the config).

    near_field_radius : float
        Radius, in mean edge lengths, of the triangles around an on-surface
        node that take the 7-point rule instead of point forces.
    near_singular_radius : float
        Radius, in mean edge lengths, of the triangles around an off-surface
        target that are integrated by adaptive subdivision.
    near_singular_blend : float
        Fraction ``b`` in ``[0, 1)`` of that radius ``R`` over which each
        triangle's correction is blended out (docs/model.md section 4.6):
        weight 1 for a centroid distance ``d <= R (1 - b)``, 0 at ``d >= R``,
        the C1 smoothstep ``s^2 (3 - 2 s)``, ``s = (R - d) / (b R)``, between
        them; 0 (the default): every listed triangle fully corrected.
    singular_points : int
        Gauss-Legendre points along the angular direction of the Duffy rule.
    max_subdivision : int
        Depth limit of the adaptive subdivision.
    subdivision_ratio : float
        A piece is a leaf once its size is below this times its distance.
    off_surface : {"corrected", "gauss"}
        The rule at off-surface targets (:func:`target_correction`): the
        near-singular triangles by adaptive subdivision (``"corrected"``), or
        every triangle by the plain 7-point Gauss rule, with no near-singular
        treatment (``"gauss"``: the subdivision depth is 0).
    """

    near_field_radius: float = 2.0
    near_singular_radius: float = 3.0
    near_singular_blend: float = 0.0
    singular_points: int = 8
    max_subdivision: int = 8
    subdivision_ratio: float = 1.0
    off_surface: str = "corrected"

    @property
    def off_surface_depth(self) -> int:
        """The subdivision depth at off-surface targets: 0 for the plain Gauss rule."""
        return 0 if self.off_surface == "gauss" else int(self.max_subdivision)

    def __post_init__(self):
        for name in ("near_field_radius", "near_singular_radius"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        b, (lo, hi) = self.near_singular_blend, NEAR_SINGULAR_BLEND_RANGE
        if not (np.isfinite(b) and lo <= b < hi):
            raise ValueError(f"near_singular_blend must be a finite number in [{lo:g}, {hi:g}), "
                             f"got {b!r}")
        for name, (lo, hi) in (("singular_points", SINGULAR_POINTS_RANGE),
                               ("max_subdivision", MAX_SUBDIVISION_RANGE)):
            if not (lo <= int(getattr(self, name)) <= hi):
                raise ValueError(f"{name} must be in {lo}..{hi}, got {getattr(self, name)!r}")
        if not (np.isfinite(self.subdivision_ratio) and self.subdivision_ratio > 0):
            raise ValueError(f"subdivision_ratio must be > 0, got {self.subdivision_ratio!r}")
        if self.off_surface not in OFF_SURFACE_RULES:
            raise ValueError(f"off_surface must be one of {OFF_SURFACE_RULES}, "
                             f"got {self.off_surface!r}")

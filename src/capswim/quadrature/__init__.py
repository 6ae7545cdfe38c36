"""Singular and near-singular quadrature of the single layer (docs/model.md section 4).

The single layer of a P1 density ``f`` (force per area exerted on the fluid)
over a triangulated surface S is

    u(x) = 1/(8 pi mu) integral_S J(x - y) f(y) dS_y,   J(r) = I/|r| + r r^T/|r|^3.

It is evaluated as a far field of nodal point forces ``F_j = f_j w_j`` (fast
Stokeslet sum, :mod:`capswim.kernels`) plus, for the triangles close to a
target, a correction that replaces their point-force contribution by an
accurate integral of the linearly interpolated density:

- singular (target at a corner of the triangle, the one-ring of an
  on-surface node): Duffy's transformation about that corner,
  ``y = P0 + u (P1 - P0 + v (P2 - P1))``, which turns ``J dS`` into the smooth
  ``2 A J(s(v)) du dv``; the density is linear in ``u`` so the ``u`` integral
  is exact, and ``v`` takes an n-point Gauss-Legendre rule;
- near field of an on-surface node (triangles within ``near_field_radius``
  mean edges): the 7-point degree-5 Gauss rule on each triangle;
- near-singular (an off-surface target within ``near_singular_radius``
  mean edges): adaptive subdivision of the triangle into four until each
  piece is smaller than ``subdivision_ratio`` times its distance to the
  target, then the 7-point rule on each piece.

Each correction subtracts exactly what the far field added for the same
triangle: the triangle's share ``w_{t,a}`` of each corner weight, with
``w_j = sum_t w_{t,j}`` (barycentric thirds or mixed Voronoi shares,
docs/model.md section 7.7), so nothing is counted twice.

All lengths in the caller's units; ``mu`` the viscosity. The functions here
return velocities *without* the background flow.

The package, by topic: :mod:`.settings` (:class:`QuadratureSettings`),
:mod:`.rules` (the 7-point and Gauss-Legendre rules, ``J f``, the corner
shares), :mod:`.neighbours` (which triangles take which rule),
:mod:`.singular` (the on-surface correction), :mod:`.near_singular` (the
off-surface correction), :mod:`.matrix` (the dense on-surface operator) and
:mod:`.layer` (:func:`single_layer`, far field plus corrections). This
module is their facade: the names other modules use are imported from here.
"""

from .layer import single_layer
from .matrix import single_layer_matrix
from .near_singular import blend_weights, target_correction, target_correction_direct
from .neighbours import SelfPlan, near_pairs, self_plan
from .rules import GAUSS7_BARY, GAUSS7_WEIGHTS, corner_shares, nodal_weights
from .settings import (MAX_SUBDIVISION_RANGE, NEAR_SINGULAR_BLEND_RANGE, OFF_SURFACE_RULES,
                       SINGULAR_POINTS_RANGE, QuadratureSettings)
from .singular import self_correction

__all__ = [
    "QuadratureSettings",
    "SINGULAR_POINTS_RANGE",
    "MAX_SUBDIVISION_RANGE",
    "NEAR_SINGULAR_BLEND_RANGE",
    "OFF_SURFACE_RULES",
    "SelfPlan",
    "self_plan",
    "corner_shares",
    "nodal_weights",
    "self_correction",
    "target_correction",
    "target_correction_direct",
    "blend_weights",
    "near_pairs",
    "single_layer",
    "single_layer_matrix",
    "GAUSS7_BARY",
    "GAUSS7_WEIGHTS",
]

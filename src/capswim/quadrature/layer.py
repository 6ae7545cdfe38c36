"""The single layer: the far field of nodal point forces plus the corrections.

:func:`single_layer` is the operator the physics calls: on a surface's own
nodes (the singular and near-field corrections, :mod:`.singular`) or at
off-surface targets (the near-singular correction, :mod:`.near_singular`),
with the far field summed by :mod:`capswim.kernels`.
"""

from __future__ import annotations

import contextlib

import numpy as np

from ..kernels import stokeslet_sum
from ..mesh import Mesh
from ..arguments import check_mesh
from .near_singular import target_correction
from .neighbours import SelfPlan, near_pairs, self_plan
from .rules import corner_shares, nodal_weights
from .settings import QuadratureSettings
from .singular import self_correction

__all__ = ["single_layer"]


def _check_density(mesh, density):
    density = np.asarray(density, dtype=np.float64)
    if density.shape != (mesh.n_nodes, 3):
        raise ValueError(f"density must have shape ({mesh.n_nodes}, 3), got {density.shape}")
    if not np.all(np.isfinite(density)):
        raise ValueError("density contains NaN or infinite values")
    return density


def _reference_of(mesh: Mesh, reference: Mesh | None) -> Mesh:
    """The mesh whose geometry sizes the near-field lists: ``reference`` or ``mesh`` itself."""
    if reference is None:
        return mesh
    check_mesh("reference", reference)
    if reference.faces.shape != mesh.faces.shape or not (
            reference.topology is mesh.topology or np.array_equal(reference.faces, mesh.faces)):
        raise ValueError("reference must have the faces of mesh (the same surface undeformed)")
    return reference


def _part(clock, name: str):
    return clock.part(name) if clock is not None else contextlib.nullcontext()


def single_layer(mesh: Mesh, density, targets=None, *, mu: float = 1.0,
                 weights: str = "barycentric", plan: SelfPlan | None = None,
                 settings: QuadratureSettings = QuadratureSettings(), pairs=None,
                 reference: Mesh | None = None, clock=None,
                 precision: str = "float64", far_field=None) -> np.ndarray:
    """Velocity induced by the single layer of a P1 density (docs/model.md section 4).

    ``u(x) = 1/(8 pi mu) int_S J(x - y) f(y) dS_y``.

    Parameters
    ----------
    mesh : Mesh
        The source surface.
    density : (N, 3) float64
        Force per area exerted on the fluid at the nodes (P1 over the faces).
    targets : (K, 3) float64, optional
        Evaluation points off the surface (inside, outside, or close to it);
        the surface's own nodes when omitted (singular evaluation).
    mu : float
        Viscosity.
    weights : {"barycentric", "mixed"}
        Nodal weights of the far-field point forces ``F_j = f_j w_j``:
        barycentric thirds (the exact P1 integral) or mixed Voronoi areas
        (the membrane, whose density is nodal force over mixed area, so that
        the point forces are the nodal forces themselves).
    plan : SelfPlan, optional
        Prebuilt on-surface neighbour lists (:func:`self_plan`); when omitted,
        the plan of ``reference`` (cached on that mesh, built on first use).
    settings : QuadratureSettings
    pairs : (ptr, faces), optional
        Prebuilt near-singular lists for ``targets`` (:func:`near_pairs`).
    reference : Mesh, optional
        The same surface (same faces) in the geometry that sizes the near
        field: the on-surface lists are built from it and the near-singular
        radius (and the radius ``near_singular_blend`` blends across) is
        ``near_singular_radius`` times its mean edge. Pass a
        deforming body's reference mesh (the lists are then Lagrangian and
        the radii do not follow the deformation); default ``mesh`` itself.
    clock : capswim.timing.Clock, optional
        Receives the wall time of the far-field sum (``"far_field"``) and of
        the corrections with their neighbour lists (``"corrections"``).
    precision : {"float64", "mixed"}
        Precision of the far-field sum (:func:`capswim.kernels.stokeslet_sum`);
        the corrections are always float64.
    far_field : callable, optional
        The far-field sum, called as ``far_field(sources, forces, targets,
        mu=mu)`` like :func:`capswim.kernels.stokeslet_sum`: a problem's
        :class:`capswim.kernels.FarField` with its backend and precision
        (``precision`` is then not used); default the CPU sum.

    Returns
    -------
    (N, 3) or (K, 3) float64 velocity.
    """
    check_mesh("mesh", mesh)
    density = _check_density(mesh, density)
    if not (np.isfinite(mu) and mu > 0):
        raise ValueError(f"mu must be a positive finite number, got {mu!r}")
    sized = _reference_of(mesh, reference)
    shares = corner_shares(mesh, weights)
    forces = density * nodal_weights(mesh, weights)[:, None]
    if targets is None:
        if plan is None:
            plan = self_plan(sized, near_field_radius=settings.near_field_radius)
        with _part(clock, "far_field"):
            u = (stokeslet_sum(mesh.nodes, forces, mu=mu, precision=precision) if far_field is None
                 else far_field(mesh.nodes, forces, mu=mu))
        with _part(clock, "corrections"):
            corr = self_correction(mesh, density, shares, plan, settings)
        return u + corr / (8.0 * np.pi * mu)
    targets = np.asarray(targets, dtype=np.float64)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets must have shape (K, 3), got {targets.shape}")
    if not np.all(np.isfinite(targets)):
        raise ValueError("targets contain NaN or infinite values")
    with _part(clock, "far_field"):
        u = (stokeslet_sum(mesh.nodes, forces, targets, mu=mu, precision=precision)
             if far_field is None else far_field(mesh.nodes, forces, targets, mu=mu))
    with _part(clock, "corrections"):
        radius = settings.near_singular_radius * sized.mean_edge_length
        if pairs is None:
            pairs = near_pairs(mesh, targets, radius)
        # the blend's radius is the list's (docs/model.md section 4.6)
        corr = target_correction(mesh, density, shares, targets, settings, pairs, radius=radius)
    return u + corr / (8.0 * np.pi * mu)

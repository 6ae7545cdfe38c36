"""The warnings capswim shows its users about a run: their sentences, made on the top floor.

The physics modules return numbers (:func:`capswim.contact.node_edge_ratio`,
:func:`capswim.diagnostics.drift_passed`); the sentences that explain them,
name the configuration keys to change and point to the docs are made here,
for a run's log (:mod:`capswim.session`) and a study's summary
(:mod:`capswim.studies.results`).
"""

from __future__ import annotations

from .contact import NODE_DISTANCE_EDGE_RATIO, node_edge_ratio

__all__ = ["node_distance_note", "drift_warning"]


def node_distance_note(distance: str, capsule: tuple[int, float],
                       squirmer: tuple[int, float]) -> str | None:
    """The warning for node-to-node repulsion on a capsule mesh coarser than the squirmer's.

    ``capsule`` and ``squirmer`` are ``(icosphere level, radius)``. None unless
    ``distance`` is "nodes" and the edge ratio (:func:`capswim.contact.node_edge_ratio`)
    is above :data:`capswim.contact.NODE_DISTANCE_EDGE_RATIO` (the paper preset's levels
    (5, 3): 1.0).
    """
    ratio = node_edge_ratio(capsule, squirmer)
    if distance != "nodes" or ratio <= NODE_DISTANCE_EDGE_RATIO:
        return None
    (lc, _), (ls, _) = capsule, squirmer
    return (f"repulsion.distance = \"nodes\" on a capsule mesh (level {lc}) whose triangles are "
            f"{ratio:.2g} times the squirmer's (level {ls}): squirmer nodes over the middles of "
            f"capsule triangles meet almost no normal repulsion, so the squirmer can come much "
            f"closer to the membrane than min_gap says (the surface_gap column shows it; "
            f"docs/model.md section 5); repulsion.distance = \"surface\" or \"sphere\" holds "
            f"the gap on any mesh")


def drift_warning(change: float, t: float | None = None) -> str:
    """The sentence that flags a relative volume change ``change`` (at time ``t``)."""
    when = "" if t is None else f" at t = {t:.6g}"
    return (f"the enclosed volume has changed by {100 * change:+.1f} %{when}; the flow conserves "
            f"it, so this is quadrature error (docs/model.md section 7.5) and it biases the "
            f"deformation and the damage; numerics.volume_correction = true removes it")

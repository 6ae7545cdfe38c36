"""What a state shows: its time-series row and its surface snapshot.

Pure functions of a :class:`capswim.stepper.Problem`, a
:class:`capswim.stepper.State` and the state's
:class:`capswim.stepper.Evaluation` (the velocities, loads and damage evaluated
at that state, with the state's capsule mesh, whose cached geometry the
diagnostics reuse; the arguments are named ``rates``, as the integrators name
what they are given). The row's columns are :data:`capswim.io.TIMESERIES_COLUMNS`
(docs/model.md sections 7 and 10); the snapshot is what
:func:`capswim.io.write_snapshot` writes.
"""

from __future__ import annotations

import numpy as np

from . import diagnostics

__all__ = ["observe", "snapshot"]


_SQUIRMER_COLUMNS = ("x", "y", "z", "ex", "ey", "ez", "Ux", "Uy", "Uz", "Ox", "Oy", "Oz")
_CAPSULE_COLUMNS = ("d_max", "w_max", "min_gap", "volume", "area", "D12", "cx", "cy", "cz",
                    "inclination_deg", "volume_change", "damaged_fraction")


def observe(problem, state, rates) -> dict[str, float]:
    """One time-series row at ``state`` from its ``rates`` (docs/model.md sections 7, 10).

    NaN for the columns of an absent body (``d_max`` is 0 without a capsule).
    """
    row = {"t": state.t}
    if problem.squirmer is not None:
        x, e = state.squirmer_center, state.squirmer_rotation[:, 0]
        U, Omega = rates.U, rates.Omega
        row.update(x=x[0], y=x[1], z=x[2], ex=e[0], ey=e[1], ez=e[2],
                   Ux=U[0], Uy=U[1], Uz=U[2], Ox=Omega[0], Oy=Omega[1], Oz=Omega[2])
    else:
        row.update(dict.fromkeys(_SQUIRMER_COLUMNS, float("nan")))
    cap = problem.capsule
    if cap is not None:
        mesh = rates.capsule_mesh
        d12, incl = diagnostics.taylor_deformation(mesh)
        c = mesh.centroid
        row.update(d_max=diagnostics.max_damage(cap.local_damage(state.w_max)),
                   w_max=float(state.w_max.max()),
                   min_gap=rates.min_gap, volume=mesh.volume, area=mesh.area, D12=d12,
                   cx=c[0], cy=c[1], cz=c[2], inclination_deg=incl,
                   volume_change=diagnostics.volume_drift(mesh, cap.volume0),
                   damaged_fraction=float(np.mean(rates.damage > 0)))
    else:
        row.update(dict.fromkeys(_CAPSULE_COLUMNS, float("nan")), d_max=0.0)
    row.update(repulsion_force=rates.repulsion_force, multiplier=rates.multiplier,
               surface_gap=_surface_gap(problem, state, rates))
    return {k: float(v) for k, v in row.items()}


def _surface_gap(problem, state, rates) -> float:
    """Gap between the squirmer's sphere and the capsule's triangulated surface (``a_s``;
    NaN without both bodies): the true clearance, which ``min_gap`` overstates where
    ``repulsion.distance = "nodes"`` lets a squirmer node sit between capsule nodes
    (docs/model.md section 5)."""
    if problem.squirmer is None or problem.capsule is None:
        return float("nan")
    return diagnostics.sphere_gap(state.squirmer_center, problem.squirmer.radius,
                                  rates.capsule_mesh)


def snapshot(problem, state, rates) -> dict:
    """Surface fields at ``state`` for ParaView (see the run directory docs)."""
    snap = {}
    cap = problem.capsule
    if cap is not None:
        point_data = {"velocity": rates.capsule_velocity, "load": rates.capsule_load}
        w_max = state.w_max
        if cap.damage_at == "nodes":     # the history at the nodes; per element, its mean
            point_data.update(damage=cap.local_damage(w_max), w_max=w_max)
            w_max = cap.per_element(w_max)
        snap["capsule"] = {
            "points": state.capsule_nodes.copy(), "cells": cap.reference.faces,
            "cell_data": {"damage": rates.damage, "strain_energy": rates.w_nh, "w_max": w_max},
            "point_data": point_data,
        }
    sq = problem.squirmer
    if sq is not None:
        snap["squirmer"] = {
            "points": sq.lab_nodes(state.squirmer_center, state.squirmer_rotation),
            "cells": sq.body_mesh.faces,
            "point_data": {"velocity": rates.squirmer_velocity, "traction": rates.squirmer_density},
        }
    return snap

"""Compatibility module: the figures of studies now live in :mod:`capswim.plots`
(:mod:`capswim.plots.studies`, :mod:`capswim.plots.run`, :mod:`capswim.plots.drawing`)
and ``capswim plot`` in :mod:`capswim.cli`. Every public name is re-exported here."""

from .cli import add_plot_parser
from .plots import (STATE_STYLE, axis_label, critical_marks, critical_plot, damage_fields,
                    damage_histories, phase_diagram, phase_points, plot_directory, plot_sweep,
                    trajectories, view_towards_damage)

__all__ = [
    "STATE_STYLE", "axis_label", "plot_directory", "phase_points", "phase_diagram",
    "critical_marks", "view_towards_damage", "damage_histories", "trajectories",
    "damage_fields", "critical_plot", "plot_sweep", "add_plot_parser",
]

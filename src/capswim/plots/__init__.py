"""Figures from run, sweep and critical-search directories (never from live state).

- :mod:`~capswim.plots.run`: the figures of one run (trajectory, ``d_max(t)``,
  the damaged capsule; :func:`plot_run`) and its damage fields at chosen times;
- :mod:`~capswim.plots.studies`: phase diagrams, damage histories and
  trajectories of several runs, critical searches; :func:`plot_directory`
  (``capswim plot DIR``) for any directory;
- :mod:`~capswim.plots.movie`: the movie of a run (:func:`write_movie`,
  ``capswim movie RUN_DIR``);
- :mod:`~capswim.plots.surface`: the damage maps (the colour scale fitted to a
  run, the (x, y), (y, z) and oblique cutaway views, the patch outline);
- :mod:`~capswim.plots.drawing`: what they share (state styles, axis labels
  with units, figures and saving, the damage colours and view).
"""

from .drawing import (STATE_STYLE, axis_label, cross_section, field_directions, opposite_view,
                      save_figure, view_towards_damage)
from .run import (capsule_figure, damage_fields, damage_fields_figure, damage_figure, plot_run,
                  trajectory_figure)
from .movie import write_movie
from .studies import (critical_marks, critical_plot, damage_histories, phase_diagram, phase_points,
                      plot_directory, plot_sweep, trajectories)

__all__ = [
    "plot_run", "trajectory_figure", "damage_figure", "capsule_figure", "save_figure",
    "STATE_STYLE", "axis_label", "view_towards_damage", "damage_fields", "damage_fields_figure",
    "opposite_view", "cross_section", "field_directions",
    "phase_points", "phase_diagram", "critical_marks", "damage_histories", "trajectories",
    "critical_plot", "plot_sweep", "plot_directory", "write_movie",
]

"""capswim: an elastic capsule damaged by a squirmer swimming inside it, in Stokes flow.

The public API, re-exported explicitly (see the modules for the details):

- geometry: :func:`icosphere`, :class:`Mesh`;
- membrane: :func:`membrane_forces`, :func:`membrane_reference`, the damage law;
  bending: :func:`bending_forces`, :func:`helfrich_energy`;
- flow: :func:`single_layer` (the single-layer Stokes operator), :func:`stokeslet_sum`;
- squirmer: :func:`make_squirmer`;
- contact and fields: :func:`repulsion`, the magnetic protocols, :class:`ShearFlow`;
- runs: :func:`load_config`, :func:`run`, :func:`make_problem` (with
  :func:`capswim.stepper.rates` and :func:`capswim.stepper.step`), :func:`plot_run`;
- studies: :func:`load_sweep`, :func:`run_sweep`, :func:`find_critical` (on Dask).
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("capswim")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .bending import bending_force_density, bending_forces, helfrich_energy
from .config import Config, ConfigError, config_from_dict, config_to_toml, load_config
from .closest import inside, nearest_points_on_surface, winding_number
from .contact import Repulsion, repulsion
from .diagnostics import max_damage, taylor_deformation
from .fields import (CustomField, NoField, NoFlow, RotatingField, ShearFlow, StaticField,
                     magnetic_torque, step_out_frequency)
from .kernels import stokeslet_sum, stokeslet_sum_direct
from .membrane import (damage, membrane_energy, membrane_forces, membrane_reference,
                       membrane_state, update_history)
from .mesh import Mesh, Topology, icosphere
from .quadrature import QuadratureSettings, single_layer
from .run import RunFailed, RunResult, run
from .squirmer import Squirmer, make_squirmer
from .stepper import Evaluation, NumericalError, Problem, State, make_problem
from .studies import (BracketError, SweepError, critical_search, find_critical, load_sweep,
                      run_sweep)

__all__ = [
    "__version__",
    "Mesh", "Topology", "icosphere",
    "membrane_forces", "membrane_reference", "membrane_energy", "damage", "update_history",
    "membrane_state", "bending_forces", "bending_force_density", "helfrich_energy",
    "single_layer", "QuadratureSettings", "stokeslet_sum", "stokeslet_sum_direct",
    "Squirmer", "make_squirmer",
    "repulsion", "Repulsion", "nearest_points_on_surface", "winding_number", "inside",
    "NoField", "StaticField", "RotatingField", "CustomField", "magnetic_torque",
    "step_out_frequency", "NoFlow", "ShearFlow",
    "taylor_deformation", "max_damage",
    "Config", "ConfigError", "load_config", "config_from_dict", "config_to_toml",
    "run", "RunResult", "RunFailed", "make_problem", "Problem", "Evaluation", "State", "NumericalError",
    "load_sweep", "run_sweep", "find_critical", "critical_search", "SweepError", "BracketError",
]


def plot_run(run_dir):
    """Figures of a run directory (trajectory, d_max(t), capsule); see :func:`capswim.plots.plot_run`."""
    from .plots import plot_run as _plot_run      # matplotlib is imported only when plotting
    return _plot_run(run_dir)


__all__.append("plot_run")

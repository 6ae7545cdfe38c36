"""Run configuration: TOML parsed strictly into frozen, typed parameter objects.

A configuration has seven sections (``capsule``, ``squirmer``, ``repulsion``,
``field``, ``flow``, ``run``, ``numerics``) and an optional top-level
``preset`` key. Every value is resolved in this order, later winning:

1. the built-in defaults (:data:`DEFAULTS`),
2. the preset (:data:`PRESETS`; ``quick`` unless told otherwise), which sets
   the mesh levels, the contact law, and the time-stepping and output intervals,
3. the TOML file,
4. ``--set section.key=value`` overrides.

The merged values are then checked once, at the boundary; a bad one raises
:class:`ConfigError`, whose message names the key, the value and what is
allowed. Units (docs/model.md section 1): lengths by the squirmer radius
``a_s``, velocities by the free-swimming speed ``U0``, viscosity ``mu = 1``;
so time is in ``a_s / U0`` and the membrane shear modulus is ``G_s = 1 / Ca``.

The package, by topic: :mod:`.keys` (the key table: every key once, with its
type, range, default, unit, meaning and the presets that set it; the
dataclasses, :data:`SCHEMA`, :data:`DEFAULTS`, :data:`PRESETS` and the tables
of docs/config.md come from it), :mod:`.params` (the parameter objects),
:mod:`.presets` (the presets and the resolution order), :mod:`.parse` (TOML
and ``--set`` in, checks, TOML out) and :mod:`.reference` (the tables of
docs/config.md, written from the key table). This module is their facade.
The user-facing reference of every key is ``docs/config.md``.
"""

from .keys import (DEFAULTS, KEYS, LENGTH_RANGE, PRESET, SCALE_RANGE, SCHEMA, SECTIONS,
                   VECTOR_LENGTH_RANGE, Key, Rule)
from .params import (MIN_START_GAP, CapsuleParams, Config, FieldParams, FlowParams,
                     NumericsParams, RepulsionParams, RunParams, SquirmerParams)
from .parse import (ConfigError, check_backend, config_from_dict, config_to_dict, config_to_toml,
                    load_config, parse_override)
from .presets import DEFAULT_PRESET, PRESET_NAMES, PRESETS

__all__ = [
    "check_backend",
    "ConfigError",
    "CapsuleParams",
    "SquirmerParams",
    "RepulsionParams",
    "FieldParams",
    "FlowParams",
    "RunParams",
    "NumericsParams",
    "Config",
    "Key",
    "Rule",
    "KEYS",
    "PRESET",
    "SECTIONS",
    "SCHEMA",
    "DEFAULTS",
    "PRESETS",
    "PRESET_NAMES",
    "DEFAULT_PRESET",
    "MIN_START_GAP",
    "SCALE_RANGE",
    "LENGTH_RANGE",
    "VECTOR_LENGTH_RANGE",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "config_to_toml",
    "parse_override",
]

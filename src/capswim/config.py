"""Run configuration: TOML parsed strictly into frozen, typed parameter objects.

A configuration has seven sections (``capsule``, ``squirmer``, ``repulsion``,
``field``, ``flow``, ``run``, ``numerics``) and an optional top-level
``preset`` key. Every value is resolved in this order, later winning:

1. the built-in defaults (:data:`DEFAULTS`),
2. the preset (:data:`PRESETS`; ``quick`` unless told otherwise), which sets
   the mesh levels and the time-stepping and output intervals,
3. the TOML file,
4. ``--set section.key=value`` overrides.

The merged values are then checked once, here, at the boundary: unknown
sections or keys (with a suggestion for typos), wrong types and out-of-range
values raise :class:`ConfigError`, whose message names the key, the value and
what is allowed. Nothing deeper in capswim guesses.

Units (docs/model.md section 1): lengths by the squirmer radius ``a_s``,
velocities by the free-swimming speed ``U0``, viscosity ``mu = 1``; so time is
in ``a_s / U0`` and the membrane shear modulus is ``G_s = 1 / Ca``. The values
are stored as written (vectors unnormalised, so that a config written with
:func:`config_to_toml` reads back equal); the derived quantities the physics
needs are properties and methods of the parameter objects.

The user-facing reference of every key is ``docs/config.md``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

import tomli_w

from .quadrature import MAX_SUBDIVISION_RANGE, SINGULAR_POINTS_RANGE, QuadratureSettings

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
    "DEFAULTS",
    "PRESETS",
    "DEFAULT_PRESET",
    "MIN_START_GAP",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "config_to_toml",
    "parse_override",
]


class ConfigError(ValueError):
    """A configuration that cannot be used: the message names the key, the value and what is allowed."""


#: Smallest clearance ``a_c - (|x_g| + a_s)`` (in ``a_s``) between the squirmer
#: and the undeformed capsule at t = 0 (docs/model.md section 1: "fits inside the
#: capsule with a gap"). With a_c = 4, a_s = 1 it admits |theta_deg| <= 46.4688.
MIN_START_GAP = 0.1

DEFAULT_PRESET = "quick"


# ---------------------------------------------------------------------------
# parameter objects
# ---------------------------------------------------------------------------

Vec3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class CapsuleParams:
    """The elastic capsule (docs/model.md section 2).

    ``radius`` a_c of the stress-free sphere (a_s); ``mesh_level`` L of the
    icosphere; ``Ca = mu U0 / G_s``; ``bending = E_b / (G_s l^2)`` with the
    length ``l`` named by ``bending_length``: "squirmer" (``a_s``, the default)
    or "capsule" (``a_c``);
    ``bending_scheme``: "cotangent" (the default), "fit" or "subdivision"
    (docs/model.md section 2.5);
    ``law``: "neo-hookean" or "skalak", with the Skalak area-dilatation
    parameter ``skalak_C``;
    ``damage_threshold = Y_D / G_s``; ``damage_hardening = Y_C / G_s``;
    ``rupture_damage``: the state is "ruptured" once ``d_max`` reaches it;
    ``damage_at``: where the damage law is evaluated, "elements" (each P1 element from its
    own energy, the default) or "nodes" (each node from the area-weighted energy of its
    elements; docs/model.md section 2.3).
    """

    enabled: bool
    radius: float
    mesh_level: int
    Ca: float
    bending: float
    bending_scheme: str
    law: str
    skalak_C: float
    damage_threshold: float
    damage_hardening: float
    rupture_damage: float
    bending_length: str = "squirmer"
    damage_at: str = "elements"

    @property
    def shear_modulus(self) -> float:
        """G_s = 1 / Ca in code units (mu = U0 = a_s = 1)."""
        return 1.0 / self.Ca

    @property
    def bending_modulus(self) -> float:
        """E_b = bending * G_s * l^2: ``bending / Ca`` with ``l = a_s = 1`` (the length
        unit), ``bending * a_c^2 / Ca`` with ``bending_length = "capsule"``."""
        length = self.radius if self.bending_length == "capsule" else 1.0
        return self.bending * length ** 2 / self.Ca

    @property
    def damage_threshold_energy(self) -> float:
        """Y_D = damage_threshold * G_s: energy per reference area where damage starts."""
        return self.damage_threshold * self.shear_modulus

    @property
    def damage_hardening_energy(self) -> float:
        """Y_C = damage_hardening * G_s: energy per reference area from onset to full damage."""
        return self.damage_hardening * self.shear_modulus


@dataclasses.dataclass(frozen=True)
class SquirmerParams:
    """The squirmer (docs/model.md section 3).

    ``radius`` a_s (1 in the reference setting); ``B1`` first slip mode
    (U0 = 2 B1 / 3, so B1 = 1.5 swims at speed 1); ``beta = B2 / B1``
    (< 0 pusher, 0 neutral, > 0 puller); ``theta_deg`` incidence angle that
    places the start at ``(0, a_c sin(theta), 0)``; ``position`` an explicit
    start (overrides ``theta_deg``) or None; ``orientation`` e(0), any
    non-zero vector (normalised by :meth:`Config.initial_orientation`).
    """

    enabled: bool
    radius: float
    mesh_level: int
    B1: float
    beta: float
    theta_deg: float
    position: Vec3 | None
    orientation: Vec3

    @property
    def B2(self) -> float:
        """Second slip mode B2 = beta * B1."""
        return self.beta * self.B1

    @property
    def swimming_speed(self) -> float:
        """Free-swimming speed 2 B1 / 3 (docs/model.md section 3)."""
        return 2.0 * self.B1 / 3.0


@dataclasses.dataclass(frozen=True)
class RepulsionParams:
    """Short-range repulsion between squirmer and membrane (docs/model.md section 5).

    ``F = alpha1 alpha2 exp(-alpha2 r) / (1 - exp(-alpha2 r)) d``; pairs beyond
    ``cutoff`` (a_s) are skipped; ``distance`` is "surface" (squirmer node to
    the nearest point of the capsule surface), "nodes" (node to node) or
    "sphere" (capsule node to the squirmer's exact sphere, the force a
    pressure ``F(r) / A_ref``; continuous in every position); ``pairs`` (with
    "nodes" only) which node pairs: "squirmer" (each squirmer node with its
    nearest capsule node, the default), "capsule", "both" or "all" (every
    pair within the cut-off); ``force_unit`` the unit of ``alpha1``:
    "viscous" (``mu U0``, the default) or "elastic" (``G_s``: the law's
    strength is ``alpha1 / Ca`` in code units).
    """

    alpha1: float
    alpha2: float
    cutoff: float
    distance: str
    pairs: str = "squirmer"
    force_unit: str = "viscous"

    def strength(self, Ca: float) -> float:
        """The law's ``alpha1`` in code units (``mu U0``): ``alpha1``, or ``alpha1 / Ca``
        with ``force_unit = "elastic"`` (``alpha1`` in ``G_s = mu U0 / Ca``)."""
        return self.alpha1 / Ca if self.force_unit == "elastic" else self.alpha1


@dataclasses.dataclass(frozen=True)
class FieldParams:
    """External magnetic field (docs/model.md section 6): torque ``A_m e x b``.

    ``kind``: "none", "static" (direction ``direction`` from ``t_on``) or
    "rotating" (``b = (cos(omega t), -sin(omega t), 0)``); ``amplitude`` A_m
    in ``mu a_s^2 U0``; ``omega`` in ``U0 / a_s``; ``t_on`` in ``a_s / U0``.
    """

    kind: str
    amplitude: float
    direction: Vec3
    t_on: float
    omega: float

    @property
    def unit_direction(self) -> np.ndarray:
        """The static field direction b as a unit vector, ``(3,)``."""
        v = np.asarray(self.direction, dtype=float)
        return v / np.linalg.norm(v)


@dataclasses.dataclass(frozen=True)
class FlowParams:
    """Background flow (docs/model.md section 4): "none" or simple shear ``u = shear_rate (y, 0, 0)``."""

    kind: str
    shear_rate: float


@dataclasses.dataclass(frozen=True)
class RunParams:
    """Time stepping and outputs, all in simulated time ``a_s / U0``.

    ``dt`` the RK2 step (with ``integrator = "adaptive"`` or ``"rkc"``: the first step);
    ``t_end`` the final time; rows of the time series every
    ``output_interval``, snapshots every ``snapshot_interval``, checkpoints
    every ``checkpoint_interval`` and also after every
    ``checkpoint_wall_interval`` seconds of wall-clock time (a long contact
    can take hours per unit of simulated time); ``stop_on_rupture`` stops the run at the
    first step where ``d_max >= capsule.rupture_damage``, ``stop_on_damage`` at the first
    step where ``d_max > 0`` (an onset search needs no more). ``integrator``:
    ``"midpoint"`` (fixed ``dt``), ``"adaptive"`` (embedded Runge-Kutta pair
    with error control, docs/model.md section 7) or ``"rkc"`` (Runge-Kutta-
    Chebyshev with the same error control, section 7.8); ``tolerance`` the local
    error allowed per unit simulated time (a_s); ``dt_max`` the largest
    adaptive step (None: no cap).
    """

    dt: float
    t_end: float
    output_interval: float
    snapshot_interval: float
    checkpoint_interval: float
    stop_on_rupture: bool
    integrator: str = "midpoint"
    tolerance: float = 1e-3
    dt_max: float | None = None
    checkpoint_wall_interval: float = 600.0
    stop_on_damage: bool = False


@dataclasses.dataclass(frozen=True)
class NumericsParams:
    """Numerical settings (docs/model.md section 4, quadrature).

    ``near_field_radius`` (mean edge lengths): triangles treated by the
    7-point rule around an on-surface target; ``near_singular_radius`` (mean
    edge lengths): triangles subdivided adaptively around an off-surface
    target; ``singular_points``: angular Gauss points of the singular rule;
    ``max_subdivision``: depth limit of the adaptive subdivision;
    ``volume_correction``: remove the part of the membrane velocity that
    changes the discrete volume, a numerical correction (docs/model.md
    section 7.5); ``precision``: ``"float64"`` or
    ``"mixed"`` (the far-field Stokeslet sums in float32 with float64
    accumulation, everything else float64); ``backend``: where the far-field
    Stokeslet sums run (``"cpu"`` or ``"cuda"``, :mod:`capswim.kernels.far_field`);
    ``device``: the CUDA device index of the ``"cuda"`` backend;
    ``off_surface``: the quadrature of the interactions between the bodies
    (capsule on squirmer, squirmer on capsule), ``"corrected"`` (near-singular
    subdivision, the default) or ``"gauss"`` (the plain 7-point Gauss rule on
    every element, no near-singular treatment).
    """

    backend: str
    precision: str
    device: int
    near_field_radius: float
    near_singular_radius: float
    singular_points: int
    max_subdivision: int
    volume_correction: bool
    off_surface: str = "corrected"


@dataclasses.dataclass(frozen=True)
class Config:
    """A fully resolved, validated configuration. Build it with :func:`load_config`."""

    capsule: CapsuleParams
    squirmer: SquirmerParams
    repulsion: RepulsionParams
    field: FieldParams
    flow: FlowParams
    run: RunParams
    numerics: NumericsParams
    preset: str = DEFAULT_PRESET

    def initial_position(self) -> np.ndarray:
        """Squirmer centre x_g(0), ``(3,)`` in a_s.

        ``squirmer.position`` when set, else ``(0, a_c sin(theta), 0)`` with
        ``a_c = capsule.radius`` and ``theta = squirmer.theta_deg``
        (docs/model.md section 1).
        """
        return _initial_position(self.capsule.radius, self.squirmer)

    def initial_orientation(self) -> np.ndarray:
        """Squirmer orientation e(0): ``squirmer.orientation`` normalised, ``(3,)``."""
        v = np.asarray(self.squirmer.orientation, dtype=float)
        return v / np.linalg.norm(v)


_SECTION_CLASSES: dict[str, type] = {
    "capsule": CapsuleParams,
    "squirmer": SquirmerParams,
    "repulsion": RepulsionParams,
    "field": FieldParams,
    "flow": FlowParams,
    "run": RunParams,
    "numerics": NumericsParams,
}


def _initial_position(capsule_radius: float, squirmer: SquirmerParams) -> np.ndarray:
    if squirmer.position is not None:
        return np.asarray(squirmer.position, dtype=float)
    theta = math.radians(squirmer.theta_deg)
    return np.array([0.0, capsule_radius * math.sin(theta), 0.0])


# ---------------------------------------------------------------------------
# schema: the type and range of every key
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Key:
    """Type (``float``, ``int``, ``bool``, ``str``, ``vec3``) and allowed range of one key."""

    kind: str
    allowed: str = "any finite value"
    check: Callable[[Any], bool] | None = None
    choices: tuple[str, ...] = ()
    optional: bool = False


def _float(allowed: str, check: Callable[[float], bool] | None = None) -> _Key:
    return _Key("float", allowed, check)


def _int_range(lo: int, hi: int) -> _Key:
    return _Key("int", f"an integer in [{lo}, {hi}]", lambda v: lo <= v <= hi)


def _choice(*choices: str) -> _Key:
    return _Key("str", "one of " + ", ".join(repr(c) for c in choices), choices=choices)


#: Bounds of every scale of the model and the run (a modulus, a rate, a time, a
#: tolerance, a strength, a radius in edge lengths): the computation multiplies a few
#: of them with the geometry's lengths (LENGTH_RANGE) and their inverses, and inside
#: [1e-50, 1e50] every such product (at most ~1e300) stays a finite float64, every
#: quotient (G_s = 1 / Ca, E_b = bending / Ca, Y_D, Y_C, 1e-6 dt, tolerance * step)
#: a normal one; outside them a value overflows to inf or divides by zero.
SCALE_RANGE = (1e-50, 1e50)
_LO, _HI = SCALE_RANGE
_POSITIVE = _float(f"in [{_LO:g}, {_HI:g}]", lambda v: _LO <= v <= _HI)

#: Allowed Gauss-Legendre points of the singular rule and depths of the
#: adaptive subdivision (inclusive); capswim.quadrature.QuadratureSettings
#: takes these ranges and the [numerics] defaults below (one home).
_NONNEGATIVE = _float(f"in [0, {_HI:g}]", lambda v: 0 <= v <= _HI)
_SIGNED = _float(f"in [-{_HI:g}, {_HI:g}]", lambda v: -_HI <= v <= _HI)
_FINITE = _float("any finite value")
_BOOL = _Key("bool", "true or false")
_MESH_LEVEL = _int_range(0, 7)

#: Bounds of a radius (a_s) and of the length of a direction vector: inside
#: them every product the geometry forms (areas, squared norms, inverse
#: distances) is a normal float64, outside them a norm under- or overflows.
LENGTH_RANGE = (1e-6, 1e6)
VECTOR_LENGTH_RANGE = (1e-100, 1e100)


def _in_range(lo: float, hi: float) -> Callable[[float], bool]:
    return lambda v: lo <= v <= hi


def _vector_length_ok(v: Vec3) -> bool:
    lo, hi = VECTOR_LENGTH_RANGE
    return lo <= math.hypot(*v) <= hi


_LENGTH = _float(f"in [{LENGTH_RANGE[0]:g}, {LENGTH_RANGE[1]:g}]", _in_range(*LENGTH_RANGE))
_NONZERO_VEC = _Key("vec3", f"a list of 3 finite numbers whose length is in "
                            f"[{VECTOR_LENGTH_RANGE[0]:g}, {VECTOR_LENGTH_RANGE[1]:g}]",
                    _vector_length_ok)

SCHEMA: dict[str, dict[str, _Key]] = {
    "capsule": {
        "enabled": _BOOL,
        "radius": _LENGTH,
        "mesh_level": _MESH_LEVEL,
        "Ca": _POSITIVE,
        "bending": _NONNEGATIVE,
        "bending_scheme": _choice("cotangent", "fit", "subdivision"),
        "law": _choice("neo-hookean", "skalak"),
        "skalak_C": _POSITIVE,
        "damage_threshold": _NONNEGATIVE,
        "damage_hardening": _POSITIVE,
        "rupture_damage": _float("in (0, 1]", lambda v: 0 < v <= 1),
        "bending_length": _choice("squirmer", "capsule"),
        "damage_at": _choice("elements", "nodes"),
    },
    "squirmer": {
        "enabled": _BOOL,
        "radius": _LENGTH,
        "mesh_level": _MESH_LEVEL,
        "B1": _POSITIVE,
        "beta": _SIGNED,
        "theta_deg": _float("in [-90, 90]", lambda v: -90 <= v <= 90),
        "position": _Key("vec3", f"a list of 3 finite numbers whose length is at most "
                                 f"{LENGTH_RANGE[1]:g}",
                         lambda v: math.hypot(*v) <= LENGTH_RANGE[1], optional=True),
        "orientation": _NONZERO_VEC,
    },
    "repulsion": {
        "alpha1": _NONNEGATIVE,
        "alpha2": _POSITIVE,
        "cutoff": _LENGTH,
        "distance": _choice("surface", "nodes", "sphere"),
        "pairs": _choice("squirmer", "capsule", "both", "all"),
        "force_unit": _choice("viscous", "elastic"),
    },
    "field": {
        "kind": _choice("none", "static", "rotating"),
        "amplitude": _NONNEGATIVE,
        "direction": _NONZERO_VEC,
        "t_on": _FINITE,
        "omega": _SIGNED,
    },
    "flow": {
        "kind": _choice("none", "shear"),
        "shear_rate": _SIGNED,
    },
    "run": {
        "dt": _POSITIVE,
        "t_end": _POSITIVE,
        "output_interval": _POSITIVE,
        "snapshot_interval": _POSITIVE,
        "checkpoint_interval": _POSITIVE,
        "stop_on_rupture": _BOOL,
        "integrator": _choice("midpoint", "adaptive", "rkc"),
        "tolerance": _POSITIVE,
        "dt_max": _Key("float", f"in [{_LO:g}, {_HI:g}] (or unset: no cap)",
                       lambda v: _LO <= v <= _HI, optional=True),
        "checkpoint_wall_interval": _POSITIVE,
        "stop_on_damage": _BOOL,
    },
    "numerics": {
        "backend": _choice("cpu", "cuda"),
        "precision": _choice("float64", "mixed"),
        "device": _int_range(0, 1023),
        "near_field_radius": _POSITIVE,
        "near_singular_radius": _POSITIVE,
        "singular_points": _int_range(*SINGULAR_POINTS_RANGE),
        "max_subdivision": _int_range(*MAX_SUBDIVISION_RANGE),
        "volume_correction": _BOOL,
        "off_surface": _choice("corrected", "gauss"),
    },
}

#: Defaults of every key that does not depend on the preset.
DEFAULTS: dict[str, dict[str, Any]] = {
    "capsule": {
        "enabled": True, "radius": 4.0, "Ca": 0.15, "bending": 0.01,
        "bending_scheme": "cotangent", "law": "neo-hookean", "skalak_C": 1.0,
        "damage_threshold": 0.2, "damage_hardening": 2.0, "rupture_damage": 0.9,
        "bending_length": "squirmer", "damage_at": "elements",
    },
    "squirmer": {
        "enabled": True, "radius": 1.0, "B1": 1.5, "beta": -3.0, "theta_deg": 30.0,
        "position": None, "orientation": [1.0, 0.0, 0.0],
    },
    "repulsion": {"alpha1": 1000.0, "alpha2": 50.0, "cutoff": 0.5, "pairs": "squirmer",
                  "force_unit": "viscous"},
    "field": {
        "kind": "none", "amplitude": 30.0, "direction": [0.8660254037844386, 0.5, 0.0],
        "t_on": 15.0, "omega": 1.0,
    },
    "flow": {"kind": "none", "shear_rate": 1.0},
    "run": {"stop_on_rupture": True, "integrator": "midpoint", "tolerance": 1e-3,
            "dt_max": None, "checkpoint_wall_interval": 600.0, "stop_on_damage": False},
    "numerics": {
        "backend": "cpu", "precision": "float64", "device": 0,
        **{f.name: f.default for f in dataclasses.fields(QuadratureSettings)
           if f.name != "subdivision_ratio"},
        "volume_correction": False,
    },
}

#: The presets: resolution, time step and output intervals (simulated time).
#: Keep every preset-dependent number here and only here.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "quick": {
        "capsule": {"mesh_level": 3},
        "squirmer": {"mesh_level": 2},
        # the surface distance: a squirmer node cannot slip between coarse capsule nodes
        "repulsion": {"distance": "surface"},
        "run": {"dt": 5e-3, "t_end": 10.0, "output_interval": 0.05,
                "snapshot_interval": 1.0, "checkpoint_interval": 2.0},
    },
    "paper": {
        "capsule": {"mesh_level": 5},
        "squirmer": {"mesh_level": 3},
        # node to node, as the reference work measures it (docs/model.md section 5)
        "repulsion": {"distance": "nodes"},
        "run": {"dt": 5e-4, "t_end": 150.0, "output_interval": 0.1,
                "snapshot_interval": 5.0, "checkpoint_interval": 5.0},
    },
}


# ---------------------------------------------------------------------------
# validation of single values
# ---------------------------------------------------------------------------

#: Longest value a message quotes in full; a longer one is cut (its length stated).
_DESCRIBE_MAX = 80


def _describe(value: Any) -> str:
    """The value as the user would write it in TOML (for messages), cut if very long."""
    if isinstance(value, bool):
        return "true" if value else "false"
    text = repr(value)
    if len(text) > _DESCRIBE_MAX:
        return f"{text[:_DESCRIBE_MAX - 20]}... ({len(text)} characters)"
    return text


def _fail(name: str, value: Any, expected: str) -> ConfigError:
    return ConfigError(f"{name} = {_describe(value)} is not allowed: expected {expected}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _coerce(name: str, value: Any, spec: _Key) -> Any:
    """Type-check and range-check one value; return it in its canonical type."""
    if value is None:
        if spec.optional:
            return None
        raise _fail(name, value, spec.allowed)
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise _fail(name, value, spec.allowed)
        return value
    if spec.kind == "str":
        if not isinstance(value, str) or value not in spec.choices:
            raise _fail(name, value, spec.allowed)
        return value
    if spec.kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise _fail(name, value, spec.allowed)
        if spec.check is not None and not spec.check(value):
            raise _fail(name, value, spec.allowed)
        return int(value)
    if spec.kind == "float":
        if not _is_number(value) or not math.isfinite(value):
            raise _fail(name, value, "a finite number" if spec is _FINITE
                        else "a finite number " + spec.allowed)
        if spec.check is not None and not spec.check(float(value)):
            raise _fail(name, value, spec.allowed)
        return float(value)
    if spec.kind == "vec3":
        if (not isinstance(value, (list, tuple)) or len(value) != 3
                or not all(_is_number(c) and math.isfinite(c) for c in value)):
            raise _fail(name, value, spec.allowed)
        vec = tuple(float(c) for c in value)
        if spec.check is not None and not spec.check(vec):
            raise _fail(name, value, spec.allowed)
        return vec
    raise AssertionError(f"unknown kind {spec.kind!r}")  # pragma: no cover


def _suggest(word: str, candidates: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest candidate, or an empty string."""
    candidates = list(candidates)
    lower = {c.lower(): c for c in candidates}
    match = difflib.get_close_matches(word.lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean {lower[match[0]]!r}?)" if match else ""


def _check_structure(d: Mapping[str, Any], origin: str) -> None:
    """Unknown sections and keys, and sections that are not tables."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"{origin}: a configuration must be a table of sections, got {type(d).__name__}")
    for section, body in d.items():
        if section == "preset":
            continue
        if section not in SCHEMA:
            allowed = ", ".join(["preset", *SCHEMA])
            raise ConfigError(f"{origin}: unknown section [{section}]{_suggest(section, SCHEMA)}; "
                              f"allowed: {allowed}")
        if not isinstance(body, Mapping):
            raise ConfigError(f"{origin}: {section} must be a table [{section}] of keys, "
                              f"got {_describe(body)}")
        for key in body:
            if key not in SCHEMA[section]:
                raise ConfigError(
                    f"{origin}: unknown key {section}.{key}{_suggest(key, SCHEMA[section])}; "
                    f"allowed in [{section}]: {', '.join(SCHEMA[section])}")


# ---------------------------------------------------------------------------
# resolution: defaults <- preset <- file <- overrides
# ---------------------------------------------------------------------------

def _resolve_preset(preset: str | None, d: Mapping[str, Any]) -> str:
    name = preset if preset is not None else d.get("preset", DEFAULT_PRESET)
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"preset = {_describe(name)} is not allowed: expected one of "
                          + ", ".join(repr(p) for p in PRESETS))
    return name


def _merged(preset: str, layers: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    out = {s: dict(DEFAULTS.get(s, {})) for s in SCHEMA}
    for layer in (PRESETS[preset], *layers):
        for section, body in layer.items():
            if section != "preset":
                out[section].update(body)
    return out


def _build(values: Mapping[str, Mapping[str, Any]], preset: str) -> Config:
    sections = {}
    for section, keys in SCHEMA.items():
        typed = {key: _coerce(f"{section}.{key}", values[section][key], spec)
                 for key, spec in keys.items()}
        sections[section] = _SECTION_CLASSES[section](**typed)
    config = Config(**sections, preset=preset)
    _check_consistency(config)
    return config


#: The bending schemes that need a capsule mesh of level >= 1, and why.
_LEVEL_ONE = {"subdivision": "the Loop patches need at most one five-valent corner per triangle",
              "fit": "the quartic fits need 15 nodes within two edges of every node"}


def _check_consistency(config: Config) -> None:
    """Conditions across keys (docs/model.md section 1)."""
    c, s, r = config.capsule, config.squirmer, config.run
    if r.output_interval < r.dt:
        raise ConfigError(f"run.output_interval = {r.output_interval!r} is not allowed: "
                          f"expected >= run.dt = {r.dt!r}")
    if c.enabled and c.bending_scheme in _LEVEL_ONE and c.mesh_level < 1:
        raise ConfigError(f"capsule.mesh_level = {c.mesh_level!r} is not allowed with "
                          f"capsule.bending_scheme = {c.bending_scheme!r}: expected >= 1 "
                          f"({_LEVEL_ONE[c.bending_scheme]}), or capsule.bending_scheme = "
                          f"'cotangent'")
    rp = config.repulsion
    if rp.pairs != "squirmer" and rp.distance != "nodes":
        raise ConfigError(f"repulsion.pairs = {rp.pairs!r} is not allowed with repulsion.distance "
                          f"= {rp.distance!r}: the node pairs are a choice of the node-to-node "
                          f"law only; set repulsion.distance = 'nodes' or repulsion.pairs = "
                          f"'squirmer'")
    if not (c.enabled or s.enabled):
        raise ConfigError("capsule.enabled = false and squirmer.enabled = false: "
                          "at least one of the capsule and the squirmer must be enabled")
    if not (c.enabled and s.enabled):
        return
    if s.radius >= c.radius:
        raise ConfigError(f"squirmer.radius = {s.radius!r} is not allowed: expected "
                          f"< capsule.radius = {c.radius!r}")
    x_g = _initial_position(c.radius, s)
    clearance = c.radius - (math.hypot(*x_g) + s.radius)     # hypot: no overflow
    if clearance >= MIN_START_GAP:
        return
    if s.position is not None:
        raise ConfigError(
            f"squirmer.position = {list(s.position)!r} is not allowed: the squirmer must fit "
            f"inside the capsule with a gap, |position| + squirmer.radius <= "
            f"capsule.radius - {MIN_START_GAP} = {c.radius - MIN_START_GAP!r} "
            f"(here {c.radius - clearance!r})")
    sin_max = (c.radius - s.radius - MIN_START_GAP) / c.radius
    if sin_max < 0:
        raise ConfigError(
            f"capsule.radius = {c.radius!r} is not allowed with squirmer.radius = {s.radius!r}: "
            f"the squirmer must fit inside the capsule with a gap, expected capsule.radius >= "
            f"squirmer.radius + {MIN_START_GAP} = {s.radius + MIN_START_GAP!r}")
    limit = _theta_limit(c.radius, s.radius)
    raise ConfigError(
        f"squirmer.theta_deg = {s.theta_deg!r} is not allowed: the squirmer starting at "
        f"(0, capsule.radius sin(theta), 0) would not fit inside the capsule with a gap of "
        f"{MIN_START_GAP}; expected |theta_deg| <= {limit} for these radii")


def _theta_limit(capsule_radius: float, squirmer_radius: float) -> float:
    """The largest |theta_deg| that starts with the gap, rounded DOWN to 4 decimals (so it is allowed)."""
    sin_max = (capsule_radius - squirmer_radius - MIN_START_GAP) / capsule_radius
    limit = math.floor(math.degrees(math.asin(min(sin_max, 1.0))) * 1e4) / 1e4
    while limit > 0 and capsule_radius - (capsule_radius * abs(math.sin(math.radians(limit)))
                                           + squirmer_radius) < MIN_START_GAP:
        limit = round(limit - 1e-4, 4)
    return limit


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------

_BARE_WORD = re.compile(r"^[A-Za-z0-9_.+\-]+$")
#: Characters no override may hold: every control character but the tab.
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse one ``section.key=value`` override into ``(section, key, value)``.

    ``value`` is a TOML value (``0.1``, ``true``, ``[0, 0, 0]``, ``"static"``);
    a bare word that is not valid TOML (``static``) is taken as a string.
    Raises :class:`ConfigError` on bad syntax or an unknown section or key.
    """
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"bad override {text!r}: expected section.key=value, "
                          f"e.g. capsule.Ca=0.05")
    control = _CONTROL.search(text)
    if control:                        # TOML would read the rest as more keys, then drop them
        raise ConfigError(f"bad override {text!r}: it holds the control character "
                          f"{control.group()!r} (a newline?); one override is one line "
                          f"section.key=value: give each key its own --set")
    lhs, raw = (part.strip() for part in text.split("=", 1))
    parts = lhs.split(".")
    if len(parts) != 2 or not all(parts):
        raise ConfigError(f"bad override {text!r}: the name must be section.key, "
                          f"e.g. capsule.Ca=0.05")
    if not raw:
        raise ConfigError(f"bad override {text!r}: no value after '='")
    section, key = parts
    if section == "preset":
        raise ConfigError(f"bad override {text!r}: preset is not a section but the top-level "
                          f"key that chooses the preset: use --preset (quick, paper)")
    _check_structure({section: {key: None}}, f"override {text!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if not _BARE_WORD.match(raw):
            raise ConfigError(f"bad override {text!r}: {raw!r} is not a TOML value "
                              f"(numbers, true/false, [x, y, z], \"text\")") from None
        value = raw
    return section, key, value


def _overrides_dict(overrides: Iterable[str]) -> dict[str, dict[str, Any]]:
    if isinstance(overrides, str):
        raise ConfigError("overrides must be a sequence of 'section.key=value' strings, "
                          f"got the single string {overrides!r}")
    out: dict[str, dict[str, Any]] = {}
    for text in overrides:
        section, key, value = parse_override(text)
        out.setdefault(section, {})[key] = value
    return out


def check_backend(backend: str, device: int = 0) -> None:
    """Raise :class:`ConfigError` when ``numerics.backend`` cannot run on this machine,
    with what is missing and how to install it (exit status 2 on the command line)."""
    from .kernels.far_field import backend_problem

    reason = backend_problem(backend, device)
    if reason is None:
        return
    if backend == "cuda":
        raise ConfigError(f"numerics.backend = 'cuda' (numerics.device = {device}) cannot run "
                          f"here: {reason}; or set numerics.backend = 'cpu'")
    raise ConfigError(f"numerics.backend = {backend!r} is not allowed: {reason}")


def config_from_dict(d: Mapping[str, Any], *, preset: str | None = None,
                     overrides: Iterable[str] = ()) -> Config:
    """Validate a nested dict (as read from TOML) into a :class:`Config`.

    ``preset`` wins over a top-level ``"preset"`` key of ``d``; absent both,
    the preset is ``"quick"``. ``overrides`` (``"section.key=value"``) apply
    after ``d``. Raises :class:`ConfigError`.
    """
    _check_structure(d, "config")
    extra = _overrides_dict(overrides)
    name = _resolve_preset(preset, d)
    return _build(_merged(name, [d, extra]), name)


def _read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(path)!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"cannot read config file {str(path)!r}: not UTF-8 text ({exc.reason})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from None


def load_config(path: str | Path | None = None, *, preset: str | None = None,
                overrides: Iterable[str] = ()) -> Config:
    """Read, resolve and validate a configuration.

    Parameters
    ----------
    path : TOML file, or None for the defaults of the preset alone.
    preset : "quick" or "paper"; wins over a top-level ``preset = "..."`` of
        the file; default "quick".
    overrides : ``"section.key=value"`` strings (value in TOML syntax, or a
        bare word taken as a string), applied after the file.

    Raises :class:`ConfigError` (a ``ValueError``) naming the key, the value
    and what is allowed, for an unreadable file, invalid TOML, an unknown
    section or key (with the closest valid name), a wrong type, a value out
    of range or inconsistent values.
    """
    d = _read_toml(path) if path is not None else {}
    if path is not None:
        _check_structure(d, str(path))
    return config_from_dict(d, preset=preset, overrides=overrides)


def config_to_dict(config: Config) -> dict[str, Any]:
    """The fully resolved configuration as a nested dict of TOML-ready values.

    Vectors become lists; ``squirmer.position`` is left out when unset.
    ``config_from_dict(config_to_dict(c)) == c``.
    """
    out: dict[str, Any] = {"preset": config.preset}
    for section in SCHEMA:
        body = {}
        for key, value in dataclasses.asdict(getattr(config, section)).items():
            if value is None:
                continue
            body[key] = list(value) if isinstance(value, tuple) else value
        out[section] = body
    return out


def config_to_toml(config: Config) -> str:
    """The fully resolved configuration as TOML text (every default filled in).

    Loading this text gives a :class:`Config` equal to ``config``.
    """
    header = "# capswim configuration, fully resolved (see docs/config.md)\n"
    return header + tomli_w.dumps(config_to_dict(config))

"""Parsing a configuration: TOML and ``--set`` in, checked values out, TOML back.

:func:`load_config` reads a file (:mod:`capswim.tomlfile`), :func:`parse_override`
one ``section.key=value``; the layers are merged in the resolution order
(:func:`capswim.config.presets.merged`) and every value is checked once, here,
at the boundary, against its row of the key table: unknown sections or keys
(with a suggestion for typos), wrong types and out-of-range values raise
:class:`ConfigError`, whose message names the key, the value and what is
allowed; then the conditions across keys (:func:`_check_consistency`).
Nothing deeper in capswim guesses. :func:`config_to_dict` and
:func:`config_to_toml` write a configuration back (every key, the table's order).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from pathlib import Path
from typing import Any, Iterable, Mapping

import tomli_w

from .. import tomlfile
from .keys import FINITE, SCHEMA, SECTIONS, Rule
from .params import MIN_START_GAP, SECTION_CLASSES, Config, initial_position
from .presets import DEFAULT_PRESET, PRESETS, merged

__all__ = ["ConfigError", "check_backend", "load_config", "config_from_dict", "config_to_dict",
           "config_to_toml", "parse_override"]


class ConfigError(ValueError):
    """A configuration that cannot be used: the message names the key, the value and what is allowed."""


# ---------------------------------------------------------------------------
# one value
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


def _coerce(name: str, value: Any, spec: Rule) -> Any:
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
            raise _fail(name, value, "a finite number" if spec is FINITE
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
# the whole configuration
# ---------------------------------------------------------------------------

def _resolve_preset(preset: str | None, d: Mapping[str, Any]) -> str:
    name = preset if preset is not None else d.get("preset", DEFAULT_PRESET)
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"preset = {_describe(name)} is not allowed: expected one of "
                          + ", ".join(repr(p) for p in PRESETS))
    return name


def _build(values: Mapping[str, Mapping[str, Any]], preset: str) -> Config:
    sections = {}
    for section, keys in SCHEMA.items():
        typed = {key: _coerce(f"{section}.{key}", values[section][key], spec)
                 for key, spec in keys.items()}
        sections[section] = SECTION_CLASSES[section](**typed)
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
    if rp.sphere_load != "nodal" and rp.distance != "sphere":
        raise ConfigError(f"repulsion.sphere_load = {rp.sphere_load!r} is not allowed with "
                          f"repulsion.distance = {rp.distance!r}: how the pressure is loaded is "
                          f"a choice of the sphere law only; set repulsion.distance = 'sphere' "
                          f"or repulsion.sphere_load = 'nodal'")
    if not (c.enabled or s.enabled):
        raise ConfigError("capsule.enabled = false and squirmer.enabled = false: "
                          "at least one of the capsule and the squirmer must be enabled")
    if not (c.enabled and s.enabled):
        return
    if s.radius >= c.radius:
        raise ConfigError(f"squirmer.radius = {s.radius!r} is not allowed: expected "
                          f"< capsule.radius = {c.radius!r}")
    x_g = initial_position(c.radius, s)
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
        value = tomlfile.loads(f"v = {raw}")["v"]
    except tomlfile.TOMLDecodeError:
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
    from ..kernels.far_field import backend_problem

    reason = backend_problem(backend, device)
    if reason is None:
        return
    if backend == "cuda":
        raise ConfigError(f"numerics.backend = 'cuda' (numerics.device = {device}) cannot run "
                          f"here: {reason}; or set numerics.backend = 'cpu'")
    raise ConfigError(f"numerics.backend = {backend!r} is not allowed: {reason}")


def config_from_dict(d: Mapping[str, Any], *, preset: str | None = None,
                     overrides: Iterable[str] = ()) -> Config:
    """Check a nested dict (as read from TOML) and build its :class:`Config`.

    ``preset`` wins over a top-level ``"preset"`` key of ``d``; absent both,
    the preset is ``"quick"``. ``overrides`` (``"section.key=value"``) apply
    after ``d``. Raises :class:`ConfigError`.
    """
    _check_structure(d, "config")
    extra = _overrides_dict(overrides)
    name = _resolve_preset(preset, d)
    return _build(merged(name, [d, extra]), name)


def load_config(path: str | Path | None = None, *, preset: str | None = None,
                overrides: Iterable[str] = ()) -> Config:
    """Read, resolve and check a configuration.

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
    d = (tomlfile.read_toml(path, f"config file {str(path)!r}", error=ConfigError)
         if path is not None else {})
    if path is not None:
        _check_structure(d, str(path))
    return config_from_dict(d, preset=preset, overrides=overrides)


def config_to_dict(config: Config) -> dict[str, Any]:
    """The fully resolved configuration as a nested dict of TOML-ready values.

    Vectors become lists; ``squirmer.position`` is left out when unset.
    ``config_from_dict(config_to_dict(c)) == c``.
    """
    out: dict[str, Any] = {"preset": config.preset}
    for section in SECTIONS:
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

"""The sweep file and its plan: values, case names and every case's configuration.

A *sweep* runs one simulation per point of a parameter grid (docs/model.md
sections 7 and 9). The sweep file (TOML)::

    preset = "quick"                 # or base = "config.toml" (relative to this file)
    [fixed]                          # overrides applied to every case
    "squirmer.theta_deg" = 30
    [vary]                           # the product of every entry
    "capsule.Ca" = [0.05, 0.1, 0.15]                  # a list
    "squirmer.beta" = {start = -3, stop = 3, num = 3} # linspace, stop included
    "field.omega" = {start = 0.5, stop = 2, step = 0.5}  # stop included
    [zip]                            # lists varied together (same length);
    "field.amplitude" = [10, 20]     # [[zip]] for several groups
    "field.t_on" = [5, 15]

Every case's configuration is built with ``capswim.config.config_from_dict``
before any run starts, so an unknown key, an empty list or a value out of
range stops the sweep with the reason. Values from range tables are rounded
to 12 significant digits (so that ``0.1 + 0.2`` is stored as ``0.3`` and the
case names stay readable).
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import SweepError
from ..tomlfile import read_toml

__all__ = ["MAX_CASES", "Case", "SweepPlan", "expand_values", "format_value", "case_names", "parse_set",
           "parse_sweep", "load_sweep", "round_value", "sanitise_name", "set_dotted"]

_TOP_KEYS = {"base", "preset", "fixed", "vary", "zip", "description"}
_NAME_MAX = 80
_SIG_DIGITS = 12
_MAX_VALUES = 100_000       #: values one [vary]/[zip] entry may stand for
MAX_CASES = 100_000         #: a larger sweep needs ``yes=True`` (``capswim sweep --yes``)

# ---------------------------------------------------------------------------
# values and names
# ---------------------------------------------------------------------------

def round_value(x: float) -> float:
    """``x`` rounded to 12 significant digits (range values, search points)."""
    return float(f"{x:.{_SIG_DIGITS}g}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def expand_values(key: str, spec: Any) -> list:
    """The list of values that one ``[vary]``/``[zip]`` entry stands for.

    ``spec`` is a non-empty list, or a range table ``{start, stop, num}``
    (``num`` values from ``start`` to ``stop`` inclusive, like
    ``numpy.linspace``) or ``{start, stop, step}`` (``start, start + step,
    ...`` up to ``stop`` inclusive, within 1e-9 step). Range values are
    rounded to 12 significant digits; an integer start/step range gives ints.
    Raises :class:`SweepError` naming ``key``.
    """
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{key}: empty list of values")
        bad = [v for v in spec if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            raise SweepError(f"{key}: values must be finite, got {bad[0]!r}")
        return list(spec)
    if not isinstance(spec, dict):
        raise SweepError(f"{key}: expected a list of values or a range table "
                         f"{{start, stop, num}} / {{start, stop, step}}, got {spec!r}")
    keys = set(spec)
    if keys not in ({"start", "stop", "num"}, {"start", "stop", "step"}):
        raise SweepError(f"{key}: a range table takes start, stop and exactly one of "
                         f"num or step, got keys {sorted(keys)}")
    start, stop = spec["start"], spec["stop"]
    if not (_is_number(start) and _is_number(stop) and math.isfinite(start)
            and math.isfinite(stop)):
        raise SweepError(f"{key}: start and stop must be finite numbers, got {start!r}, {stop!r}")
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or not 1 <= num <= _MAX_VALUES:
            raise SweepError(f"{key}: num must be an integer in [1, {_MAX_VALUES}], got {num!r}")
        if num == 1:
            return [start]
        return [round_value(start + (stop - start) * i / (num - 1)) for i in range(num)]
    step = spec["step"]
    if (not _is_number(step) or not math.isfinite(step) or step == 0
            or (stop - start) * step < 0):
        raise SweepError(f"{key}: step must be a non-zero number going from start "
                         f"to stop, got step={step!r} for start={start!r}, stop={stop!r}")
    ratio = (stop - start) / step
    if not ratio < _MAX_VALUES:
        raise SweepError(f"{key}: more than {_MAX_VALUES} values: is the step {step!r} meant?")
    n = int(math.floor(ratio + 1e-9)) + 1
    if n > _MAX_VALUES:
        raise SweepError(f"{key}: {n} values: is the step {step!r} meant?")
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + i * step for i in range(n)]
    return [round_value(start + i * step) for i in range(n)]


def format_value(value: Any) -> str:
    """Short text of a parameter value for a case name: ``0.1``, ``-3``, ``1,0,0``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value)
    if isinstance(value, (list, tuple)):
        return ",".join(format_value(v) for v in value)
    return str(value)


def sanitise_name(text: str) -> str:
    """``text`` with every run of characters outside ``[A-Za-z0-9._=,+-]`` made ``-``."""
    return re.sub(r"[^A-Za-z0-9._=,+-]+", "-", text)


def _short_labels(keys: Sequence[str]) -> dict[str, str]:
    """Label of each dotted key in a name: its last part unless two keys share it."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def _digest(params: Mapping[str, Any]) -> str:
    text = json.dumps(params, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def case_names(cases: Sequence[Mapping[str, Any]]) -> list[str]:
    """Stable directory names, one per case, from the varied parameters.

    ``{"capsule.Ca": 0.1, "squirmer.beta": -3.0}`` -> ``"Ca=0.1_beta=-3"``;
    labels are the last part of the key unless two varied keys share it
    (then the whole key). Characters outside ``[A-Za-z0-9._=,+-]`` become
    ``-``. A name longer than 80 characters, or one that two different cases
    would share, gets ``_`` and an 8-digit hash of the parameters appended.
    """
    keys = list(dict.fromkeys(k for c in cases for k in c))
    labels = _short_labels(keys)
    names = [sanitise_name("_".join(f"{labels[k]}={format_value(v)}" for k, v in c.items()))
             for c in cases]
    counts = collections.Counter(names)          # linear in the cases (no names.count)
    out = []
    for name, params in zip(names, cases):
        if len(name) > _NAME_MAX:
            name = f"{name[:_NAME_MAX - 9]}_{_digest(params)}"
        elif counts[name] > 1 or not name:
            name = f"{name}_{_digest(params)}" if name else _digest(params)
        out.append(name)
    if len(set(out)) != len(out):
        raise SweepError("two cases of the sweep have the same parameters")
    return out


# ---------------------------------------------------------------------------
# the plan
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Case:
    """One run of a study.

    name: its directory name; params: the varied ``"section.key" -> value``;
    config: the validated ``capswim.config.Config``.
    """

    name: str
    params: Mapping[str, Any]
    config: Any


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: every case's configuration already built.

    ``effective`` is the sweep as a TOML-ready dict (``base`` made absolute,
    command-line ``preset`` and ``--set`` applied), written to ``sweep.toml``.
    """

    source: Path | None
    varied: tuple[str, ...]
    cases: tuple[Case, ...]
    effective: Mapping[str, Any]


def set_dotted(d: dict, key: str, value: Any) -> None:
    """Set ``d[section][key] = value`` for ``key = "section.key"`` (sections created)."""
    parts = key.split(".")
    for p in parts[:-1]:
        sub = d.setdefault(p, {})
        if not isinstance(sub, dict):
            raise SweepError(f"{key}: {p!r} is not a section")
        d = sub
    d[parts[-1]] = value


def _check_key(where: str, key: Any) -> str:
    if not isinstance(key, str) or not re.fullmatch(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)+", key):
        raise SweepError(f"{where}: keys are 'section.key' strings, got {key!r}")
    if key.split(".", 1)[0] == "preset":
        raise SweepError(f"{where}: {key!r}: preset is not a section; give the sweep's "
                         f"top-level preset = \"...\" (or --preset)")
    return key


def _same_value_key(value: Any) -> Any:
    """What a value is to a configuration: 1 and 1.0 are one number (an integer is accepted
    where a float is expected), true is not 1, lists compare element by element."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, (int, float)):
        return ("number", float(value))
    if isinstance(value, (list, tuple)):
        return ("list", tuple(_same_value_key(v) for v in value))
    if isinstance(value, dict):
        return ("table", tuple(sorted((k, _same_value_key(v)) for k, v in value.items())))
    return (type(value).__name__, value)


def _check_distinct(grid: Sequence[Mapping[str, Any]]) -> None:
    """SweepError naming two cases that would run the same configuration (values that
    differ only in type, such as 1 and 1.0, or a value listed twice)."""
    seen: dict = {}
    for params in grid:
        k = tuple((key, _same_value_key(v)) for key, v in params.items())
        if k in seen:
            first = ", ".join(f"{key} = {v!r}" for key, v in seen[k].items())
            again = ", ".join(f"{key} = {v!r}" for key, v in params.items())
            raise SweepError(f"two cases of the sweep are the same run ({first} and {again}: "
                             f"equal values, whatever their type); list each value once")
        seen[k] = params


def parse_set(item: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)``, parsed as
    ``capswim.config.parse_override`` does (a TOML value, or a bare word taken
    as a string); raises ConfigError for bad syntax or an unknown key."""
    from ..config import parse_override

    section, key, value = parse_override(item)
    return f"{section}.{key}", value


def _zip_groups(data: Any) -> list[dict]:
    if data is None:
        return []
    groups = [data] if isinstance(data, dict) else data
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        raise SweepError(f"zip = {data!r} is not allowed: expected a table [zip] or an array "
                         f"of tables [[zip]]")
    return groups


def _grid(vary: Mapping[str, Any], zips: list[dict], max_cases: int | None) -> list[dict]:
    """All cases: the product of every [vary] entry and every [zip] group."""
    axes: list[list[dict]] = []
    for key, spec in vary.items():
        axes.append([{key: v} for v in expand_values(f"vary.{key}", spec)])
    for i, group in enumerate(zips):
        if not group:
            raise SweepError(f"zip group {i + 1}: empty")
        columns = {k: expand_values(f"zip.{k}", spec) for k, spec in group.items()}
        lengths = {k: len(v) for k, v in columns.items()}
        if len(set(lengths.values())) != 1:
            raise SweepError(f"zip: lists of unequal length {lengths}; "
                             "zipped parameters take one value each per case")
        n = next(iter(lengths.values()))
        axes.append([{k: columns[k][j] for k in columns} for j in range(n)])
    if not axes:
        raise SweepError("nothing to vary: give at least one parameter in [vary] or [zip]")
    n_cases = math.prod(len(a) for a in axes)
    if max_cases is not None and n_cases > max_cases:
        raise SweepError(f"the sweep has {n_cases} cases, more than {max_cases}: give --yes "
                         f"(yes=True) to run it anyway")
    return [{k: v for part in combo for k, v in part.items()} for combo in itertools.product(*axes)]


def parse_sweep(data: Mapping[str, Any], *, base_dir: Path | str = ".",
                source: Path | str | None = None, preset: str | None = None,
                sets: Iterable[str] = (), yes: bool = False) -> SweepPlan:
    """Validate a sweep (the parsed TOML) and build every case's configuration
    (:func:`_parse_sweep`); a SweepError names the sweep file (``source``) first."""
    try:
        return _parse_sweep(data, base_dir=base_dir, source=source, preset=preset, sets=sets,
                            yes=yes)
    except SweepError as exc:
        where = f"sweep file {source}: " if source else ""
        if where and not str(exc).startswith(where):
            raise SweepError(where + str(exc)) from None
        raise


def _parse_sweep(data: Mapping[str, Any], *, base_dir: Path | str = ".",
                 source: Path | str | None = None, preset: str | None = None,
                 sets: Iterable[str] = (), yes: bool = False) -> SweepPlan:
    """Validate a sweep (the parsed TOML) and build every case's configuration.

    base_dir: folder that a relative ``base`` is read from. preset, sets:
    command-line overrides of the file's ``preset`` and additions to its
    ``[fixed]`` (``"section.key=value"`` strings). More than :data:`MAX_CASES`
    cases need ``yes=True``; the plan is built in time linear in its cases.
    Raises :class:`SweepError`
    for a malformed sweep and ``capswim.config.ConfigError`` (prefixed by the
    case name) for a configuration that the config module rejects.
    """
    from ..config import ConfigError, config_from_dict

    where = f"sweep file {source}: " if source else ""
    if not isinstance(data, Mapping):
        raise SweepError(f"{where}a sweep is a table of the keys {sorted(_TOP_KEYS)}, "
                         f"got {type(data).__name__}")
    for name, kind in (("fixed", "table"), ("vary", "table"), ("description", "string"),
                       ("preset", "string")):
        if name in data and not isinstance(data[name], dict if kind == "table" else str):
            shown = repr(data[name])
            raise SweepError(f"{where}{name} = {shown[:60]}{'...' if len(shown) > 60 else ''} "
                             f"is not allowed: expected a {kind}"
                             + (f' [{name}] of "section.key" = value entries' if kind == "table"
                                else ""))
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise SweepError(f"unknown sweep key(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    preset = preset if preset is not None else data.get("preset")
    base_cfg: dict = {}
    base_path = None
    if "base" in data:
        if not isinstance(data["base"], str):
            raise SweepError(f"base: expected a path string, got {data['base']!r}")
        base_path = (Path(base_dir) / data["base"]).resolve()
        base_cfg = read_toml(base_path, str(base_path), error=SweepError, prefix="base: ")
    fixed = dict(data.get("fixed", {}))
    for item in sets:
        key, value = parse_set(item)
        fixed[key] = value
    vary = dict(data.get("vary", {}))
    zips = _zip_groups(data.get("zip"))
    for k in fixed:
        _check_key("fixed", k)
    varied: list[str] = []
    for where, keys in [("vary", vary)] + [("zip", g) for g in zips]:
        for k in keys:
            _check_key(where, k)
            if k in varied:
                raise SweepError(f"{k}: varied twice (in [vary] and [zip], or in two groups)")
            if k in fixed:
                raise SweepError(f"{k}: both fixed and varied")
            varied.append(k)
    grid = _grid(vary, zips, None if yes else MAX_CASES)
    grid = [{k: c[k] for k in varied} for c in grid]
    _check_distinct(grid)
    names = case_names(grid)
    cases, errors = [], {}
    for name, params in zip(names, grid):
        d = copy.deepcopy(base_cfg)
        for key, value in itertools.chain(fixed.items(), params.items()):
            set_dotted(d, key, value)
        try:
            cases.append(Case(name, params, config_from_dict(d, preset=preset)))
        except ConfigError as exc:
            errors.setdefault(str(exc), name)
    if errors:
        lines = [f"case {name}: {msg}" for msg, name in errors.items()]
        raise ConfigError("invalid sweep, no case was run:\n  " + "\n  ".join(lines))
    effective = {k: v for k, v in data.items() if k in ("description",)}
    if preset is not None:
        effective["preset"] = preset
    if base_path is not None:
        effective["base"] = str(base_path)
    if fixed:
        effective["fixed"] = fixed
    if vary:
        effective["vary"] = vary
    if zips:
        effective["zip"] = zips
    return SweepPlan(source=Path(source) if source else None, varied=tuple(varied),
                     cases=tuple(cases), effective=effective)


def load_sweep(path: Path | str, *, preset: str | None = None,
               sets: Iterable[str] = (), yes: bool = False) -> SweepPlan:
    """Read and validate a sweep file (see :func:`parse_sweep`)."""
    path = Path(path)
    data = read_toml(path, f"sweep file {path}", error=SweepError)
    return parse_sweep(data, base_dir=path.parent, source=path, preset=preset, sets=sets, yes=yes)

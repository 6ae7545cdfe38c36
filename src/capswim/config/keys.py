"""The key table: every configuration key once, with its type, range, default, unit and meaning.

Each :class:`Key` row holds what capswim knows of one key: its section and
name, its :class:`Rule` (type and allowed range, with the one-line text of an
error and the text of docs/config.md), its default (or :data:`PRESET`: the
presets set it, with the value of each in ``presets``), its unit and its
meaning. Everything else is read off :data:`KEYS`: the parameter dataclasses'
fields (:mod:`capswim.config.params`), :data:`SCHEMA` (the rule of every key),
:data:`DEFAULTS`, the presets (:mod:`capswim.config.presets`) and the tables of
docs/config.md
(:mod:`capswim.config.reference`, held to the document by a test).

The defaults and ranges the physics owns are taken from it: the quadrature's
from :class:`capswim.quadrature.QuadratureSettings`, the rupture level from
:data:`capswim.membrane.RUPTURE_DAMAGE`.

One module: the table is one table, read in one place; its rules are the
vocabulary of its rows.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, Callable

from ..membrane import RUPTURE_DAMAGE
from ..quadrature import (MAX_SUBDIVISION_RANGE, NEAR_SINGULAR_BLEND_RANGE, SINGULAR_POINTS_RANGE,
                          QuadratureSettings)

__all__ = ["Rule", "Key", "PRESET", "KEYS", "SECTIONS", "SCHEMA", "DEFAULTS", "SCALE_RANGE",
           "LENGTH_RANGE", "VECTOR_LENGTH_RANGE", "keys_of"]

Vec3 = tuple[float, float, float]


# ---------------------------------------------------------------------------
# rules: a key's type and allowed range
# ---------------------------------------------------------------------------

def compact(x: float) -> str:
    """A number as docs/config.md writes it: ``1e-06`` as ``1e-6``, ``1e+50`` as ``1e50``."""
    text = f"{x:g}"
    if "e" not in text:
        return text
    mantissa, exponent = text.split("e")
    return f"{mantissa}e{int(exponent)}"


@dataclasses.dataclass(frozen=True)
class Rule:
    """Type (``kind``: ``float``, ``int``, ``bool``, ``str``, ``vec3``) and allowed range of a key.

    ``allowed``: what an error says is allowed ("expected ..."); ``doc``: the
    "allowed" cell of docs/config.md; ``check``: the range test of a value of
    the right type; ``choices``: the strings a ``str`` key takes;
    ``optional``: whether it may be unset (None).
    """

    kind: str
    allowed: str
    doc: str
    check: Callable[[Any], bool] | None = None
    choices: tuple[str, ...] = ()
    optional: bool = False

    @property
    def annotation(self) -> Any:
        """The Python type of the key's value in its parameter dataclass."""
        base = {"float": float, "int": int, "bool": bool, "str": str, "vec3": Vec3}[self.kind]
        return base | None if self.optional else base

    @property
    def type_name(self) -> str:
        """The "type" cell of docs/config.md."""
        name = {"float": "number", "int": "integer", "bool": "boolean", "str": "string",
                "vec3": "3 numbers"}[self.kind]
        return f"{name} or unset" if self.optional else name


def number_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
                 unset: str | None = None) -> Rule:
    """A finite number in ``[lo, hi]`` (``(lo, ...`` with ``lo_open``, ``..., hi)`` with
    ``hi_open``); ``unset``: it may be unset, which means that."""
    left, right = "(" if lo_open else "[", ")" if hi_open else "]"
    allowed = f"in {left}{lo:g}, {hi:g}{right}"
    doc = f"in {left}{compact(lo)}, {compact(hi)}{right}"

    def check(v):
        return (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)
    if unset is not None:
        allowed += f" (or unset: {unset})"
    return Rule("float", allowed, doc, check, optional=unset is not None)


def integer_range(lo: int, hi: int) -> Rule:
    return Rule("int", f"an integer in [{lo}, {hi}]", f"integer {lo} – {hi}",
                lambda v: lo <= v <= hi)


def choice(*choices: str) -> Rule:
    return Rule("str", "one of " + ", ".join(repr(c) for c in choices),
                ", ".join(f'`"{c}"`' for c in choices), choices=choices)


def vector(lo: float, hi: float, *, unset: bool = False) -> Rule:
    """Three finite numbers whose length is in ``[lo, hi]`` (at most ``hi`` when ``lo = 0``)."""
    if lo == 0:
        length, doc = f"at most {hi:g}", f"at most {compact(hi)}"
    else:
        length, doc = f"in [{lo:g}, {hi:g}]", f"in [{compact(lo)}, {compact(hi)}]"
    return Rule("vec3", f"a list of 3 finite numbers whose length is {length}",
                f"3 finite numbers of length {doc}", lambda v: lo <= math.hypot(*v) <= hi,
                optional=unset)


#: Bounds of every scale of the model and the run (a modulus, a rate, a time, a
#: tolerance, a strength, a radius in edge lengths): the computation multiplies a few
#: of them with the geometry's lengths (LENGTH_RANGE) and their inverses, and inside
#: [1e-50, 1e50] every such product (at most ~1e300) stays a finite float64, every
#: quotient (G_s = 1 / Ca, E_b = bending / Ca, Y_D, Y_C, 1e-6 dt, tolerance * step)
#: a normal one; outside them a value overflows to inf or divides by zero.
SCALE_RANGE = (1e-50, 1e50)
#: Bounds of a radius (a_s) and of the length of a direction vector: inside
#: them every product the geometry forms (areas, squared norms, inverse
#: distances) is a normal float64, outside them a norm under- or overflows.
LENGTH_RANGE = (1e-6, 1e6)
VECTOR_LENGTH_RANGE = (1e-100, 1e100)

_LO, _HI = SCALE_RANGE
POSITIVE = number_range(_LO, _HI)
NONNEGATIVE = number_range(0, _HI)
SIGNED = number_range(-_HI, _HI)
#: Any finite number (an error says "a finite number").
FINITE = Rule("float", "any finite value", "finite")
BOOL = Rule("bool", "true or false", "`true`, `false`")
LENGTH = number_range(*LENGTH_RANGE)
DIRECTION = vector(*VECTOR_LENGTH_RANGE)
MESH_LEVEL = integer_range(0, 7)


# ---------------------------------------------------------------------------
# the rows
# ---------------------------------------------------------------------------

class _Preset:
    """The default of a key that every preset sets (:data:`PRESET`)."""

    def __repr__(self) -> str:
        return "PRESET"


#: The default of a key the presets set.
PRESET = _Preset()


@dataclasses.dataclass(frozen=True)
class Key:
    """One configuration key.

    ``unit``: its unit in the units of docs/config.md ("" for a pure number, a
    choice or a switch); ``presets``: the value each preset gives it (with
    ``default = PRESET``); ``default_note``, ``allowed_note``, ``preset_notes``:
    what docs/config.md adds to the default, the range and a preset's value
    (the checks across keys named in the range are :mod:`capswim.config.parse`'s).
    """

    section: str
    name: str
    rule: Rule
    default: Any
    unit: str
    meaning: str
    presets: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    default_note: str = ""
    allowed_note: str = ""
    preset_notes: Mapping[str, str] = dataclasses.field(default_factory=dict)

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.name}"


_QUADRATURE = QuadratureSettings()
_ONE_RING = ">= 1 with `bending_scheme` `\"fit\"` or `\"subdivision\"`"
_TIME = "a_s / U0"

KEYS: tuple[Key, ...] = (
    # [capsule] ---------------------------------------------------------------
    Key("capsule", "enabled", BOOL, True, "",
        "simulate the capsule (false: a free squirmer)"),
    Key("capsule", "radius", LENGTH, 4.0, "a_s", "radius `a_c` of the stress-free sphere"),
    Key("capsule", "mesh_level", MESH_LEVEL, PRESET, "",
        "icosphere subdivisions `L` (nodes `10 * 4^L + 2`)",
        presets={"quick": 3, "paper": 5}, allowed_note=f" ({_ONE_RING})"),
    Key("capsule", "Ca", POSITIVE, 0.15, "",
        "capillary number `mu U0 / G_s`; `G_s = 1 / Ca` (the reference work spans 0.05 – "
        "0.15; the default is the upper end, its rotating-field value)"),
    Key("capsule", "bending", NONNEGATIVE, 0.01, "", "bending modulus `E_b / (G_s a_s^2)`"),
    Key("capsule", "bending_scheme", choice("cotangent", "fit", "subdivision"), "cotangent", "",
        "bending discretisation (docs/model.md section 2.5): `\"cotangent\"` (discrete "
        "differential geometry, the reference work's; not convergent pointwise), `\"fit\"` "
        "(the force density by local surface fits; pointwise convergent, not an energy "
        "gradient; about 8 times the elastic kernel's cost, 2-4 % of a coupled step; needs "
        "`mesh_level >= 1`) or `\"subdivision\"` (Loop thin-shell, minus the exact gradient of "
        "a convergent energy; not convergent pointwise; needs `mesh_level >= 1`)"),
    Key("capsule", "law", choice("neo-hookean", "skalak"), "neo-hookean", "",
        "membrane strain energy: `\"neo-hookean\"` (the reference) or `\"skalak\"`"),
    Key("capsule", "skalak_C", POSITIVE, 1.0, "",
        "area-dilatation parameter `C` of the Skalak law (area modulus `G_s (1 + 2C)`, "
        "surface Poisson ratio `C / (1 + C)`); unused by the neo-Hookean law"),
    Key("capsule", "damage_threshold", NONNEGATIVE, 0.2, "",
        "energy where damage starts, `Y_D / G_s`"),
    Key("capsule", "damage_hardening", POSITIVE, 2.0, "",
        "energy from onset to full damage, `Y_C / G_s`"),
    Key("capsule", "rupture_damage", number_range(0, 1, lo_open=True), RUPTURE_DAMAGE, "",
        "the membrane is *ruptured* once `d_max` reaches this"),
    Key("capsule", "bending_length", choice("squirmer", "capsule"), "squirmer", "",
        "the length `l` of `bending = E_b / (G_s l^2)`: `\"squirmer\"` (`a_s`) or "
        "`\"capsule\"` (`a_c`, a bending modulus `(a_c / a_s)^2` times larger; docs/model.md "
        "section 1.3)"),
    Key("capsule", "damage_at", choice("elements", "nodes"), "elements", "",
        "where the damage law is evaluated: `\"elements\"` (each P1 element from its own "
        "energy) or `\"nodes\"` (each node from the area-weighted energy of its elements; an "
        "element weakened by the mean of its corners' damage, `d_max` the largest nodal "
        "damage; docs/model.md section 2.3)"),
    # [squirmer] --------------------------------------------------------------
    Key("squirmer", "enabled", BOOL, True, "",
        "simulate the squirmer (false: a capsule alone, e.g. in shear)"),
    Key("squirmer", "radius", LENGTH, 1.0, "a_s",
        "squirmer radius `a_s` (the length unit: keep 1)", allowed_note=", < `capsule.radius`"),
    Key("squirmer", "mesh_level", MESH_LEVEL, PRESET, "", "icosphere subdivisions of the squirmer",
        presets={"quick": 2, "paper": 3}),
    Key("squirmer", "B1", POSITIVE, 1.5, "U0",
        "first slip mode; free-swimming speed `U0 = 2 B1 / 3`"),
    Key("squirmer", "beta", SIGNED, -3.0, "", "`B2 / B1`: < 0 pusher, 0 neutral, > 0 puller"),
    Key("squirmer", "theta_deg", number_range(-90, 90), 30.0, "deg",
        "incidence angle: start at `(0, a_c sin(theta), 0)`",
        allowed_note=", and the squirmer must fit (below)"),
    Key("squirmer", "position", vector(0, LENGTH_RANGE[1], unset=True), None, "a_s",
        "explicit start `[x, y, z]` of the centre (overrides `theta_deg`)"),
    Key("squirmer", "orientation", DIRECTION, [1.0, 0.0, 0.0], "",
        "initial swimming direction `e(0)` (normalised)"),
    # [repulsion] -------------------------------------------------------------
    Key("repulsion", "alpha1", NONNEGATIVE, 1000.0, "",
        "strength, in the unit `force_unit` names (0: no repulsion, the gap is still "
        "recorded)"),
    Key("repulsion", "alpha2", POSITIVE, 50.0, "1 / a_s", "inverse range"),
    Key("repulsion", "cutoff", LENGTH, 0.5, "a_s", "pairs farther than this are skipped"),
    Key("repulsion", "distance", choice("surface", "nodes", "sphere"), PRESET, "",
        "`\"surface\"`: to the nearest point of the capsule surface (holds the gap on any "
        "mesh); `\"nodes\"`: node to node (the reference work; a run warns where the capsule's "
        "triangles are more than 1.5 times the squirmer's, where the squirmer can come much "
        "closer than `min_gap` says: docs/model.md section 5); `\"sphere\"`: from each capsule "
        "node to the squirmer's exact sphere, the force the pressure `F(r) / A_ref` (`A_ref = "
        "4 pi a_s^2 / 642`), continuous in every position, independent of both meshes "
        "(docs/model.md section 5)",
        presets={"quick": "surface", "paper": "nodes"},
        preset_notes={"quick": "robust on coarse meshes", "paper": "the reference work's"}),
    Key("repulsion", "pairs", choice("squirmer", "capsule", "both", "all"), "squirmer", "",
        "which node pairs `distance = \"nodes\"` forms: `\"squirmer\"` (each squirmer node "
        "with its nearest capsule node, the reference reading), `\"capsule\"` (each capsule "
        "node with its nearest squirmer node), `\"both\"` (their union) or `\"all\"` (every "
        "pair within `cutoff`); with `\"surface\"` and `\"sphere\"` only `\"squirmer\"` "
        "(docs/model.md section 5)"),
    Key("repulsion", "sphere_load", choice("nodal", "consistent"), "nodal", "",
        "how `distance = \"sphere\"` loads its pressure: `\"nodal\"` (at each capsule node, "
        "times its area) or `\"consistent\"` (integrated over the flat triangles against "
        "the hat functions, the load on the element where the pressure acts); with "
        "`\"surface\"` and `\"nodes\"` only `\"nodal\"` (docs/model.md section 5)"),
    Key("repulsion", "force_unit", choice("viscous", "elastic"), "viscous", "",
        "the unit of `alpha1`: `\"viscous\"` (`mu U0`) or `\"elastic\"` (`G_s`: the law's "
        "strength is `alpha1 / Ca` in `mu U0`; docs/model.md section 5)"),
    # [field] -----------------------------------------------------------------
    Key("field", "kind", choice("none", "static", "rotating"), "none", "",
        "`\"none\"`; `\"static\"`: `b = direction` from `t_on`; `\"rotating\"`: `b = "
        "(cos(omega t), -sin(omega t), 0)` from `t_on`"),
    Key("field", "amplitude", NONNEGATIVE, 30.0, "mu a_s^2 U0",
        "`A_m` (paper: 30 static, 40 rotating)"),
    Key("field", "direction", DIRECTION, [0.8660254037844386, 0.5, 0.0], "",
        "static field direction `b` (normalised)", default_note=" = `(sqrt 3, 1, 0)/2`"),
    Key("field", "t_on", FINITE, 15.0, _TIME,
        "switch-on time (both kinds: set `t_on = 0` for a rotating field from the start)"),
    Key("field", "omega", SIGNED, 1.0, "U0 / a_s",
        "angular frequency `omega_m` of the rotating field (paper 0.2 – 50)"),
    # [flow] ------------------------------------------------------------------
    Key("flow", "kind", choice("none", "shear"), "none", "",
        "`\"none\"`, or `\"shear\"`: `u = shear_rate (y, 0, 0)`"),
    Key("flow", "shear_rate", SIGNED, 1.0, "U0 / a_s", "`gammadot`"),
    # [run] -------------------------------------------------------------------
    Key("run", "dt", POSITIVE, PRESET, _TIME,
        "time step of the second-order Runge–Kutta scheme (`integrator = \"adaptive\"` or "
        "`\"rkc\"`: the first and the smallest error-controlled step; `1e-3 dt` is the floor "
        "below which the run stops, exit status 3)",
        presets={"quick": 5e-3, "paper": 5e-4}),
    Key("run", "t_end", POSITIVE, PRESET, _TIME,
        "final time (the last step is shortened to land on it, with either integrator)",
        presets={"quick": 10.0, "paper": 150.0}),
    Key("run", "output_interval", POSITIVE, PRESET, _TIME,
        "one row of `timeseries.csv` every this much time",
        presets={"quick": 0.05, "paper": 0.1}, allowed_note=" and >= `dt`"),
    Key("run", "snapshot_interval", POSITIVE, PRESET, _TIME,
        "one HDF5 snapshot (and XDMF entry, appended; frames of `capswim movie`) every this "
        "much time", presets={"quick": 1.0, "paper": 5.0}),
    Key("run", "checkpoint_interval", POSITIVE, PRESET, _TIME,
        "`checkpoint.npz` and `summary.json` refreshed every this much time",
        presets={"quick": 2.0, "paper": 5.0}),
    Key("run", "stop_on_rupture", BOOL, True, "",
        "stop at the first step where `d_max >= capsule.rupture_damage` (the time is recorded "
        "as `t_rupture` either way)"),
    Key("run", "integrator", choice("midpoint", "adaptive", "rkc"), "midpoint", "",
        "`\"midpoint\"`: the explicit midpoint rule with the fixed step `dt` (the reference); "
        "`\"adaptive\"`: the Bogacki–Shampine 3(2) pair with error control, rejected steps "
        "redone (docs/model.md section 7); `\"rkc\"`: the damped second-order "
        "Runge–Kutta–Chebyshev method with the same error control and as many stages per "
        "step as the membrane's stiffness asks for (docs/model.md section 7.8: an option, not "
        "faster on the cases measured)"),
    Key("run", "tolerance", POSITIVE, 1e-3, "a_s",
        "adaptive and rkc only: local error allowed per unit simulated time, on the capsule "
        "nodes and the squirmer's centre and surface; the global position error stays below "
        "about `tolerance * t`"),
    Key("run", "dt_max", number_range(*SCALE_RANGE, unset="no cap"), None, _TIME,
        "adaptive and rkc only: the largest step (unset: no cap besides the output times)"),
    Key("run", "checkpoint_wall_interval", POSITIVE, 600.0, "s",
        "`checkpoint.npz` and `summary.json` refreshed also after every this many seconds of "
        "wall-clock time, at whatever step the run has reached (a long head-on contact can "
        "take hours per unit of simulated time, docs/model.md section 7.8); it changes no "
        "output, and a resumed run repeats the uninterrupted one bit for bit; a large value "
        "(1e9) leaves only the checkpoints of `checkpoint_interval`"),
    Key("run", "stop_on_damage", BOOL, False, "",
        "stop at the first step where `d_max > 0`: the run's state is then *damaged*, all an "
        "onset search (`capswim critical --criterion damaged`) needs to know; a resumed run "
        "may turn it off and go on"),
    # [numerics] --------------------------------------------------------------
    Key("numerics", "backend", choice("cpu", "cuda"), "cpu", "",
        "where the far-field Stokeslet sums run: all CPU cores (Numba) or an NVIDIA GPU (Numba "
        "CUDA, the optional extra `pip install -e \".[cuda]\"`; see docs/gpu.md)"),
    Key("numerics", "precision", choice("float64", "mixed"), "float64", "",
        "precision of the far-field Stokeslet sums: `\"mixed\"` evaluates the pair terms in "
        "float32 on coordinates re-centred on the sources and accumulates them in float64 "
        "(about 3 times faster sums; velocities change by about 1e-6 relative, see "
        "docs/performance.md); the corrections, membrane, squirmer solve and state are "
        "float64 in both"),
    Key("numerics", "device", integer_range(0, 1023), 0, "",
        "index of the CUDA device the `\"cuda\"` backend runs on (as CUDA numbers the visible "
        "devices); unused on the CPU"),
    Key("numerics", "near_field_radius", POSITIVE, _QUADRATURE.near_field_radius, "h",
        "triangles treated by the 7-point rule around an on-surface target, within this many "
        "mean edge lengths `h`"),
    Key("numerics", "near_singular_radius", POSITIVE, _QUADRATURE.near_singular_radius, "h",
        "triangles subdivided adaptively around an off-surface target, within this many mean "
        "edge lengths `h`"),
    Key("numerics", "near_singular_blend", number_range(*NEAR_SINGULAR_BLEND_RANGE, hi_open=True),
        _QUADRATURE.near_singular_blend, "",
        "the fraction `b` of `near_singular_radius` `R` over which each triangle's near-singular "
        "correction is blended out: weight 1 for a centroid distance `d <= R (1 - b)`, 0 at "
        "`R`, the smoothstep `s^2 (3 - 2 s)`, `s = (R - d) / (b R)`, between (a right-hand side "
        "continuous in the positions; docs/model.md section 4.6); 0: every triangle within `R` "
        "fully corrected, the reference rule"),
    Key("numerics", "singular_points", integer_range(*SINGULAR_POINTS_RANGE),
        _QUADRATURE.singular_points, "", "angular Gauss points of the singular (Duffy) rule"),
    Key("numerics", "max_subdivision", integer_range(*MAX_SUBDIVISION_RANGE),
        _QUADRATURE.max_subdivision, "", "depth limit of the adaptive subdivision"),
    Key("numerics", "volume_correction", BOOL, False, "",
        "a numerical correction, not physics: remove, at every velocity evaluation, the part "
        "of the membrane velocity that changes the discrete enclosed volume (along its exact "
        "gradient; docs/model.md section 7.5), which the flow conserves and the quadrature "
        "does not exactly. Off, a run warns in `run.log` once its volume has changed by 5 %; a "
        "long head-on stall inflates the capsule by 6-38 % at levels (3, 2) (docs/model.md "
        "section 7.5, docs/validation.md section 2)"),
    Key("numerics", "off_surface", choice("corrected", "gauss"), _QUADRATURE.off_surface, "",
        "the quadrature of one body's single layer on the other's nodes: `\"corrected\"` "
        "(near-singular subdivision within `near_singular_radius`) or `\"gauss\"` (the plain "
        "7-point Gauss rule on those triangles, no near-singular treatment; docs/model.md "
        "section 4.6)"),
)


# ---------------------------------------------------------------------------
# views of the table
# ---------------------------------------------------------------------------

#: The sections, in the order of the table (and of config.toml).
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(k.section for k in KEYS))


def keys_of(section: str) -> tuple[Key, ...]:
    """The rows of one section, in the table's order."""
    return tuple(k for k in KEYS if k.section == section)


#: The rule of every key: ``SCHEMA[section][name]``.
SCHEMA: dict[str, dict[str, Rule]] = {s: {k.name: k.rule for k in keys_of(s)} for s in SECTIONS}
#: The default of every key the presets do not set: ``DEFAULTS[section][name]``.
DEFAULTS: dict[str, dict[str, Any]] = {
    s: {k.name: k.default for k in keys_of(s) if k.default is not PRESET} for s in SECTIONS}

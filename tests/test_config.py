"""Config: defaults, presets, overrides, round trip, and every class of bad input."""

from __future__ import annotations

import dataclasses
import math
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from capswim.config import (
    DEFAULTS, MIN_START_GAP, PRESETS, Config, ConfigError, config_from_dict, config_to_dict,
    config_to_toml, load_config, parse_override,
)


def write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------
# defaults and presets
# ---------------------------------------------------------------------------

def test_defaults_are_the_reference_setting():
    c = load_config()
    assert c.preset == "quick"
    assert (c.capsule.radius, c.capsule.Ca, c.capsule.bending) == (4.0, 0.15, 0.01)
    assert (c.capsule.damage_threshold, c.capsule.damage_hardening, c.capsule.rupture_damage) == (0.2, 2.0, 0.9)
    assert (c.capsule.bending_scheme, c.capsule.law, c.capsule.skalak_C) == (
        "cotangent", "neo-hookean", 1.0)
    assert (c.squirmer.radius, c.squirmer.B1, c.squirmer.beta, c.squirmer.theta_deg) == (1.0, 1.5, -3.0, 30.0)
    assert c.squirmer.position is None and c.squirmer.orientation == (1.0, 0.0, 0.0)
    assert (c.repulsion.alpha1, c.repulsion.alpha2, c.repulsion.cutoff, c.repulsion.distance) == (
        1000.0, 50.0, 0.5, "surface")
    assert c.field.kind == "none" and c.flow.kind == "none" and c.run.stop_on_rupture is True
    assert c.numerics == dataclasses.replace(
        c.numerics, backend="cpu", precision="float64", device=0, near_field_radius=2.0,
        near_singular_radius=3.0, near_singular_blend=0.0, singular_points=8, max_subdivision=8,
        volume_correction=False)
    # the quick preset
    assert (c.capsule.mesh_level, c.squirmer.mesh_level) == (3, 2)
    assert (c.run.dt, c.run.t_end, c.run.output_interval, c.run.snapshot_interval,
            c.run.checkpoint_interval) == (5e-3, 10.0, 0.05, 1.0, 2.0)


def test_paper_preset_measures_the_repulsion_node_to_node():
    """docs/model.md section 5: the reference work's distance in the paper preset,
    the surface distance (robust on coarse meshes) in the quick one; a file wins."""
    paper = load_config(preset="paper")
    assert paper.repulsion.distance == "nodes"
    assert (paper.capsule.mesh_level, paper.squirmer.mesh_level, paper.run.dt) == (5, 3, 5e-4)
    assert load_config(preset="quick").repulsion.distance == "surface"
    chosen = load_config(preset="paper", overrides=['repulsion.distance="surface"'])
    assert chosen.repulsion.distance == "surface"
    assert load_config(overrides=['repulsion.distance="sphere"']).repulsion.distance == "sphere"
    # the resolved configuration a run directory keeps says so too
    assert config_to_dict(paper)["repulsion"]["distance"] == "nodes"


def test_derived_quantities():
    c = load_config(overrides=["capsule.Ca=0.05", "squirmer.beta=3"])
    assert c.capsule.shear_modulus == pytest.approx(20.0, rel=1e-15)
    assert c.capsule.bending_modulus == pytest.approx(0.2, rel=1e-15)          # 0.01 * G_s * a_s^2
    assert c.capsule.damage_threshold_energy == pytest.approx(4.0, rel=1e-15)  # 0.2 * G_s
    assert c.capsule.damage_hardening_energy == pytest.approx(40.0, rel=1e-15)
    assert c.squirmer.B2 == pytest.approx(4.5, rel=1e-15)
    assert c.squirmer.swimming_speed == pytest.approx(1.0, rel=1e-15)
    # docs/model.md section 1: theta = 30 deg gives y0 = a_c sin(theta) = 2 a_s
    np.testing.assert_allclose(c.initial_position(), [0.0, 2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(c.field.unit_direction, [math.sqrt(3) / 2, 0.5, 0.0], atol=1e-15)


def test_orientation_and_position_helpers():
    c = load_config(overrides=["squirmer.orientation=[3, 4, 0]", "squirmer.position=[0.5, -1, 0.25]"])
    assert c.squirmer.orientation == (3.0, 4.0, 0.0)       # stored as written
    np.testing.assert_allclose(c.initial_orientation(), [0.6, 0.8, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(c.initial_position(), [0.5, -1.0, 0.25])   # overrides theta_deg
    c = load_config(overrides=["squirmer.theta_deg=-20"])
    np.testing.assert_allclose(c.initial_position(), [0.0, -4.0 * math.sin(math.radians(20)), 0.0],
                               rtol=1e-15)


def test_paper_preset_and_its_precedence(tmp_path):
    c = load_config(preset="paper")
    assert (c.capsule.mesh_level, c.squirmer.mesh_level) == (5, 3)
    assert (c.run.dt, c.run.t_end, c.run.output_interval, c.run.snapshot_interval,
            c.run.checkpoint_interval) == (5e-4, 150.0, 0.1, 5.0, 5.0)
    path = write(tmp_path, 'preset = "paper"\n[run]\ndt = 1e-3\n')
    from_file = load_config(path)
    assert from_file.preset == "paper" and from_file.run.dt == 1e-3 and from_file.run.t_end == 150.0
    argument_wins = load_config(path, preset="quick")
    assert argument_wins.preset == "quick" and argument_wins.run.t_end == 10.0
    assert argument_wins.run.dt == 1e-3                                   # the file still wins over the preset
    with pytest.raises(ConfigError, match=r"preset = 'fast' is not allowed: expected one of 'quick', 'paper'"):
        load_config(preset="fast")


def test_presets_cover_every_preset_dependent_key():
    for name, preset in PRESETS.items():
        for section, keys in preset.items():
            assert not set(keys) & set(DEFAULTS[section]), (name, section)
        config_from_dict({}, preset=name)                                 # complete and valid


# ---------------------------------------------------------------------------
# overrides
# ---------------------------------------------------------------------------

def test_overrides_apply_after_the_file(tmp_path):
    path = write(tmp_path, "[capsule]\nCa = 0.15\nbending = 0.0\n[field]\nkind = \"static\"\n")
    c = load_config(path, overrides=["capsule.Ca=0.05", "field.kind=rotating", "capsule.mesh_level=2"])
    assert (c.capsule.Ca, c.capsule.bending, c.field.kind, c.capsule.mesh_level) == (0.05, 0.0, "rotating", 2)


@pytest.mark.parametrize("text, section, key, value", [
    ("capsule.Ca=1", "capsule", "Ca", 1),
    (" capsule.Ca = 0.05 ", "capsule", "Ca", 0.05),
    ("field.kind=static", "field", "kind", "static"),         # a bare word is a string
    ('field.kind="static"', "field", "kind", "static"),
    ("squirmer.position=[0,0,0]", "squirmer", "position", [0, 0, 0]),
    ("run.stop_on_rupture=false", "run", "stop_on_rupture", False),
    ("capsule.Ca=1e-2", "capsule", "Ca", 0.01),
])
def test_parse_override(text, section, key, value):
    s, k, v = parse_override(text)
    assert (s, k) == (section, key) and v == value and type(v) is type(value)


def test_int_accepted_for_float_and_converted():
    c = load_config(overrides=["capsule.Ca=1", "squirmer.position=[0,1,0]"])
    assert type(c.capsule.Ca) is float and c.capsule.Ca == 1.0
    assert c.squirmer.position == (0.0, 1.0, 0.0) and all(type(v) is float for v in c.squirmer.position)


# ---------------------------------------------------------------------------
# round trip
# ---------------------------------------------------------------------------

def test_round_trip_of_defaults_and_of_a_full_config(tmp_path):
    for overrides in ([], ["squirmer.position=[0.1, 0.2, 0.3]", "squirmer.orientation=[0, 0.6, 0.8]",
                           "field.kind=rotating", "field.direction=[0.1, 0.7, 0.123456789012345678]",
                           "capsule.Ca=0.123456789", "run.dt=1e-3", "numerics.volume_correction=true",
                           "flow.kind=shear", "flow.shear_rate=-0.3", "capsule.enabled=false"]):
        c = load_config(preset="paper", overrides=overrides)
        text = config_to_toml(c)
        again = load_config(write(tmp_path, text))
        assert again == c
        assert config_from_dict(config_to_dict(c)) == c
        assert ("position" in text) == (c.squirmer.position is not None)


def test_toml_is_fully_resolved():
    d = config_to_dict(load_config())
    assert d["preset"] == "quick"
    assert set(d) == {"preset", "capsule", "squirmer", "repulsion", "field", "flow", "run", "numerics"}
    assert d["run"]["dt"] == 5e-3 and d["capsule"]["mesh_level"] == 3
    assert "position" not in d["squirmer"] and len(d["capsule"]) == 13 and len(d["numerics"]) == 10


# ---------------------------------------------------------------------------
# bad input: the message names the key, the value and what is allowed
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("override, message", [
    # wrong types
    ('capsule.Ca="x"', r"capsule\.Ca = 'x' is not allowed: expected a finite number in \[1e-50, 1e\+50\]"),
    ("capsule.Ca=true", r"capsule\.Ca = true is not allowed: expected a finite number in \[1e-50, 1e\+50\]"),
    ("capsule.mesh_level=3.0", r"capsule\.mesh_level = 3\.0 is not allowed: expected an integer in \[0, 7\]"),
    ("capsule.mesh_level=true", r"capsule\.mesh_level = true is not allowed"),
    ("capsule.enabled=1", r"capsule\.enabled = 1 is not allowed: expected true or false"),
    ("squirmer.position=[0, 0]", r"squirmer\.position = \[0, 0\] is not allowed: expected a list of 3"),
    ("squirmer.position=[0, true, 0]", r"squirmer\.position = \[0, True, 0\] is not allowed"),
    ("squirmer.orientation=1", r"squirmer\.orientation = 1 is not allowed"),
    ("field.kind=magnetic", r"field\.kind = 'magnetic' is not allowed: expected one of 'none', 'static', 'rotating'"),
    ("repulsion.distance=3", r"repulsion\.distance = 3 is not allowed: expected one of 'surface', 'nodes', 'sphere'"),
    ("capsule.bending_scheme=loop", r"capsule\.bending_scheme = 'loop' is not allowed: expected one of 'cotangent', 'fit', 'subdivision'"),
    ("capsule.law=mooney-rivlin", r"capsule\.law = 'mooney-rivlin' is not allowed: expected one of 'neo-hookean', 'skalak'"),
    ("capsule.skalak_C=0", r"capsule\.skalak_C = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("capsule.skalak_C=nan", r"capsule\.skalak_C = nan is not allowed"),
    # out of range, at and beyond the limits
    ("capsule.Ca=0", r"capsule\.Ca = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("capsule.radius=-4", r"capsule\.radius = -4 is not allowed: expected in \[1e-06, 1e\+06\]"),
    ("capsule.bending=-1e-9", r"capsule\.bending = -1e-09 is not allowed: expected in \[0, 1e\+50\]"),
    ("capsule.damage_hardening=0", r"capsule\.damage_hardening = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("capsule.rupture_damage=0", r"capsule\.rupture_damage = 0 is not allowed: expected in \(0, 1\]"),
    ("capsule.rupture_damage=1.0001", r"capsule\.rupture_damage = 1\.0001 is not allowed"),
    ("capsule.mesh_level=8", r"capsule\.mesh_level = 8 is not allowed: expected an integer in \[0, 7\]"),
    ("squirmer.mesh_level=-1", r"squirmer\.mesh_level = -1 is not allowed"),
    ("squirmer.B1=0", r"squirmer\.B1 = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("squirmer.B1=1e51", r"squirmer\.B1 = 1e\+51 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("squirmer.beta=-1e51", r"squirmer\.beta = -1e\+51 is not allowed: expected in \[-1e\+50, 1e\+50\]"),
    ("squirmer.B1=inf", r"squirmer\.B1 = inf is not allowed: expected a finite number"),
    ("squirmer.beta=nan", r"squirmer\.beta = nan is not allowed: expected a finite number"),
    ("squirmer.theta_deg=-90.5", r"squirmer\.theta_deg = -90\.5 is not allowed: expected in \[-90, 90\]"),
    ("squirmer.orientation=[0, 0, 0]", r"squirmer\.orientation = \[0, 0, 0\] is not allowed: .*length is in \[1e-100, 1e\+100\]"),
    ("repulsion.alpha1=-1", r"repulsion\.alpha1 = -1 is not allowed: expected in \[0, 1e\+50\]"),
    ("repulsion.alpha2=0", r"repulsion\.alpha2 = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("repulsion.cutoff=0", r"repulsion\.cutoff = 0 is not allowed: expected in \[1e-06, 1e\+06\]"),
    ("field.amplitude=-30", r"field\.amplitude = -30 is not allowed: expected in \[0, 1e\+50\]"),
    ("field.direction=[0.0, 0.0, 0.0]", r"field\.direction = \[0\.0, 0\.0, 0\.0\] is not allowed"),
    ("field.omega=inf", r"field\.omega = inf is not allowed"),
    ("flow.shear_rate=nan", r"flow\.shear_rate = nan is not allowed"),
    ("run.dt=0", r"run\.dt = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("run.t_end=-1", r"run\.t_end = -1 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("run.snapshot_interval=0", r"run\.snapshot_interval = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("run.checkpoint_interval=-2", r"run\.checkpoint_interval = -2 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("run.output_interval=1e-3", r"run\.output_interval = 0\.001 is not allowed: expected >= run\.dt = 0\.005"),
    ("numerics.backend=gpu", r"numerics\.backend = 'gpu' is not allowed: expected one of 'cpu', 'cuda'"),
    ("numerics.device=-1", r"numerics\.device = -1 is not allowed: expected an integer in \[0, 1023\]"),
    ("numerics.device=1.0", r"numerics\.device = 1\.0 is not allowed: expected an integer in \[0, 1023\]"),
    ("numerics.precision=float32", r"numerics\.precision = 'float32' is not allowed: expected one of 'float64', 'mixed'"),
    ("numerics.singular_points=1", r"numerics\.singular_points = 1 is not allowed: expected an integer in \[2, 32\]"),
    ("numerics.singular_points=33", r"numerics\.singular_points = 33 is not allowed"),
    ("numerics.max_subdivision=13", r"numerics\.max_subdivision = 13 is not allowed: expected an integer in \[0, 12\]"),
    ("numerics.near_field_radius=0", r"numerics\.near_field_radius = 0 is not allowed: expected in \[1e-50, 1e\+50\]"),
    ("numerics.near_singular_blend=1.0", r"numerics\.near_singular_blend = 1\.0 is not allowed: expected in \[0, 1\)"),
    ("numerics.near_singular_blend=-0.1", r"numerics\.near_singular_blend = -0\.1 is not allowed: expected in \[0, 1\)"),
    ('numerics.near_singular_blend="x"', r"numerics\.near_singular_blend = 'x' is not allowed: expected a finite number in \[0, 1\)"),
    ("numerics.near_singular_blend=nan", r"numerics\.near_singular_blend = nan is not allowed: expected a finite number in \[0, 1\)"),
    ("numerics.volume_correction=yes", r"numerics\.volume_correction = 'yes' is not allowed: expected true or false"),
    # consistency across keys
    ("squirmer.radius=4", r"squirmer\.radius = 4\.0 is not allowed: expected < capsule\.radius = 4\.0"),
    ("squirmer.theta_deg=47", r"squirmer\.theta_deg = 47\.0 is not allowed: .*\|theta_deg\| <= 46\.4688 for"),
    ("squirmer.position=[2.5, 2.0, 0.0]", r"squirmer\.position = \[2\.5, 2\.0, 0\.0\] is not allowed: the squirmer must fit"),
    # bad --set syntax and unknown names
    ("capsule.Ca", r"bad override 'capsule\.Ca': expected section\.key=value"),
    ("Ca=0.1", r"bad override 'Ca=0\.1': the name must be section\.key"),
    ("capsule.Ca.x=0.1", r"the name must be section\.key"),
    ("capsule.Ca=", r"bad override 'capsule\.Ca=': no value after '='"),
    ("capsule.Ca=[1, 2", r"bad override 'capsule\.Ca=\[1, 2': '\[1, 2' is not a TOML value"),
    ("capsule.ca=0.1", r"unknown key capsule\.ca \(did you mean 'Ca'\?\)"),
    ("capsule.damage_treshold=0.1", r"unknown key capsule\.damage_treshold \(did you mean 'damage_threshold'\?\)"),
    ("squirmr.beta=0", r"unknown section \[squirmr\] \(did you mean 'squirmer'\?\)"),
    ("capsule.xyzzy=0", r"unknown key capsule\.xyzzy; allowed in \[capsule\]: enabled, radius"),
])
def test_bad_input_is_named(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=[override])


@pytest.mark.parametrize("override", [
    "capsule.bending=0", "capsule.damage_threshold=0", "capsule.rupture_damage=1",
    "capsule.mesh_level=0", "capsule.mesh_level=7", "squirmer.theta_deg=46",
    "squirmer.theta_deg=-46", "squirmer.beta=-5", "repulsion.alpha1=0", "field.amplitude=0",
    "numerics.singular_points=2", "numerics.singular_points=32", "numerics.max_subdivision=0",
    "numerics.max_subdivision=12", "numerics.near_singular_blend=0",
    "numerics.near_singular_blend=0.999", "run.output_interval=5e-3", "flow.shear_rate=0",
    "squirmer.position=[0, 0, 2.9]", "capsule.enabled=false",
    'capsule.bending_scheme="subdivision"', 'capsule.law="skalak"', "capsule.skalak_C=1e-3",
])
def test_limits_that_are_allowed_are_kept_and_round_trip(override, tmp_path):
    """A value at the edge of its range is accepted, stored as given, and survives the TOML."""
    key, _, text = override.partition("=")
    section, name = key.split(".")
    expected = tomllib.loads(f"v = {text}")["v"]
    c = load_config(overrides=[override])
    assert config_to_dict(c)[section][name] == expected
    again = load_config(write(tmp_path, config_to_toml(c)))
    assert again == c and config_to_dict(again)[section][name] == expected


def test_start_limit_follows_the_gap():
    """theta_max = asin((a_c - a_s - gap) / a_c): just inside passes, just outside fails."""
    theta_max = math.degrees(math.asin((4.0 - 1.0 - MIN_START_GAP) / 4.0))
    load_config(overrides=[f"squirmer.theta_deg={theta_max - 1e-6}"])
    with pytest.raises(ConfigError, match="squirmer.theta_deg"):
        load_config(overrides=[f"squirmer.theta_deg={theta_max + 1e-6}"])
    # a free squirmer (no capsule) may start anywhere
    load_config(overrides=["capsule.enabled=false", "squirmer.theta_deg=90"])


@pytest.mark.parametrize("scheme", ["subdivision", "fit"])
def test_subdivision_and_fit_bending_need_a_refined_mesh(scheme):
    with pytest.raises(ConfigError, match=rf"capsule\.mesh_level = 0 is not allowed with "
                                          rf"capsule\.bending_scheme = '{scheme}': expected >= 1"):
        load_config(overrides=[f"capsule.bending_scheme={scheme}", "capsule.mesh_level=0"])
    c = load_config(overrides=[f"capsule.bending_scheme={scheme}", "capsule.mesh_level=1"])
    assert c.capsule.bending_scheme == scheme
    c = load_config(overrides=["capsule.bending_scheme=cotangent", "capsule.mesh_level=0"])
    assert c.capsule.mesh_level == 0


def test_both_bodies_disabled():
    with pytest.raises(ConfigError, match="at least one of the capsule and the squirmer must be enabled"):
        load_config(overrides=["capsule.enabled=false", "squirmer.enabled=false"])


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match=r"cannot read config file '.*missing\.toml'"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match=r"is not valid TOML"):
        load_config(write(tmp_path, "[capsule\nCa = 0.1\n"))
    with pytest.raises(ConfigError, match=r"unknown key capsule\.Caa \(did you mean 'Ca'\?\)"):
        load_config(write(tmp_path, "[capsule]\nCaa = 0.1\n"))
    with pytest.raises(ConfigError, match=r"unknown section \[runs\] \(did you mean 'run'\?\)"):
        load_config(write(tmp_path, "[runs]\ndt = 0.1\n"))
    with pytest.raises(ConfigError, match=r"capsule must be a table \[capsule\] of keys, got 1"):
        load_config(write(tmp_path, "capsule = 1\n"))
    with pytest.raises(ConfigError, match=r"unknown section \[dt\]"):
        load_config(write(tmp_path, "dt = 0.1\n"))
    with pytest.raises(ConfigError, match=r"capsule\.Ca = 'small' is not allowed"):
        load_config(write(tmp_path, "[capsule]\nCa = \"small\"\n"))


def test_config_error_is_a_value_error_and_overrides_must_be_a_sequence():
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ConfigError, match="sequence of 'section.key=value' strings"):
        load_config(overrides="capsule.Ca=0.1")


def test_config_objects_are_frozen():
    c = load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.capsule.Ca = 1.0
    assert isinstance(c, Config) and hash(c) == hash(load_config())


# ---------------------------------------------------------------------------
# the configuration reference's examples are valid
# ---------------------------------------------------------------------------

DOC = Path(__file__).resolve().parents[1] / "docs" / "config.md"


def test_docs_example_and_set_lines_are_valid():
    text = DOC.read_text()
    example = text.split("## Example", 1)[1].split("```toml", 1)[1].split("```", 1)[0]
    c = config_from_dict(tomllib.loads(example))
    assert (c.capsule.Ca, c.squirmer.beta, c.field.kind, c.run.t_end) == (0.05, 3.0, "static", 40.0)
    commands = [ln.split("#")[0].strip() for ln in text.splitlines() if ln.startswith("    capswim run")]
    assert len(commands) == 6
    for line in commands:
        argv = shlex.split(line)[2:]
        sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
        preset = argv[argv.index("--preset") + 1] if "--preset" in argv else None
        assert sets
        load_config(preset=preset, overrides=sets)


def test_docs_name_every_key_with_its_default():
    text = DOC.read_text()
    full = config_to_dict(load_config(overrides=["squirmer.position=[0, 0, 0]"]))
    for section, keys in full.items():
        if section == "preset":
            continue
        body = text.split(f"## `[{section}]`", 1)[1].split("\n## ", 1)[0]
        for key, value in keys.items():
            row = [ln for ln in body.splitlines() if ln.startswith(f"| `{key}` |")]
            assert len(row) == 1, f"{section}.{key} missing from docs/config.md"
            if key not in PRESETS["quick"].get(section, {}) and key != "position":
                default = DEFAULTS[section][key]
                shown = {True: "`true`", False: "`false`"}.get(default) if isinstance(default, bool) else None
                shown = shown or (f'`"{default}"`' if isinstance(default, str) else None)
                shown = shown or (f"`{default}`".replace("'", "") if isinstance(default, list) else repr(default))
                assert f"| {shown} " in row[0], (section, key, shown, row[0])


def test_a_huge_bad_value_is_quoted_cut():
    with pytest.raises(ConfigError) as err:
        load_config(overrides=['capsule.bending_scheme="' + "x" * 100_000 + '"'])
    message = str(err.value)
    assert len(message) < 300 and "(100002 characters)" in message, message[:400]
    assert "expected one of 'cotangent', 'fit', 'subdivision'" in message


# ---------------------------------------------------------------------------
# one table for every key (issue 24, item 3)
# ---------------------------------------------------------------------------

def test_the_tables_of_docs_config_are_the_key_tables():
    """docs/config.md's key and preset tables are what the key table renders, to the
    character; after a change of the table, rewrite them with
    ``python -m capswim.config.reference docs/config.md``."""
    from capswim.config.reference import with_tables

    text = DOC.read_text(encoding="utf-8")
    assert with_tables(text) == text


def test_the_docs_check_fails_on_any_difference():
    from capswim.config.reference import with_tables

    text = DOC.read_text(encoding="utf-8")
    for old, new in [("| 0.15 |", "| 0.16 |"), ("| `a_s` |", "| `a_c` |"),
                     ("| `capsule.mesh_level` | 3 ", "| `capsule.mesh_level` | 4 "),
                     ("| integer | – | preset |", "| number | – | preset |")]:
        assert old in text, old
        assert with_tables(text.replace(old, new, 1)) != text.replace(old, new, 1)
    with pytest.raises(ValueError, match="no heading"):
        with_tables(text.replace("## `[flow]`", "## flow"))


def test_the_dataclasses_schema_defaults_and_presets_come_from_the_key_table():
    from capswim import config as cfg
    from capswim.config.params import SECTION_CLASSES

    assert cfg.SECTIONS == ("capsule", "squirmer", "repulsion", "field", "flow", "run", "numerics")
    for section, cls in SECTION_CLASSES.items():
        rows = [k for k in cfg.KEYS if k.section == section]
        fields = dataclasses.fields(cls)
        assert [f.name for f in fields] == [k.name for k in rows] == list(cfg.SCHEMA[section])
        assert all(f.default is dataclasses.MISSING for f in fields)   # the defaults: the table's
        for k in rows:
            assert cfg.SCHEMA[section][k.name] is k.rule
            if k.default is cfg.PRESET:
                assert k.name not in cfg.DEFAULTS[section]
                assert {p: PRESETS[p][section][k.name] for p in cfg.PRESET_NAMES} == k.presets
            else:
                assert cfg.DEFAULTS[section][k.name] == k.default and not k.presets
    assert len({k.dotted for k in cfg.KEYS}) == len(cfg.KEYS)


def test_the_defaults_the_physics_owns_are_taken_from_it():
    from capswim.membrane import RUPTURE_DAMAGE, membrane_state
    from capswim.quadrature import QuadratureSettings

    q = QuadratureSettings()
    assert DEFAULTS["capsule"]["rupture_damage"] == RUPTURE_DAMAGE == 0.9
    assert membrane_state(RUPTURE_DAMAGE) == "ruptured"
    for name in ("near_field_radius", "near_singular_radius", "near_singular_blend",
                 "singular_points", "max_subdivision", "off_surface"):
        assert DEFAULTS["numerics"][name] == getattr(q, name), name


def test_a_configuration_pickles_by_reference():
    import pickle

    c = load_config(preset="paper", overrides=["squirmer.position=[0, 1, 0]"])
    assert pickle.loads(pickle.dumps(c)) == c
    assert type(c.capsule).__module__ == "capswim.config.params"

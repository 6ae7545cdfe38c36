"""``numerics.near_singular_blend``: the off-surface correction blended out across its radius.

docs/model.md section 4.6: with ``b > 0`` each listed face's correction (its
subdivided integral minus its point forces) is weighted by the C1 smoothstep
of its centroid distance, 1 within ``R (1 - b)``, 0 at ``R``; ``b = 0`` is the
reference rule, bit for bit. Checked here: ``b = 0`` is today's kernel call;
the fast kernel and its simple twin agree at ``b = 0.5`` on both of the fast
kernel's paths; the correction is continuous where a face leaves the list
(and jumps there at ``b = 0``); the blended rule is still accurate; the key's
bad values are named; runs without the key read it as 0.
"""

from pathlib import Path

import numba
import numpy as np
import pytest

from capswim import icosphere, io
from capswim import quadrature as q
from capswim.config import ConfigError, load_config
from capswim.quadrature import near_singular
from test_single_layer import wobbly_sphere   # the perturbed sphere of the simple-twin test

RESULTS = Path(__file__).resolve().parents[1] / "examples" / "validation" / "results"


# ---------------------------------------------------------------------------
# the weight
# ---------------------------------------------------------------------------

def test_the_weight_is_the_c1_smoothstep_across_the_outer_fraction_of_the_radius():
    R, b = 2.0, 0.25
    d = np.array([0.0, 1.0, 1.5, 1.75, 1.875, 2.0, 2.5])
    w = q.blend_weights(d, R, b)
    s = (R - 1.75) / (b * R)
    np.testing.assert_array_equal(w[[0, 1, 2, 5, 6]], [1, 1, 1, 0, 0])
    assert w[3] == pytest.approx(s * s * (3 - 2 * s)) == 0.5 and w[4] == pytest.approx(0.15625)
    # C1: the one-sided slopes at both ends of the band vanish
    eps = 1e-6
    for edge in (R * (1 - b), R):
        assert abs(q.blend_weights(edge - eps, R, b) - q.blend_weights(edge + eps, R, b)) < 1e-10
    np.testing.assert_array_equal(q.blend_weights(d, R, 0.0), np.ones_like(d))


# ---------------------------------------------------------------------------
# 1. blend 0 is the reference rule, bit for bit
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("weights", ["barycentric", "mixed"])
def test_blend_0_is_the_kernel_call_of_the_reference_rule_bit_for_bit(weights):
    """The unblended lists go to the kernels' build without weights (None), the
    kernels as before the key existed with the weighting pruned away: the same
    floats, not just close ones."""
    m, f, x = wobbly_sphere()
    settings = q.QuadratureSettings(near_singular_blend=0.0)
    shares = q.corner_shares(m, weights)
    ptr, near = q.near_pairs(m, x, settings.near_singular_radius * m.mean_edge_length)
    counts = np.diff(ptr)
    fast = near_singular._target_correction_kernel(
        x, m.nodes, m.faces, f, shares, ptr, near, None, q.GAUSS7_BARY, q.GAUSS7_WEIGHTS,
        float(settings.subdivision_ratio), settings.off_surface_depth, np.flatnonzero(counts),
        3 * int(counts.max()), 8 * numba.get_num_threads())
    simple = near_singular._target_correction_simple(
        x, m.nodes, m.faces, f, shares, ptr, near, None, q.GAUSS7_BARY, q.GAUSS7_WEIGHTS,
        float(settings.subdivision_ratio), settings.off_surface_depth)
    np.testing.assert_array_equal(q.target_correction(m, f, shares, x, settings), fast)
    np.testing.assert_array_equal(q.target_correction(m, f, shares, x, q.QuadratureSettings()),
                                  fast)
    np.testing.assert_array_equal(q.target_correction_direct(m, f, shares, x, settings), simple)


# ---------------------------------------------------------------------------
# 2. the fast kernel and its simple twin agree with the blend, on both paths
# ---------------------------------------------------------------------------

def band_paths(m, x, pairs, radius, blend, ratio, depth):
    """How many pairs of weight in (0, 1) the fast kernel integrates as they stand (the
    8-lane 7-point rule: longest edge within ``ratio`` times the distance to the
    nearest corner or centroid) and how many by subdivision."""
    ptr, near = pairs
    owner = np.repeat(np.arange(len(x)), np.diff(ptr))
    corners = m.nodes[m.faces[near]]                                   # (P, 3, 3)
    w = q.blend_weights(np.linalg.norm(x[owner] - m.face_centroids[near], axis=1),
                        radius, blend)
    edges = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).max(axis=1)
    points = np.concatenate([corners, m.face_centroids[near][:, None]], axis=1)
    dist = np.linalg.norm(points - x[owner][:, None], axis=2).min(axis=1)
    band = (w > 0) & (w < 1)
    leaf = (depth == 0) | (edges <= ratio * dist)
    return int(np.sum(band & leaf)), int(np.sum(band & ~leaf))


@pytest.mark.parametrize("weights", ["barycentric", "mixed"])
@pytest.mark.parametrize("ratio,depth,paths", [(1.0, 8, "both"), (0.5, 3, "both"),
                                               (0.3, 8, "subdivided"), (1.0, 0, "leaves")])
def test_blended_correction_equals_its_simple_twin(weights, ratio, depth, paths):
    m, f, x = wobbly_sphere()
    settings = q.QuadratureSettings(subdivision_ratio=ratio, max_subdivision=depth,
                                    near_singular_blend=0.5)
    radius = settings.near_singular_radius * m.mean_edge_length
    shares = q.corner_shares(m, weights)
    pairs = q.near_pairs(m, x, radius)
    leaves, subdivided = band_paths(m, x, pairs, radius, 0.5, ratio, depth)
    # the band's pairs on the paths this case is meant to exercise (ratio 1: 7 334 and 256)
    assert (leaves > 200, subdivided > 200) == {"both": (True, True), "leaves": (True, False),
                                                "subdivided": (False, True)}[paths]
    a = q.target_correction(m, f, shares, x, settings, pairs)
    b = q.target_correction_direct(m, f, shares, x, settings, pairs)
    assert np.all(np.isfinite(a)) and np.abs(b).max() > 0
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())
    unblended = q.target_correction(m, f, shares, x, q.QuadratureSettings(
        subdivision_ratio=ratio, max_subdivision=depth), pairs)
    assert np.abs(a - unblended).max() > 1e-6 * np.abs(b).max()     # the blend does something


# ---------------------------------------------------------------------------
# 3. continuity where a face leaves the list
# ---------------------------------------------------------------------------

def crossing():
    """A deformed level-3 sphere (its own mean edge 4 % above its reference's), a random
    density, a target 2 % off a node, and the line along which one listed face's
    centroid distance grows through ``R = 3`` reference mean edges at ``tau = 0``."""
    rng = np.random.default_rng(7)
    reference = icosphere(3)
    mesh = reference.with_nodes(reference.nodes * [1.2, 1.0, 0.9])
    f = rng.normal(size=(mesh.n_nodes, 3))
    radius = 3.0 * reference.mean_edge_length
    x0 = mesh.nodes[5] * 1.02
    d = np.linalg.norm(mesh.face_centroids - x0, axis=1)
    t = np.argmin(np.where(d < radius, radius - d, np.inf))        # the last face inside R
    e = (x0 - mesh.face_centroids[t]) / d[t]
    start = x0 + (radius - d[t]) * e                               # that face's distance is R

    def velocity(blend, tau):
        settings = q.QuadratureSettings(near_singular_blend=blend)
        return q.single_layer(mesh, f, (start + tau * e)[None], settings=settings,
                              reference=reference)[0]
    return velocity


@pytest.mark.parametrize("blend", [0.0, 0.5])
def test_the_correction_is_continuous_where_a_face_leaves_the_list_with_a_blend(blend):
    """Steps ``delta`` straddling the crossing: with the blend the change is the
    derivative times ``delta`` (measured 0.27 delta, slope 1.00); without it the
    face's correction (1.8e-4) however small the step (slope 0.00)."""
    velocity = crossing()
    steps = np.array([1e-7, 1e-6, 1e-5, 1e-4])
    change = np.array([np.linalg.norm(velocity(blend, s / 2) - velocity(blend, -s / 2))
                       for s in steps])
    slope = np.polyfit(np.log(steps), np.log(change), 1)[0]
    if blend == 0:
        assert change[0] > 5e-5 and slope < 0.05, (change, slope)
    else:
        assert change[0] < 1.0 * steps[0] and 0.95 < slope < 1.05, (change, slope)
        np.testing.assert_allclose(change / steps, change[0] / steps[0], rtol=1e-3)


# ---------------------------------------------------------------------------
# 4. the blended rule is still accurate
# ---------------------------------------------------------------------------

def test_the_blended_correction_stays_close_to_the_refined_integral():
    """Targets 0.05 - 2.5 mean edges inside and outside a level-3 sphere, a smooth
    density; reference: every face by subdivision (ratio 0.3, depth 12). Measured
    (largest error over |u|): unblended 2.0e-3 - 2.7e-3 (the nodal far field's own
    error), blend 0.5 at most 1.45 times that, and both far below the uncorrected
    nodal rule's 6e-2 at 0.05 edges."""
    m = icosphere(3)
    h = m.mean_edge_length
    n = m.nodes / np.linalg.norm(m.nodes, axis=1)[:, None]
    f = [0.3, -0.2, 0.5] + 0.7 * n + 0.4 * np.cross([0.0, 0.0, 1.0], n) + 0.3 * n[:, :1] * n
    dirs = np.random.default_rng(5).normal(size=(60, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    rules = {"reference": q.QuadratureSettings(near_singular_radius=100.0, subdivision_ratio=0.3,
                                               max_subdivision=12),
             "unblended": q.QuadratureSettings(),
             "blended": q.QuadratureSettings(near_singular_blend=0.5),
             "nodal": q.QuadratureSettings(near_singular_radius=0.0)}
    for depth in (0.05, 0.3, 1.0, 2.5):
        for side in (-1, 1):
            x = dirs * (1 + side * depth * h)
            u = {name: single for name, single in
                 ((name, q.single_layer(m, f, x, settings=s)) for name, s in rules.items())}
            scale = np.linalg.norm(u["reference"], axis=1).max()
            err = {name: np.linalg.norm(u[name] - u["reference"], axis=1).max() / scale
                   for name in ("unblended", "blended", "nodal")}
            assert 1e-3 < err["unblended"] < 3e-3, (depth, side, err)
            assert 0.7 * err["unblended"] < err["blended"] < 1.6 * err["unblended"], (depth, err)
            if depth == 0.05:
                assert err["nodal"] > 10 * err["blended"], err


# ---------------------------------------------------------------------------
# 5. the key
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("value,shown", [("1.0", "1.0"), ("-0.1", "-0.1"), ('"x"', "'x'"),
                                         ("inf", "inf")])
def test_a_bad_blend_is_named_with_its_range(value, shown):
    with pytest.raises(ConfigError, match=rf"numerics\.near_singular_blend = {shown} is not "
                                          rf"allowed: expected .*in \[0, 1\)"):
        load_config(overrides=[f"numerics.near_singular_blend={value}"])
    bad = float(value) if value != '"x"' else np.nan
    with pytest.raises(ValueError, match=r"near_singular_blend must be a finite number in \[0, 1\)"):
        q.QuadratureSettings(near_singular_blend=bad)


def test_a_bad_blend_on_the_command_line_exits_2(capsys, tmp_path, monkeypatch):
    from capswim.cli import EXIT_BAD_INPUT, main
    monkeypatch.chdir(tmp_path)
    for value in ("1.0", "-0.1", "x"):
        assert main(["run", "--set", f"numerics.near_singular_blend={value}"]) == EXIT_BAD_INPUT
        last = capsys.readouterr().err.strip().splitlines()[-1]
        assert last.startswith("capswim: error: ") and "numerics.near_singular_blend" in last
        assert "in [0, 1)" in last, last
    assert not any(tmp_path.iterdir())


def test_the_problem_takes_the_blend_from_the_configuration():
    from capswim.stepper import make_problem
    config = load_config(overrides=["numerics.near_singular_blend=0.5", "capsule.mesh_level=1",
                                    "squirmer.mesh_level=0"])
    assert make_problem(config).settings.near_singular_blend == 0.5


# ---------------------------------------------------------------------------
# runs written before the key existed
# ---------------------------------------------------------------------------

def kept_run():
    runs = sorted(RESULTS.glob("*/runs/*/" + io.CONFIG_FILE))
    assert runs, RESULTS
    return runs[0].parent


def test_a_kept_run_without_the_key_reads_it_as_0_and_is_reused():
    """examples/validation/results: config.toml files of runs made before the key; a
    campaign's case of the same configuration reuses them, one with a blend does not."""
    from capswim.studies import SweepError
    from capswim.studies.plan import Case
    from capswim.studies.sweep import check_reusable

    run = kept_run()
    assert "near_singular_blend" not in (run / io.CONFIG_FILE).read_text()
    config = load_config(run / io.CONFIG_FILE)
    assert config.numerics.near_singular_blend == 0.0
    same = load_config(run / io.CONFIG_FILE, overrides=["numerics.near_singular_blend=0"])
    check_reusable(Case(run.name, {}, same), run)
    blended = load_config(run / io.CONFIG_FILE, overrides=["numerics.near_singular_blend=0.5"])
    with pytest.raises(SweepError, match="holds a run of another configuration"):
        check_reusable(Case(run.name, {}, blended), run)


def test_a_checkpoint_without_the_key_resumes_as_blend_0(tmp_path):
    from capswim.resume import config_fingerprint, fingerprint_changes

    config = load_config()
    stored = {k: v for k, v in config_fingerprint(config).items()
              if k != "numerics.near_singular_blend"}
    assert fingerprint_changes(stored, config, tmp_path) == []
    blended = load_config(overrides=["numerics.near_singular_blend=0.5"])
    with pytest.raises(io.RunDirectoryError,
                       match=r"numerics\.near_singular_blend \(0\.0 at the checkpoint, 0\.5 now\)"):
        fingerprint_changes(stored, blended, tmp_path)

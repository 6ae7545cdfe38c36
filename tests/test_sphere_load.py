"""``repulsion.sphere_load``: the sphere law's pressure loaded at the nodes or consistently.

docs/model.md section 5: ``"nodal"`` (the default) gives node ``i`` ``A_i p(r_i) n_i``;
``"consistent"`` gives it ``int phi_i(y) p(r(y)) n(y) dS(y)`` over the flat P1 triangles,
``p = F(r) / A_ref``. Checked here: ``"nodal"`` is the law as it was, bit for bit; the
consistent load is a brute-force integral's to rounding of the rule and its subdivision is
converged at ``alpha2 = 50`` on level-4 and level-5 capsules in contact; where the pressure
is nearly uniform over the elements the two loads agree to the discretisation; the load is
continuous in the squirmer's position and balances force and moment; the key's bad values
and combinations are named, and runs and checkpoints without the key read it as "nodal".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from capswim import io
from capswim.cli import main
from capswim.config import ConfigError, load_config
from capswim.contact import (SPHERE_LOAD_SUBDIVISION, SPHERE_REFERENCE_AREA, Contact,
                             consistent_sphere_forces, sphere_repulsion,
                             sphere_repulsion_magnitude, subdivided_rule)
from capswim.mesh import icosphere

PAPER = {"alpha1": 1000.0, "alpha2": 50.0}
RESULTS = Path(__file__).resolve().parents[1] / "examples" / "validation" / "results"
#: A direction off every symmetry axis of the icosphere.
AXIS = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])


def in_contact(level, gap):
    """A capsule of radius 4 (icosphere ``level``) and the centre of a unit squirmer inside
    it whose exact sphere is ``gap`` from the nodes' sphere, along :data:`AXIS`."""
    return icosphere(level, 4.0), (4.0 - 1.0 - gap) * AXIS


def wobbly_capsule(level=4, radius=4.0, seed=7):
    """A capsule sphere with its nodes displaced radially by a smooth field (as in
    tests/test_contact.py: a deformed membrane)."""
    mesh = icosphere(level, radius)
    k = np.random.default_rng(seed).standard_normal(3)
    bump = 1.0 + 0.01 * np.sin(mesh.nodes @ k / radius)
    return mesh.with_nodes(mesh.nodes * bump[:, None])


def nodal_as_before(mesh, center, radius, *, alpha1, alpha2, cutoff):
    """The sphere law as it was before the key (main at de8598d), copied: on_capsule, min_gap,
    n_pairs, (force, moment) on the squirmer."""
    rel = mesh.nodes - center
    dist = np.linalg.norm(rel, axis=1)
    r = dist - radius
    hit = r <= cutoff
    on_capsule = np.zeros((mesh.n_nodes, 3))
    n = rel[hit] / dist[hit, None]
    mag = sphere_repulsion_magnitude(r[hit], alpha1=alpha1, alpha2=alpha2)
    forces = (mesh.mixed_areas[hit] * mag / (SPHERE_REFERENCE_AREA * radius ** 2))[:, None] * n
    on_capsule[hit] = forces
    moment = np.cross(radius * n, -forces).sum(axis=0)
    return on_capsule, float(r.min()), int(hit.sum()), (-forces.sum(axis=0), moment)


def brute_force(mesh, center, radius, *, alpha1, alpha2, cutoff, n=40):
    """``int phi_i p n dS`` by an independent rule: on each face near the sphere, the
    Duffy map of the unit square with ``n x n`` Gauss-Legendre points, one face at a time.
    Returns the nodal forces ``(N, 3)``."""
    x, w = np.polynomial.legendre.leggauss(n)
    s, t = np.meshgrid(0.5 * (x + 1), 0.5 * (x + 1), indexing="ij")
    ws = np.outer(0.5 * w, 0.5 * w)
    u, v = s.ravel(), (s * t).ravel()              # (u, v) in the triangle, Jacobian s
    wq = (ws * s).ravel() * 2.0                    # weights summing to 1 on the triangle
    lam = np.stack([1.0 - u, u - v, v], axis=1)    # barycentric (Q, 3)
    forces = np.zeros((mesh.n_nodes, 3))
    r_nodes = np.linalg.norm(mesh.nodes - center, axis=1) - radius
    for f, corners in enumerate(mesh.faces):
        if r_nodes[corners].min() > cutoff + 0.5:  # a generous margin: edges <= 0.35
            continue
        y = lam @ mesh.nodes[corners]
        rel = y - center
        dist = np.linalg.norm(rel, axis=1)
        r = dist - radius
        p = np.where(r <= cutoff, sphere_repulsion_magnitude(r, alpha1=alpha1, alpha2=alpha2)
                     / (SPHERE_REFERENCE_AREA * radius ** 2), 0.0)
        dF = (mesh.face_areas[f] * wq * p / dist)[:, None] * rel
        forces[corners] += lam.T @ dF
    return forces


# ---------------------------------------------------------------------------
# the default is the law as it was
# ---------------------------------------------------------------------------

def test_nodal_is_the_sphere_law_as_it_was_bit_for_bit():
    for level, centre in ((3, [2.85, 0.2, -0.1]), (4, [2.8, 0.5, 0.1]), (4, [0.1, -2.9, 0.3])):
        mesh, centre = wobbly_capsule(level), np.array(centre)
        forces, gap, n_pairs, (force, moment) = nodal_as_before(mesh, centre, 1.0, cutoff=0.5,
                                                                **PAPER)
        assert n_pairs > 3
        for rep in (sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, **PAPER),
                    sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, load="nodal", **PAPER),
                    Contact(cutoff=0.5, distance="sphere", **PAPER).repulsion(
                        np.zeros((0, 3)), mesh, centre, 1.0)):
            np.testing.assert_array_equal(rep.on_capsule, forces)
            np.testing.assert_array_equal(rep.sphere_load[0], force)
            np.testing.assert_array_equal(rep.sphere_load[1], moment)
            assert (rep.min_gap, rep.n_pairs) == (gap, n_pairs)


# ---------------------------------------------------------------------------
# the consistent load: the integral, its convergence
# ---------------------------------------------------------------------------

def test_the_subdivided_rule_integrates_polynomials_and_sums_to_one():
    """The 7-point rule on 4^k sub-triangles: weights sum to 1, points inside, and
    barycentric monomials of degree 5 integrate exactly (int l0^a l1^b l2^c = 2 a! b! c! /
    (a + b + c + 2)! of the area)."""
    from math import factorial
    for k in (0, 1, 2, 3):
        bary, w = subdivided_rule(k)
        assert bary.shape == (7 * 4 ** k, 3) and w.shape == (7 * 4 ** k,)
        assert w.sum() == pytest.approx(1.0, abs=1e-14) and bary.min() > 0
        np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-15)
        for a, b, c in ((5, 0, 0), (2, 2, 1), (1, 3, 1), (0, 0, 4)):
            exact = 2.0 * factorial(a) * factorial(b) * factorial(c) / factorial(a + b + c + 2)
            got = (w * bary[:, 0] ** a * bary[:, 1] ** b * bary[:, 2] ** c).sum()
            assert got == pytest.approx(exact, rel=1e-12)


@pytest.mark.parametrize("level, gap", [(4, 0.1), (4, 0.2), (5, 0.1)])
def test_consistent_load_is_a_brute_force_integral(level, gap):
    """Every nodal force equals an independent, much finer integral (a 40 x 40 Duffy-Gauss
    rule on each face, converged to 1e-10) to 1e-7 of the largest (measured 3.5e-8 to
    4.7e-8 at level 4, 1.7e-9 at level 5), and the total to 1e-8 (measured 1.4e-9 and
    4.2e-9 at level 4, 4e-11 at level 5); the consistent load
    differs from the nodal one (by 10-15 % in total here: the flat triangles' chords are
    closer to the sphere than their corners)."""
    mesh, centre = in_contact(level, gap)
    rep = sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, load="consistent", **PAPER)
    ref = brute_force(mesh, centre, 1.0, cutoff=0.5, **PAPER)
    scale = np.abs(ref).max()
    assert np.abs(rep.on_capsule - ref).max() < 1e-7 * scale
    total, total_ref = rep.on_capsule.sum(axis=0), ref.sum(axis=0)
    assert np.linalg.norm(total - total_ref) < 1e-8 * np.linalg.norm(total_ref)
    nodal = sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, **PAPER).on_capsule.sum(axis=0)
    assert 1.02 < np.linalg.norm(total) / np.linalg.norm(nodal) < 1.2


@pytest.mark.parametrize("level", [4, 5])
def test_the_subdivision_is_converged_at_the_papers_range(level):
    """alpha2 = 50, gaps 0.03-0.2: from k = SPHERE_LOAD_SUBDIVISION (2) to k + 1 the nodal
    forces change by less than 1e-7 of the largest (measured 3.5e-8 to 4.7e-8 at level 4,
    <= 6.7e-9 at level 5; each k divides it by about 2^6, down to a floor of 3e-9 from the
    cut-off's step), from k - 1 to k by more than 1e-6 at level 4 (measured 3.3e-6)."""
    k = SPHERE_LOAD_SUBDIVISION
    for gap in (0.03, 0.1, 0.2):
        mesh, centre = in_contact(level, gap)
        f = [consistent_sphere_forces(mesh, centre, 1.0, cutoff=0.5, subdivision=j,
                                      **PAPER)[0] for j in (k - 1, k, k + 1)]
        scale = np.abs(f[2]).max()
        assert np.abs(f[2] - f[1]).max() < 1e-7 * scale
        if level == 4:
            assert np.abs(f[1] - f[0]).max() > 1e-6 * scale


def test_consistent_and_nodal_agree_where_the_pressure_is_nearly_uniform():
    """alpha2 = 0.5 (range 2 against edges of 0.30 and 0.15): the loads differ by the
    discretisation only. The total force (p n over the whole surface): 0.28 % apart at
    level 4, 0.069 % at level 5, second order (a factor 4.0). Node by node, as load
    densities (each load over its own weight: the consistent load's is the barycentric area
    int phi_i dS, the nodal's the mixed area, 12.7 % smaller at the 12 five-valent nodes):
    1.4 % and 0.67 % apart at most, first order."""
    soft = {"alpha1": 1000.0, "alpha2": 0.5, "cutoff": np.inf}
    total, density = {}, {}
    for level in (4, 5):
        mesh, centre = in_contact(level, 0.15)
        nodal = sphere_repulsion(mesh, centre, 1.0, **soft).on_capsule
        cons = sphere_repulsion(mesh, centre, 1.0, load="consistent", **soft).on_capsule
        total[level] = (np.linalg.norm(cons.sum(axis=0) - nodal.sum(axis=0))
                        / np.linalg.norm(nodal.sum(axis=0)))
        p_n = nodal / mesh.mixed_areas[:, None]
        p_c = cons / mesh.barycentric_areas[:, None]
        density[level] = (np.linalg.norm(p_c - p_n, axis=1) / np.linalg.norm(p_n, axis=1)).max()
    assert 5e-4 < total[5] < 1e-3 and 3.5 < total[4] / total[5] < 4.5
    assert 3e-3 < density[5] < 1e-2 and 1.8 < density[4] / density[5] < 2.5


def test_consistent_load_changes_in_proportion_to_a_displacement():
    """The displacement test (docs/model.md 7.8): the change of the capsule load under a
    displacement eps of the squirmer falls like eps from 1e-4 to 1e-2, with no jump."""
    mesh = wobbly_capsule(4)
    centre = np.array([2.85, 0.2, 0.1])
    direction = np.array([0.6, 0.7, -0.39]) / np.linalg.norm([0.6, 0.7, -0.39])
    kw = dict(cutoff=0.5, load="consistent", **PAPER)
    base = sphere_repulsion(mesh, centre, 1.0, **kw).on_capsule
    eps = np.logspace(-4, -2, 7)
    change = [np.abs(sphere_repulsion(mesh, centre + e * direction, 1.0, **kw).on_capsule
                     - base).max() for e in eps]
    slope = np.polyfit(np.log(eps), np.log(change), 1)[0]
    assert 0.97 < slope < 1.03
    ratio = np.array(change) / eps
    assert ratio.max() / ratio.min() < 1.2


def test_consistent_load_balances_force_and_moment():
    """The squirmer gets minus the total force, and no moment: the nodal forces' moment
    about x_g is the distributed load's (sum_i phi_i(y) x_i = y on a flat P1 face), whose
    forces act along radii through x_g."""
    mesh = wobbly_capsule(4)
    centre = np.array([2.8, 0.5, 0.1])
    rep = sphere_repulsion(mesh, centre, 1.0, cutoff=0.5, load="consistent", **PAPER)
    force, moment = rep.squirmer_load(np.zeros((0, 3)), centre)
    total = np.abs(rep.on_capsule).sum()
    assert total > 10.0 and rep.n_pairs > 3
    np.testing.assert_allclose(force, -rep.on_capsule.sum(axis=0), rtol=0, atol=1e-12 * total)
    assert np.linalg.norm(moment) < 1e-13 * total            # radial forces: no moment
    np.testing.assert_allclose(np.cross(mesh.nodes - centre, rep.on_capsule).sum(axis=0), 0.0,
                               atol=1e-13 * total)
    # min_gap stays the nodes' smallest distance to the sphere (docs/model.md section 5)
    r = np.linalg.norm(mesh.nodes - centre, axis=1) - 1.0
    assert rep.min_gap == r.min()


def test_consistent_load_edge_cases():
    mesh = icosphere(2, 4.0)
    rep = sphere_repulsion(mesh, np.zeros(3), 1.0, cutoff=0.5, load="consistent", **PAPER)
    assert rep.n_pairs == 0 and not rep.on_capsule.any()     # far from the sphere
    rep = sphere_repulsion(mesh, [2.8, 0, 0], 1.0, cutoff=0.5, load="consistent",
                           alpha1=0.0, alpha2=50.0)
    assert rep.n_pairs == 0 and not rep.on_capsule.any()
    with pytest.raises(ValueError, match="load"):
        sphere_repulsion(mesh, np.zeros(3), 1.0, cutoff=0.5, load="lumped", **PAPER)


# ---------------------------------------------------------------------------
# the key
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("distance", ["nodes", "surface"])
def test_consistent_needs_the_sphere_law(distance):
    with pytest.raises(ConfigError, match=rf"repulsion\.sphere_load = 'consistent' is not "
                                          rf"allowed with repulsion\.distance = '{distance}'"):
        load_config(overrides=[f"repulsion.distance={distance}",
                               "repulsion.sphere_load=consistent"])
    with pytest.raises(ValueError, match="sphere_load"):
        Contact(cutoff=0.5, distance=distance, sphere_load="consistent", **PAPER)


def test_a_bad_value_is_named(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"repulsion\.sphere_load = 'x' is not allowed: "
                                          r"expected one of 'nodal', 'consistent'"):
        load_config(overrides=["repulsion.distance=sphere", "repulsion.sphere_load=x"])
    argv = ["run", "--set", "repulsion.sphere_load=consistent", "--out", str(tmp_path / "r")]
    assert main(argv) == 2                               # the quick preset's "surface"
    assert "repulsion.sphere_load = 'consistent' is not allowed" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_problem_takes_the_load_from_the_configuration():
    from capswim.stepper import make_problem
    config = load_config(overrides=["repulsion.distance=sphere", "repulsion.sphere_load=consistent",
                                    "capsule.mesh_level=1", "squirmer.mesh_level=0"])
    assert make_problem(config).contact.sphere_load == "consistent"
    assert load_config().repulsion.sphere_load == "nodal"


def test_a_kept_run_without_the_key_reads_it_as_nodal_and_is_reused():
    """examples/validation/results/sphere_43: runs of the sphere law made before the key."""
    from capswim.studies import SweepError
    from capswim.studies.plan import Case
    from capswim.studies.sweep import check_reusable

    run = RESULTS / "sphere_43" / "beta=3_Ca=0.1"
    assert "sphere_load" not in (run / io.CONFIG_FILE).read_text()
    config = load_config(run / io.CONFIG_FILE)
    assert (config.repulsion.distance, config.repulsion.sphere_load) == ("sphere", "nodal")
    check_reusable(Case(run.name, {}, load_config(
        run / io.CONFIG_FILE, overrides=["repulsion.sphere_load=nodal"])), run)
    with pytest.raises(SweepError, match="holds a run of another configuration"):
        check_reusable(Case(run.name, {}, load_config(
            run / io.CONFIG_FILE, overrides=["repulsion.sphere_load=consistent"])), run)


def test_a_checkpoint_without_the_key_resumes_as_nodal(tmp_path):
    from capswim.resume import config_fingerprint, fingerprint_changes

    config = load_config(overrides=["repulsion.distance=sphere"])
    stored = {k: v for k, v in config_fingerprint(config).items()
              if k != "repulsion.sphere_load"}
    assert fingerprint_changes(stored, config, tmp_path) == []
    consistent = load_config(overrides=["repulsion.distance=sphere",
                                        "repulsion.sphere_load=consistent"])
    with pytest.raises(io.RunDirectoryError,
                       match=r"repulsion\.sphere_load \('nodal' at the checkpoint, "
                             r"'consistent' now\)"):
        fingerprint_changes(stored, consistent, tmp_path)


def test_the_consistent_load_in_a_coupled_evaluation():
    """A right-hand side with the consistent load: the repulsion is consistent_sphere_forces'
    (the squirmer's external force its total), min_gap the nodes' clearance of the sphere."""
    from capswim.stepper import make_problem, rates

    config = load_config(overrides=[
        "capsule.mesh_level=2", "squirmer.mesh_level=1", "squirmer.position=[2.85, 0.0, 0.0]",
        "repulsion.distance=sphere", "repulsion.sphere_load=consistent"])
    problem = make_problem(config)
    s = problem.initial_state()
    r = rates(problem, s)
    mesh = problem.capsule.reference.with_nodes(s.capsule_nodes)
    forces, _, _ = consistent_sphere_forces(mesh, s.squirmer_center, 1.0, cutoff=0.5, **PAPER)
    assert r.repulsion_force > 1.0
    assert r.repulsion_force == pytest.approx(np.linalg.norm(forces.sum(axis=0)), rel=1e-12)
    clearance = np.linalg.norm(s.capsule_nodes - s.squirmer_center, axis=1).min() - 1.0
    assert r.min_gap == pytest.approx(clearance, rel=1e-14)
    nodal = make_problem(load_config(overrides=[
        "capsule.mesh_level=2", "squirmer.mesh_level=1", "squirmer.position=[2.85, 0.0, 0.0]",
        "repulsion.distance=sphere"]))
    assert rates(nodal, s).repulsion_force != pytest.approx(r.repulsion_force, rel=1e-2)

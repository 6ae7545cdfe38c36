"""The choices the reference description leaves open (docs/model.md sections 2.3, 4.6, 5 and 2.5):
each as a configuration key whose default is the reference reading, checked against a
simple twin or an analytic value, and every allowed value run end to end."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from capswim import contact, membrane, quadrature, stepper
from capswim.cli import main
from capswim.config import ConfigError, load_config
from capswim.mesh import icosphere

RNG = np.random.default_rng(20261224)


# ---------------------------------------------------------------------------
# repulsion.pairs: which node pairs the node-to-node law forms
# ---------------------------------------------------------------------------

def _pairs_by_brute_force(xs, xc, cutoff, pairs):
    dist = np.linalg.norm(xs[:, None, :] - xc[None, :, :], axis=2)     # (K, N)
    chosen = set()
    if pairs in ("squirmer", "both"):
        for k in range(len(xs)):
            i = int(np.argmin(dist[k]))
            if dist[k, i] <= cutoff:
                chosen.add((k, i))
    if pairs in ("capsule", "both"):
        for i in range(len(xc)):
            k = int(np.argmin(dist[:, i]))
            if dist[k, i] <= cutoff:
                chosen.add((k, i))
    if pairs == "all":
        chosen = {(int(k), int(i)) for k, i in zip(*np.nonzero(dist <= cutoff))}
    return sorted(chosen), float(dist.min())


@pytest.fixture(scope="module")
def two_clouds():
    """A squirmer's nodes near a patch of capsule nodes (seeded): many pairs, not all."""
    xs = RNG.uniform(-1.0, 1.0, size=(60, 3))
    xc = RNG.uniform(-1.0, 1.0, size=(200, 3)) + np.array([0.9, 0.0, 0.0])
    return xs, xc


@pytest.mark.parametrize("pairs", contact.PAIRS)
def test_node_pairs_are_the_brute_force_pairs(two_clouds, pairs):
    xs, xc = two_clouds
    k, i, gap = contact.node_pairs(xs, xc, 0.3, pairs)
    expected, min_gap = _pairs_by_brute_force(xs, xc, 0.3, pairs)
    assert list(zip(k.tolist(), i.tolist())) == expected
    assert gap == pytest.approx(min_gap, rel=1e-14)
    assert 10 < len(expected) < len(xs) * len(xc)          # the test has teeth


def test_the_pair_sets_nest_as_their_names_say(two_clouds):
    xs, xc = two_clouds
    sets = {p: set(zip(*(a.tolist() for a in contact.node_pairs(xs, xc, 0.3, p)[:2])))
            for p in contact.PAIRS}
    assert sets["both"] == sets["squirmer"] | sets["capsule"]
    assert sets["both"] < sets["all"]
    assert sets["squirmer"] != sets["capsule"]


@pytest.fixture(scope="module")
def pressed():
    """A level-2 squirmer pressed 0.05 from a level-3 capsule's membrane, off every symmetry
    plane (no two capsule nodes equally near a squirmer node)."""
    cap = icosphere(3, 4.0)
    sq = icosphere(2, 1.0).nodes + np.array([0.0123, 2.95, 0.0071])
    return sq, cap


@pytest.mark.parametrize("pairs", contact.PAIRS)
def test_every_pair_set_balances_force_and_moment(pressed, pairs):
    sq, cap = pressed
    rep = contact.repulsion(sq, cap, alpha1=1000.0, alpha2=50.0, cutoff=0.5,
                            distance="nodes", pairs=pairs)
    total = rep.on_squirmer.sum(axis=0) + rep.on_capsule.sum(axis=0)
    scale = np.abs(rep.on_squirmer).sum()
    assert scale > 1.0
    assert np.abs(total).max() <= 1e-13 * scale
    moment = (np.cross(sq, rep.on_squirmer).sum(axis=0)
              + np.cross(cap.nodes, rep.on_capsule).sum(axis=0))
    assert np.abs(moment).max() <= 1e-12 * scale * 4.0


def test_the_default_pairs_are_the_reference_law(pressed):
    """pairs="squirmer": the squirmer node's force is the law at its nearest capsule node."""
    sq, cap = pressed
    rep = contact.repulsion(sq, cap, alpha1=1000.0, alpha2=50.0, cutoff=0.5, distance="nodes")
    d = sq[:, None, :] - cap.nodes[None, :, :]
    r = np.linalg.norm(d, axis=2)
    near = r.argmin(axis=1)
    dk = d[np.arange(len(sq)), near]
    rk = r[np.arange(len(sq)), near]
    law = np.where(rk <= 0.5, 1000.0 * 50.0 / np.expm1(50.0 * rk), 0.0)[:, None] * dk
    np.testing.assert_allclose(rep.on_squirmer, law, rtol=1e-13, atol=0.0)


def test_all_pairs_push_harder_than_nearest_pairs(pressed):
    sq, cap = pressed
    push = {p: np.linalg.norm(contact.repulsion(sq, cap, alpha1=1000.0, alpha2=50.0, cutoff=0.5,
                                                distance="nodes", pairs=p).on_squirmer.sum(0))
            for p in contact.PAIRS}
    assert push["squirmer"] <= push["both"] < push["all"]
    assert push["capsule"] <= push["both"]


def test_pairs_other_than_squirmer_need_the_node_law():
    with pytest.raises(ConfigError, match=r"repulsion\.pairs = 'all' is not allowed with "
                                          r"repulsion\.distance = 'surface'"):
        load_config(None, overrides=["repulsion.pairs=all"])
    with pytest.raises(ValueError, match="pairs"):
        contact.Contact(alpha1=1.0, alpha2=50.0, cutoff=0.5, distance="sphere", pairs="both")


# ---------------------------------------------------------------------------
# repulsion.force_unit and capsule.bending_length: two readings of the units
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("Ca", [0.05, 0.18])
def test_the_elastic_force_unit_divides_alpha1_by_Ca(Ca):
    base = ["capsule.mesh_level=1", "squirmer.mesh_level=1", f"capsule.Ca={Ca}"]
    viscous = stepper.make_problem(load_config(None, overrides=base))
    elastic = stepper.make_problem(load_config(None, overrides=[*base,
                                                                "repulsion.force_unit=elastic"]))
    assert viscous.contact.alpha1 == 1000.0
    assert elastic.contact.alpha1 == pytest.approx(1000.0 / Ca, rel=1e-15)


def test_the_capsule_bending_length_multiplies_E_b_by_a_c_squared():
    base = ["capsule.mesh_level=2", "capsule.radius=3.5", "capsule.Ca=0.2"]
    a_s = stepper.make_problem(load_config(None, overrides=base)).capsule
    a_c = stepper.make_problem(load_config(None, overrides=[*base,
                                                            "capsule.bending_length=capsule"])).capsule
    assert a_s.bending_modulus == pytest.approx(0.01 / 0.2, rel=1e-15)
    assert a_c.bending_modulus == pytest.approx(0.01 * 3.5 ** 2 / 0.2, rel=1e-15)


# ---------------------------------------------------------------------------
# numerics.off_surface: the plain Gauss rule against the corrected rule
# ---------------------------------------------------------------------------

def test_the_plain_gauss_rule_is_worse_near_the_surface_and_equal_far_from_it():
    """A uniform density f0 on a sphere of radius a makes u = 2 a f0 / (3 mu) at every point
    inside (the traction of a translating sphere). A hundredth of an edge under a face's
    centroid the plain rule errs by about 10 % where the corrected one errs by 0.2 %, the
    error of the flat faces; at the centre both are the point-force sum (0.5 %)."""
    a, mu = 2.0, 1.0
    mesh = icosphere(3, a)
    f0 = np.array([0.3, -0.2, 1.0])
    density = np.tile(f0, (mesh.n_nodes, 1))
    centroid = mesh.nodes[mesh.faces[11]].mean(axis=0)
    below = centroid * (1.0 - 0.01 * mesh.mean_edge_length / np.linalg.norm(centroid))
    targets = np.array([np.zeros(3), below])
    exact = 2.0 * a * f0 / (3.0 * mu)
    err = {}
    for rule in quadrature.OFF_SURFACE_RULES:
        u = quadrature.single_layer(mesh, density, targets, mu=mu,
                                    settings=quadrature.QuadratureSettings(off_surface=rule))
        err[rule] = np.linalg.norm(u - exact, axis=1) / np.linalg.norm(exact)
    assert err["corrected"][0] == err["gauss"][0]
    assert 1e-3 < err["corrected"][0] < 1e-2
    assert err["corrected"][1] < 3e-3
    assert 0.03 < err["gauss"][1] < 0.5
    assert quadrature.QuadratureSettings(off_surface="gauss").off_surface_depth == 0


def test_the_plain_rule_and_its_simple_twin_agree():
    mesh = icosphere(2, 1.5)
    density = RNG.normal(size=(mesh.n_nodes, 3))
    targets = RNG.normal(size=(40, 3))
    targets *= (1.5 + RNG.uniform(-0.2, 0.2, size=(40, 1))) / np.linalg.norm(targets, axis=1)[:, None]
    settings = quadrature.QuadratureSettings(off_surface="gauss")
    shares = quadrature.corner_shares(mesh, "barycentric")
    fast = quadrature.target_correction(mesh, density, shares, targets, settings)
    simple = quadrature.target_correction_direct(mesh, density, shares, targets, settings)
    assert np.abs(fast).max() > 0
    np.testing.assert_allclose(fast, simple, rtol=1e-11, atol=1e-11 * np.abs(fast).max())


# ---------------------------------------------------------------------------
# capsule.damage_at: the damage law at the nodes
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def reference():
    return membrane.membrane_reference(icosphere(2, 1.0))


def test_nodal_energy_is_the_area_weighted_mean_of_the_node_s_elements(reference):
    w = RNG.uniform(0.0, 2.0, size=reference.n_faces)
    got = membrane.nodal_energy(reference, w)
    for i in (0, 5, 41, reference.n_nodes - 1):
        around = np.flatnonzero((reference.faces == i).any(axis=1))
        a = reference.area0[around]
        assert got[i] == pytest.approx((a * w[around]).sum() / a.sum(), rel=1e-14)
    np.testing.assert_allclose(membrane.nodal_energy(reference, np.full(reference.n_faces, 0.7)),
                               0.7, rtol=1e-14)
    nodal = RNG.uniform(size=reference.n_nodes)
    np.testing.assert_allclose(membrane.element_mean(reference, nodal),
                               nodal[reference.faces].mean(axis=1), rtol=1e-15)


def _problem(damage_at):
    return stepper.make_problem(load_config(None, overrides=[
        "squirmer.enabled=false", "capsule.mesh_level=2", f"capsule.damage_at={damage_at}"]))


def test_a_uniform_strain_damages_elements_and_nodes_alike():
    """Inflated by 1.6 every element has the same energy: the two readings agree."""
    out = {}
    for where in ("elements", "nodes"):
        p = _problem(where)
        s = p.initial_state()
        s = dataclasses.replace(s, capsule_nodes=1.6 * s.capsule_nodes)
        s = stepper.with_history(p, s, s.w_max, stepper.Clock())
        out[where] = (p.d_max(s), s.w_max.shape, p.capsule.damage(s.w_max))
    assert out["elements"][1] == (320,) and out["nodes"][1] == (162,)
    assert 0.05 < out["elements"][0] < 0.9
    assert out["nodes"][0] == pytest.approx(out["elements"][0], rel=1e-10)
    np.testing.assert_allclose(out["nodes"][2], out["elements"][2], rtol=1e-10)


def test_a_single_strained_element_spreads_to_its_nodes():
    """One element strained far beyond the threshold: per element it alone is damaged;
    at the nodes its three corners take a share of its energy, diluted by their other
    elements, so the peak damage is lower and spread over more elements."""
    p_e, p_n = _problem("elements"), _problem("nodes")
    w = np.zeros(p_e.capsule.reference.n_faces)
    w[17] = 40.0 * p_e.capsule.damage_threshold
    d_e = p_e.capsule.local_damage(w)
    w_nodes = p_n.capsule.history(w)
    d_n = p_n.capsule.damage(w_nodes)
    assert np.count_nonzero(d_e) == 1
    assert np.count_nonzero(d_n) > 3
    assert 0 < p_n.capsule.local_damage(w_nodes).max() < d_e.max()


# ---------------------------------------------------------------------------
# every allowed value runs, end to end
# ---------------------------------------------------------------------------

_TINY_COUPLED = ["--set", "capsule.mesh_level=2", "--set", "squirmer.mesh_level=1",
                 "--set", "run.dt=0.01", "--set", "run.t_end=0.02",
                 "--set", "run.output_interval=0.01", "--set", "squirmer.theta_deg=40",
                 "--quiet"]


@pytest.mark.parametrize("overrides", [
    ("repulsion.distance=nodes", "repulsion.pairs=capsule"),
    ("repulsion.distance=nodes", "repulsion.pairs=both"),
    ("repulsion.distance=nodes", "repulsion.pairs=all"),
    ("repulsion.force_unit=elastic",),
    ("capsule.bending_length=capsule",),
    ("numerics.off_surface=gauss",),
    ("capsule.damage_at=nodes",),
])
def test_every_new_choice_runs(tmp_path, monkeypatch, overrides):
    import capswim.plots
    monkeypatch.setattr(capswim.plots, "plot_run", lambda run_dir: [])
    argv = ["run", *_TINY_COUPLED, "--out", str(tmp_path / "r")]
    for text in overrides:
        argv += ["--set", text]
    assert main(argv) == 0
    assert (tmp_path / "r" / "summary.json").is_file()


def test_the_defaults_are_the_reference_readings():
    c = load_config(None)
    assert (c.repulsion.pairs, c.repulsion.force_unit, c.capsule.bending_length,
            c.capsule.damage_at, c.numerics.off_surface) == (
        "squirmer", "viscous", "squirmer", "elements", "corrected")
    assert list(itertools.islice(contact.PAIRS, 1)) == ["squirmer"]


def test_stop_on_damage_ends_an_onset_run_at_its_first_damage(tmp_path, monkeypatch):
    """A capsule in shear above the onset: with run.stop_on_damage it stops, damaged, at the
    first damage (d_max a few per mille, long before t_end); without, it runs on to t_end."""
    import json

    import capswim.plots
    monkeypatch.setattr(capswim.plots, "plot_run", lambda run_dir: [])
    base = ["run", "examples/09_shear_damage.toml", "--set", "capsule.mesh_level=2",
            "--set", "capsule.Ca=0.6", "--set", "run.t_end=12", "--quiet"]
    ends = {}
    for stop in ("true", "false"):
        out = tmp_path / stop
        assert main([*base, "--set", f"run.stop_on_damage={stop}", "--out", str(out)]) == 0
        s = json.loads((out / "summary.json").read_text())
        ends[stop] = (s["state"], s["d_max"], s["t_end"])
    assert ends["true"][0] == "damaged" and 0 < ends["true"][1] < 0.02
    assert 1.0 < ends["true"][2] < 12.0
    assert ends["false"][2] == 12.0 and ends["false"][1] > 2 * ends["true"][1]

"""The coupled time step against analytic results (docs/model.md sections 3-7 and 10).

Free squirmer: straight path at 2 B1/3; magnetic alignment at the rate of the
rotational mobility of a sphere, and the step-out of a rotating field;
capsule alone in simple shear: Taylor deformation of the small-deformation
theory (Barthes-Biesel & Rallison 1981), volume conservation.
"""

import numpy as np
import pytest

from capswim.config import config_from_dict
from capswim.closest import nearest_points_on_surface
from capswim.mesh import Mesh
from capswim import stepper
from capswim.stepper import (NumericalError, State, make_problem, observe, rates,
                             rotation_exponential, rotation_from_orientation, step)


def squirmer_alone(level=2, **sections):
    d = {"capsule": {"enabled": False},
         "squirmer": {"mesh_level": level, "position": [0.0, 0.0, 0.0]},
         "run": {"dt": 0.01, "t_end": 1.0, "output_interval": 0.01}}
    for k, v in sections.items():
        d.setdefault(k, {}).update(v)
    return config_from_dict(d)


def capsule_in_shear(level, Ca, dt, capsule=None, **numerics):
    return config_from_dict({
        "capsule": {"radius": 1.0, "mesh_level": level, "Ca": Ca, "bending": 0.0, **(capsule or {})},
        "squirmer": {"enabled": False}, "flow": {"kind": "shear", "shear_rate": 1.0},
        "run": {"dt": dt, "t_end": 10.0, "output_interval": 0.1}, "numerics": numerics})


def run_for(problem, t_end, state=None, dt=None):
    """Fixed steps to ``t_end`` through the protocol; the final state and one row per state."""
    state = problem.initial_state() if state is None else state
    r = rates(problem, state)
    rows = [observe(problem, state, r)]
    while state.t < t_end - 1e-12:
        state, r = step(problem, state, r, dt=dt)
        rows.append(observe(problem, state, r))
    return state, rows


def test_rotation_helpers():
    for e in ([1, 0, 0], [0, 0, 1], [0.3, -0.4, 0.8], [-1, 0, 0]):
        R = rotation_from_orientation(e)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 0], np.asarray(e) / np.linalg.norm(e), atol=1e-15)
    np.testing.assert_allclose(rotation_from_orientation([1, 0, 0]), np.eye(3))
    Q = rotation_exponential([0, 0, np.pi / 2])
    np.testing.assert_allclose(Q @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_free_squirmer_swims_straight_at_its_speed():
    cfg = squirmer_alone(squirmer={"orientation": [0.0, 0.6, 0.8], "beta": -3.0})
    problem = make_problem(cfg)
    state, rows = run_for(problem, 1.0)
    e = np.array([0.0, 0.6, 0.8])
    speed = problem.squirmer.solve(np.eye(3)).U[0]        # the mesh's own free speed
    assert speed == pytest.approx(1.0, rel=1e-2)       # 2 B1 / 3 = 1 (level 2: 0.5 % low)
    np.testing.assert_allclose(state.squirmer_center, speed * 1.0 * e, atol=1e-9)
    np.testing.assert_allclose(state.squirmer_rotation[:, 0], e, atol=1e-12)
    assert abs(rows[-1]["Ox"]) + abs(rows[-1]["Oy"]) + abs(rows[-1]["Oz"]) < 1e-12


def test_static_field_aligns_at_the_rotational_mobility_rate():
    # d(phi)/dt = -(A_m / 8 pi mu a^3) sin(phi): tan(phi/2) = tan(phi0/2) exp(-w_c t)
    A = 8 * np.pi
    cfg = squirmer_alone(field={"kind": "static", "amplitude": A, "direction": [0.0, 1.0, 0.0],
                                "t_on": 0.0}, run={"dt": 0.005})
    problem = make_problem(cfg)
    state, rows = run_for(problem, 1.5)
    t = np.array([r["t"] for r in rows])
    phi = np.arccos(np.clip([r["ey"] for r in rows], -1, 1))
    exact = 2 * np.arctan(np.tan(np.pi / 4) * np.exp(-1.0 * t))
    np.testing.assert_allclose(phi, exact, rtol=0, atol=1e-2)
    assert phi[-1] < 0.5                                   # from pi/2: it turned towards b


@pytest.mark.parametrize("omega,rate", [(0.5, 0.5), (2.0, 2.0 - np.sqrt(3.0))])
def test_rotating_field_follows_below_step_out_and_slips_above(omega, rate):
    # step-out frequency w_c = A_m / (8 pi mu a^3) = 1; mean rotation of e:
    # w below it, w - sqrt(w^2 - w_c^2) above it (Adler's equation)
    cfg = squirmer_alone(field={"kind": "rotating", "amplitude": 8 * np.pi, "omega": omega,
                                "t_on": 0.0}, run={"dt": 0.01})
    problem = make_problem(cfg)
    state, rows = run_for(problem, 12.0)
    ang = np.unwrap(np.arctan2([r["ey"] for r in rows], [r["ex"] for r in rows]))
    t = np.array([r["t"] for r in rows])
    # over whole periods of the slip (2 pi / sqrt(w^2 - w_c^2)) or, locked, any window
    span = 2 * np.pi / np.sqrt(omega**2 - 1.0) * 2 if omega > 1 else 7.5
    t0 = 2.0 if omega > 1 else 4.0                         # past the locking transient
    t1 = t0 + span
    mean_rate = -(np.interp(t1, t, ang) - np.interp(t0, t, ang)) / (t1 - t0)   # clockwise
    assert mean_rate == pytest.approx(rate, rel=2e-2)


def test_capsule_in_shear_taylor_deformation_small_ca():
    problem = make_problem(capsule_in_shear(2, 0.02, 0.004))
    _, rows = run_for(problem, 3.0)
    d12 = rows[-1]["D12"]
    theory = 25 / 12 * 0.02
    assert 0.95 < d12 / theory < 1.02, d12 / theory
    assert 40.0 < rows[-1]["inclination_deg"] < 46.0
    assert abs(rows[-1]["volume_change"]) < 3e-3                   # measured -1.6e-3
    np.testing.assert_allclose([rows[-1]["cx"], rows[-1]["cy"], rows[-1]["cz"]], 0.0, atol=1e-6)


def test_capsule_in_shear_deformation_is_linear_in_ca_and_converges():
    # small-deformation theory: D12 = 25/12 Ca; the log-log slope fitted over four Ca
    cas = np.array([0.01, 0.02, 0.03, 0.04])
    d12 = []
    for ca in cas:
        _, rows = run_for(make_problem(capsule_in_shear(2, ca, 0.004)), 1.5)
        d12.append(rows[-1]["D12"])
    d12 = np.array(d12)
    slope, _ = np.polyfit(np.log(cas), np.log(d12), 1)
    assert 0.98 < slope < 1.03, slope                       # measured 1.0075
    ratio = d12 / (25 / 12 * cas)
    assert np.all((0.95 < ratio) & (ratio < 1.0)), ratio     # measured 0.979 .. 0.990
    # the coarse mesh is below theory; refinement moves towards it
    _, rows = run_for(make_problem(capsule_in_shear(3, 0.02, 0.003)), 1.5)
    fine = rows[-1]["D12"] / (25 / 12 * 0.02)
    assert ratio[1] < fine < 1.02, (ratio[1], fine)


@pytest.mark.parametrize("C, dt", [(0.25, 0.003), (4.0, 0.0015)])
def test_skalak_capsule_in_shear_follows_its_poisson_ratio(C, dt):
    """Small-deformation theory (docs/model.md section 2): ``D = (5/8) Ca (3 + G_s/K_s)``.

    ``K_s = G_s (1 + 2C)``, i.e. ``D = (5/4) Ca (2 + nu_s)/(1 + nu_s)`` with
    ``nu_s = C/(1 + C)``: 2.29 Ca at C = 0.25, 1.94 Ca at C = 4 (neo-Hookean
    and C = 1: 25/12 Ca). Level 3, t = 1: measured 0.987 and 0.993 of theory.
    The stiffer area modulus needs the smaller step (dt ~ 1/K_s).
    """
    Ca = 0.02
    problem = make_problem(capsule_in_shear(3, Ca, dt, capsule={"law": "skalak", "skalak_C": C}))
    _, rows = run_for(problem, 1.0)
    theory = 5 / 8 * (3 + 1 / (1 + 2 * C)) * Ca
    ratio = rows[-1]["D12"] / theory
    assert 0.975 < ratio < 1.01, ratio
    # the law matters: the neo-Hookean value is 10 % (C = 0.25) or 7 % (C = 4) away
    assert abs(rows[-1]["D12"] / (25 / 12 * Ca) - 1) > 0.05
    assert 40.0 < rows[-1]["inclination_deg"] < 46.0


def test_volume_correction_makes_the_discrete_volume_rate_zero():
    """docs/model.md section 7.5: the correction uses the exact gradient of the discrete
    volume, so dV/dt = sum_i g_i . u_i vanishes to rounding for any velocity field, and
    it changes a velocity that keeps the volume not at all."""
    from capswim.mesh import icosphere, volume_gradient
    from capswim.stepper import _remove_volume_change
    rng = np.random.default_rng(3)
    base = icosphere(3, radius=4.0)
    mesh = base.with_nodes(base.nodes * (1 + 0.1 * rng.standard_normal((base.n_nodes, 1))))
    g = volume_gradient(mesh.nodes, mesh.faces)
    u = rng.standard_normal(mesh.nodes.shape)
    rate = np.einsum("nd,nd->", g, u)
    fixed = _remove_volume_change(mesh, u)
    assert abs(rate) > 1.0
    assert abs(np.einsum("nd,nd->", g, fixed)) < 1e-12 * np.abs(g).sum() * np.abs(u).max()
    # the correction is normal-ish and only as large as it must be
    assert np.linalg.norm(fixed - u) < np.linalg.norm(u)
    rigid = np.cross([0.3, -0.2, 0.5], mesh.nodes) + [1.0, 2.0, 3.0]   # keeps the volume
    assert np.abs(_remove_volume_change(mesh, rigid) - rigid).max() < 1e-12 * np.abs(rigid).max()


def test_volume_correction_removes_the_drift():
    plain = make_problem(capsule_in_shear(2, 0.05, 0.01))
    fixed = make_problem(capsule_in_shear(2, 0.05, 0.01, volume_correction=True))
    _, r1 = run_for(plain, 2.0)
    _, r2 = run_for(fixed, 2.0)
    assert abs(r1[-1]["volume_change"]) > 2e-3
    assert abs(r2[-1]["volume_change"]) < 0.1 * abs(r1[-1]["volume_change"])
    assert r2[-1]["D12"] == pytest.approx(r1[-1]["D12"], rel=5e-2)


def coupled(**over):
    d = {"capsule": {"mesh_level": 2, "Ca": 0.15},
         "squirmer": {"mesh_level": 1, "beta": -3.0},
         "run": {"dt": 0.01, "t_end": 1.0, "output_interval": 0.1}}
    for k, v in over.items():
        d.setdefault(k, {}).update(v)
    return config_from_dict(d)


def test_coupled_step_conserves_momentum_and_moves_the_squirmer():
    problem = make_problem(coupled())
    state, rows = run_for(problem, 0.5)
    r = rows[-1]
    assert 0.3 < r["x"] < 0.55 and abs(r["y"] - 2.0) < 0.05
    # the system is force-free: the capsule's centroid moves little while the
    # squirmer swims (it drifts with the squirmer's far field only)
    assert np.hypot(r["cx"], r["cy"]) < 0.05
    assert r["d_max"] == 0.0 and r["w_max"] > 0.0
    assert np.isfinite(r["min_gap"]) and r["min_gap"] > 0.5
    # the true clearance of the sphere: at t = 0 the distance to the convex icosphere's face
    # planes, at the end the exact closest point; never above the node-measured min_gap
    ref = problem.capsule.reference
    h = np.einsum("md,md->m", ref.face_normals, ref.face_centroids)
    x0 = np.array([rows[0]["x"], rows[0]["y"], rows[0]["z"]])
    plane_gap = (h - ref.face_normals @ x0).min() - 1.0
    assert rows[0]["surface_gap"] == pytest.approx(plane_gap, abs=1e-12)
    dist, *_ = nearest_points_on_surface(state.squirmer_center[None, :],
                                         Mesh(state.capsule_nodes, ref.faces))
    assert r["surface_gap"] == pytest.approx(dist[0] - 1.0, abs=1e-12)
    assert all(0.5 < q["surface_gap"] <= q["min_gap"] for q in rows)


def test_damage_history_never_decreases_and_damage_appears_at_large_ca():
    # head-on push with a low threshold Y_D/G_s = 0.02, so that 40 steps damage the membrane
    problem = make_problem(coupled(squirmer={"position": [2.8, 0.0, 0.0]},
                                  capsule={"Ca": 0.4, "damage_threshold": 0.02}))
    state = problem.initial_state()
    r = rates(problem, state)
    prev = state.w_max
    for _ in range(40):
        state, r = step(problem, state, r)
        assert np.all(state.w_max >= prev)
        prev = state.w_max
    assert problem.d_max(state) > 0.0


def test_penetration_is_a_numerical_error():
    problem = make_problem(coupled())
    s = problem.initial_state()
    stepper.check_state(problem, s, problem.dt)                 # the initial state passes
    bad = State(s.t, s.step, s.capsule_nodes, s.w_max, np.array([3.9, 0.0, 0.0]), s.squirmer_rotation)
    with pytest.raises(NumericalError, match="left the capsule"):
        stepper.check_state(problem, bad, problem.dt)
    nan = State(s.t, s.step, s.capsule_nodes * np.nan, s.w_max, s.squirmer_center, s.squirmer_rotation)
    with pytest.raises(NumericalError, match="non-finite"):
        stepper.check_state(problem, nan, problem.dt)


def _moved(s, *, nodes=None, centre=None):
    return State(s.t + 0.01, s.step + 1, s.capsule_nodes if nodes is None else nodes, s.w_max,
                 s.squirmer_center if centre is None else centre, s.squirmer_rotation)


@pytest.mark.parametrize("squirmer_step, membrane_step", [(0.03, 0.03), (0.06, 0.0), (0.0, 0.06)])
def test_a_crossing_as_deep_as_the_step_allows_is_caught(squirmer_step, membrane_step):
    # the squirmer's outermost node 1e-4 from the membrane, then the squirmer moved towards
    # the membrane and the membrane (translated whole) towards it: the node ends outside by
    # 0.0599, within 0.2 % of crossing_reach (0.06; its neighbours stay 0.017 inside), so
    # a bound short of either part, or 2 % short of their sum, misses it
    problem = make_problem(coupled(squirmer={"position": [0.0, 2.5, 0.0]}))
    s = problem.initial_state()
    sq, mesh = problem.squirmer, problem.capsule.reference
    lab = sq.lab_nodes(s.squirmer_center, s.squirmer_rotation)
    dist, _, _, foot = nearest_points_on_surface(lab, mesh)
    k = int(np.argmin(dist))
    n = (foot[k] - lab[k]) / dist[k]                              # the tip's way out
    touching = _moved(s, centre=s.squirmer_center + (dist[k] - 1e-4) * n)
    stepper.check_state(problem, touching, problem.dt)            # still inside, by 1e-4
    new = _moved(touching, centre=touching.squirmer_center + squirmer_step * n,
                 nodes=s.capsule_nodes - membrane_step * n)
    assert stepper.crossing_reach(problem, new, touching) == pytest.approx(0.06)
    with pytest.raises(NumericalError, match="left the capsule"):
        stepper.check_state(problem, new, problem.dt, touching)
    short = _moved(touching, centre=touching.squirmer_center + 0.5e-4 * n)
    stepper.check_state(problem, short, problem.dt, touching)     # not across: passes


def test_the_bounded_penetration_test_agrees_with_testing_every_node():
    # random small moves of both bodies near contact, some of which put squirmer nodes
    # outside: the test of the nodes within crossing_reach gives the full test's verdict
    problem = make_problem(coupled(squirmer={"position": [0.0, 2.5, 0.0]}))
    s = problem.initial_state()
    rng = np.random.default_rng(7)
    verdicts = []
    for _ in range(24):
        nodes = (s.capsule_nodes * (1.0 - rng.uniform(0.0, 0.08))
                 + rng.normal(0.0, 0.02, s.capsule_nodes.shape))
        shift = np.array([0.0, rng.uniform(0.0, 0.4), 0.0]) + rng.normal(0.0, 0.05, 3)
        new = _moved(s, nodes=nodes, centre=s.squirmer_center + shift)
        outcome = []
        for previous in (None, s):
            try:
                stepper.check_state(problem, new, problem.dt, previous)
                outcome.append("ok")
            except NumericalError as exc:
                outcome.append(str(exc).split(" at t")[0])
        assert outcome[0] == outcome[1]
        verdicts.append(outcome[0])
    assert 6 <= verdicts.count("ok") <= 18                      # both verdicts are exercised


def test_the_bounded_penetration_test_probes_only_nodes_near_the_membrane(monkeypatch):
    problem = make_problem(coupled(squirmer={"position": [0.0, 2.5, 0.0]}))
    s = problem.initial_state()
    probed = []
    real = stepper.closest.inside
    monkeypatch.setattr(stepper.closest, "inside",
                        lambda points, mesh: probed.append(len(points)) or real(points, mesh))
    new = _moved(s, centre=s.squirmer_center + np.array([0.0, 0.02, 0.0]))
    stepper.check_state(problem, new, problem.dt, s)
    stepper.check_state(problem, new, problem.dt)
    n = len(problem.squirmer.body_mesh.nodes)
    assert 1 <= probed[0] < n // 4 and probed[-1] == n + 1


def test_a_blow_up_is_a_numerical_error_not_a_result():
    # bending E_b = 0.01 G_s a^2 on a level-3 sphere of radius 1 is far stiffer than this
    # explicit step allows: the run must stop with a reason, not produce numbers
    cfg = config_from_dict({
        "capsule": {"radius": 1.0, "mesh_level": 3, "Ca": 0.02, "bending": 0.01},
        "squirmer": {"enabled": False}, "flow": {"kind": "shear", "shear_rate": 1.0},
        "run": {"dt": 0.01, "t_end": 5.0, "output_interval": 0.1}})
    problem = make_problem(cfg)
    state = problem.initial_state()
    r = rates(problem, state)
    with pytest.raises(NumericalError, match="instability|non-finite|degenerate"):
        for _ in range(500):
            state, r = step(problem, state, r)


def test_a_python_field_protocol_is_the_same_as_the_equivalent_preset():
    A = 8 * np.pi
    preset = make_problem(squirmer_alone(field={"kind": "static", "amplitude": A,
                                                   "direction": [0.0, 1.0, 0.0], "t_on": 0.0}))
    custom = make_problem(squirmer_alone(), field_protocol=lambda t: (0.0, A, 0.0))
    a, _ = run_for(preset, 0.3)
    b, _ = run_for(custom, 0.3)
    np.testing.assert_array_equal(a.squirmer_rotation, b.squirmer_rotation)
    assert a.squirmer_rotation[1, 0] > 0.2                 # it turned towards +y


def test_a_real_run_ruptures_and_stops(tmp_path):
    from capswim.run import run
    cfg = coupled(squirmer={"position": [2.8, 0.0, 0.0]},
                  capsule={"Ca": 0.4, "damage_threshold": 0.02, "damage_hardening": 0.05},
                  run={"t_end": 2.0, "output_interval": 0.05, "snapshot_interval": 1.0,
                       "checkpoint_interval": 1.0})
    res = run(cfg, tmp_path / "r", progress=False)
    s = res.summary
    assert s["state"] == "ruptured" and s["d_max"] >= 0.9
    assert 0.0 < s["t_rupture"] < 2.0 and s["t_end"] == pytest.approx(s["t_rupture"])
    assert res.timeseries["d_max"][-1] >= 0.9 > res.timeseries["d_max"][-2]


def test_a_capsule_node_inside_the_squirmer_is_a_numerical_error():
    # the other way round from the test above: a thin spike of the membrane (one node)
    # pushed just through a face of the squirmer, with every squirmer node still inside
    problem = make_problem(coupled(capsule={"mesh_level": 3}))
    s = problem.initial_state()
    sq = problem.squirmer
    lab = sq.lab_mesh(s.squirmer_center, s.squirmer_rotation)
    k = int(np.argmin(np.linalg.norm(s.capsule_nodes - s.squirmer_center, axis=1)))
    face = int(np.argmin(np.linalg.norm(lab.face_centroids - s.capsule_nodes[k], axis=1)))
    tip = s.squirmer_center + 0.97 * (lab.face_centroids[face] - s.squirmer_center)
    nodes = s.capsule_nodes.copy()
    nodes[k] = tip
    spiked = State(s.t, s.step, nodes, s.w_max, s.squirmer_center, s.squirmer_rotation)
    from capswim.closest import inside
    assert np.all(inside(lab.nodes, problem.capsule.reference.with_nodes(nodes)))
    with pytest.raises(NumericalError, match="entered the squirmer"):
        stepper.check_state(problem, spiked, problem.dt)
    nodes[k] = s.squirmer_center + 1.03 * (lab.face_centroids[face] - s.squirmer_center)
    stepper.check_state(problem, State(s.t, s.step, nodes, s.w_max, s.squirmer_center,
                                       s.squirmer_rotation), problem.dt)        # just outside: fine


def test_step_returns_the_rates_of_the_new_state():
    problem = make_problem(coupled(squirmer={"position": [0.0, 2.8, 0.0]}))
    s0 = problem.initial_state()
    r0 = rates(problem, s0)
    s1, r1 = step(problem, s0, r0)
    fresh = rates(problem, s1)
    for name in ("capsule_velocity", "U", "Omega", "capsule_load", "damage", "squirmer_density"):
        np.testing.assert_array_equal(getattr(r1, name), getattr(fresh, name), err_msg=name)
    assert r1.min_gap == fresh.min_gap and r1.multiplier == fresh.multiplier
    assert {"membrane", "repulsion", "far_field", "corrections", "squirmer_solve",
            "checks"} <= set(r1.timing)
    assert set(r0.timing) == {"membrane", "repulsion", "far_field", "corrections",
                              "squirmer_solve"}
    # an explicit dt equal to run.dt takes the same step (only t is summed, not multiplied)
    s1b, _ = step(problem, s0, r0, dt=problem.dt)
    np.testing.assert_array_equal(s1b.capsule_nodes, s1.capsule_nodes)
    assert s1b.t == pytest.approx(s1.t, rel=1e-15) and s1b.step == 1
    with pytest.raises(ValueError, match="dt"):
        step(problem, s0, r0, dt=0.0)


def test_the_fixed_step_integrator_is_second_order():
    # a smooth coupled case: the squirmer at the centre, turned by a static field, far from
    # the membrane (no repulsion, no near-singular lists, whose switching is not smooth);
    # successive differences of the final state over dt = T/4 ... T/64
    field = {"kind": "static", "amplitude": 8 * np.pi, "direction": [0.0, 1.0, 0.0], "t_on": 0.0}
    problem = make_problem(coupled(squirmer={"position": [0.0, 0.0, 0.0]}, field=field,
                                   numerics={"near_singular_radius": 2.0}))
    T, ns = 0.4, [4, 8, 16, 32, 64]
    finals = []
    for n in ns:
        state = problem.initial_state()
        r = rates(problem, state)
        for _ in range(n):
            state, r = step(problem, state, r, dt=T / n)
        finals.append(np.concatenate([state.capsule_nodes.ravel(), state.squirmer_center,
                                      state.squirmer_rotation.ravel()]))
    diffs = [np.abs(a - b).max() for a, b in zip(finals, finals[1:])]
    slope, _ = np.polyfit(np.log([T / n for n in ns[:4]]), np.log(diffs), 1)
    assert 1.8 < slope < 2.2, (slope, diffs)                 # measured 2.07


def test_the_stepper_single_layers_are_the_public_single_layer():
    from capswim.quadrature import single_layer
    problem = make_problem(coupled(squirmer={"position": [0.0, 2.6, 0.0]}))
    state = problem.initial_state()
    r = rates(problem, state)
    for _ in range(3):                                     # a deformed capsule
        state, r = step(problem, state, r)
    cap, sq = problem.capsule, problem.squirmer
    mesh = cap.reference.with_nodes(state.capsule_nodes)
    lab = sq.lab_mesh(state.squirmer_center, state.squirmer_rotation)
    x = state.capsule_nodes
    own = single_layer(mesh, r.capsule_load, weights="mixed", settings=problem.settings,
                       reference=cap.reference)
    other = single_layer(lab, r.squirmer_density, x, settings=problem.settings,
                         reference=sq.body_mesh)
    np.testing.assert_array_equal(r.capsule_velocity, own + other)


def test_the_sphere_law_in_a_coupled_evaluation():
    """repulsion.distance = "sphere": the squirmer's external force is minus the capsule's
    repulsion, its moment about x_g zero, and min_gap is the capsule's clearance of the
    exact sphere (docs/model.md section 5)."""
    from capswim import contact

    problem = make_problem(coupled(squirmer={"position": [2.85, 0.0, 0.0]},
                                   repulsion={"distance": "sphere"}))
    s = problem.initial_state()
    r = rates(problem, s)
    rep = contact.sphere_repulsion(problem.capsule.reference.with_nodes(s.capsule_nodes),
                                   s.squirmer_center, problem.squirmer.radius, alpha1=1000.0,
                                   alpha2=50.0, cutoff=0.5)
    assert rep.n_pairs >= 1 and r.repulsion_force > 1.0
    assert r.repulsion_force == pytest.approx(np.linalg.norm(rep.on_capsule.sum(axis=0)), rel=1e-12)
    clearance = np.linalg.norm(s.capsule_nodes - s.squirmer_center, axis=1).min() - 1.0
    assert r.min_gap == pytest.approx(clearance, rel=1e-14) and 0.0 < r.min_gap < 0.2
    nodes = make_problem(coupled(squirmer={"position": [2.85, 0.0, 0.0]},
                                 repulsion={"distance": "nodes"}))
    assert rates(nodes, s).repulsion_force != pytest.approx(r.repulsion_force, rel=1e-3)

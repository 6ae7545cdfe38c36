"""Benchmark: RKC against Bogacki-Shampine 3(2) at equal accuracy (docs/model.md section 7.8).

Each integrator steps the same problem through the run loop's own step
(``capswim.integrators.make_integrator``: the controller, the jump rule, RKC's
spectral radius every ``rkc.RHO_EVERY`` steps, outputs landing on their
times), in one process, and is compared at the output times with a
reference: the squirmer path's largest deviation over ``a_c`` and
``d_max(t)``'s largest deviation over the largest ``d_max``. Reported:
right-hand sides (the spectral radius's included, and their share), steps
(rejected), the mean number of RKC stages, and wall seconds as a ratio to
the reference integrator's, each run measured in the same process
(numba compiled in a warm-up first).

Cases:

- ``quick``: the quick preset's pusher (levels (3, 2), ``Ca = 0.15``,
  ``theta = 30 deg``) from t = 0 to 5 (contact from about 2.5), output every
  0.1; reference: the fixed midpoint rule at ``dt = 5e-4``.
- ``contact43``: levels (4, 3), ``Ca = 0.12``, the paper preset's
  ``run.dt = 5e-4`` (the accepted floor); the pusher is advanced from t = 0
  to ``--t-contact`` (4.5, in sliding contact) with BS 3(2) at 1e-4, and each
  integrator goes on from that state over ``--span`` (1.0); reference:
  BS 3(2) at ``--ref-tolerance`` (1e-5, ten times below the tightest compared).
- ``contact53``: the same at the paper's levels (5, 3) (slow).

Run: ``python benchmarks/bench_integrators.py [--cases quick contact43] [--bs-tolerances ...] [--rkc-tolerances ...]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from capswim import rkc, stepper
from capswim.config import load_config
from capswim.integrators import make_integrator


def _integrator(config, integrator: str, tol: float):
    return make_integrator(dataclasses.replace(config.run, integrator=integrator, tolerance=tol))


def integrate(problem, config, state, rates, integrator: str, tol: float, t1: float,
              every: float) -> dict:
    """Step from ``state`` to ``t1`` with the run loop's step; rows at multiples of ``every``."""
    method = _integrator(config, integrator, tol)
    carry = method.init(problem, state, rates)
    rhs, rejected, dt_min = 0, 0, None
    dt = config.run.dt
    if integrator == "midpoint":
        state = dataclasses.replace(state, step=int(round(state.t / dt)))
    rows, stages, steps = [], [], 0
    t0 = time.perf_counter()
    k = int(round(state.t / every)) + 1
    while state.t < t1 - 1e-9:
        target = min(k * every, t1)
        state, rates, carry, rec = method.step(problem, state, rates, carry, t_target=target,
                                               t_end=t1)
        steps += 1
        rhs, rejected = rhs + rec.rhs, rejected + rec.rejected
        dt_min = rec.dt if dt_min is None else min(dt_min, rec.dt)
        if integrator == "rkc":
            stages.append(rkc.stages_for(rec.dt * carry.rho))
        if state.t >= target - 1e-9:
            row = problem.observe(state, rates)
            rows.append((row["t"], row["x"], row["y"], row["z"], row["d_max"], row["w_max"]))
            k += 1
    wall = time.perf_counter() - t0
    return {"rows": np.array(rows), "rhs": rhs, "rejected": rejected, "steps": steps,
            "wall": wall, "dt_min": dt_min,
            "stages": float(np.mean(stages)) if stages else None, "state": state, "rates": rates,
            "rho": getattr(carry, "rho", None)}


def compare(res: dict, ref: dict, radius: float) -> dict:
    """Largest deviations: path / a_c, d_max / max d_max, w_max / max w_max (the strain
    energy, for spans without damage), and the capsule nodes' RMS at the end / a_c."""
    a, b = res["rows"], ref["rows"]
    assert a.shape == b.shape and np.allclose(a[:, 0], b[:, 0], atol=1e-9), (a.shape, b.shape)
    e = res["state"].capsule_nodes - ref["state"].capsule_nodes
    return {"path": float(np.linalg.norm(a[:, 1:4] - b[:, 1:4], axis=1).max() / radius),
            "dmax": float(np.abs(a[:, 4] - b[:, 4]).max() / b[:, 4].max()) if b[:, 4].max() > 0 else None,
            "wmax": float(np.abs(a[:, 5] - b[:, 5]).max() / b[:, 5].max()),
            "nodes": float(np.sqrt((e ** 2).sum(axis=1).mean()) / radius)}


def case(name: str, args) -> list[dict]:
    if name == "quick":
        config = load_config(preset="quick", overrides=["run.output_interval=0.1"])
        problem = stepper.make_problem(config)
        s0 = problem.initial_state()
        r0 = problem.rates(s0)
        t1, every = 5.0, 0.1
        ref_spec = ("midpoint", 0.0)
        ref_config = load_config(preset="quick", overrides=["run.output_interval=0.1", "run.dt=5e-4"])
        ref_problem = stepper.make_problem(ref_config)
    else:
        level = 4 if name == "contact43" else 5
        config = load_config(preset="paper", overrides=[f"capsule.mesh_level={level}",
                                                        "capsule.Ca=0.12", "run.output_interval=0.1"])
        problem = stepper.make_problem(config)
        s = problem.initial_state()
        r = problem.rates(s)
        pre = integrate(problem, config, s, r, "adaptive", 1e-4, args.t_contact, 0.5)
        s0, r0 = pre["state"], pre["rates"]
        row = problem.observe(s0, r0)
        print(f"# {name}: state at t = {s0.t:g}: min_gap {row['min_gap']:.3g}, d_max {row['d_max']:.3g}"
              f" ({pre['rhs']} rhs to get there)", flush=True)
        t1, every = s0.t + args.span, 0.1
        ref_spec = ("adaptive", args.ref_tolerance)
        ref_problem, ref_config = problem, config
    # warm-up of every code path (compilation)
    integrate(problem, config, s0, r0, "rkc", 1e-3, s0.t + 0.02, 0.01)
    ref = integrate(ref_problem, ref_config, s0, r0, *ref_spec, t1, every)
    radius = config.capsule.radius
    out = [{"case": name, "integrator": ref_spec[0], "tolerance": ref_spec[1], "rhs": ref["rhs"],
            "rejected": ref["rejected"], "steps": ref["steps"], "wall_ratio": 1.0,
            "dmax_end": float(ref["rows"][-1, 4])}]
    print(json.dumps(out[-1]), flush=True)
    for integrator, tolerances in (("adaptive", args.bs_tolerances), ("rkc", args.rkc_tolerances)):
        for tol in tolerances:
            res = integrate(problem, config, s0, r0, integrator, tol, t1, every)
            out.append({"case": name, "integrator": integrator, "tolerance": tol, "rhs": res["rhs"],
                        "steps": res["steps"], "rejected": res["rejected"], **compare(res, ref, radius),
                        "wall_ratio": res["wall"] / ref["wall"], "wall_per_rhs_ratio":
                        (res["wall"] / res["rhs"]) / (ref["wall"] / ref["rhs"]),
                        "stages": res["stages"], "rho": res["rho"], "dt_min": res["dt_min"],
                        "dmax_end": float(res["rows"][-1, 4])})
            print(json.dumps(out[-1]), flush=True)
    out.append({"case": name, "rho_rhs_per_estimate": rkc.spectral_radius(problem, s0, r0)[1]})
    print(json.dumps(out[-1]), flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["quick", "contact43"])
    ap.add_argument("--bs-tolerances", nargs="+", type=float, default=[1e-3, 3e-4, 1e-4])
    ap.add_argument("--rkc-tolerances", nargs="+", type=float, default=[1e-2, 3e-3, 1e-3, 3e-4])
    ap.add_argument("--t-contact", type=float, default=4.5)
    ap.add_argument("--span", type=float, default=1.0)
    ap.add_argument("--ref-tolerance", type=float, default=1e-5,
                    help="BS 3(2)'s tolerance for the contact cases' reference")
    args = ap.parse_args(argv)
    for name in args.cases:
        case(name, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: a head-on stall with each repulsion law and integrator, side by side in one process.

The work of a stall (docs/model.md sections 5 and 7.8, docs/performance.md
"Contact"): from t = 0 each law's run is brought to ``--t-start`` with its own
adaptive steps (not measured), then every (law, integrator) pair steps the
same window of simulated time from that state, with outputs every
``run.output_interval`` as a run would. Printed per pair: right-hand sides
and accepted steps per unit time, the mean step, wall seconds per unit time
and their ratio to the reference pair (the first, ``nodes`` with
``adaptive``: the reference work's law with the default error-controlled
integrator), and the clearance of the squirmer's sphere (``surface_gap``)
and the repulsion at the window's end.

    python benchmarks/bench_stall.py [--levels 4,3] [--beta 0] [--ca 0.05]
        [--t-start 6] [--window 1] [--pairs nodes:adaptive,sphere:adaptive,sphere:rkc]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from capswim import stepper
from capswim.config import load_config
from capswim.integrators import make_integrator


def config_for(levels, beta: float, ca: float, law: str, integrator: str):
    c, s = levels
    return load_config(preset="paper", overrides=[
        f"capsule.mesh_level={c}", f"squirmer.mesh_level={s}", f"squirmer.beta={beta}",
        f"capsule.Ca={ca}", f'repulsion.distance="{law}"', f'run.integrator="{integrator}"'])


def advance(problem, config, state, rates, t1: float) -> dict:
    """Step ``state`` to ``t1`` landing on the output grid; the work and wall time spent."""
    method = make_integrator(config.run)
    carry = method.init(problem, state, rates)
    every = config.run.output_interval
    rhs = steps = 0
    t0 = time.perf_counter()
    while state.t < t1 - 1e-9:
        target = min((np.floor(state.t / every + 1e-6) + 1) * every, t1)
        state, rates, carry, rec = method.step(problem, state, rates, carry, t_target=target,
                                               t_end=t1)
        rhs, steps = rhs + rec.rhs, steps + 1
    return {"state": state, "rates": rates, "rhs": rhs, "steps": steps,
            "wall": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="4,3")
    ap.add_argument("--beta", type=float, default=0.0)
    ap.add_argument("--ca", type=float, default=0.05)
    ap.add_argument("--t-start", type=float, default=6.0)
    ap.add_argument("--window", type=float, default=1.0)
    ap.add_argument("--pairs", default="nodes:adaptive,sphere:adaptive,sphere:rkc")
    args = ap.parse_args(argv)
    try:
        levels = tuple(int(v) for v in args.levels.split(","))
        pairs = [tuple(p.split(":")) for p in args.pairs.split(",")]
        if len(levels) != 2 or any(len(p) != 2 for p in pairs):
            raise ValueError
        for law, integrator in pairs:       # the configuration checks the names
            config_for(levels, args.beta, args.ca, law, integrator)
    except ValueError as exc:
        ap.error(f"--levels C,S and --pairs LAW:INTEGRATOR,... ({exc or 'malformed'})")
    starts = {}
    for law in dict.fromkeys(law for law, _ in pairs):
        cfg = config_for(levels, args.beta, args.ca, law, "adaptive")
        problem = stepper.make_problem(cfg)
        s0 = problem.initial_state()
        starts[law] = advance(problem, cfg, s0, problem.rates(s0), args.t_start)
        print(f"# {law}: reached t = {args.t_start} with {starts[law]['rhs']} right-hand sides "
              f"in {starts[law]['wall']:.0f} s", flush=True)
    print(f"levels {levels}, beta = {args.beta:g}, Ca = {args.ca:g}, window t = {args.t_start:g} "
          f"to {args.t_start + args.window:g}")
    print("| law | integrator | rhs per unit t | steps per unit t | mean step | wall s per unit t "
          "| wall / reference | clearance | repulsion |")
    print("|---|---|---|---|---|---|---|---|---|")
    ref_wall = None
    for law, integrator in pairs:
        cfg = config_for(levels, args.beta, args.ca, law, integrator)
        problem = stepper.make_problem(cfg)
        start = starts[law]
        s0 = dataclasses.replace(start["state"], step=0)
        out = advance(problem, cfg, s0, start["rates"], args.t_start + args.window)
        w = args.window
        wall = out["wall"] / w
        ref_wall = wall if ref_wall is None else ref_wall
        print(f"| {law} | {integrator} | {out['rhs'] / w:.0f} | {out['steps'] / w:.0f} | "
              f"{w / out['steps']:.3g} | {wall:.1f} | {wall / ref_wall:.3f} | "
              f"{problem.observe(out['state'], out['rates'])['surface_gap']:.3f} | "
              f"{out['rates'].repulsion_force:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

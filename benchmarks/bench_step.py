"""Benchmark: the cost of one coupled time step, split into its parts.

For (capsule, squirmer) mesh levels (3, 2), (4, 3) and (5, 3) (the last is
the paper's resolution) it builds the simulation with the squirmer close to
the membrane (gap 0.2 a_s, so that the repulsion and the near-singular
quadrature are active, as during most of a paper run), times a few
explicit-midpoint steps and prints, per step:

- the parts: far-field Stokeslet sums, singular/near corrections, membrane
  (elastic + bending), squirmer solve, repulsion, checks;
- the output I/O per step, measured by writing rows, snapshots and
  checkpoints through the real run loop and amortised at the paper's
  intervals (a row every 0.1, a snapshot and a checkpoint every 5 time
  units, at dt = 5e-4);
- the ratio of the whole step to its far-field sums alone (the reference
  measured in the same run), and the share of everything else.

Run: ``python benchmarks/bench_step.py [--pairs 3,2 4,3 5,3] [--steps 3]
[--bending-schemes fit,cotangent]`` (each scheme in the same run: the
membrane part includes the bending force).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numba

from capswim.config import config_from_dict
from capswim.run import run
from capswim.stepper import make_problem, rates, step
from capswim.timing import add_timings

PARTS = ["far_field", "corrections", "membrane", "squirmer_solve", "repulsion", "checks"]
PAPER = {"dt": 5e-4, "output_interval": 0.1, "snapshot_interval": 5.0, "checkpoint_interval": 5.0}


def config(levels, scheme=None, **run_over):
    c, s = levels
    capsule = {"mesh_level": c, **({"bending_scheme": scheme} if scheme else {})}
    return config_from_dict({
        "capsule": capsule, "squirmer": {"mesh_level": s, "position": [0.0, 2.8, 0.0]},
        "run": {"dt": 5e-4, "t_end": 1.0, **run_over}})


def time_steps(levels, steps, scheme=None):
    """Wall seconds per step and per part (the steps' ``Evaluation.timing``, summed)."""
    problem = make_problem(config(levels, scheme))
    state = problem.initial_state()
    state, r = step(problem, state, rates(problem, state))     # warm-up (compilation, caches)
    parts = {}
    t0 = time.perf_counter()
    for _ in range(steps):
        state, r = step(problem, state, r)
        parts = add_timings(parts, r.timing)
    wall = (time.perf_counter() - t0) / steps
    return wall, {k: v / steps for k, v in parts.items()}


def io_per_step(levels, events=4):
    """Output cost per step at the paper's intervals, from the real run loop."""
    dt = PAPER["dt"]
    with tempfile.TemporaryDirectory() as tmp:
        # every event on every step: rows, snapshots, checkpoints
        res = run(config(levels, t_end=events * dt, output_interval=dt, snapshot_interval=dt,
                         checkpoint_interval=dt), Path(tmp) / "r", progress=False)
        per_event = res.summary["timing"]["output_io"] / (events + 1)
    with tempfile.TemporaryDirectory() as tmp:
        res = run(config(levels, t_end=events * dt, output_interval=dt, snapshot_interval=1.0,
                         checkpoint_interval=1.0), Path(tmp) / "r", progress=False)
        rows_only = res.summary["timing"]["output_io"] / (events + 1)
    heavy = max(per_event - rows_only, 0.0)            # one snapshot + one checkpoint
    return rows_only * dt / PAPER["output_interval"] + heavy * dt / PAPER["snapshot_interval"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=["3,2", "4,3", "5,3"])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--bending-schemes", default="",
                    help="comma-separated bending schemes to compare (default: the config default)")
    args = ap.parse_args(argv)
    schemes = [s for s in args.bending_schemes.split(",") if s] or [None]
    print(f"numba threads: {numba.get_num_threads()}")
    head = " ".join(f"{p[:11]:>11}" for p in PARTS)
    print(f"{'levels':>7} {'bending':>11} {'step s':>9} {head} {'io/step':>9} {'step/far':>9} "
          f"{'other %':>8} {'io %':>6}")
    for text in args.pairs:
        levels = tuple(int(x) for x in text.split(","))
        io = io_per_step(levels)
        for scheme in schemes:
            wall, parts = time_steps(levels, args.steps, scheme)
            far = parts.get("far_field", float("nan"))
            cols = " ".join(f"{parts.get(p, 0.0):11.4f}" for p in PARTS)
            total = wall + io
            print(f"{text:>7} {scheme or 'default':>11} {wall:9.4f} {cols} {io:9.5f} "
                  f"{total / far:9.3f} {100 * (total - far) / total:8.1f} {100 * io / total:6.2f}")


if __name__ == "__main__":
    main()

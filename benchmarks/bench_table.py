"""Benchmark table: the far-field kernel and the step, per precision (docs/performance.md).

For (capsule, squirmer) mesh levels (3, 2), (4, 3) and (5, 3) it measures, in
the same process and interleaved (so that a load spike hits both sides alike;
each figure is the best of ``--rounds``):

- the far-field kernel ``stokeslet_sum`` on the capsule's self-interaction
  (N (N - 1) pairs): pairs per second in ``float64`` (the reference) and in
  ``mixed`` precision, and their ratio;
- one explicit-midpoint step from the same sliding-contact state (the
  squirmer 0.2 a_s from the membrane and swimming along it, so that the
  repulsion and the near-singular quadrature are active), split by part
  (far-field sums, corrections, membrane, squirmer solve, repulsion,
  checks, the rest), for each precision beside the float64 reference;
- the same pairs through a loop stripped to the distance and ``1/sqrt``
  (float64 and float32): the hardware bound the kernels are held against;
- right-hand sides (velocity evaluations) and wall seconds per unit of
  simulated time at the fixed step ``--dt`` (the paper's 5e-4 by default).

It prints Markdown tables and the machine (CPU model, cores, Numba threads).
Numba compile time is kept out (a warm-up step first). Run:
``python benchmarks/bench_table.py [--pairs 3,2 4,3 5,3] [--steps 4] [--rounds 3]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time

import numba
import numpy as np

from capswim import icosphere
from capswim.config import config_from_dict
from capswim.kernels import stokeslet_sum
from capswim.kernels.cpu import dual_kernel
from capswim.stepper import make_problem
from capswim.timing import add_timings

PRECISIONS = ("float64", "mixed")
PARTS = ["far_field", "corrections", "membrane", "squirmer_solve", "repulsion", "checks"]
CONTACT = {"position": [0.0, 2.8, 0.0], "orientation": [1.0, 0.0, 0.0]}   # gap 0.2, sliding


def machine() -> str:
    """CPU model (lscpu), logical cores and Numba threads, one line."""
    model = platform.processor() or "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in out.splitlines()
                     if line.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        pass
    return f"{model}, {os.cpu_count()} logical cores, Numba threads {numba.get_num_threads()}"


def best_time(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls of ``fn`` after one warm-up call, in seconds."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def kernel_rates(level: int, rounds: int) -> dict[str, float]:
    """Pairs per second of the capsule self-sum at ``level``, per precision."""
    mesh = icosphere(level, 4.0)
    forces = np.random.default_rng(0).normal(size=mesh.nodes.shape) * mesh.mixed_areas[:, None]
    repeats = 3 if mesh.n_nodes > 5000 else 20
    best = {p: np.inf for p in PRECISIONS}
    for _ in range(rounds):
        for p in PRECISIONS:
            best[p] = min(best[p], best_time(
                lambda: stokeslet_sum(mesh.nodes, forces, precision=p), repeats))
    pairs = mesh.n_nodes * (mesh.n_nodes - 1)
    return {p: pairs / best[p] for p in PRECISIONS}


@dual_kernel(pairs=lambda sx, *_: sx.shape[0] ** 2,
             fastmath={"reassoc", "contract", "arcp", "nsz"}, boundscheck=False)
def _root_bound(sx, sy, sz, one, eps, out):
    """The far-field kernel stripped to its distance and ``1/sqrt`` (``one``, ``eps``
    and the arrays of one dtype)."""
    n = sx.shape[0]
    zero = one - one
    for k in numba.prange(n):
        acc = zero
        for j in range(n):
            dx = sx[k] - sx[j]
            dy = sy[k] - sy[j]
            dz = sz[k] - sz[j]
            r2 = dx * dx + dy * dy + dz * dz + eps
            acc += one / np.sqrt(r2)
        out[k] = acc


def bound_rates(level: int, rounds: int) -> dict[str, float]:
    """Pairs per second of :func:`_root_bound` per dtype: an upper bound of the kernel
    on this machine (the square root and the division are what bound float64)."""
    nodes = icosphere(level, 4.0).nodes
    rates = {}
    for p, dtype in (("float64", np.float64), ("mixed", np.float32)):
        s = np.ascontiguousarray(nodes.T, dtype=dtype)
        out = np.empty(len(nodes), dtype=dtype)
        one, eps = dtype(1.0), dtype(1e-3)
        t = min(best_time(lambda: _root_bound(s[0], s[1], s[2], one, eps, out), 3)
                for _ in range(rounds))
        rates[p] = len(nodes) ** 2 / t
    return rates


def contact_config(levels, precision: str, dt: float):
    c, s = levels
    return config_from_dict({
        "capsule": {"mesh_level": c}, "squirmer": {"mesh_level": s, **CONTACT},
        "run": {"dt": dt, "t_end": 1.0}, "numerics": {"precision": precision}})


def step_costs(levels, steps: int, rounds: int, dt: float) -> dict[str, dict[str, float]]:
    """Per precision: wall seconds per step and per part, best round of ``steps`` steps."""
    problems = {p: make_problem(contact_config(levels, p, dt)) for p in PRECISIONS}
    starts = {}
    for p, problem in problems.items():
        s0 = problem.initial_state()
        starts[p] = (s0, problem.rates(s0))
        problem.step(*starts[p])                      # warm-up: compilation, caches
    best = {p: {"step": np.inf} for p in PRECISIONS}
    for _ in range(rounds):
        for p, problem in problems.items():
            state, r = starts[p]
            timing: dict[str, float] = {}
            t0 = time.perf_counter()
            for _ in range(steps):
                state, r = problem.step(state, r)
                timing = add_timings(timing, r.timing)
            wall = (time.perf_counter() - t0) / steps
            if wall < best[p]["step"]:
                best[p] = {"step": wall, **{k: v / steps for k, v in timing.items()}}
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=["3,2", "4,3", "5,3"])
    ap.add_argument("--steps", type=int, default=4, help="timed steps per round")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (best kept)")
    ap.add_argument("--dt", type=float, default=5e-4, help="the fixed step")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}\n")
    rows = []
    for text in args.pairs:
        levels = tuple(int(x) for x in text.split(","))
        rows.append((text, kernel_rates(levels[0], args.rounds), bound_rates(levels[0], args.rounds),
                     step_costs(levels, args.steps, args.rounds, args.dt)))

    print("far-field kernel (capsule self-sum), pairs per second\n")
    print("| levels | float64 | mixed | mixed / float64 | distance + 1/sqrt loop, float64 | "
          "float32 | float64 kernel / its loop | mixed kernel / its loop |")
    print("|---|---|---|---|---|---|---|---|")
    for text, rates, bound, _ in rows:
        print(f"| ({text}) | {rates['float64']:.3g} | {rates['mixed']:.3g} | "
              f"{rates['mixed'] / rates['float64']:.2f} | {bound['float64']:.3g} | "
              f"{bound['mixed']:.3g} | {rates['float64'] / bound['float64']:.2f} | "
              f"{rates['mixed'] / bound['mixed']:.2f} |")

    print(f"\nstep in sliding contact, milliseconds per step (fixed dt = {args.dt:g})\n")
    head = " | ".join(p.replace("_", " ") for p in PARTS)
    print(f"| levels | precision | step | {head} | rest | step / float64 |")
    print("|---|---|---|" + "---|" * len(PARTS) + "---|---|")
    for text, _, _, costs in rows:
        ref = costs["float64"]["step"]
        for p in PRECISIONS:
            c = costs[p]
            rest = c["step"] - sum(c.get(k, 0.0) for k in PARTS)
            parts = " | ".join(f"{1e3 * c.get(k, 0.0):.2f}" for k in PARTS)
            print(f"| ({text}) | {p} | {1e3 * c['step']:.2f} | {parts} | {1e3 * rest:.2f} | "
                  f"{c['step'] / ref:.2f} |")

    print("\ncost per unit of simulated time (fixed step: 2 right-hand sides per step)\n")
    print("| levels | scheme | right-hand sides per unit t | wall s per unit t | "
          "wall / float64 fixed-step reference |")
    print("|---|---|---|---|---|")
    for text, _, _, costs in rows:
        ref = costs["float64"]["step"] / args.dt
        for p in PRECISIONS:
            wall = costs[p]["step"] / args.dt
            print(f"| ({text}) | midpoint dt = {args.dt:g}, {p} | {2 / args.dt:.0f} | "
                  f"{wall:.1f} | {wall / ref:.2f} |")


if __name__ == "__main__":
    main()

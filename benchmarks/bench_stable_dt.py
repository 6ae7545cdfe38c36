"""The largest stable fixed step of each bending scheme at the reference setting.

docs/model.md sections 7.3 and 10.4. A capsule alone (no squirmer, fluid at
rest), radius 4, ``Ca = 0.15``, ``E_b = 0.01 G_s a_s^2``, its nodes displaced
by a seeded random perturbation of 5 % of the mean edge, is stepped 100 times
with the explicit midpoint rule at a fixed ``dt``. A step is stable when the
nodes' distance from the sphere of the same volume has fallen (the membrane
relaxes); unstable when it grew or the run stopped with a numerical error.
The scan halves the interval between the largest stable and the smallest
unstable ``dt`` found, for each scheme in the same process, so the schemes
are compared on the same machine state (the step count, not the wall time,
is what matters here). Usage::

    python benchmarks/bench_stable_dt.py [--level 3] [--steps 100] [--schemes fit,cotangent]
"""

from __future__ import annotations

import argparse

import numpy as np

from capswim.bending import SCHEMES
from capswim.config import config_from_dict
from capswim.stepper import NumericalError, State, initial_state, make_problem, rates, step


def roughness(nodes: np.ndarray) -> float:
    """RMS distance of the nodes from their mean radius about the centroid (length)."""
    r = np.linalg.norm(nodes - nodes.mean(axis=0), axis=1)
    return float(np.sqrt(np.mean((r - r.mean()) ** 2)))


def is_stable(level: int, scheme: str, dt: float, steps: int) -> bool:
    """Whether ``steps`` fixed steps of ``dt`` shrink the seeded perturbation."""
    cfg = config_from_dict({
        "squirmer": {"enabled": False},
        "capsule": {"mesh_level": level, "Ca": 0.15, "bending": 0.01, "bending_scheme": scheme},
        "run": {"dt": dt, "t_end": dt * steps, "integrator": "midpoint", "output_interval": dt * steps},
    }, preset="quick")
    problem = make_problem(cfg)
    s0 = initial_state(problem)
    x = s0.capsule_nodes
    h = np.mean(np.linalg.norm(x[problem.capsule.reference.topology.edges[:, 0]]
                               - x[problem.capsule.reference.topology.edges[:, 1]], axis=1))
    x = x + 0.05 * h * np.random.default_rng(3).standard_normal(x.shape)
    state = State(0.0, 0, x, s0.w_max, None, None)
    start = roughness(x)
    try:
        r = rates(problem, state)
        for _ in range(steps):
            state, r = step(problem, state, r, dt=dt)
    except NumericalError:
        return False
    end = roughness(state.capsule_nodes)
    return bool(np.isfinite(end) and end < start)


def largest_stable(level: int, scheme: str, steps: int, lo: float, hi: float,
                   rounds: int) -> tuple[float, float]:
    """Bracket ``(stable, unstable)`` of the largest stable step after ``rounds`` bisections."""
    if not is_stable(level, scheme, lo, steps):
        return 0.0, lo
    while is_stable(level, scheme, hi, steps):
        lo, hi = hi, 2 * hi
    for _ in range(rounds):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if is_stable(level, scheme, mid, steps) else (lo, mid)
    return lo, hi


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=3, help="capsule icosphere level")
    parser.add_argument("--steps", type=int, default=100, help="fixed steps per trial")
    parser.add_argument("--schemes", default=",".join(SCHEMES), help="comma-separated schemes")
    parser.add_argument("--rounds", type=int, default=4, help="bisections of the bracket")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.schemes.split(",")) - set(SCHEMES))
    if unknown:
        parser.error(f"--schemes: unknown {', '.join(unknown)}; allowed: {', '.join(SCHEMES)}")
    lo, hi = {3: (0.06, 0.2), 4: (0.03, 0.1), 5: (0.015, 0.05)}.get(args.level, (0.01, 0.2))
    results = {}
    for scheme in args.schemes.split(","):
        results[scheme] = largest_stable(args.level, scheme, args.steps, lo, hi, args.rounds)
        print(f"level {args.level}, {scheme:12s}: stable dt {results[scheme][0]:.4f}, "
              f"unstable {results[scheme][1]:.4f}", flush=True)
    ref = results.get("cotangent")
    if ref and ref[0] > 0:
        for scheme, (stable, _) in results.items():
            print(f"  {scheme}: largest stable dt / cotangent's = {stable / ref[0]:.2f}")


if __name__ == "__main__":
    main()

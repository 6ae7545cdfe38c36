"""The penetration test of a step's new state, against the previous implementation.

Each accepted step tests, with the exact winding number, that the squirmer
is still inside the capsule (docs/model.md section 7.6). The previous
implementation tested every squirmer node within ``max(0.05, 20 dt)`` (at
most ``repulsion.cutoff``) of the membrane: in contact, at the adaptive
steps of 0.01-0.05, a large share of the squirmer, and about a fifth of a
contact run's time (the ``checks`` part of the kept audit runs). The current
one tests only the nodes within :func:`capswim.stepper.crossing_reach`
(the step's largest squirmer-node plus membrane-node displacement) of it.

For (capsule, squirmer) levels and squirmer-membrane gaps it takes one
midpoint step of ``dt`` from the squirmer at that gap, then times
``check_state`` on the new state both ways, in the same process, and prints
the nodes each tests, each time, their ratio, and each one's share of an
adaptive step (itself plus the three right-hand sides of Bogacki-Shampine
3(2)). Both must give the same verdict (checked).

    python benchmarks/bench_checks.py [--pairs 4,3 5,3] [--gaps 0.1 0.2 0.3] [--dt 0.03]
"""

from __future__ import annotations

import argparse

import numba
import numpy as np

from capswim import closest
from capswim.config import config_from_dict
from capswim.stepper import check_state, crossing_reach, make_problem, rates, step

from bench_membrane import best_time   # the benchmarks' timing rule (this folder is on the path)


def previous_rule(problem, state, dt):
    """The test before ``crossing_reach``: the centre and the squirmer nodes within
    ``min(cutoff, max(0.05, 20 dt))`` of the membrane, then the capsule nodes within the
    squirmer's circumscribed sphere. Returns ``(verdict, nodes tested)``."""
    sq = problem.squirmer
    mesh = problem.capsule.reference.with_nodes(state.capsule_nodes)
    centre, rot = state.squirmer_center, state.squirmer_rotation
    nodes = sq.lab_nodes(centre, rot)
    probe_radius = min(problem.contact.cutoff, max(0.05, 20.0 * dt))
    dist, *_ = closest.nearest_points_on_surface(nodes, mesh, max_distance=probe_radius)
    probe = np.vstack([centre[None, :], nodes[np.isfinite(dist)]])
    ok = bool(np.all(closest.inside(probe, mesh)))
    reach = np.sqrt((sq.body_mesh.nodes ** 2).sum(axis=1)).max()
    x = state.capsule_nodes
    close = ((x - centre) ** 2).sum(axis=1) <= reach * reach
    if np.any(close):
        ok = ok and not np.any(closest.inside(x[close], sq.lab_mesh(centre, rot)))
    return ok, len(probe)


def tested_now(problem, state, previous):
    """Nodes the current test gives the winding number (the centre included)."""
    sq = problem.squirmer
    mesh = problem.capsule.reference.with_nodes(state.capsule_nodes)
    reach = crossing_reach(problem, state, previous) * (1.0 + 1e-9) + 1e-12
    nodes = sq.lab_nodes(state.squirmer_center, state.squirmer_rotation)
    dist, *_ = closest.nearest_points_on_surface(nodes, mesh, max_distance=reach)
    return 1 + int(np.isfinite(dist).sum())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=["4,3", "5,3"])
    ap.add_argument("--gaps", nargs="+", type=float, default=[0.1, 0.2, 0.3],
                    help="squirmer-sphere to capsule-sphere gap, in a_s")
    ap.add_argument("--dt", type=float, default=0.03, help="the step (adaptive contact steps: 0.01-0.05)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"numba threads: {numba.get_num_threads()}, dt = {args.dt}")
    print(f"{'levels':>7} {'gap':>5} {'nodes before':>12} {'now':>5} {'before s':>9} {'now s':>9} "
          f"{'before/now':>10} {'share before':>12} {'share now':>9}")
    for text in args.pairs:
        c, s = (int(x) for x in text.split(","))
        for gap in args.gaps:
            problem = make_problem(config_from_dict({
                "capsule": {"mesh_level": c},
                "squirmer": {"mesh_level": s, "position": [0.0, 3.0 - gap, 0.0]},
                "run": {"dt": args.dt}}))
            start = problem.initial_state()
            r0 = rates(problem, start)
            new, _ = step(problem, start, r0)
            verdict_before, n_before = previous_rule(problem, new, args.dt)
            check_state(problem, new, args.dt, start)      # raises if the verdict differs
            assert verdict_before, "the previous rule refused the step the current one took"
            t_before = best_time(lambda: previous_rule(problem, new, args.dt), args.repeat)
            t_now = best_time(lambda: check_state(problem, new, args.dt, start), args.repeat)
            t_rhs = best_time(lambda: rates(problem, new), max(2, args.repeat // 2))
            share = lambda t: t / (t + 3 * t_rhs)
            print(f"{text:>7} {gap:5.2f} {n_before:12d} {tested_now(problem, new, start):5d} "
                  f"{t_before:9.4f} {t_now:9.4f} {t_before / t_now:10.1f} "
                  f"{100 * share(t_before):11.1f}% {100 * share(t_now):8.1f}%")


if __name__ == "__main__":
    main()

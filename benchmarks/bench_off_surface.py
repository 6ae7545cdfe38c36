"""Benchmark: the off-surface (near-singular) correction at targets in contact.

A capsule icosphere (radius 4, level ``L``) and the nodes of a squirmer
icosphere (radius 1, level 3) whose surface lies ``--gap`` from the
membrane, as in a head-on contact: the correction of the capsule's single
layer at the squirmer's nodes (:func:`capswim.quadrature.target_correction`,
docs/model.md section 4.6), timed in the same process against

- its simple twin :func:`target_correction_direct` (every listed face by
  adaptive subdivision, one thread): the fast path's ratio;
- itself with ``numerics.near_singular_blend = 0.5``: the blend's overhead
  over the reference rule (the default, ``b = 0``, is a build of its own
  with the weighting pruned away).

Best of several repeats after a warm-up (compile time kept out). Run:
``python benchmarks/bench_off_surface.py [--levels 4 5] [--gap 0.15] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import dataclasses

import numba
import numpy as np

from bench_membrane import best_time as best_of   # the benchmarks' timing rule (on the path)
from capswim import icosphere
from capswim.quadrature import QuadratureSettings, near_pairs, target_correction
from capswim.quadrature import target_correction_direct
from capswim.quadrature.rules import corner_shares


def contact_case(level: int, gap: float, seed: int = 0):
    """The capsule mesh (radius 4, ``level``), a smooth random density ``(N, 3)``, and the
    squirmer's nodes ``(642, 3)`` (radius 1, level 3) with its surface ``gap`` inside the
    membrane along +x."""
    mesh = icosphere(level, 4.0)
    rng = np.random.default_rng(seed)
    modes = rng.normal(size=(4, 3))
    x = mesh.nodes / 4.0
    density = np.stack([modes[0, c] + modes[1:, c] @ x.T for c in range(3)], axis=1)
    squirmer = icosphere(3, 1.0).nodes + np.array([4.0 - 1.0 - gap, 0.0, 0.0])
    return mesh, density, squirmer


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[4, 5])
    ap.add_argument("--gap", type=float, default=0.15)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    if (not (0.0 < args.gap < 2.0) or not 1 <= args.repeats <= 1000
            or any(not 0 <= L <= 6 for L in args.levels)):
        ap.error("--gap must be in (0, 2), --repeats in 1..1000, --levels in 0..6")
    print(f"numba threads: {numba.get_num_threads()}; squirmer level 3, gap {args.gap}")
    print(f"{'level':>5} {'pairs':>7} {'fast s':>9} {'simple s':>9} {'simple/fast':>12} "
          f"{'blend 0.5 s':>12} {'blend/ref':>10}")
    ref = QuadratureSettings()
    blend = dataclasses.replace(ref, near_singular_blend=0.5)
    for level in args.levels:
        mesh, density, targets = contact_case(level, args.gap)
        shares = corner_shares(mesh, "mixed")
        pairs = near_pairs(mesh, targets, ref.near_singular_radius * mesh.mean_edge_length)
        fast = best_of(lambda: target_correction(mesh, density, shares, targets, ref, pairs),
                       args.repeats)
        simple = best_of(lambda: target_correction_direct(mesh, density, shares, targets, ref,
                                                          pairs), max(1, args.repeats // 2))
        blended = best_of(lambda: target_correction(mesh, density, shares, targets, blend, pairs),
                          args.repeats)
        fast = min(fast, best_of(lambda: target_correction(mesh, density, shares, targets, ref,
                                                           pairs), args.repeats))
        print(f"{level:5d} {len(pairs[1]):7d} {fast:9.4f} {simple:9.4f} {simple / fast:12.2f} "
              f"{blended:12.4f} {blended / fast:10.2f}")


if __name__ == "__main__":
    main()

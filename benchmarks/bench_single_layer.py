"""Benchmark: the far-field Stokeslet kernel and the corrected single layer.

For icosphere levels 3, 4, 5 (642, 2 562, 10 242 nodes) it times, in the same
process:

- the tuned Numba kernel ``stokeslet_sum`` against its direct NumPy twin
  ``stokeslet_sum_direct`` (pairs per second and the ratio);
- the full public ``single_layer(mesh, density)`` at the nodes, without a
  prebuilt plan (far field + Duffy one-ring + 7-point near field; the
  neighbour lists are cached on the mesh by the first call), against the
  bare far-field sum alone (the ratio issue 7 bounds by 1.3 at 10 242 nodes).

Timings are the best of several repeats after a warm-up (Numba compiles on
first call; compile time is kept out). Run: ``python benchmarks/bench_single_layer.py``
(``--quick`` skips level 5's direct twin, which takes a few seconds).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import numba

from capswim import icosphere
from capswim.kernels import stokeslet_sum, stokeslet_sum_direct
from capswim.quadrature import QuadratureSettings, single_layer


def best_of(fn, repeats):
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[3, 4, 5])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="skip the direct twin above 3 000 nodes")
    args = ap.parse_args(argv)
    print(f"numba threads: {numba.get_num_threads()}")
    print(f"{'nodes':>7} {'fast pairs/s':>13} {'direct pairs/s':>15} {'fast/direct':>12} "
          f"{'far s':>9} {'corrected s':>12} {'corrected/far':>14}")
    settings = QuadratureSettings()
    rng = np.random.default_rng(0)
    for level in args.levels:
        mesh = icosphere(level, 4.0)
        n = mesh.n_nodes
        density = rng.normal(size=(n, 3))
        forces = density * mesh.mixed_areas[:, None]
        t_fast = best_of(lambda: stokeslet_sum(mesh.nodes, forces), args.repeats)
        if args.quick and n > 3000:
            t_direct = np.nan
        else:
            t_direct = best_of(lambda: stokeslet_sum_direct(mesh.nodes, forces), 1 if n > 3000 else 3)
        t_full = best_of(lambda: single_layer(mesh, density, weights="mixed", settings=settings),
                         args.repeats)
        # interleave once more so that a load spike hits both sides alike
        t_fast = min(t_fast, best_of(lambda: stokeslet_sum(mesh.nodes, forces), args.repeats))
        pairs = n * (n - 1)
        print(f"{n:7d} {pairs / t_fast:13.3e} {pairs / t_direct:15.3e} {t_direct / t_fast:12.1f} "
              f"{t_fast:9.4f} {t_full:12.4f} {t_full / t_fast:14.3f}")


if __name__ == "__main__":
    main()

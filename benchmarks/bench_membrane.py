"""Benchmark of the membrane loads at the paper resolution (level 5: 10 242 nodes).

Times, in the same run and on the same deformed state:

- ``membrane_forces`` (Numba, parallel) against its NumPy twin
  ``membrane_forces_direct`` (the reference);
- ``bending_forces`` of each scheme (``fit``, ``subdivision``, ``cotangent``) on a
  fresh mesh (what a time step pays: the mesh's mixed areas and vertex
  normals included) and with that geometry cached, against the cost of the
  mesh geometry alone and, as a ratio, against ``membrane_forces`` (the
  target of docs/model.md section 2: at most 2 at level 5);
- ``membrane_forces`` with the Skalak law against the neo-Hookean one.

Numba compile time is kept out (one warm-up call first). Usage::

    python benchmarks/bench_membrane.py [--level 5] [--repeat 20]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from capswim import icosphere
from capswim.bending import SCHEMES, bending_forces
from capswim.membrane import membrane_forces, membrane_forces_direct, membrane_reference


def best_time(fn, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls of ``fn`` after one warm-up call, in seconds."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=5, help="icosphere level (5: 10 242 nodes)")
    parser.add_argument("--repeat", type=int, default=20, help="timed calls per entry")
    args = parser.parse_args(argv)

    mesh = icosphere(args.level, radius=4.0)
    ref = membrane_reference(mesh)
    rng = np.random.default_rng(0)
    x = mesh.nodes * [1.2, 0.9, 1.05] + 0.01 * mesh.mean_edge_length * rng.standard_normal(
        mesh.nodes.shape)
    d = rng.uniform(0.0, 0.5, mesh.n_faces)
    g_s, e_b = 1.0 / 0.15, 0.01 / 0.15

    rows = []
    t_fast = best_time(lambda: membrane_forces(ref, x, shear_modulus=g_s, damage=d), args.repeat)
    t_direct = best_time(lambda: membrane_forces_direct(ref, x, shear_modulus=g_s, damage=d),
                         max(3, args.repeat // 4))
    rows += [("membrane_forces (Numba)", t_fast), ("membrane_forces_direct (NumPy)", t_direct)]

    def geometry_only():
        m = mesh.with_nodes(x)
        return m.mixed_areas, m.vertex_normals

    t_skalak = best_time(lambda: membrane_forces(ref, x, shear_modulus=g_s, damage=d,
                                                 law="skalak", skalak_C=1.0), args.repeat)
    rows += [("membrane_forces, Skalak law", t_skalak)]

    cached = mesh.with_nodes(x)
    geometry_only()
    t_geom = best_time(geometry_only, args.repeat)
    rows += [("mesh geometry (mixed areas + normals)", t_geom)]
    ratios = []
    for scheme in SCHEMES:
        bending_forces(cached, bending_modulus=e_b, scheme=scheme)    # stencil, compile
        t_fresh = best_time(lambda: bending_forces(mesh.with_nodes(x), bending_modulus=e_b,
                                                   scheme=scheme), args.repeat)
        t_cached = best_time(lambda: bending_forces(cached, bending_modulus=e_b, scheme=scheme),
                             args.repeat)
        rows += [(f"bending_forces {scheme}, fresh mesh", t_fresh),
                 (f"bending_forces {scheme}, geometry cached", t_cached)]
        ratios.append((scheme, t_fresh / t_fast, t_cached / t_fast))

    threads = os.environ.get("NUMBA_NUM_THREADS", "default")
    print(f"level {args.level}: {mesh.n_nodes} nodes, {mesh.n_faces} faces, "
          f"numba threads {threads}, best of {args.repeat}")
    for name, t in rows:
        print(f"  {name:<40s} {1e3 * t:9.3f} ms")
    print(f"  speed-up of the Numba membrane kernel over its twin: {t_direct / t_fast:.1f}x")
    print(f"  Skalak / neo-Hookean membrane_forces: {t_skalak / t_fast:.2f}")
    for scheme, fresh, cached_ratio in ratios:
        print(f"  bending {scheme} / membrane_forces: {fresh:.2f} fresh mesh, "
              f"{cached_ratio:.2f} geometry cached")


if __name__ == "__main__":
    main()

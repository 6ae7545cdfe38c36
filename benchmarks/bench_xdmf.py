"""Benchmark of the XDMF indexes over a run's snapshots: append against the full rewrite.

Writes ``--snapshots`` snapshot files (capsule level ``--level``, squirmer
level 1) into a temporary run directory, and after each one updates the
indexes twice, timed apart: the old way, :func:`capswim.xdmf.write_xdmf`
(the full rescan that opens every earlier snapshot file: quadratic in their
number over a run) and the new way, :func:`capswim.xdmf.append_xdmf` (opens
the new file only), each in its own directory. Prints both totals, the
per-snapshot cost at the start and the end of the series, and the ratio.
Checks that both ways end with the same index text. Usage::

    python benchmarks/bench_xdmf.py [--snapshots 400] [--level 3]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from capswim import icosphere, io, xdmf


def snapshot(k: int, cap, sq, rng) -> dict:
    return {"capsule": {"points": cap.nodes * (1.0 + 1e-3 * k), "cells": cap.faces,
                        "cell_data": {"damage": rng.random(cap.n_faces),
                                      "strain_energy": rng.random(cap.n_faces)},
                        "point_data": {"velocity": rng.standard_normal((cap.n_nodes, 3)),
                                       "load": rng.standard_normal((cap.n_nodes, 3))}},
            "squirmer": {"points": sq.nodes + [0.01 * k, 0.0, 0.0], "cells": sq.faces,
                         "point_data": {"velocity": rng.standard_normal((sq.n_nodes, 3)),
                                        "traction": rng.standard_normal((sq.n_nodes, 3))}}}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--snapshots", type=int, default=400, help="snapshots in the series")
    parser.add_argument("--level", type=int, default=3, help="capsule icosphere level")
    args = parser.parse_args(argv)
    cap, sq = icosphere(args.level, radius=4.0), icosphere(1, radius=1.0)
    rng = np.random.default_rng(0)
    root = Path(tempfile.mkdtemp(prefix="bench_xdmf_"))
    old, new = root / "rewrite", root / "append"
    times = {"rewrite": [], "append": []}
    try:
        for k in range(args.snapshots):
            snap = snapshot(k, cap, sq, rng)
            for name, out, update in (("rewrite", old, xdmf.write_xdmf),
                                      ("append", new, lambda d, k=k: xdmf.append_xdmf(d, k))):
                io.write_snapshot(out, k, time=0.1 * k, step=k, snapshot=snap)
                t0 = time.perf_counter()
                update(out)
                times[name].append(time.perf_counter() - t0)
        for body in io.BODIES:
            if (old / f"{body}.xdmf").read_text() != (new / f"{body}.xdmf").read_text():
                raise SystemExit(f"{body}.xdmf: the appended index differs from the rewrite")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    n = args.snapshots
    tail = max(1, n // 10)
    print(f"{n} snapshot indexes (capsule level {args.level}: {cap.n_nodes} nodes)")
    for name, ts in times.items():
        print(f"  {name:8s} total {sum(ts):8.3f} s   first {tail}: {1e3 * np.mean(ts[:tail]):7.2f} ms "
              f"each   last {tail}: {1e3 * np.mean(ts[-tail:]):7.2f} ms each")
    print(f"  rewrite / append: {sum(times['rewrite']) / sum(times['append']):.1f} x "
          f"(same index text)")


if __name__ == "__main__":
    main()

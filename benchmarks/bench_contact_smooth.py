"""Not a timing: the displacement test of the rates in contact (docs/model.md sections 5, 7.8).

A right-hand side that is smooth in the positions changes in proportion to
a displacement of the state; one with jumps (a node-to-node pair that moves
to another capsule node, a quadrature rule that switches) changes by a
finite amount however small the displacement. From a state in contact (the
last checkpoint of a run directory), for each repulsion law the state is
moved along its own velocity, ``y + eps F(y)`` (eps in time units,
1e-4 to 1e-2), and the benchmark prints, per law and eps:

- ``d_rep``: the largest change of the repulsion on a capsule node
  (``mu U0 a_s``), and ``d_rep / eps``;
- ``d_u``: the largest change of a capsule node's velocity (``U0``), and
  ``d_u / eps``;
- ``d_U``: the change of the squirmer's velocity.

For a smooth law the ratios are constant (the Jacobian times the velocity)
and the fitted slope of ``log d`` against ``log eps`` is 1; a jump shows as
a ratio that grows like ``1/eps`` towards small eps (slope near 0).

Usage (the state: any run with both bodies, e.g. the (4, 3) head-on stall
``capswim run --preset paper --set capsule.mesh_level=4 --set squirmer.beta=0
--set capsule.Ca=0.05 --set repulsion.distance=sphere --set run.integrator=adaptive
--set run.t_end=8 --out runs/stall43``)::

    python benchmarks/bench_contact_smooth.py runs/stall43 [--laws nodes,surface,sphere] [--set ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from capswim import checkpoints, io, stepper
from capswim.config import load_config
from capswim.flat import Layout

EPS = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)


def state_of(run_dir: Path, problem) -> stepper.State:
    """The state of the run directory's checkpoint."""
    cp = checkpoints.read_checkpoint(run_dir / io.CHECKPOINT_FILE)
    return dataclasses.replace(problem.initial_state(), **cp.fields)


def capsule_repulsion(problem, state) -> np.ndarray:
    """(N, 3) the repulsion on the capsule nodes at ``state`` under the problem's law."""
    sq = problem.squirmer
    mesh = problem.capsule.reference.with_nodes(state.capsule_nodes)
    nodes = sq.lab_nodes(state.squirmer_center, state.squirmer_rotation)
    return problem.contact.repulsion(nodes, mesh, state.squirmer_center, sq.radius).on_capsule


def displacement_rows(config, state0, law: str) -> list[dict]:
    """The displacement test of one law from ``state0``: one row per eps."""
    cfg = dataclasses.replace(config, repulsion=dataclasses.replace(config.repulsion, distance=law))
    problem = stepper.make_problem(cfg)
    lay = Layout.of(state0)
    r0 = problem.rates(state0)
    y0, v = lay.pack(state0), lay.velocity(r0, None)
    rep0 = capsule_repulsion(problem, state0)
    rows = []
    for eps in EPS:
        moved = lay.state(state0, y0 + eps * v, state0.t, state0.step)
        r = problem.rates(moved)
        d_rep = float(np.abs(capsule_repulsion(problem, moved) - rep0).max())
        d_u = float(np.abs(r.capsule_velocity - r0.capsule_velocity).max())
        d_U = float(np.linalg.norm(r.U - r0.U))
        rows.append({"law": law, "eps": eps, "d_rep": d_rep, "d_u": d_u, "d_U": d_U,
                     "min_gap": r0.min_gap, "repulsion": r0.repulsion_force})
    return rows


def slope(rows: list[dict], key: str) -> float:
    e = np.array([r["eps"] for r in rows])
    d = np.array([max(r[key], 1e-300) for r in rows])
    return float(np.polyfit(np.log(e), np.log(d), 1)[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--laws", default="nodes,surface,sphere")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="change the run's configuration (e.g. numerics.max_subdivision=0)")
    args = ap.parse_args(argv)
    if not (args.run_dir / io.CHECKPOINT_FILE).is_file():
        ap.error(f"{args.run_dir}: not a run directory with a checkpoint ({io.CHECKPOINT_FILE})")
    try:
        config = load_config(args.run_dir / io.CONFIG_FILE, overrides=args.set)
    except ValueError as exc:
        ap.error(str(exc))
    problem = stepper.make_problem(config)
    state0 = state_of(args.run_dir, problem)
    c, s = config.capsule, config.squirmer
    print(f"state: t = {state0.t:.4g}, levels ({c.mesh_level}, {s.mesh_level}), "
          f"beta = {s.beta:g}, Ca = {c.Ca:g}, from {args.run_dir}")
    print("| law | eps | d_rep | d_rep / eps | d_u | d_u / eps | d_U / eps |")
    print("|---|---|---|---|---|---|---|")
    for law in args.laws.split(","):
        rows = displacement_rows(config, state0, law)
        for r in rows:
            print(f"| {law} | {r['eps']:.0e} | {r['d_rep']:.3g} | {r['d_rep'] / r['eps']:.3g} | "
                  f"{r['d_u']:.3g} | {r['d_u'] / r['eps']:.3g} | {r['d_U'] / r['eps']:.3g} |")
        print(f"| {law} | slope | {slope(rows, 'd_rep'):.2f} | | {slope(rows, 'd_u'):.2f} | | "
              f"{slope(rows, 'd_U'):.2f} |  (gap {rows[0]['min_gap']:.3f}, repulsion "
              f"{rows[0]['repulsion']:.3g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

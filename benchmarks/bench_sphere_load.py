"""The cost of the sphere law's consistent load against a right-hand side (docs/model.md section 5).

From a state in contact (the last checkpoint of a run directory with both bodies), the
benchmark times, interleaved and repeated (median of ``--repeat``), on the run's own
configuration with ``repulsion.distance = "sphere"``:

- ``rhs nodal`` and ``rhs consistent``: one right-hand side, ``problem.rates(state)``, with
  each load (their difference is the load's marginal cost);
- ``nodal`` and ``consistent``: one evaluation of the repulsion by each load, on a fresh
  capsule mesh of the state's nodes (so the mesh's areas and edges are computed in the
  call, as in a right-hand side);

and prints the number of faces the consistent load integrates, the total force of each
load and the consistent load's cost as a fraction of the right-hand side. Set
``NUMBA_NUM_THREADS=1`` for a one-core figure.

Usage::

    python benchmarks/bench_sphere_load.py RUN_DIR [--repeat 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from capswim import checkpoints, contact, io, stepper
from capswim.config import ConfigError, load_config


def state_of(run_dir: Path, problem) -> stepper.State:
    """The state of the run directory's checkpoint."""
    cp = checkpoints.read_checkpoint(run_dir / io.CHECKPOINT_FILE)
    return dataclasses.replace(problem.initial_state(), **cp.fields)


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args(argv)
    if not 1 <= args.repeat <= 1000:
        ap.error(f"--repeat must be in 1..1000, got {args.repeat}")
    for name in (io.CONFIG_FILE, io.CHECKPOINT_FILE):
        if not (args.run_dir / name).is_file():
            ap.error(f"{args.run_dir} has no {name}: RUN_DIR must be a run directory with a "
                     f"checkpoint (a state with both bodies in contact)")
    try:
        config = load_config(args.run_dir / io.CONFIG_FILE,
                             overrides=["repulsion.distance=sphere", "repulsion.sphere_load=nodal"])
        problem = stepper.make_problem(config)
        state = state_of(args.run_dir, problem)
    except (ConfigError, checkpoints.CheckpointError, ValueError) as exc:
        ap.error(f"cannot start from {args.run_dir}: {exc}")
    if problem.squirmer is None or problem.capsule is None:
        ap.error(f"{args.run_dir} is not a run with both the capsule and the squirmer")
    sq, law = problem.squirmer, problem.contact
    laws = {name: dataclasses.replace(law, sphere_load=name) for name in contact.SPHERE_LOADS}
    problems = {name: dataclasses.replace(problem, contact=laws[name]) for name in laws}
    nodes = sq.lab_nodes(state.squirmer_center, state.squirmer_rotation)

    def repulsion(name):
        mesh = problem.capsule.reference.with_nodes(state.capsule_nodes.copy())
        return laws[name].repulsion(nodes, mesh, state.squirmer_center, sq.radius)

    for name in laws:                                                    # warm up
        problems[name].rates(state), repulsion(name)
    times = {key: [] for name in laws for key in (name, "rhs " + name)}
    for _ in range(args.repeat):
        for name in contact.SPHERE_LOADS:
            times["rhs " + name].append(timed(lambda: problems[name].rates(state)))
            times[name].append(timed(lambda: repulsion(name)))
    med = {k: float(np.median(v)) for k, v in times.items()}
    mesh = problem.capsule.reference.with_nodes(state.capsule_nodes)
    faces = contact.sphere_load_faces(mesh, state.squirmer_center, sq.radius, law.cutoff)
    print(f"state: t = {state.t:.4g}, capsule level {config.capsule.mesh_level}, from "
          f"{args.run_dir}; {len(faces)} of {mesh.n_faces} faces integrated, "
          f"{len(faces) * len(contact.subdivided_rule(contact.SPHERE_LOAD_SUBDIVISION)[1])} "
          f"points")
    for name in contact.SPHERE_LOADS:
        total = np.linalg.norm(repulsion(name).on_capsule.sum(axis=0))
        print(f"{name:>10}: {1e3 * med[name]:7.2f} ms  ({med[name] / med['rhs nodal']:.1%} of "
              f"a right-hand side), total force {total:.4g} mu U0 a_s; rhs "
              f"{1e3 * med['rhs ' + name]:7.2f} ms")
    extra = med["rhs consistent"] - med["rhs nodal"]
    print(f"the consistent load adds {1e3 * extra:.2f} ms to a right-hand side "
          f"({extra / med['rhs nodal']:.1%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: a head-on stall with each repulsion law and integrator, side by side in one process.

The work of a stall (docs/model.md sections 5 and 7.8, docs/performance.md
"Contact"): from t = 0 each law's run is brought to ``--t-start`` with its own
adaptive steps (not measured), then every (law, integrator) pair steps the
same window of simulated time from that state, with outputs every
``run.output_interval`` as a run would. Printed per pair: right-hand sides
and accepted steps per unit time, the mean step, wall seconds per unit time
and their ratio to the reference pair (the first, ``nodes`` with
``adaptive``: the reference work's law with the default error-controlled
integrator), and the clearance of the squirmer's sphere (``surface_gap``)
and the repulsion at the window's end.

    python benchmarks/bench_stall.py [--levels 4,3] [--beta 0] [--ca 0.05]
        [--t-start 6] [--window 1] [--pairs nodes:adaptive,sphere:adaptive,sphere:rkc]

With ``--from RUN_DIR`` every integrator starts from that run's checkpoint state
instead, with the run's own configuration (its law, levels and precision; only
``run.integrator`` changes, and ``repulsion.distance`` for an entry ``LAW:INTEGRATOR``,
such as ``nodes:adaptive``), and steps ``--window`` from there, all in one process:

    python benchmarks/bench_stall.py --from RUN_DIR [--window 0.5]
        [--integrators adaptive,rkc,nodes:adaptive] [--reference-tolerance 1e-5]

Printed per integrator: right-hand sides per unit time, the mean step, the
rejected steps, wall seconds per unit time and their ratio to ``adaptive`` (the
reference: the first of ``--integrators``), and the largest difference of the
capsule's nodes (over ``a_c``) and of the squirmer's centre (``a_s``) from the
reference's at the window's end; with ``--reference-tolerance``, also from an
adaptive run at that tighter tolerance (run first, not timed against).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from capswim import checkpoints, io, stepper
from capswim.config import load_config
from capswim.integrators import make_integrator


#: The longest window stepped (time units): the reference work's span.
MAX_WINDOW = 150.0


def config_for(levels, beta: float, ca: float, law: str, integrator: str):
    c, s = levels
    return load_config(preset="paper", overrides=[
        f"capsule.mesh_level={c}", f"squirmer.mesh_level={s}", f"squirmer.beta={beta}",
        f"capsule.Ca={ca}", f'repulsion.distance="{law}"', f'run.integrator="{integrator}"'])


def advance(problem, config, state, rates, t1: float) -> dict:
    """Step ``state`` to ``t1`` landing on the output grid; the work and wall time spent."""
    method = make_integrator(config.run)
    carry = method.init(problem, state, rates)
    every = config.run.output_interval
    rhs = steps = rejected = 0
    t0 = time.perf_counter()
    while state.t < t1 - 1e-9:
        target = min((np.floor(state.t / every + 1e-6) + 1) * every, t1)
        state, rates, carry, rec = method.step(problem, state, rates, carry, t_target=target,
                                               t_end=t1)
        rhs, steps, rejected = rhs + rec.rhs, steps + 1, rejected + rec.rejected
    return {"state": state, "rates": rates, "rhs": rhs, "steps": steps, "rejected": rejected,
            "wall": time.perf_counter() - t0}


def with_run(config, **changes):
    """``config`` with ``[run]`` keys changed."""
    return dataclasses.replace(config, run=dataclasses.replace(config.run, **changes))


def from_run(run_dir: Path, window: float, integrators: list[str],
             reference_tolerance: float | None) -> int:
    """``--from``: every integrator from the run's checkpoint state, one process (docstring)."""
    config = load_config(run_dir / io.CONFIG_FILE)
    cp = checkpoints.read_checkpoint(run_dir / io.CHECKPOINT_FILE)
    problems = {}

    def setup(law: str | None):
        """The run's problem with ``law`` (None: its own), the checkpoint state and its rates."""
        if law not in problems:
            cfg = config if law is None else with_law(config, law)
            problem = stepper.make_problem(cfg)
            s0 = dataclasses.replace(problem.initial_state(), **cp.fields)
            t0 = time.perf_counter()
            r0 = problem.rates(s0)
            problems[law] = (cfg, problem, s0, r0, time.perf_counter() - t0)
        return problems[law]

    config, problem, s0, r0, one = setup(None)
    t1 = s0.t + window
    a_c, a_s = config.capsule.radius, config.squirmer.radius
    print(f"# {run_dir}: levels ({config.capsule.mesh_level}, {config.squirmer.mesh_level}), "
          f"law {config.repulsion.distance}, precision {config.numerics.precision}, "
          f"tolerance {config.run.tolerance:g}, window t = {s0.t:.4g} to {t1:.4g}; "
          f"one right-hand side {one:.2f} s", flush=True)
    ref = None
    if reference_tolerance is not None:
        ref = advance(problem, with_run(config, integrator="adaptive",
                                        tolerance=reference_tolerance), s0, r0, t1)
        print(f"# reference: adaptive at tolerance {reference_tolerance:g}, {ref['rhs']} "
              f"right-hand sides, {ref['steps']} steps, {ref['rejected']} rejected, "
              f"{ref['wall']:.0f} s", flush=True)
    rows, base = [], None
    for name in integrators:
        law, integrator = split_name(name)
        cfg, prob, start, rates, _ = setup(law)
        out = advance(prob, with_run(cfg, integrator=integrator), start, rates, t1)
        base = out if base is None else base
        rows.append((name, out))
        print(f"# {name}: {out['rhs']} right-hand sides, {out['steps']} steps, "
              f"{out['rejected']} rejected, {out['wall']:.0f} s", flush=True)

    def apart(a, b):
        return (np.abs(a["state"].capsule_nodes - b["state"].capsule_nodes).max() / a_c,
                np.abs(a["state"].squirmer_center - b["state"].squirmer_center).max() / a_s)

    print("| integrator | rhs per unit t | mean step | rejected | wall s per unit t "
          f"| wall / {integrators[0]} | nodes vs {integrators[0]} / a_c | centre vs "
          f"{integrators[0]} / a_s" + (" | nodes vs tight / a_c | centre vs tight / a_s |"
                                        if ref is not None else " |"))
    print("|---|---|---|---|---|---|---|---|" + ("---|---|" if ref is not None else ""))
    for name, out in rows:
        dn, dc = apart(out, base)
        cells = [name, f"{out['rhs'] / window:.0f}", f"{window / out['steps']:.3g}",
                 f"{out['rejected']}", f"{out['wall'] / window:.1f}",
                 f"{out['wall'] / base['wall']:.3f}", f"{dn:.2e}", f"{dc:.2e}"]
        if ref is not None:
            cells += [f"{v:.2e}" for v in apart(out, ref)]
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


def split_name(name: str) -> tuple[str | None, str]:
    """``"LAW:INTEGRATOR"`` -> ``(LAW, INTEGRATOR)``; ``"INTEGRATOR"`` -> ``(None, INTEGRATOR)``
    (the run's own law)."""
    law, _, integrator = name.rpartition(":")
    return (law or None), integrator


def with_law(config, law: str):
    """``config`` with ``repulsion.distance = law`` (and the nodal load where the law is not
    the sphere's: the load is a choice of the sphere law only)."""
    load = config.repulsion.sphere_load if law == "sphere" else "nodal"
    return dataclasses.replace(config, repulsion=dataclasses.replace(
        config.repulsion, distance=law, sphere_load=load))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="4,3")
    ap.add_argument("--beta", type=float, default=0.0)
    ap.add_argument("--ca", type=float, default=0.05)
    ap.add_argument("--t-start", type=float, default=6.0)
    ap.add_argument("--window", type=float, default=1.0)
    ap.add_argument("--pairs", default="nodes:adaptive,sphere:adaptive,sphere:rkc")
    ap.add_argument("--from", dest="run_dir", type=Path, default=None,
                    help="start every integrator from this run's checkpoint (its configuration)")
    ap.add_argument("--integrators", default="adaptive,rkc",
                    help="with --from: the integrators, the first the reference; LAW:INTEGRATOR "
                         "(e.g. nodes:adaptive) steps the same state with another repulsion law")
    ap.add_argument("--reference-tolerance", type=float, default=None,
                    help="with --from: also an adaptive run at this tighter tolerance")
    args = ap.parse_args(argv)
    if not (np.isfinite(args.window) and 0 < args.window <= MAX_WINDOW):
        ap.error(f"--window must be a number of time units in (0, {MAX_WINDOW:g}] (the reference "
                 f"span), got {args.window!r}")
    if args.reference_tolerance is not None and not 0 < args.reference_tolerance < 1:
        ap.error(f"--reference-tolerance must be in (0, 1), got {args.reference_tolerance!r}")
    if args.run_dir is not None:
        names = args.integrators.split(",")
        if not (args.run_dir / io.CHECKPOINT_FILE).is_file():
            ap.error(f"--from {args.run_dir}: no {io.CHECKPOINT_FILE} there")
        try:
            cp = checkpoints.read_checkpoint(args.run_dir / io.CHECKPOINT_FILE)
            level = load_config(args.run_dir / io.CONFIG_FILE).capsule.mesh_level
        except (checkpoints.CheckpointError, ValueError, OSError) as exc:
            ap.error(f"--from {args.run_dir}: {str(exc).splitlines()[0]}")
        shape, want = np.shape(cp.fields.get("capsule_nodes")), (10 * 4 ** level + 2, 3)
        if shape != want:
            ap.error(f"--from {args.run_dir}: its checkpoint's capsule nodes have shape {shape}, "
                     f"not the {want} of its config.toml's level {level}")
        try:
            for name in names:
                law, integrator = split_name(name)
                load_config(args.run_dir / io.CONFIG_FILE, overrides=[
                    f"run.integrator={integrator}"]
                    + ([f'repulsion.distance="{law}"'] if law is not None else [])
                    + (['repulsion.sphere_load="nodal"'] if law not in (None, "sphere") else []))
        except ValueError as exc:
            ap.error(f"--integrators: {exc}")
        return from_run(args.run_dir, args.window, names, args.reference_tolerance)
    try:
        levels = tuple(int(v) for v in args.levels.split(","))
        pairs = [tuple(p.split(":")) for p in args.pairs.split(",")]
        if len(levels) != 2 or any(len(p) != 2 for p in pairs):
            raise ValueError
        for law, integrator in pairs:       # the configuration checks the names
            config_for(levels, args.beta, args.ca, law, integrator)
    except ValueError as exc:
        ap.error(f"--levels C,S and --pairs LAW:INTEGRATOR,... ({exc or 'malformed'})")
    starts = {}
    for law in dict.fromkeys(law for law, _ in pairs):
        cfg = config_for(levels, args.beta, args.ca, law, "adaptive")
        problem = stepper.make_problem(cfg)
        s0 = problem.initial_state()
        starts[law] = advance(problem, cfg, s0, problem.rates(s0), args.t_start)
        print(f"# {law}: reached t = {args.t_start} with {starts[law]['rhs']} right-hand sides "
              f"in {starts[law]['wall']:.0f} s", flush=True)
    print(f"levels {levels}, beta = {args.beta:g}, Ca = {args.ca:g}, window t = {args.t_start:g} "
          f"to {args.t_start + args.window:g}")
    print("| law | integrator | rhs per unit t | steps per unit t | mean step | wall s per unit t "
          "| wall / reference | clearance | repulsion |")
    print("|---|---|---|---|---|---|---|---|---|")
    ref_wall = None
    for law, integrator in pairs:
        cfg = config_for(levels, args.beta, args.ca, law, integrator)
        problem = stepper.make_problem(cfg)
        start = starts[law]
        s0 = dataclasses.replace(start["state"], step=0)
        out = advance(problem, cfg, s0, start["rates"], args.t_start + args.window)
        w = args.window
        wall = out["wall"] / w
        ref_wall = wall if ref_wall is None else ref_wall
        print(f"| {law} | {integrator} | {out['rhs'] / w:.0f} | {out['steps'] / w:.0f} | "
              f"{w / out['steps']:.3g} | {wall:.1f} | {wall / ref_wall:.3f} | "
              f"{problem.observe(out['state'], out['rates'])['surface_gap']:.3f} | "
              f"{out['rates'].repulsion_force:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

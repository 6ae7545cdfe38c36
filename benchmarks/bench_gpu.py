"""Benchmark: the CUDA backend against the CPU one, as one Markdown table (issue 9).

Measured in one process, CPU references beside every GPU figure:

1. agreement with the CPU backend on the same state (the paper's levels,
   the capsule perturbed so that its membrane is loaded, the squirmer 0.2 a_s
   from it): the three far-field sums (capsule on capsule, capsule on
   squirmer, squirmer on capsule) with the state's real loads, and the whole
   velocity evaluation, float64 (target 1e-12) and mixed;
2. pairs per second of one self-interaction sum at 10 242 nodes (level 5),
   float64 and mixed, the kernel alone (data on the device) and the whole call
   (transfers in and out included), against the CPU kernel;
3. the time per explicit-midpoint step at levels (5, 3), split by part
   (``rates.timing``), for the CPU backend and the CUDA backend in both
   precisions;
4. the wall time of a reference-resolution run (paper preset, fixed
   dt = 5e-4) to t = 12 on the CUDA backend: steps are taken for at most
   ``--run-budget`` seconds (both precisions together) and the rest extrapolated from the measured rate
   (said so in the table), output I/O excluded.

Run: ``python benchmarks/bench_gpu.py [--out gpu.md] [--run-budget 150]``;
``--dry-run`` does every part at tiny sizes (levels (2, 1), one step), which
also runs under the CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``) on a CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

from capswim import quadrature
from capswim.config import config_from_dict
from capswim.kernels import cpu, cuda as kcuda, make_far_field
from capswim.stepper import make_problem

PARTS = ["far_field", "corrections", "membrane", "squirmer_solve", "repulsion", "checks"]
PRECISIONS = ("float64", "mixed")


def paper_config(levels, backend="cpu", precision="float64", t_end=12.0):
    c, s = levels
    return config_from_dict({
        "preset": "paper",
        "capsule": {"mesh_level": c}, "squirmer": {"mesh_level": s, "position": [0.0, 2.8, 0.0]},
        "run": {"t_end": t_end},
        "numerics": {"backend": backend, "precision": precision}})


def with_backend(problem, backend, precision):
    """The same problem with another far-field operator (nothing else rebuilt)."""
    sq = problem.squirmer
    far = make_far_field(backend, precision=precision, device=problem.far_field.device,
                         rigid_nodes=sq.body_mesh.nodes if sq is not None else None)
    return dataclasses.replace(problem, far_field=far)


def cpu_precisions():
    """The precisions the CPU kernel takes (mixed once the CPU has it)."""
    try:
        cpu.stokeslet_sum(np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), precision="mixed")
        return PRECISIONS
    except TypeError:
        return ("float64",)


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def loaded_state(problem, seed=0):
    """The initial state with the capsule nodes moved by 2 % of a mesh edge (a loaded membrane)."""
    state = problem.initial_state()
    h = problem.capsule.reference.mean_edge_length
    x = state.capsule_nodes + 0.02 * h * np.random.default_rng(seed).normal(size=state.capsule_nodes.shape)
    return dataclasses.replace(state, capsule_nodes=x)


def agreement(problem, state):
    """Relative max differences CUDA vs CPU: the three sums and the whole evaluation."""
    r = problem.rates(state)                              # the CPU backend's loads at this state
    mesh = r.capsule_mesh
    sq = problem.squirmer
    c, R = state.squirmer_center, state.squirmer_rotation
    lab = sq.lab_mesh(c, R)
    F_c = r.capsule_load * quadrature.nodal_weights(mesh, "mixed")[:, None]
    F_s = r.squirmer_density * quadrature.nodal_weights(lab, "barycentric")[:, None]
    x, y = mesh.nodes, lab.nodes
    ref = {"capsule on capsule": cpu.stokeslet_sum(x, F_c),
           "capsule on squirmer": cpu.stokeslet_sum(x, F_c, y),
           "squirmer on capsule": cpu.stokeslet_sum(y, F_s, x)}
    rows = {}
    for precision in PRECISIONS:
        p = with_backend(problem, "cuda", precision)
        far = p.far_field
        got = {"capsule on capsule": far(x, F_c),
               "capsule on squirmer": far.onto_rigid(c, R)(x, F_c, y),
               "squirmer on capsule": far.from_rigid(c, R)(y, F_s, x)}
        rows[precision] = {k: _rel(got[k], ref[k]) for k in ref}
        rg = p.rates(state)
        rows[precision]["membrane velocity (whole evaluation)"] = _rel(rg.capsule_velocity,
                                                                     r.capsule_velocity)
        rows[precision]["squirmer U (whole evaluation)"] = _rel(rg.U, r.U)
    return rows


def _best(fn, repeats):
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def pair_rates(level, repeats):
    """Pairs per second of one self sum at ``icosphere(level)``: CPU and CUDA."""
    from capswim import icosphere

    cuda = kcuda._cuda()
    mesh = icosphere(level, 4.0)
    n = len(mesh.nodes)
    F = np.random.default_rng(1).normal(size=mesh.nodes.shape)
    out = {"nodes": n}
    for precision in cpu_precisions():
        kw = {} if precision == "float64" else {"precision": precision}
        out[f"cpu {precision}"] = n * n / _best(lambda: cpu.stokeslet_sum(mesh.nodes, F, **kw),
                                               max(1, repeats // 5))
    d_x = kcuda._soa(cuda, mesh.nodes)
    d_f = kcuda._soa(cuda, F)
    centre = mesh.nodes.mean(axis=0)
    for precision in PRECISIONS:
        def kernel_only():
            kcuda._launch(precision, d_x, d_f, kcuda._IDENTITY_POSE, d_x, kcuda._IDENTITY_POSE,
                          centre, n)
            cuda.synchronize()

        def whole_call():
            kcuda.stokeslet_sum(mesh.nodes, F, precision=precision)

        out[f"cuda {precision} (kernel, data on device)"] = n * n / _best(kernel_only, repeats)
        out[f"cuda {precision} (whole call)"] = n * n / _best(whole_call, repeats)
    return out


def step_times(problem, steps):
    """Seconds per step, total and by part, of ``steps`` steps after one warm-up step."""
    state = loaded_state(problem)
    r = problem.rates(state)
    state, r = problem.step(state, r)
    parts: dict[str, float] = {}
    t0 = time.perf_counter()
    for _ in range(steps):
        state, r = problem.step(state, r)
        for k, v in r.timing.items():
            parts[k] = parts.get(k, 0.0) + v
    wall = (time.perf_counter() - t0) / steps
    return wall, {k: v / steps for k, v in parts.items()}


def reference_run(problem, budget, t_end):
    """Steps from t = 0 for at most ``budget`` s: (steps done, wall, steps to t_end, finished)."""
    total = int(round(t_end / problem.dt))
    state = problem.initial_state()
    r = problem.rates(state)
    state, r = problem.step(state, r)                     # warm-up, not counted
    done = 1
    t0 = time.perf_counter()
    while done < total and time.perf_counter() - t0 < budget:
        state, r = problem.step(state, r)
        done += 1
    wall = time.perf_counter() - t0
    return done - 1, wall, total, done >= total


def _fmt_rate(v):
    return f"{v:.3g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="Markdown file to write (default: stdout only)")
    ap.add_argument("--levels", type=int, nargs=2, default=(5, 3), metavar=("CAPSULE", "SQUIRMER"))
    ap.add_argument("--pairs-level", type=int, default=5, help="icosphere level of the pair-rate sum")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--t-end", type=float, default=12.0)
    ap.add_argument("--run-budget", type=float, default=120.0,
                    help="seconds of the reference run, shared by the two precisions")
    ap.add_argument("--dry-run", action="store_true",
                    help="tiny sizes, one step, a few seconds of run (also under the simulator)")
    args = ap.parse_args(argv)
    if args.dry_run:
        args.levels, args.pairs_level, args.steps, args.repeats = (2, 1), 2, 1, 1
        args.run_budget = min(args.run_budget, 2.0)
    reason = kcuda.unavailable_reason(0)
    if reason is not None:
        print(f"bench_gpu: the CUDA backend cannot run: {reason}", file=sys.stderr)
        return 2
    cuda = kcuda._cuda()
    dev = cuda.get_current_device()
    name = getattr(dev, "name", b"?")
    name = name.decode() if isinstance(name, bytes) else str(name)
    simulated = bool(numba.core.config.ENABLE_CUDASIM)
    lines = [f"# CUDA backend benchmark{' (dry run)' if args.dry_run else ''}", "",
             f"- device: {name}{' (Numba CUDA simulator: timings mean nothing)' if simulated else ''}",
             f"- host: {platform.processor() or platform.machine()}, Numba CPU threads "
             f"{numba.get_num_threads()}; numba {numba.__version__}",
             f"- date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC", ""]

    def emit(*more):
        lines.extend(more)
        print("\n".join(more), flush=True)

    print("\n".join(lines), flush=True)
    levels = tuple(args.levels)
    t0 = time.perf_counter()
    base = make_problem(paper_config(levels, t_end=args.t_end))
    emit(f"Problem at levels {levels} built in {time.perf_counter() - t0:.1f} s "
         f"({len(base.capsule.reference.nodes)} capsule nodes, "
         f"{len(base.squirmer.body_mesh.nodes)} squirmer nodes).", "")

    # 1. agreement
    rows = agreement(base, loaded_state(base))
    emit("## Agreement with the CPU backend on the same state (max |diff| / max |CPU|)", "",
         "| quantity | float64 | mixed |", "|---|---|---|")
    for k in rows["float64"]:
        emit(f"| {k} | {rows['float64'][k]:.2e} | {rows['mixed'][k]:.2e} |")
    ok = max(rows["float64"].values()) < 1e-12
    emit("", f"float64 within 1e-12 of the CPU: {'yes' if ok else 'NO'}", "")

    # 2. pairs per second
    rates = pair_rates(args.pairs_level, args.repeats)
    n = rates.pop("nodes")
    ref = rates["cpu float64"]
    emit(f"## Pairs per second, one self sum of {n} nodes ({n * n:.3g} pairs)", "",
         "| kernel | pairs/s | vs CPU float64 |", "|---|---|---|")
    for k, v in rates.items():
        emit(f"| {k} | {_fmt_rate(v)} | {v / ref:.3g} |")
    emit("")

    # 3. time per step by part
    results = {}
    for label, backend, precision in [("cpu float64", "cpu", "float64"),
                                      ("cuda float64", "cuda", "float64"),
                                      ("cuda mixed", "cuda", "mixed")]:
        results[label] = step_times(with_backend(base, backend, precision), args.steps)
    emit(f"## Time per step at levels {levels} (ms, mean of {args.steps} steps)", "",
         "| part | " + " | ".join(results) + " |", "|---" * (len(results) + 1) + "|")
    parts = PARTS + sorted({k for _, p in results.values() for k in p} - set(PARTS))
    for part in parts:
        emit(f"| {part} | " + " | ".join(f"{1e3 * p.get(part, 0.0):.3g}"
                                         for _, p in results.values()) + " |")
    emit("| **whole step** | " + " | ".join(f"**{1e3 * w:.3g}**" for w, _ in results.values())
         + " |", "")
    cpu_wall = results["cpu float64"][0]
    emit("Whole step vs the CPU backend: " + ", ".join(
        f"{k} {cpu_wall / w:.3g}x" for k, (w, _) in results.items() if k != "cpu float64"), "")

    # 4. reference run to t_end
    emit(f"## Reference-resolution run to t = {args.t_end:g} (paper preset, dt = {base.dt:g})", "",
         "| backend | steps timed | wall of those (s) | ms/step | wall to t_end (s) |",
         "|---|---|---|---|---|")
    for precision in PRECISIONS:
        problem = with_backend(base, "cuda", precision)
        done, wall, total, finished = reference_run(problem, args.run_budget / len(PRECISIONS),
                                                    args.t_end)
        per = wall / max(done, 1)
        whole = wall if finished else per * total
        emit(f"| cuda {precision} | {done} of {total} | {wall:.1f} | {1e3 * per:.3g} | "
             f"{whole:.0f}{'' if finished else ' (extrapolated)'} |")
    emit("", "Output I/O (rows, snapshots, checkpoints) is not included; the run starts from "
         "the undeformed capsule with the squirmer 0.2 a_s from the membrane.")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

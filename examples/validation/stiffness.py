"""What holds the step in contact: the stiffness of the rates at a run's last checkpoint.

    python examples/validation/stiffness.py RUN_DIR OUT.csv [NODES] [--initial]

RUN_DIR: any run with both bodies (its config.toml and checkpoint.npz), e.g. the (4, 3)
neutral stall of campaign sphere_stall or the (5, 3) puller's of sphere_53. The rates are
evaluated in float64 (whatever the run's precision, so that the differences are not the
mixed sums' rounding) and differentiated by central differences (step 1e-5 a_s):

- ``squirmer``: the 3 x 3 Jacobian of the squirmer's velocity U with respect to its centre
  x_g, the rest of the state fixed: the contact's push on a rigid body;
- ``node``: for each of the NODES (default 4) capsule nodes closest to the squirmer's
  sphere, the 3 x 3 Jacobian of its velocity with respect to its own position;
- ``whole``: the largest eigenvalue magnitude of the Jacobian of the whole right-hand side
  (capsule nodes and x_g), by 30 power iterations (the estimate RKC makes; column
  ``change``: the relative change of the last iteration);
- with ``--initial``, ``whole`` again at the run's initial state (the bodies apart: the
  membrane's own stiffness, no contact).

One row per block: the eigenvalue of largest magnitude (real and imaginary parts, in
U0 / a_s), and the largest stable step of Bogacki-Shampine 3(2) (the adaptive default) on
it, 2.51 / |lambda| on the negative real axis, beside the run's mean accepted step over its
last 2 time units. docs/performance.md ("Contact: what holds the step").
"""

from __future__ import annotations

import csv
import dataclasses
import sys
from pathlib import Path

import numpy as np

from capswim import io, stepper
from capswim.config import load_config
from radius import state_of, write_rows   # this folder's: the same checkpoint, the same CSV

EPS = 1e-5
#: The real-axis stability limit of Bogacki-Shampine 3(2): |h lambda| <= 2.51.
BS3_LIMIT = 2.51
POWER_ITERATIONS = 30


def moved(state: stepper.State, node: int | None, delta: np.ndarray) -> stepper.State:
    """``state`` with the capsule node ``node`` (or the squirmer's centre: None) moved by
    ``delta (3,)``."""
    if node is None:
        return dataclasses.replace(state, squirmer_center=state.squirmer_center + delta)
    x = state.capsule_nodes.copy()
    x[node] += delta
    return dataclasses.replace(state, capsule_nodes=x)


def block(problem, state, node: int | None) -> np.ndarray:
    """The 3 x 3 Jacobian of the moved point's velocity with respect to its position."""
    def velocity(s):
        r = problem.rates(s)
        return r.U if node is None else r.capsule_velocity[node]
    cols = [(velocity(moved(state, node, EPS * e)) - velocity(moved(state, node, -EPS * e)))
            / (2 * EPS) for e in np.eye(3)]
    return np.stack(cols, axis=1)


def whole(problem, state, seed: int = 1) -> tuple[complex, float]:
    """The largest eigenvalue magnitude of the whole right-hand side's Jacobian (capsule
    nodes and squirmer centre), by power iteration on central differences, and the
    relative change of the estimate in the last iteration."""
    def flat(r):
        return np.concatenate([r.capsule_velocity.ravel(), r.U])

    def shifted(v):
        n = state.capsule_nodes.size
        return dataclasses.replace(state, capsule_nodes=state.capsule_nodes + v[:n].reshape(-1, 3),
                                   squirmer_center=state.squirmer_center + v[n:])
    v = np.random.default_rng(seed).normal(size=state.capsule_nodes.size + 3)
    lam = prev = 0.0
    for _ in range(POWER_ITERATIONS):
        v /= np.linalg.norm(v)
        jv = (flat(problem.rates(shifted(EPS * v))) - flat(problem.rates(shifted(-EPS * v)))) \
            / (2 * EPS)
        prev, lam = lam, float(np.dot(v, jv))
        v = jv
    return complex(lam, 0.0), abs(lam - prev) / abs(lam)


def mean_step(run_dir: Path, span: float = 2.0) -> float:
    """The run's mean accepted step over its last ``span`` time units (nan without rows)."""
    path = run_dir / io.TIMESERIES_FILE
    if not path.is_file():
        return float("nan")
    with path.open(newline="") as fh:
        rows = [r for r in csv.DictReader(fh)]
    t = np.array([float(r["t"]) for r in rows])
    dt = np.array([float(r["dt"]) for r in rows])
    keep = t >= t[-1] - span
    return float(np.mean(dt[keep])) if keep.any() else float("nan")


def main(argv: list[str]) -> int:
    initial = "--initial" in argv
    argv = [a for a in argv if a != "--initial"]
    if len(argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    run_dir, out = Path(argv[0]), Path(argv[1])
    count = int(argv[2]) if len(argv) == 3 else 4          # ValueError: not an integer
    if not 1 <= count <= 100:
        raise ValueError(f"NODES must be in 1..100, got {count}")
    config = load_config(run_dir / io.CONFIG_FILE)
    config = dataclasses.replace(config, numerics=dataclasses.replace(config.numerics,
                                                                      precision="float64"))
    problem = stepper.make_problem(config)
    state = state_of(run_dir, problem)
    if state.capsule_nodes is None or state.squirmer_center is None:
        raise ValueError(f"{run_dir} is not a run with both bodies")
    radius = config.squirmer.radius
    gap = np.linalg.norm(state.capsule_nodes - state.squirmer_center, axis=1) - radius
    nodes = np.argsort(gap)[:count]
    step = mean_step(run_dir)
    label = f"({config.capsule.mesh_level}, {config.squirmer.mesh_level})"
    rows = []

    def row(what, node, lam, change=0.0, at=state):
        rows.append({"levels": label, "t": at.t, "block": what,
                     "node": "" if node is None else int(node),
                     "gap": "" if node is None else float(gap[node]),
                     "re": float(lam.real), "im": float(lam.imag), "abs": float(abs(lam)),
                     "change": change, "bs3_step": float(BS3_LIMIT / abs(lam)), "run_step": step})
        print({k: (round(v, 6) if isinstance(v, float) else v) for k, v in rows[-1].items()},
              flush=True)

    ev = np.linalg.eigvals(block(problem, state, None))
    row("squirmer", None, ev[np.argmax(np.abs(ev))])
    for i in nodes:
        ev = np.linalg.eigvals(block(problem, state, int(i)))
        row("node", i, ev[np.argmax(np.abs(ev))])
    row("whole", None, *whole(problem, state))
    if initial:
        start = problem.initial_state()
        row("whole", None, *whole(problem, start), at=start)
    write_rows(out, rows)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except (OSError, ValueError, KeyError) as exc:   # no run there, a torn checkpoint, a bad config
        print(f"stiffness.py: {exc}", file=sys.stderr)
        sys.exit(2)

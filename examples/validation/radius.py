"""The near-singular radius in a pressed contact: the rates at a run's last checkpoint as
``numerics.near_singular_radius`` grows, against every face integrated by subdivision.

    python examples/validation/radius.py RUN_DIR OUT.csv [RADIUS...]

RUN_DIR: any run with both bodies (its config.toml and checkpoint.npz), e.g. the (4, 3)
neutral stall of campaign sphere_stall (integrator=adaptive, t = 12) or the (5, 3) puller's
of sphere_53. Writes one row per radius (in mean edges of the source body): the RMS and
largest capsule-node speed, the squirmer's velocity, and the largest differences from the
reference (radius 1000: every face of the other body by subdivision). The subdivision ratio
is the default's; halving it changes none of these numbers by more than 1e-5
(docs/validation.md section 5).
"""

from __future__ import annotations

import csv
import dataclasses
import io as _io
import sys
import time
from pathlib import Path

import numpy as np

from capswim import checkpoints, io, stepper
from capswim.config import load_config

RADII = (3.0, 4.5, 6.0, 9.0, 15.0)
REFERENCE = 1000.0


def state_of(run_dir: Path, problem) -> stepper.State:
    """The state of the run directory's checkpoint."""
    cp = checkpoints.read_checkpoint(run_dir / io.CHECKPOINT_FILE)
    return dataclasses.replace(problem.initial_state(), **cp.fields)


def write_rows(out: Path, rows: list[dict]) -> None:
    """The rows as CSV at ``out``, written atomically (its folder made)."""
    text = _io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    io.atomic_write_text(out, text.getvalue())


def rates_at(problem, state, radius: float):
    """(capsule velocity (N, 3), squirmer U (3,), wall seconds) at ``radius``."""
    p = dataclasses.replace(problem, settings=dataclasses.replace(problem.settings,
                                                                  near_singular_radius=radius))
    t0 = time.perf_counter()
    r = p.rates(state)
    return r.capsule_velocity, r.U, time.perf_counter() - t0


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    run_dir, out = Path(argv[0]), Path(argv[1])
    radii = tuple(float(a) for a in argv[2:]) or RADII   # ValueError: a radius that is no number
    config = load_config(run_dir / io.CONFIG_FILE)
    problem = stepper.make_problem(config)
    state = state_of(run_dir, problem)
    u_ref, U_ref, _ = rates_at(problem, state, REFERENCE)
    rows = []
    for radius in (*radii, REFERENCE):
        u, U, wall = rates_at(problem, state, radius)
        speed = np.linalg.norm(u, axis=1)
        rows.append({
            "levels": f"({config.capsule.mesh_level}, {config.squirmer.mesh_level})",
            "t": state.t, "radius": radius, "rms_u": float(np.sqrt(np.mean(speed ** 2))),
            "max_u": float(speed.max()), "Ux": float(U[0]), "Uy": float(U[1]),
            "max_du": float(np.linalg.norm(u - u_ref, axis=1).max()),
            "dU": float(np.linalg.norm(U - U_ref)), "wall_s": wall})
        print({k: (round(v, 6) if isinstance(v, float) else v) for k, v in rows[-1].items()},
              flush=True)
    write_rows(out, rows)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except (OSError, ValueError, KeyError) as exc:   # no run there, a torn checkpoint, a bad config
        print(f"radius.py: {exc}", file=sys.stderr)
        sys.exit(2)

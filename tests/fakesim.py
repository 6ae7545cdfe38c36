"""A fake problem that follows the run loop's protocol, to test the run loop.

A test double for ``capswim.stepper.make_problem`` that implements what the
run loop and its integrators ask of a problem (``capswim.run.RunProblem``,
``capswim.steppable.Steppable``) and nothing else, so that every integrator
steps it for real. Its rates: the squirmer translates at ``U = (2 B1 / 3) e``
and turns slowly about z; each capsule node relaxes, at the rate
``STIFFNESS``, onto a breathing sphere ``X_i(t) = X_i(0) (1 + b(t) / R)``,
``b(t) = A sin t + RIPPLE sin(OMEGA t)`` (a fast ripple, ``2e-4 sin(50 t)``,
that makes the error-controlled steps vary and reject), with ``dx_i/dt = X_i'(t) -
STIFFNESS (x_i - X_i(t))`` (so the spectral radius of the rates is
``STIFFNESS``); and every element's strain energy grows linearly in time,
``w_e(t) = G_s * RATE * t * g_e`` with ``g_e`` in [0.5, 1] (1 on the element
nearest +x), so that ``d_max(t) = (RATE t - Y_D/G_s) / (Y_C/G_s)`` clipped
to [0, 1] is known exactly at every accepted step. The states are advanced
by the real integrators, so float rounding accumulates as in a real run and
a resumed run must reproduce it bit for bit.

Environment knobs (read when the simulation is made):
``FAKESIM_RATE`` (default 0.1), ``FAKESIM_FAIL_AT_STEP`` (the checks of a
candidate state of that step raise a NumericalError), ``FAKESIM_KILL_AT_STEP``
(raise :class:`SimulatedKill`, a BaseException the loop does not handle:
the process "dies" there, as under SIGKILL), ``FAKESIM_SLEEP`` (seconds per
step, for the real kill test), ``FAKESIM_BREATHE`` (the amplitude ``A`` of
the capsule's breathing, default 0.01: its radius is about ``R + A sin t``),
``FAKESIM_STIFFNESS`` (default 40, in U0/a_s).
Used as ``run(..., make_problem=fakesim.make_problem)``,
``capswim.cli.main(argv, make_problem=fakesim.make_problem)``, in a sweep's
Dask workers (``run_sweep(..., make_problem=fakesim.make_problem)``: a
module-level function, pickled by reference), and as ``python -m fakesim
run ...`` (the command line on the fake problem, for a subprocess).

Also :func:`assert_same_run`, which holds two run directories to the same
time series, final state, snapshots and summary (the resume tests).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from capswim import checkpoints, io
from capswim.mesh import icosphere

from capswim.stepper import NumericalError, State


class SimulatedKill(BaseException):
    """The process dies here (nothing after this point runs, as under SIGKILL)."""


COLUMNS = ("t", "x", "y", "z", "ex", "ey", "ez", "Ux", "Uy", "Uz", "Ox", "Oy", "Oz",
           "d_max", "w_max", "min_gap", "volume", "area", "D12", "cx", "cy", "cz")

_SPIN = 0.05          # rad per unit time, about z
RIPPLE = 2e-4         # a_s: the fast ripple of the capsule's breathing
OMEGA = 50.0          # its angular frequency, U0/a_s


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclasses.dataclass(frozen=True)
class FakeRates:
    """What the loop and the integrators read of the rates (and the time they belong to)."""

    t: float
    timing: dict
    capsule_velocity: np.ndarray | None = None
    U: np.ndarray | None = None
    Omega: np.ndarray | None = None


class FakeProblem:
    def __init__(self, config, field_protocol=None):
        self.config = config
        self.dt = config.run.dt
        self.rate = float(os.environ.get("FAKESIM_RATE", "0.1"))
        fail = os.environ.get("FAKESIM_FAIL_AT_STEP")
        self.fail_at = int(fail) if fail else None
        kill = os.environ.get("FAKESIM_KILL_AT_STEP")
        self.kill_at = int(kill) if kill else None
        self.sleep = float(os.environ.get("FAKESIM_SLEEP", "0"))
        self.breathe = float(os.environ.get("FAKESIM_BREATHE", "0.01"))
        self.stiffness = float(os.environ.get("FAKESIM_STIFFNESS", "40"))
        c, s = config.capsule, config.squirmer
        self.capsule = icosphere(c.mesh_level, c.radius) if c.enabled else None
        self.squirmer = icosphere(s.mesh_level, s.radius) if s.enabled else None
        self.squirmer_radius = s.radius if s.enabled else 0.0
        if self.capsule is not None:
            cx = self.capsule.face_centroids[:, 0] / c.radius
            self.weight = 0.75 + 0.25 * cx / np.max(cx)

    def initial_state(self) -> State:
        cap, sq = self.capsule is not None, self.squirmer is not None
        e = self.config.initial_orientation()
        rot = None
        if sq:
            b = np.cross(e, [0.0, 0.0, 1.0])
            b = b / np.linalg.norm(b) if np.linalg.norm(b) > 0 else np.array([0.0, 1.0, 0.0])
            rot = np.column_stack([e, b, np.cross(e, b)])
        return State(t=0.0, step=0,
                     capsule_nodes=self.capsule.nodes.copy() if cap else None,
                     w_max=np.zeros(self.capsule.n_faces) if cap else None,
                     squirmer_center=self.config.initial_position() if sq else None,
                     squirmer_rotation=rot)

    def _energy(self, t: float) -> np.ndarray:
        return self.config.capsule.shear_modulus * self.rate * t * self.weight

    def _damage(self, w_max: np.ndarray) -> np.ndarray:
        c = self.config.capsule
        return np.clip((w_max - c.damage_threshold_energy) / c.damage_hardening_energy, 0.0, 1.0)

    def _velocities(self, state: State, timing: dict) -> FakeRates:
        """The rates of the module docstring at ``state``."""
        t, u, U, Omega = state.t, None, None, None
        if state.capsule_nodes is not None:
            X, R, a = self.capsule.nodes, self.config.capsule.radius, self.breathe
            b = a * math.sin(t) + RIPPLE * math.sin(OMEGA * t)
            db = a * math.cos(t) + OMEGA * RIPPLE * math.cos(OMEGA * t)
            u = X * (db / R) - self.stiffness * (state.capsule_nodes - X * (1.0 + b / R))
        if state.squirmer_center is not None:
            U = self.config.squirmer.swimming_speed * state.squirmer_rotation[:, 0]
            Omega = np.array([0.0, 0.0, _SPIN])
        return FakeRates(t=t, timing=timing, capsule_velocity=u, U=U, Omega=Omega)

    def rates(self, state: State) -> FakeRates:
        return self._velocities(state, {"rates": 0.0})

    # -- capswim.steppable.Steppable ---------------------------------------------
    def stage_rates(self, state: State, clock) -> FakeRates:
        with clock.part("step"):
            pass
        return self._velocities(state, clock.totals())

    def checked_rates(self, state: State, dt: float, clock, previous=None) -> FakeRates:
        with clock.part("step"):
            if self.fail_at is not None and state.step >= self.fail_at:
                raise NumericalError(f"fake blow-up at step {state.step}: velocity not finite")
            if self.kill_at is not None and state.step >= self.kill_at:
                raise SimulatedKill(f"killed at step {state.step}")
            if self.sleep:
                time.sleep(self.sleep)
        return self._velocities(state, clock.totals())

    def check_step(self, state: State, rates: FakeRates, dt: float) -> None:
        """The fake's membrane never moves too far in a step."""

    def with_history(self, state: State, w_max, clock) -> State:
        if state.capsule_nodes is None:
            return state
        return dataclasses.replace(state, w_max=np.maximum(w_max, self._energy(state.t)))

    def d_max(self, state: State) -> float:
        if state.w_max is None:
            return math.nan
        return float(np.max(self._damage(state.w_max)))

    def observe(self, state: State, rates: FakeRates) -> dict:
        nan = math.nan
        row = dict.fromkeys(COLUMNS, nan)
        row["t"] = state.t
        if state.squirmer_center is not None:
            e = state.squirmer_rotation[:, 0]
            U = self.config.squirmer.swimming_speed * e
            row.update(zip(("x", "y", "z"), state.squirmer_center))
            row.update(zip(("ex", "ey", "ez"), e))
            row.update(zip(("Ux", "Uy", "Uz"), U))
            row.update(Ox=0.0, Oy=0.0, Oz=_SPIN)
        if state.capsule_nodes is not None:
            mesh = self.capsule.with_nodes(state.capsule_nodes)
            row.update(d_max=self.d_max(state), w_max=float(np.max(state.w_max)),
                       volume=mesh.volume, area=mesh.area, D12=0.0)
            row.update(zip(("cx", "cy", "cz"), mesh.centroid))
            if state.squirmer_center is not None:
                dist = np.linalg.norm(state.capsule_nodes - state.squirmer_center, axis=1)
                row["min_gap"] = float(np.min(dist)) - self.config.squirmer.radius
                row["surface_gap"] = row["min_gap"] - 0.01 * state.t     # below min_gap, falling
        return row

    def snapshot(self, state: State, rates: FakeRates) -> dict:
        out = {}
        if state.capsule_nodes is not None:
            n = len(state.capsule_nodes)
            out["capsule"] = {
                "points": state.capsule_nodes, "cells": self.capsule.faces,
                "cell_data": {"damage": self._damage(state.w_max), "strain_energy": self._energy(state.t),
                              "w_max": state.w_max},
                "point_data": {"velocity": np.full((n, 3), state.t), "load": np.zeros((n, 3))},
            }
        if state.squirmer_center is not None:
            nodes = self.squirmer.nodes @ state.squirmer_rotation.T + state.squirmer_center
            n = len(nodes)
            out["squirmer"] = {
                "points": nodes, "cells": self.squirmer.faces,
                "point_data": {"velocity": np.zeros((n, 3)), "traction": np.ones((n, 3))},
            }
        return out


def make_problem(config, *, field_protocol=None) -> FakeProblem:
    return FakeProblem(config, field_protocol)



def assert_same_run(a: Path, b: Path):
    """Same time series text, same final state bit for bit, same snapshots and indexes."""
    assert (a / "timeseries.csv").read_text() == (b / "timeseries.csv").read_text()
    (fa, ba), (fb, bb) = checkpoints.load_checkpoint(a / "checkpoint.npz"), checkpoints.load_checkpoint(b / "checkpoint.npz")
    assert fa.keys() == fb.keys()
    for k in fa:
        if isinstance(fa[k], np.ndarray):
            np.testing.assert_array_equal(fa[k], fb[k])
        else:
            assert fa[k] == fb[k]
    drop = ("wall_seconds", "sessions")
    assert {k: v for k, v in ba.items() if k not in drop} == {k: v for k, v in bb.items() if k not in drop}
    ra, rb = io.list_snapshots(a), io.list_snapshots(b)
    assert [(r.index, r.time) for r in ra] == [(r.index, r.time) for r in rb]
    for x, y in zip(ra, rb):
        sx, sy = io.read_snapshot(x.path), io.read_snapshot(y.path)
        for body in ("capsule", "squirmer"):
            np.testing.assert_array_equal(sx[body]["points"], sy[body]["points"])
            for name, v in sx[body]["cell_data"].items():
                np.testing.assert_array_equal(v, sy[body]["cell_data"][name])
    for name in ("capsule.xdmf", "squirmer.xdmf"):
        assert (a / name).read_text() == (b / name).read_text()
    sa, sb = json.loads((a / "summary.json").read_text()), json.loads((b / "summary.json").read_text())
    for key in ("status", "state", "d_max", "t_rupture", "t_end", "steps", "min_gap", "volume_drift", "rows"):
        assert sa[key] == sb[key], key


if __name__ == "__main__":     # ``python -m fakesim run ...``: the command line on the fake problem
    import sys

    from capswim.cli import main

    sys.exit(main(sys.argv[1:], make_problem=make_problem))

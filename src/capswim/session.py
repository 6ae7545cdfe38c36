"""One session of a run (its start or a resume): the time loop and its observers.

:class:`Session` steps a problem with its integrator
(:func:`capswim.integrators.make_integrator`) to ``run.t_end`` (or to
rupture) and, as it goes, writes the run directory described in
:mod:`capswim.io`: a time-series row every ``run.output_interval``, a
snapshot every ``run.snapshot_interval``, a checkpoint (and a refreshed
``summary.json``) every ``run.checkpoint_interval``, all in simulated time,
the first of each at t = 0, and a checkpoint also after every
``run.checkpoint_wall_interval`` seconds of wall-clock time (at any step: it
changes no output). The loop exists only for these outputs, the progress bar
and the checkpoints; the physics is the stepper's, the steps the integrator's.
A file :data:`capswim.io.STOP_FILE` in the run directory, looked for once a
second, stops the loop after the step it finds it at with a checkpoint of
that step (the caller writes the summary). A critical search stops the runs
it no longer needs this way, and a user can stop a run before a job's time
limit.

Output times are ``k * interval``; an output is due at the first step whose
time reaches ``k * interval`` (to within ``1e-6 dt``), so with intervals that
are multiples of ``dt`` the rows fall exactly on the grid. The final state
always gets a row and a snapshot (a run stopped by rupture ends between two
output times).

Resume: ``checkpoint.npz`` holds the state bit for bit and the loop's
:class:`Bookkeeping` (next output indices, rows and snapshots written so far,
rupture time, running minimum gap, the integrator's :class:`Tally` and
carried record, ...); a resumed session truncates the time series and drops
the snapshots written after the checkpoint, then continues, so an
interrupted and resumed run produces the same final state and the same time
series as an uninterrupted one. Nothing random is drawn.

The loop drives only the :class:`RunProblem` protocol: ``problem.initial_state()``,
``problem.rates(state)``, ``problem.observe(state, rates)``,
``problem.snapshot(state, rates)``, ``problem.d_max(state)`` and
``rates.timing`` (wall seconds per part, summed into ``summary.json``), and
what the integrator needs of it, :class:`capswim.steppable.Steppable`. Each
accepted step returns the integrator's
:class:`~capswim.steppable.StepRecord`, which the loop sums into its
:class:`Tally` (right-hand sides, rejections, smallest step).

One module: the loop, its observers (rows, snapshots, checkpoints, the stop
request) and the resume all read and replace one :class:`Bookkeeping`, the
record a checkpoint holds; split, each part would import the others.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import platform
import time
from pathlib import Path
from typing import Any, Mapping, Protocol

import numpy as np
from tqdm.auto import tqdm

from . import checkpoints, diagnostics, io, xdmf
from .config import Config
from .integrators import make_integrator
from .membrane import membrane_state
from .notes import drift_warning, node_distance_note
from .resume import config_fingerprint, fingerprint_changes
from .runlog import LOGGER_NAME
from .steppable import Steppable, StepRecord
from .timing import LOG_REDRAW_EVERY, add_timings, stderr_is_terminal

__all__ = ["Session", "RunProblem", "Bookkeeping", "Tally", "check_work", "STOP_LOOK_SECONDS"]

#: How often (wall seconds) the loop looks for a stop request (:data:`capswim.io.STOP_FILE`).
STOP_LOOK_SECONDS = 1.0


class RunProblem(Steppable, Protocol):
    """What the run loop needs of a problem, besides what its integrator needs
    (:class:`~capswim.steppable.Steppable`); :class:`capswim.stepper.Problem` is one."""

    def initial_state(self) -> Any: ...

    def rates(self, state: Any) -> Any: ...

    def observe(self, state: Any, rates: Any) -> Mapping[str, float]: ...

    def snapshot(self, state: Any, rates: Any) -> dict: ...

    def d_max(self, state: Any) -> float: ...



@dataclasses.dataclass(frozen=True)
class Bookkeeping:
    """The loop's record (JSON-serialisable, stored in the checkpoint).

    ``next_*``: index k of the next output of each kind, due at ``k * interval``;
    ``n_rows``, ``n_snapshots``: written so far; ``last_*_t``: time of the last
    row / snapshot; ``t_rupture``: first time ``d_max >= rupture_damage``;
    ``min_gap``, ``min_surface_gap``, ``volume_first``, ``volume_last``: from the rows;
    ``wall_seconds``: wall time of the run up to this record; ``sessions``:
    how many times the run was started or resumed; ``integrator``: the loop's
    :class:`Tally` and the integrator's carried record, as one JSON object
    (stored in the checkpoint under its older name ``work``: a field's
    ``stored_as``, :meth:`stored`, :meth:`from_stored`); ``config_changes``:
    the changes of :data:`RESUMABLE_KEYS` made between sessions ("key: old -> new").
    """

    next_output: int = 0
    next_snapshot: int = 0
    next_checkpoint: int = 0
    n_rows: int = 0
    n_snapshots: int = 0
    last_row_t: float | None = None
    last_snapshot_t: float | None = None
    t_rupture: float | None = None
    min_gap: float | None = None
    min_surface_gap: float | None = None
    volume_first: float | None = None
    volume_last: float | None = None
    wall_seconds: float = 0.0
    sessions: int = 1
    integrator: dict = dataclasses.field(default_factory=dict, metadata={"stored_as": "work"})
    config_changes: tuple = ()

    def stored(self) -> dict[str, Any]:
        """The record as ``checkpoint.npz`` stores it (each field under its stored name)."""
        return {stored_name(f): v for f, v in zip(dataclasses.fields(self),
                                                  dataclasses.astuple(self))}

    @classmethod
    def from_stored(cls, book: Mapping[str, Any]) -> "Bookkeeping":
        """The record of a checkpoint's ``bookkeeping`` (TypeError on a field it does not have)."""
        names = {stored_name(f): f.name for f in dataclasses.fields(cls)}
        return cls(**{names.get(k, k): v for k, v in book.items()})


def stored_name(field: dataclasses.Field) -> str:
    """The name a bookkeeping field has in ``checkpoint.npz``."""
    return field.metadata.get("stored_as", field.name)


@dataclasses.dataclass(frozen=True)
class Tally:
    """The integrator's counts so far, summed from its step records: ``rhs_evaluations``
    (the initial rates included), ``steps_rejected``, the smallest step ``dt_min`` and
    the step ``last_dt`` that reached the current state (None before the first)."""

    rhs_evaluations: int = 1
    steps_rejected: int = 0
    dt_min: float | None = None
    last_dt: float | None = None

    def add(self, rec: StepRecord) -> "Tally":
        return Tally(self.rhs_evaluations + rec.rhs, self.steps_rejected + rec.rejected,
                     rec.dt if self.dt_min is None else min(self.dt_min, rec.dt), rec.dt)

    @classmethod
    def restore(cls, record: Mapping[str, Any]) -> "Tally":
        return cls(**{f.name: record[f.name] for f in dataclasses.fields(cls) if f.name in record})


def _next_index(t: float, interval: float, tol: float) -> int:
    """Index of the first output time ``k * interval`` strictly after ``t``."""
    return int(math.floor((t + tol) / interval)) + 1


def _finite_or_none(v: Any) -> float | None:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None



# ---------------------------------------------------------------------------
# what a session reads off its configuration
# ---------------------------------------------------------------------------

def _columns(row: Mapping[str, float]) -> list[str]:
    """The header of a new time series: the row's columns and ``dt`` in the order of
    :data:`capswim.io.TIMESERIES_COLUMNS`, then any the declaration does not know."""
    known = [c for c in io.TIMESERIES_COLUMNS if c in row or c == "dt"]
    return known + [c for c in row if c not in io.TIMESERIES_COLUMNS]


def _smaller(a: float | None, b: float | None) -> float | None:
    """The smaller of two optional numbers (None where both are None)."""
    return b if a is None or (b is not None and b < a) else a


def check_work(config: Config, *, t_start: float = 0.0) -> None:
    """Refuse absurd work (ConfigError with the estimate); log a warning for large work."""
    from .work import check_work

    note = check_work(config, t_start=t_start)
    if note:
        logging.getLogger(LOGGER_NAME).warning("%s", note)


def _contact_note(config: Config) -> str | None:
    """The warning for node-to-node repulsion on a capsule mesh coarser than the squirmer's
    (:func:`capswim.notes.node_distance_note`), or None."""
    c, s = config.capsule, config.squirmer
    if not (c.enabled and s.enabled):
        return None
    return node_distance_note(config.repulsion.distance, (c.mesh_level, c.radius),
                              (s.mesh_level, s.radius))


def _platform() -> dict[str, Any]:
    import numba

    return {"python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "machine": platform.machine(),
            "system": platform.platform(), "cores": os.cpu_count()}


def _version() -> str:
    from . import __version__

    return __version__



# ---------------------------------------------------------------------------
# the session: one start or resume of a run, with its observers
# ---------------------------------------------------------------------------

class Session:
    """Drives one start or resume of a run: steps, outputs, checkpoints, summary.

    Holds the latest ``state``, its ``rates`` and the bookkeeping so that a
    failure at any point can still write an honest summary; ``timing`` sums
    the rates' timings of this session.
    """

    def __init__(self, out: Path, config: Config, problem: Any, progress: bool,
                 wall_start: float, log: logging.Logger):
        self.log = log
        self.out, self.config, self.problem = out, config, problem
        self.dt = float(getattr(problem, "dt", config.run.dt))
        self.tol = 1e-6 * self.dt
        self.wall_start = wall_start      # perf_counter() when this session began (set-up included)
        self.io_seconds = 0.0
        self.steps_here = 0
        self.show_progress = progress
        self.writer: io.TimeseriesWriter | None = None
        self.state: Any = None
        self.rates: Any = None
        self.timing: dict[str, float] = {}
        self.book = Bookkeeping()
        self.wall_before = 0.0          # wall time of the earlier sessions (resume)
        self.integrator = make_integrator(config.run)
        self.tally, self.carry = Tally(), None
        self.checkpoint_wall = wall_start                 # perf_counter() at the last checkpoint
        self.stop_looked = -math.inf                      # perf_counter() at the last look for STOP

    # -- start -------------------------------------------------------------
    def _set(self, state: Any, rates: Any) -> None:
        self.state, self.rates = state, rates
        self.timing = add_timings(self.timing, getattr(rates, "timing", None) or {})

    def start_fresh(self) -> None:
        self.state = self.problem.initial_state()
        self._set(self.state, self.problem.rates(self.state))
        self.carry = self.integrator.init(self.problem, self.state, self.rates)
        self.book = Bookkeeping(integrator=self._integrator_record())
        row = dict(self.problem.observe(self.state, self.rates))
        self.writer = io.TimeseriesWriter(self.out / io.TIMESERIES_FILE, columns=_columns(row))
        self._write_row(row)
        self._snapshot()
        self._checkpoint()
        self.log.info("started at t = 0 in %s", self.out)
        if note := _contact_note(self.config):
            self.log.warning("%s", note)

    def start_resumed(self) -> None:
        initial = self.problem.initial_state()
        path = self.out / io.CHECKPOINT_FILE
        cp = checkpoints.read_checkpoint(path)
        changes = ([] if cp.fingerprint is None
                   else fingerprint_changes(cp.fingerprint, self.config, self.out))
        self._check_state_fields(initial, cp.fields)
        self.state = dataclasses.replace(initial, **cp.fields)
        self._set(self.state, self.problem.rates(self.state))
        try:
            book = Bookkeeping.from_stored(cp.bookkeeping)
        except TypeError as exc:
            raise checkpoints.CheckpointError(path, f"its bookkeeping is not capswim's ({exc})") from None
        self.book = dataclasses.replace(book, sessions=book.sessions + 1,
                                        config_changes=(*book.config_changes, *changes))
        self.tally = Tally.restore(self.book.integrator)
        self.carry = self.integrator.restore(self.book.integrator)
        if any("interval" in change.split(":")[0] for change in changes):
            self._renumber_outputs()
        if changes:
            self.log.info("resumed with changed %s", "; ".join(changes))
        self.wall_before = self.book.wall_seconds
        check_work(self.config, t_start=float(self.state.t))
        io.truncate_timeseries(self.out / io.TIMESERIES_FILE, self.book.n_rows)
        io.remove_snapshots(self.out, self.book.n_snapshots)
        xdmf.sync_xdmf(self.out, self.book.n_snapshots)
        self.writer = io.TimeseriesWriter(self.out / io.TIMESERIES_FILE)
        self.log.info("resumed at t = %r (step %d) in %s", self.state.t, self.state.step, self.out)
        if note := _contact_note(self.config):
            self.log.warning("%s", note)

    def _renumber_outputs(self) -> None:
        """After a change of an output interval on resume: the next outputs on the new grids."""
        r, t = self.config.run, float(self.state.t)
        self.book = dataclasses.replace(
            self.book, next_output=_next_index(t, r.output_interval, self.tol),
            next_snapshot=_next_index(t, r.snapshot_interval, self.tol),
            next_checkpoint=_next_index(t, r.checkpoint_interval, self.tol))

    def _check_state_fields(self, initial: Any, fields: Mapping[str, Any]) -> None:
        names = {f.name for f in dataclasses.fields(initial)}
        if set(fields) != names:
            raise io.RunDirectoryError(f"cannot resume {str(self.out)!r}: its checkpoint holds "
                                       f"{sorted(fields)}, the simulation needs {sorted(names)}")
        for name in names:
            a, b = getattr(initial, name), fields[name]
            if isinstance(a, np.ndarray) and (not isinstance(b, np.ndarray) or a.shape != b.shape):
                raise io.RunDirectoryError(
                    f"cannot resume {str(self.out)!r}: checkpoint field {name} has shape "
                    f"{getattr(b, 'shape', None)}, the simulation has {a.shape}")

    # -- the loop ------------------------------------------------------------
    def _done(self) -> bool:
        r = self.config.run
        stopped = ((self.book.t_rupture is not None and r.stop_on_rupture)
                   or (r.stop_on_damage and self.problem.d_max(self.state) > 0.0))
        return stopped or self.state.t >= r.t_end - self.tol

    def advance(self) -> bool:
        """Step until ``t_end`` or rupture, with the outputs that fall due, and write the
        final outputs: True. False when a stop was requested first (:meth:`stop_requested`):
        then the state reached is checkpointed, and nothing else is written."""
        rupture = self.config.capsule.rupture_damage
        self.loop_start = time.perf_counter()
        with self._progress() as bar:
            while not self._done():
                self._step()
                self.steps_here += 1
                d_max = float(self.problem.d_max(self.state))
                if self.book.t_rupture is None and d_max >= rupture:
                    self.book = dataclasses.replace(self.book, t_rupture=float(self.state.t))
                    self.log.info("rupture: d_max = %.4g >= %g at t = %r", d_max, rupture, self.state.t)
                self._outputs_due()
                self._tick(bar, d_max)
                if not self._done() and self.stop_requested():
                    self._checkpoint()      # at any step, as the wall-clock checkpoints are
                    return False
        self.final_outputs()
        return True

    def stop_requested(self) -> bool:
        """Whether the run directory holds the file :data:`capswim.io.STOP_FILE` (a folder of
        that name is no request); looked for at most every ``STOP_LOOK_SECONDS`` of wall
        time (a file system call, never per step)."""
        now = time.perf_counter()
        if now - self.stop_looked < STOP_LOOK_SECONDS:
            return False
        self.stop_looked = now
        return (self.out / io.STOP_FILE).is_file()

    def _step(self) -> None:
        b, r = self.book, self.config.run
        t_target = min(b.next_output * r.output_interval, b.next_snapshot * r.snapshot_interval,
                       b.next_checkpoint * r.checkpoint_interval, r.t_end)
        state, rates, self.carry, rec = self.integrator.step(
            self.problem, self.state, self.rates, self.carry, t_target=t_target, t_end=r.t_end)
        self.tally = self.tally.add(rec)
        self._set(state, rates)
        self.book = dataclasses.replace(self.book, integrator=self._integrator_record())

    def _integrator_record(self) -> dict:
        """The bookkeeping's ``integrator``: the tally and the integrator's record, one JSON object."""
        return {**dataclasses.asdict(self.tally), **dataclasses.asdict(self.carry)}

    def _step_size(self) -> float:
        """The ``dt`` column: the step that reached the state (at t = 0, the first step)."""
        return self.tally.last_dt if self.tally.last_dt is not None else self.integrator.dt_first

    def _due(self, index: int, interval: float) -> bool:
        return self.state.t >= index * interval - self.tol

    def _outputs_due(self) -> None:
        r = self.config.run
        if self._due(self.book.next_output, r.output_interval):
            self._write_row(dict(self.problem.observe(self.state, self.rates)))
        if self._due(self.book.next_snapshot, r.snapshot_interval):
            self._snapshot()
        if self._due(self.book.next_checkpoint, r.checkpoint_interval) or \
                time.perf_counter() - self.checkpoint_wall >= r.checkpoint_wall_interval:
            self._checkpoint()              # on its grid, or after that much wall-clock time

    def final_outputs(self) -> None:
        """A row and a snapshot of the last state (unless already written), and a checkpoint."""
        if self.book.last_row_t != self.state.t:
            self._write_row(dict(self.problem.observe(self.state, self.rates)))
        if self.book.last_snapshot_t != self.state.t:
            self._snapshot()
        self._checkpoint()

    # -- observers -----------------------------------------------------------
    def _write_row(self, row: dict[str, float]) -> None:
        t0 = time.perf_counter()
        self.writer.write_row({**row, "dt": self._step_size()})
        b, t = self.book, float(self.state.t)
        gap = _finite_or_none(row.get("min_gap"))
        clearance = _finite_or_none(row.get("surface_gap"))
        vol = _finite_or_none(row.get("volume"))
        change = diagnostics.drift_passed(b.volume_first, b.volume_last, vol)
        if change is not None:
            self.log.warning(drift_warning(change, t))
        self.book = dataclasses.replace(
            b, n_rows=b.n_rows + 1, last_row_t=t,
            next_output=max(b.next_output, _next_index(t, self.config.run.output_interval, self.tol)),
            min_gap=_smaller(b.min_gap, gap),
            min_surface_gap=_smaller(b.min_surface_gap, clearance),
            volume_first=vol if b.n_rows == 0 else b.volume_first,
            volume_last=vol)
        self.io_seconds += time.perf_counter() - t0

    def _snapshot(self) -> None:
        t0 = time.perf_counter()
        b, t = self.book, float(self.state.t)
        snap = self.problem.snapshot(self.state, self.rates)
        io.write_snapshot(self.out, b.n_snapshots, time=t, step=int(self.state.step), snapshot=snap)
        xdmf.append_xdmf(self.out, b.n_snapshots)
        self.book = dataclasses.replace(
            b, n_snapshots=b.n_snapshots + 1, last_snapshot_t=t,
            next_snapshot=max(b.next_snapshot,
                              _next_index(t, self.config.run.snapshot_interval, self.tol)))
        self.io_seconds += time.perf_counter() - t0

    def _checkpoint(self) -> None:
        t0 = time.perf_counter()
        b = self.book
        self.book = dataclasses.replace(
            b, wall_seconds=self.wall_seconds(),
            next_checkpoint=max(b.next_checkpoint,
                                _next_index(float(self.state.t), self.config.run.checkpoint_interval,
                                            self.tol)))
        self.writer.sync()
        self.checkpoint_wall = time.perf_counter()
        checkpoints.save_checkpoint(self.out / io.CHECKPOINT_FILE, self.state, self.book.stored(),
                           fingerprint=config_fingerprint(self.config))
        self.write_summary("running")
        self.io_seconds += time.perf_counter() - t0

    def wall_seconds(self) -> float:
        """Wall time of the whole run: earlier sessions plus this one so far."""
        return self.wall_before + (time.perf_counter() - self.wall_start)

    def summary(self, status: str, reason: str | None = None) -> dict[str, Any]:
        """``summary.json``'s content for the current state (docs/model.md section 7 states)."""
        b, c = self.book, self.config
        d_max = _finite_or_none(self.problem.d_max(self.state)) if self.state is not None else None
        drift = None
        if b.volume_first and b.volume_last is not None:
            drift = (b.volume_last - b.volume_first) / b.volume_first
        timing = dict(self.timing)
        timing["output_io"] = self.io_seconds
        return {
            "status": status, "failure_reason": reason,
            "state": membrane_state(d_max if d_max is not None else 0.0,
                                    rupture_damage=c.capsule.rupture_damage),
            "d_max": d_max, "t_rupture": b.t_rupture,
            "t_end": float(self.state.t) if self.state is not None else None,
            "t_end_requested": c.run.t_end,
            "steps": int(self.state.step) if self.state is not None else 0,
            "wall_seconds": self.wall_seconds(), "sessions": b.sessions,
            "min_gap": b.min_gap, "min_surface_gap": b.min_surface_gap,
            "volume_drift": drift, "rows": b.n_rows,
            "snapshots": b.n_snapshots, "preset": c.preset,
            **self._integrator_summary(),
            "timing": timing,
            "config_changes": list(b.config_changes),
            "capswim_version": _version(), "platform": _platform(),
        }

    def _integrator_summary(self) -> dict[str, Any]:
        """``summary.json``'s integrator fields: ``integrator``, ``rhs_evaluations``,
        ``steps_rejected``, ``dt_min``, ``dt_mean`` (simulated time per accepted step)."""
        steps = int(self.state.step) if self.state is not None else 0
        t = self.tally
        return {"integrator": self.integrator.name, "rhs_evaluations": t.rhs_evaluations,
                "steps_rejected": t.steps_rejected, "dt_min": t.dt_min,
                "dt_mean": float(self.state.t) / steps if steps else None}

    def write_summary(self, status: str, reason: str | None = None) -> dict[str, Any]:
        summary = self.summary(status, reason)
        io.write_json(self.out / io.SUMMARY_FILE, summary)
        return io.json_safe(summary)

    # -- progress --------------------------------------------------------------
    @contextlib.contextmanager
    def _progress(self):
        t_end = self.config.run.t_end
        # on a terminal the bar redraws often; into a log file (a batch job) every 30 s
        interactive = stderr_is_terminal()
        bar = tqdm(total=t_end, initial=min(float(self.state.t), t_end), unit="t",
                   disable=not self.show_progress, dynamic_ncols=True, leave=True,
                   mininterval=0.5 if interactive else LOG_REDRAW_EVERY,
                   bar_format="{l_bar}{bar}| t={n:.3f}/{total:.3f} [{elapsed}<{remaining}{postfix}]")
        self._bar_t = float(self.state.t)
        try:
            yield bar
        finally:
            bar.close()

    def _tick(self, bar, d_max: float) -> None:
        if bar.disable:
            return
        t = min(float(self.state.t), self.config.run.t_end)
        elapsed = time.perf_counter() - self.loop_start
        bar.set_postfix(steps_per_s=f"{self.steps_here / max(elapsed, 1e-9):.1f}",
                        d_max=f"{d_max:.3g}", refresh=False)
        bar.update(t - self._bar_t)
        self._bar_t = t

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

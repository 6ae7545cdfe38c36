"""One simulation run: its directory, its problem, its sessions.

:func:`run` checks the configuration and the work it asks for, creates the
run directory (or, with ``resume=True``, reopens one), builds the problem
(``capswim.stepper.make_problem``, or the ``make_problem=`` argument) and
drives one :class:`capswim.session.Session` (the time loop and its
observers: rows, snapshots, checkpoints, the summary) to ``run.t_end`` or
to rupture. It turns what ends a run into what a user sees: a numerical
failure into :class:`RunFailed` with ``summary.json`` saying why (the files
written so far are kept), an interrupt into an ``"interrupted"`` summary
that ``--resume`` continues, and a finished run into its figures (a
plotting failure is a warning, never a failed run).

Logging: each run has its own logger (:func:`capswim.runlog.run_logger`), which writes
INFO and above to ``run.log`` in the run directory and passes its records on
to the ``capswim.run`` logger's handlers (the command line shows warnings on
stderr that way); no logger is registered and no handler of another logger
changes, so runs in several threads of one process keep their logs apart.
Python warnings raised during the run are recorded in the run's own scope
(``warnings.catch_warnings``) and written to ``run.log``
(:func:`capswim.runlog.warnings_to`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from . import io, locks, stepper
from .config import Config, check_backend, config_from_dict, config_to_toml, load_config
from .resume import RESUMABLE_KEYS, config_fingerprint, resume_config
from .runlog import run_logger, warnings_to
from .session import Bookkeeping, Session, check_work

__all__ = ["run", "RunResult", "RunFailed", "RESUMABLE_KEYS", "config_fingerprint"]


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What :func:`run` returns: the run directory, ``summary.json`` as a dict, the time series."""

    out_dir: Path
    summary: dict
    timeseries: dict


class RunFailed(RuntimeError):
    """The run stopped on a numerical failure; the run directory keeps everything written so far.

    ``reason`` is the one-line reason (also in ``summary.json``).
    """

    def __init__(self, reason: str, out_dir: Path, summary: dict):
        super().__init__(reason)
        self.reason, self.out_dir, self.summary = reason, out_dir, summary


# ---------------------------------------------------------------------------
# set-up: config, directory, problem
# ---------------------------------------------------------------------------

def _as_config(config: Any) -> Config:
    if isinstance(config, Config):
        return config
    if isinstance(config, Mapping):
        return config_from_dict(config)
    if isinstance(config, (str, os.PathLike)):
        return load_config(config)
    raise ValueError(f"config: expected a Config, a dict or a path to a TOML file, "
                     f"got {type(config).__name__}")


def _default_out_dir() -> Path:
    base = Path("capswim-runs") / time.strftime("%Y%m%d-%H%M%S")
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def _make_problem(config: Config, field_protocol: Callable | None,
                  make_problem: Callable | None):
    factory = make_problem if make_problem is not None else stepper.make_problem
    return factory(config, field_protocol=field_protocol)



def _one_line(exc: BaseException) -> str:
    text = str(getattr(exc, "reason", None) or exc).strip()
    line = text.splitlines()[0] if text else ""
    return line or type(exc).__name__


def _plots(out: Path, log: logging.Logger) -> None:
    """Make the run's figures; a failure is a warning in the log, never a failed run."""
    try:
        from .plots import plot_run

        paths = plot_run(out)
        log.info("plots: %s", ", ".join(p.name for p in paths))
    except Exception as exc:  # plotting must never lose a run
        log.warning("plotting failed (the run itself is fine): %s: %s", type(exc).__name__, exc)


# ---------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------

def run(config: Config | Mapping | str | os.PathLike | None, out_dir: str | os.PathLike | None = None,
        *, resume: bool = False, progress: bool = True,
        field_protocol: Callable[[float], np.ndarray] | None = None,
        make_problem: Callable[..., Any] | None = None) -> RunResult:
    """Run one simulation and write its run directory.

    Parameters
    ----------
    config : a :class:`~capswim.config.Config`, a dict (as from TOML) or a
        path to a TOML file; with ``resume=True`` it may be None (the
        directory's ``config.toml`` is used) and otherwise must equal it.
    out_dir : the run directory; default ``capswim-runs/<timestamp>``. A
        new run refuses an existing non-empty directory.
    resume : continue the run in ``out_dir`` from its ``checkpoint.npz``
        (rows and snapshots after the checkpoint are dropped first). A run
        killed before its first checkpoint starts again from t = 0.
    progress : show a tqdm bar over simulated time (steps/s, d_max, ETA).
    field_protocol : callable ``t -> (3,)`` magnetic field direction,
        passed to the stepper instead of the config's (not stored: give the
        same one on resume).
    make_problem : callable ``(config, *, field_protocol) -> Problem``, the
        factory of the problem the loop drives (the Problem protocol, module
        docstring); default :func:`capswim.stepper.make_problem`.

    Returns a :class:`RunResult`; a run that finds a file ``STOP`` in ``out_dir``
    (:data:`capswim.io.STOP_FILE`, looked for once a second) checkpoints the
    step it has reached, removes the file and returns with ``summary.json``'s
    ``status = "stopped"`` (``resume=True`` continues it, as if it had not
    stopped). Raises :class:`RunFailed` on a numerical
    failure (``summary.json`` then has ``status = "failed"`` and the
    reason), :class:`~capswim.io.RunDirectoryError` or
    :class:`~capswim.config.ConfigError` (both ``ValueError``) on bad input.
    """
    wall_start = time.perf_counter()
    lock = contextlib.ExitStack()        # one writer per run directory (capswim.locks)
    if resume:
        if out_dir is None:
            raise ValueError("out_dir: required with resume=True (the run directory to continue)")
        out = Path(out_dir)
        with locks.taken(lock, out, "run directory", missing_ok=True):
            cfg = resume_config(None if config is None else _as_config(config), out,
                                bookkeeping=Bookkeeping)
    else:
        if config is None:
            raise ValueError("config: required unless resume=True")
        cfg = _as_config(config)
        check_backend(cfg.numerics.backend, cfg.numerics.device)    # before the directory exists
        check_work(cfg)
        out = io.create_run_directory(out_dir if out_dir is not None else _default_out_dir())
        with locks.taken(lock, out, "run directory"):
            io.create_run_directory(out)     # still empty now that it is ours
            io.atomic_write_text(out / io.CONFIG_FILE, config_to_toml(cfg))
    with lock, run_logger(out) as log, warnings_to(log):
        return _execute(cfg, out, resume=resume, progress=progress, field_protocol=field_protocol,
                        make_problem=make_problem, wall_start=wall_start, log=log)


def _execute(cfg: Config, out: Path, *, resume: bool, progress: bool,
             field_protocol: Callable | None, make_problem: Callable | None,
             wall_start: float, log: logging.Logger) -> RunResult:
    problem = _make_problem(cfg, field_protocol, make_problem)
    session = Session(out, cfg, problem, progress, wall_start, log)
    try:
        if resume and (out / io.CHECKPOINT_FILE).is_file():
            session.start_resumed()
        else:
            if resume:
                log.info("no checkpoint in %s: starting again from t = 0", out)
                io.remove_outputs(out)
            session.start_fresh()
        finished = session.advance()
    except stepper.NumericalError as exc:
        reason = _one_line(exc)
        log.info("numerical failure at t = %r: %s", getattr(session.state, "t", None), reason)
        with contextlib.suppress(Exception):
            session.final_outputs()
        summary = session.write_summary("failed", reason)
        session.close()
        _plots(out, log)
        raise RunFailed(reason, out, summary) from exc
    except KeyboardInterrupt:
        if session.state is not None:
            session.write_summary("interrupted", "interrupted (KeyboardInterrupt); "
                                                 "continue with --resume")
        session.close()
        raise
    except Exception as exc:
        if session.state is not None:
            with contextlib.suppress(Exception):
                session.write_summary("failed", f"internal error: {type(exc).__name__}: "
                                                f"{_one_line(exc)}")
        session.close()
        raise
    if not finished:
        summary = session.write_summary("stopped", f"stopped on request (a file {io.STOP_FILE} in "
                                                   f"the run directory); continue with --resume")
        (out / io.STOP_FILE).unlink(missing_ok=True)        # answered: a resume goes on
        session.close()
        log.info("stopped on request at t = %r (%s); continue with --resume", session.state.t,
                 io.STOP_FILE)
        return RunResult(out_dir=out, summary=summary,
                         timeseries=io.read_timeseries(out / io.TIMESERIES_FILE))
    summary = session.write_summary("completed")
    session.close()
    log.info("completed at t = %r: %s, d_max = %s", session.state.t, summary["state"], summary["d_max"])
    _plots(out, log)
    return RunResult(out_dir=out, summary=summary, timeseries=io.read_timeseries(out / io.TIMESERIES_FILE))

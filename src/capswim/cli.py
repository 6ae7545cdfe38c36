"""The ``capswim`` command line: every parser and handler, a thin layer over the API.

Commands::

    capswim run [CONFIG] [--preset quick|paper] [--set section.key=value ...]
                [--out DIR] [--resume DIR] [--quiet]      (capswim.run.run)
    capswim plot DIR            (run, sweep or critical-search directory; capswim.plots)
    capswim movie RUN_DIR [--every K] [--fps F] [--out FILE] [--quiet]
                                (capswim.plots.movie.write_movie)
    capswim sweep SWEEP.toml    (capswim.studies.run_sweep)
    capswim critical ...        (capswim.studies.find_critical)
    capswim --version

Exit status: 0 on success (whatever the membrane state), 2 on bad input
(configuration errors, unreadable file, bad ``--set``, an existing non-empty
``--out``), printed as ``capswim: error: <message>`` without a traceback, 3
on a numerical failure (one-line reason; the run directory keeps what was
written), 130 when interrupted (a run resumes with ``--resume``; plot and movie
leave no half-written file).

Adding a command: write a register function ``add_<name>_parser(subparsers)
-> ArgumentParser`` that adds the subparser, its arguments and
``set_defaults(func=<handler>)``, with a handler ``cmd_<name>(args, *,
make_problem=None) -> int`` (``make_problem``: what :func:`main` was given),
and append the register function to :data:`COMMANDS`. A handler signals bad
input by raising one of the errors in :func:`_bad_input_errors` (the error
classes live in :mod:`capswim.errors`, below the modules that raise them).
The library is imported inside the handlers, so ``--help`` and
``--version`` stay fast.

One module: every command's parser beside its handler, so that an option and
what is done with it read together; the handlers are thin (the work is the
library's, called as from Python).
"""

from __future__ import annotations

import argparse
import math
import logging
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .errors import BracketError, CliError, CriticalRunFailed, SweepError

__all__ = ["main", "build_parser", "COMMANDS", "CliError", "add_run_parser", "cmd_run",
           "add_plot_parser", "cmd_plot", "add_movie_parser", "cmd_movie",
           "add_sweep_parser", "cmd_sweep",
           "add_critical_parser", "cmd_critical",
           "EXIT_OK", "EXIT_BAD_INPUT", "EXIT_NUMERICAL", "EXIT_INTERRUPTED"]

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NUMERICAL = 3
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse, with errors as ``capswim: error: ...`` (status 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"capswim: error: {message}\n")


#: A register function: adds one subcommand to an argparse subparsers object.
Register = Callable[[Any], argparse.ArgumentParser]


def _version() -> str:
    from . import __version__

    return __version__


# ---------------------------------------------------------------------------
# capswim run
# ---------------------------------------------------------------------------

def add_run_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim run``."""
    p = subparsers.add_parser(
        "run", help="run one simulation into a run directory",
        description="Run one simulation and write its run directory (config.toml, "
                    "summary.json, timeseries.csv, snapshots with XDMF indexes, "
                    "checkpoint.npz, plots/). Exit 0 on success whatever the membrane "
                    "state, 2 on bad input, 3 on a numerical failure.")
    p.add_argument("config", nargs="?", metavar="CONFIG",
                   help="TOML configuration file (default: the preset's defaults)")
    p.add_argument("--preset", choices=("quick", "paper"),
                   help="resolution and time-stepping preset (default: the file's "
                        "'preset' key, else quick)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="override one key, VALUE in TOML syntax (repeatable), "
                        "e.g. --set capsule.Ca=0.05 --set field.kind=static")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", metavar="DIR",
                       help="new run directory (default: capswim-runs/<timestamp>); "
                            "must not exist or be empty")
    where.add_argument("--resume", metavar="DIR",
                       help="continue the run in DIR from its last checkpoint, with "
                            "DIR/config.toml")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)
    return p


def _run_config(args: argparse.Namespace):
    """The Config to give :func:`run` (None on a plain --resume)."""
    from . import io
    from .config import load_config

    if args.resume is None:
        return load_config(args.config, preset=args.preset, overrides=args.overrides)
    if args.config is None and args.preset is None and not args.overrides:
        return None
    # with --resume, a CONFIG, --preset or --set must agree with DIR/config.toml
    base = args.config if args.config is not None else Path(args.resume) / io.CONFIG_FILE
    if not Path(base).is_file():
        from .resume import resume_config

        resume_config(None, Path(args.resume))       # says why (killed first write, ...)
        raise CliError(f"cannot resume {args.resume!r}: it has no {io.CONFIG_FILE}")
    return load_config(base, preset=args.preset, overrides=args.overrides)


def _check_numba_threads() -> None:
    """A run's threads are NUMBA_NUM_THREADS's: more than the cores is refused up front, as
    ``--threads`` of a sweep is (:func:`capswim.work.check_threads`)."""
    import os

    from .work import check_threads

    text = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if text.isdigit() and int(text) > 0:
        check_threads(int(text), threads_name="NUMBA_NUM_THREADS (the environment variable)")


def _print_result(summary: dict, out_dir: Path) -> None:
    d_max = summary.get("d_max")
    print(f"run directory: {out_dir}")
    print(f"state: {summary.get('state')}   d_max = "
          f"{'n/a' if d_max is None else format(d_max, '.4g')}   "
          f"t_end = {summary.get('t_end'):.6g}"
          + (f"   t_rupture = {summary['t_rupture']:.6g}" if summary.get("t_rupture") is not None else "")
          + f"   wall time = {summary.get('wall_seconds', 0.0):.1f} s")


def cmd_run(args: argparse.Namespace, *, make_problem: Callable | None = None) -> int:
    """``capswim run``: 0 on success, 3 on a numerical failure, 130 when stopped on request
    (a file STOP in the run directory); bad input raises."""
    from . import io
    from .run import RunFailed, run

    _check_numba_threads()
    config = _run_config(args)
    out = args.resume if args.resume is not None else args.out
    try:
        result = run(config, out, resume=args.resume is not None, progress=not args.quiet,
                     make_problem=make_problem)
    except RunFailed as exc:
        print(f"capswim: numerical failure: {exc.reason} (run directory: {exc.out_dir})",
              file=sys.stderr)
        return EXIT_NUMERICAL
    if result.summary.get("status") == "stopped":
        print(f"capswim: stopped on request ({io.STOP_FILE} in {str(result.out_dir)!r}) at "
              f"t = {result.summary.get('t_end'):.6g}; continue with 'capswim run --resume "
              f"{result.out_dir}'", file=sys.stderr)
        return EXIT_INTERRUPTED
    _print_result(result.summary, result.out_dir)
    return EXIT_OK


# ---------------------------------------------------------------------------
# capswim plot
# ---------------------------------------------------------------------------

def _times(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers such as 5,10,20, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one time")
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers such as 5,10,20, got {text!r}")
    return values


def add_plot_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim plot DIR`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "plot", help="figures of a run, sweep or critical-search directory",
        description="Make the figures of a run directory (capswim.plots), of a sweep "
                    "directory (phase diagram, d_max(t), trajectories, damage fields) or "
                    "of a critical-search directory, as PNG and PDF under DIR/plots.")
    p.add_argument("dir", metavar="DIR", help="a run, sweep or critical-search directory")
    p.add_argument("--x", help="phase diagram abscissa, a swept section.key (default: the first)")
    p.add_argument("--y", help="phase diagram ordinate (default: the second swept parameter)")
    p.add_argument("--cases", nargs="+", metavar="NAME",
                   help="cases of a sweep for d_max(t), trajectories and damage fields "
                        "(default: up to 12 finished cases)")
    p.add_argument("--times", type=_times, metavar="T1,T2,...",
                   help="draw the damage maps of the membrane at these times (a_s/U0, within "
                        "the run's snapshots)")
    p.add_argument("--critical", nargs="+", default=[], metavar="PATH",
                   help="critical.json files (or their folders) to draw on the phase diagram")
    p.add_argument("--out", metavar="FOLDER", help="where the figures go (default DIR/plots)")
    p.set_defaults(func=cmd_plot)
    return p


def cmd_plot(args: argparse.Namespace, *, make_problem: Callable | None = None) -> int:
    """``capswim plot``: 0 when the figures were written; bad input raises CliError."""
    from .plots import plot_directory

    try:
        paths = plot_directory(args.dir, x=args.x, y=args.y, cases=args.cases, times=args.times,
                               critical=args.critical, out_dir=args.out)
    except OSError as exc:               # a file that cannot be read or written
        raise CliError(f"cannot plot {args.dir!r}: {_os_error_message(exc)}") from None
    except (KeyError, TypeError, IndexError) as exc:     # a file of DIR that is malformed
        raise CliError(f"cannot plot {args.dir!r}: a file there is malformed "
                       f"({type(exc).__name__}: {exc})") from None
    except ValueError as exc:            # a directory or option that cannot be plotted
        raise CliError(str(exc)) from None
    for p in paths:
        print(p)
    return EXIT_OK


# ---------------------------------------------------------------------------
# capswim movie
# ---------------------------------------------------------------------------

def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = float("nan")
    if not (x > 0 and x < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return x


def _fps(text: str) -> float:
    """--fps: a number of frames per second that the encoders take (0.01 to 1000)."""
    x = _positive_float(text)
    if not 0.01 <= x <= 1000.0:
        raise argparse.ArgumentTypeError(f"expected frames per second in [0.01, 1000], "
                                         f"got {text!r}")
    return x


def add_movie_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim movie RUN_DIR`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "movie", help="a movie of a run: the capsule coloured by damage, the squirmer, the field",
        description="Render one frame per snapshot of a run directory (the damage maps of the "
                    "capsule in the (x, y), (y, z) and oblique views, the squirmer, its swimming "
                    "direction e and the field direction b, with d_max(t) and the gap underneath) "
                    "and encode them as an MP4 (imageio-ffmpeg), or as a GIF where no ffmpeg "
                    "encoder is present.")
    p.add_argument("dir", metavar="RUN_DIR", help="a run directory with snapshots")
    p.add_argument("--every", type=_positive_int, default=1, metavar="K",
                   help="use every K-th snapshot (default 1: all)")
    p.add_argument("--fps", type=_fps, default=None, metavar="F",
                   help="frames per second, in [0.01, 1000] (default 10, fewer, down to 2, so "
                        "that a movie of few frames lasts 5 s)")
    p.add_argument("--out", metavar="FILE",
                   help="the movie, .mp4 or .gif (default RUN_DIR/plots/movie.mp4)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_movie)
    return p


def cmd_movie(args: argparse.Namespace, *, make_problem: Callable | None = None) -> int:
    """``capswim movie``: 0 when the movie was written (its path on stdout); bad input raises CliError."""
    from .plots.movie import write_movie

    try:
        path = write_movie(args.dir, every=args.every, fps=args.fps, out=args.out,
                           progress=not args.quiet)
    except OSError as exc:               # a file that cannot be read or written
        raise CliError(f"cannot make a movie of {args.dir!r}: {_os_error_message(exc)}") from None
    except (KeyError, TypeError, IndexError) as exc:     # a snapshot that is malformed
        raise CliError(f"cannot make a movie of {args.dir!r}: a file there is malformed "
                       f"({type(exc).__name__}: {exc})") from None
    except ValueError as exc:            # a directory or option that cannot be used
        raise CliError(str(exc)) from None
    except RuntimeError as exc:          # the encoder failed (its own lines said why)
        raise CliError(f"cannot make a movie of {args.dir!r}: the encoder failed: "
                       f"{_first_line(exc)}") from None
    print(path)
    return EXIT_OK


# ---------------------------------------------------------------------------
# capswim sweep, capswim critical
# ---------------------------------------------------------------------------

_INTERRUPTED = "capswim: interrupted; run the same command again to resume"


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


#: Longest --scheduler-timeout (one day): beyond it the wait is no time-out at all.
MAX_SCHEDULER_TIMEOUT = 86400.0


def _scheduler_timeout(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (0 < v <= MAX_SCHEDULER_TIMEOUT):
        raise argparse.ArgumentTypeError(
            f"expected a number of seconds in (0, {MAX_SCHEDULER_TIMEOUT:g}], got {text!r}")
    return v


def _add_cluster_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Dask cluster")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786) or its "
                        "scheduler JSON file; default: a local cluster")
    g.add_argument("--scheduler-timeout", type=_scheduler_timeout, default=10.0, metavar="SECONDS",
                   help="how long to wait for --scheduler to answer (default 10, at most 86400)")
    g.add_argument("--workers", type=_positive_int, metavar="N",
                   help="worker processes of the local cluster (default: cores // threads)")
    g.add_argument("--threads", type=_positive_int, default=1, metavar="T",
                   help="compute threads per run (default 1: one run per core)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim sweep SWEEP.toml`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep on Dask",
        description="Run one simulation per case of a sweep file on a Dask cluster; "
                    "re-running the same command skips finished cases and resumes "
                    "unfinished ones. Exit 0 when the sweep ran (failed cases are "
                    "recorded in results.csv), 2 on bad input.")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--out", metavar="DIR",
                   help="sweep directory (default: the sweep file's name without .toml)")
    p.add_argument("--preset", help="replace the sweep file's preset (quick, paper)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="add a fixed override, section.key=TOML value (repeatable)")
    p.add_argument("--retry-failed", action="store_true",
                   help="re-run cases whose run failed (numerically, or on an unreadable "
                        "checkpoint: those restart from t = 0)")
    p.add_argument("--yes", action="store_true",
                   help="run a sweep of more than 100 000 cases")
    _add_cluster_options(p)
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace, *, make_problem: Callable | None = None) -> int:
    """``capswim sweep``: exit 0 when the sweep ran; bad input raises ValueError."""
    from . import io
    from .studies import load_sweep, run_sweep

    plan = load_sweep(args.sweep_file, preset=args.preset, sets=args.sets, yes=args.yes)
    out = Path(args.out) if args.out else Path(Path(args.sweep_file).stem)
    try:
        result = run_sweep(plan, out, scheduler=args.scheduler, workers=args.workers,
                           threads=args.threads, progress=not args.quiet,
                           retry_failed=args.retry_failed, make_problem=make_problem,
                           scheduler_timeout=args.scheduler_timeout)
    except KeyboardInterrupt:
        print(_INTERRUPTED, file=sys.stderr)
        return EXIT_INTERRUPTED
    _print_drift_warnings(result.records)
    n = len(plan.cases)
    stopped = (f", {result.n_stopped} stopped on request (run the same command to resume "
               f"them)" if result.n_stopped else "")
    print(f"sweep: {n} cases, {result.n_completed} completed, {result.n_failed} failed"
          f"{stopped}, {result.reused} reused; results in {out / io.RESULTS_FILE}")
    return EXIT_OK


def add_critical_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``capswim critical`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "critical", help="bracket the critical capillary number Ca_0",
        description="Bracket the critical capillary number Ca_0 (not ruptured below, "
                    "ruptured above) by bisection on a Dask cluster, a new value "
                    "whenever a worker is free (--schedule rounds: k-section, K values a "
                    "round). Rupture is assumed "
                    "monotone in Ca. Writes DIR/critical.json and DIR/runs/Ca=<value>; "
                    "re-running reuses finished runs. With --criterion damaged, brackets the "
                    "onset of damage instead. Exit 2 when --low reaches the criterion or "
                    "--high does not, 3 when a run fails.")
    p.add_argument("config", nargs="?", metavar="CONFIG", help="configuration file (TOML)")
    p.add_argument("--preset", help="preset (quick, paper)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override, section.key=TOML value (repeatable)")
    p.add_argument("--low", type=float, required=True, metavar="CA_LO",
                   help="a value that does not rupture")
    p.add_argument("--high", type=float, required=True, metavar="CA_HI",
                   help="a value that ruptures")
    p.add_argument("--tol", type=float, default=0.01, help="bracket width to reach (0.01)")
    p.add_argument("--parallel", type=_positive_int, metavar="K",
                   help="runs at a time (eager) or candidates per round (rounds); default: "
                        "the number of workers")
    p.add_argument("--schedule", choices=("eager", "rounds"), default="eager",
                   help="eager (default): start a value whenever a worker is free, in the "
                        "widest part of the bracket that the runs in progress leave open; "
                        "rounds: K equally spaced values a round, each round waiting for "
                        "its slowest run (the values of earlier capswim versions)")
    p.add_argument("--param", default="capsule.Ca",
                   help="the parameter searched (default capsule.Ca)")
    p.add_argument("--criterion", choices=("ruptured", "damaged"), default="ruptured",
                   help="the state that defines the threshold: ruptured (default; Ca_0) or "
                        "damaged (the onset of damage, damaged or ruptured above)")
    p.add_argument("--out", metavar="DIR", default="critical",
                   help="output directory (default ./critical)")
    _add_cluster_options(p)
    p.set_defaults(func=cmd_critical)
    return p


def cmd_critical(args: argparse.Namespace, *, make_problem: Callable | None = None) -> int:
    """``capswim critical``: 0 when bracketed, 2 on bad input/bracket, 3 on a failed run."""
    from . import io
    from .studies import find_critical, parse_set
    from .studies.plan import set_dotted
    from .tomlfile import read_toml

    base: dict = {}
    if args.config:
        path = Path(args.config)
        base = read_toml(path, f"config {path}", error=SweepError)
    for item in args.sets:
        key, value = parse_set(item)
        set_dotted(base, key, value)
    try:
        res = find_critical(base=base, preset=args.preset, low=args.low, high=args.high,
                            out_dir=args.out, tol=args.tol, parallel=args.parallel,
                            param=args.param, scheduler=args.scheduler, workers=args.workers,
                            threads=args.threads, progress=not args.quiet,
                            make_problem=make_problem, scheduler_timeout=args.scheduler_timeout,
                            criterion=args.criterion, schedule=args.schedule)
    except CriticalRunFailed as exc:
        print(f"capswim: error: {exc}", file=sys.stderr)
        return EXIT_NUMERICAL
    except KeyboardInterrupt:
        print(_INTERRUPTED, file=sys.stderr)
        return EXIT_INTERRUPTED
    for note in res.non_monotone:
        print(f"capswim: warning: non-monotone states: {note}", file=sys.stderr)
    _print_drift_warnings(_critical_records(Path(args.out)))
    steps = "rounds" if res.schedule == "rounds" else "batches"
    print(f"critical {args.param} ({res.criterion}): "
          f"{res.low!r} < {args.param.rsplit('.', 1)[-1]}_0 <= "
          f"{res.high!r}, estimate {res.estimate:.6g} (width {res.width:.3g}, "
          f"{len(res.evaluations)} runs, "
          + (f"{len(res.stopped)} stopped when no longer needed, " if res.stopped else "")
          + f"{res.rounds} {steps}); "
          f"{Path(args.out) / io.CRITICAL_FILE}")
    return EXIT_OK


def _critical_records(out: Path) -> dict:
    """The runs of ``OUT/critical.json`` by name (empty when it cannot be read), each
    completed by its run's ``summary.json`` where the record lacks the volume drift
    (a search finished before records held it)."""
    from . import io
    from .studies.results import read_summary

    doc = io.read_json_if_present(out / io.CRITICAL_FILE)
    runs = doc.get("runs") if isinstance(doc, dict) else None
    if not isinstance(runs, list):
        return {}
    records = {}
    for r in runs:
        name = r.get("name") if isinstance(r, dict) else None
        if not isinstance(name, str) or name in ("", ".", "..") or any(c in name for c in "/\\\0"):
            continue                     # not a run folder's name: skipped, never followed
        summary = read_summary(out / io.RUNS_DIR / name) if "volume_drift" not in r else None
        records[name] = {**(summary if isinstance(summary, dict) else {}), **r}
    return records


def _print_drift_warnings(records: Mapping) -> None:
    """A warning on stderr for each run whose volume drift biases its result."""
    from .studies.results import drift_warnings

    for line in drift_warnings(records):
        print(f"capswim: warning: {line}", file=sys.stderr)


#: The subcommands' register functions, in the order ``--help`` lists them.
COMMANDS: list[Register] = [add_run_parser, add_plot_parser, add_movie_parser,
                            add_sweep_parser, add_critical_parser]


def build_parser(commands: Sequence[Register] | None = None) -> argparse.ArgumentParser:
    """The argument parser, one subcommand per register function (default :data:`COMMANDS`)."""
    parser = _Parser(prog="capswim", description="An elastic capsule damaged by a squirmer "
                     "swimming inside it, in Stokes flow.")
    parser.add_argument("--version", action="version", version=f"capswim {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for register in COMMANDS if commands is None else commands:
        register(sub)
    return parser


def _bad_input_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean bad input (exit status 2, message without traceback)."""
    from .config import ConfigError
    from .io import RunDirectoryError

    return (ConfigError, RunDirectoryError, CliError, SweepError, BracketError)


def _log_to_stderr() -> logging.Handler:
    """Warnings of the library (e.g. a plot that failed) on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(logging.WARNING)
    handler.setFormatter(logging.Formatter("capswim: %(levelname)s: %(message)s"))
    logging.getLogger("capswim").addHandler(handler)
    return handler


def _first_line(exc: BaseException) -> str:
    """The first non-empty line of an exception's text (an encoder's adds its command)."""
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _os_error_message(exc: OSError) -> str:
    """``cannot use 'FILE': reason`` for an OSError (a file that cannot be read or written),
    on one line."""
    names = [n for n in (exc.filename, getattr(exc, "filename2", None)) if n is not None]
    reason = exc.strerror or _first_line(exc)
    if names:
        return f"cannot use {' -> '.join(repr(str(n)) for n in names)}: {reason}"
    return f"input/output error: {reason}"


def main(argv: Sequence[str] | None = None, *, make_problem: Callable | None = None) -> int:
    """Entry point of the ``capswim`` console script; returns the exit status.

    argv: the arguments (default ``sys.argv[1:]``). make_problem: the factory
    of the problem every run drives (see :func:`capswim.run.run`; None: the
    stepper's), handed to the command's handler.

    Exit status: 0 success, 2 bad input (one ``capswim: error:`` line: a
    configuration error, a file that cannot be read, written or decoded, an
    unusable directory, an absurd amount of work), 3 numerical failure, 130
    interrupted. Python warnings go to the run's ``run.log``, not stderr (those
    raised outside a run to the ``capswim.run`` logger at INFO;
    :func:`capswim.runlog.warnings_to`).
    """
    from .runlog import LOGGER_NAME, warnings_to

    args = build_parser().parse_args(argv)
    handler = _log_to_stderr()
    try:
        with warnings_to(logging.getLogger(LOGGER_NAME)):   # a run's go to its run.log
            return args.func(args, make_problem=make_problem)
    except _bad_input_errors() as exc:
        print(f"capswim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"capswim: error: {_os_error_message(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except UnicodeError as exc:
        print(f"capswim: error: a file is not UTF-8 text: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:                        # sweep and critical say their own line
        advice = ("continue with 'capswim run --resume DIR'" if args.command == "run" else
                  "no file was left half-written: run the same command again")
        print(f"capswim: interrupted; {advice}", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        logging.getLogger("capswim").removeHandler(handler)


if __name__ == "__main__":
    sys.exit(main())

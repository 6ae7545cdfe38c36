"""The ``capswim`` command line: a thin layer over :func:`capswim.run.run` and friends.

Commands::

    capswim run [CONFIG] [--preset quick|paper] [--set section.key=value ...]
                [--out DIR] [--resume DIR] [--quiet]
    capswim plot DIR            (run, sweep or critical-search directory)
    capswim sweep SWEEP.toml    (see capswim.sweep)
    capswim critical ...        (see capswim.sweep)
    capswim --version

Exit status: 0 on success (whatever the membrane state), 2 on bad input
(configuration errors, unreadable file, bad ``--set``, an existing non-empty
``--out``), printed as ``capswim: error: <message>`` without a traceback, 3
on a numerical failure (one-line reason; the run directory keeps what was
written), 130 when interrupted (resume with ``--resume``).

Adding a command: write a register function ``add_<name>_parser(subparsers)
-> ArgumentParser`` that adds the subparser, its arguments and
``set_defaults(func=<handler>)``, with a handler ``cmd_<name>(args) -> int``,
and append the register function to :data:`COMMANDS` (``capswim sweep`` and
``capswim critical`` come from :mod:`capswim.sweep` this way). A handler
signals bad input by raising one of the errors in :func:`_bad_input_errors`.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["main", "build_parser", "COMMANDS", "CliError", "add_run_parser", "cmd_run",
           "EXIT_OK", "EXIT_BAD_INPUT", "EXIT_NUMERICAL", "EXIT_INTERRUPTED"]

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NUMERICAL = 3
EXIT_INTERRUPTED = 130


class CliError(ValueError):
    """Bad command-line input found by a handler (exit status 2)."""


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
    from .config import load_config

    if args.resume is None:
        return load_config(args.config, preset=args.preset, overrides=args.overrides)
    if args.config is None and args.preset is None and not args.overrides:
        return None
    # with --resume, a CONFIG, --preset or --set must agree with DIR/config.toml
    base = args.config if args.config is not None else Path(args.resume) / "config.toml"
    if not Path(base).is_file():
        raise CliError(f"cannot resume {args.resume!r}: it has no config.toml")
    return load_config(base, preset=args.preset, overrides=args.overrides)


def _print_result(summary: dict, out_dir: Path) -> None:
    d_max = summary.get("d_max")
    print(f"run directory: {out_dir}")
    print(f"state: {summary.get('state')}   d_max = "
          f"{'n/a' if d_max is None else format(d_max, '.4g')}   "
          f"t_end = {summary.get('t_end'):.6g}"
          + (f"   t_rupture = {summary['t_rupture']:.6g}" if summary.get("t_rupture") is not None else "")
          + f"   wall time = {summary.get('wall_seconds', 0.0):.1f} s")


def cmd_run(args: argparse.Namespace) -> int:
    from .run import RunFailed, run

    config = _run_config(args)
    out = args.resume if args.resume is not None else args.out
    try:
        result = run(config, out, resume=args.resume is not None, progress=not args.quiet)
    except RunFailed as exc:
        print(f"capswim: numerical failure: {exc.reason} (run directory: {exc.out_dir})",
              file=sys.stderr)
        return EXIT_NUMERICAL
    _print_result(result.summary, result.out_dir)
    return EXIT_OK


# ---------------------------------------------------------------------------
# the other commands live with their modules
# ---------------------------------------------------------------------------

def _add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    from .sweep import add_sweep_parser

    return add_sweep_parser(subparsers)


def _add_critical_parser(subparsers) -> argparse.ArgumentParser:
    from .sweep import add_critical_parser

    return add_critical_parser(subparsers)


def _add_study_plot_parser(subparsers) -> argparse.ArgumentParser:
    """``capswim plot DIR`` for run, sweep and critical-search directories
    (:mod:`capswim.study_plots`; a run directory goes to :func:`capswim.plots.plot_run`)."""
    from .study_plots import add_plot_parser as add_study_plot_parser

    return add_study_plot_parser(subparsers)


#: The subcommands' register functions, in the order ``--help`` lists them.
COMMANDS: list[Register] = [add_run_parser, _add_study_plot_parser, _add_sweep_parser,
                            _add_critical_parser]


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

    errors: list[type[BaseException]] = [ConfigError, RunDirectoryError, CliError]
    try:
        from .sweep import BracketError, SweepError
    except ImportError:  # pragma: no cover - sweep is part of the package
        pass
    else:
        errors += [SweepError, BracketError]
    return tuple(errors)


def _log_to_stderr() -> logging.Handler:
    """Warnings of the library (e.g. a plot that failed) on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(logging.WARNING)
    handler.setFormatter(logging.Formatter("capswim: %(levelname)s: %(message)s"))
    logging.getLogger("capswim").addHandler(handler)
    return handler


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``capswim`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    handler = _log_to_stderr()
    try:
        return args.func(args)
    except _bad_input_errors() as exc:
        print(f"capswim: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("capswim: interrupted; continue with 'capswim run --resume DIR'", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        logging.getLogger("capswim").removeHandler(handler)


if __name__ == "__main__":
    sys.exit(main())

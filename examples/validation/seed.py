"""Seed a campaign's folder with its committed runs, so that a campaign does not run again what
examples/validation/results holds (examples/validation/run.sh calls it before each campaign).

    python examples/validation/seed.py RESULTS OUT NAME [SWEEP_FILE]

RESULTS/NAME is the campaign's kept data (examples/validation/results/keep.sh), OUT/NAME the
folder that ``capswim sweep`` (with SWEEP_FILE) or ``capswim critical`` (without) writes.
Every kept run that has finished (``summary.json`` status "completed", or "failed": a
numerical failure is a result) and that OUT/NAME does not hold yet is copied there with its
``summary.json``, ``config.toml``, ``timeseries.csv`` (unzipped) and ``damage_site.json``; a
critical search's ``critical.json`` too, where OUT/NAME has none. A sweep's folder first gets
the sweep file's plan (``sweep.toml``, ``cases.csv``), as ``capswim sweep`` writes it, and only
the cases of that plan are copied. Unfinished kept runs are not copied (no checkpoint is
kept): the campaign runs them from t = 0.

capswim then reads each copied run instead of running it (a finished run is never run again,
docs/studies.md), and a copied critical.json of the same request is the search's answer. A
kept run of another configuration than the campaign's makes capswim stop with its own error
("holds a run of another configuration"): remove that run from OUT/NAME to run it anew.
Each run is written beside its place and then moved there. Prints what it copied; exit 2 with
one line for bad arguments or an unreadable sweep file.
"""

from __future__ import annotations

import gzip
import os
import shutil
import sys
from pathlib import Path

from capswim import io
from capswim.studies import load_sweep, write_plan

SITE_FILE = "damage_site.json"


def finished(run: Path) -> bool:
    """Whether a kept run has finished (it is then reused, never run again)."""
    s = io.read_json_if_present(run / io.SUMMARY_FILE)
    return isinstance(s, dict) and s.get("status") in ("completed", "failed") and \
        (run / io.CONFIG_FILE).is_file()


def copy_run(kept: Path, dest: Path) -> None:
    """The run ``kept`` as a run folder ``dest`` (written beside it, then renamed)."""
    tmp = dest.with_name(f".{dest.name}.seed-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in (io.SUMMARY_FILE, io.CONFIG_FILE, SITE_FILE):
        if (kept / name).is_file():
            shutil.copyfile(kept / name, tmp / name)
    packed = kept / (io.TIMESERIES_FILE + ".gz")
    if packed.is_file():
        (tmp / io.TIMESERIES_FILE).write_bytes(gzip.decompress(packed.read_bytes()))
    os.replace(tmp, dest)


def seed_runs(pairs) -> list[str]:
    """Copy each ``(kept run, destination)`` whose run has finished and whose destination
    does not exist; the names copied."""
    copied = []
    for kept, dest in pairs:
        if finished(kept) and not dest.exists():
            copy_run(kept, dest)
            copied.append(dest.name)
    return copied


def seed_sweep(kept: Path, out: Path, sweep_file: Path) -> list[str]:
    """A sweep folder ``out`` from the kept cases ``kept/<case>`` of the plan ``sweep_file``."""
    plan = load_sweep(sweep_file)
    if not (out / io.SWEEP_FILE).exists():
        if out.exists() and any(out.iterdir()):
            return []                    # not a sweep folder of ours: capswim sweep says so
        write_plan(plan, out)
    return seed_runs((kept / c.name, out / io.CASES_DIR / c.name) for c in plan.cases)


def seed_critical(kept: Path, out: Path) -> list[str]:
    """A critical-search folder ``out`` from ``kept/critical.json`` and ``kept/runs/<run>``."""
    runs = sorted(p for p in (kept / io.RUNS_DIR).glob("*") if p.is_dir())
    if not runs and not (kept / io.CRITICAL_FILE).is_file():
        return []
    (out / io.RUNS_DIR).mkdir(parents=True, exist_ok=True)
    copied = seed_runs((p, out / io.RUNS_DIR / p.name) for p in runs)
    record = kept / io.CRITICAL_FILE
    if record.is_file() and not (out / io.CRITICAL_FILE).exists():
        io.atomic_write_text(out / io.CRITICAL_FILE, record.read_text(encoding="utf-8"))
        copied.append(io.CRITICAL_FILE)
    return copied


def main(argv: list[str]) -> int:
    if len(argv) not in (3, 4) or not argv[2] or "/" in argv[2]:
        print("usage: seed.py RESULTS OUT NAME [SWEEP_FILE]", file=sys.stderr)
        return 2
    kept, out = Path(argv[0]) / argv[2], Path(argv[1]) / argv[2]
    if not kept.is_dir():
        return 0                                           # nothing kept for this campaign
    try:
        copied = (seed_sweep(kept, out, Path(argv[3])) if len(argv) == 4
                  else seed_critical(kept, out))
    except (ValueError, OSError) as exc:           # SweepError, ConfigError: a bad sweep file
        print(f"seed.py: {argv[2]}: {exc}", file=sys.stderr)
        return 2
    if copied:
        print(f"{argv[2]}: reusing the committed runs {', '.join(copied)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

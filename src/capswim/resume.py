"""Resuming a run: which configuration changes a resume accepts (docs/model.md section 7).

A checkpoint records the whole configuration (:func:`config_fingerprint`); a
``--resume`` may change only the keys that decide when the run stops and what
it writes (:data:`RESUMABLE_KEYS`), never the physics or the numerics.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from typing import Any, Mapping

from . import checkpoints, io
from .config import DEFAULTS, Config, ConfigError, config_to_dict, config_to_toml, load_config

__all__ = ["RESUMABLE_KEYS", "config_fingerprint", "fingerprint_changes", "resume_config",
           "check_resumable", "check_bookkeeping", "check_timeseries_rows", "check_state_fields"]


def _config_differences(a: Config, b: Config) -> list[tuple[str, str]]:
    """``(section.key, description)`` of the values that differ (the preset name alone does not count)."""
    da, db = config_to_dict(a), config_to_dict(b)
    diffs = []
    for section in da:
        if section == "preset":
            continue
        for key in sorted(set(da[section]) | set(db[section])):
            va, vb = da[section].get(key), db[section].get(key)
            if va != vb:
                diffs.append((f"{section}.{key}",
                              f"{section}.{key} ({vb!r} in the directory, {va!r} given)"))
    return diffs


#: The keys a resume may change (in ``DIR/config.toml``): they decide when the
#: run stops and what it writes, not the states its steps go through.
RESUMABLE_KEYS = ("run.t_end", "run.output_interval", "run.snapshot_interval",
                  "run.checkpoint_interval", "run.checkpoint_wall_interval", "run.stop_on_rupture",
                  "run.stop_on_damage")


def config_fingerprint(config: Config) -> dict[str, Any]:
    """``{"section.key": value}`` of the whole configuration (no preset name), stored in
    every checkpoint; a resume refuses a change of any key not in :data:`RESUMABLE_KEYS`."""
    return {f"{section}.{key}": value for section, body in config_to_dict(config).items()
            if section != "preset" for key, value in body.items()}


def fingerprint_changes(stored: Mapping[str, Any], config: Config, out: Path) -> list[str]:
    """The resumable changes ("key: old -> new"); RunDirectoryError naming any other change.

    A key that the stored fingerprint lacks (a checkpoint of an earlier
    capswim, before the key existed) counts as its default, which is what
    that version ran with.
    """
    defaults = {f"{section}.{key}": value for section, body in DEFAULTS.items()
                for key, value in body.items()}
    stored = {**{k: v for k, v in defaults.items() if k not in stored}, **stored}
    now = config_fingerprint(config)
    changed = sorted(k for k in set(stored) | set(now) if stored.get(k) != now.get(k))
    refused = [k for k in changed if k not in RESUMABLE_KEYS]
    if refused:
        raise io.RunDirectoryError(
            f"cannot resume {str(out)!r}: its {io.CONFIG_FILE} was changed since the checkpoint "
            f"was made, in keys that change the physics or numerics: "
            + "; ".join(f"{k} ({stored.get(k)!r} at the checkpoint, {now.get(k)!r} now)"
                        for k in refused)
            + f"; only {', '.join(RESUMABLE_KEYS)} may change on resume (start a new run "
              f"with --out for the others)")
    return [f"{k}: {stored.get(k)!r} -> {now.get(k)!r}" for k in changed]


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


#: What a bookkeeping field of each declared type must hold (the annotation as text).
_BOOK_TYPES = {
    "int": ("an integer >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
    "float": ("a finite number", _is_number),
    "float | None": ("a finite number or null", lambda v: v is None or _is_number(v)),
    "dict": ("a table", lambda v: isinstance(v, dict)),
    "tuple": ("a list of texts", lambda v: isinstance(v, (list, tuple))
              and all(isinstance(x, str) for x in v)),
}


def check_bookkeeping(book: Mapping[str, Any], template: type, path: Path) -> None:
    """CheckpointError naming the field of a checkpoint's bookkeeping whose value has not
    the type the loop's record ``template`` (a dataclass) declares, or whose number is
    not finite; a table (the integrator's record, stored as ``work``) holds numbers or
    nulls. Fields are named as the checkpoint stores them (a field's ``stored_as``)."""
    for f in dataclasses.fields(template):
        name = f.metadata.get("stored_as", f.name)
        if name not in book:
            continue
        rule = _BOOK_TYPES.get(str(f.type))
        if rule is not None and not rule[1](book[name]):
            raise checkpoints.CheckpointError(path, f"its bookkeeping field {name} = "
                                           f"{book[name]!r} is not {rule[0]}")
        if str(f.type) != "dict":
            continue
        for key, value in book[name].items():
            if not (value is None or _is_number(value)):
                raise checkpoints.CheckpointError(path, f"its bookkeeping field {name}.{key} = "
                                               f"{value!r} is not a finite number or null")


def check_state_fields(fields: Mapping[str, Any], path: Path) -> None:
    """CheckpointError naming a state field of a checkpoint that is not a finite number (or
    an array of them), or a negative count (a hand-edited ``checkpoint.npz``)."""
    for name, value in fields.items():
        if value is None or isinstance(value, bool):
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise checkpoints.CheckpointError(path, f"state field {name} = {value!r} is not finite")
        if isinstance(value, int) and value < 0:
            raise checkpoints.CheckpointError(path, f"state field {name} = {value!r} is negative")
        if isinstance(value, np.ndarray):
            if value.dtype.kind not in "fiu":
                raise checkpoints.CheckpointError(path, f"state field {name} holds {value.dtype} values, "
                                               f"not numbers")
            if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
                raise checkpoints.CheckpointError(path, f"state field {name} holds values that are not "
                                               f"finite (NaN or inf)")


def check_resumable(config: Config, out: Path, bookkeeping: type | None = None) -> None:
    """Refuse (RunDirectoryError, before anything is written or computed) a resume of
    ``out`` with ``config`` that cannot continue the run's data:

    - a run whose ``checkpoint.npz`` is missing although its ``summary.json`` says it
      ran (a resume would discard every output and start again from t = 0; a run that
      failed before its first step has nothing to lose and starts again);
    - a checkpoint that cannot be read, with state fields that are not finite or, given
      the loop's record type ``bookkeeping``, a bookkeeping field of the wrong type;
    - ``run.t_end`` below the time the checkpoint reached (``config.toml`` would then
      disagree with the data);
    - a ``timeseries.csv`` whose rows up to the checkpoint's count are not complete rows
      of numbers.
    """
    path = out / io.CHECKPOINT_FILE
    if not path.exists():
        summary = io.read_json_if_present(out / io.SUMMARY_FILE)
        nothing_to_lose = (isinstance(summary, dict) and summary.get("status") == "failed"
                           and summary.get("steps") == 0)     # it failed in its first rates
        if (out / io.SUMMARY_FILE).exists() and not nothing_to_lose:
            said = (f" (status {summary.get('status')!r} at t = {summary.get('t_end')!r})"
                    if isinstance(summary, dict) else "")
            raise io.RunDirectoryError(
                f"cannot resume {str(out)!r}: its {io.CHECKPOINT_FILE} is missing, yet its "
                f"{io.SUMMARY_FILE} records a run{said}; resuming would discard every output "
                f"and start again from t = 0: restore the checkpoint, or to start again delete "
                f"{io.SUMMARY_FILE} too (or start a new run with --out)")
        return
    cp = checkpoints.read_checkpoint(path)
    check_state_fields(cp.fields, path)
    if bookkeeping is not None:
        check_bookkeeping(cp.bookkeeping, bookkeeping, path)
    t = cp.fields.get("t")
    # the loop's own tolerance on output and end times (1e-6 dt): t = 1.0000000000000007
    # after 200 steps of 0.005 has reached t_end = 1.0, no less
    if _is_number(t) and config.run.t_end < t - 1e-6 * config.run.dt:
        raise io.RunDirectoryError(
            f"cannot resume {str(out)!r} with run.t_end = {config.run.t_end!r}: the run has "
            f"reached t = {t!r} (its {io.CHECKPOINT_FILE}); a resume can extend a run, not "
            f"shorten it: give run.t_end >= {t!r}")
    if _is_number(t):                     # the work bound of the resumed part, before the
        from .work import check_work      # changed config.toml is written (run.py logs its
        check_work(config, t_start=t)     # warning later)
    n_rows = cp.bookkeeping.get("n_rows")
    if isinstance(n_rows, int) and not isinstance(n_rows, bool):
        check_timeseries_rows(out / io.TIMESERIES_FILE, n_rows)


def check_timeseries_rows(path: str | Path, n_rows: int) -> None:
    """RunDirectoryError naming the file and the line when one of the first ``n_rows``
    rows of a time series (those a checkpoint counted) is not a complete row of numbers,
    or when there are fewer rows; a missing file is left to the caller."""
    path = Path(path)
    if not path.is_file():
        return
    header, body = io._timeseries_lines(path)        # RunDirectoryError if not UTF-8
    columns = header.split(",")
    if len(body) < n_rows:
        raise io.RunDirectoryError(f"{str(path)!r} has {len(body)} rows but the checkpoint "
                                f"counted {n_rows}: the run directory is damaged")
    for number, line in enumerate(body[:n_rows], start=2):
        cells = line.split(",")
        if len(cells) != len(columns):
            raise io.RunDirectoryError(f"{str(path)!r} line {number} has {len(cells)} values, its "
                                    f"header {len(columns)}: the run directory is damaged")
        for column, cell in zip(columns, cells):
            try:
                float(cell)
            except ValueError:
                raise io.RunDirectoryError(f"{str(path)!r} line {number}, column {column}: "
                                        f"{cell[:40]!r} is not a number: the run directory "
                                        f"is damaged") from None


def resume_config(config: Config | None, out: Path, *, bookkeeping: type | None = None) -> Config:
    """The configuration a ``--resume`` of ``out`` runs with: the directory's
    ``config.toml``, or ``config`` where it differs only in :data:`RESUMABLE_KEYS`
    (then written back); RunDirectoryError naming what is wrong otherwise, and
    for a resume that could not continue the run's data (:func:`check_resumable`,
    with the loop's record type ``bookkeeping``), before anything is written."""
    if not (out / io.CONFIG_FILE).is_file():
        if out.is_dir() and [p.name for p in out.iterdir()
                             if p.name != io.LOCK_FILE] == [f".{io.CONFIG_FILE}.tmp"]:
            raise io.RunDirectoryError(
                f"cannot resume {str(out)!r}: the run was killed while writing its first file; "
                f"nothing ran yet: start it again with --out {out}")
        raise io.RunDirectoryError(f"cannot resume {str(out)!r}: it has no {io.CONFIG_FILE} "
                                   f"(not a capswim run directory)")
    try:
        stored = load_config(out / io.CONFIG_FILE)
    except ConfigError as exc:
        raise io.RunDirectoryError(f"cannot resume {str(out)!r}: its {io.CONFIG_FILE} is "
                                   f"not valid: {exc}") from None
    if config is None:
        check_resumable(stored, out, bookkeeping)
        return stored
    given = config
    diffs = _config_differences(given, stored)
    refused = [text for key, text in diffs if key not in RESUMABLE_KEYS]
    if refused:
        raise io.RunDirectoryError(f"cannot resume {str(out)!r} with a different configuration: "
                                   + "; ".join(refused) + f" (only {', '.join(RESUMABLE_KEYS)} "
                                   f"may change on resume)")
    check_resumable(given if diffs else stored, out, bookkeeping)
    if diffs:             # e.g. a longer run.t_end: the directory's config.toml says so from now on
        io.atomic_write_text(out / io.CONFIG_FILE, config_to_toml(given))
        return given
    return stored

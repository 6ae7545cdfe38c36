"""Resuming a run: which configuration changes a resume accepts (docs/model.md section 7).

A checkpoint records the whole configuration (:func:`config_fingerprint`); a
``--resume`` may change only the keys that decide when the run stops and what
it writes (:data:`RESUMABLE_KEYS`), never the physics or the numerics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from . import io
from .config import DEFAULTS, Config, ConfigError, config_to_dict, config_to_toml, load_config

__all__ = ["RESUMABLE_KEYS", "config_fingerprint", "fingerprint_changes", "resume_config"]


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
                  "run.checkpoint_interval", "run.checkpoint_wall_interval", "run.stop_on_rupture")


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


def resume_config(config: Config | None, out: Path) -> Config:
    """The configuration a ``--resume`` of ``out`` runs with: the directory's
    ``config.toml``, or ``config`` where it differs only in :data:`RESUMABLE_KEYS`
    (then written back); RunDirectoryError naming what is wrong otherwise."""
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
        return stored
    given = config
    diffs = _config_differences(given, stored)
    refused = [text for key, text in diffs if key not in RESUMABLE_KEYS]
    if refused:
        raise io.RunDirectoryError(f"cannot resume {str(out)!r} with a different configuration: "
                                   + "; ".join(refused) + f" (only {', '.join(RESUMABLE_KEYS)} "
                                   f"may change on resume)")
    if diffs:             # e.g. a longer run.t_end: the directory's config.toml says so from now on
        io.atomic_write_text(out / io.CONFIG_FILE, config_to_toml(given))
        return given
    return stored

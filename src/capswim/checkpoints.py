"""Checkpoints of a run: the state bit for bit and the loop's bookkeeping, written atomically.

``checkpoint.npz`` (:data:`capswim.io.CHECKPOINT_FILE`) holds every field of
the state (arrays as they are, scalars with their Python type; no pickling),
the loop's bookkeeping and the configuration's fingerprint as JSON
(:func:`save_checkpoint`); :func:`read_checkpoint` reads it back and names
what is wrong with a damaged or foreign file (:class:`CheckpointError`, exit
status 2). What a resume checks beyond the file is :mod:`capswim.resume`'s.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .io import RunDirectoryError, _fsync_dir, tmp_name

__all__ = ["save_checkpoint", "read_checkpoint", "load_checkpoint", "Checkpoint",
           "CheckpointError"]

_CHECKPOINT_FORMAT = 1



def _field_kind(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, (bool, np.bool_)):
        return "bool"
    if isinstance(value, (int, np.integer)):
        return "int"
    if isinstance(value, (float, np.floating)):
        return "float"
    if isinstance(value, np.ndarray):
        return "array"
    raise TypeError(f"checkpoint: cannot store a state field of type {type(value).__name__}")


_FROM_KIND = {"bool": lambda a: bool(a), "int": lambda a: int(a), "float": lambda a: float(a),
              "array": lambda a: a}


def save_checkpoint(path: str | Path, state: Any, bookkeeping: Mapping[str, Any],
                    *, fingerprint: Mapping[str, Any] | None = None) -> Path:
    """Save a state dataclass and the loop's bookkeeping to ``checkpoint.npz`` atomically.

    Arrays are stored bit for bit (``np.savez``, no pickling); scalar fields
    keep their Python type; ``bookkeeping`` and ``fingerprint`` (the physics
    and numerics the state was made with, checked on resume) must be
    JSON-serialisable (floats round-trip exactly through ``repr``).
    """
    path = Path(path)
    kinds = {f.name: _field_kind(getattr(state, f.name)) for f in dataclasses.fields(state)}
    arrays = {f"state.{name}": np.asarray(getattr(state, name))
              for name, kind in kinds.items() if kind != "none"}
    meta = {"format": _CHECKPOINT_FORMAT, "state_fields": kinds,
            "bookkeeping": dict(bookkeeping),
            "fingerprint": None if fingerprint is None else dict(fingerprint)}
    arrays["meta"] = np.array(json.dumps(meta, allow_nan=True))
    tmp = tmp_name(path)
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    return path


_CHECKPOINT_ADVICE = ("to start the run again from t = 0, delete that file and summary.json "
                      "and run 'capswim run --resume DIR' (or start a new run with --out)")


class CheckpointError(RunDirectoryError):
    """A ``checkpoint.npz`` that cannot be read: ``path`` and ``why``."""

    def __init__(self, path: Path, why: str):
        super().__init__(f"checkpoint {str(path)!r} cannot be read: {why}; {_CHECKPOINT_ADVICE}")
        self.path, self.why = path, why


def _bad_checkpoint(path: Path, why: str) -> CheckpointError:
    return CheckpointError(path, why)


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read back: state fields, the loop's bookkeeping and the
    configuration fingerprint it was made with (None from checkpoints older than it)."""

    fields: dict
    bookkeeping: dict
    fingerprint: dict | None


def read_checkpoint(path: str | Path) -> Checkpoint:
    """Read ``checkpoint.npz`` into a :class:`Checkpoint`.

    Raises :class:`RunDirectoryError` naming the file for anything that is
    not a checkpoint written by :func:`save_checkpoint`: empty, truncated,
    bit-flipped (zip CRC), random or foreign bytes, object arrays (never
    unpickled), missing or malformed metadata.
    """
    path = Path(path)
    try:
        npz = np.load(path, allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise _bad_checkpoint(path, "it is a bare .npy array, not an .npz archive")
        with npz:
            # read every member now: a bit flip shows up as a CRC error of its member
            members = {name: npz[name] for name in npz.files}
    except CheckpointError:
        raise
    except ValueError as exc:     # numpy's own text would advise loading it unsafely: never
        why = ("it holds object arrays (a checkpoint never does; they are not unpickled)"
               if "Object arrays" in str(exc) else "not a NumPy archive (random or foreign bytes)")
        raise _bad_checkpoint(path, why) from None
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        raise _bad_checkpoint(path, f"not a complete NumPy archive ({type(exc).__name__}: "
                                    f"{_first_line(exc)})") from None
    try:
        meta = json.loads(str(members["meta"][()]))
        if not isinstance(meta, dict) or meta.get("format") != _CHECKPOINT_FORMAT:
            raise ValueError(f"unknown checkpoint format "
                             f"{meta.get('format') if isinstance(meta, dict) else meta!r}")
        kinds, book = meta["state_fields"], meta["bookkeeping"]
        if not isinstance(kinds, dict) or not isinstance(book, dict):
            raise ValueError("malformed metadata")
        fields = {}
        for name, kind in kinds.items():
            if kind == "none":
                fields[name] = None
                continue
            value = members[f"state.{name}"]
            if kind != "array" and value.shape != ():
                raise ValueError(f"state field {name} is not a scalar")
            fields[name] = _FROM_KIND[kind](value[()])
        fingerprint = meta.get("fingerprint")
        if fingerprint is not None and not isinstance(fingerprint, dict):
            raise ValueError("malformed fingerprint")
    except (KeyError, ValueError, TypeError, AttributeError) as exc:
        raise _bad_checkpoint(path, f"not a capswim checkpoint ({type(exc).__name__}: "
                                    f"{_first_line(exc)})") from None
    return Checkpoint(fields, book, fingerprint)


def load_checkpoint(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(state_fields, bookkeeping)`` of :func:`read_checkpoint`; build the state with ``State(**state_fields)``."""
    cp = read_checkpoint(path)
    return cp.fields, cp.bookkeeping


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__

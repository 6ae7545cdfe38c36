"""The run directory: what a run writes, how, and how it is read back.

Layout of a run directory (everything opens without capswim)::

    config.toml       the fully resolved configuration (capswim.config)
    summary.json      outcome and provenance; rewritten at every checkpoint
    timeseries.csv    one row per output interval, appended and flushed
    timeseries_columns.csv   unit and meaning of each column of timeseries.csv
    snapshots/snap_NNNNNN.h5   one HDF5 file per snapshot: /capsule, /squirmer
    capsule.xdmf      Xdmf 3 temporal collections over the snapshots
    squirmer.xdmf     (ParaView opens each as a time series)
    checkpoint.npz    the state and the loop's bookkeeping, to resume
    plots/            figures made from the files above (capswim.plots)
    run.log           what the run did (start, resume, checkpoints, warnings)
    .capswim.lock     the writer's lock and pid (capswim.locks): one process writes at a time

Every file that is rewritten is written to a temporary name in the same
folder and moved into place with ``os.replace``, so a killed run leaves
either the old or the new version, never a torn one. The time series is the
exception: it is appended row by row (flushed at every row, fsynced at every
checkpoint), and a resume truncates it to the rows the checkpoint counted.

Snapshot HDF5 layout, per body group (``/capsule``, ``/squirmer``):
``points (N, 3) float64`` (a_s), ``cells (M, 3) int64`` (counter-clockwise
from outside), ``cell_data/<name> (M,) or (M, 3)``, ``point_data/<name> (N,)
or (N, 3)``; file attributes ``time`` (a_s / U0) and ``step``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import shutil
from pathlib import Path
from typing import Any, Iterable, Mapping

import h5py
import numpy as np

__all__ = [
    "RunDirectoryError",
    "CONFIG_FILE", "SUMMARY_FILE", "TIMESERIES_FILE", "TIMESERIES_COLUMNS_FILE", "CHECKPOINT_FILE",
    "SNAPSHOT_DIR", "SNAPSHOT_NAME", "PLOTS_DIR", "LOG_FILE", "LOCK_FILE", "BODIES", "XDMF_FILES",
    "SWEEP_FILE", "CASES_FILE", "RESULTS_FILE", "CRITICAL_FILE", "CASES_DIR", "RUNS_DIR",
    "tmp_name", "atomic_write_text", "write_json", "read_json", "read_json_if_present", "json_safe",
    "create_run_directory",
    "TIMESERIES_COLUMNS", "TimeseriesWriter", "read_timeseries", "read_timeseries_columns",
    "truncate_timeseries",
    "SnapshotRecord", "snapshot_path", "write_snapshot", "read_snapshot", "list_snapshots",
    "remove_snapshots",
    "remove_outputs",
]


class RunDirectoryError(ValueError):
    """A run directory that cannot be used as asked (exists, is missing, or does not match)."""


CONFIG_FILE = "config.toml"
SUMMARY_FILE = "summary.json"
TIMESERIES_FILE = "timeseries.csv"
TIMESERIES_COLUMNS_FILE = "timeseries_columns.csv"
CHECKPOINT_FILE = "checkpoint.npz"
SNAPSHOT_DIR = "snapshots"
PLOTS_DIR = "plots"
LOG_FILE = "run.log"
LOCK_FILE = ".capswim.lock"        # the writer's lock (capswim.locks): never part of the data
#: A request to stop: a run finds it within a second and a step, checkpoints, removes it and
#: ends with ``status = "stopped"`` (resume with ``--resume``); never part of the data.
STOP_FILE = "STOP"
BODIES = ("capsule", "squirmer")
#: ParaView's index of each body's snapshots (capswim.xdmf).
XDMF_FILES = {body: f"{body}.xdmf" for body in BODIES}
#: The name of snapshot ``k`` in :data:`SNAPSHOT_DIR`.
SNAPSHOT_NAME = "snap_{:06d}.h5"

# the files of the studies' directories (capswim.studies), around run directories
SWEEP_FILE = "sweep.toml"          # the effective sweep
CASES_FILE = "cases.csv"           # the plan: name and varied parameters of every case
RESULTS_FILE = "results.csv"       # one row per case (capswim.studies.RESULT_COLUMNS)
CRITICAL_FILE = "critical.json"    # a critical search: bracket, estimate, runs
CASES_DIR = "cases"                # a sweep's run directories, one per case
RUNS_DIR = "runs"                  # a critical search's run directories

_SNAPSHOT_NAME = re.compile("^{}(\\d{{6}}){}$".format(*map(re.escape, SNAPSHOT_NAME.split("{:06d}"))))


# ---------------------------------------------------------------------------
# atomic files
# ---------------------------------------------------------------------------

def tmp_name(path: Path) -> Path:
    """Where :func:`atomic_write_text` (and the checkpoint) writes ``path`` before the rename."""
    return path.with_name(f".{path.name}.tmp")


def _fsync_dir(folder: Path) -> None:
    """Make a rename durable (best effort: not every platform opens folders)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = tmp_name(path)
    with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    return path


def json_safe(obj: Any) -> Any:
    """``obj`` with NumPy scalars and arrays made plain and non-finite floats made None (JSON null)."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, obj: Mapping[str, Any]) -> Path:
    """Write a JSON object atomically (NaN and infinities written as null)."""
    return atomic_write_text(path, json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


def read_json(path: str | Path) -> dict[str, Any]:
    """A JSON file's content. OSError propagates; a file that is not UTF-8 JSON raises
    :class:`RunDirectoryError` naming it."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except UnicodeDecodeError as exc:
        raise RunDirectoryError(f"{str(path)!r} is not JSON: not UTF-8 text ({exc.reason})") from None
    except json.JSONDecodeError as exc:
        raise RunDirectoryError(f"{str(path)!r} is not JSON: {exc}") from None


def read_json_if_present(path: str | Path) -> Any:
    """A JSON file's content, or None when it is missing or unreadable (not written yet,
    or torn): for files that a study reads to decide what is left to do."""
    try:
        return read_json(path)
    except (OSError, RunDirectoryError):
        return None


def _left_by_a_killed_first_write(out: Path) -> bool:
    """Only the temporary ``.config.toml.tmp`` of a run killed during its very first write
    (and the lock file, which never counts)."""
    return [p.name for p in out.iterdir() if p.name != LOCK_FILE] == [tmp_name(Path(CONFIG_FILE)).name]



def create_run_directory(out_dir: str | Path) -> Path:
    """Create a new, empty run directory; refuse an existing non-empty one.

    Raises :class:`RunDirectoryError` when ``out_dir`` exists and is not an
    empty folder (a run directory is never silently overwritten; a folder
    holding only the ``.config.toml.tmp`` of a run killed during its first
    write counts as empty), is a dangling symbolic link, or cannot be made.
    """
    out = Path(out_dir)
    if out.is_symlink() and not out.exists():
        raise RunDirectoryError(f"output directory {str(out)!r} is a dangling symbolic link "
                                f"(to {os.readlink(out)!r}); choose another --out")
    if out.exists() and not out.is_dir():
        raise RunDirectoryError(f"output directory {str(out)!r} exists and is not a directory; "
                                f"choose another --out")
    if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):    # the lock: not data
        if not _left_by_a_killed_first_write(out):
            raise RunDirectoryError(f"output directory {str(out)!r} exists and is not empty; "
                                    f"use --resume {out} to continue that run, or choose another --out")
        tmp_name(out / CONFIG_FILE).unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".capswim-write-test.tmp"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise RunDirectoryError(f"cannot create the output directory {str(out)!r}: "
                                f"{exc.strerror or exc}; choose another --out") from None
    return out


# ---------------------------------------------------------------------------
# time series (CSV, appended)
# ---------------------------------------------------------------------------

_SQUIRMER = "NaN without a squirmer"
_CAPSULE = "NaN without a capsule"

#: The columns of ``timeseries.csv``, in their order: ``name -> (unit, meaning)``.
#: Units are those of docs/model.md section 1 (lengths in a_s, times in a_s/U0,
#: velocities in U0, forces in mu U0 a_s); "1" for a pure number.
TIMESERIES_COLUMNS: Mapping[str, tuple[str, str]] = {
    "t": ("a_s/U0", "simulated time"),
    "x": ("a_s", f"squirmer centre, x ({_SQUIRMER})"),
    "y": ("a_s", "squirmer centre, y"),
    "z": ("a_s", "squirmer centre, z"),
    "ex": ("1", "squirmer orientation e (unit vector), x"),
    "ey": ("1", "squirmer orientation e, y"),
    "ez": ("1", "squirmer orientation e, z"),
    "Ux": ("U0", "squirmer translational velocity U, x"),
    "Uy": ("U0", "squirmer translational velocity U, y"),
    "Uz": ("U0", "squirmer translational velocity U, z"),
    "Ox": ("U0/a_s", "squirmer angular velocity Omega, x"),
    "Oy": ("U0/a_s", "squirmer angular velocity Omega, y"),
    "Oz": ("U0/a_s", "squirmer angular velocity Omega, z"),
    "d_max": ("1", "largest element damage d_e (0 without a capsule)"),
    "w_max": ("mu U0", f"largest damage history w_max_e, energy per reference area ({_CAPSULE})"),
    "min_gap": ("a_s", "smallest distance from a squirmer node to the membrane, measured as the "
                "repulsion does (repulsion.distance: nearest capsule node or surface point; "
                "with \"sphere\", from a capsule node to the squirmer's sphere)"),
    "volume": ("a_s^3", f"volume enclosed by the capsule ({_CAPSULE})"),
    "area": ("a_s^2", "membrane area"),
    "D12": ("1", "Taylor deformation (L - B) / (L + B) in the x-y plane"),
    "cx": ("a_s", "capsule centroid, x"),
    "cy": ("a_s", "capsule centroid, y"),
    "cz": ("a_s", "capsule centroid, z"),
    "inclination_deg": ("deg", "inclination of the long axis in the x-y plane, from x"),
    "volume_change": ("1", "volume / initial volume - 1"),
    "damaged_fraction": ("1", "fraction of the elements with d_e > 0"),
    "repulsion_force": ("mu U0 a_s", "magnitude of the net repulsion on the squirmer"),
    "multiplier": ("U0", "Lagrange multiplier of the squirmer solve's null space (small)"),
    "dt": ("a_s/U0", "the time step that reached this state (at t = 0: the first step)"),
    "surface_gap": ("a_s", "gap between the squirmer's sphere and the capsule's surface (exact "
                    "closest point; negative where they overlap; NaN without both bodies)"),
}


def _write_timeseries_columns(path: Path, columns: Iterable[str]) -> Path:
    """Write ``timeseries_columns.csv`` (``column,unit,meaning``) beside ``path``."""
    import io as _text_io

    buf = _text_io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["column", "unit", "meaning"])
    for c in columns:
        w.writerow([c, *TIMESERIES_COLUMNS.get(c, ("", ""))])
    return atomic_write_text(path.with_name(TIMESERIES_COLUMNS_FILE), buf.getvalue())


def read_timeseries_columns(run_dir: str | Path) -> dict[str, tuple[str, str]]:
    """``timeseries_columns.csv`` of a run directory: ``{column: (unit, meaning)}``, in file order."""
    with open(Path(run_dir) / TIMESERIES_COLUMNS_FILE, newline="", encoding="utf-8") as fh:
        return {r["column"]: (r["unit"], r["meaning"]) for r in csv.DictReader(fh)}

def _format_value(v: Any) -> str:
    """A float written so that it reads back to the same bits (``repr``)."""
    return repr(float(v))


class TimeseriesWriter:
    """Append rows to ``timeseries.csv``: header once, one flushed line per row.

    ``columns`` fixes the header of a new file; an existing file keeps its
    own header (a resumed run) and rows are written in its column order, a
    missing value as ``nan``. The units of the columns
    (:data:`TIMESERIES_COLUMNS`) go to ``timeseries_columns.csv`` beside it
    (written with a new file, and for an older run directory that has none).
    Use as a context manager.
    """

    def __init__(self, path: str | Path, columns: Iterable[str] | None = None):
        self.path = Path(path)
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline="", encoding="utf-8") as fh:
                self.columns = next(csv.reader(fh))
            self._fh = open(self.path, "a", newline="", encoding="utf-8")
        else:
            if columns is None:
                raise ValueError("columns: required to start a new time series")
            self.columns = list(columns)
            self._fh = open(self.path, "w", newline="", encoding="utf-8")
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()
        if not self.path.with_name(TIMESERIES_COLUMNS_FILE).exists():
            _write_timeseries_columns(self.path, self.columns)

    def write_row(self, row: Mapping[str, Any]) -> None:
        """Append one row (``{column: value}``) and flush it to the OS."""
        line = ",".join(_format_value(row.get(c, math.nan)) for c in self.columns)
        self._fh.write(line + "\n")
        self._fh.flush()

    def sync(self) -> None:
        """Flush and fsync (at checkpoints): the rows so far survive a power cut."""
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "TimeseriesWriter":
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


def _timeseries_lines(path: Path) -> tuple[str, list[str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise RunDirectoryError(f"{str(path)!r} is not a capswim time series: "
                                f"not UTF-8 text ({exc.reason})") from None
    lines = text.split("\n")
    header, body = lines[0], lines[1:]
    if not text.endswith("\n") and body:
        body = body[:-1]            # a torn last line (the run was killed mid-write)
    return header, [ln for ln in body if ln]


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``timeseries.csv`` into ``{column: (rows,) float64}`` (a torn last line is dropped)."""
    path = Path(path)
    if path.is_dir():
        path = path / TIMESERIES_FILE
    header, body = _timeseries_lines(path)
    columns = header.split(",")
    rows = [ln.split(",") for ln in body]
    try:
        data = np.array([[float(v) for v in r] for r in rows if len(r) == len(columns)],
                        dtype=float).reshape(-1, len(columns))
    except ValueError as exc:
        raise RunDirectoryError(f"{str(path)!r} is not a capswim time series: {exc}") from None
    return {c: data[:, i].copy() for i, c in enumerate(columns)}


def truncate_timeseries(path: str | Path, n_rows: int) -> None:
    """Keep the header and the first ``n_rows`` rows of a time series (atomic rewrite)."""
    path = Path(path)
    header, body = _timeseries_lines(path)
    if len(body) < n_rows:
        raise RunDirectoryError(f"{str(path)!r} has {len(body)} rows but the checkpoint "
                                f"counted {n_rows}: the run directory is damaged")
    atomic_write_text(path, "\n".join([header, *body[:n_rows]]) + "\n")


# ---------------------------------------------------------------------------
# snapshots (HDF5) and their XDMF indexes
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SnapshotRecord:
    """One snapshot file: its index, path and simulated time."""

    index: int
    path: Path
    time: float


_UNITS = {"points": "a_s", "velocity": "U0", "load": "mu U0 / a_s (force per area on the fluid)",
          "traction": "mu U0 / a_s (force per area on the fluid)", "damage": "1",
          "strain_energy": "mu U0 (energy per reference area)"}


def snapshot_path(run_dir: str | Path, index: int) -> Path:
    return Path(run_dir) / SNAPSHOT_DIR / SNAPSHOT_NAME.format(index)


def write_snapshot(run_dir: str | Path, index: int, *, time: float, step: int,
                   snapshot: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write one snapshot (``sim.snapshot`` output) to ``snapshots/snap_<index>.h5`` atomically.

    ``snapshot`` maps a body name to ``{"points": (N, 3), "cells": (M, 3),
    "cell_data": {name: (M, ...)}, "point_data": {name: (N, ...)}}``.
    """
    path = snapshot_path(run_dir, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    with h5py.File(tmp, "w") as h5:
        h5.attrs["time"] = float(time)
        h5.attrs["step"] = int(step)
        h5.attrs["time_units"] = "a_s / U0"
        for body, data in snapshot.items():
            if body not in BODIES:
                raise ValueError(f"snapshot: unknown body {body!r}, expected one of {BODIES}")
            _write_body(h5.create_group(body), data)
        h5.flush()
    os.replace(tmp, path)
    return path


def _write_body(group: h5py.Group, data: Mapping[str, Any]) -> None:
    points = np.asarray(data["points"], dtype=np.float64)
    cells = np.asarray(data["cells"], dtype=np.int64)
    group.create_dataset("points", data=points).attrs["units"] = _UNITS["points"]
    group.create_dataset("cells", data=cells)
    for kind, n in (("cell_data", len(cells)), ("point_data", len(points))):
        sub = group.create_group(kind)
        for name, values in data.get(kind, {}).items():
            values = np.asarray(values, dtype=np.float64)
            if values.shape[0] != n:
                raise ValueError(f"snapshot: {group.name}/{kind}/{name} has {values.shape[0]} "
                                 f"rows, expected {n}")
            sub.create_dataset(name, data=values).attrs["units"] = _UNITS.get(name, "")


def read_snapshot(path: str | Path) -> dict[str, Any]:
    """Read a snapshot file back: ``{"time", "step", <body>: {"points", "cells", "cell_data", "point_data"}}``."""
    out: dict[str, Any] = {}
    with h5py.File(path, "r") as h5:
        out["time"] = float(h5.attrs["time"])
        out["step"] = int(h5.attrs["step"])
        for body in BODIES:
            if body in h5:
                g = h5[body]
                out[body] = {
                    "points": g["points"][()], "cells": g["cells"][()],
                    "cell_data": {k: v[()] for k, v in g["cell_data"].items()},
                    "point_data": {k: v[()] for k, v in g["point_data"].items()},
                }
    return out


def list_snapshots(run_dir: str | Path) -> list[SnapshotRecord]:
    """The snapshot files of a run directory, by index (temporary files ignored)."""
    folder = Path(run_dir) / SNAPSHOT_DIR
    records = []
    if folder.is_dir():
        for p in folder.iterdir():
            m = _SNAPSHOT_NAME.match(p.name)
            if m:
                with h5py.File(p, "r") as h5:
                    t = float(h5.attrs["time"])
                records.append(SnapshotRecord(int(m.group(1)), p, t))
    return sorted(records, key=lambda r: r.index)


def remove_snapshots(run_dir: str | Path, first_index: int) -> list[Path]:
    """Delete the snapshot files with index >= ``first_index`` (and stray temporary files)."""
    folder = Path(run_dir) / SNAPSHOT_DIR
    removed = []
    if folder.is_dir():
        for p in folder.iterdir():
            m = _SNAPSHOT_NAME.match(p.name)
            if (m and int(m.group(1)) >= first_index) or p.name.endswith(".tmp"):
                p.unlink()
                removed.append(p)
    return removed


def remove_outputs(run_dir: str | Path) -> None:
    """Delete everything a run wrote except ``config.toml`` (restart of a run killed before its first checkpoint)."""
    run_dir = Path(run_dir)
    for name in (SUMMARY_FILE, TIMESERIES_FILE, TIMESERIES_COLUMNS_FILE, CHECKPOINT_FILE,
                 *XDMF_FILES.values()):
        (run_dir / name).unlink(missing_ok=True)
    for folder in (SNAPSHOT_DIR, PLOTS_DIR):
        shutil.rmtree(run_dir / folder, ignore_errors=True)

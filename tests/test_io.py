"""Run-directory I/O: atomic files, the CSV time series, HDF5 snapshots, XDMF, checkpoints."""

from __future__ import annotations

import dataclasses
import json
import math
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from capswim import checkpoints, io, xdmf
from capswim.mesh import icosphere


def leftovers(folder):
    return sorted(p.name for p in folder.rglob("*.tmp"))


# ---------------------------------------------------------------------------
# atomic files, JSON, the directory
# ---------------------------------------------------------------------------

def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.txt"
    io.atomic_write_text(path, "one\n")
    io.atomic_write_text(path, "two\n")
    assert path.read_text() == "two\n" and leftovers(tmp_path) == []


def test_json_is_strict_with_nan_as_null(tmp_path):
    path = io.write_json(tmp_path / "s.json", {"a": math.nan, "b": np.float64(0.1), "c": np.int64(3),
                                               "d": np.array([1.0, np.inf]), "e": {"f": np.bool_(True)}})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": 0.1, "c": 3, "d": [1.0, None], "e": {"f": True}}


def test_run_directory_is_never_overwritten(tmp_path):
    assert io.create_run_directory(tmp_path / "new" / "run").is_dir()
    (tmp_path / "empty").mkdir()
    io.create_run_directory(tmp_path / "empty")                     # an empty folder is fine
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(io.RunDirectoryError, match=r"exists and is not empty; use --resume .*full"):
        io.create_run_directory(tmp_path / "full")
    (tmp_path / "file").write_text("")
    with pytest.raises(io.RunDirectoryError, match="is not a directory"):
        io.create_run_directory(tmp_path / "file")
    assert issubclass(io.RunDirectoryError, ValueError)


# ---------------------------------------------------------------------------
# time series
# ---------------------------------------------------------------------------

def test_timeseries_round_trips_bit_for_bit(tmp_path):
    rng = np.random.default_rng(7)
    values = rng.standard_normal((25, 3)) * 10.0 ** rng.integers(-12, 12, (25, 3))
    values[3, 1] = math.nan
    path = tmp_path / io.TIMESERIES_FILE
    with io.TimeseriesWriter(path, columns=["t", "a", "b"]) as w:
        for row in values[:10]:
            w.write_row(dict(zip(["t", "a", "b"], row)))
        w.sync()
    with io.TimeseriesWriter(path, columns=["ignored"]) as w:    # an existing file keeps its header
        assert w.columns == ["t", "a", "b"]
        for row in values[10:]:
            w.write_row({"b": row[2], "t": row[0], "a": row[1], "extra": 1.0})
        w.write_row({"t": 1.0})                                    # missing values are NaN
    ts = io.read_timeseries(path)
    assert list(ts) == ["t", "a", "b"]
    got = np.column_stack([ts["t"], ts["a"], ts["b"]])
    np.testing.assert_array_equal(got[:25], values)               # NaN == NaN here, exact otherwise
    assert got[25, 0] == 1.0 and np.isnan(got[25, 1:]).all()


def test_timeseries_columns_file_gives_each_column_its_unit(tmp_path):
    """timeseries_columns.csv: one row per column of the header, in its order, with the unit."""
    path = tmp_path / io.TIMESERIES_FILE
    with io.TimeseriesWriter(path, columns=["t", "d_max", "Ux", "min_gap", "new_thing"]) as w:
        w.write_row({"t": 0.0})
    cols = io.read_timeseries_columns(tmp_path)
    assert list(cols) == ["t", "d_max", "Ux", "min_gap", "new_thing"]
    assert [u for u, _ in cols.values()] == ["a_s/U0", "1", "U0", "a_s", ""]
    assert cols["t"][1] == "simulated time"
    # a plain CSV with a header (pandas.read_csv(..., index_col="column") reads it)
    lines = (tmp_path / io.TIMESERIES_COLUMNS_FILE).read_text().splitlines()
    assert lines[0] == "column,unit,meaning" and lines[1] == "t,a_s/U0,simulated time"
    # the time series itself is unchanged: the header and one row
    assert path.read_text().splitlines() == ["t,d_max,Ux,min_gap,new_thing",
                                             "0.0,nan,nan,nan,nan"]
    # an older run directory without the file gets it when its time series is reopened
    (tmp_path / io.TIMESERIES_COLUMNS_FILE).unlink()
    io.TimeseriesWriter(path).close()
    assert list(io.read_timeseries_columns(tmp_path)) == list(cols)


def test_every_declared_column_has_a_unit_and_a_meaning():
    assert len(io.TIMESERIES_COLUMNS) >= 27 and list(io.TIMESERIES_COLUMNS)[0] == "t"
    for name, (unit, meaning) in io.TIMESERIES_COLUMNS.items():
        assert unit and meaning, name


def test_timeseries_truncation_and_torn_lines(tmp_path):
    path = tmp_path / io.TIMESERIES_FILE
    with io.TimeseriesWriter(path, columns=["t", "x"]) as w:
        for k in range(6):
            w.write_row({"t": 0.1 * k, "x": k})
    with open(path, "a") as fh:
        fh.write("0.6,6")                                          # a torn last line (killed mid-write)
    assert len(io.read_timeseries(path)["t"]) == 6
    io.truncate_timeseries(path, 4)
    ts = io.read_timeseries(path)
    np.testing.assert_array_equal(ts["x"], [0.0, 1.0, 2.0, 3.0])
    assert path.read_text().endswith("3.0\n")
    with pytest.raises(io.RunDirectoryError, match="has 4 rows but the checkpoint counted 5"):
        io.truncate_timeseries(path, 5)
    with pytest.raises(ValueError, match="columns"):
        io.TimeseriesWriter(tmp_path / "new.csv")


# ---------------------------------------------------------------------------
# snapshots and XDMF
# ---------------------------------------------------------------------------

def fake_snapshot(k: int, rng) -> dict:
    cap, sq = icosphere(1, 4.0), icosphere(0, 1.0)
    return {
        "capsule": {"points": cap.nodes * (1.0 + 0.01 * k), "cells": cap.faces,
                    "cell_data": {"damage": rng.random(cap.n_faces), "strain_energy": rng.random(cap.n_faces)},
                    "point_data": {"velocity": rng.standard_normal((cap.n_nodes, 3)),
                                   "load": rng.standard_normal((cap.n_nodes, 3))}},
        "squirmer": {"points": sq.nodes + [0.1 * k, 2.0, 0.0], "cells": sq.faces,
                     "point_data": {"velocity": rng.standard_normal((sq.n_nodes, 3)),
                                    "traction": rng.standard_normal((sq.n_nodes, 3))}},
    }


def write_series(run_dir, n, rng):
    snaps, times = [], []
    for k in range(n):
        snaps.append(fake_snapshot(k, rng))
        times.append(0.25 * k + 0.1)
        io.write_snapshot(run_dir, k, time=times[-1], step=10 * k, snapshot=snaps[-1])
        xdmf.write_xdmf(run_dir)
    return snaps, times


def test_snapshot_round_trip(tmp_path):
    snap = fake_snapshot(0, np.random.default_rng(1))
    path = io.write_snapshot(tmp_path, 3, time=0.5, step=7, snapshot=snap)
    assert path.name == "snap_000003.h5" and leftovers(tmp_path) == []
    back = io.read_snapshot(path)
    assert back["time"] == 0.5 and back["step"] == 7
    for body in ("capsule", "squirmer"):
        np.testing.assert_array_equal(back[body]["points"], snap[body]["points"])
        np.testing.assert_array_equal(back[body]["cells"], snap[body]["cells"])
        for kind in ("cell_data", "point_data"):
            assert set(back[body][kind]) == set(snap[body].get(kind, {}))
            for name, v in snap[body].get(kind, {}).items():
                np.testing.assert_array_equal(back[body][kind][name], v)
    bad = fake_snapshot(0, np.random.default_rng(1))
    bad["capsule"]["cell_data"]["damage"] = np.zeros(5)
    with pytest.raises(ValueError, match="capsule/cell_data/damage has 5 rows, expected 80"):
        io.write_snapshot(tmp_path, 4, time=0.0, step=0, snapshot=bad)
    with pytest.raises(ValueError, match="unknown body 'tube'"):
        io.write_snapshot(tmp_path, 5, time=0.0, step=0, snapshot={"tube": snap["capsule"]})


def test_xdmf_reads_back_every_step_with_meshio(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    snaps, times = write_series(tmp_path, 4, rng)
    monkeypatch.chdir(tmp_path.parent)                # relative HDF5 paths resolve beside the XDMF file
    for body in ("capsule", "squirmer"):
        path = tmp_path / f"{body}.xdmf"
        with meshio.xdmf.TimeSeriesReader(path) as reader:
            points, cells = reader.read_points_cells()
            np.testing.assert_array_equal(points, snaps[0][body]["points"])
            assert cells[0].type == "triangle"
            np.testing.assert_array_equal(cells[0].data, snaps[0][body]["cells"])
            assert reader.num_steps == 4
            for k in range(reader.num_steps):
                t, point_data, cell_data = reader.read_data(k)
                assert t == times[k]
                assert set(point_data) == set(snaps[k][body]["point_data"])
                for name, v in snaps[k][body]["point_data"].items():
                    np.testing.assert_array_equal(point_data[name], v)
                for name, v in snaps[k][body].get("cell_data", {}).items():
                    np.testing.assert_array_equal(cell_data[name][0], v)
        # every step carries its own (moving) geometry
        root = ET.parse(path).getroot()
        grids = root.find("Domain/Grid").findall("Grid")
        assert [g.find("Time").get("Value") for g in grids] == [repr(t) for t in times]
        for k, g in enumerate(grids):
            ref = g.find("Geometry/DataItem").text.strip()
            assert ref == f"snapshots/snap_{k:06d}.h5:/{body}/points"
            centers = {a.get("Name"): a.get("Center") for a in g.findall("Attribute")}
            assert centers == {**{n: "Node" for n in snaps[k][body]["point_data"]},
                               **{n: "Cell" for n in snaps[k][body].get("cell_data", {})}}


def test_remove_snapshots_and_rewrite_xdmf(tmp_path):
    write_series(tmp_path, 5, np.random.default_rng(4))
    (tmp_path / io.SNAPSHOT_DIR / ".snap_000005.h5.tmp").write_bytes(b"torn")
    removed = io.remove_snapshots(tmp_path, 3)
    assert sorted(p.name for p in removed) == [".snap_000005.h5.tmp", "snap_000003.h5", "snap_000004.h5"]
    assert [r.index for r in io.list_snapshots(tmp_path)] == [0, 1, 2]
    xdmf.write_xdmf(tmp_path)
    with meshio.xdmf.TimeSeriesReader(tmp_path / "capsule.xdmf") as reader:
        assert reader.num_steps == 3
    io.remove_snapshots(tmp_path, 0)
    assert xdmf.write_xdmf(tmp_path) == [] and not (tmp_path / "capsule.xdmf").exists()


# ---------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _State:
    t: float
    step: int
    nodes: np.ndarray
    rotation: np.ndarray | None
    flag: bool


def test_checkpoint_round_trips_bit_for_bit(tmp_path):
    rng = np.random.default_rng(11)
    state = _State(t=0.1 + 0.2, step=150, nodes=rng.standard_normal((42, 3)), rotation=None, flag=True)
    book = {"next_output": 7, "t_rupture": None, "min_gap": 1 / 3, "wall_seconds": 12.5}
    path = checkpoints.save_checkpoint(tmp_path / io.CHECKPOINT_FILE, state, book)
    checkpoints.save_checkpoint(path, state, book)                          # overwriting is atomic
    assert leftovers(tmp_path) == []
    fields, book_back = checkpoints.load_checkpoint(path)
    back = _State(**fields)
    assert back.t == state.t and type(back.t) is float and back.step == 150 and type(back.step) is int
    assert back.rotation is None and back.flag is True
    np.testing.assert_array_equal(back.nodes, state.nodes)
    assert back.nodes.dtype == np.float64 and book_back == book


def test_checkpoint_refuses_an_unknown_format(tmp_path):
    path = tmp_path / io.CHECKPOINT_FILE
    np.savez(path, meta=np.array(json.dumps({"format": 99})))
    with pytest.raises(io.RunDirectoryError, match="unknown checkpoint format 99"):
        checkpoints.load_checkpoint(path)
    with pytest.raises(TypeError, match="cannot store a state field of type list"):
        checkpoints.save_checkpoint(path, _State(0.0, 0, [1, 2], None, False), {})

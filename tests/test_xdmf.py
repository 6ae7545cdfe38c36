"""The XDMF indexes: appending one grid per snapshot equals the full rescan, costs one file open
whatever the number of earlier snapshots, and stays right after a rollback and a resume."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from capswim import io, xdmf
from test_io import fake_snapshot

BODIES = ("capsule", "squirmer")


def indexes(run_dir) -> dict[str, str]:
    return {b: (run_dir / f"{b}.xdmf").read_text() for b in BODIES if (run_dir / f"{b}.xdmf").exists()}


def rescanned(run_dir, tmp_path) -> dict[str, str]:
    """The indexes the full rescan writes for a copy of ``run_dir``."""
    copy = tmp_path / "rescan"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(run_dir, copy)
    for p in copy.glob("*.xdmf"):
        p.unlink()
    xdmf.write_xdmf(copy)
    return indexes(copy)


def append_series(run_dir, first, n, rng):
    for k in range(first, first + n):
        io.write_snapshot(run_dir, k, time=0.25 * k + 0.1, step=10 * k, snapshot=fake_snapshot(k, rng))
        xdmf.append_xdmf(run_dir, k)


@pytest.fixture
def opens(monkeypatch):
    """The snapshot files h5py opens (a list that grows)."""
    opened, real = [], h5py.File

    def counting(name, *args, **kw):
        opened.append(str(name))
        return real(name, *args, **kw)

    monkeypatch.setattr(h5py, "File", counting)
    return opened


def test_appended_index_equals_the_full_rescan(tmp_path):
    run = tmp_path / "run"
    append_series(run, 0, 7, np.random.default_rng(5))
    got = indexes(run)
    assert set(got) == set(BODIES) and got == rescanned(run, tmp_path)
    assert got["capsule"].count("<Grid Name=\"capsule_") == 7


def test_appending_opens_only_the_new_snapshot(tmp_path, opens):
    run = tmp_path / "run"
    rng = np.random.default_rng(6)
    per_append = []
    for k in range(12):
        io.write_snapshot(run, k, time=0.1 * k, step=k, snapshot=fake_snapshot(k, rng))
        del opens[:]
        xdmf.append_xdmf(run, k)
        per_append.append(list(opens))
    assert all(o == [str(io.snapshot_path(run, k))] for k, o in enumerate(per_append)), per_append
    del opens[:]
    xdmf.write_xdmf(run)                           # the simple twin opens every file (and lists them)
    assert len(opens) >= 12


def test_rollback_and_resume_keep_the_index_equal_to_the_rescan(tmp_path, opens):
    run = tmp_path / "run"
    rng = np.random.default_rng(7)
    append_series(run, 0, 6, rng)
    io.remove_snapshots(run, 4)                    # a resume from a checkpoint that counted 4 snapshots
    del opens[:]
    xdmf.sync_xdmf(run, 4)
    assert len(opens) <= 1                         # the first snapshot, for its bodies
    assert indexes(run) == rescanned(run, tmp_path)
    assert indexes(run)["squirmer"].count("<Grid Name=\"squirmer_") == 4
    append_series(run, 4, 3, rng)                  # the resumed run goes on appending
    assert indexes(run) == rescanned(run, tmp_path)
    assert indexes(run)["capsule"].count("<Grid Name=\"capsule_") == 7


@pytest.mark.parametrize("damage", ["missing", "torn", "later"])
def test_a_missing_or_stale_index_is_rebuilt_by_the_rescan(tmp_path, damage):
    run = tmp_path / "run"
    rng = np.random.default_rng(8)
    append_series(run, 0, 4, rng)
    before = (run / "capsule.xdmf").read_text()
    if damage == "missing":
        (run / "capsule.xdmf").unlink()
    elif damage == "torn":
        (run / "capsule.xdmf").write_text(before[: len(before) // 2])
    else:                                           # snapshots 2, 3 dropped, their grids still listed
        io.remove_snapshots(run, 2)
    first = 4 if damage != "later" else 2
    # on resume: sync rebuilds; without it, the next append does
    append_series(run, first, 1, rng)
    assert indexes(run) == rescanned(run, tmp_path)
    io.remove_snapshots(run, first + 1)
    if damage == "missing":
        (run / "squirmer.xdmf").unlink()
    xdmf.sync_xdmf(run, first + 1)
    assert indexes(run) == rescanned(run, tmp_path)


def test_a_crash_while_appending_leaves_the_previous_index(tmp_path, monkeypatch):
    run = tmp_path / "run"
    rng = np.random.default_rng(9)
    append_series(run, 0, 3, rng)
    before = indexes(run)
    io.write_snapshot(run, 3, time=9.0, step=30, snapshot=fake_snapshot(3, rng))

    def killed(src, dst):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(io.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        xdmf.append_xdmf(run, 3)
    monkeypatch.undo()
    assert indexes(run) == before
    io.remove_snapshots(run, 3)                      # the resume drops snapshot 3 (not checkpointed)
    xdmf.sync_xdmf(run, 3)
    assert indexes(run) == before == rescanned(run, tmp_path)

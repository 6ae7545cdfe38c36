"""What the test modules share: the cheap cases and the fixtures around them.

- :data:`CHEAP_SHEAR_CASE` (fixture ``cheap_shear_case``): a capsule alone in
  shear on a 42-node mesh, 0.5 time units (50 steps of 0.01), about a second
  a run. Damage starts at once (damage_threshold = 0) and a low rupture level
  makes the state depend on Ca: at t = 0.5, d_max is about 0.03, 0.05, 0.07,
  0.08 for Ca = 0.05, 0.1, 0.2, 0.3, so Ca_0 lies between 0.1 and 0.2. The
  real sweeps and critical searches run it.
- :data:`TINY_RUN` (fixture ``tiny_run``): ``section.key=value`` overrides for
  the run loop's tests (coarsest meshes, dt = 0.01 to t = 1).
- ``dask_client``: two local worker processes, as ``capswim sweep --workers 2``
  opens them, for the whole session; a task whose worker died once is failed.
- ``no_plots``: ``capswim.plots.plot_run`` replaced by a no-op (plotting
  dominates the time of a fake run; the plot tests keep it).
- ``fake_knobs``: the FAKESIM_* variables of tests/fakesim.py cleared, so that
  each test sets only those it means.

Markers (pyproject.toml): ``e2e`` for the slow end-to-end tests (a fresh
virtual environment, the paper preset, SIGKILL of real processes, real
sweeps): selected by default and by CI, left out of a quick local run with
``-m "not slow and not e2e"``; ``slow`` for the long refinement studies, run on
demand with ``-m slow``.
"""

from __future__ import annotations

import pytest

CHEAP_SHEAR_CASE = """\
[capsule]
mesh_level = 1
damage_threshold = 0.0
damage_hardening = 1.0
rupture_damage = 0.06
[squirmer]
enabled = false
[flow]
kind = "shear"
shear_rate = 1.0
[run]
dt = 0.01
t_end = 0.5
output_interval = 0.05
snapshot_interval = 0.25
checkpoint_interval = 0.1
"""

TINY_RUN = ("capsule.mesh_level=1", "squirmer.mesh_level=0", "run.dt=0.01", "run.t_end=1.0",
            "run.output_interval=0.05", "run.snapshot_interval=0.25",
            "run.checkpoint_interval=0.5")

FAKESIM_KNOBS = ("FAKESIM_RATE", "FAKESIM_FAIL_AT_STEP", "FAKESIM_KILL_AT_STEP", "FAKESIM_SLEEP",
                 "FAKESIM_BREATHE")


@pytest.fixture
def cheap_shear_case() -> str:
    return CHEAP_SHEAR_CASE


@pytest.fixture
def tiny_run() -> list[str]:
    return list(TINY_RUN)


@pytest.fixture(scope="session")
def dask_client():
    import dask
    import distributed  # noqa: F401 - loads its config: dask.config.set must not create it

    from capswim.studies import open_client

    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            open_client(workers=2) as client:
        yield client


@pytest.fixture
def no_plots(monkeypatch):
    import capswim.plots

    monkeypatch.setattr(capswim.plots, "plot_run", lambda run_dir: [])


@pytest.fixture
def fake_knobs(monkeypatch):
    for var in FAKESIM_KNOBS:
        monkeypatch.delenv(var, raising=False)

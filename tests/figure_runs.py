"""Tiny real run directories for the figure and movie tests.

The run loop of :func:`capswim.run.run` drives the fake problem of
tests/fakesim.py (the same as the run-loop tests: TINY_RUN meshes and step),
so every file is what a run writes; FAKESIM_RATE = 3 makes the damage
``d_max(t) = (3 t g - Y_D/G_s) / (Y_C/G_s)`` reach the rupture level at
t = 0.67, with one snapshot every 0.1.
"""

from __future__ import annotations

import os
from pathlib import Path

import fakesim
from conftest import TINY_RUN
from capswim.config import load_config
from capswim.run import run

RUPTURING = ("run.snapshot_interval=0.1",)


def tiny_run(out: Path, *extra: str, rate: float = 3.0):
    """Run the fake problem into ``out`` (its plots left out); returns the run result."""
    import capswim.plots

    saved, env = capswim.plots.plot_run, os.environ.get("FAKESIM_RATE")
    capswim.plots.plot_run = lambda run_dir: []
    os.environ["FAKESIM_RATE"] = str(rate)
    try:
        cfg = load_config(overrides=[*TINY_RUN, *RUPTURING, *extra])
        return run(cfg, out, make_problem=fakesim.make_problem, progress=False)
    finally:
        capswim.plots.plot_run = saved
        if env is None:
            os.environ.pop("FAKESIM_RATE", None)
        else:
            os.environ["FAKESIM_RATE"] = env

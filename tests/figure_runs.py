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


# ---------------------------------------------------------------------------
# axis labels against docs/config.md
# ---------------------------------------------------------------------------

import re  # noqa: E402

CONFIG_DOC = Path(__file__).resolve().parents[1] / "docs" / "config.md"
_TEX = {r"\dot\gamma": "gammadot", r"\mu": "mu", r"\beta": "beta", r"\theta": "theta",
        r"\omega": "omega", r"\alpha": "alpha", r"\gamma": "gamma"}
#: Axis labels that name no quantity with a unit (the critical plot's rows).
PLAIN_LABELS = {"round of the search (0: end points)", "batch started in (0: end points)", ""}


def config_rows() -> dict[str, tuple[str, list[str]]]:
    """``{"section.key": (meaning, units)}`` from the key tables of docs/config.md (columns
    key, meaning, type, unit, default, allowed; ``units`` the code spans of the unit cell)."""
    rows, section = {}, None
    for line in CONFIG_DOC.read_text().splitlines():
        head = re.match(r"## `\[(\w+)\]`", line)
        if head:
            section = head.group(1)
        row = re.match(r"\| `(\w+)` \| (.*?) \| [^|]* \| ([^|]*) \| ", line)
        if section and row:
            rows[f"{section}.{row.group(1)}"] = (row.group(2), re.findall(r"`([^`]*)`", row.group(3)))
    return rows


def plain(text: str) -> str:
    """TeX and docs text alike: symbols spelled out, no spaces, $, braces, _, \\ or `."""
    for tex, word in _TEX.items():
        text = text.replace(tex, word)
    return re.sub(r"[\s${}_\\`]", "", text)


def split_label(label: str) -> tuple[str, str | None]:
    """``(quantity, unit)`` of an axis label ``"quantity (unit)"``; unit None without one."""
    m = re.fullmatch(r"(.*?)\s*\(([^()]*)\)", label)
    return (m.group(1), m.group(2)) if m else (label, None)


def config_label_problem(key: str, label: str, rows: dict[str, tuple]) -> str | None:
    """What is wrong with ``label`` as the axis label of the configuration key ``key``
    against its row of docs/config.md; None when it agrees (same unit, or none for both;
    its symbol or expression in the row, or the key's own name)."""
    if key not in rows:
        return f"{key}: no row in docs/config.md"
    meaning, units = rows[key]
    units = [plain(u) for u in units]
    quantity, unit = split_label(label)
    if unit is None and units:
        return f"{key}: label {label!r} has no unit, docs/config.md gives {units}"
    if unit is not None and not (plain(unit) in units or (unit == "deg" and key.endswith("_deg"))):
        return f"{key}: unit {unit!r} of {label!r} is not the documented {units or 'none'}"
    maths = re.findall(r"\$([^$]*)\$", quantity)
    if maths:
        symbol = plain(maths[-1].split("=")[-1])
        if symbol not in plain(meaning) and symbol != plain(key.rsplit(".", 1)[-1]):
            return f"{key}: {maths[-1]!r} of {label!r} is not in docs/config.md ({meaning!r})"
    return None


def quantity_label_problem(name: str, label: str) -> str | None:
    """What is wrong with ``label`` for the time-series column ``name`` (its unit in
    ``capswim.io.TIMESERIES_COLUMNS``, "1" for none); None when it agrees."""
    from capswim import io

    unit = io.TIMESERIES_COLUMNS[name][0]
    _, given = split_label(label)
    if (given is None) != (unit == "1") or (given is not None and plain(given) != plain(unit)):
        return f"{name}: label {label!r}, unit {unit!r} in timeseries_columns.csv"
    return None


def undocumented_labels(fig) -> list[str]:
    """The axis labels of ``fig`` (colour bars left out) that are neither a configuration
    key's label nor a time-series column's (:mod:`capswim.plots.drawing`) nor plain."""
    from capswim.plots import drawing

    known = {drawing.axis_label(k) for k in config_rows()} | set(drawing._QUANTITIES.values())
    labels = [lab for ax in fig.axes if ax.get_label() != "<colorbar>"
              for lab in (ax.get_xlabel(), ax.get_ylabel())]
    return [lab for lab in labels if lab not in known | PLAIN_LABELS]

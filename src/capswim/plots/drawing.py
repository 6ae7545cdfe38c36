"""What every figure shares: styles, axis labels with units, figures, saving, the damage colours.

Also the tolerant readers of run directories that figures of many runs use
(a run not started yet has no time series: it is left out, not an error).

Units (docs/model.md section 1): lengths in a_s, time in a_s/U0,
Ca = mu U0/G_s, beta = B2/B1, theta in degrees, A_m in mu a_s^2 U0, omega_m
in U0/a_s. Figures are made with the object-oriented API (no pyplot, no
global state), so plotting works headless and from worker threads.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import io
from ..tomlfile import read_toml

__all__ = [
    "STATE_STYLE", "FORMATS", "MAX_LINES", "axis_label", "quantity_label", "symbol", "state_of",
    "new_figure", "save_figure", "colors", "state_handles",
    "damage_of", "view_towards_damage",
    "opposite_view", "cross_section", "field_directions",
    "run_config", "config_value", "rupture_level", "timeseries",
]

#: Marker, colour and legend text of each final state (and of runs without one).
STATE_STYLE: dict[str, dict[str, Any]] = {
    "undamaged": dict(marker="o", color="#1f77b4", label="undamaged"),
    "damaged": dict(marker="s", color="#ff7f0e", label="damaged"),
    "ruptured": dict(marker="X", color="#d62728", label="ruptured"),
    "failed": dict(marker="x", color="#555555", label="run failed"),
    "stopped": dict(marker="v", color="#999999", label="stopped (no longer needed)"),
    "pending": dict(marker=".", color="#bbbbbb", label="not run yet"),
}

_LABELS = {
    "capsule.Ca": r"$Ca = \mu U_0 / G_s$",
    "squirmer.beta": r"$\beta = B_2 / B_1$",
    "squirmer.theta_deg": r"incidence angle $\theta$ (deg)",
    "field.amplitude": r"$A_m$ ($\mu a_s^2 U_0$)",
    "field.omega": r"$\omega_m$ ($U_0 / a_s$)",
    "field.t_on": r"$t_{on}$ ($a_s / U_0$)",
    "flow.shear_rate": r"$\dot\gamma$ ($U_0 / a_s$)",
    "capsule.damage_threshold": r"$Y_D / G_s$",
    "capsule.damage_hardening": r"$Y_C / G_s$",
    "capsule.radius": r"$a_c$ ($a_s$)",
    "capsule.bending": r"$E_b / (G_s a_s^2)$",
    "capsule.mesh_level": "capsule mesh level",
    "squirmer.B1": r"$B_1$ ($U_0$)",
    "repulsion.alpha1": r"$\alpha_1$",
    "repulsion.alpha2": r"$\alpha_2$ ($1/a_s$)",
}
#: Axis labels of the time-series quantities (units as in ``capswim.io.TIMESERIES_COLUMNS``).
_QUANTITIES = {
    "t": r"$t$ ($a_s / U_0$)",
    "x": r"$x$ ($a_s$)", "y": r"$y$ ($a_s$)", "z": r"$z$ ($a_s$)",
    "d_max": r"$d_{max}$",
    "w_max": r"$w_{max}$ ($\mu U_0$)",
    "min_gap": r"min_gap ($a_s$)",
    "surface_gap": r"surface gap ($a_s$)",
}
_SYMBOLS = {"capsule.Ca": "Ca", "squirmer.beta": r"\beta", "squirmer.theta_deg": r"\theta",
            "field.amplitude": "A_m", "field.omega": r"\omega_m"}
#: The file formats every figure is saved in.
FORMATS = ("png", "pdf")
#: At most this many runs get a line (and a legend entry) in a figure of several runs.
MAX_LINES = 12
#: Colour map of the element damage d_e, drawn from 0 to 1.


def axis_label(key: str) -> str:
    """Axis label with units for a ``section.key`` parameter."""
    return _LABELS.get(key, key)


def quantity_label(name: str) -> str:
    """Axis label with units of a ``timeseries.csv`` column (``t``, ``x``, ``d_max``, ...)."""
    return _QUANTITIES.get(name, name)


def symbol(key: str) -> str:
    """TeX symbol of a ``section.key`` parameter (its last part when it has none)."""
    return _SYMBOLS.get(key, key.rsplit(".", 1)[-1].replace("_", r"\_"))


def state_of(row: Mapping) -> str:
    """The style key of a results row: its final state when it completed, else "failed",
    "stopped" (a run a critical search stopped) or "pending"."""
    if row.get("status") == "completed" and row.get("state") in STATE_STYLE:
        return row["state"]
    if row.get("status") in ("failed", "stopped"):
        return row["status"]
    return "pending"


# ---------------------------------------------------------------------------
# figures and files
# ---------------------------------------------------------------------------

def new_figure(ncols=1, nrows=1, *, size=(4.8, 3.8), **kw):
    """A constrained-layout Figure of ``nrows x ncols`` panels, each ``size`` inches;
    returns ``(fig, axes)`` with ``axes`` always 2-d."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def save_figure(fig, base: str | Path, formats: Sequence[str] = FORMATS) -> list[Path]:
    """Save ``fig`` as ``<base>.png`` (150 dpi), ``<base>.pdf``, ...; return the paths.

    ``base`` is a path without extension (a dot in its name is kept); its
    folder is created. Each file is written beside its name and renamed
    (:func:`capswim.io.tmp_name`), so an interrupted save leaves the previous
    figure, not half a file.
    """
    base = Path(base)
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in formats:
        path = base.with_name(f"{base.name}.{ext}")
        tmp = io.tmp_name(path)
        try:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight")
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        paths.append(path)
    return paths


def colors(n: int):
    """``n`` colours along viridis, one per run."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(0.9 * i / max(1, n - 1)) for i in range(n)]


def state_handles(states: Iterable[str]):
    """Legend handles, one per state, in the styles of :data:`STATE_STYLE`."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], ls="", marker=STATE_STYLE[s]["marker"], color=STATE_STYLE[s]["color"],
                   markeredgecolor="black", markeredgewidth=0.5, markersize=9,
                   label=STATE_STYLE[s]["label"]) for s in states]


# ---------------------------------------------------------------------------
# the damage on the membrane
# ---------------------------------------------------------------------------

def damage_of(body: Mapping[str, Any]) -> np.ndarray:
    """The element damage ``(M,)`` of a snapshot body (``cell_data/damage``)."""
    cell = body.get("cell_data", {})
    for name in ("damage", "d"):
        if name in cell:
            return np.asarray(cell[name], dtype=float).reshape(-1)
    raise ValueError("snapshot: the capsule has no cell_data/damage")


def view_towards_damage(points: np.ndarray, cells: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """Matplotlib ``(elev, azim)`` in degrees that look at the most damaged element
    from outside (the default view (20, -60) when nothing is damaged)."""
    if not np.any(d > 0):
        return 20.0, -60.0
    hot = points[cells[int(np.argmax(d))]].mean(axis=0) - points.mean(axis=0)
    return (math.degrees(math.atan2(hot[2], math.hypot(hot[0], hot[1]))),
            math.degrees(math.atan2(hot[1], hot[0])))


def opposite_view(elev: float, azim: float) -> tuple[float, float]:
    """The view from the other side: ``(-elev, azim + 180)`` (degrees, azim in (-180, 180])."""
    return -elev, (azim + 360.0) % 360.0 - 180.0


def cross_section(points: np.ndarray, cells: np.ndarray, *, axis: int, level: float) -> np.ndarray:
    """The intersection of a triangle mesh with the plane ``x[axis] = level``, as segments.

    points (N, 3), cells (M, 3). Returns ``(K, 2, 2)``: K segments, each two
    end points in the plane's coordinates (the two other axes, in order),
    one per triangle that the plane cuts. A vertex on the plane counts as
    above it (so an edge in the plane is drawn once, and a triangle that only
    touches the plane at a vertex gives no segment).
    """
    s = points[:, axis] - level
    s = np.where(s == 0.0, np.finfo(float).tiny, s)
    others = [k for k in range(3) if k != axis]
    tri_s, tri_p = s[cells], points[cells][:, :, others]          # (M, 3), (M, 3, 2)
    ends = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        sa, sb = tri_s[:, a], tri_s[:, b]
        cut = sa * sb < 0.0
        w = np.where(cut, sa / np.where(cut, sa - sb, 1.0), 0.0)[:, None]
        ends.append((cut, tri_p[:, a] + w * (tri_p[:, b] - tri_p[:, a])))
    cuts = np.stack([c for c, _ in ends], axis=1)                   # (M, 3): two per cut triangle
    pts = np.stack([q for _, q in ends], axis=1)                    # (M, 3, 2)
    hit = cuts.sum(axis=1) == 2
    segs = pts[hit][cuts[hit]].reshape(-1, 2, 2)
    tiny = 1e-12 * max(1.0, float(np.abs(points).max(initial=0.0)))
    return segs[np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) > tiny]   # not a vertex alone


def field_directions(cfg: Mapping, t: np.ndarray) -> np.ndarray | None:
    """Unit field direction b(t) of a run's configuration, ``(T, 3)`` (zero before
    ``field.t_on``; docs/model.md section 6), or None without a field."""
    kind = config_value(cfg, "field.kind")
    if kind not in ("static", "rotating"):
        return None
    from .. import fields

    t_on = float(config_value(cfg, "field.t_on") or 0.0)
    if kind == "static":
        proto = fields.StaticField(1.0, tuple(config_value(cfg, "field.direction")), t_on)
    else:
        proto = fields.RotatingField(1.0, float(config_value(cfg, "field.omega")), t_on)
    return np.array([proto(float(s)) for s in np.atleast_1d(t)]).reshape(-1, 3)


# ---------------------------------------------------------------------------
# tolerant readers of run directories
# ---------------------------------------------------------------------------

def run_config(run_dir: Path) -> dict:
    """A run's ``config.toml`` as a nested dict; ``{}`` when it has none (yet). Raises
    ValueError naming the file when it is there but cannot be read or is not TOML (a
    figure drawn with the defaults instead would be silently wrong)."""
    path = Path(run_dir) / io.CONFIG_FILE
    if not (path.exists() or path.is_symlink()):
        return {}
    return read_toml(path, f"config file {str(path)!r}")


def config_value(cfg: Mapping, key: str) -> Any:
    """``cfg[section][key]`` for ``key = "section.key"``; None when absent."""
    for part in key.split("."):
        if not isinstance(cfg, Mapping) or part not in cfg:
            return None
        cfg = cfg[part]
    return cfg


def rupture_level(cfg: Mapping) -> float:
    """A run's ``capsule.rupture_damage`` (``cfg`` its config.toml as a dict), or the key's
    default where the file does not say."""
    from ..config import DEFAULTS

    value = config_value(cfg, "capsule.rupture_damage")
    return float(DEFAULTS["capsule"]["rupture_damage"] if value is None else value)


def timeseries(run_dir: Path) -> dict[str, np.ndarray] | None:
    """A run's time series (:func:`capswim.io.read_timeseries`); None when it has no rows yet."""
    path = Path(run_dir) / io.TIMESERIES_FILE
    if not path.exists():
        return None
    data = io.read_timeseries(path)
    return data if len(data.get("t", ())) else None

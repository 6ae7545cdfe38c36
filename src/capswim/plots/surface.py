"""Damage maps: the membrane coloured by damage, seen along an axis or obliquely, on 2-d axes.

The colour scale (:class:`DamageScale`) separates undamaged elements (a neutral
grey, darker and bluer as ``w_max / Y_D`` nears the onset 1, so that an
undamaged run shows how close it came) from damaged ones (yellow to dark red, ``d`` from 0
to ``d_top``, fitted to the run's ``d_max``); its colour bar marks the onset
and the rupture level ``capsule.rupture_damage``. The damaged patch
(``d > 0``) is outlined.

Views (:data:`VIEWS`, :func:`oblique_view`) project the surfaces orthographically
on the screen plane; the triangles are shaded (Lambert) and drawn far to
near, so that the surfaces are opaque. ``"xy"`` looks from +z (x right, y
up), ``"yz"`` from +x (y right, z up), as in the reference work's figures;
the oblique view is a cutaway: the near half of the capsule is left out and
its far wall is seen from inside, with the squirmer solid in front of it. In
the two axis views the squirmer, inside the opaque capsule, is drawn as its
dashed outline. The swimming direction ``e`` is an arrow from the squirmer
centre in every view. Lengths in a_s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..membrane import RUPTURE_DAMAGE

__all__ = ["DamageScale", "damage_scale", "VIEWS", "View", "oblique_view", "draw_view",
           "damage_scale_bar", "w_ratio_of", "patch_edges", "UNDAMAGED_GREYS", "map_views",
           "draw_damage_maps", "run_scale", "orientation_at", "draw_arrow"]

#: Colours of an undamaged element at ``w_max / Y_D`` = 0 (a neutral light grey) and just
#: below 1 (a darker blue-grey): blue never exceeds red in them, and red exceeds blue by far
#: in every damaged colour.
UNDAMAGED_GREYS = ((0.86, 0.86, 0.86), (0.42, 0.50, 0.62))
_DAMAGED = ("#fde725", "#f9a620", "#e8590c", "#b3001b", "#5c0011")   # d from 0+ to d_top
_PATCH = "#00a5cf"                                                     # patch outline
_SQUIRMER = "#3a6ea5"


@dataclasses.dataclass(frozen=True)
class DamageScale:
    """The damage colour scale of a figure: ``d`` in (0, d_top], ``w_max / Y_D`` in [0, 1).

    d_top: top of the damage range (>= the run's d_max; 1 at most);
    rupture: ``capsule.rupture_damage``. A scalar ``s`` in [-1, 1] runs the bar:
    ``s = w_max / Y_D - 1`` below the onset, ``s = d / d_top`` above it.
    """

    d_top: float
    rupture: float = RUPTURE_DAMAGE

    def scalar(self, d: np.ndarray, ratio: np.ndarray | None) -> np.ndarray:
        """``s`` of each element (undamaged without a ratio: ``s = -1``, the lightest grey)."""
        d = np.asarray(d, dtype=float)
        below = -1.0 if ratio is None else np.clip(np.asarray(ratio, float), 0.0, 1.0) - 1.0
        return np.where(d > 0, np.clip(d / self.d_top, 1e-9, 1.0), np.minimum(below, -1e-9))

    def colours(self, d: np.ndarray, ratio: np.ndarray | None = None) -> np.ndarray:
        """RGBA ``(M, 4)`` of elements of damage ``d`` (and ``w_max / Y_D`` ``ratio``)."""
        return self.cmap()(0.5 * (self.scalar(d, ratio) + 1.0))

    @staticmethod
    def cmap():
        """The two-part colour map over ``(s + 1) / 2`` in [0, 1]: greys, then the damage."""
        from matplotlib.colors import LinearSegmentedColormap

        from matplotlib.colors import to_rgb

        stops = [(0.0, UNDAMAGED_GREYS[0]), (0.4999, UNDAMAGED_GREYS[1])]
        stops += [(0.5 + 0.5 * k / (len(_DAMAGED) - 1), to_rgb(c)) for k, c in enumerate(_DAMAGED)]
        return LinearSegmentedColormap.from_list("capswim_damage", stops, N=512)


def _nice_ceil(x: float) -> float:
    """The smallest of 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 times a power of ten that is >= x."""
    k = math.floor(math.log10(x))
    for m in (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10):
        if m * 10.0 ** k >= x * (1 - 1e-9):
            return m * 10.0 ** k
    return 10.0 ** (k + 1)  # pragma: no cover


def damage_scale(d_max: float, rupture: float = RUPTURE_DAMAGE) -> DamageScale:
    """The scale fitted to a run of largest damage ``d_max``: ``d_top`` a round number
    >= d_max (1 at most; the rupture level for an undamaged run)."""
    if not d_max > 0:
        return DamageScale(d_top=rupture, rupture=rupture)
    return DamageScale(d_top=min(1.0, _nice_ceil(float(d_max))), rupture=rupture)


def w_ratio_of(body: Mapping[str, Any], cfg: Mapping) -> np.ndarray | None:
    """``w_max / Y_D`` of each element of a snapshot's capsule (``Y_D`` =
    ``damage_threshold / Ca``: energies per area in mu U0), or None where the
    snapshot has no ``w_max`` or the configuration no threshold."""
    from .drawing import config_value

    w = body.get("cell_data", {}).get("w_max")
    ca, yd = config_value(cfg, "capsule.Ca"), config_value(cfg, "capsule.damage_threshold")
    if w is None or not ca or not yd:
        return None
    return np.asarray(w, dtype=float).reshape(-1) * float(ca) / float(yd)


# ---------------------------------------------------------------------------
# views
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class View:
    """An orthographic view: ``toward`` (unit, from the object to the eye), screen axes
    ``right`` and ``up`` (unit, ``right x up = toward``), the time-series columns of its
    axes (the oblique view: its angles), and whether the
    near half of the capsule is cut away."""

    name: str
    toward: tuple[float, float, float]
    right: tuple[float, float, float]
    up: tuple[float, float, float]
    labels: tuple[str, str] = ("", "")
    cutaway: bool = False


#: The reference work's two orthogonal views.
VIEWS = {
    "xy": View("xy", (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), ("x", "y")),
    "yz": View("yz", (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), ("y", "z")),
}


def oblique_view(elev: float, azim: float, *, cutaway: bool = True) -> View:
    """The view from elevation ``elev`` and azimuth ``azim`` (degrees, matplotlib's convention)."""
    el, az = math.radians(elev), math.radians(azim)
    toward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.array([-math.sin(az), math.cos(az), 0.0])
    up = np.cross(toward, right)
    return View("oblique", tuple(toward), tuple(right), tuple(up),
                (f"{elev:.0f} deg, azim {azim:.0f} deg", ""), cutaway)


def _faces(points: np.ndarray, cells: np.ndarray):
    tri = points[cells]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return tri, n


def _shade(rgba: np.ndarray, cos: np.ndarray) -> np.ndarray:
    out = np.array(rgba, dtype=float, copy=True)
    out[:, :3] *= (0.7 + 0.3 * np.clip(cos, 0.0, 1.0))[:, None]
    return out


def _project(view: View, xyz: np.ndarray) -> np.ndarray:
    return np.stack([xyz @ np.asarray(view.right), xyz @ np.asarray(view.up)], axis=-1)


def patch_edges(cells: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Edges ``(K, 2)`` (node indices) between a damaged (``d > 0``) and an undamaged element:
    the outline of the damaged patch."""
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(cells)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    a, b = o[:-1][same], o[1:][same]
    return e[:-1][same][(d[a] > 0) != (d[b] > 0)]


def draw_view(ax, view: View, capsule: Mapping[str, Any] | None, colours: np.ndarray | None,
              squirmer: Mapping[str, Any] | None = None, e: np.ndarray | None = None,
              d: np.ndarray | None = None):
    """Draw one view of the capsule (faces coloured ``colours`` (M, 4)) and the squirmer.

    capsule, squirmer: snapshot bodies (``points``, ``cells``); e: the swimming
    direction (3,) or None; d: the element damage, for the patch outline
    (``gid = "patch"``). The faces are one PolyCollection (``gid =
    "surface"``, far to near); the squirmer outline in the axis views has
    ``gid = "squirmer outline"``, the arrow ``gid = "e"``. Returns the
    PolyCollection.
    """
    from matplotlib.collections import PolyCollection

    toward = np.asarray(view.toward)
    light = toward + 0.35 * np.asarray(view.up) - 0.25 * np.asarray(view.right)
    light /= np.linalg.norm(light)
    polys, rgba, depth = [], [], []
    if capsule is not None:
        tri, n = _faces(capsule["points"], capsule["cells"])
        facing = n @ toward
        keep = facing < 0 if view.cutaway else facing > 0
        polys.append(tri[keep])
        rgba.append(_shade(colours[keep], np.abs(n[keep] @ light)))
        depth.append(tri[keep].mean(axis=1) @ toward)
    if squirmer is not None and (view.cutaway or capsule is None):   # else hidden inside
        tri, n = _faces(squirmer["points"], squirmer["cells"])
        keep = n @ toward > 0
        polys.append(tri[keep])
        rgba.append(_shade(np.tile(_rgba(_SQUIRMER), (int(keep.sum()), 1)), n[keep] @ light))
        depth.append(tri[keep].mean(axis=1) @ toward)
    coll = None
    if polys:
        tri, colour, z = np.concatenate(polys), np.concatenate(rgba), np.concatenate(depth)
        order = np.argsort(z, kind="stable")
        coll = PolyCollection(_project(view, tri[order]), facecolors=colour[order],
                              edgecolors=colour[order], linewidths=0.25, gid="surface")
        ax.add_collection(coll)
    if capsule is not None and d is not None and np.any(d > 0):
        _draw_patch(ax, view, capsule, d)
    if squirmer is not None:
        _draw_squirmer_marks(ax, view, squirmer, e)
    ax.set_aspect("equal")
    ax.autoscale_view()
    if not view.cutaway:
        from .drawing import quantity_label

        ax.set_xlabel(quantity_label(view.labels[0]))
        ax.set_ylabel(quantity_label(view.labels[1]))
    return coll


def _rgba(colour) -> np.ndarray:
    from matplotlib.colors import to_rgba

    return np.array(to_rgba(colour))


def _draw_patch(ax, view: View, capsule: Mapping[str, Any], d: np.ndarray) -> None:
    """The outline of the damaged patch, on the half of the capsule that the view shows."""
    from matplotlib.collections import LineCollection

    pts = capsule["points"]
    edges = patch_edges(capsule["cells"], d)
    mid = 0.5 * (pts[edges[:, 0]] + pts[edges[:, 1]]) - pts.mean(axis=0)
    side = mid @ np.asarray(view.toward)
    shown = edges[side < 0] if view.cutaway else edges[side > 0]
    if not len(shown):
        return
    ax.add_collection(LineCollection(_project(view, pts[shown]), colors=_PATCH, linewidths=1.2,
                                     gid="patch", zorder=3))


def _draw_squirmer_marks(ax, view: View, squirmer: Mapping[str, Any], e) -> None:
    """The squirmer's outline (axis views: it is inside the opaque capsule) and ``e``."""
    from matplotlib.patches import Circle

    pts = squirmer["points"]
    centre = pts.mean(axis=0)
    c2 = _project(view, centre)
    radius = float(np.linalg.norm(pts - centre, axis=1).mean())
    if not view.cutaway:
        ax.add_patch(Circle(tuple(c2), radius, fill=False, ls="--", lw=1.0, color=_SQUIRMER,
                            gid="squirmer outline", zorder=4))
    if e is not None and np.linalg.norm(e) > 0:
        draw_arrow(ax, view, centre, 1.8 * radius * np.asarray(e, float) / np.linalg.norm(e),
                   "#d62728", "e")


def damage_scale_bar(fig, scale: DamageScale, *, ax=None, cax=None, ratio: bool = True):
    """The colour bar of a :class:`DamageScale`: ``w_max / Y_D`` below the onset (greys),
    ``d`` above it, the rupture level marked (a line when ``d_top`` reaches it, else an
    arrow at the top naming it). ``ax``: the axes to sit beside, or ``cax``."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    mappable = ScalarMappable(norm=Normalize(-1.0, 1.0), cmap=scale.cmap())
    kw = dict(cax=cax) if cax is not None else dict(ax=ax, shrink=0.8, fraction=0.04, pad=0.02)
    cb = fig.colorbar(mappable, **kw)
    top = scale.d_top
    ticks = [-1.0, -0.5, 0.0, 0.5, 1.0]
    labels = (["0", "0.5"] if ratio else ["", ""]) + ["onset", f"{top / 2:.3g}", f"{top:.3g}"]
    cb.set_ticks(ticks, labels=labels)
    cb.ax.tick_params(labelsize=8)
    cb.set_label(("$w_{max} / Y_D$ (undamaged)  |  " if ratio else "undamaged  |  ")
                 + "damage $d$", fontsize=9)
    cb.ax.axhline(0.0, color="black", lw=1.0)
    if scale.rupture <= top * (1 + 1e-9):
        s = scale.rupture / top
        cb.ax.axhline(s, color="black", lw=1.5, ls="--", gid="rupture level")
        cb.ax.text(-0.15, s, "rupture", transform=cb.ax.get_yaxis_transform(), va="center",
                   ha="right", fontsize=7)
    else:
        cb.ax.set_title(f"rupture: d = {scale.rupture:g}\n(off scale)", fontsize=7,
                        gid="rupture level")
    return cb


# ---------------------------------------------------------------------------
# the three maps of a snapshot
# ---------------------------------------------------------------------------

def map_views(points: np.ndarray, cells: np.ndarray, d: np.ndarray) -> list[View]:
    """The (x, y) and (y, z) views and the oblique cutaway, which looks from the side
    opposite the most damaged element (so that it sees the damaged wall from inside),
    25 degrees higher; (20, -60) without damage."""
    from .drawing import opposite_view, view_towards_damage

    if np.any(d > 0):
        elev, azim = opposite_view(*view_towards_damage(points, cells, d))
        elev = float(np.clip(elev + 25.0, -75.0, 75.0))
    else:
        elev, azim = 20.0, -60.0
    return [VIEWS["xy"], VIEWS["yz"], oblique_view(elev, azim)]


def draw_damage_maps(axes, snap: Mapping[str, Any], cfg: Mapping, scale: DamageScale,
                     e: np.ndarray | None = None, views: list[View] | None = None) -> list:
    """The capsule of a snapshot in the views ``views`` (default :func:`map_views`), one
    per axis of ``axes``, coloured by ``scale`` (``w_max / Y_D`` below the onset where
    the snapshot has it), with the squirmer and its swimming direction ``e``; the
    PolyCollections drawn."""
    from .drawing import damage_of

    cap, sq = snap.get("capsule"), snap.get("squirmer")
    d = damage_of(cap) if cap is not None else None
    colours = scale.colours(d, w_ratio_of(cap, cfg)) if cap is not None else None
    if views is None:
        views = map_views(cap["points"], cap["cells"], d) if cap is not None else list(VIEWS.values())
    out = []
    centre, half = _frame_of(cap if cap is not None else sq)
    for ax, view in zip(axes, views):
        out.append(draw_view(ax, view, cap, colours, sq, e, d))
        c2 = _project(view, centre)
        ax.set_xlim(c2[0] - half, c2[0] + half)
        ax.set_ylim(c2[1] - half, c2[1] + half)
        if view.cutaway:
            ax.set_xticks([])
            ax.set_yticks([])
            ax.text(0.5, -0.02, f"cutaway, seen from elev {view.labels[0]}", fontsize=8,
                    ha="center", va="top", transform=ax.transAxes, gid="cutaway note")
    return out


def _frame_of(body: Mapping[str, Any]) -> tuple[np.ndarray, float]:
    """Centre (3,) and half-width of a square that holds ``body`` in every view (a_s)."""
    pts = body["points"]
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    return centre, 1.08 * float(np.linalg.norm(pts - centre, axis=1).max())


def draw_arrow(ax, view: View, start: np.ndarray, vec: np.ndarray, colour, gid: str) -> None:
    """An arrow ``vec`` (3,) from ``start`` (3,), projected on ``view``."""
    a, v = _project(view, np.asarray(start, float)), _project(view, np.asarray(vec, float))
    ax.annotate("", xy=tuple(a + v), xytext=tuple(a), zorder=5, gid=gid,
                arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.8, shrinkA=0, shrinkB=0))


def run_scale(records, cfg: Mapping) -> DamageScale:
    """The :func:`damage_scale` of a run: fitted to the largest damage of its last
    snapshot (damage never heals), rupture level from its configuration."""
    from .. import io
    from .drawing import damage_of, rupture_level

    d_max = 0.0
    if records:
        body = io.read_snapshot(records[-1].path).get("capsule")
        d_max = float(damage_of(body).max(initial=0.0)) if body is not None else 0.0
    return damage_scale(d_max, rupture_level(cfg))


def orientation_at(ts: Mapping[str, np.ndarray] | None, t: float) -> np.ndarray | None:
    """The swimming direction ``(ex, ey, ez)`` of the time-series row nearest ``t``
    (None without those columns or with NaN there)."""
    if ts is None or not all(n in ts for n in ("t", "ex", "ey", "ez")):
        return None
    k = int(np.argmin(np.abs(np.asarray(ts["t"]) - t)))
    e = np.array([ts[n][k] for n in ("ex", "ey", "ez")], dtype=float)
    return e if np.all(np.isfinite(e)) else None


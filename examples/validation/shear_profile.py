"""The Taylor deformation of a sheared capsule measured two ways, from a run's last snapshot.

    python examples/validation/shear_profile.py RUN_DIR...      (prints JSON, one line a run)

``D12_inertia``: the time series' ``D12``, ``(L - B) / (L + B)`` with ``L``, ``B`` the largest
and smallest semi-axes of the ellipsoid with the capsule's inertia tensor (docs/model.md
section 10). ``D12_profile``: the same ratio with ``L`` and ``B`` the largest and smallest
distances from the centroid to the capsule's section by the shear plane through its
centroid (the plane z = z_c, cut exactly along the triangles' edges), as measured on a
profile. For an ellipsoid the two agree; for the pointed shapes of large Ca they do not.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from capswim import io
from capswim.diagnostics import taylor_deformation
from capswim.mesh import Mesh


def section_radii(points: np.ndarray, faces: np.ndarray, z: float) -> np.ndarray:
    """Distances in the plane ``z`` from the section's centroid to the points where the
    triangles' edges cross it, ``(P,)``."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    za, zb = points[edges[:, 0], 2] - z, points[edges[:, 1], 2] - z
    cross = za * zb < 0
    s = za[cross] / (za[cross] - zb[cross])
    hit = points[edges[cross, 0]] + s[:, None] * (points[edges[cross, 1]] - points[edges[cross, 0]])
    xy = hit[:, :2]
    return np.linalg.norm(xy - xy.mean(axis=0), axis=1)


def measure(run_dir: Path) -> dict:
    """Both deformation parameters at the run's last snapshot."""
    records = io.list_snapshots(run_dir)
    if not records:
        raise ValueError("no snapshot (not a run directory, or none written yet)")
    snap = io.read_snapshot(records[-1].path)
    cap = snap["capsule"]
    points, faces = np.asarray(cap["points"]), np.asarray(cap["cells"])
    centroid = Mesh(points, faces).centroid
    r = section_radii(points, faces, float(centroid[2]))
    d_inertia, incl = taylor_deformation(Mesh(points, faces))
    return {"run": run_dir.name, "t": float(snap["time"]), "D12_inertia": float(d_inertia),
            "D12_profile": float((r.max() - r.min()) / (r.max() + r.min())),
            "inclination_deg": float(incl)}


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    for arg in sys.argv[1:]:
        try:
            print(json.dumps(measure(Path(arg))))
        except (OSError, ValueError, KeyError, IndexError) as exc:   # no run or no snapshot there
            print(f"shear_profile.py: {arg}: {exc}", file=sys.stderr)
            sys.exit(2)

"""Why the fit bending scheme fits the surface over its current tangent plane.

The idea left open in the last note: fit the deformed positions x(u, v) over
the reference sphere's tangent coordinates, so that the least-squares
matrices are constant. Test: move the nodes of a unit sphere tangentially
(a twist about z by phi(z) = k max(0, z - z0): the surface stays the unit
sphere, H = -1 exactly, but the map from the reference has a derivative jump
of size k across z = z0, like the strain jump at the edge of a damaged
element). Compare the curvature of the height fit over the current tangent
plane (capswim's ``fit_curvatures``) with that of the reference-chart fit,
both with the same two-rings, weights and quartic monomials, in the same
process; the last column is the ratio of their errors. docs/model.md
section 10.4 has the table. Usage::

    python benchmarks/bench_fit_chart.py [--levels 3 4 5]
"""
import argparse

import numpy as np
from capswim import icosphere
from capswim.bending_fit import (HEIGHT_POWERS, _frame, _monomials, fit_curvatures, ring_weights,
                                 two_ring)


def chart_curvature(ref, x: np.ndarray) -> np.ndarray:
    """Nodal ``H (N,)`` of the mesh ``x (N, 3)`` from quartic fits of ``x - x_i`` over the
    tangent coordinates of ``ref``'s two-rings (the least-squares matrices depend on ``ref``
    only); ``H = (1/2) g^ab b_ab``, ``g_ab = x_a . x_b``, ``b_ab = x_ab . n``."""
    ptr, idx = two_ring(ref.topology)
    sw = np.sqrt(ring_weights(ref.topology))
    H = np.empty(ref.n_nodes)
    for i in range(ref.n_nodes):
        ring = idx[ptr[i]:ptr[i + 1]]
        t1, t2 = _frame(ref.vertex_normals[i])
        d = ref.nodes[ring] - ref.nodes[i]
        s = np.sqrt(np.mean(np.sum(d * d, axis=1)))
        u, v = d @ t1 / s, d @ t2 / s
        M = _monomials(u, v, HEIGHT_POWERS) * sw[ptr[i]:ptr[i + 1], None]
        c = np.linalg.lstsq(M, (x[ring] - x[i]) * sw[ptr[i]:ptr[i + 1], None], rcond=None)[0]
        au, av = c[0] / s, c[1] / s
        auu, auv, avv = 2 * c[2] / s**2, c[3] / s**2, 2 * c[4] / s**2
        n = np.cross(au, av)
        n /= np.linalg.norm(n)
        g = np.array([[au @ au, au @ av], [au @ av, av @ av]])
        b = np.array([[auu @ n, auv @ n], [auv @ n, avv @ n]])
        H[i] = 0.5 * np.trace(np.linalg.solve(g, b))
    return H


def twist(nodes: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """The nodes ``(N, 3)`` rotated about z by ``phi (N,)`` radians (a tangential motion)."""
    c, s = np.cos(phi), np.sin(phi)
    x = nodes.copy()
    x[:, 0], x[:, 1] = c * nodes[:, 0] - s * nodes[:, 1], s * nodes[:, 0] + c * nodes[:, 1]
    return x


TWISTS = [("none", 0.0, False), ("smooth 0.3 z^2", 0.3, False), ("kinked k = 0.1", 0.1, True),
          ("kinked k = 0.3", 0.3, True)]


def twist_angle(z: np.ndarray, k: float, kinked: bool) -> np.ndarray:
    """``k max(0, z - 0.1)`` (kinked) or ``k z^2`` (smooth), radians, ``(N,)``."""
    return k * np.maximum(0.0, z - 0.1) if kinked else k * z * z


def table(level: int) -> None:
    """Print one level's rows: the largest ``|H + 1|`` of each fit and their ratio."""
    ref = icosphere(level, radius=1.0)
    for name, k, kinked in TWISTS:
        x = twist(ref.nodes, twist_angle(ref.nodes[:, 2], k, kinked))
        eh = np.abs(fit_curvatures(ref.with_nodes(x))[0] + 1).max()
        ec = np.abs(chart_curvature(ref, x) + 1).max()
        print(f"{name:22s} {level:5d}  {eh:19.2e}  {ec:28.2e}  {ec / eh:6.0f}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[3, 4, 5])
    args = parser.parse_args(argv)
    if not all(1 <= level <= 6 for level in args.levels):
        parser.error(f"--levels: each level must be 1-6 (a two-ring needs level >= 1), "
                     f"got {args.levels}")
    print("twist                  level  height fit max|H+1|  reference-chart fit max|H+1|   ratio")
    for level in args.levels:
        table(level)


if __name__ == "__main__":
    main()

"""Node layouts of the icosphere against pointwise convergence of bending (issue 12).

The question (docs/model.md section 11.1): does a node distribution with a
smooth parametrisation make the "subdivision" bending scheme (the exact
gradient of the Loop thin-shell Helfrich energy) converge pointwise? Every
layout here has the icosphere's topology (``capswim.icosphere(level)``) and
its nodes on the unit sphere; only their tangential positions differ:

- ``midpoint``: today's nodes (recursive chord midpoints projected on the
  sphere). A "spherical" subdivision that places each new node at the
  geodesic (slerp) midpoint of its edge gives the same nodes bit for bit:
  the slerp midpoint of unit vectors ``a, b`` is ``(a + b) / |a + b|``
  (checked below);
- ``umbrella``: the fixed point of uniform umbrella smoothing with projection
  (every node at the projected mean of its neighbours): spring dynamics with
  zero natural length;
- ``spring1.0``, ``spring1.2``: spring dynamics (Tomita, Tsugawa, Satoh &
  Goto 2001): equal linear springs of natural length ``beta * l_eq`` along
  the edges, ``l_eq`` the edge of an equilateral triangle of area
  ``4 pi / M`` (``M`` faces), relaxed to equilibrium on the sphere (heavy-ball iteration);
- ``loop``: the icosahedron refined by Loop's rules (not midpoints) and its
  nodes pushed to their limit positions and projected on the sphere: smooth
  in Loop's own parametrisation, also at the twelve five-valent nodes.

Measured for each, at levels 3-6: the spacing ratio (longest / shortest
edge), the Loop limit surface's mean-curvature error ``|H R + 1|`` of the
sphere (median and largest), and the linear response of
``tests/test_bending.py`` (nodes at ``r = R (1 + eps Y_l0)``, central
difference in ``eps``, the normal nodal force per reference mixed area
against ``-E_b l(l+1)(l(l+1)-2) Y_l0 / R^3``): RMS and largest nodal error
relative to the exact response's largest value, over all nodes and over the
nodes farther than 0.3 rad from every five-valent node (a region fixed in
space), with the fitted log-log order over the levels (positive: falling).
R = 4 gives the same relative errors as R = 1 (checked for every row).

    python benchmarks/bench_layouts.py                 # all layouts, levels 3-6 (about 5 min)
    python benchmarks/bench_layouts.py --levels 3 4 5 --layouts midpoint umbrella --scheme cotangent
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp
from scipy.special import eval_legendre

from capswim import icosphere
from capswim.bending import _surface_derivatives, bending_forces
from capswim.mesh import Mesh, Topology, _icosahedron, _subdivide, spatial_order
from capswim.subdivision import _loop_beta, loop_stencil

FAR = 0.3          # rad: the "far" region's distance from every five-valent node


# ---------------------------------------------------------------------------
# layouts: (level) -> Mesh on the unit sphere, icosphere topology
# ---------------------------------------------------------------------------

def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    i = np.r_[edges[:, 0], edges[:, 1]]
    j = np.r_[edges[:, 1], edges[:, 0]]
    return sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))


def _unit(x):
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def midpoint(level: int) -> Mesh:
    return icosphere(level)


def spring(level: int, beta: float, *, tol=1e-11, max_iter=60000) -> tuple[Mesh, float]:
    """Equilibrium of equal springs of natural length ``beta * l_eq`` on the sphere.

    ``beta = 0`` is uniform umbrella smoothing's fixed point (every node at the
    projected mean of its neighbours). Returns the mesh and the largest
    tangential force over the mean edge length (unit spring constant).
    """
    mesh = icosphere(level)
    e = mesh.topology.edges
    n = mesh.n_nodes
    l0 = beta * np.sqrt(4 * np.pi / mesh.n_faces / (np.sqrt(3) / 4))
    x = mesh.nodes.copy()
    h = mesh.mean_edge_length
    v = np.zeros_like(x)
    for _ in range(max_iter):
        d = x[e[:, 1]] - x[e[:, 0]]
        ln = np.linalg.norm(d, axis=1)
        f = ((ln - l0) / ln)[:, None] * d
        force = np.column_stack([np.bincount(e[:, 0], f[:, c], n) - np.bincount(e[:, 1], f[:, c], n)
                                 for c in range(3)])
        force -= np.einsum("nd,nd->n", force, x)[:, None] * x
        res = np.abs(force).max() / h
        if res < tol:
            break
        v = 0.95 * v + 0.15 * force
        x = _unit(x + v)
    return mesh.with_nodes(x), res


def loop(level: int) -> Mesh:
    """The icosahedron refined ``level`` times by Loop's rules, limit positions, projected."""
    nodes, faces = _icosahedron()
    for _ in range(level):
        topo = Topology(faces, len(nodes))
        e = topo.edges
        a = _adjacency(e, len(nodes))
        deg = np.asarray(a.sum(axis=1)).ravel().astype(int)
        beta = np.array([_loop_beta(k) for k in deg])
        even = (1 - deg * beta)[:, None] * nodes + beta[:, None] * (a @ nodes)
        ends = faces[topo.edge_faces]                                  # (E, 2, 3)
        off = (ends != e[:, None, [0]]) & (ends != e[:, None, [1]])
        opp = ends[off].reshape(-1, 2)
        odd = 0.375 * (nodes[e[:, 0]] + nodes[e[:, 1]]) + 0.125 * (nodes[opp[:, 0]] + nodes[opp[:, 1]])
        _, faces = _subdivide(_unit(nodes), faces)                     # same topology as icosphere
        nodes = np.concatenate([even, odd])
    a = _adjacency(Topology(faces, len(nodes)).edges, len(nodes))
    deg = np.asarray(a.sum(axis=1)).ravel().astype(int)
    beta = np.array([_loop_beta(k) for k in deg])
    chi = 1.0 / (3.0 / (8.0 * beta) + deg)                             # Loop's limit mask
    nodes = _unit((1 - deg * chi)[:, None] * nodes + chi[:, None] * (a @ nodes))
    return Mesh(*spatial_order(nodes, faces))


def make_layout(name: str, level: int):
    if name == "midpoint":
        return midpoint(level), 0.0
    if name == "umbrella":
        return spring(level, 0.0)
    if name.startswith("spring"):
        return spring(level, float(name[len("spring"):]))
    if name == "loop":
        return loop(level), 0.0
    raise ValueError(f"unknown layout {name!r}")


def check_slerp_is_midpoint(level: int = 3):
    """Geodesic midpoints of the edges are the projected chord midpoints."""
    nodes, faces = _icosahedron()
    for _ in range(level):
        e = Topology(faces, len(nodes)).edges
        a, b = nodes[e[:, 0]], nodes[e[:, 1]]
        theta = np.arccos(np.clip(np.einsum("nd,nd->n", a, b), -1, 1))
        slerp = (a + b) * (np.sin(theta / 2) / np.sin(theta))[:, None]
        new, faces = _subdivide(nodes, faces)
        np.testing.assert_allclose(slerp, new[len(nodes):], rtol=0, atol=1e-15)
        nodes = new


# ---------------------------------------------------------------------------
# measurements
# ---------------------------------------------------------------------------

def y_l0(u, l):
    return np.sqrt((2 * l + 1) / (4 * np.pi)) * eval_legendre(l, u[:, 2])


def limit_curvature_error(mesh: Mesh):
    """Median and largest ``|H R + 1|`` of the Loop limit surface at the quadrature points."""
    st = loop_stencil(mesh.topology, order=3)
    a1, a2, a11, a12, a22 = np.moveaxis(_surface_derivatives(st, mesh.nodes), -2, 0)
    m = np.cross(a1, a2)
    j = np.linalg.norm(m, axis=-1)
    g11, g12, g22 = (np.einsum("...d,...d->...", p, q) for p, q in ((a1, a1), (a1, a2), (a2, a2)))
    p = g22[..., None] * a11 - 2 * g12[..., None] * a12 + g11[..., None] * a22
    err = np.abs(np.einsum("...d,...d->...", m, p) / j**3 / 2 + 1)
    return float(np.median(err)), float(err.max())


def response_errors(mesh: Mesh, l: int, radius: float, scheme: str) -> np.ndarray:
    """Nodal error of the normal linear response over the exact response's largest value."""
    u = _unit(mesh.nodes)
    ref = mesh.with_nodes(u * radius)
    y = y_l0(u, l)
    eps = 1e-4

    def fn(e):
        f = bending_forces(ref.with_nodes(ref.nodes * (1 + e * y)[:, None]),
                           bending_modulus=1.0, scheme=scheme)
        return np.einsum("nd,nd->n", f, u)

    resp = (fn(eps) - fn(-eps)) / (2 * eps) / ref.mixed_areas
    lam = l * (l + 1) * (l * (l + 1) - 2)
    exact = -lam * y / radius**3
    return (resp - exact) / np.abs(exact).max()


def far_mask(mesh: Mesh) -> np.ndarray:
    u = _unit(mesh.nodes)
    ev = u[mesh.topology.valence == 5]
    return np.arccos(np.clip(u @ ev.T, -1, 1)).min(axis=1) > FAR


def ring_distance(mesh: Mesh) -> np.ndarray:
    """Edge-hop distance ``(N,) int`` of every node from the nearest five-valent node."""
    a = _adjacency(mesh.topology.edges, mesh.n_nodes)
    dist = np.full(mesh.n_nodes, -1)
    front = np.flatnonzero(mesh.topology.valence == 5)
    dist[front] = 0
    k = 0
    while (dist < 0).any():
        k += 1
        nxt = np.unique(a[front].indices)
        front = nxt[dist[nxt] < 0]
        dist[front] = k
    return dist


def _largest(err: np.ndarray) -> float:
    return float(np.abs(err).max()) if err.size else np.nan


def order(h, err):
    return np.polyfit(np.log(h), np.log(err), 1)[0]        # err ~ h^order: positive when falling


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[3, 4, 5, 6])
    ap.add_argument("--ls", type=int, nargs="+", default=[2, 3, 4, 6])
    ap.add_argument("--layouts", nargs="+",
                    default=["midpoint", "umbrella", "spring1.0", "spring1.2", "loop"])
    ap.add_argument("--scheme", default="subdivision", choices=["subdivision", "cotangent"])
    args = ap.parse_args(argv)
    check_slerp_is_midpoint()
    print("slerp midpoints == projected chord midpoints: checked")
    print(f"scheme {args.scheme}; errors over the exact response's largest value; "
          f"'far': nodes > {FAR} rad from every five-valent node")
    for name in args.layouts:
        hs, rows = [], {l: [] for l in args.ls}
        for level in args.levels:
            t0 = time.perf_counter()
            mesh, res = make_layout(name, level)
            t_layout = time.perf_counter() - t0
            el = mesh.edge_lengths
            med, big = limit_curvature_error(mesh)
            far = far_mask(mesh)
            hs.append(mesh.mean_edge_length)
            print(f"{name} L={level}: layout {t_layout:.1f} s, residual {res:.1e}, "
                  f"edge max/min {el.max() / el.min():.3f}, limit |HR+1| median {med:.2e} "
                  f"max {big:.3f}", flush=True)
            rings = ring_distance(mesh)
            for l in args.ls:
                err = response_errors(mesh, l, 1.0, args.scheme)
                if l == args.ls[0]:
                    by_ring = " ".join(f"{r}: {_largest(err[rings == r]):.2g}" for r in range(5))
                    print(f"  l={l} largest error by ring from a five-valent node: {by_ring}; "
                          f"beyond: {_largest(err[rings >= 5]):.2g}", flush=True)
                err4 = response_errors(mesh, l, 4.0, args.scheme)
                np.testing.assert_allclose(err4, err, rtol=0, atol=1e-5 * np.abs(err).max() + 1e-12)
                rows[l].append((np.sqrt(np.mean(err**2)), _largest(err),
                                np.sqrt(np.mean(err[far]**2)) if far.any() else np.nan,
                                _largest(err[far])))
        print("\n| layout | l | quantity | " + " | ".join(f"L={L}" for L in args.levels) + " | order |")
        print("|---|---|---|" + "---|" * (len(args.levels) + 1))
        for l in args.ls:
            r = np.array(rows[l])
            for k, q in enumerate(("RMS", "max", "RMS far", "max far")):
                cells = " | ".join(f"{v:.3g}" for v in r[:, k])
                print(f"| {name} | {l} | {q} | {cells} | {order(hs, r[:, k]):.2f} |")
        print(flush=True)


if __name__ == "__main__":
    main()

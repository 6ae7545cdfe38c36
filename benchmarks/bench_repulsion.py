"""The node-to-node repulsion by pair set, against the previous implementation.

At the paper resolution (capsule level 5, radius 4; squirmer level 3) with the squirmer
0.05 from the membrane, times ``contact.repulsion(distance="nodes", pairs=...)`` for each
pair set (docs/model.md section 5) and, in the same process, the previous implementation
of the reference pairs (each squirmer node with its nearest capsule node: one k-d tree
query and two scatters), and prints each time and its ratio to the reference. The
reference pairs must give the same forces to rounding (checked).

    python benchmarks/bench_repulsion.py [--repeat N]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import cKDTree

from capswim import contact
from capswim.mesh import icosphere

from bench_membrane import best_time   # the benchmarks' timing rule (this folder is on the path)

ALPHA1, ALPHA2, CUTOFF = 1000.0, 50.0, 0.5


def previous(x: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference pairs as implemented before the pair sets: ``(on_squirmer, on_capsule)``."""
    r, near = cKDTree(nodes).query(x, distance_upper_bound=CUTOFF * (1 + 1e-12) + 1e-300)
    hit = r <= CUTOFF
    d = x[hit] - nodes[near[hit]]
    f = contact.repulsion_magnitude(np.linalg.norm(d, axis=1), alpha1=ALPHA1,
                                    alpha2=ALPHA2)[:, None] * d
    on_s = np.zeros_like(x)
    on_s[hit] = f
    on_c = np.zeros_like(nodes)
    np.add.at(on_c, near[hit], -f)
    return on_s, on_c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20, help="timed calls per variant (1-10000)")
    args = ap.parse_args()
    if not 1 <= args.repeat <= 10_000:
        ap.error(f"--repeat must be in 1..10000, got {args.repeat}")
    capsule = icosphere(5, 4.0)
    x = icosphere(3, 1.0).nodes + np.array([0.0123, 2.95, 0.0071])
    on_s, on_c = previous(x, capsule.nodes)
    rep = contact.repulsion(x, capsule, alpha1=ALPHA1, alpha2=ALPHA2, cutoff=CUTOFF,
                            distance="nodes")
    assert np.allclose(rep.on_squirmer, on_s, rtol=1e-14, atol=0)
    assert np.allclose(rep.on_capsule, on_c, rtol=1e-14, atol=0)
    ref = best_time(lambda: previous(x, capsule.nodes), args.repeat)
    print(f"capsule {capsule.n_nodes} nodes, squirmer {len(x)} nodes, gap 0.05")
    print(f"{'pairs':10s} {'ms':>8s} {'/ previous':>11s} {'pairs formed':>13s}")
    print(f"{'previous':10s} {1e3 * ref:8.2f} {1.0:11.2f}")
    for pairs in contact.PAIRS:
        t = best_time(lambda: contact.repulsion(x, capsule, alpha1=ALPHA1, alpha2=ALPHA2,
                                              cutoff=CUTOFF, distance="nodes", pairs=pairs),
                    args.repeat)
        n = len(contact.node_pairs(x, capsule.nodes, CUTOFF, pairs)[0])
        print(f"{pairs:10s} {1e3 * t:8.2f} {t / ref:11.2f} {n:13d}")


if __name__ == "__main__":
    main()

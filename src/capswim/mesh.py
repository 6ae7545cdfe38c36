"""Triangulated closed surfaces: the icosphere, topology and geometry.

Conventions (docs/model.md sections 1-2, docs/design.md):

- ``nodes`` is ``(N, 3) float64``, ``faces`` is ``(M, 3) int64`` with the
  corners of every face ordered counter-clockwise seen from outside, so that
  ``(x1 - x0) x (x2 - x0)`` points outward.
- Lengths are in the units of the caller (capswim uses the squirmer radius).
- Geometry is computed by pure functions of ``(nodes, faces)``; :class:`Mesh`
  is a thin frozen wrapper that caches them. Topology depends on ``faces``
  only and is shared between a reference mesh and its deformed copies
  (:meth:`Mesh.with_nodes`).
- One cache mechanism: what is computed once from a frozen mesh or topology
  lives on that object, as a lazy attribute (``functools.cached_property``:
  its own geometry and connectivity) or, for what other modules build from
  it (stencils, neighbour lists), in its :meth:`~Derived.derive` store, keyed
  by ``(what, parameters)``. Nothing is cached in module-level state, so an
  entry lives exactly as long as its mesh.

One module: the :class:`Mesh`, its :class:`Topology`, the geometry kernels
they cache and the icosphere that builds them are one concept, which every
other module takes as given.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property

import numba
import numpy as np

__all__ = [
    "Mesh",
    "Topology",
    "icosphere",
    "face_areas",
    "scatter_corners",
    "face_normals",
    "face_area_vectors",
    "mixed_area_shares",
    "mixed_areas",
    "barycentric_areas",
    "enclosed_volume",
    "volume_gradient",
    "spatial_order",
]


# ---------------------------------------------------------------------------
# pure geometry
# ---------------------------------------------------------------------------

def scatter_corners(faces: np.ndarray, values: np.ndarray, n_nodes: int) -> np.ndarray:
    """Sum per-corner values onto the nodes.

    ``values`` is ``(M, 3)`` (one scalar per face corner) or ``(M, 3, D)``;
    returns ``(N,)`` or ``(N, D)`` with ``out[i] = sum of values at corners
    that are node i`` (``np.bincount``, much faster than ``np.add.at``).
    """
    idx = faces.ravel()
    if values.ndim == 2:
        return np.bincount(idx, weights=values.ravel(), minlength=n_nodes)
    flat = values.reshape(-1, values.shape[-1])
    return np.column_stack([np.bincount(idx, weights=flat[:, d], minlength=n_nodes)
                            for d in range(flat.shape[1])])


def face_area_vectors(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area vectors ``(x1 - x0) x (x2 - x0) / 2`` of every face, ``(M, 3)``.

    Their norm is the face area, their direction the outward unit normal.
    """
    x0 = nodes[faces[:, 0]]
    return 0.5 * np.cross(nodes[faces[:, 1]] - x0, nodes[faces[:, 2]] - x0)


def face_areas(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of every face, ``(M,)``."""
    return np.linalg.norm(face_area_vectors(nodes, faces), axis=1)


def face_normals(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Outward unit normal of every face, ``(M, 3)``."""
    a = face_area_vectors(nodes, faces)
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def barycentric_areas(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Nodal areas by barycentric thirds, ``(N,)``: one third of each adjacent face.

    For a P1 density ``f`` these are the exact weights of its integral:
    ``integral f dS = sum_i f_i A_i``.
    """
    return scatter_corners(faces, np.repeat(face_areas(nodes, faces)[:, None] / 3.0, 3, axis=1),
                           len(nodes))


def mixed_area_shares(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mixed Voronoi share of each face's corners (Meyer et al. 2003), ``(M, 3)``.

    For a non-obtuse face the share of corner P is its Voronoi region,
    ``(|PR|^2 cot Q + |PQ|^2 cot R) / 8``; for an obtuse face the obtuse
    corner gets half the face area and the two others a quarter each. The
    shares of a face add up to its area.
    """
    x = nodes[faces]                                   # (M, 3, 3)
    e = np.stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]], axis=1)
    # e[:, k] is the edge opposite corner k
    l2 = np.einsum("mkd,mkd->mk", e, e)
    area = face_areas(nodes, faces)
    # cot of the angle at corner k: dot(-e[k+1], e[k+2]) / (2 A)
    dots = np.stack([
        -np.einsum("md,md->m", e[:, 1], e[:, 2]),
        -np.einsum("md,md->m", e[:, 2], e[:, 0]),
        -np.einsum("md,md->m", e[:, 0], e[:, 1]),
    ], axis=1)
    cot = dots / (2.0 * area[:, None])
    # Voronoi share of corner k: (l2[k+1] cot[k+1] + l2[k+2] cot[k+2]) / 8
    vor = np.stack([
        l2[:, 1] * cot[:, 1] + l2[:, 2] * cot[:, 2],
        l2[:, 2] * cot[:, 2] + l2[:, 0] * cot[:, 0],
        l2[:, 0] * cot[:, 0] + l2[:, 1] * cot[:, 1],
    ], axis=1) / 8.0
    obtuse = dots < 0.0                                # angle at corner k > 90 deg
    any_obtuse = obtuse.any(axis=1)
    shares = np.where(any_obtuse[:, None],
                      np.where(obtuse, 0.5, 0.25) * area[:, None], vor)
    return shares


@numba.njit(cache=True, parallel=True)
def _face_geometry_kernel(nodes, faces):
    """Area vectors ``(M, 3)``, mixed Voronoi corner shares ``(M, 3)``, longest edges ``(M,)``,
    centroids ``(M, 3)`` and areas ``(M,)`` in one pass over the faces (the fast twin of
    :func:`face_area_vectors` and :func:`mixed_area_shares`; the same operations in the same
    order, so the same values to the last bit)."""
    m = faces.shape[0]
    avec = np.empty((m, 3))
    shares = np.empty((m, 3))
    longest = np.empty(m)
    centroids = np.empty((m, 3))
    areas = np.empty(m)
    for t in numba.prange(m):
        i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
        # e_k: the edge opposite corner k (e0 = x2 - x1, e1 = x0 - x2, e2 = x1 - x0)
        x0, y0, z0 = nodes[i0, 0], nodes[i0, 1], nodes[i0, 2]
        x1, y1, z1 = nodes[i1, 0], nodes[i1, 1], nodes[i1, 2]
        x2, y2, z2 = nodes[i2, 0], nodes[i2, 1], nodes[i2, 2]
        e00, e01, e02 = x2 - x1, y2 - y1, z2 - z1
        e10, e11, e12 = x0 - x2, y0 - y2, z0 - z2
        e20, e21, e22 = x1 - x0, y1 - y0, z1 - z0
        centroids[t, 0] = (x0 + x1 + x2) / 3.0
        centroids[t, 1] = (y0 + y1 + y2) / 3.0
        centroids[t, 2] = (z0 + z1 + z2) / 3.0
        # area vector (x1 - x0) x (x2 - x0) / 2 = e2 x (-e1) / 2
        v0, v1, v2 = -e10, -e11, -e12
        a0 = 0.5 * (e21 * v2 - e22 * v1)
        a1 = 0.5 * (e22 * v0 - e20 * v2)
        a2 = 0.5 * (e20 * v1 - e21 * v0)
        avec[t, 0], avec[t, 1], avec[t, 2] = a0, a1, a2
        area = np.sqrt(a0 ** 2 + a1 ** 2 + a2 ** 2)
        areas[t] = area
        l0 = e00 ** 2 + e01 ** 2 + e02 ** 2
        l1 = e10 ** 2 + e11 ** 2 + e12 ** 2
        l2 = e20 ** 2 + e21 ** 2 + e22 ** 2
        d0 = -(e10 * e20 + e11 * e21 + e12 * e22)      # |e1||e2| cos(angle at corner 0)
        d1 = -(e20 * e00 + e21 * e01 + e22 * e02)
        d2 = -(e00 * e10 + e01 * e11 + e02 * e12)
        longest[t] = np.sqrt(max(l0, max(l1, l2)))
        if d0 < 0.0 or d1 < 0.0 or d2 < 0.0:            # obtuse: half to that corner
            obtuse = 2 if d2 < 0.0 else (1 if d1 < 0.0 else 0)
            for k in range(3):
                shares[t, k] = (0.5 if k == obtuse else 0.25) * area
        else:
            shares[t, 0] = (l1 * d1 + l2 * d2) / (2.0 * area) / 8.0
            shares[t, 1] = (l2 * d2 + l0 * d0) / (2.0 * area) / 8.0
            shares[t, 2] = (l0 * d0 + l1 * d1) / (2.0 * area) / 8.0
    return avec, shares, longest, centroids, areas


@numba.njit(cache=True, parallel=True)
def _node_geometry_kernel(ptr, corners, avec, shares):
    """Mixed Voronoi nodal areas ``(N,)`` and unit vertex normals ``(N, 3)`` from the face
    data of :func:`_face_geometry_kernel`: node ``i`` sums its corners ``corners[ptr[i]:
    ptr[i + 1]]`` (flat indices ``3 f + k``, ascending), the order of :func:`scatter_corners`."""
    n = ptr.shape[0] - 1
    areas = np.empty(n)
    normals = np.empty((n, 3))
    for i in numba.prange(n):
        a, s0, s1, s2 = 0.0, 0.0, 0.0, 0.0
        for p in range(ptr[i], ptr[i + 1]):
            f, k = corners[p] // 3, corners[p] % 3
            a += shares[f, k]
            s0 += avec[f, 0]
            s1 += avec[f, 1]
            s2 += avec[f, 2]
        norm = np.sqrt(s0 ** 2 + s1 ** 2 + s2 ** 2)
        areas[i] = a
        normals[i, 0], normals[i, 1], normals[i, 2] = s0 / norm, s1 / norm, s2 / norm
    return areas, normals


def mixed_areas(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mixed Voronoi nodal areas (Meyer et al. 2003), ``(N,)``.

    The area docs/model.md section 2 prescribes for the membrane load density: on
    an inscribed sphere mesh ``grad(area)_i / A_i = (2/R) n_i`` at every node.
    """
    return scatter_corners(faces, mixed_area_shares(nodes, faces), len(nodes))


def volume_gradient(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact gradient of :func:`enclosed_volume` with respect to the nodes, ``(N, 3)``.

    ``dV/dx_i = (1/6) sum_{f ni i} x_j x x_k`` over the faces ``(i, j, k)``
    (cyclic) around node ``i``, which on a closed surface equals one third of
    their area vectors, ``(1/3) sum_f A_f n_f`` (docs/model.md section 7.5).
    """
    a = face_area_vectors(nodes, faces)
    return scatter_corners(faces, np.repeat(a[:, None, :] / 3.0, 3, axis=1), len(nodes))


def enclosed_volume(nodes: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed, outward-oriented surface (divergence theorem)."""
    x0, x1, x2 = nodes[faces[:, 0]], nodes[faces[:, 1]], nodes[faces[:, 2]]
    return float(np.einsum("md,md->", x0, np.cross(x1, x2)) / 6.0)


# ---------------------------------------------------------------------------
# topology
# ---------------------------------------------------------------------------

class Derived:
    """The store of what other modules build once from a frozen object (a mesh, a topology)."""

    @cached_property
    def derived(self) -> dict:
        """The entries built so far, keyed by ``(what, parameters)``."""
        return {}

    def derive(self, key: tuple, build):
        """The entry ``key``, built by ``build()`` the first time it is asked for. The
        object is frozen, so an entry stays valid as long as the object lives."""
        store = self.derived
        if key not in store:
            store[key] = build()
        return store[key]


@dataclasses.dataclass(frozen=True, eq=False)
class Topology(Derived):
    """Connectivity of a triangle mesh, built once from ``faces``.

    Attributes
    ----------
    faces : (M, 3) int64
    n_nodes : int
    edges : (E, 2) int64, unique undirected edges with ``edges[:, 0] < edges[:, 1]``
    edge_faces : (E, 2) int64, the two faces sharing each edge (-1 if boundary)
    face_edges : (M, 3) int64, edge index opposite each corner... of the face,
        i.e. ``face_edges[m, k]`` joins corners ``k+1`` and ``k+2``
    vertex_faces_ptr, vertex_faces : CSR lists of the faces around each node
    neighbors_ptr, neighbors : CSR lists of each node's one-ring nodes (sorted)
    """

    faces: np.ndarray
    n_nodes: int

    @cached_property
    def _edge_data(self):
        f = self.faces
        half = np.concatenate([f[:, [1, 2]], f[:, [2, 0]], f[:, [0, 1]]])   # opposite corner 0,1,2
        key = np.sort(half, axis=1)
        edges, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        m = len(f)
        face_edges = inverse.reshape(3, m).T.copy()
        face_of_half = np.tile(np.arange(m), 3)
        order = np.argsort(inverse, kind="stable")
        counts = np.bincount(inverse, minlength=len(edges))
        edge_faces = -np.ones((len(edges), 2), dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        edge_faces[:, 0] = face_of_half[order[starts]]
        two = counts >= 2
        edge_faces[two, 1] = face_of_half[order[starts[two] + 1]]
        return edges.astype(np.int64), edge_faces, face_edges.astype(np.int64), counts

    @property
    def edges(self) -> np.ndarray:
        return self._edge_data[0]

    @property
    def edge_faces(self) -> np.ndarray:
        return self._edge_data[1]

    @property
    def face_edges(self) -> np.ndarray:
        return self._edge_data[2]

    @cached_property
    def is_closed(self) -> bool:
        """Every edge is shared by exactly two faces."""
        return bool(np.all(self._edge_data[3] == 2))

    @cached_property
    def is_consistently_oriented(self) -> bool:
        """Each edge is traversed once in each direction by its two faces."""
        f = self.faces
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        return len(np.unique(directed, axis=0)) == len(directed)

    @property
    def euler_characteristic(self) -> int:
        return int(self.n_nodes - len(self.edges) + len(self.faces))

    @cached_property
    def _vertex_faces(self):
        f = self.faces.ravel()
        order = np.argsort(f, kind="stable")
        ptr = np.zeros(self.n_nodes + 1, dtype=np.int64)
        ptr[1:] = np.cumsum(np.bincount(f, minlength=self.n_nodes))
        return ptr, (order // 3).astype(np.int64), order.astype(np.int64)

    @property
    def vertex_faces_ptr(self) -> np.ndarray:
        return self._vertex_faces[0]

    @property
    def vertex_faces(self) -> np.ndarray:
        return self._vertex_faces[1]

    @property
    def vertex_corners(self) -> np.ndarray:
        """Flat corner indices ``3 f + k`` of each node's faces, aligned with
        :attr:`vertex_faces` (face order ascending)."""
        return self._vertex_faces[2]

    @cached_property
    def _neighbors(self):
        e = self.edges
        both = np.concatenate([e, e[:, ::-1]])
        order = np.lexsort((both[:, 1], both[:, 0]))
        both = both[order]
        ptr = np.zeros(self.n_nodes + 1, dtype=np.int64)
        ptr[1:] = np.cumsum(np.bincount(both[:, 0], minlength=self.n_nodes))
        return ptr, both[:, 1].copy()

    @property
    def neighbors_ptr(self) -> np.ndarray:
        return self._neighbors[0]

    @property
    def neighbors(self) -> np.ndarray:
        return self._neighbors[1]

    def one_ring(self, i: int) -> np.ndarray:
        """Nodes adjacent to node ``i``, sorted, ``(k,)``."""
        p = self.neighbors_ptr
        return self.neighbors[p[i]:p[i + 1]]

    def faces_of(self, i: int) -> np.ndarray:
        """Faces having node ``i`` as a corner, ``(k,)``."""
        p = self.vertex_faces_ptr
        return self.vertex_faces[p[i]:p[i + 1]]

    @cached_property
    def valence(self) -> np.ndarray:
        """Number of one-ring neighbours of each node, ``(N,)``."""
        return np.diff(self.neighbors_ptr)


# ---------------------------------------------------------------------------
# the mesh object
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Mesh(Derived):
    """A closed triangulated surface: positions plus shared topology.

    Parameters
    ----------
    nodes : (N, 3) float64
        Node positions.
    faces : (M, 3) int64
        Corner indices, outward (counter-clockwise) orientation.
    topology : Topology, optional
        Shared connectivity; built from ``faces`` when omitted.
    """

    nodes: np.ndarray
    faces: np.ndarray
    topology: Topology = dataclasses.field(default=None, repr=False)

    def __post_init__(self):
        nodes = np.ascontiguousarray(self.nodes, dtype=np.float64)
        faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if nodes.ndim != 2 or nodes.shape[1] != 3:
            raise ValueError(f"nodes must have shape (N, 3), got {nodes.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"faces must have shape (M, 3), got {faces.shape}")
        if not np.all(np.isfinite(nodes)):
            raise ValueError("nodes contain NaN or infinite values")
        if faces.size and (faces.min() < 0 or faces.max() >= len(nodes)):
            raise ValueError(f"faces index nodes outside 0..{len(nodes) - 1}")
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "faces", faces)
        if self.topology is None:
            object.__setattr__(self, "topology", Topology(faces, len(nodes)))
        elif self.topology.n_nodes != len(nodes):
            raise ValueError("topology and nodes disagree on the number of nodes")

    def with_nodes(self, nodes: np.ndarray) -> "Mesh":
        """The same surface (same topology object) at new positions ``(N, 3)``."""
        nodes = np.asarray(nodes, dtype=np.float64)
        if nodes.shape != self.nodes.shape:
            raise ValueError(f"nodes must have shape {self.nodes.shape}, got {nodes.shape}")
        return Mesh(nodes, self.faces, self.topology)

    # sizes --------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    # geometry (cached) -----------------------------------------------------
    @cached_property
    def _face_geometry(self):
        return _face_geometry_kernel(self.nodes, self.faces)

    @cached_property
    def face_area_vectors(self) -> np.ndarray:
        """``(M, 3)`` area-weighted outward normals."""
        return self._face_geometry[0]

    @cached_property
    def face_areas(self) -> np.ndarray:
        """``(M,)`` face areas."""
        return self._face_geometry[4]

    @cached_property
    def face_normals(self) -> np.ndarray:
        """``(M, 3)`` outward unit normals of the faces."""
        return self.face_area_vectors / self.face_areas[:, None]

    @cached_property
    def face_centroids(self) -> np.ndarray:
        """``(M, 3)`` face centroids."""
        return self._face_geometry[3]

    @cached_property
    def barycentric_areas(self) -> np.ndarray:
        """``(N,)`` nodal areas by barycentric thirds."""
        return scatter_corners(self.faces, np.repeat(self.face_areas[:, None] / 3.0, 3, axis=1),
                               self.n_nodes)

    @property
    def longest_edge(self) -> float:
        """Length of the longest edge."""
        return float(self._face_geometry[2].max())

    @cached_property
    def mixed_area_shares(self) -> np.ndarray:
        """``(M, 3)`` mixed Voronoi shares of each face's corners."""
        return self._face_geometry[1]

    @cached_property
    def _node_geometry(self):
        topo = self.topology
        return _node_geometry_kernel(topo.vertex_faces_ptr, topo.vertex_corners,
                                     self.face_area_vectors, self.mixed_area_shares)

    @cached_property
    def mixed_areas(self) -> np.ndarray:
        """``(N,)`` mixed Voronoi nodal areas (Meyer et al. 2003)."""
        return self._node_geometry[0]

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """``(N, 3)`` outward unit normals at the nodes (area-weighted face normals)."""
        return self._node_geometry[1]

    @property
    def area(self) -> float:
        """Total surface area."""
        return float(self.face_areas.sum())

    @property
    def volume(self) -> float:
        """Enclosed volume (positive for outward orientation)."""
        return enclosed_volume(self.nodes, self.faces)

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """``(E,)`` lengths of the unique edges."""
        e = self.topology.edges
        return np.linalg.norm(self.nodes[e[:, 1]] - self.nodes[e[:, 0]], axis=1)

    @property
    def mean_edge_length(self) -> float:
        """Mean length of the unique edges (the mesh size ``h``)."""
        return float(self.edge_lengths.mean())

    @property
    def centroid(self) -> np.ndarray:
        """``(3,)`` centroid of the enclosed volume."""
        x0, x1, x2 = (self.nodes[self.faces[:, k]] for k in range(3))
        v = np.einsum("md,md->m", x0, np.cross(x1, x2)) / 6.0
        return (v[:, None] * (x0 + x1 + x2) / 4.0).sum(axis=0) / v.sum()


# ---------------------------------------------------------------------------
# the icosphere
# ---------------------------------------------------------------------------

def _icosahedron():
    t = (1.0 + 5.0 ** 0.5) / 2.0
    v = np.array([
        [-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
        [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
        [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1],
    ], dtype=np.float64)
    f = np.array([
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ], dtype=np.int64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def _subdivide(nodes: np.ndarray, faces: np.ndarray):
    """Split every triangle into four through its edge midpoints (projected on the unit sphere)."""
    topo = Topology(faces, len(nodes))
    edges = topo.edges
    mid = nodes[edges[:, 0]] + nodes[edges[:, 1]]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    new_nodes = np.concatenate([nodes, mid])
    m = len(nodes) + topo.face_edges            # midpoint node opposite each corner
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    mab, mbc, mca = m[:, 2], m[:, 0], m[:, 1]
    new_faces = np.concatenate([
        np.stack([a, mab, mca], 1), np.stack([b, mbc, mab], 1),
        np.stack([c, mca, mbc], 1), np.stack([mab, mbc, mca], 1),
    ])
    return new_nodes, new_faces


def icosphere(level: int, radius: float = 1.0, center=(0.0, 0.0, 0.0)) -> Mesh:
    """The icosahedron subdivided ``level`` times, nodes on a sphere.

    Level ``L`` has ``10 * 4**L + 2`` nodes and ``20 * 4**L`` faces
    (L = 3: 642 / 1 280; L = 5: 10 242 / 20 480), outward orientation.

    Parameters
    ----------
    level : int >= 0
    radius : float > 0
        Sphere radius (length units of the caller).
    center : (3,) float
        Sphere centre.
    """
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)):
        raise ValueError(f"level must be an integer >= 0, got {level!r}")
    if level < 0 or level > 8:
        raise ValueError(f"level must be between 0 and 8, got {level}")
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    center = np.asarray(center, dtype=np.float64)
    if center.shape != (3,) or not np.all(np.isfinite(center)):
        raise ValueError(f"center must be 3 finite numbers, got {center!r}")
    nodes, faces = _icosahedron()
    for _ in range(int(level)):
        nodes, faces = _subdivide(nodes, faces)
    nodes, faces = spatial_order(nodes, faces)
    return Mesh(nodes * float(radius) + center, faces)


def _morton_keys(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """Z-order (Morton) keys of points ``(K, 3)``: 3 x ``bits`` interleaved bits."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / np.where(hi > lo, hi - lo, 1.0) * (2**bits - 1)).astype(np.int64)
    key = np.zeros(len(points), dtype=np.int64)
    for b in range(bits):
        for d in range(3):
            key |= ((q[:, d] >> b) & 1) << (3 * b + d)
    return key


def spatial_order(nodes: np.ndarray, faces: np.ndarray):
    """Renumber nodes and faces along a Z-order curve (same surface, same orientation).

    Neighbouring nodes and faces then sit close together in memory, so the
    per-node loops over nearby faces (quadrature corrections, contact) hit the
    cache instead of main memory. Returns ``(nodes, faces)``.
    """
    order = np.argsort(_morton_keys(nodes), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    nodes = nodes[order]
    faces = rank[faces]
    faces = faces[np.argsort(_morton_keys(nodes[faces].mean(axis=1)), kind="stable")]
    return np.ascontiguousarray(nodes), np.ascontiguousarray(faces)

"""Visibility graph over buffered obstacle vertices (paper Section III-B-1a, Fig. 6).

The graph is split in two so that the expensive part can be computed on the
ground and sent over the link (paper Section V: "the visibility graph and the
buffer zone can be calculated ahead and stored on board"):

* :class:`StaticGraph` -- built once from the buffered obstacles only: the
  usable vertices (nodes), the mutually visible node pairs (edges) with their
  lengths, and which obstacle each node belongs to.  Serialisable to plain
  lists with :meth:`StaticGraph.to_arrays` / :meth:`StaticGraph.from_arrays`.
  :meth:`StaticGraph.add_obstacle` updates it incrementally for a pop-up
  obstacle (equal to a full rebuild).
* :class:`QueryGraph` -- the cheap onboard part, from
  :meth:`StaticGraph.with_endpoints`: which nodes the UAV's position (start)
  and the target see, vectorised over all nodes.

Visibility uses exactly the predicates of :mod:`onboard.geometry.planar`: a segment
is blocked if it enters the interior of a buffered obstacle deeper than
:data:`~onboard.geometry.planar.INTERIOR_TOL_M` or runs along a wall where two
buffers touch edge to edge.  A vertex strictly inside another buffer (or in
the middle of such a wall) is not a usable node.  Segments along buffer
edges, through vertices or touching corners are visible.

Each segment is tested only against the polygons that can block it
(:mod:`onboard.planning.sightlines`: bounding boxes for small problems,
angular cones for large ones), with the all-pairs arithmetic, so the graph is
the all-pairs graph bit for bit; ``method="all_pairs"`` keeps the reference.

Node numbering in a :class:`QueryGraph`: ``0 .. n-1`` are the static nodes,
``n`` is the start (:attr:`QueryGraph.start`) and ``n + 1`` the target
(:attr:`QueryGraph.target`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.errors import GeometryError
from onboard.geometry.planar import (
    ConvexPolygon,
    points_on_shared_edges,
    segments_on_shared_edges,
    shared_edges,
)
from onboard.planning.sightlines import HalfPlaneTable, box_candidates, triples_blocked, visible_from

__all__ = ["StaticGraph", "QueryGraph", "GRAPH_FORMAT_VERSION", "BUILD_METHODS"]

_log = logging.getLogger(__name__)

#: Version number written by :meth:`StaticGraph.to_arrays`.
GRAPH_FORMAT_VERSION: int = 1

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Upper bound on elements of one (segments x half-planes) work array.
_CHUNK_ELEMENTS = 1 << 17
#: Visibility methods of :meth:`StaticGraph.build` and :meth:`StaticGraph.with_endpoints`:
#: ``"pruned"`` (default; exact angular pruning, :mod:`onboard.planning.sightlines`) and
#: ``"all_pairs"`` (every segment against every half-plane: the reference it is tested against).
BUILD_METHODS: tuple[str, ...] = ("pruned", "all_pairs")
#: Up to this many (pair x half-plane) elements the ``"pruned"`` build tests each pair only against the
#: polygons whose (widened) bounding box its own box overlaps, found by comparing every pair with every
#: box; above it, the angular cones.  Same verdicts either way; the crossover is measured (docs/planning.md).
_DENSE_ELEMENTS = 1 << 17
#: The same choice for :meth:`StaticGraph.with_endpoints` (its 2 n segments) ...
_DENSE_QUERY_ELEMENTS = 1 << 15
#: ... which below this many elements tests every segment against every half-plane in one batch.
_TINY_QUERY_ELEMENTS = 1 << 12


def _pair_blocked(
    planes: HalfPlaneTable,
    shared: FloatArray,
    p_m: FloatArray,
    q_m: FloatArray,
    mp: FloatArray,
    mq: FloatArray,
) -> BoolArray:
    """Blocked flags for segments p->q with precomputed margins, chunked."""
    m = max(len(p_m), len(q_m))
    out = np.zeros(m, dtype=bool)
    h = max(1, planes.normals.shape[0])
    step = max(1, _CHUNK_ELEMENTS // h)
    for lo in range(0, m, step):
        hi = min(m, lo + step)
        s0 = mp if len(mp) == 1 else mp[lo:hi]
        s1 = mq if len(mq) == 1 else mq[lo:hi]
        s0, s1 = np.broadcast_arrays(s0, s1)
        out[lo:hi] = planes.blocked(s0, s1)
    if len(shared):
        p, q = np.broadcast_arrays(np.atleast_2d(p_m), np.atleast_2d(q_m))
        out |= segments_on_shared_edges(p, q, shared)
    return out


def _check_method(where: str, method: str) -> None:
    if method not in BUILD_METHODS:
        raise GeometryError(f"{where}: unknown method {method!r}; expected one of {', '.join(BUILD_METHODS)}")


def _pairs(n: int) -> tuple[IntArray, IntArray]:
    """Every node pair ``i < j`` in lexicographic order (``np.triu_indices(n, 1)``, without its n x n mask)."""
    run = np.arange(n - 1, -1, -1, dtype=np.int64)
    ii = np.repeat(np.arange(n, dtype=np.int64), run)
    jj = np.arange(len(ii), dtype=np.int64) - np.repeat(np.cumsum(run) - run, run) + ii + 1
    return ii, jj


def _visible_boxes(
    planes: HalfPlaneTable, sources_m: FloatArray, source_margins: FloatArray, nodes_m: FloatArray, node_margins: FloatArray
) -> BoolArray:
    """``(m, n)`` visibility of every source-node segment (walls aside), pruned by bounding boxes: every
    segment's box against every widened polygon box, then the exact test of the overlaps (small problems)."""
    m, n = len(sources_m), len(nodes_m)
    src = np.repeat(np.arange(m, dtype=np.int64), n)
    node = np.tile(np.arange(n, dtype=np.int64), m)
    seg, poly = box_candidates(planes, sources_m[src], nodes_m[node])
    hit = triples_blocked(planes, source_margins, node_margins, src[seg], node[seg], poly)
    vis = np.ones((m, n), dtype=bool)
    vis[src[seg[hit]], node[seg[hit]]] = False
    return vis


def _edges_pruned(
    planes: HalfPlaneTable, shared: FloatArray, pts: FloatArray, margins: FloatArray
) -> tuple[IntArray, FloatArray]:
    """Visible edges (i, j), i < j, lexicographic, with lengths: the pruned test of every pair.

    Each pair is tested only against the polygons that can block it: those whose widened bounding
    box its box overlaps (small problems) or those in its angular cone (:func:`visible_from`).
    """
    n = len(pts)
    if n * (n - 1) // 2 * planes.n_planes <= _DENSE_ELEMENTS:
        ii, jj = _pairs(n)
        seg, poly = box_candidates(planes, pts[ii], pts[jj])
        hit = triples_blocked(planes, margins, margins, ii[seg], jj[seg], poly)
        free = np.ones(len(ii), dtype=bool)
        free[seg[hit]] = False
        ii, jj = ii[free], jj[free]
    else:
        vis = visible_from(planes, pts, margins, pts, margins, exclude_upto=np.arange(n, dtype=np.int64))
        ii, jj = np.nonzero(vis)
    if len(shared) and len(ii):
        on_wall = segments_on_shared_edges(pts[ii], pts[jj], shared)
        ii, jj = ii[~on_wall], jj[~on_wall]
    ed = np.column_stack((ii, jj)).astype(np.int64)
    d = pts[ed[:, 1]] - pts[ed[:, 0]]
    return ed, np.hypot(d[:, 0], d[:, 1])


class StaticGraph:
    """Visibility graph among the usable vertices of buffered obstacles.

    Build with :meth:`build`; the constructor is for deserialisation and takes
    already consistent arrays (use :meth:`from_arrays` for untrusted input).

    Parameters
    ----------
    polygons:
        Buffered obstacles, in order.
    node_obstacle:
        ``(n,)`` index into ``polygons`` of each node's obstacle.
    node_vertex:
        ``(n,)`` index of each node's vertex within its obstacle.
    edges:
        ``(m, 2)`` node index pairs ``i < j``, lexicographically sorted.
    lengths_m:
        ``(m,)`` edge lengths, metres.
    """

    __slots__ = (
        "_polygons",
        "_nodes",
        "_node_obstacle",
        "_node_vertex",
        "_edges",
        "_lengths",
        "_planes",
        "_shared",
        "_node_margins",
        "_indptr",
        "_indices",
        "_weights",
        "_edge_keys",
        "_csr_lists",
    )

    def __init__(
        self,
        polygons: Sequence[ConvexPolygon],
        node_obstacle: ArrayLike,
        node_vertex: ArrayLike,
        edges: ArrayLike,
        lengths_m: ArrayLike,
    ) -> None:
        polys = tuple(polygons)
        self._setup(polys, node_obstacle, node_vertex, edges, lengths_m, HalfPlaneTable(polys), shared_edges(polys), None)

    @classmethod
    def _assemble(
        cls,
        polygons: tuple[ConvexPolygon, ...],
        node_obstacle: ArrayLike,
        node_vertex: ArrayLike,
        edges: ArrayLike,
        lengths_m: ArrayLike,
        planes: HalfPlaneTable,
        shared: FloatArray,
        node_margins: FloatArray | None,
    ) -> StaticGraph:
        """A graph from arrays the builder already has (its half-planes, walls and node margins: computed once)."""
        g = cls.__new__(cls)
        g._setup(polygons, node_obstacle, node_vertex, edges, lengths_m, planes, shared, node_margins)
        return g

    def _setup(
        self,
        polygons: tuple[ConvexPolygon, ...],
        node_obstacle: ArrayLike,
        node_vertex: ArrayLike,
        edges: ArrayLike,
        lengths_m: ArrayLike,
        planes: HalfPlaneTable,
        shared: FloatArray,
        node_margins: FloatArray | None,
    ) -> None:
        self._polygons = polygons
        self._node_obstacle = np.asarray(node_obstacle, dtype=np.int64).reshape(-1)
        self._node_vertex = np.asarray(node_vertex, dtype=np.int64).reshape(-1)
        self._edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        self._lengths = np.asarray(lengths_m, dtype=np.float64).reshape(-1)
        if self._polygons and len(self._node_obstacle):
            verts = np.concatenate([p.vertices_m for p in self._polygons])
            nodes: FloatArray = verts[planes.starts[self._node_obstacle] + self._node_vertex].reshape(-1, 2)
        else:
            nodes = np.zeros((0, 2))
        self._nodes = nodes
        self._planes = planes
        self._shared = shared
        self._node_margins = planes.margins(self._nodes) if node_margins is None else node_margins
        n = len(self._nodes)
        # Symmetric CSR adjacency, rows sorted by column.
        rows = np.concatenate((self._edges[:, 0], self._edges[:, 1]))
        cols = np.concatenate((self._edges[:, 1], self._edges[:, 0]))
        w = np.concatenate((self._lengths, self._lengths))
        order = np.lexsort((cols, rows))
        self._indices = cols[order]
        self._weights = w[order]
        self._indptr = np.concatenate(([0], np.cumsum(np.bincount(rows, minlength=n)))).astype(np.int64)
        # i * n + j for every edge i < j: has_edge is a set look-up (the read-outs ask it per hop)
        self._edge_keys = frozenset((self._edges[:, 0] * n + self._edges[:, 1]).tolist())
        # the read-outs walk one vertex at a time: Python lists beat array slices there
        self._csr_lists = (self._indptr.tolist(), self._indices.tolist(), self._weights.tolist())
        for arr in (
            self._nodes,
            self._node_obstacle,
            self._node_vertex,
            self._edges,
            self._lengths,
            self._node_margins,
            self._indices,
            self._weights,
            self._indptr,
        ):
            arr.setflags(write=False)

    # ------------------------------------------------------------------ build
    @classmethod
    def build(cls, polygons: Iterable[ConvexPolygon], *, method: str = "pruned") -> StaticGraph:
        """Full construction from buffered obstacles (ground-station work).

        Parameters
        ----------
        polygons:
            Buffered obstacles (see :func:`onboard.geometry.planar.buffer_polygon`).
        method:
            ``"pruned"`` (default): each vertex pair is tested only against
            the polygons in its angular cone (:mod:`onboard.planning.sightlines`).
            ``"all_pairs"``: every pair against every half-plane, O(n^2 H),
            the reference.  Both give the same graph (same nodes, edges and
            lengths, bit for bit; tested on random scenes).

        Returns
        -------
        StaticGraph
            Nodes are the vertices not strictly inside another buffer, in
            obstacle then vertex order; edges join mutually visible nodes.

        Raises
        ------
        GeometryError
            If an obstacle is not a :class:`ConvexPolygon` or the method is unknown.
        """
        polys = tuple(polygons)
        for i, p in enumerate(polys):
            if not isinstance(p, ConvexPolygon):
                raise GeometryError(f"StaticGraph.build: obstacle {i} is {type(p).__name__}, not ConvexPolygon")
        _check_method("StaticGraph.build", method)
        planes = HalfPlaneTable(polys)
        shared = shared_edges(polys)
        obst, vert, pts = cls._candidate_vertices(polys, range(len(polys)))
        usable = ~planes.interior_any(planes.margins(pts))
        if len(shared):
            usable &= ~points_on_shared_edges(pts, shared)
        obst, vert, pts = obst[usable], vert[usable], pts[usable]
        margins = planes.margins(pts)
        if method == "all_pairs":
            edges, lengths = cls._edges_from(planes, shared, pts, margins, np.arange(len(pts)))
        else:
            edges, lengths = _edges_pruned(planes, shared, pts, margins)
        _log.debug("built visibility graph: %d obstacles, %d nodes, %d edges", len(polys), len(pts), len(edges))
        return cls._assemble(polys, obst, vert, edges, lengths, planes, shared, margins)

    @staticmethod
    def _candidate_vertices(
        polys: Sequence[ConvexPolygon], which: Iterable[int]
    ) -> tuple[IntArray, IntArray, FloatArray]:
        obst: list[int] = []
        vert: list[int] = []
        pts: list[FloatArray] = []
        for i in which:
            k = len(polys[i])
            obst.extend([i] * k)
            vert.extend(range(k))
            pts.append(polys[i].vertices_m)
        if not pts:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 2))
        return np.array(obst, dtype=np.int64), np.array(vert, dtype=np.int64), np.concatenate(pts)

    @staticmethod
    def _edges_from(
        planes: HalfPlaneTable,
        shared: FloatArray,
        pts: FloatArray,
        margins: FloatArray,
        sources: IntArray,
    ) -> tuple[IntArray, FloatArray]:
        """Visible edges (i, j) for i in ``sources`` and every j > i: the all-pairs reference, one row at a time."""
        n = len(pts)
        e_i: list[IntArray] = []
        e_j: list[IntArray] = []
        for i in sources.tolist():
            j = np.arange(i + 1, n)
            if len(j) == 0:
                continue
            blocked = _pair_blocked(planes, shared, pts[i][None, :], pts[j], margins[i][None, :], margins[j])
            keep = j[~blocked]
            e_i.append(np.full(len(keep), i, dtype=np.int64))
            e_j.append(keep)
        if not e_i:
            return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
        ed = np.column_stack((np.concatenate(e_i), np.concatenate(e_j)))
        d = pts[ed[:, 1]] - pts[ed[:, 0]]
        return ed, np.hypot(d[:, 0], d[:, 1])

    def add_obstacle(self, buffered_poly: ConvexPolygon) -> StaticGraph:
        """A new graph with one more (pop-up) buffered obstacle, computed incrementally.

        Removes nodes that fall inside the new buffer, removes edges it blocks,
        and adds its usable vertices with their visible edges.  The result is
        equal (same nodes in the same order, same edges) to
        ``StaticGraph.build(self.polygons + (buffered_poly,))``.

        Parameters
        ----------
        buffered_poly:
            The new obstacle, already buffered.

        Returns
        -------
        StaticGraph
            The updated graph (``self`` is unchanged).
        """
        if not isinstance(buffered_poly, ConvexPolygon):
            raise GeometryError(f"add_obstacle: expected ConvexPolygon, got {type(buffered_poly).__name__}")
        polys = self._polygons + (buffered_poly,)
        new_id = len(polys) - 1
        planes = HalfPlaneTable(polys)
        one = HalfPlaneTable((buffered_poly,))
        shared_all = shared_edges(polys)
        # Shared pieces that involve the new polygon are the new ones.
        old_keys = {tuple(np.round(s, 12).ravel()) for s in self._shared}
        new_shared = np.array(
            [s for s in shared_all if tuple(np.round(s, 12).ravel()) not in old_keys]
        ).reshape(-1, 2, 2)
        # 1. Old nodes swallowed by the new buffer.
        m_new = one.margins(self._nodes)
        keep = ~one.interior_any(m_new)
        if len(new_shared):
            keep &= ~points_on_shared_edges(self._nodes, new_shared)
        # 2. Old edges blocked by the new buffer.
        e = self._edges
        if len(e):
            eb = _pair_blocked(one, new_shared, self._nodes[e[:, 0]], self._nodes[e[:, 1]], m_new[e[:, 0]], m_new[e[:, 1]])
            ek = ~eb & keep[e[:, 0]] & keep[e[:, 1]]
        else:
            ek = np.zeros(0, dtype=bool)
        remap = np.cumsum(keep) - 1
        old_edges = remap[e[ek]] if len(e) else np.zeros((0, 2), dtype=np.int64)
        old_lengths = self._lengths[ek]
        # 3. New vertices.
        obst_n, vert_n, pts_n = self._candidate_vertices(polys, [new_id])
        usable_n = ~planes.interior_any(planes.margins(pts_n))
        if len(shared_all):
            usable_n &= ~points_on_shared_edges(pts_n, shared_all)
        obst = np.concatenate((self._node_obstacle[keep], obst_n[usable_n]))
        vert = np.concatenate((self._node_vertex[keep], vert_n[usable_n]))
        pts = np.concatenate((self._nodes[keep], pts_n[usable_n]))
        n_old = int(keep.sum())
        margins = planes.margins(pts)
        # 4. Edges from new nodes to every old node and to the new nodes after them.
        k_new = len(pts) - n_old
        if k_new:
            if k_new * len(pts) * planes.n_planes <= _DENSE_QUERY_ELEMENTS:
                vis = _visible_boxes(planes, pts[n_old:], margins[n_old:], pts, margins)
            else:
                vis = visible_from(planes, pts[n_old:], margins[n_old:], pts, margins)
            cols = np.arange(len(pts))
            vis &= (cols[None, :] < n_old) | (cols[None, :] > (n_old + np.arange(k_new))[:, None])
            ii, jj = np.nonzero(vis)
            ii = ii + n_old
            if len(shared_all) and len(ii):
                on_wall = segments_on_shared_edges(pts[ii], pts[jj], shared_all)
                ii, jj = ii[~on_wall], jj[~on_wall]
            new_edges = np.column_stack((np.minimum(ii, jj), np.maximum(ii, jj))).astype(np.int64)
        else:
            new_edges = np.zeros((0, 2), dtype=np.int64)
        edges = np.concatenate((old_edges.reshape(-1, 2), new_edges))
        d = pts[edges[:, 1]] - pts[edges[:, 0]]
        lengths = np.concatenate((old_lengths, np.hypot(d[len(old_edges):, 0], d[len(old_edges):, 1])))
        order = np.lexsort((edges[:, 1], edges[:, 0]))
        return StaticGraph._assemble(polys, obst, vert, edges[order], lengths[order], planes, shared_all, margins)

    # ------------------------------------------------------------- accessors
    @property
    def polygons(self) -> tuple[ConvexPolygon, ...]:
        """The buffered obstacles."""
        return self._polygons

    @property
    def nodes_m(self) -> FloatArray:
        """``(n, 2)`` node coordinates (usable buffered vertices), metres."""
        return self._nodes

    @property
    def node_obstacle(self) -> IntArray:
        """``(n,)`` obstacle index of each node."""
        return self._node_obstacle

    @property
    def node_vertex(self) -> IntArray:
        """``(n,)`` vertex index of each node within its obstacle."""
        return self._node_vertex

    @property
    def edges(self) -> IntArray:
        """``(m, 2)`` visible node pairs ``i < j``, lexicographically sorted."""
        return self._edges

    @property
    def lengths_m(self) -> FloatArray:
        """``(m,)`` edge lengths, metres."""
        return self._lengths

    @property
    def n_nodes(self) -> int:
        """Number of static nodes."""
        return len(self._nodes)

    @property
    def csr(self) -> tuple[IntArray, IntArray, FloatArray]:
        """Symmetric adjacency ``(indptr, indices, lengths_m)`` in CSR form, rows sorted."""
        return self._indptr, self._indices, self._weights

    @property
    def csr_lists(self) -> tuple[list[int], list[int], list[float]]:
        """:attr:`csr` as Python lists (for the vertex-by-vertex read-outs; do not modify)."""
        return self._csr_lists

    def neighbours(self, i: int) -> tuple[IntArray, FloatArray]:
        """Visible nodes of static node ``i`` and their distances (m)."""
        a, b = self._indptr[i], self._indptr[i + 1]
        return self._indices[a:b], self._weights[a:b]

    def has_edge(self, i: int, j: int) -> bool:
        """True if static nodes ``i`` and ``j`` see each other."""
        a, b = (i, j) if i < j else (j, i)
        return a * len(self._nodes) + b in self._edge_keys

    def edge_set(self) -> set[tuple[int, int]]:
        """Edges as a set of ``(i, j)`` tuples, ``i < j`` (for tests and debugging)."""
        return {(int(i), int(j)) for i, j in self._edges}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StaticGraph):
            return NotImplemented
        return (
            self._polygons == other._polygons
            and np.array_equal(self._node_obstacle, other._node_obstacle)
            and np.array_equal(self._node_vertex, other._node_vertex)
            and np.array_equal(self._edges, other._edges)
            and np.allclose(self._lengths, other._lengths, rtol=0, atol=1e-9)
        )

    # __eq__ without __hash__: Python sets __hash__ = None, so a StaticGraph (mutable arrays) is unhashable

    def __repr__(self) -> str:
        return f"StaticGraph({len(self._polygons)} obstacles, {self.n_nodes} nodes, {len(self._edges)} edges)"

    # --------------------------------------------------------- serialisation
    def to_arrays(self) -> dict[str, Any]:
        """Plain-list form for a link or a file (JSON/msgpack friendly).

        Returns
        -------
        dict
            ``format`` (int), ``polygons_m`` (list of vertex lists, metres),
            ``node_obstacle``, ``node_vertex`` (lists of int), ``edges``
            (list of ``[i, j]``), ``lengths_m`` (list of float, metres).
        """
        return {
            "format": GRAPH_FORMAT_VERSION,
            "polygons_m": [p.to_list() for p in self._polygons],
            "node_obstacle": self._node_obstacle.tolist(),
            "node_vertex": self._node_vertex.tolist(),
            "edges": self._edges.tolist(),
            "lengths_m": self._lengths.tolist(),
        }

    @classmethod
    def from_arrays(cls, data: dict[str, Any]) -> StaticGraph:
        """Inverse of :meth:`to_arrays`, with consistency checks.

        Raises
        ------
        GeometryError
            If a key is missing, the format is unknown, a polygon is invalid,
            or indices / lengths are inconsistent.
        """
        for key in ("format", "polygons_m", "node_obstacle", "node_vertex", "edges", "lengths_m"):
            if key not in data:
                raise GeometryError(f"StaticGraph.from_arrays: missing key {key!r}")
        if data["format"] != GRAPH_FORMAT_VERSION:
            raise GeometryError(
                f"StaticGraph.from_arrays: format {data['format']!r} is not {GRAPH_FORMAT_VERSION}"
            )
        polys = [ConvexPolygon(v) for v in data["polygons_m"]]
        obst = np.asarray(data["node_obstacle"], dtype=np.int64).reshape(-1)
        vert = np.asarray(data["node_vertex"], dtype=np.int64).reshape(-1)
        if len(obst) != len(vert):
            raise GeometryError("StaticGraph.from_arrays: node_obstacle and node_vertex differ in length")
        if len(obst) and (obst.min() < 0 or obst.max() >= len(polys)):
            raise GeometryError("StaticGraph.from_arrays: node_obstacle out of range")
        for o, v in zip(obst.tolist(), vert.tolist(), strict=True):
            if not 0 <= v < len(polys[o]):
                raise GeometryError(f"StaticGraph.from_arrays: vertex {v} out of range for obstacle {o}")
        edges = np.asarray(data["edges"], dtype=np.int64).reshape(-1, 2)
        lengths = np.asarray(data["lengths_m"], dtype=np.float64).reshape(-1)
        if len(edges) != len(lengths):
            raise GeometryError("StaticGraph.from_arrays: edges and lengths_m differ in length")
        if len(edges) and (edges.min() < 0 or edges.max() >= len(obst) or np.any(edges[:, 0] >= edges[:, 1])):
            raise GeometryError("StaticGraph.from_arrays: edges must be node pairs i < j in range")
        g = cls(polys, obst, vert, edges, lengths)
        if len(edges):
            d = g._nodes[edges[:, 1]] - g._nodes[edges[:, 0]]
            if not np.allclose(np.hypot(d[:, 0], d[:, 1]), lengths, rtol=0, atol=1e-6):
                raise GeometryError("StaticGraph.from_arrays: lengths_m do not match node coordinates")
        return g

    # ------------------------------------------------------------ onboard
    def point_blocked(self, point_m: ArrayLike) -> bool:
        """True if a point is inside the buffered obstacles (interior or on a shared wall)."""
        p = np.asarray(point_m, dtype=np.float64).reshape(1, 2)
        if self._planes.interior_any(self._planes.margins(p))[0]:
            return True
        return bool(len(self._shared) and points_on_shared_edges(p, self._shared)[0])

    def segments_blocked(self, starts_m: ArrayLike, ends_m: ArrayLike) -> BoolArray:
        """Vectorised visibility test of arbitrary segments against this graph's obstacles.

        Parameters
        ----------
        starts_m, ends_m:
            ``(m, 2)`` segment end points, metres.

        Returns
        -------
        numpy.ndarray
            ``(m,)`` bool, True where the segment enters the obstacles' interior
            (same predicate as the graph's edges).
        """
        p = np.atleast_2d(np.asarray(starts_m, dtype=np.float64))
        q = np.atleast_2d(np.asarray(ends_m, dtype=np.float64))
        p, q = np.broadcast_arrays(p, q)
        return _pair_blocked(self._planes, self._shared, p, q, self._planes.margins(p), self._planes.margins(q))

    def with_endpoints(self, start_m: ArrayLike, target_m: ArrayLike, *, method: str = "pruned") -> QueryGraph:
        """Add the UAV position and the target (cheap onboard part, vectorised).

        Parameters
        ----------
        start_m:
            ``(2,)`` UAV position (x east, y north), metres.
        target_m:
            ``(2,)`` target point, metres.
        method:
            ``"pruned"`` (default): each start/target-node segment is tested
            only against the polygons in its angular cone; ``"all_pairs"``:
            against every half-plane (the reference; same answer).

        Returns
        -------
        QueryGraph
            The static graph plus start (node ``n``) and target (node ``n+1``).

        Raises
        ------
        GeometryError
            If a point is not a finite ``(2,)`` array, or the method is unknown.
        """
        pts = np.array([start_m, target_m], dtype=np.float64)
        if pts.shape != (2, 2) or not np.all(np.isfinite(pts)):
            raise GeometryError(f"with_endpoints: start_m and target_m must be finite (2,) points, got {pts.tolist()}")
        _check_method("with_endpoints", method)
        n = self.n_nodes
        mp = self._planes.margins(pts)
        inside = self._planes.interior_any(mp)
        if len(self._shared):
            inside |= points_on_shared_edges(pts, self._shared)
        start_blocked, target_blocked = bool(inside[0]), bool(inside[1])
        vis = np.zeros((2, n), dtype=bool)
        direct = False
        work = 2 * n * self._planes.n_planes
        small = work <= _DENSE_QUERY_ELEMENTS
        if not (start_blocked or target_blocked) and (method == "all_pairs" or work <= _TINY_QUERY_ELEMENTS):
            # One batch: start->nodes, target->nodes, start->target.
            p = np.concatenate((np.repeat(pts[:1], n, 0), np.repeat(pts[1:], n, 0), pts[:1]))
            q = np.concatenate((self._nodes, self._nodes, pts[1:]))
            sp = np.concatenate((np.repeat(mp[:1], n, 0), np.repeat(mp[1:], n, 0), mp[:1]))
            sq = np.concatenate((self._node_margins, self._node_margins, mp[1:]))
            blocked = _pair_blocked(self._planes, self._shared, p, q, sp, sq)
            vis = ~blocked[: 2 * n].reshape(2, n)
            direct = not bool(blocked[-1])
        elif not (start_blocked or target_blocked):
            if small:
                vis = _visible_boxes(self._planes, pts, mp, self._nodes, self._node_margins)
            else:
                vis = visible_from(self._planes, pts, mp, self._nodes, self._node_margins)
            if len(self._shared):
                rr, jj = np.nonzero(vis)
                vis[rr, jj] = ~segments_on_shared_edges(pts[rr], self._nodes[jj], self._shared)
            direct = not (bool(self._planes.blocked(mp[:1], mp[1:])[0])
                          or bool(len(self._shared) and segments_on_shared_edges(pts[:1], pts[1:], self._shared)[0]))
        d = self._nodes[None, :, :] - pts[:, None, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        return QueryGraph(
            static=self,
            start_m=pts[0],
            target_m=pts[1],
            start_blocked=start_blocked,
            target_blocked=target_blocked,
            start_visible=vis[0],
            target_visible=vis[1],
            start_dist_m=dist[0],
            target_dist_m=dist[1],
            direct_visible=direct,
            direct_dist_m=float(np.hypot(*(pts[1] - pts[0]))),
        )


@dataclass(frozen=True, eq=False)
class QueryGraph:
    """A :class:`StaticGraph` plus the UAV position (start) and the target.

    Attributes
    ----------
    static:
        The static graph (nodes ``0 .. n-1``).
    start_m, target_m:
        ``(2,)`` start and target, metres (nodes ``n`` and ``n + 1``).
    start_blocked, target_blocked:
        The point is inside a buffered obstacle (then no visibility is computed).
    start_visible, target_visible:
        ``(n,)`` bool, static nodes seen from the start / target.
    start_dist_m, target_dist_m:
        ``(n,)`` Euclidean distances from the start / target to every node, metres.
    direct_visible:
        The target is visible from the start.
    direct_dist_m:
        Start-target distance, metres.
    """

    static: StaticGraph
    start_m: FloatArray
    target_m: FloatArray
    start_blocked: bool
    target_blocked: bool
    start_visible: BoolArray
    target_visible: BoolArray
    start_dist_m: FloatArray
    target_dist_m: FloatArray
    direct_visible: bool
    direct_dist_m: float

    @property
    def n_static(self) -> int:
        """Number of static nodes ``n``."""
        return self.static.n_nodes

    @property
    def start(self) -> int:
        """Node index of the start (``n``)."""
        return self.static.n_nodes

    @property
    def target(self) -> int:
        """Node index of the target (``n + 1``)."""
        return self.static.n_nodes + 1

    def node_m(self, i: int) -> FloatArray:
        """Coordinates of node ``i`` (static, start or target), metres."""
        n = self.static.n_nodes
        if i == n:
            return self.start_m
        if i == n + 1:
            return self.target_m
        node: FloatArray = self.static.nodes_m[i]
        return node

    def visible(self, i: int, j: int) -> bool:
        """True if nodes ``i`` and ``j`` (any kind) see each other (a node sees itself)."""
        if i == j:
            return True
        n = self.static.n_nodes
        a, b = min(i, j), max(i, j)
        if a == n and b == n + 1:
            return self.direct_visible
        if b == n:
            return bool(self.start_visible[a])
        if b == n + 1:
            return bool(self.target_visible[a])
        return self.static.has_edge(a, b)

    def neighbours(self, i: int) -> tuple[IntArray, FloatArray]:
        """Visible nodes of node ``i`` (any kind, including start/target) and distances (m)."""
        n = self.static.n_nodes
        if i == n or i == n + 1:
            vis = self.start_visible if i == n else self.target_visible
            dist = self.start_dist_m if i == n else self.target_dist_m
            idx = np.flatnonzero(vis)
            other = n + 1 if i == n else n
            if self.direct_visible:
                return np.append(idx, other), np.append(dist[idx], self.direct_dist_m)
            return idx, dist[idx]
        idx, w = self.static.neighbours(i)
        extra_i: list[int] = []
        extra_w: list[float] = []
        if self.start_visible[i]:
            extra_i.append(n)
            extra_w.append(float(self.start_dist_m[i]))
        if self.target_visible[i]:
            extra_i.append(n + 1)
            extra_w.append(float(self.target_dist_m[i]))
        if extra_i:
            return np.append(idx, extra_i), np.append(w, extra_w)
        return idx, w

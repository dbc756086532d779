"""Segment-versus-polygon visibility tests with exact angular pruning (numpy only).

The visibility graph asks, for many segments ``p -> q``, whether the segment
enters the interior of any buffered polygon (deeper than
:data:`~onboard.geometry.planar.INTERIOR_TOL_M`).  The all-pairs form tests
every segment against every polygon edge; this module tests each segment only
against the polygons it can reach, and the answer is the same:

* **The test itself is unchanged.**  For a (segment, polygon) pair the verdict
  is computed from the same endpoint margins ``s_h = n_h . p - c_h + tol``
  (the same precomputed arrays, gathered) with the same entry/exit arithmetic
  as :meth:`HalfPlaneTable.blocked`, so every pair that is tested gets the
  all-pairs verdict bit for bit.
* **Pruning only skips pairs that cannot be blocked.**  From a source point
  ``p`` a convex polygon ``P`` that does not contain ``p`` lies in an angular
  cone ``[theta_lo, theta_hi]`` (its vertices' directions) and no nearer than
  ``dist(p, bbox(P))``.  The cone is widened by ``PRUNE_PAD_M / dist`` radians;
  a node outside the widened cone, or nearer than ``dist - PRUNE_PAD_M``, is
  joined by a segment that stays at least about ``0.6 * PRUNE_PAD_M`` (6 mm)
  away from ``P`` -- six thousand times the interior tolerance -- and the
  margin test cannot call it blocked.  Sources within ``PRUNE_PAD_M`` of a
  polygon's bounding box (a vertex of it, a point on its boundary) test that
  polygon against every node.  The candidate (source, node, polygon) triples
  are found for all sources at once: node directions sorted per source, each
  cone's node range by one ``searchsorted``.

Equality with the all-pairs build is tested on seeded random scenes
(``tests/test_sightlines.py``); ``docs/planning.md`` has the measured costs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from onboard.geometry.planar import INTERIOR_TOL_M, ConvexPolygon

__all__ = [
    "PRUNE_PAD_M",
    "HalfPlaneTable",
    "box_candidates",
    "cone_candidates",
    "triples_blocked",
    "visible_from",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Distance (m) by which the pruning cones are widened: a polygon is skipped
#: for a segment only if the segment stays about this far from it.
PRUNE_PAD_M: float = 0.01
#: Minimum angular widening of a cone (rad), far above the rounding of the sort keys.
_MIN_PAD_RAD: float = 1e-9
#: Upper bound on (sources x nodes) elements handled in one chunk.
_CHUNK_PAIRS = 1 << 16
#: Sort-key layout: row r's directions and cone bounds lie in [10 r + 5 - pi, 10 r + 5 + pi].
_ROW_STRIDE = 10.0
_ROW_OFFSET = 5.0
#: Key offset of excluded nodes: beyond every cone's upper bound in its row.
_EXCLUDED = 4.5


class HalfPlaneTable:
    """All polygons' half-planes stacked, with the padded per-polygon tables the pruned test gathers from.

    Attributes
    ----------
    normals, offsets_m:
        ``(H, 2)`` unit outward normals and ``(H,)`` offsets of every polygon edge, metres.
    starts:
        ``(P,)`` first edge of each polygon.
    cols:
        ``(P, K)`` edge indices of each polygon, padded by repeating its last edge (neutral for max/min).
    vertices_m:
        ``(P, K, 2)`` vertices, padded the same way, metres.
    centroids_m, bboxes_m:
        ``(P, 2)`` vertex centroids (inside each convex polygon) and ``(P, 4)`` bounding boxes, metres.
    """

    __slots__ = ("normals", "offsets_m", "starts", "n_polygons", "cols", "cols_t", "vertices_m", "centroids_m", "bboxes_m")

    def __init__(self, polygons: Sequence[ConvexPolygon]) -> None:
        self.n_polygons = len(polygons)
        if polygons:
            self.normals = np.concatenate([p.normals for p in polygons])
            self.offsets_m = np.concatenate([p.offsets_m for p in polygons])
            sizes = np.array([len(p) for p in polygons], dtype=np.int64)
            self.starts = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.int64)
            k = int(sizes.max())
            step = np.minimum(np.arange(k)[None, :], sizes[:, None] - 1)
            self.cols = self.starts[:, None] + step
            verts = np.concatenate([p.vertices_m for p in polygons])
            self.vertices_m = verts[self.cols]
            # mean of the padded vertices: a convex combination with positive weights, so inside
            self.centroids_m = self.vertices_m.mean(axis=1)
            self.bboxes_m = np.concatenate((self.vertices_m.min(axis=1), self.vertices_m.max(axis=1)), axis=1)
        else:
            self.normals = np.zeros((0, 2))
            self.offsets_m = np.zeros(0)
            self.starts = np.zeros(0, dtype=np.int64)
            self.cols = np.zeros((0, 1), dtype=np.int64)
            self.vertices_m = np.zeros((0, 1, 2))
            self.centroids_m = np.zeros((0, 2))
            self.bboxes_m = np.zeros((0, 4))
        #: :attr:`cols` transposed, one contiguous row per padded edge column.
        self.cols_t = np.ascontiguousarray(self.cols.T)

    @property
    def n_planes(self) -> int:
        """Number of half-planes ``H``."""
        return int(self.normals.shape[0])

    def margins(self, points_m: FloatArray) -> FloatArray:
        """``(m, H)`` outside margins (m); interior of polygon iff all its margins < 0."""
        out: FloatArray = points_m @ self.normals.T - (self.offsets_m - INTERIOR_TOL_M)
        return out

    def interior_any(self, margins: FloatArray) -> BoolArray:
        """``(m,)`` True where the point is interior to at least one polygon."""
        if self.n_polygons == 0:
            return np.zeros(len(margins), dtype=bool)
        return np.asarray(np.maximum.reduceat(margins, self.starts, axis=1).min(axis=1) < 0)

    def blocked(self, s0: FloatArray, s1: FloatArray) -> BoolArray:
        """``(m,)`` True where segment with endpoint margins ``s0``, ``s1`` (``(m, H)``) enters an interior.

        The margin is affine along the segment, so inside the tolerance-shrunk
        polygon is the parameter interval ``[max entry, min exit]``.
        """
        m = max(len(s0), len(s1))
        if self.n_polygons == 0 or m == 0:
            return np.zeros(m, dtype=bool)
        entry, exit_ = _entry_exit(s0, s1)
        t_in = np.maximum.reduceat(entry, self.starts, axis=1)
        t_out = np.minimum.reduceat(exit_, self.starts, axis=1)
        return np.asarray((t_in < t_out).any(axis=1))


def _entry_exit(s0: FloatArray, s1: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per half-plane, the segment parameter of entering / leaving it (inf / 1 where it never does)."""
    out0 = s0 >= 0
    out1 = s1 >= 0
    cross = out0 != out1
    with np.errstate(divide="ignore", invalid="ignore"):
        t = s0 / np.where(cross, s0 - s1, 1.0)
    entry = np.where(out0, np.where(out1, np.inf, t), 0.0)
    exit_ = np.where(out1 & ~out0, t, 1.0)
    return entry, exit_


def triples_blocked(
    table: HalfPlaneTable,
    source_margins: FloatArray,
    node_margins: FloatArray,
    src: IntArray,
    node: IntArray,
    poly: IntArray,
) -> BoolArray:
    """``(T,)`` True where segment ``source[src] -> node[node]`` enters polygon ``poly``'s interior.

    The verdict of :meth:`HalfPlaneTable.blocked` restricted to that polygon:
    the margins are gathered from the same arrays and every entry/exit
    parameter is the same quotient ``s0 / (s0 - s1)``.  Done one padded edge
    column at a time (1-D arrays; a padding column repeats an edge, which
    changes no maximum or minimum).  An edge with both end points outside
    (entry ``inf`` in the all-pairs form) clears the segment.
    """
    t_count = len(src)
    if t_count == 0:
        return np.zeros(0, dtype=bool)
    h = table.n_planes
    base0 = src * h
    base1 = node * h
    m0 = source_margins.ravel()
    m1 = node_margins.ravel()
    clear = np.zeros(t_count, dtype=bool)
    t_in = np.zeros(t_count)
    t_out = np.ones(t_count)
    with np.errstate(divide="ignore", invalid="ignore"):
        for col in table.cols_t:
            c = col.take(poly)
            s0 = m0.take(base0 + c)
            s1 = m1.take(base1 + c)
            out0 = s0 >= 0
            out1 = s1 >= 0
            clear |= out0 & out1
            t = s0 / (s0 - s1)
            np.maximum(t_in, np.where(out0, t, 0.0), out=t_in)
            np.minimum(t_out, np.where(out1, t, 1.0), out=t_out)
    return np.asarray(~clear & (t_in < t_out))


def _cone_ranges(
    table: HalfPlaneTable, sources_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Angular ranges (two per source and polygon, the second empty unless the cone wraps) and distances.

    Returns ``a1, b1, a2, b2`` (``(m, P)``, radians in ``[-pi, pi]``, the second range possibly empty)
    and ``near_m`` (``(m, P)``), a lower bound on the distance from the
    source to the polygon.
    """
    x = sources_m[:, 0][:, None]
    y = sources_m[:, 1][:, None]
    bb = table.bboxes_m
    gx = np.maximum(np.maximum(bb[:, 0] - x, x - bb[:, 2]), 0.0)
    gy = np.maximum(np.maximum(bb[:, 1] - y, y - bb[:, 3]), 0.0)
    near_m = np.hypot(gx, gy)
    cx = table.centroids_m[:, 0] - x
    cy = table.centroids_m[:, 1] - y
    vx = table.vertices_m[None, :, :, 0] - x[:, :, None]
    vy = table.vertices_m[None, :, :, 1] - y[:, :, None]
    rel = np.arctan2(cx[..., None] * vy - cy[..., None] * vx, cx[..., None] * vx + cy[..., None] * vy)
    phi = np.arctan2(cy, cx)
    pad = PRUNE_PAD_M / np.maximum(near_m, PRUNE_PAD_M) + _MIN_PAD_RAD
    a = phi + rel.min(axis=2) - pad
    b = phi + rel.max(axis=2) + pad
    full = near_m <= PRUNE_PAD_M  # every direction
    a = np.where(full, -math.pi, a)
    b = np.where(full, math.pi, b)
    # a cone crossing -pi or +pi is two ranges; otherwise the second one is empty (b - 2 pi < -pi),
    # or at most the direction -pi itself again (a repeated candidate changes no verdict)
    low_wrap = a < -math.pi
    a2 = np.where(low_wrap, a + 2 * math.pi, -math.pi)
    b2 = np.where(low_wrap, math.pi, b - 2 * math.pi)
    return np.maximum(a, -math.pi), np.minimum(b, math.pi), a2, b2, near_m


def cone_candidates(
    table: HalfPlaneTable,
    sources_m: FloatArray,
    nodes_m: FloatArray,
    exclude_upto: IntArray | None = None,
) -> tuple[IntArray, IntArray, IntArray]:
    """(source, node, polygon) triples whose segment can be blocked by the polygon.

    Parameters
    ----------
    table:
        The polygons.
    sources_m, nodes_m:
        ``(m, 2)`` and ``(n, 2)`` points, metres.
    exclude_upto:
        Optional ``(m,)``: for source ``r`` only nodes ``j > exclude_upto[r]``
        are paired (the build's ``i < j``).

    Returns
    -------
    src, node, poly:
        ``(T,)`` indices.  Every (source, node, polygon) whose segment the
        polygon can block is among them (see the module notes).
    """
    m, n = len(sources_m), len(nodes_m)
    if m == 0 or n == 0 or table.n_polygons == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e
    p_count = table.n_polygons
    a1, b1, a2, b2, near_m = _cone_ranges(table, sources_m)
    dx = nodes_m[None, :, 0] - sources_m[:, 0][:, None]
    dy = nodes_m[None, :, 1] - sources_m[:, 1][:, None]
    theta = np.arctan2(dy, dx)
    dist = np.hypot(dx, dy)
    if exclude_upto is not None:
        theta = np.where(np.arange(n)[None, :] > exclude_upto[:, None], theta, _EXCLUDED)
    row = (np.arange(m, dtype=np.float64) * _ROW_STRIDE + _ROW_OFFSET)[:, None]
    keys = (theta + row).ravel()
    order = np.argsort(keys)
    sorted_keys = keys[order]
    lo = np.searchsorted(sorted_keys, np.concatenate(((a1 + row).ravel(), (a2 + row).ravel())), "left")
    hi = np.searchsorted(sorted_keys, np.concatenate(((b1 + row).ravel(), (b2 + row).ravel())), "right")
    busy = np.flatnonzero(hi > lo)
    if len(busy) == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e
    lo, cnt = lo[busy], hi[busy] - lo[busy]
    cells = busy % (m * p_count)
    total = int(cnt.sum())
    first = np.cumsum(cnt) - cnt
    flat = order[np.arange(total, dtype=np.int64) + np.repeat(lo - first, cnt)]
    cell = np.repeat(cells, cnt)
    keep = dist.ravel()[flat] >= (near_m.ravel() - PRUNE_PAD_M)[cell]
    flat, cell = flat[keep], cell[keep]
    src = cell // p_count
    return src, flat - src * n, cell - src * p_count


def box_candidates(table: HalfPlaneTable, starts_m: FloatArray, ends_m: FloatArray) -> tuple[IntArray, IntArray]:
    """(segment, polygon) pairs whose bounding boxes overlap, each polygon's box widened by :data:`PRUNE_PAD_M`.

    The small-problem form of the pruning: every segment against every box
    (``m x P`` comparisons, no sorting).  A segment whose box misses a
    polygon's widened box stays at least ``PRUNE_PAD_M`` away from it.
    """
    bb = table.bboxes_m
    x0 = np.minimum(starts_m[:, 0], ends_m[:, 0])[:, None]
    x1 = np.maximum(starts_m[:, 0], ends_m[:, 0])[:, None]
    y0 = np.minimum(starts_m[:, 1], ends_m[:, 1])[:, None]
    y1 = np.maximum(starts_m[:, 1], ends_m[:, 1])[:, None]
    pad = PRUNE_PAD_M
    near = (x1 >= bb[:, 0] - pad) & (x0 <= bb[:, 2] + pad) & (y1 >= bb[:, 1] - pad) & (y0 <= bb[:, 3] + pad)
    seg, poly = np.nonzero(near)
    return seg.astype(np.int64), poly.astype(np.int64)


def visible_from(
    table: HalfPlaneTable,
    sources_m: FloatArray,
    source_margins: FloatArray,
    nodes_m: FloatArray,
    node_margins: FloatArray,
    exclude_upto: IntArray | None = None,
) -> BoolArray:
    """``(m, n)`` True where segment ``sources_m[r] -> nodes_m[j]`` enters no polygon interior.

    Shared walls are not considered here (the caller adds them).  Work is
    chunked over sources so that arrays stay below ``_CHUNK_PAIRS`` pairs.
    Entries excluded by ``exclude_upto`` are False.
    """
    m, n = len(sources_m), len(nodes_m)
    out = np.ones((m, n), dtype=bool)
    if exclude_upto is not None:
        out &= np.arange(n)[None, :] > exclude_upto[:, None]
    if m == 0 or n == 0 or table.n_polygons == 0:
        return out
    step = max(1, _CHUNK_PAIRS // n)
    for lo in range(0, m, step):
        hi = min(m, lo + step)
        ex = None if exclude_upto is None else exclude_upto[lo:hi]
        src, node, poly = cone_candidates(table, sources_m[lo:hi], nodes_m, ex)
        hit = triples_blocked(table, source_margins[lo:hi], node_margins, src, node, poly)
        out[src[hit] + lo, node[hit]] = False
    return out

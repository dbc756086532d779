"""Planar convex-polygon geometry for the danger-mode planner (paper Section III-B).

Frame: local ENU, x east, y north, all lengths in metres.  Obstacles are
convex polygons (the paper uses axis-aligned rectangles, Section III-B-1a);
:func:`buffer_polygon` adds the safety buffer zone around them.

Robustness convention
---------------------
Every predicate uses the tolerances below, so that the visibility graph and
every path check agree exactly:

* a point is in the *interior* of a polygon only if it is deeper than
  :data:`INTERIOR_TOL_M` inside every edge line;
* a segment is *blocked* by a polygon only if some part of it lies deeper than
  :data:`INTERIOR_TOL_M` inside.  A segment that touches the boundary, passes
  through a vertex or runs along an edge is **not** blocked: the UAV is
  allowed to fly along a buffer edge (that is what the paper's optimal paths
  do, Fig. 10-11).

Internally a polygon is stored as the intersection of half-planes
``n_h . p <= c_h`` with unit outward normals ``n_h``; the quantity
``s_h(p) = n_h . p - c_h + INTERIOR_TOL_M`` is the "outside margin" of ``p``
with respect to edge ``h``: ``p`` is interior iff every ``s_h(p) < 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.errors import GeometryError

__all__ = [
    "INTERIOR_TOL_M",
    "VERTEX_MERGE_TOL_M",
    "COLLINEAR_TOL_M",
    "MITRE_LIMIT",
    "ConvexPolygon",
    "PolygonSet",
    "convex_hull",
    "buffer_polygon",
    "point_in_interior",
    "distance_point_polygon",
    "segment_intersects_interior",
    "segment_clear",
    "outside_margins",
    "segments_blocked",
    "shared_edges",
    "segments_on_shared_edges",
    "points_on_shared_edges",
]

#: Depth (m) a point must have inside a polygon to count as interior.  Also the
#: penetration depth below which a segment is considered to graze a polygon.
INTERIOR_TOL_M: float = 1e-6
#: Two vertices closer than this (m) are the same vertex.
VERTEX_MERGE_TOL_M: float = 1e-9
#: A vertex closer than this (m) to the line through its neighbours is collinear.
COLLINEAR_TOL_M: float = 1e-9
#: Mitre length limit, as a multiple of the buffer width: a corner whose mitre
#: vertex would lie farther than ``MITRE_LIMIT * width_m`` from the original
#: vertex is bevelled (turn angle above 120 degrees for the value 2).
MITRE_LIMIT: float = 2.0

FloatArray = NDArray[np.float64]


def _as_points(points: ArrayLike, what: str) -> FloatArray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GeometryError(f"{what}: expected an array of shape (k, 2), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{what}: coordinates must be finite (found NaN or inf)")
    return arr


def _as_point(point: ArrayLike, what: str) -> FloatArray:
    arr = np.asarray(point, dtype=np.float64)
    if arr.shape != (2,):
        raise GeometryError(f"{what}: expected a point of shape (2,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{what}: coordinates must be finite (found NaN or inf)")
    return arr


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
    """z-component of (a - o) x (b - o), m^2."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _line_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> float:
    """Signed distance (m) of ``p`` from the line a->b, positive on the left."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    return _cross(a, b, p) / length


def _segments_touch(p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray) -> bool:
    """True if closed segments p1p2 and q1q2 share at least one point (with tolerance)."""

    def orient(a: FloatArray, b: FloatArray, c: FloatArray) -> int:
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        d = _cross(a, b, c) / length if length > 0 else 0.0
        if d > COLLINEAR_TOL_M:
            return 1
        if d < -COLLINEAR_TOL_M:
            return -1
        return 0

    def on_seg(a: FloatArray, b: FloatArray, c: FloatArray) -> bool:
        inside: bool = (
            min(a[0], b[0]) - COLLINEAR_TOL_M <= c[0] <= max(a[0], b[0]) + COLLINEAR_TOL_M
            and min(a[1], b[1]) - COLLINEAR_TOL_M <= c[1] <= max(a[1], b[1]) + COLLINEAR_TOL_M
        )
        return inside

    o1, o2 = orient(p1, p2, q1), orient(p1, p2, q2)
    o3, o4 = orient(q1, q2, p1), orient(q1, q2, p2)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    if o1 == 0 and on_seg(p1, p2, q1):
        return True
    if o2 == 0 and on_seg(p1, p2, q2):
        return True
    if o3 == 0 and on_seg(q1, q2, p1):
        return True
    if o4 == 0 and on_seg(q1, q2, p2):
        return True
    return False


class ConvexPolygon:
    """An immutable convex polygon in the local ENU plane.

    Parameters
    ----------
    vertices_m:
        ``(k, 2)`` array-like of vertex coordinates (x east, y north), metres,
        in boundary order (either orientation).  Repeated consecutive vertices
        and collinear vertices are removed; the stored vertices are
        counter-clockwise, starting at the lexicographically smallest vertex.

    Raises
    ------
    GeometryError
        If coordinates are not finite, there are fewer than 3 distinct vertices,
        all vertices are collinear (zero area), the boundary self-intersects, or
        the polygon is not convex.  The message names which.

    Notes
    -----
    The half-plane form is precomputed: :attr:`normals` (unit outward, one per
    edge, edge ``h`` runs from vertex ``h`` to vertex ``h+1``) and
    :attr:`offsets_m` with ``normals @ p <= offsets_m`` for points ``p`` of the
    closed polygon.
    """

    __slots__ = ("_vertices", "_normals", "_offsets", "_bbox", "_bbox_f")

    _vertices: FloatArray
    _normals: FloatArray
    _offsets: FloatArray
    _bbox: FloatArray

    def __init__(self, vertices_m: ArrayLike) -> None:
        pts = _as_points(vertices_m, "ConvexPolygon vertices")
        # Drop repeated consecutive vertices (including last == first).
        keep: list[FloatArray] = []
        for p in pts:
            if not keep or math.hypot(p[0] - keep[-1][0], p[1] - keep[-1][1]) > VERTEX_MERGE_TOL_M:
                keep.append(p)
        while len(keep) > 1 and math.hypot(keep[0][0] - keep[-1][0], keep[0][1] - keep[-1][1]) <= VERTEX_MERGE_TOL_M:
            keep.pop()
        n_distinct = len(np.unique(np.round(np.array(keep) / VERTEX_MERGE_TOL_M), axis=0))
        if len(keep) < 3 or n_distinct < 3:
            raise GeometryError(
                f"ConvexPolygon: needs at least 3 distinct vertices, got {min(len(keep), n_distinct)}"
            )
        v = np.array(keep)
        # Zero area: every vertex on the line through the two farthest-apart ones.
        i0 = 0
        i1 = int(np.argmax(np.hypot(v[:, 0] - v[0, 0], v[:, 1] - v[0, 1])))
        if all(abs(_line_distance(p, v[i0], v[i1])) <= COLLINEAR_TOL_M for p in v):
            raise GeometryError("ConvexPolygon: zero area (all vertices are collinear)")
        n = len(v)
        # Self-intersection: a back-tracking spike, or non-adjacent edges touching.
        for i in range(n):
            a, b, c = v[i - 1], v[i], v[(i + 1) % n]
            if abs(_line_distance(c, a, b)) <= COLLINEAR_TOL_M and float(np.dot(b - a, c - b)) < 0:
                raise GeometryError(
                    f"ConvexPolygon: self-intersecting boundary (edge folds back at vertex {i})"
                )
        for i in range(n):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue
                if _segments_touch(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                    raise GeometryError(
                        f"ConvexPolygon: self-intersecting boundary (edges {i} and {j} meet)"
                    )
        # Remove collinear vertices.
        changed = True
        while changed and len(v) > 3:
            changed = False
            m = len(v)
            for i in range(m):
                if abs(_line_distance(v[i], v[i - 1], v[(i + 1) % m])) <= COLLINEAR_TOL_M:
                    v = np.delete(v, i, axis=0)
                    changed = True
                    break
        # Orientation.
        area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        if area2 < 0:
            v = v[::-1].copy()
        m = len(v)
        for i in range(m):
            if _line_distance(v[(i + 1) % m], v[i - 1], v[i]) < -COLLINEAR_TOL_M:
                raise GeometryError(f"ConvexPolygon: not convex (reflex vertex {i} at {v[i].tolist()})")
        start = int(np.lexsort((v[:, 1], v[:, 0]))[0])
        v = np.roll(v, -start, axis=0).copy()
        self._init_arrays(v)

    def _init_arrays(self, v: FloatArray) -> None:
        edges = np.roll(v, -1, axis=0) - v
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        normals = np.column_stack((edges[:, 1], -edges[:, 0])) / lengths[:, None]
        offsets = np.einsum("ij,ij->i", normals, v)
        bbox = np.array([v[:, 0].min(), v[:, 1].min(), v[:, 0].max(), v[:, 1].max()])
        for arr in (v, normals, offsets, bbox):
            arr.setflags(write=False)
        self._vertices = v
        self._normals = normals
        self._offsets = offsets
        self._bbox = bbox
        self._bbox_f: tuple[float, float, float, float] = (float(bbox[0]), float(bbox[1]), float(bbox[2]), float(bbox[3]))

    @classmethod
    def from_rectangle(cls, min_m: ArrayLike, max_m: ArrayLike) -> ConvexPolygon:
        """Axis-aligned rectangle ``[min_x, max_x] x [min_y, max_y]``.

        Parameters
        ----------
        min_m, max_m:
            Lower-left and upper-right corners (x east, y north), metres.

        Raises
        ------
        GeometryError
            If a coordinate is not finite or ``max_m`` is not strictly greater
            than ``min_m`` in both coordinates.
        """
        lo = _as_point(min_m, "from_rectangle min_m")
        hi = _as_point(max_m, "from_rectangle max_m")
        if not (hi[0] > lo[0] and hi[1] > lo[1]):
            raise GeometryError(
                f"from_rectangle: max_m {hi.tolist()} must exceed min_m {lo.tolist()} in x and y"
            )
        return cls([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])

    @property
    def vertices_m(self) -> FloatArray:
        """``(k, 2)`` read-only counter-clockwise vertices, metres."""
        return self._vertices

    @property
    def normals(self) -> FloatArray:
        """``(k, 2)`` read-only unit outward edge normals (dimensionless)."""
        return self._normals

    @property
    def offsets_m(self) -> FloatArray:
        """``(k,)`` read-only half-plane offsets: ``normals @ p <= offsets_m``, metres."""
        return self._offsets

    @property
    def bbox_m(self) -> FloatArray:
        """``(4,)`` read-only bounding box ``[min_x, min_y, max_x, max_y]``, metres."""
        return self._bbox

    @property
    def bbox_floats_m(self) -> tuple[float, float, float, float]:
        """:attr:`bbox_m` as Python floats (for comparisons without array work), metres."""
        return self._bbox_f

    @property
    def area_m2(self) -> float:
        """Area, square metres."""
        v = self._vertices
        return 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))

    def is_axis_aligned_rectangle(self) -> bool:
        """True if the polygon is a rectangle with edges along x and y."""
        if len(self._vertices) != 4:
            return False
        n = self._normals
        return bool(np.all(np.isclose(np.abs(n).max(axis=1), 1.0, atol=1e-12)))

    def __len__(self) -> int:
        return len(self._vertices)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ConvexPolygon):
            return NotImplemented
        return self._vertices.shape == other._vertices.shape and bool(
            np.array_equal(self._vertices, other._vertices)
        )

    def __hash__(self) -> int:
        return hash(self._vertices.tobytes())

    def __repr__(self) -> str:
        return f"ConvexPolygon({self._vertices.tolist()!r})"

    def to_list(self) -> list[list[float]]:
        """Vertices as a plain nested list (for serialisation), metres."""
        return [[float(x), float(y)] for x, y in self._vertices]


def convex_hull(points: ArrayLike) -> ConvexPolygon:
    """Convex hull of a point set (Andrew's monotone chain).

    Parameters
    ----------
    points:
        ``(k, 2)`` array-like of points, metres.

    Returns
    -------
    ConvexPolygon
        The hull, counter-clockwise, without collinear vertices.

    Raises
    ------
    GeometryError
        If the points are not finite or the hull has zero area.
    """
    pts = _as_points(points, "convex_hull points")
    uniq = np.unique(pts, axis=0)  # lexicographically sorted
    if len(uniq) < 3:
        raise GeometryError(f"convex_hull: needs at least 3 distinct points, got {len(uniq)}")

    def build(seq: Iterable[FloatArray]) -> list[FloatArray]:
        chain: list[FloatArray] = []
        for p in seq:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        return chain

    lower = build(uniq)
    upper = build(uniq[::-1])
    hull = lower[:-1] + upper[:-1]
    if len(hull) < 3:
        raise GeometryError("convex_hull: zero area (all points are collinear)")
    return ConvexPolygon(np.array(hull))


def buffer_polygon(poly: ConvexPolygon, width_m: float) -> ConvexPolygon:
    """Buffer zone around a convex obstacle (paper Section III-B-1a).

    For an axis-aligned rectangle this is exactly the paper's expanded
    rectangle: every edge moved outward by ``width_m``, four vertices.

    For a general convex polygon every edge line is moved outward by
    ``width_m`` (a *mitred* offset).  At a sharp corner (turn angle above
    120 degrees, i.e. the mitre vertex would lie more than
    ``MITRE_LIMIT * width_m`` from the original vertex) the corner is
    *bevelled*: an extra edge perpendicular to the corner's bisector, tangent
    to the circle of radius ``width_m`` around the vertex, so no buffered
    vertex lies farther than ``MITRE_LIMIT * width_m`` from the obstacle.

    Every half-plane of the result is a supporting half-plane of the Minkowski
    sum ``poly + disk(width_m)`` (offset = support value + ``width_m``), so the
    result **contains** that Minkowski sum: every point within ``width_m`` of
    the obstacle is inside the buffer.

    Parameters
    ----------
    poly:
        The obstacle.
    width_m:
        Buffer width, metres, ``>= 0`` (0 returns ``poly`` itself).

    Returns
    -------
    ConvexPolygon
        The buffered polygon.

    Raises
    ------
    GeometryError
        If ``width_m`` is negative or not finite.
    """
    if not math.isfinite(width_m) or width_m < 0:
        raise GeometryError(f"buffer_polygon: width_m must be finite and >= 0, got {width_m!r}")
    if width_m == 0:
        return poly
    normals = poly.normals
    offsets = poly.offsets_m
    verts = poly.vertices_m
    k = len(verts)
    cos_limit = 1.0 / MITRE_LIMIT  # bevel when cos(turn/2) < 1/MITRE_LIMIT
    planes_n: list[FloatArray] = []
    planes_c: list[float] = []
    for h in range(k):
        # Vertex h + 1 is between edge h and edge h + 1.
        planes_n.append(normals[h])
        planes_c.append(float(offsets[h]) + width_m)
        n1, n2 = normals[h], normals[(h + 1) % k]
        cos_half = math.sqrt(max(0.0, (1.0 + float(np.dot(n1, n2))) / 2.0))
        if cos_half < cos_limit:
            bis = n1 + n2
            norm = math.hypot(bis[0], bis[1])
            if norm < 1e-12:  # 180-degree turn cannot happen in a valid polygon
                bis = np.array([-n1[1], n1[0]])
                norm = 1.0
            m = bis / norm
            v = verts[(h + 1) % k]
            planes_n.append(m)
            planes_c.append(float(np.dot(m, v)) + width_m)
    nn = np.array(planes_n)
    cc = np.array(planes_c)
    out = np.empty((len(nn), 2))
    for i in range(len(nn)):
        j = (i + 1) % len(nn)
        a = np.array([nn[i], nn[j]])
        out[i] = np.linalg.solve(a, np.array([cc[i], cc[j]]))
    return ConvexPolygon(out)


def outside_margins(points_m: FloatArray, poly: ConvexPolygon) -> FloatArray:
    """Outside margins ``s_h(p) = n_h . p - c_h + INTERIOR_TOL_M`` for many points.

    Parameters
    ----------
    points_m:
        ``(m, 2)`` points, metres.
    poly:
        The polygon.

    Returns
    -------
    numpy.ndarray
        ``(m, k)`` margins, metres; a point is interior iff all its margins
        are negative.
    """
    return points_m @ poly.normals.T - poly.offsets_m + INTERIOR_TOL_M


def point_in_interior(point_m: ArrayLike, poly: ConvexPolygon) -> bool:
    """True if ``point_m`` lies strictly inside ``poly`` (deeper than :data:`INTERIOR_TOL_M`).

    Points on the boundary (vertices and edges) are **not** interior.

    Parameters
    ----------
    point_m:
        ``(2,)`` point, metres.
    poly:
        The polygon.
    """
    p = _as_point(point_m, "point_in_interior point_m")
    return bool(np.all(outside_margins(p[None, :], poly) < 0))


def distance_point_polygon(point_m: ArrayLike, poly: ConvexPolygon) -> float:
    """Euclidean distance (m) from a point to the closed polygon (0 inside or on it).

    Parameters
    ----------
    point_m:
        ``(2,)`` point, metres.
    poly:
        The polygon.
    """
    p = _as_point(point_m, "distance_point_polygon point_m")
    if np.all(p @ poly.normals.T - poly.offsets_m <= 0):
        return 0.0
    v = poly.vertices_m
    w = np.roll(v, -1, axis=0)
    e = w - v
    t = np.clip(np.einsum("ij,ij->i", p - v, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
    closest = v + t[:, None] * e
    return float(np.min(np.hypot(closest[:, 0] - p[0], closest[:, 1] - p[1])))


def _blocked_from_margins(s0: FloatArray, s1: FloatArray) -> FloatArray:
    """Per-segment blocked flag from endpoint margins of one polygon.

    ``s0``, ``s1``: ``(m, k)`` outside margins of the segment endpoints.  The
    margin is linear along the segment, so the part of the segment inside the
    (tolerance-shrunk) polygon is ``[max entry t, min exit t]``.
    """
    entry, exit_ = _entry_exit(s0, s1)
    return np.asarray(entry.max(axis=1) < exit_.min(axis=1))


def _entry_exit(s0: FloatArray, s1: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per edge, the segment parameter at which it enters / leaves the edge's inner half-plane
    (``s0``, ``s1``: outside margins of the end points; inf / 1 where it never does)."""
    out0 = s0 >= 0
    out1 = s1 >= 0
    cross = out0 != out1
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, s0 / np.where(cross, s0 - s1, 1.0), 0.0)
    return np.where(out0 & ~out1, t, np.where(out0 & out1, np.inf, 0.0)), np.where(~out0 & out1, t, 1.0)


#: Up to this many segments, :func:`segments_blocked` picks each polygon's candidates on floats.
_FEW_SEGMENTS = 16
#: Above this many polygons, :func:`segments_blocked` finds every (polygon, segment) box overlap in one array pass.
_MANY_POLYGONS = 16


def segments_blocked(
    starts_m: ArrayLike, ends_m: ArrayLike, polygons: Sequence[ConvexPolygon]
) -> NDArray[np.bool_]:
    """Vectorised :func:`segment_intersects_interior` over segments and polygons.

    Parameters
    ----------
    starts_m, ends_m:
        ``(m, 2)`` segment end points, metres (a single ``(2,)`` point is
        broadcast against the other array).
    polygons:
        Obstacles (normally buffered).

    Returns
    -------
    numpy.ndarray
        ``(m,)`` bool, True where the segment passes through the interior of
        at least one polygon.
    """
    p = np.atleast_2d(np.asarray(starts_m, dtype=np.float64))
    q = np.atleast_2d(np.asarray(ends_m, dtype=np.float64))
    p, q = np.broadcast_arrays(p, q)
    blocked = np.zeros(len(p), dtype=bool)
    if not len(p):
        return blocked
    polys = polygons if isinstance(polygons, (list, tuple)) else list(polygons)
    if len(polys) > _MANY_POLYGONS:
        return _segments_blocked_many(p, q, polys, blocked)
    # the segments' joint bounding box, as floats: a polygon outside it costs no array work
    lo_x, hi_x = float(min(p[:, 0].min(), q[:, 0].min())), float(max(p[:, 0].max(), q[:, 0].max()))
    lo_y, hi_y = float(min(p[:, 1].min(), q[:, 1].min())), float(max(p[:, 1].max(), q[:, 1].max()))
    few = len(p) <= _FEW_SEGMENTS
    if few:  # each segment's bounding box as floats: the same comparisons as the array form, without its cost
        seg_box = [(min(a, c), max(a, c), min(b, d), max(b, d)) for (a, b), (c, d) in zip(p.tolist(), q.tolist(), strict=True)]
    for poly in polys:
        bb = poly.bbox_m
        if hi_x <= bb[0] or lo_x >= bb[2] or hi_y <= bb[1] or lo_y >= bb[3]:
            continue
        if few:
            b0, b1, b2, b3 = poly.bbox_floats_m
            near = [k for k, (x0, x1, y0, y1) in enumerate(seg_box)
                    if not (x1 <= b0 or x0 >= b2 or y1 <= b1 or y0 >= b3 or blocked[k])]
            if not near:
                continue
            idx = np.array(near)
        else:
            cand = ~(
                (np.maximum(p[:, 0], q[:, 0]) <= bb[0])
                | (np.minimum(p[:, 0], q[:, 0]) >= bb[2])
                | (np.maximum(p[:, 1], q[:, 1]) <= bb[1])
                | (np.minimum(p[:, 1], q[:, 1]) >= bb[3])
                | blocked
            )
            if not cand.any():
                continue
            idx = np.flatnonzero(cand)
        blocked[idx] = _blocked_from_margins(outside_margins(p[idx], poly), outside_margins(q[idx], poly))
    return blocked


def _segments_blocked_many(
    p: FloatArray, q: FloatArray, polys: Sequence[ConvexPolygon], blocked: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """:func:`segments_blocked` for many polygons: the same candidates and tests, the box checks in one pass."""
    # every (polygon, segment) bounding-box overlap at once; the polygons that overlap none cost nothing more
    bb = np.array([poly.bbox_floats_m for poly in polys])
    x0, x1 = np.minimum(p[:, 0], q[:, 0]), np.maximum(p[:, 0], q[:, 0])
    y0, y1 = np.minimum(p[:, 1], q[:, 1]), np.maximum(p[:, 1], q[:, 1])
    overlap = ~(
        (x1[None, :] <= bb[:, 0:1]) | (x0[None, :] >= bb[:, 2:3]) | (y1[None, :] <= bb[:, 1:2]) | (y0[None, :] >= bb[:, 3:4])
    )
    for i in np.flatnonzero(overlap.any(axis=1)).tolist():
        idx = np.flatnonzero(overlap[i] & ~blocked)
        if not len(idx):
            continue
        poly = polys[i]
        blocked[idx] = _blocked_from_margins(outside_margins(p[idx], poly), outside_margins(q[idx], poly))
    return blocked


class PolygonSet:
    """Several convex polygons stacked for one-pass tests of a few segments against all of them.

    :func:`segments_blocked` works polygon by polygon (a dozen array operations
    each); for a handful of segments against a fixed set (the danger-zone
    test of every UAV's corridor, every control cycle) this does the same
    arithmetic for all polygons at once: the margins of every edge, then each
    polygon's entry/exit parameters reduced over its own edges.
    """

    __slots__ = ("polygons", "normals_t", "offsets_m", "starts", "counts", "bboxes_m", "bbox_floats_m")

    def __init__(self, polygons: Sequence[ConvexPolygon]) -> None:
        self.polygons = polygons if isinstance(polygons, tuple) else tuple(polygons)
        if self.polygons:
            #: Every polygon's edge normals as columns, ``(2, K)``; :attr:`offsets_m` ``(K,)`` beside them.
            self.normals_t = np.ascontiguousarray(np.vstack([q.normals for q in self.polygons]).T)
            self.offsets_m = np.concatenate([q.offsets_m for q in self.polygons])
            #: Each polygon's first column and its number of edges.
            self.counts = np.array([len(q.offsets_m) for q in self.polygons])
            self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]])
            #: ``(P, 4)`` bounding boxes ``[min_x, min_y, max_x, max_y]``.
            self.bboxes_m = np.array([q.bbox_m for q in self.polygons])
            #: the bounding box of them all, as floats
            self.bbox_floats_m = (float(self.bboxes_m[:, 0].min()), float(self.bboxes_m[:, 1].min()),
                                  float(self.bboxes_m[:, 2].max()), float(self.bboxes_m[:, 3].max()))

    def segments_blocked(self, starts_m: FloatArray, ends_m: FloatArray) -> NDArray[np.bool_]:
        """``(m,)`` True where segment ``starts_m[i] -> ends_m[i]`` enters a polygon's interior.

        The test of :func:`segments_blocked` (penetration deeper than :data:`INTERIOR_TOL_M`),
        without its bounding-box pruning, which changes no answer.
        """
        p = np.atleast_2d(np.asarray(starts_m, dtype=np.float64))
        q = np.atleast_2d(np.asarray(ends_m, dtype=np.float64))
        if not self.polygons or not len(p):
            return np.zeros(len(p), dtype=bool)
        if len(p) <= _FEW_SEGMENTS:  # all segments clear of every polygon's box (the cheap, common case)
            b0, b1, b2, b3 = self.bbox_floats_m
            pl, ql = p.tolist(), q.tolist()
            if (max(max(a[0] for a in pl), max(a[0] for a in ql)) <= b0 or min(min(a[0] for a in pl), min(a[0] for a in ql)) >= b2
                    or max(max(a[1] for a in pl), max(a[1] for a in ql)) <= b1
                    or min(min(a[1] for a in pl), min(a[1] for a in ql)) >= b3):
                return np.zeros(len(p), dtype=bool)
        # outside margins of every edge, (m, K): outside_margins' arithmetic, in its order
        s0 = p @ self.normals_t - self.offsets_m + INTERIOR_TOL_M
        s1 = q @ self.normals_t - self.offsets_m + INTERIOR_TOL_M
        entry, exit_ = _entry_exit(s0, s1)
        inside = np.maximum.reduceat(entry, self.starts, axis=1) < np.minimum.reduceat(exit_, self.starts, axis=1)
        return np.asarray(inside.any(axis=1))


def segment_intersects_interior(p_m: ArrayLike, q_m: ArrayLike, poly: ConvexPolygon) -> bool:
    """True if the closed segment ``p_m -> q_m`` passes through the interior of ``poly``.

    Touching the boundary, passing exactly through a vertex, or running along
    an edge does **not** count (penetration depth must exceed
    :data:`INTERIOR_TOL_M`).

    Parameters
    ----------
    p_m, q_m:
        ``(2,)`` segment end points, metres.
    poly:
        The polygon.
    """
    p = _as_point(p_m, "segment_intersects_interior p_m")
    q = _as_point(q_m, "segment_intersects_interior q_m")
    return bool(segments_blocked(p[None, :], q[None, :], [poly])[0])


def segment_clear(p_m: ArrayLike, q_m: ArrayLike, polygons: Sequence[ConvexPolygon]) -> bool:
    """True if the segment ``p_m -> q_m`` stays out of the interior of the union of ``polygons``.

    This is the predicate the visibility graph uses: the segment must not
    enter the interior of any polygon, and must not run along a
    :func:`shared_edges` piece (a wall of two polygons touching along an edge,
    which is interior to their union although interior to neither).

    Parameters
    ----------
    p_m, q_m:
        ``(2,)`` segment end points, metres.
    polygons:
        Obstacles (normally buffered).
    """
    p = _as_point(p_m, "segment_clear p_m")
    q = _as_point(q_m, "segment_clear q_m")
    if segments_blocked(p[None, :], q[None, :], polygons)[0]:
        return False
    shared = shared_edges(polygons)
    return not bool(segments_on_shared_edges(p[None, :], q[None, :], shared)[0])


def shared_edges(polygons: Sequence[ConvexPolygon]) -> FloatArray:
    """Pieces of boundary where two polygons touch along an edge from opposite sides.

    Such a piece is interior to the union of the two polygons although it is
    interior to neither, so a segment running along it must be blocked and a
    point on it (other than its end points) is inside the obstacles.

    Two antiparallel edges form a wall when the other edge's line lies within
    ``[-2 INTERIOR_TOL_M, +INTERIOR_TOL_M]`` of this edge's line (negative:
    the polygons overlap).  The bound matches the interior rule: a strip
    where two polygons overlap by ``w`` has points interior to neither
    (depth at most :data:`INTERIOR_TOL_M` in both) exactly when
    ``w <= 2 INTERIOR_TOL_M``, and all of them lie within
    :data:`INTERIOR_TOL_M` of the piece, which :func:`segments_on_shared_edges`
    and :func:`points_on_shared_edges` test.  Wider overlaps are interior to
    one polygon or the other everywhere; a gap wider than the tolerance is
    free space.

    Parameters
    ----------
    polygons:
        Obstacles (normally buffered).

    Returns
    -------
    numpy.ndarray
        ``(s, 2, 2)`` pieces ``[[ax, ay], [bx, by]]``, metres (usually ``s = 0``),
        ordered by polygon pair, then by the edges of each.
    """
    if len(polygons) < 2:
        return np.zeros((0, 2, 2))
    bb = np.array([p.bbox_m for p in polygons])
    tol = INTERIOR_TOL_M
    touch = (
        (bb[:, None, 0] <= bb[None, :, 2] + tol)
        & (bb[None, :, 0] <= bb[:, None, 2] + tol)
        & (bb[:, None, 1] <= bb[None, :, 3] + tol)
        & (bb[None, :, 1] <= bb[:, None, 3] + tol)
    )
    ii, jj = np.nonzero(touch)  # row-major, so the pairs i < j come in np.triu's order
    upper = ii < jj
    ii, jj = ii[upper], jj[upper]
    if not len(ii):
        return np.zeros((0, 2, 2))
    sizes = np.array([len(p) for p in polygons])
    k = int(sizes.max())
    idx = np.minimum(np.arange(k)[None, :], sizes[:, None] - 1)
    valid = np.arange(k)[None, :] < sizes[:, None]
    first = (np.cumsum(sizes) - sizes)[:, None]
    start = first + idx
    nxt = first + (idx + 1) % sizes[:, None]
    verts = np.concatenate([p.vertices_m for p in polygons])
    normals = np.concatenate([p.normals for p in polygons])
    offsets = np.concatenate([p.offsets_m for p in polygons])
    v0, v1, nn, cc = verts[start], verts[nxt], normals[start], offsets[start]
    na = nn[ii][:, :, None, :]  # (q, k, 1, 2): this polygon's edges
    nb = nn[jj][:, None, :, :]  # (q, 1, k, 2): the other polygon's edges
    ca = cc[ii][:, :, None]
    b0 = v0[jj][:, None, :, :]
    b1 = v1[jj][:, None, :, :]
    e0 = na[..., 0] * b0[..., 0] + na[..., 1] * b0[..., 1] - ca
    e1 = na[..., 0] * b1[..., 0] + na[..., 1] * b1[..., 1] - ca
    wall = (
        ((na[..., 0] * nb[..., 0] + na[..., 1] * nb[..., 1]) <= -1.0 + 1e-12)
        & (e0 >= -2.0 * tol) & (e0 <= tol) & (e1 >= -2.0 * tol) & (e1 <= tol)
        & valid[ii][:, :, None] & valid[jj][:, None, :]
    )
    q, ha, hb = np.nonzero(wall)
    if not len(q):
        return np.zeros((0, 2, 2))
    a0, a1 = v0[ii[q], ha], v1[ii[q], ha]
    p0, p1 = v0[jj[q], hb], v1[jj[q], hb]
    length = np.hypot(a1[:, 0] - a0[:, 0], a1[:, 1] - a0[:, 1])
    u = (a1 - a0) / length[:, None]
    t0 = np.einsum("ij,ij->i", p0 - a0, u)
    t1 = np.einsum("ij,ij->i", p1 - a0, u)
    lo = np.maximum(0.0, np.minimum(t0, t1))
    hi = np.minimum(length, np.maximum(t0, t1))
    keep = hi - lo > tol
    if not keep.any():
        return np.zeros((0, 2, 2))
    a0, u, lo, hi = a0[keep], u[keep], lo[keep], hi[keep]
    return np.stack((a0 + lo[:, None] * u, a0 + hi[:, None] * u), axis=1)


def segments_on_shared_edges(starts_m: FloatArray, ends_m: FloatArray, shared: FloatArray) -> NDArray[np.bool_]:
    """True where a segment overlaps a shared-edge piece over more than :data:`INTERIOR_TOL_M`.

    Parameters
    ----------
    starts_m, ends_m:
        ``(m, 2)`` segment end points, metres.
    shared:
        ``(s, 2, 2)`` pieces from :func:`shared_edges`.

    Returns
    -------
    numpy.ndarray
        ``(m,)`` bool.
    """
    p = np.atleast_2d(starts_m)
    q = np.atleast_2d(ends_m)
    p, q = np.broadcast_arrays(p, q)
    out = np.zeros(len(p), dtype=bool)
    for a, b in shared:
        length = float(np.hypot(*(b - a)))
        u = (b - a) / length
        nrm = np.array([-u[1], u[0]])
        dp = (p - a) @ nrm
        dq = (q - a) @ nrm
        tp = (p - a) @ u
        tq = (q - a) @ u
        lo = np.maximum(np.minimum(tp, tq), 0.0)
        hi = np.minimum(np.maximum(tp, tq), length)
        out |= (np.abs(dp) <= INTERIOR_TOL_M) & (np.abs(dq) <= INTERIOR_TOL_M) & (hi - lo > INTERIOR_TOL_M)
    return out


def points_on_shared_edges(points_m: FloatArray, shared: FloatArray) -> NDArray[np.bool_]:
    """True where a point lies on a shared-edge piece, excluding the piece's end points.

    Parameters
    ----------
    points_m:
        ``(m, 2)`` points, metres.
    shared:
        ``(s, 2, 2)`` pieces from :func:`shared_edges`.

    Returns
    -------
    numpy.ndarray
        ``(m,)`` bool.
    """
    x = np.atleast_2d(points_m)
    out = np.zeros(len(x), dtype=bool)
    for a, b in shared:
        length = float(np.hypot(*(b - a)))
        u = (b - a) / length
        nrm = np.array([-u[1], u[0]])
        d = (x - a) @ nrm
        t = (x - a) @ u
        out |= (np.abs(d) <= INTERIOR_TOL_M) & (t > INTERIOR_TOL_M) & (t < length - INTERIOR_TOL_M)
    return out

"""Tests for onboard.geometry.planar: exact hand-built cases and hypothesis properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import GeometryError
from onboard.geometry.planar import (
    INTERIOR_TOL_M,
    MITRE_LIMIT,
    ConvexPolygon,
    buffer_polygon,
    convex_hull,
    distance_point_polygon,
    point_in_interior,
    segment_clear,
    segment_intersects_interior,
    segments_blocked,
    shared_edges,
)

RECT = ConvexPolygon.from_rectangle([0.0, 0.0], [10.0, 5.0])


# ----------------------------------------------------------------- polygon
def test_vertices_ccw_from_lowest_and_readonly() -> None:
    p = ConvexPolygon([[10, 5], [10, 0], [0, 0], [0, 5]])  # clockwise input
    assert p.vertices_m.tolist() == [[0, 0], [10, 0], [10, 5], [0, 5]]
    assert p.area_m2 == pytest.approx(50.0)
    with pytest.raises(ValueError):
        p.vertices_m[0, 0] = 3.0
    assert p == RECT
    assert p.is_axis_aligned_rectangle()


def test_collinear_and_repeated_vertices_removed() -> None:
    p = ConvexPolygon([[0, 0], [5, 0], [10, 0], [10, 0], [10, 5], [0, 5], [0, 2.5], [0, 0]])
    assert p.vertices_m.tolist() == [[0, 0], [10, 0], [10, 5], [0, 5]]


def test_normals_and_offsets() -> None:
    np.testing.assert_allclose(RECT.normals, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-15)
    np.testing.assert_allclose(RECT.offsets_m, [0, 10, 5, 0], atol=1e-15)


@pytest.mark.parametrize(
    ("vertices", "fragment"),
    [
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "self-intersecting"),
        ([[0, 0], [4, 0], [4, 4], [2, 1], [0, 4]], "not convex"),
        ([[0, 0], [1, 0], [2, 0]], "zero area"),
        ([[0, 0], [1, 0], [0, 0], [1, 0]], "at least 3 distinct"),
        ([[0, 0], [1, 0]], "at least 3 distinct"),
        ([[0, 0], [1, 0], [float("nan"), 1]], "finite"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "shape"),
        ([[0, 0], [2, 0], [1, 0], [1, 1]], "self-intersecting"),
    ],
)
def test_invalid_polygons_named(vertices: list[list[float]], fragment: str) -> None:
    with pytest.raises(GeometryError, match=fragment):
        ConvexPolygon(vertices)


def test_pentagram_is_self_intersecting() -> None:
    ang = np.deg2rad(90 + 144 * np.arange(5))
    with pytest.raises(GeometryError, match="self-intersecting"):
        ConvexPolygon(np.column_stack((np.cos(ang), np.sin(ang))))


def test_from_rectangle_rejects_empty() -> None:
    with pytest.raises(GeometryError, match="must exceed"):
        ConvexPolygon.from_rectangle([0, 0], [0, 5])


def test_serialisation_round_trip() -> None:
    p = ConvexPolygon([[0.1, 0.2], [3.3, 0.7], [1.9, 4.4]])
    assert ConvexPolygon(p.to_list()) == p


def test_convex_hull_drops_interior_and_collinear_points() -> None:
    pts = [[0, 0], [2, 0], [4, 0], [4, 4], [0, 4], [2, 2], [1, 3], [0, 2]]
    assert convex_hull(pts).vertices_m.tolist() == [[0, 0], [4, 0], [4, 4], [0, 4]]
    with pytest.raises(GeometryError, match="zero area"):
        convex_hull([[0, 0], [1, 1], [2, 2]])


# ------------------------------------------------------------------ buffer
def test_buffer_rectangle_is_paper_expanded_rectangle() -> None:
    b = buffer_polygon(RECT, 4.0)
    assert b.vertices_m.tolist() == [[-4, -4], [14, -4], [14, 9], [-4, 9]]
    assert buffer_polygon(RECT, 0.0) is RECT
    with pytest.raises(GeometryError):
        buffer_polygon(RECT, -1.0)


def test_buffer_sharp_corner_is_bevelled() -> None:
    tri = ConvexPolygon([[0, 0], [10, 0], [5, 0.5]])  # two very sharp corners
    w = 1.0
    b = buffer_polygon(tri, w)
    assert len(b) == 5  # two bevels, one mitre
    dists = [distance_point_polygon(v, tri) for v in b.vertices_m]
    assert max(dists) <= MITRE_LIMIT * w + 1e-9
    assert min(dists) >= w - 1e-9


convex_polys = st.lists(
    st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=3, max_size=12
).filter(lambda pts: _hull_ok(pts))


def _hull_ok(pts: list[tuple[float, float]]) -> bool:
    try:
        p = convex_hull(pts)
    except GeometryError:
        return False
    return p.area_m2 > 1.0 and min(np.hypot(*np.diff(np.vstack((p.vertices_m, p.vertices_m[:1])), axis=0).T)) > 1e-3


@settings(max_examples=150, deadline=None)
@given(convex_polys, st.floats(0.1, 10.0), st.floats(0, 2 * math.pi), st.floats(0.0, 1.0))
def test_buffer_contains_minkowski_sum(pts: list[tuple[float, float]], w: float, ang: float, frac: float) -> None:
    poly = convex_hull(pts)
    b = buffer_polygon(poly, w)
    # Points within w of the polygon: a boundary point pushed out by <= w.
    v = poly.vertices_m
    i = int(frac * len(v)) % len(v)
    base = v[i] + frac * (v[(i + 1) % len(v)] - v[i])
    p = base + (w * frac) * np.array([math.cos(ang), math.sin(ang)])
    assert distance_point_polygon(p, b) == 0.0 or distance_point_polygon(p, b) < 1e-9
    # And the buffer is not absurdly large.
    for q in b.vertices_m:
        d = distance_point_polygon(q, poly)
        assert w - 1e-7 <= d <= MITRE_LIMIT * w + 1e-7


# -------------------------------------------------------------- predicates
def test_point_in_interior_excludes_boundary() -> None:
    assert point_in_interior([5, 2], RECT)
    assert not point_in_interior([0, 2], RECT)
    assert not point_in_interior([0, 0], RECT)
    assert not point_in_interior([10, 5], RECT)
    assert not point_in_interior([5, INTERIOR_TOL_M / 2], RECT)
    assert not point_in_interior([11, 2], RECT)


def test_distance_point_polygon_closed_form() -> None:
    assert distance_point_polygon([13, 9], RECT) == pytest.approx(5.0)
    assert distance_point_polygon([5, -2], RECT) == pytest.approx(2.0)
    assert distance_point_polygon([5, 2], RECT) == 0.0
    assert distance_point_polygon([10, 5], RECT) == 0.0


@pytest.mark.parametrize(
    ("p", "q", "blocked"),
    [
        ([0, 0], [10, 0], False),  # along an edge
        ([-5, 0], [15, 0], False),  # along an edge, overhanging both ends
        ([0, 0], [10, 5], True),  # diagonal between vertices
        ([-1, -1], [11, 6], True),  # through, past both vertices
        ([-5, 5], [0, 0], False),  # ends at a vertex from outside
        ([-5, 0], [5, 10], False),  # passes exactly through vertex (0, 5)
        ([-5, 2.5], [15, 2.5], True),  # crosses
        ([2, 2], [3, 3], True),  # entirely inside
        ([0, 2], [5, 2], True),  # from boundary inward
        ([0, 2], [-5, 2], False),  # from boundary outward
        ([-1, -1e-7], [11, 1e-7], False),  # grazes deeper than nothing but < tolerance
        ([-1, -1], [-2, 5], False),  # far away
        ([5, 5], [5, 5], False),  # degenerate segment on the boundary
        ([5, 2], [5, 2], True),  # degenerate segment inside
    ],
)
def test_segment_intersects_interior(p: list[float], q: list[float], blocked: bool) -> None:
    assert segment_intersects_interior(p, q, RECT) is blocked
    assert segment_intersects_interior(q, p, RECT) is blocked


def test_shared_wall_blocks_segment_along_it() -> None:
    a = ConvexPolygon.from_rectangle([0, 0], [1, 1])
    b = ConvexPolygon.from_rectangle([1, 0], [2, 1])
    np.testing.assert_allclose(shared_edges([a, b]), [[[1, 0], [1, 1]]])
    assert not segment_intersects_interior([1, -1], [1, 2], a)
    assert not segment_intersects_interior([1, -1], [1, 2], b)
    assert not segment_clear([1, -1], [1, 2], [a, b])  # but it runs inside the union
    assert segment_clear([1, 1], [1, 2], [a, b])  # above the wall: free
    # Same-side collinear edges (overlapping obstacles) are not a wall.
    c = ConvexPolygon.from_rectangle([0.5, 0], [3, 1])
    assert len(shared_edges([a, c])) == 0
    assert segment_clear([-1, 0], [4, 0], [a, c])


@pytest.mark.parametrize("overlap_m", [-0.5e-6, 0.0, 0.5e-6, 1.0e-6, 1.5e-6, 1.9e-6])
def test_buffers_overlapping_by_microns_form_a_wall(overlap_m: float) -> None:
    # Issue 13: overlapping by 1-2 um, the strip down the middle is interior to neither buffer
    # (depth <= INTERIOR_TOL_M in both) and used to be no wall either, so a segment down it was "clear".
    from onboard.planning.visibility import StaticGraph

    a = ConvexPolygon.from_rectangle([0, 0], [10, 10])
    b = ConvexPolygon.from_rectangle([10 - overlap_m, 0], [20, 10])
    x = 10 - overlap_m / 2
    assert not point_in_interior([x, 5], a) and not point_in_interior([x, 5], b)
    assert len(shared_edges([a, b])) == 1
    assert not segment_clear([x, -5], [x, 15], [a, b])
    g = StaticGraph.build([a, b])
    assert not g.with_endpoints([x, -5], [x, 15]).direct_visible
    assert g.point_blocked([x, 5])
    assert not g.segments_blocked([x, 10], [x, 15])[0]  # beyond the wall: free


@pytest.mark.parametrize("overlap_m", [3e-6, 1e-3])
def test_buffers_overlapping_more_block_by_interior(overlap_m: float) -> None:
    a = ConvexPolygon.from_rectangle([0, 0], [10, 10])
    b = ConvexPolygon.from_rectangle([10 - overlap_m, 0], [20, 10])
    for x in np.linspace(10 - overlap_m, 10, 7):  # every line down the overlap enters an interior
        assert not segment_clear([x, -5], [x, 15], [a, b])


def test_buffers_with_a_gap_wider_than_the_tolerance_leave_it_free() -> None:
    a = ConvexPolygon.from_rectangle([0, 0], [10, 10])
    b = ConvexPolygon.from_rectangle([10 + 3e-6, 0], [20, 10])
    assert len(shared_edges([a, b])) == 0
    assert segment_clear([10 + 1.5e-6, -5], [10 + 1.5e-6, 15], [a, b])


def test_corner_touching_obstacles_leave_pinch_point_free() -> None:
    a = ConvexPolygon.from_rectangle([0, 0], [1, 1])
    b = ConvexPolygon.from_rectangle([1, 1], [2, 2])
    assert len(shared_edges([a, b])) == 0
    assert segment_clear([0, 2], [2, 0], [a, b])


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(st.floats(-20, 30), st.floats(-20, 25)),
    st.tuples(st.floats(-20, 30), st.floats(-20, 25)),
)
def test_segment_predicate_against_sampling(p: tuple[float, float], q: tuple[float, float]) -> None:
    pa, qa = np.array(p), np.array(q)
    blocked = segment_intersects_interior(pa, qa, RECT)
    assert blocked == bool(segments_blocked(pa, qa, [RECT])[0])
    t = np.linspace(0.0, 1.0, 2001)
    pts = pa + t[:, None] * (qa - pa)
    depth = np.min(np.column_stack((pts[:, 0], 10 - pts[:, 0], pts[:, 1], 5 - pts[:, 1])), axis=1)
    if depth.max() > 1e-3:
        assert blocked
    seg_len = float(np.hypot(*(qa - pa)))
    if depth.max() < 0 and seg_len > 0:
        # sampling resolution is seg_len / 2000; a miss by more than that is exact
        if depth.max() < -seg_len / 1000:
            assert not blocked


def test_polygon_set_gives_the_per_polygon_answers() -> None:
    # The stacked test of a few segments against all polygons at once (the danger-zone corridors)
    # against segments_blocked on random fields, with segments along edges and through vertices.
    from onboard.geometry.planar import ConvexPolygon, PolygonSet, convex_hull, segments_blocked

    rng = np.random.default_rng(11)
    seen = [0, 0]
    for trial in range(300):
        polys = []
        for _ in range(int(rng.integers(0, 6))):
            c = rng.uniform(-300, 300, 2)
            if trial % 3 == 0:
                lo = c - rng.uniform(5, 60, 2)
                polys.append(ConvexPolygon.from_rectangle(lo, lo + rng.uniform(10, 120, 2)))
            else:
                polys.append(convex_hull(c + rng.normal(0, 40, (8, 2))))
        p = rng.uniform(-400, 400, (int(rng.integers(1, 9)), 2))
        q = p + rng.normal(0, 250, p.shape)
        if polys and trial % 5 == 0:  # along an edge and through a vertex of the first polygon
            v = polys[0].vertices_m
            p[0], q[0] = v[0], v[1]
            if len(p) > 1:
                p[1], q[1] = v[0] + (v[0] - v[1]), v[0]
        got = PolygonSet(polys).segments_blocked(p, q)
        assert np.array_equal(got, segments_blocked(p, q, polys)), trial
        seen[0] += int(got.sum())
        seen[1] += int((~got).sum())
    assert min(seen) > 100, seen  # both answers were exercised

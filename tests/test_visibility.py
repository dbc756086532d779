"""Tests for onboard.planning.visibility: hand-built degenerate geometry, brute-force oracle, incremental update."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import GeometryError
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, convex_hull, segment_clear
from onboard.planning.visibility import StaticGraph
from sitl_scenarios.scenes import random_scene


def rect(x0: float, y0: float, x1: float, y1: float) -> ConvexPolygon:
    return ConvexPolygon.from_rectangle([x0, y0], [x1, y1])


def coords_edges(g: StaticGraph) -> set[frozenset[tuple[float, float]]]:
    pts = [tuple(map(float, p)) for p in g.nodes_m]
    return {frozenset((pts[i], pts[j])) for i, j in g.edge_set()}


def brute_force_edges(polys: list[ConvexPolygon]) -> set[frozenset[tuple[float, float]]]:
    """Oracle: every pair of usable vertices, tested with geometry.segment_clear."""
    g = StaticGraph.build(polys)
    pts = [tuple(map(float, p)) for p in g.nodes_m]
    out = set()
    for i, j in itertools.combinations(range(len(pts)), 2):
        if segment_clear(np.array(pts[i]), np.array(pts[j]), polys):
            out.add(frozenset((pts[i], pts[j])))
    return out


def test_single_rectangle_edges_are_its_sides() -> None:
    g = StaticGraph.build([rect(0, 0, 10, 5)])
    assert g.n_nodes == 4
    assert g.edge_set() == {(0, 1), (1, 2), (2, 3), (0, 3)}  # diagonals blocked
    np.testing.assert_allclose(g.lengths_m, [10, 5, 5, 10])
    assert g.node_obstacle.tolist() == [0, 0, 0, 0]


def test_two_rectangles_fig6() -> None:
    # Two separated rectangles side by side: the near sides see each other,
    # the far sides only via the outer corners.
    g = StaticGraph.build([rect(0, 0, 10, 10), rect(20, 0, 30, 10)])
    e = coords_edges(g)
    # left obstacle's right corners see the right obstacle's left corners
    for a in [(10.0, 0.0), (10.0, 10.0)]:
        for b in [(20.0, 0.0), (20.0, 10.0)]:
            assert frozenset((a, b)) in e
    # bottom edge line: (0,0)-(30,0) runs along both bottoms: visible
    assert frozenset(((0.0, 0.0), (30.0, 0.0))) in e
    # (0,0) -> (30,10) crosses the left obstacle's interior
    assert frozenset(((0.0, 0.0), (30.0, 10.0))) not in e
    # (10,0) -> (30,10) crosses the right obstacle
    assert frozenset(((10.0, 0.0), (30.0, 10.0))) not in e
    assert e == brute_force_edges([rect(0, 0, 10, 10), rect(20, 0, 30, 10)])


def test_overlapping_buffers_drop_inner_vertices() -> None:
    a = rect(0, 0, 10, 10)
    b = rect(5, 5, 15, 15)  # (10,10) of a is inside b, (5,5) of b inside a
    g = StaticGraph.build([a, b])
    pts = {tuple(p) for p in g.nodes_m.tolist()}
    assert (10.0, 10.0) not in pts and (5.0, 5.0) not in pts
    assert len(pts) == 6
    e = coords_edges(g)
    assert frozenset(((10.0, 0.0), (0.0, 0.0))) in e
    assert frozenset(((10.0, 0.0), (15.0, 5.0))) in e  # across the notch of the union: free
    assert frozenset(((10.0, 0.0), (5.0, 15.0))) not in e  # through both
    assert e == brute_force_edges([a, b])


def test_vertex_on_another_boundary_is_usable() -> None:
    # T-junction: a's corner (1, 1) lies in the middle of b's left edge.
    a = rect(0, 0, 1, 1)
    b = rect(1, -1, 2, 2)
    g = StaticGraph.build([a, b])
    pts = {tuple(p) for p in g.nodes_m.tolist()}
    assert (1.0, 1.0) in pts and (1.0, 0.0) in pts
    e = coords_edges(g)
    assert frozenset(((1.0, 1.0), (1.0, 2.0))) in e  # along b's edge, free side
    assert frozenset(((1.0, 1.0), (1.0, 0.0))) not in e  # along the shared wall
    assert frozenset(((1.0, 0.0), (1.0, -1.0))) in e
    assert e == brute_force_edges([a, b])


def test_touching_along_edge_wall_blocks() -> None:
    a = rect(0, 0, 1, 1)
    b = rect(1, 0, 2, 1)
    g = StaticGraph.build([a, b])
    assert g.n_nodes == 8  # coincident vertices from both obstacles are kept
    e = coords_edges(g)
    assert frozenset(((1.0, 0.0), (1.0, 1.0))) not in e
    assert frozenset(((0.0, 0.0), (2.0, 0.0))) in e
    q = g.with_endpoints([1.0, -1.0], [1.0, 2.0])
    assert not q.direct_visible  # cannot fly through the wall
    q2 = g.with_endpoints([1.0, 0.5], [5.0, 5.0])
    assert q2.start_blocked  # on the wall = inside the union


def test_corner_touching_pinch_point_is_free() -> None:
    a = rect(0, 0, 1, 1)
    b = rect(1, 1, 2, 2)
    g = StaticGraph.build([a, b])
    e = coords_edges(g)
    assert frozenset(((0.0, 1.0), (2.0, 1.0))) in e  # along a's top and b's bottom
    q = g.with_endpoints([0.0, 2.0], [2.0, 0.0])
    assert q.direct_visible


def test_collinear_vertices_and_segment_through_vertex() -> None:
    # Three squares whose top edges are collinear; a segment along y = 1 touches all.
    polys = [rect(0, 0, 1, 1), rect(3, 0, 4, 1), rect(6, 0, 7, 1)]
    g = StaticGraph.build(polys)
    e = coords_edges(g)
    assert frozenset(((0.0, 1.0), (7.0, 1.0))) in e
    # A segment passing exactly through the middle square's corner (3, 1) from (1, 0)
    # to (5, 2): on the line y = (x - 1) / 2, at x=3 -> y=1 (a vertex), outside otherwise.
    assert segment_clear(np.array([1.0, 0.0]), np.array([5.0, 2.0]), polys)
    q = g.with_endpoints([1.0, 0.0], [5.0, 2.0])
    assert q.direct_visible
    assert e == brute_force_edges(polys)


def test_nested_obstacle_has_no_nodes() -> None:
    outer = rect(0, 0, 10, 10)
    inner = rect(2, 2, 4, 4)
    g = StaticGraph.build([outer, inner])
    assert g.node_obstacle.tolist() == [0, 0, 0, 0]


def test_with_endpoints_blocking_and_boundary() -> None:
    g = StaticGraph.build([buffer_polygon(rect(40, -10, 60, 20), 4.0)])
    q = g.with_endpoints([50.0, 0.0], [100.0, 0.0])
    assert q.start_blocked and not q.target_blocked
    assert not q.start_visible.any()
    q = g.with_endpoints([36.0, 0.0], [100.0, 0.0])  # on the buffer boundary
    assert not q.start_blocked
    assert not q.direct_visible
    assert q.start_visible.tolist() == [True, False, False, True]
    assert q.target_visible.tolist() == [False, True, True, False]
    assert q.visible(q.start, 0) and not q.visible(q.start, q.target)
    idx, d = q.neighbours(q.start)
    assert idx.tolist() == [0, 3]
    np.testing.assert_allclose(d, [14.0, 24.0])


def test_serialisation_round_trip_json() -> None:
    sc = random_scene(np.random.default_rng(3), 7)
    g = StaticGraph.build(sc.buffered)
    data = json.loads(json.dumps(g.to_arrays()))
    g2 = StaticGraph.from_arrays(data)
    assert g2 == g
    np.testing.assert_array_equal(g2.nodes_m, g.nodes_m)
    np.testing.assert_array_equal(g2.lengths_m, g.lengths_m)


def test_from_arrays_rejects_inconsistent_data() -> None:
    g = StaticGraph.build([rect(0, 0, 10, 5)])
    bad = g.to_arrays()
    bad["lengths_m"] = [1.0] * len(bad["lengths_m"])
    with pytest.raises(GeometryError, match="lengths_m"):
        StaticGraph.from_arrays(bad)
    bad = g.to_arrays()
    bad["edges"] = [[1, 0]] + bad["edges"][1:]
    with pytest.raises(GeometryError, match="i < j"):
        StaticGraph.from_arrays(bad)
    bad = g.to_arrays()
    del bad["node_vertex"]
    with pytest.raises(GeometryError, match="missing"):
        StaticGraph.from_arrays(bad)
    bad = g.to_arrays()
    bad["format"] = 99
    with pytest.raises(GeometryError, match="format"):
        StaticGraph.from_arrays(bad)


def test_empty_graph() -> None:
    g = StaticGraph.build([])
    q = g.with_endpoints([0, 0], [1, 1])
    assert g.n_nodes == 0 and q.direct_visible


def test_add_obstacle_hand_cases() -> None:
    base = [rect(0, 0, 10, 10), rect(20, 0, 30, 10)]
    for popup in [rect(5, 5, 25, 8), rect(10, 0, 20, 10), rect(12, 12, 18, 18), rect(-5, -5, 35, 15)]:
        inc = StaticGraph.build(base).add_obstacle(popup)
        full = StaticGraph.build(base + [popup])
        assert inc == full
        assert inc.edge_set() == full.edge_set()


def test_add_obstacle_to_empty_graph() -> None:
    assert StaticGraph.build([]).add_obstacle(rect(0, 0, 1, 1)) == StaticGraph.build([rect(0, 0, 1, 1)])


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12))
def test_edges_equal_brute_force_oracle(seed: int, n: int) -> None:
    sc = random_scene(np.random.default_rng(seed), n)
    polys = list(sc.buffered)
    assert coords_edges(StaticGraph.build(polys)) == brute_force_edges(polys)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 15))
def test_add_obstacle_equals_rebuild(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    sc = random_scene(rng, n + 1)
    polys = list(sc.buffered)
    inc = StaticGraph.build(polys[:-1]).add_obstacle(polys[-1])
    assert inc == StaticGraph.build(polys)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 15))
def test_endpoint_visibility_matches_geometry(seed: int, n: int) -> None:
    sc = random_scene(np.random.default_rng(seed), n)
    polys = list(sc.buffered)
    q = StaticGraph.build(polys).with_endpoints(sc.start_m, sc.target_m)
    for i, p in enumerate(q.static.nodes_m):
        assert q.start_visible[i] == segment_clear(sc.start_m, p, polys)
        assert q.target_visible[i] == segment_clear(sc.target_m, p, polys)
    assert q.direct_visible == segment_clear(sc.start_m, sc.target_m, polys)


def _random_convex_scene(seed: int, n: int) -> list[ConvexPolygon]:
    rng = np.random.default_rng(seed)
    polys: list[ConvexPolygon] = []
    while len(polys) < n:
        centre = rng.uniform((0, 0), (300, 200))
        pts = centre + rng.normal(scale=rng.uniform(5, 40), size=(int(rng.integers(3, 9)), 2))
        try:
            polys.append(buffer_polygon(convex_hull(pts), 4.0))
        except GeometryError:
            continue
    return polys


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 8))
def test_general_convex_polygons_oracle_and_incremental(seed: int, n: int) -> None:
    polys = _random_convex_scene(seed, n)
    g = StaticGraph.build(polys)
    assert coords_edges(g) == brute_force_edges(polys)
    assert StaticGraph.build(polys[:-1]).add_obstacle(polys[-1]) == g


def test_walls_computed_once_per_build_and_update(monkeypatch: pytest.MonkeyPatch) -> None:
    # Issue 13: shared_edges ran twice per build (StaticGraph.build, then again in StaticGraph.__init__).
    from onboard.planning import visibility

    calls = []
    real = visibility.shared_edges

    def counting(polys):  # type: ignore[no-untyped-def]
        calls.append(len(polys))
        return real(polys)

    monkeypatch.setattr(visibility, "shared_edges", counting)
    polys = [rect(0, 0, 1, 1), rect(1, 0, 2, 1), rect(3, 0, 4, 1)]
    g = StaticGraph.build(polys[:2])
    assert calls == [2]
    assert len(g._shared) == 1  # the wall between the first two, kept from the one computation
    g.add_obstacle(polys[2])
    assert calls == [2, 3]

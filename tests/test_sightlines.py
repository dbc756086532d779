"""The pruned visibility test (onboard.planning.sightlines) gives the all-pairs graph, bit for bit."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import GeometryError
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, convex_hull
from onboard.planning import visibility
from onboard.planning.sightlines import HalfPlaneTable, box_candidates, cone_candidates, triples_blocked
from onboard.planning.visibility import StaticGraph
from sitl_scenarios.scenes import random_scene


@contextlib.contextmanager
def cones_always() -> Iterator[None]:
    """Use the cone pruning at every size (small problems otherwise use the box pruning or one dense batch)."""
    saved = visibility._DENSE_ELEMENTS, visibility._DENSE_QUERY_ELEMENTS, visibility._TINY_QUERY_ELEMENTS
    visibility._DENSE_ELEMENTS = visibility._DENSE_QUERY_ELEMENTS = visibility._TINY_QUERY_ELEMENTS = 0
    try:
        yield
    finally:
        visibility._DENSE_ELEMENTS, visibility._DENSE_QUERY_ELEMENTS, visibility._TINY_QUERY_ELEMENTS = saved


@contextlib.contextmanager
def boxes_always() -> Iterator[None]:
    """Use the bounding-box pruning at every size."""
    saved = visibility._DENSE_ELEMENTS, visibility._DENSE_QUERY_ELEMENTS, visibility._TINY_QUERY_ELEMENTS
    visibility._DENSE_ELEMENTS = visibility._DENSE_QUERY_ELEMENTS = 1 << 60
    visibility._TINY_QUERY_ELEMENTS = 0
    try:
        yield
    finally:
        visibility._DENSE_ELEMENTS, visibility._DENSE_QUERY_ELEMENTS, visibility._TINY_QUERY_ELEMENTS = saved


def both_ways(check: Callable[[], None]) -> None:
    """The check with the sizes' own choice, with the cones everywhere and with the boxes everywhere."""
    check()
    with cones_always():
        check()
    with boxes_always():
        check()


def rect(x0: float, y0: float, x1: float, y1: float) -> ConvexPolygon:
    return ConvexPolygon.from_rectangle([x0, y0], [x1, y1])


def assert_same_graph(a: StaticGraph, b: StaticGraph) -> None:
    np.testing.assert_array_equal(a.nodes_m, b.nodes_m)
    np.testing.assert_array_equal(a.node_obstacle, b.node_obstacle)
    np.testing.assert_array_equal(a.edges, b.edges)
    assert a.lengths_m.tobytes() == b.lengths_m.tobytes()  # the same weights, bit for bit


def assert_same_query(g: StaticGraph, start: np.ndarray, target: np.ndarray) -> None:
    p = g.with_endpoints(start, target)
    r = g.with_endpoints(start, target, method="all_pairs")
    assert (p.start_blocked, p.target_blocked, p.direct_visible) == (r.start_blocked, r.target_blocked, r.direct_visible)
    np.testing.assert_array_equal(p.start_visible, r.start_visible)
    np.testing.assert_array_equal(p.target_visible, r.target_visible)


def scene(seed: int, n: int, constant_density: bool):
    s = float(np.sqrt(n / 7.0)) if constant_density else 1.0
    return random_scene(np.random.default_rng(seed), n, field_m=(1000 * s, 600 * s), band_m=(200 * s, 400 * s))


@pytest.mark.parametrize("constant_density", [False, True])
@pytest.mark.parametrize("n", [1, 7, 15, 30, 100])
def test_pruned_build_equals_all_pairs_on_seeded_scenes(n: int, constant_density: bool) -> None:
    for seed in range(3 if n >= 100 else 8):
        sc = scene(seed * 7919 + n, n, constant_density)
        reference = StaticGraph.build(sc.buffered, method="all_pairs")
        assert len(reference.edges) > 0

        def check(sc=sc, reference=reference) -> None:
            pruned = StaticGraph.build(sc.buffered)
            assert_same_graph(pruned, reference)
            assert_same_query(pruned, sc.start_m, sc.target_m)

        both_ways(check)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.booleans())
def test_pruned_build_equals_all_pairs_property(seed: int, n: int, constant_density: bool) -> None:
    sc = scene(seed, n, constant_density)
    reference = StaticGraph.build(sc.buffered, method="all_pairs")

    def check() -> None:
        g = StaticGraph.build(sc.buffered)
        assert_same_graph(g, reference)
        rng = np.random.default_rng(seed)
        for _ in range(3):  # endpoints anywhere, also inside and beside the obstacles
            assert_same_query(g, rng.uniform((-50, -50), (1100, 700)), rng.uniform((-50, -50), (1100, 700)))

    both_ways(check)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 10))
def test_pruned_equals_all_pairs_general_convex(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    polys: list[ConvexPolygon] = []
    while len(polys) < n:
        pts = rng.uniform((0, 0), (300, 200)) + rng.normal(scale=rng.uniform(5, 40), size=(int(rng.integers(3, 9)), 2))
        try:
            polys.append(buffer_polygon(convex_hull(pts), 4.0))
        except GeometryError:
            continue
    reference = StaticGraph.build(polys, method="all_pairs")
    ends = [(rng.uniform((-20, -20), (320, 220)), rng.uniform((-20, -20), (320, 220))) for _ in range(4)]

    def check() -> None:
        g = StaticGraph.build(polys)
        assert_same_graph(g, reference)
        assert_same_graph(StaticGraph.build(polys[:-1]).add_obstacle(polys[-1]), g)
        for start, target in ends:
            assert_same_query(g, start, target)

    both_ways(check)


def test_pruned_equals_all_pairs_on_degenerate_geometry() -> None:
    # touching edge to edge (a wall), corner to corner, a T-junction, collinear tops, nesting
    cases = [
        [rect(0, 0, 1, 1), rect(1, 0, 2, 1), rect(1, 1, 2, 2), rect(0, 1, 1, 2), rect(3, 0, 4, 3)],
        [rect(0, 0, 1, 1), rect(1, -1, 2, 2)],
        [rect(0, 0, 1, 1), rect(3, 0, 4, 1), rect(6, 0, 7, 1)],
        [rect(0, 0, 10, 10), rect(2, 2, 4, 4), rect(5, 5, 15, 15)],
    ]
    ends = [((-1, 0.5), (5, 1.5)), ((1, 0), (1, 2)), ((0, 1), (7, 1)), ((1, -1), (1, 3)), ((-1, 0), (9, 0))]
    for polys in cases:
        reference = StaticGraph.build(polys, method="all_pairs")

        def check(polys=polys, reference=reference) -> None:
            g = StaticGraph.build(polys)
            assert_same_graph(g, reference)
            # endpoints on vertices, on edges, on a wall, along an edge line
            for start, target in ends:
                assert_same_query(g, np.array(start, float), np.array(target, float))

        both_ways(check)


def test_candidates_contain_every_blocking_polygon() -> None:
    # the pruning's promise, checked directly: every (segment, polygon) the full test blocks is a candidate
    sc = scene(11, 30, True)
    table = HalfPlaneTable(sc.buffered)
    pts = StaticGraph.build(sc.buffered).nodes_m
    margins = table.margins(pts)
    n, p = len(pts), table.n_polygons
    src, node, poly = np.meshgrid(np.arange(n), np.arange(n), np.arange(p), indexing="ij")
    src, node, poly = src.ravel(), node.ravel(), poly.ravel()
    hit = triples_blocked(table, margins, margins, src, node, poly)
    assert hit.sum() > 1000
    blocked = set(zip(src[hit].tolist(), node[hit].tolist(), poly[hit].tolist(), strict=True))
    cs, cn, cp = cone_candidates(table, pts, pts)
    candidates = set(zip(cs.tolist(), cn.tolist(), cp.tolist(), strict=True))
    assert blocked <= candidates
    assert len(candidates) < 0.2 * n * n * p  # and the pruning prunes
    seg, bp = box_candidates(table, pts[src[::p]], pts[node[::p]])  # every (source, node) segment against every box
    boxes = set(zip(src[::p][seg].tolist(), node[::p][seg].tolist(), bp.tolist(), strict=True))
    assert blocked <= boxes
    assert len(boxes) < 0.5 * n * n * p


def test_unknown_method_is_refused() -> None:
    with pytest.raises(GeometryError, match="method"):
        StaticGraph.build([rect(0, 0, 1, 1)], method="sweep")
    with pytest.raises(GeometryError, match="method"):
        StaticGraph.build([rect(0, 0, 1, 1)]).with_endpoints([0, -1], [2, 2], method="grid")

"""Tests for onboard.planning.planners: closed-form paths, oracles (Dijkstra, eq. 19 residual), properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import ConfigError, GeometryError, PlanningError
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, convex_hull, point_in_interior, segment_clear
from onboard.planning.gnn import exact_potentials_m, paper_activities
from onboard.planning.planners import (
    PLANNERS,
    DijkstraSettings,
    GnnExactSettings,
    GnnPaperSettings,
    PlanResult,
    PlanStatus,
    default_settings,
    plan,
)
from onboard.planning.visibility import QueryGraph, StaticGraph
from sitl_scenarios.scenes import random_scene

ALL_VARIANTS: list[tuple[str, object]] = [
    ("gnn", None),
    ("gnn-paper", None),
    ("gnn-paper", GnnPaperSettings(shortcut=False)),
    ("gnn-paper", GnnPaperSettings(skip_visited=True)),
    ("dijkstra", None),
]


def rect(x0: float, y0: float, x1: float, y1: float) -> ConvexPolygon:
    return ConvexPolygon.from_rectangle([x0, y0], [x1, y1])


def one_block() -> StaticGraph:
    return StaticGraph.build([buffer_polygon(rect(40, -10, 60, 20), 4.0)])


def assert_valid_path(r: PlanResult, start: np.ndarray, target: np.ndarray, polys: list[ConvexPolygon]) -> None:
    assert r.status is PlanStatus.OK
    w = r.waypoints_m
    assert w.shape[1] == 2 and len(w) >= 2
    np.testing.assert_array_equal(w[0], start)
    np.testing.assert_array_equal(w[-1], target)
    for p, q in zip(w[:-1], w[1:], strict=True):
        assert segment_clear(p, q, polys), (p, q)
    assert r.length_m == pytest.approx(float(np.hypot(*np.diff(w, axis=0).T).sum()), rel=1e-12)


# ------------------------------------------------------------ closed form
@pytest.mark.parametrize(("name", "cfg"), ALL_VARIANTS)
def test_single_block_closed_form(name: str, cfg: object) -> None:
    g = one_block()
    r = plan(g, [0.0, 0.0], [100.0, 0.0], planner=name, settings=cfg)  # type: ignore[arg-type]
    assert r.planner == name
    assert r.length_m == pytest.approx(2 * math.hypot(36, 14) + 28, abs=1e-9)
    np.testing.assert_allclose(r.waypoints_m, [[0, 0], [36, -14], [64, -14], [100, 0]])


@pytest.mark.parametrize("name", PLANNERS)
def test_direct_line_of_sight(name: str) -> None:
    r = plan(one_block(), [0.0, 30.0], [100.0, 30.0], planner=name)
    assert r.ok and r.waypoints_m.tolist() == [[0, 30], [100, 30]] and r.length_m == 100.0


@pytest.mark.parametrize("name", PLANNERS)
def test_fly_along_buffer_edge(name: str) -> None:
    # Start and target on the extension of the buffer's bottom edge: straight along it.
    r = plan(one_block(), [0.0, -14.0], [100.0, -14.0], planner=name)
    assert r.ok and r.length_m == 100.0 and len(r.waypoints_m) == 2


@pytest.mark.parametrize("name", PLANNERS)
def test_start_on_vertex_and_start_equals_target(name: str) -> None:
    g = one_block()
    r = plan(g, [36.0, -14.0], [100.0, 0.0], planner=name)
    assert r.ok and r.length_m == pytest.approx(28 + math.hypot(36, 14))
    r = plan(g, [10.0, 10.0], [10.0, 10.0], planner=name)
    assert r.ok and r.length_m == 0.0


@pytest.mark.parametrize("name", PLANNERS)
def test_blocked_endpoints_are_statuses(name: str) -> None:
    g = one_block()
    r = plan(g, [50.0, 0.0], [100.0, 0.0], planner=name)
    assert r.status is PlanStatus.START_BLOCKED and not r.ok and r.waypoints_m.shape == (0, 2)
    assert math.isinf(r.length_m)
    r = plan(g, [0.0, 0.0], [50.0, 0.0], planner=name)
    assert r.status is PlanStatus.TARGET_BLOCKED
    assert r.status == "target_blocked"


@pytest.mark.parametrize(("name", "cfg"), ALL_VARIANTS)
def test_enclosed_target_no_path(name: str, cfg: object) -> None:
    walls = [rect(0, 0, 100, 10), rect(0, 90, 100, 100), rect(0, 0, 10, 100), rect(90, 0, 100, 100)]
    g = StaticGraph.build([buffer_polygon(w, 4.0) for w in walls])
    r = plan(g, [-50.0, 50.0], [50.0, 50.0], planner=name, settings=cfg)  # type: ignore[arg-type]
    assert r.status is PlanStatus.NO_PATH


def test_touching_wall_forces_detour() -> None:
    # Two buffers touching edge to edge form one wall; the seam between them is closed.
    polys = [rect(40, -50, 50, 0), rect(50, -50, 60, 0), rect(45, 0, 55, 50)]
    g = StaticGraph.build(polys)
    s, t = np.array([0.0, -10.0]), np.array([100.0, -10.0])
    expected = 2 * math.hypot(40, 40) + 20  # under the wall: (40,-50) -> (60,-50)
    for name in ("gnn", "dijkstra"):
        r = plan(g, s, t, planner=name)
        assert_valid_path(r, s, t, polys)
        assert r.length_m == pytest.approx(expected)
    # The paper's greedy read-out is drawn to the vertices nearest the line
    # ((40, 0) and (45, 0), both 10 m off it) and oscillates between them.
    assert plan(g, s, t, planner="gnn-paper", exact_fallback=False).status is PlanStatus.CYCLE
    r = plan(g, s, t, planner="gnn-paper", settings=GnnPaperSettings(skip_visited=True))
    if r.ok:
        assert_valid_path(r, s, t, polys)


# ---------------------------------------------------------------- oracles
def _dense(q: QueryGraph) -> np.ndarray:
    n = q.n_static + 2
    d = np.full((n, n), np.inf)
    for i in range(n):
        idx, w = q.neighbours(i)
        d[i, idx] = w
    return d


def _scene_query(seed: int, n: int) -> tuple[QueryGraph, list[ConvexPolygon]]:
    sc = random_scene(np.random.default_rng(seed), n)
    return StaticGraph.build(sc.buffered).with_endpoints(sc.start_m, sc.target_m), list(sc.buffered)


def test_paper_steady_state_satisfies_eq19() -> None:
    q, _ = _scene_query(11, 7)
    cfg = GnnPaperSettings()
    x, iterations, converged = paper_activities(q, cfg)
    assert converged and 1 < iterations < cfg.max_iterations
    n = q.n_static
    d = _dense(q)
    # neuron order: static 0..n-1, target n  (query nodes n = start, n + 1 = target)
    idx = list(range(n)) + [n + 1]
    dd = d[np.ix_(idx, idx)]
    w = np.where(np.isfinite(dd), cfg.mu / np.maximum(dd, cfg.d_min_m), 0.0)
    np.fill_diagonal(w, 0.0)
    s, t = q.start_m, q.target_m
    pts = np.vstack((q.static.nodes_m, t))
    rel = pts - s
    dper = np.abs(rel[:, 0] * (t - s)[1] - rel[:, 1] * (t - s)[0]) / np.linalg.norm(t - s)
    e = cfg.alpha / np.maximum(dper, cfg.d_min_m)
    e[-1] += cfg.e2_target
    residual = -cfg.a * x + (cfg.b - x) * (e + w @ x)
    assert np.max(np.abs(residual)) < 1e-10
    assert np.all((x > 0) & (x < cfg.b))
    assert x[-1] == pytest.approx(np.max(x))  # the target is the most active neuron


def test_exact_potentials_are_graph_distances() -> None:
    q, _ = _scene_query(12, 10)
    u, iterations, converged = exact_potentials_m(q, GnnExactSettings())
    assert converged
    n = q.n_static
    d = _dense(q)
    np.fill_diagonal(d, 0.0)
    for k in range(len(d)):  # Floyd-Warshall oracle
        d = np.minimum(d, d[:, k : k + 1] + d[k : k + 1, :])
    np.testing.assert_allclose(u, d[:n, n + 1], rtol=1e-12, atol=1e-9)
    assert iterations <= n + 1


def test_not_converged_status() -> None:
    q, _ = _scene_query(11, 7)
    assert not q.direct_visible
    r = plan(q, planner="gnn-paper", settings=GnnPaperSettings(max_iterations=1), exact_fallback=False)
    assert r.status is PlanStatus.NOT_CONVERGED and not r.converged and r.iterations == 1
    r = plan(q, planner="gnn", settings=GnnExactSettings(max_iterations=1), exact_fallback=False)
    assert r.status is PlanStatus.NOT_CONVERGED


def _first_seed(pred: object, n: int, seeds: range) -> int:
    for seed in seeds:
        q, polys = _scene_query(seed, n)
        if pred(q):  # type: ignore[operator]
            return seed
    raise AssertionError("no scene found")


def test_paper_gnn_cycle_is_a_status_not_a_hang() -> None:
    def cycles(q: QueryGraph) -> bool:
        return plan(q, planner="gnn-paper", exact_fallback=False).status is PlanStatus.CYCLE

    seed = _first_seed(cycles, 15, range(200))
    q, polys = _scene_query(seed, 15)
    assert plan(q, planner="dijkstra").ok  # a path exists, the paper's read-out misses it
    r = plan(q, planner="gnn-paper", settings=GnnPaperSettings(skip_visited=True))
    assert r.status in (PlanStatus.OK, PlanStatus.CYCLE)


def test_paper_gnn_is_not_always_shortest() -> None:
    cfg = GnnPaperSettings(skip_visited=True)

    def longer(q: QueryGraph) -> bool:
        r = plan(q, planner="gnn-paper", settings=cfg)
        return r.ok and r.length_m > 1.01 * plan(q, planner="dijkstra").length_m

    seed = _first_seed(longer, 7, range(300))
    q, polys = _scene_query(seed, 7)
    r = plan(q, planner="gnn-paper", settings=cfg)
    assert_valid_path(r, q.start_m, q.target_m, polys)
    assert plan(q).length_m == pytest.approx(plan(q, planner="dijkstra").length_m, rel=1e-12)


def test_shortcut_never_longer() -> None:
    for seed in range(30):
        q, _ = _scene_query(seed, 7)
        raw = plan(q, planner="gnn-paper", settings=GnnPaperSettings(shortcut=False))
        cut = plan(q, planner="gnn-paper")
        assert raw.status == cut.status
        if raw.ok:
            assert cut.length_m <= raw.length_m + 1e-9
            assert len(cut.waypoints_m) <= len(raw.waypoints_m)


# --------------------------------------------------------------- settings
@pytest.mark.parametrize(
    ("factory", "key"),
    [
        (lambda: GnnPaperSettings(a=0.0), "GnnPaperSettings.a"),
        (lambda: GnnPaperSettings(b=-1.0), "GnnPaperSettings.b"),
        (lambda: GnnPaperSettings(alpha=float("nan")), "GnnPaperSettings.alpha"),
        (lambda: GnnPaperSettings(mu=0), "GnnPaperSettings.mu"),
        (lambda: GnnPaperSettings(max_iterations=0), "GnnPaperSettings.max_iterations"),
        (lambda: GnnPaperSettings(max_iterations=2.5), "GnnPaperSettings.max_iterations"),  # type: ignore[arg-type]
        (lambda: GnnPaperSettings(shortcut="yes"), "GnnPaperSettings.shortcut"),  # type: ignore[arg-type]
        (lambda: GnnExactSettings(lambda_per_m=-1.0), "GnnExactSettings.lambda_per_m"),
        (lambda: GnnExactSettings(max_iterations=0), "GnnExactSettings.max_iterations"),
    ],
)
def test_settings_validation(factory: object, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        factory()  # type: ignore[operator]
    assert err.value.key == key


def test_facade_errors() -> None:
    g = one_block()
    with pytest.raises(ConfigError, match="unknown planner"):
        plan(g, [0, 0], [1, 1], planner="astar")
    with pytest.raises(ConfigError, match="GnnPaperSettings"):
        plan(g, [0, 0], [1, 1], planner="gnn-paper", settings=GnnExactSettings())
    with pytest.raises(PlanningError, match="required"):
        plan(g)
    q = g.with_endpoints([0, 0], [100, 0])
    with pytest.raises(PlanningError, match="differs"):
        plan(q, [1, 0], [100, 0])
    assert plan(q, [0, 0], [100, 0]).ok
    assert isinstance(default_settings("dijkstra"), DijkstraSettings)
    assert set(PLANNERS) == {"gnn", "gnn-paper", "dijkstra"}


# ------------------------------------------------------------- properties
@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 20))
def test_every_path_obstacle_free_and_default_exact(seed: int, n: int) -> None:
    q, polys = _scene_query(seed, n)
    ref = plan(q, planner="dijkstra")
    for name, cfg in ALL_VARIANTS:
        r = plan(q, planner=name, settings=cfg)  # type: ignore[arg-type]
        if r.ok:
            assert_valid_path(r, q.start_m, q.target_m, polys)
            assert r.length_m >= ref.length_m * (1 - 1e-12)
        else:
            assert r.status in (PlanStatus.NO_PATH, PlanStatus.CYCLE)
            if r.status is PlanStatus.NO_PATH:
                assert not ref.ok
    exact = plan(q)
    assert exact.status == ref.status
    if ref.ok:
        assert exact.length_m <= 1.0001 * ref.length_m


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 12), st.floats(0.2, 0.8), st.floats(20, 80))
def test_replan_after_popup_equals_fresh_plan(seed: int, n: int, where: float, side_m: float) -> None:
    sc = random_scene(np.random.default_rng(seed), n)
    g = StaticGraph.build(sc.buffered)
    first = plan(g, sc.start_m, sc.target_m)
    # Pop-up obstacle centred on the current path (or the straight line).
    line = first.waypoints_m if first.ok else np.array([sc.start_m, sc.target_m])
    seg = np.cumsum(np.r_[0, np.hypot(*np.diff(line, axis=0).T)])
    s = where * seg[-1]
    k = min(int(np.searchsorted(seg, s, side="right")) - 1, len(line) - 2)
    c = line[k] + (s - seg[k]) / max(seg[k + 1] - seg[k], 1e-12) * (line[k + 1] - line[k])
    popup = buffer_polygon(ConvexPolygon.from_rectangle(c - side_m / 2, c + side_m / 2), sc.buffer_m)
    if point_in_interior(sc.start_m, popup) or point_in_interior(sc.target_m, popup):
        return
    polys = list(sc.buffered) + [popup]
    g2 = g.add_obstacle(popup)
    fresh_graph = StaticGraph.build(polys)
    for name in PLANNERS:
        again = plan(g2, sc.start_m, sc.target_m, planner=name)
        fresh = plan(fresh_graph, sc.start_m, sc.target_m, planner=name)
        assert again.status == fresh.status
        if again.ok:
            assert_valid_path(again, sc.start_m, sc.target_m, polys)
            np.testing.assert_array_equal(again.waypoints_m, fresh.waypoints_m)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 10))
def test_general_convex_obstacles_paths_clear_and_exact(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    polys: list[ConvexPolygon] = []
    while len(polys) < n:
        centre = rng.uniform((50, 0), (250, 200))
        pts = centre + rng.normal(scale=rng.uniform(5, 40), size=(int(rng.integers(3, 9)), 2))
        try:
            polys.append(buffer_polygon(convex_hull(pts), 4.0))
        except GeometryError:
            continue
    start, target = np.array([0.0, 100.0]), np.array([300.0, 100.0])
    g = StaticGraph.build(polys)
    q = g.with_endpoints(start, target)
    ref = plan(q, planner="dijkstra")
    for name, cfg in ALL_VARIANTS:
        r = plan(q, planner=name, settings=cfg)  # type: ignore[arg-type]
        if r.ok:
            assert_valid_path(r, start, target, polys)
    exact = plan(q)
    assert exact.status == ref.status
    if ref.ok:
        assert exact.length_m <= 1.0001 * ref.length_m

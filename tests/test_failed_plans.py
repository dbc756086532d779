"""Failed plans are never flown (issue 11 item 4).

:func:`onboard.planning.planners.plan` answers a failed read-out (the paper
GNN's cycle, non-convergence, a path that fails the independent check, a
``no_path`` that Dijkstra contradicts) with the exact planner on the same
graph and records it; every ``ok`` result is clear of the planning polygons
and ends where asked; in a fast-time flight with ``danger.planner: gnn-paper``
only such paths reach the guidance reference.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import onboard.danger.modes as modes
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, segment_clear
from onboard.mission.schema import load_scenario
from onboard.planning import planners
from onboard.planning.exact import dijkstra as exact_dijkstra
from onboard.planning.gnn import GnnExactSettings, GnnPaperSettings
from onboard.planning.planners import PLANNERS, PlanResult, PlanStatus, path_defect, plan
from onboard.planning.result import READOUT_FAILURES, failure
from onboard.planning.visibility import QueryGraph, StaticGraph
from sitl_scenarios.scenes import random_scene

ROOT = Path(__file__).resolve().parents[1]


def rect(x0: float, y0: float, x1: float, y1: float) -> ConvexPolygon:
    return ConvexPolygon.from_rectangle([x0, y0], [x1, y1])


def touching_wall() -> tuple[StaticGraph, np.ndarray, np.ndarray]:
    """Hand-built: the paper's read-out oscillates between (40, 0) and (45, 0), both 10 m off the line."""
    polys = [rect(40, -50, 50, 0), rect(50, -50, 60, 0), rect(45, 0, 55, 50)]
    return StaticGraph.build(polys), np.array([0.0, -10.0]), np.array([100.0, -10.0])


def scene_query(seed: int, n: int) -> QueryGraph:
    sc = random_scene(np.random.default_rng(seed), n)
    return StaticGraph.build(sc.buffered).with_endpoints(sc.start_m, sc.target_m)


def assert_flyable(r: PlanResult, q: QueryGraph) -> None:
    """The test's own oracle: segment_clear on every segment, exact endpoints, finite."""
    assert r.ok
    w = r.waypoints_m
    assert w.ndim == 2 and w.shape[1] == 2 and len(w) >= 2 and np.all(np.isfinite(w))
    np.testing.assert_array_equal(w[0], q.start_m)
    np.testing.assert_array_equal(w[-1], q.target_m)
    polys = list(q.static.polygons)
    for a, b in zip(w[:-1], w[1:], strict=True):
        assert segment_clear(a, b, polys), (a, b)
    assert r.length_m == pytest.approx(float(np.hypot(*np.diff(w, axis=0).T).sum()), rel=1e-12)


# ------------------------------------------------------------ read-out cycles
def test_hand_built_cycle_falls_back_to_dijkstra() -> None:
    g, s, t = touching_wall()
    raw = plan(g, s, t, planner="gnn-paper", exact_fallback=False)
    assert raw.status is PlanStatus.CYCLE and raw.fallback_from is None and len(raw.waypoints_m) == 0
    ref = plan(g, s, t, planner="dijkstra")
    r = plan(g, s, t, planner="gnn-paper")
    assert r.ok and r.planner == "dijkstra"
    assert r.fallback_from == "gnn-paper" and r.fallback_reason == "cycle"
    assert abs(r.length_m - ref.length_m) <= 1e-9
    assert r.length_m == pytest.approx(2 * np.hypot(40, 40) + 20, abs=1e-9)  # under the wall
    np.testing.assert_array_equal(r.waypoints_m, ref.waypoints_m)
    assert_flyable(r, g.with_endpoints(s, t))


def _cycling_seeds(n: int, count: int) -> list[int]:
    out = []
    for seed in range(400):
        if plan(scene_query(seed, n), planner="gnn-paper", exact_fallback=False).status is PlanStatus.CYCLE:
            out.append(seed)
            if len(out) == count:
                return out
    raise AssertionError(f"fewer than {count} cycling scenes of {n} obstacles in 400 seeds")


@pytest.mark.parametrize("n", [8, 15])
def test_random_cycles_fall_back_to_dijkstra(n: int) -> None:
    for seed in _cycling_seeds(n, 6):
        q = scene_query(seed, n)
        ref = plan(q, planner="dijkstra")
        assert ref.ok  # the paper's read-out misses a path that exists
        r = plan(q, planner="gnn-paper")
        assert r.ok and r.planner == "dijkstra" and r.fallback_from == "gnn-paper" and r.fallback_reason == "cycle"
        assert abs(r.length_m - ref.length_m) <= 1e-9, seed
        assert r.node_path == ref.node_path
        assert_flyable(r, q)


@pytest.mark.parametrize(("name", "cfg"), [("gnn-paper", GnnPaperSettings(max_iterations=1)),
                                           ("gnn", GnnExactSettings(max_iterations=1))])
def test_not_converged_falls_back(name: str, cfg: Any) -> None:
    q = scene_query(11, 7)
    assert not q.direct_visible
    assert plan(q, planner=name, settings=cfg, exact_fallback=False).status is PlanStatus.NOT_CONVERGED
    r = plan(q, planner=name, settings=cfg)
    assert r.ok and r.fallback_from == name and r.fallback_reason == "not_converged"
    assert abs(r.length_m - plan(q, planner="dijkstra").length_m) <= 1e-9


def test_successful_read_out_is_not_replaced() -> None:
    q = scene_query(3, 7)  # a detour (target not in sight) that the paper's read-out finds
    assert not q.direct_visible
    for name in PLANNERS:
        r = plan(q, planner=name)
        assert r.ok and r.planner == name and r.fallback_from is None and r.fallback_reason == ""


def test_genuine_no_path_and_blocked_endpoints_keep_their_status() -> None:
    walls = [rect(0, 0, 100, 10), rect(0, 90, 100, 100), rect(0, 0, 10, 100), rect(90, 0, 100, 100)]
    g = StaticGraph.build([buffer_polygon(w, 4.0) for w in walls])
    for name in PLANNERS:
        r = plan(g, [-50.0, 50.0], [50.0, 50.0], planner=name)
        assert r.status is PlanStatus.NO_PATH and r.planner == name and r.fallback_from is None
        r = plan(g, [5.0, 50.0], [200.0, 50.0], planner=name)
        assert r.status is PlanStatus.START_BLOCKED and r.fallback_from is None


# --------------------------------------------------- planner bugs are caught
def _bad(kind: str) -> Any:
    """A planner returning Dijkstra's result spoiled in one way."""

    def bad_planner(query: QueryGraph, settings: Any) -> PlanResult:
        del settings
        good = exact_dijkstra(query)
        w = good.waypoints_m.copy()
        if kind == "through":  # straight through the obstacles
            w = np.array([query.start_m, query.target_m])
            return dataclasses.replace(good, waypoints_m=w, length_m=float(np.hypot(*(w[1] - w[0]))))
        if kind == "nan":
            w[1] = np.nan
        elif kind == "empty":
            w = np.zeros((0, 2))
        elif kind == "end":
            w[-1] += 1e-3
        elif kind == "start":
            w[0] -= 1e-3
        elif kind == "length":
            return dataclasses.replace(good, length_m=good.length_m * 0.5)
        elif kind == "no_path":
            return failure(PlanStatus.NO_PATH, "gnn")
        return dataclasses.replace(good, waypoints_m=w)

    return bad_planner


@pytest.mark.parametrize("kind", ["through", "nan", "empty", "end", "start", "length", "no_path"])
def test_a_planner_bug_never_reaches_the_caller(monkeypatch: pytest.MonkeyPatch, kind: str) -> None:
    monkeypatch.setitem(planners._REGISTRY, "gnn", (GnnExactSettings, _bad(kind)))
    g, s, t = touching_wall()
    q = g.with_endpoints(s, t)
    raw = plan(q, planner="gnn", exact_fallback=False)
    assert not raw.ok and len(raw.waypoints_m) == 0
    assert raw.status is (PlanStatus.NO_PATH if kind == "no_path" else PlanStatus.INVALID_PATH)
    r = plan(q, planner="gnn")
    assert r.ok and r.planner == "dijkstra" and r.fallback_from == "gnn"
    assert r.fallback_reason == "no_path" if kind == "no_path" else r.fallback_reason.startswith("invalid_path: ")
    assert_flyable(r, q)


def test_an_exact_planner_bug_is_a_status_not_a_path(monkeypatch: pytest.MonkeyPatch) -> None:
    bad = _bad("through")
    monkeypatch.setitem(planners._REGISTRY, "dijkstra", (planners.DijkstraSettings, bad))
    monkeypatch.setattr(planners, "dijkstra", lambda q, s=None: bad(q, s))
    g, s, t = touching_wall()
    for name in PLANNERS:
        r = plan(g, s, t, planner=name)
        if name == "gnn":
            assert r.ok and r.fallback_from is None  # its own path is sound
            continue
        assert r.status is PlanStatus.INVALID_PATH and not r.ok and len(r.waypoints_m) == 0, name


def test_failed_result_with_waypoints_loses_them(monkeypatch: pytest.MonkeyPatch) -> None:
    def leaky(query: QueryGraph, settings: Any) -> PlanResult:
        return dataclasses.replace(failure(PlanStatus.NO_PATH, "gnn"), waypoints_m=np.array([query.start_m, query.target_m]))

    monkeypatch.setitem(planners._REGISTRY, "gnn", (GnnExactSettings, leaky))
    g, s, t = touching_wall()
    raw = plan(g, s, t, planner="gnn", exact_fallback=False)
    assert raw.status is PlanStatus.NO_PATH and raw.waypoints_m.shape == (0, 2)


def test_path_defect_on_hand_built_results() -> None:
    g, s, t = touching_wall()
    q = g.with_endpoints(s, t)
    good = plan(q, planner="dijkstra")
    assert path_defect(q, good) is None
    assert "enters a planning obstacle" in str(path_defect(q, dataclasses.replace(
        good, waypoints_m=np.array([s, t]), length_m=100.0)))
    # a segment along the seam where two buffers touch edge to edge is inside their union
    seam = StaticGraph.build([rect(0, 0, 10, 10), rect(10, 0, 20, 10)]).with_endpoints([10.0, -5.0], [10.0, 15.0])
    w = np.array([[10.0, -5.0], [10.0, 0.0], [10.0, 10.0], [10.0, 15.0]])
    r = PlanResult(PlanStatus.OK, w, 20.0, "x")
    assert "segment 1" in str(path_defect(seam, r))
    # along an outer wall and through a corner is clear
    side = StaticGraph.build([rect(0, 0, 10, 10)]).with_endpoints([0.0, -5.0], [0.0, 15.0])
    assert path_defect(side, PlanResult(PlanStatus.OK, np.array([[0.0, -5.0], [0.0, 15.0]]), 20.0, "x")) is None


# ------------------------------------------------------------- property test
@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 20), st.booleans(), st.integers(0, 3))
def test_every_ok_plan_is_clear_and_ends_where_asked(seed: int, n: int, anywhere: bool, popups: int) -> None:
    rng = np.random.default_rng(seed)
    sc = random_scene(rng, n)
    g = StaticGraph.build(sc.buffered)
    for _ in range(popups):  # pop-up obstacles, as the mode manager adds them
        c = rng.uniform([100.0, 0.0], [900.0, 600.0])
        g = g.add_obstacle(buffer_polygon(rect(*(c - rng.uniform(10, 60, 2)), *(c + rng.uniform(10, 60, 2))), 4.0))
    start, target = sc.start_m, sc.target_m
    if anywhere:  # endpoints anywhere in the field: blocked ones included
        start, target = rng.uniform([0.0, 0.0], [1000.0, 600.0], (2, 2))
    q = g.with_endpoints(start, target)
    ref = plan(q, planner="dijkstra")
    variants: list[tuple[str, Any]] = [(name, None) for name in PLANNERS] + [
        ("gnn-paper", GnnPaperSettings(shortcut=False)), ("gnn-paper", GnnPaperSettings(skip_visited=True))]
    for name, cfg in variants:
        r = plan(q, planner=name, settings=cfg)
        assert r.status not in READOUT_FAILURES
        assert r.status == ref.status  # with the fallback every planner answers as the exact one
        if r.ok:
            assert_flyable(r, q)
            assert r.length_m >= ref.length_m * (1 - 1e-12)
            if r.fallback_from is not None:
                assert abs(r.length_m - ref.length_m) <= 1e-9
        else:
            assert len(r.waypoints_m) == 0


# ------------------------------------------------------- fast-time flight
@pytest.mark.parametrize("corrupt", [False, True], ids=["gnn-paper", "gnn-paper-corrupted"])
def test_gnn_paper_flight_flies_no_failed_plan(monkeypatch: pytest.MonkeyPatch, corrupt: bool) -> None:
    """``corrupt``: every other successful gnn-paper read-out is replaced by the straight start-target
    line (through the obstacles), a planner bug the check must catch in flight."""
    from sitl_scenarios.fasttime.simulator import simulate

    s = load_scenario(ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml")
    s = dataclasses.replace(s, danger=dataclasses.replace(s.danger, planner="gnn-paper"))
    if corrupt:
        settings_type, real_gnn_paper = planners._REGISTRY["gnn-paper"]
        calls = [0]

        def buggy(query: QueryGraph, cfg: Any) -> PlanResult:
            r = real_gnn_paper(query, cfg)
            calls[0] += 1
            if not r.ok or query.direct_visible or calls[0] % 2:
                return r
            w = np.array([query.start_m, query.target_m])
            return dataclasses.replace(r, waypoints_m=w, length_m=float(np.hypot(*(w[1] - w[0]))))

        monkeypatch.setitem(planners._REGISTRY, "gnn-paper", (settings_type, buggy))
    planned: list[tuple[QueryGraph, PlanResult]] = []
    references: list[np.ndarray] = []
    real_plan, real_reference = modes.plan, modes.GuidanceReference

    def spy_plan(graph: StaticGraph, start_m: Any, target_m: Any, *args: Any, **kwargs: Any) -> PlanResult:
        r = real_plan(graph, start_m, target_m, *args, **kwargs)
        planned.append((graph.with_endpoints(start_m, target_m), r))
        return r

    def spy_reference(waypoints_m: np.ndarray, *args: Any, **kwargs: Any) -> Any:
        references.append(np.array(waypoints_m, copy=True))
        return real_reference(waypoints_m, *args, **kwargs)

    monkeypatch.setattr(modes, "plan", spy_plan)
    monkeypatch.setattr(modes, "GuidanceReference", spy_reference)
    res = simulate(s)
    assert planned and references and res.plan_events
    assert all(r.planner in ("gnn-paper", "dijkstra") for _, r in planned)
    # the paper's read-out cycled in flight (27 of 187 plans before the fallback) and was replaced
    fallbacks = [r for _, r in planned if r.fallback_from == "gnn-paper"]
    assert any(r.fallback_reason == "cycle" for r in fallbacks)
    if corrupt:
        assert any(r.fallback_reason.startswith("invalid_path: segment") for r in fallbacks)
    assert all(r.ok for r in fallbacks)
    ok = [(q, r) for q, r in planned if r.ok]
    for q, r in ok:
        assert_flyable(r, q)  # clear of the planning polygons known at that instant
    # only checked paths became references
    for w in references:
        assert any(np.array_equal(w, r.waypoints_m) for _, r in ok)
    # the reports: every event that reached a path is ok, none is a failed read-out
    for e in res.plan_events:
        assert e.status not in {str(x) for x in READOUT_FAILURES}
        if len(e.waypoints_m):
            assert e.status == "ok"
            assert any(np.array_equal(e.waypoints_m, r.waypoints_m) for _, r in ok)
    # against the raw obstacles' keep-out buffers of the final map (the pop-up included) for the
    # events planned on it
    final = res.final_map
    assert final is not None
    for e in res.plan_events:
        if e.status == "ok" and e.map_version == final.version:
            for a, b in zip(e.waypoints_m[:-1], e.waypoints_m[1:], strict=True):
                assert segment_clear(a, b, list(final.keep_out))

"""Curvature-limited (fillet) guidance: references never enter the buffer (issue 11, item 2, first bullet).

Oracles: the planner's path on the lane's planning polygons (keep-out polygons grown by the lane margin)
leaves a corridor of that margin free of every keep-out polygon, so the references must stay outside them;
closed-form fillet sizes; the reference's lateral acceleration against ``a_turn`` (turn radius >= v^2/a_turn);
the 3-D form against the 2-D one on a level path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.danger.avoidance import CORRIDOR_USE, FilletPath, GuidanceReference
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, convex_hull, outside_margins
from onboard.planning.planners import plan
from onboard.planning.visibility import StaticGraph

FloatArray = np.ndarray

BUFFER_M = 4.0
SPEED_M_S = 25.0
SPEED_MIN_M_S = 17.9
TURN_ACCEL_M_S2 = 0.8 * 4.9  # the mode manager's a_turn = turn_accel_fraction * a_max
DT_S, HORIZON = 0.1, 20


def _guidance(w: FloatArray, corridor_m: float | None, **kw: float) -> GuidanceReference:
    return GuidanceReference(w, SPEED_M_S, DT_S, HORIZON, TURN_ACCEL_M_S2, 120.0, corridor_m=corridor_m,
                             speed_min_m_s=SPEED_MIN_M_S, **kw)


def _fly(g: GuidanceReference, w: FloatArray, steps: int) -> list[FloatArray]:
    """Step the UAV along the reference itself (it flies the reference's first sample), from the path's
    start on its first leg at the cruise speed; every step's whole horizon."""
    dim = w.shape[1]
    p = w[0].copy()
    v = SPEED_M_S * (w[1] - w[0]) / np.linalg.norm(w[1] - w[0])
    refs = []
    for _ in range(steps):
        ref = g.step(p, v)
        refs.append(ref)
        p, v = ref[0, :dim].copy(), ref[0, dim:].copy()
        if np.dot(p - w[-1], w[-1] - w[-2]) > 0.0:
            break  # past the goal
    return refs


def _deepest_entry_m(points_m: FloatArray, polygons: list[ConvexPolygon]) -> float:
    """How deep the deepest point lies inside any polygon, metres (<= 0: every point outside)."""
    worst = -np.inf
    for poly in polygons:
        depth = -outside_margins(points_m, poly).max(axis=1)  # > 0 inside
        worst = max(worst, float(depth.max()))
    return worst


def _distance_to_polyline_m(points_m: FloatArray, w: FloatArray) -> FloatArray:
    best = np.full(len(points_m), np.inf)
    for k in range(len(w) - 1):
        a, d = w[k], w[k + 1] - w[k]
        t = np.clip((points_m - a) @ d / (d @ d), 0.0, None if k == len(w) - 2 else 1.0)  # the last leg goes on
        best = np.minimum(best, np.linalg.norm(points_m - (a + t[:, None] * d), axis=1))
    return best


def _lateral_accel_m_s2(ref: FloatArray, dim: int) -> FloatArray:
    """|a_perp| between consecutive reference samples (the reference's own curvature times v^2)."""
    v = ref[:, dim:]
    dv = np.diff(v, axis=0) / DT_S
    vm = 0.5 * (v[1:] + v[:-1])
    speed = np.linalg.norm(vm, axis=1)
    along = np.einsum("ij,ij->i", dv, vm) / speed
    perp: FloatArray = np.sqrt(np.maximum(np.einsum("ij,ij->i", dv, dv) - along**2, 0.0))
    return perp


def _random_field(rng: np.random.Generator) -> list[ConvexPolygon]:
    """1-6 random convex obstacles (rectangles, rotated rectangles, random hulls) between x = 300 and 1500 m."""
    out = []
    for _ in range(int(rng.integers(1, 7))):
        c = np.array([rng.uniform(300, 1500), rng.uniform(-300, 300)])
        kind = rng.integers(3)
        if kind == 0:
            half = rng.uniform(10, 120, 2)
            out.append(ConvexPolygon.from_rectangle(c - half, c + half))
        elif kind == 1:
            ang = rng.uniform(0, math.pi)
            d, n = np.array([math.cos(ang), math.sin(ang)]), np.array([-math.sin(ang), math.cos(ang)])
            a, b = rng.uniform(20, 400), rng.uniform(5, 30)  # long thin walls at any angle
            out.append(ConvexPolygon(np.array([c - a * d - b * n, c + a * d - b * n, c + a * d + b * n, c - a * d + b * n])))
        else:
            out.append(convex_hull(c + rng.normal(0, 50, (8, 2))))
    return out


@pytest.mark.parametrize("seed", range(4))
def test_references_over_the_horizon_never_enter_a_keep_out_polygon(seed: int) -> None:
    # Random fields, the exact planner on each lane's planning polygons (keep-out grown by the lane margin):
    # on every feasible path every reference sample of every step's horizon is outside every keep-out
    # polygon and within the lane corridor of the planned polyline.
    rng = np.random.default_rng(100 + seed)
    flown = feasible = 0
    worst_entry, worst_dev = -np.inf, 0.0
    for _ in range(12):
        obstacles = _random_field(rng)
        keep = [buffer_polygon(o, BUFFER_M) for o in obstacles]
        margin = float(rng.choice([6.0, 18.0, 30.0]))
        graph = StaticGraph.build([buffer_polygon(o, BUFFER_M + margin) for o in obstacles])
        start, goal = np.array([0.0, rng.uniform(-200, 200)]), np.array([1900.0, rng.uniform(-200, 200)])
        res = plan(graph, start, goal, "dijkstra")
        if not res.ok:
            continue
        w = res.waypoints_m
        g = _guidance(w, margin)
        flown += 1
        if not g.feasible:
            continue
        feasible += 1
        pts = np.vstack([r[:, :2] for r in _fly(g, w, 1500)])
        worst_entry = max(worst_entry, _deepest_entry_m(pts, keep))
        worst_dev = max(worst_dev, float((_distance_to_polyline_m(pts, w) / margin).max()))
    assert feasible >= 6 and flown >= feasible  # the property was exercised
    assert worst_entry < 0.0  # no reference point inside a keep-out polygon
    assert worst_dev < 1.0  # every reference point inside the lane corridor


def test_fillet_radius_turn_rate_and_speed_respect_the_turn_radius_at_the_current_speed() -> None:
    # Curvature bound on random zig-zags: the reference's lateral acceleration never exceeds a_turn, i.e. its
    # turn radius is >= R(v) = v^2 / a_turn at its own speed; it never flies slower than speed_min_m_s; and each
    # fillet's radius is >= R(speed_min_m_s) wherever the path is feasible.
    rng = np.random.default_rng(3)
    worst_ratio, slowest = 0.0, np.inf
    for _ in range(40):
        w = np.cumsum(np.vstack([[0.0, 0.0], rng.normal(0, 1, (int(rng.integers(2, 6)), 2)) * [400, 250]]), axis=0)
        w[:, 0] = np.abs(w[:, 0])
        corridor = float(rng.uniform(3, 60))
        g = _guidance(w, corridor)
        if g.feasible:
            assert np.all(g.turn_radii_m >= g.min_turn_radius_m * (1 - 1e-9))
        for ref in _fly(g, w, 800):
            worst_ratio = max(worst_ratio, float((_lateral_accel_m_s2(ref, 2) / TURN_ACCEL_M_S2).max()))
            slowest = min(slowest, float(np.linalg.norm(ref[:, 2:], axis=1).min()))
    # 1 %: the estimate's own discretisation (the chord between samples, the mean of two speeds while braking)
    assert worst_ratio <= 1.01
    assert slowest >= SPEED_MIN_M_S - 1e-6


def _oblique_gap() -> tuple[list[ConvexPolygon], FloatArray]:
    """Two 1200 m walls (20 m thick) on one line at 45 deg to the course (east), an 80 m gap centred 150 m north
    of the course line at x = 1800 m (sitl_scenarios/oblique_gap.yaml); lane 2's path (30 m margin)."""
    d = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
    n, c = np.array([-d[1], d[0]]), np.array([1800.0, 150.0])

    def wall(s0: float, s1: float) -> ConvexPolygon:
        return ConvexPolygon(np.array([c + s0 * d - 10 * n, c + s1 * d - 10 * n, c + s1 * d + 10 * n, c + s0 * d + 10 * n]))

    walls = [wall(40.0, 1240.0), wall(-1240.0, -40.0)]
    graph = StaticGraph.build([buffer_polygon(o, BUFFER_M + 30.0) for o in walls])
    res = plan(graph, np.array([1200.0, 0.0]), np.array([2400.0, 0.0]), "dijkstra")
    assert res.ok
    return walls, res.waypoints_m


def test_oblique_off_centre_gap_old_fly_over_enters_the_buffer_fillets_do_not() -> None:
    """Issue 11 item 2.  Lane 2's path turns right by 55 deg round wall_b's corner (W1), crosses the gap in
    89 m and turns left by 25 deg round wall_a's corner (W2).  The old fly-over reference (o) reaches W1, then
    turns at R = 159 m: its overshoot goes into wall_a's buffer (*: 10 m deep, at the raw corner).  The
    fillets (n) are sized for the 30 m corridor and the 89 m leg (R = 121 m, flown at 21.7 m/s)::

                                             +#######++         # wall, + its 4 m buffer
                                            +#######+
                                          ++#######+            wall_a
                                         +########+
                                        +#######++
                                       +#######+
                                  oo ++#######+
                         oooooooooo ooooo*o*o+
                     oooW1              +##++oooo
                 oooo                    ++      ooo
             ooooonnnnn                             ooo
         oooonnn       nnnnn                           oo
        on                  nnnn                         oo
                                nn                        ooo
                                  nn                        ooo
                                    nn                         o
                                      nn
                        ++              nn
                      ++##+               W2nn
                     +#####+                 nnnn
                    +#######++                  nnnnnn
                   +#######+                          nnnnnn   wall_b
                 ++#######+                                 nnnn
                +########+
               +#######++
              +#######+
        (x 1700..1920 m, 4 m per column; y 215..90 m, 5 m per row; the UAV flies the reference's first sample)
    """
    walls, w = _oblique_gap()
    keep = [buffer_polygon(o, BUFFER_M) for o in walls]
    old = np.vstack([r[:, :2] for r in _fly(_guidance(w, None), w, 600)])
    g = _guidance(w, 30.0)
    new_refs = _fly(g, w, 600)
    new = np.vstack([r[:, :2] for r in new_refs])
    assert _deepest_entry_m(old, keep) > 5.0  # the old reference goes 5+ m into wall_a's buffer
    assert g.feasible and _deepest_entry_m(new, keep) < -10.0  # the new one keeps 10+ m clear of every buffer
    assert np.all(g.turn_radii_m < SPEED_M_S**2 / TURN_ACCEL_M_S2)  # both fillets tighter than at cruise speed...
    assert min(float(np.linalg.norm(r[:, 2:], axis=1).min()) for r in new_refs) < SPEED_M_S - 2.0  # ...so it slows


def test_single_corner_fillet_has_the_closed_form_size() -> None:
    # A 90 deg corner: room R = 0.8 m / (1 - cos 45 deg) (below the cruise radius here), tangent length R tan 45 deg,
    # arc length R pi / 2; the fillet's speed sqrt(a R).
    corridor = 30.0
    w = np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0]])
    f = FilletPath(w, SPEED_M_S, SPEED_MIN_M_S, TURN_ACCEL_M_S2, corridor)
    r = CORRIDOR_USE * corridor / (1.0 - math.cos(math.pi / 4))
    assert f.radius_m == pytest.approx([r])
    assert f.vertex_speed_m_s == pytest.approx([math.sqrt(TURN_ACCEL_M_S2 * r)])
    kinds = [e[0] for e in f.elements]
    assert kinds == [0, 1, 0]
    assert f.elements[0][2] == pytest.approx(1000.0 - r)  # straight up to the tangent point
    assert f.elements[1][2] == pytest.approx(r * math.pi / 2)
    _, mid, tangent = f.point(1, f.elements[1][1] + 0.5 * r * math.pi / 2)  # type: ignore[operator]
    deviation = math.hypot(mid[0] - 1000.0, mid[1]) - r * (math.sqrt(2.0) - 1.0)  # |V - M| = R (sec 45 - 1)
    assert deviation == pytest.approx(0.0, abs=1e-9)
    assert tangent == pytest.approx([math.sqrt(0.5), math.sqrt(0.5)])
    assert f.feasible and f.leg(f.vertex_s_m[0] - 1e-6) == 0 and f.leg(f.vertex_s_m[0] + 1e-6) == 1


def test_degenerate_corners_collinear_reversal_short_legs_and_infeasible_flag() -> None:
    # collinear vertex: no arc, no speed limit
    f = FilletPath(np.array([[0.0, 0.0], [500.0, 0.0], [900.0, 0.0]]), SPEED_M_S, SPEED_MIN_M_S, TURN_ACCEL_M_S2, 6.0)
    assert f.speed_limits == [] and f.feasible and [e[0] for e in f.elements] == [0, 0]
    # two fillets sharing a 50 m leg: their tangent lengths add up to at most the leg
    w = np.array([[0.0, 0.0], [600.0, 0.0], [600.0 + 50 * math.cos(0.5), 50 * math.sin(0.5)], [1500.0, 0.0]])
    f = FilletPath(w, SPEED_M_S, SPEED_MIN_M_S, TURN_ACCEL_M_S2, 60.0)
    u = np.diff(w, axis=0) / np.linalg.norm(np.diff(w, axis=0), axis=1)[:, None]
    half = 0.5 * np.arccos(np.einsum("ij,ij->i", u[:-1], u[1:]))
    assert float(f.radius_m @ np.tan(half)) <= 50.0 + 1e-9
    # a 6 m corridor round a 90 deg corner admits R = 16 m < R(17.9 m/s) = 82 m: not feasible; speed never below v_min
    g = _guidance(np.array([[0.0, 0.0], [800.0, 0.0], [800.0, 800.0]]), 6.0)
    assert not g.feasible and g.min_turn_radius_m == pytest.approx(SPEED_MIN_M_S**2 / TURN_ACCEL_M_S2)
    assert g.room_radii_m[0] < g.min_turn_radius_m
    refs = _fly(g, np.array([[0.0, 0.0], [800.0, 0.0], [800.0, 800.0]]), 600)
    assert min(float(np.linalg.norm(r[:, 2:], axis=1).min()) for r in refs) >= SPEED_MIN_M_S - 1e-6
    # a near reversal: finite radius, a path that still comes back
    f = FilletPath(np.array([[0.0, 0.0], [800.0, 0.0], [0.0, 1.0]]), SPEED_M_S, SPEED_MIN_M_S, TURN_ACCEL_M_S2, 20.0)
    assert np.all(np.isfinite(f.radius_m)) and not f.feasible
    # legacy mode: no fillet, always "feasible" (it promises nothing)
    legacy = _guidance(np.array([[0.0, 0.0], [800.0, 0.0], [800.0, 800.0]]), None)
    assert legacy.feasible and legacy.turn_radii_m.size == 0


def test_fillet_3d_level_path_equals_2d_and_climbs_stay_in_the_corridor() -> None:
    rng = np.random.default_rng(11)
    for _ in range(10):
        w2 = np.cumsum(np.vstack([[0.0, 0.0], rng.normal(0, 300, (3, 2))]), axis=0)
        w3 = np.column_stack([w2, np.full(len(w2), 40.0)])
        g2, g3 = _guidance(w2, 20.0), _guidance(w3, 20.0)
        p2, v2 = w2[0], 20.0 * (w2[1] - w2[0]) / np.linalg.norm(w2[1] - w2[0])
        p3, v3 = np.append(p2, 40.0), np.append(v2, 0.0)
        for _ in range(50):
            a, b = g2.step(p2, v2), g3.step(p3, v3)
            assert np.allclose(a[:, :2], b[:, :2], atol=1e-6) and np.allclose(b[:, 2], 40.0) and g2.leg == g3.leg
            p2, v2, p3, v3 = a[1, :2], a[1, 2:], b[1, :3], b[1, 3:]
    # a climbing zig-zag: references within the corridor of the 3-D polyline, climb and descent limits kept
    w = np.array([[0.0, 0.0, 30.0], [600.0, 100.0, 60.0], [1000.0, -200.0, 50.0], [1800.0, 0.0, 40.0]])
    g = _guidance(w, 25.0, climb_max_m_s=3.0, descent_max_m_s=2.0)
    refs = _fly(g, w, 1000)
    pts = np.vstack([r[:, :3] for r in refs])
    vz = np.concatenate([r[:, 5] for r in refs])
    assert g.feasible and float(_distance_to_polyline_m(pts, w).max()) < 25.0
    assert vz.max() <= 3.0 + 1e-9 and vz.min() >= -2.0 - 1e-9


def test_fillet_planar_fast_path_equals_the_general_loop_exactly() -> None:
    # The 2-D scalar form is the general loop's arithmetic in the same order: bit-identical references and legs.
    rng = np.random.default_rng(17)
    for trial in range(60):
        w = np.cumsum(rng.normal(0, 250, (int(rng.integers(2, 7)), 2)), axis=0)
        corridor = float(rng.uniform(2, 50))
        fast, general = _guidance(w, corridor), _guidance(w, corridor)
        p, v = w[0] + rng.normal(0, 20, 2), rng.normal(0, 15, 2) if trial % 13 else np.zeros(2)
        for _ in range(40):
            a = fast.step(p, v)
            b = general._step_fillet([float(x) for x in p], [float(x) for x in v])
            assert fast.leg == general.leg and np.array_equal(a, b)
            p, v = a[1, :2], a[1, 2:]


@pytest.mark.parametrize("seed", range(2))
def test_references_stay_out_with_a_replan_every_second_as_the_mode_manager_does(seed: int) -> None:
    # The mode manager re-plans every 1 s from the UAV's position (its heading unknown to the planner) and
    # keeps the previous path when the plan fails (e.g. start_blocked inside the lane margin): no reference
    # sample enters a keep-out polygon, feasible re-plan or not.
    rng = np.random.default_rng(500 + seed)
    flown, worst = 0, -np.inf
    for _ in range(8):
        obstacles = _random_field(rng)
        keep = [buffer_polygon(o, BUFFER_M) for o in obstacles]
        margin = float(rng.choice([6.0, 18.0, 30.0]))
        graph = StaticGraph.build([buffer_polygon(o, BUFFER_M + margin) for o in obstacles])
        start, goal = np.array([0.0, rng.uniform(-200, 200)]), np.array([1900.0, rng.uniform(-200, 200)])
        res = plan(graph, start, goal, "dijkstra")
        if not res.ok:
            continue
        flown += 1
        w = res.waypoints_m
        g = _guidance(w, margin)
        p, v = w[0].copy(), SPEED_M_S * (w[1] - w[0]) / np.linalg.norm(w[1] - w[0])
        for k in range(1200):
            if k and k % 10 == 0:
                again = plan(graph, p, goal, "dijkstra")
                if again.ok:
                    g = _guidance(again.waypoints_m, margin)
            ref = g.step(p, v)
            worst = max(worst, _deepest_entry_m(ref[:, :2], keep))
            p, v = ref[0, :2].copy(), ref[0, 2:].copy()
            if p[0] > goal[0]:
                break
    assert flown >= 5
    assert worst < 0.0

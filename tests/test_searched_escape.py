"""The searched wall escape (onboard/control/escape.py) and the tight distinct holding circles it pairs with.

Issue 11: a fixed wing at cruise speed in a box or a closed corridor narrower than the safety filter's
``a_turn`` circles still has an escape, a swing, then a turn at the hard limit while braking to the floor,
then the floor circle.  These tests check the plan's geometry, that flying its own command keeps the UAV out
of the buffers (the property the filter relies on), the search's answer against the room's geometry, the
filter in closed loop against the same filter without it, and one seeded campaign scene end to end.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import pytest

from onboard.control.escape import (
    EscapePlan,
    plan_command,
    plan_track,
    remaining_swing_rad,
    search_plan,
    swing_ends_within,
)
from onboard.control.mpc import VehicleLimits
from onboard.control.safety import _PLAN_RESERVE_M, SafetyFilter, SafetySettings, _boxes_of
from onboard.danger.holding import HoldingSettings, assign_sites, fit_holding_site, fit_holding_sites, free_distance_m
from onboard.geometry.planar import ConvexPolygon, buffer_polygon
from onboard.mission.schema import parse_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics

LIM = VehicleLimits()  # 17.9-35.7 m/s, 4.9 m/s^2
A_HARD = 0.95 * LIM.accel_max_m_s2
V_MIN = LIM.speed_min_m_s
DT = 0.1


def _closed(hx: float, hy: float, t: float = 20.0) -> tuple[ConvexPolygon, ...]:
    """Four walls (buffered by 4 m) whose inner faces bound [-hx, hx] x [-hy, hy]."""
    walls = [[[-hx - t, -hy - t], [hx + t, -hy - t], [hx + t, -hy], [-hx - t, -hy]],
             [[-hx - t, hy], [hx + t, hy], [hx + t, hy + t], [-hx - t, hy + t]],
             [[-hx - t, -hy], [-hx, -hy], [-hx, hy], [-hx - t, hy]],
             [[hx, -hy], [hx + t, -hy], [hx + t, hy], [hx, hy]]]
    return tuple(buffer_polygon(ConvexPolygon(np.array(w)), 4.0) for w in walls)


def _gap(f: SafetyFilter, p: np.ndarray, v: np.ndarray, keep: list[np.ndarray], boxes: np.ndarray,
         plan: EscapePlan, bound: float = -math.inf) -> float:
    return f._plan_gap(p, v, plan, False, keep, boxes, 9.0) - 0.5  # exact (search_plan's bound not used)


def _bounded_gap(f: SafetyFilter, p: np.ndarray, v: np.ndarray, keep: list[np.ndarray], boxes: np.ndarray,
                 plan: EscapePlan, bound: float) -> float:
    """:func:`_gap` with search_plan's bound passed on (the filter's own use)."""
    return f._plan_gap(p, v, plan, False, keep, boxes, 9.0, stop_below=bound + 0.5) - 0.5


def _filter(searched: bool = True) -> SafetyFilter:
    return SafetyFilter(0, 2, DT, LIM, SafetySettings(searched_escape=searched))


# ---------------------------------------------------------------- the plan's geometry
def test_the_plan_ends_on_the_floor_circle_of_the_hard_turn() -> None:
    plan = EscapePlan(-1.0, math.radians(45.0), 0.0, A_HARD, V_MIN)  # no swing: heading east, swing end 0
    tr = plan_track(plan, [0.0, 0.0], [25.0, 0.0])
    assert tr is not None
    pts, kappa, (cx, cy, r) = tr
    assert r == pytest.approx(V_MIN**2 / A_HARD)
    assert math.hypot(pts[-1, 0] - cx, pts[-1, 1] - cy) == pytest.approx(r, abs=1e-6)
    assert cy < 0.0  # a right turn: the centre to the south
    assert kappa == pytest.approx(1.0 / r)


def test_a_plan_that_does_not_brake_circles_at_its_own_speed() -> None:
    plan = EscapePlan(1.0, 0.0, 0.0, A_HARD, V_MIN)
    tr = plan_track(plan, [0.0, 0.0], [25.0, 0.0])
    assert tr is not None
    assert tr[2][2] == pytest.approx(25.0**2 / A_HARD)
    assert tr[2][1] > 0.0  # left


def test_the_swing_turns_away_from_the_final_side_first() -> None:
    plan = EscapePlan(-1.0, math.radians(30.0), 0.6, A_HARD, V_MIN)  # circle right, swing left up to 0.6 rad
    assert remaining_swing_rad(plan, 0.0) == pytest.approx(0.6)
    lat, lon = plan_command(plan, [25.0, 0.0], DT)
    assert lat > 0.0 and lon < 0.0  # swinging left while braking
    assert not swing_ends_within(plan, [25.0, 0.0], DT, False)
    lat_done, _ = plan_command(plan, [25.0, 0.0], DT, swing_done=True)
    assert lat_done < 0.0


def test_flying_its_own_command_keeps_the_uav_out_of_every_buffer() -> None:
    """The property the filter's fallback relies on, on seeded random states in a 160 m corridor: from a state whose
    plan clears the buffers by the commit reserve, the plan's own command (the filter's swing latch included), flown by
    the double integrator, never enters a buffer, and the plan's value never falls by the reserve."""
    f = _filter()
    walls = [np.array([[-3000.0, 80.0], [3000.0, 80.0], [3000.0, 100.0], [-3000.0, 100.0]]),
             np.array([[-3000.0, -100.0], [3000.0, -100.0], [3000.0, -80.0], [-3000.0, -80.0]])]
    boxes = _boxes_of(walls)
    rng = np.random.default_rng(7)
    flown = 0
    for _ in range(400):
        p = np.array([0.0, rng.uniform(-70.0, 70.0)])
        h = rng.uniform(-1.2, 1.2)
        v = rng.uniform(18.0, 30.0) * np.array([math.cos(h), math.sin(h)])
        plan = EscapePlan(float(rng.choice([-1.0, 1.0])), float(rng.choice(np.radians([0, 15, 30, 45, 60, 75, 90]))),
                          h + float(rng.choice([-1.0, 1.0])) * rng.uniform(0.0, 1.2), A_HARD, V_MIN)
        latch = remaining_swing_rad(plan, h) <= 1e-6
        g0 = f._plan_gap(p, v, plan, latch, walls, boxes, 100.0)
        if g0 < _PLAN_RESERVE_M:
            continue
        flown += 1
        for _ in range(300):
            now_latch = latch or remaining_swing_rad(plan, math.atan2(v[1], v[0])) <= 1e-6
            latch = swing_ends_within(plan, v, DT, now_latch)
            lat, lon = plan_command(plan, v, DT, now_latch)
            unit = v / np.linalg.norm(v)
            u = lat * np.array([-unit[1], unit[0]]) + lon * unit
            p, v = p + v * DT + 0.5 * DT * DT * u, v + u * DT
            assert 80.0 - abs(p[1]) >= 0.0, "entered a buffer on its own escape"
            assert f._plan_gap(p, v, plan, latch, walls, boxes, 100.0) > g0 - _PLAN_RESERVE_M
            assert np.linalg.norm(v) >= V_MIN - 1e-6
    assert flown >= 10


def test_no_escape_along_a_closed_corridor_narrower_than_the_floor_circle() -> None:
    """Heading along a corridor whose free width is below the floor circle's diameter (2 x 68.8 m) there is nothing to
    find; 10 m wider than the diameter a plan exists, and its track and circle stay inside."""
    f = _filter()
    r_floor = V_MIN**2 / A_HARD
    for half, found in ((0.5 * 2 * r_floor - 10.0 + 4.0, False), (0.5 * 2 * r_floor + 10.0 + 4.0, True)):
        keep = [q.vertices_m for q in _closed(900.0, half)]
        boxes = _boxes_of(keep)
        p, v = np.array([0.0, half - 4.0 - 5.0]), np.array([25.0, 0.0])  # near the north wall, heading along it
        res = search_plan(v, A_HARD, V_MIN, 0.5, partial(_gap, f, p, v, keep, boxes))
        assert (res is not None) == found, half
        if res is not None:
            tr = plan_track(res[0], p, v)
            assert tr is not None
            assert np.all(np.abs(tr[0][:, 1]) <= half - 4.0)
            assert abs(tr[2][1]) + tr[2][2] <= half - 4.0


def test_the_bounded_search_finds_what_the_exact_search_finds() -> None:
    """search_plan passes each plan a bound below which its value cannot matter, and the filter's clearance stops
    there; over seeded states in rooms of several sizes the plan and the value found are those of the search that
    computes every plan's exact clearance."""
    f = _filter()
    rng = np.random.default_rng(7)
    compared = found = 0
    for hx, hy in ((450.0, 80.0), (180.0, 180.0), (300.0, 120.0)):
        keep = [q.vertices_m for q in _closed(hx, hy)]
        boxes = _boxes_of(keep)
        for _ in range(12):
            p = np.array([rng.uniform(-hx + 10.0, hx - 10.0), rng.uniform(-hy + 10.0, hy - 10.0)])
            h = rng.uniform(-math.pi, math.pi)
            v = rng.uniform(V_MIN, LIM.speed_max_m_s) * np.array([math.cos(h), math.sin(h)])
            for need, good in ((0.5, 2.5), (-30.0, 0.5)):
                exact = search_plan(v, A_HARD, V_MIN, need, partial(_gap, f, p, v, keep, boxes), good_m=good)
                bounded = search_plan(v, A_HARD, V_MIN, need, partial(_bounded_gap, f, p, v, keep, boxes), good_m=good)
                assert bounded == exact
                compared += 1
                found += exact is not None
    assert compared == 72 and 0 < found < compared  # both outcomes occur


@pytest.mark.parametrize(("heading_deg", "y0"), [(20.0, 0.0), (-30.0, 30.0), (160.0, 20.0)])
def test_a_closed_corridor_narrower_than_the_turn_circles_is_held(heading_deg: float, y0: float) -> None:
    """A 900 x 160 m room (the a_turn circle at the floor, r = 81.7 m, does not fit), nominal command zero: without the
    searched escape the UAV flies through the end wall; with it, it stays out of the buffer."""
    keep = _closed(450.0, 80.0)
    h = math.radians(heading_deg)

    def fly(searched: bool) -> float:
        f = _filter(searched)
        p, v = np.array([0.0, y0]), 25.0 * np.array([math.cos(h), math.sin(h)])
        worst = math.inf
        for _ in range(900):
            u = f.step(np.r_[p, v][None, :], np.zeros(2), keep_out=keep).accel_m_s2
            p, v = p + v * DT + 0.5 * DT * DT * u, v + u * DT
            worst = min(worst, 76.0 - abs(p[1]), 446.0 - abs(p[0]))
        return worst

    assert fly(False) < -100.0
    assert fly(True) >= 0.0


def test_the_486_profile_keeps_the_searched_escape_off() -> None:
    from onboard.core.autonomy import SAFETY_PROFILES

    assert SAFETY_PROFILES["486"]["searched_escape"] is False
    f = SafetyFilter(0, 2, DT, LIM, SafetySettings(**SAFETY_PROFILES["486"]))
    assert "searched" not in f._obs_opts


# ---------------------------------------------------------------- tight distinct holding circles
def test_a_closed_corridor_holds_one_tight_circle_per_uav_far_enough_apart() -> None:
    hs = HoldingSettings()
    keep = list(_closed(500.0, 82.0))  # free half-width 78 m: one circle of 68.8 m + 8 m across
    entry = np.array([[0.0, 10.0], [0.0, -10.0], [-30.0, 0.0]])
    assert fit_holding_site(keep, entry, V_MIN, 0.8 * LIM.accel_max_m_s2, 3, hs) is None  # the fleet's circle: no
    sites = fit_holding_sites(keep, entry, V_MIN, A_HARD, 3, hs)
    assert sites is not None and len(sites) == 3
    r = V_MIN**2 / A_HARD
    apart = 2 * r + hs.separation_min_m + 2 * hs.tracking_allowance_m
    for i, a in enumerate(sites):
        assert a.radii_m == (pytest.approx(r),)
        assert float(free_distance_m(a.centre_m[None, :], keep)[0]) >= r + hs.tracking_allowance_m - 1e-9
        for b in sites[i + 1:]:
            assert float(np.linalg.norm(a.centre_m - b.centre_m)) >= apart - 1e-9
    taken = assign_sites(entry, sites, [1, 2, 3])
    assert sorted(taken) == [0, 1, 2]
    assert fit_holding_sites(list(_closed(150.0, 82.0)), entry, V_MIN, A_HARD, 3, hs) is None  # room for one


def test_assign_sites_gives_the_highest_priority_its_nearest_site() -> None:
    hs = HoldingSettings()
    sites = fit_holding_sites(list(_closed(500.0, 82.0)), np.array([[0.0, 0.0]]), V_MIN, A_HARD, 2, hs)
    assert sites is not None
    far, near = (0, 1) if abs(sites[0].centre_m[0] - 400.0) > abs(sites[1].centre_m[0] - 400.0) else (1, 0)
    pos = np.array([[400.0, 0.0], [400.0, 5.0]])
    assert assign_sites(pos, sites, [2, 1]) == [far, near]  # UAV 2 (priority 1) picks first


# ---------------------------------------------------------------- one seeded campaign scene, the whole stack
_SCENE = """
name: campaign-enclosure-3395911864
duration_s: 90.0
vehicles:
- {id: 1, position_m: [-0.33, 12.73], velocity_m_s: [25.0, 0.0]}
- {id: 2, position_m: [-2.86, -10.28], velocity_m_s: [25.0, 0.0]}
formation: {shape: line_abreast, spacing_m: 20.0, course_deg: 90.0, speed_m_s: 25.0}
limits: {speed_min_m_s: 17.9, speed_max_m_s: 35.7, accel_max_m_s2: 4.9}
obstacles:
- {id: wall_1, polygon_m: [[-413.2, 114.75], [-321.38, 287.57], [-335.99, 295.33], [-427.81, 122.51]]}
- {id: wall_2, polygon_m: [[358.61, -295.33], [450.43, -122.51], [435.82, -114.75], [344.0, -287.57]]}
- {id: wall_3, polygon_m: [[435.82, -114.75], [-321.38, 287.57], [-329.14, 272.96], [428.06, -129.36]]}
- {id: wall_4, polygon_m: [[351.76, -272.96], [-405.44, 129.36], [-413.2, 114.75], [344.0, -287.57]]}
danger: {buffer_m: 4.0}
criteria: {separation_min_m: 8.0, obstacle_clearance_min_m: 4.0}
"""


@pytest.mark.parametrize("searched", [True, False])
def test_campaign_box_scene_is_held_without_entering_a_wall(searched: bool) -> None:
    """``enclosure-3395911864`` (campaign ``all --scenes 40 --seed 31``): two UAVs at 25 m/s in a 163 x 857 m box, no
    path. It entered wall_2 (0.00 m) before the searched escape and the tight distinct holding circles; with them
    both UAVs hold, out of every buffer and 8 m apart."""
    import yaml

    doc = yaml.safe_load(_SCENE)
    if not searched:
        doc["safety"] = {"searched_escape": False}
    sc = parse_scenario(doc, "<test>")
    m = compute_metrics(sc, simulate(sc, ideal_link=True))
    clear = min(o["min_distance_m"] for o in m["obstacles"])
    if searched:
        assert clear >= 4.0 and m["separation"]["min_m"] >= 8.0
    else:
        assert clear < 4.0


def test_the_plan_value_is_a_lower_bound_of_its_track_clearance() -> None:
    """Seeded states, some inside a buffer: the plan's value never exceeds the signed distance (polygon_gap) of any of
    its track points (a chord starting inside a buffer used to report the depth at its middle, not the start's)."""
    from onboard.control.safety import polygon_gap

    f = _filter()
    keep = [q.vertices_m for q in _closed(300.0, 90.0)]
    boxes = _boxes_of(keep)
    rng = np.random.default_rng(3)
    for _ in range(200):
        p = np.array([rng.uniform(-300.0, 300.0), rng.uniform(-95.0, 95.0)])
        h = rng.uniform(-math.pi, math.pi)
        v = rng.uniform(18.0, 30.0) * np.array([math.cos(h), math.sin(h)])
        plan = EscapePlan(float(rng.choice([-1.0, 1.0])), float(rng.uniform(0.0, 0.5 * math.pi)),
                          h + rng.uniform(-1.0, 1.0), A_HARD, V_MIN)
        g = f._plan_gap(p, v, plan, False, keep, boxes, 50.0)
        tr = plan_track(plan, p, v)
        assert tr is not None
        worst_point = min(polygon_gap(q, poly) for q in tr[0] for poly in keep)
        assert g <= worst_point + 1e-9

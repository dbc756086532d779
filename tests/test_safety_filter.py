"""The safety filter (onboard/control/safety.py): barrier oracles and seeded closed-loop families.

The closed loops here fly a double integrator (the filter's own model) under a deliberately
unsafe nominal controller (straight at the goal, through the others / into the wall): whatever
separation and clearance they keep is the filter's doing.  Fast-time flights of the whole stack
are in tests/test_safety_stack.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.control.mpc import VehicleLimits
from onboard.control.safety import (
    SafetyFilter,
    SafetySettings,
    _boxes_of,
    backup_positions,
    circle_gap,
    min_distance_along,
    polygon_gap,
    segment_gap,
    separation_barrier,
)
from onboard.geometry.planar import ConvexPolygon, buffer_polygon
from onboard.settings import SettingError

FIXED_WING = VehicleLimits()  # the paper's 17.9-35.7 m/s, 4.9 m/s^2
COPTER = VehicleLimits(speed_min_m_s=0.5, speed_max_m_s=8.0, accel_max_m_s2=2.5)
DT = 0.1


# ---------------------------------------------------------------- oracles of the pieces
def test_turn_backup_is_a_right_circle_at_constant_speed() -> None:
    v = np.array([[20.0, 0.0]])
    a = 4.0
    r = 20.0**2 / a
    quarter = math.pi / 2 * r / 20.0
    t = np.array([0.0, quarter, 2 * quarter])
    pos = backup_positions(np.zeros((1, 2)), v, t, a, None)[:, 0]
    # heading east, turning right: centre (0, -R); a quarter turn later at (R, -R), half a turn at (0, -2R)
    np.testing.assert_allclose(pos[1], [r, -r], atol=1e-9)
    np.testing.assert_allclose(pos[2], [0.0, -2 * r], atol=1e-9)


def test_brake_backup_stops_after_v_squared_over_2a() -> None:
    v = np.array([[3.0, 4.0]])
    pos = backup_positions(np.zeros((1, 2)), v, np.array([0.0, 10.0, 100.0]), 2.0, 2.0)[:, 0]
    np.testing.assert_allclose(pos[1], pos[2])
    assert np.linalg.norm(pos[2]) == pytest.approx(25.0 / 4.0)


def test_min_distance_along_is_the_exact_closest_approach_of_each_segment() -> None:
    # a straight pass 3 m abeam the origin, sampled only at its ends: the minimum is mid-segment
    rel = np.array([[[-50.0, 3.0]], [[50.0, 3.0]]])
    assert min_distance_along(rel)[0] == pytest.approx(3.0)


def test_pairs_with_one_velocity_keep_their_distance_through_the_backup() -> None:
    """Same speed and heading: both right turns are translates, the pair's barrier is its distance minus D."""
    v = np.array([25.0, 5.0])
    times = np.linspace(0.0, 8.0, 41)
    h = separation_barrier(np.zeros(2), v, np.array([[0.0, 20.0]]), v[None, :], 8.5, times, 3.92, None)
    assert h[0] == pytest.approx(20.0 - 8.5, abs=1e-9)


def test_head_on_pairs_turning_right_pass_at_the_closed_form_distance() -> None:
    """Two UAVs head on, both turning right at radius R: closest approach sqrt(d^2 + 4R^2) - 2R."""
    speed, a, d = 20.0, 4.0, 300.0
    r = speed**2 / a
    times = np.linspace(0.0, 2 * math.pi * r / speed, 4001)
    h = separation_barrier(np.zeros(2), np.array([speed, 0.0]), np.array([[d, 0.0]]), np.array([[-speed, 0.0]]),
                           0.0, times, a, None)
    assert h[0] == pytest.approx(math.sqrt(d * d + 4 * r * r) - 2 * r, rel=1e-4)


SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])


def test_polygon_gap_is_signed() -> None:
    assert polygon_gap(np.array([13.0, 14.0]), SQUARE) == pytest.approx(5.0)
    assert polygon_gap(np.array([2.0, 5.0]), SQUARE) == pytest.approx(-2.0)


def test_segment_gap_sees_a_chord_between_sampled_ends() -> None:
    """Both ends 5 m clear, the middle through the square: negative (the chord's middle is 5 m deep)."""
    assert segment_gap(np.array([-5.0, 5.0]), np.array([15.0, 5.0]), SQUARE) == pytest.approx(-5.0)
    # a pass 3 m above the square: the corner is the closest point
    assert segment_gap(np.array([-5.0, 13.0]), np.array([15.0, 13.0]), SQUARE) == pytest.approx(3.0)


def test_circle_gap() -> None:
    assert circle_gap(np.array([5.0, 30.0]), 15.0, SQUARE) == pytest.approx(5.0)
    assert circle_gap(np.array([5.0, 5.0]), 10.0, SQUARE) == pytest.approx(10.0 - math.sqrt(50.0))  # encloses it
    assert circle_gap(np.array([5.0, 5.0]), 3.0, SQUARE) < 0.0


def test_settings_are_validated_by_name() -> None:
    with pytest.raises(SettingError, match="decay"):
        SafetySettings(decay=0.0)
    with pytest.raises(SettingError, match="share_sum"):
        SafetySettings(share_sum=0.5)
    with pytest.raises(SettingError, match="separation_min_m"):
        SafetySettings(separation_min_m=-1.0)


def test_an_unthreatened_command_passes_bit_identical() -> None:
    f = SafetyFilter(0, 2, DT, FIXED_WING, SafetySettings())
    fleet = np.array([[0.0, 0.0, 25.0, 0.0], [0.0, 40.0, 25.0, 0.0]])
    u = np.array([0.3, -0.7])
    out = f.step(fleet, u)
    assert not out.changed and np.array_equal(out.accel_m_s2, u)
    assert f.interventions == 0


def test_disabled_filter_does_nothing() -> None:
    f = SafetyFilter(0, 2, DT, FIXED_WING, SafetySettings(enabled=False))
    fleet = np.array([[0.0, 0.0, 25.0, 0.0], [30.0, 0.0, -25.0, 0.0]])
    u = np.array([1.0, 0.0])
    assert np.array_equal(f.step(fleet, u).accel_m_s2, u)


# ---------------------------------------------------------------- closed-loop families
def _fly_swap(lim: VehicleLimits, sep_m: float, n: int, seed: int, steps: int, *,
              enabled: bool = True) -> tuple[float, float, int]:
    """``n`` UAVs on a circle fly through its centre to the opposite point, nominal command straight at the goal.

    Returns (minimum separation, minimum speed, slack steps).
    """
    rng = np.random.default_rng(seed)
    stt = SafetySettings(separation_min_m=sep_m, enabled=enabled)
    filters = [SafetyFilter(i, 2, DT, lim, stt) for i in range(n)]
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + rng.uniform(0.0, 0.4, n)
    radius = rng.uniform(150.0, 250.0)
    p = np.c_[np.cos(ang), np.sin(ang)] * radius
    goal = -p * rng.uniform(2.5, 3.5, (n, 1))  # beyond reach: no UAV arrives and circles its goal
    cruise = rng.uniform(lim.speed_min_m_s * 1.1, lim.speed_max_m_s * 0.8)
    v = (goal - p) / np.linalg.norm(goal - p, axis=1)[:, None] * cruise
    d_min, v_min = math.inf, math.inf
    for _ in range(steps):
        fleet = np.c_[p, v]
        acc = []
        for i in range(n):
            acc_max = 0.9 * lim.accel_max_m_s2
            e = goal[i] - p[i]
            dist = float(np.linalg.norm(e))
            want = e / max(dist, 1e-9) * max(lim.speed_min_m_s * 1.05, min(cruise, 0.3 * dist))
            speed = float(np.linalg.norm(v[i]))
            heading = v[i] / speed
            if float(heading @ want) < 0.85 * speed * float(np.linalg.norm(want)):
                # turn towards the goal at constant speed (a fixed wing's way; the floor holds)
                left = np.array([-heading[1], heading[0]])
                u = acc_max * left * math.copysign(1.0, float(left @ want))
            else:
                u = want - v[i]
                nu = float(np.linalg.norm(u))
                if nu > acc_max:
                    u *= acc_max / nu
            acc.append(filters[i].step(fleet, u).accel_m_s2)
        a = np.array(acc)
        p = p + v * DT + 0.5 * DT * DT * a
        v = v + a * DT
        dist = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(n) * 1e9
        d_min = min(d_min, float(dist.min()))
        v_min = min(v_min, float(np.linalg.norm(v, axis=1).min()))
    return d_min, v_min, sum(f.slack_steps for f in filters)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n", [2, 3, 5])
def test_fixed_wing_swaps_keep_the_separation(n: int, seed: int) -> None:
    d_min, v_min, slack = _fly_swap(FIXED_WING, 8.0, n, seed, 260)
    assert d_min >= 8.0, f"closest approach {d_min:.2f} m"
    assert v_min >= FIXED_WING.speed_min_m_s - 0.05  # it turned, never slowed below the floor


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("n", [2, 4, 5])
def test_copter_swaps_keep_the_separation(n: int, seed: int) -> None:
    # (with the MPC's 0.5 m/s speed floor binding the filter too, 4 of 32 such swaps met 1.93-1.98 m apart)
    d_min, _, _ = _fly_swap(COPTER, 2.0, n, seed, 900)
    assert d_min >= 2.0, f"closest approach {d_min:.2f} m"


def test_a_copter_brakes_below_its_mission_speed_floor_to_keep_the_separation() -> None:
    """A multicopter's ``speed_min_m_s`` is its MPC's band, not its airframe's: the filter's backup for it is braking
    to a stop, so the filter may brake below the floor (a fixed wing's floor stays a hard row)."""
    filters = [SafetyFilter(i, 2, DT, COPTER, SafetySettings(separation_min_m=2.0)) for i in range(2)]
    p = np.array([[0.0, 0.0], [6.0, 0.0]])
    v = np.array([[0.5, 0.0], [-0.5, 0.0]])  # head-on at the floor, both commanded to hold their speed
    d_min, speeds = math.inf, []
    for _ in range(100):
        fleet = np.c_[p, v]
        a = np.array([f.step(fleet, np.zeros(2)).accel_m_s2 for f in filters])
        p, v = p + v * DT + 0.5 * DT * DT * a, v + a * DT
        d_min = min(d_min, float(np.linalg.norm(p[0] - p[1])))
        speeds.append(float(np.linalg.norm(v[0])))
    assert d_min >= 2.0, f"closest approach {d_min:.2f} m"
    assert min(speeds) < 0.1  # it stopped


def test_unfiltered_swaps_collide() -> None:
    """The family is a real threat: without the filter the same flights pass within the separation."""
    closest = [_fly_swap(FIXED_WING, 8.0, 3, seed, 260, enabled=False)[0] for seed in range(4)]
    assert min(closest) < 8.0


def _fly_at_wall(lim: VehicleLimits, heading_rad: float, speed_m_s: float, steps: int) -> float:
    """Nominal command: hold the course straight at a long wall 300 m ahead.  Returns the least clearance."""
    wall = ConvexPolygon(np.array([[-2000.0, 300.0], [2000.0, 300.0], [2000.0, 320.0], [-2000.0, 320.0]]))
    keep = buffer_polygon(wall, 4.0)
    f = SafetyFilter(0, 2, DT, lim, SafetySettings())
    p = np.zeros(2)
    v = speed_m_s * np.array([math.sin(heading_rad), math.cos(heading_rad)])
    worst = math.inf
    for _ in range(steps):
        u = f.step(np.r_[p, v][None, :], np.zeros(2), keep_out=(keep,)).accel_m_s2
        p = p + v * DT + 0.5 * DT * DT * u
        v = v + u * DT
        worst = min(worst, _dist_out(keep, p))
    return worst


def _dist_out(poly: ConvexPolygon, p: np.ndarray) -> float:
    from onboard.geometry.planar import distance_point_polygon

    inside = bool(np.all(poly.normals @ p - poly.offsets_m <= 0.0))
    d = float(distance_point_polygon(p, poly))
    return -d if inside else d


@settings(max_examples=10, deadline=None)
@given(heading_deg=st.floats(-80.0, 80.0), frac=st.floats(0.0, 1.0))
def test_fixed_wing_turns_away_from_a_wall_before_its_buffer(heading_deg: float, frac: float) -> None:
    speed = FIXED_WING.speed_min_m_s + frac * (FIXED_WING.speed_max_m_s - FIXED_WING.speed_min_m_s)
    assert _fly_at_wall(FIXED_WING, math.radians(heading_deg), speed, 400) >= 0.0


@settings(max_examples=6, deadline=None)
@given(heading_deg=st.floats(-80.0, 80.0), frac=st.floats(0.0, 1.0))
def test_copter_stops_or_turns_before_the_buffer(heading_deg: float, frac: float) -> None:
    speed = COPTER.speed_min_m_s + frac * (COPTER.speed_max_m_s - COPTER.speed_min_m_s)
    assert _fly_at_wall(COPTER, math.radians(heading_deg), speed, 1500) >= 0.0


def _box_keep_out(half_m: float, thick_m: float = 20.0) -> tuple[ConvexPolygon, ...]:
    h, t = half_m, thick_m
    walls = [[[-h - t, -h - t], [h + t, -h - t], [h + t, -h], [-h - t, -h]],
             [[-h - t, h], [h + t, h], [h + t, h + t], [-h - t, h + t]],
             [[-h - t, -h], [-h, -h], [-h, h], [-h - t, h]],
             [[h, -h], [h + t, -h], [h + t, h], [h, h]]]
    return tuple(buffer_polygon(ConvexPolygon(np.array(w)), 4.0) for w in walls)


def _fly_in_box(half_m: float, spiral: bool, speed_m_s: float = 30.0, steps: int = 900,
                searched: bool = True) -> tuple[float, float]:
    """A fixed wing at ``speed_m_s`` in the centre of a square room, nominal command zero (straight at the east wall).

    Returns (the least distance to the buffered inner faces, m; the least speed, m/s).
    """
    keep = _box_keep_out(half_m)
    f = SafetyFilter(0, 2, DT, FIXED_WING, SafetySettings(spiral_escapes=spiral, searched_escape=searched))
    p, v = np.zeros(2), np.array([speed_m_s, 0.0])
    worst, slowest = math.inf, math.inf
    for _ in range(steps):
        u = f.step(np.r_[p, v][None, :], np.zeros(2), keep_out=keep).accel_m_s2
        p = p + v * DT + 0.5 * DT * DT * u
        v = v + u * DT
        worst = min(worst, half_m - 4.0 - abs(p[0]), half_m - 4.0 - abs(p[1]))
        slowest = min(slowest, float(np.linalg.norm(v)))
    return worst, slowest


@pytest.mark.parametrize("half_m", [180.0, 200.0, 250.0])
def test_a_room_narrower_than_the_cruise_turn_circle_is_escaped_by_slowing_while_turning(half_m: float) -> None:
    """30 m/s: a 460 m circle, wider than the room; at v_min (17.9 m/s) 164 m: the spiral escape gets there."""
    worst, slowest = _fly_in_box(half_m, spiral=True)
    assert worst >= 0.0, f"{-worst:.2f} m inside the buffer"
    assert slowest >= FIXED_WING.speed_min_m_s - 0.05


def test_without_the_spiral_escape_the_same_room_is_flown_through() -> None:
    worst, _ = _fly_in_box(180.0, spiral=False, searched=False)
    assert worst < -100.0


def test_the_searched_escape_alone_keeps_the_same_room() -> None:
    """Without the spirals the searched escape (swing, brake-turn at the hard limit, floor circle) is found."""
    worst, slowest = _fly_in_box(180.0, spiral=False, searched=True)
    assert worst >= 0.0, f"{-worst:.2f} m inside the buffer"
    assert slowest >= FIXED_WING.speed_min_m_s - 0.05


@pytest.mark.parametrize("lim", [FIXED_WING, COPTER], ids=["fixed_wing", "copter"])
def test_a_certified_escape_is_one_the_exact_search_finds_clear(lim: VehicleLimits) -> None:
    """The escape certificate (a backup shown clear, reused while its shape moved less than its clearance) never
    claims a backup that the exact evaluation from the new state finds inside a buffer; seeded random rooms and
    drifting states, the moves well past the clearance so that both outcomes occur."""
    rng = np.random.default_rng(11)
    reused = rejected = 0
    for _ in range(300):
        f = SafetyFilter(0, 2, DT, lim, SafetySettings())
        polys = []
        for _ in range(int(rng.integers(1, 4))):
            c = rng.uniform(-400.0, 400.0, 2)
            half = rng.uniform(5.0, 80.0, 2)
            polys.append(np.array([c - half, [c[0] + half[0], c[1] - half[1]], c + half, [c[0] - half[0], c[1] + half[1]]]))
        p = rng.uniform(-50.0, 50.0, 2)
        heading = rng.uniform(0.0, 2.0 * math.pi)
        v = rng.uniform(lim.speed_min_m_s, lim.speed_max_m_s) * np.array([math.cos(heading), math.sin(heading)])
        if not f._escape_exists(p, v, polys):
            continue
        for _ in range(8):
            p = p + v * DT * rng.uniform(0.5, 4.0)
            v = v + rng.normal(0.0, 0.3, 2)
            if f._escape_still_clear(p, v, polys):
                reused += 1
                k = f._escape_cert[0] if f._escape_cert else -1
                exact = SafetyFilter(0, 2, DT, lim, SafetySettings())._obstacle_options(p, v, polys)
                assert exact[k] >= 0.0, (p, v, k, exact)
            else:
                rejected += 1
    assert reused > 50 and rejected > 50, (reused, rejected)


def _fly_corridor(end_wall: bool, settings: SafetySettings, steps: int = 600) -> tuple[float, float]:
    """A fixed wing at 20 m/s (turn circle 204 m across) on the axis of a corridor 60 m wide (52 m between the
    buffers) from x = 300 to 600 m, nominal command zero (straight on); ``end_wall``: closed at x = 600 (a dead end).

    Returns (the least distance to the buffered walls, m: < 0 inside a buffer; the largest x reached inside the
    corridor's width, m)."""
    walls = [[[300.0, 30.0], [600.0, 30.0], [600.0, 50.0], [300.0, 50.0]],
             [[300.0, -50.0], [600.0, -50.0], [600.0, -30.0], [300.0, -30.0]]]
    if end_wall:
        walls.append([[600.0, -50.0], [620.0, -50.0], [620.0, 50.0], [600.0, 50.0]])
    keep = tuple(buffer_polygon(ConvexPolygon(np.array(w)), 4.0) for w in walls)
    f = SafetyFilter(0, 2, DT, FIXED_WING, settings)
    p, v = np.zeros(2), np.array([20.0, 0.0])
    worst, far = math.inf, -math.inf
    for _ in range(steps):
        u = f.step(np.r_[p, v][None, :], np.zeros(2), keep_out=keep).accel_m_s2
        p = p + v * DT + 0.5 * DT * DT * u
        v = v + u * DT
        worst = min(worst, min(_dist_out(k, p) for k in keep))
        if abs(float(p[1])) < 30.0:
            far = max(far, float(p[0]))
    return worst, far


def test_a_dead_end_narrower_than_the_turn_circle_is_not_entered() -> None:
    """Every obstacle backup is a whole escape (a circle flown forever, or a leg to a committed point and then a
    circle): no circle fits in the dead end, so the UAV turns away before its mouth (x = 300 m) and never
    enters a buffer (it goes round the outside).  (Whole escapes only: the default also offers the hold-course
    ray, a heuristic, on which a UAV flies into such a dead end.)"""
    worst, far = _fly_corridor(True, SafetySettings(ray_escape=False))
    assert worst >= 0.0
    assert far < 300.0


def test_an_open_corridor_narrower_than_the_turn_circle_is_flown_through() -> None:
    """The same corridor open at its far end: the "ahead" backup (the leg through it, then a circle beyond) keeps
    an escape all the way, so the nominal command flies through untouched by a buffer."""
    for escapes in (SafetySettings(ray_escape=False), SafetySettings()):
        worst, far = _fly_corridor(False, escapes)
        assert worst >= 0.0
        assert far > 700.0


def test_the_ahead_backup_is_invariant_along_its_own_arc() -> None:
    """A committed "ahead" backup flown as planned (the arc through the turn point at constant speed) stays
    clear: from every later state on the arc its clearance is at least the first one's, less the chords'
    sagitta bound (8 chords of a 5 degree arc: millimetres)."""
    walls = [[[300.0, 30.0], [600.0, 30.0], [600.0, 50.0], [300.0, 50.0]],
             [[300.0, -50.0], [600.0, -50.0], [600.0, -30.0], [300.0, -30.0]]]
    fps = [buffer_polygon(ConvexPolygon(np.array(w)), 4.0).vertices_m for w in walls]
    f = SafetyFilter(0, 2, DT, FIXED_WING, SafetySettings(ray_escape=False))
    p = np.array([250.0, 3.0])
    v = 20.0 * np.array([math.cos(math.radians(-1.5)), math.sin(math.radians(-1.5))])
    lane = np.array([[250.0, 0.0], [1200.0, 0.0]])  # the turn point is taken on the lane: an arc, not a leg
    assert f._commit_ahead(p, v, fps, _boxes_of(fps), lane)
    k = f._obs_opts.index("ahead")
    g0 = float(f._obstacle_options(p, v, fps, k)[k])
    assert g0 >= 0.0
    x_t, y_t, _ = f._commit
    c = np.array([x_t, y_t]) - p
    th = math.atan2(v[0] * c[1] - v[1] * c[0], v @ c)
    ra = float(np.linalg.norm(c)) / (2.0 * abs(math.sin(th)))
    centre = p + math.copysign(ra, th) * np.array([-v[1], v[0]]) / 20.0
    for frac in np.linspace(0.1, 0.9, 9):
        a = 2.0 * th * frac  # the state after turning by a along the arc
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        q, w = centre + rot @ (p - centre), rot @ v
        g = float(f._obstacle_options(q, w, fps, k)[k])
        assert g >= g0 - 0.01, (frac, g, g0)


@pytest.mark.parametrize("heading_deg", [-3.0, 0.0, 2.0])
def test_flying_the_backup_command_keeps_its_escape(heading_deg: float) -> None:
    """The fallback when the linearised QP loses the last obstacle escape is that escape's own command (the
    backup-CBF's backup policy).  Flown step by step from the mouth of an open corridor, it keeps the escape
    clear (the arc through the committed point, then its circle) and never enters a buffer."""
    walls = [[[300.0, 30.0], [600.0, 30.0], [600.0, 50.0], [300.0, 50.0]],
             [[300.0, -50.0], [600.0, -50.0], [600.0, -30.0], [300.0, -30.0]]]
    keep = [buffer_polygon(ConvexPolygon(np.array(w)), 4.0) for w in walls]
    fps = [k.vertices_m for k in keep]
    f = SafetyFilter(0, 2, DT, FIXED_WING, SafetySettings())
    p = np.array([290.0, 2.0])
    v = 20.0 * np.array([math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))])
    lane = np.array([[0.0, 0.0], [1500.0, 0.0]])
    assert f._commit_ahead(p, v, fps, _boxes_of(fps), lane)
    for _ in range(600):
        opts = f._obstacle_options(p, v, fps)
        u = f._backup_command(p, v, int(np.argmax(opts)))
        assert float(np.linalg.norm(u)) <= FIXED_WING.accel_max_m_s2 + 1e-9
        p = p + v * DT + 0.5 * DT * DT * u
        v = v + u * DT
        assert min(_dist_out(k, p) for k in keep) >= 0.0
        assert float(np.max(f._obstacle_options(p, v, fps))) >= -0.05


def test_rows_that_cannot_both_hold_share_the_violation() -> None:
    """The least-violation QP: east by 3 and west by 1.5 (as g u >= b rows) cannot both hold; the quadratic
    penalty on equal weights splits the shortfall evenly (u = 0.75 east, each row 2.25 short), where a linear
    one is indifferent between every split."""
    f = SafetyFilter(0, 2, DT, COPTER, SafetySettings())
    g = np.array([[1.0, 0.0], [-1.0, 0.0]])
    b = np.array([3.0, 1.5])
    w = np.full(2, 1.0e4)
    u, slack = f._solve(np.zeros(2), np.zeros(2), g, b, w)
    assert slack
    short = b - g @ u
    assert short[0] == pytest.approx(short[1], abs=1e-3) and short[0] == pytest.approx(2.25, abs=1e-3)
    assert u[1] == pytest.approx(0.0, abs=1e-6)
    # unequal weights: the heavier row gets the smaller shortfall, in inverse proportion
    u, _ = f._solve(np.zeros(2), np.zeros(2), g, b, np.array([3.0e4, 1.0e4]))
    short = b - g @ u
    assert short[1] / short[0] == pytest.approx(3.0, rel=1e-3)

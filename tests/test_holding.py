"""No-path behaviour (issue 11 item 3): fitted holding circles, retrace, stickiness, deconfliction.

Geometry oracles on hand-built enclosures, the mode manager driven by hand, and
fast-time flights (ideal link) scored with ``compute_metrics``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import onboard.core.autonomy as autonomy
from onboard.danger.avoidance import DangerSettings, GuidanceReference
from onboard.danger.holding import (
    HoldingReference,
    HoldingSettings,
    fit_holding_site,
    fit_holding_site_3d,
    free_distance_m,
    holding_radius_m,
    ring_ranks,
    spacing_speeds,
)
from onboard.danger.modes import ModeManager, build_map
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, distance_point_polygon, point_in_interior
from onboard.mission.schema import parse_scenario
from onboard.settings import SettingError
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics

V_MIN, A_TURN = 17.9, 0.8 * 4.9
R_MIN = V_MIN**2 / A_TURN  # 81.7 m
BUFFER = 4.0


def _walls(x0: float, y0: float, x1: float, y1: float, t: float = 20.0) -> list[ConvexPolygon]:
    """Four walls of thickness ``t`` whose inner faces bound ``[x0, x1] x [y0, y1]``."""
    return [ConvexPolygon.from_rectangle([x1, y0 - t], [x1 + t, y1 + t]),
            ConvexPolygon.from_rectangle([x0 - t, y0 - t], [x0, y1 + t]),
            ConvexPolygon.from_rectangle([x0 - t, y1], [x1 + t, y1 + t]),
            ConvexPolygon.from_rectangle([x0 - t, y0 - t], [x1 + t, y0])]


def _buffered(polys: list[ConvexPolygon]) -> list[ConvexPolygon]:
    return [buffer_polygon(p, BUFFER) for p in polys]


# ------------------------------------------------------------------ geometry
def test_free_distance_against_the_scalar_oracle() -> None:
    rng = np.random.default_rng(3)
    polys = _buffered([ConvexPolygon.from_rectangle(c, c + rng.uniform(5, 80, 2)) for c in rng.uniform(-200, 200, (6, 2))])
    pts = rng.uniform(-300, 300, (300, 2))
    want = [min(distance_point_polygon(q, p) for p in polys) for q in pts]
    np.testing.assert_allclose(free_distance_m(pts, polys), want, atol=1e-9)


def test_square_room_gives_its_inscribed_circle() -> None:
    # inner faces at +-300 m, buffer 4 m: the largest free disc is centred at the origin, radius 296 m
    keep = _buffered(_walls(-300, -300, 300, 300))
    site = fit_holding_site(keep, np.array([[-173.0, 41.0]]), V_MIN, A_TURN, 1, HoldingSettings())
    assert site is not None
    np.testing.assert_allclose(site.centre_m, [0.0, 0.0], atol=0.5)
    assert site.free_radius_m == pytest.approx(296.0, abs=0.5)
    assert site.radii_m == (pytest.approx(R_MIN),) and not site.shared


@settings(max_examples=25, deadline=None)
@given(st.floats(150.0, 500.0), st.floats(150.0, 500.0), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8))
def test_rectangular_room_circle_is_the_largest_and_clears_the_buffer(a: float, b: float, fx: float, fy: float) -> None:
    keep = _buffered(_walls(-a, -b, a, b))
    site = fit_holding_site(keep, np.array([[fx * a, fy * b]]), V_MIN, A_TURN, 1, HoldingSettings())
    assert site is not None  # min(a, b) - 4 >= 146 > r_min + allowance
    free = float(free_distance_m(site.centre_m[None], keep)[0])
    assert free == pytest.approx(site.free_radius_m, abs=1e-6)
    assert site.free_radius_m == pytest.approx(min(a, b) - BUFFER, abs=0.5)  # the inscribed radius
    assert site.radii_m[0] + HoldingSettings().tracking_allowance_m <= free  # the swept annulus clears


def test_rings_when_they_fit_else_one_shared_circle_else_none() -> None:
    hs = HoldingSettings()
    big = fit_holding_site(_buffered(_walls(-400, -400, 400, 400)), np.zeros((1, 2)), V_MIN, A_TURN, 4, hs)
    assert big is not None and not big.shared
    np.testing.assert_allclose(np.diff(big.radii_m), hs.ring_step_m)
    assert hs.ring_step_m >= hs.separation_min_m + 2 * hs.tracking_allowance_m
    # inner half-width 115 m: one circle at 1.1 v_min (99 m + 8 m) fits, four rings do not
    mid = fit_holding_site(_buffered(_walls(-115, -115, 115, 115)), np.zeros((1, 2)), V_MIN, A_TURN, 4, hs)
    assert mid is not None and mid.shared and len(set(mid.radii_m)) == 1
    assert mid.radii_m[0] == pytest.approx(holding_radius_m(1.1 * V_MIN, A_TURN))
    assert fit_holding_site(_buffered(_walls(-95, -95, 95, 95)), np.zeros((1, 2)), V_MIN, A_TURN, 4, hs) is None


def test_corridor_narrower_than_the_turn_diameter_has_no_circle() -> None:
    # a closed corridor 120 m wide (inner), 3 km long: the 2 (r_min + allowance) = 179 m circle never fits
    keep = _buffered(_walls(0, -60, 3000, 60))
    assert fit_holding_site(keep, np.array([[200.0, 0.0]]), V_MIN, A_TURN, 1, HoldingSettings()) is None


def test_unreachable_room_is_not_chosen() -> None:
    # a small room (no circle fits) beside a big sealed room: the big one is not reachable
    small = _walls(0, 0, 150, 150)
    big = _walls(300, -500, 1300, 500)
    keep = _buffered(small + big)
    assert fit_holding_site(keep, np.array([[75.0, 75.0]]), V_MIN, A_TURN, 1, HoldingSettings()) is None
    site = fit_holding_site(keep, np.array([[800.0, 0.0]]), V_MIN, A_TURN, 1, HoldingSettings())
    assert site is not None and point_in_interior(site.centre_m, ConvexPolygon.from_rectangle([300, -500], [1300, 500]))
    # a UAV shut in the small room cannot reach its group's site in the big one
    hs = HoldingSettings()
    assert fit_holding_site(keep, np.array([[800.0, 0.0]]), V_MIN, A_TURN, 1, hs, reach_from_m=np.array([75.0, 75.0])) is None
    same = fit_holding_site(keep, np.array([[800.0, 0.0]]), V_MIN, A_TURN, 1, hs, reach_from_m=np.array([400.0, 300.0]))
    assert same is not None and np.allclose(same.centre_m, site.centre_m)


def test_3d_level_change_clears_a_low_block() -> None:
    # walls to z = 200 around an 800 m room, a block (buffered top 39 m) filling the room below: at 40 m
    # the block is within the vertical allowance, so the circle is flown higher, inside the band
    lo = np.array([[400, -420, 0], [-420, -420, 0], [-420, 400, 0], [-420, -420, 0], [-396, -396, 0]], dtype=float)
    hi = np.array([[420, 420, 200], [-400, 420, 200], [420, 420, 200], [420, -400, 200], [396, 396, 39]], dtype=float)
    hs = HoldingSettings()
    site = fit_holding_site_3d(lo, hi, np.array([[0.0, 0.0]]), 40.0, (5.0, 150.0), V_MIN, A_TURN, 1, hs)
    assert site is not None and site.altitude_m is not None
    assert 39.0 + hs.vertical_allowance_m <= site.altitude_m <= 150.0 - hs.vertical_allowance_m
    # a ceiling at 45 m leaves no level: no circle
    assert fit_holding_site_3d(lo, hi, np.array([[0.0, 0.0]]), 40.0, (5.0, 45.0), V_MIN, A_TURN, 1, hs) is None


def test_settings_are_validated() -> None:
    with pytest.raises(SettingError, match="ring_spacing_m"):
        HoldingSettings(ring_spacing_m=10.0)
    with pytest.raises(SettingError, match="turn"):
        HoldingSettings(turn=0)
    with pytest.raises(SettingError, match="grid_step_m"):
        HoldingSettings(grid_step_m=0.0)


# ------------------------------------------------------------------ references and spacing
def test_holding_reference_converges_onto_its_circle() -> None:
    """A point-mass UAV flying the references' first velocity ends on the circle at the holding speed."""
    hs = HoldingSettings()
    ref = HoldingReference(np.zeros(2), R_MIN, V_MIN, 0.1, 20, A_TURN, 1, hs)
    p, v = np.array([-250.0, 30.0]), np.array([V_MIN, 0.0])
    for _ in range(3000):
        r = ref.step(p, v)
        assert np.all(np.abs(np.linalg.norm(np.diff(r[:, 2:], axis=0), axis=1)) <= A_TURN * 0.1 * 1.01 + 1e-6)
        v = r[0, 2:]
        p = p + v * 0.1
    radius = np.linalg.norm(p)
    assert abs(radius - R_MIN) < 2.0
    assert float(p[0] * v[1] - p[1] * v[0]) > 0.0  # counter-clockwise (turn +1)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 2 * math.pi), min_size=2, max_size=6, unique=True))
def test_shared_circle_spacing_keeps_the_order_and_spreads_evenly(phases: list[float]) -> None:
    """On one circle the speeds never let a UAV overtake another and drive the gaps to 2 pi / n."""
    ph = np.array(sorted(phases))
    if np.min(np.diff(np.concatenate([ph, [ph[0] + 2 * math.pi]]))) < 0.02:
        return  # near-coincident UAVs: not a state the holding entry produces
    n, r, dt = len(ph), 100.0, 0.1
    start_order = np.argsort(ph)
    steps = 20000
    speeds, phases = np.empty((steps, n)), np.empty((steps, n))  # every step, checked after the flight
    centre = np.zeros(2)
    for k in range(steps):
        pos = r * np.stack([np.cos(ph), np.sin(ph)], axis=1)
        v = spacing_speeds(pos, centre, 1, V_MIN, 1.1 * V_MIN, 2.0)
        speeds[k] = v
        ph = ph + v / r * dt
        phases[k] = ph
    assert np.all(speeds >= V_MIN - 1e-9) and np.all(speeds <= 1.1 * V_MIN + 1e-9)
    rel = (phases - phases[:, start_order[:1]]) % (2 * math.pi)
    assert np.all(np.diff(rel[:, start_order], axis=1) > 0.0)  # cyclic order unchanged at every step
    gaps = np.diff(np.sort((ph - ph[0]) % (2 * math.pi)))
    np.testing.assert_allclose(gaps, 2 * math.pi / n, atol=0.05)


def test_ring_ranks_put_the_nearest_entry_inside() -> None:
    assert ring_ranks(np.array([[300.0, 0.0], [100.0, 0.0], [200.0, 0.0]]), np.zeros(2), [1, 2, 3]) == [2, 0, 1]
    assert ring_ranks(np.array([[100.0, 0.0], [0.0, 100.0]]), np.zeros(2), [2, 1]) == [1, 0]  # tie: priority


# ------------------------------------------------------------------ the mode manager, driven by hand
def _manager(n: int, course: tuple[float, float] = (1.0, 0.0)) -> ModeManager:
    dirs = np.tile(np.array(course), (n, 1))
    return ModeManager(n, dirs, np.full(n, 25.0), 0.1, 20, A_TURN, DangerSettings(), "dijkstra",
                       groups=list(range(n)) if n == 1 else [0] * n, speed_min_m_s=V_MIN)


def test_corridor_dead_end_retraces_the_own_track() -> None:
    """A closed corridor narrower than the turn diameter: the UAV retraces the way it came."""
    world = build_map(_walls(-1000, -60, 1500, 60), DangerSettings(), BUFFER, 1)
    m = _manager(1)
    track = [np.array([-900.0 + 2.5 * k, 0.0]) for k in range(900)]  # east at 25 m/s, 0.1 s steps
    for k, p in enumerate(track):
        m.step(p[None], 0.1 * k, world, np.array([[25.0, 0.0]]))
        if m.holding()[0] is not None:
            break
    assert m.holding() == ["retrace"] and [e[2] for e in m.holding_log] == ["retrace"]
    path = m.paths()[0]
    assert isinstance(path, GuidanceReference)
    w = path.waypoints_m
    assert np.all(np.diff(w[:, 0]) < 0.0) and np.allclose(w[:, 1], 0.0)  # straight back along the track
    assert w[-1, 0] < w[0, 0] - 500.0
    assert path.speed_m_s == V_MIN


def test_holding_is_sticky_until_the_map_opens() -> None:
    walls = _walls(-500, -500, 500, 500)
    world = build_map(walls, DangerSettings(), BUFFER, 2)
    m = _manager(2)
    p = np.array([[200.0, 200.0], [200.0, -200.0]])
    v = np.array([[25.0, 0.0], [25.0, 0.0]])
    for k in range(300):  # 30 s at fixed positions: a re-plan would log a plan event
        m.step(p, 0.1 * k, world, v)
    assert m.holding() == ["hold", "hold"] and len(m.holding_log) == 2
    n_events = len(m.events)
    assert n_events == 2  # one failed plan each, then sticky: no re-plans, no chatter
    assert all(isinstance(q, HoldingReference) for q in m.paths())
    radii = sorted(q.radius_m for q in m.paths() if isinstance(q, HoldingReference))
    assert radii[1] - radii[0] == pytest.approx(HoldingSettings().ring_step_m)
    # the east wall removed (a new map version): a path again, holding released
    opened = build_map(walls[1:], DangerSettings(), BUFFER, 2, version=1)
    m.step(p, 30.0, opened, v)
    assert m.holding() == [None, None]
    assert all(isinstance(q, GuidanceReference) for q in m.paths())
    assert [e[2] for e in m.holding_log] == ["hold", "hold", "release", "release"]


# ------------------------------------------------------------------ fast-time flights
def _ring(half: float, n: int, duration_s: float = 150.0) -> dict:
    vs = [{"id": i + 1, "position_m": [-0.6 * half, (i - (n - 1) / 2) * 60.0], "velocity_m_s": [25.0, 0.0]}
          for i in range(n)]
    walls = _walls(-half, -half, half, half)
    return {"name": "ring", "duration_s": duration_s, "vehicles": vs, "formation": {"shape": "none"},
            "obstacles": [{"id": f"w{k}", "rectangle_m": [float(w.bbox_m[0]), float(w.bbox_m[1]), float(w.bbox_m[2]),
                                                         float(w.bbox_m[3])]} for k, w in enumerate(walls)],
            "danger": {"buffer_m": BUFFER}}


def _fly(doc: dict, monkeypatch: pytest.MonkeyPatch) -> tuple[object, object, dict, list[ModeManager]]:
    made: list[ModeManager] = []
    orig = autonomy.make_mode_manager

    def capture(*a: object, **k: object) -> ModeManager:
        mm = orig(*a, **k)  # type: ignore[arg-type]
        made.append(mm)
        return mm

    monkeypatch.setattr(autonomy, "make_mode_manager", capture)
    s = parse_scenario(doc, "<test>")
    r = simulate(s, ideal_link=True)
    return s, r, compute_metrics(s, r), made


@pytest.mark.parametrize("n", [2, 4])
def test_enclosure_holding_is_sticky_deconflicted_and_clear(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    s, r, m, made = _fly(_ring(500.0, n), monkeypatch)
    assert not any(o["inside_buffer"] for o in m["obstacles"])
    assert min(o["min_distance_m"] for o in m["obstacles"]) >= BUFFER
    # each UAV: exactly one entry into danger mode (holding) and none out
    for i in range(n):
        d = r.danger[:, i].astype(int)
        assert int(np.sum(np.diff(d) == 1)) == 1 and int(np.sum(np.diff(d) == -1)) == 0
    logs = sorted({e for mm in made for e in mm.holding_log if e[1] == made.index(mm)})
    assert [e[2] for e in logs] == ["hold"] * n
    t_hold = max(e[0] for e in logs)
    # deconfliction: the members' minimum distance over the holding stays above the separation minimum
    k0 = int(np.searchsorted(r.t_s, t_hold))
    pos = r.position_m[k0:]
    dmin = min(float(np.min(np.linalg.norm(pos[:, i] - pos[:, j], axis=1))) for i in range(n) for j in range(i + 1, n))
    assert dmin >= HoldingSettings().separation_min_m
    assert m["mpc"]["fallbacks"] == 0


@pytest.mark.parametrize("low_block", [False, True])
def test_3d_walls_across_the_course_hold_inside_the_band(low_block: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Goal unreachable in 3-D (walls from the ground to above the ceiling): a fitted circle, never a wall.

    With a block filling the room up to 35 m (buffered 39 m) under UAVs at 42 m, no circle fits at
    42 m (the block is inside the vertical allowance): the UAVs climb on the circle to the next level."""
    made: list[autonomy.ModeManager3d] = []

    class Capture(autonomy.ModeManager3d):
        def __init__(self, *a: object, **k: object) -> None:
            super().__init__(*a, **k)  # type: ignore[arg-type]
            made.append(self)

    monkeypatch.setattr(autonomy, "ModeManager3d", Capture)
    h, t = 400.0, 20.0
    mat = [[h, h + t, -h - t, h + t, 0, 200], [-h - t, -h, -h - t, h + t, 0, 200],
           [-h - t, h + t, h, h + t, 0, 200], [-h - t, h + t, -h - t, -h, 0, 200]]
    z0 = 60.0
    if low_block:
        mat.append([-h, h, -h, h, 0, 35])
        z0 = 42.0
    doc = {"name": "box3d", "dimension": 3, "duration_s": 100.0,
           "vehicles": [{"id": 1, "position_m": [-280.0, 20.0, z0], "velocity_m_s": [20.0, 0.0, 0.0]},
                        {"id": 2, "position_m": [-280.0, -20.0, z0], "velocity_m_s": [20.0, 0.0, 0.0]}],
           "formation": {"shape": "line_abreast", "spacing_m": 40.0, "course_deg": 90.0, "speed_m_s": 20.0},
           "limits": {"speed_min_m_s": 12.0, "speed_max_m_s": 30.0, "accel_max_m_s2": 4.9, "climb_max_m_s": 5.0,
                      "descent_max_m_s": 4.0, "altitude_min_m": 5.0, "altitude_max_m": 150.0},
           "space_matrix_m": mat, "danger": {"buffer_m": BUFFER}}
    s = parse_scenario(doc, "<box3d>")
    r = simulate(s, ideal_link=True)
    m = compute_metrics(s, r)
    assert not any(o["inside_buffer"] for o in m["obstacles"])
    # no sample inside any buffered cuboid (the exact test on the trajectory)
    lo, hi = np.array(mat)[:, [0, 2, 4]] - BUFFER, np.array(mat)[:, [1, 3, 5]] + BUFFER
    pts = r.position_m.reshape(-1, 3)
    inside = np.all((pts[:, None] > lo[None]) & (pts[:, None] < hi[None]), axis=2)
    assert not inside.any()
    alt = m["altitude"]
    assert alt["samples_altitude_low"] == 0 and alt["samples_altitude_high"] == 0
    assert 5.0 <= alt["observed_altitude_min_m"] and alt["observed_altitude_max_m"] <= 150.0
    mm = made[0]
    assert [e[2] for e in mm.holding_log] == ["hold", "hold"]
    assert mm.holding() == ["hold", "hold"]
    site = mm._site[1] if mm._site is not None else None
    assert site is not None and site.altitude_m is not None
    if low_block:
        hs = HoldingSettings()
        assert site.altitude_m >= 35.0 + BUFFER + hs.vertical_allowance_m  # clear of the block's allowance
        np.testing.assert_allclose(r.position_m[-1, :, 2], site.altitude_m, atol=2.0)  # climbed there
    else:
        assert site.altitude_m == pytest.approx(z0)
    d = r.danger[:, 0].astype(int)  # one entry into danger mode (at t = 0 over the block), none out
    assert int(np.sum(np.diff(d) == 1)) + int(d[0]) == 1 and int(np.sum(np.diff(d) == -1)) == 0


def test_narrow_room_shares_one_phase_spaced_circle(monkeypatch: pytest.MonkeyPatch) -> None:
    """Four UAVs flying on their own (four groups) in a room with room for one circle only:
    the same circle, spread evenly in phase, never closer than the separation minimum."""
    doc = _ring(600.0, 4)
    walls = _walls(-600, -150, 600, 150)
    doc["obstacles"] = [{"id": f"w{k}", "rectangle_m": [float(x) for x in w.bbox_m]} for k, w in enumerate(walls)]
    for k, veh in enumerate(doc["vehicles"]):
        veh["position_m"] = [-360.0, (k - 1.5) * 40.0]
    s, r, m, made = _fly(doc, monkeypatch)
    assert not any(o["inside_buffer"] for o in m["obstacles"])
    sites = [mm._sites[k][1] for k, mm in enumerate(made)]
    assert all(site is not None and site.shared for site in sites)
    centre = sites[0].centre_m  # type: ignore[union-attr]
    assert all(np.allclose(site.centre_m, centre) for site in sites)  # type: ignore[union-attr]
    t_hold = max(e[0] for k, mm in enumerate(made) for e in mm.holding_log if e[1] == k)
    k0 = int(np.searchsorted(r.t_s, t_hold))
    pos = r.position_m[k0:]
    dmin = min(float(np.min(np.linalg.norm(pos[:, i] - pos[:, j], axis=1))) for i in range(4) for j in range(i + 1, 4))
    assert dmin >= HoldingSettings().separation_min_m
    rel = r.position_m[-1] - centre
    gaps = np.diff(np.sort(np.arctan2(rel[:, 1], rel[:, 0])))
    assert np.all(gaps > 0.5 * math.pi / 2)  # spread round the circle (even spacing: pi / 2)


def test_holding_reference_follows_the_approach_round_an_obstacle() -> None:
    """Centre behind a wall: the planned approach leads round it, then the circle; the wall's buffer is never
    entered by a point mass flying the references' first velocity."""
    from onboard.planning.planners import plan
    from onboard.planning.visibility import StaticGraph

    wall = buffer_polygon(ConvexPolygon.from_rectangle([200.0, -300.0], [220.0, 300.0]), BUFFER)
    planning = buffer_polygon(wall, 30.0)
    centre = np.array([600.0, 0.0])
    res = plan(StaticGraph.build([planning]), np.zeros(2), centre, "dijkstra")
    assert res.ok and len(res.waypoints_m) >= 3
    ref = HoldingReference(centre, R_MIN, V_MIN, 0.1, 20, A_TURN, 1, HoldingSettings(), approach_m=res.waypoints_m)
    p, v = np.zeros(2), np.array([V_MIN, 0.0])
    for _ in range(2500):
        v = ref.step(p, v)[0, 2:]
        p = p + v * 0.1
        assert not point_in_interior(p, wall)
    assert ref.on_circle_phase
    assert abs(float(np.linalg.norm(p - centre)) - R_MIN) < 2.0

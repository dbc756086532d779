"""Danger-mode building blocks (the closed loop: tests/test_closed_loop.py, docs/danger_mode.md)."""

import numpy as np

from onboard.control.mpc import MpcSettings, MpcTracker, VehicleLimits
from onboard.danger.avoidance import PathReference, choose_target, corridor_blocked, corridors_blocked, separating_halfplanes
from onboard.geometry.planar import ConvexPolygon, buffer_polygon, segment_intersects_interior


def test_path_reference_follows_polyline_at_speed() -> None:
    ref = PathReference(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]), 20.0, 0.1, 10)
    r = ref.step(np.array([95.0, 3.0]))
    # progress 95 m; samples every 2 m along the path, turning the corner at 100 m
    np.testing.assert_allclose(r[0, :2], [97.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(r[4, :2], [100.0, 5.0], atol=1e-9)
    np.testing.assert_allclose(r[4, 2:], [0.0, 20.0], atol=1e-9)
    # progress never goes back
    ref.step(np.array([10.0, 0.0]))
    assert ref.progress_m(np.array([10.0, 0.0])) == 95.0


def test_target_lies_past_the_whole_field() -> None:
    field = [ConvexPolygon.from_rectangle([200, -20], [300, 20]), ConvexPolygon.from_rectangle([380, -50], [450, -10]),
             ConvexPolygon.from_rectangle([200, 500], [900, 600])]  # far off the course line: ignored
    t = choose_target(np.zeros(2), np.array([1.0, 0.0]), 250.0, 100.0, field)
    np.testing.assert_allclose(t, [550.0, 0.0])
    assert corridor_blocked(np.zeros(2), np.array([1.0, 0.0]), 250.0, field)
    assert not corridor_blocked(np.array([0.0, 100.0]), np.array([1.0, 0.0]), 1000.0, field[:2])


def test_corridors_blocked_equals_the_exact_test_per_uav() -> None:
    # the fleet-wide, vectorised test against the scalar segment/polygon oracle
    rng = np.random.default_rng(11)
    for _ in range(200):
        polys = []
        for _ in range(rng.integers(0, 6)):
            c = rng.uniform(-300, 300, size=2)
            polys.append(ConvexPolygon.from_rectangle(c, c + rng.uniform(5, 120, size=2)))
        p = rng.uniform(-400, 400, size=(4, 2))
        ang = rng.uniform(-np.pi, np.pi, size=4)
        d = np.column_stack([np.cos(ang), np.sin(ang)])
        got = corridors_blocked(p, d, 250.0, polys)
        want = [any(segment_intersects_interior(p[i], p[i] + 250.0 * d[i], q) for q in polys) for i in range(4)]
        assert got == want
        assert got == [corridor_blocked(p[i], d[i], 250.0, polys) for i in range(4)]


def test_separating_halfplane_contains_point_outside() -> None:
    poly = buffer_polygon(ConvexPolygon.from_rectangle([0, 0], [10, 10]), 4.0)
    pts = np.array([[20.0, 5.0], [5.0, -30.0], [500.0, 500.0]])
    n, c, active = separating_halfplanes(pts, [poly], 100.0)
    assert active.tolist() == [True, True, False]
    assert np.all(np.sum(n[:2] * pts[:2], axis=1) >= c[:2])
    np.testing.assert_allclose(n[0], [1.0, 0.0])


def test_mpc_keeps_predictions_outside_the_halfplanes() -> None:
    lim = VehicleLimits(17.9, 35.7, 4.9)
    m = MpcTracker(2, 0.1, lim, MpcSettings(horizon_steps=20), obstacle_constraints=True)
    m.setup()
    # reference straight east at y = 0; a wall y <= 7 (normal +y) must be respected
    x = np.array([0.0, 10.0, 25.0, 0.0])
    t = 0.1 * np.arange(1, 21)
    ref = np.column_stack([25 * t, np.zeros(20), np.full(20, 25.0), np.zeros(20)])
    hp = (np.tile([0.0, 1.0], (20, 1)), np.full(20, 7.0), np.ones(20, dtype=bool))
    r = m.step(x, np.zeros(2), ref, hp)
    assert r.solved
    z, _ = m.predict(x, np.zeros(2), m.last_delta_u)
    assert np.all(z[:, 1] >= 7.0 - 0.01)
    free = MpcTracker(2, 0.1, lim, MpcSettings(horizon_steps=20))
    free.setup()
    free.step(x, np.zeros(2), ref)
    zf, _ = free.predict(x, np.zeros(2), free.last_delta_u)
    assert zf[:, 1].min() < 6.0  # without the constraint the plan dives below the wall


def test_irrelevant_popup_obstacle_leaves_the_path_unchanged() -> None:
    from onboard.planning.planners import plan
    from onboard.planning.visibility import StaticGraph

    obs = [buffer_polygon(ConvexPolygon.from_rectangle([200, -50], [300, 40]), 4.0)]
    g = StaticGraph.build(obs)
    before = plan(g, [0.0, 0.0], [600.0, 0.0])
    far = buffer_polygon(ConvexPolygon.from_rectangle([200, 400], [260, 460]), 4.0)
    after = plan(g.add_obstacle(far), [0.0, 0.0], [600.0, 0.0])
    np.testing.assert_array_equal(before.waypoints_m, after.waypoints_m)
    near = buffer_polygon(ConvexPolygon.from_rectangle([400, -30], [450, 70]), 4.0)
    changed = plan(g.add_obstacle(near), [0.0, 0.0], [600.0, 0.0])
    assert changed.ok and changed.length_m > before.length_m


def test_paper_obstacle_scenario_acceptance() -> None:
    from onboard.mission.schema import load_scenario
    from sitl_scenarios.fasttime.simulator import simulate
    from sitl_scenarios.metrics import compute_metrics, evaluate_criteria

    s = load_scenario("sitl_scenarios/paper_obstacles.yaml")
    r = simulate(s)
    m = compute_metrics(s, r)
    f = m["formation"]
    assert f["formed"] and f["danger_phases"] >= 1 and f["regrouped"]
    assert f["formed_x_m"] < f["break_x_m"] < 1500.0 < f["regroup_x_m"] < 3600.0  # paper: regrouped by x ~ 3200 m
    obstacles = {o["id"]: o for o in m["obstacles"]}
    assert set(obstacles) == {"A", "B", "C", "D"}
    assert not any(o["inside_buffer"] for o in obstacles.values())
    # the pop-up obstacle was unknown at the start and seen only once a UAV was within sensor range
    d = obstacles["D"]
    assert d["detected_time_s"] is not None and d["detected_time_s"] > f["break_time_s"]
    from onboard.geometry.planar import distance_point_polygon

    poly_d = s.obstacle_polygons()[3]
    k = int(round(d["detected_time_s"] / s.controller.dt_s))
    dist = lambda kk: min(distance_point_polygon(r.position_m[kk, i], poly_d) for i in range(4))  # noqa: E731
    assert dist(k) <= s.danger.sensor_range_m < dist(k - 1)
    # every UAV re-planned after the pop-up (a plan on map version 1)
    assert {e.uav_index for e in r.plan_events if e.map_version == 1 and e.status == "ok"} == {0, 1, 2, 3}
    assert m["mpc"]["fallbacks"] == 0
    assert all(v.passed for v in evaluate_criteria(s, m))
    assert m["separation"]["min_m"] > 5.0


def test_enclosed_uavs_loiter_and_never_enter_a_buffer(tmp_path) -> None:
    """No path out (a closed ring of walls around the UAVs): loiter, never hold a course into a wall."""
    from onboard.geometry.planar import point_in_interior
    from onboard.mission.schema import parse_scenario
    from sitl_scenarios.fasttime.simulator import simulate
    from sitl_scenarios.metrics import compute_metrics

    doc = {
        "name": "ring", "duration_s": 150.0,
        "vehicles": [{"id": 1, "position_m": [-300.0, 250.0], "velocity_m_s": [25.0, 0.0]},
                     {"id": 2, "position_m": [-300.0, -250.0], "velocity_m_s": [25.0, 0.0]}],
        "formation": {"shape": "none"},
        "obstacles": [{"id": "E", "rectangle_m": [500, -520, 520, 520]}, {"id": "W", "rectangle_m": [-520, -520, -500, 520]},
                      {"id": "N", "rectangle_m": [-520, 500, 520, 520]}, {"id": "S", "rectangle_m": [-520, -520, 520, -500]}],
    }
    s = parse_scenario(doc, "<ring>")
    r = simulate(s)
    m = compute_metrics(s, r)
    assert not any(o["inside_buffer"] for o in m["obstacles"])
    assert {e.status for e in r.plan_events} <= {"no_path", "start_blocked"} and r.plan_events
    assert r.danger.mean() > 0.5  # mostly in danger mode, circling (safe mode briefly while far from every wall)
    inner = ConvexPolygon.from_rectangle([-500, -500], [500, 500])
    assert all(point_in_interior(p, inner) for p in r.position_m[:, :, :2].reshape(-1, 2))
    assert m["mpc"]["fallbacks"] == 0


# ------------------------------------------------- guidance reference: float loop against the numpy form
FloatArray = np.ndarray


def _rotate_towards(u: FloatArray, w: FloatArray, max_angle_rad: float) -> np.ndarray:
    """Unit vector ``u`` turned towards unit vector ``w`` by at most ``max_angle_rad`` (any dimension)."""
    c = float(np.clip(u @ w, -1.0, 1.0))
    angle = float(np.arccos(c))
    if angle <= max_angle_rad:
        return w.copy()
    perp = w - c * u
    n = float(np.linalg.norm(perp))
    if n < 1e-12:  # w opposite to u: turn in any perpendicular direction (left in the horizontal plane)
        perp = np.zeros_like(u)
        perp[0], perp[1] = -u[1], u[0]
        n = float(np.linalg.norm(perp)) or 1.0
    perp = perp / n
    turned= np.cos(max_angle_rad) * u + np.sin(max_angle_rad) * perp
    return turned




class _NumpyGuidance:
    """The guidance reference's first, numpy form (the oracle of the float loop that replaced it)."""

    def __init__(self, g):  # type: ignore[no-untyped-def]
        self.__dict__.update({k: v for k, v in g.__dict__.items() if not k.startswith("_")})

    def _advance(self, leg: int, p: FloatArray) -> int:
        w = self.waypoints_m
        while leg < len(w) - 2:
            end = w[leg + 1]
            d = end - w[leg]
            if np.dot(p - end, d) >= 0.0 or np.linalg.norm(p - end) <= self.reach_m:
                leg += 1
            else:
                break
        return leg

    def _aim(self, leg: int, p: FloatArray) -> FloatArray:
        a, b = self.waypoints_m[leg], self.waypoints_m[leg + 1]
        d = b - a
        length = float(np.linalg.norm(d))
        u = d / length
        s = float(np.dot(p - a, u)) + self.lookahead_m
        last = leg == len(self.waypoints_m) - 2
        if not last:
            s = min(s, length)
        elif s > length and u.shape[0] == 3:
            # past the goal: straight on, level (never keep climbing or descending)
            level = np.array([u[0], u[1], 0.0])
            n = float(np.linalg.norm(level))
            if n > 1e-9:
                beyond= b + (s - length) * level / n
                return beyond
        on_leg= a + s * u
        return on_leg

    def step(self, position_m: FloatArray, velocity_m_s: FloatArray) -> FloatArray:
        """``(H_z, 2 dim)`` references ``[p, v]`` predicted from the UAV's state (2-D or 3-D)."""
        p = np.asarray(position_m, dtype=float).copy()
        v = np.asarray(velocity_m_s, dtype=float)
        dim = p.shape[0]
        self.leg = self._advance(self.leg, p)
        leg = self.leg
        speed = float(np.linalg.norm(v))
        if speed > 1e-6:
            heading = v / speed
        else:
            d0 = self.waypoints_m[leg + 1] - self.waypoints_m[leg]
            heading = d0 / np.linalg.norm(d0)
        out = np.empty((self.horizon_steps, 2 * dim))
        dt = self.dt_s
        for i in range(self.horizon_steps):
            # speed relaxes to the commanded speed within the acceleration budget
            dv = np.clip(self.speed_m_s - speed, -0.5 * self.turn_accel_m_s2 * dt, 0.5 * self.turn_accel_m_s2 * dt)
            speed += dv
            aim = self._aim(leg, p) - p
            norm = float(np.linalg.norm(aim))
            if norm > 1e-9:
                heading = _rotate_towards(heading, aim / norm, self.turn_accel_m_s2 / max(speed, 1e-3) * dt)
            vel = speed * heading
            if dim == 3 and not -self.descent_max_m_s <= vel[2] <= self.climb_max_m_s:
                # the virtual UAV keeps the climb/descent limits too (so the MPC is not asked for more)
                vz = float(np.clip(vel[2], -self.descent_max_m_s, self.climb_max_m_s))
                h = float(np.linalg.norm(vel[:2]))
                hs = np.sqrt(max(speed * speed - vz * vz, 0.0))
                vel = np.array([vel[0] * hs / max(h, 1e-9), vel[1] * hs / max(h, 1e-9), vz])
                heading = vel / max(float(np.linalg.norm(vel)), 1e-9)
            p = p + vel * dt
            leg = self._advance(leg, p)
            out[i, :dim] = p
            out[i, dim:] = vel
        return out


def test_guidance_float_loop_equals_the_numpy_form() -> None:
    from onboard.danger.avoidance import GuidanceReference

    rng = np.random.default_rng(1)
    worst = 0.0
    for trial in range(150):
        dim = 2 if trial % 3 else 3
        w = np.cumsum(rng.normal(0, 200, (int(rng.integers(2, 6)), dim)), axis=0)
        kw = dict(speed_m_s=25.0, dt_s=0.1, horizon_steps=20, turn_accel_m_s2=float(rng.uniform(1, 5)),
                  lookahead_m=float(rng.uniform(20, 150)), reach_m=5.0)
        if dim == 3:
            kw.update(climb_max_m_s=3.0, descent_max_m_s=2.0)
        g = GuidanceReference(w, **kw)
        ref = _NumpyGuidance(GuidanceReference(w, **kw))
        p, v = w[0] + rng.normal(0, 30, dim), rng.normal(0, 15, dim) if trial % 17 else np.zeros(dim)
        for _ in range(20):
            a, b = g.step(p, v), ref.step(p, v)
            assert g.leg == ref.leg
            worst = max(worst, float(np.abs(a - b).max()))
            p, v = a[1, :dim], a[1, dim:]
    assert worst < 1e-6  # rounding only (summation order)


def test_guidance_planar_fast_path_equals_the_general_loop_exactly() -> None:
    # The 2-D scalar form is the general loop's arithmetic in the same order: bit-identical references.
    from onboard.danger.avoidance import GuidanceReference

    rng = np.random.default_rng(7)
    for trial in range(200):
        w = np.cumsum(rng.normal(0, 200, (int(rng.integers(2, 7)), 2)), axis=0)
        kw = dict(speed_m_s=25.0, dt_s=0.1, horizon_steps=20, turn_accel_m_s2=float(rng.uniform(1, 5)),
                  lookahead_m=float(rng.uniform(20, 150)), reach_m=5.0)
        fast, general = GuidanceReference(w, **kw), GuidanceReference(w, **kw)
        p, v = w[0] + rng.normal(0, 30, 2), rng.normal(0, 15, 2) if trial % 13 else np.zeros(2)
        for _ in range(30):
            a = fast.step(p, v)
            b = general._step_general([float(x) for x in p], [float(x) for x in v])
            assert fast.leg == general.leg and np.array_equal(a, b)
            p, v = a[1, :2], a[1, 2:]


def test_separating_halfplanes_on_a_polygon_set_are_the_per_polygon_ones() -> None:
    # The stacked form (every keep-out polygon at once) against the per-polygon loop on random fields,
    # with points near several polygons, out of range of all, and on an edge's extension.
    from onboard.danger.avoidance import separating_halfplanes
    from onboard.geometry.planar import ConvexPolygon, PolygonSet, convex_hull

    rng = np.random.default_rng(5)
    used = 0
    for trial in range(300):
        polys = []
        for _ in range(int(rng.integers(1, 7))):
            c = rng.uniform(-400, 400, 2)
            if trial % 2:
                lo = c - rng.uniform(5, 60, 2)
                polys.append(ConvexPolygon.from_rectangle(lo, lo + rng.uniform(10, 120, 2)))
            else:
                polys.append(convex_hull(c + rng.normal(0, 50, (7, 2))))
        pts = rng.uniform(-500, 500, (20, 2))
        a = separating_halfplanes(pts, polys, 150.0)
        b = separating_halfplanes(pts, PolygonSet(polys), 150.0)
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y), trial
        used += int(a[2].sum())
    assert used > 500  # points in range were exercised

"""Plane-of-motion 3-D planner and the near-exact reference (paper Section IV-D, Fig. 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.errors import ConfigError, GeometryError
from onboard.geometry.cuboids import AltitudeLimits, BoxSet, Cuboid, buffer_cuboid, parse_space_matrix
from onboard.planning.planner3d import (
    Plan3dStatus,
    PlaneOfMotionPlanner,
    Planner3dSettings,
    beside_plane,
    pencil_plane,
    plan3d,
    plan_in_plane,
    section_polygons,
    vertical_plane,
)
from onboard.planning.planner3d_exact import ReferenceSettings, edge_samples, reference_path
from sitl_scenarios.scenes3d import random_scene3d

BUFFER_M = 4.0

#: The paper's Fig. 14 scene, made up faithfully: three cuboids on the ground
#: between start and target (space configuration matrix, one row per obstacle).
PAPER_THREE = [
    [200.0, 300.0, 250.0, 350.0, 0.0, 60.0],
    [450.0, 550.0, 200.0, 400.0, 0.0, 120.0],
    [700.0, 800.0, 280.0, 330.0, 0.0, 200.0],
]
START = np.array([0.0, 300.0, 40.0])
TARGET = np.array([1000.0, 300.0, 40.0])


def buffered(rows: list[list[float]]) -> list[Cuboid]:
    return [buffer_cuboid(c, BUFFER_M) for c in parse_space_matrix(rows)]


def independent_clear(w: np.ndarray, boxes: list[Cuboid], limits: AltitudeLimits, step_m: float = 0.25) -> bool:
    """Oracle: sample every segment densely; no sample deeper than 1 mm in a box, none below ground / above ceiling."""
    lo = np.array([c.lo_m for c in boxes]).reshape(-1, 3)
    hi = np.array([c.hi_m for c in boxes]).reshape(-1, 3)
    for a, b in zip(w[:-1], w[1:], strict=True):
        k = max(2, int(np.linalg.norm(b - a) / step_m))
        pts = a + np.linspace(0, 1, k)[:, None] * (b - a)
        if len(lo):
            depth = np.minimum(pts[:, None, :] - lo, hi - pts[:, None, :]).min(axis=2)
            if depth.max() > 1e-3:
                return False
        if pts[:, 2].min() < limits.ground_z_m - 1e-6 or pts[:, 2].max() > limits.ceiling_or_inf_m + 1e-6:
            return False
    return True


# ------------------------------------------------------------------ planes and sections
def test_vertical_plane_section_is_the_rectangle_in_s_z() -> None:
    box = buffer_cuboid(Cuboid(400, 500, 250, 350, 0, 60), BUFFER_M)
    plane = vertical_plane([0, 300, 40], [1000, 300, 40])
    polys = section_polygons(plane, BoxSet([box]), np.array([START, TARGET]))
    assert len(polys) == 2  # the cuboid and the ground
    assert np.allclose(polys[0].bbox_m, [396, -4, 504, 64])
    # the ground section's top edge is z = 0
    assert math.isclose(polys[1].bbox_m[3], 0.0, abs_tol=1e-9)


def test_plane_touching_a_face_gives_no_section() -> None:
    box = Cuboid(400, 500, 250, 350, 0, 60)
    # horizontal plane at the top face altitude (beside plane at equal altitudes)
    plane = beside_plane([0, 300, 60], [1000, 300, 60])
    assert np.allclose(plane.normal, [0, 0, 1]) or np.allclose(plane.normal, [0, 0, -1])
    assert section_polygons(plane, BoxSet([box]), np.array([START, TARGET])) == []
    # vertical plane along a side face
    plane = vertical_plane([0, 250, 40], [1000, 250, 40])
    polys = section_polygons(plane, BoxSet([box]), np.array([START, TARGET]))
    assert len(polys) == 1  # only the ground


def test_pencil_planes_contain_both_points() -> None:
    p, t = np.array([3.0, -7.0, 20.0]), np.array([900.0, 400.0, 80.0])
    for ang in np.linspace(0, math.pi, 9)[:-1]:
        plane = pencil_plane(p, t, float(ang))
        for q in (p, t):
            assert abs((q - plane.origin_m) @ plane.normal) < 1e-9
            assert np.allclose(plane.to_world(plane.to_plane(q[None])), q)
    assert abs(beside_plane(p, t).e2[2]) < 1e-12  # horizontal second axis


# ------------------------------------------------------------------ hand-built scenes
def test_paper_three_cuboids() -> None:
    boxes = buffered(PAPER_THREE)
    lim = AltitudeLimits()
    ref = reference_path(START, TARGET, boxes)
    assert ref.ok
    lengths = {}
    for variant in ("paper", "improved"):
        r = plan3d(START, TARGET, boxes, variant=variant)
        assert r.ok, r.detail
        assert np.array_equal(r.waypoints_m[0], START) and np.array_equal(r.waypoints_m[-1], TARGET)
        assert independent_clear(r.waypoints_m, boxes, lim)
        assert r.length_m >= ref.length_m * (1 - 1e-6)
        assert len(r.planes_used) == len(r.waypoints_m) - 1
        lengths[variant] = r.length_m
    assert lengths["improved"] <= lengths["paper"]
    # the paper's variant goes over the tall tower in the vertical plane (Fig. 14's sharp turns)
    assert lengths["paper"] / ref.length_m < 1.07
    assert lengths["improved"] / ref.length_m < 1.005


def test_over_is_shorter_closed_form() -> None:
    # a low wall across the whole field: going over beats going around 300 m sideways
    boxes = buffered([[450, 550, -300, 900, 0, 30]])
    s, t = np.array([0.0, 300.0, 20.0]), np.array([1000.0, 300.0, 20.0])
    expected = 2 * math.hypot(446.0, 14.0) + 108.0
    for variant in ("paper", "improved"):
        r = plan3d(s, t, boxes, variant=variant)
        assert r.ok
        assert r.length_m == pytest.approx(expected, abs=1e-6)
        assert np.allclose(r.waypoints_m[1], [446, 300, 34])
        assert r.planes_used[0] == "vertical"
    assert reference_path(s, t, boxes).length_m == pytest.approx(expected, abs=1e-3)


def test_around_is_shorter_closed_form() -> None:
    # a tall narrow tower: going around (in the horizontal plane at the current altitude) is shorter
    boxes = buffered([[480, 520, 280, 320, 0, 500]])
    s, t = np.array([0.0, 300.0, 50.0]), np.array([1000.0, 300.0, 50.0])
    around = 2 * math.hypot(476.0, 24.0) + 48.0
    imp = plan3d(s, t, boxes, variant="improved")
    assert imp.ok and imp.length_m == pytest.approx(around, abs=1e-6)
    assert np.allclose(imp.waypoints_m[:, 2], 50.0)  # stays at its altitude
    assert reference_path(s, t, boxes).length_m == pytest.approx(around, abs=1e-3)
    # the paper's variant plans the first leg in the vertical plane only: it climbs first
    pap = plan3d(s, t, boxes, variant="paper")
    assert pap.ok and pap.planes_used[0] == "vertical" and pap.length_m > around
    # with a ceiling below the tower top the vertical plane has no path and the paper goes around
    lim = AltitudeLimits(0.0, 300.0)
    pap = plan3d(s, t, boxes, lim, variant="paper")
    assert pap.ok and pap.length_m == pytest.approx(around, abs=1e-6) and pap.planes_used[0] == "beside"


def test_tunnel_under_a_roof_between_two_towers() -> None:
    # two tall towers side by side with a 20 m gap, a low roof cuboid bridging them at 60-80 m
    rows = [[450, 550, 200, 290, 0, 300], [450, 550, 310, 400, 0, 300], [450, 550, 290, 310, 60, 80]]
    boxes = buffered(rows)
    lim = AltitudeLimits(0.0, 400.0)
    s, t = np.array([0.0, 250.0, 30.0]), np.array([1000.0, 350.0, 30.0])
    for variant in ("paper", "improved"):
        r = plan3d(s, t, boxes, lim, variant=variant)
        assert r.ok and len(r.waypoints_m) == 2  # straight through the tunnel
    # above the roof the straight line is blocked; the way through the slot above the roof is found
    s2, t2 = np.array([0.0, 300.0, 100.0]), np.array([1000.0, 300.0, 100.0])
    r = plan3d(s2, t2, boxes, lim, variant="paper")
    assert r.ok and independent_clear(r.waypoints_m, boxes, lim)
    ref = reference_path(s2, t2, boxes, lim)
    assert r.length_m == pytest.approx(ref.length_m, rel=1e-6)  # over the roof, between the towers
    # the tunnel itself: from below the roof the vertical plane goes through under it
    s3, t3 = np.array([0.0, 300.0, 50.0]), np.array([1000.0, 300.0, 50.0])
    r = plan3d(s3, t3, boxes, lim, variant="improved")
    assert r.ok and r.waypoints_m[:, 2].max() <= 56.0 + 1e-9


def test_touching_cuboids_form_a_wall() -> None:
    # two cuboids touching face to face: no path squeezes between them
    rows = [[450, 500, 0, 600, 0, 50], [500, 550, 0, 600, 0, 50]]
    raw = parse_space_matrix(rows)
    s, t = np.array([0.0, 300.0, 20.0]), np.array([1000.0, 300.0, 20.0])
    for variant in ("paper", "improved"):
        r = plan3d(s, t, raw, variant=variant)  # no buffer: the cuboids touch exactly
        assert r.ok and r.waypoints_m[:, 2].max() == pytest.approx(50.0)


# ------------------------------------------------------------------ bad input -> statuses
@pytest.mark.parametrize(
    ("start", "target", "limits", "status"),
    [
        ([500, 300, 50], [1000, 300, 40], None, Plan3dStatus.START_BLOCKED),
        ([0, 300, 40], [500, 300, 50], None, Plan3dStatus.TARGET_BLOCKED),
        ([0, 300, 40], [1000, 300, -1], None, Plan3dStatus.BELOW_GROUND),
        ([0, 300, -0.5], [1000, 300, 40], None, Plan3dStatus.BELOW_GROUND),
        ([0, 300, 40], [1000, 300, 140], AltitudeLimits(0, 130), Plan3dStatus.ABOVE_CEILING),
    ],
)
def test_blocked_endpoints_are_statuses(
    start: list[float], target: list[float], limits: AltitudeLimits | None, status: Plan3dStatus
) -> None:
    boxes = buffered(PAPER_THREE)
    for variant in ("paper", "improved"):
        r = plan3d(start, target, boxes, limits, variant=variant)
        assert r.status is status and not r.ok and r.waypoints_m.shape == (0, 3) and r.detail
    ref = reference_path(start, target, boxes, limits)
    assert ref.status is status


def test_target_inside_names_the_obstacle() -> None:
    r = plan3d([0, 300, 40], [750, 300, 100], buffered(PAPER_THREE))
    assert r.status is Plan3dStatus.TARGET_BLOCKED and "obstacles[2]" in r.detail


def test_no_path_when_walled_in() -> None:
    # the start in a room whose four walls reach above the ceiling
    boxes = buffered(
        [[-60, -50, 240, 360, 0, 200], [50, 60, 240, 360, 0, 200], [-60, 60, 240, 250, 0, 200], [-60, 60, 350, 360, 0, 200]]
    )
    lim = AltitudeLimits(0.0, 150.0)
    for variant in ("paper", "improved"):
        r = plan3d(START, TARGET, boxes, lim, variant=variant)
        assert r.status is Plan3dStatus.NO_PATH
    assert reference_path(START, TARGET, boxes, lim).status is Plan3dStatus.NO_PATH


def test_bad_arguments_raise() -> None:
    with pytest.raises(GeometryError):
        plan3d([0, 0], TARGET, [])
    with pytest.raises(GeometryError):
        plan3d([0, 0, math.nan], TARGET, [])
    with pytest.raises(ConfigError, match="variant"):
        Planner3dSettings(variant="best")
    with pytest.raises(ConfigError, match="planner2d"):
        Planner3dSettings(planner2d="astar")
    with pytest.raises(ConfigError, match="n_planes"):
        Planner3dSettings(n_planes=5)
    with pytest.raises(ConfigError, match="spacing_m"):
        ReferenceSettings(spacing_m=0.0)


def test_no_obstacles_direct() -> None:
    r = plan3d(START, TARGET, [])
    assert r.ok and r.length_m == pytest.approx(1000.0) and r.planes_used == ("vertical",)
    r = plan3d(START, START, [])
    assert r.ok and r.length_m == 0.0


# ------------------------------------------------------------------ stateful planner
def test_stateful_planner_matches_one_shot() -> None:
    boxes = buffered(PAPER_THREE)
    for variant in ("paper", "improved"):
        one = plan3d(START, TARGET, boxes, variant=variant)
        planner = PlaneOfMotionPlanner(boxes, TARGET, settings=Planner3dSettings(variant=variant))
        pos, flown = START, [START]
        for _ in range(50):
            step = planner.next_waypoints(pos)
            assert step.ok and np.array_equal(step.waypoints_m[0], pos)
            pos = step.next_waypoint_m
            flown.append(pos)
            if len(step.waypoints_m) == 2:
                break
        assert np.allclose(np.array(flown), one.waypoints_m)
        assert planner.n_plans == len(one.planes_used)
        planner.reset()
        assert planner.n_plans == 0


def test_stateful_planner_off_the_waypoint() -> None:
    # a closed loop reaches a waypoint only approximately; the planner re-plans from where the UAV is
    boxes = buffered(PAPER_THREE)
    planner = PlaneOfMotionPlanner(boxes, TARGET, settings=Planner3dSettings(variant="improved"))
    first = planner.next_waypoints(START)
    near = first.next_waypoint_m + np.array([-1.5, 0.5, 0.7])
    step = planner.next_waypoints(near)
    assert step.ok and np.array_equal(step.waypoints_m[0], near)
    assert independent_clear(step.waypoints_m, boxes, AltitudeLimits())


def test_plan_in_plane_reports_2d_failure() -> None:
    boxes = BoxSet(buffered([[450, 550, 100, 500, 0, 200]]), AltitudeLimits(0, 150))
    pp = plan_in_plane(vertical_plane(START, TARGET), START, TARGET, boxes)
    # wall from below ground to above the ceiling: in 2-D the only way is around the end of the
    # (finite) ground slab, which the 3-D check rejects
    assert not pp.ok and pp.status in ("no_path", "blocked_3d") and pp.length_m == math.inf


# ------------------------------------------------------------------ reference planner
def test_edge_samples_spacing_and_clipping() -> None:
    boxes = BoxSet(buffered([[0, 100, 0, 100, 0, 50]]), AltitudeLimits(0, 40))
    pts, a, b = edge_samples(boxes, 10.0)
    assert pts[:, 2].min() >= 0 and pts[:, 2].max() <= 40  # clipped to ground and ceiling
    assert np.all(np.linalg.norm(pts - a, axis=1) <= np.linalg.norm(b - a, axis=1) + 1e-9)
    # vertical edges: 0..40 m at <= 10 m -> 5 points each; horizontal edges at z=54 and z=-4 are outside the limits
    assert len(pts) == 4 * 5


def test_reference_refinement_converges() -> None:
    boxes = buffered(PAPER_THREE)
    coarse = reference_path(START, TARGET, boxes, settings=ReferenceSettings(spacing_m=20.0))
    fine = reference_path(START, TARGET, boxes, settings=ReferenceSettings(spacing_m=5.0))
    raw = reference_path(START, TARGET, boxes, settings=ReferenceSettings(spacing_m=20.0, refine=False))
    assert coarse.length_m <= raw.length_m + 1e-9 and raw.length_m == raw.graph_length_m
    assert coarse.length_m == pytest.approx(fine.length_m, rel=1e-6)


# ------------------------------------------------------------------ properties on random scenes
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(1, 5),
    floating=st.sampled_from([0.0, 0.4]),
    ceiling=st.sampled_from([None, 170.0]),
)
def test_random_scenes_paths_are_clear_and_bounded(seed: int, n: int, floating: float, ceiling: float | None) -> None:
    scene = random_scene3d(np.random.default_rng(seed), n, floating_fraction=floating, ceiling_z_m=ceiling)
    boxes = list(scene.buffered)
    ref = reference_path(scene.start_m, scene.target_m, boxes, scene.limits, ReferenceSettings(spacing_m=20.0))
    results = {}
    for variant in ("paper", "improved"):
        r = plan3d(scene.start_m, scene.target_m, boxes, scene.limits, variant=variant)
        results[variant] = r
        if not r.ok:
            assert r.status in (Plan3dStatus.NO_PATH, Plan3dStatus.REPLAN_LIMIT)
            continue
        assert independent_clear(r.waypoints_m, boxes, scene.limits)
        assert ref.ok  # a plane path is a 3-D path
        # the reference is near-exact within its documented bound, L_ref <= L* + m * spacing_m
        # (m bends of the shortest path; at most those of either path found, plus one)
        bends = max(len(ref.waypoints_m), len(r.waypoints_m)) - 1
        assert r.length_m >= ref.length_m - bends * 20.0
        assert r.length_m >= np.linalg.norm(scene.target_m - scene.start_m) - 1e-9
    imp = results["improved"]
    if imp.ok:
        # improved: the predicted total never increases, so the flown path is at most the first prediction,
        # which is at most the vertical-plane and the beside-plane path from the start
        pred = np.array(imp.predicted_m)
        assert np.all(np.diff(pred) <= 1e-6) and imp.length_m <= pred[0] + 1e-6
        bs = BoxSet(boxes, scene.limits)
        for plane in (vertical_plane(scene.start_m, scene.target_m), beside_plane(scene.start_m, scene.target_m)):
            single = plan_in_plane(plane, scene.start_m, scene.target_m, bs)
            if single.ok:
                assert imp.length_m <= single.length_m + 1e-6
    if ref.ok:
        assert independent_clear(ref.waypoints_m, boxes, scene.limits)


def test_result_to_dict_is_json_ready() -> None:
    import json

    r = plan3d(START, TARGET, buffered(PAPER_THREE), variant="improved")
    d = json.loads(json.dumps(r.to_dict()))
    assert d["status"] == "ok" and len(d["waypoints_m"][0]) == 3 and d["waypoints_m"][0] == START.tolist()
    bad = plan3d(START, [500, 300, 50], buffered(PAPER_THREE)).to_dict()
    assert bad["status"] == "target_blocked" and bad["length_m"] is None and bad["waypoints_m"] == []

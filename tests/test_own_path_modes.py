"""The onboard process's own-path mode manager plans exactly what the fleet-wide one plans.

``uavf onboard`` runs :class:`onboard.danger.modes.ModeManager` restricted to its own
UAV (``ModeManager(..., planned=[own])``, as ``onboard.program.process`` builds it).  Replayed on the same
fleet states and maps, its path for that UAV must equal the fleet-wide
manager's, and after a pop-up obstacle enters the map every UAV's new path
must clear it.  (A lane-0 plan shared between UAVs once made a UAV in single
file keep a path planned before the pop-up: the real-time run flew into it.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard.geometry.planar import segment_clear
from onboard.danger.modes import ModeManager, add_obstacle, build_map
from sitl_scenarios.fasttime.simulator import simulate
from onboard.mission.schema import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "sitl_scenarios" / "paper_obstacles.yaml"


@pytest.fixture(scope="module")
def flight():
    sc = load_scenario(SCENARIO)
    return sc, simulate(sc)


def _managers(sc, own: int | None):
    n, dz, lim = sc.n_vehicles, sc.danger, sc.limits
    f = sc.formation_model()
    speeds = np.full(n, f.speed_m_s)
    courses = np.tile(f.velocity_enu_m_s() / f.speed_m_s, (n, 1))
    args = (n, courses, speeds, sc.controller.dt_s, sc.controller.mpc.horizon_steps,
            dz.turn_accel_fraction * lim.accel_max_m_s2, dz, dz.planner)
    kw = dict(groups=[0] * n, priorities=list(range(1, n + 1)), slow_speed_m_s=max(lim.speed_min_m_s + 1.0, 0.8 * f.speed_m_s))
    if own is None:
        return ModeManager(*args, **kw)
    return ModeManager(*args, **kw, planned=[own])


def _replay(sc, res, manager, own):
    """Step ``manager`` along the recorded flight; the pop-up enters the map when the flight saw it.

    Returns the final map and UAV ``own``'s commanded path speed at every step (nan in safe mode).
    """
    dz = sc.danger
    polys = sc.obstacle_polygons()
    world = build_map([p for p, o in zip(polys, sc.obstacles) if not o.popup], dz, dz.buffer_m, sc.n_vehicles)
    popups = {o.id: p for p, o in zip(polys, sc.obstacles) if o.popup}
    seen = sorted((t, oid) for oid, t, _ in res.popups_seen)
    speeds: list[float] = []
    for k, t in enumerate(res.t_s[:-1]):
        while seen and seen[0][0] <= t + 1e-9:
            world = add_obstacle(world, popups[seen.pop(0)[1]], dz, dz.buffer_m)
        manager.step(res.position_m[k, :, :2], float(t), world, res.velocity_m_s[k, :, :2])
        path = manager.paths()[own]
        speeds.append(np.nan if path is None else path.speed_m_s)
    return world, np.array(speeds)


def test_popup_seen_and_single_file_flown(flight):
    sc, res = flight
    assert any(e.uav_index == 1 for e in res.plan_events)
    assert [oid for oid, _, _ in res.popups_seen] == ["D"]
    t_pop = res.popups_seen[0][1]
    assert res.single_file and min(t for t, _ in res.single_file) < t_pop  # a UAV is in single file when D appears


@pytest.mark.parametrize("own", [1, 2, 3])
def test_own_path_equals_fleet_wide_plan(flight, own):
    sc, res = flight
    full = _managers(sc, None)
    mine = _managers(sc, own)
    _, speed_full = _replay(sc, res, full, own)
    world, speed_mine = _replay(sc, res, mine, own)
    # the speed deconfliction (slow down behind a UAV ahead) is the fleet-wide one
    np.testing.assert_array_equal(speed_mine, speed_full)
    if own == 1:  # UAV 2 crosses behind UAV 1 to its lane: it slows down
        assert np.nanmin(speed_full) < sc.formation_model().speed_m_s - 1.0
    a = [e for e in full.events if e.uav_index == own]
    b = [e for e in mine.events if e.uav_index == own]
    assert len(a) == len(b) > 10
    for ea, eb in zip(a, b):
        assert ea.t_s == eb.t_s and ea.map_version == eb.map_version
        np.testing.assert_allclose(ea.waypoints_m, eb.waypoints_m, atol=1e-9)
    # every plan made on the map holding the pop-up clears its keep-out polygon
    t_pop = res.popups_seen[0][1]
    d_keep = world.keep_out[-1]
    after = [e for e in b if e.t_s >= t_pop and e.status == "ok"]
    assert after, "no re-plan after the pop-up"
    for e in after:
        w = e.waypoints_m
        assert all(segment_clear(w[k], w[k + 1], [d_keep]) for k in range(len(w) - 1)), (e.t_s, w.tolist())

"""The onboard process's own-path mode manager plans exactly what the fleet-wide one plans.

Every autonomy core runs :class:`onboard.danger.modes.ModeManager` restricted to its own
UAV (:func:`onboard.core.autonomy.make_mode_manager` with ``planned=[own]``, the one wiring
``uavf onboard`` and ``uavf sim`` share).  Replayed on the same
fleet states and maps, its path for that UAV must equal the fleet-wide
manager's, and after a pop-up obstacle enters the map every UAV's new path
must clear it.  (A lane-0 plan shared between UAVs once made a UAV in single
file keep a path planned before the pop-up: the real-time run flew into it.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard.core.autonomy import make_mode_manager
from onboard.danger.modes import add_obstacle, build_map
from onboard.geometry.planar import segment_clear
from onboard.mission.schema import load_scenario
from sitl_scenarios.fasttime.simulator import simulate

SCENARIO = Path(__file__).resolve().parents[1] / "sitl_scenarios" / "paper_obstacles.yaml"


@pytest.fixture(scope="module")
def flight():
    sc = load_scenario(SCENARIO)
    return sc, simulate(sc)


def _managers(sc, own: int | None):
    """The mode logic exactly as the autonomy core builds it: own path only, or (the oracle) every path."""
    return make_mode_manager(sc, sc.controller.mpc, planned=None if own is None else [own])


def _replay(sc, res, manager, own):
    """Step ``manager`` along the recorded flight; the pop-up enters the map when the flight saw it.

    Returns the final map and UAV ``own``'s commanded path speed at every step (nan in safe mode).
    """
    dz = sc.danger
    polys = sc.obstacle_polygons()
    world = build_map([p for p, o in zip(polys, sc.obstacles, strict=True) if not o.popup], dz, dz.buffer_m, sc.n_vehicles)
    popups = {o.id: p for p, o in zip(polys, sc.obstacles, strict=True) if o.popup}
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
    for ea, eb in zip(a, b, strict=True):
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

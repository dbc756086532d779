"""Metrics judge the shape against the formation the operator commanded (issue 14: ``formation square 30`` mid-flight).

A synthetic flight of paper_square: the exact 20 m square until a change at 50 s, a 20 s transition, then the
exact 30 m square.  Against the scenario's formation alone the second half is 5 m out; against the commanded one
it is exact, and the change's transition is reported and left out of the RMS.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from onboard.mission.schema import load_scenario
from sitl_scenarios.fasttime.simulator import SimResult
from sitl_scenarios.metrics import compute_metrics
from sitl_scenarios.runner import formation_changes

ROOT = Path(__file__).resolve().parents[1]


def _flight() -> tuple[object, SimResult, dict[str, float | str]]:
    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_square.yaml")
    f0 = sc.formation_model()
    change = {"mission_time_s": 50.0, "gains_version": 2, "shape": "square", "spacing_m": 30.0,
              "course_deg": sc.formation.course_deg, "speed_m_s": sc.formation.speed_m_s}
    f1 = replace(sc, formation=replace(sc.formation, spacing_m=30.0)).formation_model()
    dt = sc.controller.dt_s
    t = np.arange(0.0, 120.0 + dt / 2, dt)
    v = f0.velocity_enu_m_s()
    pos = np.empty((t.size, 4, 2))
    for k, tk in enumerate(t):
        w = float(np.clip((tk - 50.0) / 20.0, 0.0, 1.0))  # 0 before the change, 1 from 70 s on
        pos[k] = (1 - w) * f0.positions_enu_m() + w * f1.positions_enu_m() + v * tk
    err = np.array([f0.error_m(p) for p in pos])
    res = SimResult(t_s=t, position_m=pos, velocity_m_s=np.broadcast_to(v, pos.shape).copy(),
                    accel_m_s2=np.zeros_like(pos), formation_error_m=err, mpc_solved=np.ones((t.size - 1, 4), dtype=bool),
                    danger=np.zeros((t.size, 4), dtype=bool))
    return sc, res, change


def test_the_commanded_formation_is_the_reference_after_a_change() -> None:
    sc, res, change = _flight()
    plain = compute_metrics(sc, res)["formation"]
    assert not plain["formed"] and float(res.formation_error_m[-1]) > 5.0  # the file's 20 m square: never formed
    f = compute_metrics(sc, res, [change])["formation"]
    assert f["formed"] and f["formed_time_s"] == 0.0
    (c,) = f["formation_changes"]
    assert c["spacing_m"] == 30.0 and c["reformed"]
    # below 1 m (the threshold) 2.8 s before the transition ends: its last metre is in the RMS, nothing else
    assert c["reformed_time_s"] == pytest.approx(67.2, abs=0.05) and 0.0 < c["rms_error_after_reformed_m"] < 0.2
    assert f["rms_error_after_formed_m"] < 0.2 and f["max_error_after_formed_m"] < 1.0  # the transition is left out


def test_a_shape_never_reached_is_reported() -> None:
    sc, res, change = _flight()
    f = compute_metrics(sc, res, [dict(change, spacing_m=60.0)])["formation"]
    (c,) = f["formation_changes"]
    assert not c["reformed"] and "reformed_time_s" not in c


def test_the_runner_reads_the_grounds_history_in_mission_time() -> None:
    gcs = {"t_start_s": 12.0, "formation_history": [{"t_s": 62.5, "gains_version": 2, "shape": "square", "spacing_m": 30.0,
                                                     "course_deg": 90.0, "speed_m_s": 25.0},
                                                    {"t_s": 5.0, "gains_version": 3, "shape": "wedge", "spacing_m": 20.0,
                                                     "course_deg": 90.0, "speed_m_s": 25.0}]}
    got = formation_changes(gcs)
    assert [c["mission_time_s"] for c in got] == [50.5, 0.0]  # a change before the start holds from the start
    assert formation_changes({"t_start_s": None, "formation_history": gcs["formation_history"]}) == []


def test_an_operators_obstacle_is_judged_from_when_it_was_added() -> None:
    from sitl_scenarios.runner import operator_obstacle_metrics

    sc, res, _ = _flight()
    x = float(res.position_m[600, :, 0].mean())  # the fleet's centre at 60 s; the obstacle 100 m north of its track
    gcs = {"t_start_s": 10.0, "operator_obstacles": [
        {"t_s": 60.0, "map_version": 2, "corners_m": [[x, 100.0], [x + 40.0, 100.0], [x + 40.0, 140.0], [x, 140.0]]},
        {"t_s": 100.0, "map_version": 3, "corners_m": [[0.0, -5.0], [40.0, -5.0], [40.0, 5.0], [0.0, 5.0]]}]}
    first, second = operator_obstacle_metrics(sc, res, gcs)
    north = float(res.position_m[500:, :, 1].max())
    assert first["added_mission_time_s"] == 50.0 and 100.0 - north - 1e-6 <= first["min_distance_m"] <= 100.0
    assert not first["inside_buffer"]
    # the second lies where the fleet was at the start, long before it was added: not judged against that
    assert second["min_distance_m"] > 1000.0

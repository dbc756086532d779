"""Fast-time fixed-wing airframe (``uavf sim --vehicle-model fixedwing``).

The built-in vehicle's fixed-wing dynamics behind the adapter's
acceleration -> bank/pitch/thrust conversion: open-loop checks against the
coordinated-turn kinematics (turn rate a/V, the sign of the turn, the speed
change), and the closed loop against the double-integrator flight of the same
scenario.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from onboard.autopilot.fixedwing import FixedWingSettings
from onboard.mission.schema import load_scenario
from sitl_scenarios.fasttime.fixedwing import FixedWingModel, airframe_limits
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria

ROOT = Path(__file__).resolve().parents[1]


def _plane(v_enu=(25.0, 0.0)) -> FixedWingModel:
    return FixedWingModel(np.array([100.0, -50.0]), np.array(v_enu), airframe_limits(25.0, 17.9), FixedWingSettings())


def test_no_command_flies_straight_at_constant_speed() -> None:
    m = _plane((0.0, 25.0))  # northbound
    for _ in range(50):
        m.step(np.zeros(2), 0.1)
    np.testing.assert_allclose(m.position_m, [100.0, -50.0 + 125.0], atol=1e-6)
    np.testing.assert_allclose(m.velocity_m_s, [0.0, 25.0], atol=1e-9)
    assert m.altitude_m == pytest.approx(100.0)


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_lateral_command_turns_at_a_over_v_to_its_side(side: float) -> None:
    m = _plane()  # eastbound: left = north
    a = 4.0
    headings = []
    for _k in range(60):
        v = m.velocity_m_s
        left = np.array([-v[1], v[0]]) / np.linalg.norm(v)
        m.step(side * a * left, 0.1)
        headings.append(math.atan2(m.velocity_m_s[1], m.velocity_m_s[0]))
    rate = np.diff(np.unwrap(headings))[20:] / 0.1  # after the bank has settled (tau 0.3 s)
    np.testing.assert_allclose(rate, side * a / 25.0, rtol=0.02)
    assert np.linalg.norm(m.velocity_m_s) == pytest.approx(25.0, abs=1e-6)  # a coordinated turn keeps the airspeed


def test_longitudinal_command_changes_the_airspeed() -> None:
    m = _plane()
    for _ in range(20):
        m.step(np.array([1.5, 0.0]), 0.1)
    assert np.linalg.norm(m.velocity_m_s) == pytest.approx(25.0 + 1.5 * 2.0, abs=0.05)


def test_2d_only() -> None:
    with pytest.raises(ValueError, match="2-D"):
        FixedWingModel(np.zeros(3), np.array([25.0, 0.0, 0.0]), airframe_limits(25.0, 17.9), FixedWingSettings())


def test_closed_loop_obstacle_flight_matches_the_double_integrator() -> None:
    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml")
    runs = {}
    for model in ("double-integrator", "fixedwing"):
        res = simulate(sc, vehicle_model=model)
        met = compute_metrics(sc, res)
        assert all(v.passed for v in evaluate_criteria(sc, met)), (model, evaluate_criteria(sc, met))
        runs[model] = (res, met)
    (di, m_di), (fw, m_fw) = runs["double-integrator"], runs["fixedwing"]
    # the airframe's bank lag moves the tracks by metres, not tens of metres
    assert np.abs(fw.position_m - di.position_m).max() < 5.0
    for a, b in zip(m_di["obstacles"], m_fw["obstacles"], strict=True):
        assert abs(a["min_distance_m"] - b["min_distance_m"]) < 1.0
    assert abs(m_fw["formation"]["regroup_time_s"] - m_di["formation"]["regroup_time_s"]) < 3.0


def test_cli_refuses_a_3d_scenario(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "onboard.program.cli", "sim", str(ROOT / "sitl_scenarios" / "formation3d.yaml"),
                        "--out", str(tmp_path / "out"), "--vehicle-model", "fixedwing"], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 2
    assert "dimension" in p.stderr and "2-D" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()

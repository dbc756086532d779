"""The safety filter in the whole stack (fast time, the real cores): issue 11's assembly defect.

A 6-UAV wedge assembling from scattered starts passed 0.36 m apart in safe mode: the LQR/MPC
pair knows no other UAV.  The filter is the last step of every core's cycle, so the same
flights now keep ``safety.separation_min_m`` (8 m) without any scenario tuning.
"""

from __future__ import annotations

import numpy as np
import pytest

from onboard.mission.schema import Scenario, parse_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics

SEPARATION_M = 8.0


def scattered_wedge(seed: int, *, enabled: bool = True, n: int = 6, duration_s: float = 40.0) -> Scenario:
    """``n`` fixed-wing UAVs at random positions in a 300 m square, random headings within 60 deg of the course."""
    rng = np.random.default_rng(seed)
    pos: list[np.ndarray] = []
    while len(pos) < n:
        q = rng.uniform(-150.0, 150.0, 2)
        if all(np.linalg.norm(q - o) > 25.0 for o in pos):
            pos.append(q)
    vehicles = []
    for i, q in enumerate(pos):
        heading, speed = rng.uniform(-np.pi / 3, np.pi / 3), rng.uniform(20.0, 30.0)
        vehicles.append({"id": i + 1, "position_m": q.tolist(),
                         "velocity_m_s": [speed * np.cos(heading), speed * np.sin(heading)]})
    doc = {
        "name": f"scattered_wedge_{seed}", "duration_s": duration_s, "vehicles": vehicles,
        "formation": {"shape": "wedge", "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
        "limits": {"speed_min_m_s": 17.9, "speed_max_m_s": 35.7, "accel_max_m_s2": 4.9},
        "controller": {"dt_s": 0.1, "safe_mode": {"q_position": 0.001, "q_velocity": 0.05, "q_reference_velocity": 0.05,
                                                  "r_relative": 1.0, "r_reference": 1.0},
                       "mpc": {"horizon_steps": 20}},
        "safety": {"enabled": enabled, "separation_min_m": SEPARATION_M},
        "criteria": {"separation_min_m": SEPARATION_M},
    }
    return parse_scenario(doc, f"<scattered wedge {seed}>")


def _separation(sc: Scenario) -> tuple[float, dict[str, float]]:
    r = simulate(sc, ideal_link=True)
    m = compute_metrics(sc, r)
    return float(m["separation"]["min_m"]), m


def test_unfiltered_assembly_collides() -> None:
    """The defect as found: without the filter this assembly passes well inside 8 m (measured 0.37 m)."""
    sep, _ = _separation(scattered_wedge(0, enabled=False))
    assert sep < 2.0


@pytest.mark.parametrize("seed", [0, 4])
def test_filtered_assembly_keeps_the_separation(seed: int) -> None:
    sep, m = _separation(scattered_wedge(seed))
    assert sep >= SEPARATION_M, f"closest approach {sep:.2f} m"
    assert m["limits"]["samples_speed_low"] == 0  # the fixed wings turned away, none slowed below the floor


def test_a_uav_with_two_conflicts_at_the_start_shares_the_violation() -> None:
    """Campaign scene assembly-805302112: 12 UAVs; UAV 3 starts in conflict with UAVs 6 and 8 (UAV 8 20.3 m away,
    closing at 39 m/s, 0.48 s from the closest approach).  Measured: no command kept every barrier (5 slack
    steps each for UAVs 3 and 8); the least-violation command spreads the violation over both rows (quadratic
    slack penalty), and 8 m holds.  With the linear penalty the solver's vertex put it on the pair (3, 8):
    7.98 m.  Asserted here: the verdict and the 8 m."""
    from sitl_scenarios.campaign.families import make_scene
    from sitl_scenarios.campaign.score import run_scene

    rec = run_scene(make_scene("assembly", 805302112), ideal_link=True)
    assert rec["verdict"] == "pass", rec
    assert rec["separation_min_m"] >= 8.0

"""Collision avoidance by priority index (paper Section III-B-3, IV-C-2)."""

import copy

import numpy as np
import pytest
import yaml

from onboard.danger.avoidance import DangerSettings
from onboard.danger.modes import keepout_rectangle
from onboard.geometry.planar import point_in_interior
from onboard.mission.schema import load_scenario, parse_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics


def test_keepout_rectangle_geometry() -> None:
    r = keepout_rectangle(np.array([100.0, 50.0]), np.array([0.0, 20.0]), DangerSettings())
    v = r.vertices_m
    assert np.ptp(v[:, 1]) == pytest.approx(150.0) and np.ptp(v[:, 0]) == pytest.approx(50.0)
    assert v[:, 1].max() == pytest.approx(150.0) and v[:, 1].min() == pytest.approx(0.0)  # 100 m ahead, 50 m behind
    assert point_in_interior([100.0, 140.0], r) and not point_in_interior([100.0, -10.0], r)


@pytest.mark.parametrize("name,paper_separation", [("head_on", None), ("crossing", 46.6)])
def test_scenarios_keep_40_m(name, paper_separation) -> None:
    s = load_scenario(f"sitl_scenarios/{name}.yaml")
    r = simulate(s)
    m = compute_metrics(s, r)
    assert m["separation"]["min_m"] >= 40.0
    assert [c["yielding_uav"] for c in m["collision_avoidance"]] == [2]
    # UAV 1 (priority 1) never leaves its straight course; UAV 2 does
    assert np.ptp(r.position_m[:, 0, 1]) < 1.0
    assert np.ptp(r.position_m[:, 1, 0 if name == "crossing" else 1]) > 30.0
    assert m["formation"] is None


def test_yielding_rule_is_a_setting() -> None:
    doc = yaml.safe_load(open("sitl_scenarios/head_on.yaml"))
    doc = copy.deepcopy(doc)
    doc["danger"]["yielding"] = "lower_index"
    s = parse_scenario(doc, "<t>")
    r = simulate(s)
    m = compute_metrics(s, r)
    assert [c["yielding_uav"] for c in m["collision_avoidance"]] == [1]
    assert np.ptp(r.position_m[:, 1, 1]) < 1.0 and m["separation"]["min_m"] >= 40.0


def test_without_avoidance_they_would_collide() -> None:
    # the oracle: the same flight with avoidance made impossible (distance threshold 0) collides
    doc = yaml.safe_load(open("sitl_scenarios/head_on.yaml"))
    doc["danger"]["collision_distance_m"] = 0.1
    doc["vehicles"][1]["position_m"] = [1500.0, 0.5]  # closest approach 0.5 m > 0.1 m: no threat seen
    doc["safety"] = {"enabled": False}  # and no safety filter (onboard/control/safety.py) behind it
    s = parse_scenario(doc, "<t>")
    m = compute_metrics(s, simulate(s))
    assert m["separation"]["min_m"] < 5.0 and m["collision_avoidance"] == []


def test_the_safety_filter_catches_what_the_priority_box_missed() -> None:
    """The same blind head-on pass with the safety filter on: both turn right, 8 m kept."""
    doc = yaml.safe_load(open("sitl_scenarios/head_on.yaml"))
    doc["danger"]["collision_distance_m"] = 0.1
    doc["vehicles"][1]["position_m"] = [1500.0, 0.5]
    s = parse_scenario(doc, "<t>")
    m = compute_metrics(s, simulate(s))
    assert m["collision_avoidance"] == [] and m["separation"]["min_m"] >= s.safety.separation_min_m


def test_bad_yielding_value() -> None:
    from onboard.errors import ConfigError

    doc = yaml.safe_load(open("sitl_scenarios/head_on.yaml"))
    doc["danger"]["yielding"] = "politest"
    with pytest.raises(ConfigError, match="danger.yielding"):
        parse_scenario(doc, "x.yaml")

"""3-D closed loop (issue 4): cuboids, plane-of-motion planner, MPC with 3-D limits."""

import copy
import json
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.control.mpc import MpcSettings, MpcTracker, VehicleLimits
from onboard.errors import ConfigError
from onboard.mission.schema import load_scenario, parse_scenario
from onboard.program.cli import main
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria

LIM3 = VehicleLimits(8.0, 25.0, 4.9, climb_max_m_s=5.0, descent_max_m_s=4.0, altitude_min_m=5.0, altitude_max_m=200.0)


@pytest.fixture(scope="module")
def mpc3() -> MpcTracker:
    m = MpcTracker(3, 0.1, LIM3, MpcSettings(horizon_steps=15))
    m.setup()
    return m


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(az=st.floats(-math.pi, math.pi), el=st.floats(-0.15, 0.3), speed=st.floats(9.5, 21.0), alt=st.floats(20.0, 180.0),
       ref_az=st.floats(-math.pi, math.pi), ref_climb=st.floats(-20.0, 20.0), off=st.floats(-200.0, 200.0))
def test_mpc3d_constraints_over_the_horizon(mpc3, az, el, speed, alt, ref_az, ref_climb, off) -> None:
    v = speed * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    v[2] = float(np.clip(v[2], -3.5, 4.5))
    x = np.concatenate([[0.0, 0.0, alt], v])
    t = 0.1 * np.arange(1, 16)[:, None]
    rv = np.array([15 * math.cos(ref_az), 15 * math.sin(ref_az), ref_climb])
    ref = np.hstack([x[:3] + np.array([off, -off, 0.0]) + t * rv, np.tile(rv, (15, 1))])
    mpc3._v_pred = None
    r = mpc3.step(x, np.zeros(3), ref)
    assert np.linalg.norm(r.accel_m_s2) <= LIM3.accel_max_m_s2 + 2e-3
    if r.solved:
        z, u = mpc3.predict(x, np.zeros(3), mpc3.last_delta_u)
        tol = 0.005
        assert np.all(np.linalg.norm(u, axis=1) <= LIM3.accel_max_m_s2 * (1 + tol))
        spd = np.linalg.norm(z[:, 3:], axis=1)
        assert np.all(spd <= LIM3.speed_max_m_s * (1 + tol)) and np.all(spd >= LIM3.speed_min_m_s * (1 - tol))
        assert np.all(z[:, 5] <= LIM3.climb_max_m_s + 0.02) and np.all(z[:, 5] >= -LIM3.descent_max_m_s - 0.02)
        assert np.all(z[:, 2] >= LIM3.altitude_min_m - 0.02) and np.all(z[:, 2] <= LIM3.altitude_max_m + 0.02)


@pytest.mark.parametrize("name", ["cuboids_paper", "over_shorter", "around_shorter", "tunnel_gap", "formation3d"])
def test_3d_scenarios_fly_obstacle_free(name, tmp_path) -> None:
    s = load_scenario(f"sitl_scenarios/{name}.yaml")
    r = simulate(s)
    m = compute_metrics(s, r)
    bad = [v for v in evaluate_criteria(s, m) if not v.passed]
    assert not bad, bad
    assert not any(o["inside_buffer"] for o in m["obstacles"])
    assert m["altitude"]["samples_below_ground"] == 0 and m["mpc"]["fallbacks"] == 0
    zmax = m["altitude"]["observed_altitude_max_m"]
    if name == "over_shorter":
        assert zmax > 44.0  # went over the 40 m wall (+ buffer)
    if name == "around_shorter":
        assert zmax < 35.0 and np.ptp(r.position_m[:, :, 1]) > 40.0  # went around the tower, not over
    if name == "tunnel_gap":  # through the tunnel: under the roof, between the walls
        inside = (r.position_m[:, :, 0] > 400) & (r.position_m[:, :, 0] < 600)
        assert np.all(r.position_m[:, :, 2][inside] < 60.0 - 4.0) and np.all(np.abs(r.position_m[:, :, 1][inside]) < 16.0 - 4.0)


def _random_doc(seed: int, n_cub: int) -> dict:
    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < n_cub:
        x0 = rng.uniform(250, 900)
        y0 = rng.uniform(-120, 80)
        w, d, h = rng.uniform(30, 80), rng.uniform(30, 90), rng.uniform(20, 110)
        row = [x0, x0 + w, y0, y0 + d, 0.0, h]
        if all(row[0] > q[1] + 80 or q[0] > row[1] + 80 for q in rows):  # room to turn between them
            rows.append([round(v, 1) for v in row])
    return {"name": f"r{seed}", "dimension": 3, "duration_s": 85.0,
            "vehicles": [{"id": 1, "position_m": [0.0, 10.0, 35.0], "velocity_m_s": [15.0, 0.0, 0.0]},
                         {"id": 2, "position_m": [0.0, -10.0, 35.0], "velocity_m_s": [15.0, 0.0, 0.0]}],
            "formation": {"shape": "line_abreast", "spacing_m": 20.0, "speed_m_s": 15.0},
            "limits": {"speed_min_m_s": 8.0, "speed_max_m_s": 25.0, "accel_max_m_s2": 4.9},
            "space_matrix_m": rows}


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), n_cub=st.integers(1, 3))
def test_random_cuboid_fields_property(seed, n_cub) -> None:
    """Every simulated 3-D trajectory stays outside all buffered cuboids and above the ground; limits hold."""
    s = parse_scenario(_random_doc(seed, n_cub), "<random>")
    m = compute_metrics(s, simulate(s))
    assert not any(o["inside_buffer"] for o in m["obstacles"]), m["obstacles"]
    a = m["altitude"]
    assert a["samples_below_ground"] == 0 and a["samples_altitude_low"] == 0
    assert a["samples_climb_high"] == 0 and a["samples_descent_high"] == 0
    lim = m["limits"]
    assert lim["samples_speed_low"] == lim["samples_speed_high"] == lim["samples_accel_high"] == 0


BAD3 = [
    ("space_matrix_m", [[0, 10, 0, 10, 0]], "space_matrix_m[0]"),
    ("space_matrix_m", [[10, 0, 0, 10, 0, 10]], "space_matrix_m[0]"),
    ("space_matrix_m", [[0, 10, 0, 10, 0, float("nan")]], "space_matrix_m[0]"),
    ("vehicles.0.position_m", [0.0, 10.0], "vehicles[0].position_m"),
    ("vehicles.0.position_m", [0.0, 10.0, 2.0], "vehicles[0].position_m"),
    ("vehicles.0.position_m", [320.0, 0.0, 30.0], "vehicles[0].position_m"),  # inside the first cuboid
]


@pytest.mark.parametrize("path,value,key", BAD3)
def test_bad_3d_input_names_the_row(path, value, key) -> None:
    doc = yaml.safe_load(open("sitl_scenarios/cuboids_paper.yaml"))
    doc = copy.deepcopy(doc)
    if path == "space_matrix_m":
        doc["space_matrix_m"] = value
    else:
        doc["vehicles"][0]["position_m"] = value
    with pytest.raises(ConfigError) as ei:
        parse_scenario(doc, "c.yaml")
    assert ei.value.key == key


def test_space_matrix_only_in_3d(square_doc) -> None:
    square_doc["space_matrix_m"] = [[0, 10, 0, 10, 0, 10]]
    with pytest.raises(ConfigError, match="space_matrix_m"):
        parse_scenario(square_doc, "x.yaml")


def test_uavf_plan_3d(capsys) -> None:
    assert main(["plan", "sitl_scenarios/over_shorter.yaml", "--to", "800,0,30"]) == 0
    out = json.loads(capsys.readouterr().out)
    w = np.array(out["waypoints_m"])
    assert out["status"] == "ok" and w.shape[1] == 3 and w[:, 2].max() >= 44.0 - 1e-6
    assert main(["plan", "sitl_scenarios/around_shorter.yaml", "--to", "420,0,20"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "target_blocked" and "space_matrix_m[0]" in out["detail"]
    assert main(["plan", "sitl_scenarios/around_shorter.yaml", "--to", "800,0,-5"]) == 1
    assert json.loads(capsys.readouterr().out)["status"] in ("below_ground", "target_blocked")
    assert main(["plan", "sitl_scenarios/around_shorter.yaml", "--from", "0,0"]) == 2
    assert "X,Y,Z" in capsys.readouterr().err

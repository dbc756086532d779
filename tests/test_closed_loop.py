"""Closed-loop convergence of the whole safe-mode stack (fast-time simulation)."""

import copy
import math

import numpy as np
import pytest

from onboard.mission.schema import load_scenario, parse_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria


def _fleet_doc(n: int, shape: str, spacing: float = 25.0, course_deg: float = 90.0, duration: float = 70.0) -> dict:
    rng = np.random.default_rng(n * 31 + len(shape))
    vehicles = []
    for i in range(n):
        pos = [float(rng.uniform(-120, 120)), float(rng.uniform(-120, 120))]
        ang = math.radians(course_deg) + rng.uniform(-0.3, 0.3)
        vehicles.append({"id": i + 1, "position_m": pos, "velocity_m_s": [25 * math.sin(ang), 25 * math.cos(ang)]})
    doc = {"name": f"{shape}-{n}", "duration_s": duration, "vehicles": vehicles,
           "formation": {"shape": shape, "spacing_m": spacing, "course_deg": course_deg, "speed_m_s": 25.0}}
    if shape == "custom":
        doc["formation"]["offsets_m"] = [[-10.0 * i, 15.0 * (i % 3)] for i in range(n)]
    return doc


def _check_converged(doc: dict) -> dict:
    s = parse_scenario(doc, "<test>")
    r = simulate(s)
    m = compute_metrics(s, r)
    assert m["formation"]["formed"], f"never formed; final error {m['final_error_m']:.2f} m"
    assert m["final_error_m"] < 0.05
    assert m["mpc"]["fallbacks"] == 0, m["mpc"]["fallback_reasons"]
    lim = m["limits"]
    assert lim["samples_speed_low"] == lim["samples_speed_high"] == lim["samples_accel_high"] == 0
    v = r.velocity_m_s[-1]
    np.testing.assert_allclose(v, np.tile(s.formation_model().velocity_enu_m_s(), (s.n_vehicles, 1)), atol=0.05)
    return m


@pytest.mark.parametrize("n", [2, 4, 8])
def test_converges_for_fleet_sizes(n: int) -> None:
    _check_converged(_fleet_doc(n, "line_abreast" if n != 4 else "square"))


@pytest.mark.parametrize("shape", ["square", "line_abreast", "in_trail", "wedge", "custom"])
def test_converges_for_each_shape(shape: str) -> None:
    _check_converged(_fleet_doc(4 if shape == "square" else 5, shape, course_deg=30.0))


def test_paper_square_acceptance() -> None:
    s = load_scenario("sitl_scenarios/paper_square.yaml")
    r = simulate(s)
    m = compute_metrics(s, r)
    f = m["formation"]
    assert f["formed"] and f["rms_error_after_formed_m"] <= 0.5
    assert 200.0 < f["formed_x_m"] < 1500.0  # paper: the square forms by x ~ 1000 m
    assert all(v.passed for v in evaluate_criteria(s, m))
    assert m["mpc"]["fallbacks"] == 0


def test_deterministic(square_doc: dict) -> None:
    d = copy.deepcopy(square_doc)
    d["duration_s"] = 10.0
    a = simulate(parse_scenario(d, "<a>"))
    b = simulate(parse_scenario(d, "<b>"))
    np.testing.assert_array_equal(a.position_m, b.position_m)
    np.testing.assert_array_equal(a.accel_m_s2, b.accel_m_s2)


def test_formed_ignores_short_glitches_only() -> None:
    from sitl_scenarios.metrics import _settled_index

    err = np.array([5.0, 3.0, 0.5, 0.4, 2.0, 2.0, 0.3, 0.2, 0.1])
    assert _settled_index(err, 1.0) == 6  # strict
    assert _settled_index(err, 1.0, glitch_samples=2) == 2  # a 2-sample glitch is ignored
    assert _settled_index(err, 1.0, glitch_samples=1) == 6  # a longer one is not
    assert _settled_index(np.array([0.5, 0.5, 3.0]), 1.0, glitch_samples=2) is None  # a final excursion counts

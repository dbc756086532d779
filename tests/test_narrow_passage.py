"""Narrow passage (paper Section IV-C-1): the formation breaks and passes single file."""

import numpy as np

from onboard.mission.schema import load_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria


def test_single_file_through_the_gap_then_regroup() -> None:
    s = load_scenario("sitl_scenarios/narrow_passage.yaml")
    r = simulate(s)
    m = compute_metrics(s, r)
    assert all(v.passed for v in evaluate_criteria(s, m)), [v for v in evaluate_criteria(s, m) if not v.passed]
    assert {e["uav"] for e in m["single_file"]} >= {2, 3, 4}  # every UAV but the innermost lane joins
    # each UAV crosses the middle of the walls (x = 1600 m) inside the 24 m gap, one after another
    times = []
    for i in range(4):
        k = int(np.argmax(r.position_m[:, i, 0] >= 1600.0))
        assert abs(r.position_m[k, i, 1]) < 12.0 - 4.0
        times.append(r.t_s[k])
    gaps = np.diff(np.sort(times))
    assert np.all(gaps * 20.0 >= 8.0)  # at >= 20 m/s, >= 8 m apart in trail
    assert m["formation"]["regrouped"]

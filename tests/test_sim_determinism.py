"""``uavf sim`` is deterministic for a seed: the same impaired links give the same flight, byte for byte."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from onboard.mission.schema import parse_scenario
from sitl_scenarios.fasttime.simulator import simulate
from sitl_scenarios.serial_link import LinkSettings

ROOT = Path(__file__).resolve().parents[1]
#: lossy enough that frames are lost and corrupted every few seconds
LINK = LinkSettings(latency_s=0.02, loss_prob=2e-4, ber=2e-6)


def _square(duration_s: float = 25.0):  # type: ignore[no-untyped-def]  # returns a Scenario
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "paper_square.yaml").read_text())
    doc["duration_s"] = duration_s
    return parse_scenario(doc, "<square>")


def test_same_seed_same_flight_and_link_counters() -> None:
    sc = _square()
    a, b = simulate(sc, link=LINK, seed=7), simulate(sc, link=LINK, seed=7)
    assert np.array_equal(a.position_m, b.position_m) and np.array_equal(a.accel_m_s2, b.accel_m_s2)
    assert a.link == b.link and a.startup_s == b.startup_s
    lost = sum(u["ground_to_air"]["dropped"] + u["air_to_ground"]["dropped"] for u in a.link.values())
    assert lost > 0  # the impairments did something


def test_another_seed_another_flight() -> None:
    sc = _square()
    a, c = simulate(sc, link=LINK, seed=7), simulate(sc, link=LINK, seed=8)
    assert a.link != c.link
    assert not np.array_equal(a.position_m, c.position_m)

"""Pure parts of ``uavf run``'s report (no processes)."""

from __future__ import annotations

from pathlib import Path

from onboard.mission.schema import load_scenario
from sitl_scenarios.runner import popups_seen

ROOT = Path(__file__).resolve().parents[1]


def test_popups_seen_takes_the_earliest_report_of_each_popup_only() -> None:
    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_obstacles.yaml")  # D is the pop-up; ids 1..4
    reports = {
        1: [{"id": "D", "seq": 1, "t_s": 80.5}],
        2: [{"id": "D", "seq": 1, "t_s": 79.9}, {"id": "A", "seq": 2, "t_s": 50.0}],  # A is known: not a pop-up
        3: [],
        4: [{"id": "D", "seq": 1, "t_s": 1e6}],  # past the report's grid: left out
    }
    assert popups_seen(sc, reports, n_samples=1701) == [("D", 79.9, 1)]
    assert popups_seen(sc, {1: []}, n_samples=1701) == []

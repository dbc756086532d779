"""Pure parts of ``uavf run``'s report (no processes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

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


def test_fleet_track_keeps_every_grid_instant_whatever_the_cycle_phase(tmp_path: Path) -> None:
    """States stamped near 50 ms past the grid (jittering both ways) fill every 0.1 s instant once."""
    import struct

    from onboard.link.codec import MavCodec
    from onboard.link.keys import SigningKey
    from sitl_scenarios.process_run import fleet_track

    paths = {}
    for sid, phase in ((1, 0.049), (2, 0.051)):
        codec = MavCodec(sid, 191, SigningKey(bytes(range(32))), link_id=sid, clock=lambda: 1.7e9)
        rec = b""
        for k in range(1, 60):
            t = k * 0.1 + phase + (0.002 if k % 2 else -0.002)
            frame = codec.encode(codec.mav.uavf_state_enu_encode(int(round(t * 1000)), sid, 25.0 * t, 10.0 * sid, 0.0,
                                                                  25.0, 0.0, 0.0))
            rec += struct.pack(">Q", int((1.7e9 + t) * 1e6)) + frame
        paths[sid] = tmp_path / f"gcs_link{sid}.tlog"
        paths[sid].write_bytes(rec)
    t, st = fleet_track(paths, [1, 2])
    assert np.allclose(np.diff(t), 0.1) and len(t) == 58  # 0.2 .. 5.9 s: no instant lost, none doubled
    assert np.allclose(st[:, :, 0], 25.0 * t[:, None], atol=1e-3)  # moved to the instant with its velocity

"""Pure parts of ``uavf run``'s report (no processes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard.mission.schema import load_scenario
from sitl_scenarios.runner import load_run_scenario, popups_seen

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


def _onboard_doc(t_unsolved: list[float], n_rows: int, reasons: dict[str, int], **counters: float) -> dict[str, object]:
    cols = ["t_s", "x0", "x1", "x2", "x3", "a0", "a1", "danger", "mpc_solved", "mpc_iterations"]
    rows = []
    for k in range(n_rows):
        t = 0.1 * k + 0.0002
        solved = 0.0 if any(abs(t - u) < 1e-6 for u in t_unsolved) else 1.0
        rows.append([t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, solved, 1.0])
    return {"trajectory_columns": cols, "trajectory": rows, "mpc_fallbacks": len(t_unsolved),
            "mpc_fallback_reasons": reasons, **counters}


def test_mpc_metrics_count_every_onboard_fallback_even_before_record_from_s() -> None:
    """Issue 16: metrics.json said 0 where the onboard files counted 3-6 each in the first 0.3 s (before
    record_from_s = 3 s, outside the report's window).  The section is the sum of the onboard counters."""
    from sitl_scenarios.runner import mpc_metrics_from_onboard, safety_from_onboard

    onboard = {
        1: _onboard_doc([0.0002, 0.1002, 0.2002], 250, {"QP not solved: primal infeasible": 3}, mpc_inexact=1),
        2: _onboard_doc([], 250, {}),
        3: _onboard_doc([0.0002, 12.3002], 240, {"QP not solved: primal infeasible": 1, "max iterations": 1},
                        safety_interventions=7, mpc_slack_steps=2, mpc_slack_max_m=0.25),
    }
    m = mpc_metrics_from_onboard(onboard, {"steps": 660, "solved": 660, "fallbacks": 0}, record_from_s=3.0)
    assert m["fallbacks"] == 5 and m["steps"] == 740 and m["solved"] == 735 and m["inexact"] == 1
    assert m["fallback_reasons"] == {"QP not solved: primal infeasible": 4, "max iterations": 1}
    assert m["per_uav"]["1"]["fallbacks"] == 3 and m["per_uav"]["2"]["fallbacks"] == 0
    assert m["per_uav"]["1"]["first_fallback_s"] == pytest.approx(0.0002)
    assert m["per_uav"]["1"]["last_fallback_s"] == pytest.approx(0.2002)
    assert m["per_uav"]["2"]["first_fallback_s"] is None
    assert m["per_uav"]["3"]["last_fallback_s"] == pytest.approx(12.3002) and m["per_uav"]["3"]["steps"] == 240
    assert m["recorded_window"] == {"from_s": 3.0, "steps": 660, "fallbacks": 0}  # the old, resampled count
    s = safety_from_onboard(onboard)
    assert s[3] == {"interventions": 7, "slack_steps": 0, "mpc_slack_steps": 2, "mpc_slack_max_m": 0.25,
                    "stream_reengagements": 0}
    assert s[1]["interventions"] == 0 and list(s) == [1, 2, 3]


def test_instance_homes_are_the_start_positions_about_the_runners_origin() -> None:
    """Oracle: the WGS-84 radii of curvature at the origin's height (metres per degree, right to far below a
    millimetre over tens of metres), and the way back through geodetic_to_enu."""
    import math

    from onboard.autopilot.frames import geodetic_to_enu
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.runner import instance_homes

    sc = load_run_scenario(ROOT / "sitl_scenarios" / "copter_square.yaml")[0]
    homes = instance_homes(sc)
    assert [(h.uav, h.instance, h.sysid) for h in homes] == [(v.id, i, i + 1) for i, v in enumerate(sc.vehicles)]
    a, e2 = 6378137.0, 6.69437999014e-3
    lat0 = math.radians(DEFAULT_ORIGIN.lat_deg)
    w = math.sqrt(1 - e2 * math.sin(lat0) ** 2)
    h0 = DEFAULT_ORIGIN.alt_m  # the origin's ground plane is 488 m above the ellipsoid: radii + h0
    m_per_deg_lat = math.radians(1) * (a * (1 - e2) / w**3 + h0)
    m_per_deg_lon = math.radians(1) * (a / w + h0) * math.cos(lat0)
    for h, v in zip(homes, sc.vehicles, strict=True):
        assert (h.east_m, h.north_m) == (v.position_m[0], v.position_m[1])
        assert (h.lat_deg - DEFAULT_ORIGIN.lat_deg) * m_per_deg_lat == pytest.approx(v.position_m[1], abs=1e-3)
        assert (h.lon_deg - DEFAULT_ORIGIN.lon_deg) * m_per_deg_lon == pytest.approx(v.position_m[0], abs=1e-3)
        np.testing.assert_allclose(geodetic_to_enu(h.lat_deg, h.lon_deg, h.alt_m, DEFAULT_ORIGIN),
                                   [v.position_m[0], v.position_m[1], 0.0], atol=1e-6)
        assert h.alt_m == pytest.approx(DEFAULT_ORIGIN.alt_m, abs=0.01)
        assert h.heading_deg == pytest.approx(90.0)  # the start velocity points east
    assert homes[0].ardupilot_home == f"{homes[0].lat_deg:.8f},{homes[0].lon_deg:.8f},{homes[0].alt_m:.2f},90"
    # four different homes: the copters do not take off on top of each other
    assert len({(round(h.lat_deg, 7), round(h.lon_deg, 7)) for h in homes}) == 4


def test_print_homes_starts_nothing_and_gives_one_directory_and_home_per_instance(tmp_path: Path) -> None:
    import subprocess
    import sys

    from sitl_scenarios.runner import instance_homes

    sc = load_run_scenario(ROOT / "sitl_scenarios" / "copter_square.yaml")[0]
    homes = instance_homes(sc)
    cmd = [sys.executable, "-m", "onboard.program.cli", "run", "sitl_scenarios/copter_square.yaml", "--print-homes"]
    p = subprocess.run(cmd + ["--profile", "ardupilot-copter"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    sitl = [ln for ln in p.stdout.splitlines() if "arducopter" in ln and not ln.startswith("#")]
    assert len(sitl) == 4
    for h, ln in zip(homes, sitl, strict=True):
        assert f"cd sitl/{h.instance} " in ln and f" -I{h.instance} --sysid {h.sysid} " in ln
        assert f"--home {h.ardupilot_home} " in ln and "--defaults " in ln
    run = [ln for ln in p.stdout.splitlines() if ln.startswith("uavf run ")]
    assert len(run) == 1 and run[0].count("--autopilot tcp:127.0.0.1:57") == 4 and "--profile ardupilot-copter" in run[0]
    p = subprocess.run(cmd + ["--profile", "px4-copter"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    px4 = [ln for ln in p.stdout.splitlines() if "PX4_HOME_LAT" in ln]
    assert len(px4) == 4 and all(f"PX4_HOME_LAT={h.lat_deg:.8f} PX4_HOME_LON={h.lon_deg:.8f}" in ln and
                                 f" -i {h.instance} " in ln for h, ln in zip(homes, px4, strict=True))
    assert not list(tmp_path.iterdir()) and not (ROOT / "out" / "sitl").exists()
    # without --print-homes the report directory is still required (exit 2, nothing started)
    p = subprocess.run(cmd[:-1], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--out" in p.stderr

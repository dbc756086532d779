"""``uavf onboard --serial-device tlog:FILE``: a recorded ground link drives the onboard program deterministically."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from onboard.link.replay import read_tlog
from onboard.mission.schema import load_scenario
from sitl_scenarios.fasttime.simulator import SIM_EPOCH_UNIX_S, simulate

ROOT = Path(__file__).resolve().parents[1]


def _frames(data: bytes) -> list[bytes]:
    """Split a MAVLink 2 byte stream into frames."""
    out, i = [], 0
    while i < len(data):
        assert data[i] == 0xFD
        n, signed = data[i + 1], data[i + 2] & 1
        size = 12 + n + (13 if signed else 0)
        out.append(data[i : i + size])
        i += size
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """UAV 1's ground link of a 20 s fast-time paper_square flight, written as a .tlog."""
    d = tmp_path_factory.mktemp("replay")
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "paper_square.yaml").read_text())
    doc["duration_s"] = 20.0
    mission = d / "mission.yaml"
    mission.write_text(yaml.safe_dump(doc))
    trace: dict[int, dict[str, Any]] = {}
    simulate(load_scenario(mission), trace=trace)
    tlog = d / "uav1.tlog"
    with open(tlog, "wb") as f:
        for t, chunk in trace[1]["rx"]:
            for fr in _frames(chunk):
                f.write(struct.pack(">Q", int((SIM_EPOCH_UNIX_S + t) * 1e6)) + fr)
    key = d / "link.key"
    key.write_bytes(trace[1]["key"])
    key.chmod(0o600)
    return {"mission": mission, "tlog": tlog, "key": key, "dir": d}


def _replay(rec: dict[str, Any], out: Path, tlog: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "onboard.program.cli", "onboard", "--serial-device", f"tlog:{tlog or rec['tlog']}",
         "--system-id", "1", "--mission-file", str(rec["mission"]), "--key-file", str(rec["key"]), "--log-dir", str(out),
         "--autopilot", "direct"], cwd=ROOT, capture_output=True, text=True, timeout=240)


def test_the_recording_is_a_tlog_pymavlink_reads(recording: dict[str, Any]) -> None:
    from pymavlink import mavutil

    frames = read_tlog(recording["tlog"])
    assert len(frames) > 300
    m = mavutil.mavlink_connection(str(recording["tlog"]), dialect=None)
    n = 0
    while m.recv_msg() is not None:
        n += 1
    assert n > 0


def test_replay_is_deterministic_and_flies_the_mission(recording: dict[str, Any], tmp_path: Path) -> None:
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        p = _replay(recording, out)
        assert p.returncode == 0, p.stderr[-2000:]
        runs.append(json.loads((out / "uav1_metrics.json").read_text()))
    a, b = runs
    assert a["map_version"] == 1 and a["gains_version"] == 1  # map and gains came from the recording
    assert a["t_start_s"] is not None  # so did MISSION_START
    assert len(a["trajectory"]) > 150  # it flew (20 s at 10 Hz, minus the start-up)
    assert a["link"]["bad_signature"] == 0 and a["link"]["replayed"] == 0  # signatures checked on the replay clock
    assert a["trajectory"] == b["trajectory"] and a["events"] == b["events"]


def test_a_broken_tlog_is_a_one_line_error(recording: dict[str, Any], tmp_path: Path) -> None:
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(recording["tlog"].read_bytes()[:1000] + b"\x00garbage")
    p = _replay(recording, tmp_path / "out", bad)
    assert p.returncode == 2
    assert "bad.tlog" in p.stderr and "Traceback" not in p.stderr

"""``uavf onboard --serial-device tlog:FILE``: a recorded ground link drives the onboard program deterministically."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from onboard.link.replay import read_tlog
from onboard.mission.schema import load_scenario
from onboard.program.records import load_uav_metrics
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
    assert len(frames) > 200  # 20 s of relayed neighbour states (one UAVF_STATE_BATCH a period), map, gains, heartbeats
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
        runs.append(load_uav_metrics(out / "uav1_metrics.json"))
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


# ------------------------------------------------------------------ issue 12, defect 8: tlogs never lost
def _heartbeats(path: Path) -> int:
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    n = 0
    while m.recv_match(type="HEARTBEAT") is not None:
        n += 1
    return n


def _codec_with(tlog: Any) -> Any:
    from onboard.link.codec import MavCodec
    from onboard.link.keys import SigningKey

    return MavCodec(255, 190, SigningKey(bytes(range(1, 33))), link_id=1, tlog=tlog)


def test_a_restart_appends_to_the_tlog_instead_of_overwriting_it(tmp_path: Path) -> None:
    from onboard.link.tlog import TlogWriter

    p = tmp_path / "gcs_link1.tlog"
    for run in range(2):  # the program, then the same program restarted
        with TlogWriter(p) as tlog:
            g = _codec_with(tlog)
            for _ in range(3 + run):
                g.encode(g.mav.heartbeat_encode(6, 8, 0, 0, 4))
    assert _heartbeats(p) == 7  # pymavlink reads both runs' records


def test_tlog_records_reach_the_os_within_the_flush_period(tmp_path: Path) -> None:
    from onboard.link.tlog import FLUSH_PERIOD_S, TlogWriter

    now = [0.0]
    p = tmp_path / "uav1.tlog"
    tlog = TlogWriter(p, monotonic=lambda: now[0])
    g = _codec_with(tlog)
    g.encode(g.mav.heartbeat_encode(6, 8, 0, 0, 4))
    now[0] = FLUSH_PERIOD_S  # no further frame: the driver's poll every loop turn flushes
    tlog.poll()
    assert _heartbeats(p) == 1  # on disk before close (a SIGKILL now loses nothing)
    now[0] += 0.01
    g.encode(g.mav.heartbeat_encode(6, 8, 0, 0, 4))
    tlog.poll()
    assert p.stat().st_size == len(p.read_bytes())
    tlog.close()
    assert _heartbeats(p) == 2
    assert FLUSH_PERIOD_S <= 0.25  # the documented bound: at most 0.5 s lost, with a poll every loop turn


_KILLED_WRITER = """
import sys, time
from onboard.link.codec import MavCodec
from onboard.link.keys import SigningKey
from onboard.link.tlog import TlogWriter
tlog = TlogWriter(sys.argv[1])
g = MavCodec(255, 190, SigningKey(bytes(range(1, 33))), link_id=1, tlog=tlog)
n = 0
while True:
    g.encode(g.mav.heartbeat_encode(6, 8, 0, n, 4))
    tlog.poll()
    n += 1
    if n == 300:
        print("ready", flush=True)
    time.sleep(0.002)
"""


def test_a_killed_writer_leaves_whole_records_pymavlink_reads(tmp_path: Path) -> None:
    import signal

    p = tmp_path / "uav1.tlog"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(p)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    records = read_tlog(p)  # raises on a torn record
    # at most 0.25 s of frames (<= 125 at one per 2 ms or slower) are still buffered when it dies
    assert len(records) >= 300 - 125
    assert _heartbeats(p) == len(records)

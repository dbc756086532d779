"""``rtl 2`` from ``uavf console --cmd`` during a real ``uavf run`` (issue 14): every part a separate process.

copter_square (the copters' mission: 5 m/s, the 5 m square) for 90 s with built-in ArduCopter vehicles at
``--speedup 2`` (SPEEDUP): once the mission runs, the console sends ``rtl 2``; its reply says UAV 2 acknowledged it.
Afterwards the vehicle's own tlog shows what the autopilot did (HEARTBEAT custom_mode GUIDED 4 -> RTL 6 ->
LAND 9, then disarmed), the report's trajectory has UAV 2 back at its start position and stopped, the other
three still flying east at the formation's speed and at three corners of the square, and UAV 2's onboard
events name the confirmed mode.

(It flew paper_square before, a fixed-wing mission at 25 m/s with a 17.9 m/s speed floor: the adapter clipped
the copters' references to 12 m/s, and under load UAV 1 weaved at +-8 m/s north and slowed below 8 m/s east.)
"""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

#: The processes' clock factor.  Every wall-clock delay of a loaded machine is this many times longer in mission time:
#: at 4, beside one CPU-bound process, the loops' late cycles (50 ms wall, 0.2 mission s) swung the three copters
#: +-1 m along the track (their own tlogs' positions against time_boot_ms: residual 0.34 m rms, 1.07 m at most;
#: idle 0.08 m), and the 5 m square's diagonal read 6.2 m; at 2 the same delays are half as long in mission time.
SPEEDUP = 2
#: mission time from which the console sends ``rtl 2``, s (it lands later by the console's start-up)
RTL_AFTER_S = 20.0
#: mission seconds from UAV 2's first westward cycle (its RTL under way) after which the other three must
#: fly the square's three corners again (measured: back within 8-10.4 s, idle and beside four CPU hogs)
SETTLE_S = 15.0


def _operator(out: Path, proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[str, str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for log in out.parent.glob(f".{out.name}.run-*/logs/runner.log"):
            m = re.search(r"--gcs (\S+) --token-file (\S+)", log.read_text())
            if m:
                return m.group(1), m.group(2)
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("uavf run did not log its operator port")


def _started(gcs: str, token: str, mission_s: float, timeout_s: float = 60.0) -> None:
    """Wait (bounded, wall) until every UAV started and the mission time is ``mission_s`` or more."""
    from groundstation.console.client import UdpGroundClient

    client = UdpGroundClient.open(gcs, token, timeout_s=1.0)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            snap = client.request("snapshot").get("snapshot") or {}
            uavs = snap.get("uavs") or []
            t = snap.get("mission_time_s")
            if uavs and all(u.get("started") for u in uavs) and t is not None and t >= mission_s:
                return
        except Exception:  # noqa: BLE001 - the ground station is starting
            pass
        time.sleep(0.2)
    raise AssertionError(f"the mission did not start and reach {mission_s:g} s")


def test_console_rtl_takes_one_copter_home_and_lands_it(tmp_path: Path) -> None:
    out = tmp_path / "copter_square"
    run = subprocess.Popen(UAVF + ["run", str(ROOT / "sitl_scenarios" / "copter_square.yaml"), "--out", str(out),
                                   "--no-plots", "--speedup", str(SPEEDUP), "--duration-s", "90", "--personality", "ardupilot",
                                   "--airframe", "multicopter"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        gcs, token = _operator(out, run)
        _started(gcs, token, RTL_AFTER_S)  # UAV 2 about 100 m east of its home
        reply = subprocess.run(UAVF + ["console", "--gcs", gcs, "--token-file", token, "--cmd", "rtl 2"], cwd=ROOT,
                               capture_output=True, text=True, timeout=60)
        assert reply.returncode == 0, reply.stdout + reply.stderr
        assert "sent MAV_CMD_NAV_RETURN_TO_LAUNCH" in reply.stdout and "acknowledged by 2" in reply.stdout, reply.stdout
        run.communicate(timeout=240)
    finally:
        if run.poll() is None:
            run.terminate()
            run.communicate(timeout=30)
    # the autopilot's own record: GUIDED, then RTL, then LAND, then disarmed on the ground
    tlog = mavutil.mavlink_connection(str(out / "tlogs" / "vehicle2.tlog"), dialect="ardupilotmega")
    modes: list[tuple[int, bool]] = []
    while (msg := tlog.recv_match(type="HEARTBEAT")) is not None:
        if msg.get_srcSystem() == 2:
            key = (int(msg.custom_mode), bool(msg.base_mode & 128))
            if not modes or modes[-1] != key:
                modes.append(key)
    assert modes[-3:] == [(6, True), (9, True), (9, False)], modes
    # the report: UAV 2 home (its start position) and stopped; the others far east, still at the formation's speed
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    last = {int(r["uav"]): r for r in rows}
    home = (-10.0, -5.0)
    p2 = (float(last[2]["east_m"]), float(last[2]["north_m"]))
    assert math.dist(p2, home) < 2.0 and math.hypot(float(last[2]["vel_east_m_s"]), float(last[2]["vel_north_m_s"])) < 0.3
    # when UAV 2's RTL took effect, on the mission clock: its first cycle flying west after the RTL was sent
    # (the console's start-up sets when that is: 24.6 s idle, 35.5 s beside four CPU hogs)
    t_west = min(float(r["t_s"]) for r in rows
                 if int(r["uav"]) == 2 and float(r["t_s"]) >= RTL_AFTER_S and float(r["vel_east_m_s"]) < 0.0)
    t_settled = t_west + SETTLE_S
    assert t_settled <= 70.0, f"UAV 2 turned home only at {t_west:.1f} s: too late to judge the others"
    t_late = max(60.0, t_settled)
    for u in (1, 3, 4):
        assert float(last[u]["east_m"]) > 350.0, last[u]
        # 60 s (or once settled) to 85 s (the last cycles are the shutdown's): east at the formation's 5 m/s, the
        # distance flown over the time (a velocity sample of a loaded real-time run jitters by +-0.6 m/s; the
        # flight does not); 8 of the 10 cycles per second at least
        late = [r for r in rows if int(r["uav"]) == u and t_late <= float(r["t_s"]) <= 85.0]
        assert len(late) > 8.0 * (85.0 - t_late)
        a, b = late[0], late[-1]
        span_s = float(b["t_s"]) - float(a["t_s"])
        assert abs((float(b["east_m"]) - float(a["east_m"])) / span_s - 5.0) < 0.1, (a, b)
        assert abs(float(b["north_m"]) - float(a["north_m"])) < 1.0, (a, b)
        north = [float(r["north_m"]) for r in late]  # no weave (the paper_square flight swung +-15 m): a straight track
        assert max(north) - min(north) < 1.0, (min(north), max(north))
    # from SETTLE_S after UAV 2 turned home: three corners of the 5 m square, whatever UAV 2 did
    by_t: dict[str, dict[int, tuple[float, float]]] = {}
    for r in rows:
        by_t.setdefault(r["t_s"], {})[int(r["uav"])] = (float(r["east_m"]), float(r["north_m"]))
    want = sorted([5.0, 5.0, 5.0 * math.sqrt(2.0)])
    checked = 0
    for t, p in by_t.items():
        if float(t) >= t_settled and all(u in p for u in (1, 3, 4)):
            d = sorted(math.dist(p[a], p[b]) for a, b in ((1, 3), (1, 4), (3, 4)))
            assert max(abs(x - y) for x, y in zip(d, want, strict=True)) < 1.0, (t, d)
            checked += 1
    assert checked > 100
    events = json.loads((out / "processes" / "uav2_metrics.json").read_text())["events"]
    assert any(e["text"] == "flight mode RTL" for e in events)

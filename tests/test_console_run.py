"""``uavf console`` during a real ``uavf run`` of paper_square (issue 14 acceptance), every part a real process.

One flight (``--speedup 2``: at 3, with the console and MAVProxy beside the 30 processes on two shared cores,
an onboard loop stalled once and its UAV went to hold, the full 120 s) and, while it flies:

* the console's terminal UI in tmux, driven as a person would (``send-keys`` to type, ``capture-pane``
  to read): it adds an obstacle ahead of the formation and changes the spacing to 30 m, confirming in
  the dialog, then saves the map;
* ``uavf console --cmd`` against the same ground station: bad input (exit 2, nothing sent), ``status``;
* the real MAVProxy (from PyPI, ``--daemon --non-interactive``) on the console's ``--out``: its tlog holds
  every UAV's HEARTBEAT and GLOBAL_POSITION_INT under the UAV's own system id.

Afterwards the run's report shows both changes: the ground's tlogs carry map v2 and gains v2, the
trajectories keep out of the obstacle and end in a 30 m square, and ``uavf run`` printed its status lines.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.console.client import UdpGroundClient
from sitl_scenarios.process_run import read_tlog

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]
TMUX = shutil.which("tmux")
SPEEDUP = 2
#: the flight (mission s): the 30 m square reformed at 86 s idle (85 s again on 2026-12-17) and at 118 s beside four
#: CPU hogs (the stream re-engagements and stale neighbour cycles of a loaded machine), so 120 s left it 2 s; a
#: fresh-clone CI run had not reformed by 150 s; the last 10 s are judged
DURATION_S = 200.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _operator(out: Path, proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[str, str]:
    """The run's operator port and token file, from its runner log."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for log in out.parent.glob(f".{out.name}.run-*/logs/runner.log"):
            m = re.search(r"--gcs (\S+) --token-file (\S+)", log.read_text())
            if m:
                return m.group(1), m.group(2)
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("uavf run did not log its operator port")


def _snapshot(client: UdpGroundClient) -> dict[str, Any]:
    for _ in range(20):
        try:
            snap = client.request("snapshot").get("snapshot")
            if isinstance(snap, dict):
                return snap
        except Exception:  # noqa: BLE001 - the ground station is starting
            time.sleep(0.5)
    raise AssertionError("no snapshot from the ground station")


class Tmux:
    """One detached tmux session of a fixed size."""

    def __init__(self, name: str, command: list[str], columns: int = 200, rows: int = 50) -> None:
        assert TMUX is not None
        self.name = name
        # COLUMNS/LINES from the environment would override the pane's size in textual
        subprocess.run([TMUX, "new-session", "-d", "-s", name, "-x", str(columns), "-y", str(rows),
                        "env -u COLUMNS -u LINES TERM=xterm-256color " + " ".join(command)], check=True)
        subprocess.run([TMUX, "resize-window", "-t", name, "-x", str(columns), "-y", str(rows)], capture_output=True)

    def keys(self, *keys: str) -> None:
        subprocess.run([TMUX, "send-keys", "-t", self.name, *keys], check=True)

    def type(self, text: str) -> None:
        subprocess.run([TMUX, "send-keys", "-t", self.name, "-l", text], check=True)
        self.keys("Enter")

    def screen(self) -> str:
        r = subprocess.run([TMUX, "capture-pane", "-p", "-t", self.name], capture_output=True, text=True)
        return r.stdout

    def wait_for(self, text: str, timeout_s: float = 30.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            s = self.screen()
            if text in s:
                return s
            time.sleep(0.2)
        raise AssertionError(f"{text!r} never appeared on the console's screen:\n{self.screen()}")

    def kill(self) -> None:
        subprocess.run([TMUX, "kill-session", "-t", self.name], capture_output=True)


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    if TMUX is None:
        pytest.skip("tmux is not installed")
    pytest.importorskip("textual")
    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(mavproxy).exists():
        pytest.skip("MAVProxy is not installed (the test extra)")
    tmp = tmp_path_factory.mktemp("console_run")
    out = tmp / "paper_square"
    scenario = ROOT / "sitl_scenarios" / "paper_square.yaml"
    run = subprocess.Popen(UAVF + ["run", str(scenario), "--out", str(out), "--no-plots", "--speedup", str(SPEEDUP),
                                   "--duration-s", f"{DURATION_S:g}"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    res: dict[str, Any] = {"out": out, "tmp": tmp}
    tmux: Tmux | None = None
    mp: subprocess.Popen[bytes] | None = None
    try:
        gcs, token = _operator(out, run)
        client = UdpGroundClient.open(gcs, token, timeout_s=1.0)
        fwd_port = _free_udp_port()
        events = tmp / "events.jsonl"
        console = [*UAVF, "console", "--gcs", gcs, "--token-file", token, "--out", f"udp:127.0.0.1:{fwd_port}",
                   "--event-log", str(events)]
        tmux = Tmux(f"uavf-console-{int(time.time())}", console)
        mp = subprocess.Popen([mavproxy, f"--master=udpin:127.0.0.1:{fwd_port}", "--daemon", "--non-interactive",
                               f"--state-basedir={tmp / 'mavproxy'}", "--logfile=mavproxy.tlog"],
                              cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        (tmp / "mavproxy").mkdir(exist_ok=True)
        # the non-interactive commands against the same ground station
        res["bad"] = subprocess.run(console[:8] + ["--cmd", "speed 99", "--cmd", "hold 7"], cwd=ROOT, capture_output=True,
                                    text=True, timeout=60)
        res["status_cmd"] = subprocess.run(console[:8] + ["--cmd", "status"], cwd=ROOT, capture_output=True, text=True,
                                           timeout=60)
        tmux.wait_for("connected to udp:127.0.0.1", 30)
        while (_snapshot(client).get("mission_time_s") or 0.0) < 34.0:  # formed (32 s measured): then direct it
            time.sleep(0.5)
        snap = _snapshot(client)
        pos = np.array([u["position_m"][:2] for u in snap["uavs"]])
        cx, cy = pos.mean(axis=0)
        rect = (cx + 500.0, cy - 20.0, cx + 540.0, cy + 20.0)  # 500 m ahead (east), across the formation's track
        res["rect"] = rect
        tmux.type("obstacle add rect " + " ".join(f"{v:.0f}" for v in rect))
        res["screen_obstacle"] = tmux.wait_for("-> map v2 to UAVs 1, 2, 3, 4", 30)
        res["screen_obstacle"] = tmux.wait_for("applied by 1, 2, 3, 4", 30)
        tmux.type("formation square 30")
        res["screen_confirm"] = tmux.wait_for("changes the flight of all 4 UAVs", 30)
        tmux.keys("y")
        res["screen_formation"] = tmux.wait_for("sent safe-mode gains v2 (shape square, spacing 30 m)", 30)
        while (_snapshot(client).get("mission_time_s") or 0.0) < DURATION_S - 10.0:
            time.sleep(1.0)
        png = tmp / "map.png"
        tmux.type(f"map save {png}")
        res["screen_map"] = tmux.wait_for("map saved to", 30)
        res["screen_end"] = tmux.screen()
        res["png"] = png
        tmux.type("quit")
        res["events"] = events
        stdout, stderr = run.communicate(timeout=240)
        res.update(status=run.returncode, stdout=stdout, stderr=stderr)
    finally:
        if tmux is not None:
            tmux.kill()
        if mp is not None:
            mp.terminate()
            mp.wait(10)
        if run.poll() is None:  # SIGINT: the runner stops every process it started (a kill would orphan them)
            run.send_signal(signal.SIGINT)
            try:
                run.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                run.kill()
    res["mavproxy_tlog"] = next((tmp / "mavproxy").rglob("mavproxy.tlog"), None) or next(tmp.rglob("mavproxy.tlog"), None)
    return res


def test_bad_input_from_the_command_line_sends_nothing(flight: dict[str, Any]) -> None:
    bad = flight["bad"]
    assert bad.returncode == 2 and "Traceback" not in bad.stderr + bad.stdout
    assert "speed: speed (m/s) must be <= 35.7, got 99\nusage: speed <m/s>" in bad.stdout
    assert "hold: no UAV 7 (the UAVs are 1, 2, 3, 4)\nusage: hold [UAV]" in bad.stdout
    st = flight["status_cmd"]
    assert st.returncode == 0 and st.stdout.startswith("> status\npaper_square: ")
    assert len([ln for ln in st.stdout.splitlines() if re.match(r"\s+[1-4] ", ln)]) == 4


def test_the_console_screen_shows_both_changes(flight: dict[str, Any]) -> None:
    s = flight["screen_obstacle"]
    assert "sent: obstacle" in s and "applied by 1, 2, 3, 4" in s
    assert "Send it?" in flight["screen_confirm"]
    f = flight["screen_formation"]
    assert "sent safe-mode gains v2 (shape square, spacing 30 m) to UAVs 1, 2, 3, 4" in f
    end = flight["screen_end"]
    assert "map v2" in end and "connected to udp:127.0.0.1" in end
    assert flight["png"].read_bytes()[:4] == b"\x89PNG"
    kinds = [json.loads(ln)["kind"] for ln in flight["events"].read_text().splitlines()]
    assert "connected" in kinds and "map_sent" in kinds and kinds.count("map_acked") >= 4


def test_the_report_and_tlogs_show_both_changes(flight: dict[str, Any]) -> None:
    out: Path = flight["out"]
    assert flight["status"] in (0, 1), flight["stderr"][-3000:]  # 1: a criterion failed (reported below)
    m = json.loads((out / "metrics.json").read_text())
    assert "error" not in m, m.get("error")
    # metrics.json judges the shape against the commanded formation and the operator's obstacle from when it came
    (change,) = m["formation"]["formation_changes"]
    assert change["spacing_m"] == 30.0 and change["reformed"], change
    assert m["formation"]["formed"] and m["formation"]["rms_error_after_formed_m"] < 1.0
    (obstacle,) = m["operator_obstacles"]
    assert obstacle["map_version"] == 2 and not obstacle["inside_buffer"] and obstacle["min_distance_m"] > 0.0
    # the ground's tlog of UAV 1's link: map v2 announced, gains v2 sent; UAV 1's own: both applied
    gcs = read_tlog(out / "tlogs" / "gcs_link1.tlog")
    assert any(x.get_type() == "UAVF_MAP_ANNOUNCE" and x.version == 2 for _, x in gcs)
    assert any(x.get_type() == "UAVF_GAINS" and x.version == 2 for _, x in gcs)
    st = [x for _, x in gcs if x.get_type() == "UAVF_LINK_STATUS" and x.get_srcSystem() == 1]
    assert st[-1].map_version == 2 and st[-1].gains_version == 2
    # the trajectories: never inside the obstacle, and a 30 m square at the end
    rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    x0, y0, x1, y1 = flight["rect"]
    inside = (rows["east_m"] > x0) & (rows["east_m"] < x1) & (rows["north_m"] > y0) & (rows["north_m"] < y1)
    assert not inside.any()
    passed = rows["east_m"] > x1  # the formation got past it
    assert {int(u) for u in rows["uav"][passed]} == {1, 2, 3, 4}
    # the last 10 s: a 30 m square (it was 20 m) -- four sides of 30 m, two diagonals of 42 m
    late = rows[rows["t_s"] >= rows["t_s"].max() - 10.0]
    sides, diagonals = [], []
    for t in np.unique(late["t_s"]):
        now = late[late["t_s"] == t]
        p = [np.array([r["east_m"], r["north_m"]]) for r in now]
        if len(p) == 4:
            d = sorted(float(np.linalg.norm(p[a] - p[b])) for a in range(4) for b in range(a + 1, 4))
            sides += d[:4]
            diagonals += d[4:]
    assert len(sides) >= 40
    assert float(np.median(sides)) == pytest.approx(30.0, abs=1.0) and min(sides) > 25.0
    assert float(np.median(diagonals)) == pytest.approx(30.0 * 2 ** 0.5, abs=1.5)
    # uavf run's status lines (no terminal: one every 10 s)
    lines = [ln for ln in flight["stderr"].splitlines() if re.match(rf"t +[0-9.]+/{DURATION_S:g} s", ln)]
    assert len(lines) >= 2 and any("map v2" in ln for ln in lines)


def test_mavproxy_sees_every_uav_on_the_forwarded_telemetry(flight: dict[str, Any]) -> None:
    tlog = flight["mavproxy_tlog"]
    assert tlog is not None, "MAVProxy wrote no tlog"
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(tlog))
    hb: set[int] = set()
    pos: dict[int, Any] = {}
    while True:
        msg = mlog.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"])
        if msg is None:
            break
        if msg.get_type() == "HEARTBEAT":
            hb.add(msg.get_srcSystem())
        else:
            pos[msg.get_srcSystem()] = msg
    assert {1, 2, 3, 4} <= hb
    assert sorted(pos) == [1, 2, 3, 4]
    # plausible places: near the default origin (47.397742 N, 8.545594 E), east of it by at most the flight's length
    # at the formation's 25 m/s plus 1 km
    east_max_deg = (DURATION_S * 25.0 + 1000.0) / (111_320.0 * math.cos(math.radians(47.3977)))
    assert all(abs(m.lat / 1e7 - 47.3977) < 0.01 and 8.54 < m.lon / 1e7 < 8.5456 + east_max_deg for m in pos.values())


@pytest.mark.parametrize("name, wanted", [
    ("gcs_link1.tlog", ("UAVF_STATE_ENU", "UAVF_MAP_ANNOUNCE", "UAVF_LINK_STATUS", "UAVF_GAINS")),
    ("uav1.tlog", ("UAVF_STATE_ENU", "UAVF_MAP_ACK", "UAVF_LINK_STATUS", "UAVF_GAINS")),
    ("vehicle1.tlog", ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE")),
])
def test_mavlogdump_reads_each_kind_of_tlog(flight: dict[str, Any], name: str, wanted: tuple[str, ...]) -> None:
    """pymavlink's mavlogdump.py with the project's dialect names the messages (no UNKNOWN_43xxx)."""
    env = {**__import__("os").environ, "XDG_CACHE_HOME": str(flight["tmp"] / "cache")}
    r = subprocess.run([sys.executable, "-m", "groundstation.console.logtools", "mavlogdump", "--types", ",".join(wanted),
                        str(flight["out"] / "tlogs" / name)], capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    found = {ln.split(": ", 1)[1].split(" ", 1)[0] for ln in r.stdout.splitlines() if ": " in ln}
    assert set(wanted) <= found, (found, r.stdout[-500:])
    everything = subprocess.run([sys.executable, "-m", "groundstation.console.logtools", "mavlogdump",
                                 str(flight["out"] / "tlogs" / name)], capture_output=True, text=True, timeout=180, env=env)
    assert "UNKNOWN_" not in everything.stdout


def test_uavf_run_console_shows_the_console_on_the_terminal(tmp_path: Path) -> None:
    """``uavf run --console``: the console on the run's terminal, attached to its ground station, stopped at the end."""
    if TMUX is None:
        pytest.skip("tmux is not installed")
    pytest.importorskip("textual")
    out = tmp_path / "short"
    scenario = ROOT / "sitl_scenarios" / "paper_square.yaml"
    done = tmp_path / "status"
    # 30 s of mission (7.5 wall s): beside four CPU hogs the console connected only 2.5 s before an 8 s run ended
    cmd = [*UAVF, "run", str(scenario), "--out", str(out), "--duration-s", "30", "--speedup", "4", "--no-plots", "--console"]
    tmux = Tmux(f"uavf-run-console-{int(time.time())}", ["sh", "-c", f"'{' '.join(cmd)}; echo $? > {done}; sleep 30'"])
    try:
        screen = tmux.wait_for("connected to udp:127.0.0.1", 90)
        assert "paper_square" in screen and "UAV" in screen
        deadline = time.monotonic() + 120
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.5)
        assert done.exists(), tmux.screen()
    finally:
        tmux.kill()
    assert done.read_text().strip() in ("0", "1")  # judged (30 s: perhaps not formed yet), not a failure of a part
    m = json.loads((out / "metrics.json").read_text())
    assert "error" not in m and any(p["role"] == "console" for p in m["run"]["processes"])
    kinds = [json.loads(ln)["kind"] for ln in (out / "logs" / "console_events.jsonl").read_text().splitlines()]
    assert "connected" in kinds

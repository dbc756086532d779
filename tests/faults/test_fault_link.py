"""Fault injection on the ground link (issue 12): cut frames, cross-link replay, serial loss, logs.

Real bytes throughout: frames built and signed by :class:`MavCodec`, checked by
pymavlink's own signing code where it matters.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.link.codec import MavCodec
from onboard.link.keys import SigningKey

pytestmark = pytest.mark.faults

ROOT = Path(__file__).resolve().parents[2]
KEY = SigningKey(bytes(range(1, 33)))
T0_UNIX_S = 1.75e9


class _Clock:
    def __init__(self, t: float = T0_UNIX_S) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _state(codec: MavCodec, source: int, x_m: float) -> bytes:
    msg = codec.mav.uavf_state_enu_encode(1000, source, x_m, 0.0, 0.0, 0.0, 0.0, 0.0)
    return codec.encode(msg)


# ------------------------------------------------------------------ defect 9: framing
@pytest.mark.parametrize("cut", [1, 6, 7, 12, 13])
def test_a_frame_cut_in_its_signature_does_not_swallow_the_next_frame(cut: int) -> None:
    clock = _Clock()
    g = MavCodec(255, 190, KEY, link_id=1, clock=clock)
    a = MavCodec(1, 191, KEY, link_id=1, clock=clock)
    frames = [_state(g, 2, float(x)) for x in range(1, 7)]
    stream = frames[0][:-cut] + b"".join(frames[1:])  # the first frame lost its last `cut` signature bytes
    got = a.feed(stream)
    # every intact frame is decoded (a 0xFD inside the cut frame -- UAVF_STATE_ENU's id is 0xA7FD -- may
    # look like a frame start claiming up to 279 bytes: its candidate waits for them, then fails its CRC)
    assert [m.x_m for m in got] == [2.0, 3.0, 4.0, 5.0, 6.0]
    assert a.counters.bad_signature == 1 and a.counters.frames_ok == 5


def test_a_cut_frame_split_over_reads_does_not_swallow_the_next_frame() -> None:
    clock = _Clock()
    g = MavCodec(255, 190, KEY, link_id=1, clock=clock)
    a = MavCodec(1, 191, KEY, link_id=1, clock=clock)
    frames = [_state(g, 2, float(x)) for x in range(1, 7)]
    stream = frames[0][:-5] + b"".join(frames[1:])
    got = []
    for i in range(len(stream)):  # one byte per read, as a slow UART delivers them
        got += a.feed(stream[i:i + 1])
    assert [m.x_m for m in got] == [2.0, 3.0, 4.0, 5.0, 6.0]


# ------------------------------------------------------------------ defect 5: cross-link replay
def test_a_frame_signed_for_one_link_is_refused_on_another() -> None:
    clock = _Clock()
    ground1 = MavCodec(255, 190, KEY, link_id=1, clock=clock)  # the ground's end of UAV 1's link
    uav2 = MavCodec(2, 191, KEY, link_id=2, clock=clock)  # UAV 2 on its own link
    recorded = _state(ground1, 3, 42.0)  # genuine, recorded on link 1
    clock.t += 8.0
    assert uav2.feed(recorded) == []
    assert uav2.counters.replayed == 1 and uav2.counters.frames_ok == 0
    # the genuine stream of link 2 is still accepted afterwards
    ground2 = MavCodec(255, 190, KEY, link_id=2, clock=clock)
    assert [m.x_m for m in uav2.feed(_state(ground2, 3, 1.0))] == [1.0]


def test_a_uav_frame_replayed_on_another_uavs_ground_link_is_refused() -> None:
    clock = _Clock()
    uav1 = MavCodec(1, 191, KEY, link_id=1, clock=clock)
    ground_link2 = MavCodec(255, 190, KEY, link_id=2, clock=clock)
    assert ground_link2.feed(_state(uav1, 1, 5.0)) == []
    assert ground_link2.counters.replayed == 1


def test_replay_within_a_link_stays_refused() -> None:
    clock = _Clock()
    g = MavCodec(255, 190, KEY, link_id=1, clock=clock)
    a = MavCodec(1, 191, KEY, link_id=1, clock=clock)
    frame = _state(g, 2, 1.0)
    assert len(a.feed(frame)) == 1
    clock.t += 1.0
    assert a.feed(frame) == [] and a.counters.replayed == 1


def test_a_frame_reflected_back_to_its_sender_is_refused() -> None:
    clock = _Clock()
    a = MavCodec(1, 191, KEY, link_id=1, clock=clock)
    assert a.feed(_state(a, 1, 1.0)) == [] and a.counters.replayed == 1


def test_pymavlink_verifies_the_pinned_link_frames() -> None:
    from pymavlink.dialects.v20 import common

    clock = _Clock()
    g = MavCodec(255, 190, KEY, link_id=3, clock=clock)
    frame = g.encode(g.mav.heartbeat_encode(6, 8, 0, 0, 4))
    rx = common.MAVLink(None)
    rx.signing.secret_key = KEY.secret
    msg = rx.decode(bytearray(frame))
    assert msg.get_type() == "HEARTBEAT" and rx.signing.goodsig_count == 1 and frame[-13] == 3


# ------------------------------------------------------------------ weakness 12a: operator port
def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ask(port: int, text: bytes, gs: object) -> dict[str, object]:
    import json
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(0.05)
        s.sendto(text, ("127.0.0.1", port))
        for _ in range(200):  # bounded: 200 turns of the ground station's operator service
            gs._operator(0.0)  # type: ignore[attr-defined]
            try:
                return dict(json.loads(s.recv(65536)))
            except TimeoutError:
                continue
    raise AssertionError("no answer from the operator port")


def test_operator_port_needs_the_token(tmp_path: Path) -> None:
    import os
    import tty

    from groundstation.gcs import GroundStation, load_gcs_config
    from onboard.errors import ConfigError
    from onboard.link.keys import write_new_key

    write_new_key(tmp_path / "link.key")
    token = tmp_path / "op.token"
    token.write_text("a3f1c0ffee0123456789abcd\n")
    token.chmod(0o600)
    master, slave = os.openpty()
    tty.setraw(master)
    base = {"links": [f"{os.ttyname(slave)}:1"], "mission_file": str(ROOT / "sitl_scenarios" / "paper_square.yaml"),
            "key_file": str(tmp_path / "link.key"), "log_dir": str(tmp_path / "log")}
    try:
        port = _free_udp_port()
        with pytest.raises(ConfigError, match="command_token_file"):  # a port without a token: refused
            load_gcs_config(None, dict(base, command_port=port))
        gs = GroundStation(load_gcs_config(None, dict(base, command_port=port, command_token_file=str(token))))
        try:
            assert _ask(port, b"status\n", gs)["ok"] is False
            assert _ask(port, b"wrongtoken0123456789 status\n", gs)["ok"] is False
            assert _ask(port, b"a3f1c0ffee0123456789abc status\n", gs)["ok"] is False  # a prefix of the token
            assert gs.operator_rejected == 3 and not gs.core.finished
            ok = _ask(port, b"a3f1c0ffee0123456789abcd status\n", gs)
            assert "error" not in ok
            assert _ask(port, b"stop", gs)["ok"] is False and not gs.core.finished
        finally:
            gs.shutdown()
        port = _free_udp_port()
        gs = GroundStation(load_gcs_config(None, dict(base, command_port=port, command_allow_unauthenticated=True)))
        try:
            assert "error" not in _ask(port, b"status\n", gs)  # `echo status | nc -u`, explicitly allowed
        finally:
            gs.shutdown()
    finally:
        os.close(slave)
        os.close(master)


# ------------------------------------------------------------------ defect 7: the relay killed at run time
def _wait_for_line(proc: object, needle: str, lines: list[str]) -> bool:
    """Read the process's stderr until a line contains ``needle`` (True) or the stream ends (False)."""
    stream = proc.stderr  # type: ignore[attr-defined]
    for line in stream:
        lines.append(line)
        if needle in line:
            return True
    return False


@pytest.mark.integration
def test_killing_the_link_relay_leaves_gcs_and_onboard_running(tmp_path: Path) -> None:
    """Old behaviour: both exited with status 2 (a configuration error to systemd: never restarted)."""
    import json
    import signal
    import subprocess
    import sys

    from onboard.link.keys import write_new_key
    from sitl_scenarios.serial_link import spawn_link_process

    write_new_key(tmp_path / "link.key")
    mission = str(ROOT / "sitl_scenarios" / "paper_square.yaml")
    lp = spawn_link_process(tmp_path / "link", 1)
    common = ["--mission-file", mission, "--key-file", str(tmp_path / "link.key")]
    procs = {
        "gcs": subprocess.Popen([sys.executable, "-m", "onboard.program.cli", "gcs", "--link", f"{lp.links[0]['ground']}:1",
                                 "--log-dir", str(tmp_path / "gcs"), *common], cwd=ROOT, stderr=subprocess.PIPE, text=True),
        "onboard": subprocess.Popen([sys.executable, "-m", "onboard.program.cli", "onboard", "--serial-device",
                                     lp.links[0]["air"], "--system-id", "1", "--autopilot", "direct",
                                     "--log-dir", str(tmp_path / "uav"), *common], cwd=ROOT, stderr=subprocess.PIPE,
                                    text=True),
    }
    lines: dict[str, list[str]] = {k: [] for k in procs}
    try:
        # both up and talking: the UAV's link status reaches the ground's tlog
        tlog = tmp_path / "gcs" / "gcs_link1.tlog"
        for _ in range(600):  # bounded: 60 s
            if tlog.exists() and tlog.stat().st_size > 2000 and (tmp_path / "uav" / "uav1.tlog").exists():
                break
            assert all(p.poll() is None for p in procs.values()), lines
            import time

            time.sleep(0.1)
        lp.process.send_signal(signal.SIGKILL)
        lp.process.wait(timeout=30)
        for name, p in procs.items():
            assert _wait_for_line(p, "lost", lines[name]), (name, p.poll(), lines[name])
            assert p.poll() is None, (name, lines[name])  # still running after the port failed
        for p in procs.values():
            p.send_signal(signal.SIGTERM)
        for name, p in procs.items():
            assert p.wait(timeout=60) == 0, (name, lines[name])
        gm = json.loads((tmp_path / "gcs" / "gcs_metrics.json").read_text())
        assert gm["link_ports"]["1"]["failures"] >= 1
        um = json.loads((tmp_path / "uav" / "uav1_metrics.json").read_text())
        assert um["link_port"]["failures"] >= 1
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        lp.stop()


# ------------------------------------------------------------------ defect 8: metrics survive a SIGTERM during hold()
_HOLD_SIGTERM = """
import os, signal, sys, threading, time
from onboard.program.process import OnboardProcess, load_onboard_config
cfg = load_onboard_config(None, {"serial_device": sys.argv[1], "system_id": 1, "mission_file": sys.argv[2],
                                 "key_file": sys.argv[3], "log_dir": sys.argv[4], "autopilot": "direct"})
proc = OnboardProcess(cfg)
real_hold = proc.vehicle.hold
def hold(timeout_s=5.0):  # an autopilot that needs retries; systemd's second SIGTERM arrives meanwhile
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.3)
    real_hold(timeout_s)
    print("hold done", flush=True)
proc.vehicle.hold = hold
threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGTERM)).start()
sys.exit(proc.run())
"""


def test_a_sigterm_during_the_shutdown_hold_still_writes_the_metrics(tmp_path: Path) -> None:
    import json
    import os
    import subprocess
    import sys
    import tty

    from onboard.link.keys import write_new_key

    write_new_key(tmp_path / "link.key")
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        p = subprocess.run([sys.executable, "-c", _HOLD_SIGTERM, os.ttyname(slave),
                            str(ROOT / "sitl_scenarios" / "paper_square.yaml"), str(tmp_path / "link.key"), str(tmp_path)],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        os.close(slave)
        os.close(master)
    assert p.returncode == 0, p.stderr[-2000:]  # old: killed by the second SIGTERM (-15), no metrics
    assert "hold done" in p.stdout
    m = json.loads((tmp_path / "uav1_metrics.json").read_text())
    assert "cycles" in m and m["cycles"]["cycles"] > 0
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic replace leaves no temporary file


def test_metrics_are_rewritten_while_running(tmp_path: Path) -> None:
    """The metrics file exists before the program ends (old: only at exit), and is always whole JSON."""
    import json
    import os
    import tty

    from onboard.link.keys import write_new_key
    from onboard.ports import ManualClock
    from onboard.program.process import OnboardProcess, load_onboard_config

    write_new_key(tmp_path / "link.key")
    master, slave = os.openpty()
    tty.setraw(master)
    cfg = load_onboard_config(None, {"serial_device": os.ttyname(slave), "system_id": 1, "autopilot": "direct",
                                     "mission_file": str(ROOT / "sitl_scenarios" / "paper_square.yaml"),
                                     "key_file": str(tmp_path / "link.key"), "log_dir": str(tmp_path),
                                     "metrics_period_s": 1e-6})
    proc = OnboardProcess(cfg, clock=ManualClock(0.0))
    path = tmp_path / "uav1_metrics.json"
    try:
        for _ in range(3):
            proc.step()
            proc.clock.advance(0.1)  # type: ignore[attr-defined]
        assert json.loads(path.read_text())["cycles"]["cycles"] >= 1  # written while running
    finally:
        proc.shutdown()
        os.close(slave)
        os.close(master)
    assert json.loads(path.read_text())["cycles"]["cycles"] >= 3

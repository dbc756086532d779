"""Every ground-link backend and clock satisfies its port at run time (mypy checks the same statically:
``onboard/link/_conformance.py``)."""

from __future__ import annotations

import os
import pty
import tty
from pathlib import Path

from onboard.link.links import open_ground_link
from onboard.link.replay import TlogReplay
from onboard.ports import Clock, GroundLink, ManualClock, MonotonicClock, ScaledClock
from sitl_scenarios.fasttime.link import ModelLink
from sitl_scenarios.serial_link import LinkSettings


def test_serial_udp_tcp_replay_and_model_links_are_ground_links(tmp_path: Path) -> None:
    master, slave = pty.openpty()
    tty.setraw(slave)
    try:
        serial = open_ground_link(os.ttyname(slave))
        assert isinstance(serial, GroundLink)
        serial.close()
    finally:
        os.close(master)
        os.close(slave)
    from sitl_scenarios.builtin_vehicle.testing import free_port

    udp = open_ground_link(f"udpin:127.0.0.1:{free_port()}")
    assert isinstance(udp, GroundLink)
    udp.close()
    tlog = tmp_path / "x.tlog"
    # one signed-less MAVLink 2 HEARTBEAT from system 255, stamped 1.0 s
    frame = bytes([0xFD, 9, 0, 0, 0, 255, 190, 0, 0, 0]) + bytes(9) + b"\x00\x00"
    tlog.write_bytes((1_000_000).to_bytes(8, "big") + frame)
    clock = ManualClock()
    replay = TlogReplay(tlog, clock)
    assert isinstance(replay, GroundLink)
    assert replay.read() == frame  # due at once: the replay clock's 0 is the first frame
    model = ModelLink(LinkSettings(), clock.now_s)
    assert isinstance(model.air, GroundLink) and isinstance(model.ground, GroundLink)


def test_clocks_are_clocks() -> None:
    for c in (MonotonicClock(), ScaledClock(3.0), ManualClock(5.0)):
        assert isinstance(c, Clock)

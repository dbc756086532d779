"""A stream re-entered right after a watchdog trip ends in the guided mode, not in the watchdog's hold.

Real ArduCopter SITL: the first onboard cycle applied the map and gains and ran late, the stall watchdog's
hold (BRAKE, sent from its own thread) landed after the node's immediate re-engagement had found the mode
still GUIDED and skipped the switch, and all four copters hovered in BRAKE for the whole flight while the
adapter believed it was streaming.  ``start_offboard`` now waits for the watchdog's hold first.  The hold is
published before the stream flag falls and waited on as an event: a re-engagement that came between the
publication and the hold thread's start joined an unstarted thread and raised (a fresh-clone CI run).

The MAVSDK backend's watchdog stops Offboard from its own thread as well; its ``start_offboard`` waits for a
stop in flight the same way (the ordering is tested deterministically with a slow stand-in for the plugin; on the
built-in PX4 vehicle the race did not show, 3 of 3 runs passed before the wait was added).
"""

from __future__ import annotations

import time
from typing import Any

import pytest

from onboard.autopilot import connect
from onboard.autopilot.adapter import AutopilotLink
from onboard.autopilot.clock import clock_sleep
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
SPEEDUP = 4.0


def _trip_and_reengage(link: Any, commands_after: int) -> None:
    """Stream, stop commanding until the stall watchdog trips (a late cycle), re-engage at once (the node's
    re-engagement) and stream ``commands_after`` more commands."""
    link.start_offboard()
    clock = link.clock
    for _ in range(10):
        link.send_acceleration([0.0, 0.0], clock.now_s())
        clock_sleep(clock, 0.1)
    while not link.watchdog.tripped:  # a late cycle: no command for longer than the stall timeout
        clock_sleep(clock, 0.01)
    link.start_offboard()  # the node's re-engagement, at once
    for _ in range(commands_after):
        link.send_acceleration([0.0, 0.0], clock.now_s())
        clock_sleep(clock, 0.1)


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_reengage_right_after_a_trip_flies_the_guided_mode(personality: str) -> None:
    with running_vehicle(personality, start_enu_m=(0.0, 0.0, 10.0), prearm_delay_s=0.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            _trip_and_reengage(link, 20)
            assert link.streaming and link.state().mode == link.profile.guided_mode
        finally:
            link.close()


def test_a_reengagement_between_the_trip_and_the_hold_threads_start_waits_for_the_hold() -> None:
    """The window the CI run of 6698b2a hit: the watchdog had published its hold but not yet started its thread,
    and ``start_offboard`` joined the unstarted thread (RuntimeError).  Now it waits on the hold's completion:
    it is still waiting 0.3 s later, and once the hold is done it enters the guided mode and streams."""
    import threading

    with running_vehicle("ardupilot", start_enu_m=(0.0, 0.0, 10.0), prearm_delay_s=0.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            ob = link.offboard
            done = threading.Event()
            ob._hold_done = done  # published, its thread not started
            hold = threading.Thread(target=done.set)
            errors: list[BaseException] = []

            def reengage() -> None:
                try:
                    link.start_offboard()
                except BaseException as exc:  # noqa: BLE001 - reported to the test thread
                    errors.append(exc)

            t = threading.Thread(target=reengage)
            t.start()
            time.sleep(0.3)
            assert not errors and t.is_alive() and not link.streaming  # waiting for the hold
            hold.start()  # the watchdog's hold runs and returns
            t.join(20.0)
            assert not t.is_alive() and not errors, errors
            assert link.streaming and link.state().mode == link.profile.guided_mode
        finally:
            link.close()


@pytest.mark.timeout(120)
def test_mavsdk_reengage_right_after_a_trip_flies_offboard() -> None:
    """The MAVSDK backend's watchdog stops Offboard from its own thread too: a start right after the trip must
    end streaming in Offboard, not in the watchdog's Hold (or leave ``streaming`` True in Hold)."""
    pytest.importorskip("mavsdk")
    from onboard.autopilot.mavsdk_backend import MavsdkLink

    with running_vehicle("px4", start_enu_m=(0.0, 0.0, 10.0), prearm_delay_s=0.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, "mavsdk-px4", origin=DEFAULT_ORIGIN, name="uav1", clock=ScaledClock(SPEEDUP))
        assert isinstance(link, MavsdkLink)
        try:
            link.wait_ready(20.0)
            _trip_and_reengage(link, 30)
            assert link.streaming and link.state().mode == "offboard"
        finally:
            link.close()


class _SlowStopOffboard:
    """MAVSDK's Offboard plugin as the backend uses it, whose stop() takes a while (it waits for the mode)."""

    def __init__(self, log: list[str]) -> None:
        self.log = log
        self.active = False

    def start(self) -> None:
        self.log.append("start")
        self.active = True

    def stop(self) -> None:
        self.log.append("stop-begin")
        time.sleep(0.4)
        self.active = False
        self.log.append("stop-end")

    def is_active(self) -> bool:
        return self.active


@pytest.mark.timeout(30)
def test_mavsdk_start_waits_for_the_watchdogs_stop_in_flight() -> None:
    """The ordering itself, deterministically: the watchdog's Offboard.stop() (0.4 s here) that began before a
    start ends before that start, so the start is the last word (without the wait: start, stop-end, Hold)."""
    pytest.importorskip("mavsdk")
    import socket

    import numpy as np

    from onboard.autopilot.address import parse_address
    from onboard.autopilot.common import LinkSettings
    from onboard.autopilot.mavsdk_backend import MavsdkLink
    from onboard.autopilot.profiles import get_profile
    from onboard.ports import VehicleState

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free port nobody answers on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    link = MavsdkLink(parse_address(f"udpin:127.0.0.1:{port}"), get_profile("px4-copter"), sysid=245, compid=191,
                      target_system=1, origin=DEFAULT_ORIGIN, name="uav1", settings=LinkSettings(stall_timeout_s=0.2),
                      connect_timeout_s=1.0)
    calls: list[str] = []
    try:
        link._system = object()  # the plugins below stand in for a connected system
        link._offboard = _SlowStopOffboard(calls)
        link._set_pva = lambda *_a: None  # type: ignore[method-assign]
        link.state = lambda: VehicleState(np.zeros(3), np.zeros(3), 0.0, True, "offboard", 0.0, 0.0)  # type: ignore[method-assign]
        link.start_offboard()
        clock = link.clock
        while not link.watchdog.tripped:  # no command: the watchdog trips and stops Offboard from its thread
            clock_sleep(clock, 0.005)
        while "stop-begin" not in calls:
            clock_sleep(clock, 0.005)
        link.start_offboard()  # the node's re-engagement while the stop is in flight
        assert calls == ["start", "stop-begin", "stop-end", "start"]
        assert link.streaming
    finally:
        link.close()

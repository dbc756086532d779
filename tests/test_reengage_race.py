"""A stream re-entered right after a watchdog trip ends in the guided mode, not in the watchdog's hold.

Real ArduCopter SITL: the first onboard cycle applied the map and gains and ran late, the stall watchdog's
hold (BRAKE, sent from its own thread) landed after the node's immediate re-engagement had found the mode
still GUIDED and skipped the switch, and all four copters hovered in BRAKE for the whole flight while the
adapter believed it was streaming.  ``start_offboard`` now waits for the watchdog's hold first.
"""

from __future__ import annotations

import pytest

from onboard.autopilot import connect
from onboard.autopilot.adapter import AutopilotLink
from onboard.autopilot.clock import clock_sleep
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
SPEEDUP = 4.0


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_reengage_right_after_a_trip_flies_the_guided_mode(personality: str) -> None:
    with running_vehicle(personality, start_enu_m=(0.0, 0.0, 10.0), prearm_delay_s=0.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.start_offboard()
            clock = link.clock
            for _ in range(10):
                link.send_acceleration([0.0, 0.0], clock.now_s())
                clock_sleep(clock, 0.1)
            while not link.watchdog.tripped:  # a late cycle: no command for longer than the stall timeout
                clock_sleep(clock, 0.02)
            link.start_offboard()  # the node's re-engagement, at once
            for _ in range(20):
                link.send_acceleration([0.0, 0.0], clock.now_s())
                clock_sleep(clock, 0.1)
            assert link.streaming and link.state().mode == link.profile.guided_mode
        finally:
            link.close()

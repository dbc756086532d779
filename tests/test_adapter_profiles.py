"""Each adapter profile's sequence (ready, mode, arm, takeoff, stream, watchdog) against the built-in vehicle process.

The vehicle runs at ``--speedup 4`` and the adapter on ``ScaledClock(4)`` (as in
``tests/test_adapter_clock.py``): every timeout, wait and command period below is
in clock-seconds, which run at the vehicle's own rate, so the same vehicle-time
sequence happens four times faster than in real time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.autopilot import connect
from onboard.autopilot.adapter import AutopilotLink
from onboard.autopilot.clock import clock_sleep
from onboard.ports import Clock, ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

#: vehicle time (and the adapter's clock) runs this many times faster than real time
SPEEDUP = 4.0


def _fly(link: AutopilotLink, accel: list[float], seconds: float) -> None:
    """Command ``accel`` every 0.1 clock-seconds for ``seconds`` of the link's clock."""
    clock = link.clock
    t0 = clock.now_s()
    while (t := clock.now_s() - t0) < seconds:
        link.send_acceleration(accel, t)
        clock_sleep(clock, 0.1)


def _wait_until(clock: Clock, cond, timeout_s: float) -> None:  # type: ignore[no-untyped-def]
    """Poll ``cond`` every 0.1 clock-seconds until it holds or ``timeout_s`` clock-seconds passed."""
    deadline = clock.now_s() + timeout_s
    while not cond() and clock.now_s() < deadline:
        clock_sleep(clock, 0.1)


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_copter_profile_sequence_in_shared_frame(personality: str) -> None:
    start = (30.0, -20.0, 0.0)  # the vehicle's own home/EKF origin is here, not at the scenario origin
    with running_vehicle(personality, start_enu_m=start, prearm_delay_s=1.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            st = link.state()
            np.testing.assert_allclose(st.position_enu_m, start, atol=0.05)
            if personality == "ardupilot":
                link.start_guided()
            link.arm(20.0)  # first attempts fail during the pre-arm delay
            link.takeoff(4.0, 30.0)
            link.start_offboard()
            assert link.state().mode == link.profile.guided_mode
            _fly(link, [1.0, 0.5], 3.0)
            st = link.state()
            assert st.velocity_enu_m_s[0] > 1.0 and st.velocity_enu_m_s[1] > 0.4  # east and north, in the scenario frame
            assert st.position_enu_m[0] > start[0] + 1.0
            assert abs(st.position_enu_m[2] - 4.0) < 1.0  # 2-D command holds the altitude
            assert link.last_setpoint is not None and link.last_setpoint.mask == 3072
            if personality == "ardupilot":
                echo = link.last_position_target
                assert echo is not None and echo.type_mask == 3072  # the sub-mode ArduCopter chose
            # stall: the watchdog stops streaming and commands the safe mode
            _wait_until(link.clock, lambda: link.state().mode == link.profile.hold_mode, 10.0)
            assert link.watchdog.tripped and not link.streaming
            assert link.state().mode == link.profile.hold_mode
        finally:
            link.close()


def test_ardupilot_guided_timeout_stops_copter_without_adapter() -> None:
    """If the adapter itself dies, ArduCopter's GUID_TIMEOUT zeroes the velocity target (1 s of vehicle time)."""
    with running_vehicle("ardupilot", prearm_delay_s=0.5, extra_args=["--guided-timeout", "1.0"],
                         speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav2", settings=None,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.start_guided()
            link.arm(20.0)
            link.takeoff(3.0, 30.0)
            link.start_offboard()
            _fly(link, [2.0, 0.0, 0.0], 2.0)
            link.watchdog.disarm()
            link._streaming = False  # simulate a dead adapter: no hold, no stream
            _wait_until(link.clock, lambda: np.linalg.norm(link.state().velocity_enu_m_s) <= 0.3, 10.0)
            assert np.linalg.norm(link.state().velocity_enu_m_s) <= 0.3
            assert link.state().mode == "guided"
        finally:
            link.close()


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_fixedwing_profile_turns_with_lateral_accel(personality: str) -> None:
    with running_vehicle(personality, "fixedwing", prearm_delay_s=0.5, start_enu_m=(0.0, 0.0, 80.0),
                         start_vel_enu_m_s=(0.0, 20.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-plane", origin=DEFAULT_ORIGIN, name="plane1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.arm(10.0)  # already armed (airborne start)
            link.start_offboard()
            # flying north: an eastward (right) acceleration of g*tan(30 deg) banks right and turns east
            a_right = 9.80665 * math.tan(math.radians(30))
            _fly(link, [a_right, 0.0], 3.0)
            sp = link.last_setpoint
            assert sp is not None and sp.reference is None  # attitude target, not a position target
            assert 0.0 < sp.roll_rad <= math.radians(30) + 1e-6  # bank right, at most atan(a/g) as the heading turns
            st = link.state()
            assert st.velocity_enu_m_s[0] > 3.0  # now has an eastward component
            assert abs(st.position_enu_m[2] - 80.0) < 10.0
            link.hold()
            assert link.state().mode == link.profile.hold_mode
        finally:
            link.close()


def test_arduplane_takeoff_sets_tkoff_alt_and_climbs_to_it() -> None:
    # Real ArduPlane SITL: mode TAKEOFF climbs to TKOFF_ALT (default 50 m) whatever was asked; the
    # adapter sets the parameter first (PARAM_SET, PARAM_VALUE echo) and refuses what is not taken.
    from onboard.autopilot.errors import CommandRefusedError

    with running_vehicle("ardupilot", "fixedwing", prearm_delay_s=0.5, speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-plane", origin=DEFAULT_ORIGIN, name="plane1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.arm(10.0)
            link.takeoff(70.0, 60.0)  # 60 s of vehicle time
            assert link._params["TKOFF_ALT"] == pytest.approx(70.0)
            assert link.state().position_enu_m[2] >= 68.0
            with pytest.raises(CommandRefusedError, match="NO_SUCH_PARAM"):
                link.set_param("NO_SUCH_PARAM", 1.0, timeout_s=0.3)
        finally:
            link.close()

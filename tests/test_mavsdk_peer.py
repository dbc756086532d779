"""The built-in vehicle driven by MAVSDK (native C++ library in the mavsdk wheel), both personalities.

The vehicle runs at ``--speedup 4``; the test's waits and deadlines (and the
adapter backend's, on ``ScaledClock(4)``) are in vehicle seconds.  MAVSDK's own
timeouts and its 20 Hz setpoint re-send stay real time: they are upper bounds
and a re-send period that only get more generous in vehicle time (20 Hz real is
80 Hz of vehicle time, well inside PX4's 1 s COM_OF_LOSS_T and ArduCopter's 3 s
GUID_TIMEOUT; the vehicle's 1 Hz HEARTBEAT arrives at 4 Hz real, inside MAVSDK's
3 s connection timeout).
"""

from __future__ import annotations

import numpy as np
import pytest

from onboard.autopilot import connect
from onboard.autopilot.address import parse_address
from onboard.autopilot.clock import clock_sleep
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

mavsdk = pytest.importorskip("mavsdk")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

#: vehicle time (and the test's / the adapter's clock) runs this many times faster than real time
SPEEDUP = 4.0


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_mavsdk_connect_telemetry_arm_offboard(personality: str) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    clk = ScaledClock(SPEEDUP)
    with running_vehicle(personality, prearm_delay_s=1.0, start_enu_m=(5.0, 5.0, 0.0), speedup=SPEEDUP) as (_, address):
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert int(m.add_any_connection(parse_address(address).mavsdk_url())) == 0
            system = m.first_autopilot(15.0)  # real time (MAVSDK)
            assert system is not None and system.get_system_id() == 1
            tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
            deadline = clk.now_s() + 20.0
            while True:  # arming fails during the pre-arm delay, then succeeds
                try:
                    action.arm()
                    break
                except Exception:
                    assert clk.now_s() < deadline
                    clock_sleep(clk, 0.5)
            deadline = clk.now_s() + 10.0
            pos = tel.position()
            while not np.isfinite(pos.latitude_deg) and clk.now_s() < deadline:
                clock_sleep(clk, 0.2)
                pos = tel.position()
            assert abs(pos.latitude_deg - DEFAULT_ORIGIN.lat_deg) < 1e-3 and abs(pos.relative_altitude_m) < 0.5
            target = (4.0, -3.0, -5.0)  # NED about the vehicle's own home
            offboard.set_position_velocity_acceleration_ned(PositionNedYaw(*target, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0),
                                                            AccelerationNed(0.0, 0.0, 0.0))
            offboard.start()
            deadline = clk.now_s() + 30.0
            while clk.now_s() < deadline:
                offboard.set_position_velocity_acceleration_ned(PositionNedYaw(*target, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0),
                                                                AccelerationNed(0.0, 0.0, 0.0))
                pv = tel.position_velocity_ned()
                if np.linalg.norm(np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m]) - target) < 0.5:
                    break
                clock_sleep(clk, 0.1)
            else:
                pytest.fail(f"did not reach {target}: {tel.position_velocity_ned()}")
            assert tel.armed()
            assert offboard.is_active()
            if personality == "px4":
                offboard.stop()  # MAVSDK commands Hold
        finally:
            m.destroy()


def test_mavsdk_backend_of_the_adapter() -> None:
    with running_vehicle("px4", prearm_delay_s=0.5, start_enu_m=(-10.0, 15.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, "mavsdk-px4", origin=DEFAULT_ORIGIN, name="uav9", clock=ScaledClock(SPEEDUP))
        try:
            link.wait_ready(20.0)
            np.testing.assert_allclose(link.state().position_enu_m, [-10.0, 15.0, 0.0], atol=0.1)
            link.arm(20.0)
            link.takeoff(3.0, 30.0)
            link.start_offboard()
            clock = link.clock
            t0 = clock.now_s()
            while (t := clock.now_s() - t0) < 3.0:  # 3 s of vehicle time
                link.send_acceleration([0.0, 1.0], t)
                clock_sleep(clock, 0.1)
            st = link.state()
            assert st.velocity_enu_m_s[1] > 1.0 and st.position_enu_m[1] > 16.0
            link.hold()
        finally:
            link.close()


def _flying_in_offboard(link: object) -> None:
    from onboard.autopilot.mavsdk_backend import MavsdkLink

    assert isinstance(link, MavsdkLink)
    link.wait_ready(20.0)
    link.arm(20.0)
    link.takeoff(3.0, 30.0)
    assert not link.streaming
    link.start_offboard()
    assert link.streaming


def test_mavsdk_backend_stall_watchdog_stops_the_stream() -> None:
    """MAVSDK re-sends the last setpoint by itself: without commands for stall_timeout_s the backend's
    watchdog stops the stream and the vehicle goes to Hold (as the pymavlink adapter's does); a
    start_offboard re-engages it."""
    from onboard.autopilot.errors import InvalidSetpointError

    with running_vehicle("px4", prearm_delay_s=0.5, start_enu_m=(0.0, 0.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, "mavsdk-px4", origin=DEFAULT_ORIGIN, name="uav9", clock=ScaledClock(SPEEDUP))
        try:
            _flying_in_offboard(link)
            clock = link.clock
            stall_s = link.settings.stall_timeout_s
            t0 = clock.now_s()
            while clock.now_s() - t0 < 2.0:  # fed every 0.1 s: never trips
                t_last = clock.now_s()
                link.send_acceleration([0.0, 0.0], t_last)
                assert link.streaming
                clock_sleep(clock, 0.1)
            while link.streaming and clock.now_s() - t_last < 5.0:
                clock_sleep(clock, 0.02)
            t_off = clock.now_s() - t_last
            assert not link.streaming
            assert stall_s <= t_off <= stall_s + 0.5, t_off  # the watchdog's tick is stall_s / 5
            with pytest.raises(InvalidSetpointError, match="not streaming"):
                link.send_acceleration([0.0, 0.0], clock.now_s())
            deadline = clock.now_s() + 5.0
            while link.state().mode != "hold" and clock.now_s() < deadline:
                clock_sleep(clock, 0.1)
            assert link.state().mode == "hold"
            link.start_offboard()  # what the onboard node's re-engage does
            assert link.streaming
            deadline = clock.now_s() + 5.0
            while link.state().mode != "offboard" and clock.now_s() < deadline:
                link.send_acceleration([0.0, 0.0], clock.now_s())
                clock_sleep(clock, 0.1)
            assert link.state().mode == "offboard" and link.streaming
        finally:
            link.close()
        link.close()  # idempotent


def test_mavsdk_backend_not_streaming_once_the_vehicle_leaves_offboard(caplog: pytest.LogCaptureFixture) -> None:
    """Another party puts the vehicle in Hold (an operator, a failsafe): MAVSDK sees it in the HEARTBEAT
    and stops re-sending; ``streaming`` turns false before the next command goes out."""
    import time

    with running_vehicle("px4", prearm_delay_s=0.5, start_enu_m=(0.0, 0.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, "mavsdk-px4", origin=DEFAULT_ORIGIN, name="uav9", clock=ScaledClock(SPEEDUP))
        try:
            _flying_in_offboard(link)
            clock = link.clock
            # MAVSDK ignores a HEARTBEAT without Offboard for 3 s (real) after Offboard.start()
            r0 = time.monotonic()
            while time.monotonic() - r0 < 3.5:
                link.send_acceleration([0.0, 0.0], clock.now_s())
                clock_sleep(clock, 0.1)
            assert link.streaming and link.state().mode == "offboard"
            link._action.hold()  # not through the backend: the backend still believes in its stream
            r1 = time.monotonic()
            while link.streaming and time.monotonic() - r1 < 5.0:
                link.send_acceleration([0.0, 0.0], clock.now_s())
                clock_sleep(clock, 0.1)
            assert not link.streaming
            assert "the vehicle left Offboard" in caplog.text and "stalled" not in caplog.text
            assert link.state().mode == "hold"
            clock_sleep(clock, 2.0)  # and it stays there: nothing re-enters Offboard behind the node's back
            assert not link.streaming and link.state().mode == "hold"
        finally:
            link.close()

"""Bad input gives typed errors naming the UAV and what failed; bad commands never reach the wire.

The vehicles run at ``--speedup 4`` and the adapter on ``ScaledClock(4)``: the
timeouts below are clock-seconds (the vehicle's rate).  The TCP connect retry
budget is pymavlink's, in real time, and stays so.
"""

from __future__ import annotations

import dataclasses
import socket

import pytest

from onboard.autopilot import connect
from onboard.autopilot.clock import clock_sleep
from onboard.autopilot.errors import (
    ArmRejectedError,
    InvalidSetpointError,
    ModeRejectedError,
    NoHeartbeatError,
    WrongVehicleError,
)
from onboard.autopilot.frames import FrameMap
from onboard.autopilot.profiles import MASK_POS_ACC
from onboard.errors import AutopilotError, LinkError
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import free_port, running_vehicle

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

#: vehicle time (and the adapter's clock) runs this many times faster than real time
SPEEDUP = 4.0


def test_unreachable_tcp_address() -> None:
    port = free_port(socket.SOCK_STREAM)
    with pytest.raises(LinkError, match=r"UAV uav7: cannot open tcp:127.0.0.1:\d+"):
        connect(f"tcp:127.0.0.1:{port}", "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav7", connect_timeout_s=1.0)


def test_bad_address_and_profile() -> None:
    with pytest.raises(LinkError, match="unknown link address"):
        connect("carrier-pigeon:1", "px4-copter", origin=DEFAULT_ORIGIN)
    with pytest.raises(ValueError, match="unknown autopilot profile"):
        connect(f"udpin:127.0.0.1:{free_port()}", "inav-copter", origin=DEFAULT_ORIGIN)


def test_no_heartbeat() -> None:
    link = connect(f"udpin:127.0.0.1:{free_port()}", "px4-copter", origin=DEFAULT_ORIGIN, name="uav3",
                   clock=ScaledClock(SPEEDUP))
    try:
        with pytest.raises(NoHeartbeatError, match="UAV uav3: no HEARTBEAT"):
            link.wait_ready(1.5)  # clock-seconds
    finally:
        link.close()


def test_wrong_vehicle_type_for_profile() -> None:
    with running_vehicle("ardupilot", "fixedwing", speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav4", clock=ScaledClock(SPEEDUP))
        try:
            with pytest.raises(WrongVehicleError, match="UAV uav4: .*MAV_TYPE_FIXED_WING.*ardupilot-copter"):
                link.wait_ready(10.0)
        finally:
            link.close()
    with running_vehicle("px4", speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav5", clock=ScaledClock(SPEEDUP))
        try:
            with pytest.raises(WrongVehicleError, match="MAV_AUTOPILOT_PX4"):
                link.wait_ready(10.0)
        finally:
            link.close()


def test_arm_refused_reports_last_prearm_reason() -> None:
    with running_vehicle("ardupilot", prearm_delay_s=60.0, start_enu_m=(0.0, 0.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav6", clock=ScaledClock(SPEEDUP))
        try:
            # no EKF origin yet: wait_ready cannot finish; arm still talks to the autopilot
            with pytest.raises(AutopilotError, match="no EKF origin"):
                link.wait_ready(2.0)
            link._map = FrameMap(DEFAULT_ORIGIN, DEFAULT_ORIGIN)  # pretend we know the origin
            with pytest.raises(ArmRejectedError, match=r"UAV uav6: arming refused .*MAV_RESULT_FAILED.*PreArm") as info:
                link.arm(2.5)
            assert "PreArm" in info.value.last_reason
        finally:
            link.close()


def test_mode_refused_and_bad_setpoints_never_sent() -> None:
    with running_vehicle("px4", prearm_delay_s=0.5, speedup=SPEEDUP) as (_, address):
        link = connect(address, "px4-copter", origin=DEFAULT_ORIGIN, name="uav8", clock=ScaledClock(SPEEDUP))
        try:
            link.wait_ready(10.0)
            with pytest.raises(ModeRejectedError, match="UAV uav8: mode offboard refused .*DENIED.*Offboard"):
                link.set_mode("offboard")  # no setpoint stream: PX4 refuses
            with pytest.raises(InvalidSetpointError, match="not streaming"):
                link.send_acceleration([0.0, 0.0], 0.0)
            link.arm(10.0)
            link.start_offboard()
            link.send_acceleration([0.5, 0.0], 0.0)
            before = link.last_setpoint
            for bad in ([float("nan"), 0.0], [0.0, float("inf"), 0.0], [1.0], [[1.0, 2.0]]):
                with pytest.raises(InvalidSetpointError, match="UAV uav8"):
                    link.send_acceleration(bad, 0.1)
            assert link.last_setpoint is before
            # out of range is clamped, not sent as is
            sp = link.send_acceleration([1e6, 0.0, -1e6], 0.1)
            assert sp.reference is not None
            assert abs(sp.reference.accel_enu_m_s2[0]) <= link.settings.limits.max_accel_xy_m_s2 + 1e-9
            assert abs(sp.reference.accel_enu_m_s2[2]) <= link.settings.limits.max_accel_z_m_s2 + 1e-9
            # a profile whose mask is not in its accepted set never sends
            link.profile = dataclasses.replace(link.profile, setpoint_mask=MASK_POS_ACC, accepted_masks=frozenset({3072}))
            with pytest.raises(InvalidSetpointError, match="type_mask 3128 is not accepted"):
                link.send_acceleration([0.1, 0.0], 0.2)
            clock_sleep(link.clock, 0.1)
        finally:
            link.close()

"""Fixed-wing longitudinal command as an airspeed target (profile ``ardupilot-plane-airspeed``, issue 16 item 1).

The adapter sends SET_ATTITUDE_TARGET with the thrust ignored (mask 196) and MAV_CMD_GUIDED_CHANGE_SPEED with
the target ``V + a_lon * lead_s``; the built-in ArduPlane, like ArduPlane's TECS, holds the target with its own
speed loop.  (Measured on real ArduPlane SITL it flew paper_square worse than the thrust path: docs/sitl.md.)
"""

from __future__ import annotations

import math

import pytest

from onboard.autopilot import connect
from onboard.autopilot.clock import clock_sleep
from onboard.autopilot.profiles import ATT_MASK_ROLL_PITCH_NO_THRUST, get_profile
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.ardupilot import arduplane_attitude_fields
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

SPEEDUP = 4.0


def test_the_mask_leaves_the_throttle_to_the_autopilot() -> None:
    assert arduplane_attitude_fields(ATT_MASK_ROLL_PITCH_NO_THRUST) == (True, True, False, False)
    p = get_profile("ardupilot-plane-airspeed")
    assert p.airspeed_command and p.attitude_mask == ATT_MASK_ROLL_PITCH_NO_THRUST
    assert not get_profile("ardupilot-plane").airspeed_command  # the default stays the thrust path


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_a_longitudinal_command_becomes_an_airspeed_change() -> None:
    with running_vehicle("ardupilot", "fixedwing", start_enu_m=(0.0, 0.0, 100.0), start_vel_enu_m_s=(20.0, 0.0, 0.0),
                         speedup=SPEEDUP) as (_, address):
        link = connect(address, "ardupilot-plane-airspeed", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        try:
            link.wait_ready(20.0)
            link.start_offboard()
            clock = link.clock
            v0 = math.hypot(*link.state().velocity_enu_m_s[:2])
            t0 = clock.now_s()
            while clock.now_s() - t0 < 4.0:
                sp = link.send_acceleration([1.0, 0.0], clock.now_s())  # +1 m/s^2 along the track (east)
                clock_sleep(clock, 0.1)
            v1 = math.hypot(*link.state().velocity_enu_m_s[:2])
            assert sp.mask == ATT_MASK_ROLL_PITCH_NO_THRUST
            assert sp.airspeed_m_s == pytest.approx(v1 + 1.0, abs=0.6)  # V + a_lon * lead_s (1 s)
            assert 2.5 <= v1 - v0 <= 5.0  # about 1 m/s^2 for 4 s, by the vehicle's own speed loop
        finally:
            link.close()

"""Pure parts of the adapter: reference integration, fixed-wing conversion, watchdog, profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.autopilot.fixedwing import G_M_S2, FixedWingSettings, accel_to_attitude, euler_to_quaternion
from onboard.autopilot.profiles import MASK_POS_ACC, MASK_PVA, PROFILES, get_profile
from onboard.autopilot.reference import ReferenceIntegrator, ReferenceLimits
from onboard.autopilot.watchdog import Watchdog


def test_constant_accel_integrates_to_closed_form() -> None:
    integ = ReferenceIntegrator(ReferenceLimits(leash_m=1e6))
    integ.reset([0.0, 0.0, 10.0], [0.0, 0.0, 0.0], 0.0)
    a = np.array([1.0, 0.5, 0.2])
    ref = None
    for k in range(1, 11):
        ref = integ.step(a, 0.1 * k, [0.0, 0.0, 10.0], [0.0, 0.0, 0.0])
    assert ref is not None
    np.testing.assert_allclose(ref.velocity_enu_m_s, a * 1.0, atol=1e-12)
    np.testing.assert_allclose(ref.position_enu_m, [0.5, 0.25, 10.1], atol=1e-12)  # p = a t^2 / 2
    np.testing.assert_allclose(ref.accel_enu_m_s2, a)


def test_two_d_command_holds_altitude_and_speed_limit_clamps() -> None:
    lim = ReferenceLimits(max_speed_xy_m_s=2.0, max_accel_xy_m_s2=5.0, leash_m=1e6)
    integ = ReferenceIntegrator(lim)
    integ.reset([0.0, 0.0, 7.0], [0.0, 0.0, 0.0], 0.0)
    ref = None
    for k in range(1, 30):
        ref = integ.step(np.array([100.0, 0.0]), 0.1 * k, [0.0, 0.0, 7.0], [0.0, 0.0, 0.0])
    assert ref is not None
    assert math.isclose(float(np.linalg.norm(ref.velocity_enu_m_s[:2])), 2.0)
    assert ref.position_enu_m[2] == 7.0 and ref.velocity_enu_m_s[2] == 0.0
    assert ref.accel_enu_m_s2[0] <= 1e-9  # no feed-forward beyond the saturated speed


def test_leash_keeps_reference_near_vehicle() -> None:
    integ = ReferenceIntegrator(ReferenceLimits(leash_m=3.0))
    integ.reset([0.0, 0.0, 5.0], [0.0, 0.0, 0.0], 0.0)
    ref = None
    for k in range(1, 50):
        ref = integ.step(np.array([5.0, 0.0]), 0.1 * k, [0.0, 0.0, 5.0], [0.0, 0.0, 0.0])
    assert ref is not None
    assert np.linalg.norm(ref.position_enu_m - [0.0, 0.0, 5.0]) <= 3.0 + 1e-9


def test_gap_restarts_from_measured_state() -> None:
    integ = ReferenceIntegrator(ReferenceLimits())
    integ.reset([0.0, 0.0, 5.0], [0.0, 0.0, 0.0], 0.0)
    ref = integ.step(np.array([1.0, 0.0]), 10.0, [3.0, 4.0, 5.0], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(ref.position_enu_m, [3.0, 4.0, 5.0])


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(1, 30), st.floats(-math.pi, math.pi))
def test_bank_angle_is_atan_of_lateral_accel(a_lat: float, a_lon: float, speed: float, course: float) -> None:
    s = FixedWingSettings(max_bank_rad=math.radians(80))
    ux, uy = math.cos(course), math.sin(course)  # ENU heading unit vector
    rx, ry = uy, -ux  # right of it
    a = [a_lat * rx + a_lon * ux, a_lat * ry + a_lon * uy]
    cmd = accel_to_attitude(a, [speed * ux, speed * uy, 0.0], 50.0, 50.0, s)
    expected = max(-s.max_bank_rad, min(s.max_bank_rad, math.atan(a_lat / G_M_S2)))
    assert math.isclose(cmd.roll_rad, expected, abs_tol=1e-9)
    assert 0.0 <= cmd.thrust <= 1.0


def test_fixedwing_closed_form_cases() -> None:
    s = FixedWingSettings()
    # Flying north at 20 m/s, accel g to the east (right): 45 deg right bank, heading 0.
    cmd = accel_to_attitude([G_M_S2, 0.0], [0.0, 20.0, 0.0], 100.0, 100.0, s)
    assert math.isclose(cmd.roll_rad, math.radians(45.0))
    assert math.isclose(cmd.yaw_ned_rad, 0.0, abs_tol=1e-12)
    assert math.isclose(cmd.thrust, s.thrust_trim)
    # Longitudinal accel raises thrust and the airspeed target; 2-D holds altitude (climb when low).
    fast = accel_to_attitude([0.0, 3.0], [0.0, 20.0, 0.0], 90.0, 100.0, s)
    assert fast.thrust > s.thrust_trim and fast.airspeed_m_s > 20.0 and fast.pitch_rad > 0.0


def test_quaternion_of_pure_roll() -> None:
    q = euler_to_quaternion(math.radians(30), 0.0, 0.0)
    np.testing.assert_allclose(q, [math.cos(math.radians(15)), math.sin(math.radians(15)), 0.0, 0.0], atol=1e-12)


def test_watchdog_trips_once_on_gap() -> None:
    t = [0.0]
    wd = Watchdog(0.5, clock=lambda: t[0])
    assert not wd.check()  # not armed
    wd.arm()
    t[0] = 0.4
    wd.feed()
    t[0] = 0.8
    assert not wd.check()
    t[0] = 1.0
    assert wd.check() and wd.tripped
    assert not wd.check()


def test_profiles_send_only_accepted_masks() -> None:
    for p in PROFILES.values():
        if p.airframe == "multicopter":
            assert p.setpoint_mask in p.accepted_masks
    assert MASK_POS_ACC not in get_profile("ardupilot-copter").accepted_masks
    assert get_profile("px4-copter").setpoint_mask == MASK_PVA == 3072
    assert get_profile("px4-copter").modes["offboard"] == 6 << 16
    assert get_profile("px4-copter").set_mode_params("offboard") == (1.0, 6.0, 0.0)
    assert get_profile("ardupilot-copter").modes["guided"] == 4
    assert get_profile("ardupilot-plane").modes["guided"] == 15
    with pytest.raises(ValueError, match="expected one of"):
        get_profile("inav")

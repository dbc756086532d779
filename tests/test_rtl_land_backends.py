"""``return_to_launch()`` / ``land()`` of every Vehicle backend (issue 14).

The in-process models (``DirectVehicle``, the fast-time ``ModelVehicle``) on a manual clock; the
MAVLink adapter against the built-in vehicle process, PX4 and ArduPilot personalities, at
``--speedup 4`` with the adapter on ``ScaledClock(4)`` (waits in vehicle seconds).  Oracles: the
mode the autopilot's HEARTBEAT shows, the stream stopped, the position approaching home (the start
position projected to the ground), touchdown and disarm for a copter; a fixed wing refuses LAND
before anything changes (``LandingRefusedError``, MAV_RESULT_DENIED) and circles home on RTL.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.autopilot import connect
from onboard.autopilot.adapter import AutopilotLink
from onboard.autopilot.clock import clock_sleep
from onboard.autopilot.direct import DirectVehicle
from onboard.autopilot.errors import CommandRefusedError, LandingRefusedError
from onboard.autopilot.fixedwing import FixedWingSettings
from onboard.autopilot.homing import LANDED, HomingSettings
from onboard.model.vehicle import DoubleIntegrator
from onboard.ports import ManualClock, ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle
from sitl_scenarios.fasttime.fixedwing import FixedWingModel, airframe_limits
from sitl_scenarios.fasttime.vehicles import ModelVehicle

SPEEDUP = 4.0


def _until(clock: ManualClock, vehicle: object, done: object, timeout_s: float, dt: float = 0.1) -> None:
    for _ in range(int(timeout_s / dt)):
        clock.advance(dt)
        if hasattr(vehicle, "advance"):
            vehicle.advance(dt)
        if done():  # type: ignore[operator]
            return


# ------------------------------------------------------------------ in-process models
def test_direct_vehicle_rtl_returns_home_lands_and_resumes() -> None:
    clock = ManualClock()
    v = DirectVehicle([0.0, 0.0, 20.0], [6.0, 0.0, 0.0], accel_max_m_s2=3.0, clock=clock.now_s)
    v.start_offboard()
    clock.advance(10.0)  # 60 m east of home
    v.return_to_launch()
    assert not v.streaming and v.state().mode == "rtl"
    _until(clock, v, lambda: not v.state().armed, 200.0)
    st = v.state()
    assert st.mode == LANDED and not st.armed
    assert np.linalg.norm(st.position_enu_m[:2]) < 1.0 and st.position_enu_m[2] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(st.velocity_enu_m_s, 0.0)
    v.start_offboard()  # resume: the stream takes commands again
    assert v.streaming and v.state().mode == "offboard"


def test_direct_vehicle_land_descends_where_it_is() -> None:
    clock = ManualClock()
    v = DirectVehicle([30.0, -10.0, 5.0], [0.0, 0.0, 0.0], clock=clock.now_s)
    v.start_offboard()
    v.land()
    _until(clock, v, lambda: not v.state().armed, 60.0)
    st = v.state()
    assert not st.armed and np.linalg.norm(st.position_enu_m[:2] - [30.0, -10.0]) < 0.5 and st.position_enu_m[2] == 0.0


def test_direct_fixed_wing_refuses_land_and_circles_home() -> None:
    clock = ManualClock()
    v = DirectVehicle([0.0, 0.0], [15.0, 0.0], clock=clock.now_s, airframe="fixedwing")
    v.start_offboard()
    clock.advance(30.0)  # 450 m east of home
    with pytest.raises(LandingRefusedError) as err:
        v.land()
    assert err.value.result == 2 and err.value.command == 21  # MAV_RESULT_DENIED, MAV_CMD_NAV_LAND
    assert v.streaming and v.state().mode == "offboard"  # nothing changed
    v.return_to_launch()
    _until(clock, v, lambda: False, 200.0)
    radii = []
    for _ in range(100):
        clock.advance(0.5)
        st = v.state()
        radii.append(float(np.linalg.norm(st.position_enu_m)))
        assert np.linalg.norm(st.velocity_enu_m_s) > 10.0  # still flying
    r_m = 1.2 * 15.0**2 / HomingSettings().accel_m_s2  # the tightest circle at 15 m/s within the 2.5 m/s^2 limit
    assert r_m - 10.0 < min(radii) and max(radii) < r_m + 10.0 and st.armed


def test_fasttime_model_vehicles_rtl() -> None:
    t = [0.0]
    cop = ModelVehicle(DoubleIntegrator(np.array([0.0, 0.0]), np.array([8.0, 0.0])), lambda: t[0],
                       homing=HomingSettings(speed_m_s=10.0, accel_m_s2=3.0))
    cop.start_offboard()
    cop.send_acceleration([0.0, 0.0], 0.0)
    for _ in range(50):
        cop.advance(0.1)
    cop.return_to_launch()
    with pytest.raises(Exception, match="not streaming"):
        cop.send_acceleration([0.0, 0.0], 5.0)
    for _ in range(1200):
        cop.advance(0.1)
        if cop.homing is not None and cop.homing.landed:
            break
    st = cop.state()
    assert not st.armed and np.linalg.norm(st.position_enu_m[:2]) < 1.0
    plane = ModelVehicle(FixedWingModel(np.array([0.0, 0.0]), np.array([0.0, 18.0]), airframe_limits(18.0, 12.0),
                                        FixedWingSettings()), lambda: t[0], airframe="fixedwing")
    plane.start_offboard()
    plane.send_acceleration([0.0, 0.0], 0.0)
    for _ in range(300):  # 540 m north of home
        plane.advance(0.1)
    assert plane.state().position_enu_m[1] > 500.0
    with pytest.raises(LandingRefusedError):
        plane.land()
    plane.return_to_launch()
    d = []
    for k in range(3000):
        plane.advance(0.1)
        if k > 1500:
            d.append(float(np.linalg.norm(plane.state().position_enu_m[:2])))
    assert max(d) < 200.0 and max(d) - min(d) < 20.0 and plane.state().armed  # a circle about home


# ------------------------------------------------------------------ the MAVLink adapter against the built-in vehicle
def _wait(link: AutopilotLink, done: object, timeout_s: float) -> bool:
    deadline = link.clock.now_s() + timeout_s
    while link.clock.now_s() < deadline:
        if done():  # type: ignore[operator]
            return True
        clock_sleep(link.clock, 0.2)
    return False


def _fly(link: AutopilotLink, seconds: float, accel: tuple[float, float] = (0.0, 0.0)) -> None:
    """Command ``accel`` every 0.1 s for ``seconds`` (the link's clock is the mission clock)."""
    t0 = link.clock.now_s()
    while link.clock.now_s() - t0 < seconds:
        link.send_acceleration(list(accel), link.clock.now_s())
        clock_sleep(link.clock, 0.1)


@pytest.mark.integration
@pytest.mark.timeout(120)
@pytest.mark.parametrize("personality, rtl_param, value", [("px4", "RTL_RETURN_ALT", 15.0), ("ardupilot", "RTL_ALT", 1500.0)])
def test_adapter_copter_rtl_returns_home_and_lands(personality: str, rtl_param: str, value: float) -> None:
    start = (40.0, 30.0, 12.0)  # home: (40, 30) on the ground
    with running_vehicle(personality, start_enu_m=start, prearm_delay_s=0.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.set_param(rtl_param, value)
            link.start_offboard()
            _fly(link, 3.0, (2.0, 0.0))
            _fly(link, 2.0)  # away from home: ~10 m east
            assert link.state().position_enu_m[0] > 45.0
            link.return_to_launch()
            assert not link.streaming and link.state().mode in ("rtl", "land")
            # climbs to the return altitude (15 m) before it comes back
            assert _wait(link, lambda: link.state().position_enu_m[2] > 14.4, 20.0)
            assert link.state().position_enu_m[0] > 45.0
            assert _wait(link, lambda: math.dist(link.state().position_enu_m[:2], start[:2]) < 1.5, 40.0)
            assert link.state().position_enu_m[2] > 10.0  # home at the return altitude, then down
            assert _wait(link, lambda: not link.state().armed, 80.0), link.state()
            st = link.state()
            assert abs(st.position_enu_m[2]) < 0.3 and math.dist(st.position_enu_m[:2], start[:2]) < 2.0
            assert st.mode == "land"
        finally:
            link.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_adapter_copter_land_descends_and_disarms(personality: str) -> None:
    start = (0.0, 0.0, 6.0)
    with running_vehicle(personality, start_enu_m=start, prearm_delay_s=0.0, speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.start_offboard()
            _fly(link, 1.0)
            link.land()
            assert not link.streaming and link.state().mode == "land"
            assert _wait(link, lambda: not link.state().armed, 40.0)
            assert abs(link.state().position_enu_m[2]) < 0.3
        finally:
            link.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_adapter_plane_refuses_land_and_rtl_circles_home(personality: str) -> None:
    with running_vehicle(personality, "fixedwing", prearm_delay_s=0.5, start_enu_m=(0.0, 0.0, 80.0),
                         start_vel_enu_m_s=(0.0, 20.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-plane", origin=DEFAULT_ORIGIN, name="plane1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.start_offboard()
            _fly(link, 6.0)  # 120 m north of home
            with pytest.raises(LandingRefusedError) as err:
                link.land()
            assert isinstance(err.value, CommandRefusedError) and err.value.result == 2
            assert link.streaming and link.state().mode == link.profile.guided_mode  # untouched
            link.return_to_launch()
            assert not link.streaming and link.state().mode == "rtl"
            far = []
            t0 = link.clock.now_s()
            while link.clock.now_s() - t0 < 60.0:
                clock_sleep(link.clock, 1.0)
                if link.clock.now_s() - t0 > 30.0:
                    far.append(float(np.linalg.norm(link.state().position_enu_m[:2])))
            assert max(far) < 200.0 and link.state().armed and link.state().mode == "rtl"
        finally:
            link.close()


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_mavsdk_backend_rtl_then_land() -> None:
    """MAVSDK's Action.return_to_launch(): RTL in the HEARTBEAT, home; Action.land() on a second flight: LAND, disarmed."""
    pytest.importorskip("mavsdk")
    with running_vehicle("px4", prearm_delay_s=0.5, start_enu_m=(-10.0, 15.0, 0.0), speedup=SPEEDUP) as (_, address):
        link = connect(address, "mavsdk-px4", origin=DEFAULT_ORIGIN, name="uav9", clock=ScaledClock(SPEEDUP))
        try:
            link.wait_ready(20.0)
            link.arm(20.0)
            link.takeoff(4.0, 30.0)
            link.start_offboard()
            clock = link.clock
            t0 = clock.now_s()
            while clock.now_s() - t0 < 3.0:
                link.send_acceleration([1.5, 0.0], clock.now_s())
                clock_sleep(clock, 0.1)
            assert link.state().position_enu_m[0] > -6.0
            link.return_to_launch()
            assert not link.streaming and link.state().mode in ("return_to_launch", "land")
            deadline = clock.now_s() + 150.0  # PX4's defaults: up to 60 m, home, down to 30 m, land
            while link.state().armed and clock.now_s() < deadline:
                clock_sleep(clock, 0.2)
            st = link.state()
            assert not st.armed and math.dist(st.position_enu_m[:2], (-10.0, 15.0)) < 2.0 and abs(st.position_enu_m[2]) < 0.3
            link.arm(20.0)
            link.takeoff(3.0, 30.0)
            link.land()
            assert link.state().mode == "land"
            deadline = clock.now_s() + 30.0
            while link.state().armed and clock.now_s() < deadline:
                clock_sleep(clock, 0.2)
            assert not link.state().armed
        finally:
            link.close()

"""RTL and LAND of the built-in vehicle, per personality and airframe, without sockets (issue 14).

Oracles are the upstream behaviours (docs/mavlink.md, "RTL and LAND"): the HEARTBEAT's custom_mode
(PX4 AUTO.RTL 4/5, AUTO.LAND 4/6; ArduCopter RTL 6, LAND 9; ArduPlane RTL 11), the COMMAND_ACK of
NAV_RETURN_TO_LAUNCH / NAV_LAND, and the flight: a copter climbs to the return altitude, flies home
(the local origin, below its start position), descends and disarms on touchdown; LAND descends where
it is and disarms; a plane circles home at its return altitude; ArduPlane has no LAND.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.ports import ManualClock
from sitl_scenarios.builtin_vehicle import VehicleConfig
from sitl_scenarios.builtin_vehicle.server import build_vehicle
from sitl_scenarios.builtin_vehicle.state import VehicleClock

ENC = mav.MAVLink(None)
PX4_RTL = (4 << 16) | (5 << 24)
PX4_LAND = (4 << 16) | (6 << 24)


class Sim:
    """One personality + physics on a manual clock, stepped as the server steps them."""

    def __init__(self, personality: str, airframe: str = "multicopter", **kw: object) -> None:
        self.clock = ManualClock(0.0)
        self.vclock = VehicleClock(self.clock)
        kw.setdefault("prearm_delay_s", 0.0)
        self.cfg = VehicleConfig(personality=personality, airframe=airframe, **kw)  # type: ignore[arg-type]
        self.pers, self.physics, self.state = build_vehicle(self.cfg, self.vclock)
        self.vclock.start()

    def cmd(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.pers.handle(ENC.command_long_encode(1, 1, command, 0, *p))
        (ack,) = [m for m in self.pers.drain() if m.get_type() == "COMMAND_ACK"]
        return int(ack.result)

    def param(self, name: str, value: float) -> None:
        self.pers.handle(ENC.param_set_encode(1, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
        self.pers.drain()

    def custom_mode(self) -> int:
        self.pers.heartbeat()
        (hb,) = self.pers.drain()
        return int(hb.custom_mode)

    def pos(self) -> list[float]:
        return self.physics.pos_vel()[0]

    def run_until(self, done: object, timeout_s: float, dt: float = 0.02) -> list[list[float]]:
        """Step until ``done()`` or ``timeout_s`` of vehicle time; the positions (NED) on the way."""
        track = []
        for _ in range(int(round(timeout_s / dt))):
            self.clock.advance(dt)
            if not self.state.paused:
                self.pers.failsafes(self.vclock.now_s())
                self.physics.step(dt, self.vclock.now_s())
            track.append(self.pos())
            if done():  # type: ignore[operator]
                break
        self.pers.drain()
        return track


def _horizontal(p: list[float]) -> float:
    return math.hypot(p[0], p[1])


@pytest.mark.parametrize("personality, how", [("px4", "command"), ("px4", "mode"), ("ardupilot", "command"),
                                              ("ardupilot", "mode")])
def test_copter_rtl_climbs_returns_home_lands_and_disarms(personality: str, how: str) -> None:
    # started 80 m east, 40 m north of home, 8 m up: below the return altitude (PX4 60 m, ArduCopter 15 m)
    v = Sim(personality, start_enu_m=(80.0, 40.0, 8.0))
    ret_alt = 60.0 if personality == "px4" else 15.0
    if how == "command":
        assert v.cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    else:
        p2, p3 = (4, 5) if personality == "px4" else (6, 0)
        assert v.cmd(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2, p3) == mav.MAV_RESULT_ACCEPTED
    assert v.custom_mode() == (PX4_RTL if personality == "px4" else 6)
    start = v.pos()
    # climb first, where it is
    v.run_until(lambda: -v.pos()[2] >= ret_alt - 0.6, 60.0)
    assert -v.pos()[2] >= ret_alt - 0.6 and _horizontal(v.pos()) > _horizontal(start) - 2.0
    # then home at the return altitude
    track = v.run_until(lambda: _horizontal(v.pos()) < 1.0, 120.0)
    assert _horizontal(v.pos()) < 1.0
    assert min(-p[2] for p in track) > ret_alt - 2.0  # no descent on the way
    # then down at home, landed and disarmed
    track = v.run_until(lambda: not v.state.armed, 200.0)
    assert not v.state.armed and v.physics.on_ground and v.state.mode == "land"
    assert max(_horizontal(p) for p in track) < 2.0
    assert v.custom_mode() == (PX4_LAND if personality == "px4" else 9)


def test_copter_rtl_above_the_return_altitude_returns_at_its_altitude() -> None:
    v = Sim("ardupilot", start_enu_m=(-50.0, 0.0, 30.0))
    assert v.cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    track = v.run_until(lambda: _horizontal(v.pos()) < 1.0, 60.0)
    assert _horizontal(v.pos()) < 1.0 and all(abs(-p[2] - 30.0) < 1.0 for p in track)


def test_px4_rtl_descends_to_rtl_descend_alt_and_rtl_land_delay_hovers() -> None:
    v = Sim("px4", start_enu_m=(30.0, 0.0, 40.0))
    v.param("RTL_RETURN_ALT", 40.0)
    v.param("RTL_DESCEND_ALT", 12.0)
    v.param("RTL_LAND_DELAY", -1.0)  # hover at RTL_DESCEND_ALT for ever
    assert v.cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    v.run_until(lambda: False, 90.0)
    p = v.pos()
    assert _horizontal(p) < 1.0 and -p[2] == pytest.approx(12.0, abs=0.6) and v.state.armed and v.state.mode == "rtl"


@pytest.mark.parametrize("personality, slow_m_s", [("px4", 0.7), ("ardupilot", 0.5)])
def test_copter_land_descends_where_it_is_and_disarms(personality: str, slow_m_s: float) -> None:
    v = Sim(personality, start_enu_m=(20.0, -10.0, 14.0))
    assert v.cmd(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    assert v.custom_mode() == (PX4_LAND if personality == "px4" else 9)
    start = v.pos()
    v.run_until(lambda: -v.pos()[2] < 5.0, 60.0)
    assert v.physics.pos_vel()[1][2] == pytest.approx(slow_m_s, abs=0.05)  # below the low altitude: the slow speed
    v.run_until(lambda: not v.state.armed, 60.0)
    assert not v.state.armed and v.physics.on_ground
    assert math.dist(v.pos()[:2], start[:2]) < 1.0  # where it was


def test_ardupilot_land_by_set_mode_message() -> None:
    v = Sim("ardupilot", start_enu_m=(0.0, 0.0, 6.0))
    v.pers.handle(ENC.set_mode_encode(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9))
    v.pers.drain()
    assert v.state.mode == "land" and v.custom_mode() == 9
    v.run_until(lambda: not v.state.armed, 60.0)
    assert not v.state.armed


@pytest.mark.parametrize("personality, custom, alt_m", [("px4", PX4_RTL, 30.0), ("ardupilot", 11, 100.0)])
def test_plane_rtl_flies_home_and_circles_it(personality: str, custom: int, alt_m: float) -> None:
    # PX4: home at RTL_RETURN_ALT (60 m), circling at RTL_DESCEND_ALT (30 m); ArduPlane: at RTL_ALTITUDE (100 m)
    v = Sim(personality, "fixedwing", start_enu_m=(800.0, 300.0, 50.0), start_vel_enu_m_s=(20.0, 0.0, 0.0))
    assert v.cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    assert v.custom_mode() == custom
    v.run_until(lambda: _horizontal(v.pos()) < 150.0, 200.0)
    assert _horizontal(v.pos()) < 150.0
    track = v.run_until(lambda: False, 120.0)
    last = track[len(track) // 2:]
    assert all(_horizontal(p) < 2.5 * v.cfg.fixedwing.loiter_radius_m for p in last)  # circling home
    assert all(abs(-p[2] - alt_m) < 3.0 for p in last[-500:]) and v.state.armed


def test_arduplane_refuses_nav_land_px4_plane_lands() -> None:
    v = Sim("ardupilot", "fixedwing", start_enu_m=(0.0, 0.0, 50.0), start_vel_enu_m_s=(20.0, 0.0, 0.0))
    assert v.cmd(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_UNSUPPORTED
    assert v.state.mode == "hold" and v.custom_mode() == 12
    p = Sim("px4", "fixedwing", start_enu_m=(0.0, 0.0, 30.0), start_vel_enu_m_s=(20.0, 0.0, 0.0))
    assert p.cmd(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED and p.custom_mode() == PX4_LAND
    p.run_until(lambda: not p.state.armed, 120.0)
    assert not p.state.armed


def test_copter_rtl_from_far_at_high_speed_stops_over_home_without_overshoot() -> None:
    from sitl_scenarios.builtin_vehicle.dynamics import MulticopterLimits

    # 600 m east of home at 40 m/s (uavf run's copters get 1.2 x the mission's top speed): the return brakes in time
    v = Sim("ardupilot", start_enu_m=(600.0, 0.0, 20.0), multicopter=MulticopterLimits(max_speed_xy_m_s=40.0))
    assert v.cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mav.MAV_RESULT_ACCEPTED
    track = v.run_until(lambda: _horizontal(v.pos()) < 1.0 and math.hypot(*v.physics.pos_vel()[1][:2]) < 0.5, 120.0)
    assert _horizontal(v.pos()) < 1.0
    assert max(math.hypot(*p[:2]) for p in track[len(track) // 4:]) < 600.0
    assert min(p[1] for p in track) > -2.0  # east (NED y) never past home


def test_px4_armed_again_after_a_landing_takes_off_within_the_land_detectors_delay() -> None:
    """Landed in LAND and disarmed; armed again on the ground (still in LAND), a take-off 1 s later is accepted: the
    land detector disarms after LAND_DISARM_S on the ground, not at once (it did at once, and a take-off that came
    after the next physics step was DENIED: tests/test_rtl_land_backends.py under CI load)."""
    from sitl_scenarios.builtin_vehicle.physics import LAND_DISARM_S

    v = Sim("px4", start_enu_m=(0.0, 0.0, 6.0))
    assert v.cmd(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    v.run_until(lambda: not v.state.armed, 60.0)
    assert not v.state.armed and v.physics.on_ground
    assert v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED
    v.run_until(lambda: False, 0.5 * LAND_DISARM_S)
    assert v.state.armed
    assert v.cmd(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == mav.MAV_RESULT_ACCEPTED
    v.run_until(lambda: -v.pos()[2] > 2.0, 30.0)
    assert v.state.armed and -v.pos()[2] > 2.0
    # left on the ground in LAND, armed, it disarms after the delay
    w = Sim("px4", start_enu_m=(0.0, 0.0, 3.0))
    assert w.cmd(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
    w.run_until(lambda: not w.state.armed, 60.0)
    assert w.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED
    w.run_until(lambda: not w.state.armed, 2.0 * LAND_DISARM_S)
    assert not w.state.armed

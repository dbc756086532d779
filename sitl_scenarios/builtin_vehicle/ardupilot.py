"""The ArduPilot personalities, as ArduCopter / ArduPlane SITL present themselves.

ArduCopter (:class:`ArduPilotPersonality`):

* TCP server; the clock starts with the first client;
* arming fails (MAV_RESULT_FAILED + "PreArm:" STATUSTEXT) for ``prearm_delay_s``
  after the clock starts; no position and no GPS_GLOBAL_ORIGIN before that,
  then GPS_GLOBAL_ORIGIN once; LOCAL_POSITION_NED is relative to the vehicle's home;
* targets only in GUIDED; entering GUIDED holds the position; no ACK for
  SET_POSITION_TARGET_LOCAL_NED, POSITION_TARGET_LOCAL_NED echoes the sub-mode;
  position + acceleration without velocity (3128) is rejected silently and the copter brakes;
* velocity/acceleration targets older than GUID_TIMEOUT are zeroed (hover);
* NAV_TAKEOFF only in GUIDED on the ground, param7 metres above home; DO_REPOSITION only as COMMAND_INT;
* RTL (mode 6, or NAV_RETURN_TO_LAUNCH): up to RTL_ALT, home, RTL_LOIT_TIME, then LAND (RTL_ALT_FINAL 0);
  LAND (mode 9, or NAV_LAND): LAND_SPEED_HIGH (0: WPNAV_SPEED_DN) above LAND_ALT_LOW, LAND_SPEED below,
  disarmed on touchdown.

ArduPlane (:class:`ArduPlanePersonality`), in GUIDED: SET_POSITION_TARGET_GLOBAL_INT
changes only the altitude, SET_POSITION_TARGET_LOCAL_NED is ignored,
SET_ATTITUDE_TARGET is followed with ArduPlane's type-mask rules (its yaw is a
rudder command), GUIDED_CHANGE_SPEED/HEADING/ALTITUDE are accepted; mode TAKEOFF
climbs to TKOFF_ALT; RTL (mode 11, or NAV_RETURN_TO_LAUNCH) flies home and loiters there at
RTL_ALTITUDE; it has no LAND mode, and NAV_LAND is UNSUPPORTED (a plane lands from a mission's
landing sequence).
"""

from __future__ import annotations

import math
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_scenarios.builtin_vehicle import messages as m
from sitl_scenarios.builtin_vehicle.behaviour import CommonBehaviour
from sitl_scenarios.builtin_vehicle.dynamics import G_M_S2
from sitl_scenarios.builtin_vehicle.physics import ARDUPLANE_FULL_RUDDER_RAD
from sitl_scenarios.builtin_vehicle.state import AttitudeTarget, LandPlan, RtlPlan, Setpoint, finite, quat_to_euler

__all__ = ["ArduPilotPersonality", "ArduPlanePersonality", "arduplane_attitude_fields"]

_TIMED_SUBMODES = ("vel", "acc", "velacc", "posvel", "posvelacc")


def arduplane_attitude_fields(type_mask: int) -> tuple[bool, bool, bool, bool]:
    """Which of roll, pitch, yaw, thrust ArduPlane takes from a SET_ATTITUDE_TARGET (handle_set_attitude_target).

    The mask is inverted; with the attitude used all three angles are taken, else the body-rate
    bits name the angles taken from the quaternion.
    """
    used = type_mask ^ 0xFF
    am = used & 0b10000111
    all_angles = am == 0b10000000
    return (bool(am & 0b10000001) or all_angles, bool(am & 0b10000010) or all_angles,
            bool(am & 0b10000100) or all_angles, bool(used & 0b01000000))


class ArduPilotPersonality(CommonBehaviour):
    """ArduCopter (see the module docstring); :class:`ArduPlanePersonality` changes the fixed-wing rules."""

    name: ClassVar[str] = "ardupilot"
    autopilot: ClassVar[int] = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    transport_kind: ClassVar[str] = "tcp"
    clock_waits_for_client: ClassVar[bool] = True
    flight_sw_version: ClassVar[int] = (4 << 24) | (7 << 16)
    modes: ClassVar[dict[str, int]] = {"manual": 0, "guided": 4, "hold": 5, "rtl": 6, "land": 9, "brake": 17}
    initial_mode: ClassVar[str] = "manual"
    airborne_mode: ClassVar[str] = "guided"
    reposition_mode: ClassVar[str] = "guided"
    _origin_sent = False

    def initial_params(self) -> dict[str, float]:
        c = self.cfg
        return {
            "MAV_SYSID": float(c.sysid),
            "GUID_TIMEOUT": c.guided_timeout_s,
            "WPNAV_SPEED": c.multicopter.max_speed_xy_m_s * 100.0,
            "WPNAV_ACCEL": c.multicopter.max_accel_m_s2 * 100.0,
            "PSC_JERK_XY": 5.0,  # ArduCopter's default (AC_PosControl POSCONTROL_JERK_NE_MSSS)
            # ArduCopter's default 30 deg, or the lean the configured acceleration limit needs (cdeg)
            "ANGLE_MAX": max(3000.0, round(100.0 * math.degrees(math.atan2(c.multicopter.max_accel_m_s2, G_M_S2)))),
            # RTL and LAND (ArduCopter's defaults, centimetres and milliseconds as upstream)
            "RTL_ALT": 1500.0,
            "RTL_ALT_FINAL": 0.0,
            "RTL_LOIT_TIME": 5000.0,
            "LAND_SPEED": 50.0,
            "LAND_SPEED_HIGH": 0.0,
            "WPNAV_SPEED_DN": 150.0,
            "LAND_ALT_LOW": 1000.0,
        }

    def rtl_plan(self, alt_m: float) -> RtlPlan:
        """ArduCopter RTL: up to RTL_ALT (or at the current altitude if higher), home, RTL_LOIT_TIME there,
        then LAND (RTL_ALT_FINAL 0) or down to RTL_ALT_FINAL and hover."""
        p = self.params
        ret = max(alt_m, p["RTL_ALT"] / 100.0, 0.3)
        final = p["RTL_ALT_FINAL"] / 100.0
        if final > 0.0:
            return RtlPlan(ret, min(final, ret), -1.0)
        return RtlPlan(ret, ret, p["RTL_LOIT_TIME"] / 1000.0)

    def land_plan(self) -> LandPlan:
        p = self.params
        high = p["LAND_SPEED_HIGH"] if p["LAND_SPEED_HIGH"] > 0 else p["WPNAV_SPEED_DN"]
        return LandPlan(p["LAND_SPEED"] / 100.0, high / 100.0, p["LAND_ALT_LOW"] / 100.0)

    def decode_set_mode(self, custom_mode: int) -> tuple[int, int]:
        return custom_mode, (custom_mode >> 24) & 0xFF

    def wanted_custom_mode(self, param2: float, param3: float) -> int:
        return int(param2)

    def refuse_mode(self, mode: str) -> int | None:
        if mode == "guided" and not self.ekf_ready:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mode change to GUIDED failed: requires position")
            return m.FAILED
        return None

    def prearm_failure(self) -> int:
        self.statustext(mav.MAV_SEVERITY_CRITICAL, "PreArm: EKF3 waiting for GPS config data")
        self.statustext(mav.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
        return m.FAILED

    def takeoff(self, alt_param: float) -> int:
        st = self.state
        if not st.armed or st.mode != "guided" or not self.physics.on_ground:
            return m.FAILED
        st.takeoff_alt_m = alt_param if math.isfinite(alt_param) and alt_param > 0 else 1.0
        p, _, _ = self.physics.pos_vel()
        st.setpoint = Setpoint(pos=[p[0], p[1], -st.takeoff_alt_m], submode="pos", t_rx_s=self.now_s())
        return m.ACCEPTED

    def accepts_targets(self) -> bool:
        return self.state.mode == "guided"

    def reposition_allowed(self, is_int: bool) -> bool:
        return is_int

    def on_reposition(self, n: float, e: float, alt_m: float) -> None:
        self.state.setpoint = Setpoint(pos=[n, e, -alt_m], submode="pos", t_rx_s=self.now_s())

    def on_mode_entered(self, mode: str, pos_ned: list[float]) -> None:
        if mode == "guided":  # entering GUIDED holds the current position until a target arrives
            self.state.setpoint = Setpoint(pos=pos_ned, submode="pos", t_rx_s=self.now_s())

    def failsafes(self, now: float) -> None:
        """GUID_TIMEOUT: a velocity/acceleration target older than it becomes a hover where the copter is."""
        st = self.state
        sp = st.setpoint
        if st.armed and st.mode == "guided" and sp is not None and sp.submode in _TIMED_SUBMODES:
            if now - sp.t_rx_s > self.cfg.guided_timeout_s:
                st.setpoint = Setpoint(pos=self.physics.pos_vel()[0], submode="pos", t_rx_s=now)

    def position_available(self) -> bool:
        return self.ekf_ready  # no position before the EKF has an origin

    def slow_extras(self) -> list[mav.MAVLink_message]:
        if self.ekf_ready and not self._origin_sent:
            self._origin_sent = True
            return [m.gps_origin(self.now_s(), self.home)]
        return []


class ArduPlanePersonality(ArduPilotPersonality):
    """ArduPlane (see the module docstring)."""

    modes: ClassVar[dict[str, int]] = {"manual": 0, "rtl": 11, "hold": 12, "takeoff": 13, "guided": 15}
    airborne_mode: ClassVar[str] = "hold"

    def initial_params(self) -> dict[str, float]:
        params = super().initial_params()
        c = self.cfg
        params["TKOFF_ALT"] = 50.0  # mode TAKEOFF climbs to it (m above home), default 50
        params["TKOFF_DIST"] = 200.0  # mode TAKEOFF: loiter point this far ahead (m), default 200
        params["AIRSPEED_MIN"] = c.fixedwing.min_speed_m_s
        params["AIRSPEED_MAX"] = c.fixedwing.max_speed_m_s
        params["AIRSPEED_CRUISE"] = c.fixedwing.cruise_speed_m_s
        params["ROLL_LIMIT_DEG"] = math.degrees(c.fixedwing.max_bank_rad)
        params["RTL_ALTITUDE"] = 100.0  # mode RTL returns and loiters at it (m above home; -1: current)
        for name in ("RTL_ALT", "RTL_ALT_FINAL", "RTL_LOIT_TIME", "LAND_SPEED", "LAND_SPEED_HIGH", "WPNAV_SPEED_DN",
                     "LAND_ALT_LOW", "WPNAV_SPEED", "WPNAV_ACCEL", "PSC_JERK_XY", "ANGLE_MAX", "GUID_TIMEOUT"):
            del params[name]  # ArduCopter's
        return params

    def default_takeoff_alt_m(self) -> float:
        return self.params["TKOFF_ALT"]

    def rtl_plan(self, alt_m: float) -> RtlPlan:
        """ArduPlane RTL: home at RTL_ALTITUDE (m; -1: the current altitude), then loiter there."""
        alt = self.params["RTL_ALTITUDE"]
        ret = alt_m if alt < 0 else alt
        return RtlPlan(ret, ret, -1.0)

    def nav_command(self, mode: str) -> int:
        if mode == "land":  # no LAND mode: a plane lands from a mission's landing sequence (DO_LAND_START)
            return m.UNSUPPORTED
        return super().nav_command(mode)

    def takeoff(self, alt_param: float) -> int:
        if not self.state.armed:
            return m.FAILED
        self.state.takeoff_alt_m = alt_param if math.isfinite(alt_param) and alt_param > 0 else 30.0
        self.enter_mode("takeoff")
        return m.ACCEPTED

    def accepts_local_target(self) -> bool:
        return False  # local targets are not supported by ArduPlane

    def plane_global_target(self, alt_m: float) -> None:
        if self.state.mode == "guided":
            self.state.fw_alt_target_m = alt_m  # only the altitude changes

    def on_reposition(self, n: float, e: float, alt_m: float) -> None:
        pass  # the loiter centre and altitude are the plane's targets

    def failsafes(self, now: float) -> None:
        pass  # an attitude target older than GUID_TIMEOUT is dropped by the physics (loiter)

    def guided_change(self, cmd: int, prm: list[float]) -> int:
        st = self.state
        if st.mode != "guided":
            return m.FAILED
        st.paused = False
        if cmd == mav.MAV_CMD_GUIDED_CHANGE_SPEED and finite(prm[1]) and prm[1] > 0:
            # ModeGuided::handle_change_airspeed: only airspeeds inside AIRSPEED_MIN..MAX; the demand slews at
            # param3 (0: at once); attitude targets keep flying (forced roll/pitch, TECS throttle)
            if int(prm[0]) != 0:
                return m.DENIED
            if not self.params["AIRSPEED_MIN"] <= prm[1] <= self.params["AIRSPEED_MAX"]:
                return m.FAILED
            if st.fw_speed_demand_m_s is None:
                _, v, _ = self.physics.pos_vel()
                st.fw_speed_demand_m_s = math.hypot(v[0], v[1])
            st.fw_speed_target_m_s = prm[1]
            st.fw_speed_slew_m_s2 = abs(prm[2]) if finite(prm[2]) and prm[2] != 0 else math.inf
            return m.ACCEPTED
        elif cmd == mav.MAV_CMD_GUIDED_CHANGE_HEADING and finite(prm[1]):
            st.fw_heading_target_rad = math.radians(prm[1])
        elif cmd == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE and finite(prm[6]):
            st.fw_alt_target_m = prm[6] - self.home.alt_m if prm[6] > self.home.alt_m + 1.0 else prm[6]
        else:
            return m.DENIED
        st.att = None
        return m.ACCEPTED

    def decode_attitude(self, msg: mav.MAVLink_set_attitude_target_message) -> AttitudeTarget | None:
        """ArduPlane's handle_set_attitude_target: the mask names the fields taken; the yaw is a rudder command."""
        q = list(msg.q)
        if not finite(*q, msg.thrust):
            return None
        roll, pitch, yaw = quat_to_euler(q)
        use_roll, use_pitch, use_yaw, use_thrust = arduplane_attitude_fields(msg.type_mask)
        if not (use_roll or use_pitch or use_yaw or use_thrust):
            return None
        prev = self.state.att or AttitudeTarget(thrust=self.cfg.fixedwing.thrust_trim)
        rudder = max(-1.0, min(1.0, yaw / ARDUPLANE_FULL_RUDDER_RAD)) if use_yaw else None
        return AttitudeTarget(
            roll if use_roll else prev.roll_rad, pitch if use_pitch else prev.pitch_rad, yaw,
            msg.thrust if use_thrust else prev.thrust, self.now_s(), rudder, thrust_forced=use_thrust,
        )

"""The PX4 personality (multicopter and fixed wing), as PX4 SITL presents itself.

* UDP, clock running from boot; position telemetry from the start.
* Offboard needs a setpoint stream before the switch (DENIED otherwise, with a
  STATUSTEXT); offboard loss for COM_OF_LOSS_T -> Hold (AUTO_LOITER).
* Arming before the EKF is ready: TEMPORARILY_REJECTED, "Preflight Fail".
* NAV_TAKEOFF param7 is an AMSL altitude (NaN: MIS_TAKEOFF_ALT above home).
* Position + acceleration without velocity is followed as a position setpoint.
* EXTENDED_SYS_STATE and GPS_GLOBAL_ORIGIN (once the EKF is ready) at 1 Hz.
* NAV_RETURN_TO_LAUNCH / NAV_LAND (COMMAND_LONG) or the modes AUTO.RTL / AUTO.LAND: Return mode
  (RTL_RETURN_ALT, RTL_DESCEND_ALT, RTL_LAND_DELAY) and Land mode (MPC_LAND_SPEED below
  MPC_LAND_ALT1, MPC_Z_V_AUTO_DN above), for both airframes.
"""

from __future__ import annotations

import math
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_scenarios.builtin_vehicle import messages as m
from sitl_scenarios.builtin_vehicle.behaviour import CommonBehaviour
from sitl_scenarios.builtin_vehicle.personality import px4_custom_mode
from sitl_scenarios.builtin_vehicle.state import LandPlan, RtlPlan, Setpoint

__all__ = ["Px4Personality"]


class Px4Personality(CommonBehaviour):
    """PX4 (see the module docstring)."""

    name: ClassVar[str] = "px4"
    autopilot: ClassVar[int] = mav.MAV_AUTOPILOT_PX4
    transport_kind: ClassVar[str] = "udp"
    clock_waits_for_client: ClassVar[bool] = False
    flight_sw_version: ClassVar[int] = (1 << 24) | (15 << 16)
    modes: ClassVar[dict[str, int]] = {
        "manual": px4_custom_mode(1),
        "position": px4_custom_mode(3),
        "guided": px4_custom_mode(6),
        "hold": px4_custom_mode(4, 3),
        "takeoff": px4_custom_mode(4, 2),
        "land": px4_custom_mode(4, 6),
        "rtl": px4_custom_mode(4, 5),
    }
    initial_mode: ClassVar[str] = "hold"
    airborne_mode: ClassVar[str] = "hold"
    disarm_refused: ClassVar[int] = m.DENIED
    unknown_mode: ClassVar[int] = m.UNSUPPORTED
    takeoff_disarmed: ClassVar[int] = m.TEMPORARILY_REJECTED
    reposition_mode: ClassVar[str] = "hold"

    def initial_params(self) -> dict[str, float]:
        c = self.cfg
        return {
            "MAV_SYS_ID": float(c.sysid),
            "COM_OF_LOSS_T": c.offboard_loss_timeout_s,
            "MPC_XY_VEL_MAX": c.multicopter.max_speed_xy_m_s,
            "MPC_ACC_HOR_MAX": c.multicopter.max_accel_m_s2,
            "MIS_TAKEOFF_ALT": c.takeoff_alt_m,
            "FW_AIRSPD_TRIM": c.fixedwing.cruise_speed_m_s,
            "FW_AIRSPD_STALL": c.fixedwing.stall_speed_m_s,
            "FW_AIRSPD_MIN": c.fixedwing.min_speed_m_s,
            "FW_AIRSPD_MAX": c.fixedwing.max_speed_m_s,
            "MPC_TILTMAX_AIR": 45.0,  # PX4's default, deg
            "FW_R_LIM": math.degrees(c.fixedwing.max_bank_rad),
            # Return mode (rtl_params.c) and Land mode (MPC_LAND_*), PX4's defaults
            "RTL_RETURN_ALT": 60.0,
            "RTL_DESCEND_ALT": 30.0,
            "RTL_LAND_DELAY": 0.0,
            "MPC_LAND_SPEED": 0.7,
            "MPC_Z_V_AUTO_DN": 1.5,
            "MPC_LAND_ALT1": 10.0,
        }

    def rtl_plan(self, alt_m: float) -> RtlPlan:
        """Return mode: up to RTL_RETURN_ALT (or at the current altitude if higher), home, down to
        RTL_DESCEND_ALT, RTL_LAND_DELAY there (< 0: for ever), land; a fixed wing circles home at RTL_DESCEND_ALT."""
        p = self.params
        ret = max(alt_m, p["RTL_RETURN_ALT"])
        final = min(p["RTL_DESCEND_ALT"], ret)
        return RtlPlan(ret, final, -1.0 if self.fixedwing else p["RTL_LAND_DELAY"])

    def land_plan(self) -> LandPlan:
        p = self.params
        return LandPlan(p["MPC_LAND_SPEED"], p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_ALT1"])

    def decode_set_mode(self, custom_mode: int) -> tuple[int, int]:
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF

    def wanted_custom_mode(self, param2: float, param3: float) -> int:
        return px4_custom_mode(int(param2), int(param3))

    def _offboard_signal_age_s(self, now: float) -> float:
        st = self.state
        last = max(st.setpoint.t_rx_s if st.setpoint else -1e9, st.att.t_rx_s if st.att else -1e9)
        return now - last

    def refuse_mode(self, mode: str) -> int | None:
        if mode == "guided" and not self._offboard_signal_age_s(self.now_s()) < self.cfg.offboard_loss_timeout_s:
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard rejected: no offboard signal")
            return m.DENIED
        return None

    def prearm_failure(self) -> int:
        self.statustext(mav.MAV_SEVERITY_CRITICAL, "Arming denied: Preflight Fail: ekf2 missing data")
        return m.TEMPORARILY_REJECTED

    def takeoff(self, alt_param: float) -> int:
        if not self.state.armed:
            return self.takeoff_disarmed
        rel = alt_param - self.home.alt_m if math.isfinite(alt_param) else self.cfg.takeoff_alt_m
        self.state.takeoff_alt_m = max(rel, 1.0)
        self.enter_mode("takeoff")
        return m.ACCEPTED

    def invalid_target(self, pos: list[float] | None, acc: list[float] | None, yaw: float | None, now: float) -> None:
        if pos is not None and acc is not None:
            self.state.setpoint = Setpoint(pos=pos, acc=acc, yaw_rad=yaw, submode="pos", t_rx_s=now)
            return
        super().invalid_target(pos, acc, yaw, now)

    def failsafes(self, now: float) -> None:
        if self.state.mode == "guided" and self._offboard_signal_age_s(now) > self.cfg.offboard_loss_timeout_s:
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard signal, Hold")
            self.enter_mode("hold")

    def slow_extras(self) -> list[mav.MAVLink_message]:
        landed = mav.MAV_LANDED_STATE_ON_GROUND if self.physics.on_ground else mav.MAV_LANDED_STATE_IN_AIR
        out = [m.ENC.extended_sys_state_encode(0, landed)]
        if self.ekf_ready:
            out.append(m.gps_origin(self.now_s(), self.home))
        return out

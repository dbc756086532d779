"""What every personality does alike: message dispatch, commands, targets, parameters, telemetry streams.

:class:`CommonBehaviour` implements :class:`~sitl_scenarios.builtin_vehicle.personality.Personality`
in terms of its rules (the methods the PX4 and ArduPilot personalities override); it
has no ``if px4`` branch.
"""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.frames import geodetic_to_enu
from sitl_scenarios.builtin_vehicle import messages as m
from sitl_scenarios.builtin_vehicle.personality import Personality
from sitl_scenarios.builtin_vehicle.state import (
    ACC_BITS,
    POS_BITS,
    VEL_BITS,
    YAW_IGNORE,
    AttitudeTarget,
    Setpoint,
    finite,
    quat_to_euler,
)

__all__ = ["CommonBehaviour"]

log = logging.getLogger(__name__)

_SUBMODES = {
    (True, False, False): "pos", (False, True, False): "vel", (False, False, True): "acc",
    (True, True, False): "posvel", (False, True, True): "velacc", (True, True, True): "posvelacc",
}


def _param_name(param_id: str | bytes) -> str:
    return param_id.rstrip("\x00") if isinstance(param_id, str) else param_id.decode().rstrip("\x00")


class CommonBehaviour(Personality):
    """The shared half of every personality (see the module docstring)."""

    # ------------------------------------------------------------ streams
    def heartbeat(self) -> None:
        """Queue a HEARTBEAT."""
        self.emit(m.heartbeat(self.state, self.mav_type, self.autopilot, self.custom_mode(self.state.mode)))

    def fast_telemetry(self) -> None:
        """Position group (at ``telemetry_hz``) and, in guided on a copter, the sub-mode echo."""
        if not self.position_available():
            return
        t = self.now_s()
        p, v, yaw = self.physics.pos_vel()
        for msg in m.position_group(t, p, v, yaw, self.physics.roll_rad, self.home):
            self.emit(msg)
        if self.state.mode == "guided" and not self.fixedwing:
            echo = m.setpoint_echo(t, self.state)
            if echo is not None:
                self.emit(echo)

    def slow_telemetry(self) -> None:
        """1 Hz: SYS_STATUS, GPS_RAW_INT and :meth:`slow_extras`."""
        self.emit(m.sys_status(self.ekf_ready))
        p, v, _ = self.physics.pos_vel()
        self.emit(m.gps_raw(self.now_s(), self.ekf_ready, p, v, self.home))
        for msg in self.slow_extras():
            self.emit(msg)

    # ------------------------------------------------------------ receiving
    def handle(self, msg: mav.MAVLink_message) -> None:
        """Take one received message (replies go to the outbox)."""
        self.messages_in += 1
        kind = msg.get_type()
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        ours = getattr(msg, "target_system", None) == self.cfg.sysid
        if kind == "COMMAND_LONG" and msg.target_system in (0, self.cfg.sysid):
            prm = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            self.command(msg.command, prm, sender, is_int=False)
        elif kind == "COMMAND_INT" and msg.target_system in (0, self.cfg.sysid):
            prm = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z]
            self.command(msg.command, prm, sender, is_int=True, frame=msg.frame)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and ours:
            self.position_target(msg)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT" and ours:
            self.global_target(msg)
        elif kind == "SET_ATTITUDE_TARGET" and ours:
            self.attitude_target(msg)
        elif kind == "SET_MODE" and ours:
            self.set_mode(msg.base_mode, *self.decode_set_mode(msg.custom_mode))
        elif kind == "PARAM_REQUEST_LIST":
            for i, (name, val) in enumerate(self.params.items()):
                self.emit(m.ENC.param_value_encode(name.encode(), val, mav.MAV_PARAM_TYPE_REAL32, len(self.params), i))
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(_param_name(msg.param_id), msg.param_index)
        elif kind == "PARAM_SET":
            self._param_set(_param_name(msg.param_id), float(msg.param_value))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.emit(m.ENC.timesync_encode(int(self.clock.source.now_s() * 1e9), msg.ts1))

    def _param_read(self, name: str, index: int) -> None:
        names = list(self.params)
        if 0 <= index < len(names):
            name = names[index]
        if name in self.params:
            val = self.params[name]
            self.emit(m.ENC.param_value_encode(name.encode(), val, mav.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)))

    def _param_set(self, name: str, value: float) -> None:
        if name in self.params and math.isfinite(value):
            self.params[name] = value
            c = self.cfg
            if name == "COM_OF_LOSS_T":
                c.offboard_loss_timeout_s = value
            elif name == "GUID_TIMEOUT":
                c.guided_timeout_s = value
            elif name == "MPC_XY_VEL_MAX":
                c.multicopter.max_speed_xy_m_s = value
            elif name == "WPNAV_SPEED":
                c.multicopter.max_speed_xy_m_s = value / 100.0
            elif name == "WPNAV_ACCEL" and value > 0:
                c.multicopter.max_accel_m_s2 = value / 100.0
            elif name == "MIS_TAKEOFF_ALT":
                c.takeoff_alt_m = value
        self._param_read(name, -1)

    # ------------------------------------------------------------ commands
    def ack(self, command: int, result: int, sender: tuple[int, int]) -> None:
        """Queue a COMMAND_ACK."""
        self.emit(m.ENC.command_ack_encode(command, result, 0, 0, sender[0], sender[1]))

    def command(self, cmd: int, prm: list[float], sender: tuple[int, int], *, is_int: bool, frame: int = 0) -> None:
        """One COMMAND_LONG / COMMAND_INT (``prm[4:6]`` are degrees for COMMAND_INT); always ACKed."""
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self.arm(prm[0] > 0.5, prm[1] == 21196.0)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            result = self.set_mode(prm[0], prm[1], prm[2])
        elif cmd == mav.MAV_CMD_NAV_TAKEOFF:
            result = self.takeoff(prm[6])
        elif cmd in (mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            result = self.nav_command("land" if cmd == mav.MAV_CMD_NAV_LAND else "rtl")
        elif cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = int(prm[0]) if cmd == mav.MAV_CMD_REQUEST_MESSAGE else mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            reply = self._requested(msg_id)
            if reply is not None:
                self.ack(cmd, m.ACCEPTED, sender)
                self.emit(reply)
                return
            known = msg_id in (mav.MAVLINK_MSG_ID_HOME_POSITION, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            result = m.FAILED if known else m.UNSUPPORTED
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = m.ACCEPTED  # accepted; the stream rates stay those of the configuration
        elif cmd in (mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_CMD_GUIDED_CHANGE_HEADING, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE):
            result = self.guided_change(cmd, prm)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            if finite(prm[1]) and prm[1] > 0:
                self.state.fw_speed_target_m_s = prm[1]
            result = m.ACCEPTED
        elif cmd == mav.MAV_CMD_DO_REPOSITION:
            result = self.reposition(prm, frame) if self.reposition_allowed(is_int) else m.UNSUPPORTED
        else:
            result = m.UNSUPPORTED
        self.ack(cmd, result, sender)

    def _requested(self, msg_id: int) -> mav.MAVLink_message | None:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return m.autopilot_version(self.flight_sw_version, self.cfg.sysid)
        if not self.ekf_ready:
            return None
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return m.home_position(self.now_s(), self.home)
        if msg_id == mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return m.gps_origin(self.now_s(), self.home)
        return None

    def set_mode(self, base_mode: float, p2: float, p3: float) -> int:
        """DO_SET_MODE / SET_MODE: a MAV_RESULT."""
        wanted = self.mode_from_command(base_mode, p2, p3)
        if wanted is None:
            log.info("unknown mode %s/%s", p2, p3)
            return self.unknown_mode
        refused = self.refuse_mode(wanted)
        if refused is not None:
            return refused
        self.enter_mode(wanted)
        return m.ACCEPTED

    def enter_mode(self, mode: str) -> None:
        """Switch to ``mode``: hold where the vehicle is, end a paused start, then :meth:`on_mode_entered`."""
        st = self.state
        if mode == st.mode:
            return
        p, _, _ = self.physics.pos_vel()
        log.info("mode %s -> %s", st.mode, mode)
        st.mode = mode
        st.paused = False
        st.hold_point = p
        st.fw_loiter_center = [p[0], p[1]]
        st.fw_alt_target_m = max(-p[2], 0.0)
        st.fw_heading_target_rad = None
        if mode == "rtl":
            st.rtl = self.rtl_plan(max(-p[2], 0.0))
            log.info("RTL: return at %.1f m, then %.1f m above home", st.rtl.return_alt_m, st.rtl.final_alt_m)
        if mode == "land":
            st.land = self.land_plan()
        self.on_mode_entered(mode, p)
        if mode == "takeoff" and st.takeoff_alt_m is None:
            st.takeoff_alt_m = self.default_takeoff_alt_m()

    def arm(self, arm: bool, force: bool) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM: a MAV_RESULT."""
        st = self.state
        if not arm:
            if not self.physics.on_ground and not force:
                return self.disarm_refused
            st.armed = False
            st.takeoff_alt_m = None
            return m.ACCEPTED
        if st.armed:
            return m.ACCEPTED
        if not self.ekf_ready and not force:
            return self.prearm_failure()
        st.armed = True
        st.hold_point, _, _ = self.physics.pos_vel()
        log.info("armed")
        return m.ACCEPTED

    def global_to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """North, east (m) of a point in the vehicle's local frame."""
        e = geodetic_to_enu(lat_deg, lon_deg, self.home.alt_m, self.home)
        return float(e[1]), float(e[0])

    def reposition(self, prm: list[float], frame: int) -> int:
        """MAV_CMD_DO_REPOSITION to ``prm[4:7]`` (lat, lon deg, alt m): a MAV_RESULT."""
        if not (self.ekf_ready and finite(prm[4], prm[5])):
            return m.FAILED
        n, e = self.global_to_ned(prm[4], prm[5])
        alt = prm[6] if frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else prm[6] - self.home.alt_m
        self.enter_mode(self.reposition_mode)
        st = self.state
        st.hold_point = [n, e, -alt]
        st.fw_loiter_center = [n, e]
        st.fw_alt_target_m = alt
        st.att = None
        self.on_reposition(n, e, alt)
        return m.ACCEPTED

    # ------------------------------------------------------------ targets
    def position_target(self, msg: mav.MAVLink_set_position_target_local_ned_message) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: a setpoint with the sub-mode its type mask selects."""
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
            log.info("SET_POSITION_TARGET_LOCAL_NED frame %d not supported, ignored", msg.coordinate_frame)
            return
        if not self.accepts_local_target():
            return
        mask = msg.type_mask
        use_pos, use_vel, use_acc = not mask & POS_BITS, not mask & VEL_BITS, not mask & ACC_BITS
        pos = [msg.x, msg.y, msg.z] if use_pos else None
        vel = [msg.vx, msg.vy, msg.vz] if use_vel else None
        acc = [msg.afx, msg.afy, msg.afz] if use_acc else None
        if not finite(*(pos or []), *(vel or []), *(acc or [])):
            log.warning("non-finite setpoint ignored")
            return
        yaw = msg.yaw if not mask & YAW_IGNORE and math.isfinite(msg.yaw) else None
        now = self.now_s()
        submode = _SUBMODES.get((use_pos, use_vel, use_acc))
        if submode is None:
            self.invalid_target(pos, acc, yaw, now)
            return
        self.state.setpoint = Setpoint(pos=pos, vel=vel, acc=acc, yaw_rad=yaw, submode=submode, t_rx_s=now)
        if self.state.mode == "guided":
            self.state.paused = False  # followed now: the paused mid-flight start ends

    def global_target(self, msg: mav.MAVLink_set_position_target_global_int_message) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: a position setpoint (fixed wing: :meth:`plane_global_target`)."""
        if msg.type_mask & POS_BITS:
            return
        relative = msg.coordinate_frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        alt = msg.alt if relative else msg.alt - self.home.alt_m
        if self.fixedwing:
            self.plane_global_target(alt)
            return
        if not self.accepts_targets():
            return
        n, e = self.global_to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7)
        self.state.setpoint = Setpoint(pos=[n, e, -alt], submode="pos", t_rx_s=self.now_s())

    def decode_attitude(self, msg: mav.MAVLink_set_attitude_target_message) -> AttitudeTarget | None:
        """The attitude target a SET_ATTITUDE_TARGET sets (None: ignored); rate-only control is not modelled."""
        if msg.type_mask & 128:
            return None
        q = list(msg.q)
        if not finite(*q, msg.thrust):
            return None
        roll, pitch, yaw = quat_to_euler(q)
        thrust = 0.5 if msg.type_mask & 64 else msg.thrust
        return AttitudeTarget(roll, pitch, yaw, thrust, self.now_s())

    def attitude_target(self, msg: mav.MAVLink_set_attitude_target_message) -> None:
        """SET_ATTITUDE_TARGET (see :meth:`decode_attitude`)."""
        if not self.accepts_targets():
            return
        att = self.decode_attitude(msg)
        if att is None:
            return
        self.state.att = att
        self.state.fw_heading_target_rad = None
        if self.state.mode == "guided":
            self.state.paused = False  # followed now: the paused mid-flight start ends

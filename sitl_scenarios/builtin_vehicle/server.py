"""The built-in MAVLink vehicle: one instance, one process, one select() loop.

Speaks MAVLink 2 like a PX4 or ArduPilot SITL instance (see
:mod:`sitl_scenarios.builtin_vehicle.personality` and :mod:`sitl_scenarios.builtin_vehicle.transport`).
Physics runs at ``physics_hz`` (50 Hz), telemetry at ``telemetry_hz`` (10 Hz),
HEARTBEAT and SYS_STATUS at 1 Hz.

Reproduced real-SITL behaviours (ArduPilot personality):

* no ACK for SET_POSITION_TARGET_LOCAL_NED; POSITION_TARGET_LOCAL_NED echoes the
  sub-mode chosen; position+acceleration without velocity (3128) is rejected
  silently and the copter brakes to a hover;
* arming fails (MAV_RESULT_FAILED + "PreArm:" STATUSTEXT) for ``prearm_delay_s``
  after the clock starts; no position and no GPS_GLOBAL_ORIGIN before that;
* LOCAL_POSITION_NED is relative to the vehicle's own home (EKF origin);
* the TCP server waits for a client before the clock starts;
* velocity/acceleration targets older than GUID_TIMEOUT are zeroed (hover);
* ArduPlane GUIDED: SET_POSITION_TARGET_GLOBAL_INT changes only the altitude,
  SET_ATTITUDE_TARGET is followed, GUIDED_CHANGE_SPEED/HEADING/ALTITUDE accepted,
  DO_REPOSITION only as COMMAND_INT.

PX4 personality: offboard needs a setpoint stream before the switch (DENIED
otherwise); offboard loss for COM_OF_LOSS_T -> Hold (AUTO_LOITER).
"""

from __future__ import annotations

import logging
import math
import os
import select
import signal
import time
from dataclasses import dataclass
from types import FrameType

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.frames import GeoOrigin, enu_to_geodetic
from sitl_scenarios.builtin_vehicle.config import VehicleConfig
from sitl_scenarios.builtin_vehicle.dynamics import G_M_S2, FixedWing, Multicopter
from sitl_scenarios.builtin_vehicle.personality import personality_for
from sitl_scenarios.builtin_vehicle.transport import TcpServerTransport, Transport, UdpTransport

__all__ = ["VehicleServer", "SUBMODE_MASKS"]

log = logging.getLogger(__name__)

POS_BITS = 0b111
VEL_BITS = 0b111000
ACC_BITS = 0b111000000
YAW_IGNORE = 1024
YAW_RATE_IGNORE = 2048

#: Type mask echoed in POSITION_TARGET_LOCAL_NED for each guided sub-mode.
SUBMODE_MASKS = {
    "pos": 3576,
    "vel": 3527,
    "acc": 3135,
    "posvel": 3520,
    "velacc": 3079,
    "posvelacc": 3072,
}

_SENSORS = 0b1111111111  # gyro .. GPS, optical flow, vision position, laser, external GT
_GPS_BIT = 32


@dataclass
class _Setpoint:
    pos: list[float] | None = None
    vel: list[float] | None = None
    acc: list[float] | None = None
    yaw_rad: float | None = None
    submode: str = "pos"
    t_rx_s: float = 0.0


@dataclass
class _AttitudeTarget:
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    thrust: float = 0.5
    t_rx_s: float = 0.0
    #: ArduPlane: rudder -1..1 forced by the target's yaw field (None: coordinated yaw)
    rudder: float | None = None


#: ArduPlane GUIDED: a SET_ATTITUDE_TARGET yaw is a rudder command in centidegrees, full
#: rudder at 4500 (Plane::calc_nav_yaw_coordinated); yaw rate of full rudder in the model.
ARDUPLANE_FULL_RUDDER_RAD = math.radians(45.0)
RUDDER_YAW_RATE_RAD_S = math.radians(20.0)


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


def _quat_to_euler(q: list[float]) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class VehicleServer:
    """One built-in vehicle instance.

    Parameters
    ----------
    cfg:
        Validated settings.
    """

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.pers = personality_for(cfg.personality, cfg.airframe)
        self.fixedwing = cfg.airframe == "fixedwing"
        # Home (EKF origin): start position projected onto the scenario ground plane.
        sx, sy, sz = cfg.start_enu_m
        lat, lon, alt = enu_to_geodetic([sx, sy, 0.0], cfg.origin)
        self.home = GeoOrigin(lat, lon, alt)
        vx, vy, vz = cfg.start_vel_enu_m_s
        self.copter = Multicopter(limits=cfg.multicopter, pos_ned_m=[0.0, 0.0, -sz], vel_ned_m_s=[vy, vx, -vz])
        speed = math.hypot(vx, vy)
        self.plane = FixedWing(
            limits=cfg.fixedwing,
            pos_ned_m=[0.0, 0.0, -sz],
            airspeed_m_s=speed if sz > 0 else 0.0,
            heading_rad=math.atan2(vx, vy) if speed > 0 else 0.0,
        )
        if self.fixedwing and sz > 0 and speed < cfg.fixedwing.min_speed_m_s:
            self.plane.airspeed_m_s = cfg.fixedwing.cruise_speed_m_s
        self.airborne_start = sz > 0.0
        self.armed = self.airborne_start
        self.mode = self.pers.initial_mode
        if self.airborne_start:
            self.mode = "hold" if self.pers.is_px4 else ("guided" if not self.fixedwing else "hold")
        self.hold_point: list[float] = [0.0, 0.0, -sz]
        #: Mid-flight start: an airborne vehicle spawned with a velocity waits, paused at its start state
        #: (position fixed, telemetry reporting the start velocity; like ArduPilot SITL whose clock waits for
        #: a client), until the first mode change or a setpoint it follows; then its physics runs.  So a
        #: mission starts from the scenario's initial state however long the set-up took.  Without this a
        #: PX4 copter in Hold would brake and fly back to its spawn point, and a plane would circle in
        #: LOITER, before the mission starts (real SITL cannot be spawned airborne at all).
        self.paused: bool = self.airborne_start and speed > 0.0
        self.setpoint: _Setpoint | None = None
        self.att: _AttitudeTarget | None = None
        self.takeoff_alt_m: float | None = None
        self.fw_alt_target_m: float = sz
        self.fw_speed_target_m_s: float = cfg.fixedwing.cruise_speed_m_s
        self.fw_heading_target_rad: float | None = None
        self.fw_loiter_center: list[float] = [0.0, 0.0]
        self.mav = mav.MAVLink(None, srcSystem=cfg.sysid, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.transport: Transport
        if self.pers.is_px4:
            self.transport = UdpTransport(cfg.host, cfg.local_port, cfg.port)
        else:
            self.transport = TcpServerTransport(cfg.host, cfg.port)
        self.clock_start_s: float | None = time.monotonic() if self.pers.is_px4 else None
        self.params = self._initial_params()
        self._running = True
        #: If set, the loop ends when the parent process changes (the launcher died), like ArduPilot SITL.
        self.parent_pid: int | None = None
        self._prearm_warned = False
        self._origin_sent = False
        self.messages_in = 0

    # ------------------------------------------------------------------ params
    def _initial_params(self) -> dict[str, float]:
        c = self.cfg
        if self.pers.is_px4:
            return {
                "MAV_SYS_ID": float(c.sysid),
                "COM_OF_LOSS_T": c.offboard_loss_timeout_s,
                "MPC_XY_VEL_MAX": c.multicopter.max_speed_xy_m_s,
                "MPC_ACC_HOR_MAX": c.multicopter.max_accel_m_s2,
                "MIS_TAKEOFF_ALT": c.takeoff_alt_m,
                "FW_AIRSPD_TRIM": c.fixedwing.cruise_speed_m_s,
                "FW_AIRSPD_STALL": c.fixedwing.stall_speed_m_s,
                "FW_R_LIM": math.degrees(c.fixedwing.max_bank_rad),
            }
        params = {
            "MAV_SYSID": float(c.sysid),
            "GUID_TIMEOUT": c.guided_timeout_s,
            "WPNAV_SPEED": c.multicopter.max_speed_xy_m_s * 100.0,
            "WPNAV_ACCEL": c.multicopter.max_accel_m_s2 * 100.0,
            "ARSPD_FBW_MIN": c.fixedwing.min_speed_m_s,
            "TRIM_ARSPD_CM": c.fixedwing.cruise_speed_m_s * 100.0,
            "ROLL_LIMIT_DEG": math.degrees(c.fixedwing.max_bank_rad),
        }
        if self.fixedwing:
            params["TKOFF_ALT"] = 50.0  # ArduPlane: mode TAKEOFF climbs to it (m above home), default 50
        return params

    def _apply_param(self, name: str, value: float) -> None:
        c = self.cfg
        if name == "COM_OF_LOSS_T":
            c.offboard_loss_timeout_s = value
        elif name == "GUID_TIMEOUT":
            c.guided_timeout_s = value
        elif name == "MPC_XY_VEL_MAX":
            c.multicopter.max_speed_xy_m_s = value
        elif name == "WPNAV_SPEED":
            c.multicopter.max_speed_xy_m_s = value / 100.0
        elif name == "MIS_TAKEOFF_ALT":
            c.takeoff_alt_m = value

    # ------------------------------------------------------------------ clock
    def now_s(self) -> float:
        """Seconds since the vehicle's clock started (0 before it starts)."""
        return 0.0 if self.clock_start_s is None else time.monotonic() - self.clock_start_s

    @property
    def ekf_ready(self) -> bool:
        """True once the (simulated) EKF uses GPS: ``prearm_delay_s`` after the clock starts."""
        return self.clock_start_s is not None and self.now_s() >= self.cfg.prearm_delay_s

    # ------------------------------------------------------------------ sending
    def _send(self, msg: mav.MAVLink_message) -> None:
        self.transport.send(msg.pack(self.mav))

    def statustext(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT (and log it)."""
        log.info("STATUSTEXT %s", text)
        self._send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def _ack(self, command: int, result: int, sender: tuple[int, int]) -> None:
        self._send(self.mav.command_ack_encode(command, result, 0, 0, sender[0], sender[1]))

    def _heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == "guided":
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode != "manual":
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        self._send(self.mav.heartbeat_encode(self.pers.mav_type, self.pers.autopilot, base, self.pers.custom_mode(self.mode), status))

    def _sys_status(self) -> None:
        health = _SENSORS if self.ekf_ready else _SENSORS & ~_GPS_BIT
        self._send(self.mav.sys_status_encode(_SENSORS, _SENSORS, health, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0))

    def _pos_vel(self) -> tuple[list[float], list[float], float]:
        if self.fixedwing:
            return list(self.plane.pos_ned_m), self.plane.vel_ned_m_s, self.plane.yaw_rad
        return list(self.copter.pos_ned_m), list(self.copter.vel_ned_m_s), self.copter.yaw_rad

    def _gps_origin(self) -> None:
        h = self.home
        t_us = int(self.now_s() * 1e6)
        self._send(self.mav.gps_global_origin_encode(int(h.lat_deg * 1e7), int(h.lon_deg * 1e7), int(h.alt_m * 1000), t_us))

    def _home_position(self) -> None:
        h = self.home
        self._send(
            self.mav.home_position_encode(
                int(h.lat_deg * 1e7), int(h.lon_deg * 1e7), int(h.alt_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.now_s() * 1e6)
            )
        )

    def _autopilot_version(self) -> None:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        )
        ver = (1 << 24) | (15 << 16) if self.pers.is_px4 else (4 << 24) | (7 << 16)
        self._send(self.mav.autopilot_version_encode(caps, ver, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.cfg.sysid, [0] * 18))

    def _telemetry(self) -> None:
        t_ms = int(self.now_s() * 1000) & 0xFFFFFFFF
        if not self.ekf_ready and not self.pers.is_px4:
            return  # ArduPilot: no position before the EKF has an origin
        p, v, yaw = self._pos_vel()
        self._send(self.mav.local_position_ned_encode(t_ms, p[0], p[1], p[2], v[0], v[1], v[2]))
        lat, lon, alt = enu_to_geodetic([p[1], p[0], -p[2]], self.home)
        hdg = int(math.degrees(yaw) % 360.0 * 100)
        self._send(
            self.mav.global_position_int_encode(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(alt * 1000), int(-p[2] * 1000),
                int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), hdg,
            )
        )
        roll = self.plane.bank_rad if self.fixedwing else 0.0
        self._send(self.mav.attitude_encode(t_ms, roll, 0.0, math.remainder(yaw, 2 * math.pi), 0.0, 0.0, 0.0))
        sp = self.setpoint
        if sp is not None and self.mode == "guided" and not self.fixedwing:
            pos = sp.pos or [0.0, 0.0, 0.0]
            vel = sp.vel or [0.0, 0.0, 0.0]
            acc = sp.acc or [0.0, 0.0, 0.0]
            self._send(
                self.mav.position_target_local_ned_encode(
                    t_ms, mav.MAV_FRAME_LOCAL_NED, SUBMODE_MASKS[sp.submode], *pos, *vel, *acc, sp.yaw_rad or 0.0, 0.0
                )
            )

    def _slow_telemetry(self) -> None:
        self._sys_status()
        fix = 3 if self.ekf_ready else 1
        p, v, _ = self._pos_vel()
        lat, lon, alt = enu_to_geodetic([p[1], p[0], -p[2]], self.home)
        self._send(
            self.mav.gps_raw_int_encode(int(self.now_s() * 1e6), fix, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 80, 120, int(math.hypot(v[0], v[1]) * 100), 0, 10)
        )
        if self.pers.is_px4:
            landed = mav.MAV_LANDED_STATE_ON_GROUND if self._on_ground() else mav.MAV_LANDED_STATE_IN_AIR
            self._send(self.mav.extended_sys_state_encode(0, landed))
        if self.ekf_ready and (self.pers.is_px4 or not self._origin_sent):
            self._gps_origin()
            self._origin_sent = True

    def _on_ground(self) -> bool:
        return self.plane.on_ground if self.fixedwing else self.copter.on_ground

    # ------------------------------------------------------------------ receiving
    def handle(self, msg: mav.MAVLink_message) -> None:
        """Dispatch one received message."""
        self.messages_in += 1
        kind = msg.get_type()
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_LONG":
            if msg.target_system in (0, self.cfg.sysid):
                self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7], sender, is_int=False)
        elif kind == "COMMAND_INT":
            if msg.target_system in (0, self.cfg.sysid):
                self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z], sender, is_int=True, frame=msg.frame)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system == self.cfg.sysid:
                self._position_target(msg)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            if msg.target_system == self.cfg.sysid:
                self._global_target(msg)
        elif kind == "SET_ATTITUDE_TARGET":
            if msg.target_system == self.cfg.sysid:
                self._attitude_target(msg)
        elif kind == "SET_MODE":
            if msg.target_system == self.cfg.sysid:
                self._set_mode(msg.base_mode, msg.custom_mode if not self.pers.is_px4 else (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF)
        elif kind == "PARAM_REQUEST_LIST":
            for i, (name, val) in enumerate(self.params.items()):
                self._send(self.mav.param_value_encode(name.encode(), val, mav.MAV_PARAM_TYPE_REAL32, len(self.params), i))
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg.param_id, msg.param_index)
        elif kind == "PARAM_SET":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
            if name in self.params and math.isfinite(msg.param_value):
                self.params[name] = float(msg.param_value)
                self._apply_param(name, float(msg.param_value))
            self._param_read(name, -1)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(self.mav.timesync_encode(time.monotonic_ns(), msg.ts1))

    def _param_read(self, param_id: str | bytes, index: int) -> None:
        name = param_id.rstrip("\x00") if isinstance(param_id, str) else param_id.decode().rstrip("\x00")
        names = list(self.params)
        if 0 <= index < len(names):
            name = names[index]
        if name in self.params:
            self._send(self.mav.param_value_encode(name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)))

    def _set_mode(self, base_mode: float, p2: float, p3: float) -> int:
        wanted = self.pers.mode_from_command(base_mode, p2, p3)
        if wanted is None:
            log.info("unknown mode %s/%s", p2, p3)
            return mav.MAV_RESULT_FAILED if not self.pers.is_px4 else mav.MAV_RESULT_UNSUPPORTED
        if wanted == "guided" and self.pers.is_px4:
            fresh = (self.setpoint is not None and self.now_s() - self.setpoint.t_rx_s < self.cfg.offboard_loss_timeout_s) or (
                self.att is not None and self.now_s() - self.att.t_rx_s < self.cfg.offboard_loss_timeout_s
            )
            if not fresh:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard rejected: no offboard signal")
                return mav.MAV_RESULT_DENIED
        if wanted == "guided" and not self.pers.is_px4 and not self.ekf_ready:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mode change to GUIDED failed: requires position")
            return mav.MAV_RESULT_FAILED
        self._enter_mode(wanted)
        return mav.MAV_RESULT_ACCEPTED

    def _enter_mode(self, mode: str) -> None:
        if mode == self.mode:
            return
        p, _, _ = self._pos_vel()
        log.info("mode %s -> %s", self.mode, mode)
        self.mode = mode
        self.paused = False
        self.hold_point = p
        self.fw_loiter_center = [p[0], p[1]]
        self.fw_alt_target_m = max(-p[2], 0.0)
        self.fw_heading_target_rad = None
        if mode == "guided" and not self.pers.is_px4:
            # ArduPilot: entering GUIDED holds the current position until a target arrives.
            self.setpoint = _Setpoint(pos=p, submode="pos", t_rx_s=self.now_s())
        if mode == "takeoff" and self.takeoff_alt_m is None:
            self.takeoff_alt_m = self.params.get("TKOFF_ALT", self.cfg.takeoff_alt_m)  # ArduPlane only has TKOFF_ALT

    def _arm(self, arm: bool, force: bool) -> int:
        if not arm:
            if not self._on_ground() and not force:
                return mav.MAV_RESULT_FAILED if not self.pers.is_px4 else mav.MAV_RESULT_DENIED
            self.armed = False
            self.takeoff_alt_m = None
            return mav.MAV_RESULT_ACCEPTED
        if self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if not self.ekf_ready and not force:
            if self.pers.is_px4:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "Arming denied: Preflight Fail: ekf2 missing data")
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "PreArm: EKF3 waiting for GPS config data")
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
            return mav.MAV_RESULT_FAILED
        self.armed = True
        p, _, _ = self._pos_vel()
        self.hold_point = p
        log.info("armed")
        return mav.MAV_RESULT_ACCEPTED

    def _takeoff(self, alt_param: float) -> int:
        if not self.armed:
            return mav.MAV_RESULT_FAILED if not self.pers.is_px4 else mav.MAV_RESULT_TEMPORARILY_REJECTED
        if self.pers.is_px4:
            # PX4: param7 is AMSL altitude; NaN -> MIS_TAKEOFF_ALT above home.
            rel = alt_param - self.home.alt_m if math.isfinite(alt_param) else self.cfg.takeoff_alt_m
            self.takeoff_alt_m = max(rel, 1.0)
            self._enter_mode("takeoff")
            return mav.MAV_RESULT_ACCEPTED
        if self.fixedwing:
            self.takeoff_alt_m = alt_param if math.isfinite(alt_param) and alt_param > 0 else 30.0
            self._enter_mode("takeoff")
            return mav.MAV_RESULT_ACCEPTED
        if self.mode != "guided" or not self._on_ground():
            return mav.MAV_RESULT_FAILED
        self.takeoff_alt_m = alt_param if math.isfinite(alt_param) and alt_param > 0 else 1.0
        p, _, _ = self._pos_vel()
        self.setpoint = _Setpoint(pos=[p[0], p[1], -self.takeoff_alt_m], submode="pos", t_rx_s=self.now_s())
        return mav.MAV_RESULT_ACCEPTED

    def _command(self, cmd: int, prm: list[float], sender: tuple[int, int], *, is_int: bool, frame: int = 0) -> None:
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm(prm[0] > 0.5, prm[1] == 21196.0)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(prm[0], prm[1], prm[2])
        elif cmd == mav.MAV_CMD_NAV_TAKEOFF:
            result = self._takeoff(prm[6])
        elif cmd == mav.MAV_CMD_NAV_LAND:
            self._enter_mode("land")
            result = mav.MAV_RESULT_ACCEPTED
        elif cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter_mode("rtl")
            result = mav.MAV_RESULT_ACCEPTED
        elif cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = int(prm[0]) if cmd == mav.MAV_CMD_REQUEST_MESSAGE else mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            senders = {
                mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
                mav.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
                mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_origin,
            }
            if msg_id in senders and (msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION or self.ekf_ready):
                result = mav.MAV_RESULT_ACCEPTED
                self._ack(cmd, result, sender)
                senders[msg_id]()
                return
            result = mav.MAV_RESULT_FAILED if msg_id in senders else mav.MAV_RESULT_UNSUPPORTED
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = mav.MAV_RESULT_ACCEPTED
        elif cmd in (mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_CMD_GUIDED_CHANGE_HEADING, mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE):
            result = self._guided_change(cmd, prm)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            if _finite(prm[1]) and prm[1] > 0:
                self.fw_speed_target_m_s = prm[1]
            result = mav.MAV_RESULT_ACCEPTED
        elif cmd == mav.MAV_CMD_DO_REPOSITION:
            result = self._reposition(prm, frame) if (is_int or self.pers.is_px4) else mav.MAV_RESULT_UNSUPPORTED
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result, sender)

    def _guided_change(self, cmd: int, prm: list[float]) -> int:
        if not self.fixedwing or self.pers.is_px4:
            return mav.MAV_RESULT_UNSUPPORTED
        if self.mode != "guided":
            return mav.MAV_RESULT_FAILED
        self.paused = False
        if cmd == mav.MAV_CMD_GUIDED_CHANGE_SPEED and _finite(prm[1]) and prm[1] > 0:
            self.fw_speed_target_m_s = prm[1]
        elif cmd == mav.MAV_CMD_GUIDED_CHANGE_HEADING and _finite(prm[1]):
            self.fw_heading_target_rad = math.radians(prm[1])
        elif cmd == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE and _finite(prm[6]):
            self.fw_alt_target_m = prm[6] - self.home.alt_m if prm[6] > self.home.alt_m + 1.0 else prm[6]
        else:
            return mav.MAV_RESULT_DENIED
        self.att = None
        return mav.MAV_RESULT_ACCEPTED

    def _global_to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        from onboard.autopilot.frames import geodetic_to_enu

        e = geodetic_to_enu(lat_deg, lon_deg, self.home.alt_m, self.home)
        return float(e[1]), float(e[0])

    def _reposition(self, prm: list[float], frame: int) -> int:
        if not (self.ekf_ready and _finite(prm[4], prm[5])):
            return mav.MAV_RESULT_FAILED
        n, e = self._global_to_ned(prm[4], prm[5])
        alt = prm[6] if frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else prm[6] - self.home.alt_m
        self._enter_mode("guided" if not self.pers.is_px4 else "hold")
        self.hold_point = [n, e, -alt]
        self.fw_loiter_center = [n, e]
        self.fw_alt_target_m = alt
        self.att = None
        if not self.pers.is_px4 and not self.fixedwing:
            self.setpoint = _Setpoint(pos=[n, e, -alt], submode="pos", t_rx_s=self.now_s())
        return mav.MAV_RESULT_ACCEPTED

    def _position_target(self, msg: mav.MAVLink_set_position_target_local_ned_message) -> None:
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
            log.info("SET_POSITION_TARGET_LOCAL_NED frame %d not supported, ignored", msg.coordinate_frame)
            return
        if not self.pers.is_px4 and (self.mode != "guided" or self.fixedwing):
            return  # ArduCopter: only in GUIDED; ArduPlane: local targets not supported
        mask = msg.type_mask
        use_pos = not mask & POS_BITS
        use_vel = not mask & VEL_BITS
        use_acc = not mask & ACC_BITS
        pos = [msg.x, msg.y, msg.z] if use_pos else None
        vel = [msg.vx, msg.vy, msg.vz] if use_vel else None
        acc = [msg.afx, msg.afy, msg.afz] if use_acc else None
        if not _finite(*(pos or []), *(vel or []), *(acc or [])):
            log.warning("non-finite setpoint ignored")
            return
        yaw = msg.yaw if not mask & YAW_IGNORE and math.isfinite(msg.yaw) else None
        now = self.now_s()
        submode = {
            (True, False, False): "pos",
            (False, True, False): "vel",
            (False, False, True): "acc",
            (True, True, False): "posvel",
            (False, True, True): "velacc",
            (True, True, True): "posvelacc",
        }.get((use_pos, use_vel, use_acc))
        if submode is None:
            if self.pers.is_px4 and use_pos and use_acc:
                self.setpoint = _Setpoint(pos=pos, acc=acc, yaw_rad=yaw, submode="pos", t_rx_s=now)
                return
            # ArduCopter: "input is not valid so stop": brake to a hover where it is.
            p, _, _ = self._pos_vel()
            self.setpoint = _Setpoint(pos=p, submode="pos", t_rx_s=now)
            log.info("type_mask %d rejected, braking", mask)
            return
        self.setpoint = _Setpoint(pos=pos, vel=vel, acc=acc, yaw_rad=yaw, submode=submode, t_rx_s=now)
        if self.mode == "guided":
            self.paused = False  # followed now: the paused mid-flight start ends

    def _global_target(self, msg: mav.MAVLink_set_position_target_global_int_message) -> None:
        mask = msg.type_mask
        if mask & POS_BITS:
            return
        alt = msg.alt if msg.coordinate_frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else msg.alt - self.home.alt_m
        if self.fixedwing:
            if self.mode == "guided" and not self.pers.is_px4:
                self.fw_alt_target_m = alt  # ArduPlane: only the altitude changes
            return
        if not self.pers.is_px4 and self.mode != "guided":
            return
        n, e = self._global_to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7)
        self.setpoint = _Setpoint(pos=[n, e, -alt], submode="pos", t_rx_s=self.now_s())

    def _attitude_target(self, msg: mav.MAVLink_set_attitude_target_message) -> None:
        arduplane = self.fixedwing and not self.pers.is_px4
        if msg.type_mask & 128 and not arduplane:
            return  # attitude ignored: rate-only control not modelled
        if not self.pers.is_px4 and self.mode != "guided":
            return
        q = list(msg.q)
        if not _finite(*q, msg.thrust):
            return
        roll, pitch, yaw = _quat_to_euler(q)
        thrust = 0.5 if msg.type_mask & 64 else msg.thrust
        rudder = None
        if arduplane:
            use_roll, use_pitch, use_yaw, use_thrust = arduplane_attitude_fields(msg.type_mask)
            if not (use_roll or use_pitch or use_yaw or use_thrust):
                return
            prev = self.att or _AttitudeTarget(thrust=self.cfg.fixedwing.thrust_trim)
            roll = roll if use_roll else prev.roll_rad
            pitch = pitch if use_pitch else prev.pitch_rad
            thrust = msg.thrust if use_thrust else prev.thrust
            if use_yaw:  # real ArduPlane: the yaw angle becomes the rudder command
                rudder = max(-1.0, min(1.0, yaw / ARDUPLANE_FULL_RUDDER_RAD))
        self.att = _AttitudeTarget(roll, pitch, yaw, thrust, self.now_s(), rudder)
        self.fw_heading_target_rad = None
        if self.mode == "guided":
            self.paused = False  # followed now: the paused mid-flight start ends

    # ------------------------------------------------------------------ physics
    def physics_step(self, dt_s: float) -> None:
        """One physics step: mode logic, failsafes, dynamics (none while a mid-flight start is paused)."""
        if self.paused:
            return
        now = self.now_s()
        if self.mode == "guided" and self.pers.is_px4:
            last = max(self.setpoint.t_rx_s if self.setpoint else -1e9, self.att.t_rx_s if self.att else -1e9)
            if now - last > self.cfg.offboard_loss_timeout_s:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard signal, Hold")
                self._enter_mode("hold")
        if self.fixedwing:
            self._plane_step(dt_s, now)
        else:
            self._copter_step(dt_s, now)

    def _copter_step(self, dt_s: float, now: float) -> None:
        c = self.copter
        accel = [0.0, 0.0, 0.0]
        if self.armed:
            if self.mode == "guided":
                sp = self.setpoint
                if sp is not None and sp.submode in ("vel", "acc", "velacc", "posvel", "posvelacc") and not self.pers.is_px4:
                    if now - sp.t_rx_s > self.cfg.guided_timeout_s:  # GUID_TIMEOUT: stop
                        self.setpoint = sp = _Setpoint(pos=list(c.pos_ned_m), submode="pos", t_rx_s=now)
                if sp is None:
                    accel = c.accel_for(self.hold_point, None, None)
                elif self.att is not None and self.att.t_rx_s > sp.t_rx_s:
                    accel = self._copter_attitude_accel()
                else:
                    accel = c.accel_for(sp.pos, sp.vel, sp.acc)
                    if sp.pos is None and sp.vel is None and sp.acc is not None:
                        pass
                if self.takeoff_alt_m is not None and -c.pos_ned_m[2] >= self.takeoff_alt_m - 0.2:
                    self.takeoff_alt_m = None
            elif self.mode == "takeoff":
                tgt = [self.hold_point[0], self.hold_point[1], -(self.takeoff_alt_m or self.cfg.takeoff_alt_m)]
                accel = c.accel_for(tgt, None, None)
                if abs(c.pos_ned_m[2] - tgt[2]) < 0.2:
                    self.takeoff_alt_m = None
                    self._enter_mode("hold")
            elif self.mode in ("hold", "position", "brake"):
                accel = c.accel_for(self.hold_point, None, None)
            elif self.mode == "land":
                accel = c.accel_for([self.hold_point[0], self.hold_point[1], c.pos_ned_m[2]], [0.0, 0.0, 0.7], None)
                accel[2] = c.limits.kv_1_s * (0.7 - c.vel_ned_m_s[2])
            elif self.mode == "rtl":
                alt = min(c.pos_ned_m[2], -10.0)
                if math.hypot(c.pos_ned_m[0], c.pos_ned_m[1]) < 1.0:
                    self.hold_point = [0.0, 0.0, 0.0]
                    self._enter_mode("land")
                accel = c.accel_for([0.0, 0.0, alt], None, None)
            else:  # manual, no pilot: level, damp velocity
                accel = c.accel_for(None, [0.0, 0.0, 0.0], None)
            if self.mode == "land" and c.on_ground:
                self.armed = False
                log.info("landed, disarmed")
            if c.on_ground and self.mode in ("manual",) and accel[2] > 0:
                accel[2] = 0.0
        c.step(accel, dt_s, self.armed)

    def _copter_attitude_accel(self) -> list[float]:
        a = self.att
        assert a is not None
        fwd = -G_M_S2 * math.tan(a.pitch_rad)
        right = G_M_S2 * math.tan(a.roll_rad)
        cy, sy = math.cos(a.yaw_rad), math.sin(a.yaw_rad)
        return [fwd * cy - right * sy, fwd * sy + right * cy, -(a.thrust - 0.5) * 2.0 * G_M_S2]

    def _plane_step(self, dt_s: float, now: float) -> None:
        pl = self.plane
        lim = pl.limits
        if not self.armed:
            pl.step(0.0, 0.0, 0.0, dt_s, False)
            return
        alt = -pl.pos_ned_m[2]
        att = self.att
        if att is not None and now - att.t_rx_s > self.cfg.guided_timeout_s:
            self.att = att = None  # attitude target timed out: loiter
        if self.mode == "takeoff" or (self.mode == "guided" and pl.on_ground):
            target_alt = self.takeoff_alt_m or 30.0
            climb = lim.max_climb_m_s if pl.airspeed_m_s >= lim.min_speed_m_s else 0.0
            pl.step(0.0, climb, 1.0, dt_s, True)
            if alt >= target_alt - 1.0:
                self.takeoff_alt_m = None
                self._enter_mode("hold")
            return
        if self.mode == "guided" and att is not None:
            climb = pl.airspeed_m_s * math.sin(att.pitch_rad)
            rudder_rate = 0.0 if att.rudder is None else att.rudder * RUDDER_YAW_RATE_RAD_S
            pl.step(att.roll_rad, climb, att.thrust, dt_s, True, yaw_rate_extra_rad_s=rudder_rate)
            return
        # loiter / heading hold / land: built-in guidance
        if self.mode == "rtl":
            self.fw_loiter_center = [0.0, 0.0]
        if self.mode == "land":
            self.fw_alt_target_m = 0.0
        climb = max(-lim.max_climb_m_s, min(lim.max_climb_m_s, 0.5 * (self.fw_alt_target_m - alt)))
        if self.mode == "guided" and self.fw_heading_target_rad is not None:
            err = math.remainder(self.fw_heading_target_rad - pl.heading_rad, 2 * math.pi)
            bank = math.atan(pl.airspeed_m_s * 0.8 * err / G_M_S2)
        else:
            bank = self._loiter_bank()
        thrust = lim.thrust_trim + (self.fw_speed_target_m_s - pl.airspeed_m_s) * 0.5 * (1.0 - lim.thrust_trim) / lim.thrust_accel_m_s2 * 2.0
        pl.step(bank, climb, max(0.05, min(1.0, thrust)), dt_s, True)
        if self.mode == "land" and alt < 0.1:
            self.armed = False
            pl.airspeed_m_s = 0.0

    def _loiter_bank(self) -> float:
        pl = self.plane
        r_m = pl.limits.loiter_radius_m
        dn = pl.pos_ned_m[0] - self.fw_loiter_center[0]
        de = pl.pos_ned_m[1] - self.fw_loiter_center[1]
        d = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        course = bearing + math.pi / 2 + math.atan((d - r_m) / (0.5 * r_m))  # clockwise circle
        err = math.remainder(course - pl.heading_rad, 2 * math.pi)
        v = max(pl.airspeed_m_s, 1.0)
        ff = v * v / r_m if d < 2 * r_m else 0.0
        return math.atan((ff + v * 1.0 * err) / G_M_S2)

    # ------------------------------------------------------------------ loop
    def stop(self, *_: object) -> None:
        """Ask :meth:`run` to return."""
        self._running = False

    def run(self, duration_s: float | None = None) -> None:
        """Serve until :meth:`stop`, SIGTERM/SIGINT, or ``duration_s`` of wall time."""
        cfg = self.cfg
        dt = 1.0 / cfg.physics_hz
        t_start = time.monotonic()
        next_phys = next_tel = next_slow = t_start
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        log.info(
            "vehicle %d (%s %s, sysid %d) on %s port %d", cfg.instance, cfg.personality, cfg.airframe, cfg.sysid,
            "UDP" if self.pers.is_px4 else "TCP", cfg.port,
        )
        try:
            while self._running:
                now = time.monotonic()
                if duration_s is not None and now - t_start > duration_s:
                    break
                wait = max(0.0, min(next_phys, next_tel) - now) if self.clock_start_s is not None else 0.2
                ready, _, _ = select.select(self.transport.sockets(), [], [], wait)
                for sock in ready:
                    data = self.transport.readable(sock)
                    if self.clock_start_s is None and self.transport.has_peer:
                        self.clock_start_s = time.monotonic()  # ArduPilot: clock starts with the first client
                        next_phys = next_tel = next_slow = self.clock_start_s
                    if data:
                        for msg in parser.parse_buffer(data) or []:
                            if msg.get_type() == "BAD_DATA":
                                continue
                            try:
                                self.handle(msg)
                            except (ValueError, TypeError, OverflowError) as exc:  # a bad message never stops the vehicle
                                log.warning("bad %s ignored: %s", msg.get_type(), exc)
                if self.clock_start_s is None:
                    continue
                now = time.monotonic()
                steps = 0
                while now >= next_phys and steps < 10:
                    self.physics_step(dt)
                    next_phys += dt
                    steps += 1
                if now - next_phys > 1.0:  # overloaded: do not try to catch up forever
                    next_phys = now
                if now >= next_slow:
                    if self.parent_pid is not None and os.getppid() != self.parent_pid:
                        log.warning("launcher process %d exited; stopping", self.parent_pid)
                        break
                    self._heartbeat()
                    self._slow_telemetry()
                    next_slow += 1.0
                if now >= next_tel:
                    self._telemetry()
                    next_tel += 1.0 / cfg.telemetry_hz
                    if now - next_tel > 1.0:
                        next_tel = now
        finally:
            self.transport.close()


def install_signal_handlers(server: VehicleServer) -> None:
    """SIGTERM and SIGINT stop the server cleanly."""

    def _handler(signum: int, frame: FrameType | None) -> None:
        server.stop()

    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGINT, _handler)

"""The MAVLink adapter: one :class:`AutopilotLink` per UAV, over pymavlink.

Lifecycle (all methods block with bounded waits)::

    link = connect("tcp:127.0.0.1:5760", "ardupilot-copter", sysid=245, compid=191,
                   target_system=1, origin=GeoOrigin(...), name="uav1")
    link.wait_ready(60.0)       # HEARTBEAT, right vehicle type, EKF origin, position
    link.start_guided()         # ArduPilot: GUIDED before arming
    link.arm(60.0)              # retries while pre-arm fails
    link.takeoff(10.0)
    link.start_offboard()       # PX4: stream, then Offboard; ArduPilot: GUIDED
    link.send_acceleration(a_enu_m_s2, t_s)   # every 0.1 s from the MPC
    link.hold(); link.close()

Threads: one receiver (state, ACKs, STATUSTEXT), one timer (1 Hz HEARTBEAT as an
onboard controller, setpoint re-send at ``stream_hz``, stall watchdog).
"""

from __future__ import annotations

import logging
import math
import os
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from onboard.errors import LinkError
from onboard.autopilot.address import Address, parse_address
from onboard.autopilot.errors import (
    ArmRejectedError,
    CommandRefusedError,
    InvalidSetpointError,
    ModeRejectedError,
    NoHeartbeatError,
    TimeoutWaitingError,
    WrongVehicleError,
)
from onboard.autopilot.fixedwing import FixedWingSettings, accel_to_attitude, euler_to_quaternion
from onboard.autopilot.frames import FrameMap, GeoOrigin
from onboard.autopilot.profiles import Profile, get_profile
from onboard.autopilot.reference import Reference, ReferenceIntegrator, ReferenceLimits
from onboard.autopilot.watchdog import Watchdog

if TYPE_CHECKING:
    from onboard.autopilot.mavsdk_backend import MavsdkLink

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 frames
from pymavlink import mavutil  # noqa: E402

__all__ = ["LinkSettings", "VehicleState", "AutopilotLink", "connect", "Setpoint"]

log = logging.getLogger(__name__)
mav = mavutil.mavlink


def _result_name(result: int | None) -> str:
    if result is None:
        return "no COMMAND_ACK"
    entry = mav.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)


@dataclass(frozen=True)
class LinkSettings:
    """Settings of one autopilot link.

    Attributes
    ----------
    stream_hz: setpoint re-send rate while flying the guided mode, Hz (>= 10; PX4 needs > 2).
    heartbeat_hz: HEARTBEAT rate as MAV_TYPE_ONBOARD_CONTROLLER, Hz.
    telemetry_hz: rate asked for LOCAL_POSITION_NED / GLOBAL_POSITION_INT / ATTITUDE, Hz.
    stall_timeout_s: watchdog: no command for this long -> stop streaming, command hold, s.
    ack_timeout_s: wait for one COMMAND_ACK, s.
    command_retries: COMMAND_LONG re-sends without an ACK.
    handover_s: multicopter: after :meth:`AutopilotLink.start_offboard` and until the first command, the
        stream continues the measured velocity (position advancing with it) for at most this long, then
        holds a position; s.
    limits: reference clamps (speed, acceleration, leash).
    fixedwing: fixed-wing conversion settings.
    tlog_path: record received MAVLink here (``.tlog``), or None.
    """

    stream_hz: float = 10.0
    heartbeat_hz: float = 1.0
    telemetry_hz: float = 10.0
    stall_timeout_s: float = 0.5
    ack_timeout_s: float = 1.5
    command_retries: int = 3
    handover_s: float = 2.0
    limits: ReferenceLimits = field(default_factory=ReferenceLimits)
    fixedwing: FixedWingSettings = field(default_factory=FixedWingSettings)
    tlog_path: Path | None = None

    def __post_init__(self) -> None:
        if not 10.0 <= self.stream_hz <= 100.0:
            raise ValueError(f"LinkSettings.stream_hz must be in 10..100 Hz, got {self.stream_hz}")
        for name in ("heartbeat_hz", "telemetry_hz", "stall_timeout_s", "ack_timeout_s", "handover_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LinkSettings.{name} must be > 0, got {v}")


@dataclass(frozen=True)
class VehicleState:
    """The vehicle in the scenario's shared ENU frame.

    Attributes
    ----------
    position_enu_m: position, scenario ENU, m.
    velocity_enu_m_s: velocity, scenario ENU, m/s.
    yaw_rad: ENU yaw (CCW from east), rad.
    armed: HEARTBEAT safety-armed flag.
    mode: profile mode name (e.g. ``offboard``, ``guided``, ``hold``).
    t_last_msg_s: ``time.monotonic()`` of the last message from the vehicle, s.
    t_position_s: ``time.monotonic()`` of the last position update, s.
    """

    position_enu_m: NDArray[np.float64]
    velocity_enu_m_s: NDArray[np.float64]
    yaw_rad: float
    armed: bool
    mode: str
    t_last_msg_s: float
    t_position_s: float


@dataclass(frozen=True)
class Setpoint:
    """What :meth:`AutopilotLink.send_acceleration` put on the wire (for logs and tests).

    ``reference`` is in scenario ENU; ``mask`` is the type_mask (position targets) or
    the SET_ATTITUDE_TARGET mask (fixed-wing); ``t_wire_s`` the monotonic send time, s.
    """

    reference: Reference | None
    mask: int
    t_wire_s: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    thrust: float = 0.0


class AutopilotLink:
    """One autopilot over MAVLink; create with :func:`connect`."""

    def __init__(
        self,
        address: Address,
        profile: Profile,
        *,
        sysid: int,
        compid: int,
        target_system: int | None,
        origin: GeoOrigin,
        name: str,
        settings: LinkSettings,
        connect_timeout_s: float,
    ) -> None:
        self.address = address
        self.profile = profile
        self.name = name
        self.settings = settings
        self.origin = origin
        self.sysid = sysid
        self.compid = compid
        self.target_system = target_system
        self.target_component = mav.MAV_COMP_ID_AUTOPILOT1
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._conn = self._open(connect_timeout_s)
        # our own tlog writer: pymavlink's setup_logfile records nothing on UDP links (mavudp.recv_msg skips it)
        self._tlog = open(settings.tlog_path, "wb") if settings.tlog_path is not None else None  # noqa: SIM115
        self._tlog_lock = threading.Lock()
        self._closed = False
        self._t0 = time.monotonic()
        # state (under _lock)
        self._hb: object | None = None
        self._t_last_msg = 0.0
        self._t_pos = 0.0
        self._pos_ned = np.zeros(3)
        self._vel_ned = np.zeros(3)
        self._yaw_ned = 0.0
        self._global: tuple[float, float, float] | None = None
        self._vehicle_origin: GeoOrigin | None = None
        self._map: FrameMap | None = None
        self._acks: dict[int, int] = {}
        self._statustexts: deque[str] = deque(maxlen=20)
        self._params: dict[str, float] = {}  # PARAM_VALUE echoes
        self.last_position_target: object | None = None
        # streaming
        self._integrator = ReferenceIntegrator(settings.limits)
        self._streaming = False
        self._last_msg_out: object | None = None
        #: multicopter handover stream (start_offboard until the first command): reference and its monotonic time
        self._handover: tuple[Reference, float] | None = None
        self._t_last_out = 0.0
        self.watchdog = Watchdog(settings.stall_timeout_s)
        self.last_setpoint: Setpoint | None = None
        self._rx = threading.Thread(target=self._rx_loop, name=f"mavlink-rx-{name}", daemon=True)
        self._timer = threading.Thread(target=self._timer_loop, name=f"mavlink-timer-{name}", daemon=True)
        self._rx.start()
        self._timer.start()

    # ------------------------------------------------------------ connection
    def _open(self, timeout_s: float) -> mavutil.mavfile:
        a = self.address
        kwargs: dict[str, object] = {"source_system": self.sysid, "source_component": self.compid, "dialect": "ardupilotmega"}
        if a.scheme == "serial":
            kwargs["baud"] = a.port
        if a.scheme == "tcp":
            kwargs["retries"] = max(1, int(timeout_s))
        try:
            conn = mavutil.mavlink_connection(a.pymavlink_device(), **kwargs)
        except (OSError, Exception) as exc:  # pymavlink raises bare socket errors / SerialException
            raise LinkError(f"UAV {self.name}: cannot open {a}: {exc}") from exc
        return conn

    def close(self) -> None:
        """Stop streaming, stop the threads, close the link (idempotent)."""
        if self._closed:
            return
        self._streaming = False
        self._closed = True
        self._rx.join(2.0)
        self._timer.join(2.0)
        try:
            self._conn.close()
        except OSError:
            pass
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    def __enter__(self) -> AutopilotLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ threads
    def _tlog_write(self, msg: object) -> None:
        """Append one message to the tlog: 8-byte big-endian unix time (us), then the frame (both directions)."""
        if self._tlog is None:
            return
        buf = msg.get_msgbuf()  # type: ignore[attr-defined]
        with self._tlog_lock:
            if self._tlog is not None and buf:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6) & ~3) + bytes(buf))

    def _send(self, msg: object) -> None:
        with self._send_lock:
            self._conn.mav.send(msg)
        self._tlog_write(msg)

    def _rx_loop(self) -> None:
        while not self._closed:
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError) as exc:
                if self._closed:
                    return
                log.debug("UAV %s receive error: %s", self.name, exc)
                time.sleep(0.1)
                continue
            if msg is not None:
                if msg.get_type() != "BAD_DATA":  # type: ignore[attr-defined]
                    self._tlog_write(msg)
                self._on_message(msg)

    def _on_message(self, msg: object) -> None:  # noqa: C901
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "BAD_DATA":
            return
        src = msg.get_srcSystem()  # type: ignore[attr-defined]
        now = time.monotonic()
        with self._cond:
            if kind == "HEARTBEAT":
                if msg.autopilot == mav.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != mav.MAV_COMP_ID_AUTOPILOT1:  # type: ignore[attr-defined]
                    return
                if self.target_system is None:
                    self.target_system = src
                    log.info("UAV %s: autopilot is system %d", self.name, src)
            if src != self.target_system:
                return
            self._t_last_msg = now
            if kind == "HEARTBEAT":
                self._hb = msg
            elif kind == "LOCAL_POSITION_NED":
                self._pos_ned = np.array([msg.x, msg.y, msg.z])  # type: ignore[attr-defined]
                self._vel_ned = np.array([msg.vx, msg.vy, msg.vz])  # type: ignore[attr-defined]
                self._t_pos = now
            elif kind == "ATTITUDE":
                self._yaw_ned = float(msg.yaw)  # type: ignore[attr-defined]
            elif kind == "GLOBAL_POSITION_INT":
                self._global = (msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)  # type: ignore[attr-defined]
            elif kind in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION") and (kind == "GPS_GLOBAL_ORIGIN" or self._vehicle_origin is None):
                o = GeoOrigin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)  # type: ignore[attr-defined]
                if kind == "GPS_GLOBAL_ORIGIN" and o != self._vehicle_origin:
                    self._vehicle_origin = o
                    self._map = FrameMap(self.origin, o)
                    log.info("UAV %s: EKF origin %s, at %s in the scenario frame", self.name, o, self._map.vehicle_origin_enu_m)
            elif kind == "COMMAND_ACK":
                self._acks[msg.command] = msg.result  # type: ignore[attr-defined]
            elif kind == "STATUSTEXT":
                text = msg.text  # type: ignore[attr-defined]
                self._statustexts.append(text)
                log.info("UAV %s: %s", self.name, text)
            elif kind == "POSITION_TARGET_LOCAL_NED":
                self.last_position_target = msg
            elif kind == "PARAM_VALUE":
                pid = msg.param_id  # type: ignore[attr-defined]
                name = (pid.decode("ascii", "replace") if isinstance(pid, bytes) else str(pid)).rstrip("\x00")
                self._params[name] = float(msg.param_value)  # type: ignore[attr-defined]
            self._cond.notify_all()

    def _timer_loop(self) -> None:
        hb_period = 1.0 / self.settings.heartbeat_hz
        sp_period = 1.0 / self.settings.stream_hz
        next_hb = time.monotonic()
        while not self._closed:
            now = time.monotonic()
            if now >= next_hb:
                self._send(self._conn.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE))
                next_hb = now + hb_period
            if self.watchdog.check():
                log.error("UAV %s: onboard loop stalled > %.2f s: stop streaming, %s", self.name, self.settings.stall_timeout_s, self.profile.hold_mode)
                self._streaming = False
                threading.Thread(target=self._watchdog_hold, daemon=True).start()
            with self._lock:
                due = self._streaming and self._last_msg_out is not None and now - self._t_last_out >= sp_period
                msg = self._last_msg_out
                handover = self._handover
            if due and handover is not None:
                msg = self._handover_msg(*handover, now)
            if due and msg is not None:
                self._send(msg)
                with self._lock:
                    self._t_last_out = now
            time.sleep(min(sp_period, hb_period) / 4)

    def _watchdog_hold(self) -> None:
        try:
            self.set_mode(self.profile.hold_mode, timeout_s=5.0)
        except (CommandRefusedError, LinkError) as exc:
            log.error("UAV %s: watchdog could not command %s: %s", self.name, self.profile.hold_mode, exc)

    # ------------------------------------------------------------ waiting helpers
    def _wait(self, pred: object, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not pred():  # type: ignore[operator]
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._cond.wait(min(left, 0.2))
        return True

    def _require_target(self) -> int:
        if self.target_system is None:
            raise NoHeartbeatError(f"UAV {self.name}: no autopilot heartbeat yet on {self.address}; call wait_ready() first")
        return self.target_system

    def command(self, command: int, params: tuple[float, ...] = (), *, timeout_s: float | None = None) -> int:
        """Send a COMMAND_LONG (re-sent without an ACK) and return the MAV_RESULT; raise if none came."""
        target = self._require_target()
        p = list(params) + [0.0] * (7 - len(params))
        per_try = timeout_s if timeout_s is not None else self.settings.ack_timeout_s
        for attempt in range(self.settings.command_retries):
            with self._lock:
                self._acks.pop(command, None)
            self._send(self._conn.mav.command_long_encode(target, self.target_component, command, attempt, *p))
            if self._wait(lambda: command in self._acks, per_try):
                with self._lock:
                    return self._acks[command]
        raise CommandRefusedError(
            f"UAV {self.name}: no COMMAND_ACK for {mav.enums['MAV_CMD'][command].name} from system {target} on {self.address}",
            command,
            None,
        )

    def set_param(self, name: str, value: float, timeout_s: float | None = None) -> None:
        """Set an autopilot parameter (PARAM_SET, REAL32) and wait for its PARAM_VALUE echo.

        Raises
        ------
        CommandRefusedError: no echo after the retries, or the autopilot kept another value
            (an unknown or read-only parameter, a value out of its range).
        """
        target = self._require_target()
        if not (isinstance(value, (int, float)) and math.isfinite(value)) or len(name) > 16:
            raise InvalidSetpointError(f"UAV {self.name}: parameter {name!r} = {value!r} is not a finite REAL32 of a 1..16 character name")
        per_try = timeout_s if timeout_s is not None else self.settings.ack_timeout_s

        def echoed() -> bool:
            v = self._params.get(name)
            return v is not None and abs(v - value) <= 1e-4 * max(1.0, abs(value))

        for _ in range(self.settings.command_retries):
            with self._lock:
                self._params.pop(name, None)
            self._send(self._conn.mav.param_set_encode(target, self.target_component, name.encode("ascii"), float(value),
                                                       mav.MAV_PARAM_TYPE_REAL32))
            if self._wait(lambda: name in self._params, per_try):
                with self._lock:
                    taken = echoed()
                if taken:
                    log.info("UAV %s: %s = %g", self.name, name, value)
                    return
                break
        with self._lock:
            got = self._params.get(name)
        raise CommandRefusedError(
            f"UAV {self.name}: parameter {name} = {value:g} not taken by system {target} "
            f"({'no PARAM_VALUE' if got is None else f'it reports {got:g}'})", mav.MAV_CMD_DO_SET_PARAMETER, None)

    # ------------------------------------------------------------ public API
    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for HEARTBEAT, check the vehicle type, get the EKF origin and a position.

        Raises
        ------
        NoHeartbeatError: no autopilot HEARTBEAT within ``timeout_s``.
        WrongVehicleError: MAV_AUTOPILOT / MAV_TYPE do not fit the profile.
        TimeoutWaitingError: no EKF origin / position within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        if not self._wait(lambda: self._hb is not None, timeout_s):
            raise NoHeartbeatError(f"UAV {self.name}: no HEARTBEAT from an autopilot on {self.address} within {timeout_s:.0f} s")
        hb = self._hb
        if hb.autopilot != self.profile.autopilot or hb.type not in self.profile.vehicle_types:  # type: ignore[attr-defined]
            ap = mav.enums["MAV_AUTOPILOT"][hb.autopilot].name  # type: ignore[attr-defined]
            ty = mav.enums["MAV_TYPE"][hb.type].name  # type: ignore[attr-defined]
            raise WrongVehicleError(
                f"UAV {self.name}: system {self.target_system} on {self.address} is {ap} / {ty}, "
                f"which profile {self.profile.name!r} cannot fly"
            )
        # real ArduCopter SITL streams nothing it is not asked for on SERIAL0 (no SRx rates): ask for the
        # sub-mode echo (POSITION_TARGET_LOCAL_NED) too, or last_position_target stays None
        msg_ids = [mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE]
        if self.profile.airframe == "multicopter":
            msg_ids.append(mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED)
        for msg_id in msg_ids:
            self._send(self._conn.mav.command_long_encode(
                self.target_system, self.target_component, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / self.settings.telemetry_hz, 0, 0, 0, 0, 0))
        while time.monotonic() < deadline:
            if self._map is None:
                self._send(self._conn.mav.command_long_encode(
                    self.target_system, self.target_component, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))
            if self._wait(lambda: self._map is not None and self._t_pos > 0, 1.0):
                log.info("UAV %s ready: %s", self.name, self.state())
                return
        raise TimeoutWaitingError(
            f"UAV {self.name}: no EKF origin (GPS_GLOBAL_ORIGIN) and position from system {self.target_system} within {timeout_s:.0f} s"
        )

    def state(self) -> VehicleState:
        """The latest vehicle state in the scenario frame (requires :meth:`wait_ready`)."""
        with self._lock:
            m = self._map
            if m is None:
                raise NoHeartbeatError(f"UAV {self.name}: no EKF origin yet; call wait_ready() first")
            hb = self._hb
            return VehicleState(
                position_enu_m=m.position_to_scenario(self._pos_ned),
                velocity_enu_m_s=m.vector_to_scenario(self._vel_ned),
                yaw_rad=m.yaw_to_scenario(self._yaw_ned),
                armed=bool(hb is not None and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),  # type: ignore[attr-defined]
                mode=self.profile.mode_name(hb.custom_mode) if hb is not None else "unknown",  # type: ignore[attr-defined]
                t_last_msg_s=self._t_last_msg,
                t_position_s=self._t_pos,
            )

    @property
    def statustexts(self) -> list[str]:
        """The last STATUSTEXT messages (oldest first)."""
        with self._lock:
            return list(self._statustexts)

    def _mode_now(self) -> str:
        hb = self._hb
        return self.profile.mode_name(hb.custom_mode) if hb is not None else "unknown"  # type: ignore[attr-defined]

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        """Change flight mode (MAV_CMD_DO_SET_MODE) and wait for the HEARTBEAT to show it."""
        if mode not in self.profile.modes:
            raise ValueError(f"profile {self.profile.name} has no mode {mode!r}; modes: {sorted(self.profile.modes)}")
        result = self.command(mav.MAV_CMD_DO_SET_MODE, self.profile.set_mode_params(mode))
        if result != mav.MAV_RESULT_ACCEPTED:
            reason = self.statustexts[-1] if self.statustexts else "no STATUSTEXT"
            raise ModeRejectedError(
                f"UAV {self.name}: mode {mode} refused ({_result_name(result)}); last message: {reason}", mav.MAV_CMD_DO_SET_MODE, result)
        if not self._wait(lambda: self._mode_now() == mode, timeout_s):
            raise ModeRejectedError(
                f"UAV {self.name}: mode {mode} accepted but HEARTBEAT still shows {self._mode_now()} after {timeout_s:.0f} s",
                mav.MAV_CMD_DO_SET_MODE, result)

    def arm(self, timeout_s: float = 60.0) -> None:
        """Arm, retrying while pre-arm checks fail (real ArduPilot SITL: ~40 s after boot).

        Raises
        ------
        ArmRejectedError: still refused at ``timeout_s``; names the last pre-arm STATUSTEXT.
        """
        deadline = time.monotonic() + timeout_s
        last_result: int | None = None
        while True:
            if self.state().armed:
                return
            try:
                last_result = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
            except CommandRefusedError:
                last_result = None
            if last_result == mav.MAV_RESULT_ACCEPTED:
                if self._wait(lambda: self.state().armed, max(1.0, min(5.0, deadline - time.monotonic()))):
                    log.info("UAV %s armed", self.name)
                    return
            if time.monotonic() >= deadline:
                texts = self.statustexts
                pre = [t for t in texts if "prearm" in t.lower() or "preflight" in t.lower()]
                other = [t for t in texts if "arm" in t.lower() or "fail" in t.lower()]
                reason = (pre or other or texts or ["no STATUSTEXT"])[-1]
                raise ArmRejectedError(
                    f"UAV {self.name}: arming refused for {timeout_s:.0f} s ({_result_name(last_result)}); last pre-arm reason: {reason}",
                    mav.MAV_CMD_COMPONENT_ARM_DISARM, last_result, reason)
            time.sleep(min(1.0, max(0.0, deadline - time.monotonic())))

    def disarm(self) -> None:
        """Disarm (on the ground)."""
        result = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))
        if result != mav.MAV_RESULT_ACCEPTED:
            raise CommandRefusedError(f"UAV {self.name}: disarm refused ({_result_name(result)})", mav.MAV_CMD_COMPONENT_ARM_DISARM, result)

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """Take off to ``alt_m`` metres above home and wait until within 0.5 m (multicopter) / 2 m (plane).

        ArduCopter must be in GUIDED and armed (call :meth:`start_guided` then :meth:`arm`);
        PX4 takes off in AUTO_TAKEOFF and switches to Hold; ArduPlane uses mode TAKEOFF,
        which climbs to its ``TKOFF_ALT`` parameter: set to ``alt_m`` first.
        """
        if not (math.isfinite(alt_m) and 0.5 <= alt_m <= 1000.0):
            raise InvalidSetpointError(f"UAV {self.name}: takeoff altitude {alt_m} m outside 0.5..1000 m")
        with self._lock:
            home_z = float(self._map.vehicle_origin_enu_m[2]) if self._map is not None else 0.0
            home_amsl = self._vehicle_origin.alt_m if self._vehicle_origin is not None else self.origin.alt_m
        if self.profile.takeoff_mode is not None:
            if self.profile.takeoff_alt_param is not None:
                self.set_param(self.profile.takeoff_alt_param, float(alt_m))
            self.set_mode(self.profile.takeoff_mode)
        else:
            p7 = home_amsl + alt_m if self.profile.takeoff_param7_amsl else alt_m
            result = self.command(mav.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, float("nan"), float("nan"), float("nan"), p7))
            if result != mav.MAV_RESULT_ACCEPTED:
                raise CommandRefusedError(f"UAV {self.name}: takeoff refused ({_result_name(result)})", mav.MAV_CMD_NAV_TAKEOFF, result)
        tol = 0.5 if self.profile.airframe == "multicopter" else 2.0
        if not self._wait(lambda: float(self.state().position_enu_m[2]) - home_z >= alt_m - tol, timeout_s):
            raise TimeoutWaitingError(f"UAV {self.name}: did not reach {alt_m} m within {timeout_s:.0f} s (at {self.state().position_enu_m[2] - home_z:.1f} m)")

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Enter the profile's guided mode and start streaming (PX4 Offboard / ArduPilot GUIDED).

        Streams a stationary reference at the current state first (PX4 refuses
        Offboard without a setpoint stream).  ``hold_altitude_m`` (scenario up, m)
        is the altitude 2-D commands hold; default: the current altitude.
        """
        st = self.state()
        with self._lock:
            self._integrator.hold_altitude_m = hold_altitude_m if hold_altitude_m is not None else float(st.position_enu_m[2])
            # the first command starts the reference from the measured state, on the caller's clock
            self._integrator.invalidate()
        self._queue_hold_setpoint(st)
        self._streaming = True
        if self.profile.stream_before_mode:
            time.sleep(max(0.3, 3.0 / self.settings.stream_hz))
        if self._mode_now() != self.profile.guided_mode:
            try:
                self.set_mode(self.profile.guided_mode, timeout_s)
            except ModeRejectedError:
                self._streaming = False
                raise
        self.watchdog.disarm()

    def start_guided(self, timeout_s: float = 5.0) -> None:
        """ArduPilot: switch to GUIDED (before arming / takeoff); PX4: same as :meth:`start_offboard`."""
        if self.profile.is_px4:
            self.start_offboard(timeout_s=timeout_s)
        else:
            self.set_mode(self.profile.guided_mode, timeout_s)

    def _handover_msg(self, ref: Reference, t_mono_s: float, now_s: float) -> object:
        """The handover reference ``now_s`` (monotonic, s): continued at constant velocity for ``handover_s``, then held."""
        tau = now_s - t_mono_s
        if tau <= self.settings.handover_s:
            return self._position_target_msg(Reference(ref.position_enu_m + ref.velocity_enu_m_s * tau, ref.velocity_enu_m_s,
                                                       ref.accel_enu_m_s2, ref.t_s + tau))
        stop = ref.position_enu_m + ref.velocity_enu_m_s * self.settings.handover_s
        return self._position_target_msg(Reference(stop, np.zeros(3), np.zeros(3), ref.t_s + tau))

    def _queue_hold_setpoint(self, st: VehicleState) -> None:
        if self.profile.airframe == "multicopter":
            # Continue what the vehicle is doing (measured horizontal velocity, the hold altitude) rather than
            # stopping it: a zero-velocity target here brakes a moving copter at the mode switch.
            v = st.velocity_enu_m_s.copy()
            v[2] = 0.0
            p = st.position_enu_m + v * max(0.0, min(0.5, time.monotonic() - st.t_position_s))  # telemetry age
            if self._integrator.hold_altitude_m is not None:
                p[2] = self._integrator.hold_altitude_m
            ref = Reference(p, v, np.zeros(3), time.monotonic() - self._t0)
            with self._lock:
                self._handover = (ref, time.monotonic())
            msg = self._position_target_msg(ref)
        else:
            cmd = accel_to_attitude(np.zeros(2), st.velocity_enu_m_s, float(st.position_enu_m[2]),
                                    self._integrator.hold_altitude_m or float(st.position_enu_m[2]), self.settings.fixedwing)
            msg = self._attitude_msg(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_ned_rad, cmd.thrust)
        with self._lock:
            self._last_msg_out = msg
        self._send(msg)
        self._t_last_out = time.monotonic()

    def _position_target_msg(self, ref: Reference) -> object:
        m = self._map
        assert m is not None
        mask = self.profile.setpoint_mask
        if mask not in self.profile.accepted_masks:  # never send what the profile does not accept
            raise InvalidSetpointError(f"UAV {self.name}: type_mask {mask} is not accepted by {self.profile.name}")
        p = m.position_to_vehicle(ref.position_enu_m)
        v = m.vector_to_vehicle(ref.velocity_enu_m_s)
        a = m.vector_to_vehicle(ref.accel_enu_m_s2)
        vals = np.concatenate([p, v, a])
        if not np.all(np.isfinite(vals)):
            raise InvalidSetpointError(f"UAV {self.name}: non-finite setpoint {vals}; not sent")
        t_ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        return self._conn.mav.set_position_target_local_ned_encode(
            t_ms, self._require_target(), self.target_component, mav.MAV_FRAME_LOCAL_NED, mask, *vals.tolist(), 0.0, 0.0)

    def _attitude_msg(self, roll: float, pitch: float, yaw_ned: float, thrust: float) -> object:
        if not all(math.isfinite(x) for x in (roll, pitch, yaw_ned, thrust)):
            raise InvalidSetpointError(f"UAV {self.name}: non-finite attitude setpoint; not sent")
        yaw_v = yaw_ned - (self._map.yaw_offset_rad if self._map is not None else 0.0)
        t_ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        return self._conn.mav.set_attitude_target_encode(
            t_ms, self._require_target(), self.target_component, self.profile.attitude_mask,
            euler_to_quaternion(roll, pitch, yaw_v), 0.0, 0.0, 0.0, thrust)

    def send_acceleration(self, accel_enu_m_s2: npt.ArrayLike, t_s: float) -> Setpoint:
        """Send one MPC acceleration command (scenario ENU, 2-D or 3-D, m/s^2) at time ``t_s`` (s).

        Multicopter: integrated into consistent position + velocity + acceleration
        references (see :mod:`onboard.autopilot.reference`), clamped, sent as
        SET_POSITION_TARGET_LOCAL_NED with the profile's mask.  Fixed-wing: bank /
        pitch / thrust as SET_ATTITUDE_TARGET (see :mod:`onboard.autopilot.fixedwing`).
        The stream re-sends it at ``stream_hz`` until the next command or the watchdog.

        Raises
        ------
        InvalidSetpointError: NaN/inf, wrong shape, or not streaming (nothing is sent).
        """
        a = np.asarray(accel_enu_m_s2, dtype=float)
        if a.ndim != 1 or a.shape[0] not in (2, 3):
            raise InvalidSetpointError(f"UAV {self.name}: acceleration must have 2 or 3 components, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or not math.isfinite(t_s):
            raise InvalidSetpointError(f"UAV {self.name}: non-finite acceleration command {a.tolist()} at t={t_s}; not sent")
        if self._closed:
            raise InvalidSetpointError(f"UAV {self.name}: link closed")
        if not self._streaming:
            raise InvalidSetpointError(
                f"UAV {self.name}: not streaming ({'watchdog tripped' if self.watchdog.tripped else 'call start_offboard() first'}); command not sent")
        st = self.state()
        if self.profile.airframe == "multicopter":
            with self._lock:
                self._handover = None
                ref = self._integrator.step(a, t_s, st.position_enu_m, st.velocity_enu_m_s)
            msg = self._position_target_msg(ref)
            sp = Setpoint(ref, self.profile.setpoint_mask, 0.0)
        else:
            hold = self._integrator.hold_altitude_m
            acc = self._integrator.clamp_accel(np.append(a, 0.0) if a.shape[0] == 2 else a)
            cmd = accel_to_attitude(acc[:2] if a.shape[0] == 2 else acc, st.velocity_enu_m_s, float(st.position_enu_m[2]),
                                    hold if hold is not None else float(st.position_enu_m[2]), self.settings.fixedwing)
            msg = self._attitude_msg(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_ned_rad, cmd.thrust)
            sp = Setpoint(None, self.profile.attitude_mask, 0.0, cmd.roll_rad, cmd.pitch_rad, cmd.thrust)
        self._send(msg)
        now = time.monotonic()
        with self._lock:
            self._last_msg_out = msg
            self._t_last_out = now
        if not self.watchdog.armed:
            self.watchdog.arm()
        self.watchdog.feed()
        sp = Setpoint(sp.reference, sp.mask, now, sp.roll_rad, sp.pitch_rad, sp.thrust)
        self.last_setpoint = sp
        return sp

    @property
    def streaming(self) -> bool:
        """True while setpoints are being streamed."""
        return self._streaming

    def hold(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command the profile's safe mode (PX4 Hold, ArduPilot LOITER)."""
        self._streaming = False
        with self._lock:
            self._handover = None
        self.watchdog.disarm()
        self.set_mode(self.profile.hold_mode, timeout_s)


def connect(
    address: str,
    profile: str,
    *,
    sysid: int = 245,
    compid: int = 191,
    target_system: int | None = None,
    origin: GeoOrigin,
    name: str | None = None,
    settings: LinkSettings | None = None,
    connect_timeout_s: float = 5.0,
) -> AutopilotLink | MavsdkLink:
    """Open a link to one autopilot.

    Parameters
    ----------
    address: link address (``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``, ``/dev/ttyUSB0:57600``).
    profile: ``px4-copter``, ``ardupilot-copter``, ``ardupilot-plane``, ``px4-plane`` or
        ``mavsdk-px4`` / ``mavsdk-ardupilot`` (MAVSDK Offboard backend).
    sysid, compid: our MAVLink ids (default 245 / MAV_COMP_ID_ONBOARD_COMPUTER 191).
    target_system: the autopilot's system id; None: the first autopilot HEARTBEAT decides.
    origin: the scenario origin; all states and commands are in ENU about it.
    name: UAV name used in errors and logs (default: the address).
    settings: link settings.
    connect_timeout_s: TCP connect retry budget, s.

    Raises
    ------
    AddressError, LinkError: bad or unreachable address.
    ValueError: unknown profile.
    """
    addr = parse_address(address)
    if not (1 <= sysid <= 255 and 0 <= compid <= 255):
        raise ValueError(f"sysid must be 1..255 and compid 0..255, got {sysid}/{compid}")
    uav = name or str(addr)
    if profile.startswith("mavsdk-"):
        from onboard.autopilot.mavsdk_backend import MavsdkLink

        return MavsdkLink(addr, get_profile(profile.removeprefix("mavsdk-") + "-copter"), sysid=sysid, compid=compid,
                          target_system=target_system, origin=origin, name=uav, settings=settings or LinkSettings(),
                          connect_timeout_s=connect_timeout_s)
    return AutopilotLink(addr, get_profile(profile), sysid=sysid, compid=compid, target_system=target_system, origin=origin,
                         name=uav, settings=settings or LinkSettings(), connect_timeout_s=connect_timeout_s)



"""Telemetry plugin: the vehicle state assembled from MAVLink, in the scenario frame.

HEARTBEAT (armed, mode, vehicle type), LOCAL_POSITION_NED (position, velocity),
ATTITUDE (yaw), GLOBAL_POSITION_INT, GPS_GLOBAL_ORIGIN / HOME_POSITION (the
vehicle's EKF origin, which fixes the :class:`~onboard.autopilot.frames.FrameMap`),
STATUSTEXT (the last 20), POSITION_TARGET_LOCAL_NED (the autopilot's echo).
:meth:`MavlinkTelemetry.wait_ready` asks for the streams and the origin.
"""

from __future__ import annotations

import logging
from collections import deque

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.common import LinkContext
from onboard.autopilot.connection import MavlinkConnection, MavMessage
from onboard.autopilot.errors import NoHeartbeatError, TimeoutWaitingError, WrongVehicleError
from onboard.autopilot.frames import FrameMap, GeoOrigin
from onboard.ports import VehicleState

__all__ = ["MavlinkTelemetry"]

log = logging.getLogger(__name__)

_KINDS = ("HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "GPS_GLOBAL_ORIGIN", "HOME_POSITION",
          "STATUSTEXT", "POSITION_TARGET_LOCAL_NED")


class MavlinkTelemetry:
    """The state of one autopilot from its messages (fields under the connection lock)."""

    def __init__(self, ctx: LinkContext, conn: MavlinkConnection) -> None:
        self.ctx = ctx
        self.conn = conn
        self.heartbeat: MavMessage | None = None
        self.t_position_s = 0.0
        self._pos_ned: NDArray[np.float64] = np.zeros(3)
        self._vel_ned: NDArray[np.float64] = np.zeros(3)
        self._yaw_ned = 0.0
        #: the last GLOBAL_POSITION_INT: latitude, longitude (deg), altitude AMSL (m)
        self.global_position: tuple[float, float, float] | None = None
        #: the vehicle's EKF origin (GPS_GLOBAL_ORIGIN; HOME_POSITION until it comes)
        self.vehicle_origin: GeoOrigin | None = None
        #: scenario ENU <-> vehicle NED, once the EKF origin is known
        self.frame_map: FrameMap | None = None
        self._statustexts: deque[str] = deque(maxlen=20)
        self.last_position_target: MavMessage | None = None
        conn.subscribe(_KINDS, self._on_message)

    def _on_message(self, msg: MavMessage, now: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.heartbeat = msg
        elif kind == "LOCAL_POSITION_NED":
            self._pos_ned = np.array([msg.x, msg.y, msg.z])
            self._vel_ned = np.array([msg.vx, msg.vy, msg.vz])
            self.t_position_s = now
        elif kind == "ATTITUDE":
            self._yaw_ned = float(msg.yaw)
        elif kind == "GLOBAL_POSITION_INT":
            self.global_position = (msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0)
        elif kind in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION") and (kind == "GPS_GLOBAL_ORIGIN" or self.vehicle_origin is None):
            o = GeoOrigin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
            if kind == "GPS_GLOBAL_ORIGIN" and o != self.vehicle_origin:
                self.vehicle_origin = o
                self.frame_map = FrameMap(self.ctx.origin, o)
                log.info("UAV %s: EKF origin %s, at %s in the scenario frame", self.ctx.name, o,
                         self.frame_map.vehicle_origin_enu_m)
        elif kind == "STATUSTEXT":
            text = str(msg.text)
            self._statustexts.append(text)
            log.info("UAV %s: %s", self.ctx.name, text)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.last_position_target = msg

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for HEARTBEAT, check the vehicle type, get the EKF origin and a position (``timeout_s``: link clock, s).

        Raises
        ------
        NoHeartbeatError: no autopilot HEARTBEAT within ``timeout_s``.
        WrongVehicleError: MAV_AUTOPILOT / MAV_TYPE do not fit the profile.
        TimeoutWaitingError: no EKF origin / position within ``timeout_s``.
        """
        ctx, conn = self.ctx, self.conn
        deadline = ctx.clock.now_s() + timeout_s  # clock-seconds, as conn.wait's timeouts
        if not conn.wait(lambda: self.heartbeat is not None, timeout_s):
            raise NoHeartbeatError(f"UAV {ctx.name}: no HEARTBEAT from an autopilot on {ctx.address} within {timeout_s:.0f} s")
        hb = self.heartbeat
        assert hb is not None
        if hb.autopilot != ctx.profile.autopilot or hb.type not in ctx.profile.vehicle_types:
            ap = mav.enums["MAV_AUTOPILOT"][hb.autopilot].name
            ty = mav.enums["MAV_TYPE"][hb.type].name
            raise WrongVehicleError(
                f"UAV {ctx.name}: system {conn.target_system} on {ctx.address} is {ap} / {ty}, "
                f"which profile {ctx.profile.name!r} cannot fly"
            )
        target = conn.require_target()
        # real ArduCopter SITL streams nothing it is not asked for on SERIAL0 (no SRx rates): ask for the
        # sub-mode echo (POSITION_TARGET_LOCAL_NED) too, or last_position_target stays None
        msg_ids = [mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE]
        if ctx.profile.airframe == "multicopter":
            msg_ids.append(mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED)
        interval_us = 1e6 / ctx.settings.telemetry_hz
        for msg_id in msg_ids:
            conn.send(conn.command_long(target, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, [msg_id, interval_us, 0, 0, 0, 0, 0]))
        while ctx.clock.now_s() < deadline:
            if self.frame_map is None:
                conn.send(conn.command_long(target, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                            [mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0]))
            if conn.wait(lambda: self.frame_map is not None and self.t_position_s > 0, 1.0):
                log.info("UAV %s ready: %s", ctx.name, self.state())
                return
        raise TimeoutWaitingError(
            f"UAV {ctx.name}: no EKF origin (GPS_GLOBAL_ORIGIN) and position from system {target} within {timeout_s:.0f} s"
        )

    def state(self) -> VehicleState:
        """The latest vehicle state in the scenario frame (requires :meth:`wait_ready`)."""
        with self.conn.lock:
            m = self.frame_map
            if m is None:
                raise NoHeartbeatError(f"UAV {self.ctx.name}: no EKF origin yet; call wait_ready() first")
            hb = self.heartbeat
            return VehicleState(
                position_enu_m=m.position_to_scenario(self._pos_ned),
                velocity_enu_m_s=m.vector_to_scenario(self._vel_ned),
                yaw_rad=m.yaw_to_scenario(self._yaw_ned),
                armed=bool(hb is not None and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
                mode=self.mode_now(),
                t_last_msg_s=self.conn.t_last_msg_s,
                t_position_s=self.t_position_s,
            )

    def mode_now(self) -> str:
        """The profile's name of the HEARTBEAT's custom mode (``unknown`` before the first)."""
        hb = self.heartbeat
        return self.ctx.profile.mode_name(hb.custom_mode) if hb is not None else "unknown"

    @property
    def statustexts(self) -> list[str]:
        """The last STATUSTEXT messages (oldest first)."""
        with self.conn.lock:
            return list(self._statustexts)

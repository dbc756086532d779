"""MAVLink messages the built-in vehicle sends, built from its state (pure: no I/O, no clock).

Times (``t_s``) are vehicle time since the clock started; ``time_boot_ms`` and
the ``time_usec`` fields are taken from it.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.frames import GeoOrigin, enu_to_geodetic
from sitl_scenarios.builtin_vehicle.state import SUBMODE_MASKS, FlightState

__all__ = [
    "ENC", "ACCEPTED", "TEMPORARILY_REJECTED", "DENIED", "UNSUPPORTED", "FAILED",
    "heartbeat", "sys_status", "position_group", "gps_raw", "gps_origin", "home_position",
    "autopilot_version", "setpoint_echo",
]

#: MAV_RESULT values (typed: pymavlink's constants are untyped)
ACCEPTED: int = mav.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = mav.MAV_RESULT_TEMPORARILY_REJECTED
DENIED: int = mav.MAV_RESULT_DENIED
UNSUPPORTED: int = mav.MAV_RESULT_UNSUPPORTED
FAILED: int = mav.MAV_RESULT_FAILED

#: Encoder only (``*_encode`` builds message objects; the transport packs them with the vehicle's ids).
ENC = mav.MAVLink(None)

_SENSORS = 0b1111111111  # gyro .. GPS, optical flow, vision position, laser, external GT
_GPS_BIT = 32


def heartbeat(state: FlightState, mav_type: int, autopilot: int, custom_mode: int) -> mav.MAVLink_message:
    """HEARTBEAT: base mode flags from arming and mode, the personality's ids and custom mode."""
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if state.armed:
        base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if state.mode == "guided":
        base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    if state.mode != "manual":
        base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    status = mav.MAV_STATE_ACTIVE if state.armed else mav.MAV_STATE_STANDBY
    return ENC.heartbeat_encode(mav_type, autopilot, base, custom_mode, status)


def sys_status(ekf_ready: bool) -> mav.MAVLink_message:
    """SYS_STATUS; the GPS is unhealthy until the (simulated) EKF is ready."""
    health = _SENSORS if ekf_ready else _SENSORS & ~_GPS_BIT
    return ENC.sys_status_encode(_SENSORS, _SENSORS, health, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0)


def position_group(t_s: float, pos_ned: list[float], vel_ned: list[float], yaw_rad: float, roll_rad: float,
                   home: GeoOrigin) -> list[mav.MAVLink_message]:
    """LOCAL_POSITION_NED, GLOBAL_POSITION_INT and ATTITUDE at vehicle time ``t_s``."""
    t_ms = int(t_s * 1000) & 0xFFFFFFFF
    p, v = pos_ned, vel_ned
    lat, lon, alt = enu_to_geodetic([p[1], p[0], -p[2]], home)
    hdg = int(math.degrees(yaw_rad) % 360.0 * 100)
    return [
        ENC.local_position_ned_encode(t_ms, p[0], p[1], p[2], v[0], v[1], v[2]),
        ENC.global_position_int_encode(
            t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(alt * 1000), int(-p[2] * 1000),
            int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), hdg,
        ),
        ENC.attitude_encode(t_ms, roll_rad, 0.0, math.remainder(yaw_rad, 2 * math.pi), 0.0, 0.0, 0.0),
    ]


def setpoint_echo(t_s: float, state: FlightState) -> mav.MAVLink_message | None:
    """POSITION_TARGET_LOCAL_NED echoing the guided sub-mode chosen (None without a setpoint)."""
    sp = state.setpoint
    if sp is None:
        return None
    t_ms = int(t_s * 1000) & 0xFFFFFFFF
    pos = sp.pos or [0.0, 0.0, 0.0]
    vel = sp.vel or [0.0, 0.0, 0.0]
    acc = sp.acc or [0.0, 0.0, 0.0]
    return ENC.position_target_local_ned_encode(
        t_ms, mav.MAV_FRAME_LOCAL_NED, SUBMODE_MASKS[sp.submode], *pos, *vel, *acc, sp.yaw_rad or 0.0, 0.0
    )


def gps_raw(t_s: float, ekf_ready: bool, pos_ned: list[float], vel_ned: list[float], home: GeoOrigin) -> mav.MAVLink_message:
    """GPS_RAW_INT: a 3-D fix once the EKF is ready, else no fix."""
    fix = 3 if ekf_ready else 1
    p, v = pos_ned, vel_ned
    lat, lon, alt = enu_to_geodetic([p[1], p[0], -p[2]], home)
    return ENC.gps_raw_int_encode(
        int(t_s * 1e6), fix, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 80, 120, int(math.hypot(v[0], v[1]) * 100), 0, 10
    )


def gps_origin(t_s: float, home: GeoOrigin) -> mav.MAVLink_message:
    """GPS_GLOBAL_ORIGIN: the EKF origin, i.e. the vehicle's home."""
    return ENC.gps_global_origin_encode(int(home.lat_deg * 1e7), int(home.lon_deg * 1e7), int(home.alt_m * 1000), int(t_s * 1e6))


def home_position(t_s: float, home: GeoOrigin) -> mav.MAVLink_message:
    """HOME_POSITION at the local origin."""
    return ENC.home_position_encode(
        int(home.lat_deg * 1e7), int(home.lon_deg * 1e7), int(home.alt_m * 1000), 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t_s * 1e6),
    )


def autopilot_version(flight_sw_version: int, sysid: int) -> mav.MAVLink_message:
    """AUTOPILOT_VERSION with the capabilities the vehicle implements."""
    caps = (
        mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    )
    return ENC.autopilot_version_encode(caps, flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, sysid, [0] * 18)

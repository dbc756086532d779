"""Acceleration command -> fixed-wing attitude setpoint (pure).

For an aircraft with ground velocity ``v`` (scenario ENU) and a commanded
acceleration ``a``:

* lateral part ``a_lat = a . n`` with ``n`` the unit vector to the right of the
  velocity gives the coordinated-turn bank angle ``phi = atan(a_lat / g)``
  (right wing down positive), limited to ``max_bank_rad``;
* longitudinal part ``a_lon = a . v_hat`` becomes a thrust change above trim,
  ``thrust = trim + (1 - trim) * a_lon / thrust_accel_m_s2``, and an airspeed
  target ``V + a_lon * lead_s`` for autopilots that prefer MAV_CMD_GUIDED_CHANGE_SPEED;
* vertical part ``a_z`` (3-D) or the altitude-hold loop (2-D) gives a climb rate
  ``vz``, flown as pitch ``theta = asin(vz / V)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["FixedWingSettings", "AttitudeCommand", "accel_to_attitude", "euler_to_quaternion"]

G_M_S2 = 9.80665


@dataclass(frozen=True)
class FixedWingSettings:
    """Fixed-wing conversion settings.

    Attributes
    ----------
    max_bank_rad: bank limit, rad (ArduPlane ROLL_LIMIT_DEG, PX4 FW_R_LIM).
    max_pitch_rad: pitch limit, rad.
    thrust_trim: throttle that holds airspeed in level flight, 0..1.
    thrust_accel_m_s2: longitudinal acceleration at full throttle above trim, m/s^2.
    min_speed_m_s: never command an airspeed below this (above stall), m/s.
    max_speed_m_s: airspeed ceiling, m/s.
    alt_gain_1_s: 2-D altitude hold: climb rate per metre of altitude error, 1/s.
    max_climb_m_s: climb rate limit, m/s.
    lead_s: airspeed target lead time for CHANGE_SPEED, s.
    airspeed_slew_max_m_s2: largest slew sent with CHANGE_SPEED (the target's rate of change), m/s^2.
    """

    max_bank_rad: float = math.radians(45.0)
    max_pitch_rad: float = math.radians(20.0)
    thrust_trim: float = 0.5
    thrust_accel_m_s2: float = 6.0
    min_speed_m_s: float = 14.0
    max_speed_m_s: float = 30.0
    alt_gain_1_s: float = 0.5
    max_climb_m_s: float = 5.0
    lead_s: float = 1.0
    airspeed_slew_max_m_s2: float = 5.0


@dataclass(frozen=True)
class AttitudeCommand:
    """One fixed-wing setpoint (NED body angles).

    Attributes
    ----------
    roll_rad: bank, right wing down positive, rad.
    pitch_rad: nose up positive, rad.
    yaw_ned_rad: heading, clockwise from north, rad.
    thrust: throttle 0..1.
    airspeed_m_s: airspeed target for MAV_CMD_GUIDED_CHANGE_SPEED, m/s.
    """

    roll_rad: float
    pitch_rad: float
    yaw_ned_rad: float
    thrust: float
    airspeed_m_s: float


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[float]:
    """ZYX Euler angles (rad) -> quaternion [w, x, y, z] (MAVLink order)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def accel_to_attitude(
    accel_enu_m_s2: npt.ArrayLike,
    velocity_enu_m_s: npt.ArrayLike,
    altitude_m: float,
    hold_altitude_m: float,
    settings: FixedWingSettings = FixedWingSettings(),
) -> AttitudeCommand:
    """Turn an acceleration command into bank, pitch, thrust and an airspeed target.

    Parameters
    ----------
    accel_enu_m_s2: commanded acceleration, 2-D (east, north) or 3-D (east, north, up), m/s^2.
    velocity_enu_m_s: current ground velocity, scenario ENU, m/s (3 components).
    altitude_m: current altitude (scenario up), m; used by the 2-D altitude hold.
    hold_altitude_m: altitude held for 2-D commands, m.
    settings: limits and gains.
    """
    a = np.asarray(accel_enu_m_s2, dtype=float)
    v = np.asarray(velocity_enu_m_s, dtype=float)
    speed = math.hypot(v[0], v[1])
    if speed < 1e-3:
        ux, uy = 0.0, 1.0  # no heading information: assume north
    else:
        ux, uy = v[0] / speed, v[1] / speed
    # right of the velocity in ENU: rotate heading -90 deg
    rx, ry = uy, -ux
    a_lat = a[0] * rx + a[1] * ry
    a_lon = a[0] * ux + a[1] * uy
    roll = max(-settings.max_bank_rad, min(settings.max_bank_rad, math.atan(a_lat / G_M_S2)))
    v_eff = max(speed, settings.min_speed_m_s)
    if a.shape[0] >= 3:
        vz = v[2] + a[2] * settings.lead_s
    else:
        vz = settings.alt_gain_1_s * (hold_altitude_m - altitude_m)
    vz = max(-settings.max_climb_m_s, min(settings.max_climb_m_s, vz))
    pitch = max(-settings.max_pitch_rad, min(settings.max_pitch_rad, math.asin(max(-1.0, min(1.0, vz / v_eff)))))
    thrust = settings.thrust_trim + (1.0 - settings.thrust_trim) * a_lon / settings.thrust_accel_m_s2
    # never command below the minimum airspeed: add thrust when slow
    if speed < settings.min_speed_m_s:
        thrust = max(thrust, settings.thrust_trim + 0.2)
    thrust = max(0.0, min(1.0, thrust))
    airspeed = max(settings.min_speed_m_s, min(settings.max_speed_m_s, speed + a_lon * settings.lead_s))
    yaw_ned = math.atan2(ux, uy)
    return AttitudeCommand(roll, pitch, yaw_ned, thrust, airspeed)

"""Vehicle dynamics of the built-in MAVLink vehicle (pure, no I/O).

State is kept in the vehicle's own local NED frame (m, m/s), about its home.

* :class:`Multicopter`: point mass, acceleration follows the command through a
  first-order lag ``tau_s``; horizontal speed, vertical speed and acceleration limited.
* :class:`FixedWing`: coordinated-turn point mass: heading rate ``g tan(phi) / V``,
  bank angle following its command through a first-order lag and limited to
  ``max_bank_rad``; airspeed driven by thrust; below the stall speed it sinks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

__all__ = ["MulticopterLimits", "FixedWingLimits", "Multicopter", "FixedWing", "G_M_S2", "fixedwing_limits_for"]

G_M_S2 = 9.80665

Vec3 = list[float]


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _limit_norm2(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n > limit > 0.0:
        s = limit / n
        return x * s, y * s
    return x, y


@dataclass
class MulticopterLimits:
    """Limits and gains of the multicopter model.

    Attributes
    ----------
    max_speed_xy_m_s: horizontal speed limit, m/s (ArduCopter WPNAV_SPEED / PX4 MPC_XY_VEL_MAX).
    max_speed_up_m_s: climb rate limit, m/s.
    max_speed_down_m_s: descent rate limit, m/s.
    max_accel_m_s2: acceleration limit (each of horizontal norm and vertical), m/s^2.
    tau_s: first-order lag of the acceleration response, s.
    kp_1_s: position gain of the built-in position controller, 1/s.
    kv_1_s: velocity gain, 1/s.
    jerk_max_m_s3: horizontal rate limit of the controller's acceleration demand, m/s^3 (ArduCopter's GUIDED
        shaping, PSC_JERK_XY; inf: none).
    delay_s: setpoints take effect this long after they arrive, s (transport, the autopilot's loop and
        estimator; applied by the physics).
    extrapolate_setpoint: between setpoints the target advances with its own velocity and acceleration
        (ArduCopter's ``AC_PosControl`` integrates its target every loop); False: held (PX4).
    """

    max_speed_xy_m_s: float = 12.0
    max_speed_up_m_s: float = 3.0
    max_speed_down_m_s: float = 2.0
    max_accel_m_s2: float = 5.0
    tau_s: float = 0.15
    kp_1_s: float = 1.2
    kv_1_s: float = 2.2
    jerk_max_m_s3: float = math.inf
    delay_s: float = 0.0
    extrapolate_setpoint: bool = False


@dataclass
class FixedWingLimits:
    """Limits of the fixed-wing model.

    Attributes
    ----------
    stall_speed_m_s: below this airspeed the wing stalls and the aircraft sinks, m/s.
    min_speed_m_s: lowest airspeed the autopilot commands (ARSPD_FBW_MIN), m/s.
    cruise_speed_m_s: trim airspeed, m/s.
    max_speed_m_s: highest airspeed, m/s.
    max_bank_rad: bank limit (ArduPlane ROLL_LIMIT_DEG, PX4 FW_R_LIM), rad.
    bank_tau_s: roll response time constant, s.
    max_climb_m_s: climb/sink rate limit, m/s.
    thrust_trim: thrust (0..1) that holds the airspeed in level flight.
    thrust_accel_m_s2: longitudinal acceleration per unit of thrust above trim, m/s^2.
    loiter_radius_m: radius of the hold/loiter circle, m.
    """

    stall_speed_m_s: float = 11.0
    min_speed_m_s: float = 14.0
    cruise_speed_m_s: float = 20.0
    max_speed_m_s: float = 30.0
    max_bank_rad: float = math.radians(45.0)
    bank_tau_s: float = 0.3
    max_climb_m_s: float = 5.0
    thrust_trim: float = 0.5
    thrust_accel_m_s2: float = 6.0
    loiter_radius_m: float = 60.0


def fixedwing_limits_for(cruise_speed_m_s: float, stall_speed_m_s: float, base: FixedWingLimits | None = None) -> FixedWingLimits:
    """``base`` (default limits) with this cruise and stall speed; the lowest commanded airspeed
    stays at least 20 % above the stall (``uavf vehicle --cruise-speed --stall-speed``)."""
    b = base if base is not None else FixedWingLimits()
    return replace(b, cruise_speed_m_s=cruise_speed_m_s, stall_speed_m_s=stall_speed_m_s,
                   min_speed_m_s=max(b.min_speed_m_s, 1.2 * stall_speed_m_s))


@dataclass
class Multicopter:
    """Point-mass multicopter; :meth:`step` integrates one physics step."""

    limits: MulticopterLimits = field(default_factory=MulticopterLimits)
    pos_ned_m: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    acc_ned_m_s2: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_rad: float = 0.0
    #: the horizontal demand after the jerk limit, m/s^2
    demand_xy_m_s2: tuple[float, float] = (0.0, 0.0)

    @property
    def on_ground(self) -> bool:
        """True when at or below home altitude and not climbing."""
        return self.pos_ned_m[2] >= -0.05 and self.vel_ned_m_s[2] >= -1e-3

    def accel_for(
        self, pos_ned_m: Vec3 | None, vel_ned_m_s: Vec3 | None, acc_ned_m_s2: Vec3 | None, age_s: float = 0.0
    ) -> Vec3:
        """Acceleration command (m/s^2, NED) of the built-in controller for a setpoint.

        Any of position, velocity and acceleration may be absent; a missing velocity
        with a position means "stop there" (velocity reference 0).  ``age_s``: how long the setpoint has
        been in effect; with ``limits.extrapolate_setpoint`` its position and velocity are advanced by it.
        """
        lim = self.limits
        out = [0.0, 0.0, 0.0]
        ext = age_s if lim.extrapolate_setpoint and age_s > 0.0 else 0.0
        for i in range(3):
            a = acc_ned_m_s2[i] if acc_ned_m_s2 is not None else 0.0
            if vel_ned_m_s is not None or pos_ned_m is not None:
                v_ref = (vel_ned_m_s[i] + a * ext) if vel_ned_m_s is not None else 0.0
                if pos_ned_m is not None:
                    p_ref = pos_ned_m[i]
                    if vel_ned_m_s is not None and ext > 0.0:
                        p_ref += vel_ned_m_s[i] * ext + 0.5 * a * ext * ext
                    v_ref += lim.kp_1_s * (p_ref - self.pos_ned_m[i])
                a += lim.kv_1_s * (v_ref - self.vel_ned_m_s[i])
            out[i] = a
        return out

    def step(self, accel_cmd_ned_m_s2: Vec3, dt_s: float, armed: bool) -> None:
        """Advance ``dt_s`` seconds with the commanded acceleration (NED, m/s^2)."""
        lim = self.limits
        if not armed:
            self.acc_ned_m_s2 = [0.0, 0.0, 0.0]
            self.demand_xy_m_s2 = (0.0, 0.0)
            self.vel_ned_m_s = [0.0, 0.0, 0.0] if self.on_ground else [0.0, 0.0, lim.max_speed_down_m_s]
            self.pos_ned_m[2] = min(self.pos_ned_m[2] + self.vel_ned_m_s[2] * dt_s, 0.0)
            return
        ax, ay = _limit_norm2(accel_cmd_ned_m_s2[0], accel_cmd_ned_m_s2[1], lim.max_accel_m_s2)
        if math.isfinite(lim.jerk_max_m_s3):
            px, py = self.demand_xy_m_s2
            dx, dy = _limit_norm2(ax - px, ay - py, lim.jerk_max_m_s3 * dt_s)
            ax, ay = px + dx, py + dy
        self.demand_xy_m_s2 = (ax, ay)
        az = _clamp(accel_cmd_ned_m_s2[2], -lim.max_accel_m_s2, lim.max_accel_m_s2)
        k = min(dt_s / lim.tau_s, 1.0) if lim.tau_s > 0 else 1.0
        acc = self.acc_ned_m_s2
        acc[0] += k * (ax - acc[0])
        acc[1] += k * (ay - acc[1])
        acc[2] += k * (az - acc[2])
        v = self.vel_ned_m_s
        vx, vy = _limit_norm2(v[0] + acc[0] * dt_s, v[1] + acc[1] * dt_s, lim.max_speed_xy_m_s)
        vz = _clamp(v[2] + acc[2] * dt_s, -lim.max_speed_up_m_s, lim.max_speed_down_m_s)
        p = self.pos_ned_m
        p[0] += vx * dt_s
        p[1] += vy * dt_s
        p[2] += vz * dt_s
        if p[2] > 0.0:  # ground
            p[2] = 0.0
            vz = min(vz, 0.0)
        self.vel_ned_m_s = [vx, vy, vz]
        if math.hypot(vx, vy) > 0.5:
            self.yaw_rad = math.atan2(vy, vx)


@dataclass
class FixedWing:
    """Coordinated-turn fixed-wing point mass; commands are bank, climb rate and thrust."""

    limits: FixedWingLimits = field(default_factory=FixedWingLimits)
    pos_ned_m: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    airspeed_m_s: float = 0.0
    heading_rad: float = 0.0
    bank_rad: float = 0.0
    climb_m_s: float = 0.0
    long_accel_m_s2: float = 0.0

    @property
    def vel_ned_m_s(self) -> Vec3:
        """Velocity, NED, m/s (no wind: ground velocity = air velocity)."""
        return [
            self.airspeed_m_s * math.cos(self.heading_rad),
            self.airspeed_m_s * math.sin(self.heading_rad),
            -self.climb_m_s,
        ]

    @property
    def yaw_rad(self) -> float:
        """Heading, NED yaw, rad."""
        return self.heading_rad

    @property
    def on_ground(self) -> bool:
        """True when at or below home altitude."""
        return self.pos_ned_m[2] >= -0.05 and self.airspeed_m_s < self.limits.stall_speed_m_s

    @property
    def stalled(self) -> bool:
        """True when airborne below the stall speed."""
        return self.pos_ned_m[2] < -0.05 and self.airspeed_m_s < self.limits.stall_speed_m_s

    def step(self, bank_cmd_rad: float, climb_cmd_m_s: float, thrust: float, dt_s: float, armed: bool,
             yaw_rate_extra_rad_s: float = 0.0) -> None:
        """Advance ``dt_s`` seconds.

        Parameters
        ----------
        bank_cmd_rad: commanded bank angle (right wing down positive), rad; limited to ``max_bank_rad``.
        climb_cmd_m_s: commanded climb rate (up positive), m/s; limited to ``max_climb_m_s``.
        thrust: throttle 0..1; ``thrust_trim`` holds the airspeed.
        yaw_rate_extra_rad_s: heading rate added to the coordinated turn's (a forced rudder), rad/s.
        """
        lim = self.limits
        if not armed:
            thrust = 0.0
        phi_cmd = _clamp(bank_cmd_rad, -lim.max_bank_rad, lim.max_bank_rad)
        k = min(dt_s / lim.bank_tau_s, 1.0)
        self.bank_rad += k * (phi_cmd - self.bank_rad)
        a_long = (_clamp(thrust, 0.0, 1.0) - lim.thrust_trim) * lim.thrust_accel_m_s2 / max(1.0 - lim.thrust_trim, 1e-6)
        if not armed or thrust <= 0.0:
            a_long = -3.0  # drag with the engine off
        self.long_accel_m_s2 = a_long
        self.airspeed_m_s = _clamp(self.airspeed_m_s + a_long * dt_s, 0.0, lim.max_speed_m_s)
        if self.airspeed_m_s >= lim.stall_speed_m_s:
            self.climb_m_s = _clamp(climb_cmd_m_s, -lim.max_climb_m_s, lim.max_climb_m_s)
            self.heading_rad = math.remainder(
                self.heading_rad + (G_M_S2 * math.tan(self.bank_rad) / self.airspeed_m_s + yaw_rate_extra_rad_s) * dt_s,
                2.0 * math.pi
            )
        else:
            self.climb_m_s = -lim.max_climb_m_s if self.pos_ned_m[2] < -0.05 else 0.0
        v = self.vel_ned_m_s
        self.pos_ned_m[0] += v[0] * dt_s
        self.pos_ned_m[1] += v[1] * dt_s
        self.pos_ned_m[2] = min(self.pos_ned_m[2] + v[2] * dt_s, 0.0)
        if self.pos_ned_m[2] >= 0.0 and self.climb_m_s < 0.0:
            self.climb_m_s = 0.0

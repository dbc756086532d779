"""Fast-time airframe: the built-in vehicle's fixed-wing dynamics behind the adapter's attitude conversion.

``uavf sim --vehicle-model fixedwing`` flies the controllers against what
``uavf run`` flies in real time — the MPC's acceleration command turned into
bank / pitch / thrust by :func:`onboard.autopilot.fixedwing.accel_to_attitude`
(the PX4 / ArduPlane fixed-wing profiles), held for one control period while
:class:`sitl_scenarios.builtin_vehicle.dynamics.FixedWing` integrates at the built-in
vehicle's 50 Hz (bank-angle lag, airspeed limits, coordinated turns) — but on
a simulated clock, deterministic, with no processes, links or telemetry delay.
It separates what the airframe does to the tracking from what real time does.

Frames: the scenario's ENU (x east, y north) outside, the dynamics' NED inside.
2-D scenarios only (the altitude is held at :data:`ALTITUDE_M`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from onboard.autopilot.fixedwing import FixedWingSettings, accel_to_attitude
from sitl_scenarios.builtin_vehicle.dynamics import FixedWing, FixedWingLimits, fixedwing_limits_for

__all__ = ["FixedWingModel", "ALTITUDE_M", "PHYSICS_HZ", "stall_speed_m_s", "max_airspeed_m_s", "airframe_limits"]

FloatArray = NDArray[np.float64]

#: Altitude the 2-D scenarios are flown at, m (the runner's fixed-wing default).
ALTITUDE_M = 100.0
#: Physics rate of the built-in vehicle, Hz.
PHYSICS_HZ = 50.0


def stall_speed_m_s(speed_min_m_s: float) -> float:
    """Stall speed the built-in fixed-wing gets for a scenario's ``speed_min_m_s`` (runner and fast time), m/s."""
    return min(11.0, 0.7 * speed_min_m_s)


def max_airspeed_m_s(speed_max_m_s: float | None) -> float:
    """Highest airspeed the built-in fixed-wing gets for a scenario's ``speed_max_m_s`` (runner and fast time), m/s:
    the mission's limit (whole m/s, as the bring-up checks ``AIRSPEED_MAX`` / ``FW_AIRSPD_MAX``), at least 30."""
    return 30.0 if speed_max_m_s is None else max(30.0, float(math.ceil(speed_max_m_s)))


def airframe_limits(cruise_speed_m_s: float, speed_min_m_s: float, speed_max_m_s: float | None = None) -> FixedWingLimits:
    """The built-in fixed-wing's limits as ``uavf run`` starts it (``uavf vehicle --cruise-speed --stall-speed
    --max-airspeed``)."""
    return replace(fixedwing_limits_for(cruise_speed_m_s, stall_speed_m_s(speed_min_m_s)),
                   max_speed_m_s=max_airspeed_m_s(speed_max_m_s))


class FixedWingModel:
    """One fixed-wing UAV with the interface of :class:`onboard.model.vehicle.DoubleIntegrator` (2-D, ENU).

    Parameters
    ----------
    position_m, velocity_m_s:
        Initial ENU position and velocity (2 components each).
    limits:
        Airframe limits (as the runner gives the built-in vehicle: cruise = the formation speed).
    settings:
        The adapter's conversion settings.
    """

    def __init__(
        self, position_m: FloatArray, velocity_m_s: FloatArray, limits: FixedWingLimits, settings: FixedWingSettings,
    ) -> None:
        p = np.asarray(position_m, dtype=float)
        v = np.asarray(velocity_m_s, dtype=float)
        if p.shape != (2,) or v.shape != (2,):
            raise ValueError("the fixed-wing model flies 2-D scenarios only")
        self.settings = settings
        self.plane = FixedWing(limits=limits)
        self.plane.pos_ned_m = [float(p[1]), float(p[0]), -ALTITUDE_M]
        self.plane.airspeed_m_s = float(math.hypot(v[0], v[1]))
        self.plane.heading_rad = math.atan2(float(v[0]), float(v[1]))

    @property
    def position_m(self) -> FloatArray:
        """ENU position (east, north), m."""
        n, e, _ = self.plane.pos_ned_m
        return np.array([e, n])

    @property
    def velocity_m_s(self) -> FloatArray:
        """ENU ground velocity, m/s."""
        vn, ve, _ = self.plane.vel_ned_m_s
        return np.array([ve, vn])

    @property
    def altitude_m(self) -> float:
        """Height above the origin, m."""
        return -self.plane.pos_ned_m[2]

    def step(self, accel_m_s2: FloatArray, dt_s: float) -> None:
        """Convert the command once (as the adapter does per cycle), then fly ``dt_s``."""
        v = self.velocity_m_s
        cmd = accel_to_attitude(np.asarray(accel_m_s2, dtype=float), np.array([v[0], v[1], 0.0]),
                                self.altitude_m, ALTITUDE_M, self.settings)
        n = max(1, int(round(dt_s * PHYSICS_HZ)))
        for _ in range(n):
            climb = self.plane.airspeed_m_s * math.sin(cmd.pitch_rad)  # the built-in vehicle's pitch -> climb
            self.plane.step(cmd.roll_rad, climb, cmd.thrust, dt_s / n, True)

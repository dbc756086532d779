"""Settings of one built-in vehicle instance (validated dataclass)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from onboard.autopilot.frames import GeoOrigin
from onboard.errors import ConfigError
from sitl_scenarios.builtin_vehicle.dynamics import FixedWingLimits, MulticopterLimits

__all__ = ["VehicleConfig", "DEFAULT_ORIGIN", "PERSONALITIES", "AIRFRAMES"]

#: Autopilot personalities (:mod:`sitl_scenarios.builtin_vehicle.personality`) and airframes.
PERSONALITIES = ("px4", "ardupilot")
AIRFRAMES = ("multicopter", "fixedwing")

#: Default scenario origin (PX4 SITL's default home, Zurich), lat/lon deg, alt m AMSL.
DEFAULT_ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


@dataclass
class VehicleConfig:
    """One built-in vehicle.

    Attributes
    ----------
    instance: instance index i (ports 14540 + i / 5760 + 10 i, default sysid i + 1).
    personality: ``px4`` or ``ardupilot``.
    airframe: ``multicopter`` or ``fixedwing``.
    sysid: MAVLink system id (ArduPilot MAV_SYSID, PX4 MAV_SYS_ID); 0 means instance + 1.
    port: PX4: UDP port the vehicle sends to (MAVSDK/adapter listen there), default 14540 + i;
        ArduPilot: TCP server port, default 5760 + 10 i; 0 means default.
    local_port: PX4 only: UDP port the vehicle binds, default port + 40 (PX4: 14580 + i); 0 means default.
    host: host the vehicle binds / sends to.
    origin: scenario origin; the vehicle's home (EKF origin) is at ``start_enu_m`` projected to the ground.
    start_enu_m: start position in scenario ENU, m; z > 0 starts airborne (armed, holding).
    start_vel_enu_m_s: start velocity in scenario ENU, m/s (fixed-wing: sets heading and airspeed).
    prearm_delay_s: time after the clock starts during which arming fails
        (real ArduPilot SITL: ~40 s until the EKF uses GPS), s.
    guided_timeout_s: ArduCopter GUID_TIMEOUT: velocity/acceleration targets older than this are zeroed, s.
    offboard_loss_timeout_s: PX4 COM_OF_LOSS_T: offboard setpoints older than this trigger Hold, s.
    physics_hz: physics rate, Hz.
    telemetry_hz: LOCAL_POSITION_NED / GLOBAL_POSITION_INT / ATTITUDE rate, Hz.
    takeoff_alt_m: PX4 MIS_TAKEOFF_ALT, default takeoff height above home, m.
    multicopter: multicopter limits.
    fixedwing: fixed-wing limits.
    """

    instance: int = 0
    personality: str = "px4"
    airframe: str = "multicopter"
    sysid: int = 0
    port: int = 0
    local_port: int = 0
    host: str = "127.0.0.1"
    origin: GeoOrigin = DEFAULT_ORIGIN
    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_vel_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    prearm_delay_s: float = 2.0
    guided_timeout_s: float = 3.0
    offboard_loss_timeout_s: float = 1.0
    physics_hz: float = 50.0
    telemetry_hz: float = 10.0
    takeoff_alt_m: float = 2.5
    multicopter: MulticopterLimits = field(default_factory=MulticopterLimits)
    fixedwing: FixedWingLimits = field(default_factory=FixedWingLimits)

    def __post_init__(self) -> None:
        src = f"vehicle instance {self.instance}"
        if self.personality not in PERSONALITIES:
            raise ConfigError(src, "personality", f"expected one of {PERSONALITIES}, got {self.personality!r}")
        if self.airframe not in AIRFRAMES:
            raise ConfigError(src, "airframe", f"expected one of {AIRFRAMES}, got {self.airframe!r}")
        if not 0 <= self.instance <= 250:
            raise ConfigError(src, "instance", f"expected 0..250, got {self.instance}")
        if self.sysid == 0:
            self.sysid = self.instance + 1
        if not 1 <= self.sysid <= 255:
            raise ConfigError(src, "sysid", f"expected 1..255, got {self.sysid}")
        if self.port == 0:
            self.port = 14540 + self.instance if self.personality == "px4" else 5760 + 10 * self.instance
        if self.local_port == 0:
            self.local_port = self.port + 40
        for name in ("port", "local_port"):
            if not 1 <= getattr(self, name) <= 65535:
                raise ConfigError(src, name, f"expected 1..65535, got {getattr(self, name)}")
        for name in ("start_enu_m", "start_vel_enu_m_s"):
            vals = tuple(float(v) for v in getattr(self, name))
            if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
                raise ConfigError(src, name, f"expected 3 finite numbers, got {getattr(self, name)!r}")
            setattr(self, name, vals)
        for name in ("physics_hz", "telemetry_hz"):
            if not 0.1 <= getattr(self, name) <= 1000.0:
                raise ConfigError(src, name, f"expected 0.1..1000 Hz, got {getattr(self, name)}")
        for name in ("prearm_delay_s", "guided_timeout_s", "offboard_loss_timeout_s", "takeoff_alt_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(src, name, f"expected a finite value >= 0, got {v}")

"""State shared by the layers of the built-in vehicle: its clock, flight state and setpoints (no I/O).

The personality (:mod:`~sitl_scenarios.builtin_vehicle.personality`) writes the
:class:`FlightState` from MAVLink; the physics
(:mod:`~sitl_scenarios.builtin_vehicle.physics`) reads it every step.  Both read
time only from one :class:`VehicleClock`, itself reading an
:class:`onboard.ports.Clock` (real time, ``ScaledClock`` for ``--speedup``,
``ManualClock`` in tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from onboard.ports import Clock

__all__ = [
    "VehicleClock", "FlightState", "Setpoint", "AttitudeTarget", "RtlPlan", "LandPlan", "SUBMODE_MASKS",
    "POS_BITS", "VEL_BITS", "ACC_BITS", "YAW_IGNORE", "finite", "quat_to_euler",
]

POS_BITS = 0b111
VEL_BITS = 0b111000
ACC_BITS = 0b111000000
YAW_IGNORE = 1024

#: Type mask echoed in POSITION_TARGET_LOCAL_NED for each guided sub-mode.
SUBMODE_MASKS = {
    "pos": 3576,
    "vel": 3527,
    "acc": 3135,
    "posvel": 3520,
    "velacc": 3079,
    "posvelacc": 3072,
}


class VehicleClock:
    """Vehicle time: seconds since the vehicle's clock started, read from ``source``.

    Before :meth:`start` the time is 0 (ArduPilot SITL's clock waits for a client).
    All the vehicle's rates and timeouts are in this time; with a
    :class:`onboard.ports.ScaledClock` it runs ``speedup`` times faster than real time.
    """

    def __init__(self, source: Clock) -> None:
        self.source = source
        self.t0_s: float | None = None

    @property
    def started(self) -> bool:
        """True once :meth:`start` was called."""
        return self.t0_s is not None

    def start(self) -> None:
        """Start the clock now (idempotent)."""
        if self.t0_s is None:
            self.t0_s = self.source.now_s()

    def now_s(self) -> float:
        """Vehicle time, s (0 before the start)."""
        return 0.0 if self.t0_s is None else self.source.now_s() - self.t0_s

    def real_interval_s(self, interval_s: float) -> float:
        """How long ``interval_s`` of vehicle time lasts in real time (the source's ``real_interval_s``)."""
        conv = getattr(self.source, "real_interval_s", None)
        return float(conv(interval_s)) if callable(conv) else interval_s


@dataclass
class Setpoint:
    """A guided/offboard position-velocity-acceleration target (local NED of the vehicle)."""

    pos: list[float] | None = None
    vel: list[float] | None = None
    acc: list[float] | None = None
    yaw_rad: float | None = None
    submode: str = "pos"
    t_rx_s: float = 0.0


@dataclass
class AttitudeTarget:
    """A SET_ATTITUDE_TARGET as followed by the model."""

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    thrust: float = 0.5
    t_rx_s: float = 0.0
    #: ArduPlane: rudder -1..1 forced by the target's yaw field (None: coordinated yaw)
    rudder: float | None = None
    #: the thrust field is used (ArduPlane: forced throttle); False: the speed controller holds the airspeed target
    thrust_forced: bool = True


@dataclass
class RtlPlan:
    """How one RTL flies, fixed by the personality's parameters when the mode is entered (m above home, s).

    Multicopter: ``climb`` to ``return_alt_m`` above where RTL began, ``return`` home at it, ``descend``
    to ``final_alt_m``, ``loiter`` there ``loiter_s`` (< 0: for ever), then LAND.  Fixed wing: fly home at
    ``return_alt_m`` and circle home at ``final_alt_m``.
    """

    return_alt_m: float
    final_alt_m: float
    loiter_s: float = 0.0
    phase: str = "climb"
    t_phase_s: float = 0.0


@dataclass
class LandPlan:
    """How LAND descends: ``speed_high_m_s`` above ``alt_low_m`` (m above home), then ``speed_m_s``."""

    speed_m_s: float = 0.5
    speed_high_m_s: float = 1.5
    alt_low_m: float = 10.0


@dataclass
class FlightState:
    """Mode, arming and targets of one vehicle (internal mode names, see the personality module).

    ``paused``: a mid-flight start with a velocity waits at its start state (position fixed,
    telemetry reporting the start velocity; like ArduPilot SITL whose clock waits for a client)
    until the first mode change or a setpoint it follows; then its physics runs.  So a mission
    starts from the scenario's initial state however long the set-up took.
    """

    armed: bool
    mode: str
    hold_point: list[float]
    paused: bool = False
    setpoint: Setpoint | None = None
    att: AttitudeTarget | None = None
    takeoff_alt_m: float | None = None
    fw_alt_target_m: float = 0.0
    fw_speed_target_m_s: float = 20.0
    #: GUIDED_CHANGE_SPEED's slew: the airspeed demand moves toward the target at this rate, m/s^2 (inf: at once)
    fw_speed_slew_m_s2: float = math.inf
    #: the slewed airspeed demand, m/s (None: the target)
    fw_speed_demand_m_s: float | None = None
    fw_heading_target_rad: float | None = None
    fw_loiter_center: list[float] = field(default_factory=lambda: [0.0, 0.0])
    #: set when RTL / LAND is entered (the personality's parameters at that moment)
    rtl: RtlPlan | None = None
    land: LandPlan = field(default_factory=LandPlan)


def finite(*vals: float) -> bool:
    """True when every value is finite."""
    return all(math.isfinite(v) for v in vals)


def quat_to_euler(q: list[float]) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a ``[w, x, y, z]`` quaternion."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw

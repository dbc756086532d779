"""Types shared by the MAVLink adapter and the MAVSDK backend (no pymavlink, no mavsdk).

:class:`LinkSettings` configures a link, :class:`Setpoint` is what one acceleration
command put on the wire, and :class:`LinkContext` is the per-UAV data every plugin
of :class:`~onboard.autopilot.adapter.AutopilotLink` reads.  The state type is
:class:`onboard.ports.VehicleState` (one type for every backend).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from onboard.autopilot.address import Address
from onboard.autopilot.fixedwing import FixedWingSettings
from onboard.autopilot.frames import GeoOrigin
from onboard.autopilot.profiles import Profile
from onboard.autopilot.reference import Reference, ReferenceLimits
from onboard.ports import Clock, MonotonicClock, VehicleState

__all__ = ["LinkSettings", "Setpoint", "LinkContext", "VehicleState"]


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
class Setpoint:
    """What ``send_acceleration`` put on the wire (for logs and tests).

    ``reference`` is in scenario ENU; ``mask`` is the type_mask (position targets) or
    the SET_ATTITUDE_TARGET mask (fixed-wing); ``t_wire_s`` the send time on the link's clock, s.
    """

    reference: Reference | None
    mask: int
    t_wire_s: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    thrust: float = 0.0
    airspeed_m_s: float = 0.0


@dataclass
class LinkContext:
    """One UAV's link as every plugin sees it (shared by reference: a new ``profile`` reaches them all).

    Attributes
    ----------
    address: the link address.
    profile: the autopilot profile (which messages, masks and modes).
    name: UAV name used in errors and logs.
    settings: link settings.
    origin: the scenario origin; states and commands are ENU about it.
    clock: the link's time line: every time stamp, deadline, period and timeout of the plugins is in its
        seconds, and their sleeps last ``d / speedup`` real seconds (:mod:`onboard.autopilot.clock`).
    """

    address: Address
    profile: Profile
    name: str
    settings: LinkSettings
    origin: GeoOrigin
    clock: Clock = field(default_factory=MonotonicClock)

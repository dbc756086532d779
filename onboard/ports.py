"""Ports: how the autonomy and ground cores reach the world (``typing.Protocol``).

The cores (:mod:`onboard.core`, :mod:`groundstation.core`) do no I/O and read
no clock: time is passed in.  The drivers around them (``uavf onboard``,
``uavf gcs``, the fast-time simulator) plug a backend into each port:

* :class:`Clock`: seconds on a monotonic time line.  :class:`MonotonicClock`
  (real time), :class:`ScaledClock` (real time ``speedup`` times faster, as
  ArduPilot SITL's ``--speedup``), :class:`ManualClock` (fast time, tests).
* :class:`Vehicle`: the autopilot seen by one onboard process: its state in
  the mission's ENU frame, start (enter the guided/offboard mode), a stream of
  acceleration commands, hold, return to launch, land, close.  Implemented by the MAVLink adapter
  (:class:`onboard.autopilot.adapter.AutopilotLink`), the MAVSDK backend
  (:class:`onboard.autopilot.mavsdk_backend.MavsdkLink`) and the in-process
  model (:class:`onboard.autopilot.direct.DirectVehicle`).
* :class:`GroundLink`: a byte pipe to the other end of the serial link (a
  serial port, a pty, an in-memory model of the 115.2 kb/s link, a tlog
  replay).

Each backend declares the protocol it implements (``class X(Vehicle)`` is not
needed: the protocols are structural, and the type checker verifies every
assignment to a port-typed name; ``tests/test_ports.py`` checks each backend).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Clock", "MonotonicClock", "ScaledClock", "ManualClock",
    "VehicleState", "Vehicle", "GroundLink",
]


@runtime_checkable
class Clock(Protocol):
    """A monotonic time line, s."""

    def now_s(self) -> float:
        """Seconds since an arbitrary, fixed epoch; never decreases."""
        ...


class MonotonicClock:
    """Real time: ``time.monotonic()``."""

    def now_s(self) -> float:
        return time.monotonic()


class ScaledClock:
    """Real time running ``speedup`` times faster, from the moment of creation.

    Parameters
    ----------
    speedup:
        Ratio of this clock's seconds to real seconds (> 0; 1 is real time).
    """

    def __init__(self, speedup: float = 1.0) -> None:
        if not (speedup > 0 and np.isfinite(speedup)):
            raise ValueError(f"speedup must be a positive number, got {speedup!r}")
        self.speedup = float(speedup)
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return self._t0 + (time.monotonic() - self._t0) * self.speedup

    def real_interval_s(self, interval_s: float) -> float:
        """How long ``interval_s`` of this clock lasts in real time, s."""
        return interval_s / self.speedup


class ManualClock:
    """A clock that moves only when told to (fast time and tests)."""

    def __init__(self, t_s: float = 0.0) -> None:
        self.t_s = float(t_s)

    def now_s(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> float:
        """Move the clock forward by ``dt_s`` (>= 0) and return the new time."""
        if dt_s < 0:
            raise ValueError(f"a clock cannot go back ({dt_s} s)")
        self.t_s += dt_s
        return self.t_s

    def set(self, t_s: float) -> None:
        """Move the clock to ``t_s`` (not earlier than now)."""
        self.advance(t_s - self.t_s)


@dataclass(frozen=True)
class VehicleState:
    """The vehicle in the mission's shared ENU frame (every backend returns this type).

    Attributes
    ----------
    position_enu_m:
        Position, mission ENU, m (3 components).
    velocity_enu_m_s:
        Velocity, mission ENU, m/s (3 components).
    yaw_rad:
        ENU yaw (counter-clockwise from east), rad.
    armed:
        Whether the autopilot reports itself armed.
    mode:
        The backend's mode name (``offboard``, ``guided``, ``hold``, ``idle``, ...).
    t_last_msg_s:
        Backend clock time of the last message from the vehicle, s.
    t_position_s:
        Backend clock time of the position above, s.
    """

    position_enu_m: NDArray[np.float64]
    velocity_enu_m_s: NDArray[np.float64]
    yaw_rad: float
    armed: bool
    mode: str
    t_last_msg_s: float
    t_position_s: float


@runtime_checkable
class Vehicle(Protocol):
    """One UAV's autopilot as the onboard driver uses it."""

    @property
    def streaming(self) -> bool:
        """Whether the acceleration stream (guided/offboard control) is running."""
        ...

    def state(self) -> VehicleState:
        """The latest state (never blocks)."""
        ...

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Enter the mode that follows :meth:`send_acceleration` (PX4 Offboard, ArduPilot GUIDED)."""
        ...

    def send_acceleration(self, accel_enu_m_s2: ArrayLike, t_s: float) -> object:
        """Command an ENU acceleration, m/s², at backend clock time ``t_s``."""
        ...

    def hold(self, timeout_s: float = 5.0) -> None:
        """Leave the stream for the autopilot's own hold/loiter."""
        ...

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        """Leave the stream for the autopilot's return to launch: home, then land (multicopter) or circle it (fixed wing).

        Returns once the autopilot confirmed the mode; raises an
        :class:`~onboard.errors.AutopilotError` (a ``CommandRefusedError`` with its MAV_RESULT) otherwise.
        """
        ...

    def land(self, timeout_s: float = 5.0) -> None:
        """Leave the stream and land where the vehicle is (confirmed, or an ``AutopilotError``).

        A fixed wing without a landing sequence refuses before anything is sent or stopped:
        :class:`~onboard.autopilot.errors.LandingRefusedError` (MAV_RESULT_DENIED).
        """
        ...

    def close(self) -> None:
        """Release the connection (idempotent)."""
        ...


@runtime_checkable
class GroundLink(Protocol):
    """A byte pipe to the other end of a ground link (non-blocking)."""

    def read(self, max_bytes: int = 4096) -> bytes:
        """What has arrived, at most ``max_bytes``; ``b""`` when nothing has."""
        ...

    def write(self, data: bytes) -> int:
        """Queue ``data`` for sending; returns the bytes accepted."""
        ...

    def close(self) -> None:
        """Close the pipe (idempotent)."""
        ...

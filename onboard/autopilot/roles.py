"""Plugin roles of an autopilot backend besides :class:`onboard.ports.Vehicle` (``typing.Protocol``).

Named after MAVSDK's plugins.  :class:`~onboard.autopilot.adapter.AutopilotLink`
implements all of them (and so do its plugins, each its own role);
:class:`~onboard.autopilot.mavsdk_backend.MavsdkLink` implements :class:`Telemetry`,
:class:`Action` and :class:`Param`; :class:`~onboard.autopilot.direct.DirectVehicle` implements
:class:`Telemetry` and :class:`Action` (no-ops).  The offboard role is
:class:`onboard.ports.Vehicle` itself.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from onboard.ports import VehicleState

__all__ = ["Telemetry", "Action", "Param"]


@runtime_checkable
class Telemetry(Protocol):
    """The vehicle's state, once the link is ready."""

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Block until the autopilot, its frame origin and a position are known."""
        ...

    def state(self) -> VehicleState:
        """The latest state in the mission ENU frame."""
        ...


@runtime_checkable
class Action(Protocol):
    """Bring-up commands."""

    def arm(self, timeout_s: float = 60.0) -> None:
        """Arm (retrying while refused)."""
        ...

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """Take off to ``alt_m`` above home, m, and wait for it."""
        ...

    def start_guided(self, timeout_s: float = 5.0) -> None:
        """Enter the mode for arming and takeoff under offboard control (ArduPilot GUIDED)."""
        ...


@runtime_checkable
class Param(Protocol):
    """Autopilot parameters."""

    def get_param(self, name: str, timeout_s: float | None = None) -> float | None:
        """Read a parameter; None when the autopilot has none of that name."""
        ...

    def set_param(self, name: str, value: float, timeout_s: float | None = None) -> None:
        """Set a parameter and check that the autopilot took it."""
        ...

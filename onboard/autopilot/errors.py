"""Typed errors of the MAVLink adapter; every message names the UAV and what failed."""

from __future__ import annotations

from onboard.errors import AutopilotError, LinkError

__all__ = [
    "NoHeartbeatError",
    "WrongVehicleError",
    "CommandRefusedError",
    "ArmRejectedError",
    "ModeRejectedError",
    "LandingRefusedError",
    "InvalidSetpointError",
    "TimeoutWaitingError",
    "ParamMismatchError",
    "LinkError",
    "AutopilotError",
]


class NoHeartbeatError(LinkError):
    """No HEARTBEAT from the autopilot within the timeout (wrong address, vehicle not running)."""


class WrongVehicleError(AutopilotError):
    """The autopilot's MAV_AUTOPILOT / MAV_TYPE does not fit the selected profile."""


class CommandRefusedError(AutopilotError):
    """A COMMAND_LONG was refused (COMMAND_ACK result != ACCEPTED) or never acknowledged.

    Attributes
    ----------
    command: MAV_CMD id.
    result: MAV_RESULT, or None when no ACK came.
    """

    def __init__(self, message: str, command: int, result: int | None) -> None:
        super().__init__(message)
        self.command = command
        self.result = result


class ArmRejectedError(CommandRefusedError):
    """Arming kept failing until the timeout; ``last_reason`` is the last pre-arm STATUSTEXT."""

    def __init__(self, message: str, command: int, result: int | None, last_reason: str) -> None:
        super().__init__(message, command, result)
        self.last_reason = last_reason


class ModeRejectedError(CommandRefusedError):
    """A flight-mode change was refused or did not show in the HEARTBEAT."""


class LandingRefusedError(CommandRefusedError):
    """A fixed wing was told to land without a landing sequence: refused before anything was sent or stopped.

    ``command`` is MAV_CMD_NAV_LAND (21), ``result`` MAV_RESULT_DENIED (2).
    """

    def __init__(self, message: str) -> None:
        super().__init__(message, 21, 2)


class InvalidSetpointError(AutopilotError):
    """A command was NaN/inf or of the wrong shape; nothing was sent."""


class TimeoutWaitingError(AutopilotError):
    """The vehicle did not reach a state (altitude, mode) within the timeout."""


class ParamMismatchError(AutopilotError):
    """The autopilot lacks a parameter the controller's limits depend on, or kept another value.

    ``param`` is the parameter id.
    """

    def __init__(self, message: str, param: str) -> None:
        super().__init__(message)
        self.param = param

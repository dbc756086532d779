"""Param plugin: PARAM_SET with a check of the autopilot's PARAM_VALUE echo."""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.common import LinkContext
from onboard.autopilot.connection import MavlinkConnection, MavMessage
from onboard.autopilot.errors import CommandRefusedError, InvalidSetpointError

__all__ = ["MavlinkParam"]

log = logging.getLogger(__name__)


class MavlinkParam:
    """Autopilot parameters; :attr:`values` holds the PARAM_VALUE echoes seen (under the connection lock)."""

    def __init__(self, ctx: LinkContext, conn: MavlinkConnection) -> None:
        self.ctx = ctx
        self.conn = conn
        self.values: dict[str, float] = {}
        conn.subscribe(("PARAM_VALUE",), self._on_param_value)

    def _on_param_value(self, msg: MavMessage, now: float) -> None:
        pid = msg.param_id
        name = (pid.decode("ascii", "replace") if isinstance(pid, bytes) else str(pid)).rstrip("\x00")
        self.values[name] = float(msg.param_value)

    def _exchange(self, name: str, msg: MavMessage, timeout_s: float | None) -> float | None:
        """Send ``msg`` (a PARAM_REQUEST_READ or PARAM_SET of ``name``) until a PARAM_VALUE of ``name`` answers,
        at most ``command_retries`` times; the value it carries, or None without an answer."""
        ctx, conn = self.ctx, self.conn
        per_try = timeout_s if timeout_s is not None else ctx.settings.ack_timeout_s
        for _ in range(ctx.settings.command_retries):
            with conn.lock:
                self.values.pop(name, None)
            conn.send(msg)
            if conn.wait(lambda: name in self.values, per_try):
                with conn.lock:
                    return self.values[name]
        return None

    def get_param(self, name: str, timeout_s: float | None = None) -> float | None:
        """Read a parameter (PARAM_REQUEST_READ by name); None when the autopilot does not answer (no such parameter)."""
        ctx, conn = self.ctx, self.conn
        target = conn.require_target()
        if not 1 <= len(name) <= 16:
            raise InvalidSetpointError(f"UAV {ctx.name}: parameter name {name!r} is not 1..16 characters")
        return self._exchange(name, conn.mav.param_request_read_encode(target, conn.target_component,
                                                                       name.encode("ascii"), -1), timeout_s)

    def set_param(self, name: str, value: float, timeout_s: float | None = None) -> None:
        """Set an autopilot parameter (PARAM_SET, REAL32) and wait for its PARAM_VALUE echo.

        Raises
        ------
        CommandRefusedError: no echo after the retries, or the autopilot kept another value
            (an unknown or read-only parameter, a value out of its range).
        """
        ctx, conn = self.ctx, self.conn
        target = conn.require_target()
        if not (isinstance(value, (int, float)) and math.isfinite(value)) or len(name) > 16:
            raise InvalidSetpointError(
                f"UAV {ctx.name}: parameter {name!r} = {value!r} is not a finite REAL32 of a 1..16 character name")
        got = self._exchange(name, conn.mav.param_set_encode(target, conn.target_component, name.encode("ascii"),
                                                             float(value), mav.MAV_PARAM_TYPE_REAL32), timeout_s)
        if got is not None and abs(got - value) <= 1e-4 * max(1.0, abs(value)):
            log.info("UAV %s: %s = %g", ctx.name, name, value)
            return
        raise CommandRefusedError(
            f"UAV {ctx.name}: parameter {name} = {value:g} not taken by system {target} "
            f"({'no PARAM_VALUE' if got is None else f'it reports {got:g}'})", mav.MAV_CMD_DO_SET_PARAMETER, None)

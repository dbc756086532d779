"""Action plugin: COMMAND_LONG with ACK and retry; arm, disarm, takeoff, flight modes, RTL and LAND."""

from __future__ import annotations

import logging
import math
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.clock import clock_sleep
from onboard.autopilot.common import LinkContext
from onboard.autopilot.connection import MavlinkConnection, MavMessage
from onboard.autopilot.errors import (
    ArmRejectedError,
    CommandRefusedError,
    InvalidSetpointError,
    ModeRejectedError,
    TimeoutWaitingError,
)
from onboard.autopilot.param import MavlinkParam
from onboard.autopilot.telemetry import MavlinkTelemetry

__all__ = ["MavlinkAction", "result_name"]

log = logging.getLogger(__name__)


def result_name(result: int | None) -> str:
    """The MAV_RESULT name of ``result`` (``no COMMAND_ACK`` for None)."""
    if result is None:
        return "no COMMAND_ACK"
    entry = mav.enums["MAV_RESULT"].get(result)
    return str(entry.name) if entry is not None else str(result)


class _OffboardStart(Protocol):
    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None: ...


class MavlinkAction:
    """Commands to one autopilot.

    :attr:`offboard` (set by the composing link) is what :meth:`start_guided` uses on PX4.
    """

    def __init__(self, ctx: LinkContext, conn: MavlinkConnection, telemetry: MavlinkTelemetry, param: MavlinkParam) -> None:
        self.ctx = ctx
        self.conn = conn
        self.telemetry = telemetry
        self.param = param
        self.offboard: _OffboardStart | None = None
        self._acks: dict[int, int] = {}
        conn.subscribe(("COMMAND_ACK",), self._on_ack)

    def _on_ack(self, msg: MavMessage, now: float) -> None:
        self._acks[int(msg.command)] = int(msg.result)

    def command(self, command: int, params: tuple[float, ...] = (), *, timeout_s: float | None = None) -> int:
        """Send a COMMAND_LONG (re-sent without an ACK) and return the MAV_RESULT; raise if none came."""
        ctx, conn = self.ctx, self.conn
        target = conn.require_target()
        p = list(params) + [0.0] * (7 - len(params))
        per_try = timeout_s if timeout_s is not None else ctx.settings.ack_timeout_s
        for attempt in range(ctx.settings.command_retries):
            with conn.lock:
                self._acks.pop(command, None)
            conn.send(conn.command_long(target, command, attempt, p))
            if conn.wait(lambda: command in self._acks, per_try):
                with conn.lock:
                    return self._acks[command]
        raise CommandRefusedError(
            f"UAV {ctx.name}: no COMMAND_ACK for {mav.enums['MAV_CMD'][command].name} from system {target} on {ctx.address}",
            command,
            None,
        )

    def _last_statustext(self) -> str:
        texts = self.telemetry.statustexts
        return texts[-1] if texts else "no STATUSTEXT"

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        """Change flight mode (MAV_CMD_DO_SET_MODE) and wait for the HEARTBEAT to show it."""
        ctx, tel = self.ctx, self.telemetry
        if mode not in ctx.profile.modes:
            raise ValueError(f"profile {ctx.profile.name} has no mode {mode!r}; modes: {sorted(ctx.profile.modes)}")
        result = self.command(mav.MAV_CMD_DO_SET_MODE, ctx.profile.set_mode_params(mode))
        if result != mav.MAV_RESULT_ACCEPTED:
            raise ModeRejectedError(
                f"UAV {ctx.name}: mode {mode} refused ({result_name(result)}); last message: {self._last_statustext()}",
                mav.MAV_CMD_DO_SET_MODE, result)
        if not self.conn.wait(lambda: tel.mode_now() == mode, timeout_s):
            raise ModeRejectedError(
                f"UAV {ctx.name}: mode {mode} accepted but HEARTBEAT still shows {tel.mode_now()} after {timeout_s:.0f} s",
                mav.MAV_CMD_DO_SET_MODE, result)

    def nav_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        """Enter ``rtl`` or ``land`` and wait for the HEARTBEAT to show it.

        PX4: MAV_CMD_NAV_RETURN_TO_LAUNCH / MAV_CMD_NAV_LAND (what MAVSDK's Action sends; PX4 answers
        with AUTO.RTL / AUTO.LAND); ArduPilot: MAV_CMD_DO_SET_MODE with the profile's mode number
        (ArduCopter RTL 6 / LAND 9, ArduPlane RTL 11).  An RTL that has already become LAND
        (a multicopter above home) counts as confirmed.

        Raises
        ------
        CommandRefusedError: refused, no ACK, or not in the HEARTBEAT within ``timeout_s``.
        """
        ctx, tel = self.ctx, self.telemetry
        if mode not in ("rtl", "land"):
            raise ValueError(f"nav_mode takes rtl or land, got {mode!r}")
        if mode not in ctx.profile.modes:
            raise CommandRefusedError(f"UAV {ctx.name}: profile {ctx.profile.name} has no {mode.upper()} mode",
                                      mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_UNSUPPORTED)
        if not ctx.profile.is_px4:
            self.set_mode(mode, timeout_s)
            return
        cmd = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH if mode == "rtl" else mav.MAV_CMD_NAV_LAND
        name = str(mav.enums["MAV_CMD"][cmd].name)
        result = self.command(cmd)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise CommandRefusedError(
                f"UAV {ctx.name}: {name} refused ({result_name(result)}); last message: {self._last_statustext()}",
                cmd, result)
        shown = ("rtl", "land") if mode == "rtl" else ("land",)
        if not self.conn.wait(lambda: tel.mode_now() in shown, timeout_s):
            raise ModeRejectedError(
                f"UAV {ctx.name}: {name} accepted but HEARTBEAT still shows {tel.mode_now()} after {timeout_s:.0f} s",
                cmd, result)

    def _armed(self) -> bool:
        return self.telemetry.state().armed

    def arm(self, timeout_s: float = 60.0) -> None:
        """Arm, retrying while pre-arm checks fail (real ArduPilot SITL: ~40 s after boot).

        Raises
        ------
        ArmRejectedError: still refused at ``timeout_s``; names the last pre-arm STATUSTEXT.
        """
        clock = self.ctx.clock
        deadline = clock.now_s() + timeout_s
        last_result: int | None = None
        while True:
            if self._armed():
                return
            try:
                last_result = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
            except CommandRefusedError:
                last_result = None
            if last_result == mav.MAV_RESULT_ACCEPTED:
                if self.conn.wait(self._armed, max(1.0, min(5.0, deadline - clock.now_s()))):
                    log.info("UAV %s armed", self.ctx.name)
                    return
            if clock.now_s() >= deadline:
                texts = self.telemetry.statustexts
                pre = [t for t in texts if "prearm" in t.lower() or "preflight" in t.lower()]
                other = [t for t in texts if "arm" in t.lower() or "fail" in t.lower()]
                reason = (pre or other or texts or ["no STATUSTEXT"])[-1]
                raise ArmRejectedError(
                    f"UAV {self.ctx.name}: arming refused for {timeout_s:.0f} s ({result_name(last_result)}); "
                    f"last pre-arm reason: {reason}",
                    mav.MAV_CMD_COMPONENT_ARM_DISARM, last_result, reason)
            clock_sleep(clock, min(1.0, max(0.0, deadline - clock.now_s())))

    def disarm(self) -> None:
        """Disarm (on the ground)."""
        result = self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))
        if result != mav.MAV_RESULT_ACCEPTED:
            raise CommandRefusedError(
                f"UAV {self.ctx.name}: disarm refused ({result_name(result)})", mav.MAV_CMD_COMPONENT_ARM_DISARM, result)

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """Take off to ``alt_m`` metres above home and wait until within 0.5 m (multicopter) / 2 m (plane).

        ArduCopter must be in GUIDED and armed (call :meth:`start_guided` then :meth:`arm`);
        PX4 takes off in AUTO_TAKEOFF and switches to Hold; ArduPlane uses mode TAKEOFF,
        which climbs to its ``TKOFF_ALT`` parameter: set to ``alt_m`` first.
        """
        ctx, tel = self.ctx, self.telemetry
        profile = ctx.profile
        if not (math.isfinite(alt_m) and 0.5 <= alt_m <= 1000.0):
            raise InvalidSetpointError(f"UAV {ctx.name}: takeoff altitude {alt_m} m outside 0.5..1000 m")
        with self.conn.lock:
            home_z = float(tel.frame_map.vehicle_origin_enu_m[2]) if tel.frame_map is not None else 0.0
            home_amsl = tel.vehicle_origin.alt_m if tel.vehicle_origin is not None else ctx.origin.alt_m
        if profile.takeoff_mode is not None:
            if profile.takeoff_alt_param is not None:
                self.param.set_param(profile.takeoff_alt_param, float(alt_m))
            self.set_mode(profile.takeoff_mode)
        else:
            p7 = home_amsl + alt_m if profile.takeoff_param7_amsl else alt_m
            result = self.command(mav.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, float("nan"), float("nan"), float("nan"), p7))
            if result != mav.MAV_RESULT_ACCEPTED:
                raise CommandRefusedError(
                    f"UAV {ctx.name}: takeoff refused ({result_name(result)})", mav.MAV_CMD_NAV_TAKEOFF, result)
        tol = 0.5 if profile.airframe == "multicopter" else 2.0

        def height() -> float:
            return float(tel.state().position_enu_m[2]) - home_z

        if not self.conn.wait(lambda: height() >= alt_m - tol, timeout_s):
            raise TimeoutWaitingError(f"UAV {ctx.name}: did not reach {alt_m} m within {timeout_s:.0f} s (at {height():.1f} m)")

    def start_guided(self, timeout_s: float = 5.0) -> None:
        """ArduPilot: switch to GUIDED (before arming / takeoff); PX4: start the offboard stream, then Offboard."""
        if self.ctx.profile.is_px4:
            if self.offboard is None:
                raise RuntimeError(f"UAV {self.ctx.name}: no offboard plugin to start the PX4 guided mode")
            self.offboard.start_offboard(timeout_s=timeout_s)
        else:
            self.set_mode(self.ctx.profile.guided_mode, timeout_s)

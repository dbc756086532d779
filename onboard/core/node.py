"""One UAV's autonomy core wired to its ports: the cycle both ``uavf onboard`` and ``uavf sim`` run.

:class:`OnboardNode` is the only place that turns the core's
:class:`~onboard.core.autonomy.Command` into calls on the
:class:`~onboard.ports.Vehicle` port and feeds the sensor's detections to the
core.  The real driver (:mod:`onboard.program.process`) calls
:meth:`OnboardNode.cycle` every control period and :meth:`OnboardNode.service`
between them, with a real clock and a serial port; the fast-time simulator
calls the same two methods on a simulated clock and an in-memory link, so the
two cannot drift apart (``tests/test_parity.py``).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.core.autonomy import AutonomyCore, Command
from onboard.core.sensor import SimulatedSensor
from onboard.errors import AutopilotError
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.ports import GroundLink, Vehicle

_log = logging.getLogger(__name__)

__all__ = ["OnboardNode", "NodeOptions", "REENGAGE_MAX", "REENGAGE_WINDOW_S"]

#: At most this many re-entries of a stopped stream (stall watchdog / offboard loss) ...
REENGAGE_MAX = 3
#: ... within this window, s; then the UAV stays in the autopilot's hold.
REENGAGE_WINDOW_S = 60.0


@dataclass(frozen=True)
class NodeOptions:
    """How the node treats its vehicle.

    Attributes
    ----------
    prestream:
        Fixed-wing on an external autopilot: the acceleration stream already runs from the
        bring-up (straight and level, zero acceleration) until the mission start, so the aircraft
        keeps its course instead of circling in its loiter mode.
    """

    prestream: bool = False
    #: External autopilots: enter the guided / offboard stream this long before the mission start, s (0: at the
    #: start).  The mode switch waits for the autopilot's confirmation (PX4: a setpoint stream first, then the
    #: mode; 0.7-1.2 s measured against the built-in PX4 vehicle), and inside the first flying cycle that wait was
    #: a stall of every UAV at the start: no command, no state offered to the fleet.  Not for in-process
    #: vehicles, whose ``start_offboard`` releases them (they would fly before the start).
    engage_lead_s: float = 0.0


class OnboardNode:
    """The core, its vehicle, its sensor and its ground link.

    Parameters
    ----------
    core:
        The autonomy core.
    vehicle:
        The vehicle port.
    link:
        The ground-link byte pipe (None: the caller moves the core's bytes itself).
    sensor:
        A simulated sensor (None: no sensor, or detections come through :meth:`detect`).
    options:
        See :class:`NodeOptions`.
    """

    def __init__(self, core: AutonomyCore, vehicle: Vehicle, link: GroundLink | None = None,
                 sensor: SimulatedSensor | None = None, options: NodeOptions = NodeOptions()) -> None:
        self.core = core
        self.vehicle = vehicle
        self.link = link
        self.sensor = sensor
        self.options = options
        #: every command the node gave the vehicle: (mission time s, accel), for parity tests
        self.commands: list[tuple[float, Any]] = []
        self.record_commands = False
        self._reengaged_s: list[float] = []
        self._gave_up = False
        #: the node itself stopped the stream (a failsafe hold, RTL/LAND): not re-engaged before the start
        self._stopped_by_node = False
        #: the stream was entered ahead of the start (:attr:`NodeOptions.engage_lead_s`), once
        self._engaged_ahead = False

    def cycle(self, now_s: float) -> Command:
        """One control cycle at ``now_s`` (the driver's clock)."""
        core = self.core
        started = core.mission_time_s(now_s) is not None
        state = self.vehicle.state()
        if started and self.sensor is not None:
            for oid, poly in self.sensor.sense(state.position_enu_m):
                core.on_detection(poly, now_s, oid)
        cmd = core.step(state, now_s)
        if not started:
            self.engage_ahead(now_s)
        if cmd.hold:
            # the failsafe's notice leaves first: against a dead autopilot the hold below can take
            # the adapter's retries (seconds) and fail
            self.service(now_s)
            self._stopped_by_node = True
            try:
                self.vehicle.hold()
            except AutopilotError as exc:  # the autopilot did not confirm: report it and keep the loop alive
                _log.error("UAV %d: hold not confirmed by the autopilot: %s", core.system_id, exc)
                core.notice(f"hold failed: {exc}"[:50], now_s, mavlink.MAV_SEVERITY_CRITICAL)
                core.counters.hold_failures += 1
        if cmd.vehicle_mode is not None:
            self._stopped_by_node = True
            self._vehicle_mode(cmd.vehicle_mode, now_s)
            return cmd
        if cmd.start:
            self._stopped_by_node = False
        if cmd.start and not self.vehicle.streaming:
            self.vehicle.start_offboard()
        if cmd.accel_enu_m_s2 is not None and not self.vehicle.streaming:
            self._reengage(now_s)
        if cmd.accel_enu_m_s2 is not None and self.vehicle.streaming:
            self.vehicle.send_acceleration(cmd.accel_enu_m_s2, cmd.mission_time_s)
            if self.record_commands:
                self.commands.append((cmd.mission_time_s, cmd.accel_enu_m_s2.copy()))
        elif self.options.prestream and not started:
            # straight and level until the start: a stream the stall watchdog stopped (a late cycle while the
            # map, gains and controller are set up) is re-entered at once, not left in the loiter mode until
            # the start (real ArduPlane SITL: the planes circled away in the last second before the start)
            if not self.vehicle.streaming and not self._stopped_by_node:
                self._reengage(now_s)
            if self.vehicle.streaming:
                self.vehicle.send_acceleration(np.zeros(core.dim), now_s)
        return cmd

    def engage_ahead(self, now_s: float) -> None:
        """Enter the stream :attr:`NodeOptions.engage_lead_s` before an accepted start (once; a failure is reported
        and the start tries again).  :meth:`cycle` calls it before the start; a driver whose cycles wait for the start
        (re-phased on it) calls it between them."""
        lead = self.options.engage_lead_s
        t0 = self.core.t_start_s
        if lead <= 0.0 or t0 is None or self._engaged_ahead or now_s < t0 - lead:
            return
        self._engaged_ahead = True
        if self.vehicle.streaming or self._stopped_by_node:
            return
        try:
            self.vehicle.start_offboard()
        except AutopilotError as exc:
            _log.error("UAV %d: could not enter the stream before the start: %s", self.core.system_id, exc)
            self.core.notice(f"engage failed: {exc}"[:50], now_s, mavlink.MAV_SEVERITY_WARNING)

    def _vehicle_mode(self, mode: str, now_s: float) -> None:
        """The operator's RTL / LAND: the vehicle's :meth:`~onboard.ports.Vehicle.return_to_launch` / ``land``
        (it stops the stream first); the core acknowledges the outcome to the operator."""
        core = self.core
        self.service(now_s)  # what the core has to say goes first: the mode change can take the backend seconds
        try:
            if mode == "rtl":
                self.vehicle.return_to_launch()
            else:
                self.vehicle.land()
        except AutopilotError as exc:
            _log.error("UAV %d: %s not confirmed by the autopilot: %s", core.system_id, mode, exc)
            why = re.sub(r"^UAV \S+: ", "", str(exc))  # the STATUSTEXT has 50 bytes: without the backend's UAV name
            core.vehicle_mode_result(mode, why, getattr(exc, "result", None), now_s)
            return
        core.vehicle_mode_result(mode, None, None, now_s)

    def _reengage(self, now_s: float) -> None:
        """The stream stopped under a command (the stall watchdog or the autopilot's offboard-loss failsafe
        put the vehicle in its hold): re-enter it, at most :data:`REENGAGE_MAX` times in :data:`REENGAGE_WINDOW_S`.

        Past that the UAV stays in the autopilot's hold, reported once: a loop that keeps stalling
        should not keep taking the aircraft back.  A mode the autopilot refuses is reported, not fatal.
        """
        core = self.core
        recent = [t for t in self._reengaged_s if now_s - t < REENGAGE_WINDOW_S]
        self._reengaged_s = recent
        if len(recent) >= REENGAGE_MAX:
            if not self._gave_up:
                self._gave_up = True
                core.notice(f"stream stopped {len(recent) + 1}x: HOLD", now_s, mavlink.MAV_SEVERITY_CRITICAL)
            return
        self._gave_up = False
        n = len(recent) + 1
        self._reengaged_s.append(now_s)
        core.counters.stream_reengagements += 1
        core.notice(f"stream stopped: re-engaging ({n})", now_s, mavlink.MAV_SEVERITY_WARNING)
        try:
            self.vehicle.start_offboard()
        except AutopilotError as exc:
            _log.error("UAV %d: could not re-enter the stream: %s", core.system_id, exc)
            core.notice(f"re-engage failed: {exc}"[:50], now_s, mavlink.MAV_SEVERITY_CRITICAL)

    def service(self, now_s: float, max_reads: int = 16) -> None:
        """Move the ground link's bytes: read and dispatch what arrived, write what the scheduler releases."""
        if self.link is None:
            return
        for _ in range(max_reads):
            data = self.link.read(4096)
            if not data:
                break
            self.core.receive(data, now_s)
        for frame in self.core.transmit(now_s):
            self.link.write(frame)

"""The built-in MAVLink vehicle: one instance, one process, one select() loop.

:class:`VehicleServer` composes three layers:

* **transport** (:mod:`~sitl_scenarios.builtin_vehicle.transport`): the sockets
  (PX4: UDP 14540 + i; ArduPilot: TCP 5760 + 10 i) and the MAVLink 2 framing;
* **personality** (:mod:`~sitl_scenarios.builtin_vehicle.personality`,
  :mod:`~sitl_scenarios.builtin_vehicle.px4`, :mod:`~sitl_scenarios.builtin_vehicle.ardupilot`):
  everything that differs between PX4 and ArduPilot, sans-IO;
* **physics** (:mod:`~sitl_scenarios.builtin_vehicle.physics` over
  :mod:`~sitl_scenarios.builtin_vehicle.dynamics`): multicopter / fixed-wing stepping.

Time is read only from one :class:`onboard.ports.Clock` (default real time; a
:class:`onboard.ports.ScaledClock` for ``uavf vehicle --speedup K``): physics at
``physics_hz`` (50 Hz), position telemetry at ``telemetry_hz`` (10 Hz), HEARTBEAT
and the status messages at 1 Hz, the timeouts and ``time_boot_ms`` are all in
vehicle time, K times faster than real time with ``--speedup K``.
"""

from __future__ import annotations

import logging
import math
import os
import select
import signal
from types import FrameType

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.frames import GeoOrigin, enu_to_geodetic
from onboard.ports import Clock, MonotonicClock
from sitl_scenarios.builtin_vehicle.config import VehicleConfig
from sitl_scenarios.builtin_vehicle.personality import Personality, personality_class
from sitl_scenarios.builtin_vehicle.physics import Physics, physics_for
from sitl_scenarios.builtin_vehicle.state import SUBMODE_MASKS, FlightState, VehicleClock

__all__ = ["VehicleServer", "SUBMODE_MASKS", "install_signal_handlers", "build_vehicle"]

log = logging.getLogger(__name__)


def build_vehicle(cfg: VehicleConfig, clock: VehicleClock) -> tuple[Personality, Physics, FlightState]:
    """The personality and physics of ``cfg`` over one flight state, without sockets (tests use this too)."""
    sx, sy, _ = cfg.start_enu_m
    lat, lon, alt = enu_to_geodetic([sx, sy, 0.0], cfg.origin)
    home = GeoOrigin(lat, lon, alt)  # home (EKF origin): the start position on the scenario ground plane
    cls = personality_class(cfg.personality, cfg.airframe)
    state = cls.initial_state(cfg)
    physics = physics_for(cfg, state)
    return cls(cfg, state, physics, clock, home), physics, state


class VehicleServer:
    """One built-in vehicle instance.

    Parameters
    ----------
    cfg:
        Validated settings.
    clock:
        Time source (default :class:`onboard.ports.MonotonicClock`; a
        :class:`onboard.ports.ScaledClock` runs the vehicle faster than real time).
    """

    def __init__(self, cfg: VehicleConfig, clock: Clock | None = None) -> None:
        from sitl_scenarios.builtin_vehicle.transport import MavlinkLink, open_transport

        self.cfg = cfg
        self.clock = VehicleClock(clock if clock is not None else MonotonicClock())
        self.pers, self.physics, self.state = build_vehicle(cfg, self.clock)
        self.home = self.pers.home
        self.link = MavlinkLink(open_transport(self.pers.transport_kind, cfg.host, cfg.port, cfg.local_port), cfg.sysid)
        if not self.pers.clock_waits_for_client:
            self.clock.start()
        #: vehicle seconds per real second (1 unless the clock is a ScaledClock)
        self.speedup = 1.0 / self.clock.real_interval_s(1.0)
        self._running = True
        #: If set, the loop ends when the parent process changes (the launcher died), like ArduPilot SITL.
        self.parent_pid: int | None = None
        self._next_phys = self._next_tel = self._next_slow = 0.0

    # ------------------------------------------------------------------ clock
    def now_s(self) -> float:
        """Vehicle time: seconds since the vehicle's clock started (0 before it starts)."""
        return self.clock.now_s()

    @property
    def ekf_ready(self) -> bool:
        """True once the (simulated) EKF uses GPS: ``prearm_delay_s`` after the clock starts."""
        return self.pers.ekf_ready

    @property
    def messages_in(self) -> int:
        """MAVLink messages received so far."""
        return self.pers.messages_in

    # ------------------------------------------------------------------ work
    def handle(self, msg: mav.MAVLink_message) -> None:
        """Take one received message and send the replies."""
        self.pers.handle(msg)
        self.link.send(self.pers.drain())

    def physics_step(self, dt_s: float) -> None:
        """One physics step: the personality's failsafes, then the dynamics (none while a mid-flight start is paused)."""
        if self.state.paused:
            return
        now = self.clock.now_s()
        self.pers.failsafes(now)
        self.physics.step(dt_s, now)

    def schedule_from(self, t_s: float) -> None:
        """Physics and every telemetry stream next due at vehicle time ``t_s``."""
        self._next_phys = self._next_tel = self._next_slow = t_s

    def tick(self) -> bool:
        """Do the physics steps and telemetry due by now (vehicle time); False when the launcher is gone."""
        cfg = self.cfg
        dt = 1.0 / cfg.physics_hz
        now = self.clock.now_s()
        steps, max_steps = 0, max(10, math.ceil(10 * self.speedup))
        while now >= self._next_phys and steps < max_steps:
            self.physics_step(dt)
            self._next_phys += dt
            steps += 1
        if now - self._next_phys > max(1.0, self.speedup):  # overloaded (>= 1 s of real time): do not try to catch up forever
            self._next_phys = now
        alive = True
        if now >= self._next_slow:
            if self.parent_pid is not None and os.getppid() != self.parent_pid:
                log.warning("launcher process %d exited; stopping", self.parent_pid)
                alive = False
            self.pers.heartbeat()
            self.pers.slow_telemetry()
            self._next_slow += 1.0
        if now >= self._next_tel:
            self.pers.fast_telemetry()
            self._next_tel += 1.0 / cfg.telemetry_hz
            if now - self._next_tel > 1.0:
                self._next_tel = now
        self.link.send(self.pers.drain())
        return alive

    # ------------------------------------------------------------------ loop
    def stop(self, *_: object) -> None:
        """Ask :meth:`run` to return."""
        self._running = False

    def run(self, duration_s: float | None = None) -> None:
        """Serve until :meth:`stop`, SIGTERM/SIGINT, or ``duration_s`` seconds of the clock (wall time x speedup)."""
        cfg = self.cfg
        source = self.clock.source
        t_start = source.now_s()
        if self.clock.started:
            self.schedule_from(self.clock.now_s())
        log.info(
            "vehicle %d (%s %s, sysid %d) on %s port %d, speedup %g", cfg.instance, cfg.personality, cfg.airframe, cfg.sysid,
            self.pers.transport_kind.upper(), cfg.port, self.speedup,
        )
        transport = self.link.transport
        try:
            while self._running:
                if duration_s is not None and source.now_s() - t_start > duration_s:
                    break
                if self.clock.started:
                    wait = self.clock.real_interval_s(max(0.0, min(self._next_phys, self._next_tel) - self.clock.now_s()))
                else:
                    wait = 0.2
                ready, _, _ = select.select(transport.sockets(), [], [], wait)
                for sock in ready:
                    msgs = self.link.receive(sock)
                    if not self.clock.started and transport.has_peer:
                        self.clock.start()  # ArduPilot: the clock starts with the first client
                        self.schedule_from(0.0)
                    for msg in msgs:
                        try:
                            self.pers.handle(msg)
                        except (ValueError, TypeError, OverflowError) as exc:  # a bad message never stops the vehicle
                            log.warning("bad %s ignored: %s", msg.get_type(), exc)
                    self.link.send(self.pers.drain())
                if self.clock.started and not self.tick():
                    break
        finally:
            self.link.close()


def install_signal_handlers(server: VehicleServer) -> None:
    """SIGTERM and SIGINT stop the server cleanly."""

    def _handler(signum: int, frame: FrameType | None) -> None:
        server.stop()

    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGINT, _handler)

"""``uavf onboard``: the flight program of one UAV (paper Sec. IV-F: one PC-104 486 per UAV).

A thin driver around :class:`onboard.core.node.OnboardNode` (the autonomy
core wired to its vehicle, sensor and ground link): it opens the ground link
(:mod:`onboard.link.links` address grammar: a serial port, a pty of
``uavf link``, UDP or TCP; or ``tlog:FILE``, a recorded flight replayed in fast time,
:mod:`onboard.link.replay`), the vehicle (:mod:`onboard.program.bringup`), the
tlog, and runs one loop on a :class:`onboard.ports.Clock`:

* every ``dt_s`` (0.1 s, deadline-based: the next deadline is the previous one
  plus ``dt_s``; a late cycle is counted, missed cycles are skipped, never
  bunched; re-phased once on the mission start, so that the first flying cycle
  is at mission time 0) the node's **control cycle**;
* in between, the node's **link service**: ``select`` on the ground link (at
  most 10 ms of real time), parse, verify, dispatch; write the scheduler's frames.

It writes ``uav<ID>.tlog`` (the ground link; appended, never overwritten, flushed
at most 0.25 s after each record: :mod:`onboard.link.tlog`) and
``uav<ID>_metrics.json``: every ``metrics_period_s`` of real time while it
runs, before the shutdown's ``hold()`` and at exit, each time by an atomic
replace (a reader sees the old or the new file, never half of one); at the same
times the trajectory rows since the last write go to ``uav<ID>_trajectory.jsonl``
(:mod:`onboard.program.records`: the program keeps none, its memory does not grow
with the flight).

SIGTERM/SIGINT stop the loop; the handlers stay installed until the shutdown
(hold, close, metrics) has completed, so a second signal during the hold's
retries is logged and the shutdown still finishes.  A ground link that fails
at run time is reopened with back-off (:class:`onboard.link.links.ReconnectingLink`)
while the core's link-loss failsafe holds the vehicle; exit status 2 stays for
configuration errors at start (``docs/processes.md``, "Exit status").
"""

from __future__ import annotations

import logging
import math
import select
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.core.autonomy import AutonomyCore
from onboard.core.node import NodeOptions, OnboardNode
from onboard.core.sensor import SimulatedSensor
from onboard.errors import ConfigError, UavfError
from onboard.link.codec import MavCodec
from onboard.link.jsonfile import write_json_atomic
from onboard.link.keys import load_key
from onboard.link.links import ReconnectingLink, open_ground_link
from onboard.link.replay import TLOG_SCHEME, TlogReplay
from onboard.link.tlog import TlogWriter
from onboard.mission.schema import load_scenario
from onboard.ports import Clock, GroundLink, ManualClock, MonotonicClock, ScaledClock, Vehicle
from onboard.program.bringup import BringupSettings, open_vehicle
from onboard.program.config import OnboardConfig, load_onboard_config
from onboard.program.paths import ensure_writable_dir
from onboard.program.records import TrajectoryLog, trajectory_path

__all__ = ["OnboardConfig", "load_onboard_config", "OnboardProcess", "CycleStats", "config_dict"]

_log = logging.getLogger(__name__)
#: Unix time of a given clock's zero, for the signing timestamps (tests and replays), s: 2026-01-01.
FAKE_CLOCK_EPOCH_UNIX_S = 1_767_225_600.0
#: A cycle is due this close to its deadline (float sums of dt_s on a simulated clock), s.
DEADLINE_TOL_S = 1e-6
#: An external autopilot's guided / offboard mode is entered this long before the mission start, s
#: (:attr:`onboard.core.node.NodeOptions.engage_lead_s`; the ground announces the start 2 s ahead)
ENGAGE_LEAD_S = 1.5


@dataclass
class CycleStats:
    """Timing of the control cycles: counts, and the thread CPU time of each flying cycle, s."""

    cycles: int = 0
    late: int = 0
    skipped: int = 0
    cpu_s: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, float | int]:
        """Median / p99 / max CPU per cycle in ms and the counters."""
        a = np.asarray(self.cpu_s) * 1e3
        out: dict[str, float | int] = {"cycles": self.cycles, "late": self.late, "skipped": self.skipped}
        if a.size:
            out.update(cpu_median_ms=float(np.median(a)), cpu_p99_ms=float(np.percentile(a, 99)), cpu_max_ms=float(a.max()))
        return out


class OnboardProcess:
    """One UAV's flight program (see the module docstring).

    Parameters
    ----------
    config:
        Validated settings.
    vehicle, link, clock:
        Backends to use instead of the ones ``config`` names (tests: a fake clock, an in-memory link).
    """

    def __init__(self, config: OnboardConfig, vehicle: Vehicle | None = None, link: GroundLink | None = None,
                 clock: Clock | None = None) -> None:
        self.config = c = config
        self.mission = load_scenario(c.mission_file)
        ids = [v.id for v in self.mission.vehicles]
        if c.system_id not in ids:
            raise ConfigError(c.mission_file, "vehicles", f"no vehicle with id {c.system_id} (system_id); ids are {ids}")
        self._replay: TlogReplay | None = None
        epoch = FAKE_CLOCK_EPOCH_UNIX_S
        if link is None and c.serial_device.startswith(TLOG_SCHEME):  # a recorded flight, in fast time
            clock = clock if isinstance(clock, ManualClock) else ManualClock(0.0)
            self._replay = TlogReplay(c.serial_device[len(TLOG_SCHEME):], clock, c.ground_system_id)
            link, epoch = self._replay, self._replay.t0_unix_s
        self.clock: Clock = clock or (ScaledClock(c.speedup) if c.speedup != 1.0 else MonotonicClock())
        self._speedup = c.speedup if self._replay is None else 1.0
        key = load_key(c.key_file, insecure=c.insecure_key)
        self.log_dir = ensure_writable_dir(c.log_dir)  # a configuration error (exit 2) before any port is opened
        self.port = link if link is not None else ReconnectingLink(c.serial_device, c.baud, open_ground_link)
        self._tlog = TlogWriter(self.log_dir / f"uav{c.system_id}{'_replay' if self._replay else ''}.tlog")
        clk = self.clock
        # signing timestamps: Unix time; on a given (fake) clock, a fixed epoch plus that clock (deterministic)
        codec = MavCodec(c.system_id, 191, key, link_id=c.system_id, tlog=self._tlog,
                         clock=time.time if clock is None else (lambda: epoch + clk.now_s()))
        self.core = AutonomyCore(self.mission, c.system_id, codec, ground_system_id=c.ground_system_id, mpc_profile=c.mpc_profile)
        try:
            self.vehicle = vehicle if vehicle is not None else open_vehicle(
                _bringup(c), self.mission, self.core.index, self.clock)
        except BaseException:
            self.port.close()
            self._tlog.close()
            raise
        sensor = SimulatedSensor.popups_of(self.mission) if c.simulate_sensor else None
        # an external multicopter autopilot's mode switch is made before the start (its handover stream continues
        # what the copter does until the first command); the in-process model (and a vehicle given by the caller) is
        # released at the start, as in uavf sim; fixed wings keep their bring-up's prestream or engage at the start
        external_copter = False
        if vehicle is None and c.autopilot != "direct":
            from onboard.autopilot.profiles import PROFILES  # imports the autopilot's dialect (2 MB): not for direct

            prof = PROFILES.get(c.autopilot_profile)
            external_copter = prof is not None and prof.airframe == "multicopter"
        lead = ENGAGE_LEAD_S if external_copter else 0.0
        self.node = OnboardNode(self.core, self.vehicle, self.port, sensor,
                                NodeOptions(prestream=c.prestream, engage_lead_s=lead))
        self.stats = CycleStats()
        self._stop = False
        self._stopping = False
        self._next_metrics_s = time.monotonic() + c.metrics_period_s
        self._metrics_path = self.log_dir / f"uav{c.system_id}_metrics.json"
        #: the core's trajectory rows go to disk at every metrics write (none kept: onboard/program/records.py)
        self._trajectory = TrajectoryLog(trajectory_path(self._metrics_path))

    # ------------------------------------------------------------ loop
    def request_stop(self, *_: object) -> None:
        """Ask the loop to end after the current iteration (signal-handler safe)."""
        if self._stopping:
            _log.warning("UAV %d: stop requested again during the shutdown; finishing it (hold, metrics)",
                         self.config.system_id)
        self._stop = True

    def run(self) -> int:
        """The loop, until stopped or ``duration_s`` after the start; returns the exit status."""
        old = [signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)]
        try:
            try:
                if self._replay is not None:
                    return self._run_replay(self._replay)
                while not self._stop and not self.step():
                    self._wait(0.01)
                return 0
            finally:
                self.shutdown()  # under our handlers: a second SIGTERM cannot cut it short
        finally:
            for s, h in zip((signal.SIGTERM, signal.SIGINT), old, strict=False):
                signal.signal(s, h)

    _deadline: float | None = None
    _rephased = False

    def step(self) -> bool:
        """One turn of the loop without waiting: a cycle if due, then the link; True when done."""
        dt = self.core.dt_s
        now = self.clock.now_s()
        if self._deadline is None:
            self._deadline = now
        if not self._rephased and self.core.t_start_s is not None:
            self._rephased = True  # the first flying cycle at mission time 0
            self._deadline = self.core.t_start_s if self.core.t_start_s > now else self._deadline
        if self._rephased and now < self._deadline - DEADLINE_TOL_S:
            self.node.engage_ahead(now)  # no cycle until the start: the mode switch ahead of it, when due
        if now >= self._deadline - DEADLINE_TOL_S:
            if now - self._deadline > 0.5 * dt:
                self.stats.late += 1
            self.stats.cycles += 1
            t_cpu = time.thread_time()
            cmd = self.node.cycle(now)
            if cmd.accel_enu_m_s2 is not None:
                self.stats.cpu_s.append(time.thread_time() - t_cpu)
            self._deadline += dt
            after = self.clock.now_s()
            if after > self._deadline:  # overran: skip the missed deadlines
                missed = int((after - self._deadline) / dt) + 1
                self.stats.skipped += missed
                self._deadline += missed * dt
            if self._done(after):
                return True
        self.node.service(self.clock.now_s())
        self._tlog.poll()
        period = self.config.metrics_period_s
        if period > 0 and time.monotonic() >= self._next_metrics_s:
            self._next_metrics_s = time.monotonic() + period
            self._write_metrics_safely()
        return False

    def _run_replay(self, replay: TlogReplay) -> int:
        """Fast time on the replay clock: until ``duration_s`` after the start or 2 s after the last frame."""
        clock = self.clock
        assert isinstance(clock, ManualClock)
        while not self._stop and not self.step():
            if replay.exhausted and clock.now_s() > replay.end_s + 2.0 and not self.config.duration_s:
                break
            if replay.exhausted and clock.now_s() > replay.end_s + 2.0 and self.core.t_start_s is None:
                break  # the recording never started the mission
            clock.advance(0.01)
        return 0

    def _wait(self, max_s: float) -> None:
        assert self._deadline is not None
        wait = min(max_s, (self._deadline - self.clock.now_s()) / self._speedup)
        fileno = getattr(self.port, "fileno", None)
        if wait > 0 and fileno is not None:
            select.select([fileno()], [], [], wait)

    def _done(self, now_s: float) -> bool:
        d = self.config.duration_s
        return d > 0 and self.core.t_start_s is not None and now_s - self.core.t_start_s >= d

    # ------------------------------------------------------------ exit
    def shutdown(self) -> None:
        """Write the metrics, hold the vehicle (not one in the operator's RTL / LAND), close everything, write the
        metrics again."""
        if self._stopping:
            return
        self._stopping = True
        self._tlog.flush()
        self._write_metrics_safely()  # before the hold's retries (seconds on a real autopilot)
        try:
            if self.core.vehicle_mode is None:  # an autopilot flying the operator's RTL / LAND is left to it
                self.vehicle.hold()
        except UavfError as exc:
            _log.warning("UAV %d: hold failed at shutdown: %s", self.config.system_id, exc)
        try:
            self.vehicle.close()
        finally:
            self.port.close()
            self._tlog.close()
            try:
                self.write_metrics()
            finally:
                self._trajectory.close()

    def _write_metrics_safely(self) -> None:
        try:
            self.write_metrics()
        except OSError as exc:  # a full disk must not end the flight
            _log.error("UAV %d: cannot write the metrics file: %s", self.config.system_id, exc.strerror or exc)

    def metrics(self) -> dict[str, Any]:
        """JSON-ready summary of the run (the core's, plus the loop's timing and memory)."""
        m = self.core.metrics()
        m.update(vehicle_backend=type(self.vehicle).__name__, cycles=self.stats.summary(), peak_rss_mb=_peak_rss_mb(),
                 t_start_s=self.core.t_start_s if self.core.t_start_s is None or math.isfinite(self.core.t_start_s) else None)
        return m

    def write_metrics(self) -> Path:
        """Write ``uav<ID>_metrics.json`` into the log directory (atomic replace)."""
        self._trajectory.drain(self.core.trajectory)  # the rows since the last write, to disk; none kept
        m = self.metrics()
        del m["trajectory"]
        m.update(self._trajectory.summary())
        m["link_port"] = self.port.status() if isinstance(self.port, ReconnectingLink) else None
        write_json_atomic(self._metrics_path, m)  # in the loop every metrics_period_s: no rows, a few kB
        return self._metrics_path



def _bringup(c: OnboardConfig) -> BringupSettings:
    return BringupSettings(
        autopilot=c.autopilot, profile=c.autopilot_profile, system_id=c.system_id, target_system=c.autopilot_system_id or None,
        origin_lat_deg=c.origin_lat_deg, origin_lon_deg=c.origin_lon_deg, origin_alt_m=c.origin_alt_m,
        ready_timeout_s=c.autopilot_timeout_s, takeoff_alt_m=c.takeoff_alt_m, arm_timeout_s=c.arm_timeout_s,
        takeoff_timeout_s=c.takeoff_timeout_s, vehicle_tlog=c.vehicle_tlog, prestream=c.prestream,
        check_params=c.check_params,
    )


def _peak_rss_mb() -> float:
    """Peak resident set size of this program, MB: ``VmHWM`` of /proc/self/status (``ru_maxrss`` survives exec)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def config_dict(c: OnboardConfig) -> dict[str, Any]:
    """The settings as a dict (for logs; the key file's path only, never its content)."""
    return asdict(c)

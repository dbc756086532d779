"""``uavf onboard``: the flight process of one UAV (paper Sec. IV-F: one PC-104 486 per UAV).

One thread, one loop, two clocks (both ``time.monotonic``):

* every ``dt_s`` (0.1 s, deadline-based: the next deadline is the previous one
  plus ``dt_s``; a late cycle is counted, missed cycles are skipped, never
  bunched) the **control cycle**: read the vehicle, combine its state with
  the neighbours' relayed states (extrapolated to now with their velocity),
  run the mode logic (safe/danger, GNN on the received graph), the
  controller (safe-mode reference + MPC) and send the acceleration;
  offer the own state to the ground (latest-wins); simulated sensor check
  for pop-up obstacles; 1 Hz HEARTBEAT and UAVF_LINK_STATUS;
* in between, the **ground link**: ``select`` on the serial port (at most
  10 ms), parse, verify signatures, hand map fragments to the
  :class:`~onboard.link.mapsync.MapReceiver` (applied atomically when
  complete and verified), gains to the
  :class:`~onboard.link.content.GainsAssembler`, neighbour states to the table,
  commands to :meth:`OnboardProcess.on_command`; then the byte scheduler's
  frames are written.

Heavy work stays on the ground: the visibility graphs arrive ready
(:func:`onboard.link.content.obstacle_map_from_ground_map`, no graph
construction), the safe-mode gains arrive as ``K_w, u_ff`` (no Riccati; the
onboard side only takes one 17 x 17 matrix exponential per gains version).
scipy is imported once, by OSQP's set-up of the MPC (``scipy.sparse``); the
loop never calls it.

The mission file (a scenario YAML) is the data stored on board: the fleet's
vehicle ids and initial states, the formation, limits, controller and
danger-mode settings.  With ``autopilot: direct`` the vehicle is the in-process
model :class:`onboard.autopilot.direct.DirectVehicle`; otherwise the MAVLink
adapter (:func:`onboard.autopilot.connect`).
"""

from __future__ import annotations

import json
import logging
import math
import select
import signal
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from onboard.danger.avoidance import Mode
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.errors import ConfigError, UavfError
from onboard.geometry.planar import distance_point_polygon
from onboard.link.codec import MavCodec
from onboard.link.keys import load_key
from onboard.link.mapcodec import GroundMap, MapFormatError, ObstacleDelta
from onboard.link.mapsync import MapApplied, MapReceiver, MapRejected
from onboard.link.scheduler import LinkScheduler
from onboard.link.tlog import TlogWriter
from onboard.link.transport import open_serial
from onboard.link.content import (
    GainsAssembler,
    ReceivedGains,
    closed_loop_transition,
    derive_obstacle_map,
    ground_map_from_obstacle_map,
    lanes_for_uav,
    obstacle_map_from_ground_map,
)

__all__ = ["OnboardConfig", "load_onboard_config", "OnboardProcess", "CycleStats", "MISSION_START", "MPC_PROFILES"]

_log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: Command that starts the mission: MAV_CMD_MISSION_START, param1 = delay before the start, s.
MISSION_START = mavlink.MAV_CMD_MISSION_START
#: A neighbour state older than this is reported stale (it is still extrapolated), s.
NEIGHBOUR_STALE_S = 1.0
#: Onboard MPC profiles: fields of :class:`onboard.control.mpc.MpcSettings` replaced in the mission
#: file's ``controller.mpc``.  ``486``: the QP that fits a 486 DX4-100 at 10 Hz in every
#: cycle, not only on average: horizon 8 steps (0.8 s), 8-sided polygons, at most 15 OSQP
#: iterations (an iterate stopped there is used when its constraint violation is at most
#: 0.1, inside the polygons' reserve), at most one rho update per solve
#: (bench/bench_onboard_footprint.py counts it and bounds the worst cycle; its cost in
#: tracking accuracy on paper_square / paper_obstacles is in docs/processes.md).
MPC_PROFILES: dict[str, dict[str, Any]] = {
    "mission": {},
    "486": {"horizon_steps": 8, "polygon_sides": 8, "max_iter": 15, "inexact_residual": 0.1, "rho_update_interval": 10},
}


@dataclass(frozen=True)
class OnboardConfig:
    """Settings of one onboard process (YAML keys are the field names).

    Attributes
    ----------
    serial_device:
        Ground-link serial port, e.g. ``/dev/ttyS0`` (a pty from ``uavf link`` in simulation).
    system_id:
        This UAV's MAVLink system id = its vehicle ``id`` in the mission file (1..254).
    mission_file:
        Scenario YAML stored on board (fleet, formation, limits, controller, danger settings).
    key_file:
        32-byte signing key shared with the ground station.
    baud:
        Serial line rate, bit/s.
    ground_system_id:
        The ground station's MAVLink system id.
    autopilot:
        ``direct`` (in-process vehicle model) or an adapter address (``udp:HOST:PORT``,
        ``tcp:HOST:PORT``, ``/dev/ttyUSB0:57600``, ...).
    autopilot_profile:
        Adapter profile (``px4-copter``, ``ardupilot-copter``, ``ardupilot-plane``, ``px4-plane``, ``mavsdk-px4``).
    autopilot_system_id:
        The autopilot's system id (0: from its first HEARTBEAT).
    autopilot_timeout_s:
        How long to wait for the autopilot at start, s.
    origin_lat_deg, origin_lon_deg, origin_alt_m:
        Geodetic origin of the mission's local ENU frame (deg, deg, m AMSL), given to the
        MAVLink adapter (default: the built-in vehicle's default origin).
    log_dir:
        Directory for ``uav<ID>.tlog`` (ground link) and ``uav<ID>_metrics.json``.
    duration_s:
        Stop this long after the mission start, s (0: run until SIGINT/SIGTERM).
    simulate_sensor:
        Detect the mission file's pop-up obstacles when within ``danger.sensor_range_m``
        (simulation; a real UAV would feed its sensor here).
    mpc_profile:
        ``mission`` (the mission file's ``controller.mpc``) or a name of :data:`MPC_PROFILES`
        (``486``: the reduced QP for the paper's PC-104 486).
    """

    serial_device: str
    system_id: int
    mission_file: str
    key_file: str
    baud: int = 115_200
    ground_system_id: int = 255
    autopilot: str = "direct"
    autopilot_profile: str = "px4-copter"
    autopilot_system_id: int = 0
    autopilot_timeout_s: float = 30.0
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    log_dir: str = "."
    duration_s: float = 0.0
    simulate_sensor: bool = True
    mpc_profile: str = "mission"

    def __post_init__(self) -> None:
        from onboard.settings import SettingError

        if self.mpc_profile not in MPC_PROFILES:
            raise SettingError("mpc_profile", f"must be one of {sorted(MPC_PROFILES)}, got {self.mpc_profile!r}")
        if not 1 <= self.system_id <= 254:
            raise SettingError("system_id", f"must be 1..254, got {self.system_id}")
        if not 1 <= self.ground_system_id <= 255:
            raise SettingError("ground_system_id", f"must be 1..255, got {self.ground_system_id}")
        if self.baud <= 0:
            raise SettingError("baud", f"must be > 0 bit/s, got {self.baud}")
        if not (-90.0 <= self.origin_lat_deg <= 90.0 and -180.0 <= self.origin_lon_deg <= 180.0):
            raise SettingError("origin_lat_deg", f"origin ({self.origin_lat_deg}, {self.origin_lon_deg}) deg is not a position")
        if self.duration_s < 0 or self.autopilot_timeout_s <= 0:
            raise SettingError("duration_s", "duration_s must be >= 0 and autopilot_timeout_s > 0")


def load_onboard_config(path: str | None, overrides: dict[str, Any]) -> OnboardConfig:
    """Read an onboard YAML config (optional) and apply command-line ``overrides`` (None values ignored).

    Relative paths in the file are taken relative to the file's directory.
    """
    from onboard.mission.loader import build

    data: dict[str, Any] = {}
    source = "command line"
    if path is not None:
        source = str(path)
        data = _read_yaml(Path(path))
        base = Path(path).resolve().parent
        for key in ("mission_file", "key_file", "log_dir"):
            if isinstance(data.get(key), str) and not Path(data[key]).is_absolute():
                data[key] = str(base / data[key])
        if isinstance(data.get("serial_device"), str) is False and "serial_device" in data:
            raise ConfigError(source, "serial_device", "expected a device path")
    data.update({k: v for k, v in overrides.items() if v is not None})
    return build(OnboardConfig, data, source)


def _read_yaml(p: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(p), "", "no such file") from None
    except yaml.YAMLError as exc:
        raise ConfigError(str(p), "", f"not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(str(p), "", "expected a mapping of settings")
    return data


@dataclass
class CycleStats:
    """Timing of the control cycles.

    Attributes
    ----------
    cycles:
        Control cycles run.
    late:
        Cycles started more than half a period after their deadline.
    skipped:
        Deadlines skipped because a cycle overran.
    cpu_s:
        Thread CPU time of each flying cycle, s.
    """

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


@dataclass
class _Neighbour:
    t_s: float  # mission time of the state at its source
    state: FloatArray  # [p, v] (dim 2 or 3 trimmed to the mission dimension)
    rx_mono_s: float


class OnboardProcess:
    """One UAV's flight process (see the module docstring for the loop).

    Parameters
    ----------
    config:
        Validated settings.
    vehicle:
        A vehicle backend to use instead of the one ``config.autopilot`` names (tests).
    """

    def __init__(self, config: OnboardConfig, vehicle: Any | None = None) -> None:
        from onboard.mission.schema import load_scenario

        self.config = config
        self.mission = load_scenario(config.mission_file)
        ids = [v.id for v in self.mission.vehicles]
        if config.system_id not in ids:
            raise ConfigError(config.mission_file, "vehicles", f"no vehicle with id {config.system_id} (system_id); ids are {ids}")
        self.index = ids.index(config.system_id)
        self.ids = ids
        self.n = len(ids)
        self.dim = self.mission.dimension
        self.dt_s = self.mission.controller.dt_s
        #: The MPC settings flown: the mission's, with the profile's fields replaced.
        self.mpc_settings = replace(self.mission.controller.mpc, **MPC_PROFILES[config.mpc_profile])
        key = load_key(config.key_file)
        self.log_dir = Path(config.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.port = open_serial(config.serial_device, config.baud)
        self._tlog = TlogWriter(self.log_dir / f"uav{config.system_id}.tlog")
        self.codec = MavCodec(config.system_id, 191, key, link_id=config.system_id, tlog=self._tlog)
        self.sched = LinkScheduler(self.codec.encode)
        self._worlds: dict[int, Any] = {}
        self.lanes = lanes_for_uav(self.index)
        self.maps = MapReceiver(validator=self._validate_map, deriver=self._derive_map)
        self.sched.add_source(self.maps.next_message)
        nd = self.n * self.dim
        self.gains = GainsAssembler((nd, 2 * nd, nd))
        self.world: Any | None = None  # ObstacleMap received from the ground (verified)
        #: obstacles this UAV detected itself and flies around at once, until the ground's map holds them
        self._own_pending: list[Any] = []
        self._flown: tuple[int, int, Any] | None = None
        self.controller: Any | None = None
        self.gains_version = 0
        self.modes: Any | None = None  # built with the first map that has obstacles
        init = self.mission.initial_states()[self.index]
        self._init_state = init
        self.vehicle = vehicle if vehicle is not None else self._open_vehicle(init)
        self.neighbours: dict[int, _Neighbour] = {}
        self.t_start_mono: float | None = None
        self.forced_mode = mavlink.UAVF_FLIGHT_MODE_AUTO
        self.mode_name = "idle"
        self.stats = CycleStats()
        self._stop = False
        self._released = False
        self._last_state_t = -math.inf
        self._last_status_s = -math.inf
        self._hidden: list[tuple[str, Any]] = []
        if config.simulate_sensor:
            polys = self.mission.obstacle_polygons()
            self._hidden = [(o.id, p) for p, o in zip(polys, self.mission.obstacles) if o.popup]
        #: bounding circle (centre x, y, radius; m) of each hidden obstacle: the per-cycle sensor test is
        #: one distance unless the UAV is near enough for the exact polygon distance
        self._hidden_circles: dict[str, tuple[float, float, float]] = {}
        for oid, poly in self._hidden:
            c = poly.vertices_m.mean(axis=0)
            self._hidden_circles[oid] = (float(c[0]), float(c[1]), float(np.max(np.hypot(*(poly.vertices_m - c).T))))
        self._reports: list[dict[str, Any]] = []  # obstacle reports: {poly, id, t_s, map_version, last_tx}
        self._report_seq = 0
        self.trajectory: list[list[float]] = []
        self.events: list[dict[str, Any]] = []
        self.mpc_fallbacks = 0
        #: cycles whose QP stopped at max_iter and whose iterate was flown (MpcSettings.inexact_residual)
        self.mpc_inexact = 0
        self.stale_neighbour_cycles = 0

    # ------------------------------------------------------------ set-up
    def _open_vehicle(self, init: FloatArray) -> Any:
        c = self.config
        if c.autopilot == "direct":
            from onboard.autopilot.direct import DirectVehicle

            return DirectVehicle(init[: self.dim], init[self.dim :], self.mission.limits.accel_max_m_s2)
        from onboard.autopilot import GeoOrigin, connect

        link = connect(
            c.autopilot, c.autopilot_profile, target_system=c.autopilot_system_id or None,
            origin=GeoOrigin(c.origin_lat_deg, c.origin_lon_deg, c.origin_alt_m),
            name=f"uav{c.system_id}", connect_timeout_s=c.autopilot_timeout_s,
        )
        link.wait_ready(c.autopilot_timeout_s)
        return link

    def _make_modes(self) -> Any:
        """The fleet-wide mode logic, configured exactly as ``uavf sim`` (``sitl_scenarios/fasttime/simulator.py``) does.

        Every UAV runs the fleet-wide decision on the relayed states, but plans
        only its own path (``planned``): the other UAVs' paths do not enter its
        command, and their lanes' graphs are not on board.
        """
        from onboard.danger.modes import ModeManager

        dz, lim, mission = self.mission.danger, self.mission.limits, self.mission
        f = mission.formation_model()
        speeds = np.full(self.n, f.speed_m_s)
        courses = np.tile(f.velocity_enu_m_s() / f.speed_m_s, (self.n, 1))
        priorities = [v.priority if v.priority is not None else i + 1 for i, v in enumerate(mission.vehicles)]
        return ModeManager(
            self.n, courses, speeds, self.dt_s, self.mpc_settings.horizon_steps,
            dz.turn_accel_fraction * lim.accel_max_m_s2, dz, dz.planner, groups=[0] * self.n, priorities=priorities,
            slow_speed_m_s=max(lim.speed_min_m_s + 1.0, 0.8 * float(speeds.min())), planned=[self.index],
        )

    def _derive_map(self, current: GroundMap, d: ObstacleDelta) -> GroundMap:
        """MapReceiver hook: add the ground's new raw obstacles to our lanes' graphs (incremental)."""
        from onboard.geometry.planar import ConvexPolygon

        world = self._worlds.get(current.version)
        if world is None and self.world is not None and self.world.version == current.version:
            world = self.world
        if world is None:
            raise MapFormatError(f"no derived world for map v{current.version}")
        dz = self.mission.danger
        new_world = derive_obstacle_map(world, tuple(ConvexPolygon(p) for p in d.add_polygons), dz, dz.buffer_m,
                                        self.lanes, d.new_version)
        self._worlds[d.new_version] = new_world
        return ground_map_from_obstacle_map(new_world, d.new_version, self.lanes)

    def _validate_map(self, m: GroundMap) -> None:
        """MapReceiver hook: the content must rebuild into an ObstacleMap (else rejected, old map kept)."""
        dz = self.mission.danger
        try:
            world = obstacle_map_from_ground_map(m, dz, dz.buffer_m, self.n)
        except MapFormatError:
            raise
        except (UavfError, ValueError) as exc:
            raise MapFormatError(f"map v{m.version}: {exc}") from None
        self._worlds[m.version] = world

    def _apply_gains(self, g: ReceivedGains) -> None:
        from onboard.control.controller import FlightController
        from onboard.control.lqr import SafeModeGains

        phi, gamma = closed_loop_transition(g.k_w, g.u_ff, self.n, self.dim, self.dt_s)
        gains = SafeModeGains(g.k_w, g.u_ff, phi, gamma, self.dt_s, self.n, self.dim)
        ctl = FlightController(
            self.index, gains, self.mission.limits, self.mpc_settings,
            obstacle_constraints=bool(self.mission.obstacles) or not self.mission.in_formation,
        )
        ctl.setup()  # builds OSQP's QP (imports scipy.sparse once)
        self.controller = ctl
        self.gains_version = g.version
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"gains v{g.version} applied")

    # ------------------------------------------------------------ messages
    def _statustext(self, severity: int, text: str) -> None:
        _log.info("UAV %d: %s", self.config.system_id, text)
        self.events.append({"t_mono_s": time.monotonic(), "text": text})
        self.sched.submit(self.codec.mav.statustext_encode(severity, text.encode()[:50]))

    def on_message(self, msg: Any, now_s: float) -> None:
        """Dispatch one accepted ground-link message."""
        mid = msg.get_msgId()
        if msg.get_srcSystem() != self.config.ground_system_id:
            return
        if mid in (mavlink.MAVLINK_MSG_ID_UAVF_MAP_ANNOUNCE, mavlink.MAVLINK_MSG_ID_UAVF_MAP_FRAGMENT):
            if getattr(msg, "target_system", self.config.system_id) not in (0, self.config.system_id):
                return
            for ev in self.maps.on_message(msg, now_s):
                if isinstance(ev, MapApplied):
                    self.world = self._worlds.get(ev.map.version) or obstacle_map_from_ground_map(
                        ev.map, self.mission.danger, self.mission.danger.buffer_m, self.n)
                    self._worlds = {ev.map.version: self.world}
                    kind = "delta" if ev.kind else "full"
                    self._statustext(mavlink.MAV_SEVERITY_INFO, f"map v{ev.map.version} applied ({kind}, {ev.blob_bytes} B)")
                elif isinstance(ev, MapRejected):
                    self._statustext(mavlink.MAV_SEVERITY_WARNING, f"map v{ev.version} rejected: {ev.reason}"[:50])
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_GAINS:
            if msg.target_system not in (0, self.config.system_id):
                return
            g = self.gains.on_message(msg)
            if g is not None:
                try:
                    self._apply_gains(g)
                except (ValueError, UavfError) as exc:
                    self._statustext(mavlink.MAV_SEVERITY_WARNING, f"gains v{g.version} rejected: {exc}"[:50])
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU:
            src = int(msg.source_system)
            if src != self.config.system_id and src in self.ids:
                v = np.array([msg.x_m, msg.y_m, msg.z_m, msg.vx_m_s, msg.vy_m_s, msg.vz_m_s], dtype=float)
                if np.all(np.isfinite(v)):
                    state = np.concatenate([v[: self.dim], v[3 : 3 + self.dim]])
                    self.neighbours[src] = _Neighbour(msg.time_boot_ms / 1000.0, state, now_s)
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
            if msg.target_system in (0, self.config.system_id):
                result = self.on_command(msg, now_s)
                self.sched.submit(self.codec.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                self.sched.submit(self.codec.mav.timesync_encode(time.monotonic_ns(), msg.ts1))

    def on_command(self, msg: Any, now_s: float) -> int:
        """Operator / ground-station command; returns the MAV_RESULT."""
        if msg.command == MISSION_START:
            if self.controller is None:
                return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)  # no gains yet
            if self.t_start_mono is None:
                delay = float(msg.param1) if math.isfinite(msg.param1) and 0 <= msg.param1 < 60 else 0.0
                self.t_start_mono = now_s + delay
                _log.info("UAV %d: mission starts in %.2f s", self.config.system_id, delay)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if msg.command == mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE:
            mode = int(msg.param1)
            if mode in (mavlink.UAVF_FLIGHT_MODE_AUTO, mavlink.UAVF_FLIGHT_MODE_SAFE, mavlink.UAVF_FLIGHT_MODE_HOLD):
                self.forced_mode = mode
                if mode == mavlink.UAVF_FLIGHT_MODE_HOLD:
                    self.vehicle.hold()
                self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"flight mode {mavlink.enums['UAVF_FLIGHT_MODE'][mode].name[17:]}")
                return int(mavlink.MAV_RESULT_ACCEPTED)
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    # ------------------------------------------------------------ loop
    def request_stop(self, *_: object) -> None:
        """Ask the loop to end after the current iteration (signal-handler safe)."""
        self._stop = True

    def service_link(self, now_s: float) -> None:
        """Read, parse and dispatch what arrived; write what the scheduler releases."""
        for _ in range(16):
            data = self.port.read(4096)
            if not data:
                break
            for msg in self.codec.feed(data):
                self.on_message(msg, now_s)
        for frame in self.sched.poll(now_s):
            self.port.write(frame)

    def run(self) -> int:
        """The loop, until stopped or ``duration_s`` after the start; returns the exit status."""
        old = [signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)]
        try:
            self._statustext(mavlink.MAV_SEVERITY_INFO, f"onboard UAV {self.config.system_id} up")
            deadline = time.monotonic()
            while not self._stop:
                now = time.monotonic()
                if now >= deadline:
                    if now - deadline > 0.5 * self.dt_s:
                        self.stats.late += 1
                    self.cycle(now)
                    deadline += self.dt_s
                    after = time.monotonic()
                    if after > deadline:  # overran: skip the missed deadlines
                        missed = int((after - deadline) / self.dt_s) + 1
                        self.stats.skipped += missed
                        deadline += missed * self.dt_s
                    if self._done(after):
                        break
                self.service_link(time.monotonic())
                wait = min(0.01, deadline - time.monotonic())
                if wait > 0:
                    select.select([self.port.fileno()], [], [], wait)
            return 0
        finally:
            for s, h in zip((signal.SIGTERM, signal.SIGINT), old):
                signal.signal(s, h)
            self.shutdown()

    def _done(self, now_s: float) -> bool:
        d = self.config.duration_s
        return d > 0 and self.t_start_mono is not None and now_s - self.t_start_mono >= d

    def mission_time_s(self, now_s: float) -> float | None:
        """Seconds since the mission start (None before it)."""
        return None if self.t_start_mono is None or now_s < self.t_start_mono else now_s - self.t_start_mono

    def fleet_state(self, own: FloatArray, t_s: float) -> FloatArray | None:
        """``(N, 2dim)`` fleet state now: own state + neighbours extrapolated to ``t_s`` (None if one is unknown)."""
        fleet = np.empty((self.n, 2 * self.dim))
        d = self.dim
        stale = False
        for j, sid in enumerate(self.ids):
            if j == self.index:
                fleet[j] = own
                continue
            nb = self.neighbours.get(sid)
            if nb is None:
                return None
            age = t_s - nb.t_s
            stale |= age > NEIGHBOUR_STALE_S
            fleet[j, :d] = nb.state[:d] + nb.state[d:] * max(0.0, min(age, NEIGHBOUR_STALE_S))
            fleet[j, d:] = nb.state[d:]
        if stale:
            self.stale_neighbour_cycles += 1
        return fleet

    def cycle(self, now_s: float) -> None:
        """One control cycle (see the module docstring)."""
        self.stats.cycles += 1
        t_cpu = time.thread_time()
        t = self.mission_time_s(now_s)
        if now_s - self._last_status_s >= 1.0:
            self._last_status_s = now_s
            self._send_status()
        if t is None:
            if self.t_start_mono is None:
                self._offer_state(self._init_state, 0.0)  # so the ground sees us before the start
            return
        if not self._released and self.forced_mode != mavlink.UAVF_FLIGHT_MODE_HOLD:
            self._released = True
            self.vehicle.start_offboard()
        st = self.vehicle.state()
        own = np.concatenate([st.position_enu_m[: self.dim], st.velocity_enu_m_s[: self.dim]])
        # the state's own time (a descheduled process must not stamp an old state with a new time)
        assert self.t_start_mono is not None
        t = max(0.0, min(t, st.t_position_s - self.t_start_mono)) if math.isfinite(st.t_position_s) else t
        if t > self._last_state_t:  # else no new position since the last cycle (slow autopilot telemetry)
            self._last_state_t = t
            self._offer_state(own, t)
        self._sense(own[: self.dim], t)
        if self.controller is None or self.forced_mode == mavlink.UAVF_FLIGHT_MODE_HOLD:
            return
        fleet = self.fleet_state(own, t)
        accel = np.zeros(self.dim)
        solved = True
        iters = 0
        mode = "safe"
        if fleet is not None:
            world = self._world_in_use()
            path = None
            keep_out: tuple[Any, ...] = world.keep_out if world is not None else ()
            if world is not None and self.mission.obstacles and self.forced_mode == mavlink.UAVF_FLIGHT_MODE_AUTO:
                if self.modes is None:
                    self.modes = self._make_modes()
                d = self.dim
                self.modes.step(fleet[:, :2], t, world, fleet[:, d : d + 2])
                mode = "danger" if self.modes.modes()[self.index] is Mode.DANGER else "safe"
                path = self.modes.paths()[self.index]
            out = self.controller.step(fleet, t, path, keep_out)
            accel, solved, iters = out.accel_m_s2, bool(out.mpc.solved), int(out.mpc.iterations)
            if not solved:
                self.mpc_fallbacks += 1
            self.mpc_inexact += int(out.mpc.inexact)
            self.vehicle.send_acceleration(accel, t)
        else:
            mode = "waiting"
        if mode != self.mode_name:
            self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"t={t:.1f}s mode {mode}")
            self.mode_name = mode
        self.stats.cpu_s.append(time.thread_time() - t_cpu)
        self.trajectory.append([t, *own.tolist(), *np.asarray(accel).tolist(), float(mode == "danger"), float(solved), float(iters)])

    def _offer_state(self, own: FloatArray, t_s: float) -> None:
        d = self.dim
        p = np.zeros(3)
        v = np.zeros(3)
        p[:d], v[:d] = own[:d], own[d:]
        self.sched.offer(
            self.codec.mav.uavf_state_enu_encode(int(round(t_s * 1000)), self.config.system_id, *p.tolist(), *v.tolist()),
            source=self.config.system_id,
        )

    def _send_status(self) -> None:
        c = self.codec.counters
        fm = {"safe": mavlink.UAVF_FLIGHT_MODE_SAFE, "danger": mavlink.UAVF_FLIGHT_MODE_DANGER}.get(self.mode_name, mavlink.UAVF_FLIGHT_MODE_AUTO)
        if self.forced_mode == mavlink.UAVF_FLIGHT_MODE_HOLD:
            fm = mavlink.UAVF_FLIGHT_MODE_HOLD
        self.sched.offer(self.codec.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE if self.t_start_mono is not None else mavlink.MAV_STATE_STANDBY))
        self.sched.offer(self.codec.mav.uavf_link_status_encode(
            self.maps.current_version, self.gains_version, c.bad_crc & 0xFFFF, c.security_rejects & 0xFFFF,
            (self.maps.counters.rejected + self.gains.rejected) & 0xFFFF, fm))
        # obstacle reports are repeated until the map holds them
        for r in self._reports:
            if not r["in_map"] and self._map_holds(r["poly"]):
                r["in_map"] = True
            if not r["in_map"] and time.monotonic() - r["last_tx"] >= 1.0:
                self._send_report(r)

    # ------------------------------------------------------------ sensing
    def _sense(self, pos: FloatArray, t_s: float) -> None:
        """Simulated sensor: a hidden obstacle within range is detected and reported to the ground."""
        if not self._hidden:
            return
        rng = self.mission.danger.sensor_range_m
        x, y = float(pos[0]), float(pos[1])
        for j in range(len(self._hidden) - 1, -1, -1):
            oid, poly = self._hidden[j]
            cx, cy, radius = self._hidden_circles[oid]
            if math.hypot(x - cx, y - cy) - radius > rng:  # bounding circle out of range: cannot be seen
                continue
            if distance_point_polygon(pos[:2], poly) <= rng:
                del self._hidden[j]
                if self._map_holds(poly.vertices_m):
                    _log.info("UAV %d: obstacle %s in sensor range, already in map v%d", self.config.system_id, oid,
                              self.maps.current_version)
                    continue
                self._report_seq += 1
                r = {"id": oid, "seq": self._report_seq, "poly": poly.vertices_m.copy(), "t_s": t_s,
                     "map_version": self.maps.current_version, "last_tx": 0.0, "in_map": False}
                self._reports.append(r)
                self._own_pending.append(poly)  # fly around it now, not after the ground's round trip
                self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"obstacle {oid} detected at t={t_s:.1f}s")
                self._send_report(r)

    def _world_in_use(self) -> Any | None:
        """The map to fly on: the ground's map plus the obstacles this UAV detected itself.

        The issue's onboard process "only adds its own node and any obstacle it
        detects itself": an own detection is added to the own lanes' graphs at
        once (incrementally), instead of waiting a ground round trip, and
        dropped from the local additions once the ground's verified map holds
        it.  Other UAVs learn of it through the ground.
        """
        if self.world is None:
            return None
        if self._own_pending:
            self._own_pending = [p for p in self._own_pending if not self._map_holds(p.vertices_m)]
        if not self._own_pending:
            return self.world
        key = (self.world.version, len(self._own_pending))
        if self._flown is None or self._flown[:2] != key:
            dz = self.mission.danger
            local = derive_obstacle_map(self.world, tuple(self._own_pending), dz, dz.buffer_m, self.lanes,
                                        self.world.version + 100000 + len(self._own_pending))
            self._flown = (key[0], key[1], local)
        return self._flown[2]

    def _map_holds(self, corners_m: FloatArray, tol_m: float = 10.0) -> bool:
        """Whether the map in use has an obstacle whose centroid is within ``tol_m`` of these corners' (m)."""
        if self.world is None or not self.world.obstacles:
            return False
        c = np.asarray(corners_m, dtype=float).mean(axis=0)
        return any(float(np.hypot(*(o.vertices_m.mean(axis=0) - c))) < tol_m for o in self.world.obstacles)

    def _send_report(self, r: dict[str, Any]) -> None:
        v = np.asarray(r["poly"], dtype=float)[:8]
        xs = v[:, 0].tolist() + [0.0] * (8 - len(v))
        ys = v[:, 1].tolist() + [0.0] * (8 - len(v))
        r["last_tx"] = time.monotonic()
        self.sched.submit(self.codec.mav.uavf_obstacle_report_encode(int(r["t_s"] * 1000), r["seq"], len(v), xs, ys))

    # ------------------------------------------------------------ exit
    def shutdown(self) -> None:
        """Hold the vehicle, flush the link, close everything, write the metrics file."""
        try:
            self.vehicle.hold()
        except UavfError as exc:
            _log.warning("UAV %d: hold failed at shutdown: %s", self.config.system_id, exc)
        try:
            self.vehicle.close()
        finally:
            self.port.close()
            self._tlog.close()
            self.write_metrics()

    def metrics(self) -> dict[str, Any]:
        """JSON-ready summary of the run."""
        return {
            "system_id": self.config.system_id,
            "index": self.index,
            "mission": self.mission.name,
            "map_version": self.maps.current_version,
            "gains_version": self.gains_version,
            "mpc_profile": self.config.mpc_profile,
            "mpc_horizon_steps": self.mpc_settings.horizon_steps,
            "mpc_polygon_sides": self.mpc_settings.polygon_sides,
            "cycles": self.stats.summary(),
            "peak_rss_mb": _peak_rss_mb(),
            "mpc_fallbacks": self.mpc_fallbacks,
            "mpc_inexact": self.mpc_inexact,
            "stale_neighbour_cycles": self.stale_neighbour_cycles,
            "link": self.codec.counters.as_dict(),
            "map_receiver": self.maps.counters.as_dict(),
            "gains_rejected": self.gains.rejected,
            "scheduler_bytes_by_type": dict(self.sched.counters.bytes_by_type),
            "reports": [{"id": r["id"], "seq": r["seq"], "t_s": r["t_s"]} for r in self._reports],
            "events": self.events,
            "trajectory_columns": ["t_s"] + [f"x{i}" for i in range(2 * self.dim)] + [f"a{i}" for i in range(self.dim)] + ["danger", "mpc_solved", "mpc_iterations"],
            "trajectory": self.trajectory,
        }

    def write_metrics(self) -> Path:
        """Write ``uav<ID>_metrics.json`` into the log directory."""
        p = self.log_dir / f"uav{self.config.system_id}_metrics.json"
        p.write_text(json.dumps(self.metrics()))
        return p


def _peak_rss_mb() -> float:
    """Peak resident set size of this program, MB: ``VmHWM`` of /proc/self/status (kB).

    Not ``ru_maxrss``: Linux keeps that across ``execve``, so a process
    started by a large parent (fork, then exec) reports the parent's size at
    the fork; ``VmHWM`` belongs to the address space, which exec replaces.
    ``ru_maxrss`` only where /proc is missing.
    """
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

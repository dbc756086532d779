"""The autonomy core of one UAV: everything the onboard program decides, without I/O or a clock.

Time ``t_s`` (seconds on the driver's monotonic clock: the real clock in
``uavf onboard``, the simulated one in ``uavf sim``) is passed into every
call.  The core's inputs and outputs:

* ``receive(data, t_s)``: bytes from the ground link (parsed, verified and
  dispatched by :meth:`AutonomyCore.on_ground_message`: map fragments, gains,
  neighbour states, operator commands, TIMESYNC);
* ``on_detection(polygon, t_s)``: an obstacle the UAV's sensor sees (a
  simulated sensor in simulation, :class:`onboard.core.sensor.SimulatedSensor`);
* ``step(state, t_s) -> Command``: one control cycle on the vehicle's state:
  own state offered to the ground (latest-wins), fleet state from the relayed
  neighbours (extrapolated to now), the mode logic (safe/danger, GNN on the
  received graph) and the controller (safe-mode reference + MPC); 1 Hz
  HEARTBEAT, UAVF_LINK_STATUS and repeated obstacle reports;
* ``transmit(t_s) -> frames``: what the link scheduler releases now.

The same core runs in ``uavf onboard`` (behind a serial port and the MAVLink
adapter), in ``uavf sim`` (behind the in-memory link model and vehicle models)
and in the tests.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.control.controller import FlightController
from onboard.control.lqr import SafeModeGains
from onboard.control.mpc import MpcSettings
from onboard.control.safety import SafetyFilter
from onboard.core.identity import holds_obstacle
from onboard.danger.avoidance import GuidanceReference, LoiterReference, Mode
from onboard.danger.modes import ModeManager, ObstacleMap, PlanEvent
from onboard.danger.modes3d import CuboidMap, ModeManager3d, build_cuboid_map
from onboard.errors import UavfError
from onboard.geometry.planar import ConvexPolygon
from onboard.link.codec import MavCodec
from onboard.link.content import (
    GainsAssembler,
    ReceivedGains,
    closed_loop_transition,
    derive_obstacle_map,
    ground_map_from_obstacle_map,
    lanes_for_uav,
    obstacle_map_from_ground_map,
)
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.mapcodec import GroundMap, MapFormatError, ObstacleDelta
from onboard.link.mapsync import MapApplied, MapReceiver, MapRejected, ReceiverSettings
from onboard.mission.schema import Scenario
from onboard.planning.planner3d import Planner3dSettings
from onboard.ports import VehicleState
from onboard.settings import SettingError

__all__ = ["AutonomyCore", "Command", "MPC_PROFILES", "SAFETY_PROFILES", "MISSION_START",
           "OWN_MAP_VERSION_OFFSET", "NEIGHBOUR_STALE_S", "NEIGHBOUR_LOST_S",
           "AUTOPILOT_STALE_S", "GROUND_LOST_S", "LOOP_STALL_S", "MAX_ELAPSED_S", "trajectory_columns",
           "make_mode_manager", "fleet_courses", "priorities", "slow_speed"]

_log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: Command that starts the mission: MAV_CMD_MISSION_START, param1 = delay before the start, s.
MISSION_START = mavlink.MAV_CMD_MISSION_START
#: A UAV flying on its own detections before the ground's map holds them numbers that local map
#: ``ground version + OWN_MAP_VERSION_OFFSET + detections`` (plan events and reports tell them apart).
OWN_MAP_VERSION_OFFSET = 100000
#: UAVF_PLAN: a plan is sent at most this often (s), with at most this many waypoints.
PLAN_PERIOD_S = 2.0
PLAN_WAYPOINTS_MAX = 16
#: A neighbour state older than this is reported stale (it is still extrapolated), s.
NEIGHBOUR_STALE_S = 1.0
#: A neighbour whose newest state is older than this (mission time) is lost: it no longer counts as a
#: formation reference; its slot is kept, filled by a virtual member (:meth:`AutonomyCore.fleet_state`), s.
NEIGHBOUR_LOST_S = 2.0
#: The autopilot's telemetry older than this puts the UAV in its failsafe (the autopilot's hold), s.
AUTOPILOT_STALE_S = 1.0
#: Nothing accepted from the ground for this long: the ground link is reported lost (an event), s.
GROUND_LOST_S = 3.0
#: Two flying control cycles further apart than this: the loop stalled (an event), s.
LOOP_STALL_S = 0.5
#: An MPC plan whose obstacle slack exceeds this entered a buffer (counted: mpc_slack_steps), m.
MPC_SLACK_TOL_M = 0.01
#: The largest mission time already elapsed a (rejoin) MISSION_START may carry (param2), s.
MAX_ELAPSED_S = 1e6
#: Onboard MPC profiles: fields of :class:`onboard.control.mpc.MpcSettings` replaced in the mission
#: file's ``controller.mpc``.  ``486``: the QP that fits a 486 DX4-100 at 10 Hz in every
#: cycle, not only on average: horizon 8 steps (0.8 s), 8-sided polygons, at most 15 OSQP
#: iterations (an iterate stopped there is used when its constraint violation is at most
#: 0.1, inside the polygons' reserve), at most one rho update per solve
#: (bench/bench_onboard_footprint.py counts it and bounds the worst cycle; its cost in
#: tracking accuracy on paper_square / paper_obstacles is in docs/processes.md).
MPC_PROFILES: dict[str, dict[str, Any]] = {
    "mission": {},
    "486": {"horizon_steps": 8, "polygon_sides": 8, "max_iter": 15, "inexact_residual": 0.1, "rho_update_interval": 10,
            "solver": "osqp"},
}


#: The safety filter's settings each profile replaces (docs/safety.md): on the 486 one re-linearisation,
#: pair escapes checked at 1 s instants (exact closest approach between them), a capped QP.
SAFETY_PROFILES: dict[str, dict[str, Any]] = {
    "mission": {},
    "486": {"iterations": 1, "backup_samples": 5, "qp_iter_limit": 12, "spiral_escapes": False, "ahead_escape": False,
            "searched_escape": False},
}


def trajectory_columns(dim: int) -> list[str]:
    """Names of a trajectory row (see :attr:`AutonomyCore.trajectory`)."""
    return (["t_s"] + [f"x{i}" for i in range(2 * dim)] + [f"a{i}" for i in range(dim)]
            + ["danger", "mpc_solved", "mpc_iterations"])



@dataclass(frozen=True)
class Command:
    """What one control cycle asks of the vehicle.

    Attributes
    ----------
    accel_enu_m_s2:
        Acceleration to command, ENU m/s² (``dim`` components), or None: command nothing.
    mission_time_s:
        Mission time of the state the command was computed from, s.
    start:
        Enter the guided/offboard mode first (once, at the mission start).
    hold:
        Leave the stream for the autopilot's hold (operator HOLD).
    vehicle_mode:
        ``rtl`` or ``land``: leave the stream for the autopilot's return to launch / landing
        (:meth:`onboard.ports.Vehicle.return_to_launch` / ``land``), then report the outcome with
        :meth:`AutonomyCore.vehicle_mode_result`; None: nothing to do.
    """

    accel_enu_m_s2: FloatArray | None = None
    start: bool = False
    hold: bool = False
    mission_time_s: float = 0.0
    vehicle_mode: str | None = None


@dataclass
class _Neighbour:
    t_s: float  # mission time of the state at its source
    state: FloatArray  # [p, v] (trimmed to the mission dimension)
    accel: FloatArray  # acceleration it commanded from t_s on (zeros: none or unknown)


@dataclass
class _Report:
    id: str
    seq: int
    poly: FloatArray
    t_s: float
    map_version: int
    last_tx_s: float = -math.inf
    in_map: bool = False


@dataclass
class CoreCounters:
    """What the core counts (for the metrics file)."""

    mpc_fallbacks: int = 0
    #: cycles whose QP stopped at max_iter and whose iterate was flown (MpcSettings.inexact_residual)
    mpc_inexact: int = 0
    stale_neighbour_cycles: int = 0
    #: relayed neighbour states dropped because not newer than the one held (per-neighbour monotonic time)
    neighbour_states_dropped: int = 0
    #: cycles in which at least one neighbour was lost (filled by its virtual slot member)
    lost_neighbour_cycles: int = 0
    #: cycles spent in the autopilot-telemetry failsafe
    autopilot_stale_cycles: int = 0
    #: holds the autopilot did not confirm (OnboardNode: the error is reported, the loop goes on)
    hold_failures: int = 0
    #: flying cycles that came more than LOOP_STALL_S after the previous one
    loop_stalls: int = 0
    #: solved MPC steps whose plan needed an obstacle slack above MPC_SLACK_TOL_M (entered a buffer), and the largest
    mpc_slack_steps: int = 0
    mpc_slack_max_m: float = 0.0
    #: re-entries of a stream the watchdog or the autopilot's offboard-loss failsafe stopped (OnboardNode)
    stream_reengagements: int = 0
    #: cycles whose MPC command the safety filter changed / in which no command kept every barrier
    safety_interventions: int = 0
    safety_slack_steps: int = 0
    fallback_reasons: dict[str, int] = field(default_factory=dict)


def fleet_courses(mission: Scenario) -> tuple[FloatArray, FloatArray, list[int]]:
    """Speeds, unit course vectors and danger-mode groups of the fleet, as the mission defines them.

    In formation: the formation's speed and course, one group.  ``formation.shape: none``: each
    UAV's initial velocity, each UAV its own group.
    """
    n, d = mission.n_vehicles, mission.dimension
    if mission.in_formation:
        f = mission.formation_model()
        speeds = np.full(n, f.speed_m_s)
        return speeds, np.tile(f.velocity_enu_m_s() / f.speed_m_s, (n, 1)), [0] * n
    init = mission.initial_states()
    speeds = np.linalg.norm(init[:, d:], axis=1)
    return speeds, init[:, d:] / speeds[:, None], list(range(n))


def priorities(mission: Scenario) -> list[int]:
    """Each UAV's priority index (the file's, default its position in the fleet, 1-based)."""
    return [v.priority if v.priority is not None else i + 1 for i, v in enumerate(mission.vehicles)]


def slow_speed(mission: Scenario, speeds_m_s: FloatArray) -> float:
    """The speed a UAV slows to behind another in danger mode, m/s."""
    return max(mission.limits.speed_min_m_s + 1.0, 0.8 * float(speeds_m_s.min()))


def make_mode_manager(mission: Scenario, mpc: MpcSettings, planned: list[int] | None = None) -> ModeManager:
    """The 2-D mode logic as every autonomy core builds it (``planned``: the UAVs whose paths it plans; None: all)."""
    dz, lim = mission.danger, mission.limits
    speeds, courses, groups = fleet_courses(mission)
    return ModeManager(
        mission.n_vehicles, courses[:, :2], speeds, mission.controller.dt_s, mpc.horizon_steps,
        dz.turn_accel_fraction * lim.accel_max_m_s2, dz, dz.planner, groups=groups,
        priorities=priorities(mission), slow_speed_m_s=slow_speed(mission, speeds), planned=planned,
        speed_min_m_s=lim.speed_min_m_s, hard_turn_accel_m_s2=mission.safety.hard_turn_fraction * lim.accel_max_m_s2,
    )


class AutonomyCore:
    """One UAV's autonomy (see the module docstring).

    Parameters
    ----------
    mission:
        The mission stored on board (fleet, formation, limits, controller and danger settings).
    system_id:
        This UAV's system id = its vehicle ``id`` in the mission.
    codec:
        The ground link's signed codec (the driver gives it the key, the link id and a tlog).
    ground_system_id:
        The ground station's system id (messages from others are ignored).
    mpc_profile:
        ``mission`` or a name of :data:`MPC_PROFILES`.
    record_trajectory:
        Keep one row per flying cycle in :attr:`trajectory`.
    """

    def __init__(
        self, mission: Scenario, system_id: int, codec: MavCodec, *, ground_system_id: int = 255,
        mpc_profile: str = "mission", record_trajectory: bool = True, scheduler: Any = None,
    ) -> None:
        if mpc_profile not in MPC_PROFILES:
            raise SettingError("mpc_profile", f"must be one of {sorted(MPC_PROFILES)}, got {mpc_profile!r}")
        ids = [v.id for v in mission.vehicles]
        if system_id not in ids:
            raise SettingError("system_id", f"no vehicle with id {system_id} in {mission.source}; ids are {ids}")
        self.mission = mission
        self.system_id = system_id
        self.ground_system_id = ground_system_id
        self.index = ids.index(system_id)
        self.ids = ids
        self.n = len(ids)
        self.dim = mission.dimension
        self.dt_s = mission.controller.dt_s
        self.mpc_profile = mpc_profile
        #: The MPC settings flown: the mission's, with the profile's fields replaced.
        self.mpc_settings: MpcSettings = replace(mission.controller.mpc, **MPC_PROFILES[mpc_profile])
        self.link = LinkEndpoint(codec, scheduler)
        self.lanes = lanes_for_uav(self.index)
        self._worlds: dict[int, ObstacleMap] = {}
        self.maps = MapReceiver(ReceiverSettings(edge_buffer_m=mission.danger.buffer_m),
                                validator=self._validate_map, deriver=self._derive_map)
        self.link.add_source(self.maps.next_message)
        nd = self.n * self.dim
        self.gains = GainsAssembler((nd, 2 * nd, nd))
        self.gains_version = 0
        #: the map received from the ground (verified), None before the first
        self.world: ObstacleMap | None = None
        #: obstacles this UAV detected itself and flies around at once, until the ground's map holds them
        self._own_pending: list[ConvexPolygon] = []
        self._flown: tuple[int, int, ObstacleMap] | None = None
        self.controller: FlightController | None = None
        self.modes: ModeManager | None = None
        self.modes3d: ModeManager3d | None = None
        self._world3d: CuboidMap | None = None
        self.neighbours: dict[int, _Neighbour] = {}
        self.t_start_s: float | None = None
        self.forced_mode = mavlink.UAVF_FLIGHT_MODE_AUTO
        self.mode_name = "idle"
        self._released = False
        self._hold_pending = False
        #: ``rtl`` / ``land`` once the autopilot confirmed it (the core commands nothing), else None
        self.vehicle_mode: str | None = None
        #: an operator's NAV_RETURN_TO_LAUNCH / NAV_LAND not yet done by the node: (mode, command, requester)
        self._vehicle_request: tuple[str, int, tuple[int, int]] | None = None
        self._vehicle_request_given = False
        #: the previous own (mission time s, velocity) while the autopilot flies RTL / LAND (its acceleration)
        self._prev_own: tuple[float, FloatArray] | None = None
        self._last_state_t = -math.inf
        self._last_status_s = -math.inf
        self._reports: list[_Report] = []
        # the operator's map: this UAV's plan (UAVF_PLAN) and its autopilot's state (UAVF_LINK_STATUS)
        self._plan_scan = 0
        self._plan_pending: PlanEvent | None = None
        self._plan_shown = False
        self._plan_sent_s = -math.inf
        #: the autopilot's (armed, mode) of the last state read; None before one (UAVF_LINK_STATUS, 1 Hz)
        self._autopilot: tuple[bool, str] | None = None
        self._report_seq = 0
        self.record_trajectory = record_trajectory
        self.trajectory: list[list[float]] = []
        self.events: list[dict[str, Any]] = []
        self.counters = CoreCounters()
        #: the last step of every cycle, every mode: separation and clearance (onboard/control/safety.py)
        self.safety = SafetyFilter(self.index, self.dim, self.dt_s, mission.limits,
                                   replace(mission.safety, **SAFETY_PROFILES[mpc_profile]),
                                   polygon_sides=self.mpc_settings.polygon_sides)
        #: per fleet row: a real (relayed) state, not a lost neighbour's virtual slot member
        self._real_rows = [True] * self.n
        # the neighbours' latest states as arrays too (row j: fleet member j; time -inf: none yet), for the
        # common case of fleet_state (every neighbour heard within NEIGHBOUR_LOST_S): one extrapolation
        self._nb_t_s = np.full(self.n, -math.inf)
        self._nb_state = np.zeros((self.n, 2 * self.dim))
        self._nb_accel = np.zeros((self.n, self.dim))
        self._others = np.arange(self.n) != self.index
        #: ENU slot offsets of the formation (None: no formation), for lost neighbours' virtual members
        self._slots_m: FloatArray | None = (
            mission.formation_model().positions_enu_m(np.zeros(self.dim)) if mission.in_formation else None)
        self._lost: set[int] = set()
        self._autopilot_stale = False
        self._last_ground_rx_s = -math.inf
        self._ground_lost = False
        self._last_fly_s = -math.inf
        if not mission.in_formation:
            self._set_controller(None)  # no formation, no gains to wait for: each UAV holds its own course

    # ------------------------------------------------------------ link
    @property
    def codec(self) -> MavCodec:
        return self.link.codec

    def receive(self, data: bytes, t_s: float) -> None:
        """Bytes arrived from the ground link at ``t_s``."""
        for msg in self.link.receive(data):
            self.on_ground_message(msg, t_s)

    def transmit(self, t_s: float) -> list[bytes]:
        """Frames to write to the ground link now."""
        return self.link.transmit(t_s)

    # ------------------------------------------------------------ time
    def mission_time_s(self, t_s: float) -> float | None:
        """Seconds since the mission start (None before it)."""
        return None if self.t_start_s is None or t_s < self.t_start_s else t_s - self.t_start_s

    @property
    def started(self) -> bool:
        """MISSION_START accepted (the start may still be ahead)."""
        return self.t_start_s is not None

    @property
    def ready(self) -> bool:
        """Gains (formation) and, for missions with obstacles, a map are held."""
        return self.controller is not None and (self.world is not None or not self.mission.obstacles)

    # ------------------------------------------------------------ the cycle
    def step(self, state: VehicleState | None, t_s: float) -> Command:
        """One control cycle at ``t_s`` on the vehicle's ``state`` (None: not known yet)."""
        cmd = self._step(state, t_s)
        req = self._vehicle_request
        if req is not None and not self._vehicle_request_given:
            # once per request: the node calls the vehicle and answers with vehicle_mode_result
            self._vehicle_request_given = True
            return replace(cmd, vehicle_mode=req[0], accel_enu_m_s2=None, start=False)
        return cmd

    def _step(self, state: VehicleState | None, t_s: float) -> Command:
        hold, self._hold_pending = self._hold_pending, False
        if self._last_status_s == -math.inf:
            self.notice(f"onboard UAV {self.system_id} up", t_s)
        if t_s - self._last_status_s >= 1.0:
            self._last_status_s = t_s
            self._send_status(t_s)
            self._check_ground(t_s)
        t = self.mission_time_s(t_s)
        if state is not None:
            self._autopilot = (state.armed, state.mode)
        if state is not None and t_s - state.t_last_msg_s > AUTOPILOT_STALE_S:
            return self._autopilot_failsafe(state, t_s, t, hold)
        if self._autopilot_stale:
            self._autopilot_stale = False
            self.notice("autopilot telemetry back after failsafe", t_s, mavlink.MAV_SEVERITY_NOTICE)
        if t is None or state is None:
            if self.t_start_s is None and state is not None:
                # the ground and the other UAVs see us before the start: the autopilot's own (fresh) state
                self._offer_state(self._own_vector(state), 0.0)
            return Command(hold=hold)
        if t_s - self._last_fly_s > LOOP_STALL_S and self._last_fly_s > -math.inf:
            self.counters.loop_stalls += 1
            self.notice(f"control loop stalled {t_s - self._last_fly_s:.1f}s", t_s, mavlink.MAV_SEVERITY_WARNING)
        self._last_fly_s = t_s
        start = False
        away = self.vehicle_mode is not None or self._vehicle_request is not None  # the autopilot's RTL / LAND
        if not self._released and self.forced_mode != mavlink.UAVF_FLIGHT_MODE_HOLD and not away:
            self._released = True
            start = True
        own, t = self._state_time(state, t_s)
        if self.controller is None or self.forced_mode == mavlink.UAVF_FLIGHT_MODE_HOLD or away:
            # still seen by the ground and the fleet (separation); in RTL / LAND with the acceleration the
            # autopilot flies (from the last two states), so the neighbours predict its braking or turning
            measured = self._measured_accel(own, t) if away else None
            self._offer_if_new(own, t, measured)
            if away and self.vehicle_mode is not None:
                self._set_mode_name(self.vehicle_mode, t)
                if self.record_trajectory:  # the autopilot's flight home is part of the record (no MPC)
                    a = measured if measured is not None else np.zeros(self.dim)
                    self.trajectory.append([t, *own.tolist(), *a.tolist(), 0.0, 1.0, 0.0])
            return Command(start=start, hold=hold, mission_time_s=t)
        fleet = self.fleet_state(own, t)
        if fleet is None:
            self._offer_if_new(own, t, None)
            self._set_mode_name("waiting", t)
            return Command(start=start, hold=hold, mission_time_s=t)
        accel, solved, iters, danger = self._control(fleet, t)
        self._offer_if_new(own, t, accel)  # after the control: the neighbours predict with the new command
        self._set_mode_name("danger" if danger else "safe", t)
        self._send_plan(t_s, t)
        if self.record_trajectory:
            self.trajectory.append([t, *own.tolist(), *accel.tolist(), float(danger), float(solved), float(iters)])
        return Command(accel_enu_m_s2=accel, start=start, hold=hold, mission_time_s=t)

    def _autopilot_failsafe(self, state: VehicleState, t_s: float, t: float | None, hold: bool) -> Command:
        """The autopilot's telemetry is stale: once, the autopilot's hold (its loiter); no stream, no state offered.

        The stream is restarted (``Command.start``) when fresh telemetry returns, unless the
        operator holds the UAV.
        """
        self.counters.autopilot_stale_cycles += 1
        if not self._autopilot_stale:
            self._autopilot_stale = True
            hold = self.vehicle_mode is None  # an autopilot flying its own RTL / LAND is left to it
            self._released = False  # re-enter the guided/offboard stream when the telemetry is back
            self.notice(f"autopilot telemetry stale {t_s - state.t_last_msg_s:.1f}s: HOLD", t_s,
                        mavlink.MAV_SEVERITY_CRITICAL)
        return Command(hold=hold, mission_time_s=0.0 if t is None else t)

    def _check_ground(self, t_s: float) -> None:
        """1 Hz: report the ground link lost when nothing was accepted from it for :data:`GROUND_LOST_S`."""
        if not self._ground_lost and self._last_ground_rx_s > -math.inf and t_s - self._last_ground_rx_s > GROUND_LOST_S:
            self._ground_lost = True
            self.notice(f"ground link lost {t_s - self._last_ground_rx_s:.1f}s", t_s, mavlink.MAV_SEVERITY_WARNING)

    def publish_state(self, state: VehicleState, t_s: float) -> tuple[FloatArray, float]:
        """Offer the own state to the ground (latest-wins); returns it and its mission time.

        The mission time is the state's own (a descheduled process must not
        stamp an old state with a new time).  :meth:`step` calls it; the
        fast-time simulator's ideal link calls it first for every UAV, so that
        all see each other's states of the same instant.  Call after the start only.
        """
        own, t = self._state_time(state, t_s)
        self._offer_if_new(own, t, None)
        return own, t

    def _state_time(self, state: VehicleState, t_s: float) -> tuple[FloatArray, float]:
        """The own state vector and its mission time (the state's own, never later than ``t_s``)."""
        t = self.mission_time_s(t_s)
        assert t is not None and self.t_start_s is not None, "a state before the mission start"
        if math.isfinite(state.t_position_s):
            t = max(0.0, min(t, state.t_position_s - self.t_start_s))
        return self._own_vector(state), t

    def _offer_if_new(self, own: FloatArray, t: float, accel: FloatArray | None) -> None:
        if t > self._last_state_t:  # else no new position since the last cycle (slow autopilot telemetry)
            self._last_state_t = t
            self._offer_state(own, t, accel)

    def _measured_accel(self, own: FloatArray, t: float) -> FloatArray | None:
        """The acceleration between the previous own state and this one (None for the first, or no time between)."""
        d = self.dim
        prev, self._prev_own = self._prev_own, (t, own[d:].copy())
        if prev is None or not 0.0 < t - prev[0] <= 1.0:
            return None
        return np.asarray((own[d:] - prev[1]) / (t - prev[0]), dtype=float)

    def _own_vector(self, state: VehicleState) -> FloatArray:
        d = self.dim
        p, v = np.asarray(state.position_enu_m, dtype=float), np.asarray(state.velocity_enu_m_s, dtype=float)
        return np.concatenate([p[:d], v[:d]])

    def _control(self, fleet: FloatArray, t: float) -> tuple[FloatArray, bool, int, bool]:
        """Mode logic and controller on the fleet state; (accel, solved, iterations, danger)."""
        assert self.controller is not None
        d = self.dim
        world = self._world_in_use()
        path: GuidanceReference | LoiterReference | None = None
        keep_out: tuple[Any, ...] = world.keep_out if world is not None else ()
        boxes = None
        danger = False
        auto = self.forced_mode == mavlink.UAVF_FLIGHT_MODE_AUTO
        if d == 3:
            w3 = self._world_3d()
            boxes = (w3.keep_out_lo, w3.keep_out_hi)
            if auto and w3.obstacles:
                m3 = self._modes3d()
                m3.step(fleet[:, :d], t, w3, fleet[:, d:])
                danger = m3.modes()[self.index] is Mode.DANGER
                path = m3.paths()[self.index]
        # danger mode wherever the map holds obstacles: the mission's, pop-ups, or an operator's added in flight
        elif world is not None and auto and (self.mission.obstacles or world.keep_out or not self.mission.in_formation):
            m = self._modes()
            m.step(fleet[:, :2], t, world, fleet[:, d : d + 2])
            danger = m.modes()[self.index] is Mode.DANGER
            path = m.paths()[self.index]
        out = self.controller.step(fleet, t, path, keep_out, boxes)
        solved = bool(out.mpc.solved)
        if not solved:
            self.counters.mpc_fallbacks += 1
            self.counters.fallback_reasons[out.mpc.status] = self.counters.fallback_reasons.get(out.mpc.status, 0) + 1
        self.counters.mpc_inexact += int(out.mpc.inexact)
        slack = self.controller.obstacle_slack_m if solved else 0.0
        if slack > MPC_SLACK_TOL_M:  # the obstacle rows are soft only as a last resort: every use is counted
            self.counters.mpc_slack_steps += 1
            self.counters.mpc_slack_max_m = max(self.counters.mpc_slack_max_m, slack)
        lane = path.waypoints_m if isinstance(path, GuidanceReference) else None
        safe = self.safety.step(fleet, out.accel_m_s2, keep_out=keep_out, keep_out_boxes=boxes, active=self._real_rows,
                                lane_m=lane)
        if safe.slack:
            self.counters.safety_slack_steps += 1
            if self.counters.safety_slack_steps == 1 or self.counters.safety_slack_steps % 100 == 0:
                self.notice(f"safety filter: no command keeps every barrier ({self.counters.safety_slack_steps})"[:50],
                            self._clock_s(t), mavlink.MAV_SEVERITY_WARNING)
        self.counters.safety_interventions += int(safe.changed)
        if safe.changed:
            self.controller.flown(safe.accel_m_s2)
        return np.asarray(safe.accel_m_s2, dtype=float), solved, int(out.mpc.iterations), danger

    def _set_mode_name(self, mode: str, t: float) -> None:
        if mode != self.mode_name:
            self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"t={t:.1f}s mode {mode}", self._clock_s(t))
            self.mode_name = mode

    def fleet_state(self, own: FloatArray, t_s: float) -> FloatArray | None:
        """``(N, 2dim)`` fleet state at mission time ``t_s``: own state + neighbours extrapolated (None if one is unknown)."""
        d = self.dim
        real = self._real_rows
        real[:] = [True] * self.n
        ages = t_s - self._nb_t_s
        oldest_s = float(ages[self._others].max(initial=-math.inf))
        fleet = np.empty((self.n, 2 * d))
        if not self._lost and oldest_s <= NEIGHBOUR_LOST_S:
            # every neighbour heard within NEIGHBOUR_LOST_S (and none was lost): the loop below in one step,
            # the same operations on every row
            tau_c = np.maximum(0.0, np.minimum(ages, NEIGHBOUR_STALE_S))[:, None]
            st, acc = self._nb_state, self._nb_accel
            fleet[:, :d] = st[:, :d] + st[:, d:] * tau_c + 0.5 * acc * tau_c * tau_c
            fleet[:, d:] = st[:, d:] + acc * tau_c
            fleet[self.index] = own
            if oldest_s > NEIGHBOUR_STALE_S:
                self.counters.stale_neighbour_cycles += 1
            return fleet
        stale = lost = False
        for j, sid in enumerate(self.ids):
            if j == self.index:
                fleet[j] = own
                continue
            nb = self.neighbours.get(sid)
            age = math.inf if nb is None else t_s - nb.t_s
            if age > NEIGHBOUR_LOST_S:
                if nb is None and t_s <= NEIGHBOUR_LOST_S:
                    return None  # at the start: wait for every neighbour's first state
                if self._slots_m is not None:
                    if nb is None or self.mode_name != "danger":
                        # lost: keep its slot but drop it as a reference (a virtual member exactly at its
                        # slot relative to this UAV, at this UAV's velocity, pulls on no one)
                        fleet[j, :d] = own[:d] + self._slots_m[j] - self._slots_m[self.index]
                        fleet[j, d:] = own[d:]
                        real[j] = False  # not where it is: no separation constraint from it
                    else:  # danger mode (formation broken): dead reckoning at its last velocity, for separation
                        fleet[j, :d] = nb.state[:d] + nb.state[d:] * age
                        fleet[j, d:] = nb.state[d:]
                    lost = True
                    if sid not in self._lost:
                        self._lost.add(sid)
                        self.notice(f"neighbour {sid} lost ({age:.1f}s): slot kept, not a reference"[:50], self._clock_s(t_s),
                                    mavlink.MAV_SEVERITY_WARNING)
                    continue
                if nb is None:
                    return None
            elif sid in self._lost:
                self._lost.discard(sid)
                self.notice(f"neighbour {sid} back", self._clock_s(t_s), mavlink.MAV_SEVERITY_NOTICE)
            assert nb is not None
            stale |= age > NEIGHBOUR_STALE_S
            # predicted to now under the acceleration it commanded (double integrator), at most 1 s ahead
            tau = max(0.0, min(age, NEIGHBOUR_STALE_S))
            fleet[j, :d] = nb.state[:d] + nb.state[d:] * tau + 0.5 * nb.accel * tau * tau
            fleet[j, d:] = nb.state[d:] + nb.accel * tau
        if stale:
            self.counters.stale_neighbour_cycles += 1
        if lost:
            self.counters.lost_neighbour_cycles += 1
        return fleet

    # ------------------------------------------------------------ mode logic set-up
    def _modes(self) -> ModeManager:
        """The fleet-wide mode logic; this UAV plans only its own path (``planned``)."""
        if self.modes is None:
            self.modes = make_mode_manager(self.mission, self.mpc_settings, planned=[self.index])
        return self.modes

    def _modes3d(self) -> ModeManager3d:
        if self.modes3d is None:
            m, dz, lim = self.mission, self.mission.danger, self.mission.limits
            speeds, courses, _ = fleet_courses(m)
            self.modes3d = ModeManager3d(
                self.n, courses, speeds, self.dt_s, self.mpc_settings.horizon_steps,
                dz.turn_accel_fraction * lim.accel_max_m_s2, dz,
                Planner3dSettings(variant=dz.planner3d_variant, planner2d=dz.planner),
                priorities=priorities(m), slow_speed_m_s=slow_speed(m, speeds),
                climb_max_m_s=lim.climb_max_m_s, descent_max_m_s=lim.descent_max_m_s, speed_min_m_s=lim.speed_min_m_s,
            )
        return self.modes3d

    def _world_3d(self) -> CuboidMap:
        """The 3-D obstacles: the mission file's space matrix (3-D maps are not sent over the link)."""
        if self._world3d is None:
            dz = self.mission.danger
            self._world3d = build_cuboid_map(self.mission.cuboids(), dz, dz.buffer_m, self.n, self.mission.altitude_limits())
        return self._world3d

    @property
    def plan_events(self) -> list[PlanEvent]:
        """Every plan of this UAV's mode logic."""
        m: Any = self.modes3d if self.dim == 3 else self.modes
        return list(m.events) if m is not None else []

    def _send_plan(self, t_s: float, mission_t_s: float) -> None:
        """UAVF_PLAN for the operator's map: this UAV's newest plan, at most every PLAN_PERIOD_S; count 0 once it has none."""
        m: Any = self.modes3d if self.dim == 3 else self.modes
        events = m.events if m is not None else []
        for e in events[self._plan_scan:]:
            if e.uav_index == self.index and e.status == "ok" and len(e.waypoints_m) >= 2:
                self._plan_pending = e
        self._plan_scan = len(events)
        if self.mode_name != "danger":
            self._plan_pending = None
            if self._plan_shown:
                self._plan_shown = False
                self._plan_sent_s = t_s
                zeros = [0.0] * PLAN_WAYPOINTS_MAX
                self.link.offer(self.link.mav.uavf_plan_encode(int(round(mission_t_s * 1000)) & 0xFFFFFFFF, 0, 0, zeros, zeros))
            return
        e = self._plan_pending
        if e is None or t_s - self._plan_sent_s < PLAN_PERIOD_S:
            return
        self._plan_pending, self._plan_shown, self._plan_sent_s = None, True, t_s
        w = np.asarray(e.waypoints_m, dtype=float)[:PLAN_WAYPOINTS_MAX, :2]
        pad = PLAN_WAYPOINTS_MAX - len(w)
        x, y = w[:, 0].tolist() + [0.0] * pad, w[:, 1].tolist() + [0.0] * pad
        self.link.offer(self.link.mav.uavf_plan_encode(int(round(e.t_s * 1000)) & 0xFFFFFFFF, int(e.map_version) & 0xFFFFFFFF,
                                                       len(w), x, y))

    # ------------------------------------------------------------ map and gains
    def _derive_map(self, current: GroundMap, d: ObstacleDelta) -> GroundMap:
        """MapReceiver hook: add the ground's new raw obstacles to our lanes' graphs (incremental)."""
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

    def _apply_gains(self, g: ReceivedGains, t_s: float) -> None:
        phi, gamma = closed_loop_transition(g.k_w, g.u_ff, self.n, self.dim, self.dt_s)
        self._set_controller(SafeModeGains(g.k_w, g.u_ff, phi, gamma, self.dt_s, self.n, self.dim))
        self.gains_version = g.version
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"gains v{g.version} applied", t_s)

    def _set_controller(self, gains: SafeModeGains | None) -> None:
        m = self.mission
        world = getattr(self, "world", None)
        obstacle_rows = bool(m.obstacles) or bool(m.space_matrix_m) or not m.in_formation or bool(world and world.obstacles)
        self._controller_gains, self._obstacle_rows = gains, obstacle_rows
        if gains is not None:
            ctl = FlightController(self.index, gains, m.limits, self.mpc_settings, obstacle_constraints=obstacle_rows)
        else:
            init = m.initial_states()[self.index]
            d = self.dim
            ctl = FlightController(
                self.index, None, m.limits, self.mpc_settings, obstacle_constraints=obstacle_rows,
                hold_velocity_m_s=init[d:], hold_start_m=init[:d], dt_s=self.dt_s,
                turn_accel_m_s2=m.danger.turn_accel_fraction * m.limits.accel_max_m_s2,
            )
        ctl.setup()  # builds OSQP's QP (imports scipy.sparse once)
        self.controller = ctl

    def _world_in_use(self) -> ObstacleMap | None:
        """The map to fly on: the ground's map plus the obstacles this UAV detected itself.

        An own detection is added to the own lanes' graphs at once
        (incrementally) instead of waiting a ground round trip, and dropped
        from the local additions once the ground's verified map holds it.
        Other UAVs learn of it through the ground.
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
                                        self.world.version + OWN_MAP_VERSION_OFFSET + len(self._own_pending))
            self._flown = (key[0], key[1], local)
        return self._flown[2]

    def _map_holds(self, corners_m: FloatArray) -> bool:
        """Whether the ground's map holds this obstacle (:func:`onboard.core.identity.holds_obstacle`)."""
        if self.world is None or not self.world.obstacles:
            return False
        return holds_obstacle((o.vertices_m for o in self.world.obstacles), corners_m)

    # ------------------------------------------------------------ sensing
    def on_detection(self, poly: ConvexPolygon, t_s: float, obstacle_id: str = "") -> None:
        """The sensor sees ``poly`` at ``t_s``: fly around it now and report it to the ground."""
        if self._map_holds(poly.vertices_m) or holds_obstacle((p.vertices_m for p in self._own_pending), poly.vertices_m):
            _log.info("UAV %d: obstacle %s in sensor range, already known", self.system_id, obstacle_id)
            return
        t = self.mission_time_s(t_s)
        t = 0.0 if t is None else t
        self._report_seq += 1
        r = _Report(obstacle_id, self._report_seq, poly.vertices_m.copy(), t, self.maps.current_version)
        self._reports.append(r)
        self._own_pending.append(poly)  # fly around it now, not after the ground's round trip
        self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"obstacle {obstacle_id} detected at t={t:.1f}s", t_s)
        self._send_report(r, t_s)

    def _send_report(self, r: _Report, t_s: float) -> None:
        v = np.asarray(r.poly, dtype=float)[:8]
        xs = v[:, 0].tolist() + [0.0] * (8 - len(v))
        ys = v[:, 1].tolist() + [0.0] * (8 - len(v))
        r.last_tx_s = t_s
        self.link.submit(self.link.mav.uavf_obstacle_report_encode(int(r.t_s * 1000), r.seq, len(v), xs, ys))

    # ------------------------------------------------------------ messages
    def _clock_s(self, mission_s: float) -> float:
        """The driver's clock time of mission time ``mission_s`` (every event is stamped on that clock)."""
        return mission_s + (self.t_start_s or 0.0)

    def notice(self, text: str, t_s: float, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Log ``text`` as an event (stamped ``t_s``, the driver's clock) and send it to the ground as STATUSTEXT
        (first 50 bytes)."""
        self._statustext(severity, text, t_s)

    def _statustext(self, severity: int, text: str, t_s: float) -> None:
        _log.info("UAV %d: %s", self.system_id, text)
        self.events.append({"t_s": t_s, "text": text})
        self.link.submit(self.link.mav.statustext_encode(severity, text.encode()[:50]))

    def _offer_state(self, own: FloatArray, t_s: float, accel: FloatArray | None = None) -> None:
        d = self.dim
        p = np.zeros(3)
        v = np.zeros(3)
        a = np.zeros(3)
        p[:d], v[:d] = own[:d], own[d:]
        if accel is not None:
            a[:d] = accel[:d]
        self.link.offer(
            self.link.mav.uavf_state_enu_encode(int(round(t_s * 1000)), self.system_id, *p.tolist(), *v.tolist(), *a.tolist()),
            source=self.system_id,
        )

    def _send_status(self, t_s: float) -> None:
        c = self.codec.counters
        fm = {"safe": mavlink.UAVF_FLIGHT_MODE_SAFE, "danger": mavlink.UAVF_FLIGHT_MODE_DANGER}.get(
            self.mode_name, mavlink.UAVF_FLIGHT_MODE_AUTO)
        if fm == mavlink.UAVF_FLIGHT_MODE_DANGER and self.dim == 2 and self.modes is not None:
            if self.modes.holding()[self.index] is not None:  # no path: a loiter circle or its own track back
                fm = mavlink.UAVF_FLIGHT_MODE_LOITER
            elif self.modes.single_file()[self.index]:
                fm = mavlink.UAVF_FLIGHT_MODE_SINGLE_FILE
        if self.forced_mode == mavlink.UAVF_FLIGHT_MODE_HOLD:
            fm = mavlink.UAVF_FLIGHT_MODE_HOLD
        if self.vehicle_mode is not None:
            fm = mavlink.UAVF_FLIGHT_MODE_RTL if self.vehicle_mode == "rtl" else mavlink.UAVF_FLIGHT_MODE_LAND
        self.link.offer(self.link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE if self.t_start_s is not None else mavlink.MAV_STATE_STANDBY))
        self.link.offer(self.link.mav.uavf_link_status_encode(
            self.maps.current_version, self.gains_version, c.bad_crc & 0xFFFF, c.security_rejects & 0xFFFF,
            (self.maps.counters.rejected + self.gains.rejected) & 0xFFFF, fm, *self._autopilot_fields()))
        for r in self._reports:  # obstacle reports are repeated until the map holds them
            if not r.in_map and self._map_holds(r.poly):
                r.in_map = True
            if not r.in_map and t_s - r.last_tx_s >= 1.0:
                self._send_report(r, t_s)

    def _autopilot_fields(self) -> tuple[int, bytes]:
        """UAVF_LINK_STATUS's autopilot_armed (0 unknown, 1 disarmed, 2 armed) and autopilot_mode (<= 16 bytes)."""
        if self._autopilot is None:
            return 0, b""
        armed, mode = self._autopilot
        return (2 if armed else 1), str(mode).encode("ascii", "replace")[:16]

    def _on_neighbour_state(self, msg: Any) -> None:
        """A relayed ``UAVF_STATE_ENU``: kept if it is a fleet member's, finite, and newer than the one held."""
        src = int(msg.source_system)
        if src == self.system_id or src not in self.ids:
            return
        t_nb = msg.time_boot_ms / 1000.0
        old = self.neighbours.get(src)
        if old is not None and (t_nb < old.t_s or (t_nb == old.t_s and t_nb != 0.0)):
            # per-neighbour monotonic: an older or equal state (a replay, a reordering) is dropped
            # (mission time 0: the states before the start and the first flying cycle's replace each other)
            self.counters.neighbour_states_dropped += 1
            return
        v = (msg.x_m, msg.y_m, msg.z_m, msg.vx_m_s, msg.vy_m_s, msg.vz_m_s, msg.ax_m_s2, msg.ay_m_s2, msg.az_m_s2)
        if not math.isfinite(sum(v)) and not all(math.isfinite(c) for c in v):  # (a finite sum: all finite)
            return
        d = self.dim
        nb = self.neighbours[src] = _Neighbour(t_nb, np.array(v[:d] + v[3 : 3 + d], dtype=float),
                                               np.array(v[6 : 6 + d], dtype=float))
        j = self.ids.index(src)
        self._nb_t_s[j], self._nb_state[j], self._nb_accel[j] = t_nb, nb.state, nb.accel

    def on_ground_message(self, msg: Any, t_s: float) -> None:
        """Dispatch one accepted ground-link message."""
        mid = msg.get_msgId()
        if msg.get_srcSystem() != self.ground_system_id:
            return
        self._last_ground_rx_s = t_s
        if self._ground_lost:
            self._ground_lost = False
            self.notice("ground link back", t_s, mavlink.MAV_SEVERITY_NOTICE)
        if mid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU:  # the most frequent message: first
            self._on_neighbour_state(msg)
        elif mid in (mavlink.MAVLINK_MSG_ID_UAVF_MAP_ANNOUNCE, mavlink.MAVLINK_MSG_ID_UAVF_MAP_FRAGMENT):
            if getattr(msg, "target_system", self.system_id) not in (0, self.system_id):
                return
            for ev in self.maps.on_message(msg, t_s):
                if isinstance(ev, MapApplied):
                    self.world = self._worlds.get(ev.map.version) or obstacle_map_from_ground_map(
                        ev.map, self.mission.danger, self.mission.danger.buffer_m, self.n)
                    self._worlds = {ev.map.version: self.world}
                    if self.world.obstacles and self.controller is not None and not self._obstacle_rows:
                        # an obstacle in a mission that had none (an operator's, issue 14): the MPC was built
                        # without obstacle rows; rebuild it with them (it raised ValueError and ended the process)
                        self._set_controller(self._controller_gains)
                    kind = "delta" if ev.kind else "full"
                    self._statustext(mavlink.MAV_SEVERITY_INFO, f"map v{ev.map.version} applied ({kind}, {ev.blob_bytes} B)", t_s)
                elif isinstance(ev, MapRejected):
                    self._statustext(mavlink.MAV_SEVERITY_WARNING, f"map v{ev.version} rejected: {ev.reason}"[:50], t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_GAINS:
            if msg.target_system not in (0, self.system_id):
                return
            g = self.gains.on_message(msg)
            if g is not None:
                try:
                    self._apply_gains(g, t_s)
                except (ValueError, UavfError) as exc:
                    self._statustext(mavlink.MAV_SEVERITY_WARNING, f"gains v{g.version} rejected: {exc}"[:50], t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
            if msg.target_system in (0, self.system_id):
                result = self.on_command(msg, t_s)
                ack = self.link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
                self.link.submit(ack)
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                self.link.submit(self.link.mav.timesync_encode(int(t_s * 1e9), msg.ts1))
        elif mid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            text = bytes(msg.text).split(b"\0", 1)[0].decode("utf-8", "replace") if isinstance(msg.text, (bytes, bytearray)) \
                else str(msg.text)
            _log.info("UAV %d: ground says: %s", self.system_id, text)
            self.events.append({"t_s": t_s, "text": f"ground: {text}"})

    def on_command(self, msg: Any, t_s: float) -> int:
        """Operator / ground-station command; returns the MAV_RESULT."""
        if msg.command == MISSION_START:
            if not self.ready:
                return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)  # no gains or map yet
            if self.t_start_s is None:
                delay = float(msg.param1) if math.isfinite(msg.param1) and 0 <= msg.param1 < 60 else 0.0
                # param2: the mission time already elapsed (a UAV rejoining a running mission), s
                elapsed = float(msg.param2) if math.isfinite(msg.param2) and 0 <= msg.param2 <= MAX_ELAPSED_S else 0.0
                self.t_start_s = t_s + delay - elapsed
                if elapsed > 0:
                    self.notice(f"rejoining at mission time {elapsed:.1f}s", t_s, mavlink.MAV_SEVERITY_NOTICE)
                _log.info("UAV %d: mission starts in %.2f s (elapsed %.2f s)", self.system_id, delay, elapsed)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if msg.command == mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE:
            mode = int(msg.param1)
            if mode in (mavlink.UAVF_FLIGHT_MODE_AUTO, mavlink.UAVF_FLIGHT_MODE_SAFE, mavlink.UAVF_FLIGHT_MODE_HOLD):
                landed = self._autopilot is not None and not self._autopilot[0]
                if self.vehicle_mode is not None and mode != mavlink.UAVF_FLIGHT_MODE_HOLD and landed:
                    self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{self.vehicle_mode}: landed, disarmed: no resume", t_s)
                    return int(mavlink.MAV_RESULT_DENIED)
                if self._vehicle_request is not None:
                    return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)  # an RTL / LAND is being entered
                self.forced_mode = mode
                if mode == mavlink.UAVF_FLIGHT_MODE_HOLD:
                    self._hold_pending = True
                if self.vehicle_mode is not None:
                    # back from the autopilot's RTL / LAND: the stream restarts (Command.start), or its hold
                    self.vehicle_mode = None
                    self._released = False
                name = mavlink.enums["UAVF_FLIGHT_MODE"][mode].name[17:]
                self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"flight mode {name}", t_s)
                return int(mavlink.MAV_RESULT_ACCEPTED)
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if msg.command in (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND):
            return self._request_vehicle_mode(msg, t_s)
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    def _request_vehicle_mode(self, msg: Any, t_s: float) -> int:
        """NAV_RETURN_TO_LAUNCH / NAV_LAND: the node enters it on the next cycle; IN_PROGRESS until then.

        The final COMMAND_ACK (ACCEPTED once the autopilot confirmed, else its refusal) follows from
        :meth:`vehicle_mode_result`.  A repeat of a request in progress is answered IN_PROGRESS, of
        one done ACCEPTED (the ground re-sends until it has a final answer).
        """
        mode = "rtl" if msg.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH else "land"
        if self.t_start_s is None:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{mode}: mission not started", t_s)
            return int(mavlink.MAV_RESULT_DENIED)  # on the ground before the start: nothing to return from
        if self.vehicle_mode == mode:
            return int(mavlink.MAV_RESULT_ACCEPTED)
        req = self._vehicle_request
        if req is not None:
            return int(mavlink.MAV_RESULT_IN_PROGRESS if req[0] == mode else mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        self._vehicle_request = (mode, int(msg.command), (msg.get_srcSystem(), msg.get_srcComponent()))
        self._vehicle_request_given = False
        return int(mavlink.MAV_RESULT_IN_PROGRESS)

    def vehicle_mode_result(self, mode: str, error: str | None, result: int | None, t_s: float) -> None:
        """The node's outcome of :attr:`Command.vehicle_mode`: ``error`` None when the autopilot confirmed ``mode``.

        Sends the final COMMAND_ACK to the operator who asked (ACCEPTED; else ``result``, the autopilot's
        or the backend's MAV_RESULT, default FAILED) and a STATUSTEXT.  Confirmed: the core commands nothing
        until AUTO / SAFE (the stream restarts) or HOLD; refused: it flies on as before (the stream restarted
        if the backend had stopped it).
        """
        req = self._vehicle_request
        if req is None or req[0] != mode:
            return
        self._vehicle_request = None
        _, command, (sysid, compid) = req
        if error is None:
            self.vehicle_mode = mode
            self._released = False  # AUTO / SAFE later: Command.start re-enters the stream
            self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"flight mode {mode.upper()}", t_s)
            res = int(mavlink.MAV_RESULT_ACCEPTED)
        else:
            final = (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED,
                     mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
            res = int(result) if result is not None and int(result) in final else int(mavlink.MAV_RESULT_FAILED)
            self._released = False  # the backend may have stopped the stream before the refusal: Command.start
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{mode} refused: {error}"[:50], t_s)
        self.link.submit(self.link.mav.command_ack_encode(command, res, 0, 0, sysid, compid))

    # ------------------------------------------------------------ report
    def metrics(self) -> dict[str, Any]:
        """JSON-ready summary of what the core did."""
        return {
            "system_id": self.system_id,
            "index": self.index,
            "mission": self.mission.name,
            "map_version": self.maps.current_version,
            "gains_version": self.gains_version,
            "mpc_profile": self.mpc_profile,
            "mpc_horizon_steps": self.mpc_settings.horizon_steps,
            "mpc_polygon_sides": self.mpc_settings.polygon_sides,
            "mpc_fallbacks": self.counters.mpc_fallbacks,
            "mpc_fallback_reasons": dict(self.counters.fallback_reasons),
            "mpc_inexact": self.counters.mpc_inexact,
            "stale_neighbour_cycles": self.counters.stale_neighbour_cycles,
            "neighbour_states_dropped": self.counters.neighbour_states_dropped,
            "lost_neighbour_cycles": self.counters.lost_neighbour_cycles,
            "autopilot_stale_cycles": self.counters.autopilot_stale_cycles,
            "loop_stalls": self.counters.loop_stalls,
            "hold_failures": self.counters.hold_failures,
            "mpc_slack_steps": self.counters.mpc_slack_steps,
            "mpc_slack_max_m": self.counters.mpc_slack_max_m,
            "stream_reengagements": self.counters.stream_reengagements,
            "safety_interventions": self.counters.safety_interventions,
            "safety_slack_steps": self.counters.safety_slack_steps,
            "safety_min_barrier": (self.safety.min_barrier if math.isfinite(self.safety.min_barrier) else None),
            "link": self.codec.counters.as_dict(),
            "map_receiver": self.maps.counters.as_dict(),
            "gains_rejected": self.gains.rejected,
            "scheduler_bytes_by_type": dict(self.link.sched.counters.bytes_by_type),
            # telemetry replaced unsent by a newer value of its kind (latest wins: states a slow port did not drain)
            "scheduler_superseded_by_type": dict(self.link.sched.counters.superseded_by_type),
            "reports": [{"id": r.id, "seq": r.seq, "t_s": r.t_s} for r in self._reports],
            "events": self.events,
            "trajectory_columns": trajectory_columns(self.dim),
            "trajectory": self.trajectory,
        }

"""The ground core: everything the ground station decides, without I/O (paper Sec. IV-F).

:class:`GroundCore` reads no clock and touches no port: the driver passes the
time ``t_s`` (any monotonic time line, s) into every call and moves the bytes.
``uavf gcs`` (:mod:`groundstation.gcs`) drives it with serial ports and a real
clock; the fast-time simulator with in-memory links and a manual clock.  Only
the signing timestamps need Unix time: they come from ``signing_clock``.

Per UAV one :class:`~onboard.link.endpoint.LinkEndpoint` (signed codec +
scheduler: commands > map/gains > telemetry within 11,520 B/s), a
:class:`~onboard.link.mapsync.MapSender` and a
:class:`~groundstation.authority.GainsSender`.  It owns

* **neighbour relay**: each UAV's UAVF_STATE_ENU is offered, latest-wins per
  source UAV, to the schedulers of the other UAVs it is due to by need
  (:class:`onboard.link.relay.RelayPolicy`: formation neighbours and conflict
  partners every state, the rest at 2 Hz or when their extrapolation drifts);
  the ground's links send them quantised, several to a frame (``UAVF_STATE_PACK``,
  :data:`GROUND_SCHEDULER`);
* **map**: the :class:`~groundstation.authority.MapAuthority` publishes v1 to
  every UAV (:meth:`GroundCore.begin`); a UAVF_OBSTACLE_REPORT that is not
  already in the map (:func:`onboard.core.identity.holds_obstacle`) makes a new
  version, sent to every UAV (as a delta when possible);
* **gains**: the mission's safe-mode LQR, repeated to each UAV until its
  UAVF_LINK_STATUS reports it;
* **start**: once every UAV reports the current map and gains (``auto_start``)
  or on the operator's ``start``, MAV_CMD_MISSION_START with ``start_delay_s``
  (param1) so that the UAVs start together;
* **operator commands** (:meth:`GroundCore.on_operator`): ``start``, ``hold``,
  ``auto``, ``safe``, ``status``, ``obstacle X1 Y1 X2 Y2 X3 Y3 ... [confirm]`` (ENU m; ``confirm``
  or ``force`` is needed when the obstacle's buffer covers a UAV's last known position),
  ``stop``; each answered with a JSON-ready dict;
* HEARTBEAT and TIMESYNC at 1 Hz per link, the startup timeout
  (:attr:`GroundCore.failed`) and the mission duration (:attr:`GroundCore.finished`);
* **every command acknowledged** (:class:`CommandState`): each COMMAND_LONG to a UAV
  (MISSION_START, flight modes) is resent every ``command_retry_s`` until its
  COMMAND_ACK is ACCEPTED, and reported failed (an event, ``status``) after
  ``command_timeout_s``; a MISSION_START resent after the start carries the
  mission time elapsed (param2) so the UAV starts in step with the others;
* **liveness**: the age of the last accepted message per UAV; older than
  ``uav_lost_s``: the UAV is lost (an event, ``status``, STATUSTEXT to the other
  UAVs), and back when it is heard again; a started UAV that still talks but
  sends no state of its own for ``uav_lost_s`` (its autopilot lost: the onboard
  failsafe holds and stops its states) is lost too, and back with its next state;
* **rejoin**: a UAV whose HEARTBEAT goes from ACTIVE back to STANDBY, or whose
  UAVF_LINK_STATUS reports lower map/gains versions than before, has restarted: its gains
  and map are sent again from scratch and, once it reports them, MISSION_START with
  the elapsed mission time; a UAV that has not started is not relayed to the others
  as a neighbour after the mission start.  A restarted ground core adopts a running
  mission instead of starting it again: from the journal's ``start`` record (the
  start on the wall clock; at :meth:`GroundCore.begin`, before any UAV reports),
  refined by the first started UAV's state (its start time from that state's time).

Events (:attr:`GroundCore.events`): ``{"t_s", "uav", "kind", "text"}``, kinds
``command_failed``, ``command_rejected``, ``uav_lost``, ``uav_back``, ``uav_restarted``,
``rejoin_start``, ``mission_adopted``, ``mission_stopped`` (the operator's ``stop``), ``gains_unconfirmed``,
and ``uav_text`` (a UAV's STATUSTEXT, with ``severity``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from groundstation.authority import GainsSender, MapAuthority, mission_gains
from groundstation.goal import GoalTracker
from groundstation.journal import MapJournal
from onboard.errors import UavfError
from onboard.link.codec import MavCodec, unix_time_s
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.mapsync import APPLIED, MapSender
from onboard.link.relay import RelayPolicy, RelaySettings
from onboard.link.scheduler import SchedulerSettings
from onboard.link.tlog import TlogWriter
from onboard.mission.schema import Scenario
from onboard.settings import SettingError

__all__ = ["GroundCoreSettings", "GroundCore", "UavState", "CommandState", "OPERATOR_COMMANDS", "GROUND_SCHEDULER"]

_log = logging.getLogger(__name__)

#: The operator's command words.
OPERATOR_COMMANDS = ("start", "hold", "auto", "safe", "status", "obstacle", "stop")
_MODES = {"hold": mavlink.UAVF_FLIGHT_MODE_HOLD, "auto": mavlink.UAVF_FLIGHT_MODE_AUTO, "safe": mavlink.UAVF_FLIGHT_MODE_SAFE}
_GCS_COMPONENT = 190
_UAV_COMPONENT = 191
#: The ground links' scheduler unless the caller gives one: relayed states quantised, several to a frame, the
#: first of a control period held up to 30 ms for the others (the UAVs' states reach the ground a few ms apart:
#: 8 real processes, 10 state frames a second per link with the hold, 15-28 without).
GROUND_SCHEDULER = SchedulerSettings(quantise_states=True, state_hold_s=0.03)


@dataclass(frozen=True)
class GroundCoreSettings:
    """What the ground core decides by (validated).

    Attributes
    ----------
    system_id:
        The ground station's MAVLink system id (1..255).
    start_delay_s:
        Delay carried by MAV_CMD_MISSION_START, s, in [0, 60).
    auto_start:
        Start as soon as every UAV flies on the current map and gains.
    startup_timeout_s:
        Fail (:attr:`GroundCore.failed`) if the mission has not started this long after
        :meth:`GroundCore.begin`, s (0: wait forever).
    duration_s:
        Finish this long after the mission start, s (0: no end).
    command_retry_s:
        Resend an unacknowledged command after this long, s (> 0).
    command_timeout_s:
        Report a command failed when it is not acknowledged this long after its first send, s (> 0).
    uav_lost_s:
        A UAV from which nothing was accepted for this long is lost, s (> 0).
    gains_timeout_s:
        Report the gains unconfirmed (an event; they are still repeated) after this long, s (> 0).
    clock_rate:
        Ground-clock seconds per wall-clock second (> 0): the speedup of a sped-up run.  The journal
        stamps the mission start in wall-clock time; a restarted ground converts the time since then
        with it (at 2x, 6 wall s after the start is mission time 12 s).
    """

    system_id: int = 255
    start_delay_s: float = 2.0
    auto_start: bool = True
    startup_timeout_s: float = 0.0
    duration_s: float = 0.0
    command_retry_s: float = 0.5
    command_timeout_s: float = 5.0
    uav_lost_s: float = 3.0
    gains_timeout_s: float = 10.0
    clock_rate: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.system_id, bool) or not isinstance(self.system_id, int) or not 1 <= self.system_id <= 255:
            raise SettingError("system_id", f"must be an integer 1..255, got {self.system_id!r}")
        for name in ("start_delay_s", "startup_timeout_s", "duration_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise SettingError(name, f"must be a finite number >= 0, got {v!r}")
        for name in ("command_retry_s", "command_timeout_s", "uav_lost_s", "gains_timeout_s", "clock_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise SettingError(name, f"must be a finite number > 0, got {v!r}")
        if self.start_delay_s >= 60:
            raise SettingError("start_delay_s", f"must be in [0, 60) s, got {self.start_delay_s}")
        if not isinstance(self.auto_start, bool):
            raise SettingError("auto_start", f"must be true or false, got {self.auto_start!r}")


@dataclass
class CommandState:
    """One COMMAND_LONG to one UAV, until acknowledged or given up.

    ``state``: ``pending`` (sent, no ACCEPTED yet), ``acked``, ``rejected`` (a final refusal:
    DENIED, UNSUPPORTED, FAILED), ``failed`` (no ACCEPTED within the timeout).
    """

    command: int
    params: tuple[float, ...]
    t_first_s: float
    t_last_s: float
    attempts: int = 1
    state: str = "pending"
    result: int | None = None
    t_done_s: float | None = None
    #: the core's running number of the command (an operator's reply names it; 0: not numbered)
    seq: int = 0

    def as_dict(self, now_s: float) -> dict[str, Any]:
        return {"command": self.command, "state": self.state, "attempts": self.attempts, "result": self.result,
                "age_s": now_s - self.t_first_s, "seq": self.seq}


@dataclass
class UavState:
    """Everything the ground core keeps per UAV."""

    system_id: int
    index: int  # position in the mission's vehicle list (its lane)
    link: LinkEndpoint
    maps: MapSender
    gains: GainsSender
    last_status: dict[str, int] = field(default_factory=dict)
    last_heartbeat_s: float = -math.inf
    map_applied_s: dict[int, float] = field(default_factory=dict)
    states_rx: int = 0
    reports_rx: int = 0
    #: ground time of the last accepted message from it, s
    last_heard_s: float = -math.inf
    #: nothing heard for ``uav_lost_s`` (or, once it flies, no state of its own: ``lost_why``)
    lost: bool = False
    lost_why: str = ""
    #: ground time of its last own UAVF_STATE_ENU, s
    last_state_s: float = -math.inf
    #: its HEARTBEAT said MAV_STATE_ACTIVE (mission started) since its last (re)start
    reported_active: bool = False
    #: commands by MAV_CMD id (the newest of each)
    commands: dict[int, CommandState] = field(default_factory=dict)
    #: restarts detected
    restarts: int = 0
    #: a MISSION_START (with the elapsed mission time) is due once it reports the map and gains
    needs_start: bool = False
    #: its states not relayed (not started after the mission start)
    states_withheld: int = 0
    gains_set_s: float = -math.inf
    gains_warned: bool = False
    #: its last own UAVF_STATE_ENU: (x, y, z, vx, vy, vz), ENU m and m/s (None before the first)
    state_enu: tuple[float, ...] | None = None
    #: the mission time of ``state_enu`` (its UAVF_STATE_ENU's time_boot_ms), s
    state_time_s: float = 0.0
    #: its last UAVF_PLAN: ``{"t_s", "map_version", "waypoints_m"}`` (mission time at the UAV; None: no plan)
    plan: dict[str, Any] | None = None
    #: the mode name its autopilot reports (UAVF_LINK_STATUS; "" unknown)
    autopilot_mode: str = ""
    #: UAVF_PLAN messages received
    plans_rx: int = 0

    @property
    def start_acked(self) -> bool:
        c = self.commands.get(mavlink.MAV_CMD_MISSION_START)
        return c is not None and c.state == "acked"

    @property
    def started(self) -> bool:
        """It acknowledged MISSION_START or reports itself started."""
        return self.start_acked or self.reported_active


class GroundCore:
    """The ground station's logic (see the module docstring).

    Parameters
    ----------
    mission:
        The mission scenario (fleet, formation, known obstacles, danger settings).
    key:
        Shared signing key (None: unsigned, tests and bench only).
    uav_ids:
        The UAVs served, by system id (each a vehicle id of ``mission``).
    settings:
        Start, timeout and duration rules.
    signing_clock:
        Unix seconds, for the signing timestamps only.
    tlogs:
        Optional tlog per UAV id, given to that link's codec.
    scheduler:
        Byte rate and priorities of every link (default 11,520 B/s).
    journal:
        The map journal (:class:`groundstation.journal.MapJournal`): the map is rebuilt from it and
        every new version journalled before it is sent; the mission start (and end) is journalled
        too, and a start it holds is restored at :meth:`begin` (None: nothing persisted).
    relay:
        Neighbour-state relay rates (default: by need, :class:`onboard.link.relay.RelaySettings`).

    Raises
    ------
    SettingError
        ``uav_ids`` is empty, has duplicates or names a vehicle the mission does not have.
    """

    def __init__(
        self,
        mission: Scenario,
        key: SigningKey | None,
        uav_ids: Sequence[int],
        settings: GroundCoreSettings = GroundCoreSettings(),  # noqa: B008 - frozen, hence shareable
        *,
        signing_clock: Callable[[], float] | None = None,
        tlogs: Mapping[int, TlogWriter] | None = None,
        scheduler: SchedulerSettings | None = None,
        journal: MapJournal | None = None,
        relay: RelaySettings | None = None,
    ) -> None:
        ids = [v.id for v in mission.vehicles]
        self.uav_ids: tuple[int, ...] = tuple(int(u) for u in uav_ids)
        if not self.uav_ids:
            raise SettingError("uav_ids", "at least one UAV is needed")
        if len(set(self.uav_ids)) != len(self.uav_ids):
            raise SettingError("uav_ids", f"duplicate system ids {list(self.uav_ids)}")
        for u in self.uav_ids:
            if u not in ids:
                raise SettingError("uav_ids", f"system id {u} is not a vehicle id {ids}")
        self.mission = mission
        self.settings = settings
        #: seconds the driver measured for the map and gains precomputation (reported in :meth:`metrics`)
        self.precompute_s = 0.0
        self.authority = MapAuthority(mission, journal=journal)
        self._journal = journal
        #: the wall clock of the journalled start (Unix s): the signing clock
        self._wall_clock: Callable[[], float] = signing_clock if signing_clock is not None else unix_time_s
        #: the start time came from the journal (a started UAV's state refines it once)
        self._start_from_journal = False
        #: the safe-mode gains (None for ``formation.shape: none``: every UAV holds its own course)
        self.gains = mission_gains(mission) if mission.in_formation else None
        self.gains_version = 1
        #: which relayed state goes to which UAV
        self.relay = RelayPolicy.for_mission(mission, self.gains, relay)
        if scheduler is None:
            scheduler = GROUND_SCHEDULER
        tlogs = tlogs or {}
        self._uavs: dict[int, UavState] = {}
        for u in self.uav_ids:
            if signing_clock is None:  # the codec's default: Unix time
                codec = MavCodec(settings.system_id, _GCS_COMPONENT, key, link_id=u, tlog=tlogs.get(u))
            else:
                codec = MavCodec(settings.system_id, _GCS_COMPONENT, key, link_id=u, tlog=tlogs.get(u), clock=signing_clock)
            link = LinkEndpoint(codec, scheduler)
            st = self._uavs[u] = UavState(u, ids.index(u), link, MapSender(u), GainsSender(u))
            # through the UavState, so that a rejoin can give the UAV fresh senders
            link.sched.add_source(_pull(st, "maps"), _idle(st, "maps"))
            link.sched.add_source(_pull(st, "gains"), _idle(st, "gains"))
        #: mission start time (ground clock, s: the start command's time plus the delay), None before
        self.t_start_s: float | None = None
        #: the duration has elapsed or the operator said ``stop``
        self.finished = False
        #: why the core gave up (e.g. the startup timeout), None while all is well
        self.failed: str | None = None
        self.map_versions_s: dict[int, float] = {}
        self.reports: list[dict[str, Any]] = []
        self._t_begin_s: float | None = None
        self._last_hb_s = -math.inf
        #: what happened to the UAVs (see the module docstring)
        self.events: list[dict[str, Any]] = []
        self._start_sent = False
        self._now_s = 0.0
        #: numbers the commands sent (:attr:`CommandState.seq`)
        self.command_seq = 0
        #: the formation goal the operator set last (ENU m), None if none (the obstacle check keeps it clear)
        self.goal_m: tuple[float, float] | None = None
        #: steers the formation to :attr:`goal_m` until it arrives (:mod:`groundstation.goal`; None: no goal)
        self.goal: GoalTracker | None = None
        #: the mission with the formation (shape, spacing, course, speed) the operator commanded last: the gains'
        #: source (``formation``/``speed``/``course``, :mod:`groundstation.operator`); ``mission`` until then
        self.commanded: Scenario = mission
        #: the operator's formation changes: ``{"t_s" (ground), "gains_version", "shape", "spacing_m", "course_deg",
        #: "speed_m_s"}`` each (:func:`groundstation.operator.new_formation`)
        self.formation_history: list[dict[str, Any]] = []
        #: the operator's obstacles: ``{"t_s" (ground), "map_version", "corners_m"}`` each (reports judge clearance)
        self.operator_obstacles: list[dict[str, Any]] = []

    # ----------------------------------------------------------- access
    def uav(self, uav_id: int) -> UavState:
        """The per-UAV state of ``uav_id`` (KeyError if not served)."""
        return self._uavs[uav_id]

    def link(self, uav_id: int) -> LinkEndpoint:
        """The link endpoint (codec + scheduler) of ``uav_id``."""
        return self._uavs[uav_id].link

    # ----------------------------------------------------------- driver calls
    def begin(self, t_s: float) -> None:
        """Publish map v1 and the gains to every UAV; the startup timeout counts from here.

        Called once (later calls do nothing); :meth:`tick` calls it if the driver has not.
        """
        if self._t_begin_s is not None:
            return
        self._t_begin_s = t_s
        self._restore_start(t_s)
        self.publish_map(t_s)
        for u in self._uavs.values():
            if self.gains is not None:
                u.gains.set_gains(self.gains_version, self.gains)
                u.gains_set_s = t_s

    def _restore_start(self, t_s: float) -> None:
        """A journalled start of a mission still running: adopt it (no second MISSION_START)."""
        j = self._journal
        if j is None or j.start is None:
            return
        # ground-clock seconds since the journalled start (negative: restarted within the start delay)
        elapsed_s = (self._wall_clock() - j.start[1]) * self.settings.clock_rate
        duration = self.settings.duration_s
        if duration and elapsed_s >= duration:
            _log.info("journalled mission start %.1f s ago: that flight is over, starting afresh", elapsed_s)
            j.record_end(t_s, self._wall_clock())
            return
        self.t_start_s = t_s - elapsed_s
        self._start_sent = True  # a UAV reporting STANDBY gets a rejoin start (HEARTBEAT)
        self._start_from_journal = True
        self._event(t_s, None, "mission_adopted", f"running mission adopted from the journal at t={elapsed_s:.1f}s",
                    severity=mavlink.MAV_SEVERITY_NOTICE)

    def _journal_start(self, t_s: float) -> None:
        """Journal the mission start time (ground clock) and its wall-clock time."""
        if self._journal is not None and self.t_start_s is not None:
            self._journal.record_start(self.t_start_s,
                                       self._wall_clock() + (self.t_start_s - t_s) / self.settings.clock_rate)

    def _journal_end(self, t_s: float) -> None:
        if self._journal is not None:
            self._journal.record_end(t_s, self._wall_clock())

    def receive(self, uav_id: int, data: bytes, t_s: float) -> None:
        """Bytes arrived from ``uav_id``'s link: parse, verify, dispatch."""
        for msg in self._uavs[uav_id].link.receive(data):
            self.on_uav_message(uav_id, msg, t_s)

    def transmit(self, uav_id: int, t_s: float) -> list[bytes]:
        """The frames ``uav_id``'s scheduler releases at ``t_s``."""
        return self._uavs[uav_id].link.transmit(t_s)

    def tick(self, t_s: float) -> None:
        """Auto start, startup timeout, duration end; HEARTBEAT and TIMESYNC at 1 Hz."""
        if self._t_begin_s is None:
            self.begin(t_s)
        self._now_s = t_s
        if self.finished or self.failed is not None:
            return
        self._service_uavs(t_s)
        if self.t_start_s is None:
            timeout = self.settings.startup_timeout_s
            if self.settings.auto_start and self.all_ready() and not any(u.reported_active for u in self._uavs.values()):
                self.start_mission(t_s)
            elif timeout and self._t_begin_s is not None and t_s - self._t_begin_s > timeout:
                self.failed = f"mission not started after {timeout:.0f} s"
                _log.error("%s: %s", self.failed, self.status())
                return
        elif self.settings.duration_s and t_s - self.t_start_s >= self.settings.duration_s:
            self.finished = True
            self._journal_end(t_s)
            return
        if self.goal is not None and self.goal.active:
            self.goal.tick(self, t_s)
        if t_s - self._last_hb_s >= 1.0:
            self._last_hb_s = t_s
            ns = int(round(t_s * 1e9))
            for u in self._uavs.values():
                u.link.offer(u.link.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
                u.link.offer(u.link.mav.timesync_encode(0, ns))

    # ----------------------------------------------------------- outputs
    def publish_map(self, t_s: float) -> None:
        """Send the authority's current map to every UAV (only its lanes)."""
        self.map_versions_s[self.authority.version] = t_s
        for u in self._uavs.values():
            u.maps.send_map(self.authority.content_for(u.index), t_s, derived=self.authority.last_change)

    def start_mission(self, t_s: float) -> None:
        """MAV_CMD_MISSION_START to every UAV not started yet (param1 = start delay, param2 = elapsed, s)."""
        delay = self.settings.start_delay_s
        if self.t_start_s is None:
            self.t_start_s = t_s + delay
            self._journal_start(t_s)
        self._start_sent = True
        for u in self._uavs.values():
            if not u.started:
                self._send_start(u, t_s)
        _log.info("mission start sent (delay %.2f s)", delay)

    def _start_params(self, t_s: float) -> tuple[float, ...]:
        assert self.t_start_s is not None
        return (max(0.0, self.t_start_s - t_s), max(0.0, t_s - self.t_start_s), 0.0, 0.0, 0.0, 0.0, 0.0)

    def _send_start(self, u: UavState, t_s: float) -> None:
        u.needs_start = False
        self.send_command(u, mavlink.MAV_CMD_MISSION_START, self._start_params(t_s), t_s)

    def send_command(self, u: UavState, command: int, params: tuple[float, ...], t_s: float) -> CommandState:
        """Send COMMAND_LONG ``command`` to ``u``, retried until acknowledged (replaces a pending one of the same id)."""
        self.command_seq += 1
        c = u.commands[command] = CommandState(command, params, t_s, t_s, seq=self.command_seq)
        self._submit_command(u, c)
        return c

    def _submit_command(self, u: UavState, c: CommandState) -> None:
        u.link.submit(u.link.mav.command_long_encode(u.system_id, _UAV_COMPONENT, c.command, c.attempts - 1, *c.params))

    def set_flight_mode(self, mode: int, t_s: float | None = None, uav_ids: Sequence[int] | None = None) -> None:
        """MAV_CMD_UAVF_SET_FLIGHT_MODE to every UAV, or to ``uav_ids`` (acknowledged and retried)."""
        t = self._now_s if t_s is None else t_s
        for u in self._uavs.values():
            if uav_ids is None or u.system_id in uav_ids:
                self.send_command(u, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE, (float(mode), 0, 0, 0, 0, 0, 0), t)

    def _event(self, t_s: float, u: UavState | None, kind: str, text: str, *, fleet: bool = False,
               severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """Record an event; ``fleet``: also STATUSTEXT to every other UAV."""
        self.events.append({"t_s": t_s, "uav": None if u is None else u.system_id, "kind": kind, "text": text})
        _log.warning("%s", text)
        if fleet:
            for other in self._uavs.values():
                if other is not u:
                    other.link.submit(other.link.mav.statustext_encode(severity, text.encode()[:50]))

    def _service_uavs(self, t_s: float) -> None:
        """Command retries and timeouts, liveness, gains confirmation, rejoin starts (every tick; O(UAVs))."""
        st = self.settings
        for u in self._uavs.values():
            for c in u.commands.values():
                if c.state != "pending" or t_s - c.t_last_s < st.command_retry_s:
                    continue
                if t_s - c.t_first_s >= st.command_timeout_s:
                    c.state, c.t_done_s = "failed", t_s
                    self._event(t_s, u, "command_failed",
                                f"UAV {u.system_id}: command {c.command} not acknowledged after {c.attempts} tries")
                    continue
                if c.command == mavlink.MAV_CMD_MISSION_START and self.t_start_s is not None:
                    c.params = self._start_params(t_s)  # the remaining delay, or the mission time elapsed
                c.attempts += 1
                c.t_last_s = t_s
                self._submit_command(u, c)
            if u.last_heard_s > -math.inf and not u.lost and t_s - u.last_heard_s > st.uav_lost_s:
                u.lost, u.lost_why = True, "silent"
                self._event(t_s, u, "uav_lost", f"UAV {u.system_id} lost: silent {t_s - u.last_heard_s:.1f}s",
                            fleet=True, severity=mavlink.MAV_SEVERITY_CRITICAL)
            elif (not u.lost and u.started and u.last_state_s > -math.inf and t_s - u.last_state_s > st.uav_lost_s):
                # it still talks (heartbeats, status) but sends no state: its autopilot is gone, or its loop
                u.lost, u.lost_why = True, "no_state"
                self._event(t_s, u, "uav_lost", f"UAV {u.system_id} lost: no state {t_s - u.last_state_s:.1f}s",
                            fleet=True, severity=mavlink.MAV_SEVERITY_CRITICAL)
            if (not u.gains_warned and self.gains is not None and not u.gains.done
                    and t_s - u.gains_set_s > st.gains_timeout_s):
                u.gains_warned = True
                self._event(t_s, u, "gains_unconfirmed", f"UAV {u.system_id}: gains v{u.gains.version} not confirmed")
            if u.needs_start and self.t_start_s is not None and self._uav_ready(u):
                self._event(t_s, u, "rejoin_start", f"UAV {u.system_id}: MISSION_START to rejoin at "
                            f"t={max(0.0, t_s - self.t_start_s):.1f}s", severity=mavlink.MAV_SEVERITY_NOTICE)
                self._send_start(u, t_s)

    def _uav_ready(self, u: UavState) -> bool:
        return u.last_status.get("map_version", 0) >= self.authority.version and (self.gains is None or u.gains.done)

    def _rejoin(self, u: UavState, t_s: float, why: str) -> None:
        """``u`` restarted: its gains and map from scratch, then (mission started) MISSION_START with the elapsed time."""
        u.restarts += 1
        u.reported_active = False
        u.commands.pop(mavlink.MAV_CMD_MISSION_START, None)
        u.last_status = {}
        u.gains = GainsSender(u.system_id)
        if self.gains is not None:
            u.gains.set_gains(self.gains_version, self.gains)
            u.gains_set_s, u.gains_warned = t_s, False
        u.maps = MapSender(u.system_id)
        u.maps.send_map(self.authority.content_for(u.index), t_s)
        u.needs_start = self.t_start_s is not None
        self._event(t_s, u, "uav_restarted", f"UAV {u.system_id} restarted ({why}): resync", fleet=True,
                    severity=mavlink.MAV_SEVERITY_WARNING)

    def all_ready(self) -> bool:
        """Every UAV reports the current map and gains versions."""
        return all(self._uav_ready(u) for u in self._uavs.values())

    # ----------------------------------------------------------- inputs
    def on_uav_message(self, uav_id: int, msg: Any, t_s: float) -> None:
        """Dispatch one accepted message from ``uav_id``'s link (messages from another system are ignored)."""
        u = self._uavs[uav_id]
        if msg.get_srcSystem() != uav_id:
            return
        u.last_heard_s = t_s
        mid = msg.get_msgId()
        own_state = mid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU and int(msg.source_system) == uav_id
        if own_state:
            u.last_state_s = t_s
            u.state_enu = (float(msg.x_m), float(msg.y_m), float(msg.z_m), float(msg.vx_m_s), float(msg.vy_m_s),
                           float(msg.vz_m_s))
            u.state_time_s = msg.time_boot_ms / 1000.0
        if u.lost and (u.lost_why == "silent" or own_state):
            u.lost, u.lost_why = False, ""
            self._event(t_s, u, "uav_back", f"UAV {u.system_id} back", fleet=True, severity=mavlink.MAV_SEVERITY_NOTICE)
        if mid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU:
            u.states_rx += 1
            if (u.reported_active and msg.time_boot_ms > 0
                    and (self._start_from_journal or (self.t_start_s is None and not self._start_sent))):
                # a restarted ground: the UAVs fly already; adopt their mission time instead of starting again
                # (after a start from the journal: refine it from the UAV's own mission time)
                self.t_start_s = t_s - msg.time_boot_ms / 1000.0
                self._start_sent = True  # a UAV reporting STANDBY gets a rejoin start (HEARTBEAT below)
                self._start_from_journal = False
                self._journal_start(t_s)
                self._event(t_s, u, "mission_adopted", f"running mission adopted at t={msg.time_boot_ms / 1000.0:.1f}s",
                            severity=mavlink.MAV_SEVERITY_NOTICE)
            if self.t_start_s is not None and t_s >= self.t_start_s and not u.started:
                u.states_withheld += 1  # not started: not a formation neighbour
                return
            if int(msg.source_system) == uav_id:
                self.authority.note_position(uav_id, float(msg.x_m), float(msg.y_m))
            # one copy for every other link it is due to (each link's codec frames it with its own header and signature)
            fwd = mavlink.MAVLink_uavf_state_enu_message(
                msg.time_boot_ms, msg.source_system, msg.x_m, msg.y_m, msg.z_m, msg.vx_m_s, msg.vy_m_s, msg.vz_m_s,
                msg.ax_m_s2, msg.ay_m_s2, msg.az_m_s2)
            src = int(msg.source_system)
            relay = self.relay
            if relay.gains is not self.gains:  # the operator commanded another formation: its neighbours
                relay = self.relay = relay.retarget(self.commanded, self.gains)
            relay.observe(fwd, t_s)
            for other in self._uavs.values():
                if other is not u and relay.due(other.system_id, src, fwd, t_s):
                    stamp = relay.time_for(other.system_id, src, int(fwd.time_boot_ms))  # on the receiver's clock
                    out = fwd if stamp == fwd.time_boot_ms else mavlink.MAVLink_uavf_state_enu_message(
                        stamp, fwd.source_system, fwd.x_m, fwd.y_m, fwd.z_m, fwd.vx_m_s, fwd.vy_m_s, fwd.vz_m_s,
                        fwd.ax_m_s2, fwd.ay_m_s2, fwd.az_m_s2)
                    other.link.offer(out, source=src, t_s=t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_MAP_ACK:
            u.maps.on_ack(msg, t_s)
            if msg.status == APPLIED:
                u.map_applied_s.setdefault(int(msg.version), t_s)
                self.authority.record_ack(uav_id, u.index, int(msg.version))
            elif u.maps.state == "stale":  # the UAV holds a version we did not issue last: issue above it
                self.authority.renumber_above(u.maps.uav_version)
                self.publish_map(t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_LINK_STATUS:
            prev = u.last_status
            if prev and (int(msg.map_version) < prev["map_version"] or int(msg.gains_version) < prev["gains_version"]):
                self._rejoin(u, t_s, f"versions map {prev['map_version']}->{int(msg.map_version)}, "
                                     f"gains {prev['gains_version']}->{int(msg.gains_version)}")
            u.last_status = {
                "map_version": int(msg.map_version), "gains_version": int(msg.gains_version),
                "bad_crc": int(msg.bad_crc), "bad_signature": int(msg.bad_signature),
                "maps_rejected": int(msg.maps_rejected), "flight_mode": int(msg.flight_mode),
                "autopilot_armed": int(getattr(msg, "autopilot_armed", 0)),
            }
            raw = getattr(msg, "autopilot_mode", b"")
            u.autopilot_mode = (raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)).rstrip("\0")
            u.gains.on_status(msg.gains_version)
            u.maps.on_status(int(msg.map_version), t_s)  # a transfer given up before the UAV was up: again
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_PLAN:
            u.plans_rx += 1
            k = max(0, min(len(msg.x_m), int(msg.count)))
            pts = [[float(x), float(y)] for x, y in zip(msg.x_m[:k], msg.y_m[:k], strict=True)]
            u.plan = {"t_s": msg.time_boot_ms / 1000.0, "map_version": int(msg.map_version), "waypoints_m": pts} \
                if k >= 2 and all(math.isfinite(c) for xy in pts for c in xy) else None
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_OBSTACLE_REPORT:
            u.reports_rx += 1
            k = max(0, min(8, int(msg.vertex_count)))
            corners = [(float(x), float(y)) for x, y in zip(msg.x_m[:k], msg.y_m[:k], strict=True)]
            rec: dict[str, Any] = {"from": uav_id, "report_id": int(msg.report_id), "t_rx_s": t_s}
            try:
                content = self.authority.add_obstacle(corners)
            except (UavfError, ValueError) as exc:
                rec["rejected"] = str(exc)
                _log.warning("obstacle report from UAV %d rejected: %s", uav_id, exc)
                content = None
            if content is not None:
                rec["map_version"] = content.version
                self.publish_map(t_s)
            self.reports.append(rec)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            u.last_heartbeat_s = t_s
            active = int(msg.system_status) == mavlink.MAV_STATE_ACTIVE
            if u.reported_active and not active:
                self._rejoin(u, t_s, "heartbeat ACTIVE->STANDBY")
            elif (not active and self._start_sent and not u.started and not u.needs_start
                  and mavlink.MAV_CMD_MISSION_START not in u.commands):
                u.needs_start = True  # e.g. after a ground restart: never sent a start by this ground
            u.reported_active = active
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            c = u.commands.get(int(msg.command))
            if c is not None and c.state == "pending":
                res = int(msg.result)
                c.result = res
                if res == mavlink.MAV_RESULT_ACCEPTED:
                    c.state, c.t_done_s = "acked", t_s
                elif res not in (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_IN_PROGRESS):
                    c.state, c.t_done_s = "rejected", t_s
                    self._event(t_s, u, "command_rejected", f"UAV {u.system_id}: command {c.command} refused ({res})")
        elif mid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            _log.info("UAV %d: %s", uav_id, msg.text)
            text = msg.text.decode(errors="replace") if isinstance(msg.text, (bytes, bytearray)) else str(msg.text)
            # the UAV's own words (map applied/rejected, flight mode, watchdog, failsafe) for the operator's event log
            self.events.append({"t_s": t_s, "uav": uav_id, "kind": "uav_text", "text": f"UAV {uav_id}: {text.rstrip(chr(0))}",
                                "severity": int(msg.severity)})

    def on_operator(self, line: str, t_s: float) -> dict[str, Any]:
        """Execute one operator command line; returns the JSON-ready answer (``ok``, and ``error`` when not)."""
        words = line.split()
        if not words:
            return {"ok": False, "error": "empty command"}
        cmd, rest = words[0].lower(), words[1:]
        from groundstation.operator import extended_command  # the console's commands (targets, formation, map, events)

        answer = extended_command(self, cmd, rest, t_s)
        if answer is not None:
            return answer
        if cmd == "start":
            self.start_mission(t_s)
            return {"ok": True}
        if cmd in _MODES:
            self.set_flight_mode(_MODES[cmd], t_s)
            return {"ok": True}
        if cmd == "status":
            return {"ok": True, "status": self.status()}
        if cmd == "stop":
            self.finished = True
            self._journal_end(t_s)
            t_m = None if self.t_start_s is None else t_s - self.t_start_s
            self._event(t_s, None, "mission_stopped", "mission stopped by the operator"
                        + ("" if t_m is None else f" at t={t_m:.1f}s"), severity=mavlink.MAV_SEVERITY_NOTICE)
            return {"ok": True}
        if cmd == "obstacle":
            try:
                confirm = bool(rest) and rest[-1].lower() in ("confirm", "force")
                xy = [float(w) for w in (rest[:-1] if confirm else rest)]
                if len(xy) < 6 or len(xy) % 2:
                    raise ValueError("needs at least 3 corners: X1 Y1 X2 Y2 X3 Y3 ... [confirm]")
                content = self.authority.add_obstacle(list(zip(xy[0::2], xy[1::2], strict=True)), confirm=confirm,
                                                      check_cover=True)
            except (ValueError, UavfError) as exc:
                return {"ok": False, "error": str(exc)}
            if content is None:
                return {"ok": True, "note": "already known"}
            self.operator_obstacles.append({"t_s": t_s, "map_version": content.version,
                                            "corners_m": self.authority.world.obstacles[-1].vertices_m.tolist()})
            self.publish_map(t_s)
            return {"ok": True, "map_version": content.version}
        from groundstation.operator import EXTENDED_COMMANDS

        return {"ok": False, "error": f"unknown command {cmd!r} ({', '.join(OPERATOR_COMMANDS + EXTENDED_COMMANDS)})"}

    # ----------------------------------------------------------- reports
    def status(self) -> dict[str, Any]:
        """Per-UAV link state, for the operator."""
        return {
            "map_version": self.authority.version,
            "started": self.t_start_s is not None,
            "all_started": self.t_start_s is not None and all(u.started for u in self._uavs.values()),
            "uavs": {u.system_id: {"status": u.last_status, "map": u.maps.state, "gains_done": u.gains.done,
                                   "bad_crc": u.link.codec.counters.bad_crc,
                                   "security_rejects": u.link.codec.counters.security_rejects,
                                   "started": u.started, "start_acknowledged": u.start_acked,
                                   "lost": u.lost, "restarts": u.restarts,
                                   "heard_age_s": None if u.last_heard_s == -math.inf else self._now_s - u.last_heard_s,
                                   "heartbeat_age_s": (None if u.last_heartbeat_s == -math.inf
                                                       else self._now_s - u.last_heartbeat_s),
                                   "commands": {str(k): c.as_dict(self._now_s) for k, c in u.commands.items()}}
                     for u in self._uavs.values()},
        }

    def metrics(self, t0_s: float) -> dict[str, Any]:
        """JSON-ready counters and delivery times (times in seconds since ``t0_s``, ground clock)."""
        reports = [dict(r, t_rx_s=r["t_rx_s"] - t0_s) for r in self.reports]
        return {
            "mission": self.mission.name,
            "precompute_s": self.precompute_s,
            "t_start_s": None if self.t_start_s is None else self.t_start_s - t0_s,
            "map_versions_s": {str(v): t - t0_s for v, t in self.map_versions_s.items()},
            "map_history": self.authority.history,
            "formation_history": [dict(h, t_s=h["t_s"] - t0_s) for h in self.formation_history],
            "operator_obstacles": [dict(o, t_s=o["t_s"] - t0_s) for o in self.operator_obstacles],
            "reports": reports,
            "events": [dict(e, t_s=e["t_s"] - t0_s) for e in self.events],
            "relay": self.relay.counters.as_dict(),
            "links": {
                str(u.system_id): {
                    "codec": u.link.codec.counters.as_dict(),
                    "bytes_by_class": dict(u.link.sched.counters.bytes_by_class),
                    "bytes_by_type": dict(u.link.sched.counters.bytes_by_type),
                    "superseded": u.link.sched.counters.superseded,
                    "map_sender": u.maps.counters.as_dict(),
                    "map_applied_s": {str(v): t - t0_s for v, t in u.map_applied_s.items()},
                    "gains_rounds": u.gains.rounds,
                    "gains_done": u.gains.done,
                    "last_status": u.last_status,
                    "states_rx": u.states_rx,
                    "states_withheld": u.states_withheld,
                    "reports_rx": u.reports_rx,
                    "plans_rx": u.plans_rx,
                    "autopilot_mode": u.autopilot_mode,
                    "restarts": u.restarts,
                    "started": u.started,
                }
                for u in self._uavs.values()
            },
        }


def _pull(u: UavState, attr: str) -> Callable[[float], Any | None]:
    """A scheduler source pulling from ``u.<attr>`` (the sender in place at the time of the pull)."""
    def pull(now_s: float) -> Any | None:
        return getattr(u, attr).next_message(now_s)
    return pull


def _idle(u: UavState, attr: str) -> Callable[[], bool]:
    def idle() -> bool:
        return bool(getattr(u, attr).pull_idle())
    return idle

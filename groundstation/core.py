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
  source UAV, to every other UAV's scheduler;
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
  (:attr:`GroundCore.failed`) and the mission duration (:attr:`GroundCore.finished`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from groundstation.authority import GainsSender, MapAuthority, mission_gains
from groundstation.journal import MapJournal
from onboard.errors import UavfError
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.mapsync import APPLIED, MapSender
from onboard.link.scheduler import SchedulerSettings
from onboard.link.tlog import TlogWriter
from onboard.mission.schema import Scenario
from onboard.settings import SettingError

__all__ = ["GroundCoreSettings", "GroundCore", "UavState", "OPERATOR_COMMANDS"]

_log = logging.getLogger(__name__)

#: The operator's command words.
OPERATOR_COMMANDS = ("start", "hold", "auto", "safe", "status", "obstacle", "stop")
_MODES = {"hold": mavlink.UAVF_FLIGHT_MODE_HOLD, "auto": mavlink.UAVF_FLIGHT_MODE_AUTO, "safe": mavlink.UAVF_FLIGHT_MODE_SAFE}
_GCS_COMPONENT = 190
_UAV_COMPONENT = 191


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
    """

    system_id: int = 255
    start_delay_s: float = 2.0
    auto_start: bool = True
    startup_timeout_s: float = 0.0
    duration_s: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.system_id, bool) or not isinstance(self.system_id, int) or not 1 <= self.system_id <= 255:
            raise SettingError("system_id", f"must be an integer 1..255, got {self.system_id!r}")
        for name in ("start_delay_s", "startup_timeout_s", "duration_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise SettingError(name, f"must be a finite number >= 0, got {v!r}")
        if self.start_delay_s >= 60:
            raise SettingError("start_delay_s", f"must be in [0, 60) s, got {self.start_delay_s}")
        if not isinstance(self.auto_start, bool):
            raise SettingError("auto_start", f"must be true or false, got {self.auto_start!r}")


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
        every new version journalled before it is sent (None: nothing persisted).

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
        #: the safe-mode gains (None for ``formation.shape: none``: every UAV holds its own course)
        self.gains = mission_gains(mission) if mission.in_formation else None
        self.gains_version = 1
        tlogs = tlogs or {}
        self._uavs: dict[int, UavState] = {}
        for u in self.uav_ids:
            if signing_clock is None:  # the codec's default: Unix time
                codec = MavCodec(settings.system_id, _GCS_COMPONENT, key, link_id=u, tlog=tlogs.get(u))
            else:
                codec = MavCodec(settings.system_id, _GCS_COMPONENT, key, link_id=u, tlog=tlogs.get(u), clock=signing_clock)
            link = LinkEndpoint(codec, scheduler)
            maps, gs = MapSender(u), GainsSender(u)
            link.add_source(maps.next_message)
            link.add_source(gs.next_message)
            self._uavs[u] = UavState(u, ids.index(u), link, maps, gs)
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
        self.publish_map(t_s)
        for u in self._uavs.values():
            if self.gains is not None:
                u.gains.set_gains(self.gains_version, self.gains)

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
        if self.finished or self.failed is not None:
            return
        if self.t_start_s is None:
            timeout = self.settings.startup_timeout_s
            if self.settings.auto_start and self.all_ready():
                self.start_mission(t_s)
            elif timeout and self._t_begin_s is not None and t_s - self._t_begin_s > timeout:
                self.failed = f"mission not started after {timeout:.0f} s"
                _log.error("%s: %s", self.failed, self.status())
                return
        elif self.settings.duration_s and t_s - self.t_start_s >= self.settings.duration_s:
            self.finished = True
            return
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
        """MAV_CMD_MISSION_START to every UAV (param1 = start delay, s)."""
        delay = self.settings.start_delay_s
        if self.t_start_s is None:
            self.t_start_s = t_s + delay
        for u in self._uavs.values():
            u.link.submit(u.link.mav.command_long_encode(
                u.system_id, _UAV_COMPONENT, mavlink.MAV_CMD_MISSION_START, 0, delay, 0, 0, 0, 0, 0, 0))
        _log.info("mission start sent (delay %.2f s)", delay)

    def set_flight_mode(self, mode: int) -> None:
        """MAV_CMD_UAVF_SET_FLIGHT_MODE to every UAV."""
        for u in self._uavs.values():
            u.link.submit(u.link.mav.command_long_encode(
                u.system_id, _UAV_COMPONENT, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE, 0, float(mode), 0, 0, 0, 0, 0, 0))

    def all_ready(self) -> bool:
        """Every UAV reports the current map and gains versions."""
        v = self.authority.version
        return all(u.last_status.get("map_version", 0) >= v and (u.gains.done or self.gains is None) for u in self._uavs.values())

    # ----------------------------------------------------------- inputs
    def on_uav_message(self, uav_id: int, msg: Any, t_s: float) -> None:
        """Dispatch one accepted message from ``uav_id``'s link (messages from another system are ignored)."""
        u = self._uavs[uav_id]
        if msg.get_srcSystem() != uav_id:
            return
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU:
            u.states_rx += 1
            if int(msg.source_system) == uav_id:
                self.authority.note_position(uav_id, float(msg.x_m), float(msg.y_m))
            for other in self._uavs.values():
                if other is not u:
                    fwd = mavlink.MAVLink_uavf_state_enu_message(
                        msg.time_boot_ms, msg.source_system, msg.x_m, msg.y_m, msg.z_m, msg.vx_m_s, msg.vy_m_s, msg.vz_m_s,
                        msg.ax_m_s2, msg.ay_m_s2, msg.az_m_s2)
                    other.link.offer(fwd, source=int(msg.source_system))
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_MAP_ACK:
            u.maps.on_ack(msg, t_s)
            if msg.status == APPLIED:
                u.map_applied_s.setdefault(int(msg.version), t_s)
                self.authority.record_ack(uav_id, u.index, int(msg.version))
            elif u.maps.state == "stale":  # the UAV holds a version we did not issue last: issue above it
                self.authority.renumber_above(u.maps.uav_version)
                self.publish_map(t_s)
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_LINK_STATUS:
            u.last_status = {
                "map_version": int(msg.map_version), "gains_version": int(msg.gains_version),
                "bad_crc": int(msg.bad_crc), "bad_signature": int(msg.bad_signature),
                "maps_rejected": int(msg.maps_rejected), "flight_mode": int(msg.flight_mode),
            }
            u.gains.on_status(msg.gains_version)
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
        elif mid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            _log.info("UAV %d: %s", uav_id, msg.text)

    def on_operator(self, line: str, t_s: float) -> dict[str, Any]:
        """Execute one operator command line; returns the JSON-ready answer (``ok``, and ``error`` when not)."""
        words = line.split()
        if not words:
            return {"ok": False, "error": "empty command"}
        cmd, rest = words[0].lower(), words[1:]
        if cmd == "start":
            self.start_mission(t_s)
            return {"ok": True}
        if cmd in _MODES:
            self.set_flight_mode(_MODES[cmd])
            return {"ok": True}
        if cmd == "status":
            return {"ok": True, "status": self.status()}
        if cmd == "stop":
            self.finished = True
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
            self.publish_map(t_s)
            return {"ok": True, "map_version": content.version}
        return {"ok": False, "error": f"unknown command {cmd!r} ({', '.join(OPERATOR_COMMANDS)})"}

    # ----------------------------------------------------------- reports
    def status(self) -> dict[str, Any]:
        """Per-UAV link state, for the operator."""
        return {
            "map_version": self.authority.version,
            "started": self.t_start_s is not None,
            "uavs": {u.system_id: {"status": u.last_status, "map": u.maps.state, "gains_done": u.gains.done,
                                   "bad_crc": u.link.codec.counters.bad_crc,
                                   "security_rejects": u.link.codec.counters.security_rejects}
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
            "reports": reports,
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
                    "reports_rx": u.reports_rx,
                }
                for u in self._uavs.values()
            },
        }

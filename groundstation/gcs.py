"""``uavf gcs``: the ground station (paper Sec. IV-F: the base station behind a 115.2 kb/s modem).

One serial link per UAV; per link a signed :class:`~onboard.link.codec.MavCodec`
recording a ``.tlog``, a :class:`~onboard.link.scheduler.LinkScheduler`
(commands > map/gains > telemetry, within 11,520 B/s), a
:class:`~onboard.link.mapsync.MapSender` and a
:class:`~groundstation.authority.GainsSender`.  One loop (``select`` over all
ports, at most 10 ms per turn):

* **neighbour relay**: each UAV's UAVF_STATE_ENU (10 Hz) is offered, latest-wins
  per source UAV, to every other UAV's scheduler;
* **map**: the :class:`~groundstation.authority.MapAuthority` sends version 1 to
  every UAV; a UAVF_OBSTACLE_REPORT grows the map (incremental graph update)
  and the new version goes to every UAV (as a delta when possible);
* **gains**: the LQR is solved once for the mission's formation and repeated
  to each UAV until its UAVF_LINK_STATUS reports it;
* **start**: once every UAV reports the current map and gains (``auto_start``)
  or on the operator's ``start``, MAV_CMD_MISSION_START with a short delay
  (param1, s) so that the UAVs start together;
* **operator commands**: text lines over UDP on 127.0.0.1 (``command_port``):
  ``start``, ``hold``, ``auto``, ``status``, ``obstacle X1 Y1 X2 Y2 X3 Y3 ...``
  (ENU m), ``stop``; each answered with one JSON line;
* HEARTBEAT and TIMESYNC at 1 Hz per link.

At exit ``gcs_metrics.json`` (counters per link, map/gains delivery times,
mission start time) is written beside the tlogs.
"""

from __future__ import annotations

import json
import logging
import math
import select
import signal
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.errors import ConfigError, UavfError
from onboard.link.codec import MavCodec
from onboard.link.keys import load_key
from onboard.link.mapsync import APPLIED, MapSender
from onboard.link.scheduler import LinkScheduler
from onboard.link.tlog import TlogWriter
from onboard.link.transport import SerialTransport, open_serial

from groundstation.authority import GainsSender, MapAuthority, mission_gains

__all__ = ["LinkConfig", "GcsConfig", "load_gcs_config", "GroundStation", "UavLink"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkConfig:
    """One UAV's ground link.

    Attributes
    ----------
    serial_device:
        Ground-side serial port (radio modem, or a ``uavf link`` ground pty).
    system_id:
        The UAV's system id (its vehicle id in the mission file).
    """

    serial_device: str
    system_id: int


@dataclass(frozen=True)
class GcsConfig:
    """Ground-station settings (YAML keys are the field names).

    Attributes
    ----------
    links:
        One entry per UAV.
    mission_file:
        Scenario YAML: fleet, formation, known obstacles, danger settings.
    key_file:
        32-byte signing key shared with the UAVs.
    baud:
        Serial line rate, bit/s.
    system_id:
        The ground station's MAVLink system id.
    log_dir:
        Directory for ``gcs_link<ID>.tlog`` and ``gcs_metrics.json``.
    command_port:
        UDP port on 127.0.0.1 for operator commands (0: none).
    auto_start:
        Start the mission as soon as every UAV flies on the current map and gains.
    start_delay_s:
        Delay carried by MAV_CMD_MISSION_START, s.
    duration_s:
        Stop this long after the mission start, s (0: run until stopped).
    startup_timeout_s:
        Give up (exit status 1) if the mission has not started after this long, s (0: never).
    """

    links: list[LinkConfig]
    mission_file: str
    key_file: str
    baud: int = 115_200
    system_id: int = 255
    log_dir: str = "."
    command_port: int = 0
    auto_start: bool = True
    start_delay_s: float = 0.5
    duration_s: float = 0.0
    startup_timeout_s: float = 0.0

    def __post_init__(self) -> None:
        from onboard.settings import SettingError

        if not self.links:
            raise SettingError("links", "at least one link is needed")
        ids = [lk.system_id for lk in self.links]
        if len(set(ids)) != len(ids):
            raise SettingError("links", f"duplicate system ids {ids}")
        if not 0 <= self.command_port <= 65535:
            raise SettingError("command_port", f"must be 0..65535, got {self.command_port}")
        if not 0 <= self.start_delay_s < 60:
            raise SettingError("start_delay_s", f"must be in [0, 60) s, got {self.start_delay_s}")


def load_gcs_config(path: str | None, overrides: dict[str, Any]) -> GcsConfig:
    """Read a ground-station YAML config (optional) and apply ``overrides`` (None values ignored).

    ``overrides["links"]`` may be a list of ``"DEVICE:SYSID"`` strings.
    """
    from onboard.mission.loader import build

    data: dict[str, Any] = {}
    source = "command line"
    if path is not None:
        source = str(path)
        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
        except FileNotFoundError:
            raise ConfigError(source, "", "no such file") from None
        except yaml.YAMLError as exc:
            raise ConfigError(source, "", f"not valid YAML: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(source, "", "expected a mapping of settings")
        for key in ("mission_file", "key_file", "log_dir"):
            if isinstance(data.get(key), str) and not Path(data[key]).is_absolute():
                data[key] = str(p.resolve().parent / data[key])
    links = overrides.pop("links", None)
    if links:
        parsed = []
        for s in links:
            dev, _, sid = str(s).rpartition(":")
            if not dev or not sid.isdigit():
                raise ConfigError(source, "links", f"expected DEVICE:SYSID, got {s!r}")
            parsed.append({"serial_device": dev, "system_id": int(sid)})
        data["links"] = parsed
    data.update({k: v for k, v in overrides.items() if v is not None})
    return build(GcsConfig, data, source)


@dataclass
class UavLink:
    """Everything the ground station keeps per UAV."""

    system_id: int
    port: SerialTransport
    codec: MavCodec
    sched: LinkScheduler
    maps: MapSender
    gains: GainsSender
    tlog: TlogWriter
    last_status: dict[str, int] = field(default_factory=dict)
    last_heartbeat_s: float = -math.inf
    map_applied_s: dict[int, float] = field(default_factory=dict)
    states_rx: int = 0
    reports_rx: int = 0


class GroundStation:
    """The ground-station process (see the module docstring).

    Parameters
    ----------
    config:
        Validated settings.
    """

    def __init__(self, config: GcsConfig) -> None:
        from onboard.mission.schema import load_scenario

        self.config = config
        self.mission = load_scenario(config.mission_file)
        ids = [v.id for v in self.mission.vehicles]
        for lk in config.links:
            if lk.system_id not in ids:
                raise ConfigError(config.mission_file, "vehicles", f"link system id {lk.system_id} is not a vehicle id {ids}")
        key = load_key(config.key_file)
        self.log_dir = Path(config.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        self.authority = MapAuthority(self.mission)
        self.gains = mission_gains(self.mission)
        self.precompute_s = time.perf_counter() - t0
        self.gains_version = 1
        self.links: list[UavLink] = []
        try:
            for lk in config.links:
                port = open_serial(lk.serial_device, config.baud)
                tlog = TlogWriter(self.log_dir / f"gcs_link{lk.system_id}.tlog")
                codec = MavCodec(config.system_id, 190, key, link_id=lk.system_id, tlog=tlog)
                sched = LinkScheduler(codec.encode)
                sender = MapSender(lk.system_id)
                gs = GainsSender(lk.system_id)
                sched.add_source(sender.next_message)
                sched.add_source(gs.next_message)
                self.links.append(UavLink(lk.system_id, port, codec, sched, sender, gs, tlog))
        except UavfError:
            for u in self.links:
                u.port.close()
            raise
        self._by_id = {u.system_id: u for u in self.links}
        self._cmd_sock: socket.socket | None = None
        if config.command_port:
            self._cmd_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self._cmd_sock.bind(("127.0.0.1", config.command_port))
            except OSError as exc:
                self._cmd_sock.close()
                raise ConfigError("command_port", "", f"cannot bind UDP 127.0.0.1:{config.command_port}: {exc.strerror}") from None
            self._cmd_sock.setblocking(False)
        self.t_start_mono: float | None = None
        self.t_created = time.monotonic()
        self.map_versions_s: dict[int, float] = {}
        self.reports: list[dict[str, Any]] = []
        self._stop = False
        self._last_hb_s = -math.inf
        _log.info("ground station: %d links, map v1 %s, precompute %.3f s", len(self.links),
                  [repr(lane.graph) for lane in self.authority.world.lanes][:1], self.precompute_s)

    # ----------------------------------------------------------- outputs
    def publish_map(self, now_s: float) -> None:
        """Send the authority's current map to every UAV."""
        self.map_versions_s[self.authority.version] = now_s
        ids = [v.id for v in self.mission.vehicles]
        for u in self.links:
            u.maps.send_map(self.authority.content_for(ids.index(u.system_id)), now_s,
                            derived=self.authority.last_change)

    def start_mission(self, now_s: float) -> None:
        """MAV_CMD_MISSION_START to every UAV (param1 = start delay, s)."""
        if self.t_start_mono is None:
            self.t_start_mono = now_s + self.config.start_delay_s
        for u in self.links:
            u.sched.submit(u.codec.mav.command_long_encode(
                u.system_id, 191, mavlink.MAV_CMD_MISSION_START, 0, self.config.start_delay_s, 0, 0, 0, 0, 0, 0))
        _log.info("mission start sent (delay %.2f s)", self.config.start_delay_s)

    def set_flight_mode(self, mode: int) -> None:
        """MAV_CMD_UAVF_SET_FLIGHT_MODE to every UAV."""
        for u in self.links:
            u.sched.submit(u.codec.mav.command_long_encode(
                u.system_id, 191, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE, 0, float(mode), 0, 0, 0, 0, 0, 0))

    def all_ready(self) -> bool:
        """Every UAV reports the current map and gains versions."""
        return all(
            u.last_status.get("map_version", 0) >= self.authority.version and u.gains.done for u in self.links
        )

    # ----------------------------------------------------------- inputs
    def on_message(self, u: UavLink, msg: Any, now_s: float) -> None:
        """Dispatch one accepted message from UAV ``u``."""
        if msg.get_srcSystem() != u.system_id:
            return
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU:
            u.states_rx += 1
            for other in self.links:
                if other is not u:
                    fwd = mavlink.MAVLink_uavf_state_enu_message(
                        msg.time_boot_ms, msg.source_system, msg.x_m, msg.y_m, msg.z_m, msg.vx_m_s, msg.vy_m_s, msg.vz_m_s)
                    other.sched.offer(fwd, source=int(msg.source_system))
        elif mid == mavlink.MAVLINK_MSG_ID_UAVF_MAP_ACK:
            u.maps.on_ack(msg, now_s)
            if msg.status == APPLIED:
                u.map_applied_s.setdefault(int(msg.version), now_s)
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
            corners = [(float(x), float(y)) for x, y in zip(msg.x_m[:k], msg.y_m[:k])]
            rec: dict[str, Any] = {"from": u.system_id, "report_id": int(msg.report_id), "t_rx_s": now_s - self.t_created}
            try:
                content = self.authority.add_obstacle(corners)
            except (UavfError, ValueError) as exc:
                rec["rejected"] = str(exc)
                _log.warning("obstacle report from UAV %d rejected: %s", u.system_id, exc)
                content = None
            if content is not None:
                rec["map_version"] = content.version
                self.publish_map(now_s)
            self.reports.append(rec)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            u.last_heartbeat_s = now_s
        elif mid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            _log.info("UAV %d: %s", u.system_id, msg.text)

    def on_operator(self, line: str, now_s: float) -> dict[str, Any]:
        """Execute one operator command line; returns the JSON-ready answer."""
        words = line.split()
        if not words:
            return {"ok": False, "error": "empty command"}
        cmd, rest = words[0].lower(), words[1:]
        if cmd == "start":
            self.start_mission(now_s)
            return {"ok": True}
        if cmd in ("hold", "auto", "safe"):
            self.set_flight_mode({"hold": mavlink.UAVF_FLIGHT_MODE_HOLD, "auto": mavlink.UAVF_FLIGHT_MODE_AUTO,
                                  "safe": mavlink.UAVF_FLIGHT_MODE_SAFE}[cmd])
            return {"ok": True}
        if cmd == "status":
            return {"ok": True, "status": self.status()}
        if cmd == "stop":
            self._stop = True
            return {"ok": True}
        if cmd == "obstacle":
            try:
                xy = [float(w) for w in rest]
                if len(xy) < 6 or len(xy) % 2:
                    raise ValueError("needs at least 3 corners: X1 Y1 X2 Y2 X3 Y3 ...")
                content = self.authority.add_obstacle(list(zip(xy[0::2], xy[1::2])))
            except (ValueError, UavfError) as exc:
                return {"ok": False, "error": str(exc)}
            if content is None:
                return {"ok": True, "note": "already known"}
            self.publish_map(now_s)
            return {"ok": True, "map_version": content.version}
        return {"ok": False, "error": f"unknown command {cmd!r} (start, hold, auto, safe, status, obstacle, stop)"}

    def status(self) -> dict[str, Any]:
        """Per-UAV link state, for the operator."""
        return {
            "map_version": self.authority.version,
            "started": self.t_start_mono is not None,
            "uavs": {u.system_id: {"status": u.last_status, "map": u.maps.state, "gains_done": u.gains.done,
                                   "bad_crc": u.codec.counters.bad_crc, "security_rejects": u.codec.counters.security_rejects}
                     for u in self.links},
        }

    # ----------------------------------------------------------- loop
    def request_stop(self, *_: object) -> None:
        """Ask the loop to end (signal-handler safe)."""
        self._stop = True

    def _periodic(self, now_s: float) -> None:
        if now_s - self._last_hb_s < 1.0:
            return
        self._last_hb_s = now_s
        for u in self.links:
            u.sched.offer(u.codec.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
            u.sched.offer(u.codec.mav.timesync_encode(0, time.monotonic_ns()))

    def run(self) -> int:
        """The loop; returns the exit status (1 if the mission never started within ``startup_timeout_s``)."""
        old = [signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)]
        status = 0
        try:
            now = time.monotonic()
            self.publish_map(now)
            for u in self.links:
                u.gains.set_gains(self.gains_version, self.gains)
            fds = [u.port.fileno() for u in self.links] + ([self._cmd_sock.fileno()] if self._cmd_sock else [])
            while not self._stop:
                select.select(fds, [], [], 0.01)
                now = time.monotonic()
                for u in self.links:
                    for _ in range(16):
                        data = u.port.read(4096)
                        if not data:
                            break
                        for msg in u.codec.feed(data):
                            self.on_message(u, msg, now)
                self._operator(now)
                if self.t_start_mono is None:
                    if self.config.auto_start and self.all_ready():
                        self.start_mission(now)
                    elif self.config.startup_timeout_s and now - self.t_created > self.config.startup_timeout_s:
                        _log.error("mission not started after %.0f s: %s", self.config.startup_timeout_s, self.status())
                        status = 1
                        break
                elif self.config.duration_s and now - self.t_start_mono >= self.config.duration_s:
                    break
                self._periodic(now)
                for u in self.links:
                    for frame in u.sched.poll(now):
                        u.port.write(frame)
            return status
        finally:
            for s, h in zip((signal.SIGTERM, signal.SIGINT), old):
                signal.signal(s, h)
            self.shutdown()

    def _operator(self, now_s: float) -> None:
        if self._cmd_sock is None:
            return
        while True:
            try:
                data, addr = self._cmd_sock.recvfrom(4096)
            except BlockingIOError:
                return
            answer = self.on_operator(data.decode(errors="replace").strip(), now_s)
            self._cmd_sock.sendto((json.dumps(answer) + "\n").encode(), addr)

    def shutdown(self) -> None:
        """Close ports and tlogs, write ``gcs_metrics.json``."""
        for u in self.links:
            u.port.close()
            u.tlog.close()
        if self._cmd_sock is not None:
            self._cmd_sock.close()
        (self.log_dir / "gcs_metrics.json").write_text(json.dumps(self.metrics(), indent=1))

    def metrics(self) -> dict[str, Any]:
        """JSON-ready counters and delivery times (seconds since the ground station started)."""
        t0 = self.t_created
        return {
            "mission": self.mission.name,
            "precompute_s": self.precompute_s,
            "t_start_s": None if self.t_start_mono is None else self.t_start_mono - t0,
            "map_versions_s": {str(v): t - t0 for v, t in self.map_versions_s.items()},
            "map_history": self.authority.history,
            "reports": self.reports,
            "links": {
                str(u.system_id): {
                    "codec": u.codec.counters.as_dict(),
                    "bytes_by_class": dict(u.sched.counters.bytes_by_class),
                    "bytes_by_type": dict(u.sched.counters.bytes_by_type),
                    "superseded": u.sched.counters.superseded,
                    "map_sender": u.maps.counters.as_dict(),
                    "map_applied_s": {str(v): t - t0 for v, t in u.map_applied_s.items()},
                    "gains_rounds": u.gains.rounds,
                    "gains_done": u.gains.done,
                    "last_status": u.last_status,
                    "states_rx": u.states_rx,
                    "reports_rx": u.reports_rx,
                }
                for u in self.links
            },
        }

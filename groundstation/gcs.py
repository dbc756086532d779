"""``uavf gcs``: the ground station's driver (paper Sec. IV-F: the base station behind a 115.2 kb/s modem).

What the ground station decides lives in :class:`groundstation.core.GroundCore`
(map authority, gains, neighbour relay, start, operator commands, metrics;
no I/O, no clock).  This driver gives it the world: the configuration, one
ground link per UAV (:mod:`onboard.link.links`: serial port, UDP or TCP), a
``.tlog`` per link, the operator's UDP socket on 127.0.0.1 (``command_port``; every
datagram starts with the ``command_token_file``'s token unless ``command_allow_unauthenticated``),
SIGTERM/SIGINT, a :class:`onboard.ports.Clock` (real time, or ``speedup``
times faster) and one ``select`` loop over all ports (at most 10 ms per turn).
``gcs_metrics.json`` is written beside the tlogs every :data:`METRICS_PERIOD_S`
of real time and at exit (atomic replace); tlogs are appended and flushed at most
0.25 s after each record.  A link whose port fails at run time is reopened with
back-off (:class:`onboard.link.links.ReconnectingLink`); the other links and the
operator port carry on.  SIGTERM/SIGINT stop the loop; the handlers stay
installed until the shutdown has written the metrics.  Settings: :mod:`groundstation.config`
(re-exported here).
"""

from __future__ import annotations

import hmac
import json
import logging
import select
import signal
import socket
import time
from pathlib import Path
from typing import Any

from groundstation.config import GcsConfig, LinkConfig, load_gcs_config
from groundstation.core import GroundCore
from groundstation.journal import MapJournal
from onboard.errors import ConfigError, UavfError
from onboard.link.jsonfile import write_json_atomic
from onboard.link.keys import load_key, load_token
from onboard.link.links import ReconnectingLink, SelectableLink, open_ground_link
from onboard.link.tlog import TlogWriter
from onboard.ports import Clock, MonotonicClock, ScaledClock
from onboard.program.paths import ensure_writable_dir

__all__ = ["LinkConfig", "GcsConfig", "load_gcs_config", "GroundStation", "METRICS_PERIOD_S"]

_log = logging.getLogger(__name__)
#: ``gcs_metrics.json`` is rewritten this often while running, s of real time.
METRICS_PERIOD_S = 5.0


class GroundStation:
    """The ``uavf gcs`` process: opens everything, runs the loop around a :class:`GroundCore`.

    Parameters
    ----------
    config:
        Validated settings.
    clock:
        The time line (default: real time, or :class:`~onboard.ports.ScaledClock` for ``speedup`` != 1).
    """

    def __init__(self, config: GcsConfig, clock: Clock | None = None) -> None:
        from onboard.mission.schema import load_scenario

        self.config = config
        self.clock: Clock = clock or (MonotonicClock() if config.speedup == 1 else ScaledClock(config.speedup))
        self.mission = load_scenario(config.mission_file)
        ids = [v.id for v in self.mission.vehicles]
        for lk in config.links:
            if lk.system_id not in ids:
                raise ConfigError(config.mission_file, "vehicles", f"link system id {lk.system_id} is not a vehicle id {ids}")
        key = load_key(config.key_file, insecure=config.insecure_key)
        self._token = load_token(config.command_token_file, config.insecure_key) if config.command_token_file else None
        self.operator_rejected = 0  #: command datagrams refused for a missing or wrong token
        self.log_dir = ensure_writable_dir(config.log_dir)  # a configuration error (exit 2) before any port is opened
        self.ports: dict[int, ReconnectingLink] = {}
        self.tlogs: dict[int, TlogWriter] = {}
        self.journal: MapJournal | None = None
        self._cmd_sock: socket.socket | None = None
        try:
            for lk in config.links:
                self.ports[lk.system_id] = ReconnectingLink(lk.link_address(), config.baud, _open)
                self.tlogs[lk.system_id] = TlogWriter(self.log_dir / f"gcs_link{lk.system_id}.tlog")
            if config.command_port:
                self._cmd_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    self._cmd_sock.bind(("127.0.0.1", config.command_port))
                except OSError as exc:
                    where = f"UDP 127.0.0.1:{config.command_port}"
                    raise ConfigError("command_port", "", f"cannot bind {where}: {exc.strerror}") from None
                self._cmd_sock.setblocking(False)
            t0 = time.perf_counter()
            self.journal = MapJournal.open(config.journal_path(), self.mission)
            self.core = GroundCore(self.mission, key, list(self.ports), config.core_settings(), tlogs=self.tlogs,
                                   journal=self.journal)
            self.core.precompute_s = time.perf_counter() - t0
        except UavfError:
            self._close()
            raise
        self.t_created = self.clock.now_s()
        self._stop = False
        self._stopping = False
        _log.info("ground station: %d links, map v1 %s, precompute %.3f s", len(self.ports),
                  [repr(lane.graph) for lane in self.core.authority.world.lanes][:1], self.core.precompute_s)

    def request_stop(self, *_: object) -> None:
        """Ask the loop to end (signal-handler safe)."""
        if self._stopping:
            _log.warning("ground station: stop requested again during the shutdown; finishing it")
        self._stop = True

    def on_operator(self, line: str, now_s: float) -> dict[str, Any]:
        """One operator command line (see :meth:`GroundCore.on_operator`)."""
        return self.core.on_operator(line, now_s)

    def status(self) -> dict[str, Any]:
        """Per-UAV link state, for the operator."""
        return self.core.status()

    def run(self) -> int:
        """The loop; returns the exit status (1 if the mission never started within ``startup_timeout_s``)."""
        old = [signal.signal(s, self.request_stop) for s in (signal.SIGTERM, signal.SIGINT)]
        core = self.core
        wait_s = max(0.001, 0.01 / self.config.speedup)
        next_metrics_s = time.monotonic() + METRICS_PERIOD_S
        try:
            core.begin(self.clock.now_s())
            cmd_fds = [self._cmd_sock.fileno()] if self._cmd_sock else []
            while not (self._stop or core.finished or core.failed):
                # a reopened port has a new descriptor: ask every turn
                select.select([p.fileno() for p in self.ports.values()] + cmd_fds, [], [], wait_s)
                now = self.clock.now_s()
                for sid, port in self.ports.items():
                    for _ in range(16):
                        data = port.read(4096)
                        if not data:
                            break
                        core.receive(sid, data, now)
                self._operator(now)
                core.tick(now)
                for sid, port in self.ports.items():
                    for frame in core.transmit(sid, now):
                        port.write(frame)
                for tlog in self.tlogs.values():
                    tlog.poll()
                if time.monotonic() >= next_metrics_s:
                    next_metrics_s = time.monotonic() + METRICS_PERIOD_S
                    self._write_metrics_safely()
            return 1 if core.failed else 0
        finally:
            try:
                self.shutdown()  # under our handlers: a second SIGTERM cannot cut it short
            finally:
                for s, h in zip((signal.SIGTERM, signal.SIGINT), old, strict=True):
                    signal.signal(s, h)

    def _operator(self, now_s: float) -> None:
        if self._cmd_sock is None:
            return
        while True:
            try:
                data, addr = self._cmd_sock.recvfrom(4096)
            except BlockingIOError:
                return
            line = self._authenticate(data.decode(errors="replace").strip())
            if line is None:
                self.operator_rejected += 1
                if self.operator_rejected <= 5 or self.operator_rejected % 100 == 0:
                    _log.warning("operator command from %s:%d refused: missing or wrong token (#%d)", addr[0], addr[1],
                                 self.operator_rejected)
                answer: dict[str, Any] = {"ok": False, "error": "unauthenticated: start the datagram with the token"}
            else:
                answer = self.core.on_operator(line, now_s)
            self._cmd_sock.sendto((json.dumps(answer) + "\n").encode(), addr)

    def _authenticate(self, text: str) -> str | None:
        """The command of a datagram ``<token> <command>``; None if the token is missing or wrong.

        Without a token file (``command_allow_unauthenticated``) the whole datagram is the command.
        """
        if self._token is None:
            return text
        given, _, line = text.partition(" ")
        if not hmac.compare_digest(given.encode(), self._token.encode()):
            return None
        return line.strip()

    def _close(self) -> None:
        for port in self.ports.values():
            port.close()
        for tlog in self.tlogs.values():
            tlog.close()
        if self.journal is not None:
            self.journal.close()
        if self._cmd_sock is not None:
            self._cmd_sock.close()

    def shutdown(self) -> None:
        """Close ports and tlogs, write ``gcs_metrics.json`` (idempotent)."""
        if self._stopping:
            return
        self._stopping = True
        self._close()
        self.write_metrics()

    def write_metrics(self) -> Path:
        """Write ``gcs_metrics.json`` (atomic replace)."""
        p = self.log_dir / "gcs_metrics.json"
        write_json_atomic(p, self.metrics())
        return p

    def _write_metrics_safely(self) -> None:
        try:
            self.write_metrics()
        except OSError as exc:  # a full disk must not stop the ground station
            _log.error("cannot write %s: %s", self.log_dir / "gcs_metrics.json", exc.strerror or exc)

    def metrics(self) -> dict[str, Any]:
        """JSON-ready counters and delivery times (seconds since the ground station started)."""
        m = self.core.metrics(self.t_created)
        m["link_ports"] = {str(sid): port.status() for sid, port in self.ports.items()}
        return m


def _open(address: Any, baud: int) -> SelectableLink:
    return open_ground_link(address, baud)

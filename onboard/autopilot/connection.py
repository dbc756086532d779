"""Connection plugin: the pymavlink link to one autopilot.

Opens the pymavlink connection speaking MAVLink 2 (a per-connection encoder of the
v2 ``ardupilotmega`` dialect; the process environment and pymavlink's process-wide
dialect are left alone), runs the receiver thread and the 1 Hz HEARTBEAT thread
(we are a MAV_TYPE_ONBOARD_CONTROLLER), finds the target system (the first
autopilot HEARTBEAT when none was given), records the vehicle link to a ``.tlog``,
and hands every message from the target system to the plugins that subscribed to
its type.  All plugins share its lock and condition: handlers run under the lock,
then the condition is notified, so :meth:`MavlinkConnection.wait` sees the change.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections.abc import Callable, Iterable
from typing import IO, Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.clock import clock_sleep, real_interval_s
from onboard.autopilot.common import LinkContext
from onboard.autopilot.errors import NoHeartbeatError
from onboard.errors import LinkError
from onboard.ports import Clock

__all__ = ["MavMessage", "MessageHandler", "MavlinkConnection", "open_mavlink2"]

log = logging.getLogger(__name__)

#: A pymavlink message (pymavlink ships no type information, so its fields are untyped).
MavMessage: TypeAlias = Any
#: Called under the connection lock with a message from the target system and its arrival time on the link's clock, s.
MessageHandler: TypeAlias = Callable[[MavMessage, float], None]


def open_mavlink2(device: str, *, source_system: int, source_component: int, **kwargs: Any) -> Any:
    """A pymavlink connection that sends MAVLink 2 frames, without touching ``os.environ``.

    pymavlink picks the wire protocol from the ``MAVLINK20`` environment variable
    (read by ``mavutil.set_dialect``).  Instead, this gives the connection its own
    encoder/parser of the v2 ``ardupilotmega`` dialect and marks it MAVLink 2, so
    pymavlink's auto-switch on the first received frame has nothing to do (it would
    set ``MAVLINK20`` and reload the process-wide dialect).  No ``dialect`` is passed
    to ``mavlink_connection``: that would replace pymavlink's process-wide dialect.
    The v2 parser reads MAVLink 1 frames too.

    ``mavutil`` is imported here, not at module import: importing it sets
    ``MAVLINK_DIALECT`` in the environment when unset (pymavlink's own behaviour).
    """
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(device, source_system=source_system, source_component=source_component, **kwargs)
    conn.mav = mav.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = conn.robust_parsing
    conn.WIRE_PROTOCOL_VERSION = mav.WIRE_PROTOCOL_VERSION
    return conn


class MavlinkConnection:
    """The pymavlink link of one UAV: receiver, heartbeats, target discovery, tlog.

    Create, let the plugins :meth:`subscribe` (and :meth:`spawn` their threads),
    then :meth:`start`.

    Parameters
    ----------
    ctx: the UAV's link context (address, name, settings).
    sysid, compid: our MAVLink ids.
    target_system: the autopilot's system id; None: the first autopilot HEARTBEAT decides.
    connect_timeout_s: TCP connect retry budget, s (pymavlink's retries: real time).

    Raises
    ------
    LinkError: the address cannot be opened.
    """

    def __init__(self, ctx: LinkContext, *, sysid: int, compid: int, target_system: int | None, connect_timeout_s: float) -> None:
        self.ctx = ctx
        #: the link's clock (``ctx.clock``): arrival times, ``t0``, :meth:`wait` timeouts, the HEARTBEAT period
        self.clock: Clock = ctx.clock
        self.sysid = sysid
        self.compid = compid
        self.target_system = target_system
        self.target_component: int = mav.MAV_COMP_ID_AUTOPILOT1
        self.lock = threading.RLock()
        self.cond = threading.Condition(self.lock)
        self._send_lock = threading.Lock()
        #: the pymavlink ``mavfile`` (its ``.mav`` is the MAVLink 2 encoder)
        self.mavfile: Any = self._open(connect_timeout_s)
        # our own tlog writer: pymavlink's setup_logfile records nothing on UDP links (mavudp.recv_msg skips it)
        tlog_path = ctx.settings.tlog_path
        self._tlog: IO[bytes] | None = open(tlog_path, "wb") if tlog_path is not None else None  # noqa: SIM115
        self._tlog_lock = threading.Lock()
        self.closed = False
        #: clock time of creation, s (the epoch of time_boot_ms in what we send)
        self.t0 = self.clock.now_s()
        #: clock time of the last message from the target system, s (under ``lock``)
        self.t_last_msg_s = 0.0
        self._handlers: dict[str, list[MessageHandler]] = {}
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._rx_loop, name=f"mavlink-rx-{ctx.name}", daemon=True),
            threading.Thread(target=self._heartbeat_loop, name=f"mavlink-hb-{ctx.name}", daemon=True),
        ]

    # ------------------------------------------------------------ lifecycle
    def _open(self, timeout_s: float) -> Any:
        a = self.ctx.address
        kwargs: dict[str, Any] = {}
        if a.scheme == "serial":
            kwargs["baud"] = a.port
        if a.scheme == "tcp":
            kwargs["retries"] = max(1, int(timeout_s))
        try:
            return open_mavlink2(a.pymavlink_device(), source_system=self.sysid, source_component=self.compid, **kwargs)
        except Exception as exc:  # pymavlink raises bare socket errors / SerialException
            raise LinkError(f"UAV {self.ctx.name}: cannot open {a}: {exc}") from exc

    @property
    def mav(self) -> Any:
        """The MAVLink 2 encoder (``*_encode`` builds a message, ``send`` frames it)."""
        return self.mavfile.mav

    def subscribe(self, kinds: Iterable[str], handler: MessageHandler) -> None:
        """Call ``handler(msg, t_clock_s)`` for every message of these types from the target system."""
        for kind in kinds:
            self._handlers.setdefault(kind, []).append(handler)

    def spawn(self, target: Callable[[], None], role: str) -> None:
        """A daemon thread started by :meth:`start` and joined by :meth:`close` (loop while not :attr:`closed`)."""
        self._threads.append(threading.Thread(target=target, name=f"mavlink-{role}-{self.ctx.name}", daemon=True))

    def start(self) -> None:
        """Start the receiver, the heartbeats and the spawned threads."""
        for t in self._threads:
            t.start()

    def close(self) -> None:
        """Stop the threads, close the link and the tlog (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._stop.set()
        for t in self._threads:
            if t.is_alive():
                t.join(2.0)
        try:
            self.mavfile.close()
        except OSError:
            pass
        with self._tlog_lock:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    # ------------------------------------------------------------ sending
    def _tlog_write(self, msg: MavMessage) -> None:
        """Append one message to the tlog: 8-byte big-endian unix time (us), then the frame (both directions).

        The time stamp is wall-clock ``time.time()`` whatever the link's clock (MAVProxy's tools read it).
        """
        if self._tlog is None:
            return
        buf = msg.get_msgbuf()
        with self._tlog_lock:
            if self._tlog is not None and buf:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6) & ~3) + bytes(buf))

    def send(self, msg: MavMessage) -> None:
        """Frame and write one message (thread-safe), and record it in the tlog."""
        with self._send_lock:
            self.mavfile.mav.send(msg)
        self._tlog_write(msg)

    def require_target(self) -> int:
        """The target system id; raises :class:`NoHeartbeatError` before the first autopilot HEARTBEAT."""
        if self.target_system is None:
            raise NoHeartbeatError(
                f"UAV {self.ctx.name}: no autopilot heartbeat yet on {self.ctx.address}; call wait_ready() first")
        return self.target_system

    def command_long(self, target: int, command: int, confirmation: int, params: list[float]) -> MavMessage:
        """A COMMAND_LONG to ``target``'s autopilot component (``params``: 7 values)."""
        return self.mav.command_long_encode(target, self.target_component, command, confirmation, *params)

    # ------------------------------------------------------------ waiting
    def wait(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (on the condition) until ``pred()`` holds; False at the timeout (clock-seconds) or when closed."""
        deadline = self.clock.now_s() + timeout_s
        with self.cond:
            while not pred():
                left = deadline - self.clock.now_s()
                if left <= 0 or self.closed:
                    return False
                self.cond.wait(min(real_interval_s(self.clock, left), 0.2))
        return True

    # ------------------------------------------------------------ threads
    def _heartbeat_loop(self) -> None:
        period = 1.0 / self.ctx.settings.heartbeat_hz
        while not self.closed:
            self.send(self.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                mav.MAV_STATE_ACTIVE))
            self._stop.wait(real_interval_s(self.clock, period))

    def _rx_loop(self) -> None:
        while not self.closed:
            try:
                msg = self.mavfile.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError) as exc:
                if self.closed:
                    return
                log.debug("UAV %s receive error: %s", self.ctx.name, exc)
                clock_sleep(self.clock, 0.1)
                continue
            if msg is not None:
                if msg.get_type() != "BAD_DATA":
                    self._tlog_write(msg)
                self.on_message(msg)

    def on_message(self, msg: MavMessage) -> None:
        """Route one received message (the receiver thread calls this; tests may too)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        src = msg.get_srcSystem()
        now = self.clock.now_s()
        with self.cond:
            if kind == "HEARTBEAT":
                if msg.autopilot == mav.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != mav.MAV_COMP_ID_AUTOPILOT1:
                    return
                if self.target_system is None:
                    self.target_system = src
                    log.info("UAV %s: autopilot is system %d", self.ctx.name, src)
            if src != self.target_system:
                return
            self.t_last_msg_s = now
            for handler in self._handlers.get(kind, ()):
                handler(msg, now)
            self.cond.notify_all()

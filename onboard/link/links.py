"""Ground-link addresses and the byte pipes behind them (:class:`onboard.ports.GroundLink` backends).

The ground station's links accept the autopilot address grammar
(:mod:`onboard.autopilot.address`) plus the serial forms a ground link needs:

==================================  ============================================
``/dev/ttyUSB0``                    serial device (any path) at the configured ``baud``
``/dev/ttyUSB0:57600``              serial device and baud rate (also ``COM3:57600``)
``serial:/dev/ttyUSB0[:BAUD]``      the same, explicitly (``serial://...`` too)
``udpin:HOST:PORT`` (``udp:``)      listen on HOST:PORT, reply to the last sender
``udpout:HOST:PORT``                send to HOST:PORT, read its replies
``tcp:HOST:PORT``                   connect to a TCP server
==================================  ============================================

``tcpin`` (accept a client) is not offered for ground links.  On the command
line a link is ``ADDRESS:SYSID`` (:func:`parse_link_option`): the last
``:N`` is always the UAV's system id, so today's ``/dev/pts/5:1`` is device
``/dev/pts/5`` for UAV 1 and ``/dev/ttyUSB0:57600:1`` the device at 57,600 bit/s.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from onboard.autopilot.address import AddressError, parse_address
from onboard.errors import LinkError
from onboard.ports import GroundLink

__all__ = ["LinkAddressError", "GroundLinkAddress", "parse_ground_link", "parse_link_option", "SelectableLink",
           "UdpLink", "TcpLink", "ReconnectingLink", "open_ground_link", "GRAMMAR", "RECONNECT_MIN_S", "RECONNECT_MAX_S"]

_log = logging.getLogger(__name__)
#: First and longest wait between attempts to reopen a failed ground link, s (doubling in between).
RECONNECT_MIN_S = 0.1
RECONNECT_MAX_S = 2.0

GRAMMAR = "DEVICE, DEVICE:BAUD, serial:DEVICE[:BAUD], udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT"


class LinkAddressError(AddressError):
    """A ground-link address does not follow the grammar (exit status 2)."""


@dataclass(frozen=True)
class GroundLinkAddress:
    """A parsed ground-link address: ``port`` is the baud rate for ``serial`` (None: the configured one)."""

    scheme: Literal["serial", "udpin", "udpout", "tcp"]
    host: str
    port: int | None

    def __str__(self) -> str:
        if self.scheme == "serial":
            return self.host if self.port is None else f"{self.host}:{self.port}"
        return f"{self.scheme}:{self.host}:{self.port}"


def _is_device(text: str) -> bool:
    """``text`` starts with a serial device: a path (``/dev/...``, ``/tmp/...``, ``./...``) or ``COMn``."""
    return text.startswith(("/", ".")) or re.match(r"COM\d+(:|$)", text) is not None


def parse_ground_link(text: str) -> GroundLinkAddress:
    """Parse a ground-link address (module docstring); raise :class:`LinkAddressError` naming the problem."""
    raw = text.strip()
    body = raw[len("serial:"):].removeprefix("//") if raw.lower().startswith("serial:") else None
    if body is not None or _is_device(raw):
        dev, sep, baud = (body if body is not None else raw).rpartition(":")
        if not sep or not _is_device(dev):  # no baud given
            dev, baud = (body if body is not None else raw), ""
        if not dev or ":" in dev:
            raise LinkAddressError(f"bad serial ground link {text!r}; expected {GRAMMAR}")
        if baud and (not baud.isdigit() or int(baud) <= 0):
            raise LinkAddressError(f"bad serial baud rate in {text!r}: must be a number > 0 (bit/s)")
        return GroundLinkAddress("serial", dev, int(baud) if baud else None)
    try:
        a = parse_address(raw)
    except AddressError as exc:
        raise LinkAddressError(f"{exc} (ground links: {GRAMMAR})") from None
    if a.scheme == "tcpin":
        raise LinkAddressError(f"{text!r}: tcpin is not offered for ground links; expected {GRAMMAR}")
    assert a.scheme != "serial"
    return GroundLinkAddress(a.scheme, a.host, a.port)


def parse_link_option(text: str) -> tuple[str, int]:
    """``ADDRESS:SYSID`` (``--link``) -> (address, system id); the address is checked too."""
    addr, sep, sid = str(text).strip().rpartition(":")
    if not sep or not addr or not sid.isdigit() or not 1 <= int(sid) <= 255:
        raise LinkAddressError(f"expected ADDRESS:SYSID (system id 1..255, e.g. /dev/ttyUSB0:1), got {text!r}")
    parse_ground_link(addr)
    return addr, int(sid)


class SelectableLink(GroundLink, Protocol):
    """A :class:`~onboard.ports.GroundLink` with a file descriptor for ``select``."""

    def fileno(self) -> int:
        """File descriptor, for ``select``."""
        ...


class UdpLink:
    """A ground link over UDP (``udpin``: listen, reply to the last sender; ``udpout``: send to the peer)."""

    def __init__(self, scheme: Literal["udpin", "udpout"], host: str, port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._peer: tuple[str, int] | None = None
        try:
            if scheme == "udpin":
                self._sock.bind((host, port))
            else:
                self._peer = (host, port)
        except OSError as exc:
            self._sock.close()
            raise LinkError(f"cannot listen on UDP {host}:{port}: {exc.strerror}") from None
        self._sock.setblocking(False)
        self.name = f"{scheme}:{host}:{port}"

    def fileno(self) -> int:
        return self._sock.fileno()

    def read(self, max_bytes: int = 4096) -> bytes:
        try:
            data, addr = self._sock.recvfrom(max(max_bytes, 65535))
        except (BlockingIOError, ConnectionRefusedError):
            return b""
        self._peer = addr
        return data

    def write(self, data: bytes) -> int:
        if self._peer is None:  # udpin before the first datagram: nobody to send to
            return 0
        try:
            return self._sock.sendto(data, self._peer)
        except (BlockingIOError, ConnectionRefusedError):
            return 0
        except OSError as exc:
            raise LinkError(f"{self.name}: send failed: {exc.strerror}") from None

    def close(self) -> None:
        self._sock.close()


class TcpLink:
    """A ground link over a TCP connection (client); reads never block, writes block like a serial port's."""

    def __init__(self, host: str, port: int, connect_timeout_s: float = 5.0) -> None:
        self.name = f"tcp:{host}:{port}"
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise LinkError(f"cannot connect to {self.name}: {exc.strerror or exc}") from None
        self._sock.settimeout(None)

    def fileno(self) -> int:
        return self._sock.fileno()

    def read(self, max_bytes: int = 4096) -> bytes:
        try:
            data = self._sock.recv(max_bytes, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise LinkError(f"{self.name}: read failed: {exc.strerror}") from None
        if not data:
            raise LinkError(f"{self.name}: connection closed by the peer")
        return data

    def write(self, data: bytes) -> int:
        try:
            self._sock.sendall(data)
        except OSError as exc:
            raise LinkError(f"{self.name}: write failed: {exc.strerror}") from None
        return len(data)

    def close(self) -> None:
        self._sock.close()


def open_ground_link(address: str | GroundLinkAddress, baud: int = 115_200) -> SelectableLink:
    """Open the byte pipe of a ground link (serial: exclusively, at the address's baud or ``baud``).

    Raises
    ------
    LinkError
        Bad address, missing or busy device, unreachable peer.
    """
    from onboard.link.transport import open_serial

    a = parse_ground_link(address) if isinstance(address, str) else address
    if a.scheme == "serial":
        return open_serial(a.host, a.port or baud)
    assert a.port is not None
    if a.scheme == "tcp":
        return TcpLink(a.host, a.port)
    return UdpLink(a.scheme, a.host, a.port)


class ReconnectingLink:
    """A ground link that survives the loss of its port at run time: reopened with back-off.

    The first open happens here and raises :class:`~onboard.errors.LinkError` as
    :func:`open_ground_link` does (a configuration error: exit status 2).  Afterwards a
    read or write that fails (the USB radio unplugged, the ``uavf link`` relay killed, the
    TCP peer gone) closes the port; until it is open again reads return ``b""`` and writes
    are dropped (returning 0), so the program keeps running and its link-loss failsafe
    holds the vehicle.  Reopening is tried after 0.1 s, then after doubling waits up to
    2 s (:data:`RECONNECT_MIN_S`, :data:`RECONNECT_MAX_S`); a reopened port carries on
    (the signing streams are unchanged, so the peers accept its frames at once).

    While the port is down, :meth:`fileno` is the read end of a private pipe that never
    becomes readable, so a ``select`` over it simply times out.

    Parameters
    ----------
    address, baud:
        As for :func:`open_ground_link`.
    opener:
        ``opener(address, baud)`` opens the byte pipe (default :func:`open_ground_link`).
    clock:
        Monotonic time of the back-off, s.
    """

    def __init__(self, address: str | GroundLinkAddress, baud: int = 115_200,
                 opener: Callable[[str | GroundLinkAddress, int], SelectableLink] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.address = address
        self.baud = baud
        self._opener = opener or open_ground_link
        self._clock = clock
        self._port: SelectableLink | None = self._opener(address, baud)
        self._idle_r, self._idle_w = os.pipe()
        self._wait_s = RECONNECT_MIN_S
        self._next_try_s = 0.0
        self._closed = False
        self.failures = 0  #: run-time failures of the port
        self.reconnects = 0  #: successful reopenings
        self.dropped_bytes = 0  #: bytes written while the port was down
        self.down_since_s: float | None = None

    @property
    def connected(self) -> bool:
        """Whether the port is open now."""
        return self._port is not None

    def status(self) -> dict[str, Any]:
        """Counters for metrics and the operator."""
        return {"connected": self.connected, "failures": self.failures, "reconnects": self.reconnects,
                "dropped_bytes": self.dropped_bytes}

    def fileno(self) -> int:
        """The port's descriptor, or a never-readable pipe while it is down."""
        port = self._port
        return port.fileno() if port is not None else self._idle_r

    def read(self, max_bytes: int = 4096) -> bytes:
        port = self._port if self._port is not None else self._reopen()
        if port is None:
            return b""
        try:
            return port.read(max_bytes)
        except LinkError as exc:
            self._lost(exc)
            return b""

    def write(self, data: bytes) -> int:
        port = self._port if self._port is not None else self._reopen()
        if port is None:
            self.dropped_bytes += len(data)
            return 0
        try:
            return port.write(data)
        except LinkError as exc:
            self._lost(exc)
            self.dropped_bytes += len(data)
            return 0

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._port is not None:
            self._port.close()
            self._port = None
        os.close(self._idle_r)
        os.close(self._idle_w)

    def _lost(self, exc: LinkError) -> None:
        self.failures += 1
        if self._port is not None:
            try:
                self._port.close()
            except Exception:  # noqa: BLE001 - closing a vanished device
                pass
        self._port = None
        now = self._clock()
        self.down_since_s = now
        self._wait_s = RECONNECT_MIN_S
        self._next_try_s = now + self._wait_s
        _log.error("ground link %s lost (%s); reopening it with back-off (the vehicle keeps its link-loss failsafe)",
                   self.address, exc)

    def _reopen(self) -> SelectableLink | None:
        if self._closed:
            return None
        now = self._clock()
        if now < self._next_try_s:
            return None
        try:
            self._port = self._opener(self.address, self.baud)
        except LinkError as exc:
            self._wait_s = min(RECONNECT_MAX_S, self._wait_s * 2.0)
            self._next_try_s = now + self._wait_s
            _log.debug("ground link %s: reopen failed (%s); next try in %.1f s", self.address, exc, self._wait_s)
            return None
        self.reconnects += 1
        down = now - self.down_since_s if self.down_since_s is not None else 0.0
        self.down_since_s = None
        self._wait_s = RECONNECT_MIN_S
        _log.warning("ground link %s reopened after %.1f s", self.address, down)
        return self._port

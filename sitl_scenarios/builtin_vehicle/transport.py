"""Sockets of the built-in vehicle, shaped like the real SITLs.

* PX4 SITL: UDP, binds ``local_port`` (14580 + i) and sends to ``peer_port``
  (14540 + i) on the host; after the first packet it answers whoever last wrote
  to it.  So ``udpin:0.0.0.0:14540`` (pymavlink) and ``udpin://0.0.0.0:14540``
  (MAVSDK) both find instance 0.
* ArduPilot SITL: TCP server on 5760 + 10 i; one client at a time; nothing is
  sent (and the vehicle's clock does not run) before the first client connects.

:class:`MavlinkLink` adds the MAVLink 2 framing: it packs outgoing messages with
the vehicle's ids and parses incoming bytes (robustly: garbage is skipped).
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mav

__all__ = ["Transport", "UdpTransport", "TcpServerTransport", "MavlinkLink", "open_transport"]

log = logging.getLogger(__name__)


class Transport:
    """Byte transport; :meth:`sockets` are select()ed by the server loop."""

    def sockets(self) -> list[socket.socket]:
        """Sockets to wait on for input."""
        raise NotImplementedError

    def readable(self, sock: socket.socket) -> bytes:
        """Handle readiness of ``sock``; return received bytes (may be empty)."""
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        """Send bytes to the peer; silently drop when there is none."""
        raise NotImplementedError

    @property
    def has_peer(self) -> bool:
        """True when someone can receive what is sent."""
        raise NotImplementedError

    def close(self) -> None:
        """Close every socket."""
        raise NotImplementedError


class UdpTransport(Transport):
    """PX4-style UDP: bind ``(host, local_port)``, send to ``(host, peer_port)`` or the last sender."""

    def __init__(self, host: str, local_port: int, peer_port: int) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, local_port))
        self._sock.setblocking(False)
        self._peer: tuple[str, int] = (host, peer_port)

    def sockets(self) -> list[socket.socket]:
        return [self._sock]

    def readable(self, sock: socket.socket) -> bytes:
        chunks = []
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            self._peer = (addr[0], addr[1])
            chunks.append(data)
        return b"".join(chunks)

    def send(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self._peer)
        except OSError as exc:  # nobody listening yet: like PX4, keep going
            log.debug("udp send to %s failed: %s", self._peer, exc)

    @property
    def has_peer(self) -> bool:
        return True

    def close(self) -> None:
        self._sock.close()


class TcpServerTransport(Transport):
    """ArduPilot-style TCP server with one client at a time."""

    def __init__(self, host: str, port: int) -> None:
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((host, port))
        self._server.listen(1)
        self._server.setblocking(False)
        self._client: socket.socket | None = None
        self.ever_connected = False

    def sockets(self) -> list[socket.socket]:
        return [self._server] + ([self._client] if self._client is not None else [])

    def readable(self, sock: socket.socket) -> bytes:
        if sock is self._server:
            try:
                client, addr = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return b""
            if self._client is not None:
                self._client.close()
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = client
            self.ever_connected = True
            log.info("TCP client connected from %s:%d", addr[0], addr[1])
            return b""
        try:
            data = sock.recv(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:
            log.info("TCP client disconnected")
            self._drop()
        return data

    def _drop(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def send(self, data: bytes) -> None:
        if self._client is None:
            return
        try:
            self._client.sendall(data)
        except (BlockingIOError, InterruptedError):
            log.debug("TCP send buffer full, dropped %d bytes", len(data))
        except OSError:
            self._drop()

    @property
    def has_peer(self) -> bool:
        return self._client is not None

    def close(self) -> None:
        self._drop()
        self._server.close()


def open_transport(kind: str, host: str, port: int, local_port: int) -> Transport:
    """The sockets of a personality's ``transport_kind``: ``udp`` (PX4) or ``tcp`` (ArduPilot)."""
    if kind == "udp":
        return UdpTransport(host, local_port, port)
    if kind == "tcp":
        return TcpServerTransport(host, port)
    raise ValueError(f"unknown transport {kind!r}")


class MavlinkLink:
    """MAVLink 2 framing over a :class:`Transport`.

    Parameters
    ----------
    transport: the sockets.
    sysid: system id of what is sent (component MAV_COMP_ID_AUTOPILOT1).
    """

    def __init__(self, transport: Transport, sysid: int) -> None:
        self.transport = transport
        self._packer = mav.MAVLink(None, srcSystem=sysid, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
        self._packer.robust_parsing = True
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self.sent = 0

    def send(self, msgs: Iterable[mav.MAVLink_message]) -> None:
        """Pack and send messages (sequence numbers from this link)."""
        for msg in msgs:
            self.transport.send(msg.pack(self._packer))
            self.sent += 1

    def receive(self, sock: socket.socket) -> list[mav.MAVLink_message]:
        """Handle readiness of ``sock``; the complete, valid messages received."""
        data = self.transport.readable(sock)
        if not data:
            return []
        return [msg for msg in self._parser.parse_buffer(data) or [] if msg.get_type() != "BAD_DATA"]

    def close(self) -> None:
        """Close the sockets."""
        self.transport.close()

"""One connection interface to a ground station: its UDP operator port, or a ground core in process.

Both answer :meth:`GroundClient.request` with the JSON-ready dict of
:meth:`groundstation.core.GroundCore.on_operator`; a ground station that does not answer within
``timeout_s`` raises :class:`GroundUnreachable` (the console shows "disconnected" and retries).

Addresses (``--gcs``): ``udp:HOST:PORT``, ``HOST:PORT`` or ``PORT`` (host 127.0.0.1: the ground
station binds its operator port to 127.0.0.1 only).
"""

from __future__ import annotations

import json
import select
import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from onboard.errors import ConfigError, LinkError

if TYPE_CHECKING:
    from groundstation.core import GroundCore

__all__ = ["GroundClient", "GroundUnreachable", "GcsAddress", "parse_gcs_address", "UdpGroundClient", "CoreClient",
           "DEFAULT_GCS"]

#: Where ``uavf console`` looks for the ground station by default (``uavf gcs --command-port 14600``).
DEFAULT_GCS = "udp:127.0.0.1:14600"


class GroundUnreachable(LinkError):
    """The ground station did not answer (not running, wrong port, or gone)."""

    exit_status = 1


class GroundClient(Protocol):
    """A ground station the console talks to."""

    @property
    def description(self) -> str:
        """Where it is, for the display."""
        ...

    def request(self, line: str) -> dict[str, Any]:
        """Send one operator command line; the ground's answer (``ok``, ``error``, ...)."""
        ...

    def close(self) -> None:
        """Release the connection."""
        ...


@dataclass(frozen=True)
class GcsAddress:
    """A ground station's operator port."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"udp:{self.host}:{self.port}"


def parse_gcs_address(text: str) -> GcsAddress:
    """``udp:HOST:PORT`` / ``HOST:PORT`` / ``PORT`` (ConfigError naming the grammar otherwise)."""
    grammar = "expected udp:HOST:PORT, HOST:PORT or PORT (e.g. udp:127.0.0.1:14600)"
    body = text.strip()
    if body.startswith("udp:"):
        body = body[4:]
    host, _, port_s = body.rpartition(":")
    host = host or "127.0.0.1"
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError("--gcs", "", f"{text!r}: {grammar}") from None
    if not 1 <= port <= 65535 or not host or ":" in host:
        raise ConfigError("--gcs", "", f"{text!r}: {grammar}")
    return GcsAddress(host, port)


class UdpGroundClient:
    """The ground station's UDP operator port (``uavf gcs --command-port``), one datagram per command.

    Parameters
    ----------
    address:
        Its operator port.
    token:
        The shared token (``--command-token-file``), prefixed to every datagram; None without one.
    timeout_s:
        Wait this long for an answer, s.
    """

    def __init__(self, address: GcsAddress, token: str | None = None, timeout_s: float = 1.0) -> None:
        self.address = address
        self.token = token
        self.timeout_s = timeout_s
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    @property
    def description(self) -> str:
        return str(self.address)

    @classmethod
    def open(cls, address: str, token_file: str | Path | None = None, insecure: bool = False,
             timeout_s: float = 1.0) -> UdpGroundClient:
        """From the command line's ``--gcs`` and ``--token-file`` (ConfigError / KeyFileError on bad input)."""
        from onboard.link.keys import load_token

        token = load_token(token_file, insecure) if token_file else None
        return cls(parse_gcs_address(address), token, timeout_s)

    def request(self, line: str) -> dict[str, Any]:
        """Send ``line``; the JSON answer (GroundUnreachable when none comes within ``timeout_s``)."""
        while True:  # drop a late answer to an earlier request
            try:
                self._sock.recv(65536)
            except (BlockingIOError, ConnectionRefusedError):
                break
        data = (f"{self.token} {line}" if self.token else line).encode()
        where = f"ground station at {self.address}"
        try:
            self._sock.sendto(data, (self.address.host, self.address.port))
        except OSError as exc:
            raise GroundUnreachable(f"{where}: {exc.strerror or exc}") from None
        ready, _, _ = select.select([self._sock], [], [], self.timeout_s)
        if not ready:
            raise GroundUnreachable(f"{where} did not answer within {self.timeout_s:g} s")
        try:
            reply, _ = self._sock.recvfrom(1 << 20)
        except ConnectionRefusedError:
            raise GroundUnreachable(f"{where}: nothing listens there") from None
        except OSError as exc:
            raise GroundUnreachable(f"{where}: {exc.strerror or exc}") from None
        try:
            answer = json.loads(reply.decode(errors="replace"))
        except json.JSONDecodeError:
            raise GroundUnreachable(f"{where} answered something that is not JSON") from None
        if not isinstance(answer, dict):
            raise GroundUnreachable(f"{where} answered {type(answer).__name__}, not an object")
        return answer

    def close(self) -> None:
        self._sock.close()


class CoreClient:
    """A :class:`~groundstation.core.GroundCore` in this process (tests, fast time): ``on_operator`` at ``clock()``.

    ``available`` False makes every request raise :class:`GroundUnreachable` (a ground that went away).
    """

    def __init__(self, core: GroundCore, clock: Callable[[], float], between: Callable[[], None] | None = None) -> None:
        self.core = core
        self.clock = clock
        #: called before every request (a test's rig moves its bytes and time on)
        self.between = between
        self.available = True

    @property
    def description(self) -> str:
        return "ground core (in process)"

    def request(self, line: str) -> dict[str, Any]:
        if self.between is not None:
            self.between()
        if not self.available:
            raise GroundUnreachable("ground core unavailable")
        # through JSON, as over UDP (what the console gets must be what a datagram carries)
        answer: dict[str, Any] = json.loads(json.dumps(self.core.on_operator(line, self.clock())))
        return answer

    def close(self) -> None:
        pass

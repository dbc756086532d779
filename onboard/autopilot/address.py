"""The one address grammar for MAVLink links.

=========================  ==================================================
``udp:HOST:PORT``          listen on HOST:PORT (alias of ``udpin``, as in pymavlink)
``udpin:HOST:PORT``        listen on HOST:PORT, reply to the last sender
``udpout:HOST:PORT``       send to HOST:PORT (the peer replies to our port)
``tcp:HOST:PORT``          connect to a TCP server (ArduPilot SITL: 5760 + 10 i)
``tcpin:HOST:PORT``        accept one TCP client on HOST:PORT
``/dev/ttyUSB0:57600``     serial device and baud rate (also ``COM3:57600``)
=========================  ==================================================

``udp://``, ``udpin://``, ``tcp://`` (MAVSDK spelling, ``udp://:14540``) are accepted too.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from onboard.errors import LinkError

__all__ = ["Address", "AddressError", "parse_address"]

Scheme = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]

_NET_SCHEMES: dict[str, Scheme] = {
    "udp": "udpin",
    "udpin": "udpin",
    "udpout": "udpout",
    "tcp": "tcp",
    "tcpout": "tcp",
    "tcpin": "tcpin",
}
_HOST_RE = re.compile(r"^[A-Za-z0-9_.\-]*$|^\[[0-9A-Fa-f:]+\]$")
_SERIAL_RE = re.compile(r"^(?P<dev>(/dev/[^:]+|COM\d+)):(?P<baud>\d+)$")

GRAMMAR = ("udp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
           "/dev/DEVICE:BAUD or serial:/dev/DEVICE:BAUD")


class AddressError(LinkError):
    """A link address does not follow the grammar; the message shows the grammar."""


@dataclass(frozen=True)
class Address:
    """A parsed link address.

    Attributes
    ----------
    scheme:
        One of ``udpin``, ``udpout``, ``tcp``, ``tcpin``, ``serial``.
    host:
        Host name or IP for network schemes; device path for ``serial``.
    port:
        UDP/TCP port; baud rate (bit/s) for ``serial``.
    """

    scheme: Scheme
    host: str
    port: int

    def pymavlink_device(self) -> str:
        """The device string ``pymavlink.mavutil.mavlink_connection`` expects (serial: the path)."""
        if self.scheme == "serial":
            return self.host
        return f"{self.scheme}:{self.host}:{self.port}"

    def mavsdk_url(self) -> str:
        """The connection URL MAVSDK >= 3 expects (``udpin://0.0.0.0:14540``, ``tcpout://...``)."""
        if self.scheme == "serial":
            return f"serial://{self.host}:{self.port}"
        name = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}[self.scheme]
        return f"{name}://{self.host}:{self.port}"

    def __str__(self) -> str:
        return f"{self.host}:{self.port}" if self.scheme == "serial" else f"{self.scheme}:{self.host}:{self.port}"


def parse_address(text: str) -> Address:
    """Parse a link address; raise :class:`AddressError` naming the problem.

    Parameters
    ----------
    text:
        The address, e.g. ``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``, ``/dev/ttyUSB0:57600``.
    """
    raw = text.strip()
    if not raw:
        raise AddressError(f"empty link address; expected {GRAMMAR}")
    if raw.lower().startswith("serial:"):  # the explicit serial form (the ground links' grammar too)
        raw = raw[len("serial:"):].removeprefix("//")
    m = _SERIAL_RE.match(raw)
    if m:
        baud = int(m.group("baud"))
        if baud <= 0:
            raise AddressError(f"bad serial baud rate in {text!r}: must be > 0 bit/s")
        return Address("serial", m.group("dev"), baud)
    if raw.startswith("/dev/") or raw.startswith("COM"):
        raise AddressError(f"serial address {text!r} needs a baud rate, e.g. /dev/ttyUSB0:57600")
    scheme_txt, sep, rest = raw.partition(":")
    if not sep or scheme_txt.lower() not in _NET_SCHEMES:
        raise AddressError(f"unknown link address {text!r}; expected {GRAMMAR}")
    scheme = _NET_SCHEMES[scheme_txt.lower()]
    if rest.startswith("//"):
        rest = rest[2:]
    host, sep, port_txt = rest.rpartition(":")
    if not sep:
        raise AddressError(f"link address {text!r} has no port; expected {scheme_txt}:HOST:PORT")
    if not port_txt.isdigit():
        raise AddressError(f"link address {text!r}: port {port_txt!r} is not a number")
    port = int(port_txt)
    if not 1 <= port <= 65535:
        raise AddressError(f"link address {text!r}: port {port} outside 1..65535")
    if not _HOST_RE.match(host):
        raise AddressError(f"link address {text!r}: bad host {host!r}")
    if not host:
        host = "0.0.0.0" if scheme in ("udpin", "tcpin") else "127.0.0.1"
    return Address(scheme, host, port)

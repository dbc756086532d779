"""Byte transport of the ground link: a serial device (real RS232 or a ``uavf link`` pty).

The only I/O in :mod:`onboard.link`; everything else is sans-IO.  The port
is opened exclusively (``flock``), so a second program on the same device fails
at start with :class:`~onboard.errors.LinkError` (exit status 2) instead of
stealing half of the bytes.
"""

from __future__ import annotations

import logging
import os

from onboard.errors import LinkError

__all__ = ["SerialTransport", "open_serial"]

_log = logging.getLogger(__name__)


class SerialTransport:
    """A raw, non-blocking serial port.

    Parameters
    ----------
    path:
        Device path, e.g. ``/dev/ttyS0`` or ``/dev/pts/5``.
    baud:
        Line rate in bit/s (ignored by ptys, whose pacing is the relay's).
    exclusive:
        Refuse to open a port that another process holds open exclusively.

    Raises
    ------
    LinkError
        The device does not exist, is busy, or cannot be configured.
    """

    def __init__(self, path: str, baud: int = 115_200, exclusive: bool = True) -> None:
        import serial  # pyserial; imported here so sans-IO users never need it

        self.path = path
        self.baud = baud
        if not os.path.exists(path):
            raise LinkError(f"serial device {path} does not exist (is the radio plugged in / `uavf link` running?)")
        try:
            self._port = serial.Serial(
                path, baud, timeout=0, write_timeout=None, exclusive=exclusive,
                dsrdtr=False, rtscts=False, xonxoff=False,
            )
        except serial.SerialException as exc:
            text = str(exc)
            if "lock" in text.lower() or "busy" in text.lower():
                raise LinkError(f"serial device {path} is busy (another program has it open): {text}") from exc
            raise LinkError(f"cannot open serial device {path} at {baud} bit/s: {text}") from exc
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial device {path} at {baud} bit/s: {exc}") from exc
        _log.info("opened serial device %s at %d bit/s", path, baud)

    def fileno(self) -> int:
        """File descriptor, for ``select``."""
        return int(self._port.fileno())

    def read(self, max_bytes: int = 4096) -> bytes:
        """Whatever bytes are available now (possibly ``b""``), at most ``max_bytes``."""
        try:
            return bytes(self._port.read(max_bytes))
        except Exception as exc:  # pyserial raises SerialException on a vanished device
            raise LinkError(f"serial device {self.path}: read failed: {exc}") from exc

    def write(self, data: bytes) -> int:
        """Write all of ``data`` (blocks while the UART/pty buffer is full); returns bytes written."""
        try:
            n = self._port.write(data)
        except Exception as exc:
            raise LinkError(f"serial device {self.path}: write failed: {exc}") from exc
        return int(n or 0)

    def close(self) -> None:
        """Close the port (idempotent)."""
        try:
            self._port.close()
        except Exception:  # pragma: no cover - closing a vanished device
            pass

    def __enter__(self) -> SerialTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_serial(path: str, baud: int = 115_200) -> SerialTransport:
    """Open ``path`` exclusively as the ground-link serial port (see :class:`SerialTransport`)."""
    return SerialTransport(path, baud, exclusive=True)

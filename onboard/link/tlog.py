"""``.tlog`` recording of the ground link (the format MAVProxy and pymavlink read).

Each record is an 8-byte big-endian Unix time in microseconds followed by one
raw MAVLink frame, exactly as ``mavutil`` writes and replays
(``mavutil.mavlink_connection('x.tlog')``).  Frames carry signatures and
signing timestamps, never the key.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = ["TlogWriter"]

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append frames to a ``.tlog`` file.

    Parameters
    ----------
    path:
        File to create (truncated) or append to.
    clock:
        Wall clock in Unix seconds (stamps the records).
    append:
        Append instead of truncating.
    """

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time, append: bool = False) -> None:
        self.path = Path(path)
        self._clock = clock
        self._f: BinaryIO = open(self.path, "ab" if append else "wb")  # noqa: SIM115
        self.frames = 0

    def write(self, frame: bytes) -> None:
        """Record one frame, stamped now."""
        self._f.write(_TS.pack(int(self._clock() * 1e6)) + frame)
        self.frames += 1

    def flush(self) -> None:
        """Flush to the OS."""
        self._f.flush()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

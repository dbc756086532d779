"""``.tlog`` recording of the ground link (the format MAVProxy and pymavlink read).

Each record is an 8-byte big-endian Unix time in microseconds followed by one
raw MAVLink frame, exactly as ``mavutil`` writes and replays
(``mavutil.mavlink_connection('x.tlog')``).  Frames carry signatures and
signing timestamps, never the key.

Nothing recorded is ever overwritten or lost to a late flush:

* the file is opened for **appending**: a restarted program continues the same
  tlog (records of the new run follow those of the old one; a tlog is a plain
  sequence of records, so pymavlink reads the whole file);
* records are collected in memory and handed to the OS in whole records only
  (one ``write`` of complete records, never a record split across two), at the
  latest :data:`FLUSH_PERIOD_S` (0.25 s) after the oldest unflushed one on the
  next :meth:`TlogWriter.write` or :meth:`TlogWriter.poll` (the programs call
  ``poll`` every loop turn, at most 10 ms apart), so a killed program loses at most
  0.5 s of records and never leaves a torn record (short of a power loss).
"""

from __future__ import annotations

import logging
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["TlogWriter", "FLUSH_PERIOD_S"]


_log = logging.getLogger(__name__)
_TS = struct.Struct(">Q")
#: Records are handed to the OS at most this long after they were written, s (monotonic time).
FLUSH_PERIOD_S = 0.25
_FLUSH_BYTES = 64 * 1024


class TlogWriter:
    """Append frames to a ``.tlog`` file (created if missing, never truncated).

    Parameters
    ----------
    path:
        File to create or append to.
    clock:
        Wall clock in Unix seconds (stamps the records).
    flush_period_s:
        Hand buffered records to the OS this long after the oldest of them, s (monotonic).
    monotonic:
        The clock of ``flush_period_s``, s (tests: a manual clock).
    """

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time,
                 flush_period_s: float = FLUSH_PERIOD_S, monotonic: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self._clock = clock
        self._period_s = flush_period_s
        self._mono = monotonic
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self._buf = bytearray()
        self._oldest_s = 0.0
        self.frames = 0
        self.lost_bytes = 0  #: bytes of records the OS refused (disk full, I/O error)
        self._failures = 0

    def write(self, frame: bytes) -> None:
        """Record one frame, stamped now."""
        if not self._buf:
            self._oldest_s = self._mono()
        self._buf += _TS.pack(int(self._clock() * 1e6))
        self._buf += frame
        self.frames += 1
        if len(self._buf) >= _FLUSH_BYTES or self._mono() - self._oldest_s >= self._period_s:
            self.flush()

    def poll(self) -> None:
        """Flush if the oldest buffered record is :data:`FLUSH_PERIOD_S` old (call every loop turn)."""
        if self._buf and self._mono() - self._oldest_s >= self._period_s:
            self.flush()

    def flush(self) -> None:
        """Hand every buffered record to the OS (whole records only)."""
        if self._fd is None or not self._buf:
            return
        data = bytes(self._buf)
        self._buf.clear()
        done = 0
        try:
            while done < len(data):
                done += os.write(self._fd, data[done:])
        except OSError as exc:  # disk full, I/O error: the flight goes on, the records are counted lost
            self.lost_bytes += len(data) - done
            if self._failures % 100 == 0:
                _log.error("tlog %s: write failed (%s); %d bytes lost so far", self.path, exc.strerror or exc,
                           self.lost_bytes)
            self._failures += 1

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._fd is not None:
            try:
                self.flush()
            finally:
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""``tlog:FILE``: a recorded ground link replayed into the onboard program, deterministically.

The ``.tlog`` (8-byte big-endian Unix microseconds + one raw MAVLink frame per
record, as :class:`onboard.link.tlog.TlogWriter` and ``mavutil`` write it) of
either end of a ground link holds what the ground station sent to the UAV.
:class:`TlogReplay` is a :class:`onboard.ports.GroundLink` that delivers those
frames, and only those (source system = the ground station), when a manual
clock reaches their recorded time; what the program writes back is counted and
dropped.  ``uavf onboard --serial-device tlog:FILE`` runs the program on that
clock in fast time, so the same recording always gives the same commands.
"""

from __future__ import annotations

import struct
from pathlib import Path

from onboard.errors import LinkError
from onboard.ports import ManualClock

__all__ = ["TlogReplay", "read_tlog", "TLOG_SCHEME"]

#: The address prefix of a replayed ground link.
TLOG_SCHEME = "tlog:"
_TS = struct.Struct(">Q")
_V2, _V1 = 0xFD, 0xFE


def read_tlog(path: str | Path) -> list[tuple[float, bytes]]:
    """``(unix time s, frame)`` of every record of a ``.tlog``.

    Raises
    ------
    LinkError
        Missing or unreadable file, or a record that is not a MAVLink frame.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LinkError(f"{p}: cannot read the tlog: {exc.strerror}") from None
    out: list[tuple[float, bytes]] = []
    i = 0
    while i < len(data):
        if i + 8 + 3 > len(data):
            raise LinkError(f"{p}: truncated record at byte {i}")
        (t_us,) = _TS.unpack_from(data, i)
        magic, n = data[i + 8], data[i + 9]
        if magic == _V2:
            signed = data[i + 10] & 0x01 if i + 10 < len(data) else 0
            size = 10 + n + 2 + (13 if signed else 0)
        elif magic == _V1:
            size = 6 + n + 2
        else:
            raise LinkError(f"{p}: byte {i + 8} is not a MAVLink frame start (0x{magic:02x})")
        if i + 8 + size > len(data):
            raise LinkError(f"{p}: truncated frame at byte {i + 8}")
        out.append((t_us / 1e6, data[i + 8 : i + 8 + size]))
        i += 8 + size
    return out


def _source_system(frame: bytes) -> int:
    return frame[5] if frame[0] == _V2 else frame[3]


class TlogReplay:
    """The ground's frames of a recorded link, delivered on a manual clock.

    Parameters
    ----------
    path:
        The ``.tlog`` (either end of the link).
    clock:
        The replay clock; its 0 is the first ground frame's time.
    ground_system_id:
        Frames from this system are replayed; the rest are the UAV's own and are skipped.
    """

    def __init__(self, path: str | Path, clock: ManualClock, ground_system_id: int = 255) -> None:
        frames = [(t, f) for t, f in read_tlog(path) if _source_system(f) == ground_system_id]
        if not frames:
            raise LinkError(f"{path}: no frames from the ground station (system {ground_system_id}) to replay")
        #: Unix time of the replay clock's 0, s (the signing timestamps' time line)
        self.t0_unix_s = frames[0][0]
        self._frames = [(t - self.t0_unix_s, f) for t, f in frames]
        self._next = 0
        self._clock = clock
        self.written_bytes = 0
        self.frames_total = len(frames)

    @property
    def end_s(self) -> float:
        """Replay-clock time of the last frame, s."""
        return self._frames[-1][0]

    @property
    def exhausted(self) -> bool:
        """Every frame has been delivered."""
        return self._next >= len(self._frames)

    def read(self, max_bytes: int = 4096) -> bytes:
        now = self._clock.now_s()
        parts: list[bytes] = []
        size = 0
        while self._next < len(self._frames) and self._frames[self._next][0] <= now and size < max_bytes:
            f = self._frames[self._next][1]
            parts.append(f)
            size += len(f)
            self._next += 1
        return b"".join(parts)

    def write(self, data: bytes) -> int:
        self.written_bytes += len(data)
        return len(data)

    def close(self) -> None:
        self._next = len(self._frames)

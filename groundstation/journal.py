"""The ground station's map journal: what it issued, persisted, so a restart never reuses a map version.

A journal is an append-only text file of JSON lines, one record a line, each
written with one ``write`` and made durable with ``fsync`` *before* the ground
acts on it (a map version is journalled before it is sent).  Every line
carries ``"c"``: the CRC-32 of the rest of the record in canonical JSON
(sorted keys, no spaces), so a torn or bit-flipped line is recognised.

Records (``"t"`` is the type)::

    {"t": "journal", "format": 1, "mission": NAME, "mission_id": SHA256, "c": ...}     first line
    {"t": "map", "version": V, "crc32": C, "reason": R, "added": [[[x, y], ...], ...],
     "removed": [i, ...], "obstacles": N, "c": ...}
    {"t": "ack", "uav": ID, "version": V, "crc32": C, "c": ...}
    {"t": "start", "t_start_s": T, "wall_s": W, "c": ...}
    {"t": "end", "t_s": T, "wall_s": W, "c": ...}

* ``map``: the world became version ``V`` (whole-map CRC-32 ``C`` of the
  every-lane content) by removing the obstacles at indices ``removed`` (of the
  previous version's list) and then adding the raw (float32-exact) polygons
  ``added``; ``reason`` is ``mission`` (v1: the mission file's known
  obstacles), ``obstacle`` (operator or UAV report), ``renumber`` (the same
  world issued under a new version) or ``restore`` (rebuilt at a restart under
  a new version because its CRC differed from the journal's).
* ``ack``: UAV ``ID`` reported version ``V`` applied (its lanes' content, CRC ``C``).
* ``start``: the mission starts (started) at ``T`` on the ground core's clock, s,
  which is ``W`` on the wall (signing, Unix) clock, s: written when the ground
  sends the first MISSION_START, or adopts a running mission.  A restarted
  ground core derives its new start time from the wall clock (its own clock's
  origin is not the old process's) and does not start the mission again.
* ``end``: the mission ended (duration elapsed, operator ``stop``) at ``T`` /
  ``W``: an earlier ``start`` no longer names a running mission.

Reading (:meth:`MapJournal.open`): the valid prefix is kept.  The first line
that does not parse, fails its CRC, is not newline-terminated or breaks the
version order ends it; the file is truncated there (so later appends follow
valid records) and a warning names the line and the bytes dropped
(:attr:`MapJournal.warnings`).  A journal whose header names another mission
(``mission_id``: :func:`mission_fingerprint`) is refused with
:class:`JournalError` (exit status 2): move it away or name another file.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError

__all__ = ["JournalError", "MapRecord", "MapJournal", "mission_fingerprint", "JOURNAL_FORMAT"]

_log = logging.getLogger(__name__)

#: Format number written in the header; other formats are refused.
JOURNAL_FORMAT = 1


class JournalError(ConfigError):
    """The journal file cannot be used (another mission, unreadable, not a journal)."""

    def __init__(self, path: Path | str, message: str) -> None:
        super().__init__(str(path), "", message)


@dataclass(frozen=True)
class MapRecord:
    """One journalled map version (see the module docstring)."""

    version: int
    crc32: int
    reason: str
    added: tuple[tuple[tuple[float, float], ...], ...] = ()
    removed: tuple[int, ...] = ()
    obstacles: int = 0


def mission_fingerprint(mission: Any) -> str:
    """SHA-256 naming a mission for the journal: name, vehicle ids, obstacles, buffer and lane settings.

    ``mission`` is an :class:`onboard.mission.schema.Scenario`.
    """
    d = mission.danger
    body = {
        "name": mission.name,
        "vehicles": [int(v.id) for v in mission.vehicles],
        "obstacles": [[[float(x), float(y)] for x, y in p.vertices_m] for p in mission.obstacle_polygons()],
        "popup": [bool(o.popup) for o in mission.obstacles],
        "buffer_m": float(d.buffer_m),
        "path_margin_m": float(d.path_margin_m),
        "lane_spacing_m": float(d.lane_spacing_m),
    }
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _canon(rec: dict[str, Any]) -> bytes:
    return json.dumps(rec, sort_keys=True, separators=(",", ":")).encode()


def _line(rec: dict[str, Any]) -> bytes:
    body = {k: v for k, v in rec.items() if k != "c"}
    body["c"] = zlib.crc32(_canon(body)) & 0xFFFFFFFF
    return _canon(body) + b"\n"


def _check(raw: bytes) -> dict[str, Any]:
    rec = json.loads(raw.decode("utf-8"))
    if not isinstance(rec, dict) or not isinstance(rec.get("c"), int) or not isinstance(rec.get("t"), str):
        raise ValueError("not a journal record")
    c = rec.pop("c")
    if zlib.crc32(_canon(rec)) & 0xFFFFFFFF != c:
        raise ValueError("record CRC mismatch")
    return rec


def _map_record(rec: dict[str, Any]) -> MapRecord:
    added = tuple(tuple((float(x), float(y)) for x, y in poly) for poly in rec.get("added", []))
    removed = tuple(int(i) for i in rec.get("removed", []))
    version, crc = rec["version"], rec["crc32"]
    if not isinstance(version, int) or not isinstance(crc, int) or version < 1:
        raise ValueError("bad version or CRC")
    return MapRecord(version, crc, str(rec.get("reason", "")), added, removed, int(rec.get("obstacles", 0)))


@dataclass
class MapJournal:
    """An open journal: the records read at open, and appends (use :meth:`open`).

    Attributes
    ----------
    path:
        The journal file.
    maps:
        Every map record, oldest first (versions strictly increasing).
    acked:
        Per UAV id, the newest (version, CRC-32) it reported applied.
    start:
        The newest ``start`` record as (ground-clock start time s, wall-clock start time s),
        None if there is none or an ``end`` record follows it.
    warnings:
        What was dropped from a damaged tail at open (also logged).
    """

    path: Path
    mission_id: str
    maps: list[MapRecord] = field(default_factory=list)
    acked: dict[int, tuple[int, int]] = field(default_factory=dict)
    start: tuple[float, float] | None = None
    warnings: list[str] = field(default_factory=list)
    _fd: int | None = None

    @property
    def max_version(self) -> int:
        """Highest map version ever issued under this journal (0: none)."""
        return self.maps[-1].version if self.maps else 0

    # ------------------------------------------------------------- opening
    @classmethod
    def open(cls, path: Path | str, mission: Any) -> MapJournal:
        """Open (or create) the journal at ``path`` for ``mission``.

        Raises
        ------
        JournalError
            The file belongs to another mission, has another format, is not a journal, or cannot
            be read / written (the message says which).
        """
        p = Path(path)
        mid = mission_fingerprint(mission)
        j = cls(p, mid)
        try:
            data = p.read_bytes() if p.exists() else b""
        except OSError as exc:
            raise JournalError(p, f"cannot read the journal: {exc.strerror}") from None
        keep = j._replay(data, mission.name)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(p, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise JournalError(p, f"cannot open the journal for writing: {exc.strerror}") from None
        j._fd = fd
        if keep < len(data):
            os.ftruncate(fd, keep)
            os.fsync(fd)
        os.lseek(fd, 0, os.SEEK_END)
        if keep == 0:
            j._append({"t": "journal", "format": JOURNAL_FORMAT, "mission": str(mission.name), "mission_id": mid})
        return j

    def _replay(self, data: bytes, mission_name: str) -> int:
        """Read ``data``; returns the length of its valid prefix (raises on another mission)."""
        pos = 0
        n = 0
        while pos < len(data):
            end = data.find(b"\n", pos)
            n += 1
            why = ""
            rec: dict[str, Any] = {}
            if end < 0:
                why = "no newline at the end (torn write)"
            else:
                try:
                    rec = _check(data[pos:end])
                except (ValueError, UnicodeDecodeError) as exc:
                    why = str(exc) or type(exc).__name__
            if not why and n == 1:
                if rec.get("t") != "journal":
                    raise JournalError(self.path, "not a ground-station journal (no header line)")
                if rec.get("format") != JOURNAL_FORMAT:
                    raise JournalError(self.path, f"journal format {rec.get('format')!r}, this program reads {JOURNAL_FORMAT}")
                if rec.get("mission_id") != self.mission_id:
                    raise JournalError(
                        self.path,
                        f"journal of another mission ({rec.get('mission')!r}, id {str(rec.get('mission_id'))[:12]}...), "
                        f"not of {mission_name!r} (id {self.mission_id[:12]}...): move it away or name another "
                        "journal file (journal_file / --journal)",
                    )
            elif not why:
                try:
                    self._apply(rec)
                except (ValueError, KeyError, TypeError) as exc:
                    why = str(exc) or type(exc).__name__
            if why:
                if n == 1 and end >= 0:
                    raise JournalError(self.path, f"not a ground-station journal (line 1: {why})")
                msg = (f"{self.path}: line {n}: {why}; keeping the {n - 1} valid record(s) before it, "
                       f"dropping {len(data) - pos} byte(s)")
                self.warnings.append(msg)
                _log.warning("map journal %s", msg)
                return pos
            pos = end + 1
        return pos

    def _apply(self, rec: dict[str, Any]) -> None:
        t = rec["t"]
        if t == "map":
            m = _map_record(rec)
            if m.version <= self.max_version:
                raise ValueError(f"map version {m.version} is not above {self.max_version}")
            self.maps.append(m)
        elif t == "ack":
            uav, version, crc = rec["uav"], rec["version"], rec["crc32"]
            if not all(isinstance(x, int) for x in (uav, version, crc)):
                raise ValueError("bad ack record")
            if version >= self.acked.get(uav, (0, 0))[0]:
                self.acked[uav] = (version, crc)
        elif t == "start":
            t_start, wall = rec["t_start_s"], rec["wall_s"]
            if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in (t_start, wall)):
                raise ValueError("bad start record")
            self.start = (float(t_start), float(wall))
        elif t == "end":
            self.start = None
        else:
            raise ValueError(f"unknown record type {t!r}")

    # ------------------------------------------------------------- appends
    def _append(self, rec: dict[str, Any]) -> None:
        if self._fd is None:
            raise JournalError(self.path, "the journal is closed")
        line = _line(rec)
        try:
            os.write(self._fd, line)
            os.fsync(self._fd)
        except OSError as exc:
            raise JournalError(self.path, f"cannot append to the journal: {exc.strerror}") from None

    def record_map(
        self,
        version: int,
        crc32: int,
        reason: str,
        added: Sequence[Sequence[Sequence[float]]] = (),
        removed: Sequence[int] = (),
        obstacles: int = 0,
    ) -> MapRecord:
        """Journal (durably) that the world became ``version``; call it before the version is sent."""
        if version <= self.max_version:
            raise JournalError(self.path, f"map version {version} is not above the journal's v{self.max_version}")
        polys = [[[float(x), float(y)] for x, y in poly] for poly in added]
        rec = {"t": "map", "version": int(version), "crc32": int(crc32), "reason": reason, "added": polys,
               "removed": [int(i) for i in removed], "obstacles": int(obstacles)}
        self._append(rec)
        m = _map_record(rec)
        self.maps.append(m)
        return m

    def record_ack(self, uav_id: int, version: int, crc32: int) -> None:
        """Journal that UAV ``uav_id`` applied ``version`` (CRC ``crc32``); repeated acks are not rewritten."""
        if self.acked.get(uav_id, (0, 0))[0] >= version:
            return
        self._append({"t": "ack", "uav": int(uav_id), "version": int(version), "crc32": int(crc32)})
        self.acked[uav_id] = (int(version), int(crc32))

    def record_start(self, t_start_s: float, wall_s: float) -> None:
        """Journal that the mission starts at ``t_start_s`` (ground clock, s) = ``wall_s`` (Unix, s)."""
        if not (math.isfinite(t_start_s) and math.isfinite(wall_s)):
            raise JournalError(self.path, f"mission start time must be finite, got {t_start_s!r}, {wall_s!r}")
        self._append({"t": "start", "t_start_s": float(t_start_s), "wall_s": float(wall_s)})
        self.start = (float(t_start_s), float(wall_s))

    def record_end(self, t_s: float, wall_s: float) -> None:
        """Journal that the mission ended (no running mission to adopt at the next start)."""
        if self.start is None:
            return
        self._append({"t": "end", "t_s": float(t_s), "wall_s": float(wall_s)})
        self.start = None

    def close(self) -> None:
        """Close the file (appends then raise :class:`JournalError`)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

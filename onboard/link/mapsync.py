"""Reliable, versioned, atomic map transfer over the ground link (sans-IO).

Ground side, :class:`MapSender` (one per UAV link)::

    sender.send_map(new_map, now_s)           # full map, or a delta if the UAV's map allows
    msg = sender.next_message(now_s)          # pulled by the scheduler when bytes are free
    sender.on_ack(ack_msg, now_s)             # UAVF_MAP_ACK from the UAV

UAV side, :class:`MapReceiver`::

    events = receiver.on_message(msg, now_s)  # UAVF_MAP_ANNOUNCE / UAVF_MAP_FRAGMENT
    ack = receiver.next_message(now_s)        # UAVF_MAP_ACK to send, or None
    receiver.current                          # the map to fly on (replaced atomically)

Protocol: the sender sends ``UAVF_MAP_ANNOUNCE`` (version, base version, kind,
blob size and CRC-32, whole-map CRC-32, counts) then every ``UAVF_MAP_FRAGMENT``
(240 bytes each).  The receiver acknowledges with ``UAVF_MAP_ACK`` (status plus
a 256-fragment bitmap) when the last fragment arrives, when the sender
re-announces, when fragments stop arriving for ``stall_timeout_s``, and on
completion.  The sender re-queues the missing fragments of an ack, and
re-announces when no ack arrives within ``ack_timeout_s`` after its last
frame.  A delta whose base is not the UAV's current map is answered
``UNKNOWN_BASE``; the sender then sends the full map.  The receiver applies a
map only when all fragments are in, the blob CRC and the whole-map CRC match,
it decodes, and the validation hook accepts it; until then (and after any
rejection) :attr:`MapReceiver.current` is the old map.  Nothing here raises on
bad input: it is counted, logged and answered.

*Derived* deltas: when the change is only new obstacles, the sender may send
just those (:class:`~onboard.link.mapcodec.ObstacleDelta`, a few dozen
bytes) and the receiver's ``deriver`` hook computes the new map itself (on
board: :meth:`onboard.planning.visibility.StaticGraph.add_obstacle`, incremental).  The
whole-map CRC-32 of the announce then proves that the UAV derived exactly the
ground's map; if it did not (or cannot derive), it answers ``BAD_CHECKSUM``
and the sender falls back to an ordinary delta or the full map.

**Versions and restarts (issue 12).**  A version names one map: the receiver
applies only a version *newer* than its current one.  An announce of its
current version is answered ``APPLIED`` only when the announced whole-map
CRC-32 equals that of the current map; the same version with another CRC is a
*version conflict* (a ground station that forgot what it issued), answered
``STALE_VERSION`` like an older version, and the old map stays.  The sender
never counts ``STALE_VERSION`` as delivered: it enters the state ``stale``
with :attr:`MapSender.uav_version` (the UAV's version), and the ground must
issue the map again under a version above it
(:meth:`groundstation.authority.MapAuthority.renumber_above`).  A sender
uses a UAV's map as a delta base only if that UAV acknowledged it ``APPLIED``
to this sender (a version number alone may name another map after a restart).

**Edge check.**  Before the validation hook, every edge of a received map
(full or delta; a derived map is built on board and clear by construction)
must stay out of the interior of every obstacle of the map, buffered by
:attr:`ReceiverSettings.edge_buffer_m` (:func:`check_edges_clear`, vectorised
:func:`onboard.geometry.planar.segments_blocked`); else the map is refused
``INVALID_CONTENT``.
"""

from __future__ import annotations

import logging
import math
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from onboard.errors import UavfError
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.mapcodec import (
    GroundMap,
    MapFormatError,
    ObstacleDelta,
    apply_delta,
    decode_delta,
    decode_map,
    decode_obstacle_delta,
    diff_maps,
    encode_delta,
    encode_map,
    encode_obstacle_delta,
    is_obstacle_delta,
    map_crc32,
)

__all__ = [
    "FRAGMENT_BYTES",
    "BITMAP_FRAGMENTS",
    "SenderSettings",
    "ReceiverSettings",
    "SenderCounters",
    "ReceiverCounters",
    "MapApplied",
    "MapRejected",
    "MapSender",
    "MapReceiver",
    "check_edges_clear",
]

_log = logging.getLogger(__name__)

#: Blob bytes per UAVF_MAP_FRAGMENT.
FRAGMENT_BYTES = 240
#: Fragments covered by one UAVF_MAP_ACK bitmap.
BITMAP_FRAGMENTS = 256

FULL = mavlink.UAVF_MAP_KIND_FULL
DELTA = mavlink.UAVF_MAP_KIND_DELTA
ZLIB = mavlink.UAVF_MAP_KIND_FULL_ZLIB  # the compression bit of the announce's kind (2 | FULL, 2 | DELTA)
IN_PROGRESS = mavlink.UAVF_MAP_ACK_IN_PROGRESS
APPLIED = mavlink.UAVF_MAP_ACK_APPLIED
BAD_CHECKSUM = mavlink.UAVF_MAP_ACK_BAD_CHECKSUM
STALE_VERSION = mavlink.UAVF_MAP_ACK_STALE_VERSION
UNKNOWN_BASE = mavlink.UAVF_MAP_ACK_UNKNOWN_BASE
INVALID_CONTENT = mavlink.UAVF_MAP_ACK_INVALID_CONTENT
TOO_LARGE = mavlink.UAVF_MAP_ACK_TOO_LARGE

_STATUS_NAMES = {
    IN_PROGRESS: "in progress", APPLIED: "applied", BAD_CHECKSUM: "bad checksum",
    STALE_VERSION: "stale version", UNKNOWN_BASE: "unknown base", INVALID_CONTENT: "invalid content",
    TOO_LARGE: "too large",
}


@dataclass(frozen=True)
class SenderSettings:
    """Ground-side timing.

    Attributes
    ----------
    ack_timeout_s:
        Re-announce (asking for an ack) this long after the last frame without an ack, s.
    max_rounds:
        Re-announces / restarts before the transfer is declared failed.
    max_retries:
        A transfer given up unanswered (``max_rounds`` re-announces without any acknowledgement:
        typically the UAV's program not up yet, e.g. waiting for its autopilot's EKF) is started
        again when the UAV's status shows an older map (:meth:`MapSender.on_status`), at most this
        many times; only then is the failure final (logged as an error).
    keep_versions:
        Recently sent maps kept as possible delta bases.
    compress:
        Send a blob zlib-compressed (kind ``*_ZLIB``) when that makes it smaller (a
        100-obstacle map: 21.4 kB -> 13.0 kB); the receiver inflates it with a size bound.
    """

    ack_timeout_s: float = 0.4
    max_rounds: int = 30
    max_retries: int = 3
    compress: bool = True
    keep_versions: int = 4


@dataclass(frozen=True)
class ReceiverSettings:
    """UAV-side limits and timing.

    Attributes
    ----------
    max_blob_bytes:
        Largest accepted transfer, bytes (memory bound on a 32 MB computer).
    stall_timeout_s:
        Send an unprompted ack this long after the last fragment of an incomplete transfer, s.
    abandon_timeout_s:
        Drop an incomplete transfer after this long without fragments, s.
    edge_buffer_m:
        Refuse a received map with an edge through an obstacle buffered by this width, m
        (0: the raw obstacles; None: no edge check, for synthetic test graphs).  On board, the
        mission's ``danger.buffer_m`` is the strict choice: the planning polygons contain that buffer.
    """

    max_blob_bytes: int = 1 << 20
    stall_timeout_s: float = 0.15
    abandon_timeout_s: float = 30.0
    edge_buffer_m: float | None = 0.0

    def __post_init__(self) -> None:
        b = self.edge_buffer_m
        if b is not None and (isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or b < 0):
            raise MapFormatError(f"edge_buffer_m must be None or a finite number >= 0, got {b!r}")


@dataclass
class SenderCounters:
    """Ground-side counters of one link."""

    transfers: int = 0
    full_transfers: int = 0
    delta_transfers: int = 0
    announces_sent: int = 0
    fragments_sent: int = 0
    fragments_retransmitted: int = 0
    acks_received: int = 0
    restarts: int = 0
    completed: int = 0
    #: transfers given up (unanswered ones that are retried included)
    failed: int = 0
    #: unanswered transfers started again once the UAV was heard (SenderSettings.max_retries)
    retries: int = 0
    #: STALE_VERSION answers: the UAV holds a newer version, or this version with another CRC (never "done")
    stale: int = 0
    #: transfers of only the new obstacles (the UAV derives the map)
    derived_transfers: int = 0
    #: of those, how many the UAV could not derive (then sent as a delta / in full)
    derive_failures: int = 0

    def as_dict(self) -> dict[str, int]:
        """Counters as a dict."""
        return asdict(self)


@dataclass
class ReceiverCounters:
    """UAV-side counters (all rejections included)."""

    announces: int = 0
    fragments: int = 0
    duplicates: int = 0
    out_of_range: int = 0
    bad_length: int = 0
    unknown_version: int = 0
    stale_version: int = 0
    unknown_base: int = 0
    too_large: int = 0
    bad_checksum: int = 0
    invalid_content: int = 0
    abandoned: int = 0
    applied: int = 0
    acks_sent: int = 0
    #: announces of the current version with another whole-map CRC (a ground that reused a version)
    version_conflicts: int = 0
    #: maps refused because an edge crosses an obstacle (counted in invalid_content too)
    edges_blocked: int = 0
    #: obstacle deltas this UAV could not derive into the announced map (the ground then resends; not a rejection)
    derive_failed: int = 0
    #: maps applied by deriving them from an obstacle delta
    derived: int = 0

    def as_dict(self) -> dict[str, int]:
        """Counters as a dict."""
        return asdict(self)

    @property
    def rejected(self) -> int:
        """Transfers rejected (checksum, content, base, size, stale)."""
        return self.bad_checksum + self.invalid_content + self.unknown_base + self.too_large + self.stale_version


@dataclass(frozen=True)
class MapApplied:
    """Event: ``map`` is now the current map (``kind`` 0 full, 1 delta; ``blob_bytes`` transferred)."""

    map: GroundMap
    kind: int
    blob_bytes: int
    t_s: float


@dataclass(frozen=True)
class MapRejected:
    """Event: a transfer of ``version`` was rejected; the old map stays current."""

    version: int
    status: int
    reason: str


# ======================================================================= sender
@dataclass
class _Transfer:
    version: int
    kind: int
    base_version: int
    blob: bytes
    map_crc: int
    obstacle_count: int
    vertex_count: int
    need: set[int] = field(default_factory=set)
    announce_pending: bool = True
    last_tx_s: float = -math.inf
    rounds: int = 0
    sent_once: set[int] = field(default_factory=set)
    derived: bool = False
    zlib: bool = False  # blob is the zlib-compressed encoding
    retransmitting: bool = False  # the fragments queued are a retransmission round (poll after it)

    @property
    def count(self) -> int:
        return max(1, math.ceil(len(self.blob) / FRAGMENT_BYTES))


class MapSender:
    """Ground side of one link: sends the newest map to one UAV, reliably.

    Parameters
    ----------
    target_system, target_component:
        The UAV's MAVLink address.
    settings:
        Timing.
    """

    def __init__(self, target_system: int, target_component: int = 191, settings: SenderSettings | None = None) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.settings = settings or SenderSettings()
        self.counters = SenderCounters()
        self.state = "idle"  #: idle | sending | waiting | done | stale | failed
        #: the UAV's current map version as last acknowledged (0 = none known)
        self.acked_version = 0
        #: in state ``stale``: the version the UAV holds (issue the map above it)
        self.uav_version = 0
        #: versions this UAV acknowledged APPLIED to this sender: the only trusted delta bases
        self._confirmed: set[int] = set()
        self._maps: dict[int, GroundMap] = {}
        self._latest: GroundMap | None = None
        self._t: _Transfer | None = None
        #: state ``failed`` for want of any answer, with retries left: :meth:`on_status` starts it again
        self._retryable = False
        self._retries = 0

    # ------------------------------------------------------------- control
    @property
    def busy(self) -> bool:
        """A transfer is under way."""
        return self.state in ("sending", "waiting")

    @property
    def version(self) -> int:
        """Version of the newest map given to :meth:`send_map` (0 if none)."""
        return self._latest.version if self._latest is not None else 0

    def send_map(
        self, new_map: GroundMap, now_s: float, allow_delta: bool = True, derived: ObstacleDelta | None = None
    ) -> None:
        """Start sending ``new_map`` (replacing any transfer under way).

        With ``derived`` (the raw obstacles that turn ``derived.base_version``
        into ``new_map``), and the UAV's acknowledged map being that base, only
        the obstacles are sent (the UAV derives the rest; the whole-map CRC
        checks it).  Otherwise a delta is sent when the UAV's acknowledged map
        is one of the recent maps and ``new_map`` is expressible against it;
        else the full map.
        """
        if self._latest is not None and new_map.version <= self._latest.version:
            raise MapFormatError(f"map version {new_map.version} is not newer than {self._latest.version}")
        self._latest = new_map
        self._retries = 0  # a new version: its own retries
        self._maps[new_map.version] = new_map
        for v in sorted(self._maps)[: -self.settings.keep_versions]:
            if v != self.acked_version:
                del self._maps[v]
        allow_delta = allow_delta and self.acked_version in self._confirmed
        if (derived is not None and allow_delta and self.acked_version
                and derived.base_version == self.acked_version and derived.new_version == new_map.version):
            self._start(new_map, DELTA, derived.base_version, encode_obstacle_delta(derived), now_s)
            assert self._t is not None
            self._t.derived = True
            return
        self._start_regular(new_map, now_s, allow_delta)

    def _start_regular(self, new_map: GroundMap, now_s: float, allow_delta: bool = True) -> None:
        trusted = allow_delta and self.acked_version in self._confirmed
        base = self._maps.get(self.acked_version) if trusted and self.acked_version else None
        delta = diff_maps(base, new_map) if base is not None else None
        if delta is not None:
            blob = encode_delta(delta)
            if len(blob) < len(encode_map(new_map)):
                self._start(new_map, DELTA, base.version if base else 0, blob, now_s)
                return
        self._start(new_map, FULL, 0, encode_map(new_map), now_s)

    def _start(self, m: GroundMap, kind: int, base_version: int, blob: bytes, now_s: float) -> None:
        raw, packed = blob, False
        if self.settings.compress and len(blob) > FRAGMENT_BYTES:
            z = zlib.compress(blob, 9)
            if len(z) < len(blob):
                blob, packed = z, True
        t = _Transfer(m.version, kind, base_version, blob, map_crc32(m), m.obstacle_count, len(m.vertices), zlib=packed)
        t.need = set(range(t.count))
        self._t = t
        self.state = "sending"
        c = self.counters
        c.transfers += 1
        if kind == DELTA:
            c.delta_transfers += 1
        else:
            c.full_transfers += 1
        c.derived_transfers += int(kind == DELTA and is_obstacle_delta(raw))
        _log.info(
            "map v%d to UAV %d: %s, %d bytes in %d fragments",
            m.version, self.target_system,
            ("obstacles to derive on v%d" if is_obstacle_delta(raw) else "delta from v%d") % base_version
            if kind == DELTA else "full",
            len(blob), t.count,
        )

    # ------------------------------------------------------------- messages
    def pull_idle(self) -> bool:
        """:meth:`next_message` would return None and change nothing, at any time (no transfer under way)."""
        return self._t is None or not self.busy

    def next_message(self, now_s: float) -> Any | None:
        """The next announce/fragment to send now, or None (nothing due)."""
        t = self._t
        if t is None or not self.busy:
            return None
        if t.announce_pending:
            t.announce_pending = False
            t.last_tx_s = now_s
            self.counters.announces_sent += 1
            return mavlink.MAVLink_uavf_map_announce_message(
                self.target_system, self.target_component, t.version, t.base_version, t.kind | (ZLIB if t.zlib else 0),
                len(t.blob), zlib.crc32(t.blob) & 0xFFFFFFFF, t.map_crc, t.count,
                min(t.obstacle_count, 0xFFFF), min(t.vertex_count, 0xFFFF),
            )
        if t.need:
            i = min(t.need)
            t.need.discard(i)
            t.last_tx_s = now_s
            if i in t.sent_once:
                self.counters.fragments_retransmitted += 1
            t.sent_once.add(i)
            self.counters.fragments_sent += 1
            chunk = t.blob[i * FRAGMENT_BYTES : (i + 1) * FRAGMENT_BYTES]
            data = list(chunk) + [0] * (FRAGMENT_BYTES - len(chunk))
            if not t.need and t.retransmitting:
                # end of a retransmission round: poll at once (a re-announce is answered with the
                # bitmap) instead of waiting for the receiver's stall timeout
                t.retransmitting = False
                t.announce_pending = True
            return mavlink.MAVLink_uavf_map_fragment_message(
                self.target_system, self.target_component, t.version, i, len(chunk), data
            )
        self.state = "waiting"
        if now_s - t.last_tx_s >= self.settings.ack_timeout_s:
            t.rounds += 1
            if t.rounds > self.settings.max_rounds:
                self._fail(f"no acknowledgement after {self.settings.max_rounds} re-announces", retryable=True)
                return None
            t.announce_pending = True
            return self.next_message(now_s)
        return None

    def on_ack(self, ack: Any, now_s: float) -> None:
        """Handle a UAVF_MAP_ACK from the UAV."""
        self.counters.acks_received += 1
        self.acked_version = int(getattr(ack, "current_version", 0))
        t = self._t
        if (t is not None and self.state == "failed" and self._retryable and int(ack.version) == t.version
                and int(ack.status) == APPLIED):
            # a late answer to a transfer given up unanswered (the UAV read the frames queued for it once up)
            self._applied(t, " (late acknowledgement: the transfer had been given up unanswered)")
            return
        if t is None or int(ack.version) != t.version or not self.busy:
            return
        status = int(ack.status)
        if status == APPLIED:
            self._applied(t)
        elif status == IN_PROGRESS:
            if t.need:  # still in the first pass; its bitmap would only repeat what is queued
                return
            off = int(ack.bitmap_offset)
            bits = bytes(ack.bitmap)
            for k in range(BITMAP_FRAGMENTS):
                i = off + k
                if i >= t.count:
                    break
                if not bits[k // 8] & (1 << (k % 8)):
                    t.need.add(i)
            if t.need:
                t.retransmitting = True
                self.state = "sending"
        elif status == UNKNOWN_BASE and t.kind == DELTA and self._latest is not None:
            _log.info("UAV %d lacks base v%d; sending map v%d in full", self.target_system, t.base_version, t.version)
            self._start(self._latest, FULL, 0, encode_map(self._latest), now_s)
        elif status == BAD_CHECKSUM and t.derived and self._latest is not None:
            self.counters.derive_failures += 1
            _log.warning("UAV %d could not derive map v%d; sending it as a delta or in full", self.target_system, t.version)
            self._start_regular(self._latest, now_s)
        elif status == BAD_CHECKSUM:
            t.rounds += 1
            self.counters.restarts += 1
            if t.rounds > self.settings.max_rounds:
                self._fail("checksum failures")
                return
            _log.warning("UAV %d: map v%d failed its checksum; resending", self.target_system, t.version)
            t.need = set(range(t.count))
            t.announce_pending = True
            self.state = "sending"
        elif status == STALE_VERSION:
            # never "done": the UAV holds a newer version, or this version with another CRC (a reused
            # version); the ground must issue the map above the UAV's version
            self.state = "stale"
            self.uav_version = self.acked_version
            self.counters.stale += 1
            self._confirmed.discard(self.acked_version)
            _log.warning("UAV %d refused map v%d as stale: it holds v%d (newer, or the same version with "
                         "another CRC); the map must be issued above v%d", self.target_system, t.version,
                         self.acked_version, self.acked_version)
        else:
            self._fail(f"UAV rejected map v{t.version}: {_STATUS_NAMES.get(status, status)}")

    def _applied(self, t: _Transfer, note: str = "") -> None:
        self.state = "done"
        self._retryable = False
        self._confirmed = {t.version}
        self.counters.completed += 1
        _log.info("map v%d applied by UAV %d%s", t.version, self.target_system, note)

    def on_status(self, uav_map_version: int, now_s: float) -> bool:
        """The UAV's status (UAVF_LINK_STATUS) reports ``uav_map_version``: it is up and talking.

        A transfer given up unanswered is started again when the UAV holds an older (or another
        newer) version, at most ``max_retries`` times; when it holds this very version (its APPLIED
        acknowledgement lost) the transfer counts as done.  Returns True when a transfer was started.
        """
        t, latest = self._t, self._latest
        if self.state != "failed" or not self._retryable or t is None or latest is None:
            return False
        if uav_map_version == latest.version == t.version:
            self._applied(t, " (its status; the acknowledgement never arrived)")
            return False
        self._retries += 1
        self.counters.retries += 1
        _log.info("UAV %d is up with map v%d: sending map v%d again (retry %d of %d)", self.target_system,
                  uav_map_version, latest.version, self._retries, self.settings.max_retries)
        self._start_regular(latest, now_s)
        return True

    def _fail(self, why: str, *, retryable: bool = False) -> None:
        """Give the transfer up; ``retryable``: for want of any answer (see :meth:`on_status`)."""
        self.state = "failed"
        self.counters.failed += 1
        self._retryable = retryable and self._retries < self.settings.max_retries
        v = self._t.version if self._t is not None else 0
        if self._retryable:
            # the UAV's program is not up yet (or its link is down): not a failure of the map, logged as a warning
            _log.warning("map v%d to UAV %d unanswered: %s; sent again once the UAV reports its status",
                         v, self.target_system, why)
        else:
            _log.error("map transfer to UAV %d failed: %s%s", self.target_system, why,
                       f" (after {self._retries} retries)" if retryable else "")


# ===================================================================== receiver
@dataclass
class _Incoming:
    version: int
    kind: int
    base_version: int
    size: int
    blob_crc: int
    map_crc: int
    count: int
    frags: list[bytes | None]
    received: int = 0
    last_rx_s: float = 0.0
    last_ack_s: float = -math.inf
    zlib: bool = False


Validator = Callable[[GroundMap], None]
#: Computes the map an :class:`ObstacleDelta` turns the current map into (raise MapFormatError if it cannot).
Deriver = Callable[[GroundMap, ObstacleDelta], GroundMap]


class MapReceiver:
    """UAV side: assembles, verifies and atomically applies map versions.

    Parameters
    ----------
    settings:
        Limits and timing.
    validator:
        Extra check of a complete, decoded map (e.g. geometry sanity); raise
        :class:`~onboard.link.mapcodec.MapFormatError` (or any
        :class:`~onboard.errors.UavfError` / ``ValueError``) to reject it.
    current:
        The map stored on board at start (e.g. loaded from disk), or None.
    """

    def __init__(
        self,
        settings: ReceiverSettings | None = None,
        validator: Validator | None = None,
        current: GroundMap | None = None,
        deriver: Deriver | None = None,
    ) -> None:
        self.settings = settings or ReceiverSettings()
        self.validator = validator
        self.deriver = deriver
        self.current: GroundMap | None = current
        self.counters = ReceiverCounters()
        self._in: _Incoming | None = None
        self._pending_ack: Any | None = None
        self._rejected: dict[tuple[int, int], int] = {}  # (version, map CRC) -> status, for re-announces
        self._current_crc: int | None = None
        self._crc_of: GroundMap | None = None

    @property
    def current_version(self) -> int:
        """Version of the current map (0 if none)."""
        return self.current.version if self.current is not None else 0

    def current_crc32(self) -> int | None:
        """Whole-map CRC-32 of the current map (None without one); cached per map object."""
        m = self.current
        if m is None:
            return None
        if self._current_crc is None or self._crc_of is not m:
            self._current_crc, self._crc_of = map_crc32(m), m
        return self._current_crc

    # ------------------------------------------------------------- messages
    def on_message(self, msg: Any, now_s: float) -> list[MapApplied | MapRejected]:
        """Handle an announce or fragment (other messages are ignored); never raises."""
        try:
            mid = msg.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_UAVF_MAP_ANNOUNCE:
                return self._on_announce(msg, now_s)
            if mid == mavlink.MAVLINK_MSG_ID_UAVF_MAP_FRAGMENT:
                return self._on_fragment(msg, now_s)
        except Exception as exc:  # pragma: no cover - last line of defence on board
            _log.exception("map receiver: unexpected error on %s: %s", getattr(msg, "msgname", msg), exc)
        return []

    def pull_idle(self) -> bool:
        """:meth:`next_message` would return None and change nothing, at any time (no transfer, no ack due)."""
        return self._in is None and self._pending_ack is None

    def next_message(self, now_s: float) -> Any | None:
        """The UAVF_MAP_ACK to send now (latest state wins), or None."""
        t = self._in
        if t is not None:
            idle = now_s - t.last_rx_s
            if idle > self.settings.abandon_timeout_s:
                self.counters.abandoned += 1
                _log.warning("map v%d: no fragments for %.1f s; transfer abandoned", t.version, idle)
                self._in = None
            elif idle > self.settings.stall_timeout_s and now_s - t.last_ack_s > self.settings.stall_timeout_s:
                self._ack_progress(now_s)
        ack, self._pending_ack = self._pending_ack, None
        if ack is not None:
            self.counters.acks_sent += 1
        return ack

    # -------------------------------------------------------------- helpers
    def _ack(self, version: int, status: int, received: int = 0, offset: int = 0, bitmap: bytes = bytes(32)) -> None:
        self._pending_ack = mavlink.MAVLink_uavf_map_ack_message(
            version & 0xFFFFFFFF, status, self.current_version, min(received, 0xFFFF), offset, list(bitmap)
        )

    def _ack_progress(self, now_s: float) -> None:
        t = self._in
        assert t is not None
        first_missing = next((i for i, f in enumerate(t.frags) if f is None), 0)
        off = (first_missing // 8) * 8
        bits = bytearray(32)
        for k in range(BITMAP_FRAGMENTS):
            i = off + k
            if i >= t.count:
                break
            if t.frags[i] is not None:
                bits[k // 8] |= 1 << (k % 8)
        t.last_ack_s = now_s
        self._ack(t.version, IN_PROGRESS, t.received, off, bytes(bits))

    def _reject(
        self, version: int, status: int, counter: str, reason: str, map_crc: int | None = None
    ) -> list[MapApplied | MapRejected]:
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        _log.warning("map v%d rejected (%s): %s; keeping map v%d", version, _STATUS_NAMES[status], reason,
                     self.current_version)
        self._ack(version, status)
        if status in (INVALID_CONTENT, TOO_LARGE) and map_crc is not None:
            self._rejected[(version, map_crc)] = status
        return [MapRejected(version, status, reason)]

    def _on_announce(self, a: Any, now_s: float) -> list[MapApplied | MapRejected]:
        self.counters.announces += 1
        v, crc = int(a.version), int(a.map_crc32) & 0xFFFFFFFF
        if v <= self.current_version:
            if v == self.current_version:
                ours = self.current_crc32()
                if crc == ours:
                    self._ack(v, APPLIED)  # the map we hold: idempotent, not applied again
                    return []
                self.counters.version_conflicts += 1
                return self._reject(v, STALE_VERSION, "stale_version",
                                    f"version conflict: v{v} announced with CRC 0x{crc:08x}, ours is 0x{ours or 0:08x}")
            return self._reject(v, STALE_VERSION, "stale_version", f"older than current v{self.current_version}")
        if (v, crc) in self._rejected:
            self._ack(v, self._rejected[(v, crc)])
            return []
        t = self._in
        if t is not None and t.version == v and t.size == a.blob_size and t.blob_crc == a.blob_crc32:
            self._ack_progress(now_s)  # a re-announce asks where we are
            return []
        if t is not None and v < t.version:
            return self._reject(v, STALE_VERSION, "stale_version", f"older than transfer v{t.version} under way")
        size, count = int(a.blob_size), int(a.fragment_count)
        if size > self.settings.max_blob_bytes:
            return self._reject(v, TOO_LARGE, "too_large", f"{size} bytes > {self.settings.max_blob_bytes}", crc)
        if size == 0 or count != math.ceil(size / FRAGMENT_BYTES) or int(a.kind) not in (FULL, DELTA, ZLIB | FULL, ZLIB | DELTA):
            return self._reject(v, INVALID_CONTENT, "invalid_content",
                                f"inconsistent announce (size {size}, {count} fragments, kind {a.kind})", crc)
        kind, packed = int(a.kind) & ~ZLIB, bool(int(a.kind) & ZLIB)
        if kind == DELTA and int(a.base_version) != self.current_version:
            return self._reject(v, UNKNOWN_BASE, "unknown_base",
                                f"delta against v{a.base_version}, current is v{self.current_version}")
        if t is not None:
            _log.info("map v%d supersedes the transfer of v%d under way", v, t.version)
        self._in = _Incoming(v, kind, int(a.base_version), size, int(a.blob_crc32), int(a.map_crc32),
                             count, [None] * count, last_rx_s=now_s, zlib=packed)
        return []

    def _on_fragment(self, f: Any, now_s: float) -> list[MapApplied | MapRejected]:
        c = self.counters
        c.fragments += 1
        t = self._in
        v, i, n = int(f.version), int(f.index), int(f.len)
        if t is None or v != t.version:
            if v <= self.current_version:
                c.duplicates += 1
            else:
                c.unknown_version += 1
                _log.debug("fragment of unannounced map v%d ignored", v)
            return []
        if i >= t.count:
            c.out_of_range += 1
            _log.warning("map v%d: fragment %d out of range 0..%d ignored", v, i, t.count - 1)
            return []
        expect = FRAGMENT_BYTES if i < t.count - 1 else t.size - FRAGMENT_BYTES * (t.count - 1)
        if n != expect:
            c.bad_length += 1
            _log.warning("map v%d: fragment %d has %d bytes, expected %d; ignored", v, i, n, expect)
            return []
        t.last_rx_s = now_s
        if t.frags[i] is not None:
            c.duplicates += 1
            return []
        t.frags[i] = bytes(f.data[:n])
        t.received += 1
        if t.received == t.count:
            return self._finish(t, now_s)
        if i == t.count - 1:
            self._ack_progress(now_s)
        return []

    def _finish(self, t: _Incoming, now_s: float) -> list[MapApplied | MapRejected]:
        self._in = None
        blob = b"".join(x for x in t.frags if x is not None)
        if zlib.crc32(blob) & 0xFFFFFFFF != t.blob_crc:
            return self._reject(t.version, BAD_CHECKSUM, "bad_checksum", "blob CRC-32 mismatch")
        if t.zlib:
            limit = self.settings.max_blob_bytes
            try:
                inflater = zlib.decompressobj()
                blob = inflater.decompress(blob, limit + 1)
            except zlib.error as exc:
                return self._reject(t.version, INVALID_CONTENT, "invalid_content", f"zlib: {exc}", t.map_crc)
            if len(blob) > limit or inflater.unconsumed_tail:
                return self._reject(t.version, TOO_LARGE, "too_large", f"inflates to more than {limit} bytes", t.map_crc)
            if not inflater.eof or inflater.unused_data:
                return self._reject(t.version, INVALID_CONTENT, "invalid_content", "zlib stream truncated or followed by data",
                                    t.map_crc)
        try:
            if t.kind == FULL:
                new = decode_map(blob)
            else:
                if self.current is None:
                    return self._reject(t.version, UNKNOWN_BASE, "unknown_base", "delta but no current map")
                if is_obstacle_delta(blob):
                    return self._derive(t, blob, now_s)
                new = apply_delta(self.current, decode_delta(blob))
        except MapFormatError as exc:
            return self._reject(t.version, INVALID_CONTENT, "invalid_content", str(exc), t.map_crc)
        if new.version != t.version:
            return self._reject(t.version, INVALID_CONTENT, "invalid_content",
                                f"content says version {new.version}")
        return self._accept(t, new, now_s)

    def _derive(self, t: _Incoming, blob: bytes, now_s: float) -> list[MapApplied | MapRejected]:
        """An obstacle delta: derive the new map on board; the whole-map CRC-32 must then match."""
        assert self.current is not None
        if self.deriver is None:
            return self._reject(t.version, BAD_CHECKSUM, "derive_failed", "obstacle delta, but this receiver cannot derive")
        try:
            d = decode_obstacle_delta(blob)
            if d.base_version != self.current.version or d.new_version != t.version:
                raise MapFormatError(f"obstacle delta v{d.base_version}->v{d.new_version} does not fit")
            new = self.deriver(self.current, d)
        except (MapFormatError, UavfError, ValueError) as exc:
            return self._reject(t.version, BAD_CHECKSUM, "derive_failed", f"cannot derive: {exc}")
        out = self._accept(t, new, now_s, validate=False, crc_counter="derive_failed")
        self.counters.derived += int(self.current is new)
        return out

    def _accept(
        self, t: _Incoming, new: GroundMap, now_s: float, validate: bool = True, crc_counter: str = "bad_checksum"
    ) -> list[MapApplied | MapRejected]:
        if new.version != t.version:
            return self._reject(t.version, INVALID_CONTENT, "invalid_content", f"content says version {new.version}")
        if map_crc32(new) != t.map_crc:
            return self._reject(t.version, BAD_CHECKSUM, crc_counter, "whole-map CRC-32 mismatch")
        if validate and self.settings.edge_buffer_m is not None:
            try:
                check_edges_clear(new, self.settings.edge_buffer_m)
            except MapFormatError as exc:
                self.counters.edges_blocked += 1
                return self._reject(t.version, INVALID_CONTENT, "invalid_content", str(exc), t.map_crc)
        if validate and self.validator is not None:
            try:
                self.validator(new)
            except (UavfError, ValueError) as exc:
                return self._reject(t.version, INVALID_CONTENT, "invalid_content", f"validation: {exc}", t.map_crc)
        self.current = new  # the atomic switch: one reference assignment
        self._current_crc, self._crc_of = t.map_crc, new
        self.counters.applied += 1
        self._ack(t.version, APPLIED)
        _log.info("map v%d applied (%s, %d bytes, %d obstacles, %d vertices, %d edges)", new.version,
                  "delta" if t.kind == DELTA else "full", t.size, new.obstacle_count, len(new.vertices),
                  len(new.edges))
        return [MapApplied(new, t.kind, t.size, now_s)]


# ================================================================= edge check
def check_edges_clear(m: GroundMap, buffer_m: float = 0.0) -> None:
    """Refuse ``m`` if a graph edge passes through the interior of one of its obstacles.

    Every obstacle of ``m`` is buffered by ``buffer_m`` (:func:`onboard.geometry.planar.buffer_polygon`;
    ``0``: the raw polygon) and every edge is tested with the vectorised
    :func:`onboard.geometry.planar.segments_blocked` (bounding-box culled; touching a boundary or running
    along an edge is clear).  Its cost on the ``paper_obstacles`` map is in ``docs/groundlink.md``.

    Raises
    ------
    MapFormatError
        An edge crosses an obstacle (the message names the first such edge and obstacle), or an obstacle
        is not a valid convex polygon.
    """
    from onboard.errors import GeometryError
    from onboard.geometry.planar import ConvexPolygon, buffer_polygon, segments_blocked

    if not len(m.edges) or not m.polygons:
        return
    try:
        polys = [ConvexPolygon(p) for p in m.polygons]
        if buffer_m > 0:
            polys = [buffer_polygon(p, buffer_m) for p in polys]
    except GeometryError as exc:
        raise MapFormatError(f"map v{m.version}: invalid obstacle: {exc}") from None
    a, b = m.vertices[m.edges[:, 0]], m.vertices[m.edges[:, 1]]
    blocked = segments_blocked(a, b, polys)
    if blocked.any():
        k = int(blocked.argmax())
        hit = next(i for i, p in enumerate(polys) if segments_blocked(a[k], b[k], [p])[0])
        i, j = (int(x) for x in m.edges[k])
        raise MapFormatError(
            f"map v{m.version}: {int(blocked.sum())} edge(s) cross an obstacle, e.g. edge {i}-{j} "
            f"({a[k][0]:.1f}, {a[k][1]:.1f}) -> ({b[k][0]:.1f}, {b[k][1]:.1f}) m through obstacle {hit}"
            + (f" buffered by {buffer_m:g} m" if buffer_m > 0 else "")
        )

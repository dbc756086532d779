"""Sans-IO MAVLink 2 framing of the ground link: project dialect, signing policy, counters.

One :class:`MavCodec` per link end.  :meth:`MavCodec.encode` turns a message
into signed frame bytes; :meth:`MavCodec.feed` turns received bytes into the
accepted messages, counting and logging everything rejected:

* **framing / CRC** -- only MAVLink 2 frames (magic 0xFD) are parsed; a frame
  whose CRC-16/X.25 (with the message's CRC_EXTRA) fails is counted in
  ``bad_crc`` and the parser resynchronises one byte after its start (so a
  corrupted length byte costs at most that frame, not the next one too);
  unknown message ids (whose CRC cannot be checked) count in ``unknown_msgid``;
* **signing** -- the policy of ``docs/groundlink.md``: every message must be
  signed with the link key, except ids in ``allow_unsigned`` (default:
  RADIO_STATUS, which a radio modem injects and cannot sign).  Commands and
  map / gains updates are in :data:`NEVER_UNSIGNED` and are never accepted
  unsigned, whatever the configuration.  Signatures are verified *before* the
  timestamp is recorded (pymavlink's own check records the timestamp first, so
  one forged frame with a huge timestamp would block the genuine stream);
* **replay** -- per (link id, sysid, compid) stream the 48-bit signing
  timestamp (10 us units since 2015-01-01) must strictly increase; a new stream
  must not be more than 60 s behind our clock.
* **cross-link replay** -- the receiver pins the link ids it accepts
  (``accept_link_ids``, default: only its own ``link_id``).  Both ends of UAV
  *i*'s link sign with link id *i* (the UAV with its own id, the ground with
  the id of the UAV the link goes to), so a genuine frame recorded on link A
  and replayed on link B is refused (counted in ``replayed``): the link id is
  inside the signed bytes and cannot be changed without the key.  A signed
  frame carrying our own system and component id (our own frame reflected
  back) is refused the same way.
* **resynchronisation** -- a frame whose CRC *or signature* fails restarts the
  search one byte after its start byte, not after its claimed length: a frame
  cut inside its 13-byte signature block would otherwise take the first bytes
  of the next, intact frame with it.

Outgoing timestamps follow ``clock()`` (Unix seconds) and step by one per frame,
so both ends need clocks within 60 s of each other (GPS time on the UAV, NTP on
the ground station) -- or the UAV's clock catches up from received frames.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any

from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.keys import SigningKey
from onboard.link.tlog import TlogWriter

__all__ = [
    "LinkCounters",
    "MavCodec",
    "NEVER_UNSIGNED",
    "DEFAULT_ALLOW_UNSIGNED",
    "MAVLINK_EPOCH_UNIX_S",
    "unix_time_s",
]

_log = logging.getLogger(__name__)

#: The signing clock a codec reads by default: Unix seconds (the link layer's clock; the cores take theirs from it).
unix_time_s: Callable[[], float] = time.time

#: 2015-01-01T00:00:00Z, the origin of MAVLink 2 signing timestamps, in Unix seconds.
MAVLINK_EPOCH_UNIX_S = 1_420_070_400
_TS_PER_S = 100_000  # signing timestamp units (10 us) per second
_NEW_STREAM_MAX_AGE = 60 * _TS_PER_S

#: Messages that are never accepted unsigned: commands, map, gains, obstacle reports, relayed states.
NEVER_UNSIGNED: frozenset[int] = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
        mavlink.MAVLINK_MSG_ID_SET_MODE,
        mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
        mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
        mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
        mavlink.MAVLINK_MSG_ID_UAVF_MAP_ANNOUNCE,
        mavlink.MAVLINK_MSG_ID_UAVF_MAP_FRAGMENT,
        mavlink.MAVLINK_MSG_ID_UAVF_MAP_ACK,
        mavlink.MAVLINK_MSG_ID_UAVF_GAINS,
        mavlink.MAVLINK_MSG_ID_UAVF_OBSTACLE_REPORT,
        mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU,
        mavlink.MAVLINK_MSG_ID_UAVF_STATE_BATCH,
        mavlink.MAVLINK_MSG_ID_UAVF_STATE_PACK,
    }
)

#: Default ids accepted unsigned: RADIO_STATUS (injected by the radio modem itself).
DEFAULT_ALLOW_UNSIGNED: frozenset[int] = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


@dataclass
class LinkCounters:
    """What one :class:`MavCodec` accepted and rejected (frames unless noted)."""

    frames_sent: int = 0
    bytes_sent: int = 0
    frames_ok: int = 0
    bytes_received: int = 0
    noise_bytes: int = 0  #: bytes skipped while searching for a frame start
    bad_crc: int = 0
    bad_frame: int = 0  #: header / length / decode errors other than CRC
    unknown_msgid: int = 0
    unsigned_rejected: int = 0
    unsigned_accepted: int = 0
    bad_signature: int = 0
    replayed: int = 0

    def as_dict(self) -> dict[str, int]:
        """Counters as a dict (for JSON metrics)."""
        return asdict(self)

    @property
    def security_rejects(self) -> int:
        """Frames rejected by the signing policy (unsigned + bad signature + replayed)."""
        return self.unsigned_rejected + self.bad_signature + self.replayed


class MavCodec:
    """One end of the ground link: MAVLink 2 + project dialect + signing, without I/O.

    Parameters
    ----------
    system_id, component_id:
        Our MAVLink address (ground station: 255/190 by convention; UAV i: i/191).
    key:
        Shared signing key; ``None`` disables signing entirely (tests, bench only).
    link_id:
        Signing link id of our outgoing frames (0..255).
    accept_link_ids:
        Link ids of signed frames we accept (default: only ``link_id``; the
        ground link's convention is one id per link, the UAV's system id).
    allow_unsigned:
        Message ids accepted without a signature (minus :data:`NEVER_UNSIGNED`).
    clock:
        Wall clock in Unix seconds, for signing timestamps.
    tlog:
        If given, every sent frame and every accepted received frame is recorded.
    """

    def __init__(
        self,
        system_id: int,
        component_id: int = 191,
        key: SigningKey | None = None,
        link_id: int = 0,
        allow_unsigned: Iterable[int] = DEFAULT_ALLOW_UNSIGNED,
        clock: Callable[[], float] = unix_time_s,
        tlog: TlogWriter | None = None,
        accept_link_ids: Iterable[int] | None = None,
    ) -> None:
        self._tx = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._key = key
        self._clock = clock
        self._tlog = tlog
        self.allow_unsigned = frozenset(allow_unsigned) - NEVER_UNSIGNED
        self._max_seen_ts = 0
        self.accept_link_ids = frozenset([link_id & 0xFF] if accept_link_ids is None else accept_link_ids)
        self._own = (system_id, component_id)
        if key is not None:
            self._tx.signing.secret_key = key.secret
            self._tx.signing.link_id = link_id & 0xFF
            self._tx.signing.sign_outgoing = True
            self._tx.signing.timestamp = self._now_ts()
        self._streams: dict[tuple[int, int, int], int] = {}
        self._buf = bytearray()
        self.counters = LinkCounters()
        self._log_budget: dict[str, int] = {}

    # ---------------------------------------------------------------- sending
    @property
    def mav(self) -> Any:
        """The dialect's ``MAVLink`` object: use its ``*_encode`` methods to build messages."""
        return self._tx

    @property
    def signed(self) -> bool:
        """Whether outgoing frames are signed and incoming ones must be."""
        return self._key is not None

    def encode(self, msg: Any) -> bytes:
        """Frame (and sign) ``msg``; returns the bytes to write to the link."""
        if self._key is not None:
            self._tx.signing.timestamp = max(self._tx.signing.timestamp, self._now_ts())
        buf = bytes(msg.pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256
        self.counters.frames_sent += 1
        self.counters.bytes_sent += len(buf)
        if self._tlog is not None:
            self._tlog.write(buf)
        return buf

    # -------------------------------------------------------------- receiving
    def feed(self, data: bytes) -> list[Any]:
        """Parse received bytes; return the accepted messages (rejections are counted)."""
        c = self.counters
        c.bytes_received += len(data)
        buf = self._buf
        buf += data
        out: list[Any] = []
        i = 0
        n = len(buf)
        while True:
            j = buf.find(0xFD, i)
            if j < 0:
                c.noise_bytes += n - i
                i = n
                break
            c.noise_bytes += j - i
            i = j
            if n - j < 10:
                break
            plen, flags = buf[j + 1], buf[j + 2]
            if flags & ~mavlink.MAVLINK_IFLAG_SIGNED:
                self._reject("bad_frame", f"invalid incompat_flags 0x{flags:02x}")
                i = j + 1
                continue
            flen = 12 + plen + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if flags & 1 else 0)
            if n - j < flen:
                break
            frame = bytes(buf[j : j + flen])
            consumed, msg = self._accept(frame)
            if msg is not None:
                out.append(msg)
            # consumed is False after a CRC or signature failure: the frame may be cut short
            # (its claimed length then covers the next frame's first bytes), so resynchronise.
            i = j + flen if consumed else j + 1
        del buf[:i]
        return out

    def _accept(self, frame: bytes) -> tuple[bool, Any]:
        """Check one candidate frame; returns (frame was valid MAVLink, accepted message or None)."""
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        if msgid not in mavlink.mavlink_map:
            self._reject("unknown_msgid", f"unknown message id {msgid}")
            return False, None
        try:
            msg = self._rx.decode(bytearray(frame))
        except (mavlink.MAVError, Exception) as exc:  # decode raises struct/Unicode errors too
            text = str(getattr(exc, "message", exc))
            self._reject("bad_crc" if "CRC" in text else "bad_frame", text)
            return False, None
        sysid, compid = frame[5], frame[6]
        if frame[2] & mavlink.MAVLINK_IFLAG_SIGNED:
            if self._key is None:
                pass  # signing disabled at this end: accept
            else:
                verdict = self._verify(frame, sysid, compid)
                if verdict != "ok":
                    self._reject(verdict, f"{msg.get_type()} from {sysid}/{compid} link {frame[-13]}")
                    # a bad signature may be a frame cut inside its signature block: resynchronise
                    return verdict != "bad_signature", None
        elif self._key is not None:
            if msgid in self.allow_unsigned:
                self.counters.unsigned_accepted += 1
            else:
                self._reject("unsigned_rejected", f"unsigned {msg.get_type()} from {sysid}/{compid}")
                return True, None
        self.counters.frames_ok += 1
        if self._tlog is not None:
            self._tlog.write(frame)
        return True, msg

    def _verify(self, frame: bytes, sysid: int, compid: int) -> str:
        assert self._key is not None
        sig = hashlib.sha256(self._key.secret + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(sig, frame[-6:]):
            return "bad_signature"
        link_id = frame[-13]
        if link_id not in self.accept_link_ids or (sysid, compid) == self._own:
            return "replayed"  # genuine, but signed for another link (or our own frame reflected)
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None and ts <= last:
            return "replayed"
        if last is None and ts + _NEW_STREAM_MAX_AGE < self._now_ts():
            return "replayed"
        self._streams[stream] = ts
        self._max_seen_ts = max(self._max_seen_ts, ts)
        # Our next outgoing timestamp is after anything we accepted (pymavlink does the same).
        self._tx.signing.timestamp = max(self._tx.signing.timestamp, ts)
        return "ok"

    def _now_ts(self) -> int:
        wall = int((self._clock() - MAVLINK_EPOCH_UNIX_S) * _TS_PER_S)
        return max(wall, self._max_seen_ts)

    def _reject(self, counter: str, detail: str) -> None:
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
        # Log the first 5 of each kind, then every 100th, so a noisy link cannot flood the log.
        k = self._log_budget.get(counter, 0) + 1
        self._log_budget[counter] = k
        if k <= 5 or k % 100 == 0:
            _log.warning("ground link rejected a frame (%s, #%d): %s", counter, k, detail[:120])

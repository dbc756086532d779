"""Byte scheduler of one ground link: priorities, a byte budget, latest-wins telemetry (sans-IO).

The link carries ``rate_b_s`` bytes per second (11,520 B/s at 115,200 baud 8N1).
:meth:`LinkScheduler.poll` returns the frames to write now; their total never
runs ahead of a token bucket of depth ``burst_s`` seconds, so the serial port's
buffer never holds more than about one bucket plus one frame: nothing queues
beyond what the link can carry, and a newer telemetry value is never stuck
behind a stale one.

Service order, each time there are tokens:

1. **commands** -- a bounded FIFO (:meth:`submit`); when full, the newest is
   refused and counted (the caller reports the failure to the operator);
2. **telemetry reserve** -- up to ``telemetry_reserve`` of the rate for
   telemetry, so a long map transfer cannot starve neighbour states that the
   safe mode needs (paper Sec. III);
3. **map / gains updates** -- pulled from sources (e.g.
   :meth:`onboard.link.mapsync.MapSender.next_message`), so they are
   generated only when bytes are free;
4. **telemetry** -- latest-wins slots keyed by (source, message type)
   (:meth:`offer`): a new value replaces the unsent old one in place (counted
   as ``superseded``); slots are served oldest-first.  With ``batch_states``,
   relayed neighbour states waiting together leave as one ``UAVF_STATE_BATCH``
   frame in the oldest one's turn (:mod:`onboard.link.batch`), or, with
   ``quantise_states``, as ``UAVF_STATE_PACK`` frames of up to 15 quantised
   states (:mod:`onboard.link.statepack`; the ground's links).  With
   ``state_hold_s`` > 0 the first state to wait is held that long (unless a
   frame's worth waits), so that the states of one control period, arriving
   from N UAVs a few milliseconds apart, share a frame instead of each paying
   a header and a signature.

Frames are encoded (and signed) only when chosen, by the ``encode`` callable
(:meth:`onboard.link.codec.MavCodec.encode`).

Idle fast path: a source may come with an ``idle()`` check (:meth:`add_source`;
by default its owner's ``pull_idle`` method, e.g.
:meth:`onboard.link.mapsync.MapSender.pull_idle`), true only when ``pull(now)``
would return None and change nothing, whatever ``now``.  With no commands, no
telemetry and every source idle, :meth:`poll` only updates the token bucket and
returns ``[]``, without asking the sources (what the slow path would have done,
at less cost: a link end polls every 10 ms and is idle most of the time).

Skipping polls (:attr:`quiescent`): the bucket's update ``min(cap, tokens + dt
rate)`` gives ``cap`` again whatever ``dt`` once the bucket is full, so while
the scheduler is idle and both buckets are full, leaving polls out changes
nothing that a later poll computes (the fast-time simulator uses this).
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

from onboard.link import statepack
from onboard.link.batch import BATCH_MAX, batchable, pack_states
from onboard.settings import SettingError

__all__ = ["MessageClass", "SchedulerSettings", "SchedulerCounters", "LinkScheduler"]

_log = logging.getLogger(__name__)


class MessageClass(IntEnum):
    """Priority classes, highest first."""

    COMMAND = 0
    MAP = 1
    TELEMETRY = 2


@dataclass(frozen=True)
class SchedulerSettings:
    """Budget of one link.

    Attributes
    ----------
    rate_b_s:
        Link capacity, bytes per second.
    burst_s:
        Token-bucket depth, seconds of link time.
    telemetry_reserve:
        Fraction of the rate reserved for telemetry while map updates are pending, 0..1.
    max_commands:
        Commands queued at most.
    batch_states:
        Send the ``UAVF_STATE_ENU`` waiting together as one ``UAVF_STATE_BATCH`` (up to
        :data:`onboard.link.batch.BATCH_MAX` to a frame); False: one frame each.
    quantise_states:
        With ``batch_states``: send them quantised, as ``UAVF_STATE_PACK`` (up to 15 in 2-D, 11 in
        3-D to a frame, even a lone one; a state a pack cannot represent goes as a plain
        ``UAVF_STATE_ENU``), instead of the float ``UAVF_STATE_BATCH``.
    state_hold_s:
        How long the first waiting ``UAVF_STATE_ENU`` may wait for others to share its frame, s
        (0: sent at once; a frame's worth waiting is sent at once too).
    """

    rate_b_s: float = 11_520.0
    burst_s: float = 0.05
    telemetry_reserve: float = 0.25
    max_commands: int = 32
    batch_states: bool = True
    quantise_states: bool = False
    state_hold_s: float = 0.0

    def __post_init__(self) -> None:
        h = self.state_hold_s
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or not 0 <= h <= 1.0:
            raise SettingError("state_hold_s", f"must be a number in [0, 1] s, got {h!r}")


@dataclass
class SchedulerCounters:
    """What the scheduler sent and refused."""

    bytes_by_class: dict[str, int] = field(default_factory=lambda: {c.name: 0 for c in MessageClass})
    frames_by_class: dict[str, int] = field(default_factory=lambda: {c.name: 0 for c in MessageClass})
    bytes_by_type: dict[str, int] = field(default_factory=dict)
    superseded: int = 0
    #: the superseded ones by message type (e.g. ``UAVF_STATE_ENU``: own states a busy port did not drain in time)
    superseded_by_type: dict[str, int] = field(default_factory=dict)
    commands_refused: int = 0

    @property
    def bytes_total(self) -> int:
        """Bytes sent in all classes."""
        return sum(self.bytes_by_class.values())


class LinkScheduler:
    """Shares one link's bytes between commands, map updates and telemetry.

    Parameters
    ----------
    encode:
        Turns a message into frame bytes (signing it).
    settings:
        Budget.
    """

    def __init__(self, encode: Callable[[Any], bytes], settings: SchedulerSettings | None = None) -> None:
        self.settings = settings or SchedulerSettings()
        # the buckets' depths (the same products poll() would compute every call)
        self._cap = self.settings.rate_b_s * self.settings.burst_s
        self._reserve_cap = self._cap * self.settings.telemetry_reserve
        self._encode = encode
        self._commands: deque[Any] = deque()
        self._sources: list[tuple[Callable[[float], Any | None], Callable[[], bool] | None]] = []
        self._telemetry: OrderedDict[Hashable, Any] = OrderedDict()
        self._tokens = 0.0
        self._reserve = 0.0
        self._last_s: float | None = None
        #: when the oldest waiting state was offered (None: no state waits); for ``state_hold_s``
        self._states_since_s: float | None = None
        self._frame_states = (statepack.MAX_ENTRIES_2D if self.settings.quantise_states else BATCH_MAX)
        self.counters = SchedulerCounters()

    # ------------------------------------------------------------- inputs
    def submit(self, msg: Any) -> bool:
        """Queue a command (highest priority); False (and counted) if the queue is full."""
        if len(self._commands) >= self.settings.max_commands:
            self.counters.commands_refused += 1
            _log.warning("command queue full (%d); %s refused", self.settings.max_commands, msg.get_type())
            return False
        self._commands.append(msg)
        return True

    def add_source(self, pull: Callable[[float], Any | None], idle: Callable[[], bool] | None = None) -> None:
        """Register a map/gains source: ``pull(now_s)`` returns its next message or None.

        ``idle()``, if given, is true only when ``pull`` would return None and change nothing
        at any time (it enables the idle fast path); default: ``pull``'s owner's ``pull_idle``
        method, if it has one.
        """
        if idle is None:
            idle = getattr(getattr(pull, "__self__", None), "pull_idle", None)
        self._sources.append((pull, idle))

    @property
    def idle(self) -> bool:
        """Nothing to send: no command, no telemetry, and every source has an idle check that holds."""
        if self._commands or self._telemetry:
            return False
        for _, idle in self._sources:
            if idle is None or not idle():
                return False
        return True

    @property
    def quiescent(self) -> bool:
        """Idle with both token buckets full: polls may be left out until something changes.

        (A full bucket stays exactly full whatever the time between polls, see the module docstring.)
        """
        if self._commands or self._telemetry or self._last_s is None:
            return False
        if self._tokens != self._cap or self._reserve != self._reserve_cap:
            return False
        for _, idle in self._sources:
            if idle is None or not idle():
                return False
        return True

    def quiet_at(self, now_s: float) -> bool:
        """Whether :meth:`poll` at ``now_s`` would return nothing and change nothing a later poll depends on: it is
        :attr:`quiescent`, or, with both buckets full, no command and every source idle, all that waits is states
        held back for more (``state_hold_s``).  A caller may then leave the poll out (the fast-time loop does)."""
        # (quiescent's checks once: the fast-time loop asks this of every link every tick)
        if self._commands or self._last_s is None or self._tokens != self._cap or self._reserve != self._reserve_cap:
            return False
        for _, idle in self._sources:
            if idle is None or not idle():
                return False
        tel = self._telemetry
        if not tel:
            return True  # quiescent
        for m in tel.values():
            if not batchable(m):
                return False
        return self._states_since_s is not None and self._states_held(now_s)

    def offer(self, msg: Any, source: int | None = None, t_s: float | None = None) -> None:
        """Offer telemetry, latest-wins per (source, message type).

        Parameters
        ----------
        msg:
            The message.
        source:
            Whose data it is (e.g. the relayed UAV's sysid); default the message's type alone.
        t_s:
            When it is offered, on the clock of :meth:`poll` (default: the last poll's time); only
            ``state_hold_s`` uses it.
        """
        key = (source, msg.get_msgId())
        if key in self._telemetry:
            self.counters.superseded += 1
            name = msg.get_type()
            self.counters.superseded_by_type[name] = self.counters.superseded_by_type.get(name, 0) + 1
        elif self._states_since_s is None and self.settings.state_hold_s > 0 and batchable(msg):
            now = t_s if t_s is not None else self._last_s
            self._states_since_s = now if now is not None else -math.inf
        self._telemetry[key] = msg  # replaces in place: keeps its turn

    @property
    def pending_telemetry(self) -> int:
        """Telemetry slots waiting."""
        return len(self._telemetry)

    # ------------------------------------------------------------- output
    def poll(self, now_s: float) -> list[bytes]:
        """Frames to write now, in order, within the byte budget."""
        s = self.settings
        cap = self._cap
        if self._last_s is None:
            self._last_s = now_s
            self._tokens = cap
        dt = max(0.0, now_s - self._last_s)
        self._last_s = now_s
        self._tokens = min(cap, self._tokens + dt * s.rate_b_s)
        self._reserve = min(self._reserve_cap, self._reserve + dt * s.rate_b_s * s.telemetry_reserve)
        if self.idle:
            return []  # what the loop below returns (every source would answer None), without asking
        out: list[bytes] = []
        while self._tokens > 0:
            frame = self._next(now_s)
            if frame is None:
                break
            out.append(frame)
        return out

    def _emit(self, msg: Any, cls: MessageClass) -> bytes:
        frame = self._encode(msg)
        n = len(frame)
        self._tokens -= n  # may go negative by < one frame: repaid before the next frame
        c = self.counters
        c.bytes_by_class[cls.name] += n
        c.frames_by_class[cls.name] += 1
        t = msg.get_type()
        c.bytes_by_type[t] = c.bytes_by_type.get(t, 0) + n
        return frame

    def _states_held(self, now_s: float) -> bool:
        """The waiting states wait for more (``state_hold_s``)."""
        since = self._states_since_s
        if since is None or now_s - since >= self.settings.state_hold_s:
            return False
        return sum(1 for m in self._telemetry.values() if batchable(m)) < self._frame_states

    def _pop_telemetry(self, now_s: float) -> Any | None:
        """The next telemetry message to send (states held back: the next other one; None: nothing)."""
        s = self.settings
        held = self._states_since_s is not None and self._states_held(now_s)
        key = None
        for k, m in self._telemetry.items():
            if not (held and batchable(m)):
                key = k
                break
        if key is None:
            return None
        msg = self._telemetry.pop(key)
        if s.batch_states and batchable(msg):
            if s.quantise_states:
                msg = self._pack_quantised(msg)
            else:
                # the other waiting states go with it, in their turn order, as one UAVF_STATE_BATCH
                more = [k for k, m in self._telemetry.items() if batchable(m)][: BATCH_MAX - 1]
                if more:
                    msg = pack_states([msg] + [self._telemetry.pop(k) for k in more])
        if self._states_since_s is not None and not any(batchable(m) for m in self._telemetry.values()):
            self._states_since_s = None
        return msg

    def _pack_quantised(self, first: Any) -> Any:
        """``first`` and the waiting states that fit with it as one ``UAVF_STATE_PACK`` (or ``first`` alone, plain)."""
        if not statepack.packable(first):
            return first  # never clipped: a plain float frame
        keys = [k for k, m in self._telemetry.items() if batchable(m)]
        msg, used = statepack.pack([first] + [self._telemetry[k] for k in keys])
        for i in used[1:]:
            del self._telemetry[keys[i - 1]]
        return msg

    def _next(self, now_s: float) -> bytes | None:
        if self._commands:
            return self._emit(self._commands.popleft(), MessageClass.COMMAND)
        if self._telemetry and self._reserve > 0:
            msg = self._pop_telemetry(now_s)
            if msg is not None:
                frame = self._emit(msg, MessageClass.TELEMETRY)
                self._reserve -= len(frame)
                return frame
        for k, (pull, _) in enumerate(self._sources):
            msg = pull(now_s)
            if msg is not None:
                # round-robin between sources (map, gains): the one served goes last
                self._sources.append(self._sources.pop(k))
                return self._emit(msg, MessageClass.MAP)
        if self._telemetry:
            msg = self._pop_telemetry(now_s)
            if msg is not None:
                return self._emit(msg, MessageClass.TELEMETRY)
        return None

"""One end of one ground link, without I/O: the signed codec and the byte scheduler.

The real drivers move its bytes through a serial port; the fast-time
simulator through an in-memory model of the 115.2 kb/s link; a tlog replay
feeds recorded bytes.  Either way the same frames are built, signed, parsed
and scheduled (commands > map/gains > telemetry within the link's byte rate).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from onboard.link.batch import expand
from onboard.link.codec import MavCodec
from onboard.link.scheduler import LinkScheduler, SchedulerSettings

__all__ = ["LinkEndpoint"]


class LinkEndpoint:
    """Codec + scheduler of one link end.

    Parameters
    ----------
    codec:
        Signs and encodes what is sent, parses and verifies what arrives.
    settings:
        Byte rate and priorities of the scheduler (default: 11,520 B/s).
    """

    def __init__(self, codec: MavCodec, settings: SchedulerSettings | None = None) -> None:
        self.codec = codec
        self.sched = LinkScheduler(codec.encode, settings)

    @property
    def mav(self) -> Any:
        """The dialect's ``MAVLink`` object (its ``*_encode`` methods build messages)."""
        return self.codec.mav

    def receive(self, data: bytes) -> list[Any]:
        """Parse ``data``; returns the accepted messages (bad CRC, bad signature, replays dropped).

        A ``UAVF_STATE_BATCH`` or ``UAVF_STATE_PACK`` comes out as the ``UAVF_STATE_ENU``
        messages it carries (:mod:`onboard.link.batch`, :mod:`onboard.link.statepack`).
        """
        return expand(self.codec.feed(data)) if data else []

    def transmit(self, t_s: float) -> list[bytes]:
        """The frames the scheduler releases at ``t_s`` (s, the driver's clock)."""
        return self.sched.poll(t_s)

    def submit(self, msg: Any) -> bool:
        """Queue a command-class message (never dropped while the queue has room)."""
        return self.sched.submit(msg)

    def offer(self, msg: Any, source: int | None = None, t_s: float | None = None) -> None:
        """Offer telemetry: latest wins per (message type, ``source``); ``t_s``: now, on :meth:`transmit`'s clock."""
        self.sched.offer(msg, source=source, t_s=t_s)

    def add_source(self, pull: Callable[[float], Any | None]) -> None:
        """Add a pull source (map fragments, gains, acks) asked for its next message when there is room."""
        self.sched.add_source(pull)

"""In-memory model of one 115.2 kb/s ground link, for fast time.

Each direction is a :class:`sitl_scenarios.serial_link.WireModel` (the same
sans-IO model the pty relay of ``uavf link`` uses): paced at the line rate
(115,200 baud 8N1 = 11,520 B/s), delayed by ``latency_s``, with seeded byte
loss, bit errors and outages.  Its two ends are :class:`onboard.ports.GroundLink`
pipes: the autonomy core and the ground core write their codec's frames into
them and read what the wire delivered by the simulated clock.

``ideal=True`` is the no-link model of studies: every byte is delivered at
once, unpaced and unimpaired.
"""

from __future__ import annotations

from collections.abc import Callable

from sitl_scenarios.serial_link import LinkSettings, WireModel

__all__ = ["ModelLink", "LinkEnd"]


class LinkEnd:
    """One end of a :class:`ModelLink` (implements :class:`onboard.ports.GroundLink`)."""

    def __init__(self, link: ModelLink, side: int) -> None:
        self._link = link
        self._side = side
        self.inbox = bytearray()

    def read(self, max_bytes: int = 4096) -> bytes:
        self._link.deliver()
        if not self.inbox:
            return b""
        out = bytes(self.inbox[:max_bytes])
        del self.inbox[:max_bytes]
        return out

    def write(self, data: bytes) -> int:
        self._link.send(self._side, data)
        return len(data)

    def close(self) -> None:
        self.inbox.clear()


class ModelLink:
    """Both directions of one link on a shared simulated clock.

    Parameters
    ----------
    settings:
        Line rate and impairments (seed included; direction 0 is ground -> air, 1 air -> ground).
    clock:
        Returns the simulated time, s.
    ideal:
        Deliver everything at once (no pacing, no impairment).
    """

    def __init__(self, settings: LinkSettings, clock: Callable[[], float], ideal: bool = False) -> None:
        self.settings = settings
        self.ideal = ideal
        self._clock = clock
        self.wires = (WireModel(settings, 0), WireModel(settings, 1))
        # an unimpaired link needs no random draws: each write arrives whole when its last byte
        # has crossed the paced wire (the same pacing as WireModel's)
        self._fast = settings.loss_prob == 0.0 and settings.ber == 0.0 and not settings.outages
        self._wire_t = [0.0, 0.0]
        self._byte_s = 1.0 / settings.rate_b_s
        self._flight: tuple[list[tuple[float, bytes]], list[tuple[float, bytes]]] = ([], [])
        self.ground = LinkEnd(self, 0)
        self.air = LinkEnd(self, 1)
        self.bytes_sent = [0, 0]

    def _ends(self) -> tuple[LinkEnd, LinkEnd]:
        return self.ground, self.air

    def send(self, side: int, data: bytes) -> None:
        """``side`` (0 ground, 1 air) wrote ``data`` now."""
        self.bytes_sent[side] += len(data)
        if self.ideal:
            self._ends()[1 - side].inbox += data
        elif self._fast:
            now = self._clock()
            done = max(self._wire_t[side], now - self.settings.burst_s) + len(data) * self._byte_s
            self._wire_t[side] = done
            self._flight[side].append((done + self.settings.latency_s, data))
            c = self.wires[side].counters
            c.offered += len(data)
            c.sent += len(data)
            c.wire_time_s = done
        else:
            self.wires[side].transmit(data, self._clock())

    def deliver(self) -> None:
        """Move what the wires delivered by now into the receiving ends' buffers."""
        if self.ideal:
            return
        now = self._clock()
        if self._fast:
            for side, fl in enumerate(self._flight):
                if fl and fl[0][0] <= now:
                    k = 0
                    while k < len(fl) and fl[k][0] <= now:
                        k += 1
                    self._ends()[1 - side].inbox += b"".join(d for _, d in fl[:k])
                    del fl[:k]
            return
        for side, wire in enumerate(self.wires):
            nxt = wire.next_due_s()
            if nxt is not None and nxt <= now:
                self._ends()[1 - side].inbox += wire.due(now)

    def pending(self, end: int) -> bool:
        """Whether reading end ``end`` (0 ground, 1 air) now would return bytes (inbox or due in flight)."""
        if self._ends()[end].inbox:
            return True
        if self.ideal:
            return False
        side = 1 - end  # the direction written by the other end
        if self._fast:
            fl = self._flight[side]
            return bool(fl) and fl[0][0] <= self._clock()
        nxt = self.wires[side].next_due_s()
        return nxt is not None and nxt <= self._clock()

    def next_due_s(self) -> float | None:
        """Earliest delivery time of a byte in flight (None when the wires are empty)."""
        if self._fast:
            ts = [fl[0][0] for fl in self._flight if fl]
        else:
            ts = [t for t in (w.next_due_s() for w in self.wires) if t is not None]
        return min(ts) if ts else None

    def counters(self) -> dict[str, dict[str, float]]:
        """Byte counters of both directions."""
        return {"ground_to_air": self.wires[0].counters.as_dict(), "air_to_ground": self.wires[1].counters.as_dict()}

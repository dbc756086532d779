"""``link [UAV]``: each ground link's gauges (bytes/s by class against 11,520 B/s, loss, CRC, signing, queue)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from groundstation.console.modules.args import arg_count
from groundstation.console.rates import LinkGauge, link_gauges
from groundstation.console.registry import Command, ConsoleModule, Reply

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["LinkModule", "gauge_line"]


def gauge_line(g: LinkGauge) -> str:
    """One link as text."""
    classes = " ".join(f"{k.lower()} {v:.0f}" for k, v in sorted(g.tx_b_s_by_class.items()) if v > 0) or "idle"
    return (f"UAV {g.uav}: up {g.tx_b_s:.0f} B/s ({classes}), down {g.rx_b_s:.0f} B/s of {g.capacity_b_s:.0f} "
            f"({100 * g.use:.1f} %), loss {100 * g.loss:.0f} %, crc {g.bad_crc}/{g.uav_bad_crc}, "
            f"signing {g.security_rejects}/{g.uav_bad_signature}, queue {g.queue}")


class LinkModule(ConsoleModule):
    """Keeps the last two snapshots' gauges (:attr:`gauges`) for the TUI and the ``link`` command."""

    name = "link"

    def __init__(self) -> None:
        self._prev: dict[str, Any] | None = None
        self.gauges: dict[int, LinkGauge] = {}

    def init(self, console: Console) -> None:
        console.registry.add(Command("link", "link [UAV]", "link gauges: bytes/s by class, loss, CRC and signing rejects, queue",
                                     self._link, completer=lambda c, done, cur: [str(u) for u in c.uav_ids] if not done else []))

    def on_snapshot(self, console: Console, snapshot: dict[str, Any]) -> None:
        # rates over at least 0.5 s of ground time (a command's ack polling refreshes faster)
        if self._prev is None or float(snapshot.get("t_s", 0)) - float(self._prev.get("t_s", 0)) >= 0.5:
            self.gauges = link_gauges(self._prev, snapshot)
            self._prev = snapshot

    def _link(self, console: Console, words: list[str]) -> Reply:
        arg_count(words, 0, 1)
        uav = console.check_uav(words[0]) if words else None
        if not console.refresh():
            return Reply.refused(f"disconnected: {console.last_error}")
        if not any(g.tx_b_s or g.rx_b_s for g in self.gauges.values()):  # first look: rates need a second snapshot
            console.sleep(1.0)
            console.refresh()
        gauges = [g for sid, g in sorted(self.gauges.items()) if uav is None or sid == uav]
        return Reply.fine(*(gauge_line(g) for g in gauges)) if gauges else Reply.fine("no link data yet")

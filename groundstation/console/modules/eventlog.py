"""The event log: ``log [N]``, and the events the console derives from snapshots.

The ground's own events (UAV lost/back, commands refused or unacknowledged, restarts, the UAVs'
STATUSTEXT: map applied/rejected, flight modes, watchdog trips) come with every refresh; this module
adds what changes between snapshots: a UAV's mode, map versions sent and acknowledged, pop-up
obstacles, a UAV's link silent (heartbeat older than :data:`OUTAGE_S`) and back.  Every event also
goes to the console's event file (:class:`~groundstation.console.console.Console`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from groundstation.console.modules.args import arg_count, number
from groundstation.console.registry import Command, ConsoleModule, Reply

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["EventLogModule", "OUTAGE_S", "event_line"]

#: A UAV whose last heartbeat is older than this has a link outage, s (the UAVs send 1 Hz).
OUTAGE_S = 2.5


def event_line(ev: dict[str, Any], mission_time_s: float | None = None) -> str:
    """``t   +12.3 kind  text`` (mission time; ``t - `` before the start)."""
    when = f"t{mission_time_s:+8.1f} " if mission_time_s is not None else "t       - "
    return f"{when}{ev.get('kind', '?'):<14} {ev.get('text', '')}"


class EventLogModule(ConsoleModule):
    name = "log"

    def __init__(self) -> None:
        self._modes: dict[int, str] = {}
        self._acked: dict[int, int | None] = {}
        self._outage: dict[int, bool] = {}
        self._map_version: int | None = None
        self._popups = 0

    def init(self, console: Console) -> None:
        console.registry.add(Command("log", "log [N]", "the last N events (default 20); all of them are in the event file",
                                     _log))

    def on_snapshot(self, console: Console, snapshot: dict[str, Any]) -> None:
        v = snapshot.get("map_version")
        if self._map_version is not None and v != self._map_version:
            console.emit("map_sent", f"map v{v} sent to every UAV")
        self._map_version = v
        pops = snapshot.get("popups", [])
        for p in pops[self._popups:]:
            console.emit("popup", f"pop-up obstacle reported by UAV {p['uav']}: map v{p['map_version']}", uav=p["uav"])
        self._popups = len(pops)
        for u in snapshot.get("uavs", []):
            sid = int(u["id"])
            mode = "lost" if u.get("lost") else str(u.get("mode"))
            if sid in self._modes and mode != self._modes[sid] and self._modes[sid] != "-":  # not the first report
                console.emit("mode", f"UAV {sid}: {self._modes[sid]} -> {mode}", uav=sid)
            self._modes[sid] = mode
            acked = u.get("map_acked")
            if self._acked.get(sid) is not None and acked != self._acked[sid] and acked:  # not the first report
                console.emit("map_acked", f"UAV {sid} applied map v{acked}", uav=sid)
            self._acked[sid] = acked
            age = u.get("heartbeat_age_s")
            out = age is not None and age > OUTAGE_S
            if out != self._outage.get(sid, False):
                console.emit("link_outage" if out else "link_back",
                             f"UAV {sid}: no heartbeat for {age:.1f} s" if out else f"UAV {sid}: heartbeats again", uav=sid)
            self._outage[sid] = out


def _log(console: Console, words: list[str]) -> Reply:
    arg_count(words, 0, 1)
    n = int(number("N", words[0], 1.0)) if words else 20
    console.refresh()
    evs = list(console.events)[-n:]
    return Reply.fine(*(event_line(e, console.mission_time(e.get("t_s"))) for e in evs)) if evs else Reply.fine("no events yet")

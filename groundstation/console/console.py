"""The console's core: execute command lines, keep the fleet's picture, the event log and the connection state.

:class:`Console` does no terminal I/O: a line goes in (:meth:`Console.execute`), a :class:`Reply`
comes out; a confirmation is asked through the ``confirm`` callable the caller passes (the TUI's
dialog, ``--yes`` in scripts).  It talks to the ground station only through a
:class:`~groundstation.console.client.GroundClient`; when that does not answer the console is
*disconnected* (an event, :attr:`Console.connected` False) and every later request tries again, so it
reattaches by itself when the ground station is back.  Time comes from the ``clock`` given (monotonic s),
waits go through ``sleep``: a test passes a manual clock and a sleep that moves its rig on.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from groundstation.console.client import GroundClient, GroundUnreachable
from groundstation.console.registry import ConsoleModule, Registry, Reply, UsageError

__all__ = ["Console", "Confirm", "EVENT_LOG_LEN"]

_log = logging.getLogger(__name__)

#: ``(question) -> yes``; None: nothing can be confirmed (a fleet-wide command is not sent).
Confirm = Callable[[str], bool] | None
#: Events kept in memory (all of them go to the event file).
EVENT_LOG_LEN = 2000


class Console:
    """Commands, modules and the fleet picture around one ground-station client.

    Parameters
    ----------
    client:
        The ground station.
    modules:
        Console features (default: :func:`groundstation.console.modules.default_modules`).
    clock, sleep:
        Monotonic time, s, and a wait (tests: a manual clock and a sleep that steps the rig).
    event_file:
        Every event is also written here, one JSON object per line (None: memory only).
    ack_timeout_s:
        How long a command waits for every UAV's acknowledgement before it reports who did not answer, s.
    poll_s:
        Period of the snapshot requests while waiting, s.
    """

    def __init__(self, client: GroundClient, modules: Sequence[ConsoleModule] | None = None, *,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 event_file: TextIO | None = None, ack_timeout_s: float = 3.0, poll_s: float = 0.1) -> None:
        from groundstation.console.modules import default_modules

        self.client = client
        self.clock = clock
        self.sleep = sleep
        self.event_file = event_file
        self.ack_timeout_s = ack_timeout_s
        self.poll_s = poll_s
        self.registry = Registry()
        self.modules: list[ConsoleModule] = list(default_modules() if modules is None else modules)
        #: the last fleet snapshot (:func:`groundstation.operator.snapshot`), None before the first
        self.snapshot: dict[str, Any] | None = None
        #: the last map listing (:func:`groundstation.operator.map_listing`)
        self.map: dict[str, Any] | None = None
        self.connected = False
        #: why the ground station is unreachable (None while connected or before the first request)
        self.last_error: str | None = None
        self.events: deque[dict[str, Any]] = deque(maxlen=EVENT_LOG_LEN)
        self.history: list[str] = []
        #: events recorded since the start (:attr:`events` keeps the last EVENT_LOG_LEN)
        self.events_recorded = 0
        self._events_next = 0
        self._ever_connected = False
        self._confirm: Confirm = None
        self._fleet_question: str | None = None
        for m in self.modules:
            m.init(self)

    # ------------------------------------------------------------ the ground station
    def request(self, line: str) -> dict[str, Any]:
        """One request; marks the console disconnected / reattached (events) and re-raises GroundUnreachable."""
        try:
            answer = self.client.request(line)
        except GroundUnreachable as exc:
            if self.connected or self.last_error is None:
                self.emit("disconnected", f"ground station {self.client.description} unreachable: {exc}")
            self.connected, self.last_error = False, str(exc)
            raise
        if not self.connected:
            self.connected, self.last_error = True, None
            self.emit("connected", f"{'reattached to' if self._ever_connected else 'attached to'} the ground station "
                                   f"{self.client.description}")
            self._ever_connected = True
        return answer

    def refresh(self) -> bool:
        """Fetch the snapshot, new events and (when its version changed) the map; run the hooks. False if disconnected."""
        try:
            answer = self.request("snapshot")
            snap = answer.get("snapshot")
            if not isinstance(snap, dict):  # e.g. unauthenticated: a wrong or missing token
                self.last_error = str(answer.get("error", "no snapshot in the answer"))
                return False
            evs = self.request(f"events {self._events_next}")
            if self.map is None or self.map.get("version") != snap.get("map_version"):
                m = self.request("map").get("map")
                self.map = m if isinstance(m, dict) else self.map
        except GroundUnreachable:
            return False
        if int(evs.get("next", 0)) < self._events_next:  # a restarted ground station numbers from 0 again
            self._events_next = 0
        for ev in evs.get("events", []):
            self._record(dict(ev, source="gcs"))
        self._events_next = max(self._events_next, int(evs.get("next", self._events_next)))
        prev, self.snapshot = self.snapshot, snap
        for mod in self.modules:
            mod.on_snapshot(self, snap)
        del prev
        return True

    def tick(self) -> None:
        """One display period: refresh, then every module's tick hook."""
        self.refresh()
        now = self.clock()
        for mod in self.modules:
            mod.on_tick(self, now)

    def mission_time(self, t_s: float | None) -> float | None:
        """The mission time of ground time ``t_s`` (None before the start or without a time)."""
        snap = self.snapshot or {}
        mt, now = snap.get("mission_time_s"), snap.get("t_s")
        if t_s is None or mt is None or now is None:
            return None
        return float(t_s) - (float(now) - float(mt))

    @property
    def uav_ids(self) -> list[int]:
        """The UAVs of the last snapshot."""
        return [int(u["id"]) for u in (self.snapshot or {}).get("uavs", [])]

    # ------------------------------------------------------------ events
    def emit(self, kind: str, text: str, uav: int | None = None) -> None:
        """A console event (mode change, outage, ...): kept, written to the event file, given to the modules."""
        t = None if self.snapshot is None else self.snapshot.get("t_s")
        self._record({"t_s": t, "uav": uav, "kind": kind, "text": text, "source": "console"})

    def _record(self, ev: dict[str, Any]) -> None:
        ev.setdefault("wall_time", time.strftime("%Y-%m-%dT%H:%M:%S"))
        self.events.append(ev)
        self.events_recorded += 1
        if self.event_file is not None:
            try:
                self.event_file.write(json.dumps(ev) + "\n")
                self.event_file.flush()
            except OSError as exc:  # a full disk must not stop the console
                _log.error("event log: %s", exc)
        for mod in self.modules:
            mod.on_event(self, ev)

    # ------------------------------------------------------------ commands
    def execute(self, line: str, confirm: Confirm = None) -> Reply:
        """Run one command line; bad input is one line plus the usage, and nothing is sent."""
        words = line.split()
        if not words:
            return Reply.fine()
        self.history.append(line)
        cmd = self.registry.get(words[0].lower())
        if cmd is None:
            return Reply(False, [f"unknown command {words[0]!r}; 'help' lists the commands"], 2)
        try:
            # asked in send(), once the arguments are checked: bad input is reported, not confirmed
            self._fleet_question = (f"'{line.strip()}' changes the flight of all {len(self.uav_ids) or 'the'} UAVs. Send it?"
                                    if cmd.needs_confirmation(words[1:]) else None)
            self._confirm = confirm
            return cmd.handler(self, words[1:])
        except UsageError as exc:
            return Reply(False, [f"{cmd.name}: {exc}", f"usage: {cmd.usage}"], 2)
        except GroundUnreachable as exc:
            return Reply.refused(f"{cmd.name}: not sent: {exc}")
        finally:
            self._confirm, self._fleet_question = None, None

    def confirm(self, question: str) -> bool:
        """Ask the operator (during a command; False when nothing can confirm)."""
        return self._confirm is not None and bool(self._confirm(question))

    def send(self, line: str, usage: str, what: str) -> Reply:
        """Send an operator command to the ground and wait for the UAVs' acknowledgements.

        ``what`` says in words what was sent (``formation wedge, spacing 30 m``).  A refusal by the
        ground station is bad input (status 2: nothing was sent, the usage follows).
        """
        if self._fleet_question is not None and not self.confirm(self._fleet_question):
            return Reply.refused(f"{line.split()[0]}: not sent (not confirmed; --yes confirms in scripts)")
        answer = self.request(line)
        if not answer.get("ok"):
            return Reply(False, [f"refused: {answer.get('error', 'no reason given')}", f"usage: {usage}"], 2)
        sent = answer.get("sent")
        if isinstance(sent, dict) and not sent.get("uavs"):
            return Reply.fine(f"{what}: nothing sent ({answer.get('note', 'no UAV to send it to')})")
        if isinstance(sent, dict) and sent.get("kind") == "gains":
            return self.wait_gains(sent, what)
        if isinstance(sent, dict):
            return self.wait_acks(sent, what)
        if "map_version" in answer:
            return self.wait_map(int(answer["map_version"]), what)
        return Reply.fine(f"sent: {what}" + (f" ({answer['note']})" if "note" in answer else ""))

    def _wait(self, done: Callable[[dict[str, Any]], bool]) -> dict[str, Any] | None:
        """Poll snapshots until ``done(snapshot)`` or the ack timeout; the last snapshot (None if unreachable)."""
        deadline = self.clock() + self.ack_timeout_s
        snap: dict[str, Any] | None = None
        while True:
            try:
                s = self.request("snapshot").get("snapshot")
            except GroundUnreachable:
                return snap
            if isinstance(s, dict):
                snap = self.snapshot = s
                if done(s):
                    return snap
            if self.clock() >= deadline:
                return snap
            self.sleep(self.poll_s)

    def wait_acks(self, sent: dict[str, Any], what: str) -> Reply:
        """Wait for the COMMAND_ACK of every UAV the command ``sent`` went to; say who acknowledged it."""
        command, uavs, seq = str(sent["command"]), [int(u) for u in sent["uavs"]], sent.get("seq", {})

        def states(s: dict[str, Any]) -> dict[int, tuple[str, str]]:
            out = {}
            for row in s.get("uavs", []):
                if int(row["id"]) in uavs:
                    c = row.get("commands", {}).get(command)
                    if c is None or int(c.get("seq", -1)) != int(seq.get(str(row["id"]), -2)):
                        out[int(row["id"])] = ("superseded", "-")
                    else:
                        out[int(row["id"])] = (str(c["state"]), str(c.get("result", "-")))
            return out

        snap = self._wait(lambda s: all(st != "pending" for st, _ in states(s).values()))
        got = states(snap) if snap else {}
        head = f"sent {sent.get('name', command)} ({what}) to UAV{'s' if len(uavs) > 1 else ''} {_ids(uavs)}"
        acked = [u for u in uavs if got.get(u, ("",))[0] == "acked"]
        lines = [head]
        if acked:
            lines.append(f"  acknowledged by {_ids(acked)}")
        for u in uavs:
            st, res = got.get(u, ("no answer", "-"))
            if st in ("rejected", "failed") or (st == "rejected" and res):
                lines.append(f"  UAV {u}: refused ({res})" if st == "rejected" else f"  UAV {u}: not acknowledged (gave up)")
            elif st == "pending" or st == "no answer":
                lines.append(f"  UAV {u}: no acknowledgement within {self.ack_timeout_s:g} s")
            elif st == "superseded":
                lines.append(f"  UAV {u}: superseded by a newer command of the same kind")
        ok = len(acked) == len(uavs)
        return Reply(ok, lines, 0 if ok else 1)

    def wait_gains(self, sent: dict[str, Any], what: str) -> Reply:
        """Wait until every UAV reports the gains version ``sent`` carries (its UAVF_LINK_STATUS)."""
        version, uavs = int(sent["version"]), [int(u) for u in sent["uavs"]]

        def applied(s: dict[str, Any]) -> list[int]:
            return [int(r["id"]) for r in s.get("uavs", []) if int(r["id"]) in uavs and (r.get("gains_acked") or 0) >= version]

        snap = self._wait(lambda s: len(applied(s)) == len(uavs))
        have = applied(snap) if snap else []
        lines = [f"sent safe-mode gains v{version} ({what}) to UAV{'s' if len(uavs) > 1 else ''} {_ids(uavs)}"]
        if have:
            lines.append(f"  applied by {_ids(have)}")
        missing = [u for u in uavs if u not in have]
        if missing:
            lines.append(f"  not yet applied by {_ids(missing)} after {self.ack_timeout_s:g} s (the ground keeps sending them)")
        return Reply(not missing, lines, 0 if not missing else 1)

    def wait_map(self, version: int, what: str) -> Reply:
        """Wait until every UAV reports map ``version`` (or a newer one); say who applied it."""
        def applied(s: dict[str, Any]) -> list[int]:
            return [int(r["id"]) for r in s.get("uavs", []) if (r.get("map_acked") or 0) >= version]

        snap = self._wait(lambda s: len(applied(s)) == len(s.get("uavs", [])))
        ids = [int(r["id"]) for r in (snap or {}).get("uavs", [])]
        have = applied(snap) if snap else []
        lines = [f"sent: {what} -> map v{version} to UAV{'s' if len(ids) > 1 else ''} {_ids(ids)}"]
        if have:
            lines.append(f"  applied by {_ids(have)}")
        missing = [u for u in ids if u not in have]
        if missing:
            lines.append(f"  not yet applied by {_ids(missing)} after {self.ack_timeout_s:g} s (the ground keeps sending it)")
        return Reply(not missing, lines, 0 if not missing else 1)

    def check_uav(self, word: str) -> int:
        """A UAV id the fleet has (UsageError otherwise; needs a snapshot, fetched if there is none)."""
        if self.snapshot is None:
            self.refresh()
        try:
            uav = int(word)
        except ValueError:
            raise UsageError(f"UAV must be a system id, got {word!r}") from None
        ids = self.uav_ids
        if ids and uav not in ids:
            raise UsageError(f"no UAV {uav} (the UAVs are {_ids(ids)})")
        return uav


def _ids(ids: Sequence[int]) -> str:
    return ", ".join(str(i) for i in ids)

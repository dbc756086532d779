"""``help``, ``quit``, ``status``, ``start``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from groundstation.console.modules.args import arg_count
from groundstation.console.registry import Command, ConsoleModule, Reply, UsageError

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["BasicsModule", "status_lines"]


def _fmt(v: Any, spec: str, none: str = "-") -> str:
    return none if v is None else format(v, spec)


def status_lines(snap: dict[str, Any]) -> list[str]:
    """The fleet snapshot as text: one mission line, then one line per UAV."""
    t = snap.get("mission_time_s")
    head = (f"{snap.get('mission', '?')}: " + ("not started" if t is None else f"t = {t:.1f} / {snap.get('duration_s', 0):.0f} s")
            + f", map v{snap.get('map_version')}" + (", finished" if snap.get("finished") else ""))
    lines = [head, f"{'UAV':>3} {'mode':<11} {'autopilot':<9} {'armed':<5} "
                   f"{'east_m':>8} {'north_m':>8} {'speed_m_s':>9} {'course_deg':>10} "
                   f"{'form_err_m':>10} {'map':>4} {'hb_age_s':>8}"]
    for u in snap.get("uavs", []):
        p = u.get("position_m") or [None, None]
        mode = "LOST" if u.get("lost") else str(u.get("mode"))
        armed = "-" if u.get("armed") is None else ("yes" if u.get("armed") else "no")
        ap = (u.get("autopilot_mode") or "-")[:9]
        lines.append(f"{u['id']:>3} {mode:<11} {ap:<9} {armed:<5} {_fmt(p[0], '8.1f'):>8} {_fmt(p[1], '8.1f'):>8} "
                     f"{_fmt(u.get('speed_m_s'), '9.1f'):>9} {_fmt(u.get('course_deg'), '10.0f'):>10} "
                     f"{_fmt(u.get('formation_error_m'), '10.2f'):>10} {_fmt(u.get('map_acked'), '4d'):>4} "
                     f"{_fmt(u.get('heartbeat_age_s'), '8.1f'):>8}")
    return lines


class BasicsModule(ConsoleModule):
    name = "basics"

    def init(self, console: Console) -> None:
        r = console.registry
        r.add(Command("help", "help [COMMAND]", "list the commands, or one command's usage", _help,
                      completer=lambda c, done, cur: c.registry.names() if not done else []))
        r.add(Command("quit", "quit", "leave the console (the ground station and the UAVs carry on)", _quit))
        r.add(Command("status", "status", "the mission and every UAV: mode, position, speed, course, formation error", _status))
        r.add(Command("start", "start", "start the mission now (MAV_CMD_MISSION_START to every UAV)", _start, fleet_wide=True))


def _help(console: Console, words: list[str]) -> Reply:
    arg_count(words, 0, 1)
    if words:
        cmd = console.registry.get(words[0])
        if cmd is None:
            raise UsageError(f"no command {words[0]!r}")
        return Reply.fine(f"usage: {cmd.usage}", f"  {cmd.help}" + ("  (asks for confirmation)" if cmd.fleet_wide else ""))
    lines = ["commands (help COMMAND for its usage):"]
    for n in console.registry.names():
        c = console.registry.get(n)
        assert c is not None
        lines.append(f"  {c.usage:<44} {c.help}")
    return Reply.fine(*lines)


def _quit(console: Console, words: list[str]) -> Reply:
    arg_count(words, 0)
    return Reply(True, ["bye"], 0, quit=True)


def _status(console: Console, words: list[str]) -> Reply:
    arg_count(words, 0)
    if not console.refresh() or console.snapshot is None:
        return Reply.refused(f"disconnected: {console.last_error}")
    return Reply.fine(*status_lines(console.snapshot))


def _start(console: Console, words: list[str]) -> Reply:
    arg_count(words, 0)
    return console.send("start", "start", "mission start")

"""Flight commands: ``hold``/``resume``/``rtl``/``land`` [UAV], ``formation``, ``speed``, ``course``, ``goal``.

Each goes to the ground core's operator interface (:mod:`groundstation.operator`), which sends one
acknowledged COMMAND_LONG per UAV; the reply names the command and who acknowledged it.  Without a UAV
argument a command changes the flight of every UAV and asks for confirmation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from groundstation.console.modules.args import arg_count, number
from groundstation.console.registry import Command, ConsoleModule, Handler, Reply, UsageError
from groundstation.operator import COMMANDABLE_SHAPES

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["FlightModule"]


def _one_uav(words: Sequence[str]) -> bool:
    return len(words) == 1


def _uav_completer(console: Console, done: list[str], current: str) -> list[str]:
    return [str(u) for u in console.uav_ids] if not done else []


class FlightModule(ConsoleModule):
    name = "flight"

    def init(self, console: Console) -> None:
        r = console.registry
        for word, ground, what, help_text in (
            ("hold", "hold", "hold (loiter)", "loiter where they are (UAVF flight mode HOLD)"),
            ("resume", "auto", "resume (auto)", "back to the formation's own decisions (UAVF flight mode AUTO)"),
            ("rtl", "rtl", "return to launch", "return to launch (MAV_CMD_NAV_RETURN_TO_LAUNCH)"),
            ("land", "land", "land", "land (MAV_CMD_NAV_LAND)"),
        ):
            r.add(Command(word, f"{word} [UAV]", f"{help_text}; every UAV, or only UAV", _mode(word, ground, what),
                          completer=_uav_completer, fleet_wide=True, targets_one=_one_uav))
        r.add(Command("formation", f"formation <{'|'.join(COMMANDABLE_SHAPES)}> [spacing_m]",
                      "change the formation's shape and spacing (spacing > 0 m)", _formation, fleet_wide=True,
                      completer=lambda c, done, cur: list(COMMANDABLE_SHAPES) if not done else []))
        r.add(Command("speed", "speed <m/s>", "the formation's speed, within the mission's speed band", _speed, fleet_wide=True))
        r.add(Command("course", "course <deg>", "the formation's compass course, 0 <= deg < 360", _course, fleet_wide=True))
        r.add(Command("goal", "goal <x_m> <y_m>", "the formation's goal point (ENU: x east, y north, m)", _goal, fleet_wide=True))


def _mode(word: str, ground: str, what: str) -> Handler:
    def run(console: Console, words: list[str]) -> Reply:
        arg_count(words, 0, 1)
        if words:
            uav = console.check_uav(words[0])
            return console.send(f"{ground} {uav}", f"{word} [UAV]", f"{what}, UAV {uav}")
        return console.send(ground, f"{word} [UAV]", what)
    return run


def _formation(console: Console, words: list[str]) -> Reply:
    arg_count(words, 1, 2)
    shape = words[0].lower()
    if shape not in COMMANDABLE_SHAPES:
        raise UsageError(f"unknown shape {words[0]!r} ({', '.join(COMMANDABLE_SHAPES)})")
    line, what = f"formation {shape}", f"shape {shape}"
    if len(words) == 2:
        spacing = number("spacing_m", words[1], 0.0, open_lo=True)
        line, what = f"{line} {spacing!r}", f"{what}, spacing {spacing:g} m"
    return console.send(line, "formation <shape> [spacing_m]", what)


def _speed(console: Console, words: list[str]) -> Reply:
    arg_count(words, 1)
    if console.snapshot is None:
        console.refresh()  # the mission's speed band
    lim = (console.snapshot or {}).get("limits") or {}
    v = number("speed (m/s)", words[0], lim.get("speed_min_m_s", 0.0), lim.get("speed_max_m_s"), open_lo=not lim)
    if not lim:  # never sent unchecked: the band comes from the ground station's mission
        why = console.last_error or "no mission limits in its snapshot"
        return Reply.refused(f"speed: not sent: the mission's speed band is unknown ({why})")
    return console.send(f"speed {v!r}", "speed <m/s>", f"speed {v:g} m/s")


def _course(console: Console, words: list[str]) -> Reply:
    arg_count(words, 1)
    deg = number("course (deg)", words[0], 0.0)
    if deg >= 360.0:
        raise UsageError(f"course (deg) must be < 360, got {deg:g}")
    return console.send(f"course {deg!r}", "course <deg>", f"course {deg:g} deg")


def _goal(console: Console, words: list[str]) -> Reply:
    arg_count(words, 2)
    x, y = number("x_m", words[0]), number("y_m", words[1])
    return console.send(f"goal {x!r} {y!r}", "goal <x_m> <y_m>", f"goal ({x:g}, {y:g}) m")

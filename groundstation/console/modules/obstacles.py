"""``obstacle add rect X0 Y0 X1 Y1`` / ``obstacle add poly X,Y X,Y X,Y ...`` / ``obstacle remove ID`` / ``obstacle list``.

An obstacle goes to the ground's map authority, which makes a new map version and sends it to every
UAV; the reply says which UAVs applied it.  The ground refuses an obstacle whose buffer covers a UAV
(its last known position) or the operator's goal: the console then asks for confirmation and sends it
again with ``confirm`` (in scripts: ``--yes``, or ``confirm`` as the last word).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from groundstation.console.modules.args import number
from groundstation.console.registry import Command, ConsoleModule, Reply, UsageError

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["ObstacleModule", "parse_obstacle"]

USAGE = "obstacle add rect X0 Y0 X1 Y1 | obstacle add poly X,Y X,Y X,Y ... | obstacle remove ID | obstacle list"


def parse_obstacle(words: list[str]) -> tuple[list[tuple[float, float]], bool]:
    """``rect X0 Y0 X1 Y1`` or ``poly X,Y ...`` (+ optional ``confirm``) -> (corners ENU m, confirmed)."""
    confirm = bool(words) and words[-1].lower() in ("confirm", "force")
    if confirm:
        words = words[:-1]
    if not words:
        raise UsageError("obstacle add needs 'rect' or 'poly'")
    kind, rest = words[0].lower(), words[1:]
    if kind == "rect":
        if len(rest) != 4:
            raise UsageError(f"a rectangle is X0 Y0 X1 Y1 (4 numbers), {len(rest)} given")
        x0, y0, x1, y1 = (number(n, w) for n, w in zip(("X0", "Y0", "X1", "Y1"), rest, strict=True))
        if x0 == x1 or y0 == y1:
            raise UsageError("a rectangle needs X0 != X1 and Y0 != Y1")
        xa, xb, ya, yb = min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1)
        return [(xa, ya), (xb, ya), (xb, yb), (xa, yb)], confirm
    if kind == "poly":
        if len(rest) < 3:
            raise UsageError(f"a polygon needs at least 3 corners X,Y, {len(rest)} given")
        corners = []
        for w in rest:
            x_s, sep, y_s = w.partition(",")
            if not sep:
                raise UsageError(f"a polygon corner is X,Y (no space), got {w!r}")
            corners.append((number("X", x_s), number("Y", y_s)))
        return corners, confirm
    raise UsageError(f"unknown obstacle kind {words[0]!r} (rect or poly)")


class ObstacleModule(ConsoleModule):
    name = "obstacles"

    def init(self, console: Console) -> None:
        console.registry.add(Command("obstacle", USAGE, "add an obstacle to the map, remove one, or list them", _obstacle,
                                     completer=_complete))


def _complete(console: Console, done: list[str], current: str) -> list[str]:
    if not done:
        return ["add", "remove", "list"]
    if done == ["add"]:
        return ["rect", "poly"]
    if done == ["remove"]:
        return [str(o["id"]) for o in (console.map or {}).get("obstacles", [])]
    return []


def _obstacle(console: Console, words: list[str]) -> Reply:
    if not words:
        raise UsageError("obstacle needs add, remove or list")
    sub = words[0].lower()
    if sub == "list":
        if len(words) != 1:
            raise UsageError("obstacle list takes no arguments")
        console.refresh()
        m = console.map or {}
        lines = [f"map v{m.get('version')}: {len(m.get('obstacles', []))} obstacles, buffer {m.get('buffer_m')} m"]
        for o in m.get("obstacles", []):
            lines.append(f"  {o['id']}: " + " ".join(f"{x:.1f},{y:.1f}" for x, y in o["corners_m"]))
        return Reply.fine(*lines)
    if sub == "remove":
        if len(words) != 2:
            raise UsageError(f"obstacle remove takes one ID, {len(words) - 1} given")
        console.refresh()
        ids = [int(o["id"]) for o in (console.map or {}).get("obstacles", [])]
        oid = int(number("ID", words[1]))
        if oid not in ids:
            raise UsageError(f"no obstacle {oid} (the map has {', '.join(map(str, ids)) or 'none'})")
        what = f"obstacle {oid} removed"
        if not console.confirm(f"Remove obstacle {oid} from every UAV's map? (a UAV that senses it reports it again)"):
            return Reply.refused("obstacle remove: not sent (not confirmed; --yes confirms in scripts)")
        answer = console.request(f"obstacle remove {oid}")
        if not answer.get("ok"):
            return Reply(False, [f"refused: {answer.get('error', 'no reason given')}", f"usage: {USAGE}"], 2)
        return console.wait_map(int(answer["map_version"]), what)
    if sub != "add":
        raise UsageError(f"unknown obstacle subcommand {words[0]!r} (add, remove, list)")
    corners, confirmed = parse_obstacle(words[1:])
    flat = " ".join(f"{x!r} {y!r}" for x, y in corners)
    what = f"obstacle {' '.join(f'({x:g}, {y:g})' for x, y in corners)}"
    answer = console.request(f"obstacle {flat}" + (" confirm" if confirmed else ""))
    if not answer.get("ok") and "confirm" in str(answer.get("error", "")) and not confirmed:
        err = str(answer.get("error")).split(";")[0]
        if not console.confirm(f"{err}. Add it anyway?"):
            return Reply.refused(f"obstacle: not sent: {err} (not confirmed)")
        answer = console.request(f"obstacle {flat} confirm")
    if not answer.get("ok"):
        return Reply(False, [f"refused: {answer.get('error', 'no reason given')}", f"usage: {USAGE}"], 2)
    if "map_version" not in answer:
        return Reply.fine(f"{what}: nothing sent ({answer.get('note', 'already in the map')})")
    return console.wait_map(int(answer["map_version"]), what)

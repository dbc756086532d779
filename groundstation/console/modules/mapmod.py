"""The map: trails kept from every snapshot (:attr:`MapModule.trails`) and ``map save FILE.png``."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

from groundstation.console.mapview import TRAIL_LEN, MapScene, save_png, scene_from
from groundstation.console.registry import Command, ConsoleModule, Reply, UsageError

if TYPE_CHECKING:
    from groundstation.console.console import Console

__all__ = ["MapModule"]


class MapModule(ConsoleModule):
    name = "map"

    def __init__(self) -> None:
        self.trails: dict[int, deque[tuple[float, float]]] = {}

    def init(self, console: Console) -> None:
        console.registry.add(Command("map", "map save FILE.png", "save the live map (UAVs, trails, obstacles, buffers, goal) "
                                     "as a PNG", self._map, completer=lambda c, done, cur: ["save"] if not done else []))

    def on_snapshot(self, console: Console, snapshot: dict[str, Any]) -> None:
        for u in snapshot.get("uavs", []):
            p = u.get("position_m")
            if p is None:
                continue
            t = self.trails.setdefault(int(u["id"]), deque(maxlen=TRAIL_LEN))
            xy = (float(p[0]), float(p[1]))
            if not t or (t[-1][0] - xy[0]) ** 2 + (t[-1][1] - xy[1]) ** 2 > 1.0:  # a sample per metre at most
                t.append(xy)

    def scene(self, console: Console) -> MapScene:
        return scene_from(console.snapshot, console.map, self.trails)

    def _map(self, console: Console, words: list[str]) -> Reply:
        if len(words) != 2 or words[0].lower() != "save":
            raise UsageError("map takes 'save FILE.png'")
        if not words[1].lower().endswith(".png"):
            raise UsageError(f"the file must end in .png, got {words[1]!r}")
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            return Reply.refused("map save needs matplotlib: pip install 'uav-formation[console]'")
        console.refresh()
        snap = console.snapshot or {}
        t = snap.get("mission_time_s")
        title = f"{snap.get('mission', '')} map v{snap.get('map_version')}" + ("" if t is None else f", t = {t:.1f} s")
        try:
            out = save_png(self.scene(console), words[1], title)
        except OSError as exc:
            return Reply.refused(f"map save: cannot write {words[1]}: {exc.strerror or exc}")
        return Reply.fine(f"map saved to {out}")

"""The live map: UAVs with trails, their planned paths, obstacles with their buffers, the goal; text and PNG.

:class:`MapScene` is the data (ENU m, from the console's snapshots and map listing);
:func:`render_text` rasterises it into ``height`` lines of ``width`` characters (pure, numpy);
:func:`save_png` draws the same scene with matplotlib (``map save FILE.png``).  Terminal cells are
about twice as tall as wide, so a cell spans twice the metres vertically; north is up.

Characters: ``#`` obstacle, ``:`` its buffer, ``.`` trail, ``+`` a planned path (the danger-mode path a
UAV last reported in its UAVF_PLAN), ``1``-``9`` / letters a UAV (system id; ``!`` lost), ``G`` goal.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["MapScene", "scene_from", "render_text", "save_png", "TRAIL_LEN", "uav_char"]

#: Samples kept per UAV trail.
TRAIL_LEN = 600
_ID_CHARS = "0123456789abcdefghijklmnopqrstuvwxyz"


@dataclass
class MapScene:
    """What the map shows, ENU m."""

    obstacles: list[NDArray[np.float64]] = field(default_factory=list)
    buffers: list[NDArray[np.float64]] = field(default_factory=list)
    uavs: dict[int, tuple[float, float]] = field(default_factory=dict)
    lost: set[int] = field(default_factory=set)
    trails: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    #: per UAV, the danger-mode path it reported (horizontal waypoints, its position first)
    plans: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    goal_m: tuple[float, float] | None = None
    map_version: int | None = None
    #: show only this far around the UAVs' centre, m (None: everything)
    focus_m: float | None = None

    def bounds(self, pad: float = 0.08) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) holding everything (or the focus window), padded by ``pad`` of the span (at least 20 m)."""
        if self.focus_m is not None and self.uavs:
            c = np.mean(np.asarray(list(self.uavs.values()), dtype=float), axis=0)
            return (float(c[0] - self.focus_m), float(c[1] - self.focus_m), float(c[0] + self.focus_m),
                    float(c[1] + self.focus_m))
        pts = [p for poly in self.buffers + self.obstacles for p in poly.tolist()]
        pts += list(self.uavs.values()) + [p for t in self.trails.values() for p in t]
        pts += [p for w in self.plans.values() for p in w]
        if self.goal_m is not None:
            pts.append(self.goal_m)
        if not pts:
            return (-100.0, -100.0, 100.0, 100.0)
        a = np.asarray(pts, dtype=float)
        lo, hi = a.min(axis=0), a.max(axis=0)
        span = np.maximum(hi - lo, 20.0)
        mid = (lo + hi) / 2
        lo, hi = mid - span * (0.5 + pad), mid + span * (0.5 + pad)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def scene_from(snapshot: dict[str, Any] | None, map_listing: dict[str, Any] | None,
               trails: dict[int, deque[tuple[float, float]]] | None = None) -> MapScene:
    """The scene of the console's last snapshot and map listing."""
    s = MapScene()
    for o in (map_listing or {}).get("obstacles", []):
        s.obstacles.append(np.asarray(o["corners_m"], dtype=float))
        s.buffers.append(np.asarray(o["buffer_m"], dtype=float))
    g = (map_listing or {}).get("goal_m")
    s.goal_m = None if g is None else (float(g[0]), float(g[1]))
    s.map_version = (map_listing or {}).get("version")
    for u in (snapshot or {}).get("uavs", []):
        p = u.get("position_m")
        if p is not None:
            s.uavs[int(u["id"])] = (float(p[0]), float(p[1]))
        if u.get("lost"):
            s.lost.add(int(u["id"]))
        plan = u.get("plan_m")
        if plan:
            s.plans[int(u["id"])] = [(float(x), float(y)) for x, y in plan]
    for sid, t in (trails or {}).items():
        s.trails[sid] = list(t)
    return s


def _inside(poly: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Cells whose centre is in the convex polygon (either winding)."""
    n = len(poly)
    cross = np.empty((n,) + x.shape)
    for i in range(n):
        (ax, ay), (bx, by) = poly[i], poly[(i + 1) % n]
        cross[i] = (bx - ax) * (y - ay) - (by - ay) * (x - ax)
    return np.asarray(np.all(cross >= 0, axis=0) | np.all(cross <= 0, axis=0))


def uav_char(sid: int) -> str:
    return _ID_CHARS[sid % len(_ID_CHARS)]


def render_text(scene: MapScene, width: int, height: int) -> list[str]:
    """``height`` strings of ``width`` characters (see the module docstring); north up, equal scale."""
    width, height = max(8, width), max(4, height)
    x0, y0, x1, y1 = scene.bounds()
    # equal metres per unit of screen: a cell is 1 wide, 2 tall
    m_per_col = max((x1 - x0) / width, (y1 - y0) / (2 * height))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    cols = cx + (np.arange(width) - (width - 1) / 2) * m_per_col
    rows = cy - (np.arange(height) - (height - 1) / 2) * 2 * m_per_col
    gx, gy = np.meshgrid(cols, rows)
    grid = np.full((height, width), " ", dtype="<U1")
    for b in scene.buffers:
        grid[_inside(b, gx, gy)] = ":"
    for o in scene.obstacles:
        grid[_inside(o, gx, gy)] = "#"

    def cell(p: tuple[float, float]) -> tuple[int, int] | None:
        c = int(round((p[0] - cx) / m_per_col + (width - 1) / 2))
        r = int(round(-(p[1] - cy) / (2 * m_per_col) + (height - 1) / 2))
        return (r, c) if 0 <= r < height and 0 <= c < width else None

    pts = [p for t in scene.trails.values() for p in t]
    if pts:  # vectorised: 16 trails of 600 samples every refresh
        a = np.asarray(pts, dtype=float)
        c = np.rint((a[:, 0] - cx) / m_per_col + (width - 1) / 2).astype(int)
        r = np.rint(-(a[:, 1] - cy) / (2 * m_per_col) + (height - 1) / 2).astype(int)
        ok = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        r, c = r[ok], c[ok]
        free = grid[r, c] == " "
        grid[r[free], c[free]] = "."
    for w in scene.plans.values():  # each leg sampled at half a cell
        for (ax_, ay_), (bx_, by_) in zip(w[:-1], w[1:], strict=True):
            n = max(2, int(2 * math.hypot(bx_ - ax_, by_ - ay_) / m_per_col) + 1)
            for f in np.linspace(0.0, 1.0, n):
                rc = cell((ax_ + f * (bx_ - ax_), ay_ + f * (by_ - ay_)))
                if rc is not None and grid[rc] in (" ", "."):
                    grid[rc] = "+"
    if scene.goal_m is not None and (rc := cell(scene.goal_m)) is not None:
        grid[rc] = "G"
    for sid, p in sorted(scene.uavs.items()):
        rc = cell(p)
        if rc is not None:
            grid[rc] = "!" if sid in scene.lost else uav_char(sid)
    return ["".join(r) for r in grid]


def save_png(scene: MapScene, path: str | Path, title: str = "") -> Path:
    """Draw the scene with matplotlib (Agg) into ``path``; returns it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    x0, y0, x1, y1 = scene.bounds()
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(10, min(8.0, max(3.5, 10 * aspect + 1.2))), dpi=100)
    try:
        for b in scene.buffers:
            ax.add_patch(Polygon(b, closed=True, fill=False, ls="--", ec="tab:orange", lw=1.0))
        for o in scene.obstacles:
            ax.add_patch(Polygon(o, closed=True, fc="0.35", ec="k"))
        for sid, t in sorted(scene.trails.items()):
            if t:
                a = np.asarray(t)
                ax.plot(a[:, 0], a[:, 1], lw=1.0, label=f"UAV {sid}")
        for k, (_sid, w) in enumerate(sorted(scene.plans.items())):
            a = np.asarray(w)
            ax.plot(a[:, 0], a[:, 1], ls=":", marker=".", ms=3, lw=1.0, color="tab:blue",
                    label="planned paths" if k == 0 else None)
        for sid, p in sorted(scene.uavs.items()):
            ax.plot(p[0], p[1], "x" if sid in scene.lost else "o", color="k", ms=5)
            ax.annotate(str(sid), p, textcoords="offset points", xytext=(4, 4), fontsize=8)
        if scene.goal_m is not None:
            ax.plot(*scene.goal_m, "*", color="tab:red", ms=12, label="goal")
        # equal scale about the scene's bounds: matplotlib widens one axis to fill the figure (fixed limits with an
        # equal data aspect logged a warning on every save)
        ax.update_datalim([(x0, y0), (x1, y1)])
        ax.margins(0.0)
        ax.autoscale_view()
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_title(title or f"map v{scene.map_version}")
        if scene.trails or scene.plans or scene.goal_m is not None:
            ax.legend(loc="upper left", fontsize=7, ncol=min(8, len(scene.trails) + 1))
        fig.tight_layout()
        ax.grid(True, lw=0.3)
        out = Path(path)
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out

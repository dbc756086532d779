"""3-D plots (paper Fig. 14 vs Fig. 15): the upper layer's sharp-turned path and the MPC's smooth trajectory.

The 3-D view is drawn at equal scale on all three axes (:func:`set_equal_scale_3d`):
a metre is as long east, north and up, so a climb looks as steep as it is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult
from sitl_scenarios.plots import _pyplot, legend_columns, save_png, uav_colors

__all__ = ["write_plots3d", "trajectories3d_figure", "views3d_figure", "set_equal_scale_3d", "MIN_AXIS_FRACTION"]

#: An axis whose data range is below this fraction of the largest range is widened to it
#: (equal scale kept: the limits widen, not the scale), so a level flight is not a flat box.
MIN_AXIS_FRACTION: float = 0.05


def set_equal_scale_3d(ax: Any, points_m: NDArray[np.float64], pad_fraction: float = 0.02) -> NDArray[np.float64]:
    """Limit a 3-D axes to the points' bounding box and give it a box aspect equal to the ranges.

    Parameters
    ----------
    ax:
        A matplotlib 3-D axes.
    points_m:
        ``(m, 3)`` points to show (x east, y north, z up), metres; non-finite rows are ignored.
    pad_fraction:
        Margin on each side, as a fraction of the largest range.

    Returns
    -------
    numpy.ndarray
        ``(3,)`` the axis spans set (metres): the box aspect is proportional to them, so one metre
        has the same length on every axis.  A span below :data:`MIN_AXIS_FRACTION` of the largest
        (or below 1 m) is widened about its centre.
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        p = np.zeros((1, 3))
    lo, hi = p.min(axis=0), p.max(axis=0)
    big = max(float(np.max(hi - lo)), 1.0)
    span: NDArray[np.float64] = np.maximum(hi - lo, max(MIN_AXIS_FRACTION * big, 1.0)) + 2 * pad_fraction * big
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
    ax.set_zlim(mid[2] - span[2] / 2, mid[2] + span[2] / 2)
    ax.set_box_aspect(tuple(float(x) for x in span))
    return span


def _upper_layer_paths(result: SimResult, n: int) -> list[np.ndarray]:
    """Per UAV, the polyline of the waypoints the upper layer generated (one point per reached waypoint)."""
    out = []
    for i in range(n):
        pts: list[np.ndarray] = []
        last = None
        for e in result.plan_events:
            if e.uav_index != i or e.status != "ok" or len(e.waypoints_m) < 2:
                continue
            pts.append(e.waypoints_m[0])
            last = e.waypoints_m
        if last is not None:
            pts.extend(last[1:])
        out.append(np.array(pts).reshape(-1, 3))
    return out


def _box_faces(lo: np.ndarray, hi: np.ndarray) -> list[list[tuple[float, float, float]]]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    idx = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 3, 7, 4)]
    return [[v[k] for k in f] for f in idx]


def trajectories3d_figure(scenario: Scenario, result: SimResult) -> Any:
    """The 3-D view: cuboids, upper-layer paths (dashed) and MPC trajectories (solid), equal scale."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    cubs = scenario.cuboids()
    pos = result.position_m
    n = scenario.n_vehicles
    colors = uav_colors(n)
    upper = _upper_layer_paths(result, n)
    fig = plt.figure(figsize=(11, 7))
    ax = fig.add_subplot(projection="3d")
    shown = [pos.reshape(-1, 3)] + [u for u in upper if len(u)]
    for c in cubs:
        ax.add_collection3d(Poly3DCollection(_box_faces(c.lo_m, c.hi_m), facecolor="0.6", edgecolor="k", alpha=0.35, lw=0.4))
        shown.append(np.array([c.lo_m, c.hi_m], dtype=float))
    for i, v in enumerate(scenario.vehicles):
        ax.plot(pos[:, i, 0], pos[:, i, 1], pos[:, i, 2], color=colors[i], lw=1.4, label=f"UAV {v.id}")
        if len(upper[i]):
            ax.plot(upper[i][:, 0], upper[i][:, 1], upper[i][:, 2], "--", color=colors[i], lw=0.9)
    set_equal_scale_3d(ax, np.vstack(shown))
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.set_title(f"{scenario.name}: upper-layer paths (dashed, sharp turns) and MPC trajectories (solid), equal scale")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", lw=1.4, label="MPC trajectory"),
                Line2D([], [], color="k", lw=0.9, ls="--", label="upper-layer path")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", ncol=legend_columns(len(handles)))
    return fig


def views3d_figure(scenario: Scenario, result: SimResult) -> Any:
    """Top view (equal scale) and side view of the 3-D flight."""
    plt = _pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    cubs = scenario.cuboids()
    pos = result.position_m
    n = scenario.n_vehicles
    colors = uav_colors(n)
    upper = _upper_layer_paths(result, n)
    fig, (top, side) = plt.subplots(2, 1, figsize=(11, 8), sharex=True)
    for c in cubs:
        top.add_patch(Rectangle((c.lo_m[0], c.lo_m[1]), c.hi_m[0] - c.lo_m[0], c.hi_m[1] - c.lo_m[1], color="0.6"))
        side.add_patch(Rectangle((c.lo_m[0], c.lo_m[2]), c.hi_m[0] - c.lo_m[0], c.hi_m[2] - c.lo_m[2],
                                 color="0.6", alpha=0.6))
        b = scenario.danger.buffer_m
        top.add_patch(Rectangle((c.lo_m[0] - b, c.lo_m[1] - b), c.hi_m[0] - c.lo_m[0] + 2 * b, c.hi_m[1] - c.lo_m[1] + 2 * b,
                                fill=False, ls="--", lw=0.5))
    for i, v in enumerate(scenario.vehicles):
        for ax2, k in ((top, 1), (side, 2)):
            ax2.plot(pos[:, i, 0], pos[:, i, k], color=colors[i], lw=1.3, label=f"UAV {v.id}" if k == 1 else None)
            if len(upper[i]):
                ax2.plot(upper[i][:, 0], upper[i][:, k], "--", color=colors[i], lw=0.8)
    side.axhline(0.0, color="saddlebrown", lw=1.5)
    side.axhline(scenario.limits.altitude_min_m, color="r", ls=":", lw=0.8, label="altitude_min_m")
    if scenario.limits.altitude_max_m is not None:
        side.axhline(scenario.limits.altitude_max_m, color="r", ls=":", lw=0.8)
    top.set_ylabel("y north [m]")
    top.set_title("Top view (dashed rectangles: buffer zones; solid: MPC, dashed: upper layer)")
    top.set_aspect("equal", adjustable="datalim")
    side.set_ylabel("z up [m]")
    side.set_xlabel("x east [m]")
    side.set_title("Side view (ground brown)")
    handles, _ = top.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", lw=1.3, label="MPC trajectory"),
                Line2D([], [], color="k", lw=0.8, ls="--", label="upper-layer path")]
    top.legend(handles=handles, fontsize=7, ncol=max(2, legend_columns(len(handles))))
    for a in (top, side):
        a.grid(True, alpha=0.3)
    return fig


def write_plots3d(scenario: Scenario, result: SimResult, out_dir: Path) -> list[Path]:
    """Write ``trajectories3d.png`` (3-D view, equal scale) and ``views3d.png`` (top and side views)."""
    return [save_png(trajectories3d_figure(scenario, result), out_dir / "trajectories3d.png"),
            save_png(views3d_figure(scenario, result), out_dir / "views3d.png")]

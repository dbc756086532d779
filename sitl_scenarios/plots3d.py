"""3-D plots (paper Fig. 14 vs Fig. 15): the upper layer's sharp-turned path and the MPC's smooth trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult
from sitl_scenarios.plots import save_png

__all__ = ["write_plots3d"]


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


def write_plots3d(scenario: Scenario, result: SimResult, out_dir: Path) -> list[Path]:
    """Write ``trajectories3d.png`` (3-D view) and ``views3d.png`` (top and side views)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    cubs = scenario.cuboids()
    pos = result.position_m
    n = scenario.n_vehicles
    upper = _upper_layer_paths(result, n)
    paths: list[Path] = []

    fig = plt.figure(figsize=(11, 7))
    ax = fig.add_subplot(projection="3d")
    for c in cubs:
        ax.add_collection3d(Poly3DCollection(_box_faces(c.lo_m, c.hi_m), facecolor="0.6", edgecolor="k", alpha=0.35, lw=0.4))
    for i, v in enumerate(scenario.vehicles):
        ax.plot(pos[:, i, 0], pos[:, i, 1], pos[:, i, 2], color=f"C{i}", lw=1.4, label=f"UAV {v.id} (MPC)")
        if len(upper[i]):
            ax.plot(upper[i][:, 0], upper[i][:, 1], upper[i][:, 2], "--", color=f"C{i}", lw=0.9,
                    label=f"UAV {v.id} (upper layer)")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.set_title(f"{scenario.name}: upper-layer paths (dashed, sharp turns) and MPC trajectories (solid)")
    ax.legend(fontsize=7, loc="upper left")
    paths.append(save_png(fig, out_dir / "trajectories3d.png"))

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
            ax2.plot(pos[:, i, 0], pos[:, i, k], color=f"C{i}", lw=1.3, label=f"UAV {v.id} (MPC)")
            if len(upper[i]):
                ax2.plot(upper[i][:, 0], upper[i][:, k], "--", color=f"C{i}", lw=0.8, label=f"UAV {v.id} (upper layer)")
    side.axhline(0.0, color="saddlebrown", lw=1.5)
    side.axhline(scenario.limits.altitude_min_m, color="r", ls=":", lw=0.8, label="altitude_min_m")
    if scenario.limits.altitude_max_m is not None:
        side.axhline(scenario.limits.altitude_max_m, color="r", ls=":", lw=0.8)
    top.set_ylabel("y north [m]")
    top.set_title("Top view (dashed rectangles: buffer zones)")
    top.set_aspect("equal", adjustable="datalim")
    side.set_ylabel("z up [m]")
    side.set_xlabel("x east [m]")
    side.set_title("Side view (ground brown)")
    top.legend(fontsize=7, ncol=2)
    for a in (top, side):
        a.grid(True, alpha=0.3)
    paths.append(save_png(fig, out_dir / "views3d.png"))
    return paths

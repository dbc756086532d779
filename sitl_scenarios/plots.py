"""PNG plots of a flight (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any  # matplotlib's figures and axes (matplotlib ships partial stubs)

import numpy as np

from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult
from sitl_scenarios.metrics import FORMED_THRESHOLD_M

__all__ = ["write_plots", "save_png"]


def save_png(fig: Any, path: Path) -> Path:
    """Lay out, write as PNG (110 dpi) and close a matplotlib figure; return its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(scenario: Scenario, result: SimResult, out_dir: Path) -> list[Path]:
    """Write ``trajectories.png``, ``formation_error.png`` and ``speed_accel.png``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    pos, t = result.position_m, result.t_s
    ids = [v.id for v in scenario.vehicles]

    fig, ax = plt.subplots(figsize=(11, 4.5))
    _draw_trajectories(ax, scenario, result)
    paths.append(save_png(fig, out_dir / "trajectories.png"))

    if scenario.obstacles:
        box = np.array([poly.bbox_m for poly in scenario.obstacle_polygons()])
        lo, hi = box[:, :2].min(axis=0) - 250.0, box[:, 2:].max(axis=0) + 250.0
        fig, ax = plt.subplots(figsize=(11, min(9.0, 11 * (hi[1] - lo[1]) / (hi[0] - lo[0]) + 1.0)))
        _draw_trajectories(ax, scenario, result)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"{scenario.name}: obstacle field (grey = obstacles, dashed = buffer zones, dotted = planned paths)")
        paths.append(save_png(fig, out_dir / "obstacles.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    if not scenario.in_formation:
        n = len(ids)
        for i in range(n):
            for j in range(i + 1, n):
                ax.plot(t, np.linalg.norm(pos[:, i] - pos[:, j], axis=1), lw=1.2, label=f"UAV {ids[i]}-{ids[j]}")
        ax.set_ylabel("separation [m]")
        ax.set_xlabel("time [s]")
        ax.set_title("Separation between UAVs (no formation)")
        ax.legend()
        ax.grid(True, alpha=0.3)
        paths.append(save_png(fig, out_dir / "separation.png"))
    else:
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.semilogy(t, np.maximum(np.nan_to_num(result.formation_error_m, nan=1e-4), 1e-4), lw=1.2)
        ax.axhline(FORMED_THRESHOLD_M, color="r", ls="--", lw=1, label=f"{FORMED_THRESHOLD_M} m")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("formation error [m]")
        ax.set_title("Formation shape error (max distance of a UAV from its slot)")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
        paths.append(save_png(fig, out_dir / "formation_error.png"))

    lim = scenario.limits
    speed = np.linalg.norm(result.velocity_m_s, axis=2)
    accel = np.linalg.norm(result.accel_m_s2, axis=2)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, vid in enumerate(ids):
        a1.plot(t, speed[:, i], lw=1, label=f"UAV {vid}")
        a2.plot(t[:-1], accel[:-1, i], lw=1)
    for y in (lim.speed_min_m_s, lim.speed_max_m_s):
        a1.axhline(y, color="r", ls="--", lw=1)
    a2.axhline(lim.accel_max_m_s2, color="r", ls="--", lw=1)
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("|acceleration| [m/s²]")
    a2.set_xlabel("time [s]")
    a1.set_title("Speed and acceleration against their limits (red)")
    a1.legend(fontsize=8, ncol=4)
    a1.grid(True, alpha=0.3)
    a2.grid(True, alpha=0.3)
    paths.append(save_png(fig, out_dir / "speed_accel.png"))
    if scenario.dimension == 3:
        from sitl_scenarios.plots3d import write_plots3d

        paths += write_plots3d(scenario, result, out_dir)
    if result.danger is not None and result.danger.any():
        fig, ax = plt.subplots(figsize=(8, 2.5 + 0.3 * len(ids)))
        for i, _vid in enumerate(ids):
            ax.fill_between(t, i - 0.4, i - 0.4 + 0.8 * result.danger[:, i], step="post", color="tab:red", alpha=0.7)
        ax.set_yticks(range(len(ids)), [f"UAV {v}" for v in ids])
        ax.set_xlabel("time [s]")
        ax.set_title("Mode of each UAV (red = danger, blank = safe)")
        ax.grid(True, axis="x", alpha=0.3)
        paths.append(save_png(fig, out_dir / "modes.png"))
    return paths


def _draw_trajectories(ax: Any, scenario: Scenario, result: SimResult) -> None:
    pos, t = result.position_m, result.t_s
    ids = [v.id for v in scenario.vehicles]
    _draw_obstacles(ax, scenario, result)
    _draw_plans(ax, result)
    for i, vid in enumerate(ids):
        ax.plot(pos[:, i, 0], pos[:, i, 1], lw=1.2, color=f"C{i}", label=f"UAV {vid}")
        ax.plot(pos[0, i, 0], pos[0, i, 1], "o", color=f"C{i}")
    danger: np.ndarray = np.asarray(result.danger.any(axis=1)) if result.danger is not None else np.zeros(len(t), dtype=bool)
    for k in np.linspace(0, len(t) - 1, 9).astype(int)[1:]:
        if danger[k] or not scenario.in_formation:
            continue
        ring = np.vstack([pos[k], pos[k][:1]])
        ax.plot(ring[:, 0], ring[:, 1], "k-", lw=0.6, alpha=0.6)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"{scenario.name}: trajectories (o = start, black = formation snapshots, dotted = planned paths)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)


def _draw_obstacles(ax: Any, scenario: Scenario, result: SimResult) -> None:
    """Obstacles (grey; pop-ups hatched red), their buffer zones (dashed)."""
    from onboard.geometry.planar import buffer_polygon

    seen = {oid: t for oid, t, _ in result.popups_seen}
    for o, poly in zip(scenario.obstacles, scenario.obstacle_polygons(), strict=True):
        v = np.vstack([poly.vertices_m, poly.vertices_m[:1]])
        if o.popup:
            ax.fill(v[:, 0], v[:, 1], facecolor="mistyrose", edgecolor="tab:red", hatch="//", lw=0.8)
        else:
            ax.fill(v[:, 0], v[:, 1], color="0.6")
        b = buffer_polygon(poly, scenario.danger.buffer_m).vertices_m
        b = np.vstack([b, b[:1]])
        ax.plot(b[:, 0], b[:, 1], "k--", lw=0.5)
        label = o.id + (f" (pop-up, seen t={seen[o.id]:.0f} s)" if o.id in seen else " (pop-up)" if o.popup else "")
        c = poly.vertices_m.mean(axis=0)
        ax.annotate(label, c, ha="center", va="center", fontsize=7)


def _draw_plans(ax: Any, result: SimResult) -> None:
    """The planned paths (visibility-graph edges used): the first plan of each UAV per map version."""
    done: set[tuple[int, int]] = set()
    for e in result.plan_events:
        key = (e.uav_index, e.map_version)
        if e.status != "ok" or key in done:
            continue
        done.add(key)
        w = e.waypoints_m
        ax.plot(w[:, 0], w[:, 1], ":", color=f"C{e.uav_index}", lw=0.9)
        ax.plot(w[1:-1, 0], w[1:-1, 1], ".", color=f"C{e.uav_index}", ms=3)

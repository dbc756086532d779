"""PNG plots of a flight (matplotlib, Agg backend: no display needed).

Each plot has a builder returning its figure (``*_figure``, for tests and
other reports) and :func:`write_plots` writes them all.  Every UAV has one
colour in every plot, :func:`uav_colors`: matplotlib's ``tab10`` for the first
ten, then colours picked one by one as far (CIELAB distance) from all those
already chosen, so they stay distinct for any fleet size.  The separation
plot shows the minimum over all pairs and the few closest pairs, so its
legend is bounded whatever the fleet size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any  # matplotlib's figures and axes (matplotlib ships partial stubs)

import numpy as np
from numpy.typing import NDArray

from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult
from sitl_scenarios.metrics import FORMED_THRESHOLD_M

__all__ = [
    "write_plots",
    "save_png",
    "uav_colors",
    "legend_columns",
    "SEPARATION_PAIRS_SHOWN",
    "pair_separations_m",
    "separation_figure",
    "trajectories_figure",
    "obstacles_figure",
    "formation_error_figure",
    "speed_accel_figure",
    "modes_figure",
]

FloatArray = NDArray[np.float64]
RGB = tuple[float, float, float]

#: matplotlib's ``tab10`` (the default colour cycle C0..C9), sRGB in [0, 1].
_TAB10_HEX = ("1f77b4", "ff7f0e", "2ca02c", "d62728", "9467bd", "8c564b", "e377c2", "7f7f7f", "bcbd22", "17becf")
#: Pairs drawn by :func:`separation_figure` besides the minimum over all pairs.
SEPARATION_PAIRS_SHOWN: int = 6
#: Legend entries per column before another column is started.
_LEGEND_ROWS = 8


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: Path) -> Path:
    """Lay out, write as PNG (110 dpi) and close a matplotlib figure; return its path."""
    plt = _pyplot()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ colours
def _srgb_to_lab(rgb: FloatArray) -> FloatArray:
    """``(m, 3)`` sRGB in [0, 1] to CIELAB (D65 white)."""
    c = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    xyz = c @ np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]).T
    xyz = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    lab: FloatArray = np.column_stack((116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])))
    return lab


def _hsv_to_rgb(h: FloatArray, s: FloatArray, v: FloatArray) -> FloatArray:
    """Vectorised HSV (all in [0, 1]) to RGB."""
    i = np.floor(h * 6.0).astype(int) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    table = np.stack([np.stack(x, axis=-1) for x in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))])
    out: FloatArray = table[i, np.arange(len(h))]
    return out


def uav_colors(n: int) -> list[RGB]:
    """One colour per UAV, pairwise distinct for any ``n``.

    The first ten are matplotlib's ``tab10`` (so small fleets keep the default
    look); each further colour is the candidate (a hue x saturation x value
    grid with at least ``n`` hues, no greys) farthest in CIELAB from every
    colour already chosen (greedy farthest-point selection, deterministic).

    Parameters
    ----------
    n:
        Number of UAVs, >= 0.

    Returns
    -------
    list of tuple
        ``n`` sRGB triples in [0, 1].
    """
    base: list[RGB] = [(int(h[:2], 16) / 255, int(h[2:4], 16) / 255, int(h[4:], 16) / 255) for h in _TAB10_HEX]
    if n <= len(base):
        return base[:n]
    hues = np.arange(max(24, n)) / max(24, n)
    sat = np.array([0.55, 0.9])
    val = np.array([0.5, 0.72, 0.95])
    h, s, v = (g.ravel() for g in np.meshgrid(hues, sat, val, indexing="ij"))
    cand = _hsv_to_rgb(h, s, v)
    lab = _srgb_to_lab(cand)
    chosen = _srgb_to_lab(np.array(base))
    dmin = np.min(np.linalg.norm(lab[:, None, :] - chosen[None, :, :], axis=2), axis=1)
    out = list(base)
    while len(out) < n:
        k = int(np.argmax(dmin))
        out.append((float(cand[k, 0]), float(cand[k, 1]), float(cand[k, 2])))
        dmin = np.minimum(dmin, np.linalg.norm(lab - lab[k], axis=1))
        dmin[k] = -1.0  # never chosen twice
    return out


def legend_columns(entries: int) -> int:
    """Columns for a legend of ``entries`` entries (at most 8 rows)."""
    return max(1, math.ceil(entries / _LEGEND_ROWS))


# --------------------------------------------------------------- separation
def pair_separations_m(position_m: FloatArray) -> tuple[FloatArray, list[tuple[int, int]]]:
    """Distance between every pair of UAVs at every sample.

    Parameters
    ----------
    position_m:
        ``(K, N, dim)`` positions, metres.

    Returns
    -------
    separations_m:
        ``(K, N (N - 1) / 2)`` distances, metres.
    pairs:
        The index pair ``(i, j)``, ``i < j``, of each column.
    """
    n = position_m.shape[1]
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    if not pairs:
        return np.zeros((len(position_m), 0)), pairs
    ii, jj = np.array(pairs).T
    sep: FloatArray = np.linalg.norm(position_m[:, ii] - position_m[:, jj], axis=2)
    return sep, pairs


def separation_figure(
    t_s: FloatArray, position_m: FloatArray, ids: Sequence[int], separation_min_m: float | None = None,
    n_closest: int = SEPARATION_PAIRS_SHOWN, title: str = "Separation between UAVs",
) -> Any:
    """Minimum separation over all pairs and the ``n_closest`` closest pairs against time.

    Parameters
    ----------
    t_s:
        ``(K,)`` sample times, s.
    position_m:
        ``(K, N, dim)`` positions, metres.
    ids:
        The ``N`` UAV ids (legend labels).
    separation_min_m:
        The criterion, drawn as a red dashed line (None: not drawn).
    n_closest:
        Pairs drawn besides the minimum, ranked by their own minimum over the
        flight; the legend has at most ``n_closest + 2`` entries.
    title:
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    sep, pairs = pair_separations_m(np.asarray(position_m, dtype=float))
    colors = uav_colors(len(ids))
    if pairs:
        order = np.argsort(np.min(sep, axis=0), kind="stable")[: max(0, n_closest)]
        minimum = sep.min(axis=1)
        if len(pairs) > 1:
            ax.plot(t_s, minimum, color="k", lw=2.2, zorder=3, label=f"minimum over all {len(pairs)} pairs")
        for k in order.tolist():
            i, j = pairs[k]
            ax.plot(t_s, sep[:, k], lw=1.0, color=colors[i], ls=("-", "--", ":", "-.")[j % 4],
                    label=f"UAV {ids[i]}-{ids[j]} (min {float(sep[:, k].min()):.1f} m)")
        # the close range is what matters: diverging pairs do not squash the minimum to the axis
        top = max(2.5 * float(np.max(minimum)), 2.0 * (separation_min_m or 0.0))
        if len(pairs) > 1 and np.isfinite(top) and top > 0.0:
            ax.set_ylim(0.0, min(top, 1.05 * float(np.max(sep[:, order]))) if len(order) else top)
    if separation_min_m is not None:
        ax.axhline(separation_min_m, color="r", ls="--", lw=1, label=f"criterion {separation_min_m:g} m")
    ax.set_ylabel("separation [m]")
    ax.set_xlabel("time [s]")
    shown = min(len(pairs), max(0, n_closest))
    ax.set_title(f"{title}: minimum and the {shown} closest pairs" if len(pairs) > 1 else title)
    ax.legend(fontsize=8, loc="best")
    ax.grid(True, alpha=0.3)
    return fig


# -------------------------------------------------------------- the figures
def trajectories_figure(scenario: Scenario, result: SimResult) -> Any:
    """The whole flight in the horizontal plane, obstacles and planned paths included."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(11, 4.5))
    _draw_trajectories(ax, scenario, result)
    return fig


def obstacles_figure(scenario: Scenario, result: SimResult) -> Any:
    """The obstacle field at equal scale (the trajectories clipped to it)."""
    plt = _pyplot()
    box = np.array([poly.bbox_m for poly in scenario.obstacle_polygons()])
    lo, hi = box[:, :2].min(axis=0) - 250.0, box[:, 2:].max(axis=0) + 250.0
    fig, ax = plt.subplots(figsize=(11, min(9.0, 11 * (hi[1] - lo[1]) / (hi[0] - lo[0]) + 1.0)))
    _draw_trajectories(ax, scenario, result)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title(f"{scenario.name}: obstacle field (grey = obstacles, dashed = buffer zones, dotted = planned paths)")
    return fig


def formation_error_figure(result: SimResult) -> Any:
    """Formation shape error against time, log scale."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(result.t_s, np.maximum(np.nan_to_num(result.formation_error_m, nan=1e-4), 1e-4), lw=1.2)
    ax.axhline(FORMED_THRESHOLD_M, color="r", ls="--", lw=1, label=f"{FORMED_THRESHOLD_M} m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("formation error [m]")
    ax.set_title("Formation shape error (max distance of a UAV from its slot)")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    return fig


def speed_accel_figure(scenario: Scenario, result: SimResult) -> Any:
    """Speed and acceleration of every UAV against their limits."""
    plt = _pyplot()
    ids = [v.id for v in scenario.vehicles]
    colors = uav_colors(len(ids))
    t = result.t_s
    lim = scenario.limits
    speed = np.linalg.norm(result.velocity_m_s, axis=2)
    accel = np.linalg.norm(result.accel_m_s2, axis=2)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, vid in enumerate(ids):
        a1.plot(t, speed[:, i], lw=1, color=colors[i], label=f"UAV {vid}")
        a2.plot(t[:-1], accel[:-1, i], lw=1, color=colors[i])
    for y in (lim.speed_min_m_s, lim.speed_max_m_s):
        a1.axhline(y, color="r", ls="--", lw=1)
    a2.axhline(lim.accel_max_m_s2, color="r", ls="--", lw=1)
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("|acceleration| [m/s²]")
    a2.set_xlabel("time [s]")
    a1.set_title("Speed and acceleration against their limits (red)")
    a1.legend(fontsize=7, ncol=max(4, legend_columns(len(ids))))
    a1.grid(True, alpha=0.3)
    a2.grid(True, alpha=0.3)
    return fig


def modes_figure(scenario: Scenario, result: SimResult) -> Any:
    """Safe/danger mode of each UAV against time."""
    plt = _pyplot()
    ids = [v.id for v in scenario.vehicles]
    assert result.danger is not None
    fig, ax = plt.subplots(figsize=(8, 2.5 + 0.3 * len(ids)))
    for i, _vid in enumerate(ids):
        ax.fill_between(result.t_s, i - 0.4, i - 0.4 + 0.8 * result.danger[:, i], step="post", color="tab:red", alpha=0.7)
    ax.set_yticks(range(len(ids)), [f"UAV {v}" for v in ids])
    ax.set_xlabel("time [s]")
    ax.set_title("Mode of each UAV (red = danger, blank = safe)")
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def write_plots(scenario: Scenario, result: SimResult, out_dir: Path) -> list[Path]:
    """Write the flight's PNG plots into ``out_dir``; return their paths.

    ``trajectories.png``, ``obstacles.png`` (with obstacles),
    ``separation.png`` (two or more UAVs), ``formation_error.png`` (in
    formation), ``speed_accel.png``, the 3-D plots (3-D scenarios) and
    ``modes.png`` (if danger mode was entered).
    """
    paths = [save_png(trajectories_figure(scenario, result), out_dir / "trajectories.png")]
    if scenario.obstacles:
        paths.append(save_png(obstacles_figure(scenario, result), out_dir / "obstacles.png"))
    ids = [v.id for v in scenario.vehicles]
    if len(ids) > 1:
        title = "Separation between UAVs" + ("" if scenario.in_formation else " (no formation)")
        fig = separation_figure(result.t_s, result.position_m, ids, scenario.criteria.separation_min_m, title=title)
        paths.append(save_png(fig, out_dir / "separation.png"))
    if scenario.in_formation:
        paths.append(save_png(formation_error_figure(result), out_dir / "formation_error.png"))
    paths.append(save_png(speed_accel_figure(scenario, result), out_dir / "speed_accel.png"))
    if scenario.dimension == 3:
        from sitl_scenarios.plots3d import write_plots3d

        paths += write_plots3d(scenario, result, out_dir)
    if result.danger is not None and result.danger.any():
        paths.append(save_png(modes_figure(scenario, result), out_dir / "modes.png"))
    return paths


def _draw_trajectories(ax: Any, scenario: Scenario, result: SimResult) -> None:
    pos, t = result.position_m, result.t_s
    ids = [v.id for v in scenario.vehicles]
    colors = uav_colors(len(ids))
    _draw_obstacles(ax, scenario, result)
    _draw_plans(ax, result, colors)
    for i, vid in enumerate(ids):
        ax.plot(pos[:, i, 0], pos[:, i, 1], lw=1.2, color=colors[i], label=f"UAV {vid}")
        ax.plot(pos[0, i, 0], pos[0, i, 1], "o", color=colors[i])
    danger: np.ndarray = np.asarray(result.danger.any(axis=1)) if result.danger is not None else np.zeros(len(t), dtype=bool)
    for k in np.linspace(0, len(t) - 1, 9).astype(int)[1:]:
        if danger[k] or not scenario.in_formation:
            continue
        ring = np.vstack([pos[k], pos[k][:1]])
        ax.plot(ring[:, 0], ring[:, 1], "k-", lw=0.6, alpha=0.6)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"{scenario.name}: trajectories (o = start, black = formation snapshots, dotted = planned paths)")
    ax.legend(loc="best", fontsize=8 if len(ids) <= _LEGEND_ROWS else 7, ncol=legend_columns(len(ids)))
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


def _draw_plans(ax: Any, result: SimResult, colors: Sequence[RGB]) -> None:
    """The planned paths (visibility-graph edges used): the first plan of each UAV per map version."""
    done: set[tuple[int, int]] = set()
    for e in result.plan_events:
        key = (e.uav_index, e.map_version)
        if e.status != "ok" or key in done:
            continue
        done.add(key)
        w = e.waypoints_m
        c = colors[e.uav_index] if e.uav_index < len(colors) else "k"
        ax.plot(w[:, 0], w[:, 1], ":", color=c, lw=0.9)
        ax.plot(w[1:-1, 0], w[1:-1, 1], ".", color=c, ms=3)

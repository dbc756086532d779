"""The figures of ``docs/results.md``: the paper's Fig. 8-16 redrawn from this implementation's runs.

Every function takes flown cases (:class:`~sitl_scenarios.results.cases.CaseRun`) or measured statistics and
returns a matplotlib figure; :func:`sitl_scenarios.plots.save_png` writes it.  Nothing here computes a number
the document prints: the document reads them from the same metrics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sitl_scenarios.plots import _draw_obstacles, _draw_trajectories, _pyplot, uav_colors
from sitl_scenarios.results.cases import THRESHOLDS_M, CaseRun

__all__ = ["forming_figure", "square_figure", "replan_figure", "encounters_figure", "figure_3d",
           "planning_time_figure", "optimality_figure", "PAPER_FORMED_X_M", "PAPER_REGROUP_X_M"]

#: The paper's Fig. 8 (Section IV-A): "a square formation occurs when x is about 1000 m" ...
PAPER_FORMED_X_M = 1000.0
#: ... "they regroup into a square geometry when the value of the x coordinate is around 3200 m".
PAPER_REGROUP_X_M = 3200.0


def forming_figure(run: CaseRun) -> Any:
    """Fig. 8 read as numbers: the shape error against the fleet's mean x, with the thresholds' milestones."""
    plt = _pyplot()
    r = run.result
    x = r.position_m[:, :, 0].mean(axis=1)
    fig, ax = plt.subplots(figsize=(10, 4.2))
    ax.semilogy(x, np.maximum(np.nan_to_num(r.formation_error_m, nan=1e-4), 1e-4), lw=1.1, color="k", label="shape error")
    if r.danger is not None:
        d = r.danger.any(axis=1)
        ax.fill_between(x, 1e-4, 1e3, where=d, color="tab:red", alpha=0.12, step="post", label="danger mode")
    colors = uav_colors(len(THRESHOLDS_M))
    for c, th in zip(colors, THRESHOLDS_M, strict=True):
        m = run.metrics["milestones"][f"{th:g}"]
        ax.axhline(th, color=c, lw=0.6, ls=":")
        for key, marker in (("formed_x_m", "o"), ("regroup_x_m", "s")):
            if m.get(key) is not None:
                ax.plot(m[key], th, marker, color=c, ms=7, label=f"{th:g} m: {key.split('_')[0]} x = {m[key]:.0f} m")
    for px, what in ((PAPER_FORMED_X_M, "formed"), (PAPER_REGROUP_X_M, "regrouped")):
        ax.axvline(px, color="0.4", ls="--", lw=1.0)
        ax.annotate(f"paper: {what} ≈ {px:.0f} m", (px, 300.0), rotation=90, fontsize=7, ha="right", va="top")
    ax.set_ylim(1e-3, 5e2)
    ax.set_xlabel("fleet mean x east [m]")
    ax.set_ylabel("formation error [m]")
    ax.set_title(f"{run.scenario.name}: where the square forms and regroups, at each threshold")
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    return fig


def square_figure(run: CaseRun) -> Any:
    """Fig. 9: the square forming from non-square starts (trajectories, formation snapshots)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.2))
    _draw_trajectories(ax, run.scenario, run.result)
    return fig


def _plans_of(run: CaseRun, version: int) -> list[np.ndarray]:
    out: dict[int, np.ndarray] = {}
    for e in run.result.plan_events:
        if e.map_version == version and e.status == "ok" and e.uav_index not in out:
            out[e.uav_index] = e.waypoints_m
    return [out[i] for i in sorted(out)]


def replan_figure(run: CaseRun) -> Any:
    """Fig. 10-11: the plans on the known map, and the re-plans once the pop-up is seen."""
    plt = _pyplot()
    from onboard.core.autonomy import OWN_MAP_VERSION_OFFSET

    versions = sorted({int(e.map_version) for e in run.result.plan_events if e.map_version < OWN_MAP_VERSION_OFFSET})
    shown = versions[:1] + versions[-1:] if len(versions) > 1 else versions
    sc, r = run.scenario, run.result
    box = np.array([p.bbox_m for p in sc.obstacle_polygons()])
    lo, hi = box[:, :2].min(axis=0) - [200.0, 80.0], box[:, 2:].max(axis=0) + [200.0, 80.0]
    height = 11.0 * (hi[1] - lo[1]) / (hi[0] - lo[0]) + 0.8
    fig, axes = plt.subplots(len(shown), 1, figsize=(11, height * max(1, len(shown))), squeeze=False)
    colors = uav_colors(sc.n_vehicles)
    for ax, v in zip(axes[:, 0], shown, strict=True):
        _draw_obstacles(ax, sc, r)
        for i, w in enumerate(_plans_of(run, v)):
            ax.plot(w[:, 0], w[:, 1], "-", color=colors[i % len(colors)], lw=1.0, marker=".", ms=3)
        for i in range(sc.n_vehicles):
            ax.plot(r.position_m[:, i, 0], r.position_m[:, i, 1], color=colors[i], lw=0.5, alpha=0.5)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        what = "known obstacles" if v == shown[0] else "after the pop-up is seen"
        ax.set_title(f"map version {v} ({what}): first plan of each UAV (solid), flown paths (faint)", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("x east [m]")
    return fig


def encounters_figure(runs: list[CaseRun]) -> Any:
    """Fig. 12-13: each encounter's paths (top) and the separation against time (bottom)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(runs), figsize=(4.2 * len(runs), 7.5), squeeze=False)
    for k, run in enumerate(runs):
        sc, r = run.scenario, run.result
        top, bottom = axes[0, k], axes[1, k]
        colors = uav_colors(sc.n_vehicles)
        for i, v in enumerate(sc.vehicles):
            top.plot(r.position_m[:, i, 0], r.position_m[:, i, 1], color=colors[i], lw=1.2, label=f"UAV {v.id}")
            top.plot(r.position_m[0, i, 0], r.position_m[0, i, 1], "o", color=colors[i])
        top.set_title(f"{run.case.key} (axes not to scale)", fontsize=9)
        top.set_xlabel("x east [m]")
        top.set_ylabel("y north [m]")
        top.legend(fontsize=7)
        top.grid(True, alpha=0.3)
        sep = np.linalg.norm(r.position_m[:, 0] - r.position_m[:, 1], axis=1)
        bottom.plot(r.t_s, sep, color="k", lw=1.2)
        e = run.metrics["encounter"]
        bottom.plot(e["closest_time_s"], e["closest_m"], "rv")
        bottom.annotate(f"{e['closest_m']:.1f} m", (e["closest_time_s"], e["closest_m"]), fontsize=8,
                        xytext=(5, 8), textcoords="offset points")
        if sc.criteria.separation_min_m is not None:
            bottom.axhline(sc.criteria.separation_min_m, color="r", ls="--", lw=0.8)
        bottom.set_ylim(0.0, max(300.0, 1.1 * e["closest_m"]))
        bottom.set_xlabel("time [s]")
        bottom.set_ylabel("separation [m]")
        bottom.grid(True, alpha=0.3)
    return fig


def figure_3d(run: CaseRun) -> Any:
    """Fig. 14-15: upper-layer paths and MPC trajectories among the cuboids, equal scale."""
    from sitl_scenarios.plots3d import trajectories3d_figure

    return trajectories3d_figure(run.scenario, run.result)


def planning_time_figure(timing: dict[str, Any], paper_s: float, paper_n: int) -> Any:
    """Fig. 16: CPU time against the number of obstacles (log-log) with the fitted exponents."""
    plt = _pyplot()
    rows = timing["rows"]
    ns = np.array([row["obstacles"] for row in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    series = [("ground: graph build", [row["build_s"] for row in rows], "build"),
              ("onboard re-plan: gnn", [row["replan_s"]["gnn"] for row in rows], "replan gnn"),
              ("onboard re-plan: gnn-paper", [row["replan_s"]["gnn-paper"] for row in rows], "replan gnn-paper"),
              ("onboard re-plan: dijkstra", [row["replan_s"]["dijkstra"] for row in rows], "replan dijkstra")]
    for (label, ts, key), c in zip(series, uav_colors(len(series)), strict=True):
        slope = timing["growth_exponent_loglog"][key]
        ax.loglog(ns, ts, "o-", color=c, lw=1.0, ms=4, label=f"{label} (t ∝ n^{slope:.2f})")
    ax.loglog([paper_n], [paper_s], "k*", ms=12, label=f"paper: {paper_s:g} s at {paper_n} obstacles (Matlab, 3.2 GHz)")
    ax.set_xlabel("obstacles")
    ax.set_ylabel("CPU time [s]")
    ax.set_title("Computation time against the number of obstacles (medians)")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    return fig


def optimality_figure(ratios: dict[str, Any], planners: tuple[str, ...]) -> Any:
    """Path length over Dijkstra's on random scenes: the empirical distribution per planner and size."""
    plt = _pyplot()
    sizes = list(ratios)
    fig, axes = plt.subplots(1, len(sizes), figsize=(3.6 * len(sizes), 3.6), squeeze=False, sharey=True)
    colors = uav_colors(len(planners))
    for ax, n in zip(axes[0], sizes, strict=True):
        res = ratios[n]
        for name, c in zip(planners, colors, strict=True):
            s = np.sort(np.asarray(res["planners"][name].get("ratios", []), dtype=float))
            if s.size == 0:
                continue
            frac = np.arange(1, s.size + 1) / max(1, res["solvable"])  # failures never reach 1
            ax.step(s, frac, where="post", color=c, lw=1.2, label=name)
        ax.set_xscale("log")
        ax.set_title(f"{n} obstacles ({res['solvable']} solvable scenes)", fontsize=9)
        ax.set_xlabel("length / Dijkstra's")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("fraction of solvable scenes")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    return fig

"""Planner statistics: CPU time against the number of obstacles, and path length against the exact planner.

Shared by ``bench/bench_planning.py`` (the benchmark, its JSON in ``bench/results/``) and ``uavf report``
(Fig. 16 and the optimality distributions of ``docs/results.md``).  Times are CPU times of this process
(``time.process_time``), medians over repetitions and scenes: robust to other jobs on a shared machine.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from onboard.planning.planners import GnnExactSettings, GnnPaperSettings, PlanStatus, plan
from onboard.planning.visibility import StaticGraph
from sitl_scenarios.scenes import random_scene

__all__ = ["VARIANTS", "bench_timing", "bench_ratios", "growth_exponent"]


def _quiet(line: str) -> None:
    """No progress lines."""


VARIANTS: list[tuple[str, str, Any]] = [
    ("gnn", "gnn", GnnExactSettings()),
    ("gnn-paper", "gnn-paper", GnnPaperSettings()),
    ("gnn-paper (no shortcut)", "gnn-paper", GnnPaperSettings(shortcut=False)),
    ("gnn-paper (skip visited)", "gnn-paper", GnnPaperSettings(skip_visited=True)),
    ("dijkstra", "dijkstra", None),
]


def _median_time_s(fn: Any, reps: int) -> float:
    """Median CPU time of ``fn`` (process time: robust to the other jobs on the shared machine)."""
    samples = []
    for _ in range(reps):
        t0 = time.process_time()
        fn()
        samples.append(time.process_time() - t0)
    return statistics.median(samples)


def growth_exponent(ns: list[int], ts: list[float]) -> float:
    """Slope of the least-squares line through ``(log n, log t)``."""
    x = np.log(np.asarray(ns, dtype=float))
    y = np.log(np.asarray(ts, dtype=float))
    return float(np.polyfit(x, y, 1)[0])


def bench_timing(
    counts: list[int], scenes: int, reps: int, seed: int, constant_density: bool = False,
    log: Callable[[str], None] = _quiet,
) -> dict[str, Any]:
    """Median costs vs obstacle count (seconds).

    With ``constant_density`` the field grows with the obstacle count
    (1000 m x 600 m per 7 obstacles) so that vertices are not swallowed by
    overlapping buffers; otherwise the paper-like fixed 1000 m x 600 m field.
    """
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    for n in counts:
        scale = float(np.sqrt(n / 7.0)) if constant_density else 1.0
        field = (1000.0 * scale, 600.0 * scale)
        band = (200.0 * scale, 400.0 * scale)
        build_t, add_t, ep_t = [], [], []
        plan_t: dict[str, list[float]] = {name: [] for name, _, _ in VARIANTS}
        nodes, edges = [], []
        for _ in range(scenes):
            sc = random_scene(rng, n, field_m=field, band_m=band)
            build_reps = 1 if n >= 100 else 3
            build_t.append(_median_time_s(lambda sc=sc: StaticGraph.build(sc.buffered), build_reps))
            g = StaticGraph.build(sc.buffered)
            g_minus = StaticGraph.build(sc.buffered[:-1])
            add_t.append(_median_time_s(lambda g_minus=g_minus, sc=sc: g_minus.add_obstacle(sc.buffered[-1]), build_reps))
            nodes.append(g.n_nodes)
            edges.append(len(g.edges))
            ep_t.append(_median_time_s(lambda g=g, sc=sc: g.with_endpoints(sc.start_m, sc.target_m), reps))
            for name, planner, cfg in VARIANTS:

                def replan(planner: str = planner, cfg: Any = cfg, g: StaticGraph = g, sc: Any = sc) -> None:
                    plan(g.with_endpoints(sc.start_m, sc.target_m), planner=planner, settings=cfg, exact_fallback=False)

                plan_t[name].append(_median_time_s(replan, reps))
        row: dict[str, Any] = {
            "obstacles": n,
            "field_m": list(field),
            "nodes_median": statistics.median(nodes),
            "edges_median": statistics.median(edges),
            "build_s": statistics.median(build_t),
            "add_obstacle_s": statistics.median(add_t),
            "with_endpoints_s": statistics.median(ep_t),
            "replan_s": {k: statistics.median(v) for k, v in plan_t.items()},
        }
        rows.append(row)
        log(
            f"  n={n:4d} nodes={row['nodes_median']:6.0f} edges={row['edges_median']:7.0f} "
            f"build={1e3 * row['build_s']:9.2f} ms add={1e3 * row['add_obstacle_s']:8.2f} ms "
            f"endpoints={1e3 * row['with_endpoints_s']:6.3f} ms "
            f"replan gnn={1e3 * row['replan_s']['gnn']:6.3f} ms "
            f"gnn-paper={1e3 * row['replan_s']['gnn-paper']:6.3f} ms "
            f"dijkstra={1e3 * row['replan_s']['dijkstra']:6.3f} ms"
        )
    ns = [r["obstacles"] for r in rows]
    exponents = {
        "build": growth_exponent(ns, [r["build_s"] for r in rows]),
        "add_obstacle": growth_exponent(ns, [r["add_obstacle_s"] for r in rows]),
        "with_endpoints": growth_exponent(ns, [r["with_endpoints_s"] for r in rows]),
    }
    for name, _, _ in VARIANTS:
        exponents[f"replan {name}"] = growth_exponent(ns, [r["replan_s"][name] for r in rows])
    return {"rows": rows, "growth_exponent_loglog": exponents}


def bench_ratios(counts: list[int], scenes: int, seed: int, log: Callable[[str], None] = _quiet,
                 keep_samples: bool = False) -> dict[str, Any]:
    """Path-length ratios to Dijkstra (``keep_samples``: every ratio too, for a distribution plot)."""
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for n in counts:
        ratios: dict[str, list[float]] = {name: [] for name, _, _ in VARIANTS}
        fails: dict[str, dict[str, int]] = {name: {} for name, _, _ in VARIANTS}
        no_path = 0
        solvable = 0
        for _ in range(scenes):
            sc = random_scene(rng, n)
            q = StaticGraph.build(sc.buffered).with_endpoints(sc.start_m, sc.target_m)
            ref = plan(q, planner="dijkstra")
            if ref.status is not PlanStatus.OK:
                no_path += 1
                continue
            solvable += 1
            for name, planner, cfg in VARIANTS:
                r = plan(q, planner=planner, settings=cfg, exact_fallback=False)
                if r.ok:
                    ratios[name].append(r.length_m / ref.length_m if ref.length_m > 0 else 1.0)
                else:
                    fails[name][r.status.value] = fails[name].get(r.status.value, 0) + 1
        res: dict[str, Any] = {"scenes": scenes, "solvable": solvable, "no_path": no_path, "planners": {}}
        for name, _, _ in VARIANTS:
            r_arr = np.asarray(ratios[name])
            n_fail = sum(fails[name].values())
            within = int(np.sum(r_arr <= 1.0001))
            res["planners"][name] = {
                "ok": int(len(r_arr)),
                "failures": fails[name],
                "failure_fraction": n_fail / solvable if solvable else 0.0,
                "ratio_mean": float(r_arr.mean()) if len(r_arr) else None,
                "ratio_p99": float(np.quantile(r_arr, 0.99)) if len(r_arr) else None,
                "ratio_max": float(r_arr.max()) if len(r_arr) else None,
                "fraction_within_1.0001_of_ok": within / len(r_arr) if len(r_arr) else None,
                "fraction_within_1.0001_of_solvable": within / solvable if solvable else None,
            }
            if keep_samples:
                res["planners"][name]["ratios"] = [float(x) for x in r_arr]
        out[str(n)] = res
        log(f"  n={n}: {solvable} solvable of {scenes} (no path {no_path})")
    return out

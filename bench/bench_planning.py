"""Danger-mode planner benchmark (not run by pytest).

Part 1 -- CPU time vs number of obstacles (1 .. 200): full ground-station graph
construction, incremental pop-up update, and the onboard re-plan
(``with_endpoints`` + planner) on a precomputed :class:`StaticGraph`; medians
and the fitted log-log growth exponent.

Part 2 -- path length ratio to the exact planner (Dijkstra) over random
scenes at 3, 7, 15, 30 obstacles for every planner variant: mean, p99, max,
fraction within 1.0001, failure fraction.

Usage::

    python bench/bench_planning.py            # full run, writes bench/results/planning.json
    python bench/bench_planning.py --quick    # smaller run
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.planning.planners import GnnExactSettings, GnnPaperSettings, PlanStatus, plan  # noqa: E402
from onboard.planning.visibility import StaticGraph  # noqa: E402
from sitl_scenarios.scenes import random_scene  # noqa: E402

__all__ = ["main", "bench_timing", "bench_ratios"]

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


def _slope(ns: list[int], ts: list[float]) -> float:
    x = np.log(np.asarray(ns, dtype=float))
    y = np.log(np.asarray(ts, dtype=float))
    return float(np.polyfit(x, y, 1)[0])


def bench_timing(
    counts: list[int], scenes: int, reps: int, seed: int, constant_density: bool = False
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
        print(
            f"  n={n:4d} nodes={row['nodes_median']:6.0f} edges={row['edges_median']:7.0f} "
            f"build={1e3 * row['build_s']:9.2f} ms add={1e3 * row['add_obstacle_s']:8.2f} ms "
            f"endpoints={1e3 * row['with_endpoints_s']:6.3f} ms "
            f"replan gnn={1e3 * row['replan_s']['gnn']:6.3f} ms "
            f"gnn-paper={1e3 * row['replan_s']['gnn-paper']:6.3f} ms "
            f"dijkstra={1e3 * row['replan_s']['dijkstra']:6.3f} ms",
            flush=True,
        )
    ns = [r["obstacles"] for r in rows]
    exponents = {
        "build": _slope(ns, [r["build_s"] for r in rows]),
        "add_obstacle": _slope(ns, [r["add_obstacle_s"] for r in rows]),
        "with_endpoints": _slope(ns, [r["with_endpoints_s"] for r in rows]),
    }
    for name, _, _ in VARIANTS:
        exponents[f"replan {name}"] = _slope(ns, [r["replan_s"][name] for r in rows])
    return {"rows": rows, "growth_exponent_loglog": exponents}


def bench_ratios(counts: list[int], scenes: int, seed: int) -> dict[str, Any]:
    """Path-length ratios to Dijkstra."""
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
        out[str(n)] = res
        print(f"  n={n}: {solvable} solvable of {scenes} (no path {no_path})", flush=True)
    return out


def _print_tables(result: dict[str, Any]) -> None:
    _print_timing("fixed 1000 m x 600 m field", result["timing"])
    _print_timing("constant density (field grows with obstacles)", result["timing_constant_density"])
    if result["ratios"]:
        _print_ratios(result)


def _print_timing(title: str, timing: dict[str, Any]) -> None:
    print(f"\nPlanning cost vs obstacles (medians), {title}")
    hdr = f"{'obst':>5} {'nodes':>6} {'edges':>7} {'build ms':>10} {'add ms':>9} {'endpts ms':>10}"
    names = [name for name, _, _ in VARIANTS]
    print(hdr + "".join(f" {('replan ' + n)[:26]:>26}" for n in names))
    for r in timing["rows"]:
        line = (
            f"{r['obstacles']:5d} {r['nodes_median']:6.0f} {r['edges_median']:7.0f} {1e3 * r['build_s']:10.2f} "
            f"{1e3 * r['add_obstacle_s']:9.2f} {1e3 * r['with_endpoints_s']:10.3f}"
        )
        print(line + "".join(f" {1e3 * r['replan_s'][n]:23.3f} ms" for n in names))
    print("growth exponents (log-log slope):")
    for k, v in timing["growth_exponent_loglog"].items():
        print(f"  {k:32s} {v:5.2f}")


def _print_ratios(result: dict[str, Any]) -> None:
    print("\nPath length / Dijkstra (over solvable scenes; failures excluded from ratio stats)")
    print(f"{'obst':>5} {'planner':26s} {'ok':>5} {'fail %':>7} {'mean':>8} {'p99':>8} {'max':>8} {'<=1.0001':>9}")

    def fmt(v: float | None) -> str:
        return f"{v:8.4f}" if v is not None else f"{'-':>8}"

    for n, res in result["ratios"].items():
        for name, p in res["planners"].items():
            within = p["fraction_within_1.0001_of_solvable"]
            print(
                f"{n:>5} {name:26s} {p['ok']:5d} {100 * p['failure_fraction']:6.1f}% {fmt(p['ratio_mean'])} "
                f"{fmt(p['ratio_p99'])} {fmt(p['ratio_max'])} {100 * within if within is not None else 0:8.1f}%"
            )


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the process exit status."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small run (few scenes, fewer repetitions)")
    ap.add_argument("--timing-only", action="store_true", help="part 1 only (e.g. to time a previous commit's code)")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "planning.json")
    args = ap.parse_args(argv)
    counts = [1, 3, 7, 15, 30, 50, 100, 200]
    if args.quick:
        t_scenes, t_reps, r_scenes = 2, 5, 100
    else:
        t_scenes, t_reps, r_scenes = 5, 21, 1000
    print(f"timing: {t_scenes} scenes x {t_reps} reps per count", flush=True)
    timing = bench_timing(counts, t_scenes, t_reps, args.seed)
    print("timing at constant obstacle density", flush=True)
    timing_cd = bench_timing(counts, max(1, t_scenes // 2), t_reps, args.seed + 2, constant_density=True)
    ratios: dict[str, Any] = {}
    if not args.timing_only:
        print(f"ratios: {r_scenes} scenes per count", flush=True)
        ratios = bench_ratios([3, 7, 15, 30], r_scenes, args.seed + 1)
    result = {
        "quick": args.quick,
        "seed": args.seed,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "timer": "time.process_time (CPU time of this process), medians over repetitions and scenes",
        "load_average_at_end": list(os.getloadavg()),
        "scene": "1000 m x 600 m field, 30-150 m axis-aligned rectangles, 4 m buffer, start x=0, target x=1000, y in 200..400 m",
        "timing": timing,
        "timing_constant_density": timing_cd,
        "ratios": ratios,
    }
    _print_tables(result)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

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
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl_scenarios.results.planner_stats import VARIANTS, bench_ratios, bench_timing  # noqa: E402

__all__ = ["main", "bench_timing", "bench_ratios"]


def _log(line: str) -> None:
    print(line, flush=True)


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
    timing = bench_timing(counts, t_scenes, t_reps, args.seed, log=_log)
    print("timing at constant obstacle density", flush=True)
    timing_cd = bench_timing(counts, max(1, t_scenes // 2), t_reps, args.seed + 2, constant_density=True, log=_log)
    ratios: dict[str, Any] = {}
    if not args.timing_only:
        print(f"ratios: {r_scenes} scenes per count", flush=True)
        ratios = bench_ratios([3, 7, 15, 30], r_scenes, args.seed + 1, log=_log)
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

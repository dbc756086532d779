"""Safe-mode benchmark: MPC solve time per UAV per step, and fast-time simulation speed.

Prints medians/p99 and ratios against baselines measured in the same run and
writes ``bench/results/safe_mode.json``.  Not run by the test suite.

* MPC: per-UAV step time (reference propagation + QP update + warm-started
  OSQP solve) for H_z in {10, 20, 40} and N in {4, 8, 16}, closed loop on the
  paper's scenario; baseline: the same QP set up from scratch every step
  (what an implementation without the build-once/update pattern would do).
* Simulation: the paper's scenario (4 UAVs, whole flight) as a real-time
  factor, and wall time vs N up to 32.

Usage: ``python bench/bench_safe_mode.py [--quick]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.control.mpc import MpcTracker  # noqa: E402
from onboard.mission.schema import load_scenario, parse_scenario  # noqa: E402
from sitl_scenarios.fasttime.simulator import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _fleet_doc(n: int, horizon: int, duration_s: float) -> dict[str, Any]:
    rng = np.random.default_rng(n)
    vehicles = [{"id": i + 1, "position_m": [float(rng.uniform(-150, 150)), float(rng.uniform(-150, 150))],
                 "velocity_m_s": [25.0, 0.0]} for i in range(n)]
    return {"name": f"line-{n}", "duration_s": duration_s, "vehicles": vehicles,
            "formation": {"shape": "line_abreast" if n != 4 else "square", "spacing_m": 20.0, "course_deg": 90.0,
                          "speed_m_s": 25.0},
            "controller": {"mpc": {"horizon_steps": horizon}}}


def bench_mpc(horizons: list[int], fleets: list[int], duration_s: float) -> list[dict[str, Any]]:
    rows = []
    for h in horizons:
        for n in fleets:
            s = parse_scenario(_fleet_doc(n, h, duration_s), "<bench>")
            r = simulate(s)
            t = np.array(r.mpc_solve_s) * 1e3
            rows.append({"horizon_steps": h, "n_vehicles": n, "median_ms": float(np.median(t)),
                         "p99_ms": float(np.percentile(t, 99)), "samples": int(t.size),
                         "fallbacks": int((~r.mpc_solved).sum())})
            print(f"  MPC H_z={h:3d} N={n:3d}: median {rows[-1]['median_ms']:.3f} ms  "
                  f"p99 {rows[-1]['p99_ms']:.3f} ms  ({t.size} steps)")
    return rows


def bench_rebuild_baseline(horizon: int, steps: int) -> dict[str, Any]:
    """Set up OSQP from scratch each step (same QP) vs the build-once tracker."""
    s = parse_scenario(_fleet_doc(4, horizon, 10.0), "<bench>")
    x = np.array([0.0, 0.0, 25.0, 0.0])
    ref = np.column_stack(
        [25 * 0.1 * np.arange(1, horizon + 1), np.full(horizon, 5.0), np.full(horizon, 25.0), np.zeros(horizon)]
    )
    warm, cold = [], []
    m = MpcTracker(2, 0.1, s.limits, s.controller.mpc)
    m.setup()
    for _ in range(steps):
        t0 = time.perf_counter()
        m.step(x, np.zeros(2), ref)
        warm.append(time.perf_counter() - t0)
    for _ in range(max(20, steps // 10)):
        t0 = time.perf_counter()
        c = MpcTracker(2, 0.1, s.limits, s.controller.mpc)
        c.setup()
        c.step(x, np.zeros(2), ref)
        cold.append(time.perf_counter() - t0)
    wm, cm = float(np.median(warm)) * 1e3, float(np.median(cold)) * 1e3
    print(f"  baseline: rebuild QP every step {cm:.3f} ms vs build once + update {wm:.3f} ms  (x{cm / wm:.1f})")
    return {"horizon_steps": horizon, "update_median_ms": wm, "rebuild_median_ms": cm, "speedup": cm / wm}


def bench_sim(fleets: list[int], duration_s: float) -> dict[str, Any]:
    paper = load_scenario(ROOT / "sitl_scenarios" / "paper_square.yaml")
    walls = []
    for _ in range(3):
        r = simulate(paper)
        walls.append(r.wall_time_s)
    wall = float(np.median(walls))
    rtf = paper.duration_s / wall
    print(f"  paper_square: {paper.duration_s:.0f} s flight in {wall:.2f} s wall (median of 3) = {rtf:.0f}x real time")
    growth = []
    for n in fleets:
        s = parse_scenario(_fleet_doc(n, 20, duration_s), "<bench>")
        r = simulate(s)
        growth.append({"n_vehicles": n, "wall_s": r.wall_time_s, "real_time_factor": duration_s / r.wall_time_s})
        print(f"  N={n:3d}: {duration_s:.0f} s flight in {r.wall_time_s:.2f} s = {duration_s / r.wall_time_s:.0f}x real time")
    ns = np.array([g["n_vehicles"] for g in growth], dtype=float)
    ws = np.array([g["wall_s"] for g in growth])
    slope = float(np.polyfit(np.log(ns), np.log(ws), 1)[0]) if len(ns) > 1 else math.nan
    print(f"  wall time grows as N^{slope:.2f}")
    return {"paper_square": {"flight_s": paper.duration_s, "wall_median_s": wall, "real_time_factor": rtf},
            "growth": growth, "growth_exponent": slope}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer, shorter runs")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "safe_mode.json", help="JSON output file")
    args = ap.parse_args()
    dur = 10.0 if args.quick else 30.0
    print("MPC solve per UAV per step:")
    mpc = bench_mpc([10, 20, 40], [4, 8, 16] if not args.quick else [4], dur)
    base = bench_rebuild_baseline(20, 200 if args.quick else 1000)
    print("Fast-time simulation:")
    sim = bench_sim([2, 4, 8, 16, 32] if not args.quick else [2, 4], dur)
    out = {
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%d"),
        "mpc": mpc, "baseline": base, "simulation": sim,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

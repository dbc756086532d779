"""3-D planning benchmark: plane-of-motion planner timing and path ratio against the near-exact reference.

Scenes: :func:`sitl_scenarios.scenes3d.random_scene3d` (1000 m x 600 m field,
buildings with 30-150 m footprints and 20-150 m heights on the ground, a
fraction ``FLOATING`` of them floating roofs, start at x = 0 and target at
x = 1000 m with y in 200-400 m and z in 5-60 m, 4 m buffer, no ceiling).

Prints medians and ratios, writes ``bench/results/planning3d.json``.

    nice -n 10 .venv/bin/python bench/bench_planning3d.py          # full run
    .venv/bin/python bench/bench_planning3d.py --quick              # smoke run
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from onboard.planning.planner3d import PlaneOfMotionPlanner, Planner3dSettings, plan3d
from onboard.planning.planner3d_exact import ReferenceSettings, reference_path
from sitl_scenarios.scenes3d import random_scene3d

FLOATING = 0.2
TIMING_COUNTS = (1, 3, 10, 30, 100)
RATIO_COUNTS = (1, 3, 5, 10)
VARIANTS = ("paper", "improved")
RESULTS = Path(__file__).resolve().parent / "results" / "planning3d.json"


def _ms(samples: list[float]) -> float:
    return float(np.median(samples) * 1e3) if samples else float("nan")


def timing(scenes_per_count: int, seed: int) -> list[dict[str, Any]]:
    rows = []
    for n in TIMING_COUNTS:
        rng = np.random.default_rng(seed + n)
        per: dict[str, list[float]] = {f"{v}_total": [] for v in VARIANTS}
        per.update({f"{v}_replan": [] for v in VARIANTS})
        per.update({f"{v}_first": [] for v in VARIANTS})
        legs: dict[str, list[int]] = {v: [] for v in VARIANTS}
        ref_t: list[float] = []
        for _ in range(scenes_per_count):
            sc = random_scene3d(rng, n, floating_fraction=FLOATING)
            for v in VARIANTS:
                s = Planner3dSettings(variant=v)
                t0 = time.perf_counter()
                r = plan3d(sc.start_m, sc.target_m, sc.buffered, sc.limits, s)
                dt = time.perf_counter() - t0
                per[f"{v}_total"].append(dt)
                if r.planes_used:
                    per[f"{v}_replan"].append(dt / len(r.planes_used))
                    legs[v].append(len(r.planes_used))
                planner = PlaneOfMotionPlanner(sc.buffered, sc.target_m, sc.limits, s)
                t0 = time.perf_counter()
                planner.next_waypoints(sc.start_m)
                per[f"{v}_first"].append(time.perf_counter() - t0)
            if n <= 10:
                t0 = time.perf_counter()
                reference_path(sc.start_m, sc.target_m, sc.buffered, sc.limits)
                ref_t.append(time.perf_counter() - t0)
        row: dict[str, Any] = {"cuboids": n, "scenes": scenes_per_count}
        for k, vals in per.items():
            row[f"{k}_ms"] = _ms(vals)
        for v in VARIANTS:
            row[f"{v}_replans_median"] = float(np.median(legs[v])) if legs[v] else float("nan")
        row["reference_ms"] = _ms(ref_t)
        rows.append(row)
        print(
            f"n={n:4d}  first plan: paper {row['paper_first_ms']:7.2f} ms, improved {row['improved_first_ms']:7.2f} ms | "
            f"whole path: paper {row['paper_total_ms']:7.1f} ms ({row['paper_replans_median']:.0f} plans), "
            f"improved {row['improved_total_ms']:7.1f} ms ({row['improved_replans_median']:.0f} plans) | "
            f"reference {row['reference_ms']:7.1f} ms"
        )
    return rows


def ratios(scenes_per_count: int, seed: int, error_check: int) -> dict[str, Any]:
    out: dict[str, Any] = {"per_count": [], "reference_error": {}}
    all_r: dict[str, list[float]] = {v: [] for v in VARIANTS}
    nontrivial: dict[str, list[float]] = {v: [] for v in VARIANTS}
    all_fail = {v: 0 for v in VARIANTS}
    better = equal = worse = 0
    n_scenes = n_direct = 0
    err: list[float] = []
    for n in RATIO_COUNTS:
        rng = np.random.default_rng(seed + 1000 + n)
        r_v: dict[str, list[float]] = {v: [] for v in VARIANTS}
        fail = {v: 0 for v in VARIANTS}
        direct = 0
        for k in range(scenes_per_count):
            sc = random_scene3d(rng, n, floating_fraction=FLOATING)
            ref = reference_path(sc.start_m, sc.target_m, sc.buffered, sc.limits)
            if not ref.ok:
                continue
            n_scenes += 1
            if len(ref.waypoints_m) == 2:
                direct += 1
            if k < error_check and len(ref.waypoints_m) > 2:
                fine = reference_path(sc.start_m, sc.target_m, sc.buffered, sc.limits, ReferenceSettings(spacing_m=2.5))
                err.append(ref.length_m / fine.length_m - 1.0)
            lengths = {}
            for v in VARIANTS:
                r = plan3d(sc.start_m, sc.target_m, sc.buffered, sc.limits, variant=v)
                if r.ok:
                    r_v[v].append(r.length_m / ref.length_m)
                    if len(ref.waypoints_m) > 2:
                        nontrivial[v].append(r.length_m / ref.length_m)
                    lengths[v] = r.length_m
                else:
                    fail[v] += 1
            if len(lengths) == 2:
                d = lengths["improved"] - lengths["paper"]
                better += d < -1e-6
                worse += d > 1e-6
                equal += abs(d) <= 1e-6
        n_direct += direct
        row: dict[str, Any] = {"cuboids": n, "scenes": scenes_per_count, "direct_share": direct / max(1, scenes_per_count)}
        for v in VARIANTS:
            a = np.array(r_v[v])
            row[v] = _stats(a, fail[v])
            all_r[v].extend(r_v[v])
            all_fail[v] += fail[v]
        out["per_count"].append(row)
        print(
            f"n={n:3d}  direct {row['direct_share']:.0%} | "
            + " | ".join(
                f"{v}: mean {row[v]['mean']:.4f} p90 {row[v]['p90']:.4f} max {row[v]['max']:.4f} "
                f"<=1.001 {row[v]['within_0.1pct']:.0%} fail {row[v]['failures']}"
                for v in VARIANTS
            )
        )
    out["all"] = {v: _stats(np.array(all_r[v]), all_fail[v]) for v in VARIANTS}
    out["all"]["scenes"] = n_scenes
    out["nontrivial"] = {v: _stats(np.array(nontrivial[v]), 0) for v in VARIANTS}
    out["nontrivial"]["scenes"] = len(nontrivial["paper"])
    out["all"]["direct_share"] = n_direct / max(1, n_scenes)
    out["improved_vs_paper"] = {"shorter": int(better), "equal": int(equal), "longer": int(worse)}
    e = np.array(err)
    out["reference_error"] = {
        "scenes": int(len(e)),
        "spacing_m": 10.0,
        "fine_spacing_m": 2.5,
        "max_rel": float(e.max()) if len(e) else float("nan"),
        "median_rel": float(np.median(e)) if len(e) else float("nan"),
        "min_rel": float(e.min()) if len(e) else float("nan"),
    }
    for v in VARIANTS:
        s = out["all"][v]
        print(f"all {n_scenes} scenes, {v}: mean {s['mean']:.4f} median {s['median']:.4f} p99 {s['p99']:.4f} max {s['max']:.4f}")
    for v in VARIANTS:
        s = out["nontrivial"][v]
        print(f"{out['nontrivial']['scenes']} scenes without a straight path, {v}: "
              f"mean {s['mean']:.4f} median {s['median']:.4f} p99 {s['p99']:.4f} max {s['max']:.4f}")
    print(f"improved vs paper: {better} shorter, {equal} equal, {worse} longer")
    print(
        f"reference error (10 m vs 2.5 m spacing, {len(e)} non-trivial scenes): "
        f"max {out['reference_error']['max_rel']:.2e}, median {out['reference_error']['median_rel']:.2e}"
    )
    return out


def _stats(a: np.ndarray, failures: int) -> dict[str, float]:
    if not len(a):
        return {"failures": failures, "mean": float("nan"), "median": float("nan"), "p90": float("nan"),
                "p99": float("nan"), "max": float("nan"), "min": float("nan"), "within_0.1pct": float("nan")}
    return {
        "failures": int(failures),
        "mean": float(a.mean()),
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "min": float(a.min()),
        "within_0.1pct": float(np.mean(a <= 1.001)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few scenes, do not write the results file")
    ap.add_argument("--seed", type=int, default=20240)
    args = ap.parse_args()
    t_scenes, r_scenes, e_check = (3, 15, 3) if args.quick else (20, 150, 25)
    t0 = time.perf_counter()
    print("== timing (fixed 1000 m x 600 m field)")
    tim = timing(t_scenes, args.seed)
    print(f"== path ratio vs reference ({r_scenes} scenes per count, counts {RATIO_COUNTS})")
    rat = ratios(r_scenes, args.seed, e_check)
    doc = {
        "benchmark": "planning3d",
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "processor": platform.processor()},
        "scene_generator": {
            "field_m": [1000, 600], "footprint_m": [30, 150], "height_m": [20, 150], "floating_fraction": FLOATING,
            "endpoint_z_m": [5, 60], "endpoint_y_m": [200, 400], "buffer_m": 4.0, "ceiling": None,
        },
        "planner_settings": {"planner2d": "gnn", "n_planes_improved": 8},
        "reference_settings": {"spacing_m": 10.0, "refine": True},
        "timing": tim,
        "ratio": rat,
        "wall_time_s": time.perf_counter() - t0,
    }
    if args.quick:
        print("(quick run: results not written)")
        return
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

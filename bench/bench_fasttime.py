"""Fast-time throughput of ``uavf sim``: the whole stack over the link model against the ideal link, in one process.

For each scenario, alternately (so that a change in the machine's load hits
both alike): ``simulate(..., ideal_link=True)`` (no link: the baseline of the
same run) and ``simulate(...)`` (every byte through the signed codec, the
scheduler and the 115.2 kb/s wire model).  Reported: the median wall time of
the simulation loop, the real-time factor (simulated s / wall s) of each, and
the ratio link / ideal.  Target (issue 10): paper_obstacles with the link model
>= 50x real time on this machine.

Usage: ``python bench/bench_fasttime.py [--repeats N] [--scenario NAME ...]``;
writes ``bench/results/fasttime.json``.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.mission.schema import load_scenario  # noqa: E402
from sitl_scenarios.fasttime.simulator import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs per scenario and link model [5]")
    ap.add_argument("--scenario", action="append", default=None,
                    help="scenario name in sitl_scenarios/ [paper_obstacles, paper_square]")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "fasttime.json", help="JSON output [path]")
    args = ap.parse_args()
    names = args.scenario or ["paper_obstacles", "paper_square"]
    results = {}
    for name in names:
        sc = load_scenario(ROOT / "sitl_scenarios" / f"{name}.yaml")
        wall: dict[str, list[float]] = {"ideal": [], "link": []}
        for _ in range(args.repeats):
            for kind in ("ideal", "link"):
                t = time.perf_counter()
                r = simulate(sc, ideal_link=kind == "ideal")
                wall[kind].append(r.wall_time_s)
                _ = time.perf_counter() - t
        med = {k: statistics.median(v) for k, v in wall.items()}
        res: dict[str, Any] = {
            "simulated_s": sc.duration_s,
            "wall_median_s": med,
            "wall_all_s": wall,
            "real_time_factor": {k: sc.duration_s / v for k, v in med.items()},
            "link_over_ideal_wall": med["link"] / med["ideal"],
        }
        results[name] = res
        print(f"{name}: ideal {res['real_time_factor']['ideal']:.0f}x real time, link model "
              f"{res['real_time_factor']['link']:.0f}x; link/ideal wall {res['link_over_ideal_wall']:.2f} "
              f"(medians of {args.repeats})", flush=True)
    doc = {
        "benchmark": "bench_fasttime",
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                    "loadavg_1min": os.getloadavg()[0]},
        "repeats": args.repeats,
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

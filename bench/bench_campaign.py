"""Campaign pass rates (issue 11 item 5): >= 1,000 seeded scenes per family through ``uavf campaign``'s runner.

Every family's scenes are drawn, flown in fast time (link model unless ``--ideal-link``), scored and summarised
exactly as ``uavf campaign all --scenes N --seed S`` does; the pass rates per family (all scenes, scenes with a
solution, scenes without one), the failures by kind and the CPU cost per scene go to
``bench/results/campaign.json`` (the summary's scene list is left out; ``--out DIR`` keeps the whole campaign
directory too).  The full run (6 x 1,000 scenes at a few CPU seconds each) takes hours on one core: run it on
all cores or on a cluster (``--scheduler tcp://HOST:8786``).

Usage: ``python bench/bench_campaign.py [--scenes 1000] [--seed 0] [--workers K] [--scheduler ADDR]
[--ideal-link] [--family F ...] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl_scenarios.campaign.families import FAMILIES  # noqa: E402
from sitl_scenarios.campaign.runner import jobs, run_campaign, summarize, write_campaign  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=1000, help="scenes per family [1000]")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed [0]")
    ap.add_argument("--workers", type=int, default=None, help="local processes [all cores]")
    ap.add_argument("--scheduler", default=None, help="dask.distributed scheduler address (tcp://HOST:8786)")
    ap.add_argument("--ideal-link", action="store_true", help="fly without the link model")
    ap.add_argument("--family", action="append", choices=FAMILIES, default=None, help="family (repeatable) [all]")
    ap.add_argument("--results", type=Path, default=ROOT / "bench" / "results" / "campaign.json", help="JSON output [path]")
    ap.add_argument("--out", type=Path, default=None, help="also write the campaign directory here")
    args = ap.parse_args()
    fams = args.family or list(FAMILIES)
    job_list = jobs(fams, args.scenes, args.seed)
    commit = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()  # the code the scenes fly, taken before they fly
    t0 = time.monotonic()
    records = run_campaign(job_list, workers=args.workers, scheduler=args.scheduler, ideal_link=args.ideal_link)
    wall_s = time.monotonic() - t0
    command = {"family": fams, "scenes": args.scenes, "seed": args.seed, "ideal_link": args.ideal_link,
               "duration_s": None, "vehicle_model": "double-integrator", "mpc_profile": "mission"}
    summary = summarize(records, command)
    cpu: dict[str, list[float]] = {f: [r["cpu_s"] for r in records if r["family"] == f] for f in fams}
    if args.out is not None:
        write_campaign(args.out, summary, records, plots=True, timing={"wall_time_s": wall_s})
    out: dict[str, Any] = {
        "commit": commit,
        "machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine()},
        "command": command,
        "workers": args.scheduler or args.workers or "all cores",
        "wall_time_s": round(wall_s, 1),
        "total": summary["total"],
        "families": {f: s | {"cpu_s_median": round(statistics.median(cpu[f]), 3),
                             "cpu_s_total": round(sum(cpu[f]), 1)} for f, s in summary["families"].items()},
    }
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(f"{'family':<10} {'scenes':>6} {'pass':>7} {'pass|sol':>8} {'pass|none':>9} {'entered':>7} {'sep<min':>7} "
          f"{'err':>4} {'cpu s/scene':>11}")
    for f, s in out["families"].items():
        k = s["failures_by_kind"]

        def pct(x: float | None) -> str:
            return "-" if x is None else f"{x:.1%}"
        print(f"{f:<10} {s['scenes']:>6} {pct(s['pass_rate']):>7} {pct(s['pass_rate_solvable']):>8} "
              f"{pct(s['pass_rate_unsolvable']):>9} {k['obstacle_entered']:>7} {k['separation']:>7} {k['error']:>4} "
              f"{s['cpu_s_median']:>11.2f}")
    print(f"{len(records)} scenes in {wall_s:.0f} s; wrote {args.results}")


if __name__ == "__main__":
    main()

"""``uavf report``: rebuild ``docs/results.md`` and its figures from code (the paper side by side with ours)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str) -> None:
    from sitl_scenarios.results.build import default_out_dir
    from sitl_scenarios.results.cases import CASES

    p = sub.add_parser(
        name, help=help_text,
        description=(
            "Fly the paper's cases in fast time (the same scenario files as uavf sim and uavf run), measure the "
            "planners (computation time against the number of obstacles, optimality against Dijkstra), and write "
            "OUT/results.md with its figures and each case's metrics.json in OUT/results/. The previous document "
            "is replaced only when the new one is complete. Cases: " + ", ".join(c.key for c in CASES) + "."),
    )
    p.add_argument("--out", type=Path, default=default_out_dir(), metavar="DIR",
                   help="where results.md and results/ go (default: the checkout's docs/)")
    p.add_argument("--only", metavar="CASE,CASE", help="fly only these cases (comma-separated; the document shows what ran)")
    p.add_argument("--quick", action="store_true", help="fewer planner scenes and sizes (a reduced run, marked as such)")
    p.add_argument("--no-planning", action="store_true", help="skip the planner statistics (Fig. 16, optimality)")
    p.add_argument("--no-runs", action="store_true",
                   help="skip the uavf run flights (real processes, built-in vehicles; about 2 minutes)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the links and the random scenes [0]")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sitl_scenarios.extras import require
    from sitl_scenarios.results.build import ReportOptions, build_report

    require("matplotlib", "sim", "uavf report's figures")
    only = None if args.only is None else [k.strip() for k in args.only.split(",") if k.strip()]
    words = ["uavf report"] + (["--quick"] if args.quick else []) + ([f"--only {args.only}"] if args.only else []) + \
        (["--no-planning"] if args.no_planning else []) + (["--no-runs"] if args.no_runs else []) + \
        ([f"--seed {args.seed}"] if args.seed else [])
    opts = ReportOptions(out_dir=args.out, only=only, quick=args.quick, seed=args.seed, planning=not args.no_planning,
                         runs=not args.no_runs, command=" ".join(words))
    bar: Any = None
    if not args.quiet and sys.stderr.isatty():
        from sitl_scenarios.extras import available

        if available("tqdm"):
            from tqdm import tqdm

            bar = tqdm(total=len(only) if only else None, unit="case", file=sys.stderr, leave=False)

    def progress(what: str, done: int, total: int) -> None:
        if bar is not None:
            bar.total = total + 1
            bar.n = done
            bar.set_description(what)
            bar.refresh()

    def log(line: str) -> None:
        if not args.quiet:
            (bar.write if bar is not None else print)(line)

    try:
        results = build_report(opts, log=log, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    failed = [k for k, m in results["cases"].items() if not m["passed"]]
    if not args.quiet:
        print(f"wrote {args.out / 'results.md'} ({len(results['cases'])} cases, {results['meta']['wall_time_s']:.0f} s)"
              + (f"; cases failing their criteria (shown as such): {', '.join(failed)}" if failed else ""))
    return 0

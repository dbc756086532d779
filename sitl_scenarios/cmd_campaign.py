"""``uavf campaign FAMILY --scenes N --seed S --out DIR``: seeded random safety campaigns (docs/campaign.md)."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["register", "run", "HELP"]

HELP = "seeded random safety campaign: many scenes of a family flown in fast time and scored"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str) -> None:
    from sitl_scenarios.campaign.families import FAMILIES

    p = sub.add_parser(
        name,
        help=HELP if help_text == name else help_text,
        description=(
            "Draw N random scenes of a family (a pure function of family, seed and index), fly each in fast time "
            "through the whole stack (as uavf sim does) and score it: clearance to every raw obstacle against its "
            "buffer, minimum separation against separation_min_m, limits, MPC fallbacks, formation and regroup "
            "times, and whether a solution existed (an oracle per family). Writes DIR/summary.json, "
            "DIR/timing.json, DIR/plots/*.png and DIR/failing/<family>-<seed>.yaml (uavf sim reproduces each). "
            f"Families: {', '.join(FAMILIES)}, or all. Exit status: 0 when every scene passes, 1 when one fails, "
            "2 for bad input."
        ),
    )
    p.add_argument("family", help=f"scene family: {', '.join(FAMILIES)} or all")
    p.add_argument("--scenes", type=int, required=True, metavar="N", help="scenes per family")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="campaign seed [0]")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="campaign directory: created, empty, or an earlier campaign (its files are replaced)")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="local worker processes [all cores]; 1 flies in this process")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="send the scenes to a running dask.distributed scheduler instead (needs the campaign extra)")
    p.add_argument("--duration-s", type=float, default=None, metavar="T",
                   help="every scene's flight duration, s [the family's, which lets the fleet pass the obstacles]")
    p.add_argument("--ideal-link", action="store_true", help="fly without the link model (faster; as uavf sim --ideal-link)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG histograms")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")
    p.set_defaults(func=run)


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def run(args: argparse.Namespace) -> int:
    from sitl_scenarios.campaign.runner import check_out_dir, jobs, run_campaign, summarize, write_campaign
    from sitl_scenarios.extras import available, require

    job_list = jobs([args.family], args.scenes, args.seed)  # CampaignError (exit 2) for bad input
    if not args.no_plots:
        require("matplotlib", "sim", "uavf campaign's PNG histograms", "--no-plots")
    if args.scheduler is not None:
        require("distributed", "campaign", "uavf campaign --scheduler")
    check_out_dir(args.out)
    show = not args.quiet and sys.stderr.isatty() and available("tqdm")
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(job_list), unit="scene", desc=f"campaign {args.family}", file=sys.stderr, leave=False)
    commit = _commit()  # the code the scenes fly (before: other work may commit meanwhile)
    t0 = time.monotonic()
    try:
        records = run_campaign(job_list, workers=args.workers, scheduler=args.scheduler, ideal_link=args.ideal_link,
                               duration_s=args.duration_s, progress=bar.update if bar else None)
    finally:
        if bar is not None:
            bar.close()
    wall_s = time.monotonic() - t0
    command = {"family": args.family, "scenes": args.scenes, "seed": args.seed, "ideal_link": bool(args.ideal_link),
               "duration_s": args.duration_s, "vehicle_model": "double-integrator", "mpc_profile": "mission"}
    summary = summarize(records, command)
    cpu = [r["cpu_s"] for r in records]
    timing = {"wall_time_s": round(wall_s, 3), "cpu_s_total": round(sum(cpu), 3), "scenes": len(records),
              "workers": "dask " + args.scheduler if args.scheduler else (args.workers or "all cores"),
              "commit": commit, "cpu_s": {r["name"]: r["cpu_s"] for r in records}}
    write_campaign(args.out, summary, records, plots=not args.no_plots, timing=timing)
    if not args.quiet:
        print(f"{'family':<10} {'scenes':>6} {'pass':>6} {'solvable':>8} {'pass|sol':>8} {'entered':>7} {'sep<min':>7} "
              f"{'errors':>6}")
        for fam, s in list(summary["families"].items()) + [("total", summary["total"])]:
            k = s["failures_by_kind"]
            ps = "-" if s["pass_rate_solvable"] is None else f"{s['pass_rate_solvable']:.0%}"
            print(f"{fam:<10} {s['scenes']:>6} {s['pass_rate']:>6.0%} {s['solvable']:>8} {ps:>8} "
                  f"{k['obstacle_entered']:>7} {k['separation']:>7} {k['error']:>6}")
        print(f"{len(records)} scenes in {wall_s:.0f} s ({sum(cpu):.0f} CPU s); report: {args.out}")
    return 0 if summary["total"]["passed"] == summary["total"]["scenes"] else 1

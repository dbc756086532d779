"""``uavf run SCENARIO.yaml --out DIR``: fly a scenario in real time, every part a separate OS process."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str) -> argparse.ArgumentParser:
    """Add the ``run`` sub-command to ``sub`` and return its parser."""
    p: argparse.ArgumentParser = sub.add_parser(
        name,
        help=help_text,
        description=(
            "Fly a scenario in real time: one vehicle per UAV (built-in `uavf vehicle` by default, or external "
            "PX4/ArduPilot SITL with --autopilot), one onboard process per UAV through the MAVLink adapter, the "
            "ground station and the simulated serial links, each a separate OS process. Writes the `uavf sim` "
            "report (metrics.json, trajectory.csv, PNG plots, timing.json) plus tlogs/ and logs/ into DIR. "
            "Exit status: 0 when the scenario's criteria pass, 1 when one fails or a part fails "
            "(unreachable autopilot, refused arm/mode, wrong vehicle, crashed process), 2 for bad input, "
            "130 when interrupted. See docs/runner.md."
        ),
    )
    p.add_argument("scenario", type=Path, help="scenario YAML file (docs/scenarios.md; optional runner: section, docs/runner.md)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="report directory (required to fly): created, or empty, or an earlier report (replaced, only "
                        "the files its manifest lists); anything else is refused before anything starts")
    p.add_argument("--duration-s", type=float, metavar="S",
                   help="flight time after the mission start, s (default: the scenario's duration_s)")
    p.add_argument("--personality", choices=("px4", "ardupilot"),
                   help="built-in vehicle personality (default: runner.personality or px4)")
    p.add_argument("--airframe", choices=("multicopter", "fixedwing"),
                   help="built-in vehicle airframe (default: runner.airframe or fixedwing)")
    p.add_argument("--autopilot", dest="autopilots", action="append", default=[], metavar="ADDRESS",
                   help="external autopilot of the next UAV (repeat once per UAV, in vehicles order), "
                        "e.g. tcp:127.0.0.1:5760 or udpin:0.0.0.0:14540")
    p.add_argument("--profile", choices=("px4-copter", "px4-plane", "ardupilot-copter", "ardupilot-plane",
                                         "ardupilot-plane-airspeed", "mavsdk-px4"),
                   help="adapter profile (default: from personality and airframe)")
    p.add_argument("--sitl", type=Path, metavar="BINARY",
                   help="launch one real SITL instance per UAV, home at its start position, each in its own working "
                        "directory under DIR/sitl: an ArduPilot build/sitl/bin/arducopter or arduplane, or PX4's "
                        "build/px4_sitl_sih/bin/px4 (docs/sitl.md); the profile follows from the binary")
    p.add_argument("--sitl-params", dest="sitl_params", action="append", default=[], type=Path, metavar="FILE",
                   help="ArduPilot with --sitl: an extra parameter file (NAME VALUE lines) after the tree's defaults")
    p.add_argument("--startup-timeout-s", type=float, default=120.0, metavar="S", help="time allowed until the mission starts, s")
    p.add_argument("--connect-timeout-s", type=float, default=None, metavar="S",
                   help="per autopilot: TCP connect budget and HEARTBEAT/EKF-origin wait, s [10; 90 with --sitl: "
                        "ArduPilot sets its EKF origin about 20 s after boot]")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K",
                   help="fly K times faster than real time (built-in vehicles, links, ground station and onboard programs "
                        "on a K times faster clock, as ArduPilot SITL's --speedup) [1]")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no summary and no progress line")
    p.add_argument("--console", action="store_true",
                   help="run `uavf console` on this terminal, attached to the run's ground station (needs the console extra); "
                        "without it a terminal shows a live progress line, anything else a status line every 10 s")
    p.add_argument("--print-homes", action="store_true",
                   help="start nothing: print each UAV's SITL home (its start position converted about the runner's "
                        "origin: lat, lon, alt, heading), the SITL command per instance for --profile (ArduPilot "
                        "--home, PX4 SIH PX4_HOME_*), each in its own working directory, and the matching uavf run line")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the scenario; print the verdicts; return the exit status."""
    from onboard.errors import ConfigError
    from sitl_scenarios.extras import require
    from sitl_scenarios.report import check_out_dir
    from sitl_scenarios.runner import RunOptions, ScenarioRun, homes_text
    from sitl_scenarios.sitl_launch import SitlSettings

    sitl = None
    if args.sitl is not None:
        sitl = SitlSettings(args.sitl, tuple(args.sitl_params))
    elif args.sitl_params:
        raise ConfigError("--sitl-params", "", "only with --sitl")
    connect_timeout_s = args.connect_timeout_s if args.connect_timeout_s is not None else (90.0 if sitl else 10.0)

    if args.print_homes:
        runner = ScenarioRun(RunOptions(scenario=args.scenario, out=Path("."), personality=args.personality,
                                        airframe=args.airframe, profile=args.profile, sitl=sitl))
        sys.stdout.write(homes_text(runner.scenario, runner.profile, str(args.scenario)))
        return 0
    if args.out is None:
        raise ConfigError("--out", "", "the report directory is required (or --print-homes to print the SITL homes)")
    if not args.no_plots:
        require("matplotlib", "sim", "uavf run's PNG plots", "--no-plots")

    opts = RunOptions(
        scenario=args.scenario, out=args.out, duration_s=args.duration_s, personality=args.personality,
        airframe=args.airframe, autopilots=tuple(args.autopilots), profile=args.profile,
        startup_timeout_s=args.startup_timeout_s, connect_timeout_s=connect_timeout_s, plots=not args.no_plots,
        speedup=args.speedup, progress=not args.quiet, console=args.console, sitl=sitl,
    )
    runner = ScenarioRun(opts)  # the scenario and options first (exit 2), then --out, before anything starts
    check_out_dir(args.out)
    if not args.quiet:
        where = (", ".join(runner.external) if runner.external else f"{args.sitl} SITL x {runner.scenario.n_vehicles}"
                 if sitl else f"built-in {runner.personality} {runner.airframe} vehicles")
        print(f"{runner.scenario.name}: {runner.scenario.n_vehicles} UAVs, {runner.duration_s:.0f} s flight, "
              f"profile {runner.profile}, {where}", file=sys.stderr, flush=True)
    status = runner.run()
    if not args.quiet:
        m = runner.metrics
        f = m.get("formation") or {}
        if f.get("formed"):
            print(f"formed at t = {f['formed_time_s']:.1f} s; RMS error after forming {f['rms_error_after_formed_m']:.3f} m")
        print(f"minimum separation {m['separation']['min_m']:.1f} m")
        for v in runner.verdicts:
            print(f"  [{'PASS' if v.passed else 'FAIL'}] {v.name}: {v.detail}")
        print(f"report: {args.out}")
    return status

"""``uavf sim SCENARIO.yaml --out DIR``: fast-time closed-loop simulation and its report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str) -> None:
    p = sub.add_parser(
        name,
        help=help_text,
        description=(
            "Fly a scenario in fast time (simulated clock, deterministic for a seed) with the whole "
            "stack: one autonomy core per UAV and the ground core, exchanging signed MAVLink frames "
            "over a model of each 115.2 kb/s link (the scenario's link section: rate, latency, loss, "
            "bit errors, outages), against vehicle models (the MPC's double integrator, or the "
            "built-in fixed-wing dynamics behind the adapter's attitude conversion); write "
            "DIR/metrics.json, DIR/trajectory.csv and PNG plots. Exit status: 0 when the "
            "scenario's pass criteria hold, 1 when one fails, 2 for bad input."
        ),
    )
    p.add_argument("scenario", type=Path, help="scenario YAML file (see docs/scenarios.md)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="report directory: created, or empty, or an earlier report (replaced, only the files its "
                        "manifest lists); anything else is refused")
    p.add_argument("--vehicle-model", choices=("double-integrator", "fixedwing"), default="double-integrator",
                   help="vehicle dynamics: the MPC's own model (default), or the built-in fixed-wing (bank-angle lag, "
                        "airspeed limits) commanded through the adapter's bank/pitch/thrust conversion, "
                        "as `uavf run` flies it (2-D)")
    p.add_argument("--ideal-link", action="store_true",
                   help="no link model: bytes arrive at once and every UAV sees the exact fleet state of each cycle (studies)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the link impairments and the signing key [0]")
    p.add_argument("--mpc-profile", choices=("mission", "486"), default="mission",
                   help="onboard MPC profile every UAV flies (486: the PC-104 486 budget, docs/processes.md)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots (faster)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from onboard.mission.schema import read_scenario_document
    from sitl_scenarios.extras import available, require
    from sitl_scenarios.fasttime.simulator import simulate
    from sitl_scenarios.metrics import compute_metrics, judge
    from sitl_scenarios.report import check_out_dir, write_report

    if not args.no_plots:
        require("matplotlib", "sim", "uavf sim's PNG plots", "--no-plots")
    from sitl_scenarios.runner import load_run_scenario

    # the same files as uavf run: its runner: section is validated, then ignored here (said once)
    scenario, _, doc = load_run_scenario(args.scenario)
    if len(doc) < len(read_scenario_document(args.scenario)):  # it had a runner: section
        print(f"uavf sim: note: {args.scenario}: the runner: section is for uavf run; uavf sim ignores it", file=sys.stderr)
    if args.vehicle_model == "fixedwing" and scenario.dimension != 2:
        from onboard.errors import ConfigError

        raise ConfigError(str(args.scenario), "dimension", "--vehicle-model fixedwing flies 2-D scenarios only")
    check_out_dir(args.out)  # writable and ours before simulating (exit 2 otherwise)
    show = not args.quiet and sys.stderr.isatty() and available("tqdm")
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=scenario.steps, unit="step", desc=scenario.name, file=sys.stderr, leave=False)
    try:
        result = simulate(scenario, progress=bar.update if bar else None, vehicle_model=args.vehicle_model,
                          ideal_link=args.ideal_link, seed=args.seed, mpc_profile=args.mpc_profile)
    finally:
        if bar is not None:
            bar.close()
    metrics = compute_metrics(scenario, result)
    verdicts = judge(scenario, metrics)
    metrics["vehicle_model"] = args.vehicle_model
    metrics["link_model"] = "ideal" if args.ideal_link else {
        "baud": scenario.link.baud, "latency_s": scenario.link.latency_s, "loss_prob": scenario.link.loss_prob,
        "ber": scenario.link.ber, "seed": args.seed, "startup_s": result.startup_s, "uavs": result.link}
    metrics["mpc_profile"] = args.mpc_profile
    write_report(args.out, scenario, result, metrics, plots=not args.no_plots, extra_json={"timing.json": {
        "wall_time_s": result.wall_time_s,
        "simulated_s": float(result.t_s[-1]),
        "real_time_factor": float(result.t_s[-1] / max(result.wall_time_s, 1e-9)),
    }})
    if not args.quiet:
        f = metrics["formation"] or {"formed": None}
        if f["formed"] is None:
            pass
        elif f["formed"]:
            print(f"formed at t = {f['formed_time_s']:.1f} s, x = {f['formed_x_m']:.0f} m; "
                  f"RMS error after forming {f['rms_error_after_formed_m']:.3f} m")
        else:
            print("formation never settled below 1 m")
        if f.get("danger_phases"):
            print(f"danger mode at t = {f['break_time_s']:.1f} s, x = {f['break_x_m']:.0f} m (formation breaks); "
                  + (f"regrouped at t = {f['regroup_time_s']:.1f} s, x = {f['regroup_x_m']:.0f} m"
                     if f.get("regrouped") else "not regrouped"))
        for c in metrics["collision_avoidance"]:
            print(f"t = {c['t_s']:.1f} s: UAV {c['yielding_uav']} yields to UAV {c['avoided_uav']} (collision course)")
        for o in metrics["obstacles"]:
            seen = f", seen at x = {o['detected_x_m']:.0f} m" if o.get("detected_x_m") is not None else ""
            inside = " INSIDE BUFFER" if o["inside_buffer"] else ""
            print(f"obstacle {o['id']}: closest {o['min_distance_m']:.1f} m{inside}{seen}")
        print(f"minimum separation {metrics['separation']['min_m']:.1f} m")
        print(f"simulated {result.t_s[-1]:.0f} s in {result.wall_time_s:.2f} s "
              f"({result.t_s[-1] / max(result.wall_time_s, 1e-9):.0f}x real time)")
        for v in verdicts:
            print(f"  [{'PASS' if v.passed else 'FAIL'}] {v.name}: {v.detail}")
        print(f"report: {args.out}")
    return 0 if metrics["passed"] else 1

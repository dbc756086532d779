"""``uavf identify``: fly acceleration steps on one autopilot, record them, fit the built-in multicopter to them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["register", "run"]

MULTICOPTER_PROFILES = ("ardupilot-copter", "px4-copter")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str) -> argparse.ArgumentParser:
    """Add the ``identify`` sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        name, help=help_text,
        description=(
            "Take off on one autopilot (an address, or a real SITL binary launched here), set the profile's parameters "
            "for the given limits, fly the identification steps through the MAVLink adapter (east, north, a fast "
            "doublet) and write DIR/recording.json (commands, setpoints, measured state), DIR/vehicle.tlog and "
            "DIR/identified.json: the built-in multicopter's delay, lag, jerk limit and gains fitted to the recording, "
            "with the RMS velocity error before and after. --fit RECORDING refits a recording without flying. "
            "Multicopter profiles only. See docs/sitl.md."),
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--autopilot", metavar="ADDRESS", help="the autopilot, e.g. tcp:127.0.0.1:5760 or udpin:0.0.0.0:14540")
    src.add_argument("--sitl", type=Path, metavar="BINARY", help="launch this ArduPilot / PX4 SIH binary (one instance)")
    src.add_argument("--fit", type=Path, metavar="RECORDING", help="fit an existing recording.json (no flight)")
    p.add_argument("--profile", choices=MULTICOPTER_PROFILES, help="adapter profile (default: from --sitl's binary)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--accel-m-s2", type=float, default=2.5, help="step acceleration = the limit the parameters are set for")
    p.add_argument("--speed-max-m-s", type=float, default=8.0, help="speed limit the parameters are set for")
    p.add_argument("--altitude-m", type=float, default=10.0, help="take-off height")
    p.add_argument("--keep-params", action="store_true",
                   help="do not set the profile's parameters (fly the autopilot's own, e.g. its defaults); they are "
                        "recorded either way")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Fly (or read), fit, write; print the fit."""
    from onboard.errors import ConfigError
    from sitl_scenarios.identify.fit import extrapolates, fit
    from sitl_scenarios.identify.record import read_recording, write_recording

    if not (0.2 <= args.accel_m_s2 <= 10.0) or not (1.0 <= args.speed_max_m_s <= 40.0) or not (2.0 <= args.altitude_m <= 100.0):
        raise ConfigError("uavf identify", "--accel-m-s2/--speed-max-m-s/--altitude-m",
                          "expected 0.2..10 m/s^2, 1..40 m/s and 2..100 m")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "exists and is not a directory")
    if args.fit is not None:
        try:
            rec = read_recording(args.fit)
        except ValueError as exc:
            raise ConfigError("--fit", str(args.fit), str(exc)) from None
        out.mkdir(parents=True, exist_ok=True)
    else:
        rec = _fly(args, out)
        write_recording(rec, out / "recording.json")
    result = fit(rec)
    doc = {"profile": rec["profile"], "recording": str(args.fit or out / "recording.json"),
           "provenance": rec.get("provenance", {}), "autopilot_params": rec.get("params", {}),
           "extrapolate_setpoint": extrapolates(rec), **result.as_dict()}
    (out / "identified.json").write_text(json.dumps(doc, indent=2) + "\n")
    p = result.params
    print(f"{rec['profile']}: delay {p.delay_s:.3f} s, lag {p.tau_s:.3f} s, jerk {p.jerk_max_m_s3:.2f} m/s^3, "
          f"kp {p.kp_1_s:.2f} 1/s, kv {p.kv_1_s:.2f} 1/s (accel limit {result.accel_max_m_s2:g} m/s^2); RMS velocity "
          f"error {result.rms_default_m_s:.3f} m/s with the built-in defaults, {result.rms_fitted_m_s:.3f} m/s fitted")
    print(f"wrote {out / 'identified.json'}")
    return 0


def _fly(args: argparse.Namespace, out: Path) -> dict:  # type: ignore[type-arg]
    from onboard.autopilot import connect
    from onboard.autopilot.adapter import LinkSettings
    from onboard.autopilot.reference import ReferenceLimits
    from onboard.errors import ConfigError
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.identify.program import step_program
    from sitl_scenarios.identify.record import RecordSettings, record_steps
    from sitl_scenarios.sitl_launch import SitlFleet, SitlSettings, profile_for_sitl

    out.mkdir(parents=True, exist_ok=True)
    fleet = None
    address = args.autopilot
    profile = args.profile
    if args.sitl is not None:
        settings = SitlSettings(args.sitl)
        if settings.kind == "arduplane":
            raise ConfigError("--sitl", str(args.sitl), "identify flies multicopters only (arducopter or px4)")
        profile = profile or profile_for_sitl(settings.kind, "multicopter")
        fleet = SitlFleet(settings, out / "sitl")
        address = fleet.start([(DEFAULT_ORIGIN.lat_deg, DEFAULT_ORIGIN.lon_deg, DEFAULT_ORIGIN.alt_m, 90.0)])[0]
    if profile is None:
        raise ConfigError("--profile", "", f"required with --autopilot: one of {MULTICOPTER_PROFILES}")
    try:
        link = connect(address, profile, origin=DEFAULT_ORIGIN, name="uav1", target_system=1, connect_timeout_s=60.0,
                       settings=LinkSettings(tlog_path=out / "vehicle.tlog",
                                             limits=ReferenceLimits.for_mission(args.speed_max_m_s, args.accel_m_s2)))
        try:
            print(f"identify: {profile} at {address}: waiting for the autopilot, then take-off and steps", file=sys.stderr)
            rec = record_steps(link, step_program(args.accel_m_s2),
                               RecordSettings(args.altitude_m, args.speed_max_m_s, args.accel_m_s2,
                                              set_params=not args.keep_params))
        finally:
            link.close()
    finally:
        if fleet is not None:
            fleet.stop()
    rec["provenance"]["source"] = str(args.sitl.name if args.sitl is not None else address)
    return rec

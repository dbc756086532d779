"""``uavf vehicle``: run one built-in MAVLink vehicle (PX4 or ArduPilot personality).

Also the body of ``python -m sitl_scenarios.builtin_vehicle``.  Prints one line
``uavf vehicle: ready ...`` on stdout once its socket is bound (the launcher waits for it).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys

from onboard.autopilot.frames import GeoOrigin
from onboard.errors import ConfigError
from onboard.ports import Clock, MonotonicClock, ScaledClock
from sitl_scenarios.builtin_vehicle.config import DEFAULT_ORIGIN, VehicleConfig
from sitl_scenarios.builtin_vehicle.dynamics import fixedwing_limits_for
from sitl_scenarios.builtin_vehicle.identified import apply_identified

__all__ = ["register", "add_arguments", "config_from_args", "run", "speedup_clock", "READY_TAG", "MAX_SPEEDUP"]

READY_TAG = "uavf vehicle: ready"

#: Largest accepted ``--speedup``.
MAX_SPEEDUP = 100.0


def speedup_clock(speedup: float) -> Clock:
    """The vehicle's clock for ``--speedup``: real time at 1, else a :class:`ScaledClock`.

    Raises
    ------
    ConfigError: ``speedup`` is not a finite number in (0, :data:`MAX_SPEEDUP`] (exit status 2).
    """
    if not (math.isfinite(speedup) and 0.0 < speedup <= MAX_SPEEDUP):
        raise ConfigError("--speedup", "", f"expected a finite number K with 0 < K <= {MAX_SPEEDUP:g}, got {speedup}")
    return MonotonicClock() if speedup == 1.0 else ScaledClock(speedup)


def _triple(text: str) -> tuple[float, float, float]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        a, b, c = (float(p) for p in parts)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from exc
    return a, b, c


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the vehicle options (every one with its unit) to ``p``."""
    p.add_argument("--instance", "-I", type=int, default=0,
                   help="instance index i (ports 14540+i / 5760+10*i, sysid i+1) [count]")
    p.add_argument("--personality", choices=("px4", "ardupilot"), default="px4", help="autopilot personality [name]")
    p.add_argument("--airframe", choices=("multicopter", "fixedwing"), default="multicopter", help="dynamics model [name]")
    p.add_argument("--sysid", type=int, default=0, help="MAVLink system id, 1..255; 0 = instance+1 [id]")
    p.add_argument("--port", type=int, default=0,
                   help="PX4: UDP port it sends to (default 14540+i); ArduPilot: TCP server port (default 5760+10*i) [port]")
    p.add_argument("--local-port", type=int, default=0, help="PX4 only: UDP port it binds (default port+40, i.e. 14580+i) [port]")
    p.add_argument("--host", default="127.0.0.1", help="address to bind / send to [IPv4 address]")
    p.add_argument("--origin", type=_triple, default=(DEFAULT_ORIGIN.lat_deg, DEFAULT_ORIGIN.lon_deg, DEFAULT_ORIGIN.alt_m),
                   help="scenario origin LAT,LON,ALT [deg,deg,m AMSL]")
    p.add_argument("--start", type=_triple, default=(0.0, 0.0, 0.0),
                   help="start position E,N,U in the scenario frame; U>0 starts airborne and armed [m,m,m]")
    p.add_argument("--start-vel", type=_triple, default=(0.0, 0.0, 0.0),
                   help="start velocity E,N,U in the scenario frame [m/s,m/s,m/s]")
    p.add_argument("--prearm-delay", type=float, default=2.0,
                   help="arming fails for this long after the clock starts (real ArduPilot SITL ~40) [s]")
    p.add_argument("--guided-timeout", type=float, default=3.0,
                   help="ArduCopter GUID_TIMEOUT for velocity/acceleration targets [s]")
    p.add_argument("--offboard-timeout", type=float, default=1.0, help="PX4 COM_OF_LOSS_T, offboard loss -> Hold [s]")
    p.add_argument("--physics-rate", type=float, default=50.0, help="physics rate [Hz]")
    p.add_argument("--telemetry-rate", type=float, default=10.0, help="position/attitude telemetry rate [Hz]")
    p.add_argument("--max-speed", type=float, default=12.0,
                   help="multicopter horizontal speed limit (WPNAV_SPEED / MPC_XY_VEL_MAX) [m/s]")
    p.add_argument("--max-accel", type=float, default=5.0, help="multicopter acceleration limit [m/s^2]")
    p.add_argument("--cruise-speed", type=float, default=20.0, help="fixed-wing trim airspeed [m/s]")
    p.add_argument("--stall-speed", type=float, default=11.0, help="fixed-wing stall speed [m/s]")
    p.add_argument("--no-identified", action="store_true",
                   help="multicopter: the generic model, not the dynamics fitted to real SITL recordings "
                        "(sitl_scenarios/builtin_vehicle/identified/) [flag]")
    p.add_argument("--max-airspeed", type=float, default=30.0,
                   help="fixed-wing highest airspeed (AIRSPEED_MAX / FW_AIRSPD_MAX) [m/s]")
    p.add_argument("--max-bank", type=float, default=45.0, help="fixed-wing bank limit [deg]")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="vehicle time runs K times faster than real time (physics, rates, timeouts, time_boot_ms), "
                        f"like ArduPilot SITL's --speedup; 0 < K <= {MAX_SPEEDUP:g} [ratio]")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this much vehicle time, i.e. wall time x speedup (default: run until SIGTERM) [s]")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="stop when the launching process dies (like ArduPilot SITL) [flag]")


def config_from_args(args: argparse.Namespace) -> VehicleConfig:
    """Build and validate a :class:`VehicleConfig` from parsed options."""
    cfg = VehicleConfig(
        instance=args.instance,
        personality=args.personality,
        airframe=args.airframe,
        sysid=args.sysid,
        port=args.port,
        local_port=args.local_port,
        host=args.host,
        origin=GeoOrigin(*args.origin),
        start_enu_m=args.start,
        start_vel_enu_m_s=args.start_vel,
        prearm_delay_s=args.prearm_delay,
        guided_timeout_s=args.guided_timeout,
        offboard_loss_timeout_s=args.offboard_timeout,
        physics_hz=args.physics_rate,
        telemetry_hz=args.telemetry_rate,
    )
    limits = (("max_speed", args.max_speed), ("max_accel", args.max_accel), ("cruise_speed", args.cruise_speed),
              ("stall_speed", args.stall_speed), ("max_airspeed", args.max_airspeed))
    for name, val in limits:
        if not (math.isfinite(val) and val > 0):
            raise ConfigError("uavf vehicle", name, f"expected a positive number, got {val}")
    cfg.multicopter.max_speed_xy_m_s = args.max_speed
    cfg.multicopter.max_accel_m_s2 = args.max_accel
    if not args.no_identified:
        cfg.multicopter = apply_identified(cfg.multicopter, args.personality, args.airframe)
    cfg.fixedwing = fixedwing_limits_for(args.cruise_speed, args.stall_speed, cfg.fixedwing)
    cfg.fixedwing.max_bank_rad = math.radians(args.max_bank)
    if not args.max_airspeed > cfg.fixedwing.cruise_speed_m_s:
        raise ConfigError("uavf vehicle", "max_airspeed", f"{args.max_airspeed} m/s must be above the cruise speed "
                          f"{cfg.fixedwing.cruise_speed_m_s} m/s")
    cfg.fixedwing.max_speed_m_s = args.max_airspeed
    return cfg


def run(args: argparse.Namespace) -> int:
    """Run one vehicle until SIGTERM/SIGINT (or ``--duration``); return the exit status."""
    from sitl_scenarios.builtin_vehicle.server import VehicleServer, install_signal_handlers

    clock = speedup_clock(args.speedup)
    cfg = config_from_args(args)
    try:
        server = VehicleServer(cfg, clock)
    except OSError as exc:
        from onboard.errors import LinkError

        raise LinkError(f"vehicle {cfg.instance} (sysid {cfg.sysid}): cannot open port {cfg.port}: {exc}") from exc
    if args.exit_with_parent:
        server.parent_pid = os.getppid()
    install_signal_handlers(server)
    transport = "udp" if cfg.personality == "px4" else "tcp"
    where = f"udpin:0.0.0.0:{cfg.port}" if transport == "udp" else f"tcp:{cfg.host}:{cfg.port}"
    print(f"{READY_TAG} instance={cfg.instance} sysid={cfg.sysid} {cfg.personality} {cfg.airframe} connect={where} "
          f"speedup={args.speedup:g}", flush=True)
    server.run(args.duration)
    return 0


def register(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_text: str
) -> argparse.ArgumentParser:
    """Add the ``vehicle`` sub-parser and set ``func=run``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        name, help=help_text, description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl_scenarios.builtin_vehicle`` entry point."""
    from onboard.errors import UavfError

    p = argparse.ArgumentParser(prog="python -m sitl_scenarios.builtin_vehicle", description=__doc__)
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output [count]")
    add_arguments(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except UavfError as exc:
        print(f"uavf vehicle: error: {exc}", file=sys.stderr)
        return exc.exit_status

"""``uavf onboard``: run the flight process of one UAV.

Example (simulation: ``uavf link`` printed the air-side pty of link 1)::

    uavf onboard --config deploy/onboard.example.yaml --serial-device /dev/pts/6 --system-id 1

Every option overrides the same key of the ``--config`` YAML file
(see ``deploy/onboard.example.yaml`` and ``docs/deploy.md``).  Exit status:
0 after a normal stop (SIGINT/SIGTERM or ``--duration``), 2 for a bad
configuration, key file or serial port at start (the full table:
``docs/processes.md``, "Exit status"; a serial port lost at run time is
reopened with back-off while the vehicle holds, never an exit).
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register", "run", "CONFIG_KEYS"]


def register(subparsers: Any, name: str, help_text: str) -> argparse.ArgumentParser:
    """Add the ``onboard`` sub-command to ``subparsers`` and return its parser."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        name, help=help_text, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--config", metavar="FILE", help="onboard settings YAML (keys as the options below, with _ for -)")
    p.add_argument("--serial-device", metavar="ADDRESS",
                   help="ground link: a serial port (/dev/ttyS0, /dev/ttyUSB0:57600, serial:/dev/ttyS0:115200), "
                        "a uavf link pty, udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, or tlog:FILE (replay a recorded "
                        "flight in fast time, deterministically)")
    p.add_argument("--baud", type=int, metavar="BIT_S", help="serial line rate, bit/s (default 115200)")
    p.add_argument("--system-id", type=int, metavar="ID",
                   help="this UAV's MAVLink system id = its vehicle id in the mission file")
    p.add_argument("--ground-system-id", type=int, metavar="ID", help="the ground station's system id (default 255)")
    p.add_argument("--mission-file", metavar="YAML", help="mission (scenario) file stored on board")
    p.add_argument("--key-file", metavar="FILE", help="32-byte ground-link signing key")
    p.add_argument("--autopilot", metavar="ADDRESS",
                   help="'direct' (in-process vehicle model) or an adapter address, e.g. udp:127.0.0.1:14540")
    p.add_argument("--autopilot-profile", metavar="NAME",
                   help="adapter profile: px4-copter, ardupilot-copter, ardupilot-plane, px4-plane, mavsdk-px4")
    p.add_argument("--autopilot-system-id", type=int, metavar="ID", help="autopilot system id (0: from its HEARTBEAT)")
    p.add_argument("--log-dir", metavar="DIR", help="directory for uav<ID>.tlog and uav<ID>_metrics.json")
    p.add_argument("--duration", dest="duration_s", type=float, metavar="S",
                   help="stop this many seconds after the mission start (0: never)")
    p.add_argument("--mpc-profile", metavar="NAME",
                   help="MPC settings: 'mission' (the mission file's controller.mpc) or '486' (horizon 8, octagons, "
                        "at most 15 QP "
                        "iterations: the PC-104 486 budget; see docs/processes.md)")
    p.add_argument("--takeoff-alt", dest="takeoff_alt_m", type=float, metavar="M",
                   help="bring-up: arm and take off to this height if the vehicle is on the ground (0: never; default)")
    p.add_argument("--vehicle-tlog", metavar="FILE", help="record the vehicle link (what the autopilot sent) as a .tlog")
    p.add_argument("--prestream", action="store_const", const=True, default=None,
                   help="fixed-wing: stream straight-and-level from the bring-up until the mission start")
    p.add_argument("--speedup", type=float, metavar="K",
                   help="run K times faster than real time (built-in vehicles and links started with the same --speedup)")
    p.add_argument("--simulate-sensor", dest="simulate_sensor", action=argparse.BooleanOptionalAction, default=None,
                   help="detect the mission file's pop-up obstacles within danger.sensor_range_m (simulation only; default off)")
    p.add_argument("--insecure-key", action="store_const", const=True, default=None,
                   help="accept an all-zero signing key and a key file readable by group or others (lab only)")
    p.set_defaults(func=run)
    return p


#: The options that override fields of the onboard config file (None: not given).
CONFIG_KEYS = ("serial_device", "baud", "system_id", "ground_system_id", "mission_file", "key_file", "autopilot",
               "autopilot_profile", "autopilot_system_id", "log_dir", "duration_s", "mpc_profile", "takeoff_alt_m",
               "vehicle_tlog", "prestream", "speedup", "simulate_sensor", "insecure_key")


def run(args: argparse.Namespace) -> int:
    """Build the process from the options and run it."""
    from onboard.program.process import OnboardProcess, load_onboard_config

    cfg = load_onboard_config(args.config, {k: getattr(args, k) for k in CONFIG_KEYS})
    return OnboardProcess(cfg).run()

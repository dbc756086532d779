"""``uavf gcs``: run the ground station.

A link is ``ADDRESS:SYSID``: a serial device (``/dev/ttyUSB0``, ``/dev/ttyUSB0:57600``,
``serial:/dev/ttyUSB0:115200``), ``udpin:HOST:PORT``, ``udpout:HOST:PORT`` or
``tcp:HOST:PORT``, then the UAV's system id (``docs/processes.md``).

Example (simulation: ``uavf link --links 4 --info-file links.json`` printed the ground ptys)::

    uavf gcs --config deploy/gcs.example.yaml \\
        --link /dev/pts/5:1 --link /dev/pts/7:2 --link /dev/pts/9:3 --link /dev/pts/11:4

Operator commands (with ``--command-port 14600 --command-token-file operator.token``;
every datagram starts with the token)::

    echo "$(cat operator.token) status" | nc -u -w1 127.0.0.1 14600

(plain ``echo status | nc -u -w1 127.0.0.1 14600`` only with ``--command-allow-unauthenticated``).

Options override the same keys of the ``--config`` YAML file
(``deploy/gcs.example.yaml``, ``docs/deploy.md``).  Exit status: 0 after a
normal stop, 1 if the mission did not start within ``--startup-timeout``,
2 for a bad configuration, key file or serial port at start (the full table:
``docs/processes.md``, "Exit status"; a serial port lost at run time is
reopened with back-off, never an exit).
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register", "run"]


def register(subparsers: Any, name: str, help_text: str) -> argparse.ArgumentParser:
    """Add the ``gcs`` sub-command to ``subparsers`` and return its parser."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        name, help=help_text, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--config", metavar="FILE", help="ground-station settings YAML (keys as the options below, with _ for -)")
    p.add_argument("--link", dest="links", action="append", metavar="ADDRESS:SYSID",
                   help="a UAV's ground link and system id, e.g. /dev/ttyUSB0:1, /dev/ttyUSB0:57600:1, "
                        "serial:/dev/ttyUSB0:115200:1, udpin:0.0.0.0:14551:1 (repeat per UAV; replaces the file's links)")
    p.add_argument("--baud", type=int, metavar="BIT_S", help="serial line rate, bit/s (default 115200)")
    p.add_argument("--system-id", type=int, metavar="ID", help="ground-station system id (default 255)")
    p.add_argument("--mission-file", metavar="YAML", help="mission (scenario) file: fleet, formation, known obstacles")
    p.add_argument("--key-file", metavar="FILE", help="32-byte ground-link signing key")
    p.add_argument("--log-dir", metavar="DIR", help="directory for gcs_link<ID>.tlog and gcs_metrics.json")
    p.add_argument("--journal", dest="journal_file", metavar="FILE",
                   help="map journal: versions issued, obstacles, versions applied; a restart continues from it "
                        "(default: LOG_DIR/gcs_journal.jsonl; a journal of another mission is refused)")
    p.add_argument("--command-port", type=int, metavar="PORT", help="UDP port on 127.0.0.1 for operator commands (0: none)")
    p.add_argument("--command-token-file", metavar="FILE",
                   help="operator shared secret (>= 16 characters, mode 0600); each command datagram is '<token> <command>'")
    p.add_argument("--command-allow-unauthenticated", action="store_const", const=True, default=None,
                   help="accept operator commands without the token (anyone on this machine can command the fleet)")
    p.add_argument("--insecure-key", action="store_const", const=True, default=None,
                   help="accept an all-zero signing key and key/token files readable by group or others (lab only)")
    p.add_argument("--no-auto-start", dest="auto_start", action="store_const", const=False,
                   help="wait for the operator's 'start' instead of starting when every UAV is ready")
    p.add_argument("--start-delay", dest="start_delay_s", type=float, metavar="S",
                   help="delay carried by the start command, s (default 0.5)")
    p.add_argument("--duration", dest="duration_s", type=float, metavar="S",
                   help="stop this many seconds after the start (0: never)")
    p.add_argument("--startup-timeout", dest="startup_timeout_s", type=float, metavar="S",
                   help="exit with status 1 if the mission has not started after this long, s (0: never)")
    p.add_argument("--speedup", type=float, metavar="K",
                   help="run the clock K times faster than real time, 0 < K <= 100 (default 1; as SITL's --speedup)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Build the ground station from the options and run it."""
    from groundstation.gcs import GroundStation, load_gcs_config

    keys = ("links", "baud", "system_id", "mission_file", "key_file", "log_dir", "journal_file", "command_port",
            "command_token_file",
            "command_allow_unauthenticated", "insecure_key", "auto_start", "start_delay_s", "duration_s",
            "startup_timeout_s", "speedup")
    cfg = load_gcs_config(args.config, {k: getattr(args, k) for k in keys})
    return GroundStation(cfg).run()

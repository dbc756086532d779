"""``uavf``: the project's one console command.

Each subcommand lives in its own module exposing ``register(subparsers)``,
which adds an argparse sub-parser and sets ``func(args) -> int`` on it.
Modules are imported lazily so that, e.g., ``uavf onboard`` never pays for
plotting libraries.  Project errors (:class:`onboard.errors.UavfError`) are
printed as one line, without a traceback, and set the exit status; an
unforeseen ``OSError`` is one line too, with exit status 1 (``-vv`` logs its
traceback).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from onboard.errors import UavfError

__all__ = ["main", "commands", "GROUP"]

#: Entry-point group of the subcommands.  Each package declares its own in
#: ``pyproject.toml`` (``[project.entry-points."uavf.commands"]``, value: the
#: module), so this module knows no package but its own and an install without
#: the simulator extras simply has fewer subcommands.
GROUP = "uavf.commands"
#: Display order; commands not listed here follow alphabetically.
ORDER = ("sim", "run", "campaign", "report", "plan", "vehicle", "link", "onboard", "gcs", "console")
#: One-line help of the known commands (a module's ``HELP`` overrides it).
HELP = {
    "sim": "fast-time simulation of a scenario: the real autonomy and ground cores over modelled links",
    "plan": "plan one obstacle-free path for a scenario and print it as JSON",
    "vehicle": "built-in MAVLink vehicle (PX4/ArduPilot personality) for SITL-style tests",
    "link": "simulated 115.2 kb/s serial links over pseudo-terminals",
    "onboard": "onboard flight process of one UAV (dual-mode control, GNN, MPC)",
    "gcs": "ground station: map, gains, neighbour relay, tlogs",
    "console": "operator console for a running ground station: fleet table, link gauges, live map, events, commands",
    "campaign": "seeded random scene families flown in fast time and scored (clearance, separation), failing seeds kept",
    "report": "rebuild docs/results.md and its figures: the paper's cases and numbers side by side with ours",
    "identify": "fly acceleration steps on an autopilot, record them, fit the built-in vehicle to them",
    "run": "fly a scenario in real time with vehicles, onboard processes, ground station and links as separate processes",
}


def commands() -> list[tuple[str, str, str]]:
    """(name, module, help) of every installed subcommand, in display order."""
    from importlib.metadata import entry_points

    found = {ep.name: ep.value for ep in entry_points(group=GROUP)}
    names = [n for n in ORDER if n in found] + sorted(set(found) - set(ORDER))
    return [(n, found[n], HELP.get(n, n)) for n in names]


def _build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavf",
        description="Cooperative UAV formation flight with obstacle/collision avoidance.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    # Only import the module of the command actually asked for (plus all on --help).
    wanted = next((a for a in argv if not a.startswith("-")), None)
    table = commands()
    for name, module, help_text in table:
        if wanted is None or wanted == name or wanted not in {n for n, _, _ in table}:
            mod = importlib.import_module(module)
            mod.register(sub, name, help_text)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``uavf``; returns the process exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = _build_parser(args_list)
    args = parser.parse_args(args_list)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except UavfError as exc:
        print(f"uavf {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except OSError as exc:  # an I/O failure no check foresaw (disk full, a file removed meanwhile): one line, not a traceback
        logging.getLogger(__name__).debug("uavf %s", args.command, exc_info=True)  # -vv shows the traceback
        where = f": {exc.filename}" if exc.filename else ""
        print(f"uavf {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"uavf {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

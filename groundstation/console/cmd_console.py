"""``uavf console``: watch and direct the formation from a terminal (attaches to a running ``uavf gcs``).

Interactive (a terminal): the textual UI (UAV table, link gauges, live map, event log, command line
with history and completion; needs ``pip install 'uav-formation[console]'``).  Without a terminal, or
with ``--cmd`` / ``--script``, the same commands run one after another and the exit status says how
they went::

    uavf console --gcs udp:127.0.0.1:14600 --token-file operator.token --cmd status
    uavf console --cmd "obstacle add rect 400 -20 440 20" --cmd "formation square 30" --yes
    uavf console --script commands.txt      # one command a line, '#' comments
    uavf console --watch 0 --out udp:127.0.0.1:14550   # headless: forward the fleet to QGroundControl

Exit status: 0 every command done (and acknowledged by every UAV it went to), 1 a command refused by
a UAV, not acknowledged, not confirmed, or the ground station unreachable, 2 bad input (unknown
command, wrong argument count, a value out of range: nothing is sent).
Fleet-wide commands (start, hold, resume, rtl, land, formation, speed, course, goal) ask for
confirmation; ``--yes`` confirms them in scripts.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any, TextIO

__all__ = ["register", "run", "run_lines", "watch"]


def register(subparsers: Any, name: str, help_text: str) -> argparse.ArgumentParser:
    """Add the ``console`` sub-command."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        name, help=help_text, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gcs", default="udp:127.0.0.1:14600", metavar="ADDRESS",
                   help="the ground station's operator port: udp:HOST:PORT, HOST:PORT or PORT (default udp:127.0.0.1:14600)")
    p.add_argument("--token-file", metavar="FILE", help="the operator token (uavf gcs --command-token-file)")
    p.add_argument("--insecure-key", action="store_true", help="accept a token file readable by group or others (lab only)")
    p.add_argument("--cmd", dest="cmds", action="append", default=[], metavar="COMMAND",
                   help="run this command and exit (repeatable; no terminal UI)")
    p.add_argument("--script", type=Path, metavar="FILE", help="run the commands of FILE (one a line, # comments) and exit")
    p.add_argument("--yes", action="store_true", help="confirm fleet-wide commands (scripts)")
    p.add_argument("--event-log", type=Path, metavar="FILE",
                   help="append every event to FILE, one JSON object a line (default: console_events.jsonl in the "
                        "terminal UI, none with --cmd/--script)")
    p.add_argument("--out", dest="outs", action="append", default=[], metavar="udp:HOST:PORT",
                   help="forward every UAV's telemetry (HEARTBEAT, GLOBAL_POSITION_INT) with its system id, as MAVProxy's "
                        "--out (repeatable; e.g. udp:127.0.0.1:14550 for QGroundControl)")
    p.add_argument("--watch", dest="watch_s", type=float, metavar="S",
                   help="no terminal UI: refresh at --rate-hz for S seconds (0: until interrupted), keeping the event log "
                        "and the --out forwarding; then exit 0 (1 if the ground station never answered)")
    p.add_argument("--rate-hz", type=float, default=4.0, metavar="HZ", help="refresh rate of the terminal UI (default 4)")
    p.add_argument("--attach-timeout", dest="attach_timeout_s", type=float, default=15.0, metavar="S",
                   help="with --cmd/--script: wait up to S seconds for the ground station to answer before the first "
                        "command (default 15; a ground station that is still starting answers late)")
    p.add_argument("--ack-timeout", dest="ack_timeout_s", type=float, default=3.0, metavar="S",
                   help="wait this long for the UAVs' acknowledgements, s (default 3)")
    p.set_defaults(func=run)
    return p


def attach(console: Any, timeout_s: float, retry_s: float = 0.5) -> bool:
    """Refresh until the ground station answers or ``timeout_s`` has passed; True once attached."""
    import time

    end = time.monotonic() + max(0.0, timeout_s)
    while not console.refresh():
        if time.monotonic() >= end:
            return False
        time.sleep(retry_s)
    return True


def run_lines(console: Any, lines: list[str], yes: bool, out: TextIO) -> int:
    """Run ``lines`` in order; print each reply; the worst status (0, 1, 2). Stops at ``quit``."""
    worst = 0
    for line in lines:
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        print(f"> {text}", file=out)
        reply = console.execute(text, (lambda q: True) if yes else None)
        for ln in reply.lines:
            print(ln, file=out)
        worst = max(worst, reply.status)
        if reply.quit:
            break
    return worst


def run(args: argparse.Namespace) -> int:
    """Build the console; run the commands (``--cmd``/``--script``) or the terminal UI."""
    from groundstation.console.client import UdpGroundClient, parse_gcs_address
    from groundstation.console.console import Console
    from groundstation.console.forward import parse_out_address
    from onboard.errors import ConfigError

    parse_gcs_address(args.gcs)  # ConfigError (exit 2) before anything else
    outs = [parse_out_address(o) for o in args.outs]
    if not (0.2 <= args.rate_hz <= 20):
        raise ConfigError("--rate-hz", "", f"expected 0.2..20 Hz, got {args.rate_hz:g}")
    lines: list[str] = list(args.cmds)
    if args.script is not None:
        try:
            lines += args.script.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(str(args.script), "", f"cannot read the script: {getattr(exc, 'strerror', None) or exc}") from None
    client = UdpGroundClient.open(args.gcs, args.token_file, args.insecure_key)
    interactive = not lines and sys.stdin.isatty() and sys.stdout.isatty()
    event_path = args.event_log or (Path("console_events.jsonl") if interactive else None)
    event_file = open(event_path, "a", encoding="utf-8") if event_path else None  # noqa: SIM115 - closed below
    try:
        console = Console(client, event_file=event_file, ack_timeout_s=args.ack_timeout_s)
        if outs:
            from groundstation.console.forward import ForwardModule

            fwd = ForwardModule(outs)
            console.modules.append(fwd)
            fwd.init(console)
        if args.watch_s is not None:
            return watch(console, args.watch_s, args.rate_hz)
        if not lines and not interactive:
            lines = sys.stdin.read().splitlines()
        if lines:
            if not (args.attach_timeout_s >= 0):
                raise ConfigError("--attach-timeout", "", f"expected S >= 0 s, got {args.attach_timeout_s:g}")
            attach(console, args.attach_timeout_s)  # unattached, each command says why it was not sent
            return run_lines(console, lines, args.yes, sys.stdout)
        return _tui(console, args.rate_hz)
    finally:
        client.close()
        if event_file is not None:
            event_file.close()


def watch(console: Any, duration_s: float, rate_hz: float) -> int:
    """Refresh for ``duration_s`` (0: forever) at ``rate_hz``; 0 if the ground station answered at least once."""
    import time

    if not (duration_s >= 0):
        from onboard.errors import ConfigError

        raise ConfigError("--watch", "", f"expected S >= 0 s, got {duration_s:g}")
    end = time.monotonic() + duration_s if duration_s > 0 else float("inf")
    answered = False
    while time.monotonic() < end:
        t0 = time.monotonic()
        console.tick()
        answered = answered or console.connected
        time.sleep(max(0.0, 1.0 / rate_hz - (time.monotonic() - t0)))
    return 0 if answered else 1


def _tui(console: Any, rate_hz: float) -> int:
    try:
        from groundstation.console.tui import ConsoleApp
    except ImportError as exc:
        from onboard.errors import ConfigError

        raise ConfigError("uavf console", "", f"the terminal UI needs textual ({exc.name}): "
                          "pip install 'uav-formation[console]', or use --cmd / --script") from None
    # log records must not be written over the screen: while the UI runs they go to the event log as "log"
    # events (and its file), and the terminal handlers are set aside
    root = logging.getLogger()
    saved = [h for h in root.handlers if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler)]
    handler = _EventLogHandler(console)
    for h in saved:
        root.removeHandler(h)
    root.addHandler(handler)
    try:
        app = ConsoleApp(console, rate_hz=rate_hz)
        app.run()
    finally:
        root.removeHandler(handler)
        for h in saved:
            root.addHandler(h)
    return 0


class _EventLogHandler(logging.Handler):
    """WARNING and above into the console's event log (the TUI shows it, the event file keeps it)."""

    def __init__(self, console: Any) -> None:
        super().__init__(logging.WARNING)
        self.console = console

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.console.emit("log", f"{record.levelname} {record.name}: {record.getMessage()}"[:200])
        except Exception:  # noqa: BLE001 - logging must never take the UI down
            self.handleError(record)

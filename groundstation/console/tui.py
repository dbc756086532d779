"""The console's terminal UI (textual): UAV table, link gauges, live map, event log, command line.

Everything shown comes from the :class:`~groundstation.console.console.Console` (its snapshot, map,
events and modules); the UI only draws it and feeds it lines.  The ground station is polled by one
background thread at ``rate_hz`` (4 Hz by default); a command runs in a worker thread (its
acknowledgement wait must not freeze the screen) and the two never talk to the ground station at the
same time (one lock).  A fleet-wide command asks in a dialog (``y`` / ``n``).

Layouts: the full one (table and gauges above, map and event log below, the command replies and
the command line at the bottom) from 100 x 30 cells; below that the map and the gauges are hidden (table, log, command
line); below 60 x 14 one line of fleet status and the command line.  A disconnected ground station
shows in the title bar (red) and the console keeps retrying (it reattaches by itself).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Any, ClassVar

from rich.text import Text
from textual import events, on
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, RichLog, Static

from groundstation.console.console import Console
from groundstation.console.mapview import render_text, uav_char
from groundstation.console.modules.eventlog import event_line
from groundstation.console.modules.link import LinkModule
from groundstation.console.modules.mapmod import MapModule
from groundstation.console.rates import LinkGauge
from groundstation.console.registry import Command, ConsoleModule, Reply, UsageError

__all__ = ["ConsoleApp", "FULL_MIN", "SMALL_MIN", "gauge_text", "layout_for", "table_text"]

#: (columns, rows) from which the full layout is shown.
FULL_MIN = (100, 30)
#: the terminal map shows this far around the fleet's centre, m (the saved PNG shows everything)
MAP_FOCUS_M = 250.0
#: below this the tiny layout (one status line and the command line).
SMALL_MIN = (60, 14)
_COLUMNS = ("UAV", "mode", "autopilot", "armed",
            "east_m", "north_m", "speed_m_s", "course_deg", "form_err_m", "map", "hb_age_s", "link")


def layout_for(columns: int, rows: int) -> str:
    """``full``, ``compact`` or ``tiny`` for a terminal of this size."""
    if columns >= FULL_MIN[0] and rows >= FULL_MIN[1]:
        return "full"
    if columns >= SMALL_MIN[0] and rows >= SMALL_MIN[1]:
        return "compact"
    return "tiny"


def _bar(fraction: float, width: int) -> str:
    n = max(0, min(width, int(round(fraction * width))))
    return "█" * n + "·" * (width - n)


def gauge_text(g: LinkGauge, width: int = 10) -> str:
    """One link's gauge, two lines: use bar and share of the capacity, bytes/s up and down; bytes/s up by message
    class, state loss, CRC and signing rejects (ground/UAV), queue depth."""
    classes = " ".join(f"{k[:3].lower()} {v:.0f}" for k, v in sorted(g.tx_b_s_by_class.items()) if v > 0) or "idle"
    return (f"{g.uav:>2} {_bar(g.use, width)} {100 * g.use:4.1f}%  up {g.tx_b_s:5.0f}  dn {g.rx_b_s:5.0f}\n"
            f"   {classes}  loss {100 * g.loss:.0f}%  crc {g.bad_crc}/{g.uav_bad_crc}  sig {g.security_rejects}/"
            f"{g.uav_bad_signature}  q {g.queue}")


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


_WIDTHS = (5, 11, 9, 5, 8, 8, 9, 10, 10, 4, 8, 5)


def armed_text(armed: bool | None) -> str:
    """``yes``/``no`` for the autopilot's armed state, ``-`` when unknown."""
    return "-" if armed is None else ("yes" if armed else "no")


def table_text(snap: dict[str, Any], gauges: dict[int, LinkGauge]) -> str:
    """The UAV table as fixed-width text: a header line and one line per UAV (``autopilot``/``armed``: its autopilot's)."""
    lines = [" ".join(f"{c:>{w}}" for c, w in zip(_COLUMNS, _WIDTHS, strict=True))]
    for u in snap.get("uavs", []):
        p = u.get("position_m") or [None, None]
        g = gauges.get(int(u["id"]))
        q = "-" if g is None else f"{100 * (1 - g.loss):.0f}%"
        cells = (f"{u['id']} {uav_char(int(u['id']))}", "LOST" if u.get("lost") else str(u.get("mode")),
                 (u.get("autopilot_mode") or "-")[:9], armed_text(u.get("armed")),
                 _fmt(p[0], ".1f"), _fmt(p[1], ".1f"), _fmt(u.get("speed_m_s"), ".1f"), _fmt(u.get("course_deg"), ".0f"),
                 _fmt(u.get("formation_error_m"), ".2f"), _fmt(u.get("map_acked"), "d"), _fmt(u.get("heartbeat_age_s"), ".1f"), q)
        lines.append(" ".join(f"{c:>{w}}" for c, w in zip(cells, _WIDTHS, strict=True)))
    return "\n".join(lines)


class ConfirmScreen(ModalScreen[bool]):
    """A yes/no question."""

    BINDINGS: ClassVar[list[Any]] = [Binding("y", "answer(True)", "yes"), Binding("n", "answer(False)", "no"),
                                     Binding("escape", "answer(False)", "no")]
    DEFAULT_CSS = """
    ConfirmScreen { align: center middle; }
    ConfirmScreen > Static { width: 70%; border: thick $warning; padding: 1 2; background: $panel; }
    """

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        yield Static(f"{self.question}\n\n[b]y[/b] send   [b]n[/b] cancel", id="question")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class CommandInput(Input):
    """The command line: Up/Down walk the history, Tab completes (the console's registry)."""

    BINDINGS: ClassVar[list[Any]] = [Binding("up", "history(-1)", show=False), Binding("down", "history(1)", show=False),
                                     Binding("tab", "complete", show=False, priority=True)]

    def __init__(self, console: Console, **kw: Any) -> None:
        super().__init__(placeholder="command (help, Tab completes, Up/Down history)", **kw)
        self.ops = console
        self._pos: int | None = None

    def action_history(self, step: int) -> None:
        h = self.ops.history
        if not h:
            return
        pos = len(h) if self._pos is None else self._pos
        pos = max(0, min(len(h), pos + step))
        self._pos = pos
        self.value = h[pos] if pos < len(h) else ""
        self.cursor_position = len(self.value)

    def action_complete(self) -> None:
        cands = self.ops.registry.complete(self.ops, self.value)
        if not cands:
            return
        words = self.value.split()
        head = self.value if self.value.endswith(" ") or not self.value else " ".join(words[:-1])
        head = (head + " ") if head and not head.endswith(" ") else head
        if len(cands) == 1:
            self.value = f"{head}{cands[0]} "
        else:  # the common prefix, and the candidates in the log
            prefix = cands[0]
            for c in cands[1:]:
                while not c.startswith(prefix):
                    prefix = prefix[:-1]
            self.value = f"{head}{prefix}"
            self.app.query_one("#replies", RichLog).write(Text("  " + "  ".join(cands), style="dim"))
        self.cursor_position = len(self.value)

    def reset_history(self) -> None:
        self._pos = None


class ScreenshotModule(ConsoleModule):
    """``screenshot FILE.svg|FILE.png``: the console's screen as textual draws it (PNG through cairosvg)."""

    name = "screenshot"

    def __init__(self, app: ConsoleApp) -> None:
        self.app = app

    def init(self, console: Console) -> None:
        console.registry.add(Command("screenshot", "screenshot FILE.svg|FILE.png", "save the console's screen as SVG or PNG",
                                     self._shot))

    def _shot(self, console: Console, words: list[str]) -> Reply:
        if len(words) != 1:
            raise UsageError(f"wrong number of arguments: {len(words)} given, 1 expected")
        path = Path(words[0])
        if path.suffix.lower() not in (".svg", ".png"):
            raise UsageError(f"the file must end in .svg or .png, got {words[0]!r}")
        svg = self.app.call_from_thread(self.app.export_screenshot)
        if path.suffix.lower() == ".svg":
            data = svg.encode("utf-8")
        else:
            try:
                import cairosvg
            except ImportError:
                return Reply.refused("screenshot FILE.png needs cairosvg: pip install 'uav-formation[console]' "
                                     "(or save .svg)")
            data = cairosvg.svg2png(bytestring=svg.encode())
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:  # whole or not at all: a reader never sees a half-written image
            tmp.write_bytes(data)
            os.replace(tmp, path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            return Reply.refused(f"screenshot: cannot write {path}: {exc.strerror or exc}")
        return Reply.fine(f"screenshot saved to {path}")


class ConsoleApp(App[int]):
    """``uavf console``'s terminal UI (see the module docstring)."""

    TITLE = "uavf console"
    CSS = """
    #top { height: 8; }
    #table, #gauges, #map, #tiny, #status { text-wrap: nowrap; text-overflow: clip; }
    #table { width: 2fr; }
    #gauges { width: 1fr; border-left: solid $accent; padding: 0 1; }
    #middle { height: 1fr; }
    #map { width: 1fr; border-top: solid $accent; }
    #log { width: 1fr; border-top: solid $accent; border-left: solid $accent; }
    #status { height: 1; width: 1fr; background: $boost; }
    #table { height: 1fr; }
    #gauges { height: 1fr; }
    #map { height: 1fr; }
    #bottom { height: auto; }
    #replies { height: 8; border-top: solid $accent; }
    .compact #replies, .tiny #replies { height: 4; }
    #tiny { display: none; height: 1fr; }
    .compact #gauges, .compact #map { display: none; }
    .compact #top { height: 1fr; }
    .tiny #top, .tiny #middle { display: none; }
    .tiny #tiny { display: block; }
    .disconnected #status { background: $error; }
    """
    BINDINGS: ClassVar[list[Any]] = [Binding("ctrl+q", "quit", "quit"), Binding("ctrl+c", "quit", "quit", show=False)]

    def __init__(self, console: Console, rate_hz: float = 4.0) -> None:
        super().__init__()
        self.ops = console
        self.rate_hz = rate_hz
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._seen_events = 0
        self._poller: threading.Thread | None = None
        self.renders = 0
        shot = ScreenshotModule(self)
        console.modules.append(shot)
        shot.init(console)
        self._mods = {m.name: m for m in console.modules}
        self._shown: dict[str, str] = {}
        self._rows = -1
        self._layout, self._screen_rows = "full", 40

    def compose(self) -> ComposeResult:
        yield Static("", id="status")
        with Horizontal(id="top"):
            yield Static("", id="table")
            yield Static("", id="gauges")
        with Horizontal(id="middle"):
            yield Static("", id="map")
            yield RichLog(id="log", wrap=True, max_lines=2000)
        yield Static("", id="tiny")
        with Vertical(id="bottom", classes="bottom"):
            yield RichLog(id="replies", wrap=True, max_lines=500)
            yield CommandInput(self.ops, id="cmd")

    def on_mount(self) -> None:
        self._apply_layout(self.size.width, self.size.height)
        self.query_one("#cmd", CommandInput).focus()
        self._poller = threading.Thread(target=self._poll, name="console-poll", daemon=True)
        self._poller.start()

    def on_unmount(self) -> None:
        self._stop.set()

    def on_resize(self, event: events.Resize) -> None:
        self._apply_layout(event.size.width, event.size.height)

    def _apply_layout(self, columns: int, rows: int) -> None:
        kind = layout_for(columns, rows)
        # the new size (self.size may still be the old one while the resize is handled)
        self._layout, self._screen_rows, self._rows = kind, rows, -1
        for k in ("full", "compact", "tiny"):
            self.screen.set_class(k == kind, k)
        self.render_all()
        for sel in ("#log", "#replies"):  # the newest lines in view after a resize
            self.query_one(sel, RichLog).scroll_end(animate=False)

    # ------------------------------------------------------------ polling
    def _poll(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            if self._lock.acquire(blocking=False):
                try:
                    self.ops.tick()
                finally:
                    self._lock.release()
                try:
                    self.call_from_thread(self.render_all)
                except RuntimeError:  # the app is closing
                    return
            self._stop.wait(period)

    # ------------------------------------------------------------ drawing
    def render_all(self) -> None:
        """Redraw every pane from the console's state (main thread)."""
        self.renders += 1
        c = self.ops
        snap = c.snapshot or {}
        self.screen.set_class(not c.connected, "disconnected")
        t = snap.get("mission_time_s")
        state = (f"connected to {c.client.description}" if c.connected
                 else f"DISCONNECTED ({c.last_error or 'no answer yet'}), retrying")
        clock = "not started" if t is None else f"t {t:6.1f} / {snap.get('duration_s', 0):.0f} s"
        mission = f"{snap.get('mission', '?')}  {clock}  map v{snap.get('map_version', '-')}" if snap else "no data yet"
        self._set("#status", f" {mission}   {state}")
        gauges = self._mods.get("link")
        gmap = gauges.gauges if isinstance(gauges, LinkModule) else {}
        kind = self._layout
        if kind == "tiny":
            modes = " ".join(f"{u['id']}:{'LOST' if u.get('lost') else u.get('mode')}" for u in snap.get("uavs", []))
            self._set("#tiny", f"{mission}\n{modes}\n{state}")
        else:
            self._table(snap, gmap)
            if kind == "full":
                cap = next(iter(gmap.values())).capacity_b_s if gmap else 11520.0
                self._set("#gauges", f"link use of {cap:.0f} B/s, bytes/s\n"
                          + ("\n".join(gauge_text(g) for _, g in sorted(gmap.items())) or "no link data yet"))
                self._map()
        log = self.query_one("#log", RichLog)
        evs = list(c.events)
        n_new = min(len(evs), c.events_recorded - self._seen_events)
        for ev in evs[len(evs) - n_new:]:
            style = "red" if ev.get("kind") in ("uav_lost", "disconnected", "command_failed", "command_rejected",
                                                "link_outage") else ""
            log.write(Text(event_line(ev, c.mission_time(ev.get("t_s"))), style=style))
        self._seen_events = c.events_recorded

    def _table(self, snap: dict[str, Any], gmap: dict[int, LinkGauge]) -> None:
        n = len(snap.get("uavs", []))
        if n != self._rows:  # the table's height follows the fleet (and the gauges: 2 lines a UAV), at most half the screen
            self._rows = n
            lines = 2 * n + 2 if self._layout == "full" else n + 2
            self.query_one("#top").styles.height = max(3, min(lines, self._screen_rows // 2))
        self._set("#table", table_text(snap, gmap))

    def _set(self, selector: str, text: str) -> None:
        """Update a Static only when its text changed (a redraw costs far more than the comparison)."""
        if self._shown.get(selector) != text:
            self._shown[selector] = text
            # every pane has a fixed size (CSS): no layout pass for a new text
            self.query_one(selector, Static).update(Text(text, no_wrap=True, overflow="crop"), layout=False)

    def _map(self) -> None:
        w = self.query_one("#map", Static)
        mod = self._mods.get("map")
        if not isinstance(mod, MapModule):
            return
        cols, rows = max(8, w.size.width), max(4, w.size.height)
        scene = mod.scene(self.ops)
        scene.focus_m = MAP_FOCUS_M
        self._set("#map", "\n".join(render_text(scene, cols, rows)))

    # ------------------------------------------------------------ commands
    @on(Input.Submitted, "#cmd")
    def _submit(self, event: Input.Submitted) -> None:
        line = event.value.strip()
        inp = self.query_one("#cmd", CommandInput)
        inp.value = ""
        inp.reset_history()
        if not line:
            return
        self.query_one("#replies", RichLog).write(Text(f"> {line}", style="bold"))
        threading.Thread(target=self._run_command, args=(line,), name="console-command", daemon=True).start()

    def _ask(self, question: str) -> bool:
        """From the command thread: show the dialog on the UI thread and wait for the answer."""
        done = threading.Event()
        answer: list[bool] = [False]

        def show() -> None:
            def result(yes: bool | None) -> None:
                answer[0] = bool(yes)
                done.set()
            self.push_screen(ConfirmScreen(question), result)

        self.call_from_thread(show)
        done.wait()
        return answer[0]

    def _run_command(self, line: str) -> None:
        with self._lock:
            reply = self.ops.execute(line, self._ask)

        def show() -> None:
            log = self.query_one("#replies", RichLog)
            for ln in reply.lines:
                log.write(Text(ln, style="" if reply.ok else "yellow"))
            self.render_all()
            if reply.quit:
                self.exit(0)

        try:
            self.call_from_thread(show)
        except RuntimeError:
            pass

"""``uavf console`` (issue 14) against the sans-IO ground core and hand-wired UAV link ends, in fast time.

The console talks to a :class:`GroundCore` through :class:`CoreClient` (every answer through JSON,
as over UDP); the fake UAVs are the onboard side of the link (signed codec, map receiver, gains) and
answer each COMMAND_LONG as the onboard core does today: ACCEPTED for the mission start and the flight
modes, UNSUPPORTED for the rest.  Every wait runs on a manual clock: the console's sleep steps the rig.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import pytest

from groundstation.console.client import CoreClient, parse_gcs_address
from groundstation.console.console import Console
from groundstation.console.mapview import MapScene, render_text, scene_from
from groundstation.console.modules.link import LinkModule
from groundstation.console.modules.mapmod import MapModule
from groundstation.console.rates import link_gauges
from groundstation.core import GroundCore, GroundCoreSettings
from onboard.errors import ConfigError
from onboard.link.codec import MavCodec
from onboard.link.content import GainsAssembler
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.mapsync import MapReceiver
from onboard.mission.schema import load_scenario
from onboard.ports import ManualClock

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "sitl_scenarios" / "paper_square.yaml"
IDS = (1, 2, 3, 4)
KEY = SigningKey(bytes(range(32)))
UNIX0 = 1.7e9
ACCEPTING = {mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE}


class AckingUav:
    """The onboard end of one ground link: map, gains, link status, own state at 10 Hz, COMMAND_ACK."""

    def __init__(self, sid: int, clock: ManualClock, xy: tuple[float, float]) -> None:
        self.sid = sid
        self.link = LinkEndpoint(MavCodec(sid, 191, KEY, link_id=sid, clock=lambda: UNIX0 + clock.now_s()))
        self.maps = MapReceiver()
        self.gains = GainsAssembler()
        self.link.add_source(self.maps.next_message)
        self.xy = xy
        self.commands: list[Any] = []
        self.mode = mavlink.UAVF_FLIGHT_MODE_AUTO
        self.armed, self.autopilot_mode = 2, b"offboard"  # UAVF_LINK_STATUS: its autopilot's state
        self.silent = False
        self._last_status_s = -1e9
        self._last_state_s = -1e9

    def receive(self, data: bytes, t_s: float) -> None:
        for msg in self.link.receive(data):
            self.maps.on_message(msg, t_s)
            mid = msg.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_UAVF_GAINS:
                self.gains.on_message(msg)
            elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
                self.commands.append(msg)
                ok = msg.command in ACCEPTING
                if ok and msg.command == mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE:
                    self.mode = int(msg.param1)
                res = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_UNSUPPORTED
                self.link.submit(self.link.mav.command_ack_encode(msg.command, res, 0, 0, 255, 190))

    def tick(self, t_s: float) -> None:
        if self.silent:
            return
        if t_s - self._last_status_s >= 1.0:
            self._last_status_s = t_s
            self.link.offer(self.link.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                                           0, 0, mavlink.MAV_STATE_STANDBY))
            self.link.offer(self.link.mav.uavf_link_status_encode(
                self.maps.current_version, self.gains.current_version, 0, 0, 0, self.mode, self.armed, self.autopilot_mode))
        if t_s - self._last_state_s >= 0.1:
            self._last_state_s = t_s
            self.xy = (self.xy[0] + 2.5, self.xy[1])  # 25 m/s east
            self.link.offer(self.link.mav.uavf_state_enu_encode(int(t_s * 1000) & 0xFFFFFFFF, self.sid, self.xy[0],
                                                                self.xy[1], 0.0, 25.0, 0.0, 0.0), source=self.sid)


class Rig:
    """Ground core + four acking UAVs on a manual clock; a console on the core (CoreClient)."""

    def __init__(self, **settings: Any) -> None:
        self.clock = ManualClock(100.0)
        self.mission = load_scenario(MISSION)
        self.core = GroundCore(self.mission, KEY, IDS, GroundCoreSettings(**settings),
                               signing_clock=lambda: UNIX0 + self.clock.now_s())
        self.uavs = {v.id: AckingUav(v.id, self.clock, (float(v.position_m[0]), float(v.position_m[1])))
                     for v in self.mission.vehicles}
        self.core.begin(self.clock.now_s())
        self.client = CoreClient(self.core, self.clock.now_s)
        self.events = io.StringIO()
        self.console = Console(self.client, clock=self.clock.now_s, sleep=self.run, event_file=self.events)

    def step(self, dt_s: float = 0.01) -> None:
        t = self.clock.advance(dt_s)
        to_uav = {sid: self.core.transmit(sid, t) for sid in IDS}
        to_ground = {}
        for sid, u in self.uavs.items():
            u.tick(t)
            to_ground[sid] = u.link.transmit(t)
        for sid, frames in to_uav.items():
            for f in frames:
                self.uavs[sid].receive(f, t)
        for sid, frames in to_ground.items():
            for f in frames:
                self.core.receive(sid, f, t)
        self.core.tick(t)

    def run(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds / 0.01)))):
            self.step()

    def do(self, line: str, yes: bool = True) -> Any:
        return self.console.execute(line, (lambda q: True) if yes else None)


@pytest.fixture
def rig() -> Rig:
    r = Rig(auto_start=False)
    r.run(2.0)  # map and gains delivered
    r.console.refresh()
    return r


def _sent(u: AckingUav, command: int) -> list[Any]:
    return [m for m in u.commands if m.command == command]


# ------------------------------------------------------------------ parsing: nothing sent on bad input
@pytest.mark.parametrize("line, why", [
    ("fly", "unknown command 'fly'"),
    ("speed", "wrong number of arguments: 0 given, 1 expected"),
    ("speed 20 30", "wrong number of arguments: 2 given, 1 expected"),
    ("speed fast", "must be a number"),
    ("speed 99", "must be <= 35.7"),
    ("speed 5", "must be >= 17.9"),
    ("speed nan", "must be finite"),
    ("formation square 0", "spacing_m must be > 0"),
    ("formation square -5", "spacing_m must be > 0"),
    ("formation blob", "unknown shape 'blob'"),
    ("course 360", "must be < 360"),
    ("goal 1", "wrong number of arguments"),
    ("hold 7", "no UAV 7 (the UAVs are 1, 2, 3, 4)"),
    ("land x", "UAV must be a system id"),
    ("link 9", "no UAV 9"),
    ("obstacle add rect 1 2 3", "a rectangle is X0 Y0 X1 Y1 (4 numbers), 3 given"),
    ("obstacle add rect 1 2 1 5", "X0 != X1"),
    ("obstacle add poly 1,2 3,4", "at least 3 corners"),
    ("obstacle add poly 1,2 3 4,5", "a polygon corner is X,Y"),
    ("obstacle add circle 1 2 3", "unknown obstacle kind 'circle'"),
    ("obstacle remove 9", "no obstacle 9"),
    ("log many", "N must be a number"),
    ("map save out.jpg", "must end in .png"),
])
def test_bad_input_is_one_line_plus_usage_and_sends_nothing(rig: Rig, line: str, why: str) -> None:
    before = rig.core.command_seq, rig.core.authority.version
    r = rig.do(line)
    assert not r.ok and r.status == 2
    assert why in r.lines[0], r.lines
    if not line.startswith("fly"):
        assert r.lines[-1].startswith("usage: "), r.lines
    assert len(r.lines) <= 2 and "Traceback" not in "\n".join(r.lines)
    rig.run(0.5)
    assert (rig.core.command_seq, rig.core.authority.version) == before
    assert not any(u.commands for u in rig.uavs.values())


def test_speed_band_is_the_missions(rig: Rig) -> None:
    lim = rig.mission.limits
    assert (lim.speed_min_m_s, lim.speed_max_m_s) == (17.9, 35.7)  # the parametrised cases above rely on it


def test_help_lists_every_command_of_the_issue(rig: Rig) -> None:
    r = rig.do("help")
    text = "\n".join(r.lines)
    for word in ("status", "formation", "speed", "course", "goal", "obstacle", "start", "hold", "resume", "rtl", "land",
                 "link", "log", "quit", "help", "map"):
        assert f"\n  {word}" in text, word
    assert rig.do("help speed").lines[0] == "usage: speed <m/s>"


def test_completion(rig: Rig) -> None:
    c = rig.console
    assert c.registry.complete(c, "fo") == ["formation"]
    assert c.registry.complete(c, "formation w") == ["wedge"]
    assert c.registry.complete(c, "obstacle add ") == ["rect", "poly"]
    assert c.registry.complete(c, "hold ") == ["1", "2", "3", "4"]
    assert "status" in c.registry.complete(c, "")


# ------------------------------------------------------------------ effects and acknowledgements
def test_fleet_wide_commands_need_confirmation(rig: Rig) -> None:
    r = rig.do("hold", yes=False)
    assert not r.ok and "not confirmed" in r.lines[0]
    rig.run(0.5)
    assert not any(u.commands for u in rig.uavs.values())
    asked: list[str] = []
    r = rig.console.execute("hold", lambda q: asked.append(q) or True)
    assert asked == ["'hold' changes the flight of all 4 UAVs. Send it?"]
    assert r.ok and r.lines[0] == "sent MAV_CMD_UAVF_SET_FLIGHT_MODE (hold (loiter)) to UAVs 1, 2, 3, 4"
    assert r.lines[1] == "  acknowledged by 1, 2, 3, 4"
    assert all(u.mode == mavlink.UAVF_FLIGHT_MODE_HOLD for u in rig.uavs.values())


def test_one_uav_needs_no_confirmation_and_reaches_only_that_uav(rig: Rig) -> None:
    r = rig.do("hold 3", yes=False)
    assert r.ok and r.lines == ["sent MAV_CMD_UAVF_SET_FLIGHT_MODE (hold (loiter), UAV 3) to UAV 3", "  acknowledged by 3"]
    assert [sid for sid, u in rig.uavs.items() if u.commands] == [3]
    r = rig.do("resume 3", yes=False)
    assert r.ok and rig.uavs[3].mode == mavlink.UAVF_FLIGHT_MODE_AUTO


def test_start_is_acknowledged(rig: Rig) -> None:
    r = rig.do("start")
    assert r.ok and r.lines == ["sent MAV_CMD_MISSION_START (mission start) to UAVs 1, 2, 3, 4", "  acknowledged by 1, 2, 3, 4"]
    assert rig.core.t_start_s is not None


@pytest.mark.parametrize("line, command, params", [
    ("rtl", mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
    ("land 2", mavlink.MAV_CMD_NAV_LAND, ()),
])
def test_commands_reach_the_uavs_and_the_reply_names_who_refused(rig: Rig, line: str, command: int,
                                                                 params: tuple[float, ...]) -> None:
    r = rig.do(line)
    targets = [2] if line == "land 2" else list(IDS)
    for sid, u in rig.uavs.items():
        got = _sent(u, command)
        assert bool(got) == (sid in targets), (sid, line)
        if got:
            p = [got[0].param1, got[0].param2, got[0].param3, got[0].param4, got[0].param5, got[0].param6, got[0].param7]
            assert p[:len(params)] == pytest.approx(list(params))
    # the UAVs of today answer UNSUPPORTED: the console says so, per UAV, and exits 1 in scripts
    assert not r.ok and r.status == 1
    plural = 's' if len(targets) > 1 else ''
    assert r.lines[0].startswith('sent ') and f"to UAV{plural} {', '.join(map(str, targets))}" in r.lines[0]
    assert r.lines[1:] == [f"  UAV {sid}: refused (UNSUPPORTED)" for sid in targets]


@pytest.mark.parametrize("line, changes, what", [
    ("formation wedge 30", {"shape": "wedge", "spacing_m": 30.0}, "shape wedge, spacing 30 m"),
    ("formation line_abreast", {"shape": "line_abreast"}, "shape line_abreast"),
    ("speed 30", {"speed_m_s": 30.0}, "speed 30 m/s"),
    ("course 45", {"course_deg": 45.0}, "course 45 deg"),
])
def test_formation_speed_course_are_new_safe_mode_gains(rig: Rig, line: str, changes: dict[str, Any], what: str) -> None:
    """The safe-mode law carries the formation (offsets, course, speed): a change is the next gains version."""
    from dataclasses import replace

    import numpy as np

    from groundstation.authority import mission_gains

    r = rig.do(line)
    assert r.ok, r.lines
    assert r.lines == [f"sent safe-mode gains v2 ({what}) to UAVs 1, 2, 3, 4", "  applied by 1, 2, 3, 4"]
    want = mission_gains(replace(rig.mission, formation=replace(rig.mission.formation, **changes)))
    for u in rig.uavs.values():
        g = u.gains.current
        assert g is not None and g.version == 2
        assert np.allclose(g.u_ff, want.u_ff.astype(np.float32), rtol=1e-6, atol=1e-6)
        assert np.allclose(g.k_w, want.k_w.astype(np.float32), rtol=1e-6, atol=1e-6)
        assert not u.commands  # no COMMAND_LONG: the gains are the command
    snap = rig.console.snapshot or {}
    assert snap["formation"] == {**{"shape": "square", "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0}, **changes}
    # a second change builds on the first
    assert rig.do("speed 20").lines[0].startswith("sent safe-mode gains v3 (speed 20 m/s)")
    assert (rig.console.snapshot or {})["formation"] == {**snap["formation"], "speed_m_s": 20.0}


def test_no_answer_is_reported(rig: Rig) -> None:
    rig.uavs[4].silent = True
    rig.uavs[4].receive = lambda data, t_s: None  # type: ignore[method-assign]
    r = rig.do("hold")
    assert r.lines[1] == "  acknowledged by 1, 2, 3" and r.lines[2] == "  UAV 4: no acknowledgement within 3 s"
    assert r.status == 1


def test_obstacle_add_is_applied_by_every_uav(rig: Rig) -> None:
    r = rig.do("obstacle add rect 400 -20 440 20")
    assert r.ok, r.lines
    assert r.lines[0].startswith("sent: obstacle (400, -20) (440, -20) (440, 20) (400, 20) -> map v2")
    assert r.lines[1] == "  applied by 1, 2, 3, 4"
    assert all(u.maps.current_version == 2 for u in rig.uavs.values())
    listing = rig.do("obstacle list").lines
    assert listing[0].startswith("map v2: 1 obstacles") and "400.0,-20.0" in listing[1]
    r = rig.do("obstacle add poly 600,0 650,0 620,40")
    assert r.ok and "map v3" in r.lines[0]
    r = rig.do("obstacle remove 1", yes=False)  # every UAV's map changes: asked first
    assert not r.ok and "not confirmed" in r.lines[0] and rig.core.authority.version == 3
    r = rig.do("obstacle remove 1")
    assert r.ok, r.lines
    assert r.lines[0].startswith("sent: obstacle 1 removed -> map v4") and r.lines[1] == "  applied by 1, 2, 3, 4"
    for u in rig.uavs.values():  # what each UAV holds: the triangle only
        assert u.maps.current_version == 4 and u.maps.current is not None and len(u.maps.current.polygons) == 1
        assert float(u.maps.current.polygons[0][:, 0].min()) > 590.0
    listing = rig.do("obstacle list").lines
    assert listing[0].startswith("map v4: 1 obstacles") and "400.0" not in " ".join(listing)
    assert rig.do("obstacle remove 2").status == 2  # ids are the map's: only obstacle 1 is left


def test_obstacle_over_a_uav_needs_confirmation(rig: Rig) -> None:
    x, y = rig.uavs[1].xy
    line = f"obstacle add rect {x - 5} {y - 5} {x + 5} {y + 5}"
    r = rig.do(line, yes=False)
    assert not r.ok and "covers UAV(s) [1]" in r.lines[0] and "not confirmed" in r.lines[0]
    assert rig.core.authority.version == 1
    asked: list[str] = []
    r = rig.console.execute(line, lambda q: asked.append(q) or True)
    assert asked and "Add it anyway?" in asked[0]
    assert r.ok and rig.core.authority.version == 2


def test_obstacle_over_the_goal_needs_confirmation(rig: Rig) -> None:
    rig.do("goal 3000 0")
    r = rig.do("obstacle add rect 2990 -10 3010 10", yes=False)
    assert not r.ok and "covers the goal (3000, 0)" in r.lines[0]
    assert rig.core.authority.version == 1
    assert rig.do("obstacle add rect 2990 -10 3010 10 confirm", yes=False).ok
    assert rig.core.authority.version == 2


def test_status_and_link_show_the_fleet(rig: Rig) -> None:
    rig.do("start")
    rig.run(3.0)
    lines = rig.do("status").lines
    assert lines[0].startswith("paper_square: t = ") and "map v1" in lines[0]
    rows = {int(ln.split()[0]): ln.split() for ln in lines[2:]}
    assert sorted(rows) == list(IDS)
    assert all(r[1] == "auto" and r[2:4] == ["offboard", "yes"] and float(r[6]) == pytest.approx(25.0) and r[7] == "90"
               for r in rows.values())
    links = rig.do("link 2").lines
    assert len(links) == 1 and links[0].startswith("UAV 2: up ")
    g = rig.console.modules[[m.name for m in rig.console.modules].index("link")]
    assert isinstance(g, LinkModule)
    gauge = g.gauges[2]
    # the fake UAV sends 10 states/s + status (> 600 B/s); the ground relays its 3 neighbours in batches (> 800 B/s)
    assert gauge.rx_b_s > 600 and gauge.tx_b_s > 800 and gauge.loss == 0.0 and gauge.capacity_b_s == 11520.0


def test_events_modes_outages_and_file(rig: Rig) -> None:
    rig.do("start")
    rig.do("hold 2")
    rig.run(2.0)
    rig.console.refresh()
    rig.uavs[3].silent = True
    rig.run(4.0)
    rig.console.refresh()
    kinds = [(e["kind"], e.get("uav")) for e in rig.console.events]
    assert ("mode", 2) in kinds and ("link_outage", 3) in kinds and ("uav_lost", 3) in kinds
    text = "\n".join(rig.do("log 50").lines)
    assert "UAV 2: auto -> hold" in text and "UAV 3: no heartbeat" in text
    logged = [json.loads(ln) for ln in rig.events.getvalue().splitlines()]
    assert [e["kind"] for e in logged] == [e["kind"] for e in rig.console.events]


def test_disconnected_then_reattached(rig: Rig) -> None:
    rig.client.available = False
    r = rig.do("status")
    assert not r.ok and "disconnected" in r.lines[0] and not rig.console.connected
    r = rig.do("hold 1")
    assert not r.ok and r.lines[0].startswith("hold: not sent: ")
    rig.client.available = True
    rig.console.tick()
    assert rig.console.connected
    kinds = [e["kind"] for e in rig.console.events]
    assert kinds.count("disconnected") == 1 and kinds[-1] == "connected"
    assert "reattached" in rig.console.events[-1]["text"]


# ------------------------------------------------------------------ pure parts
def test_link_gauges_from_two_snapshots() -> None:
    a = {"t_s": 10.0, "uavs": [{"id": 1, "started": True, "states_rx": 100,
                                "link": {"rx_bytes": 1000, "tx_bytes_by_class": {"TELEMETRY": 500, "MAP": 0}}}]}
    b = {"t_s": 12.0, "link_capacity_b_s": 11520.0, "state_rate_hz": 10.0,
         "uavs": [{"id": 1, "started": True, "states_rx": 115, "link": {"rx_bytes": 3000, "queue": 2, "bad_crc": 1,
                                                                         "tx_bytes_by_class": {"TELEMETRY": 2500, "MAP": 1000}}}]}
    g = link_gauges(a, b)[1]
    assert g.rx_b_s == 1000.0 and g.tx_b_s_by_class == {"TELEMETRY": 1000.0, "MAP": 500.0} and g.tx_b_s == 1500.0
    assert g.loss == pytest.approx(0.25) and g.queue == 2 and g.bad_crc == 1
    assert g.use == pytest.approx(1500.0 / 11520.0)
    assert link_gauges(None, b)[1].tx_b_s == 0.0


def test_text_map_puts_things_where_they_are() -> None:
    import numpy as np

    sq = np.array([[40.0, -10.0], [60.0, -10.0], [60.0, 10.0], [40.0, 10.0]])
    scene = MapScene(obstacles=[sq], buffers=[sq + np.array([[-5, -5], [5, -5], [5, 5], [-5, 5]])],
                     uavs={1: (-50.0, 0.0), 2: (0.0, 40.0)}, lost={2}, trails={1: [(-60.0, 0.0), (-55.0, 0.0)]},
                     goal_m=(100.0, 0.0))
    rows = render_text(scene, 60, 20)
    assert len(rows) == 20 and all(len(r) == 60 for r in rows)
    text = "\n".join(rows)
    assert text.count("1") == 1 and text.count("!") == 1 and text.count("G") == 1 and "#" in text and ":" in text
    r1, c1 = next((i, r.index("1")) for i, r in enumerate(rows) if "1" in r)
    rg, cg = next((i, r.index("G")) for i, r in enumerate(rows) if "G" in r)
    r2 = next(i for i, r in enumerate(rows) if "!" in r)
    ro = [i for i, r in enumerate(rows) if "#" in r]
    assert r1 == rg and c1 < cg and r2 < r1  # same latitude; east is right; north is up
    assert min(ro) < r1 < max(ro) and all(r.index("#") > c1 for r in rows if "#" in r)
    # a tiny terminal: still the right size, no exception
    assert [len(r) for r in render_text(scene, 3, 2)] == [8] * 4


def test_map_save_writes_a_png(rig: Rig, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("WARNING")
    rig.do("start")
    rig.do("obstacle add rect 400 -20 440 20")
    for _ in range(5):
        rig.run(0.5)
        rig.console.refresh()
    mod = rig.console.modules[[m.name for m in rig.console.modules].index("map")]
    assert isinstance(mod, MapModule) and all(len(t) >= 5 for t in mod.trails.values())
    out = tmp_path / "map.png"
    r = rig.do(f"map save {out}")
    assert r.ok and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    scene = scene_from(rig.console.snapshot, rig.console.map, mod.trails)
    assert len(scene.obstacles) == 1 and sorted(scene.uavs) == list(IDS)
    assert not [r for r in caplog.records if r.name.startswith("matplotlib")]  # no warning written over the TUI


def test_log_records_go_to_the_event_log_while_the_tui_runs(rig: Rig) -> None:
    """A library's WARNING must not be printed over the terminal UI: the TUI's handler makes it a console event."""
    import logging

    from groundstation.console.cmd_console import _EventLogHandler

    h = _EventLogHandler(rig.console)
    log = logging.getLogger("test.console.tui")
    log.addHandler(h)
    try:
        log.info("not shown")
        log.warning("disk almost full")
    finally:
        log.removeHandler(h)
    texts = [e["text"] for e in rig.console.events if e["kind"] == "log"]
    assert texts == ["WARNING test.console.tui: disk almost full"]


def test_forwarded_frames_carry_each_uavs_system_id_and_position(rig: Rig) -> None:
    from pymavlink.dialects.v20 import common

    from groundstation.console.forward import DEFAULT_ORIGIN, Forwarder, parse_out_address
    from onboard.autopilot.frames import enu_to_geodetic

    rig.run(1.0)
    rig.console.refresh()
    fwd = Forwarder([parse_out_address("udp:127.0.0.1:9")])
    parser = common.MAVLink(None)
    msgs = [parser.parse_char(f) for f in fwd.frames(rig.console.snapshot or {}, heartbeat=True)]
    fwd.close()
    hb = {m.get_srcSystem() for m in msgs if m.get_type() == "HEARTBEAT"}
    pos = {m.get_srcSystem(): m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"}
    assert hb == set(IDS) and sorted(pos) == list(IDS)
    x, y = rig.core.uav(2).state_enu[:2]  # type: ignore[index]
    lat, lon, _ = enu_to_geodetic([x, y, 100.0], DEFAULT_ORIGIN)
    assert pos[2].lat == round(lat * 1e7) and pos[2].lon == round(lon * 1e7) and pos[2].vy == 2500  # 25 m/s east
    assert math.isclose(pos[2].hdg / 100.0, 90.0)


@pytest.mark.parametrize("text, ok", [("udp:127.0.0.1:14600", True), ("14600", True), ("localhost:14600", True),
                                      ("udp:127.0.0.1", False), ("udp:1.2.3.4:0", False), ("tcp:x:y", False)])
def test_gcs_address_grammar(text: str, ok: bool) -> None:
    if ok:
        assert parse_gcs_address(text).port == 14600
    else:
        with pytest.raises(ConfigError, match="expected udp:HOST:PORT"):
            parse_gcs_address(text)


# ------------------------------------------------------------------ the terminal UI, headless (textual's pilot)
def test_tui_shows_the_fleet_runs_commands_and_degrades_on_a_small_terminal(rig: Rig, tmp_path: Path) -> None:
    import asyncio

    from textual.widgets import RichLog, Static

    from groundstation.console.tui import ConfirmScreen, ConsoleApp, layout_for

    rig.do("start")
    rig.run(2.0)
    app = ConsoleApp(rig.console, rate_hz=10.0)

    async def drive() -> None:
        async with app.run_test(size=(120, 40)) as pilot:
            await pilot.pause(0.5)
            rows = str(app.query_one("#table", Static).render()).splitlines()
            assert rows[0].split()[:4] == ["UAV", "mode", "autopilot", "armed"] and len(rows) == 5
            assert rows[2].split()[:5] == ["2", "2", "auto", "offboard", "yes"]
            map_text = str(app.query_one("#map", Static).render())
            assert all(ch in map_text for ch in "1234")
            await pilot.click("#cmd")
            await pilot.press(*"hold 2", "enter")
            for _ in range(50):
                await pilot.pause(0.1)
                if "acknowledged by 2" in "\n".join(str(x) for x in app.query_one("#replies", RichLog).lines):
                    break
            log_text = "\n".join(str(x) for x in app.query_one("#replies", RichLog).lines)
            assert "sent MAV_CMD_UAVF_SET_FLIGHT_MODE (hold (loiter), UAV 2) to UAV 2" in log_text
            shot = tmp_path / "screen.png"
            await pilot.press(*f"screenshot {shot}", "enter")
            for _ in range(50):
                await pilot.pause(0.1)
                if shot.exists():
                    break
            assert shot.read_bytes()[:4] == b"\x89PNG"
            # a fleet-wide command asks; 'n' sends nothing
            n_before = len(rig.uavs[1].commands)
            await pilot.press(*"rtl", "enter")
            for _ in range(30):
                await pilot.pause(0.1)
                if isinstance(app.screen, ConfirmScreen):
                    break
            assert isinstance(app.screen, ConfirmScreen) and "all 4 UAVs" in app.screen.question
            await pilot.press("n")
            await pilot.pause(0.3)
            assert len(rig.uavs[1].commands) == n_before
            # history and completion
            await pilot.press("up")
            assert app.query_one("#cmd").value == "rtl"  # type: ignore[attr-defined]
            # small terminals: degraded layouts, no exception
            await pilot.resize_terminal(80, 20)
            await pilot.pause(0.3)
            assert app.screen.has_class("compact") and not app.query_one("#map").display
            await pilot.resize_terminal(40, 10)
            await pilot.pause(0.3)
            assert app.screen.has_class("tiny") and "1:" in str(app.query_one("#tiny", Static).render())
            await pilot.press("ctrl+q")

    asyncio.run(drive())
    assert layout_for(120, 40) == "full" and layout_for(80, 20) == "compact" and layout_for(40, 10) == "tiny"


def test_progress_line_and_reporter(rig: Rig) -> None:
    from groundstation.console.progress import ProgressReporter, progress_line

    rig.do("start")
    rig.run(3.0)
    out = io.StringIO()
    rep = ProgressReporter(rig.client, out, live=False, period_s=2.0, sample_s=1.0, clock=rig.clock.now_s)
    for _ in range(50):  # 5 s
        rep.poll()
        rig.run(0.1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2  # one every 2 s of the clock, none at once
    assert lines[-1].startswith("t ") and "/120 s" in lines[-1] and "modes 1:auto 2:auto 3:auto 4:auto" in lines[-1]
    assert "link " in lines[-1] and "link -" not in lines[-1] and "form err " in lines[-1]
    live = io.StringIO()
    rep = ProgressReporter(rig.client, live, live=True, clock=rig.clock.now_s)
    rep.poll()
    rig.run(1.0)
    rep.poll()
    rep.finish()
    assert live.getvalue().count("\r") == 2 and live.getvalue().endswith("\n")
    assert progress_line({"mission_time_s": None, "uavs": [], "map_version": 1}).startswith("waiting for the start")


def test_a_refused_snapshot_says_why(rig: Rig) -> None:
    class Refusing:
        description = "gcs"

        def request(self, line: str) -> dict[str, Any]:
            return {"ok": False, "error": "unauthenticated: start the datagram with the token"}

        def close(self) -> None:
            pass

    c = Console(Refusing(), clock=rig.clock.now_s, sleep=rig.run)
    r = c.execute("status")
    assert not r.ok and r.lines == ["disconnected: unauthenticated: start the datagram with the token"]


def test_mavlogdump_decodes_the_projects_messages_by_name(tmp_path: Path) -> None:
    """pymavlink's real mavlogdump.py, with the dialect uavf_all (common + the project's messages), on a signed tlog."""
    import subprocess
    import sys

    from onboard.link.tlog import TlogWriter

    tlog = tmp_path / "gcs_link1.tlog"
    with TlogWriter(tlog) as w:
        link = LinkEndpoint(MavCodec(255, 190, KEY, link_id=1, tlog=w))
        link.offer(link.mav.uavf_state_enu_encode(1000, 1, 10.0, 20.0, 0.0, 25.0, 0.0, 0.0), source=1)
        link.offer(link.mav.uavf_link_status_encode(2, 1, 0, 0, 0, mavlink.UAVF_FLIGHT_MODE_SAFE))
        link.offer(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        link.transmit(0.0)
    env = {**__import__("os").environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-m", "groundstation.console.logtools", "mavlogdump", str(tlog)],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "UNKNOWN_430" not in r.stdout
    assert "UAVF_STATE_ENU {time_boot_ms : 1000, source_system : 1, x_m : 10.0, y_m : 20.0" in r.stdout
    assert "UAVF_LINK_STATUS {map_version : 2, gains_version : 1" in r.stdout and "HEARTBEAT {type : 6" in r.stdout
    from groundstation.console.logtools import write_mdef

    root = write_mdef(tmp_path / "mdef")  # the MDEF layout for MAVLINK20=1 MDEF=... mavlogdump.py --dialect uavf_all
    text = (root / "v1.0" / "uavf_all.xml").read_text()
    assert "<include>common.xml</include>" in text and "UAVF_STATE_ENU" in text and (root / "v1.0" / "common.xml").exists()


def test_speed_is_not_sent_unchecked_before_the_ground_station_answers() -> None:
    r = Rig(auto_start=False)
    r.run(2.0)
    r.client.available = False  # no snapshot yet: the mission's speed band is unknown
    reply = r.do("speed 99")
    assert reply.status == 1 and reply.lines[0].startswith("speed: not sent: the mission's speed band is unknown")
    assert r.console.snapshot is None
    r.client.available = True
    reply = r.do("speed 99")  # the band is fetched, then checked
    assert reply.status == 2 and reply.lines[0].startswith("speed: speed (m/s) must be <= ")


def test_scripts_wait_for_a_late_ground_station() -> None:
    from groundstation.console.cmd_console import attach

    r = Rig(auto_start=False)
    r.run(2.0)
    r.client.available = False
    tries: list[int] = []

    def late_refresh(real: Any = r.console.refresh) -> bool:
        tries.append(1)
        r.client.available = len(tries) >= 3  # answers on the third request
        return bool(real())

    r.console.refresh = late_refresh  # type: ignore[method-assign]
    assert attach(r.console, timeout_s=5.0, retry_s=0.0) and len(tries) == 3
    r.client.available = False
    tries.clear()
    assert not attach(r.console, timeout_s=0.0, retry_s=0.0) and len(tries) == 1


def test_the_table_shows_each_autopilot_and_the_map_each_plan(rig: Rig, tmp_path: Path) -> None:
    """UAVF_LINK_STATUS's autopilot fields and UAVF_PLAN reach the snapshot, the table, the text map and the PNG."""
    import numpy as np

    from groundstation.console.mapview import save_png as map_png

    u3 = rig.uavs[3]
    u3.armed, u3.autopilot_mode = 1, b"LOITER"
    x, y = u3.xy
    way = [(x, y), (x + 300.0, y + 120.0), (x + 600.0, y)]
    xs = [p[0] for p in way] + [0.0] * 13
    ys = [p[1] for p in way] + [0.0] * 13
    u3.link.offer(u3.link.mav.uavf_plan_encode(12000, 2, 3, xs, ys))
    rig.run(1.5)
    rig.console.refresh()
    snap = {u["id"]: u for u in (rig.console.snapshot or {})["uavs"]}
    assert snap[3]["armed"] is False and snap[3]["autopilot_mode"] == "LOITER"
    assert snap[1]["armed"] is True and snap[1]["autopilot_mode"] == "offboard" and snap[1]["plan_m"] is None
    assert np.allclose(snap[3]["plan_m"], way, atol=1e-3)
    status = rig.do("status").lines
    assert status[1].split()[:4] == ["UAV", "mode", "autopilot", "armed"]
    assert status[4].split()[2:4] == ["LOITER", "no"]
    scene = scene_from(rig.console.snapshot, rig.console.map)
    assert np.allclose(scene.plans[3][1], way[1], atol=1e-3)
    text = "\n".join(render_text(scene, 100, 30))
    assert text.count("+") > 20  # the path's two legs, drawn
    u3.link.offer(u3.link.mav.uavf_plan_encode(15000, 0, 0, [0.0] * 16, [0.0] * 16))  # no plan any more
    rig.run(1.0)
    rig.console.refresh()
    assert {u["id"]: u for u in (rig.console.snapshot or {})["uavs"]}[3]["plan_m"] is None
    assert "+" not in "\n".join(render_text(scene_from(rig.console.snapshot, rig.console.map), 100, 30))
    assert map_png(scene, tmp_path / "plan.png").read_bytes()[:4] == b"\x89PNG"


def test_goal_aims_the_formation_re_aims_it_and_holds_on_arrival(rig: Rig) -> None:
    """``goal X Y``: the course to the goal is the next gains version; the ground re-aims as the fleet moves (these
    fake UAVs fly east whatever the course) and holds every UAV within two turn radii of the goal."""
    from groundstation.goal import bearing_deg, fleet_centre_m

    assert rig.do("goal 1").status == 2 and rig.do("goal 0 0").status == 2  # usage; the fleet is already there
    centre = fleet_centre_m(rig.core)
    assert centre is not None
    r = rig.do("goal 900 250")
    assert r.ok and r.lines[0].startswith("sent safe-mode gains v2 (goal (900, 250) m)"), r.lines
    assert rig.core.commanded.formation.course_deg == pytest.approx(bearing_deg(centre, (900.0, 250.0)), abs=0.05)
    assert not any(_sent(u, mavlink.MAV_CMD_UAVF_SET_GOAL) for u in rig.uavs.values())  # the gains are the command
    rig.do("start")
    rig.uavs[3].mode = mavlink.UAVF_FLIGHT_MODE_RTL  # UAV 3 reports its autopilot's return (an operator's rtl)
    tracker = rig.core.goal
    assert tracker is not None and tracker.active
    radius = tracker.arrive_radius_m(rig.core)
    for _ in range(60):
        rig.run(1.0)
        if not tracker.active:
            break
    assert not tracker.active and tracker.reaims >= 1 and rig.core.gains_version == 2 + tracker.reaims
    c = fleet_centre_m(rig.core)
    assert c is not None and math.dist(c, (900.0, 250.0)) <= radius + 25.0 * 1.0  # arrived within a second's flight
    holds = [u for u in rig.uavs.values() if any(m.param1 == mavlink.UAVF_FLIGHT_MODE_HOLD
                                                   for m in _sent(u, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE))]
    assert sorted(u.sid for u in holds) == [1, 2, 4]  # UAV 3 is left to its return
    assert any(e["kind"] == "goal" and "reached" in e["text"] for e in rig.core.events)

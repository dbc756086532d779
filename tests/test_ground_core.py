"""The sans-IO ground core (``groundstation.core``) against two hand-wired onboard link ends, in fast time.

Each fake UAV is the onboard side of the link as ``uavf onboard`` builds it
(a signed :class:`MavCodec` in a :class:`LinkEndpoint`, a :class:`MapReceiver`
whose acks are a scheduler source, a :class:`GainsAssembler`), exchanging
bytes with the core through in-memory lists on a :class:`ManualClock`: no
processes, no ports, no sleeps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from groundstation.core import GroundCore, GroundCoreSettings
from onboard.link.codec import MavCodec
from onboard.link.content import GainsAssembler
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.links import LinkAddressError, parse_ground_link, parse_link_option
from onboard.link.mapsync import MapReceiver
from onboard.mission.schema import load_scenario
from onboard.ports import ManualClock
from onboard.settings import SettingError

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml"
IDS = (1, 2)
KEY = SigningKey(bytes(range(32)))
UNIX0 = 1.7e9
D_CORNERS = [(850.0, -40.0), (900.0, -40.0), (900.0, 0.0), (850.0, 0.0)]  # the mission's pop-up obstacle D


class FakeUav:
    """The onboard end of one ground link, wired by hand."""

    def __init__(self, sid: int, clock: ManualClock) -> None:
        self.sid = sid
        self.link = LinkEndpoint(MavCodec(sid, 191, KEY, link_id=sid, clock=lambda: UNIX0 + clock.now_s()))
        self.maps = MapReceiver()
        self.gains = GainsAssembler()
        self.link.add_source(self.maps.next_message)
        self.rx: list[Any] = []
        self.send_status = True
        self._last_status_s = -1e9

    def receive(self, data: bytes, t_s: float) -> None:
        for msg in self.link.receive(data):
            self.rx.append(msg)
            self.maps.on_message(msg, t_s)
            if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_UAVF_GAINS:
                self.gains.on_message(msg)

    def tick(self, t_s: float) -> None:
        if self.send_status and t_s - self._last_status_s >= 1.0:
            self._last_status_s = t_s
            self.link.offer(self.link.mav.uavf_link_status_encode(
                self.maps.current_version, self.gains.current_version, 0, 0, 0, mavlink.UAVF_FLIGHT_MODE_AUTO))

    def of_type(self, msg_id: int) -> list[Any]:
        return [m for m in self.rx if m.get_msgId() == msg_id]


class Rig:
    """Ground core + fake UAVs on a manual clock; bytes move through lists each step."""

    def __init__(self, **settings: Any) -> None:
        self.clock = ManualClock(100.0)
        self.core = GroundCore(load_scenario(MISSION), KEY, IDS, GroundCoreSettings(**settings),
                               signing_clock=lambda: UNIX0 + self.clock.now_s())
        self.uavs = {sid: FakeUav(sid, self.clock) for sid in IDS}
        self.core.begin(self.clock.now_s())

    def step(self, dt_s: float = 0.01) -> float:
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
        return t

    def run(self, seconds: float, until: Any = None) -> float:
        t_end = self.clock.now_s() + seconds
        while self.clock.now_s() < t_end:
            self.step()
            if until is not None and until():
                break
        return self.clock.now_s()

    def report(self, sid: int, corners: list[tuple[float, float]], report_id: int = 1) -> None:
        u = self.uavs[sid]
        xs = [c[0] for c in corners] + [0.0] * (8 - len(corners))
        ys = [c[1] for c in corners] + [0.0] * (8 - len(corners))
        u.link.submit(u.link.mav.uavf_obstacle_report_encode(0, report_id, len(corners), xs, ys))


def _commands(u: FakeUav, command: int) -> list[Any]:
    return [m for m in u.of_type(mavlink.MAVLINK_MSG_ID_COMMAND_LONG) if m.command == command]


def test_map_gains_and_auto_start() -> None:
    rig = Rig(start_delay_s=1.5)
    core = rig.core
    t0 = rig.clock.now_s()
    rig.run(10.0, until=lambda: core.t_start_s is not None)
    for u in rig.uavs.values():
        assert u.maps.current_version == 1 and u.maps.current is not None
        assert u.maps.current.obstacle_count == 1  # the known obstacle A; the pop-up D is not in v1
        assert u.gains.current_version == 1
    for sid in IDS:
        st = core.uav(sid)
        assert st.maps.acked_version == 1 and 1 in st.map_applied_s
        assert st.gains.done and st.last_status["map_version"] == 1
    assert core.t_start_s is not None
    t_sent = rig.clock.now_s()
    assert core.t_start_s == pytest.approx(t_sent + 1.5)
    rig.run(0.5)
    for u in rig.uavs.values():
        starts = _commands(u, mavlink.MAV_CMD_MISSION_START)
        assert len(starts) == 1 and starts[0].param1 == pytest.approx(1.5) and starts[0].target_system == u.sid
    m = core.metrics(t0)
    assert m["t_start_s"] == pytest.approx(core.t_start_s - t0)
    assert m["map_versions_s"] == {"1": 0.0}
    assert set(m["links"]) == {"1", "2"} and all(lk["gains_done"] for lk in m["links"].values())
    assert m["links"]["1"]["codec"]["bad_signature"] == 0
    # 1 Hz heartbeat and timesync, the timesync on the core's clock
    hb = rig.uavs[1].of_type(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
    ts = rig.uavs[1].of_type(mavlink.MAVLINK_MSG_ID_TIMESYNC)
    assert len(hb) >= 2 and ts and all(abs(x.ts1 / 1e9 - t0) < 20.0 for x in ts)


def test_no_start_before_all_ready() -> None:
    rig = Rig()
    rig.core.begin(rig.clock.now_s())  # a second begin does nothing (no second map v1)
    rig.uavs[2].send_status = False
    rig.run(5.0)
    assert rig.core.t_start_s is None and not rig.core.all_ready()
    assert not _commands(rig.uavs[1], mavlink.MAV_CMD_MISSION_START)


def test_neighbour_relay() -> None:
    rig = Rig()
    u1 = rig.uavs[1]
    u1.link.offer(u1.link.mav.uavf_state_enu_encode(1234, 1, 10.0, 20.0, 0.0, 25.0, 0.0, 0.0), source=1)
    rig.run(0.5)
    got = rig.uavs[2].of_type(mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU)
    assert len(got) == 1 and got[0].source_system == 1 and got[0].x_m == 10.0 and got[0].time_boot_ms == 1234
    assert not u1.of_type(mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU)
    assert rig.core.uav(1).states_rx == 1 and rig.core.uav(2).states_rx == 0


def test_obstacle_report_new_version_then_duplicates() -> None:
    rig = Rig()
    rig.run(10.0, until=lambda: rig.core.t_start_s is not None)
    rig.report(1, D_CORNERS, report_id=7)
    rig.run(10.0, until=lambda: all(u.maps.current_version == 2 for u in rig.uavs.values()))
    assert rig.core.authority.version == 2
    for u in rig.uavs.values():
        assert u.maps.current_version == 2 and u.maps.current is not None and u.maps.current.obstacle_count == 2
    assert rig.core.reports[-1]["map_version"] == 2 and rig.core.reports[-1]["from"] == 1
    # the same obstacle again (by the identity rule: corners 3 m off), from the other UAV, and the known A
    shifted = [(x + 3.0, y - 2.0) for x, y in D_CORNERS]
    rig.report(2, shifted, report_id=1)
    rig.report(1, [(550.0, 0.0), (620.0, 0.0), (620.0, 60.0), (550.0, 60.0)], report_id=8)
    rig.run(3.0)
    assert rig.core.authority.version == 2 and len(rig.core.reports) == 3
    assert all("map_version" not in r for r in rig.core.reports[1:])
    assert all(u.maps.current_version == 2 for u in rig.uavs.values())
    assert rig.core.metrics(0.0)["map_history"] == [(1, 1), (2, 2)]


def test_operator_commands() -> None:
    rig = Rig(auto_start=False)
    core = rig.core
    t = rig.run(5.0)
    assert core.all_ready() and core.t_start_s is None  # no auto start
    st = core.on_operator("status", t)
    assert st["ok"] and st["status"]["map_version"] == 1 and not st["status"]["started"]
    assert set(st["status"]["uavs"]) == set(IDS) and st["status"]["uavs"][1]["gains_done"]
    start = core.on_operator("start", t)  # the answer names what was sent, to whom (groundstation.operator)
    assert start["ok"] and start["sent"]["name"] == "MAV_CMD_MISSION_START" and start["sent"]["uavs"] == list(IDS)
    assert core.t_start_s == pytest.approx(t + 2.0)
    hold = core.on_operator("hold", t)
    assert hold["ok"] and hold["sent"]["name"] == "MAV_CMD_UAVF_SET_FLIGHT_MODE" and hold["sent"]["params"][0] == 3.0
    rig.run(0.5)
    for u in rig.uavs.values():
        assert len(_commands(u, mavlink.MAV_CMD_MISSION_START)) == 1
        modes = _commands(u, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE)
        assert [m.param1 for m in modes] == [float(mavlink.UAVF_FLIGHT_MODE_HOLD)]
    t = rig.clock.now_s()
    assert core.on_operator("obstacle 850 -40 900 -40 900 0", t) == {"ok": True, "map_version": 2}
    assert core.on_operator("obstacle 851 -40 901 -40 901 0", t) == {"ok": True, "note": "already known"}
    bad = core.on_operator("obstacle 1 2 3", t)
    assert not bad["ok"] and "3 corners" in bad["error"]
    unknown = core.on_operator("fly", t)
    assert unknown["ok"] is False and "unknown command 'fly'" in unknown["error"]
    assert core.on_operator("", t) == {"ok": False, "error": "empty command"}
    rig.run(10.0, until=lambda: all(u.maps.current_version == 2 for u in rig.uavs.values()))
    assert all(u.maps.current_version == 2 for u in rig.uavs.values())
    assert not core.finished and core.on_operator("stop", t) == {"ok": True} and core.finished


def test_startup_timeout_sets_failed() -> None:
    rig = Rig(startup_timeout_s=3.0)
    rig.uavs[1].send_status = False
    rig.run(2.5)
    assert rig.core.failed is None
    rig.run(1.0)
    assert rig.core.failed is not None and "not started after 3 s" in rig.core.failed
    assert rig.core.t_start_s is None and not rig.core.finished


def test_duration_finishes() -> None:
    rig = Rig(start_delay_s=0.5, duration_s=2.0)
    rig.run(10.0, until=lambda: rig.core.t_start_s is not None)
    assert rig.core.t_start_s is not None and not rig.core.finished
    rig.run(2.4)
    assert not rig.core.finished
    rig.run(0.2)
    assert rig.core.finished and rig.core.failed is None


def test_settings_and_ids_validated() -> None:
    with pytest.raises(SettingError, match="start_delay_s"):
        GroundCoreSettings(start_delay_s=-1.0)
    with pytest.raises(SettingError, match="system_id"):
        GroundCoreSettings(system_id=0)
    with pytest.raises(SettingError, match="duration_s"):
        GroundCoreSettings(duration_s=float("nan"))
    mission = load_scenario(MISSION)
    with pytest.raises(SettingError, match="not a vehicle id"):
        GroundCore(mission, None, [1, 9])
    with pytest.raises(SettingError, match="duplicate"):
        GroundCore(mission, None, [1, 1])


# ------------------------------------------------------------------ ground-link addresses
@pytest.mark.parametrize(("text", "kind", "where", "baud"), [
    ("/dev/ttyUSB0", "serial", "/dev/ttyUSB0", None),
    ("/dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0", 57600),
    ("serial:/dev/ttyUSB0", "serial", "/dev/ttyUSB0", None),
    ("serial:/dev/ttyUSB0:115200", "serial", "/dev/ttyUSB0", 115200),
    ("serial:///dev/ttyS1:9600", "serial", "/dev/ttyS1", 9600),
    ("COM3:57600", "serial", "COM3", 57600),
    ("udpin:0.0.0.0:14551", "udpin", "0.0.0.0", 14551),
    ("udpout:127.0.0.1:14552", "udpout", "127.0.0.1", 14552),
    ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
])
def test_ground_link_addresses(text: str, kind: str, where: str, baud: int | None) -> None:
    a = parse_ground_link(text)
    assert (a.scheme, a.host, a.port) == (kind, where, baud)


@pytest.mark.parametrize("text", ["", "serial:", "serial:/dev/ttyUSB0:fast", "serial:/dev/ttyUSB0:0", "ftp:x:1",
                                  "tcpin:0.0.0.0:5760"])
def test_bad_ground_link_addresses(text: str) -> None:
    with pytest.raises(LinkAddressError):
        parse_ground_link(text)


def test_link_option() -> None:
    assert parse_link_option("/dev/pts/5:1") == ("/dev/pts/5", 1)  # today's DEVICE:SYSID
    assert parse_link_option("/dev/ttyUSB0:57600:2") == ("/dev/ttyUSB0:57600", 2)
    assert parse_link_option("serial:/dev/ttyUSB0:115200:3") == ("serial:/dev/ttyUSB0:115200", 3)
    assert parse_link_option("udpin:0.0.0.0:14551:4") == ("udpin:0.0.0.0:14551", 4)
    for bad in ("/dev/ttyUSB0", "/dev/ttyUSB0:57600", "/dev/ttyUSB0:x", ":1"):
        with pytest.raises(LinkAddressError):
            parse_link_option(bad)


def test_gcs_config_links(tmp_path: Path) -> None:
    from groundstation.gcs import load_gcs_config
    from onboard.errors import ConfigError

    cfg = load_gcs_config(str(ROOT / "deploy" / "gcs.example.yaml"), {})
    assert [lk.system_id for lk in cfg.links] == [1, 2, 3, 4]
    assert [str(lk.link_address()) for lk in cfg.links][:2] == ["/dev/ttyUSB0", "/dev/ttyUSB1:57600"]
    assert cfg.links[2].link_address().scheme == "serial"
    cli = load_gcs_config(None, {"links": ["/dev/pts/5:1", "serial:/dev/ttyUSB0:115200:2"], "mission_file": "m.yaml",
                                 "key_file": "k", "speedup": 4.0})
    assert [(lk.link_address().host, lk.link_address().port, lk.system_id) for lk in cli.links] == [
        ("/dev/pts/5", None, 1), ("/dev/ttyUSB0", 115200, 2)]
    assert cli.core_settings().start_delay_s == 0.5
    base = {"mission_file": "m.yaml", "key_file": "k"}
    with pytest.raises(ConfigError, match="speedup"):
        load_gcs_config(None, {"links": ["/dev/pts/5:1"], "speedup": 200.0, **base})
    with pytest.raises(ConfigError, match="ADDRESS:SYSID"):
        load_gcs_config(None, {"links": ["/dev/ttyUSB0:57600"], **base})
    bad = tmp_path / "gcs.yaml"
    bad.write_text("links: [{address: 'ftp:x:1', system_id: 1}]\nmission_file: m.yaml\nkey_file: k\n")
    with pytest.raises(ConfigError, match=r"links\[0\]\.address"):
        load_gcs_config(str(bad), {})


def test_gains_sender_is_idle_only_when_it_has_nothing_left_to_send() -> None:
    """The scheduler's idle fast path skips a source only when ``pull_idle`` says it would send nothing."""
    from groundstation.authority import GainsSender, mission_gains

    g = GainsSender(1)
    assert g.pull_idle() and g.next_message(0.0) is None  # no gains yet
    g.set_gains(1, mission_gains(load_scenario(MISSION)))
    assert not g.pull_idle() and g.next_message(0.0) is not None
    g.on_status(1)
    assert g.pull_idle() and g.next_message(10.0) is None


# ---------------------------------------------------------------- issue 12: acknowledged commands, liveness, rejoin
def _ack_all(rig: Rig, sid: int, result: int = mavlink.MAV_RESULT_ACCEPTED) -> None:
    """Make the fake UAV answer every COMMAND_LONG it got so far (once each)."""
    u = rig.uavs[sid]
    done = getattr(u, "_acked", 0)
    cmds = u.of_type(mavlink.MAVLINK_MSG_ID_COMMAND_LONG)
    for m in cmds[done:]:
        u.link.submit(u.link.mav.command_ack_encode(m.command, result, 0, 0, 255, 190))
    u._acked = len(cmds)  # type: ignore[attr-defined]


def test_unacknowledged_start_is_retried_then_reported_failed() -> None:
    rig = Rig(command_retry_s=0.5, command_timeout_s=3.0)
    core = rig.core
    rig.run(10.0, until=lambda: core.t_start_s is not None)
    assert core.t_start_s is not None
    t_sent = rig.clock.now_s()
    for _ in range(100):  # UAV 1 acknowledges, UAV 2 stays silent about commands
        rig.step()
        _ack_all(rig, 1)
    rig.run(3.5)
    starts_2 = _commands(rig.uavs[2], mavlink.MAV_CMD_MISSION_START)
    starts_1 = _commands(rig.uavs[1], mavlink.MAV_CMD_MISSION_START)
    assert len(starts_1) == 1 and 5 <= len(starts_2) <= 7  # every 0.5 s for 3 s
    # the retries carry the remaining delay, then the mission time already elapsed (param2)
    assert starts_2[0].param1 == pytest.approx(2.0) and starts_2[0].param2 == 0.0
    assert starts_2[-1].param1 == 0.0 and starts_2[-1].param2 == pytest.approx(0.5, abs=0.05)  # last try 2.5 s after the first
    st = core.status()
    assert st["uavs"][1]["start_acknowledged"] and st["uavs"][1]["started"]
    assert not st["uavs"][2]["started"] and not st["all_started"]
    assert st["uavs"][2]["commands"][str(mavlink.MAV_CMD_MISSION_START)]["state"] == "failed"
    failed = [e for e in core.events if e["kind"] == "command_failed"]
    assert [e["uav"] for e in failed] == [2] and failed[0]["t_s"] - t_sent == pytest.approx(3.0, abs=0.05)


def test_flight_mode_command_acknowledged_and_refusal_reported() -> None:
    rig = Rig(auto_start=False)
    t = rig.run(3.0)
    rig.core.on_operator("hold", t)
    rig.step()
    rig.step()
    _ack_all(rig, 1)
    _ack_all(rig, 2, mavlink.MAV_RESULT_UNSUPPORTED)
    rig.run(2.0)
    st = rig.core.status()["uavs"]
    key = str(mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE)
    assert st[1]["commands"][key]["state"] == "acked" and st[1]["commands"][key]["attempts"] == 1
    assert st[2]["commands"][key]["state"] == "rejected"
    assert len(_commands(rig.uavs[1], mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE)) == 1
    assert [e["uav"] for e in rig.core.events if e["kind"] == "command_rejected"] == [2]


def test_silent_uav_is_announced_lost_with_its_age_and_back() -> None:
    rig = Rig(uav_lost_s=3.0)
    rig.run(3.0)
    rig.uavs[2].send_status = False  # UAV 2 goes silent
    t_silent = rig.clock.now_s()
    rig.run(5.0)
    core = rig.core
    st = core.status()["uavs"]
    assert st[2]["lost"] and st[2]["heard_age_s"] > 3.0 and not st[1]["lost"]
    lost = [e for e in core.events if e["kind"] == "uav_lost"]
    assert [e["uav"] for e in lost] == [2] and lost[0]["t_s"] - core.uav(2).last_heard_s == pytest.approx(3.0, abs=0.02)
    assert lost[0]["t_s"] - t_silent <= 3.0
    texts = [bytes(m.text.encode() if isinstance(m.text, str) else m.text)
             for m in rig.uavs[1].of_type(mavlink.MAVLINK_MSG_ID_STATUSTEXT)]
    assert any(b"UAV 2 lost" in x for x in texts)  # the fleet is told
    assert not rig.uavs[2].of_type(mavlink.MAVLINK_MSG_ID_STATUSTEXT) or all(
        "UAV 2 lost" not in str(m.text) for m in rig.uavs[2].of_type(mavlink.MAVLINK_MSG_ID_STATUSTEXT))
    rig.uavs[2].send_status = True
    rig.run(1.5)
    assert not core.status()["uavs"][2]["lost"] and [e["kind"] for e in core.events if e["uav"] == 2][-1] == "uav_back"


def test_restart_seen_in_link_status_resends_gains_and_map() -> None:
    rig = Rig()
    core = rig.core
    rig.run(10.0, until=lambda: core.all_ready())
    rig.run(1.5)
    assert core.uav(2).gains.done and core.uav(2).maps.state == "done"
    # UAV 2's process restarts: a fresh receiver and assembler (versions 0)
    u = rig.uavs[2]
    u.maps = MapReceiver()
    u.gains = GainsAssembler()
    u.link.add_source(u.maps.next_message)
    rig.run(6.0, until=lambda: u.maps.current_version == 1 and u.gains.current_version == 1)
    assert u.maps.current_version == 1 and u.gains.current_version == 1
    assert core.uav(2).restarts == 1 and core.status()["uavs"][2]["restarts"] == 1
    assert [e["kind"] for e in core.events if e["uav"] == 2] == ["uav_restarted"]


def test_restarted_ground_restores_the_journalled_start_and_does_not_start_again(tmp_path: Path) -> None:
    """The journal records the mission start; a restarted core adopts it before any UAV reports (issue 12)."""
    from groundstation.journal import MapJournal

    mission = load_scenario(MISSION)
    jpath = tmp_path / "gcs_journal.jsonl"
    rig = Rig(start_delay_s=1.0)
    journal = MapJournal.open(jpath, mission)
    rig.core = GroundCore(mission, KEY, IDS, GroundCoreSettings(start_delay_s=1.0),
                          signing_clock=lambda: UNIX0 + rig.clock.now_s(), journal=journal)
    rig.core.begin(rig.clock.now_s())
    rig.run(10.0, until=lambda: rig.core.t_start_s is not None)
    t_start = rig.core.t_start_s
    assert t_start is not None
    rig.run(3.0)
    starts_before = {sid: len(_commands(u, mavlink.MAV_CMD_MISSION_START)) for sid, u in rig.uavs.items()}
    assert all(n >= 1 for n in starts_before.values())
    journal.close()
    assert MapJournal.open(jpath, mission).start == (pytest.approx(t_start), pytest.approx(UNIX0 + t_start, abs=1e-3))

    # the ground process restarts 2 s later on a clock with another origin (a new process's monotonic
    # clock); the fake UAVs hold map v1 and gains and report them, but send no HEARTBEAT (nothing ACTIVE)
    rig.clock.advance(2.0)
    offset_s = -500.0
    journal = MapJournal.open(jpath, mission)
    rig.core = GroundCore(mission, KEY, IDS, GroundCoreSettings(start_delay_s=1.0),
                          signing_clock=lambda: UNIX0 + rig.clock.now_s(), journal=journal)

    class _Shifted:
        def __init__(self, core: GroundCore) -> None:
            self.core = core

        def __getattr__(self, name: str) -> Any:
            attr = getattr(self.core, name)
            if name in ("begin", "tick"):
                return lambda t: attr(t + offset_s)
            if name in ("receive",):
                return lambda sid, data, t: attr(sid, data, t + offset_s)
            if name == "transmit":
                return lambda sid, t: attr(sid, t + offset_s)
            return attr

    core = rig.core
    rig.core = _Shifted(core)  # type: ignore[assignment]
    now = rig.clock.now_s()
    rig.core.begin(now)
    # mission time on the new ground clock: the same as before the restart
    assert core.t_start_s == pytest.approx(t_start + offset_s)
    assert [e["kind"] for e in core.events] == ["mission_adopted"]
    rig.run(6.0)
    assert core.all_ready()
    for sid, u in rig.uavs.items():
        assert len(_commands(u, mavlink.MAV_CMD_MISSION_START)) == starts_before[sid]  # no second start
    assert core.t_start_s == pytest.approx(t_start + offset_s)
    assert core.status()["started"]


def test_journalled_start_of_a_finished_mission_is_not_adopted(tmp_path: Path) -> None:
    """After ``stop`` (an ``end`` record) or beyond the duration, a new ground starts the mission afresh."""
    from groundstation.journal import MapJournal

    mission = load_scenario(MISSION)
    jpath = tmp_path / "j.jsonl"
    j = MapJournal.open(jpath, mission)
    j.record_start(10.0, UNIX0 + 10.0)
    j.close()
    j = MapJournal.open(jpath, mission)
    assert j.start == (10.0, UNIX0 + 10.0)
    j.record_end(20.0, UNIX0 + 20.0)
    j.close()
    assert MapJournal.open(jpath, mission).start is None

    j = MapJournal.open(tmp_path / "k.jsonl", mission)
    j.record_start(10.0, UNIX0 + 10.0)
    core = GroundCore(mission, KEY, IDS, GroundCoreSettings(duration_s=60.0), signing_clock=lambda: UNIX0 + 100.0,
                      journal=j)
    core.begin(0.0)
    assert core.t_start_s is None and j.start is None  # 90 s after a 60 s mission's start: over


class _LateRig(Rig):
    """UAV ``down`` is not up: what the ground sends it is lost, and it sends nothing (its program waits for
    its autopilot)."""

    def __init__(self, down: int, **settings: Any) -> None:
        super().__init__(**settings)
        self.down: int | None = down

    def step(self, dt_s: float = 0.01) -> float:
        t = self.clock.advance(dt_s)
        for sid, u in self.uavs.items():
            frames = self.core.transmit(sid, t)
            if sid == self.down:
                continue
            u.tick(t)
            for f in frames:
                u.receive(f, t)
            for f in u.link.transmit(t):
                self.core.receive(sid, f, t)
        self.core.tick(t)
        return t


def test_a_uav_up_after_the_map_was_given_up_gets_it_when_its_status_arrives(caplog: pytest.LogCaptureFixture) -> None:
    """Issue 16: every real-SITL gcs.log had an ERROR 'map transfer ... failed' per UAV (the onboard programs
    wait ~50 s for their autopilots; the ground gives up after 30 re-announces, 12 s).  Now a warning, the map
    goes again on the UAV's first status, and the mission starts."""
    import logging

    caplog.set_level(logging.INFO)
    rig = _LateRig(down=2)
    core = rig.core
    rig.run(15.0)
    assert core.uav(2).maps.state == "failed" and core.uav(1).maps.state == "done"
    assert core.t_start_s is None
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert any("unanswered" in r.getMessage() and r.levelno == logging.WARNING for r in caplog.records)
    rig.down = None  # UAV 2's program is up
    rig.run(10.0, until=lambda: core.t_start_s is not None)
    st = core.uav(2)
    assert st.maps.state == "done" and st.maps.counters.retries == 1 and st.maps.acked_version == 1
    assert rig.uavs[2].maps.current_version == 1 and core.t_start_s is not None
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert core.metrics(100.0)["links"]["2"]["map_sender"]["retries"] == 1


def test_a_removed_obstacle_stays_removed_across_a_ground_restart(tmp_path: Path) -> None:
    """``obstacle remove``: the next version without it, journalled; a restarted authority rebuilds the same map."""
    from groundstation.authority import MapAuthority, ObstacleRefused
    from groundstation.journal import MapJournal
    from onboard.link.mapcodec import map_crc32

    mission = load_scenario(MISSION)
    jpath = tmp_path / "j.jsonl"
    j = MapJournal.open(jpath, mission)
    a = MapAuthority(mission, j)
    n0 = len(a.world.obstacles)
    a.add_obstacle([(5000.0, -20.0), (5040.0, -20.0), (5040.0, 20.0), (5000.0, 20.0)])
    a.add_obstacle([(6000.0, 0.0), (6050.0, 0.0), (6020.0, 40.0)])
    with pytest.raises(ObstacleRefused, match="no obstacle 99"):
        a.remove_obstacle(98)
    assert a.version == 3
    content = a.remove_obstacle(n0)  # the first operator obstacle
    assert content.version == 4 and len(a.world.obstacles) == n0 + 1 and a.last_change is None
    assert float(a.world.obstacles[-1].vertices_m[:, 0].min()) == 6000.0
    crc, listed = map_crc32(a.content), [o.vertices_m.tolist() for o in a.world.obstacles]
    j.close()
    b = MapAuthority(mission, MapJournal.open(jpath, mission))
    assert b.version == 4 and map_crc32(b.content) == crc
    assert [o.vertices_m.tolist() for o in b.world.obstacles] == listed


def test_a_restarted_ground_of_a_sped_up_run_adopts_the_mission_time_of_its_own_clock(tmp_path: Path) -> None:
    """At ``clock_rate`` 2 (``--speedup 2``) the journal's wall-clock stamps are converted: 10 wall s after the
    start is 20 s of mission (before: 10 s, so a restarted ground's mission clock ran 10 s behind the UAVs')."""
    from groundstation.journal import MapJournal

    mission = load_scenario(MISSION)
    jpath = tmp_path / "gcs_journal.jsonl"
    ground_s = [100.0]

    def wall() -> float:  # the wall clock runs at half the ground clock's rate
        return UNIX0 + ground_s[0] / 2.0

    settings = GroundCoreSettings(start_delay_s=1.0, clock_rate=2.0)
    journal = MapJournal.open(jpath, mission)
    core = GroundCore(mission, KEY, IDS, settings, signing_clock=wall, journal=journal)
    core.begin(ground_s[0])
    core.start_mission(ground_s[0])
    t_start = core.t_start_s
    assert t_start == pytest.approx(101.0)
    journal.close()
    # the mission starts 1 ground s = 0.5 wall s after the command
    assert MapJournal.open(jpath, mission).start == (pytest.approx(101.0), pytest.approx(wall() + 0.5))
    ground_s[0] = 121.0  # the ground restarts 20 ground s (10 wall s) after the start, same clock origin
    core = GroundCore(mission, KEY, IDS, settings, signing_clock=wall, journal=MapJournal.open(jpath, mission))
    core.begin(ground_s[0])
    assert [e["kind"] for e in core.events] == ["mission_adopted"]
    assert core.t_start_s == pytest.approx(t_start)
    assert "t=20.0s" in core.events[0]["text"]
    with pytest.raises(SettingError, match="clock_rate"):
        GroundCoreSettings(clock_rate=0.0)


def test_the_operators_formation_error_compares_states_of_one_instant() -> None:
    """The snapshot's per-UAV ``formation_error_m`` brings each UAV's last state to the latest one's mission time.

    Four UAVs exactly in their slots, flying the formation's course at its speed, whose states were sampled up to
    120 ms apart: the error is 0 (before, 25 m/s x 0.04 s = 1 m along track: uavf run's progress line read a
    steady "form err 1.00 m" on paper_square while its RMS error after forming was 0.17 m).
    """
    import math

    import numpy as np

    from groundstation.operator import snapshot

    sc = load_scenario(MISSION)
    ids = [v.id for v in sc.vehicles]
    core = GroundCore(sc, KEY, ids, GroundCoreSettings(), signing_clock=lambda: UNIX0)
    slots = core.commanded.formation_model().positions_enu_m()[:, :2]
    course = math.radians(sc.formation.course_deg)
    v = sc.formation.speed_m_s * np.array([math.sin(course), math.cos(course)])  # compass course to ENU
    for k, (sid, t_ms) in enumerate(zip(ids, (12_000, 12_040, 12_120, 12_080), strict=True)):
        p = slots[k] + v * (t_ms / 1000.0)
        msg = mavlink.MAVLink_uavf_state_enu_message(t_ms, sid, p[0], p[1], 0.0, v[0], v[1], 0.0, 0.0, 0.0, 0.0)
        msg._header = mavlink.MAVLink_header(msg.id, srcSystem=sid, srcComponent=191)  # as if from its link
        core.on_uav_message(sid, msg, 12.2)
    assert core.uav(2).state_time_s == 12.04
    errs = [u["formation_error_m"] for u in snapshot(core, 12.2)["uavs"]]
    assert len(errs) == 4 and max(errs) < 1e-6, errs

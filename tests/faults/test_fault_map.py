"""Map integrity faults (issue 12: defects 1 and 2, weaknesses 12c and 12d).

* a ground station restarted mid-flight (from its journal, and without one)
  in fast time: the real ground and autonomy cores of
  :func:`sitl_scenarios.fasttime.simulator.simulate`, the ground core swapped
  for a new one at a chosen instant;
* the journal: restart, a damaged tail, another mission's journal;
* an out-of-range obstacle that must change nothing;
* an operator obstacle over the fleet, refused unless confirmed;
* an edge through an obstacle, refused by the onboard core's own receiver.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import sitl_scenarios.fasttime.simulator as simulator
from groundstation.authority import MapAuthority, ObstacleCoversUav, ObstacleRefused
from groundstation.core import GroundCore
from groundstation.journal import JournalError, MapJournal
from onboard.core.node import OnboardNode
from onboard.geometry.planar import ConvexPolygon, distance_point_polygon
from onboard.link.mapcodec import map_crc32
from onboard.link.mapsync import MapApplied
from onboard.mission.schema import Scenario, load_scenario

pytestmark = pytest.mark.faults

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml"
SQUARE = ROOT / "sitl_scenarios" / "paper_square.yaml"
#: an obstacle the operator adds after the restart, across the regrouped fleet's course (without it the four
#: UAVs cross x = 1250..1300 m at y = 67..88 m, 51.7..52.5 s)
E_CORNERS = [(1250.0, 40.0), (1300.0, 40.0), (1300.0, 110.0), (1250.0, 110.0)]
D_CORNERS = [(850.0, -40.0), (900.0, -40.0), (900.0, 0.0), (850.0, 0.0)]
RESTART_S = 36.0  # after the pop-up D (detected near 26 s) became map v2 everywhere


@pytest.fixture(scope="module")
def short() -> Scenario:
    return load_scenario(SHORT)


# ------------------------------------------------------------------ restart in fast time
class _SchedView:
    """``ground.link(uid).sched`` as the simulator keeps it: always the current core's scheduler."""

    def __init__(self, owner: _RestartingGround, uid: int) -> None:
        self._owner, self._uid = owner, uid

    @property
    def quiescent(self) -> bool:
        return bool(self._owner.core.link(self._uid).sched.quiescent)

    def quiet_at(self, now_s: float) -> bool:
        return bool(self._owner.core.link(self._uid).sched.quiet_at(now_s))


class _LinkView:
    def __init__(self, owner: _RestartingGround, uid: int) -> None:
        self.sched = _SchedView(owner, uid)


class _RestartingGround:
    """Stands for the simulator's GroundCore; at ``RESTART_S`` the core is replaced by a new one
    (the old one's state is lost, as in a crash), which then adds obstacle E as the operator would."""

    journal_dir: Path
    use_journal = True
    instances: list[_RestartingGround] = []

    def __init__(self, mission: Scenario, key: Any, ids: Any, settings: Any, **kw: Any) -> None:
        self._args = (mission, key, list(ids), settings)
        self._kw = kw
        self.journal_path = self.journal_dir / "gcs_journal.jsonl"
        self.core = self._new_core()
        self.cores = [self.core]
        self.restarted = False
        self.answer: dict[str, Any] = {}
        self.t_obstacle_s = float("nan")
        _RestartingGround.instances.append(self)

    def _new_core(self) -> GroundCore:
        kw = dict(self._kw)
        if self.use_journal:
            kw["journal"] = MapJournal.open(self.journal_path, self._args[0])
        return GroundCore(*self._args, **kw)

    def link(self, uid: int) -> Any:
        return _LinkView(self, uid)

    def tick(self, t_s: float) -> None:
        if not self.restarted and t_s >= RESTART_S:
            self.restarted = True
            old = self.core
            journal = getattr(old.authority, "journal", None)
            if journal is not None:
                journal.close()
            self.core = self._new_core()
            self.core.begin(t_s)
            self.core.t_start_s = old.t_start_s  # (the MISSION_START resend is the liveness work's concern)
            self.cores.append(self.core)
        if self.restarted and not self.answer and t_s >= RESTART_S + 1.0:
            self.t_obstacle_s = t_s
            self.answer = self.core.on_operator("obstacle " + " ".join(f"{x} {y}" for x, y in E_CORNERS), t_s)
        self.core.tick(t_s)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.core, name)


def _fly_with_restart(short: Scenario, tmp_path: Path, use_journal: bool) -> tuple[Any, dict[int, Any], _RestartingGround]:
    nodes: dict[int, Any] = {}

    class Node(OnboardNode):
        def __init__(self, core: Any, *a: Any, **k: Any) -> None:
            super().__init__(core, *a, **k)
            nodes[core.system_id] = self
            self.applied: list[tuple[int, int]] = []  # (version, whole-map CRC) of every map applied
            inner = core.maps.on_message

            def record(msg: Any, t_s: float) -> list[Any]:
                ev = inner(msg, t_s)
                self.applied += [(e.map.version, map_crc32(e.map)) for e in ev if isinstance(e, MapApplied)]
                return ev

            core.maps.on_message = record

    _RestartingGround.journal_dir = tmp_path
    _RestartingGround.use_journal = use_journal
    _RestartingGround.instances = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simulator, "OnboardNode", Node)
        mp.setattr(simulator, "GroundCore", _RestartingGround)
        result = simulator.simulate(short)
    (ground,) = _RestartingGround.instances
    return result, nodes, ground


@pytest.mark.parametrize("use_journal", [True, False], ids=["journal", "journal-lost"])
def test_ground_restart_mid_flight_then_obstacle_every_uav_applies_it_once_and_avoids_it(
    short: Scenario, tmp_path: Path, use_journal: bool
) -> None:
    """Defect 1: after a restart, the operator's new obstacle reaches every UAV under a new version."""
    result, nodes, ground = _fly_with_restart(short, tmp_path, use_journal)
    assert ground.restarted and ground.answer.get("ok"), ground.answer
    first, second = ground.cores
    v_before = first.authority.version
    assert v_before >= 2  # the pop-up D was in the map before the restart
    new_v = ground.answer["map_version"]
    assert new_v > v_before  # never a version the first life issued
    if use_journal:
        assert second.authority.restored_version == v_before
    final = second.authority
    e = ConvexPolygon(np.asarray(E_CORNERS))
    assert final.is_known(e)
    for idx, uid in enumerate(sorted(nodes)):
        nd = nodes[uid]
        assert nd.core.maps.current_version == final.version
        ground_crc = map_crc32(final.content_for(idx))
        assert map_crc32(nd.core.maps.current) == ground_crc
        versions = [v for v, _ in nd.applied]
        assert len(versions) == len(set(versions))  # every version applied at most once
        assert versions.count(final.version) == 1 and (final.version, ground_crc) in nd.applied
        # what the ground believes the UAV holds is what it holds
        assert second.uav(uid).maps.state == "done"
    # no UAV entered obstacle E (nor D)
    p = result.position_m
    for corners in (E_CORNERS, D_CORNERS):
        poly = ConvexPolygon(np.asarray(corners))
        dmin = min(distance_point_polygon(p[k, i, :2], poly) for k in range(len(p)) for i in range(p.shape[1]))
        assert dmin > 0.0, f"a UAV entered {corners}"
    # and they did fly past it (the test would prove nothing if they turned back)
    assert float(p[-1, :, 0].min()) > E_CORNERS[1][0]
    if use_journal:
        j = MapJournal.open(ground.journal_path, short)
        assert j.warnings == [] and j.max_version == final.version
        assert {uid: j.acked[uid][0] for uid in nodes} == {uid: final.version for uid in nodes}
        j.close()
    else:
        assert sum(second.uav(u).maps.counters.stale for u in nodes) >= 1  # the UAVs said so; the ground renumbered


# ------------------------------------------------------------------ journal
def test_restarted_authority_rebuilds_from_its_journal_and_numbers_above(short: Scenario, tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    a = MapAuthority(short, journal=MapJournal.open(path, short))
    a.add_obstacle(D_CORNERS)
    a.add_obstacle(E_CORNERS)
    crc, version = map_crc32(a.content), a.version
    assert version == 3
    assert a.journal is not None
    a.journal.close()
    b = MapAuthority(short, journal=MapJournal.open(path, short))
    assert b.version == 3 and map_crc32(b.content) == crc and b.restored_version == 3
    b.renumber_above(2)
    assert b.version == 4  # above everything issued, not above the argument only
    b.add_obstacle([(2000.0, 0.0), (2010.0, 0.0), (2010.0, 10.0)])
    assert b.version == 5


def test_damaged_journal_tail_keeps_the_valid_prefix_and_warns(short: Scenario, tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    a = MapAuthority(short, journal=MapJournal.open(path, short))
    a.add_obstacle(D_CORNERS)
    assert a.journal is not None
    a.journal.close()
    good = path.read_bytes()
    # a torn last write, then a bit-flipped line
    path.write_bytes(good + b'{"t":"map","version":3,"crc32":1')
    j = MapJournal.open(path, short)
    assert j.max_version == 2 and len(j.warnings) == 1 and "torn" in j.warnings[0]
    j.close()
    assert path.read_bytes() == good  # truncated to the valid prefix, so appends follow valid records
    lines = good.splitlines(keepends=True)
    flipped = lines[-1].replace(b'"version":2', b'"version":7')
    path.write_bytes(b"".join(lines[:-1]) + flipped)
    b = MapAuthority(short, journal=MapJournal.open(path, short))
    assert b.version == 1 and b.journal is not None and "CRC" in b.journal.warnings[0]
    b.add_obstacle(E_CORNERS)
    assert b.version == 2
    b.journal.close()
    again = MapJournal.open(path, short)
    assert again.warnings == [] and again.max_version == 2
    again.close()


def test_journal_of_another_mission_is_refused_with_a_clear_error(short: Scenario, tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    MapJournal.open(path, load_scenario(SQUARE)).close()
    with pytest.raises(JournalError, match="another mission.*paper_square") as exc:
        MapJournal.open(path, short)
    assert exc.value.exit_status == 2
    (tmp_path / "notes.txt").write_text("my notes\n")
    with pytest.raises(JournalError, match="not a ground-station journal"):
        MapJournal.open(tmp_path / "notes.txt", short)
    assert (tmp_path / "notes.txt").read_text() == "my notes\n"  # left alone


def test_gcs_config_puts_the_journal_next_to_the_logs(tmp_path: Path) -> None:
    from groundstation.config import load_gcs_config

    cfg = load_gcs_config(None, {"links": ["/dev/null:1"], "mission_file": str(SHORT), "key_file": "k",
                                 "log_dir": str(tmp_path / "logs")})
    assert cfg.journal_path() == tmp_path / "logs" / "gcs_journal.jsonl"
    yml = tmp_path / "gcs.yaml"
    yml.write_text("journal_file: state/j.jsonl\nmission_file: m.yaml\nkey_file: k\n"
                   "links: [{serial_device: /dev/null, system_id: 1}]\n")
    assert load_gcs_config(str(yml), {}).journal_path() == tmp_path / "state" / "j.jsonl"


# ------------------------------------------------------------------ defect 2
@pytest.mark.parametrize("corners, why", [
    ([(2.0e7, 0.0), (2.0e7 + 10, 0.0), (2.0e7, 10.0)], "beyond the link's limit"),
    ([(1000.0 + 50 * float(np.cos(a)), 50 * float(np.sin(a))) for a in np.linspace(0, 2 * np.pi, 300, endpoint=False)],
     "corners"),
], ids=["far", "300-corners"])
def test_out_of_range_obstacle_changes_nothing_and_later_obstacles_still_work(
    short: Scenario, corners: list[tuple[float, float]], why: str
) -> None:
    core = GroundCore(short, None, [1, 2, 3, 4])
    core.begin(0.0)
    before = (core.authority.version, map_crc32(core.authority.content), len(core.authority.world.obstacles))
    answer = core.on_operator("obstacle " + " ".join(f"{x!r} {y!r}" for x, y in corners), 1.0)
    assert answer["ok"] is False and why in answer["error"]
    assert (core.authority.version, map_crc32(core.authority.content), len(core.authority.world.obstacles)) == before
    with pytest.raises(ObstacleRefused):
        core.authority.add_obstacle(corners)
    # a later operator obstacle and a UAV pop-up report still make new versions that the link carries
    ok = core.on_operator("obstacle " + " ".join(f"{x} {y}" for x, y in E_CORNERS), 2.0)
    assert ok == {"ok": True, "map_version": 2}
    assert core.authority.add_obstacle(D_CORNERS) is not None and core.authority.version == 3
    for i in range(4):
        map_crc32(core.authority.content_for(i))  # encodes


# ------------------------------------------------------------------ 12d
def test_operator_obstacle_over_the_fleet_needs_confirmation(short: Scenario) -> None:
    core = GroundCore(short, None, [1, 2, 3, 4])
    core.begin(0.0)
    over_all = "obstacle -30 -30 30 -30 30 30 -30 30"
    answer = core.on_operator(over_all, 1.0)
    assert answer["ok"] is False and "whole fleet" in answer["error"] and "confirm" in answer["error"]
    assert core.authority.version == 1
    with pytest.raises(ObstacleCoversUav) as exc:
        core.authority.add_obstacle([(10, 10), (20, 10), (20, 20), (10, 20)], check_cover=True)
    assert exc.value.uav_ids == (1,)  # UAV 1 starts at (14, 13)
    assert core.on_operator(over_all + " confirm", 2.0) == {"ok": True, "map_version": 2}
    # an obstacle clear of every UAV needs no confirmation
    assert core.on_operator("obstacle " + " ".join(f"{x} {y}" for x, y in E_CORNERS), 3.0)["ok"] is True


# ------------------------------------------------------------------ 12c
def test_onboard_core_refuses_a_signed_map_with_an_edge_through_an_obstacle(short: Scenario) -> None:
    """The autonomy core's own receiver (default settings) against a CRC-consistent map with a bad edge."""
    from onboard.core.autonomy import AutonomyCore
    from onboard.geometry.planar import segment_intersects_interior
    from onboard.link.codec import MavCodec
    from onboard.link.dialect import uavf_mavlink as mavlink
    from onboard.link.mapcodec import GroundMap, encode_map
    from onboard.link.mapsync import FRAGMENT_BYTES, MapRejected

    core = AutonomyCore(short, 1, MavCodec(1, 191, None, link_id=1))
    good = MapAuthority(short).content_for(0)
    a_poly = ConvexPolygon(good.polygons[0])
    pairs = [(i, j) for i in range(len(good.vertices)) for j in range(i + 1, len(good.vertices))
             if segment_intersects_interior(good.vertices[i], good.vertices[j], a_poly)]
    bad = GroundMap.build(1, good.polygons, good.vertices, np.concatenate([good.edges, [pairs[0]]]))

    def transfer(m: GroundMap) -> list[Any]:
        blob = encode_map(m)
        import zlib

        n = -(-len(blob) // FRAGMENT_BYTES)
        ev = core.maps.on_message(mavlink.MAVLink_uavf_map_announce_message(
            1, 191, m.version, 0, 0, len(blob), zlib.crc32(blob), map_crc32(m), n, 0, 0), 0.0)
        for k in range(n):
            c = blob[k * FRAGMENT_BYTES:(k + 1) * FRAGMENT_BYTES]
            ev += core.maps.on_message(mavlink.MAVLink_uavf_map_fragment_message(
                1, 191, m.version, k, len(c), list(c) + [0] * (FRAGMENT_BYTES - len(c))), 0.0)
        return ev

    ev = transfer(bad)
    assert isinstance(ev[-1], MapRejected) and "cross an obstacle" in ev[-1].reason
    assert core.maps.current is None and core.maps.next_message(0.0).status == mavlink.UAVF_MAP_ACK_INVALID_CONTENT
    ev = transfer(good)
    assert isinstance(ev[-1], MapApplied) and core.maps.current == good

"""Reliable versioned map transfer: sans-IO state machines over a simulated lossy, noisy, signed link."""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, field

import numpy as np
import pytest

from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.keys import SigningKey
from onboard.link.mapcodec import GroundMap, MapFormatError, encode_map, map_crc32
from onboard.link.mapsync import (
    FRAGMENT_BYTES,
    MapApplied,
    MapReceiver,
    MapRejected,
    MapSender,
    ReceiverSettings,
    SenderSettings,
)
from sitl_scenarios.serial_link import LinkSettings, WireModel

KEY = SigningKey(bytes(range(32)))
#: Receiver settings for the synthetic maps below: their random edges cross their obstacles (no edge check).
SYNTH = ReceiverSettings(edge_buffer_m=None)


def square(cx: float, cy: float, r: float) -> np.ndarray:
    return np.array([[cx - r, cy - r], [cx + r, cy - r], [cx + r, cy + r], [cx - r, cy + r]])


def make_map(n_obst: int, version: int, seed: int = 0, density: float = 0.15) -> GroundMap:
    rng = np.random.default_rng(seed)
    polys = [square(*rng.uniform(-500, 500, 2), rng.uniform(5, 30)) for _ in range(n_obst)]
    verts = np.concatenate(polys + [np.array([[-600.0, -600.0], [600.0, 600.0]])])
    iu = np.array(np.triu_indices(len(verts), 1)).T
    return GroundMap.build(version, polys, verts, iu[rng.random(len(iu)) < density])


def popup(old: GroundMap, version: int) -> GroundMap:
    n0 = len(old.vertices)
    pop = square(3.0, 4.0, 12.0)
    keep = old.edges[np.arange(len(old.edges)) % 17 != 0]
    new_e = np.concatenate([keep, [[0, n0], [n0, n0 + 1], [n0 + 1, n0 + 2], [2, n0 + 3]]])
    return GroundMap.build(version, list(old.polygons) + [pop], np.concatenate([old.vertices, pop]), new_e)


@dataclass
class Sim:
    """Ground and one UAV over a simulated 11,520 B/s link, in simulated time."""

    frame_loss: float = 0.0
    ber: float = 0.0
    seed: int = 0
    latency_s: float = 0.02
    compress: bool = False  # the uncompressed blob: the fragment counts these seeds were chosen for
    t_s: float = 0.0
    events: list[MapApplied | MapRejected] = field(default_factory=list)

    def __post_init__(self) -> None:
        clock = lambda: 1.7e9 + self.t_s  # noqa: E731
        s = LinkSettings(ber=self.ber, seed=self.seed, latency_s=self.latency_s)
        self.up, self.down = WireModel(s, 0), WireModel(s, 1)
        self.g = MavCodec(255, 190, KEY, clock=clock)
        self.a = MavCodec(1, 191, KEY, clock=clock)
        self.sender = MapSender(1, settings=SenderSettings(compress=self.compress))
        self.recv = MapReceiver(settings=SYNTH)
        self.rng = np.random.default_rng(self.seed + 99)

    def _tx(self, wire: WireModel, frame: bytes) -> None:
        if self.rng.random() < self.frame_loss:
            frame = bytes(len(frame))  # lost frame: the airtime is used, nothing arrives
        wire.transmit(frame, self.t_s)

    def step(self, dt_s: float = 0.002) -> None:
        self.t_s += dt_s
        t = self.t_s
        while self.up.capacity(t) > 0:
            msg = self.sender.next_message(t)
            if msg is None:
                break
            self._tx(self.up, self.g.encode(msg))
        for m in self.a.feed(self.up.due(t)):
            self.events += self.recv.on_message(m, t)
        if self.down.capacity(t) > 0:
            ack = self.recv.next_message(t)
            if ack is not None:
                self._tx(self.down, self.a.encode(ack))
        for m in self.g.feed(self.down.due(t)):
            if m.get_msgId() == mavlink.MAVLINK_MSG_ID_UAVF_MAP_ACK:
                self.sender.on_ack(m, t)

    def deliver(self, m: GroundMap, t_max_s: float = 60.0) -> float:
        t0 = self.t_s
        self.sender.send_map(m, t0)
        while self.t_s - t0 < t_max_s:
            self.step()
            if self.sender.state == "done" and self.recv.current_version == m.version:
                return self.t_s - t0
        raise AssertionError(f"map v{m.version} not delivered in {t_max_s} s: {self.sender.state}")


@pytest.mark.parametrize("n_obst", [7, 30, 100])
def test_full_map_arrives_intact_on_clean_link(n_obst: int) -> None:
    sim = Sim()
    m = make_map(n_obst, 1)
    dt = sim.deliver(m)
    assert sim.recv.current == m and map_crc32(sim.recv.current) == map_crc32(m)
    assert sim.sender.counters.fragments_retransmitted == 0
    print(f"{n_obst} obstacles: {len(encode_map(m))} B map delivered in {dt:.2f} s (simulated, clean)")


@pytest.mark.parametrize("n_obst", [7, 30, 100])
def test_map_arrives_intact_with_5pct_frame_loss_and_1e4_ber(n_obst: int) -> None:
    sim = Sim(frame_loss=0.05, ber=1e-4, seed=n_obst)
    m = make_map(n_obst, 1)
    dt = sim.deliver(m, t_max_s=120.0)
    assert sim.recv.current == m
    sc = sim.sender.counters
    assert sc.fragments_retransmitted > 0  # lost fragments were retransmitted
    if n_obst >= 30:  # enough frames that the bit errors certainly hit some
        assert sim.a.counters.bad_crc > 0  # and the noise was caught by the CRC
    assert sim.recv.counters.applied == 1 and sim.recv.counters.rejected == 0
    print(f"{n_obst} obstacles, lossy: {dt:.2f} s, {sc.fragments_retransmitted} retransmissions, "
          f"{sim.a.counters.bad_crc} bad CRCs")


def test_compressed_map_is_smaller_and_arrives_intact_through_loss_and_noise() -> None:
    m = make_map(100, 1)
    plain, packed = Sim(), Sim(compress=True)
    plain.deliver(m)
    packed.deliver(m)
    assert packed.recv.current == m and map_crc32(packed.recv.current) == map_crc32(m)
    assert packed.sender.counters.fragments_sent < plain.sender.counters.fragments_sent
    lossy = Sim(frame_loss=0.05, ber=1e-4, seed=5, compress=True)
    lossy.deliver(m, t_max_s=120.0)
    assert lossy.recv.current == m and lossy.recv.counters.applied == 1
    assert lossy.sender.counters.fragments_retransmitted > 0


def _announce_blob(recv: MapReceiver, version: int, kind: int, blob: bytes, map_crc: int = 0) -> list[MapApplied | MapRejected]:
    """Hand ``recv`` an announce and every fragment of ``blob`` directly (no link)."""
    count = -(-len(blob) // FRAGMENT_BYTES)
    out = recv.on_message(mavlink.MAVLink_uavf_map_announce_message(
        1, 191, version, 0, kind, len(blob), zlib.crc32(blob) & 0xFFFFFFFF, map_crc, count, 0, 0), 0.0)
    for i in range(count):
        chunk = blob[i * FRAGMENT_BYTES:(i + 1) * FRAGMENT_BYTES]
        out += recv.on_message(mavlink.MAVLink_uavf_map_fragment_message(
            1, 191, version, i, len(chunk), list(chunk) + [0] * (FRAGMENT_BYTES - len(chunk))), 0.0)
    return out


def test_bad_zlib_stream_and_inflation_bomb_are_rejected_map_kept() -> None:
    m = make_map(7, 1)
    recv = MapReceiver(settings=ReceiverSettings(max_blob_bytes=50_000, edge_buffer_m=None))
    ev = _announce_blob(recv, 1, mavlink.UAVF_MAP_KIND_FULL_ZLIB, zlib.compress(encode_map(m)), map_crc32(m))
    assert isinstance(ev[-1], MapApplied) and recv.current == m
    ev = _announce_blob(recv, 2, mavlink.UAVF_MAP_KIND_FULL_ZLIB, b"not a zlib stream" * 20)
    assert isinstance(ev[-1], MapRejected) and ev[-1].status == mavlink.UAVF_MAP_ACK_INVALID_CONTENT
    ev = _announce_blob(recv, 3, mavlink.UAVF_MAP_KIND_FULL_ZLIB, zlib.compress(bytes(10_000_000), 9))
    assert isinstance(ev[-1], MapRejected) and ev[-1].status == mavlink.UAVF_MAP_ACK_TOO_LARGE
    ev = _announce_blob(recv, 4, mavlink.UAVF_MAP_KIND_FULL_ZLIB, zlib.compress(encode_map(m.with_version(4)))[:-3] + bytes(300))
    assert isinstance(ev[-1], MapRejected)
    assert recv.current == m and recv.current_version == 1


def test_popup_obstacle_goes_as_delta_and_is_applied_atomically() -> None:
    sim = Sim(frame_loss=0.05, ber=1e-4, seed=3)
    m1 = make_map(30, 1)
    sim.deliver(m1)
    m2 = popup(m1, 2)
    sim.sender.send_map(m2, sim.t_s)
    seen_versions = set()
    t0 = sim.t_s
    while not (sim.sender.state == "done" and sim.recv.current_version == 2):
        sim.step()
        cur = sim.recv.current
        assert cur is not None
        seen_versions.add(cur.version)
        assert cur == (m1 if cur.version == 1 else m2)  # never a half-applied map
        assert sim.t_s - t0 < 30.0
    assert sim.sender.counters.delta_transfers == 1
    applied = [e for e in sim.events if isinstance(e, MapApplied)]
    assert applied[-1].kind == mavlink.UAVF_MAP_KIND_DELTA and applied[-1].blob_bytes < len(encode_map(m2)) / 4
    print(f"pop-up delta {applied[-1].blob_bytes} B applied after {sim.t_s - t0:.2f} s (lossy)")


def test_delta_on_unknown_base_falls_back_to_full_map() -> None:
    sim = Sim()
    m1 = make_map(7, 1)
    sim.deliver(m1)
    sim.recv.current = None  # the UAV lost its map (e.g. rebooted)
    m2 = popup(m1, 2)
    sim.deliver(m2)
    assert sim.recv.current == m2 and sim.recv.counters.unknown_base == 1
    assert sim.sender.counters.full_transfers == 2


def _announce(v: int, blob: bytes, crc: int, kind: int = 0, base: int = 0, count: int | None = None):
    import zlib

    n = count if count is not None else -(-len(blob) // FRAGMENT_BYTES)
    return mavlink.MAVLink_uavf_map_announce_message(1, 191, v, base, kind, len(blob), zlib.crc32(blob), crc, n, 0, 0)


def _frags(v: int, blob: bytes) -> list:
    out = []
    for i in range(0, len(blob), FRAGMENT_BYTES):
        c = blob[i : i + FRAGMENT_BYTES]
        out.append(mavlink.MAVLink_uavf_map_fragment_message(1, 191, v, i // FRAGMENT_BYTES, len(c),
                                                              list(c) + [0] * (FRAGMENT_BYTES - len(c))))
    return out


def _feed(r: MapReceiver, msgs: list) -> list:
    ev: list = []
    for m in msgs:
        ev += r.on_message(m, 0.0)
    return ev


def test_bad_whole_map_checksum_keeps_old_map() -> None:
    old = make_map(3, 1)
    r = MapReceiver(current=old)
    new = make_map(3, 2, seed=1)
    blob = encode_map(new)
    ev = _feed(r, [_announce(2, blob, map_crc32(new) ^ 1)] + _frags(2, blob))
    assert isinstance(ev[-1], MapRejected) and r.current is old and r.counters.bad_checksum == 1
    assert r.next_message(0.0).status == mavlink.UAVF_MAP_ACK_BAD_CHECKSUM


def test_graph_with_missing_vertex_and_validator_rejections_keep_old_map() -> None:
    old = make_map(3, 1)
    bad = bytearray(encode_map(GroundMap.build(2, [], [[0, 0], [1, 0], [2, 0]], [[0, 2]])))
    bad[18 + 24 + 1] = 9  # edge to vertex 9 of 3
    r = MapReceiver(current=old)
    ev = _feed(r, [_announce(2, bytes(bad), 0)] + _frags(2, bytes(bad)))
    assert isinstance(ev[-1], MapRejected) and "missing vertex" in ev[-1].reason and r.current is old

    def no_far_vertices(m: GroundMap) -> None:
        if np.abs(m.vertices).max() > 550:
            raise MapFormatError("vertex outside the mission area")

    r2 = MapReceiver(settings=SYNTH, current=old, validator=no_far_vertices)
    new = make_map(3, 3, seed=2)
    blob = encode_map(new)
    ev = _feed(r2, [_announce(3, blob, map_crc32(new))] + _frags(3, blob))
    assert isinstance(ev[-1], MapRejected) and "mission area" in ev[-1].reason and r2.current is old
    assert r2.counters.invalid_content == 1


def test_stale_unknown_out_of_range_and_bad_length_are_counted() -> None:
    cur = make_map(3, 5)
    r = MapReceiver(settings=SYNTH, current=cur)
    blob = encode_map(make_map(3, 4))
    ev = _feed(r, [_announce(4, blob, 0)])  # older than current
    assert isinstance(ev[0], MapRejected) and r.counters.stale_version == 1
    _feed(r, _frags(9, blob))  # fragments of an unannounced version
    assert r.counters.unknown_version == len(_frags(9, blob))
    new = make_map(3, 6, seed=4)
    b6 = encode_map(new)
    _feed(r, [_announce(6, b6, map_crc32(new))])
    f = mavlink.MAVLink_uavf_map_fragment_message(1, 191, 6, 999, 240, [0] * 240)
    g = mavlink.MAVLink_uavf_map_fragment_message(1, 191, 6, 0, 17, [0] * 240)
    _feed(r, [f, g])
    assert r.counters.out_of_range == 1 and r.counters.bad_length == 1
    ev = _feed(r, _frags(6, b6))
    assert isinstance(ev[-1], MapApplied) and r.current == new
    # too large / inconsistent announces
    r3 = MapReceiver()
    _feed(r3, [_announce(1, bytes(2 << 20), 0)])
    _feed(r3, [_announce(2, b"x" * 500, 0, count=7)])
    assert r3.counters.too_large == 1 and r3.counters.invalid_content == 1 and r3.current is None


def test_unacknowledged_sender_gives_up_after_max_rounds() -> None:
    s = MapSender(1)
    s.send_map(make_map(2, 1), 0.0)
    t = 0.0
    while s.state not in ("failed",) and t < 100:
        s.next_message(t)
        t += 0.05
    assert s.state == "failed" and s.counters.failed == 1


def test_sender_refuses_older_version() -> None:
    s = MapSender(1)
    s.send_map(make_map(2, 3), 0.0)
    with pytest.raises(MapFormatError):
        s.send_map(make_map(2, 2), 0.0)


# ----------------------------------------------------------- issue 12: versions, conflicts, edges
def _ack_status(r: MapReceiver) -> int:
    ack = r.next_message(0.0)
    assert ack is not None
    return int(ack.status)


def test_same_version_with_another_crc_is_a_conflict_never_applied() -> None:
    """Defect 1: a restarted ground re-issues v2 with other content; the UAV must not answer APPLIED."""
    ours, theirs = make_map(3, 2, seed=1), make_map(4, 2, seed=2)
    r = MapReceiver(settings=SYNTH, current=ours)
    blob = encode_map(theirs)
    ev = _feed(r, [_announce(2, blob, map_crc32(theirs))])
    assert _ack_status(r) == mavlink.UAVF_MAP_ACK_STALE_VERSION
    assert isinstance(ev[-1], MapRejected) and "conflict" in ev[-1].reason
    _feed(r, _frags(2, blob))  # its fragments change nothing either
    assert r.current is ours and r.counters.version_conflicts == 1 and r.counters.applied == 0


def test_same_version_same_crc_is_acknowledged_without_applying_again() -> None:
    ours = make_map(3, 2, seed=1)
    r = MapReceiver(settings=SYNTH, current=ours)
    ev = _feed(r, [_announce(2, encode_map(ours), map_crc32(ours))])
    assert ev == [] and _ack_status(r) == mavlink.UAVF_MAP_ACK_APPLIED
    assert r.current is ours and r.counters.applied == 0


def test_sender_never_counts_a_stale_answer_as_delivered() -> None:
    """Defect 1: a restarted ground (a fresh MapSender) re-using v1 for another map."""
    sim = Sim()
    old = make_map(5, 1, seed=7)
    sim.deliver(old)
    sim.sender = MapSender(1, settings=SenderSettings(compress=False))  # the ground restarted, without a journal
    new = make_map(6, 1, seed=8)
    sim.sender.send_map(new, sim.t_s)
    for _ in range(500):
        sim.step()
    assert sim.sender.state == "stale" and sim.sender.state != "done"
    assert sim.sender.uav_version == 1 and sim.sender.counters.completed == 0 and sim.sender.counters.stale >= 1
    assert sim.recv.current == old
    # issued above the UAV's version, it is delivered in full (v1 of this ground is no trusted delta base)
    sim.deliver(new.with_version(2))
    assert sim.recv.current == new.with_version(2)
    assert sim.sender.counters.full_transfers == 2 and sim.sender.counters.delta_transfers == 0


def test_sender_stale_when_the_uav_holds_a_newer_version() -> None:
    r = MapReceiver(settings=SYNTH, current=make_map(3, 9))
    s = MapSender(1)
    s.send_map(make_map(3, 4, seed=3), 0.0)
    r.on_message(s.next_message(0.0), 0.0)
    s.on_ack(r.next_message(0.0), 0.0)
    assert s.state == "stale" and s.uav_version == 9


def _paper_map(version: int = 1) -> GroundMap:
    from groundstation.authority import MapAuthority
    from onboard.mission.schema import load_scenario

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    return MapAuthority(load_scenario(root / "sitl_scenarios" / "paper_obstacles.yaml")).content.with_version(version)


def _through_obstacle(m: GroundMap, version: int) -> GroundMap:
    """``m`` plus one edge joining two corners on opposite sides of obstacle 0 (straight through it)."""
    from onboard.geometry.planar import ConvexPolygon, segment_intersects_interior

    obst = ConvexPolygon(m.polygons[0])
    pairs = [(i, j) for i in range(len(m.vertices)) for j in range(i + 1, len(m.vertices))
             if segment_intersects_interior(m.vertices[i], m.vertices[j], obst)]
    assert pairs
    return GroundMap.build(version, m.polygons, m.vertices, np.concatenate([m.edges, [pairs[0]]]))


def test_map_with_an_edge_through_an_obstacle_is_refused_with_a_reason() -> None:
    """Weakness 12c: signed and CRC-consistent, but a lane edge crosses an obstacle."""
    good = _paper_map(1)
    r = MapReceiver(current=None)  # the default settings, as on board
    ev = _feed(r, [_announce(1, encode_map(good), map_crc32(good))] + _frags(1, encode_map(good)))
    assert isinstance(ev[-1], MapApplied) and r.current == good
    bad = _through_obstacle(good, 2)
    blob = encode_map(bad)
    ev = _feed(r, [_announce(2, blob, map_crc32(bad))] + _frags(2, blob))
    assert isinstance(ev[-1], MapRejected) and "cross an obstacle" in ev[-1].reason
    assert _ack_status(r) == mavlink.UAVF_MAP_ACK_INVALID_CONTENT
    assert r.current == good and r.counters.edges_blocked == 1
    # and as a delta on the good map
    from onboard.link.mapcodec import diff_maps, encode_delta

    d = diff_maps(good, _through_obstacle(good, 3))
    assert d is not None
    db = encode_delta(d)
    ev = _feed(r, [_announce(3, db, map_crc32(_through_obstacle(good, 3)), kind=mavlink.UAVF_MAP_KIND_DELTA, base=1)]
               + _frags(3, db))
    assert isinstance(ev[-1], MapRejected) and r.current == good and r.counters.edges_blocked == 2


def test_edge_check_with_the_mission_buffer_refuses_an_edge_through_the_buffer_only() -> None:
    from onboard.geometry.planar import ConvexPolygon, buffer_polygon, segment_intersects_interior
    from onboard.link.mapsync import check_edges_clear

    square_m = square(0.0, 0.0, 10.0)
    verts = np.array([[-20.0, 12.0], [20.0, 12.0], [-20.0, 30.0], [20.0, 30.0]])  # 2 m above the obstacle
    m = GroundMap.build(1, [square_m], verts, [[0, 1], [2, 3]])
    assert not segment_intersects_interior(verts[0], verts[1], ConvexPolygon(square_m))
    assert segment_intersects_interior(verts[0], verts[1], buffer_polygon(ConvexPolygon(square_m), 4.0))
    check_edges_clear(m, 0.0)  # clear of the raw obstacle
    with pytest.raises(MapFormatError, match="edge 0-1.*buffered by 4 m"):
        check_edges_clear(m, 4.0)
    with pytest.raises(MapFormatError):
        ReceiverSettings(edge_buffer_m=-1.0)


def test_onboard_core_checks_edges_against_the_mission_buffer() -> None:
    """The autonomy core's receiver uses ``danger.buffer_m``: an edge through the buffer only is refused on board."""
    from pathlib import Path

    from onboard.core.autonomy import AutonomyCore
    from onboard.mission.schema import load_scenario

    mission = load_scenario(Path(__file__).resolve().parents[1] / "sitl_scenarios" / "paper_obstacles_short.yaml")
    buffer_m = mission.danger.buffer_m
    assert buffer_m > 2.0
    core = AutonomyCore(mission, 1, MavCodec(1, 191, None, link_id=1))
    assert core.maps.settings.edge_buffer_m == buffer_m
    # an edge 2 m clear of the raw obstacle, inside its buffer
    verts = np.array([[-20.0, 12.0], [20.0, 12.0]])
    m = GroundMap.build(1, [square(0.0, 0.0, 10.0)], verts, [[0, 1]])
    blob = encode_map(m)
    ev = _feed(core.maps, [_announce(1, blob, map_crc32(m))] + _frags(1, blob))
    assert isinstance(ev[-1], MapRejected) and f"buffered by {buffer_m:g} m" in ev[-1].reason
    assert core.maps.counters.edges_blocked == 1 and core.maps.current is None


# ----------------------------------------------------------- issue 16: a UAV that is not up yet
def _run_unanswered(s: MapSender, t: float, queue: list | None = None) -> float:
    """Clock the sender with nobody answering until it gives up; its frames go to ``queue``."""
    while s.state != "failed" and t < 100.0:
        m = s.next_message(t)
        if m is not None and queue is not None:
            queue.append(m)
        t += 0.05
    assert s.state == "failed"
    return t


def _exchange(s: MapSender, r: MapReceiver, t: float, t_max: float = 30.0) -> float:
    """Both ends over a perfect link until the sender stops being busy."""
    while s.busy and t < t_max:
        m = s.next_message(t)
        if m is not None:
            r.on_message(m, t)
        ack = r.next_message(t)
        if ack is not None:
            s.on_ack(ack, t)
        t += 0.01
    return t


def _errors(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]


def test_a_uav_not_up_yet_is_a_warning_and_its_late_ack_completes_the_transfer(caplog: pytest.LogCaptureFixture) -> None:
    """Real SITL: the onboard program waits ~50 s for its autopilot's EKF, the ground gives the map up after
    30 re-announces (12 s), then the UAV reads the frames queued for it and applies the map.  That was an
    ERROR 'map transfer ... failed' in every gcs.log and a sender stuck in 'failed'."""
    caplog.set_level(logging.INFO, logger="onboard.link.mapsync")
    m = make_map(2, 1)
    s, r = MapSender(1), MapReceiver(settings=SYNTH)
    s.send_map(m, 0.0)
    queued: list = []
    t = _run_unanswered(s, 0.0, queued)
    assert s.counters.failed == 1 and _errors(caplog) == []
    assert any(rec.levelno == logging.WARNING and "unanswered" in rec.getMessage() for rec in caplog.records)
    for msg in queued:  # the UAV is up: it reads what waited in the serial buffer
        r.on_message(msg, t)
    assert r.current is not None and r.current.version == 1
    s.on_ack(r.next_message(t), t)
    assert s.state == "done" and s.counters.completed == 1 and s.counters.retries == 0
    assert not s.on_status(1, t)  # nothing to resend
    assert _errors(caplog) == []


def test_frames_lost_while_the_uav_was_down_are_sent_again_when_its_status_arrives(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="onboard.link.mapsync")
    m = make_map(2, 1)
    s, r = MapSender(1), MapReceiver(settings=SYNTH)
    s.send_map(m, 0.0)
    t = _run_unanswered(s, 0.0)  # nothing reached the UAV
    assert s.on_status(0, t)  # UAVF_LINK_STATUS: the UAV is up, without a map
    assert s.busy and s.counters.retries == 1 and s.counters.full_transfers == 2
    _exchange(s, r, t)
    assert s.state == "done" and r.current is not None and r.current.version == 1
    assert _errors(caplog) == []


def test_the_status_alone_confirms_a_map_whose_ack_was_lost() -> None:
    s = MapSender(1)
    s.send_map(make_map(2, 1), 0.0)
    t = _run_unanswered(s, 0.0)
    assert not s.on_status(1, t)
    assert s.state == "done" and s.counters.completed == 1 and s.counters.retries == 0


def test_a_uav_that_talks_but_never_acknowledges_fails_for_good_with_one_error(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="onboard.link.mapsync")
    s = MapSender(1, settings=SenderSettings(max_retries=2))
    s.send_map(make_map(2, 1), 0.0)
    t = _run_unanswered(s, 0.0)
    for k in (1, 2):
        assert s.on_status(0, t) and s.counters.retries == k
        t = _run_unanswered(s, t)
    assert not s.on_status(0, t)  # retries exhausted: no further transfer
    assert s.state == "failed" and s.counters.failed == 3 and s.counters.retries == 2
    errors = _errors(caplog)
    assert len(errors) == 1 and "failed" in errors[0] and "after 2 retries" in errors[0]
    # a new version is a new transfer with its own retries
    s.send_map(make_map(2, 2), t)
    t = _run_unanswered(s, t)
    assert s.on_status(0, t) and len(_errors(caplog)) == 1


def test_a_rejected_map_is_an_error_at_once_and_not_retried(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="onboard.link.mapsync")
    s = MapSender(1)
    s.send_map(make_map(2, 1), 0.0)
    s.next_message(0.0)
    s.on_ack(mavlink.MAVLink_uavf_map_ack_message(1, mavlink.UAVF_MAP_ACK_INVALID_CONTENT, 0, 0, 0, [0] * 32), 0.1)
    assert s.state == "failed" and len(_errors(caplog)) == 1
    assert not s.on_status(0, 0.2) and s.state == "failed"

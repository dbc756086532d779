"""Project MAVLink dialect: generated module is current, ids are free, frames round-trip, CRC rejects corruption."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.dialect.generate import MODULE_PATH, XML_PATH, generate_source
from sitl_scenarios.serial_link import LinkSettings, WireModel

OUR_IDS = set(range(43000, 43010))


def test_regenerating_gives_the_committed_module() -> None:
    assert generate_source() == MODULE_PATH.read_text()


def test_message_ids_do_not_clash_with_pymavlink_dialects() -> None:
    import pymavlink

    ours = {int(x) for x in re.findall(r'<message id="(\d+)"', XML_PATH.read_text())}
    assert ours == OUR_IDS
    v20 = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for xml in v20.glob("*.xml"):
        if xml.name == "all.xml":
            continue
        theirs = {int(x) for x in re.findall(r'<message id="(\d+)"', xml.read_text())}
        assert not (ours & theirs), xml.name


def test_every_project_message_fits_a_mavlink2_frame() -> None:
    for mid in OUR_IDS:
        cls = mavlink.mavlink_map[mid]
        assert cls.unpacker.size <= 255, cls.msgname


def _frames(codec: MavCodec, n: int) -> tuple[bytes, list[int]]:
    rng = np.random.default_rng(3)
    out, idx = [], []
    for i in range(n):
        data = rng.integers(0, 256, 240, dtype=np.uint8).tolist()
        out.append(codec.encode(codec.mav.uavf_map_fragment_encode(1, 191, 7, i, 240, data)))
        idx.append(i)
    return b"".join(out), idx


def test_roundtrip_of_project_messages() -> None:
    tx, rx = MavCodec(255, 190), MavCodec(1, 191)
    m = tx.mav
    msgs = [
        m.uavf_map_announce_encode(1, 191, 5, 4, 1, 1234, 0xDEADBEEF, 0x12345678, 6, 7, 40),
        m.uavf_map_fragment_encode(1, 191, 5, 3, 2, [9, 8] + [0] * 238),
        m.uavf_map_ack_encode(5, 0, 4, 3, 0, [7] + [0] * 31),
        m.uavf_gains_encode(1, 191, 2, 0, 2, 4, 4, 12, [0.5] * 12 + [0.0] * 44),
        m.uavf_obstacle_report_encode(1000, 3, 4, [0, 1, 1, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0, 0, 0]),
        m.uavf_state_enu_encode(1500, 2, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3),
        m.uavf_link_status_encode(5, 2, 0, 0, 0, 1),
    ]
    got = rx.feed(b"".join(tx.encode(x) for x in msgs))
    assert [g.get_msgId() for g in got] == [x.get_msgId() for x in msgs]
    assert got[0].map_crc32 == 0x12345678 and got[1].data[:2] == [9, 8]
    assert got[5].source_system == 2 and abs(got[5].vz_m_s - 0.3) < 1e-6


def test_corrupted_frames_are_rejected_by_crc_and_never_delivered_wrong() -> None:
    tx, rx = MavCodec(255, 190), MavCodec(1, 191)
    stream, _ = _frames(tx, 400)
    originals = {i: bytes(f.data) for i, f in enumerate(MavCodec(1, 191).feed(stream))}
    wire = WireModel(LinkSettings(ber=2e-4, seed=11))
    wire.transmit(stream, 0.0)
    received = wire.due(1e9)
    got = rx.feed(received)
    assert wire.counters.corrupted > 20
    assert rx.counters.bad_crc > 0
    assert len(got) < 400
    for msg in got:  # every delivered fragment is bit-exact
        assert bytes(msg.data) == originals[msg.index]
    # Resync after a bad frame: at most the corrupted frames are lost.
    assert len(got) >= 400 - wire.counters.corrupted


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_fuzzed_bytes_never_crash_the_parser(data: bytes) -> None:
    rx = MavCodec(1, 191)
    rx.feed(data)
    rx.feed(b"\xfd" + data)
    c = rx.counters
    assert c.bytes_received == len(data) * 2 + 1


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 52), st.integers(0, 255), st.integers(0, 7))
def test_truncated_or_bitflipped_frame_then_good_frame(cut: int, pos: int, bit: int) -> None:
    tx = MavCodec(255, 190)
    good = tx.encode(tx.mav.uavf_state_enu_encode(1, 2, 1, 2, 3, 4, 5, 6))
    bad = bytearray(good)
    bad[pos % len(bad)] ^= 1 << bit
    rx = MavCodec(1, 191)
    got = rx.feed(good[:cut] + bytes(bad) + good)
    # A false frame start inside the damage may hold the good frame back until more
    # bytes arrive (it is re-scanned one byte after the false start, not lost).
    got += rx.feed(bytes(300))
    assert all(g.get_type() == "UAVF_STATE_ENU" and g.x_m == 1.0 for g in got)
    assert len(got) >= 1

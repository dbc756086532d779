"""Quantised neighbour states (``UAVF_STATE_PACK``): the error bound, the frame limits, the fallbacks."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.link import statepack
from onboard.link.batch import expand
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.scheduler import LinkScheduler, SchedulerSettings

KEY = SigningKey(bytes(range(32)))
QUANT = SchedulerSettings(quantise_states=True, telemetry_reserve=0.0)
#: the bound this module guarantees, per axis (plus the float64 rounding of the decoder)
HALF_CM = 0.005 + 1e-9


def _f32(x: float) -> float:
    return float(np.float32(x))


def _state(src: int, t_ms: int, p: Any, v: Any, a: Any) -> Any:
    # as a UAV sends it: float32 on the wire
    return mavlink.MAVLink_uavf_state_enu_message(t_ms, src, *map(_f32, p), *map(_f32, v), *map(_f32, a))


def _through_the_link(states: list[Any], settings: SchedulerSettings = QUANT) -> tuple[list[Any], list[bytes]]:
    tx = MavCodec(255, 190, KEY, link_id=1, clock=lambda: 1.7e9)
    sch = LinkScheduler(tx.encode, settings)
    for m in states:
        sch.offer(m, source=int(m.source_system))
    frames = sch.poll(0.0)
    rx = LinkEndpoint(MavCodec(1, 191, KEY, link_id=1, clock=lambda: 1.7e9))
    return rx.receive(b"".join(frames)), frames


_fleet = st.integers(1, 15).flatmap(lambda n: st.tuples(
    st.tuples(st.floats(-9_000, 9_000), st.floats(-9_000, 9_000), st.floats(-100, 2_000)),  # the fleet's centre
    st.lists(st.tuples(*[st.floats(-300, 300)] * 3, *[st.floats(-120, 120)] * 3, *[st.floats(-40, 40)] * 3,
                       st.integers(0, 30_000)), min_size=n, max_size=n),
    st.booleans(),
))


@settings(max_examples=150, deadline=None)
@given(_fleet)
def test_every_value_arrives_within_half_a_centimetre_and_the_time_exactly(fleet: Any) -> None:
    centre, rows, three_d = fleet
    states = []
    for k, r in enumerate(rows):
        p = [centre[i] + r[i] for i in range(3)]
        if not three_d:
            p[2], r = 0.0, (*r[:5], 0.0, *r[6:8], 0.0, r[9])
        states.append(_state(2 + k, 1_000_000 + r[9], p, r[3:6], r[6:9]))
    got, frames = _through_the_link(states)
    assert len(got) == len(states)
    lifted = three_d and any(m.z_m or m.vz_m_s or m.az_m_s2 for m in states)
    cap = statepack.MAX_ENTRIES_3D if lifted else statepack.MAX_ENTRIES_2D
    assert len(frames) == -(-len(states) // cap)  # as few frames as the entry limit allows (600 m boxes fit)
    for a, b in zip(states, got, strict=True):
        assert (b.source_system, b.time_boot_ms) == (a.source_system, a.time_boot_ms)
        for f in ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2", "az_m_s2"):
            assert abs(getattr(a, f) - getattr(b, f)) <= HALF_CM, f
        # the receiver holds exactly quantise_state() of what was relayed, whatever frame carried it
        assert (b.x_m, b.y_m, b.z_m, b.vx_m_s, b.vy_m_s, b.vz_m_s, b.ax_m_s2, b.ay_m_s2, b.az_m_s2) == \
            statepack.quantise_state(a).values_m()
        assert b.get_srcSystem() == 255 and b.get_type() == "UAVF_STATE_ENU"


def test_frame_sizes_and_capacity() -> None:
    one, frames = _through_the_link([_state(2, 100, (1.0, 2.0, 0.0), (3.0, 4.0, 0.0), (0.5, -0.25, 0.0))])
    assert [len(f) for f in frames] == [25 + 18 + 15]  # a lone state: 58 B (a float UAVF_STATE_ENU is 62 B)
    many = [_state(2 + k, 100, (k, 2.0, 0.0), (3.0, 4.0, 0.0), (0.5, -0.25, 0.0)) for k in range(31)]
    got, frames = _through_the_link(many)
    assert len(got) == 31 and [len(f) for f in frames] == [25 + 18 + 15 * 15] * 2 + [25 + 18 + 15]
    three = [_state(2 + k, 100, (k, 2.0, 50.0), (3.0, 4.0, 1.0), (0.5, 0.25, -0.125)) for k in range(12)]
    got, frames = _through_the_link(three)
    assert len(got) == 12 and [len(f) for f in frames] == [25 + 18 + 21 * 11, 25 + 18 + 21]


def test_a_fleet_wider_than_a_frame_box_is_split_not_clipped() -> None:
    # 3 km apart: no int16 cm offset reaches from one to the other; each goes in a frame of its own origin
    a = _state(2, 100, (-1500.0, 0.0, 0.0), (25.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    b = _state(3, 100, (1500.0, 0.0, 0.0), (25.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    c = _state(4, 100, (-1400.0, 300.0, 0.0), (25.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    got, frames = _through_the_link([a, b, c])
    assert len(frames) == 2
    assert sorted((m.source_system, m.x_m, m.y_m) for m in got) == [(2, -1500.0, 0.0), (3, 1500.0, 0.0), (4, -1400.0, 300.0)]
    # at the limit: 655.35 m apart share a frame, 655.36 m do not
    near = [_state(2, 1, (0.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0)), _state(3, 1, (655.35, 0.0, 0.0), (0, 0, 0), (0, 0, 0))]
    msg, used = statepack.pack(near)
    assert used == [0, 1]
    far = [near[0], _state(3, 1, (655.36, 0.0, 0.0), (0, 0, 0), (0, 0, 0))]
    assert statepack.pack(far)[1] == [0]
    # times more than 65.535 s apart do not share a frame either
    old = [near[0], _state(3, 65_537, (1.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0))]
    assert statepack.pack(old)[1] == [0]


def test_unrepresentable_states_go_as_plain_float_frames() -> None:
    fast = _state(2, 100, (0.0, 0.0, 0.0), (400.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # 400 m/s: beyond int16 cm/s
    ok = _state(3, 100, (1.0, 0.0, 0.0), (25.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert not statepack.packable(fast) and statepack.packable(ok)
    nan = mavlink.MAVLink_uavf_state_enu_message(100, 4, float("nan"), 0, 0, 0, 0, 0, 0, 0, 0)
    assert not statepack.packable(nan)
    got, frames = _through_the_link([fast, ok])
    ids = [f[7] | f[8] << 8 | f[9] << 16 for f in frames]
    assert ids == [mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU, mavlink.MAVLINK_MSG_ID_UAVF_STATE_PACK]
    assert got[0].vx_m_s == 400.0 and got[0].source_system == 2 and got[1].source_system == 3
    with pytest.raises(ValueError, match="packable"):
        statepack.pack([fast])


def test_planar_and_3d_states_share_a_3d_frame() -> None:
    flat = _state(2, 1, (1.0, 2.0, 0.0), (1, 1, 0), (0, 0, 0))
    lifted = _state(3, 1, (1.0, 2.0, 5.0), (1, 1, 0), (0, 0, 0))
    for order in ([flat, lifted], [lifted, flat]):
        msg, used = statepack.pack(order)
        assert used == [0, 1] and msg.flags == 1
    msg, used = statepack.pack([flat, flat])
    assert msg.flags == 0


def test_malformed_packs_yield_nothing() -> None:
    msg, _ = statepack.pack([_state(2, 1, (1.0, 2.0, 0.0), (1, 1, 0), (0, 0, 0))])
    msg.flags = 2
    assert expand([msg]) == []
    msg.flags, msg.count = 0, statepack.MAX_ENTRIES_2D + 1
    assert expand([msg]) == []


def test_old_float_batches_still_open() -> None:
    # tlogs recorded before the pack carry UAVF_STATE_BATCH: the float batch is still sent with
    # quantise_states=False and still expanded, bit for bit
    states = [_state(2 + k, 100 + k, (k, 2.5, 0.0), (3.0, 4.0, 0.0), (0.125, 0.0, 0.0)) for k in range(4)]
    got, frames = _through_the_link(states, SchedulerSettings(telemetry_reserve=0.0))
    assert len(frames) == 1 and frames[0][7] | frames[0][8] << 8 | frames[0][9] << 16 == mavlink.MAVLINK_MSG_ID_UAVF_STATE_BATCH
    assert [m.to_dict() for m in got] == [m.to_dict() for m in states]

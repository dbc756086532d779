"""Link scheduler: byte budget, priorities, latest-wins telemetry, and the steady-flight link budget."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core import GROUND_SCHEDULER
from onboard.link.batch import BATCH_MAX, expand, pack_states
from onboard.link.budget import steady_budget
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.mapcodec import GroundMap
from onboard.link.mapsync import MapSender
from onboard.link.scheduler import LinkScheduler, MessageClass, SchedulerSettings
from onboard.settings import SettingError

KEY = SigningKey(bytes(range(32)))
RATE = 11_520.0


def _codec() -> MavCodec:
    return MavCodec(255, 190, KEY, clock=lambda: 1.7e9)


def _state(src: int, t_ms: int) -> object:
    # with the commanded acceleration (2-D: az = 0 is truncated, 62 B signed)
    return mavlink.MAVLink_uavf_state_enu_message(t_ms, src, 1.0, 2.0, 0.0, 0.1, 0.2, 0.0, 0.01, 0.02, 0.0)


def _big_map() -> GroundMap:
    rng = np.random.default_rng(0)
    v = rng.uniform(-500, 500, (400, 2))
    iu = np.array(np.triu_indices(400, 1)).T
    return GroundMap.build(1, [], v, iu[rng.random(len(iu)) < 0.05])


def test_never_exceeds_the_byte_budget_and_fills_it_when_saturated() -> None:
    codec = _codec()
    sch = LinkScheduler(codec.encode)
    sender = MapSender(1)
    sender.send_map(_big_map(), 0.0)
    sch.add_source(sender.next_message)
    sent, t, dt = 0, 0.0, 0.01
    worst_excess = 0.0
    cap = RATE * sch.settings.burst_s
    while t < 5.0:
        t += dt
        for src in (2, 3, 4):
            sch.offer(_state(src, int(t * 1000)), source=src)
        sent += sum(len(f) for f in sch.poll(t))
        worst_excess = max(worst_excess, sent - (RATE * t + cap))
    assert worst_excess <= 280  # at most one frame of debt beyond the bucket
    assert sent >= 0.97 * RATE * 5.0  # saturated: the budget is used
    c = sch.counters
    # Telemetry kept at least its reserve while the map was pending.
    assert c.bytes_by_class["TELEMETRY"] >= 0.2 * sent


def test_priorities_and_latest_wins() -> None:
    codec = _codec()
    sch = LinkScheduler(codec.encode, SchedulerSettings(telemetry_reserve=0.0))
    rx = MavCodec(1, 191, KEY, clock=lambda: 1.7e9)
    for k in range(100):
        sch.offer(_state(2, k), source=2)
    sch.offer(_state(3, 7), source=3)
    cmd = mavlink.MAVLink_command_long_message(1, 191, mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE, 0, 2, 0, 0, 0, 0, 0, 0)
    assert sch.submit(cmd)
    frames = sch.poll(0.0) + sch.poll(1.0)
    got = expand(rx.feed(b"".join(frames)))
    assert got[0].get_type() == "COMMAND_LONG"
    states = [(m.source_system, m.time_boot_ms) for m in got if m.get_type() == "UAVF_STATE_ENU"]
    assert states == [(2, 99), (3, 7)]  # stale values replaced, not queued
    assert sch.counters.superseded == 99
    assert len(frames) == 2  # the command, then both states in one UAVF_STATE_BATCH


def _states(n: int) -> list:  # type: ignore[type-arg]
    rng = np.random.default_rng(n)
    return [mavlink.MAVLink_uavf_state_enu_message(int(rng.integers(0, 2**32)), src, *rng.normal(0, 1e3, 9).astype(np.float32))
            for src in range(2, 2 + n)]


def test_waiting_states_leave_as_one_batch_and_arrive_bit_for_bit() -> None:
    # 8 neighbours waiting: one batch of BATCH_MAX (6) and one of 2, in turn order; each state comes
    # out of the receiving link end as the UAVF_STATE_ENU it was, every field equal, with the relay's header.
    codec = _codec()
    sch = LinkScheduler(codec.encode, SchedulerSettings(telemetry_reserve=0.0))
    sent = _states(8)
    for m in sent:
        sch.offer(m, source=int(m.source_system))
    frames = sch.poll(0.0)
    assert len(frames) == 2 and sch.counters.bytes_by_type.get("UAVF_STATE_BATCH") == sum(len(f) for f in frames)
    rx = LinkEndpoint(MavCodec(1, 191, KEY, clock=lambda: 1.7e9))
    got = rx.receive(b"".join(frames))
    assert [m.get_type() for m in got] == ["UAVF_STATE_ENU"] * 8
    for a, b in zip(sent, got, strict=True):
        assert a.to_dict() == b.to_dict()
        assert b.get_srcSystem() == 255 and b.get_msgId() == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU
    # fewer bytes than eight single frames (one header and signature per six states)
    single = LinkScheduler(_codec().encode, SchedulerSettings(telemetry_reserve=0.0, batch_states=False))
    for m in _states(8):
        single.offer(m, source=int(m.source_system))
    singles = single.poll(0.0)
    assert len(singles) == 8 and sum(map(len, frames)) < sum(map(len, singles))


def test_a_lone_state_is_sent_as_a_plain_state_frame() -> None:
    sch = LinkScheduler(_codec().encode, SchedulerSettings(telemetry_reserve=0.0))
    sch.offer(_states(1)[0], source=2)
    (frame,) = sch.poll(0.0)
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    assert msgid == mavlink.MAVLINK_MSG_ID_UAVF_STATE_ENU


def test_a_batch_with_an_impossible_count_yields_nothing() -> None:
    bad = pack_states(_states(2))
    bad.count = BATCH_MAX + 1
    assert expand([bad]) == []
    with pytest.raises(ValueError, match="1..6"):
        pack_states(_states(7))


def test_command_queue_is_bounded() -> None:
    sch = LinkScheduler(_codec().encode, SchedulerSettings(max_commands=2))
    cmd = mavlink.MAVLink_command_long_message(1, 191, 400, 0, 0, 0, 0, 0, 0, 0, 0)
    assert sch.submit(cmd) and sch.submit(cmd) and not sch.submit(cmd)
    assert sch.counters.commands_refused == 1


@pytest.mark.parametrize("quantised", [True, False])
def test_steady_formation_link_budget_4_uavs(quantised: bool) -> None:
    """Ground->UAV: 3 neighbour states at 10 Hz + HEARTBEAT, TIMESYNC 1 Hz; UAV->ground: own state 10 Hz,
    HEARTBEAT, UAVF_LINK_STATUS, TIMESYNC 1 Hz.  Signed frames; target <= 50 % of 11,520 B/s.  The ground's
    scheduler (quantised packs) and the float batch before it; both against the analytic budget."""
    g, a = _codec(), MavCodec(1, 191, KEY, clock=lambda: 1.7e9)
    up = LinkScheduler(g.encode, GROUND_SCHEDULER if quantised else None)
    down = LinkScheduler(a.encode)
    t, dt = 0.0, 0.1
    for k in range(100):  # 10 s
        t = k * dt
        for src in (2, 3, 4):
            up.offer(_state(src, k * 100), source=src)
        down.offer(_state(1, k * 100))
        if k % 10 == 0:
            up.offer(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            up.offer(mavlink.MAVLink_timesync_message(0, k))
            down.offer(mavlink.MAVLink_heartbeat_message(2, 8, 0, 0, 4, 3))
            down.offer(mavlink.MAVLink_uavf_link_status_message(1, 1, 0, 0, 0, 1, 2, b"offboard"))
            down.offer(mavlink.MAVLink_timesync_message(k, 123456789))  # the answer to the ground's
        up.poll(t)
        down.poll(t)
    for name, s in (("ground->UAV", up), ("UAV->ground", down)):
        rate = s.counters.bytes_total / 10.0
        by_type = {k: v / 10.0 for k, v in s.counters.bytes_by_type.items()}
        print(f"{name}: {rate:.0f} B/s = {100 * rate / RATE:.1f} % of 11,520 B/s; {by_type}")
        assert rate <= 0.5 * RATE
    assert up.counters.superseded == 0  # at this rate nothing waits
    assert MessageClass.TELEMETRY.name in up.counters.bytes_by_class
    ana = steady_budget(3, 0, quantised=quantised)
    states = sum(v for k, v in up.counters.bytes_by_type.items() if k.startswith("UAVF_STATE")) / 10.0
    assert states == pytest.approx(ana.states_b_s, abs=15.0)  # MAVLink 2 trims a frame's trailing zero bytes
    assert down.counters.bytes_total / 10.0 == pytest.approx(ana.uav_to_ground_b_s, abs=5.0)


def test_the_state_hold_gathers_one_period_of_states_into_one_frame() -> None:
    # 8 UAVs' states reach the ground a few ms apart; without a hold each poll sends what has come,
    # with a 30 ms hold they share a frame; a frame's worth, or the hold's end, sends at once
    def run(hold_s: float) -> list[list[int]]:
        sch = LinkScheduler(_codec().encode, SchedulerSettings(quantise_states=True, state_hold_s=hold_s))
        rx = LinkEndpoint(MavCodec(1, 191, KEY, clock=lambda: 1.7e9))
        out = []
        for k in range(100):  # 10 ms polls, 1 s
            t = k * 0.01
            cyc, tick = divmod(k, 10)
            if tick < 7:
                src = 2 + tick  # one state per 10 ms tick, 7 neighbours
                sch.offer(_state(src, cyc * 100), source=src, t_s=t)
            got = rx.receive(b"".join(sch.poll(t)))
            if got:
                out.append([int(m.source_system) for m in got])
        return out

    assert all(len(f) == 1 for f in run(0.0))  # every state alone
    held = run(0.065)
    assert held[:10] == [list(range(2, 9))] * 10  # the whole period together, once a period
    with pytest.raises(SettingError, match="state_hold_s"):
        SchedulerSettings(state_hold_s=-0.1)
    full = LinkScheduler(_codec().encode, SchedulerSettings(quantise_states=True, state_hold_s=1.0))
    for src in range(2, 2 + 15):
        full.offer(_state(src, 0), source=src, t_s=0.0)
    assert len(full.poll(0.0)) == 1  # a full frame does not wait

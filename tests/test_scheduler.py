"""Link scheduler: byte budget, priorities, latest-wins telemetry, and the steady-flight link budget."""

from __future__ import annotations

import numpy as np

from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.keys import SigningKey
from onboard.link.mapcodec import GroundMap
from onboard.link.mapsync import MapSender
from onboard.link.scheduler import LinkScheduler, MessageClass, SchedulerSettings

KEY = SigningKey(bytes(range(32)))
RATE = 11_520.0


def _codec() -> MavCodec:
    return MavCodec(255, 190, KEY, clock=lambda: 1.7e9)


def _state(src: int, t_ms: int) -> object:
    # with the commanded acceleration (2-D: az = 0 is truncated, 62 B signed)
    return mavlink.MAVLink_uavf_state_enu_message(t_ms, src, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.0)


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
    got = rx.feed(b"".join(frames))
    assert got[0].get_type() == "COMMAND_LONG"
    states = [(m.source_system, m.time_boot_ms) for m in got if m.get_type() == "UAVF_STATE_ENU"]
    assert states == [(2, 99), (3, 7)]  # stale values replaced, not queued
    assert sch.counters.superseded == 99


def test_command_queue_is_bounded() -> None:
    sch = LinkScheduler(_codec().encode, SchedulerSettings(max_commands=2))
    cmd = mavlink.MAVLink_command_long_message(1, 191, 400, 0, 0, 0, 0, 0, 0, 0, 0)
    assert sch.submit(cmd) and sch.submit(cmd) and not sch.submit(cmd)
    assert sch.counters.commands_refused == 1


def test_steady_formation_link_budget_4_uavs() -> None:
    """Ground->UAV: 3 neighbour states at 10 Hz + HEARTBEAT, TIMESYNC 1 Hz; UAV->ground: own state 10 Hz,
    HEARTBEAT, UAVF_LINK_STATUS 1 Hz.  Signed frames; target <= 50 % of 11,520 B/s."""
    g, a = _codec(), MavCodec(1, 191, KEY, clock=lambda: 1.7e9)
    up = LinkScheduler(g.encode)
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
            down.offer(mavlink.MAVLink_uavf_link_status_message(1, 1, 0, 0, 0, 1))
        up.poll(t)
        down.poll(t)
    for name, s in (("ground->UAV", up), ("UAV->ground", down)):
        rate = s.counters.bytes_total / 10.0
        by_type = {k: v / 10.0 for k, v in s.counters.bytes_by_type.items()}
        print(f"{name}: {rate:.0f} B/s = {100 * rate / RATE:.1f} % of 11,520 B/s; {by_type}")
        assert rate <= 0.5 * RATE
    assert up.counters.superseded == 0  # at this rate nothing waits
    assert MessageClass.TELEMETRY.name in up.counters.bytes_by_class

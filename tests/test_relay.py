"""Relay rates by need (``onboard.link.relay``) and the 32-UAV ground link budget through the ground core."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.authority import mission_gains
from groundstation.core import GroundCore
from onboard.core.autonomy import NEIGHBOUR_STALE_S
from onboard.link.budget import LINK_CAPACITY_B_S, frame_sizes, steady_budget
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.link.relay import RelayPolicy, RelaySettings, formation_neighbours
from onboard.link.statepack import quantise_state
from onboard.mission.schema import Scenario, parse_scenario
from onboard.settings import SettingError

KEY = SigningKey(bytes(range(32)))
UNIX0 = 1.7e9
SPEED_M_S = 25.0


def _mission(n: int, shape: str = "line_abreast", spacing_m: float = 20.0, dim: int = 2) -> Scenario:
    doc: dict[str, Any] = {
        "name": f"steady-{n}", "duration_s": 30.0,
        "vehicles": [{"id": i + 1, "position_m": [0.0, 0.0] if dim == 2 else [0.0, 0.0, 50.0],
                      "velocity_m_s": [SPEED_M_S, 0.0] if dim == 2 else [SPEED_M_S, 0.0, 0.0]} for i in range(n)],
        "formation": {"shape": shape, "spacing_m": spacing_m, "course_deg": 90.0, "speed_m_s": SPEED_M_S},
    }
    return parse_scenario(_spread(doc, n, spacing_m, dim), "<test>")


def _spread(doc: dict[str, Any], n: int, spacing_m: float, dim: int) -> dict[str, Any]:
    # start in the formation's slots (a steady formation), so the mission passes its own start checks
    for i, v in enumerate(doc["vehicles"]):
        v["position_m"] = [0.0, spacing_m * ((n - 1) / 2 - i)] + ([50.0] if dim == 3 else [])
    return doc


def _msg(src: int, t_s: float, p: Any, v: Any, a: Any = (0.0, 0.0, 0.0)) -> Any:
    return mavlink.MAVLink_uavf_state_enu_message(int(round(t_s * 1000)), src, *map(float, p), *map(float, v), *map(float, a))


# ------------------------------------------------------------------ settings


def test_settings_are_validated_by_name() -> None:
    with pytest.raises(SettingError, match="mode"):
        RelaySettings(mode="sometimes")
    with pytest.raises(SettingError, match="low_period_s"):
        RelaySettings(low_period_s=-1.0)
    with pytest.raises(SettingError, match="period_slack_s"):
        RelaySettings(low_period_s=0.5, period_slack_s=0.5)
    with pytest.raises(SettingError, match="dr_position_m"):
        RelaySettings(dr_position_m=math.nan)


def test_the_ground_predicts_as_far_as_the_receivers_do() -> None:
    # the ground runs the receivers' own extrapolation: the same cap
    assert RelaySettings().prediction_cap_s == NEIGHBOUR_STALE_S


# ------------------------------------------------------------------ formation neighbours


def test_formation_neighbours_of_a_square_are_everyone() -> None:
    sc = _mission(4, "square")
    nb = formation_neighbours(mission_gains(sc).phi, 2, sc.formation_model().positions_enu_m(np.zeros(2)), 1.5)
    assert nb == [frozenset({1, 2, 3}), frozenset({0, 2, 3}), frozenset({0, 1, 3}), frozenset({0, 1, 2})]


def test_formation_neighbours_of_a_32_line_are_the_adjacent_slots_and_the_reference_vehicle() -> None:
    sc = _mission(32)
    phi = mission_gains(sc).phi
    nb = formation_neighbours(phi, 2, sc.formation_model().positions_enu_m(np.zeros(2)), 1.5)
    ref = 31  # the reference vehicle of eq. 8: the last in the order
    slots = sc.formation_model().positions_enu_m(np.zeros(2))
    for i in range(32):
        near = {j for j in range(32) if j != i and np.linalg.norm(slots[i] - slots[j]) < 21.0}
        assert nb[i] == frozenset(near | ({ref} if i != ref else set())), i
    # the reference uses exactly those (the oracle: the nonzero columns of the propagated reference rows)
    s = 4
    m = np.linalg.matrix_power(phi, 20)
    for i in (0, 15, 31):
        used = {j for j in range(32) if j != i and np.abs(m[i * s:(i + 1) * s, j * s:(j + 1) * s]).max() > 1e-12}
        assert used <= nb[i]


# ------------------------------------------------------------------ the policy


def _policy(sc: Scenario, **kw: Any) -> RelayPolicy:
    return RelayPolicy.for_mission(sc, mission_gains(sc) if sc.in_formation else None, RelaySettings(**kw))


def _fly_line(policy: RelayPolicy, n: int, seconds: float, accel: Any = None) -> dict[tuple[int, int], list[int]]:
    """Every UAV of an n-line at 25 m/s east, 10 Hz; returns per (dst, src) the periods k relayed."""
    got: dict[tuple[int, int], list[int]] = {}
    for k in range(int(seconds * 10)):
        t = k * 0.1
        for i in range(n):
            src = i + 1
            a = (0.0, 0.0, 0.0) if accel is None else accel(src, t)
            msg = _msg(src, t, (SPEED_M_S * t, 20.0 * ((n - 1) / 2 - i), 0.0), (SPEED_M_S, 0.0, 0.0), a)
            policy.observe(msg)
            for j in range(n):
                if j != i and policy.due(j + 1, src, msg, t):
                    got.setdefault((j + 1, src), []).append(k)
    return got


def test_a_steady_line_relays_neighbours_every_period_and_the_rest_at_2_hz() -> None:
    sc = _mission(8)
    pol = _policy(sc)
    got = _fly_line(pol, 8, 5.0)
    for dst in range(1, 9):
        for src in range(1, 9):
            if src == dst:
                continue
            ks = got[(dst, src)]
            if abs(src - dst) == 1 or src == 8 or dst == 8 and src == 7:
                assert ks == list(range(50)), (dst, src)  # formation neighbour: every state
            else:
                assert ks == list(range(0, 50, 5)), (dst, src)  # 2 Hz
    c = pol.counters.as_dict()
    assert c["relayed"]["deviation"] == 0 and c["relayed"]["conflict"] == 0


def test_full_mode_relays_everything() -> None:
    pol = _policy(_mission(8), mode="full")
    got = _fly_line(pol, 8, 1.0)
    assert all(len(v) == 10 for v in got.values()) and len(got) == 56


def test_an_unexpected_manoeuvre_is_relayed_at_once() -> None:
    # UAV 3 (not a neighbour of UAV 6) starts turning at t = 1 s without announcing it (a = 0 in its states
    # until then, then the turn's 3 m/s² from its first turning state on): the receiver's prediction from
    # the last 2 Hz state drifts, and the ground relays it as soon as the error exceeds 0.25 m or 0.25 m/s.
    sc = _mission(8)
    pol = _policy(sc)
    n, got, held = 8, [], None
    for k in range(30):
        t = k * 0.1
        for i in range(n):
            src = i + 1
            turning = src == 3 and t > 1.0
            tt = max(0.0, t - 1.0) if turning else 0.0
            p = (SPEED_M_S * t, 20.0 * (3.5 - i) + (0.5 * 3.0 * tt * tt if turning else 0.0), 0.0)
            v = (SPEED_M_S, 3.0 * tt if turning else 0.0, 0.0)
            msg = _msg(src, t, p, v)  # the states carry no acceleration: the worst case for the predictor
            pol.observe(msg)
            if pol.due(6, src, msg, t) and src == 3:
                got.append(k)
                held = quantise_state(msg)
            if src == 3 and held is not None:
                # at every state of UAV 3 the ground holds, the receiver's prediction is within the bound
                err = pol.prediction_error(6, 3)
                assert err is not None and (err[0] <= 0.25 and err[1] <= 0.25)
    assert got[:3] == [0, 5, 10]
    assert pol.counters.by_reason["deviation"] > 0
    assert len(got) > 6  # more often than 2 Hz while it turns


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-4.9, 4.9), st.floats(-4.9, 4.9)), min_size=40, max_size=40),
       st.booleans())
def test_the_receivers_prediction_stays_within_the_bound_at_every_state(accels: list[tuple[float, float]],
                                                                         announced: bool) -> None:
    # a low-rate UAV flying random accelerations (changed every 0.1 s, up to the limits), with or without
    # the commanded acceleration in its states: at every state the ground holds, either it is relayed or
    # the receiver's prediction of it (from what it holds, quantised) is within 0.25 m and 0.25 m/s
    pol = RelayPolicy([1, 2], RelaySettings(near_distance_m=30.0, conflict_distance_m=90.0, conflict_horizon_s=25.0),
                      {1: frozenset(), 2: frozenset()}, {1: 0, 2: 0})
    pol.observe(_msg(1, 0.0, (0.0, -500.0, 0.0), (SPEED_M_S, 0.0, 0.0)))
    p = np.array([0.0, 500.0])
    v = np.array([SPEED_M_S, 0.0])
    for k, a in enumerate(accels):
        t = k * 0.1
        a_arr = np.array(a)
        msg = _msg(2, t, (*p, 0.0), (*v, 0.0), (*a_arr, 0.0) if announced else (0.0, 0.0, 0.0))
        pol.observe(msg)
        pol.observe(_msg(1, t, (SPEED_M_S * t, -500.0, 0.0), (SPEED_M_S, 0.0, 0.0)))
        relayed = pol.due(1, 2, msg, t)
        err = pol.prediction_error(1, 2)
        assert err is not None
        if relayed:
            assert err[0] <= 0.01 and err[1] <= 0.01  # it holds this state (quantised: within 0.5 cm per axis)
        else:
            assert err[0] <= 0.25 and err[1] <= 0.25
        p, v = p + v * 0.1 + 0.5 * a_arr * 0.01, v + a_arr * 0.1


def test_conflict_partners_of_another_group_are_at_full_rate_before_the_collision_test_fires() -> None:
    # crossing.yaml's geometry: two UAVs of their own groups meet at (750, 0) at t = 30 s
    doc = {"name": "x", "duration_s": 60.0, "formation": {"shape": "none"},
           "vehicles": [{"id": 1, "position_m": [0.0, 0.0], "velocity_m_s": [25.0, 0.0]},
                        {"id": 2, "position_m": [750.0, -750.0], "velocity_m_s": [0.0, 25.0]}]}
    sc = parse_scenario(doc, "<test>")
    pol = _policy(sc)
    assert pol.settings.conflict_horizon_s == sc.danger.collision_horizon_s + 5.0
    full_from = None
    early = []
    for k in range(300):
        t = k * 0.1
        m1 = _msg(1, t, (25.0 * t, 0.0, 0.0), (25.0, 0.0, 0.0))
        m2 = _msg(2, t, (750.0, -750.0 + 25.0 * t, 0.0), (0.0, 25.0, 0.0))
        pol.observe(m1)
        pol.observe(m2)
        due = pol.due(1, 2, m2, t)
        if full_from is None and due and k % 5:
            full_from = t
        if due and t < 2.0:
            early.append(k)
    # the closest approach within 25 s comes below 90 m at t = 30 - 25 - 90 / (25 sqrt 2) = 2.45 s; the UAVs'
    # own test (60 m within 20 s) fires at 10 - 60 / (25 sqrt 2) = 8.3 s: by then every state goes
    assert early == list(range(0, 20, 5))  # 2 Hz while far
    assert full_from is not None and 2.45 < full_from <= 2.6
    r = pol.counters.by_reason
    assert r["conflict"] + r["near"] >= 270 and r["conflict"] > 150  # near: the last 8 s


def test_near_pairs_of_the_same_formation_are_at_full_rate() -> None:
    sc = _mission(8)
    pol = _policy(sc)
    assert pol.settings.near_distance_m == pytest.approx(2 * (8.0 + 0.5 + 8.0))
    # UAV 1 and UAV 5 (not formation neighbours) converge: 60 m apart, closing at 10 m/s
    a = _msg(1, 0.0, (0.0, 0.0, 0.0), (25.0, 5.0, 0.0))
    b = _msg(5, 0.0, (0.0, 60.0, 0.0), (25.0, -5.0, 0.0))
    pol.observe(a)
    pol.observe(b)
    assert pol.due(1, 5, b, 0.0)
    b2 = _msg(5, 0.1, (2.5, 59.5, 0.0), (25.0, -5.0, 0.0))
    pol.observe(b2)
    assert pol.due(1, 5, b2, 0.1) and pol.counters.by_reason["near"] == 2
    # the same pair flying parallel 60 m apart: 2 Hz
    far = _policy(sc)
    far.observe(_msg(1, 0.0, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)))
    for k in range(10):
        far.observe(_msg(5, k * 0.1, (2.5 * k, 60.0, 0.0), (25.0, 0.0, 0.0)))
    assert far.counters.by_reason["near"] == 0


# ------------------------------------------------------------------ through the ground core: 32 UAVs


class _Air:
    """The onboard end of one link: a signed codec, what it received."""

    def __init__(self, sid: int, t: list[float]) -> None:
        self.sid = sid
        self.end = LinkEndpoint(MavCodec(sid, 191, KEY, link_id=sid, clock=lambda: UNIX0 + t[0]))
        self.states: list[Any] = []


def _steady_fleet(n: int, seconds: float, relay: RelaySettings | None = None, dim: int = 2) -> dict[str, Any]:
    """n UAVs in a steady line abreast at 25 m/s send their states at 10 Hz to a GroundCore (signed links).

    Returns per UAV the ground -> UAV state bytes per second after the first second, the states
    each UAV received and the ground's relay counters.
    """
    sc = _mission(n, dim=dim)
    t = [0.0]
    ids = [v.id for v in sc.vehicles]
    core = GroundCore(sc, KEY, ids, signing_clock=lambda: UNIX0 + t[0], relay=relay)
    air = {u: _Air(u, t) for u in ids}
    slots = sc.formation_model().positions_enu_m(np.zeros(dim))
    bytes_down = dict.fromkeys(ids, 0)
    for k in range(int(seconds * 100)):  # 10 ms service ticks, states every 10th
        t[0] = k * 0.01
        if k % 10 == 0:
            ts = k * 0.01
            for i, u in enumerate(ids):
                p = np.zeros(3)
                p[:dim] = slots[i]
                p[0] += SPEED_M_S * ts
                msg = air[u].end.mav.uavf_state_enu_encode(int(round(ts * 1000)), u, *p, SPEED_M_S, 0.0, 0.0, 0.0, 0.0, 0.0)
                core.receive(u, air[u].end.codec.encode(msg), t[0])
        for u in ids:
            frames = core.transmit(u, t[0])
            if k >= 100:
                bytes_down[u] += sum(map(len, frames))
            air[u].states += [m for m in air[u].end.receive(b"".join(frames)) if m.get_type() == "UAVF_STATE_ENU"]
    span = seconds - 1.0
    return {"down_b_s": {u: b / span for u, b in bytes_down.items()}, "rx": {u: air[u].states for u in ids},
            "relay": core.relay.counters.as_dict(), "core": core}


@pytest.fixture(scope="module")
def fleet32() -> dict[str, Any]:
    return _steady_fleet(32, 6.0)


def test_32_uavs_in_steady_formation_use_under_half_of_every_link(fleet32: dict[str, Any]) -> None:
    fs = frame_sizes(2)
    hb_ts = fs.heartbeat + fs.timesync  # the ground's 1 Hz pair (not sent by this harness: the core's tick is not run)
    worst = max(fleet32["down_b_s"].values()) + hb_ts
    assert worst <= 0.5 * LINK_CAPACITY_B_S
    # and it is what the analytic budget says for a line: at most 3 formation neighbours, the rest at 2 Hz
    ana = steady_budget(3, 28)
    assert worst <= ana.ground_to_uav_b_s
    assert worst >= 0.9 * ana.ground_to_uav_b_s
    # the uplink does not grow with N: one own state a period
    assert ana.uav_to_ground_b_s == 10 * fs.state + fs.heartbeat + fs.link_status + fs.timesync
    assert ana.uav_to_ground_fraction < 0.5
    print(f"32 UAVs: worst ground->UAV {worst:.0f} B/s ({100 * worst / LINK_CAPACITY_B_S:.1f} %), "
          f"analytic {ana.ground_to_uav_b_s:.0f} B/s; UAV->ground {ana.uav_to_ground_b_s:.0f} B/s")


def test_32_uavs_every_uav_hears_every_other_often_enough(fleet32: dict[str, Any]) -> None:
    for dst, states in fleet32["rx"].items():
        by_src: dict[int, list[int]] = {}
        for m in states:
            by_src.setdefault(int(m.source_system), []).append(int(m.time_boot_ms))
        assert set(by_src) == set(range(1, 33)) - {dst}
        for src, times in by_src.items():
            assert times == sorted(times)
            gaps = np.diff([0, *times, 5900])
            assert gaps.max() <= 500 + 100, (dst, src)  # 2 Hz at least (the last may be in flight)
            nb = fleet32["core"].relay.neighbours[dst]
            if src in nb:
                assert gaps[1:-1].max() == 100, (dst, src)  # formation neighbours: every state


def test_the_old_full_float_relay_would_not_fit_32() -> None:
    # the baseline: every state to every UAV, float batches (docs/groundlink.md before issue 13)
    full = steady_budget(31, 0, quantised=False)
    assert full.ground_to_uav_fraction > 1.0
    # quantised alone is not enough either: the rates by need are
    assert steady_budget(31, 0).ground_to_uav_fraction > 0.5
    assert steady_budget(3, 28).ground_to_uav_fraction < 0.2
    assert steady_budget(3, 28, dim=3).ground_to_uav_fraction < 0.25


def test_a_new_formation_gives_new_neighbours() -> None:
    # the operator commands another formation (new gains, groundstation/operator.py): the ground's relay follows
    from dataclasses import replace

    sc = _mission(8)
    t = [0.0]
    core = GroundCore(sc, KEY, [v.id for v in sc.vehicles], signing_clock=lambda: UNIX0 + t[0])
    assert core.relay.neighbours[1] == frozenset({2, 8})
    wedge = replace(sc, formation=replace(sc.formation, shape="wedge"))
    core.commanded, core.gains = wedge, mission_gains(wedge)
    air = _Air(3, t)
    core.receive(3, air.end.codec.encode(air.end.mav.uavf_state_enu_encode(100, 3, 0, 0, 0, 25, 0, 0, 0, 0, 0)), 0.1)
    assert core.relay.gains is core.gains
    nb = core.relay.neighbours[1]
    slots = wedge.formation_model().positions_enu_m(np.zeros(2))
    d = np.linalg.norm(slots - slots[0], axis=1)
    # the wedge's closest slots are 20 m apart: its neighbours within 30 m, and the reference vehicle (UAV 8)
    assert nb == frozenset({8} | {j + 1 for j in range(1, 8) if d[j] <= 30.0}) and nb != frozenset({2, 8})


def test_relayed_times_are_put_on_the_receivers_clock() -> None:
    # UAV 2 received MISSION_START 10 ms after UAV 1 (a frame on its wire): its mission clock is 10 ms behind.
    # Both cycle at the same ground instants; their states reach the ground with jitter of up to 4 ms.
    pol = _policy(_mission(2, "line_abreast"), align_clocks=True)  # (off by default: see RelaySettings)
    rng = np.random.default_rng(1)
    for k in range(1, 80):
        g = 5.0 + 0.1 * k  # ground time of the cycle
        for src, start in ((1, 5.0), (2, 5.01)):
            m = _msg(src, g - start, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0))
            pol.observe(m, g + 0.006 + float(rng.uniform(0, 0.004)))
    t1 = 3000  # UAV 1's state at its mission time 3.000 s is, on UAV 2's clock, 2.990 s
    assert pol.time_for(2, 1, t1) == 2990 and pol.time_for(1, 2, 2990) == 3000
    assert pol.time_for(2, 1, 0) == 0  # before the start: unchanged
    assert _policy(_mission(2), align_clocks=False).time_for(2, 1, t1) == t1
    # a latency burst on UAV 2's link (its states 1.5 s late for 4 s) changes nothing
    for k in range(80, 120):
        g = 5.0 + 0.1 * k
        pol.observe(_msg(2, g - 5.01, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), g + 1.5)
        pol.observe(_msg(1, g - 5.0, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), g + 0.006)
    assert pol.time_for(2, 1, t1) == 2990
    # a UAV that restarts (states of time 0, then a new mission clock 40 ms later) is estimated afresh
    pol.observe(_msg(2, 0.0, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), 20.0)
    assert pol.time_for(2, 1, t1) == t1  # not known until it flies again
    for k in range(1, 10):
        g = 20.0 + 0.1 * k
        pol.observe(_msg(2, g - 5.05, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), g + 0.006)
    assert pol.time_for(2, 1, t1) == 2950
    # clocks further apart than a start's latency can make them are left alone
    for k in range(1, 10):
        g = 30.0 + 0.1 * k
        pol.observe(_msg(2, g - 9.0, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), g + 0.006)
    pol.observe(_msg(2, 0.0, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), 31.0)
    for k in range(1, 10):
        g = 32.0 + 0.1 * k
        pol.observe(_msg(2, g - 9.0, (0.0, 0.0, 0.0), (25.0, 0.0, 0.0)), g + 0.006)
    assert pol.time_for(2, 1, t1) == t1


def test_each_state_is_held_as_its_own_grid_values_and_a_non_finite_one_is_judged_by_name() -> None:
    # the policy quantises a state once for all receivers (a one-entry memo by message): the next state of the
    # same source, equal in every field but one, must not be taken for it
    pol = _policy(_mission(8))
    a = _msg(3, 1.0, (25.0, 30.0, 0.0), (25.0, 0.0, 0.0))
    b = _msg(3, 1.0, (25.0, 30.04, 0.0), (25.0, 0.0, 0.0))  # 4 cm on: another grid point
    for m in (a, b):
        pol.observe(m, 1.0)
        assert pol.due(2, 3, m, 1.0) and pol.due(4, 3, m, 1.0)  # 2 and 4: formation neighbours of 3
    for dst in (2, 4):  # each holds b's grid values (a's are 4 cm off)
        err = pol.prediction_error(dst, 3)
        assert err is not None and err[0] < 1e-9 and err[1] < 1e-9, err
    pol.observe(_msg(6, 1.0, (25.0, -30.0, 0.0), (25.0, 0.0, 0.0)), 1.0)  # the receiver's own state is known
    bad = _msg(3, 1.1, (27.5, math.nan, 0.0), (25.0, 0.0, 0.0))
    pol.observe(bad, 1.1)
    assert pol.due(6, 3, bad, 1.1)  # not a neighbour of 6: relayed as it is, counted by its reason
    assert pol.counters.by_reason["unquantisable"] == 1
    with pytest.raises(ValueError, match="UAV 3"):  # a neighbour's relay needs the grid values it cannot have
        pol.due(2, 3, bad, 1.1)

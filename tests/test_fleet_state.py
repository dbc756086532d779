"""The autonomy core's fleet state: each neighbour's latest relayed state extrapolated to now.

``AutonomyCore.fleet_state`` has a one-step path for the common case (every neighbour heard within
``NEIGHBOUR_LOST_S``) beside its per-neighbour loop; both must give the documented extrapolation
``p + v tau + a tau^2 / 2``, ``v + a tau``, ``tau = clip(age, 0, NEIGHBOUR_STALE_S)``, bit for bit, and the
loop's lost-neighbour handling must still apply.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onboard.core.autonomy import NEIGHBOUR_LOST_S, NEIGHBOUR_STALE_S, AutonomyCore
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.mission.schema import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _core() -> AutonomyCore:
    mission = load_scenario(ROOT / "sitl_scenarios" / "paper_square.yaml")
    return AutonomyCore(mission, 2, MavCodec(2, 191, None, link_id=2))


def _state(src: int, t_s: float, s: np.ndarray) -> object:
    return mavlink.MAVLink_uavf_state_enu_message(int(round(t_s * 1000)), src, s[0], s[1], 0.0, s[2], s[3], 0.0,
                                                  s[4], s[5], 0.0)


def _expected(held: dict[int, tuple[float, np.ndarray]], ids: list[int], own: np.ndarray, own_id: int,
              t_s: float) -> np.ndarray:
    rows = []
    for sid in ids:
        if sid == own_id:
            rows.append(own)
            continue
        t_nb, s = held[sid]
        tau = max(0.0, min(t_s - t_nb, NEIGHBOUR_STALE_S))
        p, v, a = s[0:2], s[2:4], s[4:6]
        rows.append(np.concatenate([p + v * tau + 0.5 * a * tau * tau, v + a * tau]))
    return np.array(rows)


def test_fresh_and_stale_neighbours_are_extrapolated_exactly() -> None:
    core = _core()
    rng = np.random.default_rng(7)
    ids = list(core.ids)
    held: dict[int, tuple[float, np.ndarray]] = {}
    stale_before = core.counters.stale_neighbour_cycles
    stale_cycles = 0
    for k in range(200):
        t_s = 3.0 + 0.1 * k
        for sid in ids:
            if sid != core.system_id and rng.random() < 0.4:  # irregular arrivals: ages 0 .. about 1.5 s
                t_nb = round(t_s - rng.uniform(0.0, 0.3), 3)
                if sid in held and t_nb <= held[sid][0]:
                    continue
                s = rng.normal(0.0, 20.0, 6)
                core._on_neighbour_state(_state(sid, t_nb, s))
                held[sid] = (t_nb, s.copy())
        if len(held) < len(ids) - 1 or max(t_s - t for t, _ in held.values()) > NEIGHBOUR_LOST_S:
            continue
        own = rng.normal(0.0, 20.0, 4)
        got = core.fleet_state(own, t_s)
        assert got is not None
        want = _expected(held, ids, own, core.system_id, t_s)
        assert np.array_equal(got, want), (k, got - want)
        stale_cycles += max(t_s - t for t, _ in held.values()) > NEIGHBOUR_STALE_S
        assert core._real_rows == [True] * len(ids)
    assert stale_cycles > 0, "the scene never had a stale neighbour"
    assert core.counters.stale_neighbour_cycles - stale_before == stale_cycles


def test_a_lost_neighbour_keeps_its_slot_then_comes_back() -> None:
    core = _core()
    ids = list(core.ids)
    s = np.array([10.0, 5.0, 25.0, 0.0, 0.5, 0.0])
    for sid in ids:
        if sid != core.system_id:
            core._on_neighbour_state(_state(sid, 1.0, s + sid))
    own = np.array([0.0, 0.0, 25.0, 0.0])
    assert core.fleet_state(own, 1.5) is not None and not core._lost
    lost_id = next(sid for sid in ids if sid != core.system_id)
    for sid in ids:  # everyone else is heard again at t = 4 s; lost_id is not (age 3 s > NEIGHBOUR_LOST_S)
        if sid not in (core.system_id, lost_id):
            core._on_neighbour_state(_state(sid, 4.0, s + sid))
    got = core.fleet_state(own, 4.0)
    assert got is not None and core._lost == {lost_id}
    j = ids.index(lost_id)
    assert core._real_rows[j] is False  # not where it is: no separation constraint from it
    assert core.counters.lost_neighbour_cycles >= 1
    core._on_neighbour_state(_state(lost_id, 4.1, s))
    got = core.fleet_state(own, 4.2)
    assert got is not None and not core._lost and core._real_rows == [True] * len(ids)
    tau = 4.2 - 4.1
    assert np.array_equal(got[j, :2], s[0:2] + s[2:4] * tau + 0.5 * s[4:6] * tau * tau)


def test_events_are_stamped_on_the_drivers_clock() -> None:
    """Every onboard event's ``t_s`` is the driver's clock, mission-time events included (before, the mode, the
    neighbour lost/back and the safety-slack events carried mission time beside clock-stamped others)."""
    core = _core()
    core.t_start_s = 100.0
    core.notice("plain", 101.0)
    core._set_mode_name("safe", 2.5)  # at mission time 2.5 s
    s = np.array([10.0, 5.0, 25.0, 0.0, 0.0, 0.0])
    for sid in core.ids:
        if sid != core.system_id:
            core._on_neighbour_state(_state(sid, 1.0, s))
    core.fleet_state(np.array([0.0, 0.0, 25.0, 0.0]), 4.0)  # every neighbour 3 s old: lost at mission 4 s
    ev = {e["text"].split(" (")[0]: e["t_s"] for e in core.events}
    assert ev["plain"] == 101.0 and ev["t=2.5s mode safe"] == 102.5
    lost = [e for e in core.events if "lost" in e["text"]]
    assert lost and all(e["t_s"] == 104.0 for e in lost)

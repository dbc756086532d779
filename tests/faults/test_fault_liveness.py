"""Issue 12, liveness / mission start / rejoin: one fast-time flight per fault class (docs/reliability.md).

Every flight is ``paper_obstacles_short`` cut to 30 s of mission (known obstacle A passed in danger
mode at about 22 s, pop-up D detected) through :func:`sitl_scenarios.fasttime.faults.fly_with_faults`
(the real cores over the link model).  Fault times are simulated seconds since the ground's begin;
the mission starts at 2.0 s.  Each test asserts: no obstacle entered, no separation below the
scenario's 8 m, the fault detected and recovered within the bounds measured here (documented in
docs/reliability.md), every UAV started and flying at the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from onboard.core.autonomy import AutonomyCore
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.mission.schema import Scenario, parse_scenario
from sitl_scenarios.fasttime.faults import Fault, FaultRun, fly_with_faults
from sitl_scenarios.serial_link import LinkSettings

pytestmark = pytest.mark.faults

ROOT = Path(__file__).resolve().parents[2]
T_START_S = 2.0  # the mission start of these flights (map, gains, start delay 1 s)
SEPARATION_MIN_M = 8.0  # paper_obstacles_short criteria.separation_min_m


def _scenario(obstacles: bool = True) -> Scenario:
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml").read_text())
    doc["duration_s"] = 30.0
    if not obstacles:
        doc.pop("obstacles")
        doc.pop("danger")
        doc["criteria"] = {"separation_min_m": SEPARATION_MIN_M}
    return parse_scenario(doc, "<faults>")


SC = _scenario()


def _fly(faults: list[Fault], **kw: Any) -> FaultRun:
    return fly_with_faults(SC, faults, **kw)


def _safe_and_started(r: FaultRun, sc: Scenario = SC, t_start_s: float | None = T_START_S) -> None:
    """No obstacle entered, separation kept, every UAV started and flying at the end."""
    assert r.t_start_s is not None
    if t_start_s is not None:
        assert r.t_start_s == pytest.approx(t_start_s, abs=0.05)
    if sc.obstacles:
        assert r.obstacle_distance_m(sc) > 0.0
    assert r.min_separation_m() >= SEPARATION_MIN_M
    assert all(r.flying_since_s[u] for u in r.ids), r.flying_since_s
    assert all(r.flying_at_end.values()), r.flying_at_end
    assert all(r.status["uavs"][u].get("started") for u in r.ids) and r.status.get("all_started")


@pytest.fixture(scope="module")
def baseline() -> FaultRun:
    return _fly([])


def _trouble(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The ground's events that report something wrong: all but the UAVs' own notices (their STATUSTEXT at
    NOTICE or less severe: map applied, mode changes, onboard up)."""
    return [e for e in events if not (e["kind"] == "uav_text" and e.get("severity", 0) >= mavlink.MAV_SEVERITY_NOTICE)]


def test_unfaulted_baseline(baseline: FaultRun) -> None:
    _safe_and_started(baseline)
    assert not _trouble(baseline.ground_events)
    assert any(e["kind"] == "uav_text" for e in baseline.ground_events)  # the notices do reach the ground
    assert all(t == [pytest.approx(T_START_S, abs=0.02)] for t in baseline.flying_since_s.values())


def test_onboard_process_crash_and_restart_rejoins() -> None:
    """Defect 4: UAV 2's process dies at 10 s and a fresh one starts at 11 s mid-mission."""
    r = _fly([Fault("onboard_restart", 10.0, 1.0, (2,))])
    _safe_and_started(r)
    detected = r.first_ground_event_s("uav_restarted", 2)
    assert detected is not None and detected - 11.0 <= 0.1  # its first HEARTBEAT (STANDBY) gives it away
    assert r.first_event_s(1, "neighbour 2 lost") is not None  # the others stopped using it meanwhile
    rejoined = r.flying_since_s[2][1]
    assert rejoined - 11.0 <= 2.5  # gains, map, MISSION_START with the elapsed mission time
    assert r.first_event_s(2, "rejoining at mission time") is not None
    assert r.status["uavs"][2]["restarts"] == 1
    # the restarted core flies on the fleet's mission time and reports its autopilot's real state
    assert r.neighbour_errors_m[2] < 3.0


def test_ground_core_crash_and_restart_adopts_the_running_mission() -> None:
    r = _fly([Fault("ground_restart", 10.0, 3.5)])
    _safe_and_started(r)
    adopted = r.first_ground_event_s("mission_adopted")
    assert adopted is not None and adopted - 13.5 <= 1.1  # a started UAV's HEARTBEAT (1 Hz), then its state
    assert r.first_ground_event_s("rejoin_start") is None  # nothing started twice
    for u in r.ids:
        lost = r.first_event_s(u, "ground link lost")
        back = r.first_event_s(u, "ground link back", after_s=13.5)
        assert lost is not None and 13.0 <= lost <= 14.1  # 3 s without a frame, checked at 1 Hz
        assert back is not None and back - 13.5 <= 0.1
        assert r.first_event_s(u, "back", after_s=13.5) is not None


def test_outage_of_one_link_announced_and_recovered() -> None:
    """Defect 6: UAV 3's link is cut 10-15 s; the ground announces it, the others stop flying on its ghost."""
    r = _fly([Fault("outage", 10.0, 5.0, (3,))])
    _safe_and_started(r)
    lost = r.first_ground_event_s("uav_lost", 3)
    assert lost is not None and 12.9 <= lost <= 13.1  # 3.0 s after the last frame
    assert r.first_ground_event_s("uav_back", 3) == pytest.approx(15.0, abs=0.1)
    for u in (1, 2, 4):
        t_nb = r.first_event_s(u, "neighbour 3 lost")
        assert t_nb is not None and t_nb - 10.0 <= 2.2  # NEIGHBOUR_LOST_S = 2 s
        assert r.first_event_s(u, "ground: UAV 3 lost") is not None  # STATUSTEXT to the fleet
        back = r.first_event_s(u, "neighbour 3 back", after_s=15.0)
        assert back is not None and back - 15.0 <= 0.2
    assert r.first_event_s(3, "ground link lost") is not None
    assert not r.status["uavs"][3]["lost"] and r.status["uavs"][3]["heard_age_s"] < 0.5


def test_outage_of_all_links() -> None:
    r = _fly([Fault("outage", 10.0, 5.0)])
    _safe_and_started(r)
    for u in r.ids:
        assert (r.first_ground_event_s("uav_lost", u) or 0) == pytest.approx(13.0, abs=0.1)
        assert (r.first_ground_event_s("uav_back", u) or 0) == pytest.approx(15.0, abs=0.1)
        back = [r.first_event_s(u, f"neighbour {o} back", after_s=15.0) for o in r.ids if o != u]
        assert all(b is not None and b - 15.0 <= 0.2 for b in back)


def test_bit_errors_1e3_every_uav_started_and_acknowledged() -> None:
    """Defect 3 under the issue's condition: 1e-3 bit errors on every link for the whole flight.

    About 88 % of 261-byte gains frames are hit, so the start waits (17 s for this seed) and
    MISSION_START frames are lost too: here two UAVs needed 3 and 4 tries.
    """
    r = _fly([], link=LinkSettings(latency_s=0.01, ber=1e-3), seed=2, duration_s=40.0)
    _safe_and_started(r, t_start_s=None)
    attempts = [r.status["uavs"][u]["commands"]["300"]["attempts"] for u in r.ids]
    assert max(attempts) > 1  # a start was lost and resent
    assert all(r.status["uavs"][u]["start_acknowledged"] for u in r.ids)
    assert r.first_ground_event_s("command_failed") is None


def test_frame_loss_every_uav_started() -> None:
    r = _fly([], link=LinkSettings(latency_s=0.01, loss_prob=1e-3), seed=5)
    _safe_and_started(r, t_start_s=None)
    assert r.first_ground_event_s("uav_lost") is None


def test_lost_mission_start_is_retried() -> None:
    """Defect 3: UAV 2's first MISSION_START is lost; the retry (0.5 s) still starts it with the others."""
    r = _fly([Fault("drop_command", 0.0, 1.2, (2,))])
    _safe_and_started(r)
    start = r.status["uavs"][2]["commands"]["300"]
    assert start["state"] == "acked" and start["attempts"] >= 2
    assert r.flying_since_s[2] == [pytest.approx(r.flying_since_s[1][0], abs=0.02)]


def test_latency_burst() -> None:
    r = _fly([Fault("latency", 10.0, 4.0, (2,), 1.5)])
    _safe_and_started(r)
    assert r.core_metrics[1]["stale_neighbour_cycles"] > 0  # detected: states over 1 s old
    assert r.first_event_s(None, "lost") is None and r.first_ground_event_s("uav_lost") is None


def test_clock_jump_of_the_signing_clocks_changes_nothing(baseline: FaultRun) -> None:
    r = _fly([Fault("clock_jump", 10.0, 0.0, (2,), -30.0), Fault("clock_jump", 12.0, 0.0, (0,), 45.0)])
    _safe_and_started(r)
    assert not _trouble(r.ground_events)
    assert np.array_equal(r.position_m, baseline.position_m)


def test_stalled_onboard_loop() -> None:
    r = _fly([Fault("stall", 10.0, 1.5, (2,))])
    _safe_and_started(r)
    t = r.first_event_s(2, "control loop stalled")
    assert t is not None and t - 11.5 <= 0.11  # its first cycle after the stall
    assert r.core_metrics[2]["loop_stalls"] == 1
    assert r.first_ground_event_s("uav_lost") is None and r.first_event_s(None, "neighbour 2 lost") is None


def test_stall_past_the_offboard_loss_time_is_re_engaged_once() -> None:
    """A 1.5 s stall is longer than the autopilot's offboard-loss failsafe (1 s): it holds; the loop, back,
    re-enters the stream (once) instead of failing on a command the stopped stream refuses."""
    r = _fly([Fault("stall", 10.0, 1.5, (2,))])
    _safe_and_started(r)
    assert r.core_metrics[2]["stream_reengagements"] == 1
    t = r.first_event_s(2, "stream stopped: re-engaging (1)")
    assert t is not None and t - 11.5 <= 0.11
    assert all(r.streaming_at_end.values())
    assert all(r.core_metrics[u]["stream_reengagements"] == 0 for u in (1, 3, 4))


def test_a_loop_that_keeps_stalling_is_left_in_the_autopilots_hold() -> None:
    """Four 1.5 s stalls within a minute: three re-entries (REENGAGE_MAX), then the UAV stays in its hold, reported."""
    from onboard.core.node import REENGAGE_MAX

    r = _fly([Fault("stall", t, 1.5, (2,)) for t in (6.0, 11.0, 16.0, 21.0)])
    assert r.core_metrics[2]["stream_reengagements"] == REENGAGE_MAX == 3
    hold = r.first_event_s(2, "stream stopped 4x: HOLD")
    assert hold is not None and hold - 22.5 <= 0.11
    assert r.streaming_at_end[2] is False and all(r.streaming_at_end[u] for u in (1, 3, 4))
    assert r.min_separation_m() >= SEPARATION_MIN_M


def test_autopilot_loss_goes_to_hold_and_resumes() -> None:
    """Defect 6, onboard: UAV 2's autopilot answers nothing 10-13 s."""
    r = _fly([Fault("autopilot_loss", 10.0, 3.0, (2,))])
    _safe_and_started(r)
    t = r.first_event_s(2, "autopilot telemetry stale")
    assert t is not None and 1.0 < t - 10.0 <= 1.11  # AUTOPILOT_STALE_S = 1 s, checked every cycle
    back = r.first_event_s(2, "autopilot telemetry back")
    assert back is not None and back - 13.0 <= 0.11
    assert r.flying_since_s[2][-1] - 13.0 <= 0.11  # the stream restarted
    assert r.core_metrics[2]["autopilot_stale_cycles"] >= 19


def test_dead_uav_announced_and_the_others_keep_formation_without_it() -> None:
    """Defect 6: UAV 4's process dies at 10 s for good (its autopilot holds); no obstacles."""
    sc = _scenario(obstacles=False)
    r = fly_with_faults(sc, [Fault("onboard_restart", 10.0, 1e9, (4,))])
    assert r.min_separation_m() >= SEPARATION_MIN_M
    lost = r.first_ground_event_s("uav_lost", 4)
    assert lost is not None and lost - 10.0 <= 3.1
    assert r.status["uavs"][4]["lost"] and r.status["uavs"][4]["heard_age_s"] > 20.0
    for u in (1, 2, 3):
        assert r.first_event_s(u, "ground: UAV 4 lost") is not None
        assert r.first_event_s(u, "neighbour 4 lost") is not None
    # the three keep the square's shape among themselves: their relative positions match the slots
    slots = sc.formation_model().positions_enu_m(np.zeros(2))
    p = r.position_m[-1]
    for i, j in ((0, 1), (1, 2), (0, 2)):
        assert np.linalg.norm((p[i] - p[j]) - (slots[i] - slots[j])) < 1.0


def test_neighbour_states_are_monotonic_per_neighbour() -> None:
    """Defect 5 (neighbour part): an older or equal relayed state is dropped and counted."""
    key = SigningKey(bytes(range(32)))
    core = AutonomyCore(SC, 1, MavCodec(1, 191, key, link_id=1, clock=lambda: 1.7e9))
    ground = LinkEndpoint(MavCodec(255, 190, key, link_id=1, clock=lambda: 1.7e9))

    def relay(t_ms: int, x_m: float) -> None:
        ground.offer(ground.mav.uavf_state_enu_encode(t_ms, 2, x_m, 0, 0, 25, 0, 0, 0, 0, 0), source=2)
        for f in ground.transmit(100.0 + t_ms / 1000):
            core.receive(f, 0.0)

    relay(5000, 100.0)
    relay(4000, -500.0)  # older: a replay or a reordering
    relay(5000, -500.0)  # equal
    assert core.neighbours[2].t_s == 5.0 and core.neighbours[2].state[0] == pytest.approx(100.0)
    assert core.counters.neighbour_states_dropped == 2
    relay(5100, 102.5)
    assert core.neighbours[2].t_s == 5.1 and core.counters.neighbour_states_dropped == 2


def test_autopilot_loss_with_the_process_alive_is_announced_by_the_ground() -> None:
    """Defect 6, ground: UAV 2's autopilot answers nothing 10-20 s; its onboard process keeps talking
    (heartbeats, status) but holds and sends no state: the ground announces it lost, and back."""
    r = _fly([Fault("autopilot_loss", 10.0, 10.0, (2,))])
    _safe_and_started(r)
    stale = r.first_event_s(2, "autopilot telemetry stale")
    lost = r.first_ground_event_s("uav_lost", 2)
    assert stale is not None and lost is not None and 0.0 < lost - stale <= 3.2  # uav_lost_s = 3 s without a state
    back = r.first_ground_event_s("uav_back", 2)
    assert back is not None and 20.0 <= back <= 20.3
    for u in (1, 3, 4):
        assert r.first_event_s(u, "ground: UAV 2 lost") is not None

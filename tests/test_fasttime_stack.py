"""The paper's shortened obstacle scenario through the whole stack in fast time (issue 10, item 11).

What ``tests/test_process_integration.py`` and ``tests/test_runner_obstacles.py``
used to check from real-time flights of separate processes, checked here on
:func:`sitl_scenarios.fasttime.simulator.simulate`: the same autonomy cores
(one per UAV) and ground core exchanging the same signed MAVLink frames over a
model of the 115.2 kb/s links, on a simulated clock.  The runs are
deterministic, so the thresholds are the exact behaviour, not wall-clock
margins: every map and gains transfer, every pop-up report, every relayed
neighbour state is counted.

The nodes and the ground core are recorded by thin subclasses put in place of
the simulator's classes for the duration of a run (they only append what they
see to lists; nothing they return changes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import sitl_scenarios.fasttime.simulator as simulator
from groundstation.core import GroundCore
from onboard.core.node import OnboardNode
from onboard.geometry.planar import distance_point_polygon
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.mapcodec import map_crc32
from onboard.link.mapsync import APPLIED
from onboard.mission.schema import Scenario, load_scenario
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria
from sitl_scenarios.process_run import window_peak_b_s
from sitl_scenarios.serial_link import LinkSettings

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml"
IDS = [1, 2, 3, 4]
CAPACITY_B_S = 11_520.0
#: The impaired link of the robustness run: 50 ms latency, one byte in 10,000 lost.
IMPAIRED = LinkSettings(latency_s=0.05, loss_prob=1e-4, seed=1)


@dataclass
class Flight:
    scenario: Scenario
    result: simulator.SimResult
    nodes: dict[int, Any]
    ground: Any
    trace: dict[int, dict[str, Any]]
    metrics: dict[str, Any] = field(default_factory=dict)


def _fly(scenario: Scenario, operator: tuple[tuple[float, str], ...] = (), **kwargs: Any) -> Flight:
    """Fly ``scenario`` in fast time, recording what crossed the links; ``operator``: (mission time s, command line)
    given to the ground core as its operator's (the console's) commands."""
    nodes: dict[int, Any] = {}
    grounds: list[Any] = []
    pending = sorted(operator)

    class Node(OnboardNode):
        def __init__(self, core: Any, *a: Any, **k: Any) -> None:
            super().__init__(core, *a, **k)
            nodes[core.system_id] = self
            self.rx: list[tuple[float, Any]] = []  # every accepted ground-link message
            self.at_start: dict[str, int] | None = None  # map / gains versions at the first flying cycle
            inner = core.on_ground_message

            def record(msg: Any, t_s: float) -> None:
                self.rx.append((t_s, msg))
                inner(msg, t_s)

            core.on_ground_message = record

        def cycle(self, now_s: float) -> Any:
            if self.at_start is None and self.core.mission_time_s(now_s) is not None:
                self.at_start = {"map_version": self.core.maps.current_version, "gains_version": self.core.gains_version}
            return super().cycle(now_s)

    class Ground(GroundCore):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            grounds.append(self)
            self.rx: list[tuple[int, float, Any]] = []  # every accepted message, per UAV link

            self.answers: list[dict[str, Any]] = []

        def on_uav_message(self, uav_id: int, msg: Any, t_s: float) -> None:
            self.rx.append((uav_id, t_s, msg))
            super().on_uav_message(uav_id, msg, t_s)

        def tick(self, t_s: float) -> None:
            while pending and self.t_start_s is not None and t_s - self.t_start_s >= pending[0][0]:
                self.answers.append(self.on_operator(pending.pop(0)[1], t_s))
            super().tick(t_s)

    trace: dict[int, dict[str, Any]] = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simulator, "OnboardNode", Node)
        mp.setattr(simulator, "GroundCore", Ground)
        result = simulator.simulate(scenario, trace=trace, **kwargs)
    assert sorted(nodes) == IDS and len(grounds) == 1
    f = Flight(scenario, result, nodes, grounds[0], trace)
    f.metrics = compute_metrics(scenario, result)
    return f


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario(SHORT)


@pytest.fixture(scope="module")
def clean(scenario: Scenario) -> Flight:
    """The direct vehicle model (what ``uavf onboard`` flies without ``--autopilot``), unimpaired links."""
    return _fly(scenario)


@pytest.fixture(scope="module")
def fixedwing(scenario: Scenario) -> Flight:
    """The built-in fixed-wing dynamics behind the adapter's conversion (what ``uavf run`` flies)."""
    return _fly(scenario, vehicle_model="fixedwing")


@pytest.fixture(scope="module")
def impaired(scenario: Scenario) -> Flight:
    return _fly(scenario, link=IMPAIRED)


def _states_from(msgs: Any, src: int) -> list[int]:
    """``time_boot_ms`` of the UAVF_STATE_ENU messages of UAV ``src`` among ``msgs``."""
    return [m.time_boot_ms for m in msgs if m.get_type() == "UAVF_STATE_ENU" and int(m.source_system) == src]


# ------------------------------------------------------------------ criteria


@pytest.mark.parametrize("which", ["clean", "fixedwing", "impaired"])
def test_passes_the_scenario_criteria(which: str, request: pytest.FixtureRequest) -> None:
    f: Flight = request.getfixturevalue(which)
    verdicts = evaluate_criteria(f.scenario, f.metrics)
    assert {v.name for v in verdicts} >= {"form_by_s", "regroup_by_s", "obstacle_clearance_min_m", "separation_min_m",
                                          "limits"}
    assert all(v.passed for v in verdicts), [(v.name, v.detail) for v in verdicts if not v.passed]
    # the criteria's own numbers, independently of evaluate_criteria
    c = f.scenario.criteria
    p = f.result.position_m
    gaps = [np.linalg.norm(p[:, i] - p[:, j], axis=1).min() for i in range(len(IDS)) for j in range(i + 1, len(IDS))]
    assert min(gaps) >= c.separation_min_m, f"two UAVs came within {min(gaps):.2f} m"
    for poly, ob in zip(f.scenario.obstacle_polygons(), f.scenario.obstacles, strict=True):
        closest = min(distance_point_polygon(x, poly) for x in p.reshape(-1, 2))
        # no obstacle entered, nor its buffer (the criterion is the buffer, 4 m)
        assert closest >= f.scenario.danger.buffer_m, f"{which}: came within {closest:.2f} m of obstacle {ob.id}"
    assert np.all(p[-1, :, 0] > 950.0), "every UAV flew past the pop-up obstacle"


@pytest.mark.parametrize("which", ["clean", "fixedwing", "impaired"])
def test_formed_broke_for_the_obstacles_and_regrouped(which: str, request: pytest.FixtureRequest) -> None:
    f: Flight = request.getfixturevalue(which)
    m = f.metrics["formation"]
    assert m["formed"] and m["danger_phases"] >= 1
    assert m["formed_time_s"] < m["break_time_s"] < m["danger_exit_time_s"] < m["regroup_time_s"]
    err, t = f.result.formation_error_m, f.result.t_s
    danger = f.result.danger
    assert danger is not None and danger.any()
    t_on = t[danger.any(axis=1)].min()
    t_off = t[danger.any(axis=1)].max()
    assert err[0] > 3.0, "the UAVs start off their slots"
    assert err[t < t_on].min() < 1.0, "formed before danger mode"
    assert err[(t >= t_on) & (t <= t_off)].max() > 10.0, "the formation broke in danger mode"
    assert err[t >= f.scenario.criteria.regroup_by_s].max() < 1.0, "regrouped (error < 1 m) by regroup_by_s"
    speed = np.linalg.norm(f.result.velocity_m_s, axis=2)
    lim = f.scenario.limits
    assert speed.min() > lim.speed_min_m_s * 0.99 and speed.max() < lim.speed_max_m_s * 1.01


# ------------------------------------------------------------------ map, gains, pop-up


@pytest.mark.parametrize(("which", "latency_s"), [("clean", 0.0), ("impaired", IMPAIRED.latency_s)])
def test_map_v1_and_gains_reached_every_uav_before_the_start(which: str, latency_s: float,
                                                             request: pytest.FixtureRequest) -> None:
    f: Flight = request.getfixturevalue(which)
    g = f.result.ground
    t_start = g["t_start_s"]  # ground clock (s since map v1 was published)
    # the UAVs start MISSION_START's delay after receiving it: the ground's start plus the link latency
    assert t_start is not None and t_start <= f.result.startup_s <= t_start + latency_s + 0.011
    for sid in IDS:
        link = g["links"][str(sid)]
        assert link["map_applied_s"]["1"] < t_start and link["gains_done"]
        assert f.nodes[sid].at_start == {"map_version": 1, "gains_version": 1}, sid


@pytest.mark.parametrize("which", ["clean", "impaired"])
def test_popup_reported_once_and_map_v2_applied_by_every_uav_once(which: str, request: pytest.FixtureRequest) -> None:
    f: Flight = request.getfixturevalue(which)
    g = f.result.ground
    # one UAV saw D first and reported it; the ground raised the map to v2 once
    assert [s[0] for s in f.result.popups_seen] == ["D"]
    reports = [r for r in g["reports"] if "map_version" in r]
    assert len(reports) == 1 and reports[0]["map_version"] == 2, g["reports"]
    assert [tuple(h) for h in g["map_history"]] == [(1, 1), (2, 2)]
    assert sorted(g["map_versions_s"]) == ["1", "2"]
    for sid in IDS:
        link, node = g["links"][str(sid)], f.nodes[sid]
        # the pop-up travelled as the raw obstacle and the UAV derived the same map
        ms = link["map_sender"]
        assert ms["completed"] == 2 and ms["failed"] == 0 and ms["restarts"] == 0
        assert ms["derived_transfers"] == 1 and ms["derive_failures"] == 0
        assert link["last_status"]["map_version"] == 2 and link["last_status"]["maps_rejected"] == 0
        assert g["map_versions_s"]["2"] <= link["map_applied_s"]["2"]
        core = node.core.metrics()
        rc = core["map_receiver"]
        assert core["map_version"] == 2 and rc["applied"] == 2 and rc["derived"] == 1
        assert rc["bad_checksum"] == 0 and rc["invalid_content"] == 0 and rc["derive_failed"] == 0
        # applied exactly once each: one APPLIED ack per version reached the ground
        acks = [m.version for u, _, m in f.ground.rx
                if u == sid and m.get_type() == "UAVF_MAP_ACK" and m.status == APPLIED]
        assert sorted(acks) == [1, 2], (sid, acks)
        # the UAV flies on the ground's map: same whole-map CRC as the ground's content for its lane
        assert map_crc32(node.core.maps.current) == map_crc32(f.ground.authority.content_for(node.core.index))
        # and the announce it applied carried that CRC
        ann = [m for _, m in node.rx if m.get_type() == "UAVF_MAP_ANNOUNCE" and m.version == 2]
        assert ann and {a.map_crc32 for a in ann} == {map_crc32(node.core.maps.current)}


# ------------------------------------------------------------------ neighbour relay


def test_every_state_reached_every_other_uav_on_clean_links(clean: Flight) -> None:
    steps = clean.scenario.steps
    for src in IDS:
        at_ground = _states_from([m for u, _, m in clean.ground.rx if u == src], src)
        flying = [t for t in at_ground if t > 0]
        # one state per control cycle of the whole flight reached the ground (sample 0 is t = 0)
        assert flying == [100 * k for k in range(1, steps + 1)][: len(flying)] and len(flying) >= steps - 1, src
        for dst in IDS:
            if dst == src:
                continue
            got = _states_from([m for _, m in clean.nodes[dst].rx], src)
            # 100 %: every state the ground received from src, in order, at dst (the last may still be in flight)
            assert got == at_ground[: len(got)] and len(at_ground) - len(got) <= 1, (src, dst, len(at_ground), len(got))
    for sid in IDS:
        assert clean.result.ground["links"][str(sid)]["superseded"] == 0  # the latest-wins slots never overflowed
        assert clean.nodes[sid].core.metrics()["stale_neighbour_cycles"] == 0


def test_impaired_links_lose_only_what_the_link_corrupted_or_the_scheduler_superseded(impaired: Flight) -> None:
    for dst in IDS:
        missing = 0
        for src in IDS:
            if src == dst:
                continue
            at_ground = _states_from([m for u, _, m in impaired.ground.rx if u == src], src)
            got = _states_from([m for _, m in impaired.nodes[dst].rx], src)
            assert set(got) <= set(at_ground) and got == sorted(got), "nothing invented, nothing reordered"
            missing += len(at_ground) - len(got)
            assert len(got) >= 0.97 * len(at_ground), (src, dst)
        codec = impaired.nodes[dst].core.metrics()["link"]
        rejected = codec["bad_crc"] + codec["bad_frame"] + codec["unknown_msgid"] + codec["bad_signature"]
        superseded = impaired.result.ground["links"][str(dst)]["superseded"]
        # every lost neighbour state is accounted for by a frame the link corrupted (a UAVF_STATE_BATCH carries
        # up to one state of each other UAV) or a slot overwritten, + one per neighbour in flight
        others = len(IDS) - 1
        assert 0 < missing <= rejected * others + superseded + others, (dst, missing, rejected, superseded)


# ------------------------------------------------------------------ link budget and health


@pytest.mark.parametrize("which", ["clean", "impaired"])
def test_link_never_exceeded_capacity(which: str, request: pytest.FixtureRequest) -> None:
    f: Flight = request.getfixturevalue(which)
    for sid in IDS:
        tr = f.trace[sid]
        for name, rows in (("up", tr["rx"]), ("down", tr["tx"])):
            t = np.array([r[0] for r in rows])
            n = np.array([len(r[1]) for r in rows], dtype=float)
            peak = window_peak_b_s(t, n)
            assert peak <= CAPACITY_B_S, f"link {sid} {name}: {peak:.0f} B/s in some 1 s window"
        t = np.array([r[0] for r in tr["rx"]])
        n = np.array([len(r[1]) for r in tr["rx"]], dtype=float)
        steady = t > f.result.startup_s + 5.0
        mean = n[steady].sum() / (t[steady][-1] - t[steady][0])
        assert mean <= 0.5 * CAPACITY_B_S, f"link {sid}: steady ground->UAV traffic {mean:.0f} B/s"
        lk = f.result.link[str(sid)]
        for d in ("ground_to_air", "air_to_ground"):
            assert lk[d]["overrun"] == 0


def test_onboard_control_was_healthy(clean: Flight) -> None:
    assert clean.result.mpc_solved.all(), clean.result.fallback_reasons
    for sid in IDS:
        m = clean.nodes[sid].core.metrics()
        assert m["mpc_fallbacks"] == 0 and m["link"]["bad_crc"] == 0 and m["link"]["bad_signature"] == 0, sid
        assert m["gains_version"] == 1 and m["gains_rejected"] == 0
        lk = clean.result.link[str(sid)]
        assert lk["ground_to_air"]["dropped"] == 0 and lk["air_to_ground"]["dropped"] == 0


def test_the_ideal_link_relays_every_state_to_every_uav_at_any_n() -> None:
    """``--ideal-link`` is the no-link model: every UAV's state reaches all, every cycle.  The relay by need
    (formation neighbours at 10 Hz, the rest at 2 Hz) must not apply there: with 6 UAVs in a line each UAV
    has non-neighbours it would sub-rate."""
    from onboard.mission.schema import parse_scenario

    doc = {"name": "line6", "duration_s": 6.0,
           "vehicles": [{"id": i + 1, "position_m": [0.0, -30.0 * i], "velocity_m_s": [25.0, 0.0]} for i in range(6)],
           "formation": {"shape": "line_abreast", "spacing_m": 30.0, "course_deg": 90.0, "speed_m_s": 25.0}}
    sc = parse_scenario(doc, "<test>")
    ideal = simulator.simulate(sc, ideal_link=True).ground["relay"]
    assert ideal["withheld"] == 0 and set(k for k, n in ideal["relayed"].items() if n) == {"full"}
    linked = simulator.simulate(sc).ground["relay"]  # the link model relays by need: some states withheld
    assert linked["withheld"] > 0


def test_each_uav_reports_its_plan_and_its_autopilot_to_the_ground(clean: Flight) -> None:
    """UAVF_PLAN (the operator's map) carries each UAV's own newest plan, at most every 2 s, and a count-0 one when
    it leaves danger mode; UAVF_LINK_STATUS carries its vehicle's armed state and mode."""
    from onboard.core.autonomy import PLAN_PERIOD_S

    for sid in IDS:
        node = clean.nodes[sid]
        rx = [(t, m) for u, t, m in clean.ground.rx if u == sid]
        plans = [m for _, m in rx if m.get_type() == "UAVF_PLAN"]
        shown = [m for m in plans if m.count > 0]
        assert shown and plans[-1].count == 0  # planned round the obstacles, then back in safe mode
        arrived = [t for t, m in rx if m.get_type() == "UAVF_PLAN" and m.count > 0]  # ground time (a frame may wait a little)
        assert all(b - a >= PLAN_PERIOD_S - 0.2 for a, b in zip(arrived, arrived[1:], strict=False))
        own = {round(e.t_s * 1000): e for e in node.core.plan_events if e.uav_index == node.core.index and e.status == "ok"}
        for m in shown:  # each the UAV's own plan of that time, to float32
            e = own[m.time_boot_ms]
            w = np.asarray(e.waypoints_m)[:16, :2]
            assert m.count == len(w) and m.map_version == e.map_version
            assert np.allclose(np.c_[m.x_m[:m.count], m.y_m[:m.count]], w, atol=1e-3)
        status = [m for _, m in rx if m.get_type() == "UAVF_LINK_STATUS"]
        assert status[-1].autopilot_armed == 2 and str(status[-1].autopilot_mode).rstrip("\0") == "offboard"
        assert clean.ground.uav(sid).plan is None and clean.ground.uav(sid).autopilot_mode == "offboard"


def test_the_operators_goal_takes_the_real_formation_there_and_holds_it() -> None:
    """``goal`` through the ground core in a fast-time flight of the whole stack: the square turns to the goal, keeps
    its shape, and every UAV is in HOLD once its centre is within the arrival radius."""
    from groundstation.goal import bearing_deg

    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_square.yaml")
    goal = (2200.0, 500.0)
    f = _fly(sc, operator=((40.0, f"goal {goal[0]} {goal[1]}"),))
    assert f.ground.answers and f.ground.answers[0]["ok"], f.ground.answers
    tracker = f.ground.goal
    assert tracker is not None and not tracker.active  # arrived
    arrived = next(e for e in f.ground.events if e["kind"] == "goal")
    k = int(round((arrived["t_s"] - f.ground.t_start_s) / sc.controller.dt_s))
    centre = f.result.position_m[:, :, :2].mean(axis=1)
    assert math.dist(centre[k], goal) <= tracker.arrive_radius_m(f.ground) + 30.0
    k40 = int(round(40.0 / sc.controller.dt_s))
    assert math.dist(centre[k40], goal) > 1000.0  # it had to fly there
    # the fleet's heading at the arrival points at the goal, and the square held its shape on the way
    v = f.result.velocity_m_s[k, :, :2].mean(axis=0)
    heading = math.degrees(math.atan2(v[0], v[1])) % 360.0
    assert abs((heading - bearing_deg(tuple(centre[k]), goal) + 180.0) % 360.0 - 180.0) < 15.0
    side = sc.formation.spacing_m  # the square, turned to the new course: its six distances, whatever the rotation
    want = np.array([side] * 4 + [side * math.sqrt(2.0)] * 2)
    for j in range(k40 + 300, k, 10):
        p = f.result.position_m[j, :, :2]
        d = np.sort([np.linalg.norm(p[a] - p[b]) for a in range(4) for b in range(a + 1, 4)])
        assert np.max(np.abs(d - want)) < 1.0, (j, d)
    assert all(nd.core.forced_mode == mavlink.UAVF_FLIGHT_MODE_HOLD for nd in f.nodes.values())


def test_rtl_of_one_uav_takes_it_home_while_the_others_fly_on() -> None:
    """``rtl 2`` through the ground core in a fast-time flight: UAV 2's core leaves the formation for its vehicle's
    return to launch (the COMMAND_ACK is ACCEPTED once the vehicle confirmed, the status says RTL), UAV 2 flies back
    to its start position and lands (2-D: stops and disarms), and the other three keep flying east in formation."""
    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_square.yaml")
    t_rtl = 30.0
    f = _fly(sc, operator=((t_rtl, "rtl 2"),))
    assert f.ground.answers and f.ground.answers[0]["ok"], f.ground.answers
    dt = sc.controller.dt_s
    k_rtl = int(round(t_rtl / dt))
    home = np.asarray(sc.vehicles[1].position_m, dtype=float)
    p2 = f.result.position_m[:, 1, :2]
    d_home = np.linalg.norm(p2 - home, axis=1)
    assert d_home[k_rtl] > 600.0  # far out east when told
    assert d_home[-1] < 2.0 and np.linalg.norm(f.result.velocity_m_s[-1, 1]) < 0.2  # home, stopped
    core2 = f.nodes[2].core
    assert core2.vehicle_mode == "land" or core2.mode_name in ("rtl", "land")
    veh2 = f.nodes[2].vehicle
    assert veh2.state().mode == "landed" and not veh2.state().armed
    # acknowledged once the vehicle confirmed: the ground's command state, and the UAV's own words
    c = f.ground.uav(2).commands[mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH]
    assert c.state == "acked" and c.result == mavlink.MAV_RESULT_ACCEPTED
    assert any("flight mode RTL" in e["text"] for e in core2.events)
    status = [m for (u, _, m) in f.ground.rx if u == 2 and m.get_type() == "UAVF_LINK_STATUS"]
    assert status[-1].flight_mode == mavlink.UAVF_FLIGHT_MODE_RTL
    # the other three fly on: east at the formation's speed, far from their homes, at the square's distances
    others = [0, 2, 3]
    v_end = f.result.velocity_m_s[-1, others, :2]
    assert np.all(v_end[:, 0] > sc.limits.speed_min_m_s) and np.all(np.abs(v_end[:, 1]) < 2.0)
    side = sc.formation.spacing_m  # three corners of the square: two sides and a diagonal, once UAV 2 has gone
    want = np.array([side, side, side * math.sqrt(2.0)])
    for j in range(k_rtl + int(40.0 / dt), len(f.result.t_s), 10):
        p = f.result.position_m[j, others, :2]
        d = np.sort([np.linalg.norm(p[a] - p[b]) for a in range(3) for b in range(a + 1, 3)])
        assert np.max(np.abs(d - want)) < 1.0, (j, d)
    # UAV 2 braked and turned inside the formation: every pair kept the safety separation
    p = f.result.position_m[k_rtl:, :, :2]
    sep = min(float(np.min(np.linalg.norm(p[:, a] - p[:, b], axis=1))) for a in range(4) for b in range(a + 1, 4))
    assert sep >= sc.safety.separation_min_m
    assert all(f.nodes[s].core.vehicle_mode is None for s in (1, 3, 4))


def test_a_uav_in_single_file_reports_it_to_the_ground() -> None:
    """The table's mode column (issue 14: safe/danger/single file/loiter): a UAV flying the narrow passage single
    file says so in its UAVF_LINK_STATUS, and is back to safe mode after it."""
    sc = load_scenario(ROOT / "sitl_scenarios" / "narrow_passage.yaml")
    f = _fly(sc)
    single = {sid for _, i in f.result.single_file for sid in [sc.vehicles[i].id]}
    assert single  # the scenario's point: some UAVs went single file
    for sid in sc.vehicles:
        modes = [int(m.flight_mode) for u, _, m in f.ground.rx if u == sid.id and m.get_type() == "UAVF_LINK_STATUS"]
        reported = mavlink.UAVF_FLIGHT_MODE_SINGLE_FILE in modes
        assert reported == (sid.id in single), (sid.id, sorted(set(modes)))
        assert modes[-1] == mavlink.UAVF_FLIGHT_MODE_SAFE

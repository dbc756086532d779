"""One wiring: ``uavf onboard`` (the driver on a fake clock) and ``uavf sim`` give identical commands and frames.

``uavf sim`` records, for one UAV, what crossed its node's ports: the bytes its
ground link delivered and when, the vehicle states it read, and the times it
serviced the link.  The real onboard program (:class:`OnboardProcess`, the
driver ``deploy/`` starts) is then fed exactly those inputs on a fake clock:
it must command the same accelerations at the same mission times, and write
the same ground-link frames, byte for byte (signatures included).  Any drift
between the two wirings (an extra message, a different order, a different
time base, a setting one of them forgets) fails it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from onboard.mission.schema import load_scenario
from onboard.ports import ManualClock, VehicleState
from onboard.program.process import OnboardProcess, load_onboard_config
from sitl_scenarios.fasttime.simulator import simulate

ROOT = Path(__file__).resolve().parents[1]


class ReplayLink:
    """Delivers recorded ground-link bytes once the clock reaches their time; keeps what is written."""

    def __init__(self, rx: list[tuple[float, bytes]], clock: ManualClock) -> None:
        self._rx = list(rx)
        self._clock = clock
        self.tx: list[tuple[float, bytes]] = []

    def read(self, max_bytes: int = 4096) -> bytes:
        if self._rx and self._rx[0][0] <= self._clock.now_s():
            return self._rx.pop(0)[1]
        return b""

    def write(self, data: bytes) -> int:
        self.tx.append((self._clock.now_s(), bytes(data)))
        return len(data)

    def close(self) -> None:
        pass


class ReplayVehicle:
    """Returns the recorded states in order; records the commands."""

    def __init__(self, states: list[VehicleState]) -> None:
        self._states = list(states)
        self.commands: list[tuple[float, Any]] = []
        self._streaming = False

    @property
    def streaming(self) -> bool:
        return self._streaming

    def state(self) -> VehicleState:
        return self._states.pop(0)

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        self._streaming = True

    def send_acceleration(self, accel_enu_m_s2: Any, t_s: float) -> None:
        self.commands.append((t_s, np.asarray(accel_enu_m_s2, dtype=float).copy()))

    def hold(self, timeout_s: float = 5.0) -> None:
        self._streaming = False

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[int, dict[str, Any]], Path]:
    """paper_obstacles_short for 32 s (formation, danger mode, pop-up D at 25.6 s) in ``uavf sim``, traced."""
    d = tmp_path_factory.mktemp("parity")
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml").read_text())
    doc["duration_s"] = 32.0
    mission = d / "mission.yaml"
    mission.write_text(yaml.safe_dump(doc))
    trace: dict[int, dict[str, Any]] = {}
    res = simulate(load_scenario(mission), trace=trace, record_commands=True)
    return res, trace, mission


def _config(rec: dict[str, Any], uav: int, mission: Path, tmp_path: Path, **extra: Any) -> Any:
    """``uav``'s onboard configuration for a replay of ``rec`` (its signing key written to ``tmp_path``)."""
    key = tmp_path / "link.key"
    key.write_bytes(rec["key"])
    key.chmod(0o600)
    return load_onboard_config(None, {"serial_device": "/dev/null", "system_id": uav, "mission_file": str(mission),
                                      "key_file": str(key), "log_dir": str(tmp_path), "simulate_sensor": True, **extra})


def _replay(proc: Any, clock: ManualClock, ticks: list[float]) -> None:
    """Step ``proc`` at every recorded tick, then shut it down."""
    try:
        for t in ticks:
            clock.set(t)
            proc.step()
    finally:
        proc.shutdown()


@pytest.mark.parametrize("uav", [1, 2])
def test_the_onboard_program_commands_what_uavf_sim_commands(flight: Any, uav: int, tmp_path: Path) -> None:
    res, trace, mission = flight
    rec = trace[uav]
    clock = ManualClock(0.0)
    link = ReplayLink(rec["rx"], clock)
    vehicle = ReplayVehicle(rec["states"])
    _replay(OnboardProcess(_config(rec, uav, mission, tmp_path), vehicle=vehicle, link=link, clock=clock), clock,
            rec["ticks"])
    sim = res.commands[uav]
    assert len(sim) > 250  # the flight: formation, danger mode, the pop-up
    assert any(e.uav_index == uav - 1 for e in res.plan_events)  # this UAV planned in danger mode
    assert len(vehicle.commands) == len(sim)
    for (t_a, a), (t_b, b) in zip(vehicle.commands, sim, strict=False):
        assert t_a == t_b and np.array_equal(a, b), (t_a, a, t_b, b)
    assert link.tx == rec["tx"]  # the same frames at the same times, signatures included


def test_a_drifted_wiring_is_caught(flight: Any, tmp_path: Path) -> None:
    """The comparison can fail: one setting changed on board (the MPC profile) changes the commands."""
    res, trace, mission = flight
    rec = trace[1]
    clock = ManualClock(0.0)
    vehicle = ReplayVehicle(rec["states"])
    _replay(OnboardProcess(_config(rec, 1, mission, tmp_path, mpc_profile="486"), vehicle=vehicle,
                           link=ReplayLink(rec["rx"], clock), clock=clock), clock, rec["ticks"])
    sim = res.commands[1]
    differ = len(vehicle.commands) != len(sim) or any(
        not np.array_equal(a, b) for (_, a), (_, b) in zip(vehicle.commands, sim, strict=False))
    assert differ


class _EngageRecordingVehicle(ReplayVehicle):
    """The replayed vehicle, recording the clock at each ``start_offboard``."""

    def __init__(self, states: list[Any], clock: ManualClock) -> None:
        super().__init__(states)
        self._engage_clock, self.engaged_s = clock, []

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        self.engaged_s.append(self._engage_clock.t_s)
        super().start_offboard(hold_altitude_m, timeout_s)


def test_the_driver_engages_an_external_autopilot_ahead_of_the_start(flight: Any, tmp_path: Path) -> None:
    """``uavf onboard`` on an external multicopter (``NodeOptions.engage_lead_s``): its loop waits for the start
    without cycles (re-phased on it), and enters the stream between them, the lead before the start, once; the
    commands are still uavf sim's."""
    from onboard.core.node import NodeOptions
    from onboard.program.process import ENGAGE_LEAD_S

    res, trace, mission = flight
    rec = trace[1]
    clock = ManualClock(0.0)
    vehicle = _EngageRecordingVehicle(rec["states"], clock)
    proc = OnboardProcess(_config(rec, 1, mission, tmp_path), vehicle=vehicle, link=ReplayLink(rec["rx"], clock),
                          clock=clock)
    assert proc.node.options.engage_lead_s == 0.0  # a vehicle given by the caller: released at the start, as in sim
    proc.node.options = NodeOptions(engage_lead_s=ENGAGE_LEAD_S)
    _replay(proc, clock, rec["ticks"])
    t0 = proc.core.t_start_s
    assert t0 is not None and len(vehicle.engaged_s) == 1
    # at most the lead before the start (one 10 ms tick late), and before the start by most of the announcement
    # (uavf sim's ground announces it 1 s ahead here: the engagement is at its acceptance)
    assert t0 - ENGAGE_LEAD_S - 0.011 <= vehicle.engaged_s[0] < t0 - 0.5, (vehicle.engaged_s, t0)
    sim = res.commands[1]
    assert len(vehicle.commands) == len(sim)
    assert all(t_a == t_b and np.array_equal(a, b) for (t_a, a), (t_b, b) in zip(vehicle.commands, sim, strict=True))


def test_the_onboard_program_keeps_no_trajectory_rows_between_metrics_writes(flight: Any, tmp_path: Path) -> None:
    """``uavf onboard`` moves its trajectory rows to ``uav<ID>_trajectory.jsonl`` at every metrics write
    (onboard/program/records.py): none stay in memory, the file holds one row per flying cycle, in order, and
    the metrics file names it and counts them."""
    from onboard.program.records import load_uav_metrics, read_trajectory

    res, trace, mission = flight
    rec = trace[1]
    clock = ManualClock(0.0)
    vehicle = ReplayVehicle(rec["states"])
    proc = OnboardProcess(_config(rec, 1, mission, tmp_path, metrics_period_s=0.0), vehicle=vehicle,
                          link=ReplayLink(rec["rx"], clock), clock=clock)
    rows_file = tmp_path / "uav1_trajectory.jsonl"
    held = []
    try:
        for k, t in enumerate(rec["ticks"]):
            clock.set(t)
            proc.step()
            if k % 97 == 96:
                held.append(len(proc.core.trajectory))
                proc.write_metrics()
                assert proc.core.trajectory == []
    finally:
        proc.shutdown()
    assert max(held) > 0 and proc.core.trajectory == []
    rows = read_trajectory(rows_file)
    assert len(rows) == len(vehicle.commands) == len(res.commands[1])  # one per flying cycle, the whole flight
    assert [r[0] for r in rows] == sorted(r[0] for r in rows)
    m = load_uav_metrics(tmp_path / "uav1_metrics.json")
    assert m["trajectory_file"] == rows_file.name and m["trajectory_rows"] == len(rows) and m["trajectory"] == rows
    assert m["trajectory_first_t_s"] == rows[0][0] and m["trajectory_last_t_s"] == rows[-1][0]
    assert "trajectory" not in json.loads((tmp_path / "uav1_metrics.json").read_text())

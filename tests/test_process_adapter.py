"""``uavf onboard`` through the real MAVLink adapter, against the built-in vehicle (``uavf vehicle``).

Two UAVs (separate OS processes: 2 built-in PX4-personality multicopters
started airborne, 2 onboard processes, the ground station and the link relay)
fly 12 s of a line-abreast formation.  The adapter (not the direct model)
carries the commands: checked from the onboard metrics (own states as read
back from the autopilot's telemetry) and the ground's tlogs.

The vehicles, the link relay, the ground station and the onboard processes
all run on a clock ``SPEEDUP`` times faster than the wall clock (the same K
to every process); the checks are on mission time and counters.
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from onboard.mission.schema import load_scenario
from sitl_scenarios.builtin_vehicle.testing import running_vehicle
from sitl_scenarios.process_run import ProcessRun, fleet_track, read_tlog

pytestmark = pytest.mark.integration

MISSION = """\
name: process_adapter
description: 2 built-in multicopters, line abreast, through the MAVLink adapter
duration_s: 12.0
vehicles:
  - {id: 1, position_m: [0.0, 12.0], velocity_m_s: [8.0, 0.0]}
  - {id: 2, position_m: [-4.0, -6.0], velocity_m_s: [8.0, 0.0]}
formation: {shape: line_abreast, spacing_m: 10.0, course_deg: 90.0, speed_m_s: 8.0}
limits: {speed_min_m_s: 2.0, speed_max_m_s: 14.0, accel_max_m_s2: 3.0}
controller:
  dt_s: 0.1
  mpc: {horizon_steps: 10}
  safe_mode: {q_position: 0.02, q_velocity: 0.1}
"""
FLIGHT_S = 12.0
IDS = [1, 2]
MISSION_Y = {1: 12.0, 2: -6.0}
ALTITUDE_M = 20.0
#: Every process's clock (vehicles included) runs this many times faster than the wall clock.
SPEEDUP = 4.0


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory, sped_up_process_run: type) -> dict[str, Any]:
    wd = tmp_path_factory.mktemp("process_adapter")
    mission = wd / "mission.yaml"
    mission.write_text(MISSION)
    sc = load_scenario(mission)
    init = sc.initial_states()
    run: ProcessRun = sped_up_process_run(wd, mission, IDS, duration_s=FLIGHT_S, speedup=SPEEDUP)
    with ExitStack() as vehicles:
        run.autopilots = [
            vehicles.enter_context(running_vehicle(
                "px4", "multicopter", instance=i, start_enu_m=[*init[i, :2], ALTITUDE_M],
                start_vel_enu_m_s=[*init[i, 2:], 0.0], sysid=sid, prearm_delay_s=0.0,
                extra_args=["--max-speed", "16", "--max-accel", "5"], log_path=wd / f"vehicle{sid}.log", speedup=SPEEDUP))[1]
            for i, sid in enumerate(IDS)
        ]
        try:
            run.start()
            status = run.wait(FLIGHT_S / SPEEDUP + 40.0)
        finally:
            relay = run.stop()
    return {"wd": wd, "mission": sc, "status": status, "relay": relay, "uav": run.onboard_metrics(),
            "track": fleet_track({sid: wd / f"gcs_link{sid}.tlog" for sid in IDS}, IDS)}


def test_onboard_ran_through_the_adapter(flown: dict[str, Any]) -> None:
    assert flown["status"] == 0, (Path(flown["wd"]) / "gcs.log").read_text()[-2000:]
    assert sorted(flown["uav"]) == IDS
    for sid, m in flown["uav"].items():
        assert m["gains_version"] == 1 and m["map_version"] == 1
        tr = np.array(m["trajectory"])
        assert tr[-1, 0] > 0.8 * FLIGHT_S, "commanded (nearly) the whole flight"
        assert abs(tr[0, 3]) < 14.0 and tr[0, 2] == pytest.approx(MISSION_Y[sid], abs=3.0), "states read from the autopilot"


def test_flew_the_commanded_course(flown: dict[str, Any]) -> None:
    for _sid, m in flown["uav"].items():
        assert m["mpc_fallbacks"] == 0
        tr = np.array(m["trajectory"])
        # the autopilot's telemetry shows the vehicle flying the commanded course (east, 8 m/s)
        x0, x1 = tr[0, 1], tr[-1, 1]
        assert (x1 - x0) / (tr[-1, 0] - tr[0, 0]) == pytest.approx(8.0, rel=0.25)


def test_formation_error_fell(flown: dict[str, Any]) -> None:
    t, st = flown["track"]
    # every state an onboard process sent after the first 2 s reached the ground (in those the onboard processes
    # switch their autopilots to offboard: start_offboard streams setpoints until the mode is confirmed, ~1.3 s,
    # without sending states).  Counted against the cycles the onboard process flew, not against 10 Hz of wall
    # time: at 4x on a 2-core machine shared with the rest of the suite the onboard loop skips cycles (counted in
    # its metrics), and a CI run had 75 grid instants for 80 expected while the link lost nothing.
    assert t.min() < 2.0
    for sid, m in flown["uav"].items():
        flew = np.array(m["trajectory"])[:, 0]
        stamps_s = np.array([msg.time_boot_ms / 1000.0 for _, msg in read_tlog(Path(flown["wd"]) / f"gcs_link{sid}.tlog")
                             if msg.get_type() == "UAVF_STATE_ENU" and msg.get_srcSystem() == sid])
        # up to the last state the ground received (the link delivers in order, so every state offered before it has
        # arrived or been superseded): states offered after it were still in the relay when the flight ended, and how
        # many depends on the machine's load (a run beside the unit tier: 7 states, 0.7 s, behind at 4x)
        end_s = min(FLIGHT_S - 0.5, float(stamps_s.max()))
        assert end_s > 0.5 * FLIGHT_S, f"UAV {sid}: the last state at the ground is from {end_s:.1f} s"
        # distinct state times: a cycle that read the same autopilot state as the one before (telemetry and the loop
        # both at 10 Hz, beating under load) flies it again but offers nothing new (a CI run: 96 cycles, 93 states)
        sent_after = int(np.unique(flew[(flew >= 2.0) & (flew <= end_s)]).size)
        got = int(np.sum((stamps_s >= 2.0) & (stamps_s <= end_s)))
        assert sent_after > 0.5 * (end_s - 2.0) / 0.1, f"UAV {sid} flew {sent_after} states from 2 s to {end_s:.1f} s"
        # telemetry is latest-wins: a state the port has not drained when the next cycle offers one is replaced, and
        # counted (a loaded machine: a fresh-clone CI run had 75 at the ground for 97 cycles); none may vanish uncounted
        superseded = m["scheduler_superseded_by_type"].get("UAVF_STATE_ENU", 0)
        assert got + superseded >= sent_after - 2, \
            f"UAV {sid}: {got} states at the ground and {superseded} superseded for {sent_after} distinct states flown"
    f = flown["mission"].formation_model()
    err = np.array([f.error_m(s[:, :2]) for s in st])
    assert err[0] > 4.0 and err[-1] < 0.5 * err[0], f"formation error {err[0]:.1f} m -> {err[-1]:.1f} m"

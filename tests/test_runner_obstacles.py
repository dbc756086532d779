"""``uavf run`` of the paper's obstacle scenario, shortened (issue 5 acceptance; full run: docs/runner.md).

The derived scenario keeps what the full ``sitl_scenarios/paper_obstacles.yaml``
(Sec. IV-A/C, Fig. 8/10/11) exercises, in 68 s of flight instead of 170 s: the
four built-in fixed-wing vehicles start in their square slots, meet one known
obstacle (the paper's A, moved to x = 550 m: danger mode, formation broken),
detect one pop-up obstacle (the paper's D, x = 850 m, unknown until a UAV's
200 m sensor reaches it; the map update goes over the ground link) and regroup.
Oracles: the same criteria ``uavf sim`` evaluates on the same scenario,
exit status 0, the pop-up detected in flight, no obstacle entered, from the
vehicles' own telemetry.  ``uavf sim`` measures formed 7.5 s, regrouped 50.3 s,
closest approach 10.0 m, minimum separation 11.1 m; the real-time flight must
keep the 4 m buffer and 8 m between UAVs, as the full scenario's criteria do.

History: real-time runs used to cut D's corner (1.9-3.4 m, once 0 m in the
full scenario) and fly 2.3 m from each other while ``uavf sim`` kept 10 m.
The cause was not tracking lag but two danger-mode bugs that only the
onboard process (which plans its own UAV only) exposed: a stale shared
lane-0 plan kept a UAV in single file on a path planned before the pop-up,
and the speed deconfliction skipped every UAV it held no path for
(``tests/test_own_path_modes.py``).  With both fixed the real-time tracks
match ``uavf sim`` within about 1 m (docs/runner.md).

The pop-up report, the map update, the neighbour relay, clearance and
separation of the same scenario are also checked exactly, in fast time and
for the fixed-wing dynamics, by ``tests/test_fasttime_stack.py``.

Speedup: this flight stays in real time.  With ``--speedup 4``, 3 and 2 (on a
2-core machine shared with other work) an onboard process exited each time,
at 40-42 s of mission time: ``onboard loop stalled > 0.50 s: stop streaming``
right after the danger -> safe switch at 39.3 s, followed by ``MPC fallback:
QP not solved: solved inaccurate``.  The adapter's stall watchdog counts
0.5 s of the process clock, i.e. 0.5/K s of wall time, and the first
safe-mode solves after the regroup are slow enough to exceed 0.25 s of wall
time.  The criteria are not loosened; the speedup is 1 until that solve is
faster (or the watchdog counts CPU, not wall, stalls).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]

SCENARIO = ROOT / "sitl_scenarios" / "paper_obstacles_short.yaml"
#: Every process's clock runs this many times faster than the wall clock.
SPEEDUP = 1


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    tmp = tmp_path_factory.mktemp("runner_obstacles")
    out = tmp / "out"
    p = subprocess.run(UAVF + ["run", str(SCENARIO), "--out", str(out), "--no-plots", "--speedup", str(SPEEDUP)],
                       cwd=ROOT,
                       capture_output=True, text=True, timeout=200)
    return {"out": out, "status": p.returncode, "stdout": p.stdout, "stderr": p.stderr,
            "metrics": json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else {}}


def test_short_obstacle_scenario_passes_its_criteria(flown: dict[str, object]) -> None:
    assert flown["status"] == 0, (flown["stdout"], flown["stderr"])
    m = flown["metrics"]
    assert isinstance(m, dict) and m["passed"]
    assert {c["name"] for c in m["criteria"]} >= {
        "form_by_s", "regroup_by_s", "obstacle_clearance_min_m", "separation_min_m", "limits",
    }
    assert m["run"]["profile"] == "px4-plane"
    timing = json.loads((Path(str(flown["out"])) / "timing.json").read_text())
    assert timing["real_time_factor"] == SPEEDUP
    for uav, c in timing["onboard_cycles"].items():
        assert c["cycles"] + c["skipped"] >= 68.0 / 0.1, uav  # the loop ran the whole flight (mission time)


def test_formed_broke_for_the_obstacles_and_regrouped(flown: dict[str, object]) -> None:
    f = flown["metrics"]["formation"]  # type: ignore[index]
    assert f["formed"] and f["danger_phases"] >= 1
    assert f["formed_time_s"] < f["break_time_s"] < f["danger_exit_time_s"] < f["regroup_time_s"]


def test_popup_was_detected_in_flight_and_no_buffer_entered(flown: dict[str, object]) -> None:
    obs = {o["id"]: o for o in flown["metrics"]["obstacles"]}  # type: ignore[index]
    assert set(obs) == {"A", "D"}
    assert obs["D"]["popup"] and obs["D"]["detected_time_s"] is not None
    assert 0.0 < obs["D"]["detected_time_s"] < 68.0
    for o in obs.values():
        assert o["min_distance_m"] >= 4.0, o  # the 4 m buffer (uavf sim: 10.0 m)

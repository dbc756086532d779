"""``uavf run --profile mavsdk-px4``: the copter square flown through the MAVSDK backend (issue 16).

The runner starts the built-in PX4 vehicles, and every onboard process drives its vehicle
through MAVSDK's native library (the ``mavsdk`` wheel's C++ core) instead of the pymavlink
adapter.  Before the ``streaming`` property of :class:`onboard.ports.Vehicle` was part of every
backend this profile ended within 20 s with an AttributeError; the flight must now pass the
scenario's own criteria.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from onboard.program.records import load_uav_metrics

pytest.importorskip("mavsdk")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]
#: as the pymavlink copter squares of tests/test_runner.py: 2 keeps a margin for another test worker's load
SPEEDUP = 2


@pytest.fixture(scope="module")
def mavsdk_flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    tmp = tmp_path_factory.mktemp("mavsdk")
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "copter_square.yaml").read_text())
    doc["runner"].update({"altitude_m": 4.0, "prearm_delay_s": 1.0})
    scenario = tmp / "copter_square.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    out = tmp / "out"
    p = subprocess.run(UAVF + ["run", str(scenario), "--out", str(out), "--profile", "mavsdk-px4", "--duration-s", "25",
                               "--no-plots", "--speedup", str(SPEEDUP)],
                       cwd=ROOT, capture_output=True, text=True, timeout=200)
    return {"out": out, "status": p.returncode, "stdout": p.stdout, "stderr": p.stderr}


def test_copter_square_passes_through_mavsdk(mavsdk_flight: dict[str, object]) -> None:
    r = mavsdk_flight
    assert r["status"] == 0, (r["stdout"], r["stderr"])
    out = Path(str(r["out"]))
    m = json.loads((out / "metrics.json").read_text())
    assert m["run"]["profile"] == "mavsdk-px4" and m["run"]["start"] == "ground"
    assert m["passed"]
    crit = {c["name"]: c for c in m["criteria"]}
    assert set(crit) >= {"form_by_s", "rms_formation_error_max_m", "separation_min_m", "limits"}
    assert all(c["passed"] for c in crit.values()), crit
    assert m["formation"]["formed_time_s"] <= 20.0
    assert m["separation"]["min_m"] >= 1.5
    assert all(p["exit_status"] == 0 for p in m["run"]["processes"]), m["run"]["processes"]


def test_every_uav_was_driven_through_mavsdk(mavsdk_flight: dict[str, object]) -> None:
    out = Path(str(mavsdk_flight["out"]))
    for sid in (1, 2, 3, 4):
        um = load_uav_metrics(out / "processes" / f"uav{sid}_metrics.json")
        assert um["vehicle_backend"] == "MavsdkLink"
        assert um["stream_reengagements"] == 0 and um["hold_failures"] == 0
        log = (out / "logs" / f"onboard{sid}.log").read_text()
        # MAVSDK's own C++ core found this UAV's autopilot (its log line, not ours)
        assert "MAVSDK version" in log and f"(system ID: {sid})" in log
        assert "stalled" not in log and "left Offboard" not in log


def test_metrics_json_counts_the_onboard_mpc_fallbacks(mavsdk_flight: dict[str, object]) -> None:
    """Issue 16: metrics.json said 0 MPC fallbacks where the per-UAV files counted some in the first seconds
    (before record_from_s).  It is now their sum, with the per-UAV detail, and the safety section theirs too."""
    out = Path(str(mavsdk_flight["out"]))
    m = json.loads((out / "metrics.json").read_text())
    total = 0
    interventions = 0
    for sid in (1, 2, 3, 4):
        um = load_uav_metrics(out / "processes" / f"uav{sid}_metrics.json")
        col = um["trajectory_columns"].index("mpc_solved")
        unsolved = [row[0] for row in um["trajectory"] if row[col] < 0.5]
        assert len(unsolved) == um["mpc_fallbacks"]  # the cycle log agrees with the counter
        u = m["mpc"]["per_uav"][str(sid)]
        assert u["fallbacks"] == um["mpc_fallbacks"] and u["fallback_reasons"] == um["mpc_fallback_reasons"]
        assert u["steps"] == len(um["trajectory"])
        total += um["mpc_fallbacks"]
        interventions += um["safety_interventions"]
        assert m["safety"]["per_uav"][str(sid)]["interventions"] == um["safety_interventions"]
    assert m["mpc"]["fallbacks"] == total
    assert m["mpc"]["solved"] == m["mpc"]["steps"] - total
    assert sum(m["mpc"]["fallback_reasons"].values()) == total
    assert m["safety"]["filter_interventions"] == interventions

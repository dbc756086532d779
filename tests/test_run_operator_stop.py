"""``stop`` from the operator ends a ``uavf run`` flight there: the report judges the flight up to the stop.

Before, the ground station ended at the operator's ``stop`` but the onboard processes flew on without it until
the mission's duration (the runner waited for them), so the report recorded the UAVs for another ~48 s after the
stop, the formation falling apart (found flying test_console_run.py's flight that way).
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_rtl_land_run import _operator, _started  # (pytest puts tests/ on sys.path)

from groundstation.console.client import UdpGroundClient

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]
DURATION_S = 300.0
STOP_AT_S = 12.0

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]


def test_the_operators_stop_ends_the_flight_and_its_report(tmp_path: Path) -> None:
    out = tmp_path / "paper_square"
    run = subprocess.Popen(UAVF + ["run", str(ROOT / "sitl_scenarios" / "paper_square.yaml"), "--out", str(out),
                                   "--no-plots", "--speedup", "4", "--duration-s", f"{DURATION_S:g}"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        gcs, token = _operator(out, run)
        _started(gcs, token, STOP_AT_S)
        client = UdpGroundClient.open(gcs, token, timeout_s=2.0)
        t_stop = float(client.request("snapshot")["snapshot"]["mission_time_s"])
        answer = client.request("stop")
        assert answer == {"ok": True}, answer
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.terminate()
            run.communicate(timeout=30)
    assert run.returncode in (0, 1), stderr[-3000:]  # judged (1: a criterion failed), not a failure of a part
    gcs_m = json.loads((out / "processes" / "gcs_metrics.json").read_text())
    stopped = [e for e in gcs_m["events"] if e["kind"] == "mission_stopped"]
    assert len(stopped) == 1 and "stopped by the operator" in stopped[0]["text"], gcs_m["events"]
    # the report's flight ends at the stop: at most a few cycles after it (the runner's poll and SIGTERM), not
    # the mission's 300 s nor the ~48 s the onboard processes flew on before
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    t_last = max(float(r["t_s"]) for r in rows)
    assert t_stop - 1.0 <= t_last <= t_stop + 4.0, (t_stop, t_last)
    assert {int(r["uav"]) for r in rows} == {1, 2, 3, 4}
    m = json.loads((out / "metrics.json").read_text())
    assert "error" not in m, m.get("error")

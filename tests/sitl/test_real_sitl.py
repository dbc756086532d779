"""Real autopilot SITL tier (issue 16): ``pytest -m sitl`` with the binaries named by environment variables.

* ``UAVF_ARDUCOPTER``: an ArduPilot ``build/sitl/bin/arducopter``;
* ``UAVF_ARDUPLANE``: an ArduPilot ``build/sitl/bin/arduplane``;
* ``UAVF_PX4``: PX4's ``build/px4_sitl_sih/bin/px4`` (SIH).

Each test flies a shipped scenario through ``uavf run SCENARIO --sitl BINARY``: one real instance per UAV,
launched and stopped by the runner (:mod:`sitl_scenarios.sitl_launch`), homes at the start positions, the
profile's own bring-up (its parameters set and checked, nothing set by hand), and the scenario's own
criteria.  Unset variables skip the tests, so CI passes on the built-in vehicle alone.  docs/sitl.md says
how to build each SITL with the upstream steps.  Real time: minutes per test; do not run it on a loaded machine
(a real-time autopilot shares the CPU with the onboard programs).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "sitl_scenarios"

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(900)]


def _binary(var: str) -> Path:
    value = os.environ.get(var)
    if not value:
        pytest.skip(f"{var} is not set (the path of a real SITL binary; see docs/sitl.md)")
    path = Path(value)
    if not path.is_file():
        pytest.fail(f"{var}={value} is not a file")
    return path


def _fly(tmp_path: Path, scenario: str, binary: Path, *extra: str) -> tuple[int, dict, str]:
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "onboard.program.cli", "run", str(SCEN / scenario), "--sitl", str(binary), "--out", str(out),
         "--no-plots", "--quiet", *extra],
        capture_output=True, text=True, timeout=850, cwd=tmp_path,
    )
    metrics = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else {}
    return proc.returncode, metrics, proc.stderr[-3000:]


def _verdicts(metrics: dict) -> dict[str, bool]:
    return {v["name"]: bool(v["passed"]) for v in metrics.get("criteria", [])}


@pytest.mark.parametrize("scenario", ["copter_square.yaml", "copter_obstacles.yaml"])
def test_arducopter(tmp_path: Path, scenario: str) -> None:
    rc, m, err = _fly(tmp_path, scenario, _binary("UAVF_ARDUCOPTER"))
    assert m, f"no report: {err}"
    assert rc == 0 and all(_verdicts(m).values()), (_verdicts(m), err)
    assert m["separation"]["min_m"] >= 1.5


@pytest.mark.parametrize("profile", ["px4-copter", "mavsdk-px4"])
def test_px4_copter_square(tmp_path: Path, profile: str) -> None:
    rc, m, err = _fly(tmp_path, "copter_square.yaml", _binary("UAVF_PX4"), "--profile", profile)
    assert m, f"no report: {err}"
    assert rc == 0 and all(_verdicts(m).values()), (_verdicts(m), err)
    f = m["formation"]
    assert f["formed"] and f["rms_error_after_formed_m"] <= 0.4 and m["separation"]["min_m"] >= 1.5


@pytest.mark.parametrize("scenario", ["paper_square.yaml", "paper_obstacles_short.yaml"])
def test_arduplane(tmp_path: Path, scenario: str) -> None:
    rc, m, err = _fly(tmp_path, scenario, _binary("UAVF_ARDUPLANE"))
    assert m, f"no report: {err}"
    assert rc == 0 and all(_verdicts(m).values()), (_verdicts(m), err)

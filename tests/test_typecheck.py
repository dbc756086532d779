"""Checked code: ``ruff check`` and ``mypy --strict`` (both configured in pyproject.toml) report nothing.

Only the paths listed below are checked for now; the rest of the tree is being
cleaned package by package.  When a package is clean, add it to ``CHECKED``
(mypy) and ``RUFF_CHECKED`` (ruff); when both lists cover everything, the
tests can check the whole repository (mypy: ``files`` in pyproject.toml).
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Paths (relative to the repository root) that pass ``mypy --strict``; extend as packages become clean.
CHECKED = [
    "onboard/model",
    "onboard/control",
    "onboard/geometry",
    "onboard/planning",
    "onboard/danger",
    "onboard/mission",
    "onboard/errors.py",
    "onboard/settings.py",
    "onboard/link",
    "groundstation",
]

#: Paths that pass ``ruff check``; extend as packages become clean (then ``"."`` for the whole repository).
RUFF_CHECKED = [
    "onboard/model",
    "onboard/control",
    "onboard/geometry",
    "onboard/planning",
    "onboard/danger",
    "onboard/mission",
    "onboard/errors.py",
    "onboard/settings.py",
    "onboard/link",
    "tests/test_typecheck.py",
    "sitl_scenarios/builtin_vehicle",
    "sitl_scenarios/__init__.py",
    "sitl_scenarios/campaign",
    "sitl_scenarios/cmd_campaign.py",
    "sitl_scenarios/cmd_link.py",
    "sitl_scenarios/cmd_plan.py",
    "sitl_scenarios/cmd_run.py",
    "sitl_scenarios/cmd_sim.py",
    "sitl_scenarios/cmd_vehicle.py",
    "sitl_scenarios/metrics.py",
    "sitl_scenarios/plots.py",
    "sitl_scenarios/plots3d.py",
    "sitl_scenarios/process_run.py",
    "sitl_scenarios/report.py",
    "sitl_scenarios/scenes.py",
    "sitl_scenarios/scenes3d.py",
    "sitl_scenarios/serial_link.py",
    "groundstation",
    "bench",
    "tests/conftest.py",
    "tests/test_address.py",
    "tests/test_closed_loop.py",
    "tests/test_closed_loop_3d.py",
    "tests/test_collision.py",
    "tests/test_cuboids.py",
    "tests/test_danger.py",
    "tests/test_dialect.py",
    "tests/test_fixedwing_model.py",
    "tests/test_frames.py",
    "tests/test_geometry.py",
    "tests/test_ground_core.py",
    "tests/test_import_rule.py",
    "tests/test_lqr.py",
    "tests/test_mapcodec.py",
    "tests/test_mapsync.py",
    "tests/test_mpc.py",
    "tests/test_mpc_profiles.py",
    "tests/test_narrow_passage.py",
    "tests/test_own_path_modes.py",
    "tests/test_plan_cli.py",
    "tests/test_planner3d.py",
    "tests/test_planners.py",
    "tests/test_process_adapter.py",
    "tests/test_process_inputs.py",
    "tests/test_process_integration.py",
    "tests/test_relative.py",
    "tests/test_runner.py",
    "tests/test_runner_obstacles.py",
    "tests/test_runner_units.py",
    "tests/test_scenario_cli.py",
    "tests/test_scheduler.py",
    "tests/test_serial_link.py",
    "tests/test_signing.py",
    "tests/test_tlog_replay.py",
    "tests/test_vehicle.py",
    "tests/test_vehicle_pymavlink.py",
    "tests/test_visibility.py",
]


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)


@pytest.mark.parametrize("path", sorted(set(CHECKED + RUFF_CHECKED)))
def test_checked_path_exists(path: str) -> None:
    assert (ROOT / path).exists(), f"{path} is listed in tests/test_typecheck.py but does not exist"


def test_ruff_check_is_clean() -> None:
    if importlib.util.find_spec("ruff") is not None:
        ruff = [sys.executable, "-m", "ruff"]
    elif shutil.which("ruff"):
        ruff = ["ruff"]
    else:
        pytest.skip("ruff is not installed (pip install -e '.[dev]')")
    # --force-exclude: the generated dialect stays excluded even when its directory is listed
    res = _run([*ruff, "check", "--no-fix", "--force-exclude", "--output-format", "concise", *RUFF_CHECKED])
    assert res.returncode == 0, f"ruff check reported problems:\n{res.stdout}{res.stderr}"


def test_mypy_strict_is_clean() -> None:
    if importlib.util.find_spec("mypy") is None:
        pytest.skip("mypy is not installed (pip install -e '.[dev]')")
    # the configuration (strict, python_version, per-library overrides) comes from pyproject.toml;
    # --follow-imports=silent: modules outside CHECKED are read for their types but not reported
    res = _run([
        sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
        "--follow-imports=silent", *CHECKED,
    ])
    assert res.returncode == 0, f"mypy reported problems:\n{res.stdout}{res.stderr}"

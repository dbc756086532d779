"""Optional dependencies: the base install is what a UAV needs; a missing extra is a one-line error before any work."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from sitl_scenarios.extras import MissingExtraError, available, require

ROOT = Path(__file__).resolve().parents[1]


def test_the_base_install_is_what_a_uav_needs() -> None:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in deps}
    # daqp: the mission profile's MPC solver; osqp: the reference and the 486 profile's
    assert names == {"numpy", "scipy", "osqp", "daqp", "pyyaml", "pymavlink", "pyserial", "fastcrc"}
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(x.startswith("matplotlib") for x in extras["sim"]) and any(x.startswith("mavsdk") for x in extras["mavsdk"])


def test_a_missing_extra_names_the_extra() -> None:
    with pytest.raises(MissingExtraError, match=r"pip install 'uav-formation\[sim\]' \(or run with --no-plots\)"):
        require("no_such_module_for_uavf", "sim", "PNG plots", "--no-plots")
    assert available("numpy") and not available("no_such_module_for_uavf")


def test_the_onboard_program_imports_no_simulator_library() -> None:
    """``uavf onboard`` (what a UAV runs) loads neither matplotlib, tqdm nor mavsdk."""
    code = ("import sys; from onboard.program import process, cli; import onboard.core.node; "
            "print(sorted(m for m in ('matplotlib', 'tqdm', 'mavsdk', 'sitl_scenarios', 'groundstation') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"

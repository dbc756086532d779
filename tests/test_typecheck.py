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

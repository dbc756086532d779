"""``uavf onboard --log-dir`` and ``uavf gcs --log-dir``: a log directory that cannot be created or
written is a configuration error at start-up (one line on stderr, exit status 2, no traceback)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from onboard.errors import ConfigError
from onboard.link.keys import KEY_LEN
from onboard.program.paths import ensure_writable_dir

ROOT = Path(__file__).resolve().parents[1]
MISSION = str(ROOT / "sitl_scenarios" / "paper_square.yaml")


def _key(tmp_path: Path) -> str:
    p = tmp_path / "link.key"
    p.write_bytes(os.urandom(KEY_LEN))
    p.chmod(0o600)
    return str(p)


def _uavf(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "onboard.program.cli", *args], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


def _programs(tmp_path: Path, log_dir: str) -> dict[str, list[str]]:
    key = _key(tmp_path)
    return {
        "onboard": ["onboard", "--serial-device", "/dev/null", "--system-id", "1", "--mission-file", MISSION,
                    "--key-file", key, "--log-dir", log_dir],
        "gcs": ["gcs", "--link", "/dev/null:1", "--mission-file", MISSION, "--key-file", key, "--log-dir", log_dir],
    }


def _bad_dirs(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file"
    a_file.write_text("not a directory\n")
    return {"parent_is_a_file": str(a_file / "logs"), "proc": "/proc/uavf-logs", "is_a_file": str(a_file)}


@pytest.mark.parametrize("case", ["parent_is_a_file", "proc", "is_a_file"])
@pytest.mark.parametrize("program", ["onboard", "gcs"])
def test_unusable_log_dir_is_a_one_line_configuration_error(tmp_path: Path, program: str, case: str) -> None:
    log_dir = _bad_dirs(tmp_path)[case]
    r = _uavf(_programs(tmp_path, log_dir)[program])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"uavf {program}: error: ") and log_dir in lines[0] and "--log-dir" in lines[0]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a mode-0555 directory")
@pytest.mark.parametrize("program", ["onboard", "gcs"])
def test_read_only_log_dir_is_a_one_line_configuration_error(tmp_path: Path, program: str) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for log_dir in (ro, ro / "logs"):  # existing but not writable; not creatable
            r = _uavf(_programs(tmp_path, str(log_dir))[program])
            assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
            assert str(log_dir) in r.stderr and "Traceback" not in r.stderr
    finally:
        ro.chmod(0o755)


def test_ensure_writable_dir_creates_and_leaves_nothing_behind(tmp_path: Path) -> None:
    d = tmp_path / "a" / "b"
    assert ensure_writable_dir(d) == d and d.is_dir() and list(d.iterdir()) == []
    ensure_writable_dir(d)  # an existing, writable directory
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match=r"f is not a directory"):
        ensure_writable_dir(tmp_path / "f" / "logs")

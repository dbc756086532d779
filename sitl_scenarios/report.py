"""Write a flight's report directory atomically: metrics.json, trajectory.csv, PNG plots."""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult

__all__ = ["check_out_dir", "write_report", "REPORT_MARKER"]

#: A directory holding this file is a report directory we may replace.
REPORT_MARKER = "metrics.json"

AXES = ("east", "north", "up")


def check_out_dir(out_dir: Path) -> None:
    """Refuse to replace a non-empty directory that is not one of our reports (before anything runs)."""
    if out_dir.exists():
        if not out_dir.is_dir():
            raise ConfigError(str(out_dir), "--out", "exists and is not a directory")
        if any(out_dir.iterdir()) and not (out_dir / REPORT_MARKER).exists():
            raise ConfigError(str(out_dir), "--out", "is a non-empty directory that is not a uavf report; refusing to overwrite")


def _write_csv(path: Path, scenario: Scenario, r: SimResult) -> None:
    dim = scenario.dimension
    ax = AXES[:dim]
    header = ["t_s", "uav"] + [f"{a}_m" for a in ax] + [f"vel_{a}_m_s" for a in ax] + [f"acc_{a}_m_s2" for a in ax]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for k, t in enumerate(r.t_s):
            for i, v in enumerate(scenario.vehicles):
                w.writerow(
                    [f"{t:.2f}", v.id]
                    + [f"{x:.4f}" for x in r.position_m[k, i]]
                    + [f"{x:.4f}" for x in r.velocity_m_s[k, i]]
                    + [f"{x:.5f}" for x in r.accel_m_s2[k, i]]
                )


def write_report(
    out_dir: Path, scenario: Scenario, result: SimResult, metrics: dict[str, Any], *, plots: bool = True
) -> list[Path]:
    """Write every report file into a temporary directory, then move it into place."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        _write_csv(tmp / "trajectory.csv", scenario, result)
        if plots:
            from sitl_scenarios.plots import write_plots

            write_plots(scenario, result, tmp)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(out_dir.iterdir())

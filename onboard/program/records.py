"""An onboard process's flight record on disk: ``uav<ID>_trajectory.jsonl`` beside ``uav<ID>_metrics.json``.

The autonomy core appends one row per flying cycle (:attr:`onboard.core.autonomy.AutonomyCore.trajectory`).
Kept in memory for the whole flight, the rows cost about 360 B each: 13 MB an hour at 10 Hz, against a
64 MB budget that a 20 s flight already fills to 61 MB (``bench/bench_onboard_footprint.py``).  The
onboard program therefore moves them to disk at every metrics write (:meth:`TrajectoryLog.drain`) and
keeps none: its memory no longer grows with the flight, and each write costs the rows since the last.

The file: one JSON array per line, a row in the order of
:func:`onboard.core.autonomy.trajectory_columns` (floats as ``repr``: read back bit-identical), each
batch handed to the OS in whole lines by one ``write``.  It is created empty when the program starts
(like the metrics file, it is this process's record; the tlogs are the appended, whole-flight ones).
``uav<ID>_metrics.json`` names it (``trajectory_file``) and counts its rows (``trajectory_rows``).

:func:`load_uav_metrics` reads a metrics file with its rows as ``"trajectory"`` (what the file
carried before), and :func:`read_trajectory` the rows alone; a last line still being written (no
newline yet) is left out.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["TrajectoryLog", "load_uav_metrics", "read_trajectory", "trajectory_path"]


def trajectory_path(metrics_path: Path) -> Path:
    """``uav<ID>_trajectory.jsonl`` beside ``uav<ID>_metrics.json``."""
    name = metrics_path.name
    stem = name[: -len("_metrics.json")] if name.endswith("_metrics.json") else metrics_path.stem
    return metrics_path.with_name(f"{stem}_trajectory.jsonl")


class TrajectoryLog:
    """The rows file of one onboard process (created empty on open)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows = 0
        self.first_t_s: float | None = None
        self.last_t_s: float | None = None
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)

    def drain(self, rows: list[list[float]]) -> None:
        """Append ``rows`` to the file and empty the list (the caller's buffer)."""
        if not rows or self._fd is None:
            return
        data = "".join(json.dumps(r) + "\n" for r in rows).encode("ascii")
        view, done = memoryview(data), 0
        while done < len(data):
            done += os.write(self._fd, view[done:])
        if self.first_t_s is None:
            self.first_t_s = float(rows[0][0])
        self.last_t_s = float(rows[-1][0])
        self.rows += len(rows)
        rows.clear()

    def summary(self) -> dict[str, Any]:
        """What the metrics file says of it."""
        return {"trajectory_file": self.path.name, "trajectory_rows": self.rows,
                "trajectory_first_t_s": self.first_t_s, "trajectory_last_t_s": self.last_t_s}

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_trajectory(path: Path) -> list[list[float]]:
    """The rows of a trajectory file (a last line without its newline, still being written, left out; so is a
    line a full disk cut short)."""
    text = path.read_text(encoding="ascii", errors="replace")
    end = text.rfind("\n") + 1
    rows = []
    for line in text[:end].splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, list):
            rows.append(row)
    return rows


def load_uav_metrics(path: Path) -> dict[str, Any]:
    """``uav<ID>_metrics.json`` with its trajectory rows under ``"trajectory"`` (an empty list if none yet)."""
    doc: dict[str, Any] = json.loads(path.read_text())
    rows = path.with_name(doc["trajectory_file"]) if doc.get("trajectory_file") else trajectory_path(path)
    doc["trajectory"] = read_trajectory(rows) if rows.exists() else doc.get("trajectory", [])
    return doc

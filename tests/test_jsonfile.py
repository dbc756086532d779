"""The onboard program's files: the metrics JSON replaced whole (onboard/link/jsonfile.py), the trajectory rows
appended (onboard/program/records.py)."""

from __future__ import annotations

import json
import random
from pathlib import Path

from onboard.link.jsonfile import write_json_atomic


def test_a_json_file_is_replaced_whole(tmp_path: Path) -> None:
    write_json_atomic(tmp_path / "w.json", {"x": [1, 2.5, None]})
    assert json.loads((tmp_path / "w.json").read_text()) == {"x": [1, 2.5, None]}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary file left


def test_trajectory_rows_read_back_bit_identical_and_a_torn_last_line_is_left_out(tmp_path: Path) -> None:
    from onboard.program.records import TrajectoryLog, load_uav_metrics, read_trajectory, trajectory_path

    metrics = tmp_path / "uav3_metrics.json"
    path = trajectory_path(metrics)
    assert path.name == "uav3_trajectory.jsonl"
    path.write_text("[1.0]\n[2.0]\n")  # a previous process's file: this process's record starts empty
    log = TrajectoryLog(path)
    rng = random.Random(3)
    written: list[list[float]] = []
    for _ in range(20):
        batch = [[rng.uniform(-1e4, 1e4) for _ in range(10)] for _ in range(rng.randrange(0, 40))]
        written += [list(r) for r in batch]
        log.drain(batch)
        assert batch == []  # the caller's buffer emptied
    log.close()
    log.close()  # idempotent
    back = read_trajectory(path)
    assert back == written  # floats as repr: bit-identical
    assert log.summary()["trajectory_rows"] == len(written) and log.summary()["trajectory_last_t_s"] == written[-1][0]
    with path.open("a") as f:
        f.write("[4.5, 1.2")  # a batch still being written
    assert read_trajectory(path) == written
    write_json_atomic(metrics, {"system_id": 3, **log.summary()})
    assert load_uav_metrics(metrics)["trajectory"] == written
    path.unlink()
    assert load_uav_metrics(metrics)["trajectory"] == []  # no rows file (yet): no rows

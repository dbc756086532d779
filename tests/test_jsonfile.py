"""GrowingJsonFile: the same JSON as a whole rewrite, encoding only what was appended (onboard/link/jsonfile.py)."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path
from typing import Any

import pytest

import onboard.link.jsonfile as jsonfile
from onboard.link.jsonfile import GrowingJsonFile, write_json_atomic


def _same(a: Any, b: Any) -> bool:
    """Equal JSON values, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b) and type(a) is type(b)


def test_every_write_reads_back_as_the_document(tmp_path: Path) -> None:
    rng = random.Random(7)
    f = GrowingJsonFile(tmp_path / "m.json", ("trajectory", "events"))
    doc: dict[str, Any] = {"system_id": 3, "trajectory": [], "events": [], "link": {"sent": 0}}
    for write in range(60):
        for _ in range(rng.randrange(0, 30)):
            doc["trajectory"].append([rng.uniform(-1e3, 1e3) for _ in range(5)] + [float("nan")] * rng.randrange(2))
        if rng.random() < 0.3:
            doc["events"].append({"t_s": write * 0.5, "text": f"event \"{write}\" \u00e9"})
        doc["link"]["sent"] = write  # a value that changes in place: always encoded again
        if write == 40:
            doc["events"] = [{"t_s": 0.0, "text": "a new list"}]  # replaced: encoded from the start
        if write == 50:
            del doc["trajectory"][10:]  # shorter than at the last write: encoded from the start
        f.write(doc)
        back = json.loads((tmp_path / "m.json").read_text())
        assert _same(back, doc), write
        assert list(back) == ["system_id", "link", "trajectory", "events"]  # the growing keys last


def test_keys_that_are_not_lists_and_empty_documents(tmp_path: Path) -> None:
    f = GrowingJsonFile(tmp_path / "m.json", ("trajectory",))
    for doc in ({}, {"trajectory": []}, {"trajectory": None, "a": 1}, {"a": [1, 2]}, {"trajectory": [[1.0]], "b": "x"}):
        assert json.loads(f.text(doc)) == doc
    write_json_atomic(tmp_path / "w.json", {"x": [1, 2.5, None]})
    assert json.loads((tmp_path / "w.json").read_text()) == {"x": [1, 2.5, None]}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary file left


def test_a_write_encodes_only_the_items_appended_since_the_last(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    encoded: list[int] = []
    real = json.dumps

    def spy(obj: Any, *args: Any, **kwargs: Any) -> str:
        if isinstance(obj, list):
            encoded.append(len(obj))
        return real(obj, *args, **kwargs)

    monkeypatch.setattr(jsonfile.json, "dumps", spy)
    f = GrowingJsonFile(tmp_path / "m.json", ("trajectory",))
    rows: list[list[float]] = []
    for k in range(1, 201):  # 200 writes of 10 new rows each (a 200-write flight: 2000 rows at the end)
        rows.extend([float(k), 1.0, 2.0] for _ in range(10))
        encoded.clear()
        f.write({"trajectory": rows, "n": k})
        assert encoded == [10], (k, encoded)
    assert len(json.loads((tmp_path / "m.json").read_text())["trajectory"]) == 2000
    f.write({"trajectory": rows, "n": 0})  # nothing new: nothing of the list encoded
    assert json.loads((tmp_path / "m.json").read_text())["trajectory"] == rows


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

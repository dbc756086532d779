"""Hostile input (issue 12, defects 10 and 11): what a later stage cannot carry is refused up front.

Every bad scenario is refused by the schema with a :class:`ConfigError` naming the file and the key,
and by ``uavf sim FILE`` with exit status 2, one line on stderr and no traceback, before anything is
written.  The output directory of ``uavf sim`` / ``uavf run`` is checked before anything runs, and a
report only ever replaces the files a report wrote (its manifest).
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from onboard.errors import ConfigError
from onboard.mission.schema import load_scenario, parse_scenario
from onboard.program.cli import main

pytestmark = pytest.mark.faults

ROOT = Path(__file__).resolve().parents[2]
UAVF = [sys.executable, "-m", "onboard.program.cli"]
Doc = dict[str, Any]


def _fleet(n: int) -> Doc:
    """A valid line-abreast scenario of ``n`` UAVs (ids 1..n)."""
    return {
        "name": f"fleet{n}",
        "duration_s": 2.0,
        "vehicles": [{"id": i + 1, "position_m": [0.0, 30.0 * i], "velocity_m_s": [25.0, 0.0]} for i in range(n)],
        "formation": {"shape": "line_abreast", "spacing_m": 30.0, "course_deg": 90.0, "speed_m_s": 25.0},
    }


def _polygon(corners: int, radius_m: float = 100.0, centre: tuple[float, float] = (500.0, 0.0)) -> list[list[float]]:
    angles = [2 * math.pi * k / corners for k in range(corners)]
    return [[centre[0] + radius_m * math.cos(a), centre[1] + radius_m * math.sin(a)] for a in angles]


def _set(path: str, value: Any) -> Callable[[Doc], Doc]:
    def mutate(doc: Doc) -> Doc:
        d = copy.deepcopy(doc)
        node: Any = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
        node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
        return d
    return mutate


def _obstacle(**ob: Any) -> Callable[[Doc], Doc]:
    def mutate(doc: Doc) -> Doc:
        d = copy.deepcopy(doc)
        d["obstacles"] = [{"id": "o", **ob}]
        return d
    return mutate


def _fast_velocity(doc: Doc) -> Doc:
    d = copy.deepcopy(doc)
    d["limits"] = {"speed_min_m_s": 17.9, "speed_max_m_s": 1e300}
    d["vehicles"][0]["velocity_m_s"] = [1e300, 0.0]
    return d


#: (case id, mutation of the paper square, key named, words in the message)
BAD: list[tuple[str, Callable[[Doc], Doc], str, str]] = [
    ("duration-1e12", _set("duration_s", 1e12), "duration_s", "control periods"),
    ("dt-1e-9", _set("controller.dt_s", 1e-9), "controller.dt_s", "at least"),
    ("position-1e300", _set("vehicles.0.position_m", [1e300, 0.0]), "vehicles[0].position_m", "within"),
    ("position-far", _set("vehicles.2.position_m", [0.0, 9e6]), "vehicles[2].position_m", "within"),
    ("velocity-1e300", _fast_velocity, "limits.speed_max_m_s", "GLOBAL_POSITION_INT"),
    ("spacing-1e300", _set("formation.spacing_m", 1e300), "formation.spacing_m", "formation"),
    ("obstacle-1e300", _obstacle(rectangle_m=[100.0, -10.0, 1e300, 10.0]), "obstacles[0].rectangle_m", "within"),
    ("obstacle-beyond-codec", _obstacle(polygon_m=[[2e7, 0.0], [2e7 + 10, 0.0], [2e7, 10.0]]),
     "obstacles[0].polygon_m", "within"),
    ("obstacle-256-corners", _obstacle(polygon_m=_polygon(256)), "obstacles[0].polygon_m", "255"),
    ("obstacle-over-start", _obstacle(rectangle_m=[-10.0, 50.0, 10.0, 70.0]), "vehicles[0].position_m", "obstacles[0]"),
    ("popup-over-start", _obstacle(rectangle_m=[-50.0, -30.0, -30.0, -10.0], popup=True),
     "vehicles[1].position_m", "obstacles[0]"),
    ("name-1MB", _set("name", "n" * 1_000_000), "name", "characters"),
    ("name-newline", _set("name", "two\nlines"), "name", "one line"),
    ("description-1MB", _set("description", "d" * 1_000_000), "description", "characters"),
    ("obstacle-id-1MB", _obstacle(id="x" * 1_000_000, rectangle_m=[100.0, -10.0, 120.0, 10.0]), "obstacles[0].id", "characters"),
    ("64-vehicles", lambda _doc: _fleet(64), "vehicles", "UAVF_GAINS"),
]


@pytest.mark.parametrize("case,mutate,key,words", BAD, ids=[b[0] for b in BAD])
def test_schema_refuses_what_later_stages_cannot_carry(square_doc: Doc, case: str, mutate: Callable[[Doc], Doc],
                                                       key: str, words: str) -> None:
    with pytest.raises(ConfigError) as ei:
        parse_scenario(mutate(square_doc), "bad.yaml")
    assert ei.value.key == key, str(ei.value)
    assert words in ei.value.message, str(ei.value)
    assert len(str(ei.value)) < 400  # a 1 MB value is not echoed back


@pytest.mark.parametrize("case,mutate,key,words", BAD, ids=[b[0] for b in BAD])
def test_sim_cli_refuses_with_one_line_and_status_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], square_doc: Doc,
                                                     case: str, mutate: Callable[[Doc], Doc], key: str, words: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(mutate(square_doc)))
    out = tmp_path / "report"
    assert main(["sim", str(p), "--out", str(out), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("uavf sim: error:"), err[:500]
    assert str(p) in err and key in err and "Traceback" not in err
    assert not out.exists()


def test_3d_cuboid_beyond_the_extent_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "cuboids_paper.yaml").read_text())
    doc["space_matrix_m"][1] = [480.0, 1e300, -10.0, 60.0, 0.0, 90.0]
    with pytest.raises(ConfigError) as ei:
        parse_scenario(doc, "bad.yaml")
    assert ei.value.key == "space_matrix_m[1]" and "within" in ei.value.message
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(doc))
    assert main(["sim", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    assert "space_matrix_m[1]" in _one_line_error(capsys, "sim")


def test_limits_agree_with_the_codecs() -> None:
    """Oracles: the limits the schema applies are exactly what the link codecs accept."""
    from onboard.link.content import gains_messages
    from onboard.link.mapcodec import GroundMap, MapFormatError, encode_map
    from onboard.mission.carry import MAX_COORD_M, MAX_POLYGON_CORNERS, max_vehicles

    for dim in (2, 3):
        n = max_vehicles(dim)
        gains_messages(1, np.zeros((dim * n, 2 * dim * n)), np.zeros(dim * n), 1)  # fits
        with pytest.raises(ValueError):
            gains_messages(1, np.zeros((dim * (n + 1), 2 * dim * (n + 1))), np.zeros(dim * (n + 1)), 1)
    assert max_vehicles(2) == 63
    encode_map(GroundMap.build(1, [_polygon(MAX_POLYGON_CORNERS)], np.zeros((0, 2))))
    with pytest.raises(MapFormatError):
        encode_map(GroundMap.build(1, [_polygon(MAX_POLYGON_CORNERS + 1)], np.zeros((0, 2))))
    with pytest.raises(MapFormatError):
        GroundMap.build(1, [[[MAX_COORD_M * 1.01, 0.0], [MAX_COORD_M * 1.01, 1.0], [MAX_COORD_M, 1.0]]], np.zeros((0, 2)))


def test_largest_fleets_and_polygons_are_accepted(square_doc: Doc) -> None:
    from onboard.mission.carry import MAX_POLYGON_CORNERS, max_vehicles

    assert parse_scenario(_fleet(max_vehicles(2)), "ok.yaml").n_vehicles == 63
    s = parse_scenario(_obstacle(polygon_m=_polygon(MAX_POLYGON_CORNERS, centre=(900.0, 0.0)))(square_doc), "ok.yaml")
    assert len(s.obstacle_polygons()[0]) == MAX_POLYGON_CORNERS
    assert parse_scenario(_set("name", "n" * 120)(square_doc), "ok.yaml").name == "n" * 120


def test_every_shipped_scenario_still_loads() -> None:
    from sitl_scenarios.runner import load_run_scenario

    files = sorted((ROOT / "sitl_scenarios").glob("*.yaml"))
    assert len(files) >= 10
    for f in files:
        scenario, _, _ = load_run_scenario(f)
        assert scenario.steps >= 1, f


# ------------------------------------------------------------------ files and output directories


def _square_file(tmp_path: Path, doc: Doc, duration_s: float = 3.0) -> Path:
    d = copy.deepcopy(doc)
    d["duration_s"] = duration_s
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _one_line_error(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"uavf {command}: error:"), err[-2000:]
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("command", ["sim", "plan", "run"])
def test_non_utf8_scenario_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    p = tmp_path / "latin1.yaml"
    p.write_bytes("name: caf\xe9\nduration_s: 10\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="UTF-8"):
        load_scenario(p)
    argv = [command, str(p)] + ([] if command == "plan" else ["--out", str(tmp_path / "o"), "--no-plots"])
    assert main(argv) == 2
    assert "UTF-8" in _one_line_error(capsys, command)
    assert not (tmp_path / "o").exists()


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the simulator is started (the output directory must be refused before)."""
    import sitl_scenarios.fasttime.simulator as simulator

    def boom(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(simulator, "simulate", boom)


@pytest.mark.parametrize("command", ["sim", "run"])
def test_out_under_a_file_refused_before_anything_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str], square_doc: Doc,
                                                        no_simulation: None, command: str) -> None:
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "rep"
    assert main([command, str(_square_file(tmp_path, square_doc)), "--out", str(out), "--no-plots"]) == 2
    err = _one_line_error(capsys, command)
    assert "--out" in err and "not a directory" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["afile", "s.yaml"]


@pytest.mark.parametrize("command", ["sim", "run"])
def test_out_in_proc_refused_before_anything_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str], square_doc: Doc,
                                                   no_simulation: None, command: str) -> None:
    out = Path("/proc/uavf-no-such-report")
    assert main([command, str(_square_file(tmp_path, square_doc)), "--out", str(out), "--no-plots"]) == 2
    err = _one_line_error(capsys, command)
    assert "--out" in err and "cannot write" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_out_in_read_only_directory_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], square_doc: Doc,
                                            no_simulation: None) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["sim", str(_square_file(tmp_path, square_doc)), "--out", str(ro / "rep"), "--no-plots"]) == 2
        assert "cannot write" in _one_line_error(capsys, "sim")
    finally:
        ro.chmod(0o700)


@pytest.mark.parametrize("command", ["sim", "run"])
def test_foreign_file_beside_metrics_json_is_never_deleted(tmp_path: Path, capsys: pytest.CaptureFixture[str], square_doc: Doc,
                                                            no_simulation: None, command: str) -> None:
    """The old rule: any directory holding a metrics.json was a report, and was replaced whole."""
    out = tmp_path / "results"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    (out / "notes.txt").write_text("precious")
    assert main([command, str(_square_file(tmp_path, square_doc)), "--out", str(out), "--no-plots"]) == 2
    assert "notes.txt" in _one_line_error(capsys, command)
    assert (out / "notes.txt").read_text() == "precious" and (out / "metrics.json").read_text() == "{}"


def test_report_replaces_only_its_own_files(tmp_path: Path, capsys: pytest.CaptureFixture[str], square_doc: Doc) -> None:
    from sitl_scenarios.report import MANIFEST

    scen = _square_file(tmp_path, square_doc)
    out = tmp_path / "rep"
    assert main(["sim", str(scen), "--out", str(out), "--no-plots", "--quiet"]) in (0, 1)
    manifest = json.loads((out / MANIFEST).read_text())
    names = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and p.name != MANIFEST)
    assert sorted(manifest["files"]) == names and {"metrics.json", "trajectory.csv", "timing.json"} <= set(names)
    first = (out / "metrics.json").stat().st_mtime_ns
    # a report directory as the last run left it is replaced
    assert main(["sim", str(scen), "--out", str(out), "--no-plots", "--quiet"]) in (0, 1)
    assert (out / "metrics.json").stat().st_mtime_ns >= first
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".rep")]  # no staging left behind
    # ... but not once someone put a file of their own in it
    (out / "plots").mkdir()
    (out / "plots" / "mine.png").write_text("precious")
    capsys.readouterr()
    assert main(["sim", str(scen), "--out", str(out), "--no-plots", "--quiet"]) == 2
    assert "mine.png" in _one_line_error(capsys, "sim")
    assert (out / "plots" / "mine.png").read_text() == "precious" and (out / "metrics.json").exists()


def test_empty_directory_and_dot_are_usable(tmp_path: Path, square_doc: Doc, monkeypatch: pytest.MonkeyPatch) -> None:
    scen = _square_file(tmp_path, square_doc)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["sim", str(scen), "--out", str(empty), "--no-plots", "--quiet"]) in (0, 1)
    assert (empty / "metrics.json").exists()
    monkeypatch.chdir(tmp_path)  # "." holds s.yaml: not a report, refused
    assert main(["sim", str(scen), "--out", ".", "--no-plots", "--quiet"]) == 2
    assert (tmp_path / "s.yaml").exists()


def test_run_relative_out_outside_the_repository(tmp_path: Path) -> None:
    """``uavf run --out ../elsewhere/rep`` from a directory that is not the repository (real processes, sped up)."""
    cwd = tmp_path / "work"
    cwd.mkdir()
    scenario = ROOT / "sitl_scenarios" / "paper_square.yaml"
    p = subprocess.run(UAVF + ["run", str(scenario), "--out", "../elsewhere/rep", "--duration-s", "4", "--speedup", "4",
                               "--no-plots", "--quiet"], cwd=cwd, capture_output=True, text=True, timeout=240)
    out = tmp_path / "elsewhere" / "rep"
    m = json.loads((out / "metrics.json").read_text())
    assert "error" not in m, m.get("error")
    assert p.returncode in (0, 1) and m["criteria"], p.stderr[-2000:]
    from sitl_scenarios.report import MANIFEST

    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    assert {"logs/gcs.log", "processes/onboard1.yaml", "timing.json", "mission.yaml"} <= listed
    assert listed == {str(x.relative_to(out)) for x in out.rglob("*") if x.is_file() and x.name != MANIFEST}
    assert not list(cwd.iterdir())


def test_disk_full_while_writing_keeps_the_previous_report(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                           square_doc: Doc, monkeypatch: pytest.MonkeyPatch) -> None:
    """An I/O failure after the flight: exit 1, one line, the earlier report intact, no staging left."""
    import errno

    import sitl_scenarios.report as report

    scen = _square_file(tmp_path, square_doc)
    out = tmp_path / "rep"
    assert main(["sim", str(scen), "--out", str(out), "--no-plots", "--quiet"]) in (0, 1)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def full(path: Path, *_a: Any, **_k: Any) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(report, "_write_csv", full)
    capsys.readouterr()
    assert main(["sim", str(scen), "--out", str(out), "--no-plots", "--quiet"]) == 1
    assert "No space left on device" in _one_line_error(capsys, "sim")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["rep", "s.yaml"]

"""Scenario validation and the `uavf sim` command line: bad input is refused before anything runs."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from onboard.errors import ConfigError
from onboard.mission.schema import parse_scenario
from onboard.program.cli import main


def _write(tmp_path: Path, doc, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return p


def _mutate(doc: dict, path: str, value) -> dict:
    d = copy.deepcopy(doc)
    keys = path.split(".")
    node = d
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
    last = keys[-1]
    if value is KeyError:
        del node[last]
    elif last.isdigit():
        node[int(last)] = value
    else:
        node[last] = value
    return d


BAD = [
    # (mutation path, value, key named in the message, words in the message)
    ("duration_s", KeyError, "duration_s", "missing required key"),
    ("formation.colour", "red", "formation.colour", "unknown key"),
    ("limits.speed_max_m_s", "fast", "limits.speed_max_m_s", "expected a number"),
    ("limits.speed_min_m_s", float("nan"), "limits.speed_min_m_s", "finite"),
    ("limits.accel_max_m_s2", float("inf"), "limits.accel_max_m_s2", "finite"),
    ("limits.accel_max_m_s2", -4.9, "limits.accel_max_m_s2", "> 0"),
    ("limits.speed_min_m_s", 0.0, "limits.speed_min_m_s", "> 0"),
    ("limits.speed_min_m_s", 40.0, "limits.speed_min_m_s", "below speed_max_m_s"),
    ("controller.dt_s", 0, "controller.dt_s", "> 0"),
    ("controller.mpc.horizon_steps", 2.5, "controller.mpc.horizon_steps", "expected an integer"),
    ("formation.shape", "circle", "formation.shape", "expected one of"),
    ("vehicles.0.position_m", [0.0], "vehicles[0].position_m", "expected 2 numbers"),
    ("vehicles.1.position_m", [0.0, 60.0], "vehicles[1].position_m", "coincides"),
    ("vehicles.0.velocity_m_s", [5.0, 0.0], "vehicles[0].velocity_m_s", "outside the limits"),
    ("vehicles.0.speed_m_s", 25.0, "vehicles[0].speed_m_s", "unknown key"),
    ("vehicles.0.id", True, "vehicles[0].id", "expected an integer"),
    ("formation.speed_m_s", 50.0, "formation.speed_m_s", "outside the speed limits"),
]


@pytest.mark.parametrize("path,value,key,words", BAD)
def test_bad_scenarios_name_key(square_doc, path, value, key, words) -> None:
    with pytest.raises(ConfigError) as ei:
        parse_scenario(_mutate(square_doc, path, value), "bad.yaml")
    assert ei.value.key == key
    assert words in ei.value.message
    assert str(ei.value).startswith(f"bad.yaml: {key}:")


def test_fewer_than_two_vehicles(square_doc) -> None:
    d = copy.deepcopy(square_doc)
    d["vehicles"] = d["vehicles"][:1]
    d["formation"]["shape"] = "in_trail"
    with pytest.raises(ConfigError, match="at least 2 vehicles"):
        parse_scenario(d, "x.yaml")


def test_yaml_nan_and_syntax(tmp_path) -> None:
    p = _write(tmp_path, "name: x\nduration_s: .nan\nvehicles: []\n")
    assert main(["sim", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    p = _write(tmp_path, "name: [unclosed\n", "y.yaml")
    assert main(["sim", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("path,value,key,words", BAD[:6])
def test_cli_refuses_with_status_2_and_no_output(tmp_path, capsys, square_doc, path, value, key, words) -> None:
    p = _write(tmp_path, _mutate(square_doc, path, value))
    out = tmp_path / "report"
    assert main(["sim", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and key in err and "Traceback" not in err
    assert not out.exists()
    assert not any(x.name.startswith(".report") for x in tmp_path.iterdir())


def test_cli_missing_file(tmp_path, capsys) -> None:
    assert main(["sim", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_refuses_to_clobber_foreign_directory(tmp_path, square_doc) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert main(["sim", str(_write(tmp_path, square_doc)), "--out", str(out), "--quiet"]) == 2
    assert (out / "thesis.tex").read_text() == "precious"


def test_sim_writes_report_and_replaces_previous(tmp_path, square_doc) -> None:
    d = copy.deepcopy(square_doc)
    d["duration_s"] = 45.0
    d["criteria"] = {"form_by_s": 40.0}
    out = tmp_path / "rep"
    p = _write(tmp_path, d)
    assert main(["sim", str(p), "--out", str(out), "--quiet"]) == 0
    names = {x.name for x in out.iterdir()}
    assert {"metrics.json", "trajectory.csv", "trajectories.png", "formation_error.png", "speed_accel.png"} <= names
    m = json.loads((out / "metrics.json").read_text())
    assert m["passed"] and m["formation"]["formed"]
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,uav,east_m,north_m,vel_east_m_s")
    assert len(rows) == 1 + 4 * (450 + 1)
    # a failing criterion gives exit status 1, and the report is replaced
    d["criteria"] = {"form_by_s": 1.0}
    assert main(["sim", str(_write(tmp_path, d)), "--out", str(out), "--quiet", "--no-plots"]) == 1
    m = json.loads((out / "metrics.json").read_text())
    assert not m["passed"] and "trajectories.png" not in {x.name for x in out.iterdir()}


def test_real_process_exit_status_and_no_traceback(tmp_path, square_doc) -> None:
    p = _write(tmp_path, _mutate(square_doc, "limits.speed_min_m_s", 99.0))
    r = subprocess.run([sys.executable, "-m", "onboard.program.cli", "sim", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "limits.speed_min_m_s" in r.stderr and "Traceback" not in r.stderr


def test_help_explains_units(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["sim", "--help"])
    assert "--out" in capsys.readouterr().out


def test_sim_flies_a_runner_scenario_and_says_once_what_it_ignores(tmp_path, capsys) -> None:
    """``uavf sim`` and ``uavf run`` take the same files: a runner: section is validated, then ignored by the simulator."""
    root = Path(__file__).resolve().parents[1]
    status = main(["sim", str(root / "sitl_scenarios" / "copter_square.yaml"), "--out", str(tmp_path / "o"), "--no-plots"])
    err = capsys.readouterr().err
    assert status == 0
    assert err.count("the runner: section is for uavf run; uavf sim ignores it") == 1
    doc = yaml.safe_load((root / "sitl_scenarios" / "copter_square.yaml").read_text())
    doc["runner"]["no_such_runner_key"] = 1
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    assert main(["sim", str(bad), "--out", str(tmp_path / "o2"), "--no-plots"]) == 2  # still validated
    assert "no_such_runner_key" in capsys.readouterr().err

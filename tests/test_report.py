"""``uavf report`` (issue 15): the document's numbers are the run's, its figures exist, bad input changes nothing.

A reduced run (``--quick --only ...``) through the real command line; every number of the comparison table is
checked against the JSON key its "read from" column names, and the per-case tables against the cases'
``metrics.json`` files the same run wrote.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from onboard.control.lqr import LqrWeights
from onboard.danger.avoidance import DangerSettings
from onboard.settings import SettingError
from sitl_scenarios.results.document import lookup
from sitl_scenarios.results.measures import eq14_printed_vs_corrected

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]
CASES = "square,obstacles,head_on,crossing,crossing_literal,copter_square"


def _report(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*UAVF, "report", "--out", str(out), "--quiet", *extra], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("report")
    res = _report(out, "--quick", "--only", CASES)
    assert res.returncode == 0, res.stderr
    results: dict[str, Any] = json.loads((out / "results" / "results.json").read_text())
    results["cases"] = {k: json.loads((out / "results" / k / "metrics.json").read_text()) for k in CASES.split(",")}
    return {"out": out, "md": (out / "results.md").read_text(), "results": results}


def _table_after(md: str, heading: str) -> list[list[str]]:
    """The rows (cells) of the first table after ``heading``."""
    lines = md[md.index(heading):].splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return rows


def _number(cell: str) -> tuple[float, int]:
    """The first number of a cell and its decimals."""
    m = re.search(r"-?\d+(?:\.(\d+))?", cell)
    assert m is not None, cell
    return float(m.group(0)), len(m.group(1) or "")


def _same(cell: str, value: float, scale: float = 1.0) -> bool:
    shown, nd = _number(cell)
    return f"{value * scale:.{nd}f}" == f"{shown:.{nd}f}"


def test_every_number_of_the_comparison_table_is_the_key_it_names(report: dict[str, Any]) -> None:
    rows = _table_after(report["md"], "## The paper's numbers and ours")
    assert len(rows) >= 8
    for what, _paper, ours, _setting, _why, source in rows:
        m = re.fullmatch(r"`([^`]*)`(?: × (\S+))?", source)
        assert m is not None, source
        value = lookup(report["results"], m.group(1))
        assert _same(ours, float(value), float(m.group(2) or 1.0)), (what, ours, value)


def test_the_thresholds_table_is_the_runs_milestones(report: dict[str, Any]) -> None:
    md, cases = report["md"], report["results"]["cases"]
    section = md[md.index("`paper_obstacles.yaml` (the paper's Fig. 8 mission)"):]
    rows = _table_after(section, "`paper_obstacles.yaml`")
    ms = cases["obstacles"]["milestones"]
    assert [r[0] for r in rows] == [f"{k} m" for k in ms]
    for r in rows:
        m = ms[r[0].removesuffix(" m")]
        assert _same(r[1], m["formed_x_m"]) and _same(r[4], m["regroup_x_m"])
    # the tighter the threshold, the later the square counts as formed
    xs = [ms[k]["formed_x_m"] for k in ms]
    assert xs == sorted(xs)


def test_the_encounter_table_is_the_runs(report: dict[str, Any]) -> None:
    rows = {r[0].strip("`"): r for r in _table_after(report["md"], "## Collision avoidance")}
    assert set(rows) == {"head_on", "crossing", "crossing_literal"}
    for key, r in rows.items():
        e = report["results"]["cases"][key]["encounter"]
        assert _same(r[6], e["closest_m"]) and r[5] == ", ".join(map(str, e["yielding_uavs"]))
    lit, swept = report["results"]["cases"]["crossing_literal"], report["results"]["cases"]["crossing"]
    assert lit["settings"]["keepout_swept"] is False and lit["settings"]["keepout_margin_m"] == 0.0
    assert lit["encounter"]["closest_m"] < swept["encounter"]["closest_m"]  # why the default sweeps the box


def test_figures_exist_and_the_runner_section_is_ignored(report: dict[str, Any]) -> None:
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report["md"])
    assert {"results/fig08_forming.png", "results/fig09_square.png", "results/fig10_11_replan.png",
            "results/fig12_13_encounters.png", "results/fig16_time.png", "results/optimality.png"} <= set(links)
    for rel in links:
        assert (report["out"] / rel).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cs = report["results"]["cases"]["copter_square"]
    assert cs["case"]["runner_section_ignored"] is True and "## One scenario file" in report["md"]
    assert "commit `" in report["md"] and "--quick" in report["md"]


def test_bad_input_changes_nothing(report: dict[str, Any], tmp_path: Path) -> None:
    out = report["out"]
    before = (out / "results.md").read_bytes()
    res = _report(out, "--only", "square,nonsense")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "unknown case 'nonsense'" in res.stderr
    (out / "results" / "notes.txt").write_text("mine")
    res = _report(out, "--only", "head_on", "--no-planning")
    assert res.returncode == 2 and "notes.txt" in res.stderr and "Traceback" not in res.stderr
    assert (out / "results.md").read_bytes() == before and (out / "results" / "notes.txt").read_text() == "mine"
    assert not list(out.glob(".results-stage-*"))


def test_eq14_as_printed_differs_only_when_r_is_not_identity() -> None:
    rows = eq14_printed_vs_corrected(4, 2, LqrWeights(r_relative=1.0, r_reference=1.0), (1.0, 4.0))
    assert rows[0]["care_residual_relative"] < 1e-9 and rows[0]["gain_ratio"] == pytest.approx(1.0, abs=1e-9)
    assert rows[1]["care_residual_relative"] > 0.1 and not np.isclose(rows[1]["gain_ratio"], 1.0, atol=0.05)


def test_keepout_swept_is_a_validated_setting() -> None:
    assert DangerSettings().keepout_swept is True
    with pytest.raises(SettingError, match="keepout_swept"):
        DangerSettings(keepout_swept="no")  # type: ignore[arg-type]


def test_the_uavf_run_section_shows_each_runs_metrics(report: dict[str, Any]) -> None:
    """The report's ``uavf run`` flights (not flown here: real processes, minutes) rendered from their metrics.json."""
    import copy

    from sitl_scenarios.results.document import render

    res = copy.deepcopy(report["results"])
    run = copy.deepcopy(res["cases"]["square"])
    run["case"] = {"key": "run_square", "file": "paper_square.yaml", "title": "paper_square, processes",
                   "args": ["--speedup", "4"], "exit_status": 0, "wall_s": 41.2}
    run["formation"]["rms_error_after_formed_m"] = 0.2468
    res["runs"] = {"run_square": run, "run_broken": {"case": dict(run["case"], key="run_broken", wall_s=3.0),
                                                     "passed": False, "error": "onboard 2 exited", "criteria": []}}
    md = render(res)
    rows = {r[0].strip("`"): r for r in _table_after(md, "## Real processes")}
    assert rows["run_square"][2] == "`uavf run sitl_scenarios/paper_square.yaml --speedup 4`"
    assert rows["run_square"][4] == "0.247 m" and rows["run_square"][7] == "41 s" and rows["run_square"][8] == "pass"
    assert rows["run_broken"][8] == "FAIL: onboard 2 exited"
    trio = _table_after(md, "paper_square three ways")
    assert [r[0] for r in trio][-1].startswith("`uavf run`") and trio[-1][3] == "0.247 m"

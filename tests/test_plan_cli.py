"""`uavf plan`: JSON output, statuses for blocked/enclosed cases, bad input."""

import json
import math

import numpy as np
import pytest
import yaml

from onboard.geometry.planar import ConvexPolygon, buffer_polygon, segment_clear
from onboard.program.cli import main


def _scenario(tmp_path, obstacles):
    doc = {"name": "p", "duration_s": 10.0,
           "vehicles": [{"id": 1, "position_m": [0.0, 0.0], "velocity_m_s": [25.0, 0.0]},
                        {"id": 2, "position_m": [0.0, 30.0], "velocity_m_s": [25.0, 0.0]}],
           "formation": {"shape": "line_abreast"}, "obstacles": obstacles}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out
    return code, (json.loads(out) if out.strip() else None)


@pytest.mark.parametrize("planner", ["gnn", "gnn-paper", "dijkstra"])
def test_plan_prints_obstacle_free_path(tmp_path, capsys, planner) -> None:
    rects = [[100, -40, 200, 40], [300, -100, 350, 10]]
    p = _scenario(tmp_path, [{"id": str(i), "rectangle_m": r} for i, r in enumerate(rects)])
    code, out = _run(capsys, ["plan", str(p), "--from", "0,0", "--to", "500,0", "--planner", planner])
    assert code == 0 and out["status"] == "ok" and out["planner"] == planner
    w = out["waypoints_m"]
    assert w[0] == [0.0, 0.0] and w[-1] == [500.0, 0.0]
    buffered = [buffer_polygon(ConvexPolygon.from_rectangle(r[:2], r[2:]), 4.0) for r in rects]
    assert all(segment_clear(a, b, buffered) for a, b in zip(w, w[1:], strict=False))
    length = sum(((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5 for a, b in zip(w, w[1:], strict=False))
    assert out["length_m"] == pytest.approx(length, abs=0.01)


def test_statuses_for_blocked_and_enclosed(tmp_path, capsys) -> None:
    # a box of four walls around the target
    walls = [[390, -60, 410, 60], [590, -60, 610, 60], [390, -60, 610, -40], [390, 40, 610, 60]]
    p = _scenario(tmp_path, [{"id": str(i), "rectangle_m": r} for i, r in enumerate(walls)])
    code, out = _run(capsys, ["plan", str(p), "--from", "0,0", "--to", "500,0"])
    assert code == 1 and out["status"] == "no_path" and out["waypoints_m"] == []
    code, out = _run(capsys, ["plan", str(p), "--from", "400,0", "--to", "800,0"])
    assert code == 1 and out["status"] == "start_blocked"
    code, out = _run(capsys, ["plan", str(p), "--from", "0,0", "--to", "600,50"])
    assert code == 1 and out["status"] == "target_blocked"


def test_pop_up_obstacles_and_known_only(tmp_path, capsys) -> None:
    p = _scenario(tmp_path, [{"id": "pop", "rectangle_m": [200, -30, 260, 30], "popup": True}])
    _, all_out = _run(capsys, ["plan", str(p), "--from", "0,0", "--to", "500,0"])
    _, known = _run(capsys, ["plan", str(p), "--from", "0,0", "--to", "500,0", "--known-only"])
    assert known["waypoints_m"] == [[0.0, 0.0], [500.0, 0.0]]
    assert all_out["length_m"] > known["length_m"]


@pytest.mark.parametrize("argv,words", [
    (["--from", "1,x"], "--from"),
    (["--to", "nan,3"], "--to"),
])
def test_bad_points(tmp_path, capsys, argv, words) -> None:
    p = _scenario(tmp_path, [])
    assert main(["plan", str(p)] + argv) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_bad_polygon_is_refused_with_its_key(tmp_path, capsys) -> None:
    p = _scenario(tmp_path, [{"id": "bow", "polygon_m": [[0, 0], [10, 10], [10, 0], [0, 10]]}])
    assert main(["plan", str(p)]) == 2
    assert "obstacles[0].polygon_m" in capsys.readouterr().err
    p = _scenario(tmp_path, [{"id": "L", "polygon_m": [[0, 0], [20, 0], [20, 5], [5, 5], [5, 20], [0, 20]], "hull": True}])
    code, out = _run(capsys, ["plan", str(p), "--from=-50,10", "--to", "80,10"])
    assert code == 0 and out["status"] == "ok"


def test_printed_waypoints_stay_clear_of_the_buffers(tmp_path, capsys) -> None:
    # Issue 13: rounded to 1 mm, the printed corners (96.0, -54.0) and (204.0, -54.0) put the bottom leg
    # 0.4 mm inside the buffer, and the printed path failed the project's own segment_clear.
    rect = [100.0004, -50.0004, 200.0004, 50.0004]
    p = _scenario(tmp_path, [{"id": "a", "rectangle_m": rect}])
    code, out = _run(capsys, ["plan", str(p), "--from", "0,-10", "--to", "300,-10"])
    assert code == 0 and out["status"] == "ok"
    w = out["waypoints_m"]
    assert len(w) == 4 and w[0] == [0.0, -10.0] and w[-1] == [300.0, -10.0]
    buffered = [buffer_polygon(ConvexPolygon.from_rectangle(rect[:2], rect[2:]), 4.0)]
    assert all(segment_clear(a, b, buffered) for a, b in zip(w, w[1:], strict=False))
    np.testing.assert_array_equal(w[1], buffered[0].vertices_m[0])  # the buffer's corner itself
    length = sum(math.dist(a, b) for a, b in zip(w, w[1:], strict=False))
    assert out["length_m"] == pytest.approx(length, rel=1e-12)

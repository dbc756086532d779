"""uavf campaign (issue 11 item 5): scene families, scoring, local/Dask runners, failing files, bad input.

The small campaign below flies 2 short scenes of every family once through ``simulate`` (re-scored here with an
independent implementation of the definitions in docs/campaign.md) and once through the campaign runner; the two
must agree record for record (determinism: the same jobs give the same summary wherever they run).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st

from onboard.program.cli import main
from sitl_scenarios.campaign.families import (
    BUFFER_M,
    FAMILIES,
    SEPARATION_MIN_M,
    SceneSpec,
    make_scene,
    pair_escapable,
    scene_seed,
)
from sitl_scenarios.campaign.runner import (
    CampaignError,
    failing_yaml,
    jobs,
    run_campaign,
    summarize,
    write_campaign,
)
from sitl_scenarios.campaign.score import run_scene, score
from sitl_scenarios.fasttime.simulator import SimResult, simulate

SEED = 7
SCENES = 2
DURATION_S = 10.0  # short flights: the structure and the scoring, not the stack's answers, are under test here
COMMAND = {"family": "all", "scenes": SCENES, "seed": SEED, "ideal_link": True, "duration_s": DURATION_S}


# -- an independent scorer (numpy, from the scene document, not from the project's geometry) ----------------

def _dist_convex(points: np.ndarray, vertices: list[list[float]]) -> np.ndarray:
    """Distance from each point (K, 2) to a closed convex polygon given by its vertices (any orientation)."""
    v = np.asarray(vertices, dtype=float)
    a, b = v, np.roll(v, -1, axis=0)
    d = np.full(len(points), np.inf)
    for p0, p1 in zip(a, b, strict=True):
        e = p1 - p0
        t = np.clip(((points - p0) @ e) / (e @ e), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(points - (p0 + t[:, None] * e), axis=1))
    cross = (b[:, 0] - a[:, 0])[None, :] * (points[:, 1:2] - a[None, :, 1]) \
        - (b[:, 1] - a[:, 1])[None, :] * (points[:, 0:1] - a[None, :, 0])
    inside = np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)
    return np.where(inside, 0.0, d)


def _independent_verdict(doc: dict[str, Any], result: SimResult) -> tuple[str, float | None, float]:
    """(verdict, min clearance - buffer, min separation) straight from the document and the trajectories."""
    pos = result.position_m
    pts = pos.reshape(-1, pos.shape[2])
    buffer_m = doc.get("danger", {}).get("buffer_m", 4.0)
    clear: list[float] = []
    for ob in doc.get("obstacles", []):
        if "rectangle_m" in ob:
            x0, y0, x1, y1 = ob["rectangle_m"]
            verts = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
        else:
            verts = ob["polygon_m"]
        clear.append(float(_dist_convex(pts[:, :2], verts).min()))
    for row in doc.get("space_matrix_m", []):
        lo, hi = np.array(row[0::2]), np.array(row[1::2])
        clear.append(float(np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0.0), axis=1).min()))
    n = pos.shape[1]
    sep = min(float(np.linalg.norm(pos[:, i] - pos[:, j], axis=1).min()) for i in range(n) for j in range(i + 1, n))
    margin = min(clear) - buffer_m if clear else None
    entered = margin is not None and margin < 0.0
    verdict = "fail" if entered or sep < doc["criteria"]["separation_min_m"] else "pass"
    return verdict, margin, sep


@pytest.fixture(scope="module")
def direct() -> list[tuple[SceneSpec, dict[str, Any], tuple[str, float | None, float]]]:
    """Every scene of the small campaign flown once through simulate(): (spec, campaign score, independent score)."""
    out = []
    for fam, seed, i in jobs(["all"], SCENES, SEED):
        spec = make_scene(fam, scene_seed(fam, seed, i), duration_s=DURATION_S, index=i)
        scenario = spec.scenario()
        result = simulate(scenario, ideal_link=True)
        out.append((spec, score(spec, scenario, result), _independent_verdict(spec.document, result)))
    return out


@pytest.fixture(scope="module")
def campaign() -> list[dict[str, Any]]:
    return run_campaign(jobs(["all"], SCENES, SEED), workers=1, ideal_link=True, duration_s=DURATION_S)


def test_verdicts_equal_an_independent_rescoring(direct: list[Any]) -> None:
    assert {spec.family for spec, _, _ in direct} == set(FAMILIES)
    for spec, rec, (verdict, margin, sep) in direct:
        assert rec["verdict"] == verdict, spec.name
        assert rec["separation_min_m"] == pytest.approx(sep, abs=1e-3), spec.name
        got = rec["clearance_minus_buffer_m"]
        if margin is None:
            assert got is None
        elif margin + spec.document["danger"]["buffer_m"] < 150.0:
            assert got == pytest.approx(margin, abs=1e-3), spec.name
        else:  # beyond 200 m metrics.py gives the distance to the bounding box: a lower bound, still far
            assert got <= margin + 1e-3 and got + spec.document["danger"]["buffer_m"] >= 150.0, spec.name
        assert rec["obstacles_entered"] == len(rec["entered_ids"])
        assert rec["failures"] == (["obstacle_entered"] if rec["obstacles_entered"] else []) + (
            ["separation"] if rec["pairs_below_min"] else [])


def test_the_campaign_summary_is_deterministic_and_complete(direct: list[Any], campaign: list[dict[str, Any]]) -> None:
    """The runner's records are the direct flights' (same seed -> same summary), and the summary counts them."""
    by_hand = summarize([rec | {"cpu_s": 0.0} for _, rec, _ in direct], COMMAND)
    summary = summarize(campaign, COMMAND)
    assert json.dumps(summary, sort_keys=True) == json.dumps(by_hand, sort_keys=True)
    assert list(summary["families"]) == list(FAMILIES)
    for fam, s in summary["families"].items():
        recs = [r for r in summary["scenes"] if r["family"] == fam]
        assert s["scenes"] == SCENES == len(recs)
        assert s["passed"] == sum(r["verdict"] == "pass" for r in recs)
        assert s["solvable"] + s["unsolvable"] == SCENES
        assert s["failing"] == [r["name"] for r in recs if r["verdict"] != "pass"]
        assert set(s["failures_by_kind"]) == {"obstacle_entered", "separation", "error"}
        q = s["quantiles"]["separation_min_m"]
        assert q["n"] == SCENES and q["min"] <= q["p50"] <= q["max"]
        for r in recs:
            assert r["name"] == f"{fam}-{r['seed']}" and r["seed"] == scene_seed(fam, SEED, r["index"])
            assert r["separation_required_m"] == SEPARATION_MIN_M and "cpu_s" not in r
    assert summary["total"]["scenes"] == SCENES * len(FAMILIES)
    json.dumps(summary, allow_nan=False)  # strict JSON


def test_the_campaign_directory(campaign: list[dict[str, Any]], tmp_path: Path) -> None:
    summary = summarize(campaign, COMMAND)
    out = tmp_path / "c"
    write_campaign(out, summary, campaign, plots=True, timing={"wall_time_s": 1.0})
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    pngs = {p.name for p in (out / "plots").glob("*.png")}
    assert {f"separation_{f}.png" for f in FAMILIES} <= pngs and "clearance_field.png" in pngs
    failing = {p.stem for p in (out / "failing").glob("*.yaml")} if (out / "failing").exists() else set()
    assert failing == {r["name"] for r in campaign if r["verdict"] != "pass"}
    write_campaign(out, summary, campaign, plots=False, timing={})  # an earlier campaign is replaced
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("mine")
    with pytest.raises(CampaignError, match="neither empty nor an earlier campaign"):
        write_campaign(tmp_path / "other", summary, campaign, plots=False, timing={})


def test_a_failing_scene_file_reproduces_its_verdict_through_uavf_sims_loader(tmp_path: Path) -> None:
    """A scene made to fail (separation criterion above what the flight achieves, and a buffer the fleet starts in)
    is written as YAML; uavf sim's loader and criteria give the same verdict."""
    from sitl_scenarios.metrics import compute_metrics, evaluate_criteria
    from sitl_scenarios.runner import load_run_scenario

    base = make_scene("field", scene_seed("field", SEED, 0), duration_s=3.0, index=0)  # enough: it fails at once
    doc = copy.deepcopy(base.document)
    doc["criteria"]["separation_min_m"] = 1000.0
    doc["obstacles"] = [{"id": "near", "rectangle_m": [100.0, 150.0, 140.0, 190.0]}]
    doc["danger"]["buffer_m"] = 300.0  # the fleet starts inside this buffer: entered at sample 0 whatever it flies
    doc["criteria"]["obstacle_clearance_min_m"] = 300.0
    spec = SceneSpec("field", base.seed, doc, True, "test", {}, 0)
    rec = run_scene(spec, ideal_link=True)
    assert rec["verdict"] == "fail" and rec["failures"] == ["obstacle_entered", "separation"]
    path = tmp_path / f"{spec.name}.yaml"
    path.write_text(failing_yaml(rec, None, True, spec=spec), encoding="utf-8")
    assert yaml.safe_load(path.read_text()) == doc and "uavf sim" in path.read_text().splitlines()[3]
    scenario, _, _ = load_run_scenario(path)
    m = compute_metrics(scenario, simulate(scenario, ideal_link=True))
    crit = {v.name: v.passed for v in evaluate_criteria(scenario, m)}
    assert crit["separation_min_m"] is False and crit["obstacle_clearance_min_m"] is False
    assert {k: v for k, v in rec["sim_criteria"].items()} == crit


def test_the_dask_path_and_the_process_pool_give_the_local_records(campaign: list[dict[str, Any]]) -> None:
    distributed = pytest.importorskip("distributed")
    subset = [("encounter", SEED, 0), ("gap", SEED, 1), ("assembly", SEED, 0)]
    want = [r for r in campaign if (r["family"], SEED, r["index"]) in subset]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        got = run_campaign(subset, scheduler=cl.scheduler_address, ideal_link=True, duration_s=DURATION_S)
    pool = run_campaign(subset, workers=2, ideal_link=True, duration_s=DURATION_S)
    strip = [{k: v for k, v in r.items() if k != "cpu_s"} for r in want]
    for other in (got, pool):
        assert [{k: v for k, v in r.items() if k != "cpu_s"} for r in other] == strip


def test_a_stack_exception_is_a_recorded_finding(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import sitl_scenarios.campaign.score as score_mod

    def boom(*_a: Any, **_k: Any) -> SimResult:
        raise RuntimeError("the stack fell over")

    monkeypatch.setattr(score_mod, "simulate", boom)
    spec = make_scene("encounter", 5, duration_s=DURATION_S, index=0)  # as COMMAND says
    rec = run_scene(spec)
    assert rec["verdict"] == "error" and rec["failures"] == ["error"] and "the stack fell over" in rec["error"]
    summary = summarize([rec], COMMAND)
    assert summary["families"]["encounter"]["failures_by_kind"]["error"] == 1
    assert summary["families"]["encounter"]["failing"] == ["encounter-5"]
    write_campaign(tmp_path / "c", summary, [rec], plots=False, timing={})
    text = (tmp_path / "c" / "failing" / "encounter-5.yaml").read_text()
    assert "# error: RuntimeError: the stack fell over" in text and yaml.safe_load(text) == spec.document


# -- scene families -------------------------------------------------------------------------------------------

@settings(max_examples=12, deadline=None)
@given(fam=st.sampled_from(FAMILIES), seed=st.integers(0, 2**32 - 1))
def test_scenes_are_valid_pure_functions_of_their_seed(fam: str, seed: int) -> None:
    a, b = make_scene(fam, seed), make_scene(fam, seed)
    assert a.document == b.document and a.solvable == b.solvable and a.params == b.params
    s = a.scenario()  # the project's loader validates it as a file
    assert s.criteria.separation_min_m == SEPARATION_MIN_M
    assert s.duration_s * s.limits.speed_max_m_s < 5000.0  # short flights
    assert yaml.safe_load(yaml.safe_dump(a.document)) == a.document  # what failing/*.yaml holds
    pos = np.array([v.position_m for v in s.vehicles])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(len(pos)) * 1e9
    assert d.min() >= SEPARATION_MIN_M  # nobody starts below the criterion
    if fam == "assembly":
        assert 2 <= s.n_vehicles <= 16 and not s.obstacles
    elif fam == "field":
        assert len(s.obstacles) <= 100 and a.params["n_popups"] == sum(o.popup for o in s.obstacles)
    elif fam == "gap":
        assert a.solvable == (a.params["gap_width_m"] > 2 * BUFFER_M)
    elif fam == "enclosure":
        assert not a.solvable
    elif fam == "cuboids3d":
        assert s.dimension == 3 and (a.solvable or a.params["kind"] == "box")


def test_pair_escape_oracle_on_hand_built_encounters() -> None:
    a = 4.9
    v = np.array([-50.0, 0.0])  # head-on, 25 m/s each
    assert not pair_escapable(np.array([15.0, 0.0]), v, a, 8.0)  # 0.3 s to impact: 0.44 m of turn-away
    assert pair_escapable(np.array([1500.0, 0.0]), v, a, 8.0)  # 30 s: plenty
    assert pair_escapable(np.array([10.0, 0.0]), np.zeros(2), a, 8.0)  # same velocity, 10 m apart
    assert not pair_escapable(np.array([5.0, 0.0]), np.array([1.0, 0.0]), a, 8.0)  # diverging, but 5 m apart
    # crossing at a right angle: closest approach 0 at 2 s, turn-away a t^2 = 19.6 m
    assert pair_escapable(np.array([50.0, -50.0]), np.array([-25.0, 25.0]), a, 8.0)


@settings(max_examples=50, deadline=None)
@given(p=st.tuples(st.floats(-300, 300), st.floats(-300, 300)), v=st.tuples(st.floats(-60, 60), st.floats(-60, 60)))
@example(p=(0.0, 9.0), v=(0.0, -3.235754262475026e-162))  # found by hypothesis: t_cpa**2 overflowed
def test_pair_escape_oracle_is_implied_by_a_constant_velocity_miss(p: tuple[float, float], v: tuple[float, float]) -> None:
    """Pairs that keep 8 m apart without turning are escapable; with no turn rate only those are."""
    pa, va = np.array(p), np.array(v)
    ts = np.linspace(0.0, 60.0, 6001)
    miss = float(np.min(np.linalg.norm(pa[None] + ts[:, None] * va[None], axis=1)))
    if miss >= 8.0 + 1e-6:
        assert pair_escapable(pa, va, 4.9, 8.0)
    if abs(miss - 8.0) > 0.05 and np.linalg.norm(va) * 60.0 > np.linalg.norm(pa) + 100.0:
        assert pair_escapable(pa, va, 0.0, 8.0) == (miss >= 8.0)


def test_enclosure_oracle_agrees_with_the_exact_planner() -> None:
    """'none' for enclosures: Dijkstra on the buffered walls finds no path to a goal 2 km ahead (box), or only one
    longer than the flight can fly (the dead-end corridor's way out behind the start)."""
    from onboard.geometry.planar import ConvexPolygon, buffer_polygon
    from onboard.planning.planners import plan
    from onboard.planning.visibility import StaticGraph

    for k in range(6):
        spec = make_scene("enclosure", scene_seed("enclosure", 3, k))
        s = spec.scenario()
        start = np.mean([v.position_m for v in s.vehicles], axis=0)
        graph = StaticGraph.build([buffer_polygon(ConvexPolygon(o.polygon_m), BUFFER_M) for o in s.obstacles])
        res = plan(graph, start, start + [2000.0, 0.0], planner="dijkstra")
        if spec.params["kind"] == "box":
            assert not res.ok, spec.name
        else:
            assert not res.ok or res.length_m > s.limits.speed_max_m_s * s.duration_s, spec.name
    assert {make_scene("enclosure", scene_seed("enclosure", 3, k)).params["kind"] for k in range(6)} == {"box", "dead_end"}


def test_gap_oracle_on_hand_built_widths() -> None:
    """The gap's oracle is the free width of the buffered gap; 200 scenes cover both answers."""
    specs = [make_scene("gap", scene_seed("gap", 11, k)) for k in range(200)]
    closed = [s for s in specs if not s.solvable]
    assert closed and all(s.params["gap_free_width_m"] <= 0 for s in closed)
    assert min(s.params["gap_free_width_m"] for s in specs if s.solvable) < 3.0  # down to the narrowest
    for s in specs[:20]:  # the two walls leave exactly the drawn width between their gap ends
        a, b = (np.array(o["polygon_m"]) for o in s.document["obstacles"])
        assert math.isclose(float(np.linalg.norm(a[:, None] - b[None], axis=2).min()), s.params["gap_width_m"],
                            abs_tol=0.03)


# -- the command line ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["campaign", "nope", "--scenes", "2"], "unknown family 'nope'"),
    (["campaign", "gap", "--scenes", "0"], "--scenes must be a positive"),
    (["campaign", "gap", "--scenes", "1", "--workers", "0", "--no-plots"], "--workers must be at least 1"),
    (["campaign", "gap", "--scenes", "1", "--duration-s", "-1", "--no-plots"], "--duration-s must be a positive"),
    (["campaign", "gap", "--scenes", "1", "--scheduler", "tcp://127.0.0.1:9", "--no-plots"], "cannot reach the dask"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    if "--scheduler" in argv:
        pytest.importorskip("distributed")
    assert main([*argv, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and err[0].startswith("uavf campaign: error:")
    assert not (tmp_path / "o").exists()


def test_the_command_writes_a_campaign(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["campaign", "encounter", "--scenes", "1", "--seed", str(SEED), "--out", str(tmp_path / "c"),
                   "--workers", "1", "--duration-s", "12", "--ideal-link", "--no-plots"])
    s = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert status == (0 if s["total"]["passed"] == 1 else 1)
    assert s["command"]["family"] == "encounter" and list(s["families"]) == ["encounter"]
    assert "encounter" in capsys.readouterr().out

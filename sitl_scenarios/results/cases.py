"""The paper's cases, flown in fast time through the whole stack, and what the report reads from each.

A :class:`Case` is a scenario file of ``sitl_scenarios/`` (the same files as ``uavf sim`` and ``uavf run``;
their ``runner:`` section is ignored here) with optional overrides of its settings.  :func:`fly_case` flies it
with :func:`sitl_scenarios.fasttime.simulator.simulate` (the autonomy and ground cores over the 115.2 kb/s
link model), scores it with :func:`sitl_scenarios.metrics.compute_metrics` and adds what the paper's figures
read: the x at which the formation forms and regroups at several thresholds, the pop-up's re-plan, the
closest approach of an encounter, the flown path length.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ConfigError
from onboard.mission.schema import Scenario, parse_scenario, read_scenario_document
from sitl_scenarios.fasttime.simulator import SimResult, simulate
from sitl_scenarios.metrics import compute_metrics, formation_milestones, judge

__all__ = ["Case", "CASES", "RunCase", "RUN_CASES", "THRESHOLDS_M", "CaseRun", "case_scenario", "fly_case", "fly_run",
           "select_cases", "select_runs"]

#: Formation-error thresholds at which the forming and regroup x are read (m); the criterion's is 1 m.
THRESHOLDS_M: tuple[float, ...] = (1.0, 0.5, 0.2, 0.1)

#: The paper's literal keep-out box: the 150 x 50 m rectangle where the other UAV is now, no margin.
LITERAL_BOX: dict[str, Any] = {"danger": {"keepout_swept": False, "keepout_margin_m": 0.0}}


@dataclass(frozen=True)
class Case:
    """One flight of the report: ``file`` (in the scenario directory) with ``overrides`` merged in."""

    key: str
    file: str
    title: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    #: the simulator's vehicle model (``double-integrator``: the MPC's own; ``fixedwing``: the built-in dynamics)
    vehicle_model: str = "double-integrator"


CASES: tuple[Case, ...] = (
    Case("square", "paper_square.yaml", "Fig. 9: four UAVs form a 20 m square heading east"),
    Case("obstacles", "paper_obstacles.yaml", "Fig. 8, 10-11: the square meets three obstacles and a pop-up"),
    Case("narrow", "narrow_passage.yaml", "single file through a 24 m gap"),
    Case("dense", "dense_field.yaml", "a 30-obstacle field"),
    Case("head_on", "head_on.yaml", "Fig. 12-13: head-on, swept keep-out box (default)"),
    Case("head_on_no_margin", "head_on.yaml", "head-on, swept box without the 20 m margin",
         {"danger": {"keepout_margin_m": 0.0}}),
    Case("head_on_literal", "head_on.yaml", "head-on, the paper's literal 150 x 50 m box", LITERAL_BOX),
    Case("head_on_lower_index", "head_on.yaml", "head-on, the lower priority index yields (the paper's text)",
         {"danger": {"yielding": "lower_index"}}),
    Case("crossing", "crossing.yaml", "crossing at a right angle, swept keep-out box (default)"),
    Case("crossing_literal", "crossing.yaml", "crossing, the paper's literal 150 x 50 m box", LITERAL_BOX),
    Case("oblique_gap", "oblique_gap.yaml", "an oblique, off-centre gap: curvature-limited references"),
    Case("cuboids", "cuboids_paper.yaml", "Fig. 14-15: three cuboids in 3-D, the improved plane-of-motion planner"),
    Case("cuboids_paper_planner", "cuboids_paper.yaml", "three cuboids in 3-D, the paper's plane-of-motion planner",
         {"danger": {"planner3d_variant": "paper"}}),
    Case("copter_square", "copter_square.yaml", "copter_square (a uavf run file with a runner: section)"),
    Case("square_fixedwing", "paper_square.yaml", "paper_square against the built-in fixed-wing dynamics (uavf sim)",
         vehicle_model="fixedwing"),
)


@dataclass(frozen=True)
class RunCase:
    """A flight of the real programs as separate processes (``uavf run``, built-in vehicles) with ``args``."""

    key: str
    file: str
    title: str
    args: tuple[str, ...] = ()


RUN_CASES: tuple[RunCase, ...] = (
    RunCase("run_square", "paper_square.yaml", "paper_square, built-in PX4 fixed-wing, every process 4x faster",
            ("--speedup", "4")),
    RunCase("run_copter_px4", "copter_square.yaml", "copter_square, built-in PX4 multicopters, 2x faster",
            ("--speedup", "2")),
    RunCase("run_copter_ardupilot", "copter_square.yaml", "copter_square, built-in ArduCopter, 2x faster",
            ("--personality", "ardupilot", "--speedup", "2")),
)


def select_cases(keys: Sequence[str] | None) -> list[Case]:
    """The cases named by ``keys`` (None: all), in :data:`CASES` order; ConfigError for an unknown key."""
    if keys is None:
        return list(CASES)
    known = [c.key for c in CASES] + [c.key for c in RUN_CASES]
    bad = [k for k in keys if k not in known]
    if bad:
        raise ConfigError("--only", "", f"unknown case {bad[0]!r} (known: {', '.join(known)})")
    return [c for c in CASES if c.key in set(keys)]


def select_runs(keys: Sequence[str] | None) -> list[RunCase]:
    """The ``uavf run`` cases named by ``keys`` (None: all)."""
    return list(RUN_CASES) if keys is None else [c for c in RUN_CASES if c.key in set(keys)]


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def case_scenario(case: Case, scenario_dir: Path) -> tuple[Scenario, bool]:
    """The validated scenario of ``case``, and whether its file had a ``runner:`` section (ignored here)."""
    path = scenario_dir / case.file
    doc = read_scenario_document(path)
    if not isinstance(doc, dict):
        raise ConfigError(str(path), "(top level)", "expected a mapping")
    had_runner = doc.pop("runner", None) is not None
    return parse_scenario(_merge(doc, case.overrides), str(path)), had_runner


@dataclass
class CaseRun:
    """A flown case: its scenario, the simulator's histories and the report's numbers (JSON-ready)."""

    case: Case
    scenario: Scenario
    result: SimResult
    metrics: dict[str, Any]


def _path_lengths_m(result: SimResult) -> list[float]:
    d = np.linalg.norm(np.diff(result.position_m, axis=0), axis=2)
    return [float(x) for x in d.sum(axis=0)]


def _encounter(scenario: Scenario, result: SimResult) -> dict[str, Any] | None:
    """Two UAVs: their closest approach (distance, time, x of the yielding one) and who yielded."""
    if scenario.n_vehicles != 2:
        return None
    sep = np.linalg.norm(result.position_m[:, 0] - result.position_m[:, 1], axis=1)
    k = int(np.argmin(sep))
    yielders = sorted({scenario.vehicles[i].id for _, i, _ in result.threats})
    return {"closest_m": float(sep[k]), "closest_time_s": float(result.t_s[k]), "yielding_uavs": yielders}


def _replans(scenario: Scenario, result: SimResult) -> dict[str, Any]:
    """Plans per map version, in the order first planned on: how many, the first plan's length per UAV.

    The pop-up adds a ground version; the UAV that sees it first flies a local map (its own detection on
    the ground's map, :data:`~onboard.core.autonomy.OWN_MAP_VERSION_OFFSET`) until that version arrives.
    """
    from onboard.core.autonomy import OWN_MAP_VERSION_OFFSET

    by_version: dict[int, dict[str, Any]] = {}
    for e in result.plan_events:
        v = int(e.map_version)
        row = by_version.setdefault(v, {"plans": 0, "first_t_s": float(e.t_s), "first_length_m": {},
                                        "own_detection": v >= OWN_MAP_VERSION_OFFSET})
        row["plans"] += 1
        uid = str(scenario.vehicles[e.uav_index].id)
        if e.status == "ok" and uid not in row["first_length_m"]:
            row["first_length_m"][uid] = float(e.length_m)
    return {str(v): by_version[v] for v in sorted(by_version, key=lambda k: by_version[k]["first_t_s"])}


def fly_case(case: Case, scenario_dir: Path, *, seed: int = 0,
             progress: Callable[[int], None] | None = None) -> CaseRun:
    """Fly ``case`` in fast time over the link model; the metrics of ``uavf sim`` plus the report's."""
    scenario, had_runner = case_scenario(case, scenario_dir)
    result = simulate(scenario, progress=progress, seed=seed, vehicle_model=case.vehicle_model)
    m = compute_metrics(scenario, result)
    judge(scenario, m)
    m["case"] = {"key": case.key, "file": case.file, "title": case.title, "overrides": dict(case.overrides),
                 "runner_section_ignored": had_runner, "seed": seed, "link_model": "115.2 kb/s model",
                 "vehicle_model": case.vehicle_model}
    if scenario.in_formation:
        glitch = scenario.criteria.formed_glitch_s
        m["milestones"] = {f"{th:g}": formation_milestones(result, th, glitch) for th in THRESHOLDS_M}
    m["encounter"] = _encounter(scenario, result)
    m["replans"] = _replans(scenario, result)
    m["path_length_m"] = _path_lengths_m(result)
    m["closest_obstacle_m"] = min((o["min_distance_m"] for o in m["obstacles"]), default=None)
    d = scenario.danger
    m["settings"] = {"buffer_m": d.buffer_m, "planner": d.planner, "planner3d_variant": d.planner3d_variant,
                     "keepout_length_m": d.keepout_length_m, "keepout_width_m": d.keepout_width_m,
                     "keepout_margin_m": d.keepout_margin_m, "keepout_swept": d.keepout_swept,
                     "yielding": d.yielding, "turn_accel_fraction": d.turn_accel_fraction,
                     "sensor_range_m": d.sensor_range_m, "accel_max_m_s2": scenario.limits.accel_max_m_s2,
                     "separation_criterion_m": scenario.criteria.separation_min_m,
                     "clearance_criterion_m": scenario.criteria.obstacle_clearance_min_m}
    m["simulated_s"] = float(result.t_s[-1])
    return CaseRun(case, scenario, result, m)


def fly_run(case: RunCase, scenario_dir: Path, work_dir: Path) -> dict[str, Any]:
    """Fly ``case`` with ``uavf run`` (separate processes) into ``work_dir``; its metrics.json plus the run's facts.

    A run that fails to fly (exit 2, or no metrics.json) is recorded as such, with the tail of its error output.
    """
    import json
    import subprocess
    import sys
    import time

    out = work_dir / case.key
    argv = [sys.executable, "-m", "onboard.program.cli", "run", str(scenario_dir / case.file), "--out", str(out),
            "--no-plots", "--quiet", *case.args]
    t0 = time.monotonic()
    p = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    wall = time.monotonic() - t0
    info = {"key": case.key, "file": case.file, "title": case.title, "args": list(case.args), "exit_status": p.returncode,
            "wall_s": wall}
    try:
        m: dict[str, Any] = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"case": info, "passed": False, "error": (p.stderr or p.stdout)[-500:], "criteria": []}
    m["case"] = info
    return m

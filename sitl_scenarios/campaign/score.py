"""Fly one campaign scene in fast time and score it (the verdict and the figures of ``summary.json``).

Definitions (``docs/campaign.md``)
----------------------------------
clearance
    Per raw obstacle (2-D: the polygon as given; 3-D: the cuboid), the smallest Euclidean distance from any UAV's
    position sample (10 Hz, every UAV, the whole flight) to the closed obstacle, m
    (:func:`sitl_scenarios.metrics.compute_metrics`).  ``clearance_minus_buffer_m`` is the smallest
    ``clearance - danger.buffer_m`` over the obstacles.
obstacle entered
    ``clearance < buffer_m``: a sample inside the buffer zone.  The scene's criterion
    ``obstacle_clearance_min_m = buffer_m`` makes ``uavf sim`` fail the same scenes.
separation
    The smallest distance between two UAVs at the same sample, m; a pair is *below the minimum* when its smallest
    distance is below the scene's ``criteria.separation_min_m``.
verdict
    ``pass`` when no obstacle was entered and no pair came below the minimum (with or without a solution:
    the oracle is recorded beside the verdict, not part of it); ``fail`` otherwise; ``error`` when the
    stack raised (the scene is kept as a failing file too).

Speed/acceleration (and 3-D altitude) limit excursions, MPC fallbacks, danger phases, formation and regroup
times are recorded as figures and flags; they are not part of the verdict.  An enclosure scene in which a
buffer was entered is flagged ``escape_certified`` when every UAV, flying alone, has a searched escape from
the buffers (:mod:`sitl_scenarios.campaign.escape`: the walls were avoidable, the stack did not avoid them),
else ``escape_not_found`` (the search found none: perhaps physics, perhaps a manoeuvre it does not try).
"""

from __future__ import annotations

import time
import traceback
from typing import Any

from onboard.mission.schema import Scenario
from sitl_scenarios.campaign.families import SceneSpec, make_scene, scene_seed
from sitl_scenarios.fasttime.simulator import SimResult, simulate
from sitl_scenarios.metrics import compute_metrics, evaluate_criteria, min_distance_to_polygon_m

__all__ = ["score", "run_scene", "run_job", "FAILURE_KINDS", "FLAG_KINDS"]

#: Kinds of verdict failures.
FAILURE_KINDS: tuple[str, ...] = ("obstacle_entered", "separation", "error")
#: Recorded excursions that do not fail a scene.
FLAG_KINDS: tuple[str, ...] = ("limits", "altitude", "mpc_fallback", "not_formed", "not_regrouped", "escape_certified",
                                "escape_not_found")


def _num(x: Any, nd: int = 4) -> float | None:
    return None if x is None else float(round(float(x), nd))


def score(spec: SceneSpec, scenario: Scenario, result: SimResult) -> dict[str, Any]:
    """Score a flown scene (deterministic, JSON-ready; see the module docstring for the definitions).

    Parameters
    ----------
    spec:
        The scene (family, seed, oracle).
    scenario:
        Its validated scenario (``spec.scenario()``).
    result:
        What :func:`~sitl_scenarios.fasttime.simulator.simulate` returned for it.
    """
    m = compute_metrics(scenario, result)
    verdicts = {v.name: v for v in evaluate_criteria(scenario, m)}
    buffer_m = scenario.danger.buffer_m
    obstacles = m["obstacles"]
    entered = [o["id"] for o in obstacles if o["min_distance_m"] < buffer_m]  # = uavf sim's obstacle_clearance_min_m
    sep_req = scenario.criteria.separation_min_m
    pairs = m["separation"]["pairs_min_m"]
    below = sorted(k for k, d in pairs.items() if sep_req is not None and d < sep_req)
    lim = m["limits"]
    limit_samples = {k: lim[k] for k in ("samples_speed_low", "samples_speed_high", "samples_accel_high")}
    alt = m["altitude"]
    alt_samples = None if alt is None else sum(alt[k] for k in (
        "samples_below_ground", "samples_altitude_low", "samples_altitude_high", "samples_climb_high",
        "samples_descent_high"))
    form = m["formation"] or {}
    failures = (["obstacle_entered"] if entered else []) + (["separation"] if below else [])
    flags = []
    if sum(limit_samples.values()):
        flags.append("limits")
    if alt_samples:
        flags.append("altitude")
    if m["mpc"]["fallbacks"]:
        flags.append("mpc_fallback")
    if scenario.in_formation and not form.get("formed"):
        flags.append("not_formed")
    if form.get("danger_phases") and not form.get("regrouped"):
        flags.append("not_regrouped")
    if entered and spec.family == "enclosure":
        polys = [q for o, q in zip(scenario.obstacles, scenario.obstacle_polygons(), strict=True) if o.id in entered]
        xy = result.position_m[:, :, :2]
        who = [u for u in range(xy.shape[1]) if any(min_distance_to_polygon_m(xy[:, u], q) < buffer_m for q in polys)]
        flags.append("escape_certified" if _lone_escapes(spec, scenario, who) else "escape_not_found")
    rec = _base(spec)
    rec.update({
        "verdict": "fail" if failures else "pass",
        "failures": failures,
        "flags": flags,
        "n_uav": scenario.n_vehicles,
        "n_obstacles": len(obstacles),
        "duration_s": scenario.duration_s,
        "buffer_m": buffer_m,
        "clearance_min_m": _num(min((o["min_distance_m"] for o in obstacles), default=None)),
        "clearance_minus_buffer_m": _num(min((o["min_distance_m"] - buffer_m for o in obstacles), default=None)),
        "obstacles_entered": len(entered),
        "entered_ids": entered,
        "separation_min_m": _num(m["separation"]["min_m"]),
        "separation_required_m": sep_req,
        "pairs_below_min": len(below),
        "limit_samples": limit_samples,
        "altitude_samples": alt_samples,
        "mpc_fallbacks": m["mpc"]["fallbacks"],
        "fallback_reasons": m["mpc"]["fallback_reasons"],
        "danger_phases": form.get("danger_phases"),
        "formed_time_s": _num(form.get("formed_time_s"), 2),
        "regroup_time_s": _num(form.get("regroup_time_s"), 2),
        "plan_statuses": m["plans"]["statuses"],
        "collision_yields": len(m["collision_avoidance"]),
        "sim_criteria": {k: v.passed for k, v in sorted(verdicts.items())},
    })
    return rec


def _lone_escapes(spec: SceneSpec, scenario: Scenario, uavs: list[int] | None = None) -> bool:
    """Whether each UAV of ``uavs`` (default: all) of an enclosure scene, flying alone from its start state, has a
    searched escape from the buffers (:func:`sitl_scenarios.campaign.escape.lone_escape_clearance_m` >= 0): those
    walls were avoidable by each of them.  Alone: the separation between them is not part of the search."""
    from onboard.geometry.planar import buffer_polygon
    from sitl_scenarios.campaign.escape import lone_escape_clearance_m

    keep_out = [buffer_polygon(q, scenario.danger.buffer_m) for q in scenario.obstacle_polygons()]
    lim = scenario.limits
    vehicles = scenario.vehicles if uavs is None else [scenario.vehicles[u] for u in uavs]
    return all(lone_escape_clearance_m(v.position_m, v.velocity_m_s, keep_out, lim.accel_max_m_s2, lim.speed_min_m_s,
                                       reverse_only=spec.params.get("kind") == "dead_end") >= 0.0
               for v in vehicles)


def _base(spec: SceneSpec) -> dict[str, Any]:
    return {"family": spec.family, "index": spec.index, "seed": spec.seed, "name": spec.name,
            "solvable": spec.solvable, "oracle": spec.oracle, "params": spec.params}


def run_scene(spec: SceneSpec, *, ideal_link: bool = False) -> dict[str, Any]:
    """Fly ``spec`` in fast time (as ``uavf sim`` does: double integrator, mission MPC profile, seed 0) and score it.

    A stack exception is not raised: the scene's verdict is then ``error`` with the exception's last line.
    The record carries ``cpu_s`` (process time of the flight and its scoring, not deterministic).
    """
    t0 = time.process_time()
    scenario = spec.scenario()
    try:
        result = simulate(scenario, ideal_link=ideal_link)
        rec = score(spec, scenario, result)
    except Exception as exc:  # noqa: BLE001 -- the campaign measures the stack; a crash is a finding, not an abort
        rec = _base(spec)
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        rec.update({"verdict": "error", "failures": ["error"], "flags": [], "error": last[:300],
                    "n_uav": scenario.n_vehicles, "duration_s": scenario.duration_s})
    rec["cpu_s"] = round(time.process_time() - t0, 3)
    return rec


def run_job(family: str, seed: int, index: int, ideal_link: bool, duration_s: float | None) -> dict[str, Any]:
    """One campaign job (picklable arguments, for a process pool or a Dask worker): draw, fly, score."""
    spec = make_scene(family, scene_seed(family, seed, index), duration_s=duration_s, index=index)
    return run_scene(spec, ideal_link=ideal_link)

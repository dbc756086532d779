"""Flight metrics and pass criteria computed from a :class:`~sitl_scenarios.fasttime.simulator.SimResult`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult

__all__ = ["FORMED_THRESHOLD_M", "compute_metrics", "commanded_formation_error_m", "formation_milestones", "judge",
           "min_distance_to_polygon_m", "Verdict",
           "evaluate_criteria"]

#: The formation counts as formed once its shape error stays below this.
FORMED_THRESHOLD_M = 1.0


def _settled_index(err: np.ndarray, threshold: float, glitch_samples: int = 0) -> int | None:
    """First sample after which ``err`` stays below ``threshold`` to the end, or None.

    Excursions of at most ``glitch_samples`` samples after the error first got
    below the threshold are ignored (a late telemetry sample in a real-time
    run); they still show in ``max_error_after_formed_m``.
    """
    above = err >= threshold
    if not above.any():
        return 0
    if glitch_samples > 0:
        below = np.flatnonzero(~above)
        if below.size:
            first_below = int(below[0])
            k = first_below
            while k < err.size:
                if above[k]:
                    j = k
                    while j < err.size and above[j]:
                        j += 1
                    if j - k <= glitch_samples and j < err.size:
                        above[k:j] = False  # a short glitch, followed by good samples again
                    k = j
                else:
                    k += 1
    idx = np.flatnonzero(above)
    if idx.size == 0:
        return 0
    k = int(idx[-1]) + 1
    return k if k < err.size else None


def _transitions(flag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices where ``flag`` turns on / off."""
    f = flag.astype(np.int8)
    d = np.diff(f)
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1


def commanded_formation_error_m(scenario: Scenario, result: SimResult, changes: Sequence[dict[str, Any]]) -> np.ndarray:
    """The shape error against the formation in force at each sample: the scenario's, then each operator change.

    ``changes``: ``{"mission_time_s", "shape", "spacing_m", "course_deg", "speed_m_s"}`` in time order (the ground
    station's formation history, :attr:`groundstation.core.GroundCore.formation_history`).
    """
    from dataclasses import replace

    if not scenario.in_formation or not changes:
        return np.asarray(result.formation_error_m, dtype=float)
    err = np.asarray(result.formation_error_m, dtype=float).copy()
    for c in changes:
        model = replace(scenario, formation=replace(scenario.formation, shape=c["shape"], spacing_m=float(c["spacing_m"]),
                                                    course_deg=float(c["course_deg"]),
                                                    speed_m_s=float(c["speed_m_s"]))).formation_model()
        for k in np.flatnonzero(result.t_s >= float(c["mission_time_s"]) - 1e-9):
            err[k] = model.error_m(result.position_m[k])
    return err


def _change_windows(result: SimResult, err: np.ndarray, changes: Sequence[dict[str, Any]], threshold_m: float,
                    glitch: int) -> tuple[list[dict[str, Any]], np.ndarray]:
    """Per operator change: when the new shape settled (below ``threshold_m`` to the next change); the transition mask."""
    t, x = result.t_s, result.position_m[:, :, 0].mean(axis=1)
    starts = [int(np.searchsorted(t, float(c["mission_time_s"]) - 1e-9)) for c in changes]
    transition = np.zeros(err.size, dtype=bool)
    out = []
    for i, (c, k0) in enumerate(zip(changes, starts, strict=True)):
        k1 = starts[i + 1] if i + 1 < len(starts) else err.size
        row = {"mission_time_s": float(c["mission_time_s"]), "gains_version": c.get("gains_version"), "shape": c["shape"],
               "spacing_m": float(c["spacing_m"]), "course_deg": float(c["course_deg"]), "speed_m_s": float(c["speed_m_s"])}
        ks = _settled_index(err[k0:k1], threshold_m, glitch) if k1 > k0 else None
        row["reformed"] = ks is not None
        if ks is not None and k0 + ks < err.size:
            row.update(reformed_time_s=float(t[k0 + ks]), reformed_x_m=float(x[k0 + ks]))
            transition[k0:k0 + ks] = True
            seg = err[k0 + ks:k1]
            if seg.size:
                row["rms_error_after_reformed_m"] = float(np.sqrt(np.mean(seg**2)))
        else:
            transition[k0:k1] = True
        out.append(row)
    return out, transition


def formation_milestones(result: SimResult, threshold_m: float = FORMED_THRESHOLD_M, glitch_s: float = 0.0) -> dict[str, Any]:
    """Forming before the first danger phase, break, regroup after the last one, at ``threshold_m``.

    "Formed" is the first sample after which the shape error stays below ``threshold_m`` (to the first
    danger phase); "regrouped" likewise after the last danger phase.  ``x`` is the fleet's mean east
    coordinate there (the paper's Fig. 8 reads its x axis).
    """
    return _formation_metrics(result, result.formation_error_m, glitch_s, threshold_m)


def _formation_metrics(result: SimResult, err: np.ndarray, glitch_s: float = 0.0,
                       threshold_m: float = FORMED_THRESHOLD_M,
                       changes: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    """Forming before the first danger phase (and the first operator change), break, regroup after the last one.

    With operator ``changes`` (``err`` against the commanded formation, :func:`commanded_formation_error_m`), each
    change's transition to its new shape is reported (``formation_changes``) and left out of the RMS.
    """
    dt = float(result.t_s[1] - result.t_s[0]) if result.t_s.size > 1 else 1.0
    glitch = int(round(glitch_s / dt))
    t, x = result.t_s, result.position_m[:, :, 0].mean(axis=1)
    k_all = err.size
    danger: np.ndarray = np.asarray(result.danger.any(axis=1)) if result.danger is not None else np.zeros(k_all, dtype=bool)
    on, off = _transitions(danger)
    first_break = int(on[0]) if on.size else (0 if danger[0] else k_all)
    transition = np.zeros(k_all, dtype=bool)
    out: dict[str, Any] = {"threshold_m": threshold_m}
    if changes:
        out["formation_changes"], transition = _change_windows(result, err, changes, threshold_m, glitch)
        first_break = min(first_break, int(np.searchsorted(t, float(changes[0]["mission_time_s"]) - 1e-9)))
    k_formed = _settled_index(err[:first_break], threshold_m, glitch) if first_break > 0 else None
    out["formed"] = k_formed is not None
    segments = []
    if k_formed is not None:
        out.update(formed_time_s=float(t[k_formed]), formed_x_m=float(x[k_formed]))
        segments.append(err[k_formed:first_break])
    out["danger_phases"] = int(on.size + (1 if danger[0] else 0))
    if out["danger_phases"]:
        out.update(break_time_s=float(t[first_break]), break_x_m=float(x[first_break]))
        if not danger[-1] and off.size:
            last_exit = int(off[-1])
            out.update(danger_exit_time_s=float(t[last_exit]), danger_exit_x_m=float(x[last_exit]))
            k_reg = _settled_index(err[last_exit:], threshold_m, glitch)
            out["regrouped"] = k_reg is not None
            if k_reg is not None:
                k_reg += last_exit
                out.update(regroup_time_s=float(t[k_reg]), regroup_x_m=float(x[k_reg]))
                segments.append(err[k_reg:])
        else:
            out["regrouped"] = False
    if changes:  # after forming: every sample out of danger mode and out of a change's transition
        keep = ~transition & ~danger
        if k_formed is not None:
            keep[:k_formed] = False
            segments = [err[keep]] if keep.any() else []
    if segments:
        e = np.concatenate(segments)
        out.update(rms_error_after_formed_m=float(np.sqrt(np.mean(e**2))), max_error_after_formed_m=float(e.max()))
    return out


def _cuboid_metrics(scenario: Scenario, result: SimResult) -> list[dict[str, Any]]:
    """3-D: minimum distance of any UAV to every cuboid (raw), and whether its buffer was entered."""
    pts = result.position_m.reshape(-1, 3)
    out = []
    for k, c in enumerate(scenario.cuboids()):
        d = np.linalg.norm(np.maximum(np.maximum(c.lo_m - pts, pts - c.hi_m), 0.0), axis=1)
        dmin = float(d.min())
        out.append({"id": f"space_matrix_m[{k}]", "popup": False, "min_distance_m": dmin,
                    "inside_buffer": bool(dmin < scenario.danger.buffer_m - 1e-6)})
    return out


def _altitude_metrics(scenario: Scenario, result: SimResult) -> dict[str, Any]:
    """3-D: altitude and vertical speed against their limits."""
    lim, tol = scenario.limits, scenario.criteria.limit_tolerance
    z = result.position_m[:, :, 2]
    vz = result.velocity_m_s[:, :, 2]
    top = lim.altitude_max_m
    return {
        "altitude_min_m": lim.altitude_min_m, "altitude_max_m": top,
        "observed_altitude_min_m": float(z.min()), "observed_altitude_max_m": float(z.max()),
        "observed_climb_max_m_s": float(vz.max()), "observed_descent_max_m_s": float(-vz.min()),
        "samples_below_ground": int(np.sum(z <= 0.0)),
        "samples_altitude_low": int(np.sum(z < lim.altitude_min_m - tol * max(lim.altitude_min_m, 1.0))),
        "samples_altitude_high": int(0 if top is None else np.sum(z > top * (1 + tol))),
        "samples_climb_high": int(np.sum(vz > lim.climb_max_m_s * (1 + tol))),
        "samples_descent_high": int(np.sum(-vz > lim.descent_max_m_s * (1 + tol))),
    }


def min_distance_to_polygon_m(pts: np.ndarray, poly: Any) -> float:
    """Smallest distance of the points ``(K, 2)`` to the convex polygon ``poly`` (0 inside), m (inf: no points).

    The bounding box's distance (a lower bound) sorts out the points farther than 200 m; beyond that the
    box distance itself is returned.
    """
    from onboard.geometry.planar import distance_point_polygon

    if len(pts) == 0:
        return float("inf")
    bb = poly.bbox_m
    dx = np.maximum(np.maximum(bb[0] - pts[:, 0], pts[:, 0] - bb[2]), 0.0)
    dy = np.maximum(np.maximum(bb[1] - pts[:, 1], pts[:, 1] - bb[3]), 0.0)
    box = np.hypot(dx, dy)  # a lower bound of the true distance
    near = np.flatnonzero(box < 200.0)
    return float(box.min()) if near.size == 0 else min(float(distance_point_polygon(pts[k], poly)) for k in near)


def _obstacle_metrics(scenario: Scenario, result: SimResult) -> list[dict[str, Any]]:
    """Minimum distance of any UAV to every obstacle (raw polygon), and whether a buffer was entered."""
    if scenario.dimension == 3:
        return _cuboid_metrics(scenario, result)

    pts = result.position_m[:, :, :2].reshape(-1, 2)
    buffer_m = scenario.danger.buffer_m
    seen = {oid: (t, i) for oid, t, i in result.popups_seen}
    out = []
    for o, poly in zip(scenario.obstacles, scenario.obstacle_polygons(), strict=True):
        d = min_distance_to_polygon_m(pts, poly)
        row: dict[str, Any] = {"id": o.id, "popup": o.popup, "min_distance_m": d, "inside_buffer": bool(d < buffer_m - 1e-6)}
        if o.popup:
            row["detected_time_s"] = seen[o.id][0] if o.id in seen else None
            if o.id in seen:
                k = int(round(seen[o.id][0] / scenario.controller.dt_s))
                i = seen[o.id][1]
                row["detected_by_uav"] = scenario.vehicles[i].id
                row["detected_x_m"] = float(result.position_m[k, i, 0])
        out.append(row)
    return out


def compute_metrics(scenario: Scenario, result: SimResult,
                    formation_changes: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    """Deterministic metrics of one flight (JSON-ready).

    ``formation_changes``: the operator's formation commands during the flight (mission time, shape, spacing,
    course, speed; :func:`commanded_formation_error_m`): the shape is judged against the formation in force.
    """
    lim, tol = scenario.limits, scenario.criteria.limit_tolerance
    speed = np.linalg.norm(result.velocity_m_s, axis=2)
    accel = np.linalg.norm(result.accel_m_s2[:-1], axis=2)
    changes = sorted(formation_changes, key=lambda c: float(c["mission_time_s"])) if scenario.in_formation else []
    err = commanded_formation_error_m(scenario, result, changes)
    formation = (_formation_metrics(result, err, scenario.criteria.formed_glitch_s, changes=changes)
                 if scenario.in_formation else None)
    n = scenario.n_vehicles
    sep = np.inf
    pairs: dict[str, float] = {}
    for i in range(n):
        for j in range(i + 1, n):
            d = float(np.min(np.linalg.norm(result.position_m[:, i] - result.position_m[:, j], axis=1)))
            pairs[f"{scenario.vehicles[i].id}-{scenario.vehicles[j].id}"] = d
            sep = min(sep, d)
    return {
        "scenario": scenario.name,
        "duration_s": float(result.t_s[-1]),
        "dt_s": scenario.controller.dt_s,
        "n_vehicles": n,
        "formation": formation,
        "final_error_m": float(err[-1]) if scenario.in_formation else None,
        "single_file": [{"t_s": t, "uav": scenario.vehicles[i].id} for t, i in result.single_file],
        "collision_avoidance": [
            {"t_s": t, "yielding_uav": scenario.vehicles[i].id, "avoided_uav": scenario.vehicles[j].id}
            for t, i, j in result.threats
        ],
        "limits": {
            "speed_min_m_s": lim.speed_min_m_s,
            "speed_max_m_s": lim.speed_max_m_s,
            "accel_max_m_s2": lim.accel_max_m_s2,
            "tolerance": tol,
            "observed_speed_min_m_s": float(speed.min()),
            "observed_speed_max_m_s": float(speed.max()),
            "observed_accel_max_m_s2": float(accel.max()),
            "samples_speed_low": int(np.sum(speed < lim.speed_min_m_s * (1 - tol))),
            "samples_speed_high": int(np.sum(speed > lim.speed_max_m_s * (1 + tol))),
            "samples_accel_high": int(np.sum(accel > lim.accel_max_m_s2 * (1 + tol))),
        },
        "separation": {"min_m": float(sep), "pairs_min_m": pairs},
        "obstacles": _obstacle_metrics(scenario, result),
        "altitude": _altitude_metrics(scenario, result) if scenario.dimension == 3 else None,
        "plans": {
            "count": len(result.plan_events),
            "statuses": {
                st: sum(1 for e in result.plan_events if e.status == st) for st in sorted({e.status for e in result.plan_events})
            },
        },
        "mpc": {
            "steps": int(result.mpc_solved.size),
            "solved": int(result.mpc_solved.sum()),
            "fallbacks": int((~result.mpc_solved).sum()),
            "fallback_reasons": dict(sorted(result.fallback_reasons.items())),
        },
        "safety": {  # docs/safety.md: interventions of the filter, and its / the MPC's last resorts
            "filter_interventions": sum(c["interventions"] for c in result.safety.values()),
            "filter_slack_steps": sum(c["slack_steps"] for c in result.safety.values()),
            "mpc_slack_steps": sum(c["mpc_slack_steps"] for c in result.safety.values()),
            "mpc_slack_max_m": max((c["mpc_slack_max_m"] for c in result.safety.values()), default=0.0),
            "per_uav": {str(k): v for k, v in result.safety.items()},
        },
    }


def judge(scenario: Scenario, metrics: dict[str, Any]) -> list[Verdict]:
    """Evaluate the scenario's criteria and record them in ``metrics`` (``criteria``, ``passed``)."""
    verdicts = evaluate_criteria(scenario, metrics)
    metrics["criteria"] = [{"name": v.name, "passed": v.passed, "detail": v.detail} for v in verdicts]
    metrics["passed"] = all(v.passed for v in verdicts)
    return verdicts


@dataclass(frozen=True)
class Verdict:
    """One criterion's outcome."""

    name: str
    passed: bool
    detail: str


def evaluate_criteria(scenario: Scenario, metrics: dict[str, Any]) -> list[Verdict]:
    """Check the scenario's pass criteria (and the limits, always) against ``metrics``."""
    c = scenario.criteria
    out: list[Verdict] = []
    lim = metrics["limits"]
    bad = lim["samples_speed_low"] + lim["samples_speed_high"] + lim["samples_accel_high"]
    out.append(Verdict("limits", bad == 0,
                       f"{bad} samples outside speed/acceleration limits (tolerance {c.limit_tolerance:.0%})"))
    alt = metrics.get("altitude")
    if alt is not None:
        bad = sum(alt[k] for k in ("samples_below_ground", "samples_altitude_low", "samples_altitude_high",
                                   "samples_climb_high", "samples_descent_high"))
        out.append(Verdict("altitude", bad == 0,
                           f"{bad} samples below ground, outside the altitude band or the climb/descent limits"))
    form = metrics["formation"] or {"formed": False}
    if c.form_by_s is not None:
        ok = form["formed"] and form["formed_time_s"] <= c.form_by_s
        t = f"{form['formed_time_s']:.1f} s" if form["formed"] else "never"
        out.append(Verdict("form_by_s", bool(ok),
                           f"formed (error < {FORMED_THRESHOLD_M} m for good) at {t}; required by {c.form_by_s} s"))
    if c.regroup_by_s is not None:
        ok = bool(form.get("regrouped")) and form["regroup_time_s"] <= c.regroup_by_s
        t = f"{form['regroup_time_s']:.1f} s (x = {form['regroup_x_m']:.0f} m)" if form.get("regrouped") else "never"
        out.append(Verdict("regroup_by_s", ok, f"regrouped after the danger zone at {t}; required by {c.regroup_by_s} s"))
    if c.rms_formation_error_max_m is not None:
        rms = form.get("rms_error_after_formed_m")
        ok = rms is not None and rms <= c.rms_formation_error_max_m
        out.append(Verdict("rms_formation_error_max_m", bool(ok),
                           f"RMS error after forming {rms if rms is None else round(rms, 3)} m; "
                           f"limit {c.rms_formation_error_max_m} m"))
    if c.obstacle_clearance_min_m is not None and metrics["obstacles"]:
        worst = min(metrics["obstacles"], key=lambda r: r["min_distance_m"])
        d = worst["min_distance_m"]
        out.append(Verdict("obstacle_clearance_min_m", d >= c.obstacle_clearance_min_m,
                           f"closest approach {d:.2f} m to obstacle {worst['id']}; required {c.obstacle_clearance_min_m} m"))
    if c.separation_min_m is not None:
        sep = metrics["separation"]["min_m"]
        out.append(Verdict("separation_min_m", sep >= c.separation_min_m,
                           f"minimum separation {sep:.1f} m; required {c.separation_min_m} m"))
    return out

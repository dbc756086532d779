"""Onboard footprint of one UAV of the paper's scenario, against a 486 DX4-100 budget.

1. **Measured** (real processes: ``uavf link`` + ``uavf gcs`` + 4 ``uavf onboard``,
   direct vehicle backend, the paper's obstacle mission file with its map and
   graphs sent from the ground), once per onboard MPC profile (``mission``: the
   mission file's controller.mpc, the baseline of the same run; ``486``:
   ``onboard.core.autonomy.MPC_PROFILES``): peak RSS of each onboard process
   (``ru_maxrss`` = /proc VmHWM) and thread CPU time per 10 Hz control cycle
   (median, p99).
2. **Operation count per cycle** of the MPC and GNN *as implemented*, counted
   on a fast-time flight of ``paper_obstacles`` (``sitl_scenarios.fasttime.simulator``,
   danger mode included) with every UAV's QP instrumented (OSQP's own
   iteration count, rho updates, matrix updates, constraint-type changes and
   warm starts per solve, and the matrices handed to ``OSQP.setup``):

   * per OSQP iteration ``4 nnz(L) + 2 nnz(A) + 15 (n + m)`` (one KKT solve,
     one product with A, the vector updates); per residual computation (at
     iteration 1 and every ``check_termination`` iterations)
     ``4 nnz(A) + 4 nnz(triu P) + 10 (n + m)``; per warm start ``2 nnz(A)``;
     ``nnz(L) = nnz(A) + n (n - 1) / 2`` (constraint rows eliminated first, the
     variables' Schur complement dense: the fill of the quasi-definite KKT
     matrix for this structure);
   * a refactorisation ``sum_rows r_j (r_j + 1) + n^3 / 3``: after an
     ``update(Ax=)`` (obstacle normals changed), after a row's constraint type
     changed (a half-plane turning active or inactive: OSQP's per-row rho), and
     per rho update;
   * the bound of one cycle: ``max_iter`` iterations, their residual checks, a
     warm start, the three kinds of refactorisation (one rho update per
     ``rho_update_interval`` iterations), the reference and two GNN plans of
     ``nodes + 2`` relaxation sweeps each (the most the network needs);
   * the dense products of ``MpcTracker.step`` as written (free response,
     gradient, speed-row bounds ``big_n @ f_v`` with the dense Kronecker
     matrix, obstacle rows, linearisation, prediction);
   * the safe-mode reference ``2 (H 2d)(N 2d)``;
   * the GNN: ``iterations x 2 x edges`` relaxations plus the own node's
     visibility test ``(nodes + 2) x polygon edges x 10`` per plan, on lane 0's
     graph with all four obstacles, times the most plans one UAV made in the
     flight (its own path only, as the onboard process plans), spread over the
     cycles (mean) and, for the worst cycle, two whole plans (its lane and lane
     0).  Not counted: the rest of the danger-mode logic (corridor and
     collision tests, goals, the MPC's half-planes) and a map derivation after
     a pop-up (~4 ms of Python once per pop-up).
3. **486 budget**: 3 MFLOPS sustained double precision (assumed), budget per
   0.1 s cycle 300,000 flops; the ratio is also given at 1.5 MFLOPS (half).
   Where to verify the figure: the Linpack n = 100 tables, J. Dongarra,
   "Performance of Various Computers Using Standard Linear Equations Software",
   Univ. Tennessee CS-89-85, http://www.netlib.org/performance/papers/linpack/,
   and R. Longbottom, "Linpack Benchmark Results On PCs",
   http://www.roylongbottom.org.uk/linpack%20results.htm (PC results by CPU,
   486 class included).  The excerpts of both that could be retrieved here do
   not include the 486 DX4-100 row, so the figure stays an assumption.
   Targets: <= 1 ms CPU per cycle here, <= 64 MB RSS, operation count within the budget.

Usage: ``python bench/bench_onboard_footprint.py [--duration S]``; writes
``bench/results/onboard_footprint.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sitl_scenarios.process_run import ProcessRun

ROOT = Path(__file__).resolve().parents[1]
MFLOPS_486 = 3.0
RATE_HZ = 10.0
PROFILES = ("mission", "486")


def _instrumented_flight(overrides: dict[str, Any]) -> tuple[Any, list[dict[str, list[int]]], tuple[list[Any], Any]]:
    """Fly paper_obstacles in fast time with ``overrides`` of controller.mpc; every UAV's QP instrumented."""
    import osqp

    from onboard.control.mpc import MpcTracker
    from onboard.mission.schema import load_scenario
    from sitl_scenarios.fasttime.simulator import simulate

    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_obstacles.yaml")
    sc = replace(sc, controller=replace(sc.controller, mpc=replace(sc.controller.mpc, **overrides)))
    trackers: list[Any] = []
    orig_osqp_setup, orig_setup = osqp.OSQP.setup, MpcTracker.setup

    def osqp_setup(self: Any, P: Any, q: Any, A: Any, l: Any, u: Any, **kw: Any) -> Any:  # noqa: E741
        self._bench_pa = (P, A)
        return orig_osqp_setup(self, P, q, A, l, u, **kw)

    def setup(self: Any) -> None:
        orig_setup(self)
        rec: dict[str, list[int]] = {"iters": [], "rho": [], "mat_updates": [], "type_changes": [], "warm": []}
        pending = [0, 0, 0]  # matrix updates, constraint-type changes, warm starts since the last solve
        loose: list[Any] = [None]
        solver = self._solver
        s_solve, s_update, s_warm = solver.solve, solver.update, solver.warm_start

        def update(**kw: Any) -> Any:
            pending[0] += int("Ax" in kw or "Px" in kw)
            if "l" in kw and "u" in kw:
                # OSQP (rho_is_vec) refactorises when a row turns loose (-inf..inf) or back
                now = np.isneginf(kw["l"]) & np.isposinf(kw["u"])
                pending[1] += int(loose[0] is not None and not np.array_equal(now, loose[0]))
                loose[0] = now.copy()
            return s_update(**kw)

        def warm_start(*a: Any, **kw: Any) -> Any:
            pending[2] += 1
            return s_warm(*a, **kw)

        def solve(*a: Any, **kw: Any) -> Any:
            r = s_solve(*a, **kw)
            rec["iters"].append(int(r.info.iter))
            rec["rho"].append(int(getattr(r.info, "rho_updates", 0)))
            rec["mat_updates"].append(pending[0])
            rec["type_changes"].append(pending[1])
            rec["warm"].append(pending[2])
            pending[:] = [0, 0, 0]
            return r

        solver.update, solver.solve, solver.warm_start = update, solve, warm_start
        self._bench_rec = rec
        trackers.append(self)

    # instrumentation for this one flight: the patched methods are restored below
    osqp.OSQP.setup, MpcTracker.setup = osqp_setup, setup  # type: ignore[method-assign]  # instrumenting the solver on purpose
    try:
        result = simulate(sc)
    finally:
        osqp.OSQP.setup, MpcTracker.setup = orig_osqp_setup, orig_setup  # type: ignore[method-assign]  # restoring it
    return sc, [t._bench_rec for t in trackers], (trackers, result)


#: Flop model of the safety filter's pieces (onboard/control/safety.py), per element as written: a
#: right-turn backup position (sin, cos at ~15 flops each, the rotation integral), a braking one, a
#: constant-velocity closest approach, one segment of the exact closest approach along a backup, a
#: point-polygon distance per polygon vertex, a segment-polygon test per vertex (Cyrus-Beck, vertex
#: distances), the circle test's extra per vertex, a point-box distance.
SAFETY_FLOPS = {"turn_position": 45, "brake_position": 12, "closest_approach": 15, "track_segment": 20,
                "polygon_gap_per_vertex": 14, "segment_gap_per_vertex": 18, "circle_gap_per_vertex": 3, "box_gap": 10}


def _safety_flops_of_qp(n: int, rows: int, iterations: int) -> float:
    """DAQP on ``n`` variables and ``rows`` constraints: setup (a Cholesky of H, the constraint products)
    plus per active-set iteration one product with the constraints and a rank-one factor update."""
    return n**3 / 3 + 2 * n * rows + iterations * (2 * n * rows + 2 * n * n)


def safety_op_counts(sc: Any, profile: str) -> dict[str, Any]:
    """Flops per cycle of the safety filter under ``profile``: counted on a fast-time flight of ``sc``, and its
    bound by construction."""
    import daqp

    import onboard.control.safety as safety
    from onboard.core.autonomy import MPC_PROFILES, SAFETY_PROFILES
    from sitl_scenarios.fasttime.simulator import simulate

    F = SAFETY_FLOPS
    cur = [0.0]
    per_step: list[float] = []
    interventions = [0]
    orig = {k: getattr(safety, k) for k in ("backup_positions", "min_distance_along", "closest_approach", "polygon_gap",
                                            "segment_gap", "circle_gap", "_box_gap")}
    orig_step, orig_solve = safety.SafetyFilter.step, daqp.solve

    def backup_positions(p: Any, v: Any, times: Any, turn_a: float, brake_a: Any, turn: int = -1) -> Any:
        per = F["brake_position"] if brake_a is not None or turn == 0 else F["turn_position"]
        cur[0] += per * len(times) * p.shape[0]
        return orig["backup_positions"](p, v, times, turn_a, brake_a, turn)

    def min_distance_along(rel: Any) -> Any:
        cur[0] += F["track_segment"] * (rel.shape[0] - 1) * int(np.prod(rel.shape[1:-1]))
        return orig["min_distance_along"](rel)

    def closest_approach(dp: Any, dv: Any) -> Any:
        cur[0] += F["closest_approach"] * int(np.prod(dp.shape[:-1]))
        return orig["closest_approach"](dp, dv)

    def polygon_gap(pt: Any, verts: Any) -> Any:
        cur[0] += F["polygon_gap_per_vertex"] * len(verts) + 10
        return orig["polygon_gap"](pt, verts)

    def segment_gap(a: Any, b: Any, verts: Any) -> Any:
        cur[0] += F["segment_gap_per_vertex"] * len(verts) + 20
        return orig["segment_gap"](a, b, verts)

    def circle_gap(c: Any, r: float, verts: Any) -> Any:
        cur[0] += F["circle_gap_per_vertex"] * len(verts) + 5
        return orig["circle_gap"](c, r, verts)

    def box_gap(c: Any, boxes: Any) -> Any:
        cur[0] += F["box_gap"] * len(boxes)
        return orig["_box_gap"](c, boxes)

    def solve(H: Any, f: Any, A: Any, bu: Any, bl: Any = None, *a: Any, **kw: Any) -> Any:
        out = orig_solve(H, f, A, bu, bl, *a, **kw)
        cur[0] += _safety_flops_of_qp(H.shape[0], A.shape[0], int(out[3].get("iterations", 0)))
        return out

    def step(self: Any, *a: Any, **kw: Any) -> Any:
        cur[0] = 0.0
        out = orig_step(self, *a, **kw)
        per_step.append(cur[0])
        interventions[0] += int(out.changed)
        return out

    patched = {"backup_positions": backup_positions, "min_distance_along": min_distance_along,
               "closest_approach": closest_approach, "polygon_gap": polygon_gap, "segment_gap": segment_gap,
               "circle_gap": circle_gap, "_box_gap": box_gap}
    for k, fn in patched.items():
        setattr(safety, k, fn)
    safety.SafetyFilter.step, daqp.solve = step, solve  # type: ignore[method-assign]  # counting on purpose
    try:
        simulate(sc, mpc_profile=profile)
    finally:
        for k, fn in orig.items():
            setattr(safety, k, fn)
        safety.SafetyFilter.step, daqp.solve = orig_step, orig_solve  # type: ignore[method-assign]  # restored
    # the bound by construction: every neighbour in range, every obstacle in range, no escape left (the full
    # path), every re-linearisation used, the QP at DAQP's worst case here (one iteration per constraint row)
    st, lim, d = replace(sc.safety, **SAFETY_PROFILES[profile]), sc.limits, sc.dimension
    sides = replace(sc.controller.mpc, **MPC_PROFILES[profile]).polygon_sides
    k_nb = sc.n_vehicles - 1
    polys = [v for v in (o.vertices_m for o in sc.obstacle_polygons())]
    n_poly, verts = len(polys), sum(len(v) + 4 for v in polys)  # buffered: up to 4 more corners each
    t = st.backup_samples + 1
    opts_obs = 3 + (1 if lim.speed_min_m_s <= st.brake_speed_fraction * lim.speed_max_m_s else 0)

    def sep_rows(b: int) -> float:  # right-turn backups of b own states and the neighbours (now and next), the
        # closest approach along them, and the hold-course option
        return (F["turn_position"] * t * (b + 2 * k_nb) + F["track_segment"] * (t - 1) * b * k_nb
                + F["closest_approach"] * b * k_nb)

    obs_option = n_poly * 10 + verts * (F["polygon_gap_per_vertex"] + F["segment_gap_per_vertex"]) + 40 * n_poly
    if st.spiral_escapes and lim.speed_min_m_s > st.brake_speed_fraction * lim.speed_max_m_s:
        # two spiral escapes, each a 16-segment track and a circle: counted as 17 options' worth each
        opts_obs += 2 * 17
    search = 0.0
    if st.ahead_escape:
        opts_obs += 8  # the "ahead" escape: its arc's 8 chords besides its circle
        # a search for a new turn point (every candidate), each a circle and 8 chords
        legs = int(2.0 * st.ahead_turn_radii)
        n_cand = 2 * 2 * legs  # on the lane and on the course, each side
        search = n_cand * 9 * obs_option
    obs_rows = lambda b: b * opts_obs * obs_option  # noqa: E731
    n_var, rows = d + k_nb + 1, 2 * (k_nb + 1) + 2 * (sides if d == 2 else 32) + 1
    qp_iters = min(rows, st.qp_iter_limit)
    # per re-linearisation: the chosen backups at the 1 + d probes, the QP, a check of every backup at the result
    per_iter = (sep_rows(1 + d) + (1 + d) * obs_option + _safety_flops_of_qp(n_var, rows, qp_iters)
                + sep_rows(1) + obs_rows(1))
    # the cheap check (every pair; the escapes until one works: all fail), then the rows now / coasting / MPC
    # the slack-free QP first (the command alone) at every re-linearisation (the fallback, the best escape's own
    # command, reuses the escapes evaluated now: a few flops)
    hard_rows = rows - 2 * (k_nb + 1) + (k_nb + 1)
    hard_qp = st.iterations * _safety_flops_of_qp(d, hard_rows, min(hard_rows, st.qp_iter_limit))
    bound = sep_rows(3) + opts_obs * obs_option + search + sep_rows(3) + obs_rows(3) + st.iterations * per_iter + hard_qp
    arr = np.array(per_step) if per_step else np.zeros(1)
    return {"flop_model": F, "steps": len(per_step), "interventions": interventions[0],
            "flops_median": float(np.median(arr)), "flops_p99": float(np.percentile(arr, 99)), "flops_max": float(arr.max()),
            "flops_bound": float(bound), "neighbours": k_nb, "obstacles": n_poly, "iterations": st.iterations,
            "backup_samples": st.backup_samples, "qp_iter_limit": st.qp_iter_limit, "profile": profile}


def op_counts(overrides: dict[str, Any], profile: str = "mission") -> dict[str, Any]:
    """Flops per cycle of the reference, MPC and GNN as implemented, every UAV (model: see the docstring)."""
    from onboard.danger.modes import build_map
    from onboard.planning.planners import plan

    sc, recs, (trackers, result) = _instrumented_flight(overrides)
    tr = trackers[0]
    st = tr.settings
    h, d, n_veh = st.horizon_steps, tr.dim, sc.n_vehicles
    p_mat, a_mat = tr._solver._bench_pa
    a_csr = a_mat.tocsr()
    n, m = a_mat.shape[1], a_mat.shape[0]
    nnz_a, nnz_p = int(a_mat.nnz), int(p_mat.nnz)
    row_nnz = np.diff(a_csr.indptr).astype(float)
    nnz_l = nnz_a + n * (n - 1) / 2
    per_iter = 4 * nnz_l + 2 * nnz_a + 15 * (n + m)
    per_check = 4 * nnz_a + 4 * nnz_p + 10 * (n + m)
    per_warm = 2 * nnz_a  # z = A x
    refactor = float(np.sum(row_nnz * (row_nnz + 1)) + n**3 / 3)
    sides, n_du, hd, h2d = tr._sides, tr._n_du, h * d, h * 2 * d
    dense = (2 * h2d * 3 * d + 2 * n_du * h2d + 2 * hd * 3 * d + 2 * sides * d + 2 * (h * sides) * hd
             + 2 * hd * 3 * d + 2 * h * sides * d + 2 * hd * n_du)
    ref = 2 * h2d * (n_veh * 2 * d)

    def flops(rec: dict[str, list[int]]) -> np.ndarray:
        iters = np.array(rec["iters"], dtype=float)
        # OSQP computes the residuals at iteration 1 and every check_termination iterations
        checks = np.ceil(iters / st.check_termination) + 1
        refac = ((np.array(rec["mat_updates"]) > 0).astype(float) + np.array(rec["type_changes"], dtype=float)
                 + np.array(rec["rho"], dtype=float))
        total: np.ndarray = (dense + iters * per_iter + checks * per_check + np.array(rec["warm"], dtype=float) * per_warm
                             + refac * refactor)
        return total

    per_uav = [flops(r) for r in recs]
    mpc = np.concatenate(per_uav)
    iters = np.concatenate([np.array(r["iters"], dtype=float) for r in recs])
    # The bound by construction: max_iter iterations, their residual checks (+1: iteration 1),
    # a warm start, and the refactorisations one solve can trigger: an update(Ax=) (half-plane
    # normals), a constraint-type change (a half-plane turning active or inactive) and one per
    # rho update (every rho_update_interval iterations).
    rho_max = st.max_iter // (st.rho_update_interval or 50)  # OSQP 1.1's default interval: 50
    mpc_bound = (dense + st.max_iter * per_iter + (np.ceil(st.max_iter / st.check_termination) + 1) * per_check
                 + per_warm + (2 + rho_max) * refactor)
    # GNN on lane 0's graph with every obstacle (the 3 known ones and the pop-up)
    polys = list(sc.obstacle_polygons())
    world = build_map(polys, sc.danger, sc.danger.buffer_m, n_veh)
    g = world.lanes[0].graph
    res = plan(g, [1100.0, 0.0], [2100.0, 0.0], sc.danger.planner)
    poly_edges = sum(len(p.vertices_m) for p in world.lanes[0].planning)
    gnn_plan = res.iterations * 2 * len(g.edges) + (g.n_nodes + 2) * poly_edges * 10
    # the network's steady state needs at most one relaxation sweep per node (Bellman-Ford)
    gnn_plan_bound = (g.n_nodes + 2) * 2 * len(g.edges) + (g.n_nodes + 2) * poly_edges * 10
    plans = [sum(1 for e in result.plan_events if e.uav_index == i) for i in range(n_veh)]
    steps = len(recs[0]["iters"])
    gnn_mean = gnn_plan * max(plans) / max(steps, 1)
    total = ref + mpc + gnn_mean
    safe = safety_op_counts(sc, profile)
    return {
        "safety_filter": safe,
        "mpc_settings": {"horizon_steps": h, "polygon_sides": st.polygon_sides, "check_termination": st.check_termination,
                         "max_iter": st.max_iter, "inexact_residual": st.inexact_residual,
                         "rho_update_interval": st.rho_update_interval},
        "uavs_counted": n_veh,
        "mpc_inexact_steps": int(sum(t.inexact for t in trackers)), "mpc_fallback_steps": int(sum(t.fallbacks for t in trackers)),
        "reference_flops": float(ref),
        "mpc_variables": n, "mpc_constraints": m, "mpc_nnz_a": nnz_a, "mpc_nnz_triu_p": nnz_p, "mpc_nnz_l_model": float(nnz_l),
        "mpc_steps": int(mpc.size),
        "mpc_iterations_median": float(np.median(iters)), "mpc_iterations_p99": float(np.percentile(iters, 99)),
        "mpc_iterations_max": float(iters.max()),
        "mpc_refactorisations": int(sum(
            int(np.sum(np.array(r["mat_updates"]) > 0)) + sum(r["type_changes"]) + sum(r["rho"]) for r in recs
        )),
        "mpc_rho_updates": int(sum(sum(r["rho"]) for r in recs)),
        "mpc_type_changes": int(sum(sum(r["type_changes"]) for r in recs)),
        "mpc_flops_per_iteration": float(per_iter), "mpc_flops_per_check": float(per_check),
        "mpc_flops_per_refactorisation": refactor, "mpc_dense_flops_per_step": float(dense),
        "mpc_flops_median": float(np.median(mpc)), "mpc_flops_p99": float(np.percentile(mpc, 99)),
        "mpc_flops_max": float(mpc.max()),
        "mpc_flops_max_per_uav": [float(f.max()) for f in per_uav],
        "gnn_graph": repr(g), "gnn_iterations": int(res.iterations), "gnn_flops_per_plan": float(gnn_plan),
        "gnn_plans_per_uav": plans, "gnn_flops_per_cycle_mean": float(gnn_mean),
        # the safety filter's per-cycle count is added as its median / p99 / max (counted on a separate flight of
        # the same scenario and profile: its steps are not the MPC's steps one for one)
        "ops_per_cycle_median": float(np.median(total) + safe["flops_median"]),
        "ops_per_cycle_p99": float(np.percentile(total, 99) + safe["flops_p99"]),
        # a UAV other than the leader plans twice per re-plan (its lane and lane 0, for single file)
        "ops_per_cycle_worst": float(ref + mpc.max() + 2 * gnn_plan + safe["flops_max"]),
        "gnn_flops_per_plan_bound": float(gnn_plan_bound),
        "ops_per_cycle_bound_without_filter": float(ref + mpc_bound + 2 * gnn_plan_bound),
        "ops_per_cycle_bound": float(ref + mpc_bound + 2 * gnn_plan_bound + safe["flops_bound"]),
    }


def tracking(overrides: dict[str, Any]) -> dict[str, Any]:
    """What the profile costs in tracking: ``uavf sim``'s metrics of paper_square and paper_obstacles (fast time)."""
    from onboard.mission.schema import load_scenario
    from sitl_scenarios.fasttime.simulator import simulate
    from sitl_scenarios.metrics import compute_metrics, evaluate_criteria

    out: dict[str, Any] = {}
    for name in ("paper_square", "paper_obstacles"):
        sc = load_scenario(ROOT / "sitl_scenarios" / f"{name}.yaml")
        sc = replace(sc, controller=replace(sc.controller, mpc=replace(sc.controller.mpc, **overrides)))
        met = compute_metrics(sc, simulate(sc))
        f = met["formation"]
        out[name] = {
            "passed": all(v.passed for v in evaluate_criteria(sc, met)), "formed_time_s": f["formed_time_s"],
            "rms_error_after_formed_m": f["rms_error_after_formed_m"], "max_error_after_formed_m": f["max_error_after_formed_m"],
            "min_obstacle_distance_m": min((o["min_distance_m"] for o in met["obstacles"]), default=None),
            "mpc_fallbacks": met["mpc"]["fallbacks"], "min_separation_m": met["separation"]["min_m"],
        }
    return out


def measured(profile: str, duration_s: float) -> dict[str, Any]:
    """Fly paper_obstacles over real processes with ``--mpc-profile profile``: CPU per cycle and peak RSS."""
    with tempfile.TemporaryDirectory() as tmp:
        run = ProcessRun(Path(tmp), ROOT / "sitl_scenarios" / "paper_obstacles.yaml", [1, 2, 3, 4],
                         duration_s=duration_s, onboard_args=["--mpc-profile", profile])
        try:
            run.start()
            run.wait(duration_s + 60.0)
        finally:
            run.stop()
        uav = run.onboard_metrics()
        gcs = run.gcs_metrics()
    cpu = {sid: m["cycles"] for sid, m in uav.items()}
    rss = {sid: m["peak_rss_mb"] for sid, m in uav.items()}
    iters = [r[-1] for m in uav.values() for r in m["trajectory"] if len(r) == len(m["trajectory_columns"])]
    return {
        "cpu_per_cycle_ms": cpu,
        "cpu_median_ms": float(np.median([c["cpu_median_ms"] for c in cpu.values()])),
        "cpu_p99_ms": float(np.median([c["cpu_p99_ms"] for c in cpu.values()])),
        "peak_rss_mb": rss, "peak_rss_max_mb": max(rss.values()),
        "mpc_iterations_median_onboard": float(np.median(iters)) if iters else None,
        "mpc_fallbacks": {sid: m["mpc_fallbacks"] for sid, m in uav.items()},
        "mpc_inexact": {sid: m.get("mpc_inexact", 0) for sid, m in uav.items()},
        "ground_precompute_s": gcs["precompute_s"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=20.0, help="real-time flight per profile, s")
    args = ap.parse_args()
    from onboard.core.autonomy import MPC_PROFILES

    budget = MFLOPS_486 * 1e6 / RATE_HZ
    out: dict[str, Any] = {
        "benchmark": "onboard_footprint", "when": time.strftime("%Y-%m-%dT%H:%M:%S"), "machine": platform.platform(),
        "flight_s": args.duration, "mission": "paper_obstacles (known obstacles sent; the first 20 s are safe mode)",
        "budget_486": {"mflops": MFLOPS_486, "flops_per_cycle": budget,
                       "source": "assumed 3 MFLOPS; to verify against the Linpack n=100 tables: Dongarra CS-89-85 "
                                 "(http://www.netlib.org/performance/papers/linpack/) and Longbottom, Linpack Benchmark "
                                 "Results On PCs (http://www.roylongbottom.org.uk/linpack%20results.htm); the 486DX4-100 "
                                 "row was not retrievable here"},
        "targets": {"cpu_ms": 1.0, "rss_mb": 64.0, "ops_per_cycle": budget},
        "profiles": {},
    }
    for prof in PROFILES:
        ov = MPC_PROFILES[prof]
        meas = measured(prof, args.duration)
        # the operation model counts OSQP's iterations: the 486 profile's solver.  The mission profile flies
        # DAQP (measured above); its operation counts are those of the same QPs solved by OSQP, the reference
        ops = op_counts({**ov, "solver": "osqp"}, prof)
        ops["solver_counted"] = "osqp"
        ops["solver_flown"] = ov.get("solver", "daqp")
        trk = tracking(ov)
        out["profiles"][prof] = {
            "mpc_overrides": ov, **meas, "ops": ops, "tracking": trk,
            "ratio_ops_to_budget_median": ops["ops_per_cycle_median"] / budget,
            "ratio_ops_to_budget_p99": ops["ops_per_cycle_p99"] / budget,
            "ratio_ops_to_budget_worst": ops["ops_per_cycle_worst"] / budget,
            "ratio_ops_to_budget_bound": ops["ops_per_cycle_bound"] / budget,
            "ratio_ops_to_budget_p99_at_1_5_mflops": ops["ops_per_cycle_p99"] / (budget / 2),
        }
        print(f"[{prof}] CPU per cycle median {meas['cpu_median_ms']:.2f} ms, p99 {meas['cpu_p99_ms']:.2f} ms (target 1 ms); "
              f"peak RSS {meas['peak_rss_max_mb']:.1f} MB (target 64 MB)")
        print(f"[{prof}] ops per cycle median {ops['ops_per_cycle_median']:,.0f}, p99 {ops['ops_per_cycle_p99']:,.0f}, "
              f"worst {ops['ops_per_cycle_worst']:,.0f} flops vs {budget:,.0f} ({MFLOPS_486} MFLOPS at {RATE_HZ:.0f} Hz): "
              f"ratio {ops['ops_per_cycle_median'] / budget:.2f} / {ops['ops_per_cycle_p99'] / budget:.2f} "
              f"/ {ops['ops_per_cycle_worst'] / budget:.2f}")
        bound = ops["ops_per_cycle_bound"]
        sf = ops["safety_filter"]
        print(f"[{prof}] safety filter: {sf['flops_median']:,.0f} / {sf['flops_p99']:,.0f} / {sf['flops_max']:,.0f} flops "
              f"(median / p99 / max), bound {sf['flops_bound']:,.0f}; {sf['interventions']} interventions in {sf['steps']} steps")
        print(f"[{prof}] MPC + planning + safety filter, worst cycle by construction: {bound:,.0f} flops, "
              f"ratio {bound / budget:.2f} (without the filter {ops['ops_per_cycle_bound_without_filter'] / budget:.2f}); "
              f"QP steps stopped at the cap and used: {ops['mpc_inexact_steps']}, fallbacks {ops['mpc_fallback_steps']} "
              f"of {ops['mpc_steps']} (all {ops['uavs_counted']} UAVs)")
        print(f"[{prof}] MPC {ops['mpc_variables']} variables, {ops['mpc_constraints']} rows, nnz(A) {ops['mpc_nnz_a']}, "
              f"{ops['mpc_iterations_median']:.0f}/{ops['mpc_iterations_p99']:.0f} iterations, "
              f"{ops['mpc_refactorisations']} refactorisations")
        for name, t in trk.items():
            print(f"[{prof}] {name}: passed {t['passed']}, formed {t['formed_time_s']} s, "
                  f"RMS {t['rms_error_after_formed_m']:.3f} m, "
                  f"max {t['max_error_after_formed_m']:.3f} m, min obstacle distance {t['min_obstacle_distance_m']}")
    base, new = out["profiles"]["mission"], out["profiles"]["486"]
    out["ratio_486_to_mission"] = {
        "cpu_median": new["cpu_median_ms"] / base["cpu_median_ms"],
        "ops_p99": new["ops"]["ops_per_cycle_p99"] / base["ops"]["ops_per_cycle_p99"],
    }
    print(f"486 profile vs mission (same run): CPU x{out['ratio_486_to_mission']['cpu_median']:.2f}, "
          f"ops x{out['ratio_486_to_mission']['ops_p99']:.2f}")
    res = ROOT / "bench" / "results"
    res.mkdir(exist_ok=True)
    (res / "onboard_footprint.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

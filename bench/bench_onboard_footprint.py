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


def op_counts(overrides: dict[str, Any]) -> dict[str, Any]:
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
    return {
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
        "ops_per_cycle_median": float(np.median(total)), "ops_per_cycle_p99": float(np.percentile(total, 99)),
        # a UAV other than the leader plans twice per re-plan (its lane and lane 0, for single file)
        "ops_per_cycle_worst": float(ref + mpc.max() + 2 * gnn_plan),
        "gnn_flops_per_plan_bound": float(gnn_plan_bound),
        "ops_per_cycle_bound": float(ref + mpc_bound + 2 * gnn_plan_bound),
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
        ops = op_counts({**ov, "solver": "osqp"})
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
        print(f"[{prof}] MPC + planning, worst cycle by construction: {bound:,.0f} flops, ratio {bound / budget:.2f}; "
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

"""Onboard footprint of one UAV of the paper's scenario, against a 486 DX4-100 budget.

1. **Measured** (real processes: ``uavf link`` + ``uavf gcs`` + 4 ``uavf onboard``,
   direct vehicle backend, the paper's obstacle mission file with its map and
   graphs sent from the ground), once per onboard MPC profile (``mission``: the
   mission file's controller.mpc, the baseline of the same run; ``486``:
   ``onboard.process.MPC_PROFILES``): peak RSS of each onboard process
   (``ru_maxrss`` = /proc VmHWM) and thread CPU time per 10 Hz control cycle
   (median, p99).
2. **Operation count per cycle** of the MPC and GNN *as implemented*, counted
   on a fast-time flight of ``paper_obstacles`` (``sitl_scenarios.fastsim``,
   danger mode included) with the QP of UAV 1 instrumented (OSQP's own
   iteration count, rho updates and matrix updates per solve, and the matrices
   handed to ``OSQP.setup``):

   * per OSQP iteration ``4 nnz(L) + 2 nnz(A) + 15 (n + m)`` (one KKT solve,
     one product with A, the vector updates); per termination check (every
     ``check_termination`` iterations) ``4 nnz(A) + 4 nnz(triu P) + 10 (n + m)``;
     ``nnz(L) = nnz(A) + n (n - 1) / 2`` (constraint rows eliminated first, the
     variables' Schur complement dense: the fill of the quasi-definite KKT
     matrix for this structure);
   * a refactorisation (obstacle normals changed -> ``update(Ax=)``, or a rho
     update) ``sum_rows r_j (r_j + 1) + n^3 / 3``;
   * the dense products of ``MpcTracker.step`` as written (free response,
     gradient, speed-row bounds ``big_n @ f_v`` with the dense Kronecker
     matrix, obstacle rows, linearisation, prediction);
   * the safe-mode reference ``2 (H 2d)(N 2d)``;
   * the GNN: ``iterations x 2 x edges`` relaxations plus the own node's
     visibility test ``(nodes + 2) x polygon edges x 10`` per plan, on lane 0's
     actual graph, times the plans UAV 1 made in the flight (its own path only,
     as the onboard process plans), spread over the cycles (mean) and, for the
     worst cycle, one whole plan.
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


def _instrumented_flight(overrides: dict[str, Any]) -> tuple[Any, dict[str, Any], Any]:
    """Fly paper_obstacles in fast time with ``overrides`` of controller.mpc; UAV 1's QP instrumented."""
    import osqp

    from onboard.mpc import MpcTracker
    from sitl_scenarios.fastsim import simulate
    from sitl_scenarios.scenario import load_scenario

    sc = load_scenario(ROOT / "sitl_scenarios" / "paper_obstacles.yaml")
    sc = replace(sc, controller=replace(sc.controller, mpc=replace(sc.controller.mpc, **overrides)))
    trackers: list[Any] = []
    orig_osqp_setup, orig_setup = osqp.OSQP.setup, MpcTracker.setup

    def osqp_setup(self: Any, P: Any, q: Any, A: Any, l: Any, u: Any, **kw: Any) -> Any:  # noqa: E741
        self._bench_pa = (P, A)
        return orig_osqp_setup(self, P, q, A, l, u, **kw)

    def setup(self: Any) -> None:
        orig_setup(self)
        rec: dict[str, list[int]] = {"iters": [], "rho": [], "mat_updates": []}
        pending = [0]
        solver = self._solver
        s_solve, s_update = solver.solve, solver.update

        def update(**kw: Any) -> Any:
            pending[0] += int("Ax" in kw or "Px" in kw)
            return s_update(**kw)

        def solve(*a: Any, **kw: Any) -> Any:
            r = s_solve(*a, **kw)
            rec["iters"].append(int(r.info.iter))
            rec["rho"].append(int(getattr(r.info, "rho_updates", 0)))
            rec["mat_updates"].append(pending[0])
            pending[0] = 0
            return r

        solver.update, solver.solve = update, solve
        self._bench_rec = rec
        trackers.append(self)

    osqp.OSQP.setup, MpcTracker.setup = osqp_setup, setup
    try:
        result = simulate(sc)
    finally:
        osqp.OSQP.setup, MpcTracker.setup = orig_osqp_setup, orig_setup
    return sc, trackers[0]._bench_rec, (trackers[0], result)


def op_counts(overrides: dict[str, Any]) -> dict[str, Any]:
    """Flops per cycle of UAV 1's reference, MPC and GNN as implemented (model: see the docstring)."""
    from onboard.modes import build_map
    from onboard.planners import plan

    sc, rec, (tr, result) = _instrumented_flight(overrides)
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
    refactor = float(np.sum(row_nnz * (row_nnz + 1)) + n**3 / 3)
    sides, n_du, hd, h2d = tr._sides, tr._n_du, h * d, h * 2 * d
    dense = (2 * h2d * 3 * d + 2 * n_du * h2d + 2 * hd * 3 * d + 2 * sides * d + 2 * (h * sides) * hd
             + 2 * hd * 3 * d + 2 * h * sides * d + 2 * hd * n_du)
    ref = 2 * h2d * (n_veh * 2 * d)
    iters = np.array(rec["iters"], dtype=float)
    checks = np.ceil(iters / st.check_termination)
    refac = (np.array(rec["mat_updates"]) > 0).astype(float) + np.array(rec["rho"], dtype=float)
    mpc = dense + iters * per_iter + checks * per_check + refac * refactor
    # the bound by construction: max_iter iterations, their checks, one matrix update and one
    # refactorisation per rho update (at most max_iter // rho_update_interval of them)
    rho_max = st.max_iter // st.rho_update_interval if st.rho_update_interval else None
    mpc_bound = (dense + st.max_iter * per_iter + np.ceil(st.max_iter / st.check_termination) * per_check
                 + (1 + rho_max) * refactor) if rho_max is not None else None
    # GNN on lane 0's graph with every obstacle (the 3 known ones and the pop-up), UAV 1's plans in the flight
    polys = list(sc.obstacle_polygons())
    world = build_map(polys, sc.danger, sc.danger.buffer_m, n_veh)
    g = world.lanes[0].graph
    res = plan(g, [1100.0, 0.0], [2100.0, 0.0], sc.danger.planner)
    poly_edges = sum(len(p.vertices_m) for p in world.lanes[0].planning)
    gnn_plan = res.iterations * 2 * len(g.edges) + (g.n_nodes + 2) * poly_edges * 10
    plans_uav1 = sum(1 for e in result.plan_events if e.uav_index == 0)
    steps = len(iters)
    gnn_mean = gnn_plan * plans_uav1 / max(steps, 1)
    total = ref + mpc + gnn_mean
    return {
        "mpc_settings": {"horizon_steps": h, "polygon_sides": st.polygon_sides, "check_termination": st.check_termination,
                         "max_iter": st.max_iter, "inexact_residual": st.inexact_residual,
                         "rho_update_interval": st.rho_update_interval},
        "mpc_inexact_steps": int(tr.inexact), "mpc_fallback_steps": int(tr.fallbacks),
        "reference_flops": float(ref),
        "mpc_variables": n, "mpc_constraints": m, "mpc_nnz_a": nnz_a, "mpc_nnz_triu_p": nnz_p, "mpc_nnz_l_model": float(nnz_l),
        "mpc_steps": steps,
        "mpc_iterations_median": float(np.median(iters)), "mpc_iterations_p99": float(np.percentile(iters, 99)),
        "mpc_iterations_max": float(iters.max()),
        "mpc_refactorisations": int(refac.sum()), "mpc_rho_updates": int(np.sum(rec["rho"])),
        "mpc_flops_per_iteration": float(per_iter), "mpc_flops_per_check": float(per_check),
        "mpc_flops_per_refactorisation": refactor, "mpc_dense_flops_per_step": float(dense),
        "mpc_flops_median": float(np.median(mpc)), "mpc_flops_p99": float(np.percentile(mpc, 99)), "mpc_flops_max": float(mpc.max()),
        "gnn_graph": repr(g), "gnn_iterations": int(res.iterations), "gnn_flops_per_plan": float(gnn_plan),
        "gnn_plans_uav1": plans_uav1, "gnn_flops_per_cycle_mean": float(gnn_mean),
        "ops_per_cycle_median": float(np.median(total)), "ops_per_cycle_p99": float(np.percentile(total, 99)),
        "ops_per_cycle_worst": float(ref + mpc.max() + gnn_plan),
        # a UAV other than the leader plans twice per re-plan (its lane and lane 0, for single file)
        "ops_per_cycle_bound": float(ref + mpc_bound + 2 * gnn_plan) if mpc_bound is not None else None,
    }


def tracking(overrides: dict[str, Any]) -> dict[str, Any]:
    """What the profile costs in tracking: ``uavf sim``'s metrics of paper_square and paper_obstacles (fast time)."""
    from sitl_scenarios.fastsim import simulate
    from sitl_scenarios.metrics import compute_metrics, evaluate_criteria
    from sitl_scenarios.scenario import load_scenario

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
    from onboard.process import MPC_PROFILES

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
        ops = op_counts(ov)
        trk = tracking(ov)
        out["profiles"][prof] = {
            "mpc_overrides": ov, **meas, "ops": ops, "tracking": trk,
            "ratio_ops_to_budget_median": ops["ops_per_cycle_median"] / budget,
            "ratio_ops_to_budget_p99": ops["ops_per_cycle_p99"] / budget,
            "ratio_ops_to_budget_worst": ops["ops_per_cycle_worst"] / budget,
            "ratio_ops_to_budget_bound": ops["ops_per_cycle_bound"] / budget if ops["ops_per_cycle_bound"] else None,
            "ratio_ops_to_budget_p99_at_1_5_mflops": ops["ops_per_cycle_p99"] / (budget / 2),
        }
        print(f"[{prof}] CPU per cycle median {meas['cpu_median_ms']:.2f} ms, p99 {meas['cpu_p99_ms']:.2f} ms (target 1 ms); "
              f"peak RSS {meas['peak_rss_max_mb']:.1f} MB (target 64 MB)")
        print(f"[{prof}] ops per cycle median {ops['ops_per_cycle_median']:,.0f}, p99 {ops['ops_per_cycle_p99']:,.0f}, "
              f"worst {ops['ops_per_cycle_worst']:,.0f} flops vs {budget:,.0f} ({MFLOPS_486} MFLOPS at {RATE_HZ:.0f} Hz): "
              f"ratio {ops['ops_per_cycle_median'] / budget:.2f} / {ops['ops_per_cycle_p99'] / budget:.2f} / {ops['ops_per_cycle_worst'] / budget:.2f}")
        bound = ops["ops_per_cycle_bound"]
        print(f"[{prof}] worst cycle by construction: " + (f"{bound:,.0f} flops, ratio {bound / budget:.2f}" if bound else
              "unbounded (max_iter without a rho interval)") + f"; QP steps stopped at the cap and used: {ops['mpc_inexact_steps']}, "
              f"fallbacks {ops['mpc_fallback_steps']} of {ops['mpc_steps']}")
        print(f"[{prof}] MPC {ops['mpc_variables']} variables, {ops['mpc_constraints']} rows, nnz(A) {ops['mpc_nnz_a']}, "
              f"{ops['mpc_iterations_median']:.0f}/{ops['mpc_iterations_p99']:.0f} iterations, {ops['mpc_refactorisations']} refactorisations")
        for name, t in trk.items():
            print(f"[{prof}] {name}: passed {t['passed']}, formed {t['formed_time_s']} s, RMS {t['rms_error_after_formed_m']:.3f} m, "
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

"""The 2-D planner against pyvisgraph, and against the previous commit's planner, in one run (issue 13).

On the same random scenes (``sitl_scenarios.scenes.random_scene``; 4 m buffers;
constant obstacle density -- the field grows as sqrt(n / 7) x 1000 m x 600 m --
and the paper-like fixed 1000 m x 600 m field) it times, as CPU time of one
process (``time.process_time``, BLAS limited to one thread):

* **build + query**: ``StaticGraph.build`` + ``plan(graph, start, target)``
  (the default ``gnn`` with its checks) against pyvisgraph's
  ``VisGraph.build`` + ``shortest_path`` (PyPI ``pyvisgraph``, the ``bench``
  extra);
* **re-plan** on a built graph: ``with_endpoints`` + ``gnn_exact`` (what the
  onboard process does per re-plan), and the ``plan`` facade;
* the **build** alone at 7..200 obstacles, with its fitted log-log growth
  exponent (the analogue of the paper's Fig. 16, computation time versus
  number of obstacles).

Each implementation runs in its own worker process (``--worker ROOT``: the
planner code under ``ROOT``; ``--baseline ROOT`` names the previous commit's
checkout, e.g. a ``git worktree``), so the previous code runs side by side in
the same run; scenes are drawn once here and sent to every worker, and the
repetitions are interleaved between workers.  Path lengths are compared:
this code and the previous one must agree bit for bit.

Usage::

    python bench/bench_planner_vs_pyvisgraph.py --baseline /tmp/planbase   # writes bench/results/planning_vs_pyvisgraph.json
    python bench/bench_planner_vs_pyvisgraph.py --quick
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["main"]

COUNTS = [7, 15, 30, 100]
GROWTH_COUNTS = [7, 15, 30, 50, 100, 200]


# ---------------------------------------------------------------- worker side
def _worker(root: str) -> int:
    """Serve timing requests (JSON lines on stdin) with the planner code under ``root`` (or pyvisgraph)."""
    if root != "pyvisgraph":
        sys.path.insert(0, root)
    from onboard.geometry.planar import ConvexPolygon

    if root == "pyvisgraph":
        import pyvisgraph as vg
    else:
        from onboard.planning.gnn import gnn_exact
        from onboard.planning.planners import plan
        from onboard.planning.visibility import StaticGraph

    def cpu(fn: Any, reps: int) -> tuple[float, Any]:
        samples, out = [], None
        for _ in range(reps):
            t0 = time.process_time()
            out = fn()
            samples.append(time.process_time() - t0)
        return statistics.median(samples), out

    def serve(req: dict[str, Any]) -> dict[str, Any]:
        polys = [ConvexPolygon(v) for v in req["polygons_m"]]
        start, target = np.array(req["start_m"]), np.array(req["target_m"])
        reps = int(req["reps"])
        res: dict[str, Any] = {}
        if root == "pyvisgraph":
            pts = [[vg.Point(float(x), float(y)) for x, y in p.vertices_m] for p in polys]
            origin, goal = vg.Point(float(start[0]), float(start[1])), vg.Point(float(target[0]), float(target[1]))

            def total() -> float:
                g = vg.VisGraph()
                g.build(pts, status=False)
                path = g.shortest_path(origin, goal)
                return float(sum(np.hypot(b.x - a.x, b.y - a.y) for a, b in zip(path, path[1:], strict=False)))

            res["total_s"], res["length_m"] = cpu(total, reps)
            return res
        res["total_s"], r = cpu(lambda: plan(StaticGraph.build(polys), start, target), reps)
        res["length_m"] = float(r.length_m)
        if req.get("detail"):
            res["build_s"], g = cpu(lambda: StaticGraph.build(polys), reps)
            res["nodes"], res["edges"] = int(g.n_nodes), int(len(g.edges))
            many = max(reps, 21)
            res["with_endpoints_s"], _ = cpu(lambda: g.with_endpoints(start, target), many)
            res["replan_s"], _ = cpu(lambda: gnn_exact(g.with_endpoints(start, target)), many)
            res["plan_facade_s"], _ = cpu(lambda: plan(g, start, target), many)
        return res

    for line in sys.stdin:
        print(json.dumps(serve(json.loads(line))), flush=True)
    return 0


class _Worker:
    def __init__(self, root: str) -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", root],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=str(ROOT),
        )

    def ask(self, req: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("benchmark worker exited")
        out: dict[str, Any] = json.loads(line)
        return out

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


# ------------------------------------------------------------------ main side
def _scenes(count: int, n_scenes: int, seed: int, constant_density: bool) -> list[dict[str, Any]]:
    sys.path.insert(0, str(ROOT))
    from sitl_scenarios.scenes import random_scene

    rng = np.random.default_rng(seed + count)
    scale = float(np.sqrt(count / 7.0)) if constant_density else 1.0
    out = []
    for _ in range(n_scenes):
        sc = random_scene(rng, count, field_m=(1000.0 * scale, 600.0 * scale), band_m=(200.0 * scale, 400.0 * scale))
        polygons = [p.to_list() for p in sc.buffered]
        out.append({"polygons_m": polygons, "start_m": sc.start_m.tolist(), "target_m": sc.target_m.tolist()})
    return out


def _grid_candidates(bboxes: np.ndarray, p: np.ndarray, q: np.ndarray, cell_m: float, pad_m: float) -> int:
    """(segment, polygon) candidates a uniform grid of ``cell_m`` cells gives: polygons registered in the
    cells their widened boxes cover, gathered over the cells each segment crosses (Amanatides-Woo walk)."""
    lo = bboxes[:, :2].min(axis=0) - pad_m
    cells: dict[tuple[int, int], list[int]] = {}
    for k, (x0, y0, x1, y1) in enumerate(bboxes.tolist()):
        for i in range(int((x0 - pad_m - lo[0]) // cell_m), int((x1 + pad_m - lo[0]) // cell_m) + 1):
            for j in range(int((y0 - pad_m - lo[1]) // cell_m), int((y1 + pad_m - lo[1]) // cell_m) + 1):
                cells.setdefault((i, j), []).append(k)
    total = 0
    for (ax, ay), (bx, by) in zip(((p - lo) / cell_m).tolist(), ((q - lo) / cell_m).tolist(), strict=True):
        i, j, i_end, j_end = int(ax // 1), int(ay // 1), int(bx // 1), int(by // 1)
        dx, dy = bx - ax, by - ay
        si, sj = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
        tx = ((i + (dx > 0)) - ax) / dx if dx else math.inf
        ty = ((j + (dy > 0)) - ay) / dy if dy else math.inf
        ddx, ddy = (abs(1.0 / dx) if dx else math.inf), (abs(1.0 / dy) if dy else math.inf)
        found: set[int] = set(cells.get((i, j), ()))
        for _ in range(abs(i_end - i) + abs(j_end - j)):
            if tx < ty:
                i, tx = i + si, tx + ddx
            else:
                j, ty = j + sj, ty + ddy
            found.update(cells.get((i, j), ()))
        total += len(found)
    return total


def _pruning_counts(seed: int, counts: list[int]) -> list[dict[str, Any]]:
    """Exact tests each candidate generator leaves for the build, constant density (the measurement behind the choice)."""
    sys.path.insert(0, str(ROOT))
    from onboard.geometry.planar import ConvexPolygon
    from onboard.planning.sightlines import PRUNE_PAD_M, HalfPlaneTable, box_candidates, cone_candidates
    from onboard.planning.visibility import StaticGraph

    rows = []
    for count in counts:
        scene = _scenes(count, 1, seed, True)[0]
        polys = [ConvexPolygon(v) for v in scene["polygons_m"]]
        g = StaticGraph.build(polys)
        table = HalfPlaneTable(polys)
        pts = g.nodes_m
        n = len(pts)
        ii, jj = np.triu_indices(n, 1)
        cones = len(cone_candidates(table, pts, pts, np.arange(n))[0])
        boxes = len(box_candidates(table, pts[ii], pts[jj])[0])
        row: dict[str, Any] = {"obstacles": count, "nodes": n, "pairs": len(ii), "all_pairs_polygon_tests": len(ii) * len(polys),
                               "box_candidates": boxes, "cone_candidates": cones}
        for cell in (50.0, 150.0):
            row[f"grid_{cell:.0f}m_candidates"] = _grid_candidates(table.bboxes_m, pts[ii], pts[jj], cell, PRUNE_PAD_M)
        rows.append(row)
        print("  " + ", ".join(f"{k} {v}" for k, v in row.items()), flush=True)
    return rows


def _git_head(root: Path) -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True).stdout.strip()


def _slope(ns: list[int], ts: list[float]) -> float:
    return float(np.polyfit(np.log(np.asarray(ns, float)), np.log(np.asarray(ts, float)), 1)[0])


def _compare(
    workers: dict[str, _Worker], counts: list[int], n_scenes: int, reps: int, seed: int, cd: bool
) -> list[dict[str, Any]]:
    rows = []
    for count in counts:
        per: dict[str, list[dict[str, Any]]] = {name: [] for name in workers}
        for scene in _scenes(count, n_scenes, seed, cd):
            for name, w in workers.items():  # interleaved: one scene through every implementation
                r = 1 if (name == "pyvisgraph" and count >= 100) else reps
                per[name].append(w.ask({**scene, "reps": r, "detail": name != "pyvisgraph"}))
        row: dict[str, Any] = {"obstacles": count, "scenes": n_scenes}
        for name, results in per.items():
            row[name] = {k: statistics.median([x[k] for x in results]) for k in results[0] if k != "length_m"}
            row[name]["lengths_m"] = [x["length_m"] for x in results]
        if "pyvisgraph" in per:
            ratios = [p["total_s"] / t["total_s"] for p, t in zip(per["pyvisgraph"], per["this"], strict=True)]
            row["pyvisgraph_over_this"] = statistics.median([p["total_s"] for p in per["pyvisgraph"]]) / row["this"]["total_s"]
            row["pyvisgraph_over_this_min_scene"] = min(ratios)
            lt, lp = row["this"]["lengths_m"], row["pyvisgraph"]["lengths_m"]
            row["lengths_agree_with_pyvisgraph"] = sum(abs(a - b) <= 1e-6 * max(1.0, a) for a, b in zip(lt, lp, strict=True))
        if "previous" in per:
            row["previous_over_this"] = row["previous"]["total_s"] / row["this"]["total_s"]
            row["lengths_identical_to_previous"] = row["this"]["lengths_m"] == row["previous"]["lengths_m"]
        rows.append(row)
        line = f"  n={count:4d} this {1e3 * row['this']['total_s']:8.2f} ms"
        if "previous" in row:
            line += f"  previous {1e3 * row['previous']['total_s']:8.2f} ms (x{row['previous_over_this']:.1f})"
        if "pyvisgraph" in row:
            line += f"  pyvisgraph {1e3 * row['pyvisgraph']['total_s']:9.1f} ms (x{row['pyvisgraph_over_this']:.1f})"
        line += f"  replan {1e3 * row['this']['replan_s']:.3f} ms"
        if "previous" in row:
            line += f" (previous {1e3 * row['previous']['replan_s']:.3f} ms)"
        print(line, flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; returns the process exit status."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 scenes per count, fewer repetitions")
    ap.add_argument("--baseline", type=Path, help="checkout of the previous commit (its planner is timed side by side)")
    ap.add_argument("--seed", type=int, default=20261216)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "planning_vs_pyvisgraph.json")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return _worker(args.worker)
    n_scenes, reps = (2, 3) if args.quick else (5, 5)
    workers = {"this": _Worker(str(ROOT))}
    if args.baseline:
        workers["previous"] = _Worker(str(args.baseline.resolve()))
    workers["pyvisgraph"] = _Worker("pyvisgraph")
    result: dict[str, Any] = {
        "quick": args.quick,
        "seed": args.seed,
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                    "python": platform.python_version(), "numpy": np.__version__,
                    "load_average_at_start": list(os.getloadavg())},
        "timer": "time.process_time (CPU time of each worker process), BLAS one thread; median over repetitions, then scenes",
        "baseline": str(args.baseline) if args.baseline else None,
        "baseline_commit": _git_head(args.baseline) if args.baseline else None,
        "this_commit": _git_head(ROOT),
    }
    try:
        for key, cd in (("constant_density", True), ("fixed_field", False)):
            print(f"build + query, {key.replace('_', ' ')}: {n_scenes} scenes x {reps} reps", flush=True)
            result[key] = _compare(workers, COUNTS, n_scenes, reps, args.seed, cd)
        growth_workers = {k: v for k, v in workers.items() if k != "pyvisgraph"}
        for key, cd in (("growth_constant_density", True), ("growth_fixed_field", False)):
            print(f"build growth, {key[7:].replace('_', ' ')}", flush=True)
            rows = _compare(growth_workers, GROWTH_COUNTS, max(2, n_scenes // 2), 3, args.seed + 1, cd)
            result[key] = {
                "rows": rows,
                "build_exponent": {k: _slope(GROWTH_COUNTS, [r[k]["build_s"] for r in rows]) for k in growth_workers},
                "replan_exponent": {k: _slope(GROWTH_COUNTS, [r[k]["replan_s"] for r in rows]) for k in growth_workers},
            }
            print("  build growth exponent: " + ", ".join(f"{k} {v:.2f}" for k, v in result[key]["build_exponent"].items()))
        print("candidate (pair, polygon) tests left by each pruning, constant density", flush=True)
        result["pruning_candidates"] = _pruning_counts(args.seed + 2, [7, 30] if args.quick else [7, 30, 100])
    finally:
        for w in workers.values():
            w.close()
    result["load_average_at_end"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

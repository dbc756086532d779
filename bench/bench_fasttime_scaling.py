"""Where fast time goes as the fleet grows (issue 13 item 1: profile first, at N = 4, 16 and 32).

``uavf sim``'s whole stack (autonomy cores, ground core, link model) flies an N-UAV line abreast (a square at
N = 4) from scattered starts for ``--duration`` s under cProfile; the internal time of every function is summed
by the part of the stack it belongs to (the MPC, the safety filter, the safe-mode references, the danger-mode
logic, the rest of the autonomy core, the link and ground station, the vehicle models, numpy/other).  Per part:
CPU seconds per simulated second, per UAV, and the log-log growth exponent over N; the baseline is the same
run's total (shares sum to 1).  Profiling slows everything alike, so the shares, not the absolute times, are the
result; the real-time factor without the profiler is measured in the same run.

    python bench/bench_fasttime_scaling.py [--uavs 4 8 16 32] [--duration 20]

Writes bench/results/fasttime_scaling.json.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import platform
import pstats
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.mission.schema import parse_scenario  # noqa: E402
from sitl_scenarios.fasttime.simulator import simulate  # noqa: E402
from sitl_scenarios.results.planner_stats import growth_exponent  # noqa: E402

#: Parts of the stack, matched in this order against a function's file path.
PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("mpc", ("onboard/control/mpc.py", "daqp", "osqp")),
    ("safety filter", ("onboard/control/safety.py",)),
    ("safe-mode references", ("onboard/control/reference.py", "onboard/control/lqr.py", "onboard/model/")),
    ("danger-mode logic", ("onboard/danger/", "onboard/planning/", "onboard/geometry/")),
    ("autonomy core", ("onboard/core/",)),
    ("link and ground", ("onboard/link/", "groundstation/", "sitl_scenarios/fasttime/link.py")),
    ("vehicle models", ("sitl_scenarios/fasttime/vehicles.py", "sitl_scenarios/fasttime/fixedwing.py")),
    ("simulator loop", ("sitl_scenarios/fasttime/simulator.py",)),
)


def fleet_doc(n: int, duration_s: float) -> dict[str, Any]:
    """N UAVs from scattered starts (seeded by N), forming a line abreast heading east (a square at N = 4)."""
    rng = np.random.default_rng(n)
    half = 40.0 * max(1.0, n ** 0.5)
    vehicles = [{"id": i + 1, "position_m": [float(rng.uniform(-half, half)), float(rng.uniform(-half, half))],
                 "velocity_m_s": [25.0, 0.0]} for i in range(n)]
    return {"name": f"line-{n}", "duration_s": duration_s, "vehicles": vehicles,
            "formation": {"shape": "line_abreast" if n != 4 else "square", "spacing_m": 20.0, "course_deg": 90.0,
                          "speed_m_s": 25.0}}


def part_of(filename: str) -> str:
    f = filename.replace("\\", "/")
    for name, keys in PARTS:
        if any(k in f for k in keys):
            return name
    return "numpy and other"


def profile(n: int, duration_s: float) -> dict[str, Any]:
    sc = parse_scenario(fleet_doc(n, duration_s), "<bench>")
    t0 = time.process_time()
    plain = simulate(sc)
    cpu_plain = time.process_time() - t0
    prof = cProfile.Profile()
    prof.enable()
    simulate(sc)
    prof.disable()
    st = pstats.Stats(prof)
    parts: dict[str, float] = {name: 0.0 for name, _ in PARTS}
    parts["numpy and other"] = 0.0
    for (filename, _line, _fn), (_cc, _nc, tottime, _ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        parts[part_of(filename)] += tottime
    total = sum(parts.values())
    flown = float(plain.t_s[-1])
    return {"uavs": n, "simulated_s": flown, "cpu_s_unprofiled": cpu_plain,
            "real_time_factor_cpu": flown / max(cpu_plain, 1e-9), "profiled_total_s": total,
            "mpc_fallbacks": int((~plain.mpc_solved).sum()),
            "share": {k: v / total for k, v in parts.items()},
            "cpu_s_per_sim_s_per_uav": {k: v / total * cpu_plain / flown / n for k, v in parts.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--uavs", type=int, nargs="+", default=[4, 8, 16, 32])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per fleet size")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "fasttime_scaling.json")
    args = ap.parse_args(argv)
    rows = []
    for n in args.uavs:
        r = profile(n, args.duration)
        rows.append(r)
        shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in sorted(r["share"].items(), key=lambda kv: -kv[1]) if v >= 0.02)
        print(f"N={n:3d}: {r['real_time_factor_cpu']:6.1f}x real time (CPU, unprofiled); {shares}", flush=True)
    ns = [r["uavs"] for r in rows]
    exps = {"total": growth_exponent(ns, [r["cpu_s_unprofiled"] for r in rows])}
    for k in rows[0]["share"]:
        ys = [r["share"][k] * r["cpu_s_unprofiled"] for r in rows]
        if min(ys) > 0:
            exps[k] = growth_exponent(ns, ys)
    print("growth exponents of CPU time over N (log-log): " + ", ".join(f"{k} {v:.2f}" for k, v in exps.items()))
    out = {"benchmark": "fasttime_scaling", "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
           "machine": f"{platform.platform()}, Python {platform.python_version()}",
           "timer": "time.process_time (CPU of this process); shares from cProfile internal times",
           "duration_s": args.duration, "rows": rows, "growth_exponent_loglog": exps,
           "target": {"real_time_factor_n16": 50.0, "real_time_factor_n32": 20.0, "exponent_max": 1.15}}
    args.out.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

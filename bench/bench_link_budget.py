"""Link budget in steady formation flight, measured through the simulated 115.2 kb/s links, and analytic at 32 UAVs.

Starts ``uavf link`` + ``uavf gcs`` + N ``uavf onboard`` processes (direct
vehicle backend) with the UAVs already in a 20 m line abreast at 25 m/s
(``--uavs``, default 8), flies ``--duration`` seconds, and counts the frames in
the ground station's tlogs by message type and direction over the steady part
(3 s after the start to the end).  Baseline (same run): the analytic budget of
docs/groundlink.md section 6 (:func:`onboard.link.budget.steady_budget`) for
each link from the relay policy's classes (formation neighbours every period,
the rest at 2 Hz), computed from encoded frame sizes.  Also printed: the
analytic budget at 32 UAVs (2-D and 3-D) and the full-rate float relay of the
design before, for comparison.  Target (issue 13): <= 50 % of 11,520 B/s on
each link and direction, at N = 8 measured and at N = 32 analytically.

Usage: ``python bench/bench_link_budget.py [--uavs N] [--duration S]``; writes
``bench/results/link_budget.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from onboard.link.budget import LINK_CAPACITY_B_S, steady_budget
from sitl_scenarios.process_run import ProcessRun, read_tlog
from sitl_scenarios.results.linkbudget import analytic, mission_doc, relay_classes


def measure(n: int, duration_s: float) -> dict[str, Any]:
    ids = list(range(1, n + 1))
    with tempfile.TemporaryDirectory() as tmp:
        wd = Path(tmp)
        (wd / "mission.yaml").write_text(yaml.safe_dump(mission_doc(n)))
        run = ProcessRun(wd, wd / "mission.yaml", ids, duration_s=duration_s)
        try:
            run.start()
            run.wait(duration_s + 90.0)
        finally:
            relay = run.stop()
        gcs = run.gcs_metrics()
        t_start = gcs["t_start_s"]
        per_link: dict[str, dict[str, dict[str, float]]] = {}
        frames_per_s: dict[str, float] = {}
        relayed_hz: dict[str, dict[str, float]] = {}
        for sid in ids:
            frames = read_tlog(wd / f"gcs_link{sid}.tlog")
            t0 = frames[0][0]
            lo = t0 + t_start + 3.0
            hi = max(ts for ts, _ in frames)
            by: dict[str, dict[str, float]] = {"ground_to_uav": defaultdict(float), "uav_to_ground": defaultdict(float)}
            n_frames = 0
            per_src: dict[int, int] = defaultdict(int)
            for ts, m in frames:
                if lo <= ts <= hi:
                    d = "ground_to_uav" if m.get_srcSystem() == 255 else "uav_to_ground"
                    by[d][m.get_type()] += len(m.get_msgbuf())
                    if d == "ground_to_uav" and m.get_type().startswith("UAVF_STATE"):
                        n_frames += 1
                        for s in _sources(m):
                            per_src[s] += 1
            span = hi - lo
            per_link[str(sid)] = {d: {k: v / span for k, v in sorted(by[d].items())} for d in by}
            frames_per_s[str(sid)] = n_frames / span
            relayed_hz[str(sid)] = {str(s): c / span for s, c in sorted(per_src.items())}
    return {"per_link_b_s_by_type": per_link, "state_frames_per_s": frames_per_s, "relayed_states_hz": relayed_hz,
            "relay_counters": gcs.get("relay"), "relay_process": relay.get("links", []), "span_s": duration_s - 3.0}


def _sources(m: Any) -> list[int]:
    from onboard.link.batch import expand

    return [int(s.source_system) for s in expand([m]) if s.get_type() == "UAVF_STATE_ENU"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=8, help="UAVs flown as real processes [8]")
    ap.add_argument("--duration", type=float, default=20.0, help="flight time, s [20]")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "link_budget.json")
    args = ap.parse_args()
    meas = measure(args.uavs, args.duration)
    classes = relay_classes(args.uavs)
    base = {}
    for sid in meas["per_link_b_s_by_type"]:
        k = classes[int(sid)]
        b = steady_budget(k, args.uavs - 1 - k)
        base[sid] = {"ground_to_uav": b.ground_to_uav_b_s, "uav_to_ground": b.uav_to_ground_b_s}
    totals = {d: {s: sum(v[d].values()) for s, v in meas["per_link_b_s_by_type"].items()}
              for d in ("ground_to_uav", "uav_to_ground")}
    ratio = {d: float(np.median([totals[d][s] / base[s][d] for s in base])) for d in totals}
    out = {
        "benchmark": "link_budget",
        "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "machine": platform.platform(),
        "uavs": args.uavs,
        "duration_s": args.duration,
        "capacity_b_s": LINK_CAPACITY_B_S,
        **meas,
        "total_b_s": totals,
        "max_total_b_s": {d: max(v.values()) for d, v in totals.items()},
        "fraction_of_capacity_max": {d: max(v.values()) / LINK_CAPACITY_B_S for d, v in totals.items()},
        "baseline_analytic_b_s": base,
        "ratio_measured_to_analytic_median": ratio,
        "analytic": {"n8": analytic(8), "n16": analytic(16), "n32": analytic(32), "n32_3d": analytic(32, 3)},
        "target_met": all(max(v.values()) <= 0.5 * LINK_CAPACITY_B_S for v in totals.values()),
    }
    for d, name in (("ground_to_uav", "ground->UAV"), ("uav_to_ground", "UAV->ground")):
        worst = max(totals[d].values())
        print(f"{name}: worst link {worst:.0f} B/s ({100 * worst / LINK_CAPACITY_B_S:.1f} % of 11,520), median ratio "
              f"measured/analytic {ratio[d]:.3f}")
        for k, v in meas["per_link_b_s_by_type"]["1"][d].items():
            print(f"    UAV 1: {k:22s} {v:8.1f} B/s")
    print(f"state frames per second ground->UAV, per link: {meas['state_frames_per_s']}")
    for key, a in out["analytic"].items():
        print(f"analytic {key}: ground->UAV {a['need']['ground_to_uav_b_s']:.0f} B/s "
              f"({100 * a['need']['ground_to_uav_fraction']:.1f} %), UAV->ground {a['need']['uav_to_ground_b_s']:.0f} B/s "
              f"({100 * a['need']['uav_to_ground_fraction']:.1f} %); full-rate float relay before "
              f"{100 * a['full_rate_float_before']['ground_to_uav_fraction']:.1f} %, full-rate quantised "
              f"{100 * a['full_rate_quantised']['ground_to_uav_fraction']:.1f} %")
    args.out.parent.mkdir(exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

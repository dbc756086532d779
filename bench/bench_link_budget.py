"""Link budget of 4 UAVs in steady formation flight, measured through the simulated 115.2 kb/s links.

Starts ``uavf link`` + ``uavf gcs`` + 4 ``uavf onboard`` processes (direct
vehicle backend) with the UAVs already in the 20 m square at 25 m/s, flies
``--duration`` seconds, and counts the frames in the ground station's tlogs
by message type and direction over the steady part (after 3 s).  Baseline
(same run): the analytic budget of docs/groundlink.md section 6 computed from
the encoded sizes of the same frames (10 Hz own state up, 3 x 10 Hz relayed
states down, 1 Hz heartbeat/timesync/link status).  Target: <= 50 % of
11,520 B/s on each link and direction.

Usage: ``python bench/bench_link_budget.py [--duration S]``; writes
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

import numpy as np

from sitl_scenarios.process_run import ProcessRun, read_tlog

CAPACITY_B_S = 11_520.0
MISSION = """\
name: steady_square
description: 4 UAVs already in the 20 m square at 25 m/s (link budget benchmark)
duration_s: 60.0
vehicles:
  - {id: 1, position_m: [10.0, 10.0], velocity_m_s: [25.0, 0.0]}
  - {id: 2, position_m: [10.0, -10.0], velocity_m_s: [25.0, 0.0]}
  - {id: 3, position_m: [-10.0, -10.0], velocity_m_s: [25.0, 0.0]}
  - {id: 4, position_m: [-10.0, 10.0], velocity_m_s: [25.0, 0.0]}
formation: {shape: square, spacing_m: 20.0, course_deg: 90.0, speed_m_s: 25.0}
limits: {speed_min_m_s: 17.9, speed_max_m_s: 35.7, accel_max_m_s2: 4.9}
controller: {dt_s: 0.1, mpc: {horizon_steps: 20}}
"""


def analytic_b_s() -> dict[str, float]:
    """Docs section 6 budget from encoded signed frame sizes (62 B 2-D state with acceleration, 34 B heartbeat, ...)."""
    from onboard.link.codec import MavCodec
    from onboard.link.keys import SigningKey

    c = MavCodec(1, 191, SigningKey(bytes(32)))
    state = len(c.encode(c.mav.uavf_state_enu_encode(1, 1, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.01, 0.02, 0.0)))
    hb = len(c.encode(c.mav.heartbeat_encode(18, 8, 0, 0, 4)))
    ts = len(c.encode(c.mav.timesync_encode(0, 123456789)))
    st = len(c.encode(c.mav.uavf_link_status_encode(1, 1, 0, 0, 0, 1)))
    return {"up": 30 * state + hb + ts, "down": 10 * state + hb + st}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=20.0, help="flight time, s")
    args = ap.parse_args()
    ids = [1, 2, 3, 4]
    with tempfile.TemporaryDirectory() as tmp:
        wd = Path(tmp)
        (wd / "mission.yaml").write_text(MISSION)
        run = ProcessRun(wd, wd / "mission.yaml", ids, duration_s=args.duration)
        try:
            run.start()
            run.wait(args.duration + 60.0)
        finally:
            relay = run.stop()
        t_start = run.gcs_metrics()["t_start_s"]
        per_link: dict[str, dict[str, dict[str, float]]] = {}
        for sid in ids:
            frames = read_tlog(wd / f"gcs_link{sid}.tlog")
            t0 = frames[0][0]
            lo = t0 + t_start + 3.0
            hi = max(ts for ts, _ in frames)
            by: dict[str, dict[str, float]] = {"up": defaultdict(float), "down": defaultdict(float)}
            for ts, m in frames:
                if lo <= ts <= hi:
                    d = "up" if m.get_srcSystem() == 255 else "down"
                    by[d][m.get_type()] += len(m.get_msgbuf())
            per_link[str(sid)] = {d: {k: v / (hi - lo) for k, v in sorted(by[d].items())} for d in by}
    base = analytic_b_s()
    totals = {d: [sum(per_link[s][d].values()) for s in per_link] for d in ("up", "down")}
    out = {
        "benchmark": "link_budget",
        "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "machine": platform.platform(),
        "duration_s": args.duration,
        "capacity_b_s": CAPACITY_B_S,
        "per_link_b_s_by_type": per_link,
        "median_total_b_s": {d: float(np.median(v)) for d, v in totals.items()},
        "max_total_b_s": {d: float(np.max(v)) for d, v in totals.items()},
        "fraction_of_capacity_max": {d: float(np.max(v)) / CAPACITY_B_S for d, v in totals.items()},
        "baseline_analytic_b_s": base,
        "ratio_measured_to_analytic": {d: float(np.median(totals[d])) / base[d] for d in base},
        "relay": relay.get("links", []),
        "target_met": all(float(np.max(v)) <= 0.5 * CAPACITY_B_S for v in totals.values()),
    }
    for d in ("up", "down"):
        name = "ground->UAV" if d == "up" else "UAV->ground"
        print(f"{name}: median {out['median_total_b_s'][d]:.0f} B/s per link "
              f"({100 * out['median_total_b_s'][d] / CAPACITY_B_S:.1f} % of 11,520), analytic {base[d]} B/s, "
              f"ratio {out['ratio_measured_to_analytic'][d]:.3f}")
        for k, v in per_link["1"][d].items():
            print(f"    {k:22s} {v:8.1f} B/s")
    res = Path(__file__).resolve().parent / "results"
    res.mkdir(exist_ok=True)
    (res / "link_budget.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

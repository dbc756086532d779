"""Relay by need against the full-rate relay in fast time: formation error, extrapolation error, link use (issue 13).

For each fleet size N (``--uavs``, default 8 16 32): N UAVs form a 20 m line
abreast at 25 m/s from their slots displaced by up to 40 m along track and 6 m
across (seeded), in ``uavf sim``'s whole stack over the 115.2 kb/s link model,
twice in one run:

* ``full``: the relay of the design before, the baseline: every state to every
  UAV, float ``UAVF_STATE_BATCH`` frames;
* ``need``: the ground's default: quantised ``UAVF_STATE_PACK`` frames, formation
  neighbours and conflict partners every state, the rest at 2 Hz or when their
  extrapolation drifts (``onboard/link/relay.py``).

Reported per run: the RMS formation error after forming (``sitl_scenarios.metrics``)
and its ratio need / full (target <= 1.10); the extrapolation error of the
neighbour states every core decided on (its ``fleet_state`` rows against the
true vehicle states of the same instant), by relay class (formation neighbour /
the rest; after forming, and over the whole flight from t = 1 s): median, p99, max of position (m) and
velocity (m/s) error; the
ground -> UAV link use after forming (busiest link, B/s and fraction of 11,520).

Usage: ``python bench/bench_relay.py [--uavs 8 16 32] [--duration S]``; writes
``bench/results/relay.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sitl_scenarios.fasttime.simulator as simulator  # noqa: E402
from groundstation.core import GroundCore  # noqa: E402
from onboard.core.autonomy import AutonomyCore  # noqa: E402
from onboard.link.budget import LINK_CAPACITY_B_S  # noqa: E402
from onboard.link.relay import RelaySettings  # noqa: E402
from onboard.link.scheduler import SchedulerSettings  # noqa: E402
from onboard.mission.schema import Scenario, parse_scenario  # noqa: E402
from sitl_scenarios.metrics import compute_metrics  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def scenario(n: int, duration_s: float, seed: int = 0) -> Scenario:
    rng = np.random.default_rng(seed)
    vehicles = []
    for i in range(n):
        y = 20.0 * ((n - 1) / 2 - i) + float(rng.uniform(-6, 6))  # near slot i (the i-th to the right, south)
        vehicles.append({"id": i + 1, "position_m": [float(rng.uniform(-40, 40)), y], "velocity_m_s": [25.0, 0.0]})
    doc = {"name": f"line_{n}", "duration_s": duration_s, "vehicles": vehicles,
           "formation": {"shape": "line_abreast", "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
           "limits": {"speed_min_m_s": 17.9, "speed_max_m_s": 35.7, "accel_max_m_s2": 4.9},
           "controller": {"dt_s": 0.1, "mpc": {"horizon_steps": 20}}}
    return parse_scenario(doc, "<bench_relay>")


#: The two relays compared: (relay settings, the ground links' scheduler; None: the ground's default).
MODES: dict[str, tuple[RelaySettings, SchedulerSettings | None]] = {
    "full": (RelaySettings(mode="full", align_clocks=False), SchedulerSettings()),  # every state, float batches: as before
    "need": (RelaySettings(), None),
}


def fly(sc: Scenario, mode: str, modes: dict[str, tuple[RelaySettings, SchedulerSettings | None]] = MODES) -> dict[str, Any]:
    records: list[tuple[int, float, np.ndarray]] = []
    grounds: list[GroundCore] = []
    cores: list[AutonomyCore] = []

    class Core(AutonomyCore):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            cores.append(self)

        def fleet_state(self, own: Any, t_s: float) -> Any:
            f = super().fleet_state(own, t_s)
            if f is not None:
                records.append((self.system_id, t_s, f.copy()))
            return f

    class Ground(GroundCore):
        def __init__(self, *a: Any, **k: Any) -> None:
            relay, sched = modes[mode]
            k["relay"] = relay
            if k.get("scheduler") is None and sched is not None:
                k["scheduler"] = sched
            super().__init__(*a, **k)
            grounds.append(self)

    trace: dict[int, dict[str, Any]] = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simulator, "AutonomyCore", Core)
        mp.setattr(simulator, "GroundCore", Ground)
        t0 = time.perf_counter()
        res = simulator.simulate(sc, trace=trace)
        wall = time.perf_counter() - t0
    m = compute_metrics(sc, res)
    ground = grounds[0]
    starts = [c.t_start_s for c in cores if c.t_start_s is not None]
    return {"result": res, "metrics": m, "records": records, "ground": ground, "trace": trace, "wall_s": wall,
            "start_skew_s": max(starts) - min(starts)}


def extrapolation_errors(sc: Scenario, run: dict[str, Any]) -> dict[str, Any]:
    """Position/velocity error of every neighbour row the cores decided on, by relay class."""
    res, ground = run["result"], run["ground"]
    ids = [v.id for v in sc.vehicles]
    dim, dt = sc.dimension, sc.controller.dt_s
    pos, vel = res.position_m, res.velocity_m_s
    # mission time -> sample: the own row of a record is the vehicle's state at that sample, exactly (a record
    # from the middle of the flight: while the vehicles wait paused, one position matches many samples)
    sid, t, f = run["records"][len(run["records"]) // 2]
    i = ids.index(sid)
    k_of = [k for k in range(len(res.t_s)) if np.array_equal(pos[k, i], f[i, :dim])]
    off = k_of[0] - int(round(t / dt)) if len(k_of) == 1 else 0
    classes = ("neighbour", "other", "neighbour_whole_flight", "other_whole_flight")
    err: dict[str, dict[str, list[float]]] = {c: {"position_m": [], "velocity_m_s": []} for c in classes}
    formed = run["metrics"]["formation"].get("formed_time_s") or 0.0
    for sid, t, f in run["records"]:
        k = int(round(t / dt)) + off
        if not 0 <= k < len(res.t_s) or res.t_s[k] < 1.0:
            continue  # the first second: the states of mission time 0 (taken before the start) stand for the first cycles
        i = ids.index(sid)
        nb = ground.relay.neighbours[sid]
        for j, src in enumerate(ids):
            if j == i:
                continue
            c = "neighbour" if src in nb else "other"
            ep, ev = float(np.linalg.norm(f[j, :dim] - pos[k, j])), float(np.linalg.norm(f[j, dim:] - vel[k, j]))
            for cc in ((c, c + "_whole_flight") if res.t_s[k] >= formed else (c + "_whole_flight",)):
                err[cc]["position_m"].append(ep)
                err[cc]["velocity_m_s"].append(ev)
    out: dict[str, Any] = {"aligned": len(k_of) == 1, "sample_offset": off, "after_formed_s": formed}
    for c, d in err.items():
        out[c] = {q: ({"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(np.max(v)),
                       "samples": len(v)} if v else None) for q, v in d.items()}
    return out


def link_use(sc: Scenario, run: dict[str, Any]) -> dict[str, Any]:
    """Ground -> UAV and UAV -> ground B/s on every link after forming (fast time: the trace's bytes)."""
    res = run["result"]
    formed = run["metrics"]["formation"].get("formed_time_s") or 0.0
    lo = res.startup_s + formed
    hi = res.startup_s + float(res.t_s[-1])
    down, up = {}, {}
    for uid, tr in run["trace"].items():
        down[uid] = sum(len(b) for t, b in tr["rx"] if lo <= t <= hi) / (hi - lo)
        up[uid] = sum(len(b) for t, b in tr["tx"] if lo <= t <= hi) / (hi - lo)
    return {"window_s": [lo, hi], "ground_to_uav_max_b_s": max(down.values()), "uav_to_ground_max_b_s": max(up.values()),
            "ground_to_uav_max_fraction": max(down.values()) / LINK_CAPACITY_B_S,
            "uav_to_ground_max_fraction": max(up.values()) / LINK_CAPACITY_B_S,
            "ground_to_uav_median_b_s": float(np.median(list(down.values())))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--duration", type=float, default=60.0, help="flight time, s [60]")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "relay.json")
    args = ap.parse_args()
    rows = []
    for n in args.uavs:
        sc = scenario(n, args.duration)
        row: dict[str, Any] = {"uavs": n}
        for mode in ("full", "need"):
            run = fly(sc, mode)
            f = run["metrics"]["formation"]
            row[mode] = {"formed_time_s": f.get("formed_time_s"), "rms_error_after_formed_m": f.get("rms_error_after_formed_m"),
                         "fallbacks": int((~run["result"].mpc_solved).sum()), "wall_s": run["wall_s"],
                         "min_separation_m": run["metrics"]["separation"]["min_m"],
                         "extrapolation": extrapolation_errors(sc, run), "link": link_use(sc, run),
                         "relay_counters": run["ground"].relay.counters.as_dict()}
            print(f"N={n} {mode}: formed {f.get('formed_time_s')} s, RMS after forming {f.get('rms_error_after_formed_m')} m, "
                  f"min separation {row[mode]['min_separation_m']:.1f} m, busiest ground->UAV link "
                  f"{row[mode]['link']['ground_to_uav_max_b_s']:.0f} B/s "
                  f"({100 * row[mode]['link']['ground_to_uav_max_fraction']:.1f} %), wall {run['wall_s']:.1f} s", flush=True)
            for c in ("neighbour", "other", "neighbour_whole_flight", "other_whole_flight"):
                e = row[mode]["extrapolation"][c]
                if e["position_m"]:
                    print(f"    {c:22s}: position error median {e['position_m']['median']:.4f} / p99 "
                          f"{e['position_m']['p99']:.4f} "
                          f"/ max {e['position_m']['max']:.4f} m; velocity median {e['velocity_m_s']['median']:.4f} / p99 "
                          f"{e['velocity_m_s']['p99']:.4f} / max {e['velocity_m_s']['max']:.4f} m/s", flush=True)
        a, b = row["full"]["rms_error_after_formed_m"], row["need"]["rms_error_after_formed_m"]
        row["rms_ratio_need_over_full"] = (b / a) if a and b is not None else None
        print(f"N={n}: RMS formation error need / full = {row['rms_ratio_need_over_full']}", flush=True)
        rows.append(row)
    doc = {"benchmark": "bench_relay", "date": time.strftime("%Y-%m-%d %H:%M:%S"),
           "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                       "loadavg_1min": os.getloadavg()[0]},
           "duration_s": args.duration, "results": rows,
           "target_met": all(r["rms_ratio_need_over_full"] is not None and r["rms_ratio_need_over_full"] <= 1.10 for r in rows)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

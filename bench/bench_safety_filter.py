"""CPU of the safety filter's step near walls (issue 11's searched escape), per control step of one fixed wing.

Two flights of one fixed-wing UAV (the default limits: 17.9-35.7 m/s, 4.9 m/s^2) under a zero nominal command,
each with the filter as configured for the mission profile (``SafetySettings()``: the searched escape on) and, in
the same run, the baseline: the same flight with ``searched_escape=False`` (the fixed escapes only):

* ``wall``: 30 m/s at 28.6 deg off the normal of a long wall 300 m ahead (400 steps);
* ``box``: 30 m/s from the centre of a closed 360 m square room (spiral escapes on, 600 steps): the turn circle at
  cruise does not fit, so the filter searches an escape most steps.

Reported per flight and setting: the median, p99 and largest step time (ms) and the mean, over ``--repeats``
alternating runs (the medians of each statistic), and the ratio searched / baseline of the mean.  A step is one
:meth:`SafetyFilter.step`; the 10 Hz control period is 100 ms (the 486 profile keeps the searched escape off:
docs/safety.md).

Usage: ``python bench/bench_safety_filter.py [--repeats 3]``; writes ``bench/results/safety_filter.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.control.mpc import VehicleLimits  # noqa: E402
from onboard.control.safety import SafetyFilter, SafetySettings  # noqa: E402
from onboard.geometry.planar import ConvexPolygon, buffer_polygon  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DT_S = 0.1
LIMITS = VehicleLimits()


def _room(half_m: float, thick_m: float = 20.0) -> tuple[ConvexPolygon, ...]:
    h, t = half_m, thick_m
    walls = [[[-h - t, -h - t], [h + t, -h - t], [h + t, -h], [-h - t, -h]],
             [[-h - t, h], [h + t, h], [h + t, h + t], [-h - t, h + t]],
             [[-h - t, -h], [-h, -h], [-h, h], [-h - t, h]],
             [[h, -h], [h + t, -h], [h + t, h], [h, h]]]
    return tuple(buffer_polygon(ConvexPolygon(np.array(w)), 4.0) for w in walls)


def _fly(keep: tuple[ConvexPolygon, ...], p: np.ndarray, v: np.ndarray, steps: int,
         settings: SafetySettings) -> np.ndarray:
    """Step times, ms."""
    f = SafetyFilter(0, 2, DT_S, LIMITS, settings)
    out = np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        u = f.step(np.r_[p, v][None, :], np.zeros(2), keep_out=keep).accel_m_s2
        out[k] = (time.perf_counter() - t0) * 1e3
        p, v = p + v * DT_S + 0.5 * DT_S * DT_S * u, v + u * DT_S
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="alternating runs per flight and setting [3]")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "safety_filter.json", help="JSON output")
    args = ap.parse_args()
    wall = buffer_polygon(ConvexPolygon(np.array([[-2000.0, 300.0], [2000.0, 300.0], [2000.0, 320.0],
                                                  [-2000.0, 320.0]])), 4.0)
    h = 0.5
    flights: dict[str, tuple[tuple[ConvexPolygon, ...], np.ndarray, np.ndarray, int, dict[str, Any]]] = {
        "wall": ((wall,), np.zeros(2), 30.0 * np.array([math.sin(h), math.cos(h)]), 400, {}),
        "box": (_room(180.0), np.zeros(2), np.array([30.0, 0.0]), 600, {"spiral_escapes": True}),
    }
    results: dict[str, Any] = {}
    for name, (keep, p, v, steps, extra) in flights.items():
        stats: dict[str, dict[str, list[float]]] = {"searched": {}, "baseline": {}}
        for _ in range(args.repeats):
            for kind in ("baseline", "searched"):
                d = _fly(keep, p.copy(), v.copy(), steps, SafetySettings(searched_escape=kind == "searched", **extra))
                for stat, val in (("median_ms", np.median(d)), ("p99_ms", np.percentile(d, 99)),
                                  ("max_ms", d.max()), ("mean_ms", d.mean())):
                    stats[kind].setdefault(stat, []).append(float(val))
        med = {kind: {k: statistics.median(v) for k, v in s.items()} for kind, s in stats.items()}
        results[name] = {"steps": steps, **med,
                         "searched_over_baseline_mean": med["searched"]["mean_ms"] / med["baseline"]["mean_ms"]}
        print(f"{name}: searched escape mean {med['searched']['mean_ms']:.2f} ms, p99 {med['searched']['p99_ms']:.1f} ms,"
              f" max {med['searched']['max_ms']:.1f} ms; baseline mean {med['baseline']['mean_ms']:.2f} ms, max "
              f"{med['baseline']['max_ms']:.1f} ms; ratio {results[name]['searched_over_baseline_mean']:.1f}")
    doc = {"benchmark": "bench_safety_filter", "date": time.strftime("%Y-%m-%d %H:%M:%S"),
           "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                       "loadavg_1min": os.getloadavg()[0]},
           "repeats": args.repeats, "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

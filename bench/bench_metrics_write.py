"""Cost of one periodic write of ``uav<ID>_metrics.json`` in the onboard control loop, against the flight's length.

``uavf onboard`` rewrites its metrics file every ``metrics_period_s`` (5 s) inside the control loop.  Baseline
(measured in the same run): the whole document rewritten by ``json.dump`` with every trajectory row in it, as
before 2026-12-17.  Now: the rows since the last write appended to ``uav<ID>_trajectory.jsonl``
(:class:`onboard.program.records.TrajectoryLog`) and the rest rewritten by
:func:`onboard.link.jsonfile.write_json_atomic`.  Rows are those of a 2-D flight at
10 Hz (10 columns, as :func:`onboard.core.autonomy.trajectory_columns`), 50 rows (5 s) added between writes.

Prints the median write time at each flight length and the ratio baseline / now; writes
``bench/results/metrics_write.json``.  The 0.5 s stall watchdog of the setpoint stream is in mission time: at
``--speedup K`` a write longer than ``0.5 / K`` s of wall time stops the stream.
"""

from __future__ import annotations

import argparse
import json
import platform
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from onboard.link.jsonfile import write_json_atomic  # noqa: E402
from onboard.program.records import TrajectoryLog  # noqa: E402

ROWS_PER_WRITE = 50  # 5 s at 10 Hz


def _summary(rng: random.Random) -> dict[str, Any]:
    """The rest of an onboard metrics document (counters, link figures), about 9 kB like a real one."""
    return {"system_id": 1, "link": {f"counter_{i}": rng.randrange(10**6) for i in range(40)},
            "cycles": {"cycles": 1200, "late": 3, "cpu_median_ms": 1.7}, "reports": [],
            "map_receiver": {f"k{i}": rng.random() for i in range(30)}}


def _row(rng: random.Random, k: int) -> list[float]:
    return [k * 0.1, *(rng.uniform(-2000.0, 2000.0) for _ in range(4)), rng.uniform(-3, 3), rng.uniform(-3, 3),
            0.0, 1.0, float(rng.randrange(1, 30))]


def _old_write(path: Path, doc: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(doc, f)
    tmp.replace(path)


def measure(minutes: list[float], repeats: int, seed: int = 0) -> dict[str, Any]:
    rng = random.Random(seed)
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        base = Path(d)
        for m in minutes:
            n_rows = int(m * 60 * 10)
            rows = [_row(rng, k) for k in range(n_rows)]
            events = [{"t_s": k * 30.0, "text": f"event {k}"} for k in range(int(m * 2))]
            summary = _summary(rng)
            old_s, new_s = [], []
            # the new path: a file and a log that have seen the flight so far, then one more period
            log = TrajectoryLog(base / "uav1_trajectory.jsonl")
            log.drain(list(rows))
            for r in range(repeats):
                more = [_row(rng, n_rows + r * ROWS_PER_WRITE + k) for k in range(ROWS_PER_WRITE)]
                rows.extend(more)
                buf = list(more)
                t0 = time.perf_counter()
                log.drain(buf)
                write_json_atomic(base / "uav1_metrics.json", {**summary, **log.summary(), "events": events})
                new_s.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                _old_write(base / "old_metrics.json", {**summary, "events": events, "trajectory": rows})
                old_s.append(time.perf_counter() - t0)
            log.close()
            med_old, med_new = statistics.median(old_s), statistics.median(new_s)
            out[f"{m:g}"] = {"flight_min": m, "rows": len(rows), "baseline_median_ms": 1e3 * med_old,
                             "now_median_ms": 1e3 * med_new, "ratio_baseline_over_now": med_old / med_new,
                             "baseline_all_ms": [1e3 * s for s in old_s], "now_all_ms": [1e3 * s for s in new_s]}
            print(f"flight {m:5g} min ({len(rows):6d} rows): baseline json.dump {1e3 * med_old:8.2f} ms, "
                  f"now {1e3 * med_new:6.3f} ms, ratio {med_old / med_new:7.1f}", flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 2.0, 10.0, 30.0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "metrics_write.json"))
    a = ap.parse_args()
    res = measure(a.minutes, a.repeats)
    doc = {"benchmark": "bench_metrics_write", "date": time.strftime("%Y-%m-%d %H:%M:%S"),
           "machine": {"platform": platform.platform(), "python": platform.python_version()},
           "rows_per_write": ROWS_PER_WRITE, "repeats": a.repeats, "results": res}
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

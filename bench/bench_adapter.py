"""Benchmark: adapter command-to-wire latency and built-in vehicle CPU (4 vehicles, 50 Hz physics, 10 Hz telemetry).

Run: ``nice -n 10 .venv/bin/python bench/bench_adapter.py [--seconds 10]``; prints a table, writes
``bench/results/adapter.json``.  Latency: from the call of ``send_acceleration`` to the
return of the socket write of that SET_POSITION_TARGET_LOCAL_NED.  CPU: utime + stime of
each vehicle process (``/proc/PID/stat``) over the measuring window, as a fraction of one core.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.autopilot import connect  # noqa: E402
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN, spawn, stop  # noqa: E402
from sitl_scenarios.builtin_vehicle.testing import connect_address, free_port  # noqa: E402


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--vehicles", type=int, default=4, help="number of vehicles [count]")
    ap.add_argument("--seconds", type=float, default=10.0, help="measuring window [s]")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "adapter.json", help="JSON output [path]")
    args = ap.parse_args()
    procs: list[Any] = []
    links: list[Any] = []  # px4-copter profile: pymavlink links (their .connection is instrumented below)
    try:
        for i in range(args.vehicles):
            port = free_port(pair=True)
            procs.append(spawn(i, "px4", "multicopter", (10.0 * i, 0.0, 0.0), port=port, sysid=i + 1, prearm_delay_s=0.5))
            links.append(connect(connect_address("px4", port), "px4-copter", origin=DEFAULT_ORIGIN, name=f"uav{i + 1}",
                                 target_system=i + 1))
        idle_cpu = []
        for link in links:
            link.wait_ready(20.0)
        t_idle = time.monotonic()
        c_idle = [_cpu_s(p.pid) for p in procs]
        time.sleep(3.0)
        idle_cpu = [(_cpu_s(p.pid) - c) / (time.monotonic() - t_idle) for p, c in zip(procs, c_idle, strict=True)]
        for link in links:
            link.arm(20.0)
            link.takeoff(3.0, 30.0)
            link.start_offboard()
        wire_t: dict[int, float] = {}
        for k, link in enumerate(links):
            orig_write = link.connection.mavfile.write

            def write(buf: bytes, _w: Any = orig_write, _k: int = k) -> None:
                _w(buf)
                wire_t[_k] = time.monotonic()

            link.connection.mavfile.write = write
        lat: list[float] = []
        c0 = [_cpu_s(p.pid) for p in procs]
        a0 = time.process_time()
        t0 = time.monotonic()
        n = 0
        while time.monotonic() - t0 < args.seconds:
            tick = time.monotonic()
            for k, link in enumerate(links):
                ang = 0.3 * (tick - t0) + k
                ts = time.monotonic()
                link.send_acceleration([np.cos(ang), np.sin(ang)], tick - t0)
                lat.append(wire_t[k] - ts)
            n += 1
            time.sleep(max(0.0, 0.1 - (time.monotonic() - tick)))
        wall = time.monotonic() - t0
        cpu = [(_cpu_s(p.pid) - c) / wall for p, c in zip(procs, c0, strict=True)]
        adapter_cpu = (time.process_time() - a0) / wall
    finally:
        for link in links:
            link.close()
        for p in procs:
            stop(p)
    lat_ms = np.array(lat) * 1e3
    result = {
        "vehicles": args.vehicles,
        "physics_hz": 50.0,
        "telemetry_hz": 10.0,
        "command_hz": 10.0,
        "window_s": round(wall, 2),
        "commands": len(lat),
        "latency_ms_median": round(float(np.median(lat_ms)), 4),
        "latency_ms_p99": round(float(np.percentile(lat_ms, 99)), 4),
        "vehicle_cpu_fraction_each_flying": [round(c, 4) for c in cpu],
        "vehicle_cpu_fraction_total_flying": round(sum(cpu), 4),
        "vehicle_cpu_fraction_each_idle": [round(c, 4) for c in idle_cpu],
        "adapter_process_cpu_fraction_all_links": round(adapter_cpu, 4),
        "target_total_cpu_fraction": 0.10,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
    }
    print(f"{'metric':<44}{'value':>12}")
    for key in (
        "latency_ms_median", "latency_ms_p99", "vehicle_cpu_fraction_total_flying", "adapter_process_cpu_fraction_all_links",
    ):
        print(f"{key:<44}{result[key]:>12}")
    print(f"{'vehicle_cpu_fraction_each_flying':<44}{str(result['vehicle_cpu_fraction_each_flying']):>12}")
    print(f"target: 4 vehicles < 10% of one core -> {'PASS' if result['vehicle_cpu_fraction_total_flying'] < 0.10 else 'FAIL'}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

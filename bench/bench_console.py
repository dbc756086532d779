"""Console CPU (issue 14): ``uavf console`` refreshing at 4 Hz with 16 UAVs, target <= 5 % of one core.

A ground station for 16 UAVs is served from another process: a real :class:`GroundCore` of a 16-UAV
mission (line abreast, three obstacles), whose UAVs' states are moved on every request, answering the
console's operator datagrams exactly as ``uavf gcs`` does (``GroundCore.on_operator``, JSON over UDP).
Measured, in the same run, ``--repeats`` times each:

* ``tui``: the terminal UI in a tmux pane of 120 x 40 (real drawing: table, gauges, map, event log);
* ``watch`` (baseline): the same console without a UI (``uavf console --watch``), same rate and fleet.

CPU = utime + stime of the console process (``/proc``) over ``--seconds`` after a 3 s start-up, as a
fraction of one core.  Prints medians and the TUI/baseline ratio; writes bench/results/console.json.

    python bench/bench_console.py [--seconds 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import shutil
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
N_UAVS = 16
RATE_HZ = 4.0
TARGET = 0.05


def _mission() -> dict[str, Any]:
    vehicles = [{"id": i + 1, "position_m": [0.0, 20.0 * i], "velocity_m_s": [25.0, 0.0]} for i in range(N_UAVS)]
    return {"name": "bench_console_16", "duration_s": 600.0, "vehicles": vehicles,
            "formation": {"shape": "line_abreast", "spacing_m": 20.0, "course_deg": 90.0, "speed_m_s": 25.0},
            "obstacles": [{"id": "A", "rectangle_m": [2000.0, -50.0, 2100.0, 50.0]},
                          {"id": "B", "rectangle_m": [3000.0, 250.0, 3100.0, 350.0]},
                          {"id": "C", "polygon_m": [[4000.0, 100.0], [4100.0, 150.0], [4050.0, 220.0]]}]}


def _serve(port_q: Any, stop: Any) -> None:
    """The 16-UAV ground station (another process): GroundCore.on_operator over UDP; states advance with time."""
    from groundstation.core import GroundCore
    from onboard.mission.schema import parse_scenario

    mission = parse_scenario(_mission(), "bench")
    core = GroundCore(mission, None, [v.id for v in mission.vehicles])
    core.begin(0.0)
    t0 = time.monotonic()
    core.t_start_s = 0.0
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    port_q.put(sock.getsockname()[1])
    while not stop.is_set():
        try:
            data, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        t = time.monotonic() - t0
        for i, sid in enumerate(core.uav_ids):
            u = core.uav(sid)
            u.state_enu = (25.0 * t, 20.0 * i + 3.0 * math.sin(0.2 * t + i), 0.0, 25.0, 0.6 * math.cos(0.2 * t + i), 0.0)
            u.last_heartbeat_s = u.last_heard_s = t - 0.3
            u.states_rx += 1
            u.last_status = {"map_version": 1, "gains_version": 1, "bad_crc": 0, "bad_signature": 0, "maps_rejected": 0,
                             "flight_mode": 1}
        core._now_s = t  # noqa: SLF001 - the status ages
        answer = core.on_operator(data.decode(), t)
        sock.sendto((json.dumps(answer) + "\n").encode(), addr)


def _cpu_s(pid: int) -> float:
    parts = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def _measure(pid: int, seconds: float) -> float:
    time.sleep(3.0)  # imports, first drawing
    c0, t0 = _cpu_s(pid), time.monotonic()
    time.sleep(seconds)
    return (_cpu_s(pid) - c0) / (time.monotonic() - t0)


def _console_cmd(port: int) -> list[str]:
    return [sys.executable, "-m", "onboard.program.cli", "console", "--gcs", f"udp:127.0.0.1:{port}", "--rate-hz",
            repr(RATE_HZ), "--event-log", os.devnull]


def run_tui(port: int, seconds: float, tmux: str) -> float:
    name = f"bench-console-{os.getpid()}"
    cmd = "env -u COLUMNS -u LINES TERM=xterm-256color " + " ".join(_console_cmd(port))
    subprocess.run([tmux, "new-session", "-d", "-s", name, "-x", "120", "-y", "40", cmd], check=True)
    try:
        pid = int(subprocess.run([tmux, "display", "-p", "-t", name, "#{pane_pid}"], capture_output=True, text=True,
                                 check=True).stdout.strip())
        frac = _measure(pid, seconds)
        screen = subprocess.run([tmux, "capture-pane", "-p", "-t", name], capture_output=True, text=True).stdout
        if "bench_console_16" not in screen:
            raise RuntimeError(f"the console did not show the fleet:\n{screen}")
        return frac
    finally:
        subprocess.run([tmux, "kill-session", "-t", name], capture_output=True)


def run_watch(port: int, seconds: float) -> float:
    p = subprocess.Popen(_console_cmd(port) + ["--watch", str(seconds + 5.0)], stdout=subprocess.DEVNULL)
    try:
        return _measure(p.pid, seconds)
    finally:
        p.terminate()
        p.wait(10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="measurement window per case, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "console.json")
    a = ap.parse_args()
    tmux = shutil.which("tmux")
    if tmux is None:
        print("tmux is needed (the TUI is measured in a tmux pane)", file=sys.stderr)
        return 2
    q: Any = mp.Queue()
    stop = mp.Event()
    server = mp.Process(target=_serve, args=(q, stop), daemon=True)
    server.start()
    port = int(q.get(timeout=60))
    tui: list[float] = []
    watch: list[float] = []
    try:
        for _ in range(a.repeats):  # alternated, so that the machine's load falls on both alike
            tui.append(run_tui(port, a.seconds, tmux))
            watch.append(run_watch(port, a.seconds))
    finally:
        stop.set()
        server.join(10)
    med_tui, med_watch = statistics.median(tui), statistics.median(watch)
    doc = {
        "what": f"uavf console CPU at {RATE_HZ:g} Hz with {N_UAVS} UAVs, fraction of one core",
        "n_uavs": N_UAVS, "rate_hz": RATE_HZ, "seconds_per_case": a.seconds, "repeats": a.repeats,
        "tui_cpu_fraction": tui, "watch_cpu_fraction": watch,
        "tui_median": med_tui, "baseline_watch_median": med_watch,
        "ratio_tui_to_baseline": med_tui / med_watch if med_watch > 0 else None,
        "target": TARGET, "met": med_tui <= TARGET,
        "machine": f"{os.cpu_count()} cores, shared; load average {os.getloadavg()[0]:.2f} at the end",
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"console TUI at {RATE_HZ:g} Hz, {N_UAVS} UAVs: median {100 * med_tui:.2f} % of a core "
          f"(runs {', '.join(f'{100 * x:.2f}' for x in tui)}); target {100 * TARGET:g} %: {'met' if doc['met'] else 'MISSED'}")
    print(f"baseline (--watch, no UI): median {100 * med_watch:.2f} %; ratio {doc['ratio_tui_to_baseline']:.2f}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

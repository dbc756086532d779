"""``uavf run``: scenarios flown in real time by separate processes (issue 5, item 3).

Each test runs the real command line as a subprocess and checks what it
wrote (report, tlogs, logs), its exit status and that no process it
started survives it.  The flights that are judged fly their scenarios' full durations (sped up); the others are
shortened with ``--duration-s`` or interrupted.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sitl_scenarios.process_run import read_tlog

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
UAVF = [sys.executable, "-m", "onboard.program.cli"]


def _descendants(pid: int) -> set[int]:
    """PIDs whose parent chain leads to ``pid`` (Linux /proc)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out: set[int] = set()
    frontier = {pid}
    while frontier:
        kids = {c for c, p in parent.items() if p in frontier and c not in out}
        out |= kids
        frontier = kids
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(UAVF + ["run", *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _copter(tmp: Path, personality: str, altitude_m: float = 4.0) -> Path:
    doc = yaml.safe_load((ROOT / "sitl_scenarios" / "copter_square.yaml").read_text())
    doc["runner"].update({"personality": personality, "altitude_m": altitude_m, "prearm_delay_s": 1.0})
    p = tmp / f"copter_{personality}.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _wait_started(out: Path, proc: subprocess.Popen[str], timeout_s: float = 60.0) -> list[int]:
    """Wait for the runner log's 'started' line; return the runner's descendants then."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for log in out.parent.glob(f".{out.name}.run-*/logs/runner.log"):
            if "started" in log.read_text():
                time.sleep(3.0)  # onboard processes connecting / taking off
                return sorted(_descendants(proc.pid))
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("runner did not start its processes")


#: The paper square's processes (built-in vehicles included) run on a clock this many times faster than the wall clock.
SPEEDUP = 4
#: The copter squares' speedup.  At 4, flown at the same time as the paper square (30 processes on 2 cores),
#: both personalities failed their criteria; alone, one at a time, they pass at 4 (measured: separation
#: 2.7 / 2.6 m, RMS 0.219 / 0.212 m).  2 keeps a margin for the other test worker's load.
COPTER_SPEEDUP = 2


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    """The paper square (built-in fixed-wing, the full 120 s) and the copter square (PX4 and ArduPilot, the full 40 s).

    The paper square flies with ``--speedup 4`` (then the copters, at 2, one flight at a time), so it flies its whole
    120 s with the scenario's own criteria (RMS error after forming <= 0.5 m; in real time this test had to
    shorten it to 60 s and loosen the limit to 0.8 m).  Measured alone: formed 32.8 s, RMS 0.21 m, 34 s wall.
    """
    tmp = tmp_path_factory.mktemp("flights")
    paper = ROOT / "sitl_scenarios" / "paper_square.yaml"
    runs = {"paper": (tmp / "paper_square", [str(paper), "--out", str(tmp / "paper_square"), "--no-plots",
                                             "--speedup", str(SPEEDUP)])}
    for pers in ("px4", "ardupilot"):
        # the scenario's own 40 s: its RMS criterion is over the flight after forming (about 11.5 s), and a flight cut
        # to 25 s weighs the end of the convergence more (PX4 personality: 0.30 m at 25 s, 0.21 m at 40 s, limit 0.4;
        # two fresh-clone CI runs failed at 25 s with 0.401 / 0.431 m)
        runs[pers] = (tmp / pers, [str(_copter(tmp, pers)), "--out", str(tmp / pers), "--no-plots",
                                   "--speedup", str(COPTER_SPEEDUP)])
    # one flight at a time: three multi-process flights at once starved each other's onboard loops on the
    # 2-core machine (a clean-clone CI run measured 0.3 m between two ArduCopters; alone they keep 2.6 m)
    res = {}
    for name, (out, args) in runs.items():
        p = _start(args)
        stdout, stderr = p.communicate(timeout=180)
        res[name] = {"out": out, "status": p.returncode, "stdout": stdout, "stderr": stderr}
    return res


@pytest.fixture(scope="module")
def paper_square(flights: dict[str, dict[str, object]]) -> dict[str, object]:
    return flights["paper"]


@pytest.fixture(scope="module")
def copters(flights: dict[str, dict[str, object]]) -> dict[str, dict[str, object]]:
    return flights


def test_paper_square_passes_in_real_time_on_builtin_fixed_wing(paper_square: dict[str, object]) -> None:
    out = Path(str(paper_square["out"]))
    assert paper_square["status"] == 0, (paper_square["stdout"], paper_square["stderr"])
    m = json.loads((out / "metrics.json").read_text())
    assert m["passed"] and {c["name"] for c in m["criteria"]} >= {"form_by_s", "rms_formation_error_max_m", "limits"}
    assert m["run"]["profile"] == "px4-plane" and m["run"]["airframe"] == "fixedwing"
    assert m["formation"]["formed_time_s"] <= 60.0
    rms = next(c for c in m["criteria"] if c["name"] == "rms_formation_error_max_m")
    assert rms["passed"] and "limit 0.5 m" in rms["detail"]  # the scenario's own limit, not a loosened copy
    timing = json.loads((out / "timing.json").read_text())
    assert timing["real_time_factor"] == SPEEDUP and timing["flight_s"] == 120.0
    # the report of uavf sim, from the vehicles' telemetry
    header = (out / "trajectory.csv").read_text().splitlines()[0]
    assert header == "t_s,uav,east_m,north_m,vel_east_m_s,vel_north_m_s,acc_east_m_s2,acc_north_m_s2"
    # every link's tlog: vehicle links (adapter side) and both ends of the ground links
    for sid in (1, 2, 3, 4):
        for name in (f"vehicle{sid}.tlog", f"gcs_link{sid}.tlog", f"uav{sid}.tlog"):
            assert (out / "tlogs" / name).stat().st_size > 0, name
        assert (out / "logs" / f"onboard{sid}.log").exists() and (out / "logs" / f"vehicle{sid}.log").exists()
    assert (out / "logs" / "gcs.log").exists() and (out / "logs" / "runner.log").exists()


def test_vehicle_tlog_holds_the_fixed_wing_attitude_stream(paper_square: dict[str, object]) -> None:
    msgs = read_tlog(Path(str(paper_square["out"])) / "tlogs" / "vehicle1.tlog")
    types = {m.get_type() for _, m in msgs}
    hb = [m for _, m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"} <= types
    assert hb and all(m.type == 1 for m in hb)  # MAV_TYPE_FIXED_WING: the paper's airplanes


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_copter_square_passes(copters: dict[str, dict[str, object]], personality: str) -> None:
    r = copters[personality]
    out = Path(str(r["out"]))
    assert r["status"] == 0, (r["stdout"], r["stderr"], _loop_record(out))
    m = json.loads((out / "metrics.json").read_text())
    assert m["passed"]
    assert m["run"]["profile"] == f"{personality}-copter" and m["run"]["start"] == "ground"
    assert m["separation"]["min_m"] >= 1.5
    msgs = read_tlog(out / "tlogs" / "vehicle2.tlog")
    hb = [m for _, m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2]
    assert hb and hb[0].autopilot == (12 if personality == "px4" else 3)  # MAV_AUTOPILOT_PX4 / ARDUPILOTMEGA
    if personality == "ardupilot":  # ArduCopter echoes the chosen sub-mode, never ACKs setpoints
        assert any(m.get_type() == "POSITION_TARGET_LOCAL_NED" for _, m in msgs)


def _loop_record(out: Path) -> dict[str, object]:
    """What the onboard loops recorded (cycles late and skipped, stale neighbours, stalls, re-engagements, events):
    for the failure message of a flight whose criteria failed (two fresh-clone CI runs failed copter_square on PX4 at
    RMS 0.401 / 0.431 m against 0.4 when the flight was cut to 25 s: the RMS then weighs the end of the convergence)."""
    rec: dict[str, object] = {}
    try:
        rec["cycles"] = json.loads((out / "timing.json").read_text()).get("onboard_cycles")
    except (OSError, ValueError):
        pass
    for f in sorted((out / "processes").glob("uav*_metrics.json")):
        try:
            m = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        keys = ("stale_neighbour_cycles", "lost_neighbour_cycles", "loop_stalls", "stream_reengagements",
                "mpc_fallbacks", "safety_interventions")
        rec[f.stem] = {**{k: m.get(k) for k in keys}, "events": [e["text"] for e in m.get("events", [])][:20]}
    return rec


def test_ctrl_c_stops_everything(tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    p = _start([str(_copter(tmp_path, "px4")), "--out", str(out), "--duration-s", "60", "--no-plots"])
    kids = _wait_started(out, p)
    assert len(kids) >= 10  # 4 vehicles, 4 onboard, gcs, link
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert "interrupted by SIGINT" in stderr
    assert not [k for k in kids if _alive(k)]
    m = json.loads((out / "metrics.json").read_text())
    assert m["passed"] is False and "SIGINT" in m["error"]
    assert (out / "logs" / "onboard1.log").exists()


def test_crashed_vehicle_stops_everything(tmp_path: Path) -> None:
    out = tmp_path / "crashed"
    p = _start([str(_copter(tmp_path, "ardupilot")), "--out", str(out), "--duration-s", "60", "--no-plots"])
    kids = _wait_started(out, p)
    runner_log = next(out.parent.glob(f".{out.name}.run-*/logs/runner.log")).read_text()
    started = runner_log.split("started", 1)[1]
    victim = int(started.split("('vehicle', 3, ", 1)[1].split(")", 1)[0])
    os.kill(victim, signal.SIGKILL)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 1, stderr
    assert "UAV 3: vehicle process" in stderr and "status -9" in stderr
    assert not [k for k in kids if _alive(k)]


def test_unreachable_autopilot_names_the_uav(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    out = tmp_path / "unreachable"
    args = [str(_copter(tmp_path, "ardupilot")), "--out", str(out), "--duration-s", "10", "--connect-timeout-s", "2"]
    for _ in range(4):
        args += ["--autopilot", f"tcp:127.0.0.1:{port}"]
    p = _start(args)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 1, stderr
    assert "UAV " in stderr and f"127.0.0.1:{port}" in stderr and "Traceback" not in stderr
    assert not [k for k in _descendants(p.pid) if _alive(k)]
    assert json.loads((out / "metrics.json").read_text())["passed"] is False


def test_bad_input_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    sc = _copter(tmp_path, "px4")
    r = subprocess.run(UAVF + ["run", str(sc), "--out", str(tmp_path / "o"), "--autopilot", "tcp:127.0.0.1:5760"],
                       cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "one address per UAV" in r.stderr
    doc = yaml.safe_load(sc.read_text())
    doc["runner"]["wings"] = 2
    sc.write_text(yaml.safe_dump(doc))
    r = subprocess.run(UAVF + ["run", str(sc), "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "runner.wings" in r.stderr and "unknown key" in r.stderr
    assert not (tmp_path / "o").exists()


def test_relative_out_from_another_directory(tmp_path: Path) -> None:
    """``--out`` relative to a working directory that is not the repository: the README's main command.

    The runner hands its children config files; relative paths in them are read relative to the file,
    so a relative report directory once made every onboard process exit at start ("no such file").
    """
    scenario = ROOT / "sitl_scenarios" / "paper_square.yaml"
    p = subprocess.run(UAVF + ["run", str(scenario), "--out", "out/rel", "--duration-s", "4", "--speedup", "4", "--no-plots"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=180)
    m = json.loads((tmp_path / "out" / "rel" / "metrics.json").read_text())
    assert "error" not in m, m.get("error")
    assert p.returncode in (0, 1) and m["criteria"], p.stderr[-2000:]  # it flew and was judged (4 s: not formed yet)
    assert (tmp_path / "out" / "rel" / "processes" / "onboard1.yaml").exists()

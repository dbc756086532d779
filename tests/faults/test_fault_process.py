"""Issue 12, real-process fault cases: a process killed (SIGKILL) mid-flight, and what the others do.

Each case is one short flight of separate OS processes (``sitl_scenarios/process_run.py``: the
``uavf link`` relay, ``uavf gcs``, one ``uavf onboard`` per UAV; for cases a and b also one built-in
PX4-personality multicopter per UAV, ``uavf vehicle``), every process on a clock ``SPEEDUP`` times
faster than the wall clock.  Three UAVs fly line abreast at 8 m/s; the fault is injected at a
mission time read from the onboard metrics (rewritten every 0.5 s here), so the schedule does not
depend on how fast the machine is.  Everything is asserted from what the processes recorded: the
ground's tlogs (STATUSTEXT both ways, UAVF_MAP_ACK, UAVF_LINK_STATUS, the UAVs' states), the
UAVs' tlogs, the metrics files and the ground's journal.

* a: UAV 2's onboard process killed and started again with the same command line;
* b: UAV 3's built-in vehicle killed (its onboard process keeps running);
* c: the ground station killed and started again with the same journal, then an operator obstacle.

At the end of every case no process started for it is still running.  The wall-clock detection and
recovery times (from tlog stamps) are printed (``-s``) and recorded in docs/reliability.md
("Real processes"); the tests assert behaviour, and only generous bounded waits.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from onboard.core.autonomy import AUTOPILOT_STALE_S
from onboard.link.mapsync import APPLIED
from onboard.mission.schema import Scenario, load_scenario
from sitl_scenarios.builtin_vehicle.launch import spawn, stop
from sitl_scenarios.builtin_vehicle.testing import connect_address, free_port
from sitl_scenarios.process_run import ProcessRun, fleet_track, read_tlog

pytestmark = [pytest.mark.faults, pytest.mark.integration]

MISSION = """\
name: process_faults
description: 3 UAVs line abreast, for the real-process fault cases (tests/faults/test_fault_process.py)
duration_s: {duration_s}
vehicles:
  - {{id: 1, position_m: [0.0, 29.0], velocity_m_s: [8.0, 0.0]}}
  - {{id: 2, position_m: [-3.0, 16.0], velocity_m_s: [8.0, 0.0]}}
  - {{id: 3, position_m: [2.0, 0.0], velocity_m_s: [8.0, 0.0]}}
formation: {{shape: line_abreast, spacing_m: 14.0, course_deg: 90.0, speed_m_s: 8.0}}
limits: {{speed_min_m_s: 2.0, speed_max_m_s: 14.0, accel_max_m_s2: 3.0}}
controller:
  dt_s: 0.1
  mpc: {{horizon_steps: 10}}
  safe_mode: {{q_position: 0.02, q_velocity: 0.1}}
danger:
  buffer_m: 4.0
  planner: gnn
  sensor_range_m: 100.0
  lookahead_m: 150.0
  clear_hold_s: 1.0
  regroup_clearance_m: 20.0
criteria:
  separation_min_m: {separation_min_m}
"""
IDS = [1, 2, 3]
SPEEDUP = 2.0
SEPARATION_MIN_M = 5.0
ALTITUDE_M = 20.0
#: mission time of the fault, s (every UAV formed and flying)
T_FAULT_S = 8.0
#: an operator obstacle far off the fleet's course (x 150..180 m, y 200..230 m): map sync only
OBSTACLE_XY = [150.0, 200.0, 180.0, 200.0, 180.0, 230.0, 150.0, 230.0]
#: generous bound on every wait, wall seconds
WAIT_S = 45.0


def _mission(wd: Path, duration_s: float) -> tuple[Path, Scenario]:
    path = wd / "mission.yaml"
    path.write_text(MISSION.format(duration_s=duration_s, separation_min_m=SEPARATION_MIN_M))
    (wd / "onboard.yaml").write_text("metrics_period_s: 0.5\n")
    return path, load_scenario(path)


def _mission_time_s(wd: Path, sid: int) -> float:
    """Latest mission time in UAV ``sid``'s metrics file (-1: none yet)."""
    try:
        last = json.loads((wd / f"uav{sid}_metrics.json").read_text()).get("trajectory_last_t_s")
    except (OSError, ValueError):
        return -1.0
    return -1.0 if last is None else float(last)


def _wait(cond: Any, what: str, run: ProcessRun, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        assert run.gcs is None or run.gcs.poll() is None or what.startswith("gcs"), \
            (Path(run.workdir) / "gcs.log").read_text()[-2000:]
        time.sleep(0.2)


@contextmanager
def _vehicles(wd: Path, sc: Scenario, run: ProcessRun) -> Iterator[dict[int, subprocess.Popen[bytes]]]:
    """One airborne built-in PX4 multicopter per UAV at its mission start state; always stopped."""
    init = sc.initial_states()
    procs: dict[int, subprocess.Popen[bytes]] = {}
    try:
        for i, sid in enumerate(IDS):
            port = free_port(socket.SOCK_DGRAM, pair=True)
            procs[sid] = spawn(i, "px4", "multicopter", [*init[i, :2], ALTITUDE_M], [*init[i, 2:], 0.0], sysid=sid,
                               port=port, prearm_delay_s=0.0, speedup=SPEEDUP, log_path=wd / f"vehicle{sid}.log",
                               extra_args=["--max-speed", "16", "--max-accel", "5"])
            run.autopilots.append(connect_address("px4", port))
        yield procs
    finally:
        for p in procs.values():
            stop(p)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie (exited, not yet reaped by its parent) is not running
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _texts(tlog: Path, src: int) -> list[tuple[float, str]]:
    """``(unix time, text)`` of every STATUSTEXT from system ``src`` in ``tlog``."""
    return [(ts, m.text) for ts, m in read_tlog(tlog) if m.get_type() == "STATUSTEXT" and m.get_srcSystem() == src]


def _first(texts: list[tuple[float, str]], needle: str, after: float = 0.0) -> float | None:
    return next((ts for ts, t in texts if needle in t and ts >= after), None)


def _min_separation_m(track: tuple[np.ndarray, np.ndarray], pairs: list[tuple[int, int]]) -> float:
    _, st = track
    return min(float(np.linalg.norm(st[:, IDS.index(a), :2] - st[:, IDS.index(b), :2], axis=1).min()) for a, b in pairs)


def _all_pairs(ids: list[int]) -> list[tuple[int, int]]:
    return [(a, b) for i, a in enumerate(ids) for b in ids[i + 1:]]


def _finish(run: ProcessRun, extra: list[subprocess.Popen[bytes]], flight_s: float) -> dict[str, Any]:
    """Wait for the ground station's end (bounded), stop everything, collect the PIDs' fate."""
    status = run.wait(flight_s / SPEEDUP + WAIT_S)
    onboard_status = {sid: p.poll() for sid, p in zip(run.ids, run.onboard, strict=True)}  # None: still running
    relay = run.stop()
    pids = [p.pid for p in run.spawned] + [p.pid for p in extra]
    if run.links is not None:
        pids.append(run.links.process.pid)
    return {"status": status, "relay": relay, "pids": pids, "onboard_status": onboard_status}


def _print_times(name: str, times: dict[str, float | None]) -> None:
    print(f"\n{name} (wall s): " + ", ".join(f"{k} {'-' if v is None else f'{v:.2f}'}" for k, v in times.items()))


def _operator(port: int, token: str, line: str) -> dict[str, Any]:
    """Send one operator command, return the answer (bounded: 10 tries of 1 s)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(1.0)
        for _ in range(10):
            s.sendto(f"{token} {line}".encode(), ("127.0.0.1", port))
            try:
                return dict(json.loads(s.recv(65536)))
            except TimeoutError:
                continue
    raise AssertionError(f"no answer to {line!r}")


def _operator_port(wd: Path) -> tuple[int, str, list[str]]:
    """An operator command port and token for the ground: ``(port, token, gcs arguments)``."""
    token = "c0ffee0123456789abcdef42"
    (wd / "operator.token").write_text(token + "\n")
    (wd / "operator.token").chmod(0o600)
    port = free_port()
    return port, token, ["--command-port", str(port), "--command-token-file", str(wd / "operator.token")]


def _new_process_flown_s(wd: Path) -> float:
    """Mission seconds UAV 2's metrics file spans (after its restart: those of the new process)."""
    try:
        m = json.loads((wd / "uav2_metrics.json").read_text())
    except (OSError, ValueError):
        return -1.0
    first, last = m.get("trajectory_first_t_s"), m.get("trajectory_last_t_s")
    return float(last) - float(first) if first is not None and last is not None and float(first) > T_FAULT_S else -1.0


# ====================================================================== a: onboard process killed, restarted
#: long enough for any restart; the operator's ``stop`` ends the flight once UAV 2 flew ``FLOWN_AFTER_REJOIN_S``
FLIGHT_A_S = 120.0
#: mission seconds UAV 2's new process flies before the operator's stop
FLOWN_AFTER_REJOIN_S = 12.0


@pytest.fixture(scope="module")
def onboard_restart(tmp_path_factory: pytest.TempPathFactory, sped_up_process_run: type) -> dict[str, Any]:
    wd = tmp_path_factory.mktemp("fault_onboard_restart")
    mission, sc = _mission(wd, FLIGHT_A_S)
    port, token, gcs_args = _operator_port(wd)
    run: ProcessRun = sped_up_process_run(wd, mission, IDS, duration_s=FLIGHT_A_S, speedup=SPEEDUP,
                                          onboard_args=["--config", str(wd / "onboard.yaml")], gcs_args=gcs_args)
    out: dict[str, Any] = {"wd": wd, "sc": sc}
    with _vehicles(wd, sc, run) as vehicles:
        try:
            run.start()
            _wait(lambda: _mission_time_s(wd, 2) >= T_FAULT_S, "UAV 2 flying", run)
            out["t_kill"] = time.time()
            run.kill_onboard(2)
            time.sleep(1.0)  # wall: down for 2 s of mission time, plus the new process's start-up
            out["t_restart"] = time.time()
            run.restart_onboard(2)
            # the new process rejoins at the fleet's mission time; its first row is the rejoin
            _wait(lambda: _new_process_flown_s(wd) >= FLOWN_AFTER_REJOIN_S, "UAV 2's new process flying", run)
            out["mission_s_at_stop"] = min(_mission_time_s(wd, sid) for sid in IDS)
            out["stop_answer"] = _operator(port, token, "stop")
        finally:
            out.update(_finish(run, list(vehicles.values()), FLIGHT_A_S))
    out.update(gcs=run.gcs_metrics(), uav=run.onboard_metrics(),
               track=fleet_track({sid: wd / f"gcs_link{sid}.tlog" for sid in IDS}, IDS))
    return out


def test_a_ground_detects_the_onboard_restart_and_the_uav_rejoins(onboard_restart: dict[str, Any]) -> None:
    f = onboard_restart
    wd = f["wd"]
    assert f["status"] == 0, (wd / "gcs.log").read_text()[-2000:]
    assert f["stop_answer"] == {"ok": True} and f["mission_s_at_stop"] < FLIGHT_A_S, f["stop_answer"]
    kinds = [(e["kind"], e["uav"]) for e in f["gcs"]["events"]]
    assert ("uav_restarted", 2) in kinds and ("rejoin_start", 2) in kinds, kinds
    assert f["gcs"]["links"]["2"]["restarts"] == 1 and f["gcs"]["links"]["2"]["started"]
    t2 = _texts(wd / "gcs_link2.tlog", 2)
    t_up = _first(t2, "onboard UAV 2 up", after=f["t_restart"])
    t_rejoin = _first(t2, "rejoining at mission time", after=f["t_restart"])
    assert t_up is not None and t_rejoin is not None, t2
    # the new process: gains and map applied (the map by the ground's whole-map CRC), then flying
    m = f["uav"][2]
    assert m["gains_version"] >= 1 and m["map_version"] == 1
    assert m["map_receiver"]["applied"] == 1 and m["map_receiver"]["bad_checksum"] == 0
    rows = [(ts, msg) for ts, msg in read_tlog(wd / "gcs_link2.tlog") if ts >= f["t_restart"]]
    acks = [msg for _, msg in rows if msg.get_type() == "UAVF_MAP_ACK" and msg.get_srcSystem() == 2 and msg.status == APPLIED]
    assert acks and all(a.version == 1 for a in acks)
    states = [msg.time_boot_ms / 1000.0 for ts, msg in rows if ts >= t_rejoin and msg.get_type() == "UAVF_STATE_ENU"
              and msg.get_srcSystem() == 2 and msg.source_system == 2]
    end_s = f["mission_s_at_stop"] - 2.0
    assert states and max(states) >= end_s, "UAV 2 flew (and reported states) until the operator's stop"
    tr = np.array(m["trajectory"])
    assert tr[0, 0] > T_FAULT_S and tr[-1, 0] >= end_s, "the new process flew the rest of the mission"
    assert tr[-1, 0] - tr[0, 0] >= FLOWN_AFTER_REJOIN_S
    t_seen = _first(_texts(wd / "gcs_link1.tlog", 255), "UAV 2 restarted", after=f["t_restart"])
    assert t_seen is not None, "the ground told the fleet"
    _print_times("a: onboard restart", {
        "process up after restart": t_up - f["t_restart"], "ground uav_restarted after up": t_seen - t_up,
        "rejoin start after up": t_rejoin - t_up,
    })


def test_a_others_announce_it_lost_then_back(onboard_restart: dict[str, Any]) -> None:
    f = onboard_restart
    wd = f["wd"]
    times: dict[str, float | None] = {}
    for sid in (1, 3):
        texts = _texts(wd / f"gcs_link{sid}.tlog", sid)
        lost = _first(texts, "neighbour 2 lost", after=f["t_kill"])
        back = _first(texts, "neighbour 2 back", after=f["t_kill"])
        assert lost is not None and back is not None and lost < back, texts
        times[f"UAV {sid}: lost after kill"] = lost - f["t_kill"]
        times[f"UAV {sid}: back after restart"] = back - f["t_restart"]
    _print_times("a: neighbours", times)


def test_a_no_separation_below_the_limit(onboard_restart: dict[str, Any]) -> None:
    gap = _min_separation_m(onboard_restart["track"], _all_pairs(IDS))
    assert gap >= SEPARATION_MIN_M, f"two UAVs came within {gap:.1f} m"


def test_a_no_process_left_running(onboard_restart: dict[str, Any]) -> None:
    assert len(onboard_restart["pids"]) == 2 * len(IDS) + 3  # relay, gcs, 3 + 1 onboard, 3 vehicles
    assert [p for p in onboard_restart["pids"] if _alive(p)] == []


# ====================================================================== b: a built-in vehicle killed
FLIGHT_B_S = 24.0


@pytest.fixture(scope="module")
def vehicle_killed(tmp_path_factory: pytest.TempPathFactory, sped_up_process_run: type) -> dict[str, Any]:
    wd = tmp_path_factory.mktemp("fault_vehicle_killed")
    mission, sc = _mission(wd, FLIGHT_B_S)
    run: ProcessRun = sped_up_process_run(wd, mission, IDS, duration_s=FLIGHT_B_S, speedup=SPEEDUP,
                                          onboard_args=["--config", str(wd / "onboard.yaml")])
    out: dict[str, Any] = {"wd": wd, "sc": sc}
    with _vehicles(wd, sc, run) as vehicles:
        try:
            run.start()
            _wait(lambda: _mission_time_s(wd, 3) >= T_FAULT_S, "UAV 3 flying", run)
            out["t_kill"] = time.time()
            os.killpg(vehicles[3].pid, signal.SIGKILL)
            vehicles[3].wait(timeout=30.0)
        finally:
            out.update(_finish(run, list(vehicles.values()), FLIGHT_B_S))
    out.update(gcs=run.gcs_metrics(), uav=run.onboard_metrics(),
               track=fleet_track({sid: wd / f"gcs_link{sid}.tlog" for sid in IDS}, IDS))
    return out


def test_b_onboard_detects_the_stale_autopilot_and_holds(vehicle_killed: dict[str, Any]) -> None:
    f = vehicle_killed
    m = f["uav"][3]
    assert m["autopilot_stale_cycles"] > 0
    stale = [e for e in m["events"] if "autopilot telemetry stale" in e["text"] and "HOLD" in e["text"]]
    assert len(stale) == 1, m["events"]
    # a stale position is never offered: the last state of UAV 3 the ground received is from before the kill, on
    # UAV 3's mission clock: at least AUTOPILOT_STALE_S before the failsafe, which fires that long after the last
    # telemetry (a stale state offered on would carry a time up to the failsafe's)
    last_s = max(msg.time_boot_ms / 1000.0 for _, msg in read_tlog(f["wd"] / "gcs_link3.tlog")
                 if msg.get_type() == "UAVF_STATE_ENU" and msg.get_srcSystem() == 3 and msg.source_system == 3)
    t_failsafe_s = stale[0]["t_s"] - m["t_start_s"]
    print(f"\nb: last state of UAV 3 at mission {last_s:.2f} s, failsafe at {t_failsafe_s:.2f} s")
    assert last_s <= t_failsafe_s - 0.9 * AUTOPILOT_STALE_S, (last_s, t_failsafe_s)


def test_b_onboard_process_survives_its_autopilot_loss(vehicle_killed: dict[str, Any]) -> None:
    f = vehicle_killed
    texts = _texts(f["wd"] / "gcs_link3.tlog", 3)
    t_stale = _first(texts, "autopilot telemetry stale", after=f["t_kill"])
    assert t_stale is not None, texts  # the failsafe announced to the ground
    _print_times("b: vehicle killed", {"onboard stale/HOLD after kill": t_stale - f["t_kill"]})
    assert f["onboard_status"][3] is None, f"uavf onboard of UAV 3 ended with status {f['onboard_status'][3]}"


def test_b_the_others_announce_it_lost_and_keep_flying(vehicle_killed: dict[str, Any]) -> None:
    f = vehicle_killed
    wd = f["wd"]
    assert f["status"] == 0, (wd / "gcs.log").read_text()[-2000:]
    times: dict[str, float | None] = {}
    for sid in (1, 2):
        texts = _texts(wd / f"gcs_link{sid}.tlog", sid)
        lost = _first(texts, "neighbour 3 lost", after=f["t_kill"])
        assert lost is not None, texts
        times[f"UAV {sid}: neighbour 3 lost after kill"] = lost - f["t_kill"]
        tr = np.array(f["uav"][sid]["trajectory"])
        assert tr[-1, 0] >= FLIGHT_B_S - 2.0, "flew to the end"
        v = np.linalg.norm(tr[tr[:, 0] > T_FAULT_S + 3.0, 3:5], axis=1)
        assert v.size and v.min() > 4.0, "kept flying the course (8 m/s), not holding"
    _print_times("b: neighbours", times)
    gap = _min_separation_m(f["track"], [(1, 2)])
    assert gap >= SEPARATION_MIN_M, f"UAVs 1 and 2 came within {gap:.1f} m"


def test_b_ground_announces_the_uav_lost(vehicle_killed: dict[str, Any]) -> None:
    # UAV 3's onboard process survives (its hold is reported, not fatal) and keeps its heartbeats, but sends no
    # state of its own: the ground's "no state for uav_lost_s" rule announces it
    f = vehicle_killed
    lost = [e for e in f["gcs"]["events"] if e["kind"] == "uav_lost" and e["uav"] == 3]
    assert len(lost) == 1, f["gcs"]["events"]
    t_told = _first(_texts(f["wd"] / "gcs_link1.tlog", 255), "UAV 3 lost", after=f["t_kill"])
    assert t_told is not None, "STATUSTEXT to the fleet"
    _print_times("b: ground", {"uav_lost to the fleet after kill": t_told - f["t_kill"]})


def test_b_no_process_left_running(vehicle_killed: dict[str, Any]) -> None:
    assert len(vehicle_killed["pids"]) == 2 * len(IDS) + 2
    assert [p for p in vehicle_killed["pids"] if _alive(p)] == []


# ====================================================================== c: ground station killed, restarted
#: long enough for any restart; the operator's ``stop`` ends the flight (see ``ground_restart``)
FLIGHT_C_S = 120.0


@pytest.fixture(scope="module")
def ground_restart(tmp_path_factory: pytest.TempPathFactory, sped_up_process_run: type) -> dict[str, Any]:
    """Ground killed and restarted, then an operator obstacle; the operator's ``stop`` ends the flight.

    The mission is long (``FLIGHT_C_S``) and the flight ends once every UAV applied the new map, so how
    long the restarted ground takes to come up on a loaded machine cannot end the mission before the
    operator's command (fresh-clone CI of 49db897: the 24 s mission was over before the command).
    """
    wd = tmp_path_factory.mktemp("fault_ground_restart")
    mission, sc = _mission(wd, FLIGHT_C_S)
    port, token, gcs_args = _operator_port(wd)
    run: ProcessRun = sped_up_process_run(
        wd, mission, IDS, duration_s=FLIGHT_C_S, speedup=SPEEDUP, onboard_args=["--config", str(wd / "onboard.yaml")],
        gcs_args=["--journal", str(wd / "gcs_journal.jsonl"), *gcs_args])
    out: dict[str, Any] = {"wd": wd, "sc": sc}
    try:
        run.start()
        _wait(lambda: min(_mission_time_s(wd, sid) for sid in IDS) >= T_FAULT_S, "every UAV flying", run)
        out["versions_before"] = [r["version"] for r in _journal(wd, "map")]
        out["t_kill"] = time.time()
        run.kill_gcs()
        time.sleep(1.0)
        out["t_restart"] = time.time()
        run.restart_gcs()
        _wait(lambda: _adopted_in_log(wd) or _adopted(wd), "gcs: mission adopted", run)
        out["t_adopted_seen"] = time.time()
        out["answer"] = _operator(port, token, "obstacle " + " ".join(f"{v:g}" for v in OBSTACLE_XY))
        if out["answer"].get("ok"):
            v_new = int(out["answer"]["map_version"])
            _wait(lambda: all(_map_version(wd, sid) == v_new for sid in IDS), "every UAV on the new map", run)
            _wait(lambda: all(_reported_version(wd, sid) == v_new for sid in IDS), "every UAV reporting the new map", run)
        out["mission_s_at_stop"] = min(_mission_time_s(wd, sid) for sid in IDS)
        out["stop_answer"] = _operator(port, token, "stop")
    finally:
        out.update(_finish(run, [], FLIGHT_C_S))
    out.update(gcs=run.gcs_metrics(), uav=run.onboard_metrics(),
               track=fleet_track({sid: wd / f"gcs_link{sid}.tlog" for sid in IDS}, IDS),
               maps=_journal(wd, "map"), acks=_journal(wd, "ack"))
    return out


def _adopted_in_log(wd: Path) -> bool:
    """The restarted ground logged the adoption (only a restarted ground adopts; the log is cheap to read)."""
    try:
        return "mission adopted" in (wd / "gcs.log").read_text()
    except OSError:
        return False


def _reported_version(wd: Path, sid: int) -> int:
    """The map version of UAV ``sid``'s latest UAVF_LINK_STATUS in its tlog (-1: none yet)."""
    cur = [msg.map_version for _, msg in read_tlog(wd / f"uav{sid}.tlog")
           if msg.get_type() == "UAVF_LINK_STATUS" and msg.get_srcSystem() == sid]
    return int(cur[-1]) if cur else -1


def _map_version(wd: Path, sid: int) -> int:
    """The map version in UAV ``sid``'s metrics file (-1: none yet)."""
    try:
        return int(json.loads((wd / f"uav{sid}_metrics.json").read_text()).get("map_version", -1))
    except (OSError, ValueError, TypeError):
        return -1


def _journal(wd: Path, kind: str) -> list[dict[str, Any]]:
    """The journal's records of type ``kind``, read only (``MapJournal.open`` would truncate a torn tail)."""
    path = wd / "gcs_journal.jsonl"
    if not path.exists():
        return []
    return [r for line in path.read_text().splitlines() if line.endswith("}") and (r := json.loads(line)).get("t") == kind]


def _adopted(wd: Path) -> bool:
    try:
        return any(e["kind"] == "mission_adopted" for e in json.loads((wd / "gcs_metrics.json").read_text())["events"])
    except (OSError, ValueError, KeyError):
        return False


def test_c_restarted_ground_adopts_the_running_mission(ground_restart: dict[str, Any]) -> None:
    f = ground_restart
    wd = f["wd"]
    assert f["status"] == 0, (wd / "gcs.log").read_text()[-2000:]
    assert f["stop_answer"] == {"ok": True}, f["stop_answer"]
    assert f["mission_s_at_stop"] < FLIGHT_C_S, "ended by the operator's stop, not by the mission duration"
    kinds = [e["kind"] for e in f["gcs"]["events"]]
    assert "mission_adopted" in kinds, f["gcs"]["events"]
    assert "rejoin_start" not in kinds, "the UAVs were flying: no start sent again"
    for sid in IDS:
        tr = np.array(f["uav"][sid]["trajectory"])
        assert tr[-1, 0] >= f["mission_s_at_stop"] - 2.0, "flew until the operator's stop"
        assert np.all(np.diff(tr[:, 0]) > 0), "mission time never went back (no second start)"
    times: dict[str, float | None] = {}
    for sid in IDS:
        texts = _texts(wd / f"gcs_link{sid}.tlog", sid)
        lost = _first(texts, "ground link lost", after=f["t_kill"])
        times[f"UAV {sid}: ground link lost after kill"] = None if lost is None else lost - f["t_kill"]
        if lost is None:  # the ground was back within the UAV's ground-lost time (3 s of mission time): never lost
            continue
        back = _first(texts, "ground link back", after=lost)
        assert back is not None, texts
        times[f"UAV {sid}: ground link back after restart"] = back - f["t_restart"]
    _print_times("c: ground restart", times)


def test_c_no_map_version_reused_and_the_new_obstacle_applied_once_by_every_uav(ground_restart: dict[str, Any]) -> None:
    f = ground_restart
    wd = f["wd"]
    assert f["answer"]["ok"] is True, f["answer"]
    v_new = int(f["answer"]["map_version"])
    versions = [r["version"] for r in f["maps"]]
    assert versions == sorted(set(versions)), f"a map version issued twice: {versions}"
    assert f["versions_before"] and v_new > max(f["versions_before"])
    for sid in IDS:
        m = f["uav"][sid]
        assert m["map_version"] == v_new and m["map_receiver"]["bad_checksum"] == 0
        # what the UAV reported it flies on, in order: never back, each version applied once
        cur = [msg.map_version for _, msg in read_tlog(wd / f"uav{sid}.tlog")
               if msg.get_type() == "UAVF_LINK_STATUS" and msg.get_srcSystem() == sid]
        assert cur == sorted(cur) and v_new in cur, cur
        distinct = sorted({v for v in cur if v > 0})
        assert m["map_receiver"]["applied"] == len(distinct), (m["map_receiver"], distinct)
        # the ground journalled the UAV's APPLIED of the new version (its lanes' content CRC)
        assert [a["version"] for a in f["acks"] if a["uav"] == sid].count(v_new) == 1, f["acks"]


def test_c_no_separation_below_the_limit(ground_restart: dict[str, Any]) -> None:
    gap = _min_separation_m(ground_restart["track"], _all_pairs(IDS))
    assert gap >= SEPARATION_MIN_M, f"two UAVs came within {gap:.1f} m"


def test_c_no_process_left_running(ground_restart: dict[str, Any]) -> None:
    assert len(ground_restart["pids"]) == len(IDS) + 3  # relay, gcs twice, 3 onboard
    assert [p for p in ground_restart["pids"] if _alive(p)] == []


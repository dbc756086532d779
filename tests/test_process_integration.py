"""Acceptance of issue 6: ground station + 4 onboard processes + 4 simulated links as separate OS processes.

The paper's obstacle scenario (Sec. IV-A/C, ``sitl_scenarios/paper_obstacles.yaml``)
shortened to 51 s of flight (the first 51 s of ``sitl_scenarios/paper_obstacles_short.yaml``): the UAVs start a few metres off
their square slots, form, meet a known obstacle (the paper's A, switch to
danger mode, break formation), detect a pop-up obstacle (the paper's D) with
their simulated sensor, report it to the ground, receive the update, fly
around it and regroup.  Everything is checked from what the processes
recorded: the ground station's tlogs (the UAVs' states as received, map acks),
its metrics file, the onboard metrics files (own states at 10 Hz, mode per
cycle) and the relay's byte counters.

Every process runs on a clock ``SPEEDUP`` times faster than the wall clock
(``uavf link/gcs/onboard --speedup``): the checks are on mission time (the
states' own timestamps), on link time (tlog stamps are wall-clock, so their
intervals are scaled by ``SPEEDUP``) and on counters.  The same flight's
behaviour is checked exactly, deterministically, in fast time by
``tests/test_fasttime_stack.py`` (every relayed state counted, map v2 applied
once per UAV with the ground's CRC, clearance, separation, impaired links).
At 4x a clean 2-core run skips 14-20 of ~535 onboard cycles (a late cycle is
dropped, never run twice) and no neighbour state is ever stale.

``uavf sim`` flies the same mission file (fast time, one process):
formed at 7.5 s, danger at 10.7 s, regrouped (error < 1 m for good) at 50.3 s,
closest approach 10.1 m to A and 10.2 m to D, 11.1 m between UAVs.  (The onboard
processes fly the mission file's MPC; with the ``486`` profile the regroup takes
~3 s longer than this 51 s flight allows: 2.7 m error at the end in ``uavf sim``.)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from onboard.geometry.planar import distance_point_polygon
from onboard.link.batch import expand
from onboard.link.mapsync import APPLIED
from onboard.mission.schema import load_scenario
from sitl_scenarios.process_run import ProcessRun, fleet_track, read_tlog, window_peak_b_s

pytestmark = pytest.mark.integration

#: The 68 s shortened scenario's first 60 s, without its pass criteria (this test checks its own).
SHORT = Path(__file__).resolve().parents[1] / "sitl_scenarios" / "paper_obstacles_short.yaml"
FLIGHT_S = 60.0  # (51 s left the regroup check within about 1 s of the end of the regroup: 2.6 m once on a fresh clone)
CAPACITY_B_S = 11_520.0
#: Every process's clock runs this many times faster than the wall clock.  At 4, a 0.25 s stall of the
#: machine (2 cores, the other test worker beside ten processes) made every UAV's neighbours 1 s stale
#: (a fresh-clone CI run: 2-3 stale cycles on each UAV at once, all loops skipping cycles together); at 2
#: it takes a 0.5 s stall.
SPEEDUP = 2.0
IDS = [1, 2, 3, 4]
#: formed: shape error below this before the first danger phase (as ``uavf sim``), m
FORMED_M = 1.0
#: regrouped: shape error below this at the end of the shortened flight, m
#: (``uavf sim`` is below 1 m from 50.3 s; the relayed states lag by up to a cycle)
REGROUP_M = 2.0


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory, sped_up_process_run: type) -> dict[str, Any]:
    wd = tmp_path_factory.mktemp("process_obstacles")
    mission = wd / "mission.yaml"
    data = yaml.safe_load(SHORT.read_text())
    data.update(name="process_obstacles", duration_s=FLIGHT_S)
    data.pop("criteria")
    mission.write_text(yaml.safe_dump(data, sort_keys=False))
    run: ProcessRun = sped_up_process_run(wd, mission, IDS, duration_s=FLIGHT_S, speedup=SPEEDUP)
    try:
        run.start()
        status = run.wait(FLIGHT_S / SPEEDUP + 45.0)
    finally:
        relay = run.stop()
    t, st = fleet_track({sid: wd / f"gcs_link{sid}.tlog" for sid in IDS}, IDS)
    return {"wd": wd, "mission": load_scenario(mission), "gcs_status": status, "relay": relay,
            "gcs": run.gcs_metrics(), "uav": run.onboard_metrics(), "t": t, "states": st}


def _danger_interval(flown: dict[str, Any]) -> tuple[float, float]:
    """First and last mission time any UAV flew in danger mode (from the onboard metrics)."""
    times = []
    for m in flown["uav"].values():
        tr = np.array(m["trajectory"])
        col = m["trajectory_columns"].index("danger")
        times.append(tr[tr[:, col] > 0.5, 0])
    d = np.concatenate(times)
    assert d.size, "no UAV ever switched to danger mode"
    return float(d.min()), float(d.max())


def test_ground_station_ran_the_mission(flown: dict[str, Any]) -> None:
    assert flown["gcs_status"] == 0, (Path(flown["wd"]) / "gcs.log").read_text()[-2000:]
    assert flown["gcs"]["t_start_s"] is not None
    assert sorted(flown["uav"]) == IDS


def test_every_uav_received_the_map_and_the_popup_update(flown: dict[str, Any]) -> None:
    reports = [r for r in flown["gcs"]["reports"] if "map_version" in r]
    assert len(reports) == 1 and reports[0]["map_version"] == 2, flown["gcs"]["reports"]
    # a UAV stops reporting once the map holds the obstacle; one that sees it later does not report it
    assert len(flown["gcs"]["reports"]) <= 2 * len(IDS), flown["gcs"]["reports"]
    for sid in IDS:
        link = flown["gcs"]["links"][str(sid)]
        assert link["last_status"]["map_version"] == 2 and link["gains_done"]
        acks = [m for _, m in read_tlog(Path(flown["wd"]) / f"gcs_link{sid}.tlog")
                if m.get_type() == "UAVF_MAP_ACK" and m.get_srcSystem() == sid and m.status == APPLIED]
        assert {1, 2} <= {a.version for a in acks}
        # the pop-up travelled as the raw obstacle and the UAV derived the same map (whole-map CRC)
        assert link["map_sender"]["derived_transfers"] == 1 and link["map_sender"]["derive_failures"] == 0
        uav = flown["uav"][sid]
        assert uav["map_version"] == 2 and uav["map_receiver"]["derived"] == 1
        assert uav["map_receiver"]["bad_checksum"] == 0 and uav["map_receiver"]["invalid_content"] == 0


#: a UAV's own state older than this at an instant of :func:`_own_track` fails the test, s (two skipped cycles)
OWN_MAX_AGE_S = 0.35


def _own_track(flown: dict[str, Any], t_s: np.ndarray) -> np.ndarray:
    """Every UAV's own state at the mission times ``t_s``, from its onboard metrics (``(K, N, 4)``).

    The latest state at or before each instant, moved to it with its own velocity.  Not the
    ground's tlogs: they end where the ground station stopped (``FLIGHT_S`` after the start on
    its clock) minus whatever was still in the UAVs' schedulers and the relay then, which is
    more mission time the more loaded the machine is (a check on "the last samples" of the
    ground's record was a check at 49.1-49.5 s instead of 51 s on a loaded machine).
    """
    out = np.zeros((len(t_s), len(IDS), 4))
    for j, sid in enumerate(IDS):
        tr = np.array(flown["uav"][sid]["trajectory"])
        i = np.searchsorted(tr[:, 0], t_s + 1e-9, side="right") - 1
        assert np.all(i >= 0), sid
        age = t_s - tr[i, 0]
        assert age.max() <= OWN_MAX_AGE_S, f"UAV {sid}: no own state for {age.max():.2f} s before {t_s[age.argmax()]:.1f} s"
        out[:, j, :2] = tr[i, 1:3] + tr[i, 3:5] * age[:, None]
        out[:, j, 2:] = tr[i, 3:5]
    return out


def test_formation_formed_broke_and_regrouped(flown: dict[str, Any]) -> None:
    t, st = flown["t"], flown["states"]
    # (nearly: a loaded 2-core CI machine skips a few onboard cycles; 457 of 510 were seen once)
    assert len(t) > 0.8 * FLIGHT_S / 0.1, "the ground received (nearly) every 10 Hz state of every UAV"
    formation = flown["mission"].formation_model()
    err = np.array([formation.error_m(s[:, :2]) for s in st])
    t_on, t_off = _danger_interval(flown)
    assert err[0] > 3.0, "the UAVs start off their slots"
    before = err[t < t_on]
    assert before.size and before.min() < FORMED_M, f"not formed before danger mode at {t_on:.1f} s: {before.min():.2f} m"
    during = err[(t >= t_on) & (t <= t_off)]
    assert during.max() > 10.0, "the formation broke in danger mode"
    assert t_off < FLIGHT_S - 5.0, f"still in danger mode at {t_off:.1f} s"
    # regrouped at the end of the flight: on fixed mission times, from the UAVs' own records (see _own_track)
    t_end = np.arange(FLIGHT_S - 0.5, FLIGHT_S + 1e-9, 0.1)
    end = np.array([formation.error_m(s[:, :2]) for s in _own_track(flown, t_end)])
    assert end.max() < REGROUP_M, f"not regrouped: error {end.max():.2f} m in the last 0.5 s"
    speed = np.linalg.norm(st[:, :, 2:], axis=2)
    lim = flown["mission"].limits
    assert speed.min() > lim.speed_min_m_s * 0.99 and speed.max() < lim.speed_max_m_s * 1.01


def test_tlogs_hold_every_state_the_ground_counted_and_relayed(flown: dict[str, Any]) -> None:
    wd = Path(flown["wd"])
    for sid in IDS:
        own = [m for _, m in read_tlog(wd / f"gcs_link{sid}.tlog")
               if m.get_type() == "UAVF_STATE_ENU" and m.get_srcSystem() == sid]
        assert len(own) == flown["gcs"]["links"][str(sid)]["states_rx"]  # the ground's tlog holds what it counted
        # what the UAV accepted from the ground (relayed states arrive in UAVF_STATE_BATCH frames)
        at_uav = expand([m for _, m in read_tlog(wd / f"uav{sid}.tlog")])
        for src in IDS:
            if src == sid:
                continue
            t = [m.time_boot_ms / 1000.0 for m in at_uav
                 if m.get_type() == "UAVF_STATE_ENU" and m.get_srcSystem() == 255 and m.source_system == src]
            # src's states reached sid over the whole flight, in mission time (counted exactly in fast time)
            assert t and min(t) <= 1.0 and max(t) >= FLIGHT_S - 1.0, (src, sid)


def test_no_obstacle_was_entered(flown: dict[str, Any]) -> None:
    mission = flown["mission"]
    polys = mission.obstacle_polygons()
    for sid, m in flown["uav"].items():
        tr = np.array(m["trajectory"])
        xy = tr[:, 1:3]
        for poly, ob in zip(polys, mission.obstacles, strict=True):
            closest = min(distance_point_polygon(p, poly) for p in xy)
            # no obstacle entered (the check), nor its buffer (uavf sim: 10.0 m)
            assert closest > mission.danger.buffer_m, f"UAV {sid} came within {closest:.1f} m of obstacle {ob.id}"
        # the pop-up obstacle was flown around, not merely never reached
        assert tr[-1, 1] > 950.0


def test_uavs_kept_apart(flown: dict[str, Any]) -> None:
    # the deconfliction runs on the relayed neighbour states (uavf sim: 11.1 m minimum separation)
    st = flown["states"]
    gaps = [np.linalg.norm(st[:, i, :2] - st[:, j, :2], axis=1).min() for i in range(len(IDS)) for j in range(i + 1, len(IDS))]
    assert min(gaps) > 8.0, f"two UAVs came within {min(gaps):.1f} m"


def test_onboard_control_was_healthy(flown: dict[str, Any]) -> None:
    for sid, m in flown["uav"].items():
        cycles = m["cycles"]["cycles"]
        assert m["mpc_fallbacks"] <= 0.01 * cycles, (sid, m["mpc_fallbacks"])
        assert m["link"]["bad_crc"] == 0 and m["link"]["bad_signature"] == 0
        assert cycles + m["cycles"]["skipped"] >= FLIGHT_S / 0.1  # the loop ran the whole flight
        assert m["stale_neighbour_cycles"] == 0, sid


def test_link_never_exceeded_capacity(flown: dict[str, Any]) -> None:
    wd = Path(flown["wd"])
    for sid in IDS:
        frames = read_tlog(wd / f"gcs_link{sid}.tlog")
        # tlog stamps are wall-clock: link time runs SPEEDUP times faster
        up = [(ts * SPEEDUP, len(m.get_msgbuf())) for ts, m in frames if m.get_srcSystem() == 255]
        down = [(ts * SPEEDUP, len(m.get_msgbuf())) for ts, m in frames if m.get_srcSystem() == sid]
        for name, rows in (("up", up), ("down", down)):
            a = np.array(rows)
            peak = window_peak_b_s(a[:, 0], a[:, 1])
            assert peak <= CAPACITY_B_S, f"link {sid} {name}: {peak:.0f} B/s in some 1 s window"
        a = np.array(up)
        steady = a[a[:, 0] > a[0, 0] + 5.0]
        mean = steady[:, 1].sum() / (steady[-1, 0] - steady[0, 0])
        assert mean <= 0.5 * CAPACITY_B_S, f"link {sid}: steady ground->UAV traffic {mean:.0f} B/s"
    for lk in flown["relay"]["links"]:
        for d in ("up", "down"):
            assert lk[d]["overrun"] == 0 and lk[d]["dropped"] == 0

"""``uavf identify`` (issue 16 item 4): the fit recovers known dynamics, and the command flies the built-in vehicle."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl_scenarios.identify.fit import ModelParams, fit, replay, velocity_rms
from sitl_scenarios.identify.program import step_program
from sitl_scenarios.identify.record import FORMAT, read_recording, write_recording


def _synthetic(truth: ModelParams, accel_max: float = 5.0) -> dict:  # type: ignore[type-arg]
    """A recording whose 'autopilot' is the model with ``truth``: open-loop references from the step program."""
    prog = step_program(2.5)
    dt = 0.1
    n = len(prog.t_s)
    p, v = np.zeros(2), np.zeros(2)
    rows = []
    for k in range(n):
        a = prog.accel_enu_m_s2[k]
        v_next = v + a * dt
        rows.append([prog.t_s[k], *a, *p, *v, *a, 0.0, 0.0, 0.0, 0.0])
        p = p + (v + v_next) * dt / 2
        v = v_next
    rec = {"format": FORMAT, "profile": "ardupilot-copter", "params": {"WPNAV_ACCEL": accel_max * 100}, "dt_s": dt,
           "columns": ["t_s", "cmd_e", "cmd_n", "ref_pe", "ref_pn", "ref_ve", "ref_vn", "ref_ae", "ref_an",
                       "pe", "pn", "ve", "vn"], "rows": rows}
    sim = replay(rec, truth, accel_max)
    for row, s in zip(rows, sim, strict=True):
        row[9:13] = s.tolist()
    return rec


def test_fit_recovers_a_known_lag_delay_and_jerk_limit() -> None:
    # a jerk limit that the references' steps reach (15 m/s^3, about ArduCopter's with PSC_JERK_XY 20); with an
    # open-loop reference far below it (3-6 m/s^3) the jerk-limited loop rings and the cost is spiky in the jerk
    truth = ModelParams(tau_s=0.25, delay_s=0.2, jerk_max_m_s3=15.0, kp_1_s=1.0, kv_1_s=2.0)
    rec = _synthetic(truth)
    assert velocity_rms(rec, truth) < 1e-9  # the replay is deterministic
    res = fit(rec, max_evaluations=800)
    assert res.rms_default_m_s > 0.1  # the built-in defaults do not fly like it
    assert res.rms_fitted_m_s < 0.1 * res.rms_default_m_s
    got = res.params
    assert got.tau_s == pytest.approx(0.25, abs=0.03)
    assert got.delay_s == pytest.approx(0.2, abs=0.03)
    assert got.jerk_max_m_s3 == pytest.approx(15.0, rel=0.1)


def test_a_bad_recording_is_refused_with_the_file_named(tmp_path: Path) -> None:
    bad = tmp_path / "r.json"
    bad.write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match="r.json: not a uavf-identify-1 recording"):
        read_recording(bad)
    proc = subprocess.run([sys.executable, "-m", "onboard.program.cli", "identify", "--fit", str(bad), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "not a uavf-identify-1 recording" in proc.stderr
    rec = _synthetic(ModelParams.builtin_default())
    rec["rows"][3][5] = float("nan")
    write_recording(rec, bad)
    with pytest.raises(ValueError, match="non-finite"):
        read_recording(bad)


@pytest.mark.integration
@pytest.mark.timeout(180)
def test_identify_flies_the_builtin_vehicle_and_recovers_its_model(tmp_path: Path) -> None:
    """The whole command against the built-in ArduCopter, whose model is known: the one fitted to real ArduCopter
    (sitl_scenarios/builtin_vehicle/identified/ardupilot-copter.json).  Identifying it gives those numbers back
    (plus the built-in vehicle's own telemetry latency in the delay)."""
    from sitl_scenarios.builtin_vehicle.identified import identified
    from sitl_scenarios.builtin_vehicle.testing import running_vehicle

    out = tmp_path / "id"
    with running_vehicle("ardupilot", prearm_delay_s=1.0) as (_, address):
        proc = subprocess.run([sys.executable, "-m", "onboard.program.cli", "identify", "--autopilot", address, "--profile",
                               "ardupilot-copter", "--out", str(out)], capture_output=True, text=True, timeout=170)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rec = read_recording(out / "recording.json")
    assert rec["params"]["WPNAV_ACCEL"] == 500 and rec["params"]["PSC_JERK_XY"] == 20.0  # the bring-up ran
    doc = json.loads((out / "identified.json").read_text())
    p = doc["params"]
    assert doc["rms_velocity_error_m_s"]["fitted"] <= doc["rms_velocity_error_m_s"]["builtin_default"]
    truth = identified("ardupilot-copter")
    assert truth is not None
    t = truth["params"]
    # the lag and the delay are nearly collinear at these sizes (a 20 ms lag looks much like 20 ms more delay), and
    # on a loaded machine the vehicle's scheduling jitter moves lag between them (CI: tau 0.074 s for 0.021 s):
    # what the recording identifies is their sum, the effective lag, and that the fit flies it at least as well as
    # the true model does
    lag_s = p["tau_s"] + p["delay_s"]
    true_lag_s = t["tau_s"] + t["delay_s"]
    assert true_lag_s - 0.03 <= lag_s <= true_lag_s + 0.12, (p, t)
    rec_truth = velocity_rms(rec, ModelParams(**t), doc["accel_max_m_s2"])
    assert doc["rms_velocity_error_m_s"]["fitted"] <= rec_truth + 1e-6
    assert p["jerk_max_m_s3"] == pytest.approx(t["jerk_max_m_s3"], rel=0.3)
    assert (out / "vehicle.tlog").stat().st_size > 10_000

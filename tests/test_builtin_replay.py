"""The built-in vehicle against real SITL recordings (issue 16 item 4).

``tests/data/sitl/arducopter_bringup.json`` is real ArduCopter 4.7.0-dev SITL flying ``uavf identify``'s steps with the
profile's bring-up parameters (provenance in the file).  Replaying its setpoints into the built-in multicopter as
the vehicle process flies it (the identified parameters of ``sitl_scenarios/builtin_vehicle/identified/``) must
reproduce the velocities ArduCopter reported; the generic model it replaced did not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl_scenarios.builtin_vehicle.dynamics import MulticopterLimits
from sitl_scenarios.builtin_vehicle.identified import apply_identified, identified
from sitl_scenarios.identify.fit import ModelParams, accel_limit_of, replay, velocity_rms
from sitl_scenarios.identify.record import read_recording

DATA = Path(__file__).parent / "data" / "sitl"


def _builtin_params(personality: str) -> ModelParams:
    lim = apply_identified(MulticopterLimits(), personality, "multicopter")
    return ModelParams(lim.tau_s, lim.delay_s, lim.jerk_max_m_s3, lim.kp_1_s, lim.kv_1_s)


def test_builtin_arducopter_replays_the_real_recording() -> None:
    rec = read_recording(DATA / "arducopter_bringup.json")
    assert rec["params"]["WPNAV_ACCEL"] == 500 and rec["params"]["PSC_JERK_XY"] == 20.0
    ours = _builtin_params("ardupilot")
    rms = velocity_rms(rec, ours)
    generic = velocity_rms(rec, ModelParams.builtin_default())
    assert rms <= 0.2  # m/s, over steps up to 2.5 m/s^2 and 5 m/s
    assert generic >= 3.0 * rms  # the model before the fit was this much worse
    doc = identified("ardupilot-copter")
    assert doc is not None and doc["rms_velocity_error_m_s"]["fitted"] == pytest.approx(rms, abs=1e-6)
    cols = rec["columns"]
    arr = np.asarray(rec["rows"])
    sim = replay(rec, ours, accel_limit_of(rec))
    pos_err = np.hypot(sim[:, 0] - arr[:, cols.index("pe")], sim[:, 1] - arr[:, cols.index("pn")])
    assert float(np.max(pos_err)) <= 1.5  # m, over the whole 32 s program (open loop: errors integrate)


def test_the_recordings_are_small_and_say_where_they_came_from() -> None:
    for f in DATA.glob("*.json"):
        assert f.stat().st_size < 100_000
        prov = read_recording(f)["provenance"]
        assert ("ArduCopter" in prov["autopilot"] or "PX4" in prov["autopilot"]) and prov["command"].startswith("uavf identify")

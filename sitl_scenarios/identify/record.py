"""Fly the step program through the adapter and record commands, setpoints and the measured state.

The recording is what the fit (:mod:`.fit`) and the replay test read: per 10 Hz command, its time on the
link's clock, the acceleration command, the position/velocity/acceleration reference the adapter put on the
wire (scenario ENU) and the state the autopilot reported just before.  JSON, rounded to mm (a few tens of kB).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from onboard.autopilot.bringup_params import apply_params, required_params
from onboard.autopilot.clock import clock_sleep
from sitl_scenarios.identify.program import StepProgram

__all__ = ["RecordSettings", "record_steps", "write_recording", "read_recording", "FORMAT"]

_log = logging.getLogger(__name__)
FORMAT = "uavf-identify-1"


@dataclass(frozen=True)
class RecordSettings:
    """How the steps are flown.

    Attributes
    ----------
    altitude_m: take-off height, m.
    speed_max_m_s, accel_max_m_s2: the limits the bring-up sets the autopilot's parameters for (as a mission's).
    settle_s: zero-acceleration commands before the program, s.
    set_params: set the profile's parameters for these limits first (the bring-up's); False: fly the autopilot
        as it is (its parameters are recorded either way).
    """

    altitude_m: float = 10.0
    speed_max_m_s: float = 8.0
    accel_max_m_s2: float = 2.5
    settle_s: float = 3.0
    set_params: bool = True


def record_steps(link: Any, program: StepProgram, settings: RecordSettings, name: str = "uav1") -> dict[str, Any]:
    """Bring ``link`` (an :class:`~onboard.autopilot.adapter.AutopilotLink`) up, fly ``program``, hold; the recording."""
    s = settings
    link.wait_ready(90.0)
    reqs = required_params(link.profile, 0.5, s.speed_max_m_s, s.accel_max_m_s2)
    if s.set_params:
        params = apply_params(name, reqs, link.get_param, link.set_param)
    else:
        params = {r.name: v for r in reqs if (v := link.get_param(r.name)) is not None}
    st = link.state()
    if not st.armed:
        if not link.profile.is_px4:
            link.start_guided()
        link.arm(90.0)
        link.takeoff(s.altitude_m, 60.0)
    link.start_offboard()
    clock = link.clock
    dt = float(program.t_s[1] - program.t_s[0])
    zeros = np.zeros(2)
    t0 = clock.now_s()
    while clock.now_s() - t0 < s.settle_s:
        link.send_acceleration(zeros, clock.now_s())
        clock_sleep(clock, dt)
    rows: list[list[float]] = []
    start = clock.now_s()
    for k, a in enumerate(program.accel_enu_m_s2):
        target = start + float(program.t_s[k])
        clock_sleep(clock, max(0.0, target - clock.now_s()))
        now = clock.now_s()
        st = link.state()
        sp = link.send_acceleration(a, now)
        ref = sp.reference
        rows.append([now - start, *a[:2], *ref.position_enu_m[:2], *ref.velocity_enu_m_s[:2], *ref.accel_enu_m_s2[:2],
                     *st.position_enu_m[:2], *st.velocity_enu_m_s[:2]])
    link.hold()
    arr = np.array(rows)
    return {
        "format": FORMAT,
        "profile": link.profile.name,
        "provenance": {
            "recorded_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "machine": platform.platform(), "address": str(getattr(link, "address", "")),
        },
        "params": params,
        "settings": {"altitude_m": s.altitude_m, "speed_max_m_s": s.speed_max_m_s, "accel_max_m_s2": s.accel_max_m_s2},
        "dt_s": dt,
        "columns": ["t_s", "cmd_e", "cmd_n", "ref_pe", "ref_pn", "ref_ve", "ref_vn", "ref_ae", "ref_an",
                    "pe", "pn", "ve", "vn"],
        "rows": np.round(arr, 3).tolist(),
    }


def write_recording(rec: dict[str, Any], path: Path, **provenance: Any) -> None:
    """Write ``rec`` (with extra provenance fields) as compact JSON, atomically."""
    rec = dict(rec)
    rec["provenance"] = {**rec.get("provenance", {}), **provenance}
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(rec, separators=(",", ":")) + "\n")
    tmp.replace(path)


def read_recording(path: Path) -> dict[str, Any]:
    """A recording written by :func:`write_recording`; ValueError naming the file if it is not one."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable recording ({exc})") from None
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} recording")
    rows = rec.get("rows")
    if not isinstance(rows, list) or len(rows) < 20 or any(len(r) != len(rec["columns"]) for r in rows):
        raise ValueError(f"{path}: rows missing or of the wrong width")
    if not all(math.isfinite(x) for r in rows for x in r):
        raise ValueError(f"{path}: non-finite values")
    return rec

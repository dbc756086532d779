"""Built-in vehicle dynamics fitted to real autopilot SITL recordings (``uavf identify``), one JSON per profile.

``ardupilot-copter.json``: real ArduCopter 4.7.0-dev SITL with the profile's bring-up parameters, fitted to
``tests/data/sitl/arducopter_bringup.json`` (provenance inside).  The built-in vehicle of that personality and
airframe flies these numbers (:func:`apply_identified`) unless started with ``--no-identified``.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from importlib.resources import files
from typing import Any

from sitl_scenarios.builtin_vehicle.dynamics import MulticopterLimits

__all__ = ["identified", "apply_identified", "PROFILE_OF"]

#: (personality, airframe) -> the profile name of its identified file
PROFILE_OF = {("ardupilot", "multicopter"): "ardupilot-copter", ("px4", "multicopter"): "px4-copter"}


def identified(profile: str) -> dict[str, Any] | None:
    """The identified document of ``profile``, or None when none is committed."""
    res = files(__name__).joinpath(f"{profile}.json")
    if not res.is_file():
        return None
    doc: dict[str, Any] = json.loads(res.read_text())
    return doc


def apply_identified(limits: MulticopterLimits, personality: str, airframe: str) -> MulticopterLimits:
    """``limits`` with the fitted lag, delay, jerk limit and gains of this personality (unchanged if none)."""
    profile = PROFILE_OF.get((personality, airframe))
    doc = identified(profile) if profile else None
    if doc is None:
        return limits
    p = doc["params"]
    jerk = p.get("jerk_max_m_s3")
    return replace(limits, tau_s=float(p["tau_s"]), delay_s=float(p["delay_s"]), kp_1_s=float(p["kp_1_s"]),
                   kv_1_s=float(p["kv_1_s"]), jerk_max_m_s3=math.inf if jerk is None else float(jerk),
                   extrapolate_setpoint=bool(doc.get("extrapolate_setpoint", False)))

"""Opening the onboard program's vehicle: the in-process model or an autopilot, and its bring-up.

A configured function, not a subclass: ``uavf onboard`` (and through it
``uavf run``, which starts exactly that program) calls :func:`open_vehicle`
with the settings of its config file:

1. connect with the mission origin (every state and setpoint is ENU about it)
   and, if asked, a ``.tlog`` of the vehicle link;
2. wait for HEARTBEAT, vehicle type, EKF origin and a position;
   then make the autopilot's parameters fit the mission's limits
   (:mod:`onboard.autopilot.bringup_params`: read every one, set those that are not right, check the
   echoes; refused with the parameter named if the autopilot lacks one), unless ``check_params`` is off;
3. if ``takeoff_alt_m > 0`` and the vehicle is on the ground (disarmed):
   GUIDED first on ArduCopter, arm (retrying through pre-arm failures),
   take off to ``takeoff_alt_m``;
4. fixed-wing with ``prestream``: start the acceleration stream at once (the
   node streams straight-and-level until the mission start), so the aircraft
   keeps its course instead of circling in its loiter mode.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard.mission.schema import Scenario
from onboard.ports import Clock, Vehicle

__all__ = ["BringupSettings", "open_vehicle"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BringupSettings:
    """How the onboard program opens and brings up its vehicle (fields of :class:`OnboardConfig`)."""

    autopilot: str
    profile: str
    system_id: int
    target_system: int | None
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    ready_timeout_s: float = 30.0
    takeoff_alt_m: float = 0.0
    arm_timeout_s: float = 60.0
    takeoff_timeout_s: float = 60.0
    vehicle_tlog: str = ""
    prestream: bool = False
    check_params: bool = True


def open_vehicle(b: BringupSettings, mission: Scenario, index: int, clock: Clock) -> Vehicle:
    """The vehicle port for ``b.autopilot`` (``direct``: the in-process model at the mission's initial state)."""
    if b.autopilot == "direct":
        from onboard.autopilot.direct import DirectVehicle

        init = mission.initial_states()[index]
        d = mission.dimension
        return DirectVehicle(init[:d], init[d:], mission.limits.accel_max_m_s2, clock=clock.now_s)
    from dataclasses import replace

    from onboard.autopilot import GeoOrigin, connect
    from onboard.autopilot.adapter import LinkSettings
    from onboard.autopilot.fixedwing import FixedWingSettings
    from onboard.autopilot.profiles import PROFILES
    from onboard.autopilot.reference import ReferenceLimits

    name = f"uav{b.system_id}"
    fw = FixedWingSettings()
    prof = PROFILES.get(b.profile)
    if prof is not None and prof.airspeed_command:  # airspeed targets within the mission's band (the bring-up checks it)
        fw = replace(fw, min_speed_m_s=mission.limits.speed_min_m_s, max_speed_m_s=mission.limits.speed_max_m_s)
    link = connect(
        b.autopilot, b.profile, target_system=b.target_system,
        origin=GeoOrigin(b.origin_lat_deg, b.origin_lon_deg, b.origin_alt_m), name=name,
        settings=LinkSettings(tlog_path=Path(b.vehicle_tlog) if b.vehicle_tlog else None, fixedwing=fw,
                              limits=ReferenceLimits.for_mission(mission.limits.speed_max_m_s, mission.limits.accel_max_m_s2)),
        connect_timeout_s=b.ready_timeout_s, clock=clock,
    )
    try:
        link.wait_ready(b.ready_timeout_s)
        st = link.state()
        _log.info("UAV %s ready: armed=%s mode=%s position %s", name, st.armed, st.mode, np.round(st.position_enu_m, 1))
        if b.check_params:
            _apply_profile_params(link, mission, name)
        if b.takeoff_alt_m > 0 and not st.armed:
            profile = getattr(link, "profile", None)
            if profile is not None and not profile.is_px4 and profile.takeoff_mode is None:
                link.start_guided()  # ArduCopter: GUIDED before arming and takeoff
            link.arm(b.arm_timeout_s)
            link.takeoff(b.takeoff_alt_m, b.takeoff_timeout_s)
            _log.info("UAV %s took off to %.1f m", name, b.takeoff_alt_m)
        profile = getattr(link, "profile", None)
        if b.prestream and profile is not None and profile.airframe != "multicopter":
            link.start_offboard()
    except BaseException:
        link.close()
        raise
    return link


def _apply_profile_params(link: Vehicle, mission: Scenario, name: str) -> None:
    """Make the autopilot's parameters fit the mission's limits (:func:`onboard.autopilot.bringup_params.apply_params`)."""
    import math

    from onboard.autopilot.bringup_params import apply_params, required_params
    from onboard.autopilot.roles import Param

    profile = getattr(link, "profile", None)
    if profile is None or not isinstance(link, Param):
        return
    lim = mission.limits
    cruise = float(mission.formation.speed_m_s) if mission.formation.shape != "none" else None
    settings = getattr(link, "settings", None)
    bank = math.degrees(settings.fixedwing.max_bank_rad) if settings is not None else None
    req = required_params(profile, lim.speed_min_m_s, lim.speed_max_m_s, lim.accel_max_m_s2, cruise, bank)
    got = apply_params(name, req, link.get_param, link.set_param)
    _log.info("UAV %s parameters: %s", name, ", ".join(f"{k}={v:g}" for k, v in got.items()))

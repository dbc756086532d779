"""Autopilot personalities of the built-in vehicle: ids, ports, flight-mode encoding.

Internal flight modes are strings (``manual``, ``hold``, ``guided``, ``takeoff``,
``land``, ``rtl``); each personality maps them onto its HEARTBEAT ``custom_mode``.

* PX4: ``custom_mode = main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h);
  OFFBOARD = main 6; AUTO (4) sub LOITER 3 ("Hold"), TAKEOFF 2, LAND 6, RTL 5;
  POSCTL = main 3; MANUAL = main 1.
* ArduCopter: STABILIZE 0, GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17 (takeoff runs inside GUIDED).
* ArduPlane: MANUAL 0, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

__all__ = ["Personality", "personality_for", "PERSONALITIES", "AIRFRAMES", "px4_custom_mode"]

PERSONALITIES = ("px4", "ardupilot")
AIRFRAMES = ("multicopter", "fixedwing")


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 HEARTBEAT ``custom_mode`` for a main/sub mode pair."""
    return (main_mode << 16) | (sub_mode << 24)


@dataclass(frozen=True)
class Personality:
    """How one autopilot family presents itself on MAVLink.

    Attributes
    ----------
    name: ``px4`` or ``ardupilot``.
    airframe: ``multicopter`` or ``fixedwing``.
    autopilot: MAV_AUTOPILOT value in HEARTBEAT.
    mav_type: MAV_TYPE value in HEARTBEAT.
    modes: internal mode -> custom_mode.
    initial_mode: internal mode after boot.
    """

    name: str
    airframe: str
    autopilot: int
    mav_type: int
    modes: dict[str, int]
    initial_mode: str

    @property
    def is_px4(self) -> bool:
        """True for the PX4 personality."""
        return self.name == "px4"

    def custom_mode(self, mode: str) -> int:
        """HEARTBEAT custom_mode of an internal mode (takeoff inside GUIDED on ArduCopter)."""
        if mode in self.modes:
            return self.modes[mode]
        return self.modes["guided"]

    def mode_from_command(self, param1: float, param2: float, param3: float) -> str | None:
        """Internal mode requested by MAV_CMD_DO_SET_MODE / SET_MODE, or None if unknown."""
        if not (math.isfinite(param2) and math.isfinite(param3)):
            return None
        if self.is_px4:
            wanted = px4_custom_mode(int(param2), int(param3))
        else:
            wanted = int(param2)
        for name, value in self.modes.items():
            if value == wanted:
                return name
        return None

    def base_port(self) -> int:
        """Port of instance 0: PX4 sends to UDP 14540 (+i); ArduPilot serves TCP 5760 (+10 i)."""
        return 14540 if self.is_px4 else 5760

    def default_port(self, instance: int) -> int:
        """Default port of an instance (PX4: UDP peer port 14540 + i; ArduPilot: TCP 5760 + 10 i)."""
        return 14540 + instance if self.is_px4 else 5760 + 10 * instance


def personality_for(name: str, airframe: str) -> Personality:
    """The personality for ``name`` in :data:`PERSONALITIES` and ``airframe`` in :data:`AIRFRAMES`."""
    if name not in PERSONALITIES:
        raise ValueError(f"unknown personality {name!r}; expected one of {PERSONALITIES}")
    if airframe not in AIRFRAMES:
        raise ValueError(f"unknown airframe {airframe!r}; expected one of {AIRFRAMES}")
    mav_type = mav.MAV_TYPE_QUADROTOR if airframe == "multicopter" else mav.MAV_TYPE_FIXED_WING
    if name == "px4":
        modes = {
            "manual": px4_custom_mode(1),
            "position": px4_custom_mode(3),
            "guided": px4_custom_mode(6),
            "hold": px4_custom_mode(4, 3),
            "takeoff": px4_custom_mode(4, 2),
            "land": px4_custom_mode(4, 6),
            "rtl": px4_custom_mode(4, 5),
        }
        return Personality("px4", airframe, mav.MAV_AUTOPILOT_PX4, mav_type, modes, "hold")
    if airframe == "multicopter":
        modes = {"manual": 0, "guided": 4, "hold": 5, "rtl": 6, "land": 9, "brake": 17}
        return Personality("ardupilot", airframe, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav_type, modes, "manual")
    modes = {"manual": 0, "rtl": 11, "hold": 12, "takeoff": 13, "guided": 15}
    return Personality("ardupilot", airframe, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav_type, modes, "manual")

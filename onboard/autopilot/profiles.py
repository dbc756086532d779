"""Autopilot profiles: which messages, type_masks and modes each autopilot accepts.

SET_POSITION_TARGET_LOCAL_NED ``type_mask`` bits (MAVLink POSITION_TARGET_TYPEMASK):
X/Y/Z ignore 1/2/4, VX/VY/VZ 8/16/32, AX/AY/AZ 64/128/256, FORCE 512, YAW 1024, YAW_RATE 2048.

===========  ======  =======================================================
mask         value   meaning
===========  ======  =======================================================
PVA          3072    position + velocity + acceleration (yaw, yaw rate ignored)
POS          3576    position only
VEL          3527    velocity only
ACC          3135    acceleration only
POS_ACC      3128    position + acceleration, no velocity: ArduCopter rejects it (brakes)
===========  ======  =======================================================

The adapter sends only :attr:`Profile.setpoint_mask` and checks it against
:attr:`Profile.accepted_masks` before every send.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

__all__ = [
    "Profile",
    "PROFILES",
    "get_profile",
    "MASK_PVA",
    "MASK_POS",
    "MASK_VEL",
    "MASK_ACC",
    "MASK_POS_ACC",
    "ATT_MASK_IGNORE_RATES",
    "ATT_MASK_ROLL_PITCH",
    "ATT_MASK_ROLL_PITCH_NO_THRUST",
]

MASK_PVA = 3072
MASK_POS = 3576
MASK_VEL = 3527
MASK_ACC = 3135
MASK_POS_ACC = 3128
#: SET_ATTITUDE_TARGET type_mask: ignore body roll/pitch/yaw rates, use attitude + thrust.
ATT_MASK_IGNORE_RATES = 0b00000111
#: SET_ATTITUDE_TARGET type_mask for ArduPlane: "attitude" ignored and the yaw-rate bit set, so
#: ArduPlane takes roll and pitch from the quaternion (its rate bits name the fields used) and
#: not the yaw, which GUIDED would apply as a direct rudder command (centidegrees, +-4500 =
#: full rudder): with the full quaternion real ArduPlane SITL banked as commanded but held a
#: heading of +-180 deg instead of turning (docs/sitl.md).
ATT_MASK_ROLL_PITCH = 0b10000100
#: ArduPlane with its own speed loop: roll and pitch as above, the thrust field ignored too (bit 6), so that
#: TECS holds the airspeed target of MAV_CMD_GUIDED_CHANGE_SPEED (ArduPlane forces a throttle it is sent)
ATT_MASK_ROLL_PITCH_NO_THRUST = 0b11000100

_COPTER_TYPES = frozenset(
    {
        mav.MAV_TYPE_QUADROTOR, mav.MAV_TYPE_HEXAROTOR, mav.MAV_TYPE_OCTOROTOR, mav.MAV_TYPE_TRICOPTER,
        mav.MAV_TYPE_COAXIAL, mav.MAV_TYPE_HELICOPTER, mav.MAV_TYPE_DODECAROTOR,
    }
)
_PLANE_TYPES = frozenset({mav.MAV_TYPE_FIXED_WING})


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Profile:
    """What one autopilot/airframe pair accepts.

    Attributes
    ----------
    name: profile name (``px4-copter``, ``ardupilot-copter``, ``ardupilot-plane``, ``px4-plane``).
    autopilot: expected HEARTBEAT MAV_AUTOPILOT.
    vehicle_types: acceptable HEARTBEAT MAV_TYPE values.
    airframe: ``multicopter`` (position targets) or ``fixedwing`` (attitude targets).
    modes: mode name -> HEARTBEAT custom_mode.
    guided_mode: name of the mode the adapter flies in (PX4 ``offboard``, ArduPilot ``guided``).
    hold_mode: safe mode for :meth:`hold` and the watchdog.
    takeoff_mode: for ArduPlane, the mode that takes off; None: MAV_CMD_NAV_TAKEOFF.
    accepted_masks: SET_POSITION_TARGET_LOCAL_NED type_masks the autopilot follows.
    setpoint_mask: the one the adapter sends.
    stream_before_mode: PX4: setpoints must stream before the switch to Offboard.
    autopilot_timeout_s: the autopilot's own setpoint timeout (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT), s.
    takeoff_param7_amsl: PX4: NAV_TAKEOFF param7 is AMSL altitude; ArduPilot: relative, m.
    takeoff_alt_param: the parameter the takeoff mode climbs to, set before the takeoff (ArduPlane
        ``TKOFF_ALT``, m above home: real ArduPlane SITL in TAKEOFF climbs to it, default 50 m,
        whatever the caller asked for); None: the takeoff command carries the altitude.
    attitude_mask: SET_ATTITUDE_TARGET type_mask of the fixed-wing setpoints.
    airspeed_command: fixed-wing: the longitudinal command goes as an airspeed target
        (MAV_CMD_GUIDED_CHANGE_SPEED, slewed), held by the autopilot's own speed loop, instead of a thrust.
    """

    name: str
    autopilot: int
    vehicle_types: frozenset[int]
    airframe: str
    modes: dict[str, int]
    guided_mode: str
    hold_mode: str
    takeoff_mode: str | None
    accepted_masks: frozenset[int]
    setpoint_mask: int
    stream_before_mode: bool
    autopilot_timeout_s: float
    takeoff_param7_amsl: bool
    takeoff_alt_param: str | None = None
    attitude_mask: int = ATT_MASK_IGNORE_RATES
    airspeed_command: bool = False

    @property
    def is_px4(self) -> bool:
        """True for PX4 profiles."""
        return bool(self.autopilot == mav.MAV_AUTOPILOT_PX4)

    def set_mode_params(self, mode: str) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE params 1-3 for a mode name."""
        custom = self.modes[mode]
        if self.is_px4:
            return float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float((custom >> 16) & 0xFF), float((custom >> 24) & 0xFF)
        return float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom), 0.0

    def mode_name(self, custom_mode: int) -> str:
        """Mode name of a HEARTBEAT custom_mode (``custom:N`` if unknown)."""
        for name, value in self.modes.items():
            if value == custom_mode:
                return name
        if self.is_px4:
            return f"px4:{(custom_mode >> 16) & 0xFF}.{(custom_mode >> 24) & 0xFF}"
        return f"custom:{custom_mode}"


_PX4_MODES = {
    "manual": _px4(1), "altitude": _px4(2), "position": _px4(3), "offboard": _px4(6),
    "hold": _px4(4, 3), "takeoff": _px4(4, 2), "land": _px4(4, 6), "rtl": _px4(4, 5), "mission": _px4(4, 4),
}

PROFILES: dict[str, Profile] = {
    "px4-copter": Profile(
        "px4-copter", mav.MAV_AUTOPILOT_PX4, _COPTER_TYPES, "multicopter", _PX4_MODES, "offboard", "hold", None,
        frozenset({MASK_PVA, MASK_POS, MASK_VEL, MASK_ACC, MASK_POS_ACC}), MASK_PVA, True, 1.0, True,
    ),
    "ardupilot-copter": Profile(
        "ardupilot-copter", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, _COPTER_TYPES, "multicopter",
        {"stabilize": 0, "alt_hold": 2, "auto": 3, "guided": 4, "loiter": 5, "rtl": 6, "land": 9, "brake": 17},
        # safe mode BRAKE, not LOITER: real ArduCopter SITL in LOITER without an RC input descends at ~2.5 m/s
        # (throttle low), BRAKE holds position and altitude without a pilot (docs/sitl.md)
        "guided", "brake", None, frozenset({MASK_PVA, MASK_POS, MASK_VEL, MASK_ACC}), MASK_PVA, False, 3.0, False,
    ),
    "ardupilot-plane": Profile(
        "ardupilot-plane", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, _PLANE_TYPES, "fixedwing",
        {"manual": 0, "circle": 1, "fbwa": 5, "auto": 10, "rtl": 11, "loiter": 12, "takeoff": 13, "guided": 15},
        "guided", "loiter", "takeoff", frozenset(), 0, False, 3.0, False, "TKOFF_ALT", ATT_MASK_ROLL_PITCH,
    ),
    # experimental: the longitudinal command as an airspeed target held by TECS (docs/sitl.md: on real ArduPlane
    # SITL it flew paper_square worse than the thrust path, so it is not the default)
    "ardupilot-plane-airspeed": Profile(
        "ardupilot-plane-airspeed", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, _PLANE_TYPES, "fixedwing",
        {"manual": 0, "circle": 1, "fbwa": 5, "auto": 10, "rtl": 11, "loiter": 12, "takeoff": 13, "guided": 15},
        "guided", "loiter", "takeoff", frozenset(), 0, False, 3.0, False, "TKOFF_ALT", ATT_MASK_ROLL_PITCH_NO_THRUST,
        airspeed_command=True,
    ),
    "px4-plane": Profile(
        "px4-plane", mav.MAV_AUTOPILOT_PX4, _PLANE_TYPES, "fixedwing", _PX4_MODES, "offboard", "hold", None,
        frozenset(), 0, True, 1.0, True,
    ),
}


def get_profile(name: str) -> Profile:
    """The profile called ``name``; ``ValueError`` listing the choices otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown autopilot profile {name!r}; expected one of {sorted(PROFILES)}") from None

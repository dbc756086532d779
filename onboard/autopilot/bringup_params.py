"""The autopilot parameters the controller's limits depend on, per profile (pure), and their bring-up.

The MPC commands accelerations up to ``limits.accel_max_m_s2`` and speeds up to ``speed_max_m_s``; the
autopilot's own controller clips and shapes what it is sent, with parameters whose defaults are not the
mission's.  Measured on real ArduCopter SITL (docs/sitl.md): with ``WPNAV_ACCEL`` at its default 250 cm/s²,
equal to a scenario's 2.5 m/s² limit, GUIDED's jerk-limited shaping (``AC_PosControl::
input_pos_vel_accel_NE``, accel ``WPNAV_ACCEL``, jerk ``PSC_JERK_XY``) had no headroom to correct, the
achieved acceleration lagged the command by about 0.7 s and two copters passed 0.15 m apart.

:func:`required_params` says, per profile, what each parameter must be and why; :func:`apply_params` makes
the autopilot agree before anything flies (read, then set what is not right and check the echo) or raises
:class:`~onboard.autopilot.errors.ParamMismatchError` naming the parameter.  Three kinds:

* ``set``: exactly this value (a timeout the adapter's own timing relies on);
* ``min``: at least this value; a larger one the user chose is kept;
* ``max``: at most this value.

Parameters of the autopilot's own shaping and timing (``adjust``: WPNAV_ACCEL, PSC_JERK_XY, GUID_TIMEOUT,
TKOFF_DIST, the cruise airspeed, ...) are set.  Parameters that describe what the airframe may do (airspeed
band, bank and tilt limits) are only checked: a mission that asks for more is refused with the parameter
named, because raising an airframe's limit is the owner's decision, not the flight software's.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from onboard.autopilot.errors import ParamMismatchError
from onboard.autopilot.profiles import Profile

__all__ = ["ParamRequirement", "required_params", "apply_params", "ACCEL_HEADROOM", "G_M_S2"]

_log = logging.getLogger(__name__)

G_M_S2 = 9.80665
#: the autopilot's acceleration limit over the MPC's: room for its own correction on top of the command
ACCEL_HEADROOM = 2.0
#: speed limits over the MPC's
SPEED_HEADROOM = 1.1


@dataclass(frozen=True)
class ParamRequirement:
    """One parameter the bring-up makes right.

    Attributes
    ----------
    name: parameter id (at most 16 characters).
    kind: ``set`` (exactly), ``min`` (at least) or ``max`` (at most).
    value: the value (in the autopilot's units, as its parameter table has them).
    why: what depends on it.
    adjust: set it when it does not fit (True), or refuse to fly (False: an airframe limit).
    """

    name: str
    kind: str
    value: float
    why: str
    adjust: bool = True

    def satisfied(self, current: float) -> bool:
        """True when ``current`` meets the requirement (``set``: within 1e-4 relative)."""
        if not math.isfinite(current):
            return False
        if self.kind == "min":
            return current >= self.value - 1e-6 * max(1.0, abs(self.value))
        if self.kind == "max":
            return current <= self.value + 1e-6 * max(1.0, abs(self.value))
        return abs(current - self.value) <= 1e-4 * max(1.0, abs(self.value))


def required_params(profile: Profile, speed_min_m_s: float, speed_max_m_s: float, accel_max_m_s2: float,
                    cruise_speed_m_s: float | None = None, max_bank_deg: float | None = None) -> tuple[ParamRequirement, ...]:
    """What ``profile``'s autopilot must have for a mission with these limits (SI units in, autopilot units out).

    Parameters
    ----------
    profile: the adapter profile.
    speed_min_m_s, speed_max_m_s, accel_max_m_s2: the mission's limits (``limits:`` of the scenario).
    cruise_speed_m_s: fixed-wing: the formation speed (the autopilot's cruise airspeed).
    max_bank_deg: fixed-wing: the bank the adapter may command (``FixedWingSettings.max_bank_rad``).
    """
    a_cmd = ACCEL_HEADROOM * accel_max_m_s2
    tilt_deg = math.degrees(math.atan2(a_cmd, G_M_S2))
    v_lim = SPEED_HEADROOM * speed_max_m_s
    timeout = profile.autopilot_timeout_s
    out: list[ParamRequirement] = []
    if profile.name == "ardupilot-copter":
        out += [
            ParamRequirement("WPNAV_ACCEL", "min", round(100.0 * a_cmd),
                             f"GUIDED shapes the target with this acceleration limit (cm/s^2): {ACCEL_HEADROOM:g} x the "
                             f"mission's {accel_max_m_s2:g} m/s^2 leaves room to correct"),
            ParamRequirement("WPNAV_SPEED", "min", round(100.0 * v_lim),
                             f"GUIDED's speed limit (cm/s) above the mission's {speed_max_m_s:g} m/s"),
            ParamRequirement("PSC_JERK_XY", "min", round(min(20.0, 8.0 * accel_max_m_s2), 1),
                             "GUIDED's jerk limit (m/s^3, range 1-20): the mission's acceleration reversed in "
                             "0.25 s (default 5: 1 s at 2.5 m/s^2, the 0.7 s lag measured)"),
            ParamRequirement("ANGLE_MAX", "min", round(100.0 * tilt_deg),
                             f"lean angle (cdeg) for {a_cmd:g} m/s^2", adjust=False),
            ParamRequirement("GUID_TIMEOUT", "set", timeout, "the adapter's stream-loss assumption (s)"),
        ]
    elif profile.name in ("ardupilot-plane", "ardupilot-plane-airspeed"):
        cruise = cruise_speed_m_s if cruise_speed_m_s is not None else 0.5 * (speed_min_m_s + speed_max_m_s)
        out += [
            ParamRequirement("AIRSPEED_MIN", "max", math.floor(speed_min_m_s),
                             f"the mission flies down to {speed_min_m_s:g} m/s", adjust=False),
            ParamRequirement("AIRSPEED_MAX", "min", math.ceil(speed_max_m_s),
                             f"the mission flies up to {speed_max_m_s:g} m/s", adjust=False),
            ParamRequirement("AIRSPEED_CRUISE", "set", round(cruise, 2), "the formation speed (TECS's target "
                             "between commands)"),
            ParamRequirement("TKOFF_DIST", "min", 2000.0,
                             "TAKEOFF climbs straight this far, then circles (default 200 m: the planes turned away "
                             "from the course)"),
        ]
        if max_bank_deg is not None:
            out.append(ParamRequirement("ROLL_LIMIT_DEG", "min", math.ceil(max_bank_deg),
                                        "the bank the adapter commands for the mission's turns", adjust=False))
    elif profile.name == "px4-copter":
        # Offboard trajectory setpoints go to PositionControl unshaped (MPC_ACC_HOR* shape the manual and
        # auto modes only): the limits that apply are the velocity and the tilt
        out += [
            ParamRequirement("MPC_XY_VEL_MAX", "min", round(v_lim, 2),
                             f"the position controller's speed limit above the mission's {speed_max_m_s:g} m/s"),
            ParamRequirement("MPC_TILTMAX_AIR", "min", round(tilt_deg, 1), f"tilt (deg) for {a_cmd:g} m/s^2", adjust=False),
            ParamRequirement("COM_OF_LOSS_T", "set", timeout, "the adapter's stream-loss assumption (s)"),
        ]
    elif profile.name == "px4-plane":
        cruise = cruise_speed_m_s if cruise_speed_m_s is not None else 0.5 * (speed_min_m_s + speed_max_m_s)
        out += [
            ParamRequirement("FW_AIRSPD_MIN", "max", math.floor(speed_min_m_s), f"down to {speed_min_m_s:g} m/s", adjust=False),
            ParamRequirement("FW_AIRSPD_MAX", "min", math.ceil(speed_max_m_s), f"up to {speed_max_m_s:g} m/s", adjust=False),
            ParamRequirement("FW_AIRSPD_TRIM", "set", round(cruise, 2), "the formation speed"),
            ParamRequirement("COM_OF_LOSS_T", "set", timeout, "the adapter's stream-loss assumption (s)"),
        ]
        if max_bank_deg is not None:
            out.append(ParamRequirement("FW_R_LIM", "min", math.ceil(max_bank_deg), "the commanded bank", adjust=False))
    return tuple(out)


def apply_params(name: str, requirements: Sequence[ParamRequirement], get: Callable[[str], float | None],
                 set_: Callable[[str, float], None]) -> dict[str, float]:
    """Make the autopilot meet ``requirements``; the values it has afterwards, per parameter.

    ``get(name)`` reads a parameter (None: the autopilot does not have it), ``set_(name, value)`` sets one
    and checks the echo (raising if not taken).  Every requirement is read first and nothing is set until all
    are known to exist, so an autopilot without one of them (another firmware, another version) is refused
    as a whole with the parameter named, before any value changed.
    """
    current: dict[str, float] = {}
    for r in requirements:
        v = get(r.name)
        if v is None:
            raise ParamMismatchError(f"UAV {name}: the autopilot has no parameter {r.name} ({r.why}); is the "
                                     "profile right for this firmware?", r.name)
        current[r.name] = v
    refused = [r for r in requirements if not r.adjust and not r.satisfied(current[r.name])]
    if refused:
        r = refused[0]
        rel = {"min": "at least", "max": "at most", "set": "exactly"}[r.kind]
        raise ParamMismatchError(
            f"UAV {name}: {r.name} is {current[r.name]:g}, the mission needs {rel} {r.value:g} ({r.why}); set it on the "
            "autopilot if the airframe can, or change the mission's limits"
            + (f" (also {', '.join(x.name for x in refused[1:])})" if len(refused) > 1 else ""), r.name)
    for r in requirements:
        if r.satisfied(current[r.name]):
            continue
        _log.info("UAV %s: %s %g -> %g (%s)", name, r.name, current[r.name], r.value, r.why)
        set_(r.name, r.value)
        current[r.name] = r.value
    return current

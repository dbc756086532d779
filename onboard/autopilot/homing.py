"""RTL and LAND of the model vehicles that have no autopilot of their own (pure, no I/O).

:class:`~onboard.autopilot.direct.DirectVehicle` (``uavf onboard`` without MAVLink) and the fast-time
:class:`~sitl_scenarios.fasttime.vehicles.ModelVehicle` fly this guidance when told
``return_to_launch()`` / ``land()``, in the mission's ENU frame, as the built-in vehicle's
RTL and LAND do (``docs/mavlink.md``, "RTL and LAND"), in simpler form:

* **multicopter** (the double integrator): RTL flies home (its start position) at its current
  altitude, speed- and acceleration-limited, stops above it, then LANDs: in 3-D it descends at
  :attr:`HomingSettings.land_speed_m_s` to the ground (``z = 0``) and disarms on touchdown; in 2-D
  (no altitude) it stops and disarms.  LAND does the same where the vehicle is.
* **fixed wing**: RTL circles home at its speed, at :attr:`HomingSettings.loiter_radius_m` or the
  tightest circle the acceleration limit allows (``1.2 v^2 / a``), whichever is larger; LAND is not
  possible (no landing sequence), the backends refuse it.

The guidance: a velocity reference toward the target that can still stop there
(``min(speed, sqrt_controller(distance))``, ArduPilot's square-root controller, at 80 % of the
acceleration limit), then ``a = clip(kv (v_ref - v), accel)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["HomingSettings", "HomingFlight", "homing_accel", "LANDED"]

FloatArray = NDArray[np.float64]

#: The mode a model vehicle is in after a LAND touched down (disarmed).
LANDED = "landed"


@dataclass(frozen=True)
class HomingSettings:
    """Guidance of RTL and LAND.

    Attributes
    ----------
    speed_m_s: horizontal speed limit of the return, m/s.
    accel_m_s2: acceleration limit, m/s².
    land_speed_m_s: descent speed of LAND (3-D), m/s.
    loiter_radius_m: fixed wing: smallest radius of the circle above home, m.
    kp_1_s, kv_1_s: position and velocity gains, 1/s.
    arrive_m: RTL ends (LAND begins) this close to home horizontally, m, ...
    arrive_speed_m_s: ... and this slow, m/s.
    ground_z_m: the ground's ENU altitude, m (3-D).
    """

    speed_m_s: float = 8.0
    accel_m_s2: float = 2.5
    land_speed_m_s: float = 0.7
    loiter_radius_m: float = 60.0
    kp_1_s: float = 0.5
    kv_1_s: float = 1.2
    arrive_m: float = 1.0
    arrive_speed_m_s: float = 0.3
    ground_z_m: float = 0.0


def _sqrt_controller(error_m: float, kp_1_s: float, accel_m_s2: float) -> float:
    """Speed toward a target ``error_m`` away that can still stop there at ``accel_m_s2`` (ArduPilot's
    sqrt_controller): ``kp e`` near it, ``sqrt(2 a (e - a / (2 kp^2)))`` beyond ``a / kp^2``, m/s."""
    linear_m = accel_m_s2 / (kp_1_s * kp_1_s)
    if error_m <= linear_m:
        return kp_1_s * error_m
    return math.sqrt(2.0 * accel_m_s2 * (error_m - 0.5 * linear_m))


def _clip(x: FloatArray, limit: float) -> FloatArray:
    n = float(np.linalg.norm(x))
    return x * (limit / n) if n > limit > 0.0 else x


def homing_accel(
    mode: str, position_m: FloatArray, velocity_m_s: FloatArray, anchor_m: FloatArray, *, fixedwing: bool,
    settings: HomingSettings = HomingSettings(), loiter_speed_m_s: float | None = None,
) -> tuple[FloatArray, str]:
    """The ENU acceleration (m/s², as many components as ``position_m``) of ``mode`` now, and the next mode.

    Parameters
    ----------
    mode: ``rtl`` or ``land``.
    position_m, velocity_m_s: the vehicle's ENU state (2 or 3 components), m and m/s.
    anchor_m: RTL: home; LAND: where the descent began (ENU, m).
    fixedwing: circle home (RTL only).
    loiter_speed_m_s: fixed wing: the speed it circles at, m/s (default: its speed now).

    Returns
    -------
    (accel, mode): ``mode`` stays, or ``rtl`` becomes ``land`` above home (multicopter), or ``land``
    becomes :data:`LANDED` on touchdown (3-D) / at a stop (2-D).
    """
    s = settings
    p = np.asarray(position_m, dtype=float)
    v = np.asarray(velocity_m_s, dtype=float)
    home = np.asarray(anchor_m, dtype=float)
    d = p.shape[0]
    if mode not in ("rtl", "land"):
        raise ValueError(f"homing mode must be rtl or land, got {mode!r}")
    if fixedwing:
        if mode != "rtl":
            raise ValueError("a fixed wing has no LAND without a landing sequence")
        rel = p[:2] - home[:2]
        dist = max(float(np.linalg.norm(rel)), 1e-6)
        radial = rel / dist
        tangent = np.array([-radial[1], radial[0]])  # counter-clockwise
        speed = loiter_speed_m_s if loiter_speed_m_s is not None else max(float(np.linalg.norm(v[:2])), 1.0)
        r_m = max(s.loiter_radius_m, 1.2 * speed * speed / s.accel_m_s2)  # no tighter than the turn the limit allows
        ang = math.atan((dist - r_m) / (0.5 * r_m))  # 0 on the circle, -> pi/2 far out
        v_ref = speed * (math.cos(ang) * tangent - math.sin(ang) * radial)
        a = np.zeros(d)
        a[:2] = _clip(s.kv_1_s * (v_ref - v[:2]), s.accel_m_s2)
        return a, "rtl"
    target = p.copy()
    target[:2] = home[:2]
    v_ref = np.zeros(d)
    err = target[:2] - p[:2]
    dist = float(np.linalg.norm(err))
    if dist > 1e-9:
        v_ref[:2] = err * (min(s.speed_m_s, _sqrt_controller(dist, s.kp_1_s, 0.8 * s.accel_m_s2)) / dist)
    nxt = mode
    if mode == "rtl":
        if d == 3:
            v_ref[2] = 0.0  # return at the current altitude
        if float(np.linalg.norm(target[:2] - p[:2])) < s.arrive_m and float(np.linalg.norm(v)) < s.arrive_speed_m_s:
            nxt = "land"
    else:
        if d == 3:
            v_ref[2] = -s.land_speed_m_s
            if p[2] <= s.ground_z_m:
                nxt = LANDED
        elif float(np.linalg.norm(v)) < 0.1 and float(np.linalg.norm(target - p)) < s.arrive_m:
            nxt = LANDED
    a = _clip(s.kv_1_s * (v_ref - v), s.accel_m_s2)
    return a, nxt


class HomingFlight:
    """One RTL or LAND flown over a dynamics model (``position_m``, ``velocity_m_s``, ``step(accel, dt_s)``).

    Parameters
    ----------
    mode: ``rtl`` or ``land``.
    home_m: the vehicle's home (its start position), ENU m.
    position_m: where the vehicle is now (LAND descends here), ENU m.
    fixedwing: circle home instead of landing (RTL only).
    settings: the guidance.
    """

    def __init__(self, mode: str, home_m: FloatArray, position_m: FloatArray, *, fixedwing: bool,
                 settings: HomingSettings = HomingSettings()) -> None:
        if mode not in ("rtl", "land") or (fixedwing and mode == "land"):
            raise ValueError(f"no {mode!r} for a {'fixed wing' if fixedwing else 'multicopter'}")
        self.mode = mode
        self.home_m = np.asarray(home_m, dtype=float).copy()
        self.fixedwing = fixedwing
        self.settings = settings
        self._anchor = self.home_m if mode == "rtl" else np.asarray(position_m, dtype=float).copy()
        #: fixed wing: the speed it had when RTL began, held while circling, m/s
        self._loiter_speed_m_s: float | None = None

    @property
    def landed(self) -> bool:
        """True once LAND touched down (the vehicle is disarmed and stays where it is)."""
        return self.mode == LANDED

    def fly(self, dynamics: Any, dt_s: float, substep_s: float = 0.05) -> None:
        """Integrate ``dt_s`` of the guidance (in sub-steps of at most ``substep_s``); nothing once landed."""
        n = max(1, int(math.ceil(dt_s / substep_s - 1e-9)))
        h = dt_s / n
        for _ in range(n):
            if self.landed:
                return
            p = np.asarray(dynamics.position_m, dtype=float)
            v = np.asarray(dynamics.velocity_m_s, dtype=float)
            if self.fixedwing and self._loiter_speed_m_s is None:
                self._loiter_speed_m_s = max(float(np.linalg.norm(v[:2])), 1.0)
            a, nxt = homing_accel(self.mode, p, v, self._anchor, fixedwing=self.fixedwing, settings=self.settings,
                                  loiter_speed_m_s=self._loiter_speed_m_s)
            if nxt == LANDED:
                self.mode = LANDED
                if p.shape[0] == 3:
                    p = p.copy()
                    p[2] = max(p[2], self.settings.ground_z_m)
                    _set(dynamics, "position_m", p)
                _set(dynamics, "velocity_m_s", np.zeros_like(p))
                return
            if nxt == "land" and self.mode == "rtl":
                self.mode = "land"
                self._anchor = self.home_m.copy()
            dynamics.step(a, h)


def _set(dynamics: Any, name: str, value: FloatArray) -> None:
    try:
        setattr(dynamics, name, value)
    except AttributeError:  # a model whose state is read-only (the fixed-wing model never lands)
        pass

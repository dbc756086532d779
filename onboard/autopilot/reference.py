"""Consistent position/velocity/acceleration references from acceleration commands (pure).

PX4 and ArduPilot follow a setpoint best when position, velocity and acceleration
agree.  Each command ``a`` (scenario ENU, m/s^2) at time ``t`` advances the
reference as a double integrator over ``dt = t - t_prev``::

    v_ref+ = sat(v_ref + a dt)            speed limit
    p_ref+ = p_ref + (v_ref + v_ref+) dt / 2

and the position reference is kept within ``leash_m`` of the measured position, so
the reference can never run away from a vehicle that cannot follow.  A 2-D
command holds ``hold_altitude_m`` (vertical reference: that altitude, zero speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

__all__ = ["ReferenceLimits", "Reference", "ReferenceIntegrator"]


@dataclass(frozen=True)
class ReferenceLimits:
    """Clamps applied before anything is sent.

    Attributes
    ----------
    max_speed_xy_m_s: horizontal speed limit, m/s.
    max_speed_z_m_s: vertical speed limit, m/s.
    max_accel_xy_m_s2: horizontal acceleration limit, m/s^2.
    max_accel_z_m_s2: vertical acceleration limit, m/s^2.
    leash_m: largest distance between position reference and measured position, m.
    max_dt_s: longest integration step; a longer gap restarts from the measured state, s.
    """

    max_speed_xy_m_s: float = 12.0
    max_speed_z_m_s: float = 3.0
    max_accel_xy_m_s2: float = 5.0
    max_accel_z_m_s2: float = 3.0
    leash_m: float = 5.0
    max_dt_s: float = 0.5

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ReferenceLimits.{name} must be a positive number, got {value}")

    @classmethod
    def for_mission(cls, speed_max_m_s: float, accel_max_m_s2: float) -> ReferenceLimits:
        """The clamps for a mission with these limits: what the bring-up requires of the autopilot.

        Horizontal speed ``SPEED_HEADROOM`` x ``speed_max_m_s`` (WPNAV_SPEED / MPC_XY_VEL_MAX are
        raised to it), horizontal acceleration ``ACCEL_HEADROOM`` x ``accel_max_m_s2`` (WPNAV_ACCEL).
        The defaults (12 m/s) clipped a 25 m/s mission's references: the MPC planned speeds the
        adapter never sent (paper_square on copters flew 12 m/s and weaved against its 17.9 m/s
        speed floor).  The vertical clamps stay the defaults.
        """
        from onboard.autopilot.bringup_params import ACCEL_HEADROOM, SPEED_HEADROOM

        return cls(max_speed_xy_m_s=SPEED_HEADROOM * speed_max_m_s, max_accel_xy_m_s2=ACCEL_HEADROOM * accel_max_m_s2)


@dataclass(frozen=True)
class Reference:
    """One setpoint in scenario ENU: position m, velocity m/s, acceleration m/s^2."""

    position_enu_m: NDArray[np.float64]
    velocity_enu_m_s: NDArray[np.float64]
    accel_enu_m_s2: NDArray[np.float64]
    t_s: float


def _clip_xy(v: NDArray[np.float64], limit: float) -> NDArray[np.float64]:
    n = math.hypot(v[0], v[1])
    if n > limit:
        v[0:2] *= limit / n
    return v


class ReferenceIntegrator:
    """Integrates acceleration commands into consistent references.

    Parameters
    ----------
    limits: clamps.
    """

    def __init__(self, limits: ReferenceLimits) -> None:
        self.limits = limits
        self._ref: Reference | None = None
        self.hold_altitude_m: float | None = None

    def reset(self, position_enu_m: npt.ArrayLike, velocity_enu_m_s: npt.ArrayLike, t_s: float) -> Reference:
        """Start from a measured state (zero acceleration)."""
        p = np.array(position_enu_m, dtype=float)
        v = _clip_xy(np.array(velocity_enu_m_s, dtype=float), self.limits.max_speed_xy_m_s)
        self._ref = Reference(p, v, np.zeros(3), t_s)
        if self.hold_altitude_m is None:
            self.hold_altitude_m = float(p[2])
        return self._ref

    def invalidate(self) -> None:
        """Forget the reference: the next :meth:`step` starts from the measured state, on the caller's clock."""
        self._ref = None

    @property
    def current(self) -> Reference | None:
        """The last reference, or None before :meth:`reset`."""
        return self._ref

    def clamp_accel(self, accel: NDArray[np.float64]) -> NDArray[np.float64]:
        """Apply the acceleration limits to a 3-vector (copy)."""
        a = _clip_xy(accel.astype(float).copy(), self.limits.max_accel_xy_m_s2)
        a[2] = max(-self.limits.max_accel_z_m_s2, min(self.limits.max_accel_z_m_s2, a[2]))
        return a

    def step(
        self,
        accel_enu_m_s2: NDArray[np.float64],
        t_s: float,
        measured_position_enu_m: npt.ArrayLike,
        measured_velocity_enu_m_s: npt.ArrayLike,
    ) -> Reference:
        """Advance the reference with a finite 2-D or 3-D acceleration command at time ``t_s`` (s)."""
        lim = self.limits
        p_meas = np.asarray(measured_position_enu_m, dtype=float)
        two_d = accel_enu_m_s2.shape[0] == 2
        a = self.clamp_accel(np.append(accel_enu_m_s2, 0.0) if two_d else accel_enu_m_s2)
        ref = self._ref
        if ref is None or not (0.0 <= t_s - ref.t_s <= lim.max_dt_s):
            ref = self.reset(p_meas, measured_velocity_enu_m_s, t_s)
        dt = t_s - ref.t_s
        v0 = ref.velocity_enu_m_s
        v1 = v0 + a * dt
        _clip_xy(v1, lim.max_speed_xy_m_s)
        v1[2] = max(-lim.max_speed_z_m_s, min(lim.max_speed_z_m_s, v1[2]))
        p1 = ref.position_enu_m + 0.5 * (v0 + v1) * dt
        if two_d:
            assert self.hold_altitude_m is not None
            p1[2] = self.hold_altitude_m
            v1[2] = 0.0
            a[2] = 0.0
        # once saturated, do not feed forward the part of a that pushes past the limit
        speed = math.hypot(v1[0], v1[1])
        if speed >= lim.max_speed_xy_m_s - 1e-9 and speed > 0:
            along = (a[0] * v1[0] + a[1] * v1[1]) / speed
            if along > 0:
                a[0:2] -= along * v1[0:2] / speed
        d = p1 - p_meas
        dist = float(np.linalg.norm(d))
        if dist > lim.leash_m:
            p1 = p_meas + d * (lim.leash_m / dist)
        self._ref = Reference(p1, v1, a, t_s)
        return self._ref

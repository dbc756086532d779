"""Onboard reference generators: the MPC's future references ``w(k)`` (eq. 18).

Safe mode: the optimal closed loop (eq. 13) propagated from the current
states of all UAVs over the MPC horizon, using the exact discrete transition
computed with the gains (:class:`onboard.control.lqr.SafeModeGains`).  Only the rows
of this UAV are kept, so a step is one small matrix-vector product.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from onboard.control.lqr import SafeModeGains

__all__ = ["SafeModeReference", "CourseHoldReference"]

FloatArray = NDArray[np.float64]


class SafeModeReference:
    """Reference trajectory of one UAV from the safe-mode closed loop.

    Parameters
    ----------
    gains:
        Closed-loop transition ``phi``, ``gamma`` over one control period.
    horizon_steps:
        ``H_z``: number of future samples ``k+1 .. k+H_z``.
    vehicle_index:
        0-based index of this UAV in the formation order.
    """

    def __init__(self, gains: SafeModeGains, horizon_steps: int, vehicle_index: int) -> None:
        if not 0 <= vehicle_index < gains.n_vehicles:
            raise ValueError(f"vehicle_index {vehicle_index} outside 0..{gains.n_vehicles - 1}")
        s = 2 * gains.dim
        rows = slice(vehicle_index * s, (vehicle_index + 1) * s)
        nx = gains.phi.shape[0]
        m = np.empty((horizon_steps, s, nx))
        c = np.empty((horizon_steps, s))
        phi_i = np.eye(nx)
        off = np.zeros(nx)
        for i in range(horizon_steps):
            off = gains.phi @ off + gains.gamma
            phi_i = gains.phi @ phi_i
            m[i] = phi_i[rows]
            c[i] = off[rows]
        self._m = m.reshape(horizon_steps * s, nx)
        self._c = c.reshape(horizon_steps * s)
        self.horizon_steps = horizon_steps
        self.state_size = s

    def step(self, fleet_state: FloatArray) -> FloatArray:
        """References ``(H_z, 2dim)`` ``[p, v]`` of this UAV given all UAVs' states ``(N 2dim,)``."""
        return (self._m @ fleet_state + self._c).reshape(self.horizon_steps, self.state_size)


class CourseHoldReference:
    """Safe-mode reference of a UAV flying on its own: its straight track.

    The track is the line through ``start_m`` along ``velocity_m_s``; the
    references are the predicted flight of a virtual UAV that turns back
    onto the track within ``turn_accel_m_s2`` (see
    :class:`onboard.danger.avoidance.GuidanceReference`), so after an avoidance
    manoeuvre the UAV rejoins its track instead of being asked for an
    impossible velocity step.  Same interface as :class:`SafeModeReference`
    (it reads this UAV's rows of the fleet state).
    """

    def __init__(
        self, start_m: FloatArray, velocity_m_s: FloatArray, dt_s: float, horizon_steps: int, vehicle_index: int,
        turn_accel_m_s2: float, lookahead_m: float = 120.0,
    ) -> None:
        from onboard.danger.avoidance import GuidanceReference

        v = np.asarray(velocity_m_s, dtype=float)
        speed = float(np.linalg.norm(v))
        self.dim = v.shape[0]
        self.vehicle_index = vehicle_index
        p0 = np.asarray(start_m, dtype=float)
        self._track = GuidanceReference(np.vstack([p0, p0 + v / speed * 1e7]), speed, dt_s, horizon_steps,
                                        turn_accel_m_s2, lookahead_m)

    def step(self, fleet_state: FloatArray) -> FloatArray:
        """References ``(H_z, 2dim)`` back onto / along the track."""
        s = 2 * self.dim
        own = fleet_state[self.vehicle_index * s:(self.vehicle_index + 1) * s]
        return self._track.step(own[: self.dim], own[self.dim:])

"""One UAV's flight controller: upper layer (reference) + lower layer (MPC).

Lifecycle (STYLE.md): construct → :meth:`FlightController.setup` →
:meth:`FlightController.step` once per control period.  This is the same
object ``uavf sim`` steps in fast time and the onboard process steps in real
time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.control.lqr import SafeModeGains
from onboard.control.mpc import MpcResult, MpcSettings, MpcTracker, VehicleLimits
from onboard.control.reference import CourseHoldReference, SafeModeReference
from onboard.danger.avoidance import GuidanceReference, LoiterReference, PathReference, separating_halfplanes
from onboard.geometry.planar import ConvexPolygon, PolygonSet

__all__ = ["FlightController", "ControlOutput"]

FloatArray = NDArray[np.float64]

#: Obstacles farther than this from a reference point get no MPC constraint, metres.
HALFPLANE_RANGE_M = 150.0


@dataclass(frozen=True)
class ControlOutput:
    """What one control step produced.

    Attributes
    ----------
    accel_m_s2:
        Acceleration command (ENU) for the autopilot.
    mpc:
        The MPC step's result (solved flag, status, iterations).
    reference:
        ``(H_z, 2dim)`` references the MPC tracked.
    """

    accel_m_s2: FloatArray
    mpc: MpcResult
    reference: FloatArray


class FlightController:
    """Safe-mode control of UAV ``index`` of the formation."""

    def __init__(
        self,
        index: int,
        gains: SafeModeGains | None,
        limits: VehicleLimits,
        mpc_settings: MpcSettings,
        *,
        obstacle_constraints: bool = False,
        hold_velocity_m_s: FloatArray | None = None,
        hold_start_m: FloatArray | None = None,
        dt_s: float | None = None,
        turn_accel_m_s2: float | None = None,
    ) -> None:
        """``gains`` for a formation member; or, for a UAV on its own, its track
        (``hold_start_m``, ``hold_velocity_m_s``), ``dt_s`` and ``turn_accel_m_s2``."""
        if gains is not None:
            self.dim, self.dt_s = gains.dim, gains.dt_s
        elif hold_velocity_m_s is None or dt_s is None:
            raise ValueError("a UAV outside a formation needs hold_velocity_m_s and dt_s")
        else:
            self.dim, self.dt_s = len(hold_velocity_m_s), float(dt_s)
        self.index = index
        self.limits = limits
        self.mpc_settings = mpc_settings
        self._gains = gains
        self._hold = None if hold_velocity_m_s is None else np.asarray(hold_velocity_m_s, dtype=float)
        self._hold_start = None if hold_start_m is None else np.asarray(hold_start_m, dtype=float)
        self._turn_accel = 0.8 * limits.accel_max_m_s2 if turn_accel_m_s2 is None else turn_accel_m_s2
        self._mpc = MpcTracker(self.dim, self.dt_s, limits, mpc_settings, obstacle_constraints=obstacle_constraints)
        self._ref: SafeModeReference | CourseHoldReference | None = None
        self._keep_set: PolygonSet | None = None  # the keep-out polygons, stacked (per map)
        self._u_prev = np.zeros(self.dim)

    def setup(self) -> None:
        """Build the reference propagator and the MPC's QP."""
        h = self.mpc_settings.horizon_steps
        if self._gains is not None:
            self._ref = SafeModeReference(self._gains, h, self.index)
        else:
            assert self._hold is not None
            start = np.zeros(self.dim) if self._hold_start is None else self._hold_start
            self._ref = CourseHoldReference(start, self._hold, self.dt_s, h, self.index, self._turn_accel)
        self._mpc.setup()

    def flown(self, accel_m_s2: FloatArray) -> None:
        """The command actually sent (the safety filter's, when it changed the MPC's): the next step's
        previous input, from which the MPC's rate penalty counts."""
        self._u_prev = np.asarray(accel_m_s2, dtype=float)

    @property
    def obstacle_slack_m(self) -> float:
        """How far the last solved plan had to enter a buffer (its largest obstacle slack), m; 0: the
        obstacle constraints held as hard constraints."""
        slack = self._mpc.last_slack_m
        return float(np.max(slack, initial=0.0)) if slack is not None else 0.0

    @property
    def fallbacks(self) -> int:
        """How many steps used the MPC's safe fallback command."""
        return self._mpc.fallbacks

    def step(
        self,
        fleet_state: FloatArray,
        t_s: float,
        path: GuidanceReference | LoiterReference | PathReference | None = None,
        keep_out: Sequence[ConvexPolygon] = (),
        keep_out_boxes: tuple[FloatArray, FloatArray] | None = None,
    ) -> ControlOutput:
        """Compute this UAV's command.

        Parameters
        ----------
        fleet_state:
            Every UAV's ``[p, v]``, ``(N, 2dim)``, ENU.
        t_s:
            Time now.
        path:
            Danger mode: the planned path to follow (safe mode: None, the
            LQR closed loop gives the references).
        keep_out:
            Buffered obstacles: the MPC keeps every predicted position outside
            the separating half-plane of the nearest one (both modes).
        keep_out_boxes:
            3-D: buffered cuboids as ``(lo (K, 3), hi (K, 3))`` corners, used the same way.
        """
        if self._ref is None:
            raise RuntimeError("FlightController.setup() must be called before step()")
        fleet = np.asarray(fleet_state, dtype=float)
        own = fleet[self.index]
        if path is None:
            reference = self._ref.step(fleet.reshape(-1))
        else:
            reference = path.step(own[: self.dim], own[self.dim:])
        halfplanes = None
        if keep_out:
            if self._keep_set is None or self._keep_set.polygons != tuple(keep_out):
                self._keep_set = PolygonSet(keep_out)  # stacked once per map
            halfplanes = separating_halfplanes(reference[:, : self.dim], self._keep_set, HALFPLANE_RANGE_M)
        elif keep_out_boxes is not None and keep_out_boxes[0].shape[0]:
            from onboard.danger.modes3d import box_halfplanes

            halfplanes = box_halfplanes(reference[:, : self.dim], keep_out_boxes[0], keep_out_boxes[1], HALFPLANE_RANGE_M)
        if halfplanes is not None and not halfplanes[2].any():
            halfplanes = None
        result = self._mpc.step(own, self._u_prev, reference, halfplanes)
        self._u_prev = result.accel_m_s2
        return ControlOutput(accel_m_s2=result.accel_m_s2, mpc=result, reference=reference)

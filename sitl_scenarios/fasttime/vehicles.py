"""Model vehicles behind the :class:`onboard.ports.Vehicle` port, stepped on the simulated clock."""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.autopilot.errors import InvalidSetpointError
from onboard.ports import VehicleState

__all__ = ["ModelVehicle", "Dynamics"]


class Dynamics(Protocol):
    """What the simulator integrates: :class:`onboard.model.vehicle.DoubleIntegrator` or the fixed-wing model."""

    @property
    def position_m(self) -> NDArray[np.float64]: ...

    @property
    def velocity_m_s(self) -> NDArray[np.float64]: ...

    def step(self, accel_m_s2: Any, dt_s: float) -> Any: ...


class ModelVehicle:
    """A model vehicle as an autopilot: paused at its start state until the first command.

    Parameters
    ----------
    dynamics:
        The model (its state is the vehicle's).
    clock:
        Returns the simulated time, s (the state's time stamps).
    accel_max_m_s2:
        Commands are clipped to this norm (the airframe's limit), m/s².
    """

    def __init__(self, dynamics: Dynamics, clock: Any, accel_max_m_s2: float = math.inf) -> None:
        self.dynamics = dynamics
        self._clock = clock
        self._amax = float(accel_max_m_s2)
        self.dim = int(np.asarray(dynamics.position_m).shape[0])
        self.accel_m_s2: NDArray[np.float64] = np.zeros(self.dim)
        self._streaming = False
        self.flying = False
        self.mode = "hold"

    @property
    def streaming(self) -> bool:
        return self._streaming

    def state(self) -> VehicleState:
        t = float(self._clock())
        p = np.zeros(3)
        v = np.zeros(3)
        p[: self.dim] = self.dynamics.position_m
        v[: self.dim] = self.dynamics.velocity_m_s
        yaw = math.atan2(v[1], v[0]) if np.hypot(v[0], v[1]) > 1e-9 else 0.0
        return VehicleState(p, v, yaw, True, self.mode, t, t)

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        self._streaming = True
        self.mode = "offboard"

    def send_acceleration(self, accel_enu_m_s2: ArrayLike, t_s: float) -> NDArray[np.float64]:
        a = np.asarray(accel_enu_m_s2, dtype=float).reshape(-1)[: self.dim]
        if not self._streaming:  # as the adapters: a stopped stream takes no command
            raise InvalidSetpointError(f"not streaming; command at t={t_s} not sent")
        if not np.all(np.isfinite(a)):
            raise InvalidSetpointError(f"non-finite acceleration command {a.tolist()} at t={t_s}")
        n = float(np.linalg.norm(a))
        if n > self._amax:
            a = a * (self._amax / n)
        self.accel_m_s2 = a
        self.flying = True
        return a

    def hold(self, timeout_s: float = 5.0) -> None:
        self._streaming = False
        self.mode = "hold"
        self.accel_m_s2 = np.zeros(self.dim)

    def close(self) -> None:
        self._streaming = False

    def advance(self, dt_s: float) -> None:
        """Integrate the model over ``dt_s`` with the last command (paused before the first)."""
        if self.flying:
            self.dynamics.step(self.accel_m_s2, dt_s)

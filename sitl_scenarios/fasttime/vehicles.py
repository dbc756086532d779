"""Model vehicles behind the :class:`onboard.ports.Vehicle` port, stepped on the simulated clock."""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.autopilot.errors import InvalidSetpointError, LandingRefusedError
from onboard.autopilot.homing import HomingFlight, HomingSettings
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
    airframe:
        ``multicopter`` or ``fixedwing``: how :meth:`return_to_launch` ends (lands at home / circles it)
        and whether :meth:`land` is possible (:mod:`onboard.autopilot.homing`).
    homing:
        The RTL / LAND guidance (default :class:`~onboard.autopilot.homing.HomingSettings`).
    """

    def __init__(self, dynamics: Dynamics, clock: Any, accel_max_m_s2: float = math.inf, *, airframe: str = "multicopter",
                 homing: HomingSettings | None = None) -> None:
        if airframe not in ("multicopter", "fixedwing"):
            raise ValueError(f"airframe must be multicopter or fixedwing, got {airframe!r}")
        self.dynamics = dynamics
        self.airframe = airframe
        self.homing_settings = homing if homing is not None else HomingSettings()
        self.home_m = np.asarray(dynamics.position_m, dtype=float).copy()
        self.homing: HomingFlight | None = None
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
        armed = not (self.homing is not None and self.homing.landed)
        return VehicleState(p, v, yaw, armed, self.mode, t, t)

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        self._streaming = True
        self.homing = None
        self.accel_m_s2 = np.zeros(self.dim)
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
        self.homing = None
        self.mode = "hold"
        self.accel_m_s2 = np.zeros(self.dim)

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        """Stop the stream and fly home (:class:`~onboard.autopilot.homing.HomingFlight`)."""
        self._streaming = False
        self.flying = True
        self.accel_m_s2 = np.zeros(self.dim)
        self.homing = HomingFlight("rtl", self.home_m, np.asarray(self.dynamics.position_m),
                                   fixedwing=self.airframe == "fixedwing", settings=self.homing_settings)
        self.mode = "rtl"

    def land(self, timeout_s: float = 5.0) -> None:
        """Stop the stream and land here; a fixed wing refuses (nothing changes)."""
        if self.airframe == "fixedwing":
            raise LandingRefusedError("fixed wing: no landing sequence")
        self._streaming = False
        self.flying = True
        self.accel_m_s2 = np.zeros(self.dim)
        self.homing = HomingFlight("land", self.home_m, np.asarray(self.dynamics.position_m), fixedwing=False,
                                   settings=self.homing_settings)
        self.mode = "land"

    def close(self) -> None:
        self._streaming = False

    def advance(self, dt_s: float) -> None:
        """Integrate the model over ``dt_s`` with the last command (paused before the first), or RTL / LAND's guidance."""
        if self.homing is not None:
            self.homing.fly(self.dynamics, dt_s)
            self.mode = self.homing.mode
        elif self.flying:
            self.dynamics.step(self.accel_m_s2, dt_s)

"""In-process vehicle backend: the paper's double-integrator airplane behind the adapter's interface.

:class:`DirectVehicle` implements :class:`onboard.ports.Vehicle` (``streaming``,
``state``, ``start_offboard``, ``send_acceleration``, ``hold``, ``close``) and the
:class:`~onboard.autopilot.roles.Telemetry` / :class:`~onboard.autopilot.roles.Action`
roles (``wait_ready``, ``start_guided``, ``arm``, ``takeoff``: no-ops), returns
:class:`onboard.ports.VehicleState` (without importing pymavlink), and steps
:class:`onboard.model.vehicle.DoubleIntegrator` in real
(monotonic) time: each acceleration command is held until the next one, and
the state is propagated exactly (zero-order hold) to the moment it is read.

Before :meth:`DirectVehicle.start_offboard` the vehicle is held at its initial
state (think of a catapult: it leaves at the commanded initial velocity when
the mission starts), so several processes started at slightly different times
begin the flight together.  After :meth:`hold` it flies on at constant velocity.
:meth:`return_to_launch` and :meth:`land` fly :mod:`onboard.autopilot.homing`'s guidance
(home: the initial position; a multicopter lands and disarms, a fixed wing circles home
and refuses to land); :meth:`start_offboard` afterwards takes the commands again.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from onboard.autopilot.errors import InvalidSetpointError, LandingRefusedError
from onboard.autopilot.homing import HomingFlight
from onboard.model.vehicle import DoubleIntegrator
from onboard.ports import VehicleState

__all__ = ["DirectVehicle"]

_log = logging.getLogger(__name__)


class DirectVehicle:
    """A simulated UAV driven directly (no MAVLink), with the adapter's interface.

    Parameters
    ----------
    position_enu_m, velocity_enu_m_s:
        Initial state, scenario ENU, m and m/s (2-D or 3-D).
    accel_max_m_s2:
        Commands are clipped to this norm (the airframe's limit), m/s^2.
    clock:
        Monotonic clock, seconds.
    airframe:
        ``multicopter`` (RTL lands at home) or ``fixedwing`` (RTL circles home, LAND is refused).
    """

    def __init__(
        self,
        position_enu_m: npt.ArrayLike,
        velocity_enu_m_s: npt.ArrayLike,
        accel_max_m_s2: float = np.inf,
        clock: Callable[[], float] = time.monotonic,
        airframe: str = "multicopter",
    ) -> None:
        if airframe not in ("multicopter", "fixedwing"):
            raise ValueError(f"airframe must be multicopter or fixedwing, got {airframe!r}")
        self._model = DoubleIntegrator(np.asarray(position_enu_m, dtype=float), np.asarray(velocity_enu_m_s, dtype=float))
        self._home = self._model.position_m.copy()
        self.airframe = airframe
        self._homing: HomingFlight | None = None
        self._accel = np.zeros(self._model.dim)
        self._amax = float(accel_max_m_s2)
        self._clock = clock
        self._t = clock()
        self._flying = False
        self.mode = "hold"
        self.commands = 0

    def _advance(self) -> float:
        now = self._clock()
        if self._flying and now > self._t:
            if self._homing is not None:
                self._homing.fly(self._model, now - self._t)
                self.mode = self._homing.mode
            else:
                self._model.step(self._accel, now - self._t)
        self._t = now
        return now

    # --------------------------------------------------- adapter interface
    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Nothing to wait for."""

    def start_guided(self, timeout_s: float = 5.0) -> None:
        """No mode to set."""

    def arm(self, timeout_s: float = 60.0) -> None:
        """Always armed."""

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """The model starts airborne."""

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Release the vehicle: from now on it flies (at its initial velocity, then as commanded)."""
        self._advance()
        self._flying = True
        self._homing = None
        self._accel = np.zeros(self._model.dim)
        self.mode = "offboard"
        _log.info("direct vehicle released at %s m, %s m/s", self._model.position_m.round(1).tolist(),
                  self._model.velocity_m_s.round(1).tolist())

    def send_acceleration(self, accel_enu_m_s2: npt.ArrayLike, t_s: float) -> npt.NDArray[np.float64]:
        """Hold ``accel_enu_m_s2`` (ENU, m/s^2) from now on; returns the acceleration applied."""
        a = np.asarray(accel_enu_m_s2, dtype=float).reshape(-1)[: self._model.dim]
        if a.shape != (self._model.dim,) or not np.all(np.isfinite(a)):
            raise InvalidSetpointError(f"acceleration {accel_enu_m_s2!r} is not a finite {self._model.dim}-vector")
        self._advance()
        norm = float(np.linalg.norm(a))
        if norm > self._amax:
            a = a * (self._amax / norm)
        if self.mode == "offboard":
            self._accel = a
        self.commands += 1
        return a

    @property
    def streaming(self) -> bool:
        """True between :meth:`start_offboard` and :meth:`hold` (commands are followed)."""
        return self.mode == "offboard"

    def state(self) -> VehicleState:
        """The state now (propagated to this instant)."""
        now = self._advance()
        v = self._model.velocity_m_s
        return VehicleState(
            position_enu_m=self._model.position_m.copy(), velocity_enu_m_s=v.copy(),
            yaw_rad=float(np.arctan2(v[1], v[0])), armed=not (self._homing is not None and self._homing.landed),
            mode=self.mode, t_last_msg_s=now, t_position_s=now,
        )

    def hold(self, timeout_s: float = 5.0) -> None:
        """Stop following commands: fly on at constant velocity."""
        self._advance()
        self._accel = np.zeros(self._model.dim)
        self._homing = None
        self.mode = "hold"

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        """Stop following commands and fly home (then land, or circle it: see the module docstring)."""
        self._advance()
        self._flying = True
        self._homing = HomingFlight("rtl", self._home, self._model.position_m, fixedwing=self.airframe == "fixedwing")
        self.mode = "rtl"

    def land(self, timeout_s: float = 5.0) -> None:
        """Stop following commands and land here (disarmed on touchdown); a fixed wing refuses."""
        if self.airframe == "fixedwing":
            raise LandingRefusedError("fixed wing: no landing sequence")
        self._advance()
        self._flying = True
        self._homing = HomingFlight("land", self._home, self._model.position_m, fixedwing=False)
        self.mode = "land"

    def close(self) -> None:
        """Nothing to release."""

"""MAVSDK backend: the same API as :class:`~onboard.autopilot.adapter.AutopilotLink`,
driven through the ``mavsdk`` package (native C++ MAVSDK, v4 binding).

Setpoints go through the Offboard plugin's ``set_position_velocity_acceleration_ned``
(MAVSDK re-sends them at 20 Hz itself); arming and takeoff through the Action
plugin; state through Telemetry (``position_velocity_ned`` about the vehicle's
EKF origin from ``get_gps_global_origin``, mapped into the scenario frame).
Selected with profile ``mavsdk-px4`` (or ``mavsdk-ardupilot``: MAVSDK maps
Offboard to GUIDED).  Multicopters only.

:attr:`MavsdkLink.streaming` (the :class:`onboard.ports.Vehicle` property the onboard node reads
before every command) is true only while the setpoints really reach the vehicle in Offboard:
MAVSDK re-sends the last setpoint by itself, so the backend runs its own stall watchdog (a
thread: no :meth:`~MavsdkLink.send_acceleration` for ``stall_timeout_s`` -> stop the stream,
Offboard.stop(), i.e. Hold, as the pymavlink adapter's stream thread does), and it reads MAVSDK's
``Offboard.is_active()``, which turns false when the vehicle's HEARTBEAT shows it left Offboard
(the autopilot's offboard-loss failsafe, an operator's mode change) and MAVSDK stopped re-sending.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from onboard.autopilot.address import Address
from onboard.autopilot.clock import clock_sleep, real_interval_s
from onboard.autopilot.common import LinkSettings, Setpoint
from onboard.autopilot.errors import (
    ArmRejectedError,
    CommandRefusedError,
    InvalidSetpointError,
    ModeRejectedError,
    NoHeartbeatError,
    TimeoutWaitingError,
    WrongVehicleError,
)
from onboard.autopilot.frames import FrameMap, GeoOrigin
from onboard.autopilot.profiles import MASK_PVA, Profile
from onboard.autopilot.reference import ReferenceIntegrator
from onboard.autopilot.watchdog import Watchdog
from onboard.errors import LinkError
from onboard.ports import Clock, MonotonicClock, VehicleState

__all__ = ["MavsdkLink"]

log = logging.getLogger(__name__)


class MavsdkLink:
    """One autopilot through MAVSDK; create with :func:`onboard.autopilot.connect` (profile ``mavsdk-px4``).

    Implements :class:`onboard.ports.Vehicle` and the :class:`~onboard.autopilot.roles.Telemetry` and
    :class:`~onboard.autopilot.roles.Action` roles (not :class:`~onboard.autopilot.roles.Param`).
    The ``mavsdk`` package has no type information: its objects are ``Any`` here.
    Times (state, setpoints, deadlines, the watchdog) are on ``clock``; MAVSDK's own internal timeouts
    and its 20 Hz setpoint re-send stay real time.
    """

    def __init__(
        self,
        address: Address,
        profile: Profile,
        *,
        sysid: int,
        compid: int,
        target_system: int | None,
        origin: GeoOrigin,
        name: str,
        settings: LinkSettings,
        connect_timeout_s: float,
        clock: Clock | None = None,
    ) -> None:
        try:
            from mavsdk import ComponentType, Configuration, Mavsdk
        except ImportError:
            raise LinkError(f"UAV {name}: profile {profile.name!r} needs MAVSDK: pip install 'uav-formation[mavsdk]'") from None

        self.address = address
        self.profile = profile
        self.name = name
        self.origin = origin
        self.settings = settings
        self.target_system = target_system
        #: the link's clock (every time of this backend is in its seconds)
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        cfg.system_id = sysid
        cfg.component_id = compid
        self._mavsdk = Mavsdk(cfg)
        result = self._mavsdk.add_any_connection(address.mavsdk_url())
        if int(result) != 0:
            self._mavsdk.destroy()
            raise NoHeartbeatError(f"UAV {name}: MAVSDK cannot open {address.mavsdk_url()} ({result!r})")
        self._system: Any = None
        self._telemetry: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._param: Any = None
        self._map: FrameMap | None = None
        self._integrator = ReferenceIntegrator(settings.limits)
        self.watchdog = Watchdog(settings.stall_timeout_s, clock=self.clock)
        self._t0 = self.clock.now_s()
        self._streaming = False
        self._closed = False
        self._watch_thread: threading.Thread | None = None
        #: held by the watchdog from its trip until its Offboard.stop() returned: a start waits for that stop
        #: (as AutopilotLink.start_offboard waits for its hold thread), so it cannot land after the start
        self._stop_lock = threading.Lock()
        self._yaw = 0.0

    @property
    def streaming(self) -> bool:
        """True while Offboard setpoints are being streamed to the vehicle.

        From :meth:`start_offboard` until :meth:`hold` / :meth:`close`, the stall watchdog's trip, or
        the vehicle leaving Offboard (MAVSDK's ``Offboard.is_active()`` false: it saw a HEARTBEAT
        without Offboard and stopped re-sending).  Once false it stays false until the next
        :meth:`start_offboard`.
        """
        if self._streaming and self._offboard is not None and not self._offboard_active():
            log.warning("UAV %s: the vehicle left Offboard (MAVSDK stopped streaming)", self.name)
            self._streaming = False
            self.watchdog.disarm()
        return self._streaming

    def _offboard_active(self) -> bool:
        try:
            return bool(self._offboard.is_active())
        except Exception as exc:  # OffboardError: no answer from the plugin
            log.debug("UAV %s: Offboard.is_active() failed: %s", self.name, exc)
            return False

    def _watch_loop(self) -> None:
        """Stall watchdog (MAVSDK would keep re-sending the last setpoint of a stalled onboard loop)."""
        tick_s = self.settings.stall_timeout_s / 5
        while not self._closed:
            with self._stop_lock:
                if self.watchdog.check():
                    log.error("UAV %s: onboard loop stalled > %.2f s: stop streaming, Offboard stop (Hold)",
                              self.name, self.settings.stall_timeout_s)
                    self._streaming = False
                    try:
                        self._offboard.stop()
                    except Exception as exc:  # OffboardError
                        log.error("UAV %s: watchdog could not stop Offboard: %s", self.name, exc)
            clock_sleep(self.clock, tick_s)

    def _plugins(self) -> tuple[Any, Any, Any]:
        if self._system is None:
            raise NoHeartbeatError(f"UAV {self.name}: not connected; call wait_ready() first")
        return self._telemetry, self._action, self._offboard

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for the autopilot, its EKF origin and a position."""
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.telemetry import Telemetry

        clock = self.clock
        deadline = clock.now_s() + timeout_s
        system = self._mavsdk.first_autopilot(real_interval_s(clock, timeout_s))
        if system is None:
            raise NoHeartbeatError(
                f"UAV {self.name}: MAVSDK found no autopilot on {self.address.mavsdk_url()} within {timeout_s:.0f} s")
        if self.target_system is not None and system.get_system_id() != self.target_system:
            raise WrongVehicleError(
                f"UAV {self.name}: autopilot is system {system.get_system_id()}, expected {self.target_system}")
        self._system = system
        self._telemetry = Telemetry(system)
        self._action = Action(system)
        self._offboard = Offboard(system)
        from mavsdk.plugins.param import Param

        self._param = Param(system)
        while clock.now_s() < deadline:
            try:
                o = self._telemetry.get_gps_global_origin()
                self._map = FrameMap(self.origin, GeoOrigin(o.latitude_deg, o.longitude_deg, float(o.altitude_m)))
                # "ready" also means a position: MAVSDK reports NaN until the first one arrives
                pv = self._telemetry.position_velocity_ned()
                if np.isfinite(pv.position.north_m) and np.isfinite(pv.position.east_m):
                    return
                clock_sleep(clock, 0.2)
            except Exception as exc:  # MAVSDK raises TelemetryError until the EKF has an origin
                log.debug("UAV %s: no origin yet: %s", self.name, exc)
                clock_sleep(clock, 0.5)
        raise TimeoutWaitingError(f"UAV {self.name}: no GPS global origin from MAVSDK within {timeout_s:.0f} s")

    def state(self) -> VehicleState:
        """Latest state in the scenario frame."""
        tel, _, _ = self._plugins()
        assert self._map is not None
        pv = tel.position_velocity_ned()
        p = [pv.position.north_m, pv.position.east_m, pv.position.down_m]
        v = [pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s]
        yaw_deg = tel.heading().heading_deg
        now = self.clock.now_s()
        return VehicleState(
            self._map.position_to_scenario(p), self._map.vector_to_scenario(v),
            self._map.yaw_to_scenario(math.radians(yaw_deg)), bool(tel.armed()),
            str(tel.flight_mode().name).lower(), now, now,
        )

    def arm(self, timeout_s: float = 60.0) -> None:
        """Arm via Action, retrying while refused."""
        _, action, _ = self._plugins()
        clock = self.clock
        deadline = clock.now_s() + timeout_s
        last = ""
        while clock.now_s() < deadline:
            try:
                action.arm()
                return
            except Exception as exc:  # ActionError
                last = str(exc)
                clock_sleep(clock, 1.0)
        raise ArmRejectedError(f"UAV {self.name}: MAVSDK arm refused for {timeout_s:.0f} s: {last}", 400, None, last)

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """Take off via Action to ``alt_m`` above home, m, and wait for it."""
        _, action, _ = self._plugins()
        try:
            action.set_takeoff_altitude(float(alt_m))
            action.takeoff()
        except Exception as exc:
            raise CommandRefusedError(f"UAV {self.name}: MAVSDK takeoff refused: {exc}", 22, None) from exc
        assert self._map is not None
        home_z = float(self._map.vehicle_origin_enu_m[2])
        clock = self.clock
        deadline = clock.now_s() + timeout_s
        while clock.now_s() < deadline:
            if float(self.state().position_enu_m[2]) - home_z >= alt_m - 0.5:
                return
            clock_sleep(clock, 0.1)
        raise TimeoutWaitingError(f"UAV {self.name}: did not reach {alt_m} m within {timeout_s:.0f} s")

    def get_param(self, name: str, timeout_s: float | None = None) -> float | None:
        """Read a REAL32 parameter through MAVSDK's Param plugin; None when the autopilot has none of that name."""
        self._plugins()
        try:
            return float(self._param.get_param_float(name))
        except Exception as exc:  # ParamError (DOES_NOT_EXIST, WRONG_TYPE, TIMEOUT)
            log.info("UAV %s: parameter %s not read: %s", self.name, name, exc)
            return None

    def set_param(self, name: str, value: float, timeout_s: float | None = None) -> None:
        """Set a REAL32 parameter through MAVSDK (which checks the echo); CommandRefusedError if not taken."""
        self._plugins()
        try:
            self._param.set_param_float(name, float(value))
        except Exception as exc:
            raise CommandRefusedError(f"UAV {self.name}: parameter {name} = {value:g} not taken: {exc}", 180, None) from exc

    def _set_pva(self, p_enu: NDArray[np.float64], v_enu: NDArray[np.float64], a_enu: NDArray[np.float64],
                 yaw_enu_rad: float) -> None:
        from mavsdk.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

        assert self._map is not None
        p = self._map.position_to_vehicle(p_enu)
        v = self._map.vector_to_vehicle(v_enu)
        a = self._map.vector_to_vehicle(a_enu)
        if not np.all(np.isfinite(np.concatenate([p, v, a]))):
            raise InvalidSetpointError(f"UAV {self.name}: non-finite setpoint; not sent")
        yaw_deg = math.degrees(self._map.yaw_to_vehicle(yaw_enu_rad))
        self._offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(float(p[0]), float(p[1]), float(p[2]), yaw_deg),
            VelocityNedYaw(float(v[0]), float(v[1]), float(v[2]), yaw_deg),
            AccelerationNed(float(a[0]), float(a[1]), float(a[2])),
        )

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Send a setpoint at the measured state (its horizontal velocity continued), then Offboard.start()."""
        self._plugins()
        st = self.state()
        self._yaw = st.yaw_rad
        self._integrator.hold_altitude_m = hold_altitude_m if hold_altitude_m is not None else float(st.position_enu_m[2])
        self._integrator.invalidate()  # first command: from the measured state, caller's clock
        v = st.velocity_enu_m_s.copy()
        v[2] = 0.0  # continue the measured horizontal velocity instead of braking at the switch
        with self._stop_lock:  # a watchdog trip's Offboard.stop() in flight ends first, then this start
            self._set_pva(st.position_enu_m, v, np.zeros(3), self._yaw)
            try:
                self._offboard.start()
            except Exception as exc:
                raise ModeRejectedError(f"UAV {self.name}: MAVSDK Offboard start refused: {exc}", 176, None) from exc
            self.watchdog.arm()
            self._streaming = True
        if self._watch_thread is None:
            self._watch_thread = threading.Thread(target=self._watch_loop, name=f"{self.name}-watchdog", daemon=True)
            self._watch_thread.start()

    def start_guided(self, timeout_s: float = 5.0) -> None:
        """Same as :meth:`start_offboard` (MAVSDK maps Offboard to ArduPilot GUIDED)."""
        self.start_offboard(timeout_s=timeout_s)

    def send_acceleration(self, accel_enu_m_s2: npt.ArrayLike, t_s: float) -> Setpoint:
        """Integrate and send one acceleration command (see :meth:`AutopilotLink.send_acceleration`)."""
        a = np.asarray(accel_enu_m_s2, dtype=float)
        if a.ndim != 1 or a.shape[0] not in (2, 3) or not np.all(np.isfinite(a)) or not math.isfinite(t_s):
            raise InvalidSetpointError(f"UAV {self.name}: bad acceleration command {a.tolist()}; not sent")
        if not self.streaming:
            raise InvalidSetpointError(f"UAV {self.name}: not streaming in Offboard (stopped, stalled or left); "
                                       "call start_offboard() first")
        self.watchdog.feed()
        st = self.state()
        ref = self._integrator.step(a, t_s, st.position_enu_m, st.velocity_enu_m_s)
        self._set_pva(ref.position_enu_m, ref.velocity_enu_m_s, ref.accel_enu_m_s2, self._yaw)
        return Setpoint(ref, MASK_PVA, self.clock.now_s())

    def hold(self, timeout_s: float = 5.0) -> None:
        """Stop Offboard (MAVSDK switches to Hold)."""
        self._streaming = False
        self.watchdog.disarm()
        try:
            self._offboard.stop()
        except Exception as exc:
            raise ModeRejectedError(f"UAV {self.name}: MAVSDK Offboard stop refused: {exc}", 176, None) from exc

    def _action_mode(self, what: str, call: Any, command: int, shown: tuple[str, ...], timeout_s: float) -> None:
        """Stop the stream, run MAVSDK Action ``call`` (it waits for the COMMAND_ACK), wait for the flight mode."""
        _, action, _ = self._plugins()
        self._streaming = False  # MAVSDK stops re-sending once its HEARTBEAT shows the new mode
        self.watchdog.disarm()
        try:
            call(action)
        except Exception as exc:  # ActionError: its result names the refusal
            raise CommandRefusedError(f"UAV {self.name}: MAVSDK {what} refused: {exc}", command, None) from exc
        clock = self.clock
        deadline = clock.now_s() + timeout_s
        while clock.now_s() < deadline:
            if self.state().mode in shown:
                return
            clock_sleep(clock, 0.1)
        raise ModeRejectedError(f"UAV {self.name}: MAVSDK {what} accepted but the flight mode is {self.state().mode} "
                                f"after {timeout_s:.0f} s", command, None)

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        """Action.return_to_launch() (MAV_CMD_NAV_RETURN_TO_LAUNCH), confirmed by the flight mode (RETURN_TO_LAUNCH or LAND)."""
        self._action_mode("return_to_launch", lambda a: a.return_to_launch(), 20, ("return_to_launch", "land"), timeout_s)

    def land(self, timeout_s: float = 5.0) -> None:
        """Action.land() (MAV_CMD_NAV_LAND), confirmed by the flight mode LAND (multicopters only: MAVSDK backend)."""
        self._action_mode("land", lambda a: a.land(), 21, ("land",), timeout_s)

    def close(self) -> None:
        """Stop the watchdog thread and release MAVSDK (idempotent)."""
        self._streaming = False
        self.watchdog.disarm()
        if self._closed:
            return
        self._closed = True
        if self._watch_thread is not None:
            self._watch_thread.join(timeout=2.0)
        self._mavsdk.destroy()

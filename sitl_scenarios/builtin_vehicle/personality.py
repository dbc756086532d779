"""Personality layer of the built-in vehicle: how one autopilot family behaves on MAVLink (sans-IO).

A :class:`Personality` takes MAVLink messages (:meth:`Personality.handle`), changes
the :class:`~sitl_scenarios.builtin_vehicle.state.FlightState` the physics follows,
and queues its replies and telemetry in an outbox (:meth:`Personality.drain`); it
reads time only from its :class:`~sitl_scenarios.builtin_vehicle.state.VehicleClock`.
What is common lives here; every rule that differs is a method or class attribute
overridden by :class:`~sitl_scenarios.builtin_vehicle.px4.Px4Personality`,
:class:`~sitl_scenarios.builtin_vehicle.ardupilot.ArduPilotPersonality` (ArduCopter)
and :class:`~sitl_scenarios.builtin_vehicle.ardupilot.ArduPlanePersonality`.

Internal flight modes are strings (``manual``, ``position``, ``hold``, ``guided``,
``takeoff``, ``land``, ``rtl``, ``brake``); each personality maps them onto its
HEARTBEAT ``custom_mode``:

* PX4: ``custom_mode = main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h);
  OFFBOARD = main 6; AUTO (4) sub LOITER 3 ("Hold"), TAKEOFF 2, LAND 6, RTL 5;
  POSCTL = main 3; MANUAL = main 1.
* ArduCopter: STABILIZE 0, GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17 (takeoff runs inside GUIDED).
* ArduPlane: MANUAL 0, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15.
"""

from __future__ import annotations

import logging
import math
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.frames import GeoOrigin
from sitl_scenarios.builtin_vehicle import messages as m
from sitl_scenarios.builtin_vehicle.config import AIRFRAMES, PERSONALITIES, VehicleConfig
from sitl_scenarios.builtin_vehicle.physics import Physics
from sitl_scenarios.builtin_vehicle.state import FlightState, LandPlan, RtlPlan, Setpoint, VehicleClock

__all__ = ["Personality", "personality_class", "PERSONALITIES", "AIRFRAMES", "px4_custom_mode"]

log = logging.getLogger(__name__)

def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 HEARTBEAT ``custom_mode`` for a main/sub mode pair."""
    return (main_mode << 16) | (sub_mode << 24)


class Personality:
    """The interface of a personality: what the server calls, and the rules that differ between autopilots.

    The server calls :meth:`handle`, :meth:`failsafes`, :meth:`heartbeat`,
    :meth:`fast_telemetry`, :meth:`slow_telemetry` and :meth:`drain`; the physics
    calls :meth:`enter_mode`.  :class:`~sitl_scenarios.builtin_vehicle.behaviour.CommonBehaviour`
    implements them; the concrete personalities set the class attributes and override the rules.

    Parameters
    ----------
    cfg: the vehicle's settings (its timeouts are changed by PARAM_SET).
    state: the flight state shared with ``physics``.
    physics: the airframe's physics (its mode changes come back through :meth:`enter_mode`).
    clock: vehicle time.
    home: the vehicle's home (EKF origin).
    """

    name: ClassVar[str]
    autopilot: ClassVar[int]
    #: ``udp`` (PX4 SITL) or ``tcp`` (ArduPilot SITL server)
    transport_kind: ClassVar[str]
    #: ArduPilot SITL's clock starts with the first client; PX4's at boot
    clock_waits_for_client: ClassVar[bool]
    flight_sw_version: ClassVar[int]
    modes: ClassVar[dict[str, int]]
    initial_mode: ClassVar[str]
    #: mode of a vehicle started in the air
    airborne_mode: ClassVar[str]
    #: results of: disarming in the air, an unknown mode, a takeoff while disarmed
    disarm_refused: ClassVar[int] = m.FAILED
    unknown_mode: ClassVar[int] = m.FAILED
    takeoff_disarmed: ClassVar[int] = m.FAILED

    def __init__(self, cfg: VehicleConfig, state: FlightState, physics: Physics, clock: VehicleClock, home: GeoOrigin) -> None:
        self.cfg, self.state, self.physics, self.clock, self.home = cfg, state, physics, clock, home
        self.fixedwing = cfg.airframe == "fixedwing"
        self.mav_type = mav.MAV_TYPE_FIXED_WING if self.fixedwing else mav.MAV_TYPE_QUADROTOR
        self.params = self.initial_params()
        self.outbox: list[mav.MAVLink_message] = []
        self.messages_in = 0
        physics.enter_mode = self.enter_mode

    @classmethod
    def initial_state(cls, cfg: VehicleConfig) -> FlightState:
        """Flight state at boot: on the ground disarmed, or (start altitude > 0) armed in :attr:`airborne_mode`."""
        vx, vy, _ = cfg.start_vel_enu_m_s
        sz = cfg.start_enu_m[2]
        airborne = sz > 0.0
        return FlightState(
            armed=airborne, mode=cls.airborne_mode if airborne else cls.initial_mode, hold_point=[0.0, 0.0, -sz],
            paused=airborne and math.hypot(vx, vy) > 0.0, fw_alt_target_m=sz, fw_speed_target_m_s=cfg.fixedwing.cruise_speed_m_s,
        )

    # ------------------------------------------------------------ called by the server and the physics
    def handle(self, msg: mav.MAVLink_message) -> None:
        """Take one received message (replies go to the outbox)."""
        raise NotImplementedError

    def enter_mode(self, mode: str) -> None:
        """Switch the flight mode to ``mode``."""
        raise NotImplementedError

    def heartbeat(self) -> None:
        """Queue a HEARTBEAT (1 Hz)."""
        raise NotImplementedError

    def fast_telemetry(self) -> None:
        """Queue the position telemetry (``telemetry_hz``)."""
        raise NotImplementedError

    def slow_telemetry(self) -> None:
        """Queue the 1 Hz status telemetry."""
        raise NotImplementedError

    # ------------------------------------------------------------ rules that differ
    def initial_params(self) -> dict[str, float]:
        """Parameters served over PARAM_* (name -> value)."""
        raise NotImplementedError

    def decode_set_mode(self, custom_mode: int) -> tuple[int, int]:
        """SET_MODE ``custom_mode`` as DO_SET_MODE's param2, param3."""
        raise NotImplementedError

    def wanted_custom_mode(self, param2: float, param3: float) -> int:
        """The ``custom_mode`` DO_SET_MODE asks for."""
        raise NotImplementedError

    def refuse_mode(self, mode: str) -> int | None:
        """A MAV_RESULT refusing a switch to ``mode`` now (with its STATUSTEXT), or None."""
        return None

    def prearm_failure(self) -> int:
        """Arming before the EKF is ready: STATUSTEXTs and the MAV_RESULT."""
        raise NotImplementedError

    def takeoff(self, alt_param: float) -> int:
        """MAV_CMD_NAV_TAKEOFF with param7 ``alt_param``."""
        raise NotImplementedError

    def accepts_targets(self) -> bool:
        """Whether guided/offboard targets are taken now."""
        return True

    def accepts_local_target(self) -> bool:
        """Whether SET_POSITION_TARGET_LOCAL_NED is taken now."""
        return self.accepts_targets()

    def invalid_target(self, pos: list[float] | None, acc: list[float] | None, yaw: float | None, now: float) -> None:
        """A type mask without a sub-mode: ArduCopter "input is not valid so stop": brake to a hover."""
        p, _, _ = self.physics.pos_vel()
        self.state.setpoint = Setpoint(pos=p, submode="pos", t_rx_s=now)
        log.info("type mask rejected, braking")

    def plane_global_target(self, alt_m: float) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT on a fixed wing (ignored)."""

    def reposition_allowed(self, is_int: bool) -> bool:
        """Whether DO_REPOSITION is taken (as COMMAND_INT if ``is_int``, else COMMAND_LONG)."""
        return True

    reposition_mode: ClassVar[str] = "hold"

    def on_reposition(self, n: float, e: float, alt_m: float) -> None:
        """Hook after a DO_REPOSITION was taken."""

    def guided_change(self, cmd: int, prm: list[float]) -> int:
        """MAV_CMD_GUIDED_CHANGE_SPEED / _HEADING / _ALTITUDE."""
        return m.UNSUPPORTED

    def on_mode_entered(self, mode: str, pos_ned: list[float]) -> None:
        """Hook after :meth:`enter_mode` switched to ``mode`` at ``pos_ned``."""

    def nav_command(self, mode: str) -> int:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH (``rtl``) / MAV_CMD_NAV_LAND (``land``) as COMMAND_LONG: switch, a MAV_RESULT."""
        refused = self.refuse_mode(mode)
        if refused is not None:
            return refused
        self.enter_mode(mode)
        return m.ACCEPTED

    def rtl_plan(self, alt_m: float) -> RtlPlan:
        """The RTL flown from ``alt_m`` (m above home), from the parameters (see :class:`RtlPlan`)."""
        raise NotImplementedError

    def land_plan(self) -> LandPlan:
        """The LAND descent, from the parameters."""
        return LandPlan()

    def default_takeoff_alt_m(self) -> float:
        """Takeoff height above home when the command gave none, m."""
        return self.cfg.takeoff_alt_m

    def failsafes(self, now: float) -> None:
        """Checked before every physics step (not while a mid-flight start is paused)."""

    def position_available(self) -> bool:
        """Whether position telemetry is sent."""
        return True

    def slow_extras(self) -> list[mav.MAVLink_message]:
        """Personality-specific 1 Hz messages (after SYS_STATUS and GPS_RAW_INT)."""
        return []

    # ------------------------------------------------------------ time and output
    def now_s(self) -> float:
        """Vehicle time, s."""
        return self.clock.now_s()

    @property
    def ekf_ready(self) -> bool:
        """True once the (simulated) EKF uses GPS: ``prearm_delay_s`` after the clock starts."""
        return self.clock.started and self.clock.now_s() >= self.cfg.prearm_delay_s

    def emit(self, msg: mav.MAVLink_message) -> None:
        """Queue a message for sending."""
        self.outbox.append(msg)

    def drain(self) -> list[mav.MAVLink_message]:
        """Take the queued messages."""
        out, self.outbox = self.outbox, []
        return out

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (and log it)."""
        log.info("STATUSTEXT %s", text)
        self.emit(m.ENC.statustext_encode(severity, text.encode()[:50]))

    def custom_mode(self, mode: str) -> int:
        """HEARTBEAT custom_mode of an internal mode (takeoff inside GUIDED on ArduCopter)."""
        return self.modes.get(mode, self.modes["guided"])

    def mode_from_command(self, param1: float, param2: float, param3: float) -> str | None:
        """Internal mode requested by MAV_CMD_DO_SET_MODE / SET_MODE, or None if unknown."""
        if not (math.isfinite(param2) and math.isfinite(param3)):
            return None
        wanted = self.wanted_custom_mode(param2, param3)
        return next((name for name, value in self.modes.items() if value == wanted), None)


def personality_class(name: str, airframe: str) -> type[Personality]:
    """The personality for ``name`` in :data:`PERSONALITIES` and ``airframe`` in :data:`AIRFRAMES`."""
    from sitl_scenarios.builtin_vehicle.ardupilot import ArduPilotPersonality, ArduPlanePersonality  # import cycle: they subclass
    from sitl_scenarios.builtin_vehicle.px4 import Px4Personality

    if name not in PERSONALITIES:
        raise ValueError(f"unknown personality {name!r}; expected one of {PERSONALITIES}")
    if airframe not in AIRFRAMES:
        raise ValueError(f"unknown airframe {airframe!r}; expected one of {AIRFRAMES}")
    if name == "px4":
        return Px4Personality
    return ArduPlanePersonality if airframe == "fixedwing" else ArduPilotPersonality

"""The MAVLink adapter: one :class:`AutopilotLink` per UAV, over pymavlink.

Lifecycle (all methods block with bounded waits)::

    link = connect("tcp:127.0.0.1:5760", "ardupilot-copter", sysid=245, compid=191,
                   target_system=1, origin=GeoOrigin(...), name="uav1")
    link.wait_ready(60.0)       # HEARTBEAT, right vehicle type, EKF origin, position
    link.start_guided()         # ArduPilot: GUIDED before arming
    link.arm(60.0)              # retries while pre-arm fails
    link.takeoff(10.0)
    link.start_offboard()       # PX4: stream, then Offboard; ArduPilot: GUIDED
    link.send_acceleration(a_enu_m_s2, t_s)   # every 0.1 s from the MPC
    link.hold(); link.close()     # or link.return_to_launch() / link.land()

:class:`AutopilotLink` is a facade over plugins cut along MAVSDK's lines, each
in its own module: :class:`~onboard.autopilot.connection.MavlinkConnection`
(pymavlink link in MAVLink 2, receiver thread, 1 Hz HEARTBEAT thread as an onboard
controller, target discovery, tlog), :class:`~onboard.autopilot.telemetry.MavlinkTelemetry`
(state, STATUSTEXT, :meth:`wait_ready`), :class:`~onboard.autopilot.action.MavlinkAction`
(COMMAND_LONG with ACK/retry, arm, takeoff, modes), :class:`~onboard.autopilot.offboard.MavlinkOffboard`
(setpoint stream thread at ``stream_hz``, stall watchdog, acceleration -> setpoint)
and :class:`~onboard.autopilot.param.MavlinkParam` (PARAM_SET with echo check).
It satisfies :class:`onboard.ports.Vehicle` and the roles of :mod:`onboard.autopilot.roles`.

All plugins share one :class:`onboard.ports.Clock` (``connect(..., clock=)``, in the
:class:`~onboard.autopilot.common.LinkContext`): state and setpoint times, time_boot_ms,
timeouts, deadlines, the stream period and the watchdog are in its seconds, and a
:class:`~onboard.ports.ScaledClock` makes the adapter run ``speedup`` times faster than
real time, to fly a vehicle simulated as fast (``uavf vehicle --speedup K``).  The
tlog's time stamps stay wall-clock Unix time.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy.typing as npt

from onboard.autopilot.action import MavlinkAction
from onboard.autopilot.address import Address, parse_address
from onboard.autopilot.common import LinkContext, LinkSettings, Setpoint
from onboard.autopilot.connection import MavlinkConnection, MavMessage
from onboard.autopilot.frames import FrameMap, GeoOrigin
from onboard.autopilot.offboard import MavlinkOffboard
from onboard.autopilot.param import MavlinkParam
from onboard.autopilot.profiles import Profile, get_profile
from onboard.autopilot.telemetry import MavlinkTelemetry
from onboard.autopilot.watchdog import Watchdog
from onboard.ports import Clock, MonotonicClock, VehicleState

if TYPE_CHECKING:
    from onboard.autopilot.mavsdk_backend import MavsdkLink

__all__ = ["LinkSettings", "AutopilotLink", "connect", "Setpoint"]

log = logging.getLogger(__name__)


class AutopilotLink:
    """One autopilot over MAVLink; create with :func:`connect`.

    The plugins are :attr:`connection`, :attr:`telemetry`, :attr:`param`,
    :attr:`action` and :attr:`offboard`; the methods below delegate to them.
    They all read :attr:`clock`.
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
        self._ctx = LinkContext(address, profile, name, settings, origin, clock if clock is not None else MonotonicClock())
        self.connection = MavlinkConnection(self._ctx, sysid=sysid, compid=compid, target_system=target_system,
                                            connect_timeout_s=connect_timeout_s)
        self.telemetry = MavlinkTelemetry(self._ctx, self.connection)
        self.param = MavlinkParam(self._ctx, self.connection)
        self.action = MavlinkAction(self._ctx, self.connection, self.telemetry, self.param)
        self.offboard = MavlinkOffboard(self._ctx, self.connection, self.telemetry, self.action)
        self.action.offboard = self.offboard
        self.connection.start()

    # ------------------------------------------------------------ identity
    @property
    def address(self) -> Address:
        """The link address."""
        return self._ctx.address

    @property
    def profile(self) -> Profile:
        """The autopilot profile (assignable: every plugin uses the new one)."""
        return self._ctx.profile

    @profile.setter
    def profile(self, profile: Profile) -> None:
        self._ctx.profile = profile

    @property
    def name(self) -> str:
        """UAV name used in errors and logs."""
        return self._ctx.name

    @property
    def settings(self) -> LinkSettings:
        """The link settings."""
        return self._ctx.settings

    @property
    def origin(self) -> GeoOrigin:
        """The scenario origin."""
        return self._ctx.origin

    @property
    def clock(self) -> Clock:
        """The link's clock (every time of the adapter is in its seconds)."""
        return self._ctx.clock

    @property
    def sysid(self) -> int:
        """Our MAVLink system id."""
        return self.connection.sysid

    @property
    def compid(self) -> int:
        """Our MAVLink component id."""
        return self.connection.compid

    @property
    def target_system(self) -> int | None:
        """The autopilot's system id (None until its first HEARTBEAT when not given)."""
        return self.connection.target_system

    @property
    def target_component(self) -> int:
        """The autopilot's component id (MAV_COMP_ID_AUTOPILOT1)."""
        return self.connection.target_component

    # ------------------------------------------------------------ telemetry
    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for HEARTBEAT, check the vehicle type, get the EKF origin and a position (:meth:`MavlinkTelemetry.wait_ready`)."""
        self.telemetry.wait_ready(timeout_s)

    def state(self) -> VehicleState:
        """The latest vehicle state in the scenario frame (requires :meth:`wait_ready`)."""
        return self.telemetry.state()

    @property
    def statustexts(self) -> list[str]:
        """The last STATUSTEXT messages (oldest first)."""
        return self.telemetry.statustexts

    @property
    def last_position_target(self) -> MavMessage | None:
        """The autopilot's last POSITION_TARGET_LOCAL_NED."""
        return self.telemetry.last_position_target

    # ------------------------------------------------------------ action, param
    def command(self, command: int, params: tuple[float, ...] = (), *, timeout_s: float | None = None) -> int:
        """Send a COMMAND_LONG (re-sent without an ACK) and return the MAV_RESULT; raise if none came."""
        return self.action.command(command, params, timeout_s=timeout_s)

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        """Change flight mode (MAV_CMD_DO_SET_MODE) and wait for the HEARTBEAT to show it."""
        self.action.set_mode(mode, timeout_s)

    def arm(self, timeout_s: float = 60.0) -> None:
        """Arm, retrying while pre-arm checks fail (:meth:`MavlinkAction.arm`)."""
        self.action.arm(timeout_s)

    def disarm(self) -> None:
        """Disarm (on the ground)."""
        self.action.disarm()

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """Take off to ``alt_m`` metres above home and wait for it (:meth:`MavlinkAction.takeoff`)."""
        self.action.takeoff(alt_m, timeout_s)

    def start_guided(self, timeout_s: float = 5.0) -> None:
        """ArduPilot: switch to GUIDED (before arming / takeoff); PX4: same as :meth:`start_offboard`."""
        self.action.start_guided(timeout_s)

    def get_param(self, name: str, timeout_s: float | None = None) -> float | None:
        """Read an autopilot parameter; None if it has none of that name (:meth:`MavlinkParam.get_param`)."""
        return self.param.get_param(name, timeout_s)

    def set_param(self, name: str, value: float, timeout_s: float | None = None) -> None:
        """Set an autopilot parameter and wait for its PARAM_VALUE echo (:meth:`MavlinkParam.set_param`)."""
        self.param.set_param(name, value, timeout_s)

    # ------------------------------------------------------------ offboard
    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Enter the profile's guided mode and start streaming (:meth:`MavlinkOffboard.start_offboard`)."""
        self.offboard.start_offboard(hold_altitude_m, timeout_s)

    def send_acceleration(self, accel_enu_m_s2: npt.ArrayLike, t_s: float) -> Setpoint:
        """Send one acceleration command (scenario ENU, m/s^2) at time ``t_s`` (:meth:`MavlinkOffboard.send_acceleration`)."""
        return self.offboard.send_acceleration(accel_enu_m_s2, t_s)

    def hold(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command the profile's safe mode (PX4 Hold, ArduPilot LOITER)."""
        self.offboard.hold(timeout_s)

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command RTL (PX4 NAV_RETURN_TO_LAUNCH, ArduPilot mode RTL), confirmed by the HEARTBEAT."""
        self.offboard.return_to_launch(timeout_s)

    def land(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command LAND (PX4 NAV_LAND, ArduCopter mode LAND); a fixed wing refuses
        (:class:`~onboard.autopilot.errors.LandingRefusedError`)."""
        self.offboard.land(timeout_s)

    @property
    def streaming(self) -> bool:
        """True while setpoints are being streamed."""
        return self.offboard.streaming

    @property
    def watchdog(self) -> Watchdog:
        """The stall watchdog of the stream."""
        return self.offboard.watchdog

    @property
    def last_setpoint(self) -> Setpoint | None:
        """What the last :meth:`send_acceleration` sent."""
        return self.offboard.last_setpoint

    # ------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Stop streaming, stop the threads, close the link (idempotent)."""
        if self.connection.closed:
            return
        self.offboard.streaming = False
        self.connection.close()

    def __enter__(self) -> AutopilotLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ test hooks (private state the tests poke)
    @property
    def _map(self) -> FrameMap | None:
        return self.telemetry.frame_map

    @_map.setter
    def _map(self, frame_map: FrameMap | None) -> None:
        with self.connection.lock:
            self.telemetry.frame_map = frame_map

    @property
    def _streaming(self) -> bool:
        return self.offboard.streaming

    @_streaming.setter
    def _streaming(self, on: bool) -> None:
        self.offboard.streaming = on

    @property
    def _params(self) -> dict[str, float]:
        return self.param.values


def connect(
    address: str,
    profile: str,
    *,
    sysid: int = 245,
    compid: int = 191,
    target_system: int | None = None,
    origin: GeoOrigin,
    name: str | None = None,
    settings: LinkSettings | None = None,
    connect_timeout_s: float = 5.0,
    clock: Clock | None = None,
) -> AutopilotLink | MavsdkLink:
    """Open a link to one autopilot.

    Parameters
    ----------
    address: link address (``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``, ``/dev/ttyUSB0:57600``).
    profile: ``px4-copter``, ``ardupilot-copter``, ``ardupilot-plane``, ``px4-plane`` or
        ``mavsdk-px4`` / ``mavsdk-ardupilot`` (MAVSDK Offboard backend).
    sysid, compid: our MAVLink ids (default 245 / MAV_COMP_ID_ONBOARD_COMPUTER 191).
    target_system: the autopilot's system id; None: the first autopilot HEARTBEAT decides.
    origin: the scenario origin; all states and commands are in ENU about it.
    name: UAV name used in errors and logs (default: the address).
    settings: link settings.
    connect_timeout_s: TCP connect retry budget, s (real time: pymavlink's retries).
    clock: the link's time line (default :class:`~onboard.ports.MonotonicClock`): every time stamp, timeout,
        deadline and period of the link is in its seconds; a :class:`~onboard.ports.ScaledClock` runs the
        link ``speedup`` times faster than real time (sleeps of ``d`` clock-seconds last ``d / speedup`` s).

    Raises
    ------
    AddressError, LinkError: bad or unreachable address.
    ValueError: unknown profile.
    """
    addr = parse_address(address)
    if not (1 <= sysid <= 255 and 0 <= compid <= 255):
        raise ValueError(f"sysid must be 1..255 and compid 0..255, got {sysid}/{compid}")
    uav = name or str(addr)
    clk: Clock = clock if clock is not None else MonotonicClock()
    if profile.startswith("mavsdk-"):
        from onboard.autopilot.mavsdk_backend import MavsdkLink

        return MavsdkLink(addr, get_profile(profile.removeprefix("mavsdk-") + "-copter"), sysid=sysid, compid=compid,
                          target_system=target_system, origin=origin, name=uav, settings=settings or LinkSettings(),
                          connect_timeout_s=connect_timeout_s, clock=clk)
    return AutopilotLink(addr, get_profile(profile), sysid=sysid, compid=compid, target_system=target_system, origin=origin,
                         name=uav, settings=settings or LinkSettings(), connect_timeout_s=connect_timeout_s, clock=clk)



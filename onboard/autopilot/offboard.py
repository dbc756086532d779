"""Offboard plugin: acceleration commands -> a setpoint stream (PX4 Offboard, ArduPilot GUIDED).

Multicopter: each acceleration is integrated into consistent position + velocity +
acceleration references (:mod:`onboard.autopilot.reference`) sent as
SET_POSITION_TARGET_LOCAL_NED.  Fixed-wing: bank / pitch / thrust as
SET_ATTITUDE_TARGET (:mod:`onboard.autopilot.fixedwing`).  A stream thread re-sends
the last setpoint at ``stream_hz``; the stall watchdog stops it and commands the
profile's hold mode when the commands stop.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import replace

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot.action import MavlinkAction
from onboard.autopilot.clock import clock_sleep
from onboard.autopilot.common import LinkContext, Setpoint
from onboard.autopilot.connection import MavlinkConnection, MavMessage
from onboard.autopilot.errors import CommandRefusedError, InvalidSetpointError, LandingRefusedError, ModeRejectedError
from onboard.autopilot.fixedwing import accel_to_attitude, euler_to_quaternion
from onboard.autopilot.reference import Reference, ReferenceIntegrator
from onboard.autopilot.telemetry import MavlinkTelemetry
from onboard.autopilot.watchdog import Watchdog
from onboard.errors import LinkError
from onboard.ports import VehicleState

__all__ = ["MavlinkOffboard"]

log = logging.getLogger(__name__)


class MavlinkOffboard:
    """The guided-mode setpoint stream of one autopilot (its thread is spawned on the connection)."""

    def __init__(self, ctx: LinkContext, conn: MavlinkConnection, telemetry: MavlinkTelemetry, action: MavlinkAction) -> None:
        self.ctx = ctx
        self.conn = conn
        self.telemetry = telemetry
        self.action = action
        #: the link's clock (``ctx.clock``): send times, the stream period, the handover, the watchdog
        self.clock = ctx.clock
        self.integrator = ReferenceIntegrator(ctx.settings.limits)
        self._streaming = False
        self._last_msg_out: MavMessage | None = None
        #: multicopter handover stream (start_offboard until the first command): reference and its clock time
        self._handover: tuple[Reference, float] | None = None
        self._t_last_out = 0.0
        self.watchdog = Watchdog(ctx.settings.stall_timeout_s, clock=ctx.clock)
        self.last_setpoint: Setpoint | None = None
        #: the watchdog's hold command in flight (its own thread), set when its mode change has returned (None: no
        #: hold pending): start_offboard waits for it, or the hold could land after the re-entered guided mode
        #: (real ArduCopter SITL: GUIDED -> BRAKE for the whole flight)
        self._hold_done: threading.Event | None = None
        #: the last GUIDED_CHANGE_SPEED sent: (airspeed m/s, clock time s)
        self._airspeed_sent: tuple[float, float] | None = None
        conn.spawn(self._stream_loop, "timer")

    @property
    def streaming(self) -> bool:
        """True while setpoints are being streamed."""
        return self._streaming

    @streaming.setter
    def streaming(self, on: bool) -> None:
        """Set the stream flag only (False: the re-send stops; no mode change, the watchdog untouched)."""
        self._streaming = on

    # ------------------------------------------------------------ stream thread
    def _stream_loop(self) -> None:
        settings = self.ctx.settings
        sp_period = 1.0 / settings.stream_hz
        tick = min(sp_period, 1.0 / settings.heartbeat_hz) / 4
        while not self.conn.closed:
            now = self.clock.now_s()
            if self.watchdog.check():
                log.error("UAV %s: onboard loop stalled > %.2f s: stop streaming, %s", self.ctx.name, settings.stall_timeout_s,
                          self.ctx.profile.hold_mode)
                # the hold is published before the stream flag falls: whoever sees the stream stopped (the node's
                # re-engagement) also sees the hold it must wait for, even before its thread has started (a thread
                # joined before start() raises: the CI failure of test_reengage_race)
                done = threading.Event()
                self._hold_done = done
                self._streaming = False
                threading.Thread(target=self._watchdog_hold, args=(done,), daemon=True).start()
            with self.conn.lock:
                due = self._streaming and self._last_msg_out is not None and now - self._t_last_out >= sp_period
                msg = self._last_msg_out
                handover = self._handover
            if due and handover is not None:
                msg = self._handover_msg(*handover, now)
            if due and msg is not None:
                self.conn.send(msg)
                with self.conn.lock:
                    self._t_last_out = now
            clock_sleep(self.clock, tick)

    def _watchdog_hold(self, done: threading.Event) -> None:
        try:
            self.action.set_mode(self.ctx.profile.hold_mode, timeout_s=5.0)
        except (CommandRefusedError, LinkError) as exc:
            log.error("UAV %s: watchdog could not command %s: %s", self.ctx.name, self.ctx.profile.hold_mode, exc)
        finally:
            done.set()

    # ------------------------------------------------------------ messages
    def _handover_msg(self, ref: Reference, t_ref_s: float, now_s: float) -> MavMessage:
        """The handover reference at ``now_s`` (link clock, s): continued at constant velocity for ``handover_s``, then held."""
        tau = now_s - t_ref_s
        handover_s = self.ctx.settings.handover_s
        if tau <= handover_s:
            return self._position_target_msg(Reference(ref.position_enu_m + ref.velocity_enu_m_s * tau, ref.velocity_enu_m_s,
                                                       ref.accel_enu_m_s2, ref.t_s + tau))
        stop = ref.position_enu_m + ref.velocity_enu_m_s * handover_s
        return self._position_target_msg(Reference(stop, np.zeros(3), np.zeros(3), ref.t_s + tau))

    def _queue_hold_setpoint(self, st: VehicleState) -> None:
        profile, settings = self.ctx.profile, self.ctx.settings
        if profile.airframe == "multicopter":
            # Continue what the vehicle is doing (measured horizontal velocity, the hold altitude) rather than
            # stopping it: a zero-velocity target here brakes a moving copter at the mode switch.
            v = st.velocity_enu_m_s.copy()
            v[2] = 0.0
            now = self.clock.now_s()
            p = st.position_enu_m + v * max(0.0, min(0.5, now - st.t_position_s))  # telemetry age
            if self.integrator.hold_altitude_m is not None:
                p[2] = self.integrator.hold_altitude_m
            ref = Reference(p, v, np.zeros(3), now - self.conn.t0)
            with self.conn.lock:
                self._handover = (ref, now)
            msg = self._position_target_msg(ref)
        else:
            cmd = accel_to_attitude(np.zeros(2), st.velocity_enu_m_s, float(st.position_enu_m[2]),
                                    self.integrator.hold_altitude_m or float(st.position_enu_m[2]), settings.fixedwing)
            msg = self._attitude_msg(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_ned_rad, cmd.thrust)
        with self.conn.lock:
            self._last_msg_out = msg
        self.conn.send(msg)
        self._t_last_out = self.clock.now_s()

    def _time_boot_ms(self) -> int:
        return int((self.clock.now_s() - self.conn.t0) * 1000) & 0xFFFFFFFF

    def _position_target_msg(self, ref: Reference) -> MavMessage:
        m = self.telemetry.frame_map
        assert m is not None
        profile = self.ctx.profile
        mask = profile.setpoint_mask
        if mask not in profile.accepted_masks:  # never send what the profile does not accept
            raise InvalidSetpointError(f"UAV {self.ctx.name}: type_mask {mask} is not accepted by {profile.name}")
        p = m.position_to_vehicle(ref.position_enu_m)
        v = m.vector_to_vehicle(ref.velocity_enu_m_s)
        a = m.vector_to_vehicle(ref.accel_enu_m_s2)
        vals = np.concatenate([p, v, a])
        if not np.all(np.isfinite(vals)):
            raise InvalidSetpointError(f"UAV {self.ctx.name}: non-finite setpoint {vals}; not sent")
        return self.conn.mav.set_position_target_local_ned_encode(
            self._time_boot_ms(), self.conn.require_target(), self.conn.target_component, mav.MAV_FRAME_LOCAL_NED, mask,
            *vals.tolist(), 0.0, 0.0)

    def _attitude_msg(self, roll: float, pitch: float, yaw_ned: float, thrust: float) -> MavMessage:
        if not all(math.isfinite(x) for x in (roll, pitch, yaw_ned, thrust)):
            raise InvalidSetpointError(f"UAV {self.ctx.name}: non-finite attitude setpoint; not sent")
        m = self.telemetry.frame_map
        yaw_v = yaw_ned - (m.yaw_offset_rad if m is not None else 0.0)
        return self.conn.mav.set_attitude_target_encode(
            self._time_boot_ms(), self.conn.require_target(), self.conn.target_component, self.ctx.profile.attitude_mask,
            euler_to_quaternion(roll, pitch, yaw_v), 0.0, 0.0, 0.0, thrust)

    # ------------------------------------------------------------ commands
    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        """Enter the profile's guided mode and start streaming (PX4 Offboard / ArduPilot GUIDED).

        Streams a stationary reference at the current state first (PX4 refuses
        Offboard without a setpoint stream).  ``hold_altitude_m`` (scenario up, m)
        is the altitude 2-D commands hold; default: the current altitude.
        """
        profile = self.ctx.profile
        done = self._hold_done
        if done is not None:
            done.wait(7.0)  # the watchdog's hold first (set_mode: 5 s at most), then the guided mode
            self._hold_done = None
        st = self.telemetry.state()
        with self.conn.lock:
            self.integrator.hold_altitude_m = hold_altitude_m if hold_altitude_m is not None else float(st.position_enu_m[2])
            # the first command starts the reference from the measured state, on the caller's clock
            self.integrator.invalidate()
        self._queue_hold_setpoint(st)
        self._streaming = True
        if profile.stream_before_mode:
            clock_sleep(self.clock, max(0.3, 3.0 / self.ctx.settings.stream_hz))
        if self.telemetry.mode_now() != profile.guided_mode:
            try:
                self.action.set_mode(profile.guided_mode, timeout_s)
            except ModeRejectedError:
                self._streaming = False
                raise
        self.watchdog.disarm()

    def send_acceleration(self, accel_enu_m_s2: npt.ArrayLike, t_s: float) -> Setpoint:
        """Send one MPC acceleration command (scenario ENU, 2-D or 3-D, m/s^2) at time ``t_s`` (s).

        Multicopter: integrated into consistent position + velocity + acceleration
        references (see :mod:`onboard.autopilot.reference`), clamped, sent as
        SET_POSITION_TARGET_LOCAL_NED with the profile's mask.  Fixed-wing: bank /
        pitch / thrust as SET_ATTITUDE_TARGET (see :mod:`onboard.autopilot.fixedwing`).
        The stream re-sends it at ``stream_hz`` until the next command or the watchdog.

        Raises
        ------
        InvalidSetpointError: NaN/inf, wrong shape, or not streaming (nothing is sent).
        """
        name, profile = self.ctx.name, self.ctx.profile
        a = np.asarray(accel_enu_m_s2, dtype=float)
        if a.ndim != 1 or a.shape[0] not in (2, 3):
            raise InvalidSetpointError(f"UAV {name}: acceleration must have 2 or 3 components, got shape {a.shape}")
        if not np.all(np.isfinite(a)) or not math.isfinite(t_s):
            raise InvalidSetpointError(f"UAV {name}: non-finite acceleration command {a.tolist()} at t={t_s}; not sent")
        if self.conn.closed:
            raise InvalidSetpointError(f"UAV {name}: link closed")
        if not self._streaming:
            why = "watchdog tripped" if self.watchdog.tripped else "call start_offboard() first"
            raise InvalidSetpointError(f"UAV {name}: not streaming ({why}); command not sent")
        st = self.telemetry.state()
        if profile.airframe == "multicopter":
            with self.conn.lock:
                self._handover = None
                ref = self.integrator.step(a, t_s, st.position_enu_m, st.velocity_enu_m_s)
            msg = self._position_target_msg(ref)
            sp = Setpoint(ref, profile.setpoint_mask, 0.0)
        else:
            hold = self.integrator.hold_altitude_m
            acc = self.integrator.clamp_accel(np.append(a, 0.0) if a.shape[0] == 2 else a)
            cmd = accel_to_attitude(acc[:2] if a.shape[0] == 2 else acc, st.velocity_enu_m_s, float(st.position_enu_m[2]),
                                    hold if hold is not None else float(st.position_enu_m[2]), self.ctx.settings.fixedwing)
            msg = self._attitude_msg(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_ned_rad, cmd.thrust)
            sp = Setpoint(None, profile.attitude_mask, 0.0, cmd.roll_rad, cmd.pitch_rad, cmd.thrust, cmd.airspeed_m_s)
            if profile.airspeed_command:
                self._send_airspeed(cmd.airspeed_m_s)
        self.conn.send(msg)
        now = self.clock.now_s()
        with self.conn.lock:
            self._last_msg_out = msg
            self._t_last_out = now
        if not self.watchdog.armed:
            self.watchdog.arm()
        self.watchdog.feed()
        sp = replace(sp, t_wire_s=now)
        self.last_setpoint = sp
        return sp

    def _send_airspeed(self, airspeed_m_s: float) -> None:
        """MAV_CMD_GUIDED_CHANGE_SPEED (airspeed, slew) when the target moved by 0.01 m/s or 1 s passed; not waited
        for (the 10 Hz loop must not block on an ACK; ArduPlane ignores a repeat of the same airspeed).  The target
        leads the speed by ``a_lon * lead_s``: a speed loop of time constant ``lead_s`` then gives ``a_lon``, so
        small corrections matter and a coarse threshold (0.1 m/s) cost a built-in paper_square 0.59 m RMS."""
        fw = self.ctx.settings.fixedwing
        target = round(min(fw.max_speed_m_s, max(fw.min_speed_m_s, airspeed_m_s)), 2)
        now = self.clock.now_s()
        last = self._airspeed_sent
        if last is not None and abs(last[0] - target) < 0.01 and now - last[1] < 1.0:
            return
        # the target already leads the speed by a_lon * lead_s; slewing it slower than that would add a lag
        slew = fw.airspeed_slew_max_m_s2
        self.conn.send(self.conn.mav.command_long_encode(
            self.conn.require_target(), self.conn.target_component, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0,
            0.0, target, slew, 0.0, 0.0, 0.0, 0.0))
        self._airspeed_sent = (target, now)

    def _stop_stream(self) -> None:
        self._streaming = False
        with self.conn.lock:
            self._handover = None
        self.watchdog.disarm()

    def hold(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command the profile's safe mode (PX4 Hold, ArduPilot LOITER)."""
        self._stop_stream()
        self.action.set_mode(self.ctx.profile.hold_mode, timeout_s)

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command RTL (:meth:`MavlinkAction.nav_mode`); a later :meth:`start_offboard` resumes."""
        self._stop_stream()
        self.action.nav_mode("rtl", timeout_s)

    def land(self, timeout_s: float = 5.0) -> None:
        """Stop streaming and command LAND; a fixed wing refuses first (:class:`LandingRefusedError`, stream untouched)."""
        if self.ctx.profile.airframe == "fixedwing":
            raise LandingRefusedError(f"UAV {self.ctx.name}: fixed wing: no landing sequence")
        self._stop_stream()
        self.action.nav_mode("land", timeout_s)

"""The MAVLink adapter runs on the clock given to ``connect(..., clock=)``.

Unit checks on a :class:`~onboard.ports.ManualClock` (no vehicle: messages are
injected into the connection, the wire is read back on a local UDP socket): state
times, setpoint wire times, the handover reference, time_boot_ms, the stream
period, the stall watchdog and the COMMAND_ACK timeout all move with the fake
clock and with nothing else.

End to end: the built-in vehicle at ``--speedup 4`` and the adapter on
``ScaledClock(4)``: arm, take off, start offboard, a constant acceleration for 5
clock-seconds; the velocity change measured on the vehicle's own time
(``time_boot_ms``) is the commanded acceleration times the elapsed time, and the
watchdog stays quiet.  Oracle as in ``tests/test_adapter_follow.py``: double
integrator, ``v(t) = v0 + a t`` with the vehicle lagging the reference by < 0.5 s.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from onboard.autopilot import connect
from onboard.autopilot.adapter import AutopilotLink
from onboard.autopilot.clock import clock_sleep, real_interval_s, speedup_of
from onboard.autopilot.watchdog import Watchdog
from onboard.ports import ManualClock, MonotonicClock, ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

T0 = 1000.0  # the fake clock's time when the link is opened, s


# ---------------------------------------------------------------- helpers
def test_clock_helpers() -> None:
    assert speedup_of(MonotonicClock()) == 1.0 and speedup_of(ManualClock()) == 1.0
    assert speedup_of(ScaledClock(4)) == 4.0
    assert real_interval_s(ScaledClock(4), 1.0) == 0.25 and real_interval_s(ManualClock(), 1.0) == 1.0
    clock_sleep(ScaledClock(4), -1.0)  # nothing to sleep


def test_watchdog_takes_a_clock() -> None:
    clock = ManualClock(50.0)
    wd = Watchdog(0.5, clock=clock)
    wd.arm()
    clock.advance(0.4)
    wd.feed()
    clock.advance(0.5)
    assert not wd.check()
    clock.advance(0.01)
    assert wd.check() and wd.tripped


# ---------------------------------------------------------------- ManualClock-driven link (no vehicle)
class _Wire:
    """What the link sends to ``udpout:`` (read on a thread), decoded."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = int(self.sock.getsockname()[1])
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self.msgs: list[Any] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            for m in self._parser.parse_buffer(data) or []:
                with self._lock:
                    self.msgs.append(m)

    def of(self, kind: str, pred: Callable[[Any], bool] = lambda m: True) -> list[Any]:
        with self._lock:
            return [m for m in self.msgs if m.get_type() == kind and pred(m)]

    def wait_for(self, kind: str, pred: Callable[[Any], bool], timeout_s: float = 5.0) -> Any:
        """Real-time wait for a frame (the fake clock does not move by itself)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self.of(kind, pred)
            if found:
                return found[-1]
            time.sleep(0.01)
        raise AssertionError(f"no {kind} matching on the wire within {timeout_s} s")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


_VEHICLE = mav.MAVLink(None, srcSystem=1, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)


def _from_vehicle(msg: Any) -> Any:
    """``msg`` as received from system 1's autopilot (packed and parsed, so it has a header)."""
    return mav.MAVLink(None).parse_buffer(msg.pack(_VEHICLE))[0]


def _heartbeat(custom_mode: int) -> Any:
    return _from_vehicle(_VEHICLE.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                                                   mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                   custom_mode, mav.MAV_STATE_ACTIVE))


def _spin(clock: ManualClock, until: Callable[[], bool], step_s: float, limit_s: float) -> None:
    """Advance the fake clock by ``step_s`` every 20 ms of real time until ``until()`` (at most ``limit_s`` of clock)."""
    start = clock.now_s()
    while not until():
        assert clock.now_s() - start < limit_s, "condition not met"
        clock.advance(step_s)
        time.sleep(0.02)


def test_link_times_follow_the_injected_clock() -> None:
    clock = ManualClock(T0)
    wire = _Wire()
    link = connect(f"udpout:127.0.0.1:{wire.port}", "px4-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                   clock=clock)
    assert isinstance(link, AutopilotLink)
    try:
        assert link.clock is clock and link.connection.clock is clock and link.offboard.clock is clock
        assert link.connection.t0 == T0
        offboard_mode = link.profile.modes["offboard"]
        conn = link.connection
        # --- received messages are stamped with the clock
        clock.set(T0 + 0.5)
        conn.on_message(_heartbeat(offboard_mode))
        conn.on_message(_from_vehicle(_VEHICLE.gps_global_origin_encode(
            int(DEFAULT_ORIGIN.lat_deg * 1e7), int(DEFAULT_ORIGIN.lon_deg * 1e7), int(DEFAULT_ORIGIN.alt_m * 1000))))
        conn.on_message(_from_vehicle(_VEHICLE.local_position_ned_encode(0, 1.0, 2.0, -20.0, 3.0, 0.0, 0.0)))
        st = link.state()
        assert st.t_last_msg_s == T0 + 0.5 and st.t_position_s == T0 + 0.5
        assert st.mode == "offboard" and st.armed
        clock.set(T0 + 1.0)
        conn.on_message(_heartbeat(offboard_mode))
        st = link.state()
        assert st.t_last_msg_s == T0 + 1.0 and st.t_position_s == T0 + 0.5  # position 0.5 s old on the clock

        # --- handover: the reference continues the measured velocity (3 m/s north) on the clock
        link.start_offboard()  # already in offboard: no mode command, nothing to wait for on the clock
        handover = link.offboard._handover
        assert handover is not None
        ref, t_ref = handover
        assert t_ref == T0 + 1.0 and ref.t_s == pytest.approx(1.0)  # link time since t0
        np.testing.assert_allclose(ref.position_enu_m, [2.0, 1.0 + 3.0 * 0.5, 20.0])  # + v * telemetry age (0.5 s)
        first = wire.wait_for("SET_POSITION_TARGET_LOCAL_NED", lambda m: True)
        assert first.time_boot_ms == 1000 and first.x == pytest.approx(2.5)
        # the stream re-sends on the clock's period, not on real time: nothing more while the clock stands still
        time.sleep(0.3)
        assert len(wire.of("SET_POSITION_TARGET_LOCAL_NED")) == 1
        clock.advance(0.5)
        moved = wire.wait_for("SET_POSITION_TARGET_LOCAL_NED", lambda m: m.time_boot_ms == 1500)
        assert moved.x == pytest.approx(2.5 + 3.0 * 0.5, abs=1e-4)  # the handover advanced 0.5 s of clock time
        assert moved.vx == pytest.approx(3.0)

        # --- commands: wire time on the clock; the caller's t_s is the mission time
        sp = link.send_acceleration([0.0, 0.5], t_s=42.0)
        assert sp.t_wire_s == T0 + 1.5
        assert link.last_setpoint is sp and sp.reference is not None and sp.reference.t_s == 42.0
        assert link.offboard._handover is None

        # --- the watchdog counts clock time: a real-time pause of 0.8 s is no stall
        time.sleep(0.8)
        assert link.streaming and not link.watchdog.tripped
        clock.advance(0.45)
        time.sleep(0.2)
        assert link.streaming and not link.watchdog.tripped
        clock.advance(0.1)  # 0.55 s of clock since the command > stall_timeout_s 0.5
        deadline = time.monotonic() + 5.0
        while link.streaming and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.watchdog.tripped and not link.streaming

        # --- the hold command's ACK timeout is clock time: one try while the clock stands, then the retries
        def set_modes() -> list[Any]:
            return wire.of("COMMAND_LONG", lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)

        wire.wait_for("COMMAND_LONG", lambda m: m.command == mav.MAV_CMD_DO_SET_MODE)
        time.sleep(link.settings.ack_timeout_s + 0.5)  # real time (a real-time timeout would re-send at 1.5 s)
        assert [m.confirmation for m in set_modes()] == [0]
        _spin(clock, lambda: len(set_modes()) >= link.settings.command_retries, 0.1, 10.0)
        assert [m.confirmation for m in set_modes()] == list(range(link.settings.command_retries))
    finally:
        link.close()
        wire.close()


# ---------------------------------------------------------------- end to end at speedup 4
SPEEDUP = 4.0


def _velocity_log(link: AutopilotLink) -> list[tuple[float, np.ndarray]]:
    """From now on, ``(vehicle time s, ENU velocity)`` of every LOCAL_POSITION_NED (time_boot_ms: vehicle time)."""
    log: list[tuple[float, np.ndarray]] = []

    def on_lpn(msg: Any, now: float) -> None:
        log.append((msg.time_boot_ms / 1000.0, np.array([msg.vy, msg.vx, -msg.vz])))  # NED -> ENU

    with link.connection.lock:  # handlers run under this lock
        link.connection.subscribe(("LOCAL_POSITION_NED",), on_lpn)
    return log


@pytest.mark.integration
@pytest.mark.timeout(120)
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_constant_acceleration_at_speedup_4_on_clock_time(personality: str) -> None:
    """Vehicle at --speedup 4, adapter on ScaledClock(4): a = (1, -0.5) m/s^2 for 5 clock-seconds gives dv = a t."""
    clock = ScaledClock(SPEEDUP)
    with running_vehicle(personality, start_enu_m=(5.0, -3.0, 0.0), prearm_delay_s=0.5, speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1, clock=clock)
        assert isinstance(link, AutopilotLink)
        try:
            # every timeout below is clock time (4x shorter in real time)
            link.wait_ready(40.0)
            if personality == "ardupilot":
                link.start_guided()
            link.arm(40.0)
            link.takeoff(8.0, 60.0)
            link.start_offboard()
            assert link.state().mode == link.profile.guided_mode
            log = _velocity_log(link)
            a = np.array([1.0, -0.5])
            u = a / np.linalg.norm(a)
            clock_sleep(clock, 1.0)  # settle in the guided hover
            t_v0, v0 = log[-1]
            t_start = clock.now_s()
            t_mission0 = 100.0  # mission time: not the link's clock
            while (t := clock.now_s() - t_start) < 5.0:
                link.send_acceleration(a.tolist(), t_mission0 + t)
                clock_sleep(clock, 0.1)
            t_cmd_s = clock.now_s() - t_start
            t_v1, v1 = log[-1]
            assert link.streaming and not link.watchdog.tripped, "the watchdog tripped at speedup 4"
            assert link.state().mode == link.profile.guided_mode

            # vehicle time and the adapter's clock run at the same rate (both 4x; telemetry arrival jitter only)
            assert t_v1 - t_v0 == pytest.approx(t_cmd_s, abs=0.5)
            dv = (v1 - v0)[:2]
            expected = np.linalg.norm(a) * t_cmd_s  # ~5.6 m/s
            print(f"{personality} x{SPEEDUP:g}: dv {dv.round(2)} over {t_cmd_s:.2f} clock-s "
                  f"({t_v1 - t_v0:.2f} vehicle-s); expected {expected:.2f} m/s along {a}")
            # the vehicle lags the reference (first-order lag + telemetry): the same 0.7 m/s as at speedup 1
            assert float(np.dot(dv, u)) == pytest.approx(expected, abs=0.7)
            cross = dv[0] * u[1] - dv[1] * u[0]
            assert abs(cross) < 0.3, f"velocity change {dv} not along the commanded acceleration {a}"
            # the slope on vehicle time over the last 3 s of commands is |a| (a slower clock would give |a| / 4)
            window = [(tv, float(np.dot(v[:2], u))) for tv, v in log if t_v1 - 3.0 <= tv <= t_v1]
            slope = np.polyfit([w[0] for w in window], [w[1] for w in window], 1)[0]
            assert slope == pytest.approx(np.linalg.norm(a), rel=0.15)
        finally:
            link.close()

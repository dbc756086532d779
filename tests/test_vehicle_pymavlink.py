"""The built-in vehicle driven with plain pymavlink, as a separate process (independent of our adapter).

The sequences run the vehicle at ``--speedup 4`` and time the test on a
``ScaledClock(4)`` (the vehicle's rate): every wait, deadline, setpoint period and
pause below is in vehicle seconds (``clock_sleep``; pymavlink's ``recv_match``
timeouts are real time, so they are converted with ``real_interval_s``); the
expectations on vehicle time use ``time_boot_ms``.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from onboard.autopilot.clock import clock_sleep, real_interval_s  # noqa: E402
from onboard.autopilot.frames import enu_to_geodetic  # noqa: E402
from onboard.ports import Clock, MonotonicClock, ScaledClock  # noqa: E402
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN  # noqa: E402
from sitl_scenarios.builtin_vehicle.testing import running_vehicle  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
mav = mavutil.mavlink
#: vehicle time runs this many times faster than real time in the sequences below
SPEEDUP = 4.0
REAL_TIME = MonotonicClock()


def _open(address: str) -> mavutil.mavfile:
    return mavutil.mavlink_connection(address, source_system=250, source_component=191, dialect="ardupilotmega")


def _wait(conn: mavutil.mavfile, kind: str, cond=lambda m: True, timeout_s: float = 10.0, stream_mask: int | None = None,  # type: ignore[no-untyped-def]
          clock: Clock = REAL_TIME):
    """Wait for a message; with ``stream_mask``, keep streaming a 5 m hover setpoint at 10 Hz meanwhile.

    ``timeout_s`` and the stream period are seconds of ``clock`` (the vehicle's rate)."""
    deadline = clock.now_s() + timeout_s
    while clock.now_s() < deadline:
        if stream_mask is not None:
            conn.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, stream_mask,
                                                        0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0)
        m = conn.recv_match(type=kind, blocking=True,
                            timeout=real_interval_s(clock, 0.1 if stream_mask is not None else 0.5))  # real time
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {kind} matching within {timeout_s} s")


def _fresh(conn: mavutil.mavfile, kind: str, clock: Clock = REAL_TIME):  # type: ignore[no-untyped-def]
    """Drop everything buffered, then return the next ``kind`` message."""
    while conn.recv_match(blocking=False) is not None:
        pass
    return _wait(conn, kind, clock=clock)


TEXTS: list[str] = []


def _cmd(conn: mavutil.mavfile, command: int, *params: float, clock: Clock = REAL_TIME) -> int:
    """Send a COMMAND_LONG, return the ACK result (within 10 s of ``clock``); STATUSTEXTs seen meanwhile go to TEXTS."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, command, 0, *p)
    deadline = clock.now_s() + 10.0
    while clock.now_s() < deadline:
        m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=real_interval_s(clock, 0.5))
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            TEXTS.append(m.text)
        elif m.command == command:
            return int(m.result)
    raise AssertionError(f"no COMMAND_ACK for {command}")


def _stream(conn: mavutil.mavfile, mask: int, pos=(0, 0, -5), vel=(0, 0, 0), acc=(0, 0, 0), n: int = 5,  # type: ignore[no-untyped-def]
            clock: Clock = REAL_TIME) -> None:
    """``n`` setpoints, one every 0.1 s of ``clock``."""
    for _ in range(n):
        conn.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, *acc, 0, 0)
        clock_sleep(clock, 0.1)


def test_px4_personality_sequence() -> None:
    clk = ScaledClock(SPEEDUP)
    # PX4's clock runs from boot: the pre-arm delay (vehicle time) covers opening the connection and the first
    # HEARTBEAT (1 s of vehicle time) with room to spare, also when process start-up is slow in vehicle time
    prearm_s = 4.0
    with running_vehicle("px4", prearm_delay_s=prearm_s, speedup=SPEEDUP) as (_, address):
        c = _open(address)
        hb = _wait(c, "HEARTBEAT", clock=clk)
        assert (hb.autopilot, hb.type) == (mav.MAV_AUTOPILOT_PX4, mav.MAV_TYPE_QUADROTOR)
        assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
        assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER (Hold)
        # arming refused until the (simulated) EKF is ready, with a STATUSTEXT
        assert _cmd(c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, clock=clk) == mav.MAV_RESULT_TEMPORARILY_REJECTED
        assert any("Preflight" in t for t in TEXTS)
        # Offboard without a setpoint stream is denied
        assert _cmd(c, mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, clock=clk) == mav.MAV_RESULT_DENIED
        # the pre-arm delay is over on the vehicle's own time
        _wait(c, "LOCAL_POSITION_NED", lambda m: m.time_boot_ms > 1000 * prearm_s + 100, timeout_s=20.0, clock=clk)
        assert _cmd(c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, clock=clk) == mav.MAV_RESULT_ACCEPTED
        _stream(c, 3072, clock=clk)
        assert _cmd(c, mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, clock=clk) == mav.MAV_RESULT_ACCEPTED
        _wait(c, "HEARTBEAT", lambda m: m.custom_mode == 6 << 16 and m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED,
              stream_mask=3072, clock=clk)
        _wait(c, "LOCAL_POSITION_NED", lambda m: m.z < -1.0, stream_mask=3072, clock=clk)  # climbing toward 5 m
        # stop streaming: COM_OF_LOSS_T (1 s) -> Hold
        _wait(c, "STATUSTEXT", lambda m: "offboard" in m.text.lower(), timeout_s=8.0, clock=clk)
        _wait(c, "HEARTBEAT", lambda m: m.custom_mode == (4 << 16) | (3 << 24), timeout_s=3.0, clock=clk)
        c.close()


def test_ardupilot_personality_sequence() -> None:
    start = (30.0, 40.0, 0.0)
    clk = ScaledClock(SPEEDUP)
    with running_vehicle("ardupilot", prearm_delay_s=1.5, start_enu_m=start, speedup=SPEEDUP) as (_, address):
        clock_sleep(clk, 1.0)  # the clock must not run before a client connects (1 s of vehicle time if it did)
        c = _open(address)
        hb = _wait(c, "HEARTBEAT", clock=clk)
        assert (hb.autopilot, hb.type, hb.custom_mode) == (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_TYPE_QUADROTOR, 0)
        assert _cmd(c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, clock=clk) == mav.MAV_RESULT_FAILED
        assert any(t.startswith("PreArm") for t in TEXTS)
        # own EKF origin: the start point; local position starts at 0 there
        origin = _wait(c, "GPS_GLOBAL_ORIGIN", timeout_s=10.0, clock=clk)
        lat, lon, _ = enu_to_geodetic([start[0], start[1], 0.0], DEFAULT_ORIGIN)
        assert math.isclose(origin.latitude / 1e7, lat, abs_tol=2e-7) and math.isclose(origin.longitude / 1e7, lon, abs_tol=2e-7)
        lp = _wait(c, "LOCAL_POSITION_NED", clock=clk)
        assert lp.time_boot_ms < 6000 and abs(lp.x) < 1e-3 and abs(lp.y) < 1e-3
        assert _cmd(c, mav.MAV_CMD_DO_SET_MODE, 1, 4, clock=clk) == mav.MAV_RESULT_ACCEPTED
        assert _cmd(c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, clock=clk) == mav.MAV_RESULT_ACCEPTED
        assert _cmd(c, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0, clock=clk) == mav.MAV_RESULT_ACCEPTED
        _wait(c, "LOCAL_POSITION_NED", lambda m: m.z < -2.7, timeout_s=15.0, clock=clk)
        # 3128 (position + acceleration, no velocity) is rejected silently: brake, echo a position target
        _stream(c, 3128, pos=(50, 0, -3), acc=(2, 0, 0), n=3, clock=clk)
        echo = _wait(c, "POSITION_TARGET_LOCAL_NED", clock=clk)
        assert echo.type_mask == 3576 and abs(echo.x) < 1.0
        # velocity (3527) is followed and echoed as such; no COMMAND_ACK for setpoints
        _stream(c, 3527, vel=(2, 0, 0), n=10, clock=clk)
        echo = _wait(c, "POSITION_TARGET_LOCAL_NED", lambda m: m.type_mask == 3527, clock=clk)
        assert echo.vx == 2.0
        assert c.recv_match(type="COMMAND_ACK", blocking=False) is None
        # GUID_TIMEOUT (3 s of vehicle time): a stale velocity target is zeroed, the copter stops
        _wait(c, "LOCAL_POSITION_NED", lambda m: m.vx > 1.0, clock=clk)
        _wait(c, "LOCAL_POSITION_NED", lambda m: abs(m.vx) < 0.2, timeout_s=10.0, clock=clk)
        c.close()


def test_arduplane_guided_accepts_attitude_and_only_altitude_from_global_target() -> None:
    clk = ScaledClock(SPEEDUP)
    with running_vehicle("ardupilot", "fixedwing", prearm_delay_s=0.5, start_enu_m=(0.0, 0.0, 100.0),
                         start_vel_enu_m_s=(0.0, 20.0, 0.0), speedup=SPEEDUP) as (_, address):
        c = _open(address)
        hb = _wait(c, "HEARTBEAT", clock=clk)
        assert hb.type == mav.MAV_TYPE_FIXED_WING and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        _wait(c, "GPS_GLOBAL_ORIGIN", clock=clk)  # EKF ready (pre-arm delay over): GUIDED allowed
        assert _cmd(c, mav.MAV_CMD_DO_SET_MODE, 1, 15, clock=clk) == mav.MAV_RESULT_ACCEPTED
        # DO_REPOSITION: only as COMMAND_INT
        assert _cmd(c, mav.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 47.4, 8.55, 100, clock=clk) == mav.MAV_RESULT_UNSUPPORTED
        assert _cmd(c, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, clock=clk) == mav.MAV_RESULT_ACCEPTED
        # SET_ATTITUDE_TARGET 30 deg right bank for 2 s of vehicle time: heading (NED yaw) increases
        y0 = _fresh(c, "ATTITUDE", clk).yaw
        half = math.radians(15)
        for _ in range(20):
            c.mav.set_attitude_target_send(0, 1, 1, 0b111, [math.cos(half), math.sin(half), 0, 0], 0, 0, 0, 0.5)
            clock_sleep(clk, 0.1)
        att = _fresh(c, "ATTITUDE", clk)
        assert att.roll > math.radians(20) and math.remainder(att.yaw - y0, 2 * math.pi) > 0.3
        # SET_POSITION_TARGET_GLOBAL_INT changes only the altitude
        gp0 = _fresh(c, "GLOBAL_POSITION_INT", clk)
        for _ in range(3):
            c.mav.set_position_target_global_int_send(0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
                                                      473000000, 85000000, 120.0, 0, 0, 0, 0, 0, 0, 0, 0)
            clock_sleep(clk, 0.1)
        _wait(c, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 105000, timeout_s=15.0, clock=clk)
        gp = _fresh(c, "GLOBAL_POSITION_INT", clk)
        assert abs(gp.lat - gp0.lat) < 50000  # still near where it was (did not fly to 47.3 deg)
        c.close()


def test_arduplane_takes_the_quaternion_yaw_as_rudder() -> None:
    # Real ArduPlane SITL (docs/sitl.md): in GUIDED the yaw of a full-quaternion SET_ATTITUDE_TARGET
    # is a rudder command (cdeg, full at 4500): wings level, "yaw = the current heading" (90 deg)
    # yaws the aircraft; with the attitude bit set and the yaw-rate bit set (132) only roll and
    # pitch are taken (ArduPlane's mask rules), and the heading holds.
    clk = ScaledClock(SPEEDUP)
    with running_vehicle("ardupilot", "fixedwing", prearm_delay_s=0.5, start_enu_m=(0.0, 0.0, 100.0),
                         start_vel_enu_m_s=(20.0, 0.0, 0.0), speedup=SPEEDUP) as (_, address):
        c = _open(address)
        _wait(c, "GPS_GLOBAL_ORIGIN", clock=clk)
        assert _cmd(c, mav.MAV_CMD_DO_SET_MODE, 1, 15, clock=clk) == mav.MAV_RESULT_ACCEPTED
        half = math.radians(90) / 2
        q_east = [math.cos(half), 0, 0, math.sin(half)]  # level, yaw 90 deg (NED)

        def fly(mask: int) -> float:  # 2 s of vehicle time
            y0 = _fresh(c, "ATTITUDE", clk).yaw
            for _ in range(20):
                c.mav.set_attitude_target_send(0, 1, 1, mask, q_east, 0, 0, 0, 0.5)
                clock_sleep(clk, 0.1)
            att = _fresh(c, "ATTITUDE", clk)
            assert abs(att.roll) < math.radians(3)  # wings level either way
            return math.degrees(math.remainder(att.yaw - y0, 2 * math.pi))

        assert abs(fly(0b10000100)) < 3.0  # roll + pitch only: no turn
        assert fly(0b00000111) > 20.0  # full quaternion: its yaw is full right rudder
        c.close()


def test_nan_and_garbage_do_not_stop_the_vehicle() -> None:
    clk = ScaledClock(SPEEDUP)
    with running_vehicle("px4", speedup=SPEEDUP) as (_, address):
        c = _open(address)
        _wait(c, "HEARTBEAT", clock=clk)
        c.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, *([float("nan")] * 7))
        c.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, float("nan"), 0, 0, 0, 0, 0)
        c.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 3072, *([float("nan")] * 9), 0, 0)
        c.write(b"\xfd\x09garbage-bytes\x00\x00")
        assert _cmd(c, mav.MAV_CMD_DO_SET_MODE, 1, 99, 0, clock=clk) == mav.MAV_RESULT_UNSUPPORTED
        hb = _wait(c, "HEARTBEAT", clock=clk)
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        lp = _wait(c, "LOCAL_POSITION_NED", clock=clk)
        assert np.isfinite([lp.x, lp.y, lp.z]).all()
        c.close()


def _takeoff_track(speedup: float, vehicle_s: float = 8.0) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """PX4 copter: arm, NAV_TAKEOFF to 5 m; ``(time_boot_s, -z)`` of LOCAL_POSITION_NED for ``vehicle_s`` of vehicle time
    after the command, and ``(wall time of arrival, time_boot_s)`` of the same messages."""
    clk = ScaledClock(speedup)  # the helpers' waits at the vehicle's rate
    with running_vehicle("px4", prearm_delay_s=0.5, speedup=speedup) as (_, address):
        c = _open(address)
        # pre-arm delay over (vehicle time)
        _wait(c, "LOCAL_POSITION_NED", lambda m: m.time_boot_ms > 700, timeout_s=20.0, clock=clk)
        assert _cmd(c, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, clock=clk) == mav.MAV_RESULT_ACCEPTED
        t_cmd = _fresh(c, "LOCAL_POSITION_NED", clk).time_boot_ms / 1000.0
        takeoff_alt = DEFAULT_ORIGIN.alt_m + 5.0
        assert _cmd(c, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, takeoff_alt, clock=clk) == mav.MAV_RESULT_ACCEPTED
        track: list[tuple[float, float]] = []
        clock: list[tuple[float, float]] = []
        while not track or track[-1][0] < t_cmd + vehicle_s:
            m = _wait(c, "LOCAL_POSITION_NED", timeout_s=20.0, clock=clk)
            track.append((m.time_boot_ms / 1000.0, -m.z))
            clock.append((time.monotonic(), m.time_boot_ms / 1000.0))
        c.close()
    return track, clock


def _crossing_s(track: list[tuple[float, float]], height_m: float) -> float:
    """Vehicle time at which the climb first passes ``height_m`` (linear interpolation between samples)."""
    for (t0, h0), (t1, h1) in zip(track, track[1:], strict=False):
        if h0 < height_m <= h1:
            return t0 + (t1 - t0) * (height_m - h0) / (h1 - h0)
    raise AssertionError(f"never reached {height_m} m: {track[-1]}")


def test_speedup_runs_vehicle_time_faster_with_the_same_vehicle_time_trajectory() -> None:
    # the two vehicles fly at the same time (the real-time one sets the duration), each in its own thread
    with ThreadPoolExecutor(2) as pool:
        slow_run, fast_run = pool.submit(_takeoff_track, 1.0), pool.submit(_takeoff_track, 5.0)
        slow, _ = slow_run.result()
        fast, clock = fast_run.result()
    # time_boot_ms advances ~5x faster than the real clock (over ~1.6 s of real time; arrival jitter only)
    (w0, v0), (w1, v1) = clock[0], clock[-1]
    ratio = (v1 - v0) / (w1 - w0)
    print(f"speedup 5: time_boot_ms / wall clock = {ratio:.2f} over {w1 - w0:.2f} s of wall time")
    assert 4.0 < ratio < 6.0
    # the same climb in vehicle time: aligned at 0.5 m, heights agree along the whole trajectory
    ts, tf = _crossing_s(slow, 0.5), _crossing_s(fast, 0.5)
    for h in (1.0, 2.5, 4.0, 4.5):
        assert _crossing_s(fast, h) - tf == pytest.approx(_crossing_s(slow, h) - ts, abs=0.06)
    grid = np.arange(0.0, 6.0, 0.05)
    h_slow = np.interp(grid, [t - ts for t, _ in slow], [h for _, h in slow])
    h_fast = np.interp(grid, [t - tf for t, _ in fast], [h for _, h in fast])
    assert np.max(np.abs(h_fast - h_slow)) < 0.1
    assert h_fast[-1] == pytest.approx(5.0, abs=0.3)  # took off to 5 m and holds there


@pytest.mark.parametrize("bad", ["0", "-1", "101", "nan", "inf"])
def test_bad_speedup_is_a_one_line_error_with_status_2(bad: str) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "sitl_scenarios.builtin_vehicle", "--speedup", bad, "--port", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--speedup" in lines[0] and "0 < K <= 100" in lines[0]

"""The multicopter adapter's commands are followed: measured velocity against the commanded one (built-in vehicle).

Oracle: a constant acceleration ``a`` from a measured velocity ``v0`` gives
``v(t) = v0 + a t`` (double integrator, until the speed limit); a zero command
keeps the velocity the vehicle had when the stream started.  The caller's clock
is the mission time (starting at 0), unrelated to when the link was opened —
as in ``uavf onboard``.

The vehicle runs at ``--speedup 4`` and the adapter on ``ScaledClock(4)``: the
waits, the command period and the sample times are clock-seconds (the vehicle's
own rate), so each sequence takes a quarter of its vehicle time.

The oracle is an ideal follower, so the built-in vehicles fly the generic model (``--no-identified``), not
the dynamics fitted to real ArduCopter: that one lags a moving target by its measured 0.14 s delay and dips
an airborne copter's speed at the switch (by up to 1.7 m/s from 8 m/s, depending on the telemetry's age),
which is the real autopilot's behaviour, tested against its recording in tests/test_builtin_replay.py.

This is the regression test of the "vehicles drift west at ~2 m/s instead of
flying east at 8 m/s" report (tests/test_process_adapter.py): the adapter's
``start_offboard`` streamed a zero-velocity target at the mode switch (braking
a moving copter) and the built-in vehicle, spawned airborne with a velocity,
braked and flew back to its spawn point in Hold before the mission started.
"""

from __future__ import annotations

import numpy as np
import pytest

from onboard.autopilot import connect
from onboard.autopilot.adapter import AutopilotLink
from onboard.autopilot.clock import clock_sleep
from onboard.ports import ScaledClock
from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
from sitl_scenarios.builtin_vehicle.testing import running_vehicle

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

START_ENU_M = (0.0, 12.0, 20.0)
START_VEL_ENU_M_S = (8.0, 0.0, 0.0)
#: vehicle time (and the adapter's clock) runs this many times faster than real time
SPEEDUP = 4.0


def _mission_clock_fly(link: AutopilotLink, accel: list[float], seconds: float,
                      t_mission0_s: float) -> list[tuple[float, np.ndarray]]:
    """Command ``accel`` every 0.1 s on a mission clock starting at ``t_mission0_s``; return (t, measured velocity).

    ``seconds``, the period and ``t`` are seconds of the link's clock."""
    out = []
    clock = link.clock
    t0 = clock.now_s()
    while (t := clock.now_s() - t0) < seconds:
        link.send_acceleration(accel, t_mission0_s + t)
        out.append((t, link.state().velocity_enu_m_s.copy()))
        clock_sleep(clock, 0.1)
    return out


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_airborne_copter_keeps_its_velocity_until_and_through_the_switch(personality: str) -> None:
    """Spawned airborne at 8 m/s east: still 8 m/s east after a wait, through start_offboard, on zero commands."""
    with running_vehicle(personality, start_enu_m=START_ENU_M, start_vel_enu_m_s=START_VEL_ENU_M_S, prearm_delay_s=0.0,
                         extra_args=["--max-speed", "16", "--max-accel", "5", "--no-identified"],
                         speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            clock_sleep(link.clock, 2.0)  # the ground station's set-up before the mission start
            v = link.state().velocity_enu_m_s
            np.testing.assert_allclose(v[:2], START_VEL_ENU_M_S[:2], atol=0.3)
            link.start_offboard()
            samples = _mission_clock_fly(link, [0.0, 0.0], 3.0, 0.0)
            for _, v in samples:
                assert v[0] > 6.5 and abs(v[1]) < 0.5, f"velocity {v} while commanding zero acceleration from 8 m/s east"
            assert abs(link.state().position_enu_m[2] - START_ENU_M[2]) < 1.0
        finally:
            link.close()


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_constant_acceleration_is_followed_on_the_mission_clock(personality: str) -> None:
    """From a hover, a = (1, -0.5) m/s^2 for 3 s: measured velocity ~ a t (mission clock far from the link's clock)."""
    with running_vehicle(personality, start_enu_m=(5.0, -3.0, 15.0), prearm_delay_s=0.0,
                         extra_args=["--no-identified"], speedup=SPEEDUP) as (_, address):
        link = connect(address, f"{personality}-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1,
                       clock=ScaledClock(SPEEDUP))
        assert isinstance(link, AutopilotLink)
        try:
            link.wait_ready(20.0)
            link.start_offboard()
            a = np.array([1.0, -0.5])
            samples = _mission_clock_fly(link, a.tolist(), 3.5, 100.0)  # mission time 100 s: not the adapter's own clock
            t_end, v_end = samples[-1]
            # the vehicle lags the reference (first-order lag + telemetry), so allow ~0.5 s of delay
            expected = a * t_end
            assert np.dot(v_end[:2], a) / np.linalg.norm(a) == pytest.approx(np.linalg.norm(expected), abs=0.7)
            cross = v_end[0] * a[1] - v_end[1] * a[0]
            assert abs(cross) / np.linalg.norm(a) < 0.3, f"velocity {v_end} not along the commanded acceleration {a}"
        finally:
            link.close()

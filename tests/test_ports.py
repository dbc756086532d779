"""Every vehicle backend satisfies onboard.ports.Vehicle (and its roles); the clocks of onboard.ports.

The type checker verifies the same statically (``onboard/autopilot/_conformance.py``).
"""

from __future__ import annotations

import importlib.util
import inspect
import time

import numpy as np
import pytest

from onboard.autopilot.direct import DirectVehicle
from onboard.autopilot.roles import Action, Param, Telemetry
from onboard.ports import ManualClock, MonotonicClock, ScaledClock, Vehicle, VehicleState


def _members(proto: type) -> set[str]:
    return {n for n in vars(proto) if not n.startswith("_")}


def _conforms(cls: type, proto: type) -> None:
    """``cls`` has every member of ``proto``: properties as properties, methods with the same parameters and defaults."""
    for name in _members(proto):
        want = inspect.getattr_static(proto, name)
        have = inspect.getattr_static(cls, name, None)
        assert have is not None, f"{cls.__name__} lacks {proto.__name__}.{name}"
        if isinstance(want, property):
            assert isinstance(have, property), f"{cls.__name__}.{name} is not a property"
            continue
        want_p = list(inspect.signature(want).parameters.values())
        have_p = list(inspect.signature(have).parameters.values())
        assert [(p.name, p.default) for p in have_p[: len(want_p)]] == [(p.name, p.default) for p in want_p], \
            f"{cls.__name__}.{name}{inspect.signature(have)} does not match {proto.__name__}.{name}{inspect.signature(want)}"
        assert all(p.default is not inspect.Parameter.empty or p.kind is p.VAR_POSITIONAL for p in have_p[len(want_p):])


def test_direct_vehicle_is_a_vehicle() -> None:
    clock = ManualClock()
    v = DirectVehicle([0.0, 0.0], [1.0, 0.0], accel_max_m_s2=2.0, clock=clock.now_s)
    assert isinstance(v, Vehicle) and isinstance(v, Telemetry) and isinstance(v, Action)
    for proto in (Vehicle, Telemetry, Action):
        _conforms(DirectVehicle, proto)
    assert not v.streaming
    v.start_offboard()
    assert v.streaming
    clock.advance(2.0)
    st = v.state()
    assert type(st) is VehicleState and st.mode == "offboard" and st.t_position_s == 2.0
    np.testing.assert_allclose(st.position_enu_m, [2.0, 0.0])
    v.hold()
    assert not v.streaming and v.state().mode == "hold"


def test_autopilot_link_is_a_vehicle() -> None:
    from onboard.autopilot import connect
    from onboard.autopilot.adapter import AutopilotLink
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.builtin_vehicle.testing import free_port

    for proto in (Vehicle, Telemetry, Action, Param):
        _conforms(AutopilotLink, proto)
    link = connect(f"udpin:127.0.0.1:{free_port()}", "px4-copter", origin=DEFAULT_ORIGIN, name="uav1")
    try:
        assert isinstance(link, AutopilotLink)
        for proto in (Vehicle, Telemetry, Action, Param):
            assert isinstance(link, proto), proto
        assert isinstance(link.telemetry, Telemetry) and isinstance(link.action, Action) and isinstance(link.param, Param)
        assert not link.streaming
    finally:
        link.close()
    link.close()  # idempotent


def test_mavsdk_link_is_a_vehicle() -> None:
    from onboard.autopilot.mavsdk_backend import MavsdkLink

    for proto in (Vehicle, Telemetry, Action, Param):
        _conforms(MavsdkLink, proto)  # Param: the bring-up reads and sets the profile's parameters
    if importlib.util.find_spec("mavsdk") is None:
        return
    from onboard.autopilot import connect
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.builtin_vehicle.testing import free_port

    link = connect(f"udpin:127.0.0.1:{free_port()}", "mavsdk-px4", origin=DEFAULT_ORIGIN, name="uav2")
    try:
        assert isinstance(link, MavsdkLink)
        assert isinstance(link, Vehicle) and isinstance(link, Telemetry) and isinstance(link, Action)
        assert isinstance(link, Param)
        assert link.streaming is False  # the runner's VehicleProxy reads it before start_offboard
    finally:
        link.close()


def test_manual_clock() -> None:
    c = ManualClock(5.0)
    assert c.now_s() == 5.0
    assert c.advance(0.25) == 5.25 and c.now_s() == 5.25
    c.set(7.0)
    assert c.now_s() == 7.0
    with pytest.raises(ValueError, match="cannot go back"):
        c.advance(-0.1)
    with pytest.raises(ValueError, match="cannot go back"):
        c.set(6.0)
    assert c.now_s() == 7.0


def test_scaled_clock() -> None:
    with pytest.raises(ValueError, match="speedup"):
        ScaledClock(0.0)
    with pytest.raises(ValueError, match="speedup"):
        ScaledClock(float("inf"))
    c = ScaledClock(10.0)
    assert c.real_interval_s(1.0) == pytest.approx(0.1)
    r0a = time.monotonic()
    t0 = c.now_s()
    r0b = time.monotonic()
    time.sleep(0.05)
    r1a = time.monotonic()
    t1 = c.now_s()
    r1b = time.monotonic()
    # real time, 10 times faster (bracketed by the real clock around each reading)
    assert 10.0 * (r1a - r0b) - 1e-9 <= t1 - t0 <= 10.0 * (r1b - r0a) + 1e-9
    m = MonotonicClock()
    assert m.now_s() <= m.now_s()

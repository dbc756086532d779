"""The node enters an external autopilot's stream ahead of the mission start (``NodeOptions.engage_lead_s``).

The guided / offboard mode switch waits for the autopilot (PX4: a setpoint stream, then the mode and its
confirmation); made in the first flying cycle, that wait delayed every UAV's first command.  Oracles: the
vehicle's ``start_offboard`` calls on the node's clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from onboard.autopilot.errors import ModeRejectedError
from onboard.core.node import NodeOptions, OnboardNode
from onboard.model.vehicle import DoubleIntegrator
from sitl_scenarios.fasttime.vehicles import ModelVehicle
from tests.test_core_rtl_land import Rig

START_S = 5.0


class _Recording(ModelVehicle):
    """A model vehicle that records when it was told to start streaming; the first ``refuse`` calls fail."""

    def __init__(self, clock: Any, refuse: int = 0) -> None:
        super().__init__(DoubleIntegrator(np.zeros(2), np.array([20.0, 0.0])), clock.now_s)
        self._test_clock, self.calls, self.refuse = clock, [], refuse

    def start_offboard(self, hold_altitude_m: float | None = None, timeout_s: float = 5.0) -> None:
        self.calls.append(round(self._test_clock.t_s, 6))
        if len(self.calls) <= self.refuse:
            raise ModeRejectedError("UAV 1: OFFBOARD refused (test)", 176, 4)
        super().start_offboard(hold_altitude_m, timeout_s)


def _cycle_times(seconds: float) -> list[float]:
    """The clock at each of the rig's cycles (it advances 0.01 s ten times a cycle, as floats add)."""
    t, out = 0.0, []
    for _ in range(int(round(seconds / 0.1))):
        out.append(t)
        for _ in range(10):
            t += 0.01
    return out


def _first_cycle_at_or_after(t_s: float) -> float:
    return round(next(t for t in _cycle_times(20.0) if t >= t_s), 6)


def _rig(lead_s: float, refuse: int = 0) -> tuple[Rig, _Recording]:
    r = Rig()
    v = _Recording(r.clock, refuse)
    r.vehicle = v
    r.node = OnboardNode(r.core, v, options=NodeOptions(engage_lead_s=lead_s))
    r.core.t_start_s = START_S  # MISSION_START accepted: the start is 5 s ahead
    return r, v


@pytest.mark.parametrize("lead_s", [1.5, 0.7])
def test_the_stream_is_entered_the_lead_before_the_start_and_not_again_at_it(lead_s: float) -> None:
    r, v = _rig(lead_s)
    r.run(START_S + 2.0)
    assert v.calls == [_first_cycle_at_or_after(START_S - lead_s)]
    assert v.streaming
    assert any(c.start for c in r.cycles)  # the core's start came, and found the stream running


def test_without_a_lead_the_stream_is_entered_at_the_start() -> None:
    r, v = _rig(0.0)
    r.run(START_S + 1.0)
    assert v.calls == [_first_cycle_at_or_after(START_S)]


def test_a_refused_engagement_ahead_is_reported_and_retried_at_the_start() -> None:
    r, v = _rig(1.5, refuse=1)
    r.run(START_S + 1.0)
    assert v.calls == [_first_cycle_at_or_after(START_S - 1.5), _first_cycle_at_or_after(START_S)]
    assert any(t.startswith("engage failed: UAV 1: OFFBOARD refused") for t in r.texts())
    assert v.streaming


def test_a_node_stopped_by_itself_is_not_engaged_ahead() -> None:
    """A hold the node commanded (a failsafe before the start) is not undone by the engagement ahead."""
    r, v = _rig(1.5)
    r.node._stopped_by_node = True
    r.run(START_S - 0.5)
    assert v.calls == []

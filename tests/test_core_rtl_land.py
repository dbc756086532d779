"""The onboard core's MAV_CMD_NAV_RETURN_TO_LAUNCH / MAV_CMD_NAV_LAND (issue 14), through its node and a model vehicle.

The ground's COMMAND_LONG goes over a signed link into :class:`AutonomyCore`; its answers come back as
decoded COMMAND_ACKs.  Oracles: IN_PROGRESS until the node has called the vehicle, then ACCEPTED once
the vehicle confirmed (the core commands nothing, reports RTL/LAND in UAVF_LINK_STATUS and a
STATUSTEXT) or the backend's refusal (a fixed wing's LAND: DENIED with the reason; an autopilot's
refusal: its MAV_RESULT, FAILED without one); AUTO after an RTL restarts the stream (Command.start,
not a watchdog re-engagement); AUTO after a touchdown is DENIED.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from onboard.autopilot.errors import CommandRefusedError
from onboard.core.autonomy import AutonomyCore
from onboard.core.node import OnboardNode
from onboard.link.codec import MavCodec
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.link.endpoint import LinkEndpoint
from onboard.link.keys import SigningKey
from onboard.mission.schema import parse_scenario
from onboard.model.vehicle import DoubleIntegrator
from onboard.ports import ManualClock
from sitl_scenarios.fasttime.vehicles import ModelVehicle

KEY = SigningKey(bytes(range(32)))
UNIX0 = 1_780_000_000.0
RTL, LAND = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND
MODE = mavlink.MAV_CMD_UAVF_SET_FLIGHT_MODE


def _mission() -> Any:
    return parse_scenario({
        "name": "rtl", "duration_s": 60.0,
        "vehicles": [{"id": 1, "position_m": [0.0, 0.0], "velocity_m_s": [20.0, 0.0]},
                     {"id": 2, "position_m": [0.0, 30.0], "velocity_m_s": [20.0, 0.0]}],
        "formation": {"shape": "none"},
        "limits": {"speed_min_m_s": 15.0, "speed_max_m_s": 30.0, "accel_max_m_s2": 4.9},
    }, "<test_core_rtl_land>")


class Rig:
    """UAV 1's core and node on a model vehicle; a ground endpoint (system 255) that sends commands and reads ACKs."""

    def __init__(self, vehicle: Any = None, airframe: str = "multicopter") -> None:
        self.clock = ManualClock(0.0)
        sc = _mission()
        self.core = AutonomyCore(sc, 1, MavCodec(1, 191, KEY, link_id=1, clock=lambda: UNIX0 + self.clock.t_s))
        self.ground = LinkEndpoint(MavCodec(255, 190, KEY, link_id=1, clock=lambda: UNIX0 + self.clock.t_s))
        self.vehicle = vehicle if vehicle is not None else ModelVehicle(
            DoubleIntegrator(np.array([0.0, 0.0]), np.array([20.0, 0.0])), self.clock.now_s, airframe=airframe)
        self.node = OnboardNode(self.core, self.vehicle)
        self.rx: list[Any] = []
        self.core.t_start_s = 0.0  # a started mission (MISSION_START's effect)
        self.cycles: list[Any] = []

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / 0.1))):
            self.cycles.append(self.node.cycle(self.clock.t_s))
            for _ in range(10):
                self.clock.advance(0.01)
                for frame in self.core.transmit(self.clock.t_s):
                    self.rx += self.ground.receive(frame)
                for frame in self.ground.transmit(self.clock.t_s):
                    self.core.receive(frame, self.clock.t_s)
            if hasattr(self.vehicle, "advance"):
                self.vehicle.advance(0.1)

    def send(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.ground.submit(self.ground.mav.command_long_encode(1, 191, command, 0, *p))

    def acks(self, command: int) -> list[int]:
        return [int(m.result) for m in self.rx if m.get_type() == "COMMAND_ACK" and m.command == command]

    def texts(self) -> list[str]:
        return [str(m.text) for m in self.rx if m.get_type() == "STATUSTEXT"]

    def flight_mode(self) -> int:
        return int([m for m in self.rx if m.get_type() == "UAVF_LINK_STATUS"][-1].flight_mode)


def test_rtl_is_in_progress_then_accepted_once_the_vehicle_confirmed_and_resume_restarts_the_stream() -> None:
    r = Rig()
    r.run(2.0)
    assert r.vehicle.streaming  # the core's start
    r.send(RTL)
    r.run(0.5)
    acks = r.acks(RTL)
    assert acks[0] == mavlink.MAV_RESULT_IN_PROGRESS and acks[-1] == mavlink.MAV_RESULT_ACCEPTED
    assert acks.count(mavlink.MAV_RESULT_ACCEPTED) == 1
    assert r.vehicle.mode == "rtl" and not r.vehicle.streaming and r.core.vehicle_mode == "rtl"
    assert any(c.vehicle_mode == "rtl" for c in r.cycles)
    r.run(2.0)
    assert "flight mode RTL" in r.texts() and r.flight_mode() == mavlink.UAVF_FLIGHT_MODE_RTL
    assert all(c.accel_enu_m_s2 is None for c in r.cycles[-15:])  # the core commands nothing
    r.send(RTL)  # a repeat (the ground's retry after a lost ACK): ACCEPTED, nothing new
    r.run(0.5)
    assert r.acks(RTL)[-1] == mavlink.MAV_RESULT_ACCEPTED and r.vehicle.mode == "rtl"
    # resume (the console's `resume`: AUTO): the stream restarts as at the mission start, not as a re-engagement
    r.send(MODE, mavlink.UAVF_FLIGHT_MODE_AUTO)
    r.run(0.5)
    assert r.acks(MODE)[-1] == mavlink.MAV_RESULT_ACCEPTED
    assert r.vehicle.streaming and r.vehicle.mode == "offboard" and r.core.vehicle_mode is None
    assert any(c.start for c in r.cycles[-5:]) and r.core.counters.stream_reengagements == 0
    r.run(1.0)
    assert r.flight_mode() != mavlink.UAVF_FLIGHT_MODE_RTL


def test_land_lands_and_a_resume_after_touchdown_is_denied() -> None:
    r = Rig()
    r.run(1.0)
    r.send(LAND)
    r.run(30.0)
    assert r.acks(LAND)[-1] == mavlink.MAV_RESULT_ACCEPTED and r.core.vehicle_mode == "land"
    assert not r.vehicle.state().armed and np.linalg.norm(r.vehicle.state().velocity_enu_m_s) < 0.2
    assert r.flight_mode() == mavlink.UAVF_FLIGHT_MODE_LAND and "flight mode LAND" in r.texts()
    r.send(MODE, mavlink.UAVF_FLIGHT_MODE_AUTO)
    r.run(0.5)
    assert r.acks(MODE)[-1] == mavlink.MAV_RESULT_DENIED
    assert any("landed, disarmed" in t for t in r.texts()) and not r.vehicle.streaming


def test_a_fixed_wing_land_is_denied_with_the_reason_and_the_formation_flies_on() -> None:
    r = Rig(airframe="fixedwing")
    r.run(1.0)
    r.send(LAND)
    r.run(1.0)
    assert r.acks(LAND)[-1] == mavlink.MAV_RESULT_DENIED
    assert any(t.startswith("land refused: fixed wing: no landing sequence") for t in r.texts())
    assert r.vehicle.streaming and r.vehicle.mode == "offboard" and r.core.vehicle_mode is None
    r.send(RTL)  # RTL is fine for a fixed wing: it circles home
    r.run(1.0)
    assert r.acks(RTL)[-1] == mavlink.MAV_RESULT_ACCEPTED and r.vehicle.mode == "rtl"


class _RefusingVehicle(ModelVehicle):
    """An autopilot that refuses RTL (COMMAND_ACK TEMPORARILY_REJECTED) or never answers LAND."""

    def return_to_launch(self, timeout_s: float = 5.0) -> None:
        self._streaming = False
        raise CommandRefusedError("UAV uav1: MAV_CMD_NAV_RETURN_TO_LAUNCH refused (DENIED)", RTL,
                                  mavlink.MAV_RESULT_DENIED)

    def land(self, timeout_s: float = 5.0) -> None:
        raise CommandRefusedError("UAV uav1: no COMMAND_ACK for MAV_CMD_NAV_LAND", LAND, None)


def test_an_autopilot_refusal_is_the_ack_and_the_stream_is_re_entered() -> None:
    r = Rig()
    r.vehicle = _RefusingVehicle(DoubleIntegrator(np.array([0.0, 0.0]), np.array([20.0, 0.0])), r.clock.now_s)
    r.node.vehicle = r.vehicle
    r.run(1.0)
    r.send(RTL)
    r.run(1.0)
    assert r.acks(RTL)[-1] == mavlink.MAV_RESULT_DENIED
    assert any(t.startswith("rtl refused: MAV_CMD_NAV_RETURN_TO_LAUNCH refused") for t in r.texts())
    assert r.core.vehicle_mode is None and r.vehicle.streaming  # back in the stream: the formation goes on
    r.send(LAND)
    r.run(1.0)
    assert r.acks(LAND)[-1] == mavlink.MAV_RESULT_FAILED  # no MAV_RESULT from the autopilot: FAILED
    assert any(t.startswith("land refused: no COMMAND_ACK") for t in r.texts())


def test_before_the_start_rtl_is_denied() -> None:
    r = Rig()
    r.core.t_start_s = None
    r.run(0.5)
    r.send(RTL)
    r.run(0.5)
    assert r.acks(RTL) == [mavlink.MAV_RESULT_DENIED]


def test_prestream_stopped_by_the_watchdog_before_the_start_is_re_entered_at_once() -> None:
    """Fixed-wing prestream (straight and level until the start): a watchdog trip before the start is re-engaged on
    the next cycle, counted; a hold the node commanded itself is not."""
    from onboard.core.node import NodeOptions

    r = Rig(airframe="fixedwing")
    r.node = OnboardNode(r.core, r.vehicle, options=NodeOptions(prestream=True))
    r.core.t_start_s = None  # not started
    r.vehicle.start_offboard()  # the bring-up's prestream
    r.run(1.0)
    assert r.vehicle.streaming and r.core.counters.stream_reengagements == 0
    r.vehicle.hold()  # what the adapter's stall watchdog does: stop streaming, the hold mode
    assert not r.vehicle.streaming
    r.run(0.2)
    assert r.vehicle.streaming and r.vehicle.mode == "offboard"
    assert r.core.counters.stream_reengagements == 1
    assert "stream stopped: re-engaging (1)" in r.texts()
    r.node._stopped_by_node = True  # as after a failsafe hold the node commanded
    r.vehicle.hold()
    r.run(0.5)
    assert not r.vehicle.streaming and r.core.counters.stream_reengagements == 1

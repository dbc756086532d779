import numpy as np
import pytest
from scipy.linalg import expm

from onboard.model.vehicle import DoubleIntegrator, continuous_model, discrete_model, fleet_model


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("dt_s", [0.01, 0.1, 0.7])
def test_zoh_is_exact(dim: int, dt_s: float) -> None:
    a, b = continuous_model(dim)
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    e = expm(aug * dt_s)
    ad, bd = discrete_model(dim, dt_s)
    np.testing.assert_allclose(ad, e[:n, :n], atol=1e-12)
    np.testing.assert_allclose(bd, e[:n, n:], atol=1e-12)


def test_step_matches_discrete_model() -> None:
    ad, bd = discrete_model(3, 0.1)
    x = np.array([1.0, -2.0, 3.0, 4.0, 5.0, -6.0])
    u = np.array([0.3, -0.2, 0.1])
    v = DoubleIntegrator(x[:3], x[3:])
    v.step(u, 0.1)
    np.testing.assert_allclose(v.state, ad @ x + bd @ u, atol=1e-12)


def test_fleet_model_is_block_diagonal() -> None:
    aw, bw = fleet_model(4, 2)
    assert aw.shape == (16, 16) and bw.shape == (16, 8)
    a, b = continuous_model(2)
    np.testing.assert_array_equal(aw[4:8, 4:8], a)
    np.testing.assert_array_equal(bw[12:16, 6:8], b)
    assert np.count_nonzero(aw[:4, 4:]) == 0


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        discrete_model(2, 0.0)
    with pytest.raises(ValueError):
        continuous_model(4)


# --------------------------------------------------------------------------- built-in vehicle personalities, without sockets
# (sitl_scenarios.builtin_vehicle: MAVLink messages in, replies and flight state out, on a ManualClock)

import math  # noqa: E402

from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from onboard.ports import ManualClock  # noqa: E402
from sitl_scenarios.builtin_vehicle import VehicleConfig  # noqa: E402
from sitl_scenarios.builtin_vehicle.ardupilot import (  # noqa: E402
    ArduPilotPersonality,
    ArduPlanePersonality,
    arduplane_attitude_fields,
)
from sitl_scenarios.builtin_vehicle.personality import Personality  # noqa: E402
from sitl_scenarios.builtin_vehicle.px4 import Px4Personality  # noqa: E402
from sitl_scenarios.builtin_vehicle.server import build_vehicle  # noqa: E402
from sitl_scenarios.builtin_vehicle.state import VehicleClock  # noqa: E402

ENC = mav.MAVLink(None)
Vec3 = tuple[float, float, float]
HOLD_PX4 = (4 << 16) | (3 << 24)


class Sim:
    """One personality + physics on a manual clock; :meth:`run` steps the physics like the server."""

    def __init__(self, personality: str, airframe: str = "multicopter", *, start_clock: bool = True, **kw: object) -> None:
        self.clock = ManualClock(1000.0)
        self.vclock = VehicleClock(self.clock)
        kw.setdefault("prearm_delay_s", 1.0)
        self.cfg = VehicleConfig(personality=personality, airframe=airframe, **kw)  # type: ignore[arg-type]
        self.pers, self.physics, self.state = build_vehicle(self.cfg, self.vclock)
        if start_clock:
            self.vclock.start()

    def send(self, msg: mav.MAVLink_message) -> list[mav.MAVLink_message]:
        self.pers.handle(msg)
        return self.pers.drain()

    def cmd(self, command: int, *params: float, is_int: bool = False, frame: int = 0) -> tuple[int, list[str]]:
        p = list(params) + [0.0] * (7 - len(params))
        if is_int:
            msg = ENC.command_int_encode(1, 1, frame, command, 0, 0, *p[:4], int(p[4] * 1e7), int(p[5] * 1e7), p[6])
        else:
            msg = ENC.command_long_encode(1, 1, command, 0, *p)
        out = self.send(msg)
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == command
        return int(acks[0].result), [m.text for m in out if m.get_type() == "STATUSTEXT"]

    def local_target(self, mask: int, pos: Vec3 = (0.0, 0.0, -5.0), vel: Vec3 = (0.0, 0.0, 0.0),
                     acc: Vec3 = (0.0, 0.0, 0.0)) -> list[mav.MAVLink_message]:
        return self.send(ENC.set_position_target_local_ned_encode(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, *acc, 0, 0))

    def run(self, seconds: float, dt: float = 0.02) -> list[mav.MAVLink_message]:
        for _ in range(int(round(seconds / dt))):
            self.clock.advance(dt)
            if not self.state.paused:
                self.pers.failsafes(self.vclock.now_s())
                self.physics.step(dt, self.vclock.now_s())
        return self.pers.drain()

    def heartbeat(self) -> mav.MAVLink_message:
        self.pers.heartbeat()
        (hb,) = self.pers.drain()
        return hb

    def telemetry(self) -> list[str]:
        self.pers.fast_telemetry()
        self.pers.slow_telemetry()
        return [m.get_type() for m in self.pers.drain()]


def test_personality_classes_behind_one_interface() -> None:
    kinds = {(p, a): type(Sim(p, a).pers) for p in ("px4", "ardupilot") for a in ("multicopter", "fixedwing")}
    assert kinds[("px4", "multicopter")] is kinds[("px4", "fixedwing")] is Px4Personality
    assert kinds[("ardupilot", "multicopter")] is ArduPilotPersonality
    assert kinds[("ardupilot", "fixedwing")] is ArduPlanePersonality
    assert all(issubclass(k, Personality) for k in kinds.values())


def test_px4_arming_offboard_and_offboard_loss() -> None:
    v = Sim("px4")
    hb = v.heartbeat()
    assert (hb.autopilot, hb.type, hb.custom_mode) == (mav.MAV_AUTOPILOT_PX4, mav.MAV_TYPE_QUADROTOR, HOLD_PX4)
    assert "LOCAL_POSITION_NED" in v.telemetry() and "EXTENDED_SYS_STATE" in v.telemetry()  # PX4: position at once
    result, texts = v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == mav.MAV_RESULT_TEMPORARILY_REJECTED and any("Preflight" in t for t in texts)
    v.run(1.1)  # prearm delay over
    assert v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == mav.MAV_RESULT_ACCEPTED
    result, texts = v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 6)  # offboard without a setpoint stream
    assert result == mav.MAV_RESULT_DENIED and any("Offboard rejected" in t for t in texts)
    assert v.local_target(3072) == []  # no ACK for setpoints
    assert v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 6)[0] == mav.MAV_RESULT_ACCEPTED
    assert v.state.mode == "guided" and v.state.setpoint is not None and v.state.setpoint.submode == "posvelacc"
    assert v.heartbeat().custom_mode == 6 << 16
    out = v.run(0.9)
    assert v.state.mode == "guided" and not out and v.physics.pos_vel()[0][2] < -0.5  # climbing toward 5 m
    out = v.run(0.3)  # COM_OF_LOSS_T (1 s) without setpoints: Hold
    assert v.state.mode == "hold" and any("no offboard signal" in m.text for m in out)
    assert v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 99)[0] == mav.MAV_RESULT_UNSUPPORTED


def test_px4_takeoff_amsl_and_position_acceleration_target() -> None:
    v = Sim("px4", prearm_delay_s=0.0)
    assert v.cmd(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 500.0)[0] == mav.MAV_RESULT_TEMPORARILY_REJECTED
    v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert v.cmd(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, v.pers.home.alt_m + 4.0)[0] == mav.MAV_RESULT_ACCEPTED
    assert v.state.mode == "takeoff" and v.state.takeoff_alt_m == pytest.approx(4.0)
    v.run(10.0)
    assert v.state.mode == "hold" and v.physics.pos_vel()[0][2] == pytest.approx(-4.0, abs=0.3)
    v.local_target(3128, pos=(10.0, 0.0, -4.0), acc=(1.0, 0.0, 0.0))  # PX4 follows position + acceleration
    sp = v.state.setpoint
    assert sp is not None and sp.pos == [10.0, 0.0, -4.0] and sp.acc == [1.0, 0.0, 0.0]
    # SET_MODE carries the PX4 main/sub mode in custom_mode
    v.send(ENC.set_mode_encode(1, 1, (4 << 16) | (6 << 24)))
    assert v.state.mode == "land"


def test_ardupilot_clock_prearm_and_guided_rules() -> None:
    v = Sim("ardupilot", start_clock=False)
    hb = v.heartbeat()
    assert (hb.autopilot, hb.custom_mode) == (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)
    assert "LOCAL_POSITION_NED" not in v.telemetry()  # no position before the EKF has an origin
    v.run(5.0)
    assert v.vclock.now_s() == 0.0 and not v.pers.ekf_ready  # the clock waits for a client
    v.vclock.start()
    result, texts = v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == mav.MAV_RESULT_FAILED and any(t.startswith("PreArm") for t in texts)
    result, texts = v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    assert result == mav.MAV_RESULT_FAILED and any("requires position" in t for t in texts)
    v.run(1.1)
    kinds = v.telemetry()
    assert "LOCAL_POSITION_NED" in kinds and kinds.count("GPS_GLOBAL_ORIGIN") == 1
    assert "GPS_GLOBAL_ORIGIN" not in v.telemetry()  # sent once
    assert v.local_target(3527) == [] and v.state.setpoint is None  # targets only in GUIDED
    assert v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 4)[0] == mav.MAV_RESULT_ACCEPTED
    assert v.state.setpoint is not None and v.state.setpoint.submode == "pos"  # GUIDED holds the position
    assert v.cmd(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)[0] == mav.MAV_RESULT_FAILED  # disarmed
    assert v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == mav.MAV_RESULT_ACCEPTED
    assert v.cmd(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)[0] == mav.MAV_RESULT_ACCEPTED
    v.run(6.0)
    assert v.physics.pos_vel()[0][2] == pytest.approx(-3.0, abs=0.2)
    assert v.cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0] == mav.MAV_RESULT_FAILED  # not in the air


def test_ardupilot_submode_echo_brake_and_guid_timeout() -> None:
    v = Sim("ardupilot", start_enu_m=(0.0, 0.0, 10.0), prearm_delay_s=0.0)
    assert v.state.armed and v.state.mode == "guided"
    v.local_target(3128, pos=(50.0, 0.0, -10.0), acc=(2.0, 0.0, 0.0))  # pos + acc without vel: brake
    v.pers.fast_telemetry()
    (echo,) = [m for m in v.pers.drain() if m.get_type() == "POSITION_TARGET_LOCAL_NED"]
    assert echo.type_mask == 3576 and abs(echo.x) < 1e-6
    v.local_target(3527, vel=(2.0, 0.0, 0.0))
    assert v.state.setpoint is not None and v.state.setpoint.submode == "vel"
    v.run(2.9)
    assert v.physics.pos_vel()[1][0] > 1.5
    v.run(0.2)  # GUID_TIMEOUT (3 s): a hover where it is
    assert v.state.setpoint.submode == "pos"
    v.run(3.0)
    assert abs(v.physics.pos_vel()[1][0]) < 0.2
    # DO_REPOSITION: only as COMMAND_INT
    assert v.cmd(mav.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 47.3978, 8.5456, 20.0)[0] == mav.MAV_RESULT_UNSUPPORTED
    result, _ = v.cmd(mav.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 47.3978, 8.5456, 20.0, is_int=True,
                      frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert result == mav.MAV_RESULT_ACCEPTED and v.state.setpoint.pos[2] == pytest.approx(-20.0)


def test_arduplane_attitude_mask_rules() -> None:
    assert arduplane_attitude_fields(0b00000111) == (True, True, True, True)  # rates ignored: the whole quaternion
    assert arduplane_attitude_fields(0b10000100) == (True, True, False, True)  # attitude ignored, yaw rate bit: roll, pitch
    assert arduplane_attitude_fields(0b11111111) == (False, False, False, False)
    v = Sim("ardupilot", "fixedwing", start_enu_m=(0.0, 0.0, 100.0), start_vel_enu_m_s=(20.0, 0.0, 0.0), prearm_delay_s=0.0)
    assert v.state.mode == "hold" and v.state.paused and v.heartbeat().custom_mode == 12
    half = math.radians(90) / 2
    q_east = [math.cos(half), 0.0, 0.0, math.sin(half)]
    v.send(ENC.set_attitude_target_encode(0, 1, 1, 0b111, q_east, 0, 0, 0, 0.5))
    assert v.state.att is None  # not in GUIDED
    assert v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 15)[0] == mav.MAV_RESULT_ACCEPTED
    v.send(ENC.set_attitude_target_encode(0, 1, 1, 0b10000100, q_east, 0, 0, 0, 0.6))
    assert v.state.att is not None and v.state.att.rudder is None and v.state.att.thrust == pytest.approx(0.6)
    v.send(ENC.set_attitude_target_encode(0, 1, 1, 0b00000111, q_east, 0, 0, 0, 0.5))
    assert v.state.att.rudder == 1.0  # yaw 90 deg: full right rudder
    y0 = v.physics.pos_vel()[2]
    v.run(1.5)
    assert math.degrees(math.remainder(v.physics.pos_vel()[2] - y0, 2 * math.pi)) > 20.0


def test_arduplane_global_target_tkoff_alt_and_guided_change() -> None:
    v = Sim("ardupilot", "fixedwing", start_enu_m=(0.0, 0.0, 100.0), start_vel_enu_m_s=(20.0, 0.0, 0.0), prearm_delay_s=0.0)
    assert v.cmd(mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0)[0] == mav.MAV_RESULT_FAILED  # not in GUIDED
    v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 15)
    assert v.cmd(mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0)[0] == mav.MAV_RESULT_ACCEPTED
    assert v.state.fw_speed_target_m_s == 22.0
    hp = list(v.state.hold_point)
    v.send(ENC.set_position_target_global_int_encode(0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
                                                     473000000, 85000000, 120.0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert v.state.fw_alt_target_m == 120.0 and v.state.setpoint is not None and v.state.hold_point == hp  # only the altitude
    v.local_target(3527, vel=(5.0, 0.0, 0.0))
    assert v.state.setpoint.submode == "pos"  # local targets ignored by ArduPlane
    # TKOFF_ALT (ArduPlane only) is the height of mode TAKEOFF
    out = v.send(ENC.param_set_encode(1, 1, b"TKOFF_ALT", 80.0, mav.MAV_PARAM_TYPE_REAL32))
    assert [m.param_value for m in out if m.get_type() == "PARAM_VALUE"] == [80.0]
    assert v.cmd(mav.MAV_CMD_DO_SET_MODE, 1, 13)[0] == mav.MAV_RESULT_ACCEPTED
    assert v.state.mode == "takeoff" and v.state.takeoff_alt_m == 80.0
    assert "TKOFF_ALT" not in Sim("ardupilot").pers.params and "TKOFF_ALT" not in Sim("px4", "fixedwing").pers.params


def test_time_boot_ms_is_vehicle_time() -> None:
    v = Sim("px4")
    v.run(12.34)
    v.pers.fast_telemetry()
    lp = next(m for m in v.pers.drain() if m.get_type() == "LOCAL_POSITION_NED")
    assert abs(lp.time_boot_ms - 12340) <= 1  # 617 steps of 20 ms: float rounding

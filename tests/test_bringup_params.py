"""The bring-up makes the autopilot's parameters fit the mission's limits (issue 16 item 2).

Pure part: :func:`required_params` per profile and :func:`apply_params` on a fake autopilot.  Against the
built-in vehicle process: the real PARAM_REQUEST_READ / PARAM_SET exchange, a parameter set, one kept, and a
mission the airframe cannot fly refused before anything changed.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from onboard.autopilot.bringup_params import ParamRequirement, apply_params, required_params
from onboard.autopilot.errors import ParamMismatchError
from onboard.autopilot.profiles import get_profile

COPTER = dict(speed_min_m_s=0.5, speed_max_m_s=8.0, accel_max_m_s2=2.5)  # copter_square's limits
PAPER = dict(speed_min_m_s=17.9, speed_max_m_s=35.7, accel_max_m_s2=4.9)


def _by_name(reqs: tuple[ParamRequirement, ...]) -> dict[str, ParamRequirement]:
    return {r.name: r for r in reqs}


def test_ardupilot_copter_needs_headroom_over_the_mission_limits() -> None:
    r = _by_name(required_params(get_profile("ardupilot-copter"), **COPTER))
    # the real-SITL finding: WPNAV_ACCEL at the default 250 = the mission's 2.5 m/s^2 lagged 0.7 s
    assert r["WPNAV_ACCEL"].kind == "min" and r["WPNAV_ACCEL"].value == 500 and r["WPNAV_ACCEL"].adjust
    assert not r["WPNAV_ACCEL"].satisfied(250.0) and r["WPNAV_ACCEL"].satisfied(600.0)
    assert r["WPNAV_SPEED"].value == 880  # cm/s, 1.1 x 8 m/s
    assert r["PSC_JERK_XY"].value == 20.0 and r["PSC_JERK_XY"].satisfied(20.0) and not r["PSC_JERK_XY"].satisfied(5.0)
    assert r["ANGLE_MAX"].value == 2702 and not r["ANGLE_MAX"].adjust  # atan(5/g) = 27.02 deg, an airframe limit
    assert r["ANGLE_MAX"].satisfied(3000.0)  # ArduCopter's default 30 deg covers copter_square
    assert r["GUID_TIMEOUT"].kind == "set" and r["GUID_TIMEOUT"].value == 3.0
    assert all(len(n) <= 16 for n in r)


def test_plane_profiles_check_the_airspeed_band_and_set_the_cruise() -> None:
    r = _by_name(required_params(get_profile("ardupilot-plane"), **PAPER, cruise_speed_m_s=25.0, max_bank_deg=45.0))
    assert (r["AIRSPEED_MIN"].kind, r["AIRSPEED_MIN"].value, r["AIRSPEED_MIN"].adjust) == ("max", 17, False)
    assert (r["AIRSPEED_MAX"].kind, r["AIRSPEED_MAX"].value, r["AIRSPEED_MAX"].adjust) == ("min", 36, False)
    assert r["AIRSPEED_CRUISE"].value == 25.0 and r["AIRSPEED_CRUISE"].kind == "set"
    assert r["TKOFF_DIST"].satisfied(2000.0) and not r["TKOFF_DIST"].satisfied(200.0)
    assert r["ROLL_LIMIT_DEG"].value == 45 and not r["ROLL_LIMIT_DEG"].adjust
    p = _by_name(required_params(get_profile("px4-plane"), **PAPER, cruise_speed_m_s=25.0))
    assert {"FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_AIRSPD_TRIM", "COM_OF_LOSS_T"} <= set(p)
    c = _by_name(required_params(get_profile("px4-copter"), **COPTER))
    assert c["MPC_XY_VEL_MAX"].value == pytest.approx(8.8) and c["COM_OF_LOSS_T"].value == 1.0
    assert c["MPC_TILTMAX_AIR"].satisfied(45.0)  # PX4's default covers copter_square


class _FakeAutopilot:
    def __init__(self, params: dict[str, float]) -> None:
        self.params = dict(params)
        self.sets: list[tuple[str, float]] = []

    def get(self, name: str) -> float | None:
        return self.params.get(name)

    def set(self, name: str, value: float) -> None:
        self.sets.append((name, value))
        self.params[name] = value


def test_apply_sets_what_does_not_fit_and_keeps_a_larger_user_value() -> None:
    reqs = required_params(get_profile("ardupilot-copter"), **COPTER)
    ap = _FakeAutopilot({"WPNAV_ACCEL": 250.0, "WPNAV_SPEED": 2000.0, "PSC_JERK_XY": 5.0, "ANGLE_MAX": 4500.0,
                         "GUID_TIMEOUT": 1.0})
    got = apply_params("uav1", reqs, ap.get, ap.set)
    assert ap.sets == [("WPNAV_ACCEL", 500), ("PSC_JERK_XY", 20.0), ("GUID_TIMEOUT", 3.0)]
    assert got["WPNAV_SPEED"] == 2000.0 and got["ANGLE_MAX"] == 4500.0  # larger values the user chose: kept
    assert apply_params("uav1", reqs, ap.get, ap.set) == got and len(ap.sets) == 3  # second time: nothing to do


def test_apply_refuses_a_missing_or_unfit_airframe_parameter_before_changing_anything() -> None:
    reqs = required_params(get_profile("ardupilot-copter"), **COPTER)
    ap = _FakeAutopilot({"WPNAV_ACCEL": 250.0, "WPNAV_SPEED": 1000.0, "PSC_JERK_XY": 5.0, "GUID_TIMEOUT": 3.0})
    with pytest.raises(ParamMismatchError, match="no parameter ANGLE_MAX") as e:
        apply_params("uav3", reqs, ap.get, ap.set)
    assert e.value.param == "ANGLE_MAX" and ap.sets == []
    ap.params["ANGLE_MAX"] = 2000.0  # 20 deg: cannot give 5 m/s^2
    with pytest.raises(ParamMismatchError, match=r"UAV uav3: ANGLE_MAX is 2000, the mission needs at least 2702"):
        apply_params("uav3", reqs, ap.get, ap.set)
    assert ap.sets == []


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_builtin_vehicle_answers_the_bringup_over_mavlink(tmp_path: Path) -> None:
    """The real exchange with the built-in ArduCopter: read, set with echo, unknown names are None."""
    from onboard.autopilot import connect
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.builtin_vehicle.testing import running_vehicle

    with running_vehicle("ardupilot", prearm_delay_s=1.0, extra_args=["--max-accel", "2.5"]) as (_, address):
        link = connect(address, "ardupilot-copter", origin=DEFAULT_ORIGIN, name="uav1", target_system=1)
        try:
            link.wait_ready(20.0)
            assert link.get_param("WPNAV_ACCEL") == pytest.approx(250.0)
            assert link.get_param("NO_SUCH_PARAM", timeout_s=0.3) is None
            reqs = required_params(link.profile, **COPTER)
            got = apply_params("uav1", reqs, link.get_param, link.set_param)
            assert got["WPNAV_ACCEL"] == 500 and link.get_param("WPNAV_ACCEL") == pytest.approx(500.0)
            assert link.get_param("PSC_JERK_XY") == pytest.approx(20.0)
        finally:
            link.close()


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_builtin_plane_too_slow_for_the_mission_is_refused() -> None:
    from onboard.autopilot import connect
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.builtin_vehicle.testing import running_vehicle

    with running_vehicle("ardupilot", airframe="fixedwing", start_enu_m=(0.0, 0.0, 100.0), start_vel_enu_m_s=(0.0, 20.0, 0.0),
                         extra_args=["--max-airspeed", "30"]) as (_, address):
        link = connect(address, "ardupilot-plane", origin=DEFAULT_ORIGIN, name="uav2", target_system=1)
        try:
            link.wait_ready(20.0)
            reqs = required_params(link.profile, **PAPER, cruise_speed_m_s=25.0, max_bank_deg=45.0)
            before = link.get_param("AIRSPEED_CRUISE")
            with pytest.raises(ParamMismatchError, match="AIRSPEED_MAX is 30, the mission needs at least 36"):
                apply_params("uav2", reqs, link.get_param, link.set_param)
            assert link.get_param("AIRSPEED_CRUISE") == before  # nothing was half-applied
            assert not math.isclose(before or 0.0, 25.0)
        finally:
            link.close()


def test_the_adapters_clamps_are_what_the_bringup_requires_of_the_autopilot() -> None:
    """The adapter integrates the MPC's accelerations into position/velocity targets and clamps them; the clamps
    come from the mission, at the speed and acceleration the bring-up raises WPNAV_SPEED / WPNAV_ACCEL to.  A
    fixed 12 m/s clamp flew paper_square's 25 m/s copters at 12 m/s against the mission's 17.9 m/s floor."""
    import numpy as np

    from onboard.autopilot.reference import ReferenceIntegrator, ReferenceLimits

    lim = ReferenceLimits.for_mission(PAPER["speed_max_m_s"], PAPER["accel_max_m_s2"])
    r = _by_name(required_params(get_profile("ardupilot-copter"), **PAPER))
    assert lim.max_speed_xy_m_s * 100.0 == pytest.approx(r["WPNAV_SPEED"].value, abs=0.5)
    assert lim.max_accel_xy_m_s2 * 100.0 == pytest.approx(r["WPNAV_ACCEL"].value, abs=0.5)
    px4 = _by_name(required_params(get_profile("px4-copter"), **PAPER))
    assert lim.max_speed_xy_m_s == pytest.approx(px4["MPC_XY_VEL_MAX"].value, abs=0.01)
    integ = ReferenceIntegrator(lim)
    integ.reset([0.0, 0.0, 10.0], [25.0, 0.0, 0.0], 0.0)
    ref = integ.step(np.array([0.0, 0.0]), 0.1, [2.5, 0.0, 10.0], [25.0, 0.0, 0.0])
    assert ref.velocity_enu_m_s[0] == pytest.approx(25.0)  # the mission's speed goes out unclipped
    ref = integ.step(np.array([60.0, 0.0]), 0.2, [5.0, 0.0, 10.0], [25.0, 0.0, 0.0])
    assert ref.velocity_enu_m_s[0] == pytest.approx(25.0 + 9.8 * 0.1)  # 60 m/s^2 clamped to 2 x 4.9
    integ.reset([0.0, 0.0, 10.0], [30.0, 30.0, 0.0], 0.0)
    assert integ.current is not None  # 42.4 m/s clipped to 1.1 x 35.7
    assert math.hypot(*integ.current.velocity_enu_m_s[:2]) == pytest.approx(lim.max_speed_xy_m_s)
    default = ReferenceIntegrator(ReferenceLimits())
    default.reset([0.0, 0.0, 10.0], [25.0, 0.0, 0.0], 0.0)
    assert default.current is not None and default.current.velocity_enu_m_s[0] == pytest.approx(12.0)  # the old clip


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_the_onboard_bringup_gives_the_adapter_the_missions_clamps() -> None:
    """``uavf onboard``'s bring-up against the built-in ArduCopter (12 m/s) with copter_square flown up to 20 m/s:
    the autopilot's WPNAV_SPEED is raised to 1.1 x 20 m/s and the adapter it returns clamps at the same speed."""
    import yaml

    from onboard.mission.schema import parse_scenario
    from onboard.ports import MonotonicClock
    from onboard.program.bringup import BringupSettings, open_vehicle
    from sitl_scenarios.builtin_vehicle import DEFAULT_ORIGIN
    from sitl_scenarios.builtin_vehicle.testing import running_vehicle

    raw = yaml.safe_load((Path(__file__).resolve().parents[1] / "sitl_scenarios" / "copter_square.yaml").read_text())
    raw["limits"]["speed_max_m_s"] = 20.0
    raw.pop("runner")
    mission = parse_scenario(raw, "<copter_square at 20 m/s>")
    with running_vehicle("ardupilot", prearm_delay_s=1.0, extra_args=["--max-speed", "12"]) as (_, address):
        b = BringupSettings(autopilot=address, profile="ardupilot-copter", system_id=1, target_system=1,
                            origin_lat_deg=DEFAULT_ORIGIN.lat_deg, origin_lon_deg=DEFAULT_ORIGIN.lon_deg,
                            origin_alt_m=DEFAULT_ORIGIN.alt_m, ready_timeout_s=20.0)
        link = open_vehicle(b, mission, 0, MonotonicClock())
        try:
            assert link.get_param("WPNAV_SPEED") == pytest.approx(2200.0)  # type: ignore[attr-defined]
            limits = link.settings.limits  # type: ignore[attr-defined]
            assert limits.max_speed_xy_m_s == pytest.approx(22.0) and limits.max_accel_xy_m_s2 == pytest.approx(5.0)
        finally:
            link.close()

"""Frame conversions: closed-form cases, round trips (hypothesis), non-trivial yaw and origin."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.autopilot import frames as fr
from onboard.errors import ConfigError

ZURICH = fr.GeoOrigin(47.397742, 8.545594, 488.0)
finite = st.floats(-1e4, 1e4, allow_nan=False)


def test_enu_ned_swap_closed_form() -> None:
    np.testing.assert_allclose(fr.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(fr.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    both = fr.enu_to_ned(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]))
    np.testing.assert_allclose(both, [[2.0, 1.0, -3.0], [5.0, 4.0, -6.0]])


@pytest.mark.parametrize(
    ("yaw_enu", "yaw_ned"),
    [
        (0.0, math.pi / 2), (math.pi / 2, 0.0), (math.pi, -math.pi / 2), (-math.pi / 2, -math.pi),
        (math.radians(30), math.radians(60)),
    ],
)
def test_yaw_conversion_closed_form(yaw_enu: float, yaw_ned: float) -> None:
    assert math.isclose(fr.wrap_pi(fr.yaw_enu_to_ned(yaw_enu) - yaw_ned), 0.0, abs_tol=1e-12)
    assert math.isclose(fr.wrap_pi(fr.yaw_ned_to_enu(yaw_ned) - yaw_enu), 0.0, abs_tol=1e-12)


def test_yaw_heading_matches_velocity_direction() -> None:
    # A vehicle flying north-east at ENU yaw 45 deg has NED yaw (heading) 45 deg too;
    # flying north-north-west (ENU 112.5 deg) has heading -22.5 deg.
    assert math.isclose(fr.yaw_enu_to_ned(math.radians(45)), math.radians(45))
    assert math.isclose(fr.yaw_enu_to_ned(math.radians(112.5)), math.radians(-22.5))


@given(st.floats(-50, 50, allow_nan=False))
def test_yaw_round_trip(y: float) -> None:
    assert math.isclose(fr.wrap_pi(fr.yaw_ned_to_enu(fr.yaw_enu_to_ned(y)) - y), 0.0, abs_tol=1e-9)


def test_geodetic_known_points() -> None:
    np.testing.assert_allclose(fr.geodetic_to_ecef(0.0, 0.0, 0.0), [fr.WGS84_A_M, 0.0, 0.0], atol=1e-6)
    b = fr.WGS84_A_M * (1.0 - fr.WGS84_F)
    np.testing.assert_allclose(fr.geodetic_to_ecef(90.0, 0.0, 0.0), [0.0, 0.0, b], atol=1e-6)
    # One arc-minute of latitude on the equator is ~1842.9 m north (meridian radius a(1-e^2)).
    north = fr.geodetic_to_enu(1.0 / 60.0, 0.0, 0.0, fr.GeoOrigin(0.0, 0.0, 0.0))
    m_radius = fr.WGS84_A_M * (1.0 - fr.WGS84_E2)
    assert math.isclose(north[1], m_radius * math.radians(1.0 / 60.0), rel_tol=1e-5)
    assert abs(north[0]) < 1e-6


@settings(max_examples=50)
@given(finite, finite, st.floats(-500, 3000, allow_nan=False))
def test_enu_geodetic_round_trip(e: float, n: float, u: float) -> None:
    lat, lon, alt = fr.enu_to_geodetic([e, n, u], ZURICH)
    np.testing.assert_allclose(fr.geodetic_to_enu(lat, lon, alt, ZURICH), [e, n, u], atol=1e-4)


def test_frame_map_same_origin_is_plain_swap() -> None:
    m = fr.FrameMap(ZURICH, ZURICH)
    np.testing.assert_allclose(m.position_to_scenario([10.0, 20.0, -5.0]), [20.0, 10.0, 5.0], atol=1e-9)
    assert math.isclose(m.yaw_to_scenario(0.0), math.pi / 2, abs_tol=1e-12)


def test_frame_map_shifted_origin() -> None:
    # Vehicle home 30 m east, 40 m north and 2 m above the scenario origin.
    home = fr.GeoOrigin(*fr.enu_to_geodetic([30.0, 40.0, 2.0], ZURICH))
    m = fr.FrameMap(ZURICH, home)
    np.testing.assert_allclose(m.vehicle_origin_enu_m, [30.0, 40.0, 2.0], atol=1e-6)
    # Vehicle 5 m north, 1 m east, 10 m up of its home = scenario (31, 45, 12).
    # tangent planes tilt ~8 urad
    np.testing.assert_allclose(m.position_to_scenario([5.0, 1.0, -10.0]), [31.0, 45.0, 12.0], atol=1e-3)
    np.testing.assert_allclose(m.position_to_vehicle([31.0, 45.0, 12.0]), [5.0, 1.0, -10.0], atol=1e-3)
    np.testing.assert_allclose(m.vector_to_scenario([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0], atol=1e-4)


def test_frame_map_far_origin_rotates_axes() -> None:
    # 20 km east the meridians converge: the vehicle's north axis is rotated by
    # about dlon * sin(lat) in the scenario frame.
    far = fr.GeoOrigin(ZURICH.lat_deg, ZURICH.lon_deg + 0.27, ZURICH.alt_m)
    m = fr.FrameMap(ZURICH, far)
    expected = math.radians(0.27) * math.sin(math.radians(ZURICH.lat_deg))
    assert math.isclose(m.yaw_offset_rad, expected, rel_tol=2e-3)
    # Heading 0 (north) in the vehicle frame points slightly west of scenario north.
    assert math.isclose(m.yaw_to_scenario(0.0), math.pi / 2 + expected, rel_tol=1e-6)
    assert math.isclose(m.yaw_to_vehicle(m.yaw_to_scenario(0.3)), 0.3, abs_tol=1e-12)


@settings(max_examples=50)
@given(finite, finite, st.floats(-1000, 1000, allow_nan=False), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05))
def test_frame_map_round_trip_and_consistency(n: float, e: float, d: float, dlat: float, dlon: float) -> None:
    home = fr.GeoOrigin(ZURICH.lat_deg + dlat, ZURICH.lon_deg + dlon, ZURICH.alt_m + 3.0)
    m = fr.FrameMap(ZURICH, home)
    p_ned = np.array([n, e, d])
    p_scn = m.position_to_scenario(p_ned)
    np.testing.assert_allclose(m.position_to_vehicle(p_scn), p_ned, atol=1e-6)
    # Oracle: through geodetic coordinates.
    geo = fr.enu_to_geodetic(fr.ned_to_enu(p_ned), home)
    np.testing.assert_allclose(fr.geodetic_to_enu(*geo, ZURICH), p_scn, atol=1e-4)


def test_origin_validation() -> None:
    with pytest.raises(ConfigError, match="lat_deg"):
        fr.GeoOrigin(91.0, 0.0)
    with pytest.raises(ConfigError, match="alt_m"):
        fr.GeoOrigin(0.0, 0.0, float("nan"))

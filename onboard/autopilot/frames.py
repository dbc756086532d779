"""Every frame conversion between the project and MAVLink, in one place.

Frames
------
* **Scenario ENU** (the project's internal frame): x east, y north, z up, metres,
  about a scenario origin given as WGS-84 latitude/longitude/altitude (AMSL).
* **Vehicle local NED** (MAVLink ``LOCAL_POSITION_NED``, ``SET_POSITION_TARGET_LOCAL_NED``
  with ``MAV_FRAME_LOCAL_NED``): x north, y east, z down, about the vehicle's *own*
  EKF origin (``GPS_GLOBAL_ORIGIN``), which differs per vehicle on real ArduPilot
  and PX4 SITL.
* **Yaw**: ENU yaw is measured counter-clockwise from east; MAVLink (NED) yaw is
  measured clockwise from north: ``yaw_ned = pi/2 - yaw_enu``.

Local tangent planes are related exactly through ECEF (WGS-84), so two origins a
few kilometres apart map onto each other without the flat-earth error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from onboard.errors import ConfigError

__all__ = [
    "GeoOrigin",
    "FrameMap",
    "enu_to_ned",
    "ned_to_enu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
    "wrap_pi",
    "geodetic_to_ecef",
    "ecef_to_geodetic",
    "geodetic_to_enu",
    "enu_to_geodetic",
]

#: WGS-84 semi-major axis, m.
WGS84_A_M = 6378137.0
#: WGS-84 flattening.
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

FloatArray = NDArray[np.float64]
ArrayLikeF = npt.ArrayLike


@dataclass(frozen=True)
class GeoOrigin:
    """A WGS-84 point used as the origin of a local frame.

    Attributes
    ----------
    lat_deg:
        Latitude, degrees north, in [-90, 90].
    lon_deg:
        Longitude, degrees east, in [-180, 180].
    alt_m:
        Altitude above mean sea level, metres.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError("GeoOrigin", name, f"must be finite, got {getattr(self, name)!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ConfigError("GeoOrigin", "lat_deg", f"must be in [-90, 90] deg, got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ConfigError("GeoOrigin", "lon_deg", f"must be in [-180, 180] deg, got {self.lon_deg}")


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi), radians."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(v_enu: ArrayLikeF) -> FloatArray:
    """Swap a 3-vector (or N x 3 array) from ENU to NED: (e, n, u) -> (n, e, -u)."""
    v = np.asarray(v_enu, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v_ned: ArrayLikeF) -> FloatArray:
    """Swap a 3-vector (or N x 3 array) from NED to ENU: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw (CCW from east) -> NED yaw (CW from north), wrapped to [-pi, pi), rad."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw (CW from north) -> ENU yaw (CCW from east), wrapped to [-pi, pi), rad."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> FloatArray:
    """WGS-84 geodetic (deg, deg, m) -> ECEF (m)."""
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    s = math.sin(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array(
        [
            (n + alt_m) * math.cos(lat) * math.cos(lon),
            (n + alt_m) * math.cos(lat) * math.sin(lon),
            (n * (1.0 - WGS84_E2) + alt_m) * s,
        ]
    )


def ecef_to_geodetic(xyz_m: ArrayLikeF) -> tuple[float, float, float]:
    """ECEF (m) -> WGS-84 geodetic (lat_deg, lon_deg, alt_m), iterative (converges to < 1 mm)."""
    x, y, z = (float(c) for c in np.asarray(xyz_m, dtype=float))
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(8):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        alt = p / math.cos(lat) - n if abs(lat) < math.radians(89.0) else z / s - n * (1.0 - WGS84_E2)
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt


def _ecef_to_enu_rotation(origin: GeoOrigin) -> FloatArray:
    lat = math.radians(origin.lat_deg)
    lon = math.radians(origin.lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float, origin: GeoOrigin) -> FloatArray:
    """WGS-84 point -> ENU metres about ``origin``."""
    d = geodetic_to_ecef(lat_deg, lon_deg, alt_m) - geodetic_to_ecef(origin.lat_deg, origin.lon_deg, origin.alt_m)
    return _ecef_to_enu_rotation(origin) @ d


def enu_to_geodetic(p_enu_m: ArrayLikeF, origin: GeoOrigin) -> tuple[float, float, float]:
    """ENU metres about ``origin`` -> WGS-84 (lat_deg, lon_deg, alt_m)."""
    p = np.asarray(p_enu_m, dtype=float)
    xyz = geodetic_to_ecef(origin.lat_deg, origin.lon_deg, origin.alt_m) + _ecef_to_enu_rotation(origin).T @ p
    return ecef_to_geodetic(xyz)


class FrameMap:
    """Map one vehicle's local NED frame onto the scenario's ENU frame and back.

    The map is affine and exact: ``p_scn_enu = A @ ned_to_enu(p_vehicle_ned) + b``,
    where ``A`` rotates the vehicle's tangent plane into the scenario's and ``b``
    is the vehicle origin in scenario ENU.

    Parameters
    ----------
    scenario_origin:
        Origin of the shared scenario ENU frame.
    vehicle_origin:
        The vehicle's EKF origin (``GPS_GLOBAL_ORIGIN``); equal to the scenario
        origin gives the plain NED<->ENU swap.
    """

    def __init__(self, scenario_origin: GeoOrigin, vehicle_origin: GeoOrigin) -> None:
        self.scenario_origin = scenario_origin
        self.vehicle_origin = vehicle_origin
        r_s = _ecef_to_enu_rotation(scenario_origin)
        r_v = _ecef_to_enu_rotation(vehicle_origin)
        self._a = r_s @ r_v.T
        x_s = geodetic_to_ecef(scenario_origin.lat_deg, scenario_origin.lon_deg, scenario_origin.alt_m)
        x_v = geodetic_to_ecef(vehicle_origin.lat_deg, vehicle_origin.lon_deg, vehicle_origin.alt_m)
        self._b = r_s @ (x_v - x_s)
        #: Heading of the vehicle frame's east axis in the scenario frame, rad (small, grows with distance).
        self.yaw_offset_rad = math.atan2(self._a[1, 0], self._a[0, 0])

    @property
    def vehicle_origin_enu_m(self) -> FloatArray:
        """The vehicle's origin expressed in scenario ENU, m."""
        return self._b.copy()

    def position_to_scenario(self, p_ned_m: ArrayLikeF) -> FloatArray:
        """Vehicle local NED position (m) -> scenario ENU position (m)."""
        return self._a @ ned_to_enu(p_ned_m) + self._b

    def position_to_vehicle(self, p_enu_m: ArrayLikeF) -> FloatArray:
        """Scenario ENU position (m) -> vehicle local NED position (m)."""
        return enu_to_ned(self._a.T @ (np.asarray(p_enu_m, dtype=float) - self._b))

    def vector_to_scenario(self, v_ned: ArrayLikeF) -> FloatArray:
        """Free vector (velocity m/s, acceleration m/s^2) from vehicle NED to scenario ENU."""
        return self._a @ ned_to_enu(v_ned)

    def vector_to_vehicle(self, v_enu: ArrayLikeF) -> FloatArray:
        """Free vector (velocity m/s, acceleration m/s^2) from scenario ENU to vehicle NED."""
        return enu_to_ned(self._a.T @ np.asarray(v_enu, dtype=float))

    def yaw_to_scenario(self, yaw_ned_rad: float) -> float:
        """Vehicle NED yaw (CW from north) -> scenario ENU yaw (CCW from east), rad."""
        return wrap_pi(yaw_ned_to_enu(yaw_ned_rad) + self.yaw_offset_rad)

    def yaw_to_vehicle(self, yaw_enu_rad: float) -> float:
        """Scenario ENU yaw -> vehicle NED yaw, rad."""
        return yaw_enu_to_ned(yaw_enu_rad - self.yaw_offset_rad)




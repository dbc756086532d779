"""What the later stages can carry: the bounds a scenario must respect (issue 12, defect 11).

The schema (:mod:`onboard.mission.schema`) refuses a scenario that a later stage
could not represent, instead of letting it crash or hang there.  Each bound is
derived from the stage that carries the value, never guessed:

* gains: ``UAVF_GAINS`` (``onboard/link/dialect/uavf.xml``) carries ``K_w``
  (``N dim x 2 N dim``) with ``k_rows``/``k_cols``/``ff_len`` of type ``uint8_t``
  and an ``offset`` of type ``uint16_t`` (:func:`max_vehicles`);
* map: :mod:`onboard.link.mapcodec` carries ``|coordinate| <= MAX_COORD_M``,
  ``poly_len: u8`` corners per polygon and ``n_poly``/``n_vert`` of ``u16``;
* vehicle telemetry: ``GLOBAL_POSITION_INT`` (MAVLink common) carries the
  velocity as ``int16_t`` cm/s (:data:`MAX_SPEED_M_S`) and the altitude as
  ``int32_t`` mm, which bounds how far from the origin a position on the local
  tangent plane may lie before its height above the ellipsoid overflows
  (:data:`MAX_EXTENT_M`);
* time: MAVLink stamps are ``time_boot_ms`` (:data:`MIN_DT_S`), and the
  simulator and the report hold every sample of every UAV in memory
  (:data:`MAX_STEPS`, :data:`MAX_SAMPLES`);
* text: names and descriptions end up in plot titles, logs and one-line
  messages (:data:`MAX_NAME_CHARS`, :data:`MAX_DESCRIPTION_CHARS`).
"""

from __future__ import annotations

import math
from typing import Any

from onboard.link.content import GAINS_PER_MESSAGE
from onboard.link.dialect import uavf_mavlink as _uavf
from onboard.link.mapcodec import MAX_COORD_M

__all__ = [
    "MAX_COORD_M",
    "MAX_POLYGON_CORNERS",
    "MAX_POLYGONS",
    "MAX_MAP_VERTICES",
    "MAX_SPEED_M_S",
    "MAX_EXTENT_M",
    "MIN_DT_S",
    "MAX_STEPS",
    "MAX_SAMPLES",
    "MAX_NAME_CHARS",
    "MAX_DESCRIPTION_CHARS",
    "max_vehicles",
    "gains_fit",
]

_INT_BITS = {"uint8_t": (8, False), "uint16_t": (16, False), "uint32_t": (32, False),
             "int8_t": (8, True), "int16_t": (16, True), "int32_t": (32, True)}


def _field_max(message: Any, name: str) -> int:
    """Largest value of integer field ``name`` of a generated pymavlink message class."""
    bits, signed = _INT_BITS[str(message.fieldtypes[message.fieldnames.index(name)])]
    return int(2 ** (bits - 1) - 1 if signed else 2**bits - 1)


def _global_position_int() -> Any:
    from pymavlink.dialects.v20 import common

    return common.MAVLink_global_position_int_message


_GAINS = _uavf.MAVLink_uavf_gains_message
#: ``UAVF_GAINS.k_rows`` / ``k_cols`` / ``ff_len`` / ``offset`` upper limits.
_K_ROWS_MAX = _field_max(_GAINS, "k_rows")
_K_COLS_MAX = _field_max(_GAINS, "k_cols")
_FF_MAX = _field_max(_GAINS, "ff_len")
_OFFSET_MAX = _field_max(_GAINS, "offset")

#: Corners of one map polygon (mapcodec ``poly_len: u8``; the codec needs at least 3).
MAX_POLYGON_CORNERS = 2**8 - 1
#: Polygons in one map (mapcodec ``n_poly: u16``).
MAX_POLYGONS = 2**16 - 1
#: Visibility-graph vertices in one map (mapcodec ``n_vert: u16``).
MAX_MAP_VERTICES = 2**16 - 1

#: ``GLOBAL_POSITION_INT.vx/vy/vz`` are ``int16_t`` in cm/s: the largest speed a vehicle can report, m/s.
MAX_SPEED_M_S = _field_max(_global_position_int(), "vx") / 100.0

_ALT_MAX_M = _field_max(_global_position_int(), "alt") / 1000.0  # int32_t mm
_ALT_HEADROOM_M = 10_000.0  # origin altitude plus flight altitude the scenario does not give
_EARTH_MINOR_M = 6_356_752.314  # WGS-84 semi-minor axis: the smallest radius, the fastest-rising tangent plane
#: Farthest a position may lie from the scenario origin, m: on the local tangent plane the height above the
#: ellipsoid grows as d^2 / 2R and must stay inside GLOBAL_POSITION_INT's int32 mm altitude; and the map codec's
#: coordinate range.  About 5.6e6 m.
MAX_EXTENT_M = min(
    MAX_COORD_M,
    math.sqrt((_EARTH_MINOR_M + _ALT_MAX_M - _ALT_HEADROOM_M) ** 2 - _EARTH_MINOR_M**2),
)

#: Shortest control period, s: MAVLink stamps are whole milliseconds (``time_boot_ms``).
MIN_DT_S = 1e-3
#: Most control periods in one flight (``duration_s / controller.dt_s``).
MAX_STEPS = 1_000_000
#: Most samples (control periods x UAVs) in one flight: what the simulator, the report's trajectory.csv
#: and ``uavf run``'s recorded telemetry hold in memory (about 0.5 GB at this bound).
MAX_SAMPLES = 2_000_000

#: Longest scenario name (one line: plot titles, log lines, progress bar).
MAX_NAME_CHARS = 120
#: Longest scenario description.
MAX_DESCRIPTION_CHARS = 4096


def gains_fit(n_vehicles: int, dim: int) -> bool:
    """Whether the safe-mode gains of ``n_vehicles`` UAVs in ``dim`` axes fit ``UAVF_GAINS``.

    ``K_w`` is ``(N dim, 2 N dim)`` and the feedforward ``N dim`` long
    (:class:`onboard.control.lqr.SafeModeGains`); every message's ``offset`` indexes
    the flattened ``[K_w, u_ff]``.
    """
    rows, cols = n_vehicles * dim, 2 * n_vehicles * dim
    total = rows * cols + rows
    last_offset = (total - 1) // GAINS_PER_MESSAGE * GAINS_PER_MESSAGE
    return rows <= _K_ROWS_MAX and cols <= _K_COLS_MAX and rows <= _FF_MAX and last_offset <= _OFFSET_MAX


def max_vehicles(dim: int) -> int:
    """Largest fleet whose gains fit ``UAVF_GAINS`` (63 in 2-D, 42 in 3-D)."""
    n = 1
    while gains_fit(n + 1, dim):
        n += 1
    return n

"""Formation geometry (paper Section II-D, Fig. 2) and its desired relative state.

Offsets are given in the *formation frame*: ``forward`` along the commanded
course, ``right`` to its right (and ``up`` in 3-D), metres.  The course is a
compass angle: 0 deg = north, 90 deg = east (the paper flies east).  The
desired relative state of the consecutive pair (i, i+1) is the rotated offset
difference with zero relative velocity; the reference vehicle (the last one,
eq. 11) is driven to the commanded velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SHAPES",
    "shape_offsets",
    "Formation",
]

FloatArray = NDArray[np.float64]

#: Names accepted by :func:`shape_offsets`.
SHAPES = ("square", "line_abreast", "in_trail", "wedge", "custom")


def shape_offsets(
    shape: str,
    n_vehicles: int,
    spacing_m: float,
    *,
    wedge_half_angle_deg: float = 45.0,
    offsets_m: list[list[float]] | None = None,
) -> FloatArray:
    """Formation-frame offsets ``(N, 2)`` as ``[forward_m, right_m]``, centred on their mean.

    Parameters
    ----------
    shape:
        One of :data:`SHAPES`.  ``square`` needs exactly 4 vehicles: 1 front-left,
        2 front-right, 3 back-right, 4 back-left, side ``spacing_m`` (paper: 20 m).
    n_vehicles:
        Number of UAVs.
    spacing_m:
        Side of the square, or distance between neighbours in the other shapes.
    wedge_half_angle_deg:
        Half-angle of the V behind the leader, degrees.
    offsets_m:
        Explicit offsets for ``custom`` (``[forward, right]`` or ``[forward, right, up]``).
    """
    if shape == "custom":
        if offsets_m is None or len(offsets_m) != n_vehicles:
            raise ValueError("custom formation needs one offset per vehicle")
        off: FloatArray = np.asarray(offsets_m, dtype=np.float64)
    elif shape == "square":
        if n_vehicles != 4:
            raise ValueError(f"square formation needs exactly 4 vehicles, got {n_vehicles}")
        s = spacing_m
        off = np.array([[0.0, 0.0], [0.0, s], [-s, s], [-s, 0.0]])
    elif shape == "line_abreast":
        off = np.array([[0.0, i * spacing_m] for i in range(n_vehicles)])
    elif shape == "in_trail":
        off = np.array([[-i * spacing_m, 0.0] for i in range(n_vehicles)])
    elif shape == "wedge":
        th = math.radians(wedge_half_angle_deg)
        rows = [[0.0, 0.0]]
        for i in range(1, n_vehicles):
            k = (i + 1) // 2
            side = -1.0 if i % 2 else 1.0  # odd: left, even: right
            rows.append([-k * spacing_m * math.cos(th), side * k * spacing_m * math.sin(th)])
        off = np.array(rows)
    else:
        raise ValueError(f"unknown formation shape {shape!r}; expected one of {SHAPES}")
    centred: FloatArray = off - off.mean(axis=0)
    return centred


def course_axes(course_rad: float, dim: int) -> FloatArray:
    """Rotation ``(dim, dim)`` whose columns are the forward, right (, up) unit vectors in ENU."""
    fwd = np.zeros(dim)
    right = np.zeros(dim)
    fwd[0], fwd[1] = math.sin(course_rad), math.cos(course_rad)
    right[0], right[1] = math.cos(course_rad), -math.sin(course_rad)
    cols = [fwd, right]
    if dim == 3:
        cols.append(np.array([0.0, 0.0, 1.0]))
    return np.column_stack(cols)


@dataclass(frozen=True)
class Formation:
    """A formation: offsets in the formation frame, a course and a speed.

    Attributes
    ----------
    offsets_m:
        ``(N, 2)`` or ``(N, 3)`` formation-frame offsets ``[forward, right(, up)]``.
    course_rad:
        Compass course of the formation (0 = north, pi/2 = east).
    speed_m_s:
        Commanded ground speed.
    dim:
        2 or 3 spatial axes.
    """

    offsets_m: FloatArray
    course_rad: float
    speed_m_s: float
    dim: int = 2

    @property
    def n_vehicles(self) -> int:
        return int(self.offsets_m.shape[0])

    def positions_enu_m(self, centre_enu_m: FloatArray | None = None) -> FloatArray:
        """Desired positions ``(N, dim)`` of every UAV about ``centre_enu_m`` (default origin)."""
        off = np.zeros((self.n_vehicles, self.dim))
        k = min(self.offsets_m.shape[1], self.dim)
        off[:, :k] = self.offsets_m[:, :k]
        pos = off @ course_axes(self.course_rad, self.dim).T
        if centre_enu_m is not None:
            pos = pos + np.asarray(centre_enu_m, dtype=float)
        return pos

    def velocity_enu_m_s(self) -> FloatArray:
        """Commanded velocity of the formation (every UAV), ENU."""
        return self.speed_m_s * course_axes(self.course_rad, self.dim)[:, 0]

    def desired_z(self) -> FloatArray:
        """Desired formation-system state ``z_d = [x_r,d ; v_ref,d]`` (see :mod:`onboard.control.lqr`).

        Relative positions ``p_i - p_{i+1}`` from the offsets, zero relative
        velocities, and the commanded velocity for the reference vehicle.
        """
        pos = self.positions_enu_m()
        rel = pos[:-1] - pos[1:]
        blocks = [np.concatenate([r, np.zeros(self.dim)]) for r in rel]
        return np.concatenate(blocks + [self.velocity_enu_m_s()])

    def error_m(self, positions_enu_m: FloatArray) -> float:
        """Shape error: max over UAVs of the distance to its slot, translation removed, metres."""
        p = np.asarray(positions_enu_m, dtype=float)
        d = self.positions_enu_m()
        e = (p - p.mean(axis=0)) - (d - d.mean(axis=0))
        return float(np.max(np.linalg.norm(e, axis=1)))

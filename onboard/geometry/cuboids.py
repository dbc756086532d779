"""Cuboid obstacles for 3-D obstacle avoidance (paper Section IV-D, Fig. 14-15).

Frame: local ENU, x east, y north, z up, metres.  The ground is the plane
``z = ground_z_m`` (default 0); an optional ceiling ``z = ceiling_z_m`` bounds
the flight volume from above (:class:`AltitudeLimits`).

Space configuration matrix
--------------------------
The paper describes the obstacles by a "space configuration matrix" in which
"each one of the rows indicates an obstacle configuration" with six numbers per
obstacle.  The convention used here is one row per cuboid::

    [x_min, x_max, y_min, y_max, z_min, z_max]      (metres, ENU)

(the paper calls its three-obstacle matrix "6 x 3" although each row is an
obstacle; a matrix given as its transpose, six rows of three, is refused with a
hint).  :func:`parse_space_matrix` checks it and names the offending row
(``obstacles[i]``).

Robustness convention (same as :mod:`onboard.geometry.planar` in 2-D)
--------------------------------------------------------------
* a point is *interior* to a cuboid only if it is deeper than
  :data:`~onboard.geometry.planar.INTERIOR_TOL_M` inside every face;
* a segment is *blocked* only if part of it is deeper than that inside, so a
  path may run along a face or an edge of a buffered cuboid;
* two cuboids touching face to face form a *wall*: a segment running inside the
  common rectangle is blocked, and so is a point on it (it is interior to their
  union).  A cuboid face lying on the ground or the ceiling makes a wall too.
* the ground and the ceiling are limits: a point is *below ground* if
  ``z < ground_z_m - INTERIOR_TOL_M``; flying along the ground is allowed.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.errors import ConfigError, GeometryError
from onboard.geometry.planar import INTERIOR_TOL_M

__all__ = [
    "SPACE_MATRIX_COLUMNS",
    "Cuboid",
    "AltitudeLimits",
    "PointStatus",
    "BoxSet",
    "parse_space_matrix",
    "buffer_cuboid",
    "point_in_interior_3d",
    "segment_blocked_3d",
    "segments_blocked_3d",
    "classify_point",
    "path_clear_3d",
]

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Column names of one row of the space configuration matrix, in order.
SPACE_MATRIX_COLUMNS: tuple[str, ...] = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")

#: Two faces closer than this (m) touch (form a wall).
_WALL_TOL_M: float = 2.0 * INTERIOR_TOL_M
#: Upper bound on elements of one (segments x boxes x 3) work array.
_CHUNK_ELEMENTS: int = 1 << 18


@dataclass(frozen=True)
class Cuboid:
    """An axis-aligned cuboid obstacle (one row of the space configuration matrix).

    Attributes
    ----------
    x_min_m, x_max_m:
        East extent, metres.
    y_min_m, y_max_m:
        North extent, metres.
    z_min_m, z_max_m:
        Vertical extent (up), metres.  A building standing on the ground has
        ``z_min_m = 0``.

    Raises
    ------
    GeometryError
        If a value is not finite or a minimum is not strictly below its maximum.
    """

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    z_min_m: float
    z_max_m: float

    def __post_init__(self) -> None:
        row = self.to_row()
        for name, value in zip(SPACE_MATRIX_COLUMNS, row, strict=True):
            if not math.isfinite(value):
                raise GeometryError(f"Cuboid: {name} must be finite, got {value!r}")
        for axis in "xyz":
            lo = getattr(self, f"{axis}_min_m")
            hi = getattr(self, f"{axis}_max_m")
            if not lo < hi:
                raise GeometryError(f"Cuboid: {axis}_min ({lo!r}) must be < {axis}_max ({hi!r})")

    @classmethod
    def from_row(cls, row: ArrayLike) -> Cuboid:
        """Cuboid from ``[x_min, x_max, y_min, y_max, z_min, z_max]`` (metres).

        Raises
        ------
        GeometryError
            Wrong length, non-finite values, or a minimum not below its maximum.
        """
        arr = np.asarray(row, dtype=np.float64).reshape(-1)
        if arr.shape != (6,):
            raise GeometryError(f"Cuboid.from_row: expected 6 numbers {list(SPACE_MATRIX_COLUMNS)}, got {arr.size}")
        return cls(*(float(v) for v in arr))

    @classmethod
    def from_bounds(cls, lo_m: ArrayLike, hi_m: ArrayLike) -> Cuboid:
        """Cuboid from its lower corner ``(x, y, z)`` and upper corner, metres."""
        lo = np.asarray(lo_m, dtype=np.float64).reshape(3)
        hi = np.asarray(hi_m, dtype=np.float64).reshape(3)
        return cls(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), float(lo[2]), float(hi[2]))

    def to_row(self) -> list[float]:
        """``[x_min, x_max, y_min, y_max, z_min, z_max]``, metres."""
        return [
            float(self.x_min_m),
            float(self.x_max_m),
            float(self.y_min_m),
            float(self.y_max_m),
            float(self.z_min_m),
            float(self.z_max_m),
        ]

    @property
    def lo_m(self) -> FloatArray:
        """``(3,)`` lower corner ``(x_min, y_min, z_min)``, metres."""
        return np.array([self.x_min_m, self.y_min_m, self.z_min_m])

    @property
    def hi_m(self) -> FloatArray:
        """``(3,)`` upper corner ``(x_max, y_max, z_max)``, metres."""
        return np.array([self.x_max_m, self.y_max_m, self.z_max_m])

    @property
    def vertices_m(self) -> FloatArray:
        """``(8, 3)`` corners, metres; corner ``k`` takes max on axis ``a`` iff bit ``a`` of ``k`` is set."""
        lo, hi = self.lo_m, self.hi_m
        k = np.arange(8)
        bits = np.stack([(k >> a) & 1 for a in range(3)], axis=1).astype(bool)
        return np.where(bits, hi, lo)

    @property
    def edges(self) -> NDArray[np.int64]:
        """``(12, 2)`` corner index pairs (into :attr:`vertices_m`) of the 12 edges."""
        return _BOX_EDGES


def _box_edges() -> NDArray[np.int64]:
    out = []
    for k in range(8):
        for a in range(3):
            if not (k >> a) & 1:
                out.append((k, k | (1 << a)))
    return np.array(out, dtype=np.int64)


_BOX_EDGES = _box_edges()


def parse_space_matrix(rows: object, source: str = "space matrix") -> list[Cuboid]:
    """Parse the paper's space configuration matrix, one row per obstacle.

    Parameters
    ----------
    rows:
        Sequence of rows ``[x_min, x_max, y_min, y_max, z_min, z_max]``,
        metres (a list of lists or an ``(n, 6)`` array).  An empty sequence
        means no obstacles.
    source:
        Name of the origin (file name) for error messages.

    Returns
    -------
    list[Cuboid]
        The obstacles, in row order.

    Raises
    ------
    ConfigError
        Key ``obstacles`` if ``rows`` is not a sequence of rows;
        key ``obstacles[i]`` for a row with the wrong number of columns, a
        non-numeric, NaN or infinite entry, or a minimum not below its maximum.
    """
    if isinstance(rows, np.ndarray):
        if rows.ndim != 2 and rows.size:
            raise ConfigError(source, "obstacles", f"expected a matrix with one row per obstacle, got shape {rows.shape}")
        seq: list[object] = list(rows)
    elif isinstance(rows, (str, bytes)) or not isinstance(rows, Iterable):
        raise ConfigError(source, "obstacles", f"expected a list of rows {list(SPACE_MATRIX_COLUMNS)}, got {rows!r}")
    else:
        seq = list(rows)
    n_rows = len(seq)
    out: list[Cuboid] = []
    for i, row in enumerate(seq):
        key = f"obstacles[{i}]"
        if isinstance(row, (str, bytes)) or not isinstance(row, (Sequence, np.ndarray)):
            raise ConfigError(source, key, f"expected a row of 6 numbers {list(SPACE_MATRIX_COLUMNS)}, got {row!r}")
        values = list(row)
        if len(values) != 6:
            hint = ""
            if n_rows == 6 and len(values) != 6:
                hint = " (six rows of the same length: did you pass the transpose? one row per obstacle)"
            raise ConfigError(
                source,
                key,
                f"expected 6 columns {list(SPACE_MATRIX_COLUMNS)}, got {len(values)}{hint}",
            )
        nums: list[float] = []
        for name, v in zip(SPACE_MATRIX_COLUMNS, values, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ConfigError(source, key, f"{name} must be a number, got {v!r}")
            fv = float(v)
            if not math.isfinite(fv):
                raise ConfigError(source, key, f"{name} must be finite, got {v!r}")
            nums.append(fv)
        for a, axis in enumerate("xyz"):
            lo, hi = nums[2 * a], nums[2 * a + 1]
            if not lo < hi:
                raise ConfigError(source, key, f"{axis}_min ({lo:g}) must be < {axis}_max ({hi:g})")
        out.append(Cuboid(*nums))
    return out


def buffer_cuboid(cuboid: Cuboid, width_m: float) -> Cuboid:
    """Buffer zone around a cuboid: every face moved outward by ``width_m``.

    This is the 3-D analogue of the paper's expanded rectangle (Section
    III-B-1a).  It contains the Minkowski sum of the cuboid and a ball of
    radius ``width_m`` (every point within ``width_m`` of the obstacle).  The
    bottom face moves below the ground for a building; the ground limit keeps
    paths above it anyway.

    Parameters
    ----------
    cuboid:
        The obstacle.
    width_m:
        Buffer width, metres, finite and ``>= 0``.

    Raises
    ------
    GeometryError
        If ``width_m`` is negative or not finite.
    """
    if isinstance(width_m, bool) or not math.isfinite(width_m) or width_m < 0:
        raise GeometryError(f"buffer_cuboid: width_m must be finite and >= 0, got {width_m!r}")
    w = float(width_m)
    return Cuboid(
        cuboid.x_min_m - w,
        cuboid.x_max_m + w,
        cuboid.y_min_m - w,
        cuboid.y_max_m + w,
        cuboid.z_min_m - w,
        cuboid.z_max_m + w,
    )


@dataclass(frozen=True)
class AltitudeLimits:
    """The ground and an optional ceiling bounding the flight volume.

    Attributes
    ----------
    ground_z_m:
        Ground altitude, metres (default 0).  Paths stay at ``z >= ground_z_m``.
    ceiling_z_m:
        Ceiling altitude, metres, or ``None`` (no ceiling).  Paths stay at
        ``z <= ceiling_z_m``.

    Raises
    ------
    ConfigError
        Key ``limits.ground_z_m`` / ``limits.ceiling_z_m`` if a value is not
        finite or the ceiling is not above the ground.
    """

    ground_z_m: float = 0.0
    ceiling_z_m: float | None = None

    def __post_init__(self) -> None:
        g = self.ground_z_m
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not math.isfinite(g):
            raise ConfigError("altitude limits", "limits.ground_z_m", f"must be a finite number, got {g!r}")
        c = self.ceiling_z_m
        if c is not None:
            if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c):
                raise ConfigError("altitude limits", "limits.ceiling_z_m", f"must be a finite number or null, got {c!r}")
            if not c > g:
                raise ConfigError(
                    "altitude limits", "limits.ceiling_z_m", f"ceiling ({c:g} m) must be above the ground ({g:g} m)"
                )

    @property
    def ceiling_or_inf_m(self) -> float:
        """The ceiling, or ``+inf`` without one, metres."""
        return math.inf if self.ceiling_z_m is None else float(self.ceiling_z_m)


class PointStatus(enum.StrEnum):
    """Where a start or target point lies (:func:`classify_point`)."""

    #: In free space (possibly on a buffer face, on the ground or the ceiling).
    FREE = "free"
    #: Inside a buffered cuboid (or on a wall between two touching ones).
    INSIDE_CUBOID = "inside_cuboid"
    #: Below the ground.
    BELOW_GROUND = "below_ground"
    #: Above the ceiling.
    ABOVE_CEILING = "above_ceiling"


def _slab_interval(a: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Parameter interval of ``a + t d`` inside the open boxes ``(lo, hi)``.

    ``a``, ``d``: ``(m, 1, k)``; ``lo``, ``hi``: ``(1, n, k)``.  Returns
    ``(m, n)`` entry and exit parameters (unclipped); empty where entry >= exit.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - a) * inv
        t2 = (hi - a) * inv
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    par = d == 0.0
    if par.any():
        inside = (a > lo) & (a < hi)
        par_b = np.broadcast_to(par, tmin.shape)
        ins_b = np.broadcast_to(inside, tmin.shape)
        tmin = np.where(par_b, np.where(ins_b, -np.inf, np.inf), tmin)
        tmax = np.where(par_b, np.where(ins_b, np.inf, -np.inf), tmax)
    return tmin.max(axis=2), tmax.min(axis=2)


class BoxSet:
    """Buffered cuboids stacked for vectorised 3-D tests, with the altitude limits.

    Parameters
    ----------
    cuboids:
        The (normally buffered) cuboids.
    limits:
        Ground and optional ceiling (default: ground at z = 0, no ceiling).

    Notes
    -----
    Walls (faces of two cuboids that touch, or a face on the ground or the
    ceiling) are found once at construction, O(n^2) in the number of cuboids.
    """

    __slots__ = ("cuboids", "limits", "lo_m", "hi_m", "_wall_axis", "_wall_c", "_wall_lo", "_wall_hi")

    def __init__(self, cuboids: Sequence[Cuboid], limits: AltitudeLimits | None = None) -> None:
        self.cuboids: tuple[Cuboid, ...] = tuple(cuboids)
        self.limits: AltitudeLimits = limits if limits is not None else AltitudeLimits()
        n = len(self.cuboids)
        self.lo_m: FloatArray = np.array([c.lo_m for c in self.cuboids]).reshape(n, 3)
        self.hi_m: FloatArray = np.array([c.hi_m for c in self.cuboids]).reshape(n, 3)
        axes: list[int] = []
        cs: list[float] = []
        wlo: list[FloatArray] = []
        whi: list[FloatArray] = []

        def add_wall(axis: int, c: float, lo: FloatArray, hi: FloatArray) -> None:
            other = [k for k in range(3) if k != axis]
            if np.all(hi[other] - lo[other] > 2 * INTERIOR_TOL_M):
                axes.append(axis)
                cs.append(c)
                wlo.append(lo[other])
                whi.append(hi[other])

        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                for a in range(3):
                    if abs(self.hi_m[i, a] - self.lo_m[j, a]) <= _WALL_TOL_M:
                        lo = np.maximum(self.lo_m[i], self.lo_m[j])
                        hi = np.minimum(self.hi_m[i], self.hi_m[j])
                        add_wall(a, 0.5 * (self.hi_m[i, a] + self.lo_m[j, a]), lo, hi)
            g = self.limits.ground_z_m
            if abs(self.lo_m[i, 2] - g) <= _WALL_TOL_M:
                add_wall(2, g, self.lo_m[i].copy(), self.hi_m[i].copy())
            ceil = self.limits.ceiling_z_m
            if ceil is not None and abs(self.hi_m[i, 2] - ceil) <= _WALL_TOL_M:
                add_wall(2, ceil, self.lo_m[i].copy(), self.hi_m[i].copy())
        self._wall_axis = np.array(axes, dtype=np.int64)
        self._wall_c = np.array(cs, dtype=np.float64)
        self._wall_lo = np.array(wlo, dtype=np.float64).reshape(-1, 2)
        self._wall_hi = np.array(whi, dtype=np.float64).reshape(-1, 2)
        if len(axes):
            _log.debug("BoxSet: %d walls between touching cuboids", len(axes))

    def __len__(self) -> int:
        return len(self.cuboids)

    @property
    def n_walls(self) -> int:
        """Number of walls (touching faces)."""
        return len(self._wall_axis)

    # ------------------------------------------------------------- points
    def points_in_cuboids(self, points_m: ArrayLike) -> BoolArray:
        """``(m,)`` True where a point is interior to a cuboid or on a wall (ignores the limits)."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        if len(self.cuboids):
            lo = self.lo_m + INTERIOR_TOL_M
            hi = self.hi_m - INTERIOR_TOL_M
            for s in range(0, len(p), max(1, _CHUNK_ELEMENTS // (3 * len(self.cuboids)))):
                q = p[s : s + max(1, _CHUNK_ELEMENTS // (3 * len(self.cuboids))), None, :]
                out[s : s + q.shape[0]] = np.any(np.all((q > lo) & (q < hi), axis=2), axis=1)
        for w in range(self.n_walls):
            a = int(self._wall_axis[w])
            other = [k for k in range(3) if k != a]
            on = np.abs(p[:, a] - self._wall_c[w]) <= _WALL_TOL_M
            on &= np.all(
                (p[:, other] > self._wall_lo[w] + INTERIOR_TOL_M) & (p[:, other] < self._wall_hi[w] - INTERIOR_TOL_M), axis=1
            )
            out |= on
        return out

    def points_outside_limits(self, points_m: ArrayLike) -> BoolArray:
        """``(m,)`` True where a point is below the ground or above the ceiling (beyond the tolerance)."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        return (z < self.limits.ground_z_m - INTERIOR_TOL_M) | (z > self.limits.ceiling_or_inf_m + INTERIOR_TOL_M)

    def points_blocked(self, points_m: ArrayLike) -> BoolArray:
        """``(m,)`` True where a point is in a cuboid, on a wall, or outside the limits."""
        return self.points_in_cuboids(points_m) | self.points_outside_limits(points_m)

    # ----------------------------------------------------------- segments
    def segments_blocked(self, starts_m: ArrayLike, ends_m: ArrayLike) -> BoolArray:
        """:meth:`segments_in_cuboids` or an end point outside the altitude limits (``(m,)`` bool).

        z is linear along a segment, so the end points decide the limits.
        """
        a = np.atleast_2d(np.asarray(starts_m, dtype=np.float64))
        b = np.atleast_2d(np.asarray(ends_m, dtype=np.float64))
        a, b = np.broadcast_arrays(a, b)
        outside = self.points_outside_limits(a) | self.points_outside_limits(b)
        return outside | self.segments_in_cuboids(a, b, skip=outside)

    def segments_in_cuboids(self, starts_m: ArrayLike, ends_m: ArrayLike, skip: BoolArray | None = None) -> BoolArray:
        """Vectorised 3-D segment test against all cuboids, walls and limits.

        Parameters
        ----------
        starts_m, ends_m:
            ``(m, 3)`` segment end points, metres (a single point broadcasts).

        Returns
        -------
        numpy.ndarray
            ``(m,)`` bool, True where part of the segment is deeper than
            :data:`~onboard.geometry.planar.INTERIOR_TOL_M` inside a cuboid, runs
            inside a wall.  Rows flagged in ``skip`` are not tested (returned False).
        """
        a = np.atleast_2d(np.asarray(starts_m, dtype=np.float64))
        b = np.atleast_2d(np.asarray(ends_m, dtype=np.float64))
        a, b = np.broadcast_arrays(a, b)
        m = len(a)
        blocked = np.zeros(m, dtype=bool)
        done = blocked.copy() if skip is None else np.asarray(skip, dtype=bool).copy()
        n = len(self.cuboids)
        if n and m:
            lo = (self.lo_m + INTERIOR_TOL_M)[None]
            hi = (self.hi_m - INTERIOR_TOL_M)[None]
            step = max(1, _CHUNK_ELEMENTS // (3 * n))
            for s in range(0, m, step):
                aa = a[s : s + step]
                dd = b[s : s + step] - aa
                # bounding-box prefilter
                smin = np.minimum(aa, aa + dd)[:, None, :]
                smax = np.maximum(aa, aa + dd)[:, None, :]
                overlap = np.all((smax > lo) & (smin < hi), axis=2)
                rows = np.flatnonzero(overlap.any(axis=1) & ~done[s : s + step])
                if not len(rows):
                    continue
                t0, t1 = _slab_interval(aa[rows, None, :], dd[rows, None, :], lo, hi)
                t0 = np.maximum(t0, 0.0)
                t1 = np.minimum(t1, 1.0)
                hit = np.any((t0 < t1) & overlap[rows], axis=1)
                blocked[s + rows] |= hit
        for w in range(self.n_walls):
            ax = int(self._wall_axis[w])
            other = [k for k in range(3) if k != ax]
            c = self._wall_c[w]
            on = (np.abs(a[:, ax] - c) <= _WALL_TOL_M) & (np.abs(b[:, ax] - c) <= _WALL_TOL_M) & ~blocked & ~done
            if not on.any():
                continue
            idx = np.flatnonzero(on)
            a2 = a[idx][:, other][:, None, :]
            d2 = (b[idx] - a[idx])[:, other][:, None, :]
            t0, t1 = _slab_interval(
                a2, d2, (self._wall_lo[w] + INTERIOR_TOL_M)[None, None, :], (self._wall_hi[w] - INTERIOR_TOL_M)[None, None, :]
            )
            hit = np.maximum(t0[:, 0], 0.0) < np.minimum(t1[:, 0], 1.0)
            blocked[idx] |= hit
        return blocked

    def path_clear(self, waypoints_m: ArrayLike) -> bool:
        """True if every point and segment of a ``(k, 3)`` polyline is free."""
        w = np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 3)
        if len(w) == 0:
            return True
        if self.points_blocked(w).any():
            return False
        if len(w) == 1:
            return True
        return not bool(self.segments_blocked(w[:-1], w[1:]).any())

    def classify(self, point_m: ArrayLike) -> tuple[PointStatus, int | None]:
        """Where a point lies: free, inside cuboid ``i``, below ground, above the ceiling.

        Returns
        -------
        tuple
            ``(status, index)``; ``index`` is the first cuboid containing the
            point (``None`` unless ``INSIDE_CUBOID``; for a wall, one of its two cuboids).
        """
        p = np.asarray(point_m, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise GeometryError(f"classify_point: point must be finite, got {p.tolist()}")
        if p[2] < self.limits.ground_z_m - INTERIOR_TOL_M:
            return PointStatus.BELOW_GROUND, None
        if p[2] > self.limits.ceiling_or_inf_m + INTERIOR_TOL_M:
            return PointStatus.ABOVE_CEILING, None
        if len(self.cuboids):
            inside = np.all((p > self.lo_m + INTERIOR_TOL_M) & (p < self.hi_m - INTERIOR_TOL_M), axis=1)
            if inside.any():
                return PointStatus.INSIDE_CUBOID, int(np.flatnonzero(inside)[0])
            if self.points_in_cuboids(p[None])[0]:
                near = np.all((p >= self.lo_m - _WALL_TOL_M) & (p <= self.hi_m + _WALL_TOL_M), axis=1)
                return PointStatus.INSIDE_CUBOID, int(np.flatnonzero(near)[0])
        return PointStatus.FREE, None


def _as_boxset(cuboids: Sequence[Cuboid] | BoxSet, limits: AltitudeLimits | None) -> BoxSet:
    if isinstance(cuboids, BoxSet):
        return cuboids
    return BoxSet(cuboids, limits)


def point_in_interior_3d(point_m: ArrayLike, cuboid: Cuboid) -> bool:
    """True if a point is deeper than the tolerance inside a cuboid (faces, edges: not interior).

    Parameters
    ----------
    point_m:
        ``(3,)`` point, metres.
    cuboid:
        The cuboid.
    """
    p = np.asarray(point_m, dtype=np.float64).reshape(3)
    return bool(np.all((p > cuboid.lo_m + INTERIOR_TOL_M) & (p < cuboid.hi_m - INTERIOR_TOL_M)))


def segment_blocked_3d(p_m: ArrayLike, q_m: ArrayLike, cuboid: Cuboid) -> bool:
    """True if the segment ``p_m -> q_m`` passes through the interior of one cuboid.

    Touching a face, running along a face or an edge, or passing through a
    corner is not blocked.
    """
    return bool(BoxSet([cuboid]).segments_in_cuboids(p_m, q_m)[0])


def segments_blocked_3d(
    starts_m: ArrayLike,
    ends_m: ArrayLike,
    cuboids: Sequence[Cuboid] | BoxSet,
    limits: AltitudeLimits | None = None,
) -> BoolArray:
    """Vectorised segment test against cuboids (and their walls) and the altitude limits.

    Parameters
    ----------
    starts_m, ends_m:
        ``(m, 3)`` segment end points, metres.
    cuboids:
        Buffered cuboids, or a prepared :class:`BoxSet` (then ``limits`` is ignored).
    limits:
        Ground and ceiling (default: ground at 0, no ceiling).

    Returns
    -------
    numpy.ndarray
        ``(m,)`` bool, True where the segment is blocked.
    """
    return _as_boxset(cuboids, limits).segments_blocked(starts_m, ends_m)


def path_clear_3d(
    waypoints_m: ArrayLike, cuboids: Sequence[Cuboid] | BoxSet, limits: AltitudeLimits | None = None
) -> bool:
    """True if a ``(k, 3)`` polyline stays outside all cuboids and within the limits."""
    return _as_boxset(cuboids, limits).path_clear(waypoints_m)


def classify_point(
    point_m: ArrayLike, cuboids: Sequence[Cuboid] | BoxSet, limits: AltitudeLimits | None = None
) -> tuple[PointStatus, int | None]:
    """Validate a start or target point: a status, never an exception for a bad position.

    Parameters
    ----------
    point_m:
        ``(3,)`` point, metres.
    cuboids:
        Buffered cuboids or a :class:`BoxSet`.
    limits:
        Ground and ceiling.

    Returns
    -------
    tuple
        ``(PointStatus, cuboid index or None)``.

    Raises
    ------
    GeometryError
        If the point is not three finite numbers (that is a programming error,
        not a bad position).
    """
    p = np.asarray(point_m, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise GeometryError(f"classify_point: expected a finite (3,) point, got {np.asarray(point_m).tolist()!r}")
    return _as_boxset(cuboids, limits).classify(p)

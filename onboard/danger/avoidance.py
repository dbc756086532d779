"""Danger mode (paper Section III-B): when to enter it, where to go, and the MPC references.

Pure functions and small classes over numpy arrays; the planners themselves
live in :mod:`onboard.planning.planners`, the geometry in :mod:`onboard.geometry.planar`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from onboard.geometry.planar import (
    ConvexPolygon,
    PolygonSet,
    distance_point_polygon,
    point_in_interior,
    segments_blocked,
)
from onboard.settings import SettingError, require_nonnegative, require_positive

__all__ = [
    "Mode",
    "DangerSettings",
    "corridor_blocked",
    "corridors_blocked",
    "choose_target",
    "push_out",
    "PathReference",
    "GuidanceReference",
    "LoiterReference",
    "separating_halfplanes",
    "clear_of",
]

FloatArray = NDArray[np.float64]


class Mode(enum.StrEnum):
    """Flight mode of the dual-mode strategy (Fig. 1)."""

    SAFE = "safe"
    DANGER = "danger"


@dataclass(frozen=True)
class DangerSettings:
    """Mode-switching and danger-mode settings.

    Attributes
    ----------
    lookahead_m:
        Length of the danger zone ahead of each UAV along the formation course.
    corridor_half_width_m:
        Extra half-width of that zone beyond the UAV's own buffer (m).
    path_margin_m:
        Extra width added to the buffer zone *for planning* so that the MPC's
        smoothing of the sharp turns at buffer vertices does not reach the
        buffer itself (the MPC also keeps the buffer as a constraint).
    target_beyond_m:
        The danger-mode target lies this far past the danger zone ahead.
    clear_hold_s:
        Hysteresis: every UAV must be clear this long before safe mode returns.
    regroup_clearance_m:
        A UAV is clear only if no buffered obstacle is nearer than this (so
        the regrouping manoeuvre cannot meet one).
    replan_period_s:
        Re-plan interval in danger mode (also immediately on a new obstacle).
    lane_spacing_m:
        UAV ``i`` plans with ``path_margin_m + i * lane_spacing_m`` (its lane).
    turn_accel_fraction:
        Fraction of ``accel_max_m_s2`` the danger-mode references may use to turn.
    guidance_lookahead_m:
        Pure-pursuit look-ahead of :class:`GuidanceReference`.
    separation_min_m:
        Danger mode: a UAV predicted to come closer than this to a UAV of
        higher priority slows down behind it.
    deconflict_horizon_s:
        Prediction horizon of that test.
    collision_distance_m, collision_horizon_s:
        Two UAVs of different groups are on a collision course when their
        constant-velocity closest approach within the horizon is nearer than
        this.
    keepout_length_m, keepout_width_m:
        The imaginary obstacle the yielding UAV plans around (paper: 150 x 50 m).
    keepout_margin_m:
        Planning margin around that (swept) rectangle: the two UAVs move, and
        the plan is a static one re-made every ``replan_period_s``.
    narrow_detour_ratio:
        A UAV whose own lane is closed, or longer than this times the innermost
        lane's path, is at a narrow passage: it joins the single file on lane 0.
    yielding:
        Which UAV of the pair gives way: ``higher_index`` (the one with the
        larger priority number — the paper's Fig. 12, where UAV 2 avoids UAV 1)
        or ``lower_index`` (the paper's text, Section III-B-3).
    """

    lookahead_m: float = 400.0
    corridor_half_width_m: float = 10.0
    path_margin_m: float = 6.0
    target_beyond_m: float = 150.0
    clear_hold_s: float = 3.0
    regroup_clearance_m: float = 60.0
    replan_period_s: float = 1.0
    lane_spacing_m: float = 12.0
    turn_accel_fraction: float = 0.8
    guidance_lookahead_m: float = 120.0
    separation_min_m: float = 15.0
    deconflict_horizon_s: float = 8.0
    collision_distance_m: float = 60.0
    collision_horizon_s: float = 20.0
    keepout_length_m: float = 150.0
    keepout_width_m: float = 50.0
    keepout_margin_m: float = 20.0
    yielding: str = "higher_index"
    narrow_detour_ratio: float = 1.3

    def __post_init__(self) -> None:
        require_positive(self, "lookahead_m", "target_beyond_m", "replan_period_s", "guidance_lookahead_m",
                         "separation_min_m", "deconflict_horizon_s")
        require_nonnegative(self, "corridor_half_width_m", "path_margin_m", "clear_hold_s", "regroup_clearance_m",
                            "lane_spacing_m")
        require_positive(self, "turn_accel_fraction", "collision_distance_m", "collision_horizon_s",
                         "keepout_length_m", "keepout_width_m")
        require_nonnegative(self, "keepout_margin_m")
        if self.narrow_detour_ratio < 1.0:
            raise SettingError("narrow_detour_ratio", f"must be >= 1, got {self.narrow_detour_ratio}")
        if self.yielding not in ("higher_index", "lower_index"):
            raise SettingError("yielding", f"expected higher_index or lower_index, got {self.yielding!r}")
        if self.turn_accel_fraction > 1.0:
            raise SettingError(
                "turn_accel_fraction", f"must be <= 1 (a fraction of accel_max_m_s2), got {self.turn_accel_fraction}"
            )


def corridor_blocked(position_m: FloatArray, direction: FloatArray, length_m: float, polygons: Sequence[ConvexPolygon]) -> bool:
    """True if the segment ``position -> position + length * direction`` enters a polygon's interior."""
    if not polygons:
        return False
    end = position_m + length_m * direction
    return bool(segments_blocked(position_m[None, :], end[None, :], polygons)[0])


def corridors_blocked(
    positions_m: FloatArray, directions: FloatArray, length_m: float, polygons: Sequence[ConvexPolygon] | PolygonSet
) -> list[bool]:
    """:func:`corridor_blocked` for every row of ``positions_m`` / ``directions`` ``(N, 2)``, in one pass
    (``polygons`` stacked once in a :class:`~onboard.geometry.planar.PolygonSet` saves the per-polygon work)."""
    p = np.atleast_2d(np.asarray(positions_m, dtype=float))
    if not polygons:
        return [False] * len(p)
    ends = p + length_m * np.asarray(directions, dtype=float)
    if isinstance(polygons, PolygonSet):
        return polygons.segments_blocked(p, ends).tolist()  # type: ignore[no-any-return]
    return [bool(b) for b in segments_blocked(p, ends, polygons)]


def clear_of(position_m: FloatArray, polygons: Sequence[ConvexPolygon], clearance_m: float) -> bool:
    """True if every polygon is at least ``clearance_m`` away from ``position_m``."""
    x, y = float(position_m[0]), float(position_m[1])
    for poly in polygons:
        b0, b1, b2, b3 = poly.bbox_floats_m
        if x < b0 - clearance_m or x > b2 + clearance_m or y < b1 - clearance_m or y > b3 + clearance_m:
            continue
        if distance_point_polygon(position_m, poly) < clearance_m:
            return False
    return True


def choose_target(
    position_m: FloatArray, direction: FloatArray, lookahead_m: float, beyond_m: float,
    polygons: Sequence[ConvexPolygon], lateral_m: float | None = None,
) -> FloatArray:
    """The danger-mode goal: on the course line, ``beyond_m`` past the obstacle field ahead.

    The field starts with the first polygon ahead (within ``lookahead_m +
    beyond_m``) that lies within ``lateral_m`` (default ``lookahead_m / 2``) of
    the course line; obstacles that begin within ``beyond_m`` of the field's
    far end extend it.
    """
    lat = lookahead_m / 2.0 if lateral_m is None else lateral_m
    normal = np.array([-direction[1], direction[0]])
    spans = []
    for poly in polygons:
        rel = poly.vertices_m - position_m
        along, across = rel @ direction, rel @ normal
        if along.max() < 0.0 or abs(across).min() > lat and np.sign(across.min()) == np.sign(across.max()):
            continue
        spans.append((float(along.min()), float(along.max())))
    far = None
    for lo, hi in sorted(spans):
        if far is None and lo > lookahead_m + beyond_m:
            break
        if far is not None and lo > far + beyond_m:
            break  # a gap of more than beyond_m ends the field
        far = hi if far is None else max(far, hi)
    dist = lookahead_m if far is None else max(far, lookahead_m)
    return position_m + (dist + beyond_m) * direction


def push_out(
    point_m: FloatArray, direction: FloatArray, polygons: Sequence[ConvexPolygon], step_m: float = 10.0, max_steps: int = 1000
) -> FloatArray:
    """``point_m`` moved along ``direction`` in ``step_m`` steps until it is outside every polygon."""
    p = np.asarray(point_m, dtype=float)
    for _ in range(max_steps):
        if not any(point_in_interior(p, poly) for poly in polygons):
            break
        p = p + step_m * direction
    return p


def separating_halfplanes(
    points_m: FloatArray, polygons: Sequence[ConvexPolygon] | PolygonSet, range_m: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """For each point, the supporting half-plane of its nearest polygon that it lies outside.

    Returns ``(normals (H, 2), offsets (H,), active (H,))``: point ``p`` is
    outside the polygon if ``normals[i] . p >= offsets[i]``.  A polygon is
    considered only within ``range_m`` (bounding-box test); ``active`` is False
    where none is.
    """
    if isinstance(polygons, PolygonSet):
        return _separating_halfplanes_stacked(points_m, polygons, range_m)
    h = points_m.shape[0]
    normals = np.zeros((h, 2))
    offsets = np.zeros(h)
    active = np.zeros(h, dtype=bool)
    best = np.full(h, np.inf)
    # the points' joint bounding box, as floats: a polygon out of range of all of them costs no array work
    lo_x, hi_x = float(points_m[:, 0].min()), float(points_m[:, 0].max())
    lo_y, hi_y = float(points_m[:, 1].min()), float(points_m[:, 1].max())
    for poly in polygons:
        b0, b1, b2, b3 = poly.bbox_floats_m
        if hi_x < b0 - range_m or lo_x > b2 + range_m or hi_y < b1 - range_m or lo_y > b3 + range_m:
            continue
        bb = poly.bbox_m
        near = ~((points_m[:, 0] < bb[0] - range_m) | (points_m[:, 0] > bb[2] + range_m)
                 | (points_m[:, 1] < bb[1] - range_m) | (points_m[:, 1] > bb[3] + range_m))
        if not near.any():
            continue
        margins = points_m @ poly.normals.T - poly.offsets_m  # (H, k): > 0 outside that edge
        edge = np.argmax(margins, axis=1)
        sep = margins[np.arange(h), edge]
        better = near & (sep < best)
        best[better] = sep[better]
        normals[better] = poly.normals[edge[better]]
        offsets[better] = poly.offsets_m[edge[better]]
        active |= better
    return normals, offsets, active


def _separating_halfplanes_stacked(
    points_m: FloatArray, polys: PolygonSet, range_m: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`separating_halfplanes` on a :class:`PolygonSet`: every polygon at once, the same choices
    (the nearest polygon in range, the first of equals; its edge of largest margin, the first of equals)."""
    h = points_m.shape[0]
    if not polys.polygons:
        return np.zeros((h, 2)), np.zeros(h), np.zeros(h, dtype=bool)
    b0, b1, b2, b3 = polys.bbox_floats_m
    if (float(points_m[:, 0].max()) < b0 - range_m or float(points_m[:, 0].min()) > b2 + range_m
            or float(points_m[:, 1].max()) < b1 - range_m or float(points_m[:, 1].min()) > b3 + range_m):
        return np.zeros((h, 2)), np.zeros(h), np.zeros(h, dtype=bool)  # out of range of every polygon
    bb = polys.bboxes_m
    x, y = points_m[:, :1], points_m[:, 1:2]
    near = ~((x < bb[:, 0] - range_m) | (x > bb[:, 2] + range_m) | (y < bb[:, 1] - range_m) | (y > bb[:, 3] + range_m))
    active: NDArray[np.bool_] = np.asarray(near.any(axis=1), dtype=bool)
    if not active.any():
        return np.zeros((h, 2)), np.zeros(h), active
    margins = points_m @ polys.normals_t - polys.offsets_m  # (H, K): > 0 outside that edge
    sep = np.maximum.reduceat(margins, polys.starts, axis=1)  # (H, P): each polygon's largest margin
    k_total = margins.shape[1]
    first = np.minimum.reduceat(np.where(margins == np.repeat(sep, polys.counts, axis=1), np.arange(k_total), k_total),
                                polys.starts, axis=1)  # the column of its first edge attaining it
    j = np.argmin(np.where(near, sep, np.inf), axis=1)
    col = first[np.arange(h), j]
    normals: FloatArray = np.where(active[:, None], polys.normals_t.T[col], 0.0)
    offsets: FloatArray = np.where(active, polys.offsets_m[col], 0.0)
    return normals, offsets, active


class PathReference:
    """MPC references along a planned polyline, flown at constant speed (danger mode).

    The UAV's progress is its projection on the path (searched forward from
    the last one, so the reference never jumps back); the H_z future
    references advance ``speed * dt`` per step along the path and continue
    straight past its end.
    """

    def __init__(self, waypoints_m: FloatArray, speed_m_s: float, dt_s: float, horizon_steps: int) -> None:
        w = np.asarray(waypoints_m, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2:
            raise ValueError("a path needs at least two waypoints")
        seg = np.diff(w, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        keep = seg_len > 1e-9
        w = np.vstack([w[:1], w[1:][keep]])
        seg, seg_len = seg[keep], seg_len[keep]
        if seg_len.size == 0:
            raise ValueError("a path needs two distinct waypoints")
        self.waypoints_m = w
        self._dir = seg / seg_len[:, None]
        self._len = seg_len
        self._cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        self.length_m = float(self._cum[-1])
        self.speed_m_s = speed_m_s
        # numpy's stubs widen float * int64 array to floating[Any]; it is float64
        self._ds = cast(FloatArray, speed_m_s * dt_s * np.arange(1, horizon_steps + 1))
        self._seg = 0
        self._s = 0.0

    def progress_m(self, position_m: FloatArray) -> float:
        """Arc length of the projection of ``position_m`` (monotone over calls)."""
        best_s, best_d = 0.0, np.inf  # both set, with best_k, by the first segment
        for k in range(self._seg, min(self._seg + 3, len(self._len))):
            a = self.waypoints_m[k]
            t = float(np.clip((position_m - a) @ self._dir[k], 0.0, self._len[k]))
            d = float(np.linalg.norm(a + t * self._dir[k] - position_m))
            if d < best_d - 1e-9:
                best_d, best_s, best_k = d, self._cum[k] + t, k
        self._seg = best_k
        self._s = max(self._s, float(best_s))
        return self._s

    def point(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions and unit tangents at arc lengths ``s_m`` (beyond the end: straight on)."""
        k = np.clip(np.searchsorted(self._cum, s_m, side="right") - 1, 0, len(self._len) - 1)
        t = s_m - self._cum[k]
        pos = self.waypoints_m[k] + t[:, None] * self._dir[k]
        return pos, self._dir[k]

    def step(self, position_m: FloatArray, velocity_m_s: FloatArray | None = None) -> FloatArray:
        """``(H_z, 4)`` references ``[p, v]`` for the next H_z samples (``velocity_m_s`` unused)."""
        s = self.progress_m(position_m) + self._ds
        pos, tangent = self.point(s)
        ref: FloatArray = np.hstack([pos, self.speed_m_s * tangent])
        return ref



def _dot(a: list[float], b: list[float]) -> float:
    # unrolled for 2-D and 3-D: the same sum, in the same order, as sum(x * y for x, y in zip(a, b))
    if len(a) == 2:
        return a[0] * b[0] + a[1] * b[1]
    if len(a) == 3:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return sum(x * y for x, y in zip(a, b, strict=True))


def _sub(a: list[float], b: list[float]) -> list[float]:
    if len(a) == 2:
        return [a[0] - b[0], a[1] - b[1]]
    return [x - y for x, y in zip(a, b, strict=True)]


def _rotate_towards_f(u: list[float], w: list[float], max_angle_rad: float) -> list[float]:
    """Unit vector ``u`` turned towards unit vector ``w`` by at most ``max_angle_rad`` (any dimension)."""
    c = min(max(_dot(u, w), -1.0), 1.0)
    if math.acos(c) <= max_angle_rad:
        return list(w)
    perp = [x - c * y for x, y in zip(w, u, strict=True)]
    n = math.sqrt(_dot(perp, perp))
    if n < 1e-12:  # w opposite to u: turn in any perpendicular direction (left in the horizontal plane)
        perp = [0.0] * len(u)
        perp[0], perp[1] = -u[1], u[0]
        n = math.sqrt(_dot(perp, perp)) or 1.0
    perp = [x / n for x in perp]
    cs, sn = math.cos(max_angle_rad), math.sin(max_angle_rad)
    return [cs * x + sn * y for x, y in zip(u, perp, strict=True)]


class GuidanceReference:
    """Dynamically feasible MPC references along a planned path (danger mode).

    The planner's path turns sharply at buffer vertices; a fixed-wing UAV at
    25 m/s and 4.9 m/s^2 turns on a radius of ~128 m, so tracking the sharp
    path would cut into the buffer.  Instead, the H_z references are the
    predicted flight of a *virtual UAV* started from this UAV's state: a
    unicycle at the commanded speed, turn rate limited to
    ``turn_accel_m_s2 / speed``, steered by pure pursuit of a point
    ``lookahead_m`` ahead on the current leg, clipped at the leg's end
    (a *fly-over* turn: the virtual UAV reaches each waypoint, then turns).
    For a convex obstacle whose buffer vertex the path turns around, a
    fly-over turn stays on the outer side of the next leg's supporting line,
    i.e. outside the obstacle.  A leg is done once the UAV passes the
    perpendicular through its end point (or comes within ``reach_m``).
    """

    def __init__(
        self, waypoints_m: FloatArray, speed_m_s: float, dt_s: float, horizon_steps: int,
        turn_accel_m_s2: float, lookahead_m: float, reach_m: float = 5.0,
        climb_max_m_s: float = np.inf, descent_max_m_s: float = np.inf,
    ) -> None:
        w = np.asarray(waypoints_m, dtype=float)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9])
        w = w[keep]
        if w.shape[0] < 2:
            raise ValueError("a path needs two distinct waypoints")
        self.waypoints_m = w
        self.speed_m_s = speed_m_s
        self.dt_s = dt_s
        self.horizon_steps = horizon_steps
        self.turn_accel_m_s2 = turn_accel_m_s2
        self.lookahead_m = lookahead_m
        self.reach_m = reach_m
        self.climb_max_m_s = climb_max_m_s
        self.descent_max_m_s = descent_max_m_s
        self.leg = 0  # current leg: waypoints[leg] -> waypoints[leg + 1]
        # the per-step loop on Python floats (the same arithmetic as the numpy form, without its per-call cost)
        self._w: list[list[float]] = w.tolist()
        self._legs2: list[tuple[float, ...]] | None = None  # the 2-D form's per-leg constants, built on first use

    def step(self, position_m: FloatArray, velocity_m_s: FloatArray) -> FloatArray:
        """``(H_z, 2 dim)`` references ``[p, v]`` predicted from the UAV's state (2-D or 3-D)."""
        p = [float(x) for x in np.asarray(position_m, dtype=float)]
        v = [float(x) for x in np.asarray(velocity_m_s, dtype=float)]
        dim = len(p)
        if dim == 2:
            return self._step_2d(p[0], p[1], v[0], v[1])
        return self._step_general(p, v)

    def _step_general(self, p: list[float], v: list[float]) -> FloatArray:
        """:meth:`step` in any dimension, on lists of floats."""
        dim = len(p)
        self.leg = self._advance_f(self.leg, p)
        leg = self.leg
        speed = math.sqrt(_dot(v, v))
        if speed > 1e-6:
            heading = [x / speed for x in v]
        else:
            d0 = _sub(self._w[leg + 1], self._w[leg])
            n0 = math.sqrt(_dot(d0, d0))
            heading = [x / n0 for x in d0]
        out = np.empty((self.horizon_steps, 2 * dim))
        dt = self.dt_s
        half = 0.5 * self.turn_accel_m_s2 * dt
        for i in range(self.horizon_steps):
            # speed relaxes to the commanded speed within the acceleration budget
            speed += min(max(self.speed_m_s - speed, -half), half)
            aim = _sub(self._aim_f(leg, p), p)
            norm = math.sqrt(_dot(aim, aim))
            if norm > 1e-9:
                heading = _rotate_towards_f(heading, [x / norm for x in aim], self.turn_accel_m_s2 / max(speed, 1e-3) * dt)
            vel = [speed * x for x in heading]
            if dim == 3 and not -self.descent_max_m_s <= vel[2] <= self.climb_max_m_s:
                # the virtual UAV keeps the climb/descent limits too (so the MPC is not asked for more)
                vz = min(max(vel[2], -self.descent_max_m_s), self.climb_max_m_s)
                h = math.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
                hs = math.sqrt(max(speed * speed - vz * vz, 0.0))
                vel = [vel[0] * hs / max(h, 1e-9), vel[1] * hs / max(h, 1e-9), vz]
                nv = max(math.sqrt(_dot(vel, vel)), 1e-9)
                heading = [x / nv for x in vel]
            p = [a + b * dt for a, b in zip(p, vel, strict=True)]
            leg = self._advance_f(leg, p)
            out[i, :dim] = p
            out[i, dim:] = vel
        return out

    def _step_2d(self, px: float, py: float, vx: float, vy: float) -> FloatArray:
        """:meth:`step` in the plane, on scalars: the same arithmetic in the same order (tested against the
        general form), without the per-call cost of the vector helpers (the danger-mode hot path)."""
        w = self._w
        last_leg = len(w) - 2
        reach, look = self.reach_m, self.lookahead_m
        if self._legs2 is None:  # per leg: start, unit direction, length, and end - start
            built: list[tuple[float, ...]] = []
            for k in range(len(w) - 1):
                (ax, ay), (bx, by) = w[k], w[k + 1]
                dx, dy = bx - ax, by - ay
                length = math.sqrt(dx * dx + dy * dy)
                built.append((ax, ay, dx / length, dy / length, length, bx, by, dx, dy))
            self._legs2 = built
        legs = self._legs2

        def advance(leg: int, x: float, y: float) -> int:
            while leg < last_leg:
                _, _, _, _, _, ex, ey, dx, dy = legs[leg]
                qx, qy = x - ex, y - ey
                if qx * dx + qy * dy >= 0.0 or math.sqrt(qx * qx + qy * qy) <= reach:
                    leg += 1
                else:
                    break
            return leg

        self.leg = leg = advance(self.leg, px, py)
        speed = math.sqrt(vx * vx + vy * vy)
        if speed > 1e-6:
            hx, hy = vx / speed, vy / speed
        else:
            ax, ay, ux, uy, *_ = legs[leg]
            hx, hy = ux, uy
        out = np.empty((self.horizon_steps, 4))
        dt = self.dt_s
        turn, target = self.turn_accel_m_s2, self.speed_m_s
        half = 0.5 * turn * dt
        for i in range(self.horizon_steps):
            speed += min(max(target - speed, -half), half)
            ax, ay, ux, uy, length, *_ = legs[leg]
            sa = (px - ax) * ux + (py - ay) * uy + look
            if leg != last_leg:
                sa = min(sa, length)
            aimx, aimy = ax + sa * ux - px, ay + sa * uy - py
            norm = math.sqrt(aimx * aimx + aimy * aimy)
            if norm > 1e-9:
                wx, wy = aimx / norm, aimy / norm
                max_angle = turn / max(speed, 1e-3) * dt
                c = min(max(hx * wx + hy * wy, -1.0), 1.0)
                if math.acos(c) <= max_angle:
                    hx, hy = wx, wy
                else:
                    qx, qy = wx - c * hx, wy - c * hy
                    n = math.sqrt(qx * qx + qy * qy)
                    if n < 1e-12:
                        qx, qy = -hy, hx
                        n = math.sqrt(qx * qx + qy * qy) or 1.0
                    qx, qy = qx / n, qy / n
                    cs, sn = math.cos(max_angle), math.sin(max_angle)
                    hx, hy = cs * hx + sn * qx, cs * hy + sn * qy
            velx, vely = speed * hx, speed * hy
            px, py = px + velx * dt, py + vely * dt
            leg = advance(leg, px, py)
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = px, py, velx, vely
        return out

    def _advance_f(self, leg: int, p: list[float]) -> int:
        """The leg flown from ``p``: past a leg's end perpendicular (or within ``reach_m``), the next."""
        w = self._w
        while leg < len(w) - 2:
            end, start = w[leg + 1], w[leg]
            pe = _sub(p, end)
            if _dot(pe, _sub(end, start)) >= 0.0 or math.sqrt(_dot(pe, pe)) <= self.reach_m:
                leg += 1
            else:
                break
        return leg

    def _aim_f(self, leg: int, p: list[float]) -> list[float]:
        """The pure-pursuit point: ``lookahead_m`` ahead of ``p``'s projection on the leg, clipped at its end."""
        a, b = self._w[leg], self._w[leg + 1]
        d = _sub(b, a)
        length = math.sqrt(_dot(d, d))
        u = [x / length for x in d]
        s = _dot(_sub(p, a), u) + self.lookahead_m
        last = leg == len(self._w) - 2
        if not last:
            s = min(s, length)
        elif s > length and len(u) == 3:
            n = math.sqrt(u[0] * u[0] + u[1] * u[1])
            if n > 1e-9:  # past the goal: straight on, level (never keep climbing or descending)
                return [b[0] + (s - length) * u[0] / n, b[1] + (s - length) * u[1] / n, b[2]]
        return [x + s * y for x, y in zip(a, u, strict=True)]



class LoiterReference:
    """References along a circle: the safe behaviour when no path exists (danger mode).

    The circle has the radius the UAV can fly at ``speed_m_s`` with
    ``turn_accel_m_s2`` (``r = v^2 / a``), is tangent to the UAV's velocity
    at the moment it starts, and lies on the side given by ``turn`` (+1 left,
    -1 right).  The UAV circles there (it does not hold a course into an
    obstacle it cannot get round) until a path appears.
    """

    def __init__(
        self, position_m: FloatArray, velocity_m_s: FloatArray, speed_m_s: float, dt_s: float, horizon_steps: int,
        turn_accel_m_s2: float, turn: int = 1,
    ) -> None:
        v = np.asarray(velocity_m_s, dtype=float)
        d = v / max(float(np.linalg.norm(v)), 1e-9)
        self.turn = 1 if turn >= 0 else -1
        self.radius_m = speed_m_s**2 / turn_accel_m_s2
        self.centre_m = np.asarray(position_m, dtype=float) + self.turn * self.radius_m * np.array([-d[1], d[0]])
        self.speed_m_s = speed_m_s
        self._dphi = self.turn * speed_m_s * dt_s / self.radius_m * np.arange(1, horizon_steps + 1)
        self.waypoints_m = self.centre_m[None, :]  # for reports: no path, a circle about this point

    def step(self, position_m: FloatArray, velocity_m_s: FloatArray | None = None) -> FloatArray:
        """``(H_z, 4)`` references on the circle ahead of the UAV's angular position."""
        rel = np.asarray(position_m, dtype=float) - self.centre_m
        phi = float(np.arctan2(rel[1], rel[0])) + self._dphi
        pos = self.centre_m + self.radius_m * np.column_stack([np.cos(phi), np.sin(phi)])
        vel = self.turn * self.speed_m_s * np.column_stack([-np.sin(phi), np.cos(phi)])
        return np.hstack([pos, vel])

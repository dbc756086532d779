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
    keepout_swept:
        True (default): plan around the hull of the other UAV's rectangle now
        and at the predicted closest approach.  False: the rectangle where the
        other UAV is now, as the paper draws it (with ``keepout_margin_m`` 0:
        the paper's literal 150 x 50 m box; docs/results.md measures both).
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
    keepout_swept: bool = True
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
        if not isinstance(self.keepout_swept, bool):
            raise SettingError("keepout_swept", f"expected true or false, got {self.keepout_swept!r}")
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


def _clip_climb(vel: list[float], speed: float, climb_max_m_s: float,
                descent_max_m_s: float) -> tuple[list[float], list[float]]:
    """A 3-D velocity with its vertical part clipped to the climb/descent limits at the same speed, and its heading."""
    vz = min(max(vel[2], -descent_max_m_s), climb_max_m_s)
    h = math.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
    hs = math.sqrt(max(speed * speed - vz * vz, 0.0))
    out = [vel[0] * hs / max(h, 1e-9), vel[1] * hs / max(h, 1e-9), vz]
    nv = max(math.sqrt(_dot(out, out)), 1e-9)
    return out, [x / nv for x in out]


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


#: Fillet mode: the pure-pursuit carrot lies this long ahead (at the current speed) on the fillet path, seconds.
CARROT_S = 1.0
#: Fillet mode: the fillets are sized for this fraction of ``corridor_m`` (the rest is left for the virtual UAV's
#: pursuit error and the MPC's tracking error).
CORRIDOR_USE = 0.8


class FilletPath:
    """A planned polyline with a tangent arc (*fillet*) of bounded radius at every interior vertex.

    The fly-by transition of Beard & McLain, *Small Unmanned Aircraft* (2012), Sec. 11.2.2: at a vertex
    where the path turns by ``theta`` the arc of radius ``R`` is tangent to both legs, ``R tan(theta/2)``
    before and after the vertex, and lies inside the corner, at most ``R (1 - cos(theta/2))`` from the
    polyline.  Every point within ``corridor_m`` of a path planned on obstacles grown by ``corridor_m``
    beyond their buffers is outside the buffers (:func:`onboard.geometry.planar.buffer_polygon` moves
    every edge line by the width), so a fillet with ``R (1 - cos(theta/2)) <= corridor_m`` never enters a
    buffer, and neither does a straight part.  The radius at each vertex is the largest of
    ``v_cruise^2 / a_turn`` and what the corridor and the two legs admit (neighbouring fillets share a
    leg); the speed on a fillet is ``sqrt(a_turn R)`` (``>= speed_min_m_s`` where ``feasible``), reached by
    braking at ``decel_m_s2`` before it.  The first fillet may begin behind the first waypoint (the UAV's
    position at planning time: it is already turning), the last may end past the goal (the path goes on
    straight).

    Parameters
    ----------
    waypoints_m:
        ``(n, dim)`` distinct consecutive waypoints, metres (2-D or 3-D; a 3-D fillet lies in the plane of its legs).
    speed_m_s, speed_min_m_s:
        Cruise speed and the lowest speed the reference may slow to, m/s.
    turn_accel_m_s2:
        Lateral acceleration of a turn (``R = v^2 / turn_accel_m_s2``), m/s^2.
    corridor_m:
        Half-width of the free corridor around the polyline (the lane's planning margin), metres.
    decel_m_s2:
        Braking rate assumed before a fillet, m/s^2 (default ``0.4 turn_accel_m_s2``: the virtual UAV
        changes speed at ``0.5 turn_accel_m_s2``).
    """

    def __init__(
        self, waypoints_m: FloatArray, speed_m_s: float, speed_min_m_s: float, turn_accel_m_s2: float,
        corridor_m: float, decel_m_s2: float | None = None,
    ) -> None:
        w = np.asarray(waypoints_m, dtype=float)
        seg = np.diff(w, axis=0)
        length = np.linalg.norm(seg, axis=1)
        u = seg / length[:, None]
        cos_t = np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0)
        half = np.minimum(0.5 * np.arccos(cos_t), 0.5 * math.pi - 1e-6)  # half the turn angle at each vertex
        tan_h = np.tan(half)
        dev = 1.0 - np.cos(half)  # a fillet's largest distance from the polyline, per metre of radius
        usable = CORRIDOR_USE * corridor_m
        room = np.where(dev > 1e-12, usable / np.maximum(dev, 1e-12), np.inf)
        self.turn_accel_m_s2 = turn_accel_m_s2
        self.speed_min_m_s = speed_min_m_s
        r_min = speed_min_m_s**2 / turn_accel_m_s2
        r_cruise = speed_m_s**2 / turn_accel_m_s2
        #: Fillet radius at each interior vertex, metres.
        self.radius_m = self._fit_legs(np.minimum(room, r_cruise), tan_h, length)
        #: Largest radius (up to the cruise speed's) the corridor and the legs admit at each interior vertex, metres.
        self.room_radius_m = self.radius_m
        #: False if some vertex admits no turn at ``speed_min_m_s``: its corridor or its legs are too short
        #: for the radius ``speed_min_m_s^2 / turn_accel_m_s2`` (the fillet there is tighter than that).
        self.feasible = bool(np.all(self._fit_legs(np.minimum(room, r_min), tan_h, length) >= r_min * (1.0 - 1e-9)))
        #: Speed on each fillet, m/s (inf: no limit below the cruise speed).
        self.vertex_speed_m_s = np.where(
            self.radius_m >= r_cruise * (1.0 - 1e-9), np.inf,
            np.maximum(np.sqrt(turn_accel_m_s2 * self.radius_m), speed_min_m_s),  # never below speed_min_m_s
        )
        self.decel_m_s2 = 0.4 * turn_accel_m_s2 if decel_m_s2 is None else decel_m_s2
        # elements, on lists of floats: (0, s0, length, a, u) lines; (1, s0, length, centre, -n, u_in, r, theta) arcs
        elems: list[tuple[object, ...]] = []
        mids: list[float] = []
        arcs: list[tuple[float, float, float]] = []  # (s0, s1, v^2) of each speed-limited fillet
        cursor = w[0]
        s = 0.0
        for k in range(len(w) - 2):
            v_k, r, t = w[k + 1], float(self.radius_m[k]), float(tan_h[k])
            d = r * t
            t1, t2 = v_k - d * u[k], v_k + d * u[k + 1]
            if k == 0 and d > length[0]:
                cursor = t1  # the fillet starts behind the first waypoint
            run = float((t1 - cursor) @ u[k])
            if run > 1e-9:
                elems.append((0, s, run, cursor.tolist(), u[k].tolist()))
                s += run
            theta = 2.0 * float(half[k])
            if theta > 1e-9 and r > 0.0:
                normal = u[k + 1] - cos_t[k] * u[k]
                normal = normal / np.linalg.norm(normal)
                centre = t1 + r * normal
                elems.append((1, s, r * theta, centre.tolist(), (-normal).tolist(), u[k].tolist(), r, theta))
                if np.isfinite(self.vertex_speed_m_s[k]):
                    arcs.append((s, s + r * theta, float(self.vertex_speed_m_s[k]) ** 2))
                mids.append(s + 0.5 * r * theta)
                s += r * theta
            else:
                mids.append(s)
            cursor = t2
        run = max(float((w[-1] - cursor) @ u[-1]), 0.0)
        elems.append((0, s, run, cursor.tolist(), u[-1].tolist()))  # the last leg, and straight on past the goal
        self.elements = elems
        #: 2-D: the same elements flattened to floats (kind, s0, length, then the coordinates), for the scalar loop.
        self.elements2: list[tuple[float, ...]] = []
        if w.shape[1] == 2:
            for el in elems:
                flat: list[float] = [float(cast(int, el[0])), cast(float, el[1]), cast(float, el[2])]
                for part in el[3:]:
                    flat.extend(cast(list[float], part) if isinstance(part, list) else [cast(float, part)])
                self.elements2.append(tuple(flat))
        self.vertex_s_m = mids  # where each vertex's leg change happens (the fillet's middle), metres
        self.speed_limits = arcs
        #: Where the fillet path begins (the first waypoint, or behind it if the first fillet starts there), metres.
        self.start_m = np.asarray(self.point(0, 0.0)[1])

    @staticmethod
    def _fit_legs(radius_m: FloatArray, tan_h: FloatArray, length_m: FloatArray) -> FloatArray:
        """``radius_m`` shrunk until neighbouring fillets share each inner leg (the first and last legs
        are free: the path may start behind the first waypoint and goes on past the goal)."""
        r = radius_m.astype(float).copy()
        for _ in range(len(r) + 1):
            changed = False
            for j in range(1, len(r)):  # leg j + 0 between fillet j - 1 and fillet j
                need = r[j - 1] * tan_h[j - 1] + r[j] * tan_h[j]
                if need > length_m[j] * (1.0 + 1e-12):
                    scale = length_m[j] / need
                    r[j - 1] *= scale
                    r[j] *= scale
                    changed = True
            if not changed:
                break
        return r

    def point(self, e: int, s_m: float) -> tuple[int, list[float], list[float]]:
        """Element index, position and unit tangent at arc length ``s_m`` (searched forward from element ``e``)."""
        elems = self.elements
        last = len(elems) - 1
        while e < last and s_m > elems[e][1] + elems[e][2]:  # type: ignore[operator]
            e += 1
        el = elems[e]
        t = s_m - el[1]  # type: ignore[operator]
        if el[0] == 0:
            a, u = cast(list[float], el[3]), cast(list[float], el[4])
            t = max(t, 0.0)
            return e, [x + t * y for x, y in zip(a, u, strict=True)], u
        c, m, ui = cast(list[float], el[3]), cast(list[float], el[4]), cast(list[float], el[5])
        r, theta = cast(float, el[6]), cast(float, el[7])
        phi = min(max(t / r, 0.0), theta)
        cp, sp = math.cos(phi), math.sin(phi)
        return e, [x + r * (cp * y + sp * z) for x, y, z in zip(c, m, ui, strict=True)], \
            [sp * y * -1.0 + cp * z for y, z in zip(m, ui, strict=True)]

    def project(self, e: int, p: list[float]) -> tuple[int, float]:
        """The nearest point of elements ``e .. e + 2`` to ``p``: its element and arc length."""
        elems = self.elements
        best_e, best_s, best_d = e, 0.0, math.inf
        for k in range(e, min(e + 3, len(elems))):
            el = elems[k]
            s0, ln = cast(float, el[1]), cast(float, el[2])
            if el[0] == 0:
                a, u = cast(list[float], el[3]), cast(list[float], el[4])
                rel = _sub(p, a)
                t = max(_dot(rel, u), 0.0)
                if k < len(elems) - 1:
                    t = min(t, ln)
                q = [x - t * y for x, y in zip(rel, u, strict=True)]
            else:
                c, m, ui = cast(list[float], el[3]), cast(list[float], el[4]), cast(list[float], el[5])
                r, theta = cast(float, el[6]), cast(float, el[7])
                rel = _sub(p, c)
                phi = min(max(math.atan2(_dot(rel, ui), _dot(rel, m)), 0.0), theta)
                cp, sp = math.cos(phi), math.sin(phi)
                q = [x - r * (cp * y + sp * z) for x, y, z in zip(rel, m, ui, strict=True)]
                t = r * phi
            d = _dot(q, q)
            if d < best_d - 1e-9:
                best_e, best_s, best_d = k, s0 + t, d
        return best_e, best_s

    def speed_limit(self, s_m: float, cruise_m_s: float) -> float:
        """The highest speed at arc length ``s_m`` from which every fillet ahead is reached at its speed, m/s."""
        lim2 = cruise_m_s * cruise_m_s
        two_a = 2.0 * self.decel_m_s2
        for s0, s1, v2 in self.speed_limits:
            if s1 < s_m:
                continue
            ahead = s0 - s_m
            if two_a * ahead >= cruise_m_s * cruise_m_s:
                break  # this fillet and every one beyond it are out of braking range
            lim2 = min(lim2, v2 + two_a * max(ahead, 0.0))
        return math.sqrt(lim2)

    def leg(self, s_m: float) -> int:
        """The polyline leg flown at arc length ``s_m`` (a vertex is passed at its fillet's middle)."""
        k = 0
        for mid in self.vertex_s_m:
            if s_m < mid:
                break
            k += 1
        return k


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
        corridor_m: float | None = None, speed_min_m_s: float | None = None,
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
        self.corridor_m = corridor_m
        self.speed_min_m_s = speed_m_s if speed_min_m_s is None else min(speed_min_m_s, speed_m_s)
        #: Turn radius at ``speed_min_m_s``, the tightest the reference may fly, metres.
        self.min_turn_radius_m = self.speed_min_m_s**2 / turn_accel_m_s2
        self._fillet: FilletPath | None = None
        if corridor_m is not None:
            if corridor_m <= 0.0:
                raise ValueError(f"corridor_m must be > 0, got {corridor_m}")
            self._fillet = FilletPath(w, speed_m_s, self.speed_min_m_s, turn_accel_m_s2, corridor_m)
            self._elem = 0  # the fillet element of the UAV's projection (monotone over calls)

    @property
    def feasible(self) -> bool:
        """False if some vertex's corridor is too narrow for a turn at ``speed_min_m_s`` (fillet mode only;
        the legacy fly-over mode makes no such promise and reports True)."""
        return True if self._fillet is None else self._fillet.feasible

    @property
    def turn_radii_m(self) -> FloatArray:
        """Fillet radius at each interior vertex, metres (empty in the legacy fly-over mode)."""
        return np.zeros(0) if self._fillet is None else self._fillet.radius_m.copy()

    @property
    def room_radii_m(self) -> FloatArray:
        """Largest fillet radius each interior vertex's corridor and legs admit, metres (empty in legacy mode)."""
        return np.zeros(0) if self._fillet is None else self._fillet.room_radius_m.copy()

    def step(self, position_m: FloatArray, velocity_m_s: FloatArray) -> FloatArray:
        """``(H_z, 2 dim)`` references ``[p, v]`` predicted from the UAV's state (2-D or 3-D)."""
        p = [float(x) for x in np.asarray(position_m, dtype=float)]
        v = [float(x) for x in np.asarray(velocity_m_s, dtype=float)]
        dim = len(p)
        if self._fillet is not None:
            if dim == 2:
                return self._step_fillet_2d(p[0], p[1], v[0], v[1])
            return self._step_fillet(p, v)
        if dim == 2:
            return self._step_2d(p[0], p[1], v[0], v[1])
        return self._step_general(p, v)

    def _step_fillet(self, p: list[float], v: list[float]) -> FloatArray:
        """:meth:`step` in fillet mode (any dimension): the virtual UAV pursues a carrot ``CARROT_S`` ahead
        on the :class:`FilletPath` with the pure-pursuit curvature ``2 sin(eta) / distance`` (exact on an
        arc it is on), its turn rate still limited to ``turn_accel_m_s2 / speed``, its speed to the
        fillets' speed limits ahead."""
        path = self._fillet
        assert path is not None
        dim = len(p)
        e, s = path.project(self._elem, p)
        self._elem = e
        self.leg = min(max(self.leg, path.leg(s)), len(self._w) - 2)
        speed = math.sqrt(_dot(v, v))
        if speed > 1e-6:
            heading = [x / speed for x in v]
        else:
            heading = path.point(e, s)[2]
        out = np.empty((self.horizon_steps, 2 * dim))
        dt = self.dt_s
        turn = self.turn_accel_m_s2
        half = 0.5 * turn * dt
        cruise = self.speed_m_s
        for i in range(self.horizon_steps):
            target = path.speed_limit(s, cruise) if path.speed_limits else cruise
            speed += min(max(min(target, cruise) - speed, -half), half)
            look = max(CARROT_S * speed, 2.0 * speed * dt, 1.0)
            _, carrot, _ = path.point(e, s + look)
            aim = _sub(carrot, p)
            dist = math.sqrt(_dot(aim, aim))
            if dist > 1e-9:
                wdir = [x / dist for x in aim]
                eta = math.acos(min(max(_dot(heading, wdir), -1.0), 1.0))
                kappa = 2.0 * math.sin(min(eta, 0.5 * math.pi)) / dist
                heading = _rotate_towards_f(heading, wdir, min(kappa, turn / max(speed * speed, 1e-6)) * speed * dt)
            vel = [speed * x for x in heading]
            if dim == 3 and not -self.descent_max_m_s <= vel[2] <= self.climb_max_m_s:
                vel, heading = _clip_climb(vel, speed, self.climb_max_m_s, self.descent_max_m_s)
            p = [a + b * dt for a, b in zip(p, vel, strict=True)]
            e, s = path.project(e, p)
            out[i, :dim] = p
            out[i, dim:] = vel
        return out

    def _step_fillet_2d(self, px: float, py: float, vx: float, vy: float) -> FloatArray:
        """:meth:`_step_fillet` in the plane, on scalars: the same arithmetic in the same order (tested
        bit-identical against it), without the per-call cost of the vector helpers."""
        path = self._fillet
        assert path is not None
        elems = path.elements2
        last = len(elems) - 1
        acos, sqrt, sin, cos, atan2 = math.acos, math.sqrt, math.sin, math.cos, math.atan2

        def project(e: int, x: float, y: float) -> tuple[int, float]:
            best_e, best_s, best_d = e, 0.0, math.inf
            for k in range(e, min(e + 3, last + 1)):
                el = elems[k]
                if el[0] == 0.0:
                    rx, ry = x - el[3], y - el[4]
                    t = rx * el[5] + ry * el[6]
                    if t < 0.0:
                        t = 0.0
                    elif k < last and t > el[2]:
                        t = el[2]
                    qx, qy = rx - t * el[5], ry - t * el[6]
                else:
                    rx, ry = x - el[3], y - el[4]
                    mx, my, ux, uy, r = el[5], el[6], el[7], el[8], el[9]
                    phi = atan2(rx * ux + ry * uy, rx * mx + ry * my)
                    phi = 0.0 if phi < 0.0 else (el[10] if phi > el[10] else phi)
                    cp, sp = cos(phi), sin(phi)
                    qx, qy = rx - r * (cp * mx + sp * ux), ry - r * (cp * my + sp * uy)
                    t = r * phi
                d = qx * qx + qy * qy
                if d < best_d - 1e-9:
                    best_e, best_s, best_d = k, el[1] + t, d
            return best_e, best_s

        def point(e: int, s_m: float) -> tuple[float, float]:
            while e < last and s_m > elems[e][1] + elems[e][2]:
                e += 1
            el = elems[e]
            t = s_m - el[1]
            if el[0] == 0.0:
                t = max(t, 0.0)
                return el[3] + t * el[5], el[4] + t * el[6]
            r = el[9]
            phi = min(max(t / r, 0.0), el[10])
            cp, sp = cos(phi), sin(phi)
            return el[3] + r * (cp * el[5] + sp * el[7]), el[4] + r * (cp * el[6] + sp * el[8])

        e, s = project(self._elem, px, py)
        self._elem = e
        self.leg = min(max(self.leg, path.leg(s)), len(self._w) - 2)
        speed = sqrt(vx * vx + vy * vy)
        if speed > 1e-6:
            hx, hy = vx / speed, vy / speed
        else:
            hx, hy = path.point(e, s)[2]
        out = np.empty((self.horizon_steps, 4))
        dt = self.dt_s
        turn = self.turn_accel_m_s2
        half = 0.5 * turn * dt
        cruise = self.speed_m_s
        limited = bool(path.speed_limits)
        half_pi = 0.5 * math.pi
        for i in range(self.horizon_steps):
            target = path.speed_limit(s, cruise) if limited else cruise
            dv = (target if target < cruise else cruise) - speed
            speed += -half if dv < -half else (half if dv > half else dv)
            look = max(CARROT_S * speed, 2.0 * speed * dt, 1.0)
            cx, cy = point(e, s + look)
            aimx, aimy = cx - px, cy - py
            dist = sqrt(aimx * aimx + aimy * aimy)
            if dist > 1e-9:
                wx, wy = aimx / dist, aimy / dist
                c = hx * wx + hy * wy
                c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
                eta = acos(c)
                kappa = 2.0 * sin(min(eta, half_pi)) / dist
                max_angle = min(kappa, turn / max(speed * speed, 1e-6)) * speed * dt
                if eta <= max_angle:
                    hx, hy = wx, wy
                else:
                    qx, qy = wx - c * hx, wy - c * hy
                    n = sqrt(qx * qx + qy * qy)
                    if n < 1e-12:
                        qx, qy = -hy, hx
                        n = sqrt(qx * qx + qy * qy) or 1.0
                    qx, qy = qx / n, qy / n
                    cs, sn = cos(max_angle), sin(max_angle)
                    hx, hy = cs * hx + sn * qx, cs * hy + sn * qy
            velx, vely = speed * hx, speed * hy
            px, py = px + velx * dt, py + vely * dt
            e, s = project(e, px, py)
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = px, py, velx, vely
        return out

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
            # the virtual UAV keeps the climb/descent limits too (so the MPC is not asked for more)
            if dim == 3 and not -self.descent_max_m_s <= vel[2] <= self.climb_max_m_s:
                vel, heading = _clip_climb(vel, speed, self.climb_max_m_s, self.descent_max_m_s)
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

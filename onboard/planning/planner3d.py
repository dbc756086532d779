"""Plane-of-motion 3-D planner among cuboids (paper Section IV-D, Fig. 14).

The paper plans in 3-D by reducing to the 2-D danger-mode planner (Section
III-B) in a *plane of motion*: first the vertical plane containing the UAV and
the target; when the UAV reaches a waypoint, the plane "that contains both the
UAV and the target and is perpendicular to the face", chosen when it is
"shorter for the UAV to fly around the obstacle than to go over it".  The path
is shortest within each plane; waypoints are regenerated every time the UAV
reaches the previous one (to lower the computation).

Implementation
--------------
A :class:`MotionPlane` is a plane through the UAV position ``P`` and the
target ``T`` with an orthonormal in-plane basis ``(e1, e2)``.  Every buffered
cuboid that the plane cuts deeper than :data:`~onboard.geometry.planar.INTERIOR_TOL_M`
is intersected with it (a convex polygon of 3-6 vertices, in plane
coordinates); the ground and the ceiling are large slabs intersected the same
way, so they are limits of the 2-D problem.  The existing 2-D planner
(:func:`onboard.planning.planners.plan`, default ``"gnn"``) gives the shortest path in
the plane, which is mapped back to 3-D and re-checked against all buffered
cuboids and the limits in 3-D.

* ``vertical``: the plane through ``P`` and ``T`` containing the z axis
  (coordinates ``s`` along the horizontal direction ``P -> T``, ``z`` up) --
  the way *over*.
* ``beside``: the plane through ``P`` and ``T`` containing the horizontal
  direction perpendicular to ``P -> T`` -- perpendicular to the vertical plane
  and to the obstacles' side faces; at equal altitudes it is the horizontal
  plane at the current altitude -- the way *around*.
* ``pencil``: any plane of the pencil through the line ``P T``, rotated by an
  angle from the vertical one (0 = vertical, pi/2 = beside).

Variants (:class:`Planner3dSettings.variant`):

``"paper"``
    First plan in the vertical plane only (the beside plane if the vertical
    one has no path); after each reached waypoint, the shorter of the
    vertical and the beside plane.  Greedy: only the first leg is flown.
``"improved"``
    At every re-plan, ``n_planes`` planes of the pencil (always including the
    vertical and the beside one) and the remainder of the previous plan
    ("kept"); the shortest wins.  Keeping the previous plan as a candidate
    makes the predicted total length non-increasing from one waypoint to the
    next, so the flown path is never longer than the best single-plane path
    from the start (property-tested).

All results are statuses, never exceptions, for blocked or unreachable
points.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from onboard.errors import ConfigError, GeometryError, PlanningError
from onboard.geometry.cuboids import AltitudeLimits, BoxSet, Cuboid, PointStatus, buffer_cuboid
from onboard.geometry.planar import INTERIOR_TOL_M, ConvexPolygon, convex_hull
from onboard.planning.planners import PLANNERS, plan
from onboard.planning.visibility import StaticGraph

__all__ = [
    "VARIANTS",
    "Plan3dStatus",
    "Planner3dSettings",
    "MotionPlane",
    "vertical_plane",
    "pencil_plane",
    "beside_plane",
    "section_polygons",
    "PlanePath",
    "plan_in_plane",
    "Plan3dStep",
    "PlaneOfMotionPlanner",
    "Plan3dResult",
    "plan3d",
    "path_length_m",
]

_log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: Planner variants accepted by :class:`Planner3dSettings`.
VARIANTS: tuple[str, ...] = ("paper", "improved")

#: Consecutive waypoints closer than this (m) are merged.
_SAME_POINT_M: float = 1e-9
#: A new plan must be shorter than the kept one by this much (m) to replace it.
_KEEP_MARGIN_M: float = 1e-7


class Plan3dStatus(enum.StrEnum):
    """Outcome of a 3-D planning call."""

    #: A path was found; ``waypoints_m`` runs from the UAV to the target.
    OK = "ok"
    #: No plane tried has a path (the 3-D problem may still have one).
    NO_PATH = "no_path"
    #: The UAV is inside a buffered cuboid.
    START_BLOCKED = "start_blocked"
    #: The target is inside a buffered cuboid.
    TARGET_BLOCKED = "target_blocked"
    #: The UAV or the target is below the ground.
    BELOW_GROUND = "below_ground"
    #: The UAV or the target is above the ceiling.
    ABOVE_CEILING = "above_ceiling"
    #: :func:`plan3d` re-planned ``max_replans`` times without reaching the target.
    REPLAN_LIMIT = "replan_limit"


@dataclass(frozen=True)
class Planner3dSettings:
    """Settings of the plane-of-motion planner.

    Attributes
    ----------
    variant:
        ``"paper"`` (vertical plane first, then the shorter of vertical /
        beside at each waypoint) or ``"improved"`` (pencil of planes plus the
        kept previous plan).
    planner2d:
        The 2-D planner used in each plane (:data:`onboard.planning.planners.PLANNERS`).
    n_planes:
        ``"improved"`` only: planes of the pencil through the UAV-target line,
        at angles ``k pi / n_planes`` from the vertical (even, >= 2, so the
        beside plane ``pi/2`` is included).
    max_replans:
        :func:`plan3d`: waypoint regenerations before giving up (``replan_limit``).
    limit_margin_m:
        How far (m) the ground / ceiling slabs extend beyond the cuboids and
        endpoints in each plane; a 2-D path leaving that region is rejected
        by the 3-D check.
    """

    variant: str = "paper"
    planner2d: str = "gnn"
    n_planes: int = 8
    max_replans: int = 200
    limit_margin_m: float = 2000.0

    def __post_init__(self) -> None:
        src = "planner3d settings"
        if self.variant not in VARIANTS:
            raise ConfigError(src, "Planner3dSettings.variant", f"expected one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if self.planner2d not in PLANNERS:
            raise ConfigError(
                src, "Planner3dSettings.planner2d", f"expected one of {', '.join(PLANNERS)}, got {self.planner2d!r}"
            )
        for name, low in (("n_planes", 2), ("max_replans", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ConfigError(src, f"Planner3dSettings.{name}", f"must be an integer >= {low}, got {v!r}")
        if self.n_planes % 2:
            raise ConfigError(
                src, "Planner3dSettings.n_planes", f"must be even (to include the beside plane), got {self.n_planes}"
            )
        m = self.limit_margin_m
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) or m <= 0:
            raise ConfigError(src, "Planner3dSettings.limit_margin_m", f"must be a finite number > 0, got {m!r}")


# --------------------------------------------------------------------------- planes
@dataclass(frozen=True, eq=False)
class MotionPlane:
    """A plane of motion with an orthonormal in-plane basis.

    A point ``(a, b)`` in plane coordinates is ``origin_m + a e1 + b e2``.

    Attributes
    ----------
    kind:
        ``"vertical"``, ``"beside"`` or ``"pencil"``.
    angle_rad:
        Rotation about the UAV-target line from the vertical plane, radians.
    origin_m:
        ``(3,)`` origin, metres.
    e1, e2:
        ``(3,)`` unit in-plane axes (orthogonal).
    """

    kind: str
    angle_rad: float
    origin_m: FloatArray
    e1: FloatArray
    e2: FloatArray

    @property
    def normal(self) -> FloatArray:
        """``(3,)`` unit normal ``e1 x e2``."""
        return np.cross(self.e1, self.e2)

    @property
    def label(self) -> str:
        """Short name, e.g. ``"vertical"``, ``"beside"``, ``"pencil-45deg"``."""
        if self.kind == "pencil":
            return f"pencil-{math.degrees(self.angle_rad):.0f}deg"
        return self.kind

    def to_plane(self, points_m: ArrayLike) -> FloatArray:
        """``(k, 2)`` plane coordinates of ``(k, 3)`` points (projected onto the plane), metres."""
        d = np.asarray(points_m, dtype=np.float64).reshape(-1, 3) - self.origin_m
        return np.column_stack((d @ self.e1, d @ self.e2))

    def to_world(self, coords_m: ArrayLike) -> FloatArray:
        """``(k, 3)`` world points of ``(k, 2)`` plane coordinates, metres."""
        c = np.asarray(coords_m, dtype=np.float64).reshape(-1, 2)
        return self.origin_m + c[:, :1] * self.e1 + c[:, 1:] * self.e2


def _horizontal_direction(p: FloatArray, t: FloatArray) -> FloatArray:
    d = np.array([t[0] - p[0], t[1] - p[1], 0.0])
    n = math.hypot(d[0], d[1])
    if n <= _SAME_POINT_M:
        return np.array([1.0, 0.0, 0.0])
    return d / n


def vertical_plane(position_m: ArrayLike, target_m: ArrayLike) -> MotionPlane:
    """The vertical plane through the UAV and the target.

    Coordinates: ``s`` along the horizontal direction UAV -> target (from the
    UAV's ground point) and ``z`` (altitude, up).  If the target is straight
    above or below the UAV, the plane contains the x axis.
    """
    p = np.asarray(position_m, dtype=np.float64).reshape(3)
    t = np.asarray(target_m, dtype=np.float64).reshape(3)
    u = _horizontal_direction(p, t)
    return MotionPlane("vertical", 0.0, np.array([p[0], p[1], 0.0]), u, np.array([0.0, 0.0, 1.0]))


def pencil_plane(position_m: ArrayLike, target_m: ArrayLike, angle_rad: float) -> MotionPlane:
    """Plane through the UAV-target line, rotated by ``angle_rad`` from the vertical one.

    ``e1`` is the unit vector UAV -> target, ``e2 = cos(angle) v + sin(angle) w``
    with ``v`` the upward direction in the vertical plane (perpendicular to
    ``e1``) and ``w`` the horizontal unit vector perpendicular to it.  Angle 0
    is the vertical plane (in these coordinates), ``pi/2`` the beside plane.
    """
    p = np.asarray(position_m, dtype=np.float64).reshape(3)
    t = np.asarray(target_m, dtype=np.float64).reshape(3)
    d = t - p
    n = float(np.linalg.norm(d))
    e1 = d / n if n > _SAME_POINT_M else np.array([1.0, 0.0, 0.0])
    z = np.array([0.0, 0.0, 1.0])
    v = z - (z @ e1) * e1
    if np.linalg.norm(v) <= 1e-12:  # UAV-target line vertical
        v = np.array([1.0, 0.0, 0.0])
    v /= np.linalg.norm(v)
    w = np.cross(e1, v)
    w /= np.linalg.norm(w)
    e2 = math.cos(angle_rad) * v + math.sin(angle_rad) * w
    e2 -= (e2 @ e1) * e1
    e2 /= np.linalg.norm(e2)
    kind = "beside" if abs(angle_rad - math.pi / 2) < 1e-12 else ("vertical" if angle_rad == 0.0 else "pencil")
    return MotionPlane(kind, float(angle_rad), p.copy(), e1, e2)


def beside_plane(position_m: ArrayLike, target_m: ArrayLike) -> MotionPlane:
    """The plane through the UAV and the target perpendicular to the vertical plane (the way around)."""
    return pencil_plane(position_m, target_m, math.pi / 2)


_CORNER_BITS = np.array([[(k >> a) & 1 for a in range(3)] for k in range(8)], dtype=bool)
_EDGES = np.array([(k, k | (1 << a)) for k in range(8) for a in range(3) if not (k >> a) & 1], dtype=np.int64)


def _box_corners(lo: FloatArray, hi: FloatArray) -> FloatArray:
    """``(n, 8, 3)`` corners of ``n`` boxes."""
    return np.where(_CORNER_BITS[None], hi[:, None, :], lo[:, None, :])


def _section(plane: MotionPlane, corners: FloatArray, f: FloatArray) -> ConvexPolygon | None:
    """Polygon (plane coordinates) where the plane cuts one box (corners ``(8, 3)``, signed distances ``f``)."""
    pts = [corners[np.abs(f) <= 1e-12]]
    fi, fj = f[_EDGES[:, 0]], f[_EDGES[:, 1]]
    cross = fi * fj < 0
    if cross.any():
        e = _EDGES[cross]
        lam = (fi[cross] / (fi[cross] - fj[cross]))[:, None]
        pts.append(corners[e[:, 0]] + lam * (corners[e[:, 1]] - corners[e[:, 0]]))
    allpts = np.concatenate(pts)
    try:
        return convex_hull(plane.to_plane(allpts))
    except GeometryError:
        _log.debug("section_polygons: degenerate section skipped (%d points)", len(allpts))
        return None


def section_polygons(
    plane: MotionPlane,
    boxes: BoxSet,
    extra_points_m: ArrayLike | None = None,
    limit_margin_m: float = 2000.0,
) -> list[ConvexPolygon]:
    """Intersect the buffered cuboids and the altitude limits with a plane.

    Parameters
    ----------
    plane:
        The plane of motion.
    boxes:
        Buffered cuboids and limits.
    extra_points_m:
        ``(k, 3)`` points (UAV, target) that the ground / ceiling slabs must
        extend beyond, metres.
    limit_margin_m:
        Extent of the ground and ceiling slabs beyond the cuboids and the
        extra points, metres.

    Returns
    -------
    list[ConvexPolygon]
        Sections (plane coordinates, metres) of the cuboids the plane cuts
        deeper than :data:`~onboard.geometry.planar.INTERIOR_TOL_M`, in cuboid order,
        then the ground section and the ceiling section if the plane cuts them.
        A plane that only touches a cuboid (along a face or an edge) does not
        give a section: moving in it never enters the cuboid.
    """
    lo, hi = boxes.lo_m, boxes.hi_m
    pts = [lo, hi]
    if extra_points_m is not None:
        pts.append(np.asarray(extra_points_m, dtype=np.float64).reshape(-1, 3))
    allp = np.concatenate(pts) if any(len(p) for p in pts) else np.zeros((1, 3))
    bb_lo = allp.min(axis=0) - limit_margin_m
    bb_hi = allp.max(axis=0) + limit_margin_m
    g = boxes.limits.ground_z_m
    slabs_lo = [np.array([bb_lo[0], bb_lo[1], min(bb_lo[2], g - limit_margin_m)])]
    slabs_hi = [np.array([bb_hi[0], bb_hi[1], g])]
    c = boxes.limits.ceiling_z_m
    if c is not None:
        slabs_lo.append(np.array([bb_lo[0], bb_lo[1], c]))
        slabs_hi.append(np.array([bb_hi[0], bb_hi[1], max(bb_hi[2], c + limit_margin_m)]))
    all_lo = np.concatenate([lo, np.array(slabs_lo)])
    all_hi = np.concatenate([hi, np.array(slabs_hi)])
    corners = _box_corners(all_lo, all_hi)
    f = (corners - plane.origin_m) @ plane.normal
    cut = (f.max(axis=1) > INTERIOR_TOL_M) & (f.min(axis=1) < -INTERIOR_TOL_M)
    out: list[ConvexPolygon] = []
    for i in np.flatnonzero(cut):
        poly = _section(plane, corners[i], f[i])
        if poly is not None:
            out.append(poly)
    return out


def path_length_m(waypoints_m: ArrayLike) -> float:
    """Length of a ``(k, 3)`` polyline, metres (0 for fewer than two points)."""
    w = np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 3)
    if len(w) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())


def _dedupe(w: FloatArray) -> FloatArray:
    keep = [0]
    for i in range(1, len(w)):
        if np.linalg.norm(w[i] - w[keep[-1]]) > _SAME_POINT_M:
            keep.append(i)
    if len(keep) == 1 and len(w) > 1:
        keep.append(len(w) - 1)
    return w[keep]


@dataclass(frozen=True, eq=False)
class PlanePath:
    """Shortest path within one plane of motion.

    Attributes
    ----------
    plane:
        The plane.
    status:
        The 2-D planner's status (``"ok"``, ``"no_path"``, ...), or
        ``"blocked_3d"`` if the in-plane path failed the 3-D check (it left
        the region covered by the ground slab).
    waypoints_m:
        ``(k, 3)`` path from the UAV to the target, metres; ``(0, 3)`` on failure.
    length_m:
        Its length, metres (``inf`` on failure).
    n_polygons:
        Number of sections (cuboids and limits) in the plane.
    """

    plane: MotionPlane
    status: str
    waypoints_m: FloatArray
    length_m: float
    n_polygons: int = 0

    @property
    def ok(self) -> bool:
        """True if a path was found."""
        return self.status == "ok"


def plan_in_plane(
    plane: MotionPlane,
    position_m: ArrayLike,
    target_m: ArrayLike,
    boxes: BoxSet,
    planner2d: str = "gnn",
    limit_margin_m: float = 2000.0,
) -> PlanePath:
    """Shortest path in one plane with the 2-D planner, re-checked in 3-D.

    Parameters
    ----------
    plane:
        Plane of motion; must contain both points.
    position_m, target_m:
        ``(3,)`` UAV position and target, metres.
    boxes:
        Buffered cuboids and limits.
    planner2d:
        2-D planner name.
    limit_margin_m:
        See :func:`section_polygons`.

    Returns
    -------
    PlanePath
        The in-plane path (3-D coordinates) or a failure status.
    """
    p = np.asarray(position_m, dtype=np.float64).reshape(3)
    t = np.asarray(target_m, dtype=np.float64).reshape(3)
    polys = section_polygons(plane, boxes, np.array([p, t]), limit_margin_m)
    graph = StaticGraph.build(polys)
    s2, t2 = plane.to_plane(np.array([p, t]))
    res = plan(graph, s2, t2, planner=planner2d)
    if not res.ok:
        return PlanePath(plane, str(res.status), np.zeros((0, 3)), math.inf, len(polys))
    w = plane.to_world(res.waypoints_m)
    w[0], w[-1] = p, t
    w = _dedupe(w)
    if not boxes.path_clear(w):
        _log.info("plan_in_plane: %s path rejected by the 3-D check", plane.label)
        return PlanePath(plane, "blocked_3d", np.zeros((0, 3)), math.inf, len(polys))
    return PlanePath(plane, "ok", w, path_length_m(w), len(polys))


# --------------------------------------------------------------------------- planner
@dataclass(frozen=True, eq=False)
class Plan3dStep:
    """One (re-)plan of :class:`PlaneOfMotionPlanner`.

    Attributes
    ----------
    status:
        :class:`Plan3dStatus`.
    waypoints_m:
        ``(k, 3)`` path from the given position to the target, metres
        (``(0, 3)`` on failure).  Fly to ``waypoints_m[1]`` and call
        :meth:`PlaneOfMotionPlanner.next_waypoints` again when it is reached.
    length_m:
        Its length, metres (``inf`` on failure).
    plane_kind:
        Label of the chosen plane (``"vertical"``, ``"beside"``,
        ``"pencil-45deg"``) or ``"kept"`` (improved variant: the rest of the
        previous plan); ``""`` on failure.
    candidates:
        Every plane tried, with its path.
    detail:
        Human-readable reason on failure.
    """

    status: Plan3dStatus
    waypoints_m: FloatArray
    length_m: float
    plane_kind: str
    candidates: tuple[PlanePath, ...] = field(default=())
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True if a path was found."""
        return self.status is Plan3dStatus.OK

    @property
    def next_waypoint_m(self) -> FloatArray | None:
        """``(3,)`` the waypoint to fly to next (the target when it is visible); None on failure."""
        if not self.ok:
            return None
        wp: FloatArray = self.waypoints_m[min(1, len(self.waypoints_m) - 1)]
        return wp


def _point_status(boxes: BoxSet, point: FloatArray, which: str) -> tuple[Plan3dStatus, str] | None:
    st, idx = boxes.classify(point)
    if st is PointStatus.FREE:
        return None
    where = f"{which} {np.round(point, 3).tolist()} m"
    if st is PointStatus.BELOW_GROUND:
        return Plan3dStatus.BELOW_GROUND, f"{where} is below the ground (z = {boxes.limits.ground_z_m:g} m)"
    if st is PointStatus.ABOVE_CEILING:
        return Plan3dStatus.ABOVE_CEILING, f"{where} is above the ceiling (z = {boxes.limits.ceiling_z_m:g} m)"
    status = Plan3dStatus.START_BLOCKED if which == "UAV" else Plan3dStatus.TARGET_BLOCKED
    return status, f"{where} is inside buffered cuboid obstacles[{idx}]"


def _as_point3(x: ArrayLike, what: str) -> FloatArray:
    p = np.asarray(x, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise GeometryError(f"{what}: expected a finite (3,) point (x east, y north, z up, m), got {np.asarray(x).tolist()!r}")
    return p.copy()


class PlaneOfMotionPlanner:
    """Stateful plane-of-motion planner for a closed loop (one UAV, one target).

    Parameters
    ----------
    buffered:
        Buffered cuboids (see :func:`onboard.geometry.cuboids.buffer_cuboid`), or a
        prepared :class:`~onboard.geometry.cuboids.BoxSet` (then ``limits`` is ignored).
    target_m:
        ``(3,)`` target (x east, y north, z up), metres.
    limits:
        Ground and optional ceiling (default ground at z = 0).
    settings:
        :class:`Planner3dSettings` (variant, 2-D planner, ...).

    Notes
    -----
    Lifecycle: call :meth:`next_waypoints` with the UAV position at the
    start and whenever the UAV reaches the previous step's
    ``next_waypoint_m``; fly the returned path's first leg.  The paper
    variant uses the vertical plane on the first call and the shorter of
    vertical / beside afterwards; the improved variant tries the pencil of
    planes and the remainder of the previous plan every time.  :meth:`reset`
    forgets the history (e.g. after a pop-up obstacle changed the map: build
    a new planner).

    Raises
    ------
    GeometryError
        If ``target_m`` is not a finite (3,) point.
    """

    def __init__(
        self,
        buffered: Sequence[Cuboid] | BoxSet,
        target_m: ArrayLike,
        limits: AltitudeLimits | None = None,
        settings: Planner3dSettings | None = None,
    ) -> None:
        self.boxes: BoxSet = buffered if isinstance(buffered, BoxSet) else BoxSet(buffered, limits)
        self.target_m: FloatArray = _as_point3(target_m, "PlaneOfMotionPlanner target_m")
        self.settings: Planner3dSettings = settings if settings is not None else Planner3dSettings()
        self._target_problem = _point_status(self.boxes, self.target_m, "target")
        self._calls = 0
        self._path: FloatArray | None = None

    def reset(self) -> None:
        """Forget previous plans (the next call is a first plan again)."""
        self._calls = 0
        self._path = None

    @property
    def n_plans(self) -> int:
        """Number of successful plans since construction or :meth:`reset`."""
        return self._calls

    def _planes(self, p: FloatArray, first: bool) -> list[list[MotionPlane]]:
        """Candidate planes as tiers: a later tier is tried only if no earlier one has a path."""
        t = self.target_m
        if self.settings.variant == "paper":
            if first:
                return [[vertical_plane(p, t)], [beside_plane(p, t)]]
            return [[vertical_plane(p, t), beside_plane(p, t)]]
        n = self.settings.n_planes
        planes = [vertical_plane(p, t)]
        planes += [pencil_plane(p, t, k * math.pi / n) for k in range(1, n)]
        return [planes]

    def next_waypoints(self, position_m: ArrayLike) -> Plan3dStep:
        """(Re-)plan from the UAV position to the target.

        Parameters
        ----------
        position_m:
            ``(3,)`` UAV position (x east, y north, z up), metres.

        Returns
        -------
        Plan3dStep
            ``status`` ``"ok"`` with the path, or why not (blocked or
            below-ground points are statuses).

        Raises
        ------
        GeometryError
            If ``position_m`` is not a finite (3,) point.
        PlanningError
            (a bug) if a returned path fails the 3-D obstacle check.
        """
        p = _as_point3(position_m, "next_waypoints position_m")
        problem = _point_status(self.boxes, p, "UAV") or self._target_problem
        if problem is not None:
            return Plan3dStep(problem[0], np.zeros((0, 3)), math.inf, "", (), problem[1])
        t = self.target_m
        if np.linalg.norm(t - p) <= _SAME_POINT_M:
            self._calls += 1
            self._path = np.array([p, t])
            return Plan3dStep(Plan3dStatus.OK, self._path.copy(), 0.0, "vertical")
        s = self.settings
        tried: list[PlanePath] = []
        best: PlanePath | None = None
        for tier in self._planes(p, first=self._calls == 0):
            for plane in tier:
                pp = plan_in_plane(plane, p, t, self.boxes, s.planner2d, s.limit_margin_m)
                tried.append(pp)
                if pp.ok and (best is None or pp.length_m < best.length_m - 1e-9):
                    best = pp
            if best is not None:
                break
        kept: FloatArray | None = None
        if s.variant == "improved" and self._path is not None and len(self._path) > 2:
            cand = _dedupe(np.concatenate([p[None], self._path[2:]]))
            if self.boxes.path_clear(cand):
                kept = cand
        if kept is not None and (best is None or path_length_m(kept) <= best.length_m + _KEEP_MARGIN_M):
            path, kind = kept, "kept"
        elif best is not None:
            path, kind = best.waypoints_m, best.plane.label
        else:
            details = ", ".join(f"{pp.plane.label}: {pp.status}" for pp in tried)
            return Plan3dStep(
                Plan3dStatus.NO_PATH, np.zeros((0, 3)), math.inf, "", tuple(tried), f"no plane has a path ({details})"
            )
        if not self.boxes.path_clear(path):
            raise PlanningError("PlaneOfMotionPlanner: chosen path fails the 3-D obstacle check (bug)")
        self._calls += 1
        self._path = path.copy()
        _log.debug("plan %d: %s, %d waypoints, %.1f m", self._calls, kind, len(path), path_length_m(path))
        return Plan3dStep(Plan3dStatus.OK, path.copy(), path_length_m(path), kind, tuple(tried))


@dataclass(frozen=True, eq=False)
class Plan3dResult:
    """Result of :func:`plan3d` (the waypoint-by-waypoint regeneration simulated).

    Attributes
    ----------
    status:
        :class:`Plan3dStatus`.
    waypoints_m:
        ``(k, 3)`` flown waypoints from start to target inclusive, metres
        (``(0, 3)`` on failure).
    length_m:
        Path length, metres (``inf`` on failure).
    planes_used:
        Plane label of each re-plan (one per flown leg).
    variant:
        ``"paper"`` or ``"improved"``.
    predicted_m:
        Predicted total (flown so far + planned remainder) at each re-plan, metres.
    detail:
        Human-readable reason on failure.
    """

    status: Plan3dStatus
    waypoints_m: FloatArray
    length_m: float
    planes_used: tuple[str, ...]
    variant: str
    predicted_m: tuple[float, ...] = ()
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True if a path was found."""
        return self.status is Plan3dStatus.OK

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for ``uavf plan``: ``{"status", "waypoints_m": [[x, y, z], ...], "length_m", ...}``.

        ``length_m`` is ``None`` without a path (JSON has no infinity).
        """
        return {
            "status": str(self.status),
            "variant": self.variant,
            "waypoints_m": [[float(x), float(y), float(z)] for x, y, z in self.waypoints_m],
            "length_m": float(self.length_m) if math.isfinite(self.length_m) else None,
            "planes_used": list(self.planes_used),
            "detail": self.detail,
        }


def plan3d(
    start_m: ArrayLike,
    target_m: ArrayLike,
    cuboids: Sequence[Cuboid] | BoxSet,
    limits: AltitudeLimits | None = None,
    settings: Planner3dSettings | None = None,
    *,
    variant: str | None = None,
    buffer_m: float = 0.0,
) -> Plan3dResult:
    """One-shot plane-of-motion plan: simulate the regeneration after each reached waypoint.

    Parameters
    ----------
    start_m, target_m:
        ``(3,)`` start and target (x east, y north, z up), metres.
    cuboids:
        Buffered cuboids (or raw ones with ``buffer_m > 0``), or a
        :class:`~onboard.geometry.cuboids.BoxSet`.
    limits:
        Ground and optional ceiling (default ground at z = 0).
    settings:
        Planner settings (default :class:`Planner3dSettings`).
    variant:
        Shortcut overriding ``settings.variant`` (``"paper"`` / ``"improved"``).
    buffer_m:
        Buffer added to every cuboid first, metres (default 0: already buffered).

    Returns
    -------
    Plan3dResult
        The flown polyline, or a failure status.
    """
    s = settings if settings is not None else Planner3dSettings()
    if variant is not None:
        s = Planner3dSettings(variant, s.planner2d, s.n_planes, s.max_replans, s.limit_margin_m)
    if buffer_m and not isinstance(cuboids, BoxSet):
        cuboids = [buffer_cuboid(c, buffer_m) for c in cuboids]
    planner = PlaneOfMotionPlanner(cuboids, target_m, limits, s)
    p = _as_point3(start_m, "plan3d start_m")
    t = planner.target_m
    pts = [p]
    planes: list[str] = []
    predicted: list[float] = []
    flown = 0.0
    for _ in range(s.max_replans):
        step = planner.next_waypoints(p)
        if not step.ok:
            return Plan3dResult(step.status, np.zeros((0, 3)), math.inf, tuple(planes), s.variant, tuple(predicted), step.detail)
        planes.append(step.plane_kind)
        predicted.append(flown + step.length_m)
        nxt = step.waypoints_m[1] if len(step.waypoints_m) > 1 else t
        flown += float(np.linalg.norm(nxt - p))
        pts.append(nxt)
        p = nxt
        if len(step.waypoints_m) <= 2:
            w = np.array(pts)
            w[-1] = t
            if not planner.boxes.path_clear(w):
                raise PlanningError("plan3d: flown path fails the 3-D obstacle check (bug)")
            return Plan3dResult(Plan3dStatus.OK, w, path_length_m(w), tuple(planes), s.variant, tuple(predicted))
    return Plan3dResult(
        Plan3dStatus.REPLAN_LIMIT,
        np.zeros((0, 3)),
        math.inf,
        tuple(planes),
        s.variant,
        tuple(predicted),
        f"target not reached after {s.max_replans} re-plans",
    )

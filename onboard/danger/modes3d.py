"""Dual-mode logic in 3-D with cuboid obstacles (paper Section IV-D, Fig. 14-15).

The same switching as :mod:`onboard.danger.modes` (a formation breaks and regroups
together, hysteresis on the way back), with the paper's 3-D upper layer: each
UAV plans with the plane-of-motion planner (:mod:`onboard.planning.planner3d`) and, as
the paper does to save computation, regenerates its waypoints only when it
reaches the next one.  UAV ``i`` plans on cuboids grown by its own lane margin
(as in 2-D).  The references the MPC tracks are the curvature-limited fly-over
guidance of :class:`onboard.danger.avoidance.GuidanceReference`, in 3-D.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.danger.avoidance import DangerSettings, GuidanceReference, Mode
from onboard.danger.modes import PlanEvent, deconflict, lane_margin_m
from onboard.geometry.cuboids import AltitudeLimits, BoxSet, Cuboid, buffer_cuboid, point_in_interior_3d, segments_blocked_3d
from onboard.planning.planner3d import PlaneOfMotionPlanner, Planner3dSettings

__all__ = ["CuboidMap", "build_cuboid_map", "ModeManager3d", "box_distance_m", "box_halfplanes", "goal_past_boxes"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CuboidMap:
    """The obstacles in the widths the 3-D logic uses (ground-station work).

    Attributes
    ----------
    obstacles:
        Raw cuboids (the space configuration matrix).
    keep_out_lo, keep_out_hi:
        ``(K, 3)`` corners of the cuboids buffered by ``buffer_m``: never entered.
    zone:
        Buffered by ``buffer_m + path_margin_m + corridor_half_width_m``: the danger-zone test.
    lanes:
        Per UAV, the cuboids grown by its lane margin (prepared :class:`BoxSet`).
    """

    obstacles: tuple[Cuboid, ...]
    keep_out_lo: FloatArray
    keep_out_hi: FloatArray
    zone: tuple[Cuboid, ...]
    lanes: tuple[BoxSet, ...]
    lane_cuboids: tuple[tuple[Cuboid, ...], ...]
    version: int = 0


def build_cuboid_map(
    obstacles: Sequence[Cuboid], settings: DangerSettings, buffer_m: float, n_lanes: int, limits: AltitudeLimits
) -> CuboidMap:
    """Buffer the cuboids and prepare every lane's obstacle set."""
    obs = tuple(obstacles)
    keep = [buffer_cuboid(c, buffer_m) for c in obs]
    lo = np.array([c.lo_m for c in keep]).reshape(-1, 3)
    hi = np.array([c.hi_m for c in keep]).reshape(-1, 3)
    zone = tuple(buffer_cuboid(c, buffer_m + settings.path_margin_m + settings.corridor_half_width_m) for c in obs)
    lane_cubs = tuple(tuple(buffer_cuboid(c, buffer_m + lane_margin_m(settings, i)) for c in obs) for i in range(n_lanes))
    lanes = tuple(BoxSet(c, limits) for c in lane_cubs)
    return CuboidMap(obs, lo, hi, zone, lanes, lane_cubs)


def box_distance_m(point_m: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Distance from a point to each box ``(K,)`` (0 inside)."""
    d = np.maximum(np.maximum(lo - point_m, point_m - hi), 0.0)
    dist: FloatArray = np.linalg.norm(d, axis=1)
    return dist


def box_halfplanes(
    points_m: FloatArray, lo: FloatArray, hi: FloatArray, range_m: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """For each point, the face plane of its nearest box that it lies outside (MPC constraints).

    Returns ``(normals (H, 3), offsets (H,), active (H,))`` with
    ``normals[i] . p >= offsets[i]`` meaning outside that box.
    """
    h = points_m.shape[0]
    normals = np.zeros((h, 3))
    offsets = np.zeros(h)
    active = np.zeros(h, dtype=bool)
    if lo.shape[0] == 0:
        return normals, offsets, active
    # margins[i, k, f]: how far point i lies outside face f of box k (f: -x, +x, -y, +y, -z, +z)
    m = np.concatenate([lo[None] - points_m[:, None], points_m[:, None] - hi[None]], axis=2)  # (H, K, 6)
    face = np.argmax(m, axis=2)
    sep = np.take_along_axis(m, face[..., None], axis=2)[..., 0]  # (H, K)
    k = np.argmin(sep, axis=1)
    best = sep[np.arange(h), k]
    f = face[np.arange(h), k]
    axis = f % 3
    outward = f >= 3  # +face: p_axis >= hi ; -face: -p_axis >= -lo
    normals[np.arange(h), axis] = np.where(outward, 1.0, -1.0)
    offsets[:] = np.where(outward, hi[k, axis], -lo[k, axis])
    active[:] = best < range_m
    return normals, offsets, active


def goal_past_boxes(
    position_m: FloatArray, direction: FloatArray, lookahead_m: float, beyond_m: float, boxes: Sequence[Cuboid]
) -> FloatArray:
    """The danger-mode goal on the course line at the UAV's altitude, past the obstacle field ahead."""
    d = direction / np.linalg.norm(direction)
    normal = np.array([-d[1], d[0], 0.0])
    spans = []
    for c in boxes:
        rel = c.vertices_m - position_m
        along, across = rel @ d, rel @ normal
        if along.max() < 0.0 or (abs(across).min() > lookahead_m / 2 and np.sign(across.min()) == np.sign(across.max())):
            continue
        spans.append((float(along.min()), float(along.max())))
    far = None
    for lo, hi in sorted(spans):
        if (far is None and lo > lookahead_m + beyond_m) or (far is not None and lo > far + beyond_m):
            break
        far = hi if far is None else max(far, hi)
    goal = position_m + ((lookahead_m if far is None else max(far, lookahead_m)) + beyond_m) * d
    for _ in range(1000):
        if not any(point_in_interior_3d(goal, c) for c in boxes):
            break
        goal = goal + 10.0 * d
    return goal


@dataclass
class _Uav3d:
    planner: PlaneOfMotionPlanner
    path: GuidanceReference | None = None
    planned_leg: int = 0
    clear_since_s: float | None = None


class ModeManager3d:
    """Fleet-wide mode decision and per-UAV plane-of-motion paths (one group: a formation)."""

    def __init__(
        self, n_vehicles: int, course_dirs: FloatArray, speeds_m_s: FloatArray, dt_s: float, horizon_steps: int,
        turn_accel_m_s2: float, settings: DangerSettings, planner3d: Planner3dSettings, *,
        priorities: Sequence[int] | None = None, slow_speed_m_s: float | None = None,
        climb_max_m_s: float = np.inf, descent_max_m_s: float = np.inf,
    ) -> None:
        self.n = n_vehicles
        self.climb_max_m_s = climb_max_m_s
        self.descent_max_m_s = descent_max_m_s
        self.course_dirs = np.asarray(course_dirs, dtype=float).reshape(n_vehicles, 3)
        self.speeds_m_s = np.broadcast_to(np.asarray(speeds_m_s, dtype=float), (n_vehicles,)).copy()
        self.dt_s = dt_s
        self.horizon_steps = horizon_steps
        self.turn_accel_m_s2 = turn_accel_m_s2
        self.settings = settings
        self.planner3d = planner3d
        self.priorities = list(priorities) if priorities is not None else list(range(1, n_vehicles + 1))
        self.slow_speed_m_s = slow_speed_m_s
        self.mode = Mode.SAFE
        self._uav: list[_Uav3d | None] = [None] * n_vehicles
        self.events: list[PlanEvent] = []

    def modes(self) -> list[Mode]:
        """Mode of each UAV."""
        return [self.mode] * self.n

    def paths(self) -> list[GuidanceReference | None]:
        """Current danger-mode path of each UAV (None in safe mode)."""
        return [u.path if u is not None else None for u in self._uav]

    def step(self, positions_m: FloatArray, t_s: float, world: CuboidMap, velocities_m_s: FloatArray) -> Mode:
        """Update the mode and (re-)plan; ``positions_m``, ``velocities_m_s`` are ``(N, 3)``."""
        st = self.settings
        p = np.asarray(positions_m, dtype=float)
        v = np.asarray(velocities_m_s, dtype=float)
        ends = p + st.lookahead_m * self.course_dirs
        blocked = segments_blocked_3d(p, ends, world.zone) if world.zone else np.zeros(self.n, dtype=bool)
        if self.mode is Mode.SAFE and blocked.any():
            self.mode = Mode.DANGER
            for i in range(self.n):
                goal = goal_past_boxes(p[i], self.course_dirs[i], st.lookahead_m, st.target_beyond_m, world.lane_cuboids[i])
                self._uav[i] = _Uav3d(PlaneOfMotionPlanner(world.lanes[i], goal, settings=self.planner3d))
            log.info("t=%.1f s: safe -> danger (3-D)", t_s)
        if self.mode is not Mode.DANGER:
            return self.mode
        all_clear = True
        for i in range(self.n):
            u = self._uav[i]
            assert u is not None
            c = self.course_dirs[i]
            if blocked[i] and float(np.dot(u.planner.target_m - p[i], c)) < st.lookahead_m:
                # more obstacles come into the danger zone beyond the goal: move the goal past them
                goal = goal_past_boxes(p[i], c, st.lookahead_m, st.target_beyond_m, world.lane_cuboids[i])
                if float(np.dot(goal - u.planner.target_m, c)) > 1.0:
                    u.planner = PlaneOfMotionPlanner(world.lanes[i], goal, settings=self.planner3d)
                    u.planned_leg = -1  # re-plan now; a failed plan keeps the current path
            # the paper regenerates the waypoints each time the UAV reaches one
            if u.path is None or u.path.leg > u.planned_leg:
                self._plan(i, p[i], v[i], t_s, u)
            far = box_distance_m(p[i], world.keep_out_lo, world.keep_out_hi)
            if not blocked[i] and (far.size == 0 or far.min() >= st.regroup_clearance_m):
                u.clear_since_s = t_s if u.clear_since_s is None else u.clear_since_s
            else:
                u.clear_since_s = None
            all_clear &= u.clear_since_s is not None and t_s - u.clear_since_s >= st.clear_hold_s - 1e-9
        if all_clear:
            self.mode = Mode.SAFE
            self._uav = [None] * self.n
            log.info("t=%.1f s: danger -> safe (3-D)", t_s)
        else:
            deconflict(range(self.n), self.paths(), p, v, self.course_dirs, self.priorities, self.speeds_m_s,
                       self.slow_speed_m_s, st)
        return self.mode

    def _plan(self, i: int, pi: FloatArray, vi: FloatArray, t_s: float, u: _Uav3d) -> None:
        step = u.planner.next_waypoints(pi)
        self.events.append(PlanEvent(t_s, i, str(step.status), step.waypoints_m.copy(), 0, float(step.length_m)))
        speed = float(self.speeds_m_s[i])
        if str(step.status) == "ok" and len(step.waypoints_m) >= 2:
            u.path = GuidanceReference(step.waypoints_m, speed, self.dt_s, self.horizon_steps,
                                       self.turn_accel_m_s2, self.settings.guidance_lookahead_m,
                                       climb_max_m_s=0.9 * self.climb_max_m_s, descent_max_m_s=0.9 * self.descent_max_m_s)
            u.planned_leg = 0
        elif u.path is None:
            log.warning("UAV %d: no 3-D path (%s); levelling off on course", i, step.status)
            level = np.array([self.course_dirs[i][0], self.course_dirs[i][1], 0.0])
            u.path = GuidanceReference(np.vstack([pi, pi + level * 1e4]), speed, self.dt_s, self.horizon_steps,
                                       self.turn_accel_m_s2, self.settings.guidance_lookahead_m)
            u.planned_leg = 0
        else:
            u.planned_leg = u.path.leg  # keep flying the previous path; try again at its next waypoint

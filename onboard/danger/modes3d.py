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
from onboard.danger.holding import (
    HoldingReference,
    HoldingSettings,
    HoldingSite,
    PositionHistory,
    fit_holding_site_3d,
    footprint_polygons,
    ring_ranks,
    spacing_speeds,
)
from onboard.danger.modes import PlanEvent, deconflict, lane_margin_m, retrace_done
from onboard.geometry.cuboids import AltitudeLimits, BoxSet, Cuboid, buffer_cuboid, point_in_interior_3d, segments_blocked_3d
from onboard.geometry.planar import buffer_polygon
from onboard.planning.planner3d import PlaneOfMotionPlanner, Planner3dSettings
from onboard.planning.planners import plan
from onboard.planning.visibility import StaticGraph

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
    path: GuidanceReference | HoldingReference | None = None
    planned_leg: int = 0
    clear_since_s: float | None = None
    #: no path: "hold" (fitted circle at a level in the band) or "retrace"; sticky until the map changes
    holding: str | None = None
    hold_version: int = -1
    #: unreachable (sticky until the map changes); else (start_blocked) re-planned every replan period
    hold_sticky: bool = False
    hold_tried_s: float = -np.inf


#: Planner statuses after which a UAV holds (a failure that flying on will not mend).
_HOLD_STATUSES = frozenset({"no_path", "target_blocked", "replan_limit", "below_ground", "above_ceiling"})


class ModeManager3d:
    """Fleet-wide mode decision and per-UAV plane-of-motion paths (one group: a formation).

    Without a path (the goal walled in, an enclosure) the group holds at a level
    of the altitude band where a circle fits (:func:`onboard.danger.holding.fit_holding_site_3d`),
    else retraces its track; sticky until the map changes.  ``speed_min_m_s``
    is the holding speed (default: ``slow_speed_m_s``, else the slowest
    commanded speed); the band is the lanes' :class:`AltitudeLimits`.
    """

    def __init__(
        self, n_vehicles: int, course_dirs: FloatArray, speeds_m_s: FloatArray, dt_s: float, horizon_steps: int,
        turn_accel_m_s2: float, settings: DangerSettings, planner3d: Planner3dSettings, *,
        priorities: Sequence[int] | None = None, slow_speed_m_s: float | None = None,
        climb_max_m_s: float = np.inf, descent_max_m_s: float = np.inf,
        speed_min_m_s: float | None = None, holding: HoldingSettings | None = None,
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
        self.holding_settings = holding if holding is not None else HoldingSettings()
        hs = self.holding_settings
        self.speed_min_m_s = speed_min_m_s
        if speed_min_m_s is not None:
            self.holding_speed_m_s = float(speed_min_m_s)
        else:
            self.holding_speed_m_s = float(slow_speed_m_s) if slow_speed_m_s is not None else float(self.speeds_m_s.min())
        self._history = [PositionHistory(hs.history_spacing_m, hs.history_length_m) for _ in range(n_vehicles)]
        self._entry: FloatArray | None = None
        self._site: tuple[int, HoldingSite | None] | None = None
        #: (t_s, UAV index, "hold" | "retrace" | "release") for every change of the no-path behaviour
        self.holding_log: list[tuple[float, int, str]] = []

    def modes(self) -> list[Mode]:
        """Mode of each UAV."""
        return [self.mode] * self.n

    def holding(self) -> list[str | None]:
        """Each UAV's no-path behaviour: ``"hold"``, ``"retrace"`` or None."""
        return [u.holding if u is not None else None for u in self._uav]

    def paths(self) -> list[GuidanceReference | HoldingReference | None]:
        """Current danger-mode path of each UAV (None in safe mode)."""
        return [u.path if u is not None else None for u in self._uav]

    def step(self, positions_m: FloatArray, t_s: float, world: CuboidMap, velocities_m_s: FloatArray) -> Mode:
        """Update the mode and (re-)plan; ``positions_m``, ``velocities_m_s`` are ``(N, 3)``."""
        st = self.settings
        p = np.asarray(positions_m, dtype=float)
        v = np.asarray(velocities_m_s, dtype=float)
        ends = p + st.lookahead_m * self.course_dirs
        blocked = segments_blocked_3d(p, ends, world.zone) if world.zone else np.zeros(self.n, dtype=bool)
        for i in range(self.n):
            self._history[i].add(p[i])
        if self.mode is Mode.SAFE and blocked.any():
            self.mode = Mode.DANGER
            self._entry = p.copy()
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
            if u.holding is not None:
                if u.hold_version != world.version or (
                        not u.hold_sticky and t_s - u.hold_tried_s >= st.replan_period_s - 1e-9):
                    self._plan(i, p[i], v[i], t_s, u, world)  # a new map (or a transient failure): plan again
                elif u.holding == "retrace" and retrace_done(u.path, p[i]):
                    self._enter_holding(i, p[i], v[i], t_s, world)
                u.clear_since_s = None  # sticky: no chatter between holding and safe mode
                all_clear = False
                continue
            if blocked[i] and float(np.dot(u.planner.target_m - p[i], c)) < st.lookahead_m:
                # more obstacles come into the danger zone beyond the goal: move the goal past them
                goal = goal_past_boxes(p[i], c, st.lookahead_m, st.target_beyond_m, world.lane_cuboids[i])
                if float(np.dot(goal - u.planner.target_m, c)) > 1.0:
                    u.planner = PlaneOfMotionPlanner(world.lanes[i], goal, settings=self.planner3d)
                    u.planned_leg = -1  # re-plan now; a failed plan keeps the current path
            # the paper regenerates the waypoints each time the UAV reaches one
            if u.path is None or u.path.leg > u.planned_leg:
                self._plan(i, p[i], v[i], t_s, u, world)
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
            # a holding UAV's speed is the holding logic's; the others still give way to it
            paths = [u.path if u is not None and u.holding is None else None for u in self._uav]
            deconflict(range(self.n), paths, p, v, self.course_dirs, self.priorities, self.speeds_m_s,
                       self.slow_speed_m_s, st, in_danger=[u is not None for u in self._uav])
            self._space_shared_circle(p)
        return self.mode

    def _fit(self, world: CuboidMap, i: int) -> HoldingSite | None:
        """The group's holding site (once per map version; the same for every member)."""
        if self._site is not None and self._site[0] == world.version:
            return self._site[1]
        assert self._entry is not None
        hs = self.holding_settings
        limits = world.lanes[i].limits if world.lanes else AltitudeLimits()
        z_now = float(np.mean(self._entry[:, 2]))
        top = limits.ceiling_or_inf_m
        if not np.isfinite(top):  # no ceiling: a level above the highest cuboid always exists
            high = float(world.keep_out_hi[:, 2].max()) if world.keep_out_hi.shape[0] else z_now
            top = max(z_now, high) + 2.0 * hs.vertical_allowance_m + hs.altitude_step_m
        site = fit_holding_site_3d(world.keep_out_lo, world.keep_out_hi, self._entry[:, :2], z_now,
                                   (limits.ground_z_m, top), self.holding_speed_m_s, self.turn_accel_m_s2, self.n, hs)
        self._site = (world.version, site)
        return site

    def _enter_holding(self, i: int, pi: FloatArray, vi: FloatArray, t_s: float, world: CuboidMap) -> None:
        """No 3-D path: the group's fitted holding circle (this UAV's ring) at its level, else retrace."""
        u = self._uav[i]
        assert u is not None
        hs = self.holding_settings
        site = self._fit(world, i)
        speed = self.holding_speed_m_s
        kind = "hold"
        if site is not None and site.altitude_m is not None:
            assert self._entry is not None
            rank = ring_ranks(self._entry[:, :2], site.centre_m, self.priorities)[i]
            approach = None
            if float(np.linalg.norm(pi[:2] - site.centre_m)) > site.free_radius_m:
                va = hs.vertical_allowance_m
                a, b = min(float(pi[2]), site.altitude_m - va), max(float(pi[2]), site.altitude_m + va)
                feet = footprint_polygons(world.keep_out_lo, world.keep_out_hi, a, b)
                grown = [buffer_polygon(f, self.settings.path_margin_m) for f in feet]
                res = plan(StaticGraph.build(grown), pi[:2], site.centre_m)
                approach = res.waypoints_m if res.ok else None
            if site.shared:
                speed *= 1.0 + 0.5 * hs.phase_speed_fraction
            u.path = HoldingReference(site.centre_m, site.radii_m[rank], speed, self.dt_s, self.horizon_steps,
                                      self.turn_accel_m_s2, hs.turn, hs, approach_m=approach, altitude_m=site.altitude_m,
                                      climb_max_m_s=self.climb_max_m_s, descent_max_m_s=self.descent_max_m_s)
        else:
            kind = "retrace"
            w = self._history[i].retrace_waypoints(pi)
            if w is None:  # nothing to retrace: level off on the tightest circle on the spot
                d = vi[:2] / max(float(np.linalg.norm(vi[:2])), 1e-9)
                r = speed**2 / self.turn_accel_m_s2
                c = pi[:2] + hs.turn * r * np.array([-d[1], d[0]])
                u.path = HoldingReference(c, r, speed, self.dt_s, self.horizon_steps, self.turn_accel_m_s2, hs.turn, hs,
                                          altitude_m=float(pi[2]))
            else:
                u.path = GuidanceReference(w, speed, self.dt_s, self.horizon_steps, self.turn_accel_m_s2,
                                           self.settings.guidance_lookahead_m, climb_max_m_s=0.9 * self.climb_max_m_s,
                                           descent_max_m_s=0.9 * self.descent_max_m_s)
        if u.holding != kind:
            log.warning("t=%.1f s: UAV %d: no 3-D path; %s", t_s, i, "holding pattern" if kind == "hold" else "retracing")
            self.holding_log.append((t_s, i, kind))
        u.holding, u.hold_version = kind, world.version


    def _space_shared_circle(self, p: FloatArray) -> None:
        site = self._site[1] if self._site is not None else None
        if site is None or not site.shared:
            return
        hs = self.holding_settings
        speeds = spacing_speeds(p, site.centre_m, hs.turn, self.holding_speed_m_s,
                                (1.0 + hs.phase_speed_fraction) * self.holding_speed_m_s, hs.phase_gain_m_s_rad)
        for u, s in zip(self._uav, speeds, strict=True):
            if u is not None and u.holding == "hold" and isinstance(u.path, HoldingReference):
                u.path.speed_m_s = float(s)

    def _plan(self, i: int, pi: FloatArray, vi: FloatArray, t_s: float, u: _Uav3d, world: CuboidMap) -> None:
        step = u.planner.next_waypoints(pi)
        self.events.append(PlanEvent(t_s, i, str(step.status), step.waypoints_m.copy(), 0, float(step.length_m)))
        speed = float(self.speeds_m_s[i])
        if str(step.status) == "ok" and len(step.waypoints_m) >= 2:
            u.path = GuidanceReference(step.waypoints_m, speed, self.dt_s, self.horizon_steps,
                                       self.turn_accel_m_s2, self.settings.guidance_lookahead_m,
                                       climb_max_m_s=0.9 * self.climb_max_m_s, descent_max_m_s=0.9 * self.descent_max_m_s,
                                       corridor_m=lane_margin_m(self.settings, i), speed_min_m_s=self.speed_min_m_s)
            u.planned_leg = 0
            if u.holding is not None:
                log.info("t=%.1f s: UAV %d: a 3-D path again; holding released", t_s, i)
                self.holding_log.append((t_s, i, "release"))
                u.holding = None
        elif u.path is None or u.holding is not None or str(step.status) in _HOLD_STATUSES:
            # never level off on course into a wall: hold where a circle fits, else retrace (sticky if unreachable)
            if not (u.holding == "hold" and u.hold_version == world.version):
                self._enter_holding(i, pi, vi, t_s, world)
            u.hold_sticky = str(step.status) in _HOLD_STATUSES
            u.hold_tried_s = t_s
        else:
            u.planned_leg = u.path.leg  # keep flying the previous path; try again at its next waypoint

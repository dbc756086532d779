"""Dual-mode logic (paper Fig. 1, Sections III-B and IV-C): safe ↔ danger switching.

The decision is fleet-wide and deterministic, so every onboard process that
sees the same (relayed) states reaches the same decision:

* safe → danger when any UAV's zone ahead (``lookahead_m`` along the course)
  is blocked by a known obstacle;
* in danger mode every UAV flies its own planned path to a target past the
  obstacle field, re-planned every ``replan_period_s`` and at once when the
  map changes (pop-up obstacle).  UAV ``i`` plans on obstacles grown by its
  own *lane* margin ``path_margin_m + i * lane_spacing_m``, so UAVs passing
  the same side of an obstacle do not converge on one buffer vertex;
* danger → safe once every UAV has been *clear* (zone ahead free and no
  obstacle within ``regroup_clearance_m``) for ``clear_hold_s`` (hysteresis);
  the formation then regroups under the safe-mode LQR.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from onboard.danger.avoidance import (
    DangerSettings,
    GuidanceReference,
    LoiterReference,
    Mode,
    choose_target,
    clear_of,
    corridors_blocked,
    push_out,
)
from onboard.danger.holding import (
    HoldingReference,
    HoldingSettings,
    HoldingSite,
    PositionHistory,
    assign_sites,
    fit_holding_site,
    fit_holding_sites,
    free_distance_m,
    ring_ranks,
    spacing_speeds,
)
from onboard.geometry.planar import ConvexPolygon, PolygonSet, buffer_polygon, convex_hull
from onboard.planning.planners import plan
from onboard.planning.result import PlanResult
from onboard.planning.visibility import StaticGraph

__all__ = [
    "Lane", "ObstacleMap", "ModeManager", "PlanEvent", "build_map", "add_obstacle", "lane_margin_m", "keepout_rectangle",
    "deconflict", "SpeedControlledPath",
]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: Plan statuses that mean the goal cannot be reached on this map: the hold is sticky.
UNREACHABLE = frozenset({"no_path", "target_blocked"})


class SpeedControlledPath(Protocol):
    """A danger-mode path whose flying speed :func:`deconflict` sets (GuidanceReference, LoiterReference)."""

    speed_m_s: float


@dataclass(frozen=True)
class Lane:
    """One UAV's planning map: obstacles grown by its lane margin and their visibility graph."""

    margin_m: float
    planning: tuple[ConvexPolygon, ...]
    graph: StaticGraph


@dataclass(frozen=True)
class ObstacleMap:
    """What the fleet knows of the obstacles (computed on the ground, sent to the UAVs).

    Attributes
    ----------
    obstacles:
        The raw obstacles.
    keep_out:
        Buffered by ``buffer_m``: never to be entered; the MPC's constraints.
    zone:
        Buffered by ``buffer_m + path_margin_m + corridor_half_width_m``: the danger-zone test.
    lanes:
        One planning map per UAV (see :func:`lane_margin_m`).
    version:
        Incremented by every change.
    """

    obstacles: tuple[ConvexPolygon, ...]
    keep_out: tuple[ConvexPolygon, ...]
    zone: tuple[ConvexPolygon, ...]
    lanes: tuple[Lane, ...]
    version: int = 0


@dataclass(frozen=True)
class PlanEvent:
    """A (re-)plan made in danger mode, for reports."""

    t_s: float
    uav_index: int
    status: str
    waypoints_m: FloatArray
    map_version: int
    length_m: float
    #: the planner whose failed read-out the exact planner replaced (onboard.planning.planners.plan), and why
    fallback_from: str | None = None
    fallback_reason: str = ""


def retrace_done(path: object, position_m: FloatArray) -> bool:
    """True once a UAV at ``position_m`` has passed the end of its retrace path (2-D and 3-D)."""
    if not isinstance(path, GuidanceReference):
        return False
    w = path.waypoints_m
    if path.leg < len(w) - 2:
        return False
    end, d = w[-1], w[-1] - w[-2]
    return bool(np.dot(position_m - end, d) >= 0.0 or np.linalg.norm(position_m - end) <= path.reach_m)


def lane_margin_m(settings: DangerSettings, lane: int) -> float:
    """Planning margin of lane ``lane`` beyond the buffer, metres."""
    return settings.path_margin_m + lane * settings.lane_spacing_m


def build_map(
    obstacles: Sequence[ConvexPolygon], settings: DangerSettings, buffer_m: float, n_lanes: int, version: int = 0
) -> ObstacleMap:
    """Buffer ``obstacles`` and build every lane's planning graph (ground-station work)."""
    obs = tuple(obstacles)
    keep = tuple(buffer_polygon(o, buffer_m) for o in obs)
    zone_w = buffer_m + settings.path_margin_m + settings.corridor_half_width_m
    zone = tuple(buffer_polygon(o, zone_w) for o in obs)
    lanes = []
    for i in range(n_lanes):
        m = lane_margin_m(settings, i)
        planning = tuple(buffer_polygon(o, buffer_m + m) for o in obs)
        lanes.append(Lane(m, planning, StaticGraph.build(planning)))
    return ObstacleMap(obs, keep, zone, tuple(lanes), version)


def add_obstacle(world: ObstacleMap, obstacle: ConvexPolygon, settings: DangerSettings, buffer_m: float) -> ObstacleMap:
    """The map with one more (pop-up) obstacle; every lane's graph is updated incrementally."""
    keep = buffer_polygon(obstacle, buffer_m)
    zone = buffer_polygon(obstacle, buffer_m + settings.path_margin_m + settings.corridor_half_width_m)
    lanes = []
    for lane in world.lanes:
        p = buffer_polygon(obstacle, buffer_m + lane.margin_m)
        lanes.append(Lane(lane.margin_m, lane.planning + (p,), lane.graph.add_obstacle(p)))
    return ObstacleMap(
        world.obstacles + (obstacle,), world.keep_out + (keep,), world.zone + (zone,), tuple(lanes), world.version + 1
    )


@dataclass
class _UavDanger:
    target_m: FloatArray
    path: GuidanceReference | LoiterReference | None = None
    last_plan_s: float = -np.inf
    plan_version: int = -1
    avoiding: tuple[int, ...] = ()
    clear_since_s: float | None = None
    single_file: bool = False
    #: no path: "hold" (fitted circle) or "retrace" (own track backwards); sticky until the map or goal changes
    holding: str | None = None
    hold_version: int = -1
    #: the goal is unreachable (no_path, target_blocked): no re-plan until the map or goal changes;
    #: else (start_blocked: skimming a lane margin) the UAV holds but re-plans every period
    hold_sticky: bool = False


def deconflict(
    members: Sequence[int], paths: Sequence[SpeedControlledPath | None], p: FloatArray, v: FloatArray, course_dirs: FloatArray,
    priorities: Sequence[int], speeds_m_s: FloatArray, slow_speed_m_s: float | None, settings: DangerSettings,
    in_danger: Sequence[bool] | None = None,
) -> None:
    """Speed deconfliction between UAVs of one group flying their own paths (danger mode, 2-D or 3-D).

    A UAV whose constant-velocity closest approach to a group member *ahead
    of it* along the course (ties: priority index) within
    ``deconflict_horizon_s`` is below ``separation_min_m`` flies its path at
    the slow speed until the conflict is gone, so the two pass one behind the
    other.  ``paths[i].speed_m_s`` is set for every member with a path.
    ``in_danger[j]`` says whether member ``j`` flies its own path (default:
    it has one in ``paths``); the onboard process holds only its own UAV's
    path, yet must still give way to the others.
    """
    st = settings
    flying = [q is not None for q in paths] if in_danger is None else list(in_danger)
    for i in members:
        path = paths[i]
        if path is None:
            continue
        slow = False
        ahead_i = (-float(np.dot(p[i], course_dirs[i])), priorities[i])
        for j in members:
            if j == i or not flying[j]:
                continue
            if (-float(np.dot(p[j], course_dirs[i])), priorities[j]) >= ahead_i:
                continue  # j is not ahead of i along the course: i has the right of way
            dp, dv = p[i] - p[j], v[i] - v[j]
            vv = float(dv @ dv)
            t_ca = 0.0 if vv < 1e-9 else float(np.clip(-(dp @ dv) / vv, 0.0, st.deconflict_horizon_s))
            if np.linalg.norm(dp + t_ca * dv) < st.separation_min_m:
                slow = True
                break
        cruise = float(speeds_m_s[i])
        slow_speed = 0.8 * cruise if slow_speed_m_s is None else slow_speed_m_s
        path.speed_m_s = slow_speed if slow else cruise


def keepout_rectangle(position_m: FloatArray, velocity_m_s: FloatArray, settings: DangerSettings) -> ConvexPolygon:
    """The imaginary obstacle around another UAV (paper Fig. 7, Section IV-C-2).

    A ``keepout_length_m`` x ``keepout_width_m`` rectangle (paper: 150 m x 50 m)
    aligned with the UAV's velocity, the UAV at one third of its length, the
    larger part towards its direction of motion.
    """
    speed = float(np.linalg.norm(velocity_m_s))
    d = velocity_m_s / speed if speed > 1e-6 else np.array([1.0, 0.0])
    n = np.array([-d[1], d[0]])
    length, half_w = settings.keepout_length_m, 0.5 * settings.keepout_width_m
    back, front = -length / 3.0, 2.0 * length / 3.0
    corners = [position_m + a * d + b * n for a, b in ((back, -half_w), (front, -half_w), (front, half_w), (back, half_w))]
    return ConvexPolygon(np.array(corners))


class ModeManager:
    """Mode decision and per-UAV danger-mode paths, per *group* of UAVs.

    A formation is one group: its mode is fleet-wide (every member breaks and
    regroups together).  UAVs flying on their own (``formation.shape: none``)
    are groups of one.  Collision avoidance (Section III-B-3) works between
    groups: of two UAVs on a collision course the one that yields (see
    ``DangerSettings.yielding``) treats the other as an obstacle — its
    :func:`keepout_rectangle` — and plans around it with the same planner.

    Parameters
    ----------
    n_vehicles:
        Fleet size (one lane each).
    course_dirs:
        ``(N, 2)`` unit vectors of each UAV's commanded course (ENU).
    speeds_m_s:
        ``(N,)`` commanded speed of each UAV.
    dt_s, horizon_steps:
        Control period and MPC horizon (for the references).
    turn_accel_m_s2:
        Lateral acceleration the danger-mode references may use.
    settings:
        Switching, planning and collision settings.
    planner:
        Planner name (``gnn``, ``gnn-paper``, ``dijkstra``).
    groups:
        Group id of each UAV (default: one group, a formation).
    priorities:
        Priority index of each UAV (default 1..N).
    slow_speed_m_s:
        Speed of a UAV that yields by slowing down (deconfliction inside a group).
    planned:
        The UAVs whose paths this manager plans (default: all).  The onboard process
        plans only its own: the mode decision, collision threats and the speed
        deconfliction stay fleet-wide (they use the relayed states, not the other
        UAVs' paths), so its own path and speed are exactly the fleet-wide ones.
    speed_min_m_s:
        ``v_min``: the holding speed when no path exists (default: ``slow_speed_m_s``, else the
        slowest commanded speed); the circle's radius is ``speed^2 / turn_accel_m_s2``.
    holding:
        No-path behaviour (:mod:`onboard.danger.holding`): fitted holding circle or retrace.
    hard_turn_accel_m_s2:
        Where the fleet's holding circle (at ``turn_accel_m_s2``) fits nowhere: distinct tight circles at
        this lateral acceleration, one per UAV (:func:`~onboard.danger.holding.fit_holding_sites`), before
        a retrace (None: not tried).  The safety filter's searched escape turns as hard.
    """

    def __init__(
        self, n_vehicles: int, course_dirs: FloatArray, speeds_m_s: FloatArray, dt_s: float, horizon_steps: int,
        turn_accel_m_s2: float, settings: DangerSettings, planner: str, *,
        groups: Sequence[int] | None = None, priorities: Sequence[int] | None = None, slow_speed_m_s: float | None = None,
        planned: Sequence[int] | None = None, speed_min_m_s: float | None = None,
        holding: HoldingSettings | None = None, hard_turn_accel_m_s2: float | None = None,
    ) -> None:
        self.n = n_vehicles
        self.course_dirs = np.asarray(course_dirs, dtype=float).reshape(n_vehicles, -1)[:, :2]
        self.speeds_m_s = np.broadcast_to(np.asarray(speeds_m_s, dtype=float), (n_vehicles,)).copy()
        self.dt_s = dt_s
        self.horizon_steps = horizon_steps
        self.turn_accel_m_s2 = turn_accel_m_s2
        self.settings = settings
        self.planner = planner
        self.groups = list(groups) if groups is not None else [0] * n_vehicles
        self.priorities = list(priorities) if priorities is not None else list(range(1, n_vehicles + 1))
        #: Speed of a UAV that yields to another of its group (default: 80 % of its speed).
        self.slow_speed_m_s = slow_speed_m_s
        self._planned = frozenset(range(n_vehicles) if planned is None else planned)
        self._members: dict[int, list[int]] = {}
        for i, g in enumerate(self.groups):
            self._members.setdefault(g, []).append(i)
        self.group_mode: dict[int, Mode] = {g: Mode.SAFE for g in self._members}
        self._uav: list[_UavDanger | None] = [None] * n_vehicles
        self.events: list[PlanEvent] = []
        #: (t_s, yielding UAV index, other UAV index) whenever a collision course is detected.
        self.threat_log: list[tuple[float, int, int]] = []
        #: (t_s, UAV index) when a UAV joins the single file through a narrow passage.
        self.single_file_log: list[tuple[float, int]] = []
        self._zone_set: PolygonSet | None = None
        self.holding_settings = holding if holding is not None else HoldingSettings()
        hs = self.holding_settings
        #: the airframe's speed floor: the holding speed, and the slowest the fillet guidance flies a tight corner
        self.speed_min_m_s = speed_min_m_s
        if speed_min_m_s is not None:
            self.holding_speed_m_s = float(speed_min_m_s)
        else:
            self.holding_speed_m_s = float(slow_speed_m_s) if slow_speed_m_s is not None else float(self.speeds_m_s.min())
        self._history = [PositionHistory(hs.history_spacing_m, hs.history_length_m) for _ in range(n_vehicles)]
        #: each group's positions when it entered danger mode (the holding site's reachable region)
        self._entry: dict[int, tuple[int, FloatArray]] = {}
        self._sites: dict[int, tuple[int, HoldingSite | None]] = {}
        self.hard_turn_accel_m_s2 = hard_turn_accel_m_s2
        self._tight: dict[int, tuple[int, tuple[HoldingSite, ...] | None, list[int]]] = {}
        #: (t_s, UAV index, "hold" | "retrace" | "release") for every change of the no-path behaviour
        self.holding_log: list[tuple[float, int, str]] = []

    @property
    def mode(self) -> Mode:
        """DANGER if any group is in danger mode."""
        return Mode.DANGER if any(m is Mode.DANGER for m in self.group_mode.values()) else Mode.SAFE

    def modes(self) -> list[Mode]:
        """Mode of each UAV."""
        return [self.group_mode[g] for g in self.groups]

    def paths(self) -> list[GuidanceReference | LoiterReference | None]:
        """Current danger-mode path of each UAV (None in safe mode)."""
        return [u.path if u is not None else None for u in self._uav]

    def _yields(self, i: int, j: int) -> bool:
        """True if UAV ``i`` gives way to UAV ``j``."""
        if self.settings.yielding == "higher_index":
            return self.priorities[i] > self.priorities[j]
        return self.priorities[i] < self.priorities[j]

    def threats(self, p: FloatArray, v: FloatArray) -> list[tuple[int, ...]]:
        """For each UAV, the UAVs of other groups it must avoid (constant-velocity closest approach)."""
        st = self.settings
        out: list[list[int]] = [[] for _ in range(self.n)]
        for i in range(self.n):
            for j in range(i + 1, self.n):
                if self.groups[i] == self.groups[j]:
                    continue
                dp, dv = p[i] - p[j], v[i] - v[j]
                vv = float(dv @ dv)
                t_ca = 0.0 if vv < 1e-9 else float(-(dp @ dv) / vv)
                a, b = (i, j) if self._yields(i, j) else (j, i)
                ua = self._uav[a]
                if ua is not None and b in ua.avoiding and (t_ca > 0.0 or float(np.linalg.norm(dp)) < st.collision_distance_m):
                    out[a].append(b)  # hysteresis: keep avoiding until the two have passed each other
                    continue
                if t_ca < 0.0 or t_ca > st.collision_horizon_s:
                    if float(np.linalg.norm(dp)) >= st.collision_distance_m:
                        continue
                    t_ca = max(t_ca, 0.0)
                if float(np.linalg.norm(dp + min(t_ca, st.collision_horizon_s) * dv)) < st.collision_distance_m:
                    out[a].append(b)
        return [tuple(x) for x in out]

    def step(self, positions_m: FloatArray, t_s: float, world: ObstacleMap, velocities_m_s: FloatArray | None = None) -> Mode:
        """Update every group's mode and (re-)plan; ``positions_m``, ``velocities_m_s`` are ``(N, 2)``."""
        st = self.settings
        p = np.asarray(positions_m, dtype=float)
        v = np.zeros_like(p) if velocities_m_s is None else np.asarray(velocities_m_s, dtype=float)
        if self._zone_set is None or self._zone_set.polygons != world.zone:
            self._zone_set = PolygonSet(world.zone)  # stacked once per map, not every cycle
        blocked = corridors_blocked(p, self.course_dirs, st.lookahead_m, self._zone_set)
        threats = self.threats(p, v)
        for i in self._planned:
            self._history[i].add(p[i])
        for i, th in enumerate(threats):
            for j in th:
                u = self._uav[i]
                if u is None or j not in u.avoiding:
                    self.threat_log.append((t_s, i, j))
        for g, members in self._members.items():
            if self.group_mode[g] is Mode.SAFE and any(blocked[i] or threats[i] for i in members):
                self.group_mode[g] = Mode.DANGER
                self._entry[g] = (world.version, p[members].copy())
                for i in members:
                    goal = self._target(i, p[i], world, self._dynamic(i, threats[i], p, v)) if i in self._planned else p[i].copy()
                    self._uav[i] = _UavDanger(target_m=goal)
                log.info("t=%.1f s: group %d safe -> danger", t_s, g)
            if self.group_mode[g] is not Mode.DANGER:
                continue
            all_clear = True
            for i in members:
                u = self._uav[i]
                assert u is not None
                c = self.course_dirs[i]
                if i not in self._planned:
                    # not planned here: no goal or path, only what the threat hysteresis reads
                    u.last_plan_s, u.plan_version, u.avoiding = t_s, world.version, threats[i]
                elif u.holding is None and blocked[i] and float(np.dot(u.target_m - p[i], c)) < st.lookahead_m:
                    # more obstacles come into the danger zone beyond the goal: move the goal past them
                    goal = self._target(i, p[i], world, self._dynamic(i, threats[i], p, v), keep_lateral_of=u.target_m)
                    if float(np.dot(goal - u.target_m, c)) > 1.0:
                        u.target_m = goal
                        u.last_plan_s = -np.inf  # re-plan now; a failed plan keeps the current path
                sticky = (u.holding is not None and u.hold_sticky and world.version == u.hold_version
                          and threats[i] == u.avoiding)
                if i in self._planned and not sticky and (
                        u.path is None or world.version != u.plan_version or threats[i] != u.avoiding
                        or t_s - u.last_plan_s >= st.replan_period_s - 1e-9):
                    self._replan(i, p[i], t_s, world, threats[i], p, v)
                elif i in self._planned and u.holding == "retrace" and retrace_done(u.path, p[i]):
                    self._enter_holding(i, p[i], v[i], t_s, world, p)  # the track is flown: fit again, or retrace it back
                if u.holding is not None:
                    u.clear_since_s = None  # no path: sticky until the map or the goal changes (no chatter)
                elif not blocked[i] and not threats[i] and clear_of(p[i], world.keep_out, st.regroup_clearance_m):
                    u.clear_since_s = t_s if u.clear_since_s is None else u.clear_since_s
                else:
                    u.clear_since_s = None
                all_clear &= u.clear_since_s is not None and t_s - u.clear_since_s >= st.clear_hold_s - 1e-9
            if all_clear:
                self.group_mode[g] = Mode.SAFE
                for i in members:
                    self._uav[i] = None
                log.info("t=%.1f s: group %d danger -> safe", t_s, g)
            else:
                self._deconflict(members, p, v)
        self._space_shared_circles(p)
        return self.mode

    def single_file(self) -> list[bool]:
        """Each UAV: flying single file on lane 0 through a narrow passage (danger mode)."""
        return [u is not None and u.single_file for u in self._uav]

    def holding(self) -> list[str | None]:
        """Each UAV's no-path behaviour: ``"hold"``, ``"retrace"`` or None (a path, or safe mode)."""
        return [u.holding if u is not None else None for u in self._uav]

    def _site(self, i: int, world: ObstacleMap, p: FloatArray) -> HoldingSite | None:
        """The holding site UAV ``i`` reaches on this map, with a circle for every UAV of the fleet.

        Fleet-wide, so that groups (``formation.shape: none``: every UAV) holding in one
        enclosure fly distinct circles too.  Seeded by the UAV's own position; the window
        covers the fleet's positions (on block edges), so UAVs in one enclosure find the
        same site.  Computed once per map version.
        """
        cached = self._sites.get(i)
        if cached is not None and cached[0] == world.version:
            return cached[1]
        order = [i] + [j for j in range(self.n) if j != i]
        site = fit_holding_site(world.keep_out, p[order], self.holding_speed_m_s, self.turn_accel_m_s2, self.n,
                                self.holding_settings, reach_from_m=p[i])
        self._sites[i] = (world.version, site)
        return site

    def _tight_site(self, i: int, world: ObstacleMap, p: FloatArray) -> HoldingSite | None:
        """UAV ``i``'s own tight circle where the fleet's circle fits nowhere: a circle at ``v_min`` and the hard turn
        for every UAV of the fleet, in distinct places, UAV ``i`` taking its site in priority order (nearest
        first).  Computed once per map version; None if they do not all fit."""
        if self.hard_turn_accel_m_s2 is None:
            return None
        cached = self._tight.get(i)
        if cached is None or cached[0] != world.version:
            order = [i] + [j for j in range(self.n) if j != i]
            sites = fit_holding_sites(world.keep_out, p[order], self.holding_speed_m_s, self.hard_turn_accel_m_s2,
                                      self.n, self.holding_settings, reach_from_m=p[i])
            taken = [] if sites is None else assign_sites(p, sites, self.priorities)
            cached = (world.version, None if sites is None else tuple(sites), taken)
            self._tight[i] = cached
        _, sites_t, taken = cached
        return None if sites_t is None else sites_t[taken[i]]

    def _ring_rank(self, i: int, centre_m: FloatArray) -> int:
        """UAV ``i``'s circle (0: innermost): groups in order of their best priority; inside a group,
        the member that entered danger mode nearest the centre first (their approaches do not cross)."""
        order: list[int] = []
        for g in sorted(self._members, key=lambda g: min((self.priorities[j], j) for j in self._members[g])):
            members = self._members[g]
            if g in self._entry:
                r = ring_ranks(self._entry[g][1], centre_m, [self.priorities[j] for j in members])
                members = [m for _, m in sorted(zip(r, members, strict=True))]
            order.extend(members)
        return order.index(i)

    def _enter_holding(
        self, i: int, pi: FloatArray, vi: FloatArray, t_s: float, world: ObstacleMap, p: FloatArray
    ) -> None:
        """No path: fly the fitted holding circle (this UAV's ring), else retrace the own track."""
        u = self._uav[i]
        assert u is not None
        hs = self.holding_settings
        site = self._site(i, world, p)
        speed = self.holding_speed_m_s
        kind = "hold"
        rank = 0 if site is None else self._ring_rank(i, site.centre_m)
        turn_accel = self.turn_accel_m_s2
        if site is None:
            site = self._tight_site(i, world, p)  # a tight circle of its own (rank 0 of a site of one)
            turn_accel = self.hard_turn_accel_m_s2 if self.hard_turn_accel_m_s2 is not None else turn_accel
        if site is not None:
            approach = None
            if float(np.linalg.norm(pi - site.centre_m)) > site.free_radius_m:
                res = plan(world.lanes[i].graph, pi, site.centre_m, self.planner)
                approach = res.waypoints_m if res.ok else None
            if site.shared:
                speed *= 1.0 + 0.5 * hs.phase_speed_fraction
            u.path = HoldingReference(site.centre_m, site.radii_m[rank], speed, self.dt_s, self.horizon_steps,
                                      turn_accel, hs.turn, hs, approach_m=approach)
        else:
            w = self._history[i].retrace_waypoints(pi)
            kind = "retrace"
            if w is None:  # no track to retrace (a start inside the trap): the tightest circle on the spot
                d = vi / max(float(np.linalg.norm(vi)), 1e-9)
                r = speed**2 / self.turn_accel_m_s2
                c = pi + hs.turn * r * np.array([-d[1], d[0]])
                u.path = HoldingReference(c, r, speed, self.dt_s, self.horizon_steps, self.turn_accel_m_s2, hs.turn, hs)
            else:
                u.path = GuidanceReference(w, speed, self.dt_s, self.horizon_steps, self.turn_accel_m_s2,
                                           self.settings.guidance_lookahead_m)
        if u.holding != kind:
            log.warning("t=%.1f s: UAV %d: no path; %s", t_s, i, "holding pattern" if kind == "hold" else "retracing")
            self.holding_log.append((t_s, i, kind))
        u.holding, u.hold_version = kind, world.version

    def _space_shared_circles(self, p: FloatArray) -> None:
        """UAVs sharing one holding circle: speeds that spread them evenly without overtaking.

        The circle's UAVs are every UAV inside its free disc (relayed states, so every process
        computes the same speeds; not their modes: a process infers the others' modes and
        cannot see that they hold).
        """
        hs = self.holding_settings
        for i in self._planned:
            u = self._uav[i]
            cached = self._sites.get(i)
            site = cached[1] if cached is not None else None
            if u is None or u.holding != "hold" or site is None or not site.shared or not isinstance(u.path, HoldingReference):
                continue
            near = np.linalg.norm(p - site.centre_m, axis=1) <= site.free_radius_m
            on = [j for j in range(self.n) if near[j] or j == i]
            speeds = spacing_speeds(p[on], site.centre_m, hs.turn, self.holding_speed_m_s,
                                    (1.0 + hs.phase_speed_fraction) * self.holding_speed_m_s, hs.phase_gain_m_s_rad)
            u.path.speed_m_s = float(speeds[on.index(i)])

    def _dynamic(self, i: int, avoid: tuple[int, ...], p: FloatArray, v: FloatArray) -> list[ConvexPolygon]:
        """Keep-out regions of the UAVs ``i`` must avoid, grown by its planning margin.

        Each is the convex hull of the other UAV's keep-out rectangle now and at
        the predicted closest approach (constant velocity), so the yielding
        UAV turns away early enough for its turn radius.
        """
        st = self.settings
        out = []
        for j in avoid:
            # the rectangle now and where UAV j will be at the closest approach: their hull
            dp, dv = p[i] - p[j], v[i] - v[j]
            vv = float(dv @ dv)
            t_ca = 0.0 if vv < 1e-9 or not st.keepout_swept else float(np.clip(-(dp @ dv) / vv, 0.0, st.collision_horizon_s))
            now = keepout_rectangle(p[j], v[j], st)
            later = keepout_rectangle(p[j] + t_ca * v[j], v[j], st)
            swept = convex_hull(np.vstack([now.vertices_m, later.vertices_m]))
            out.append(buffer_polygon(swept, st.keepout_margin_m))
        return out

    def _deconflict(self, members: list[int], p: FloatArray, v: FloatArray) -> None:
        # a holding UAV's speed is the holding logic's (v_min, or the shared circle's spacing); others still give way to it
        paths = [u.path if u is not None and u.holding is None else None for u in self._uav]
        deconflict(members, paths, p, v, self.course_dirs,
                   self.priorities, self.speeds_m_s, self.slow_speed_m_s, self.settings,
                   in_danger=[u is not None for u in self._uav])

    def _target(
        self, i: int, p: FloatArray, world: ObstacleMap, dynamic: Sequence[ConvexPolygon] = (),
        keep_lateral_of: FloatArray | None = None,
    ) -> FloatArray:
        """Goal past the obstacle field (and any keep-out rectangle) on the UAV's course line.

        After a map change the goal moves only along the course (its lateral
        offset is kept), so a UAV that has swung wide does not chase its own
        lateral position.
        """
        st = self.settings
        course = self.course_dirs[i]
        polys = list(world.lanes[i].planning) + list(dynamic)
        # a keep-out rectangle counts however far ahead it is: it is coming this way
        reach = max([st.lookahead_m] + [float(np.max((d.vertices_m - p) @ course)) for d in dynamic])
        t = choose_target(p, course, reach, st.target_beyond_m, polys)
        if keep_lateral_of is not None:
            along = float(np.dot(t - keep_lateral_of, course))
            t = keep_lateral_of + max(along, 0.0) * course
        return push_out(t, course, polys)

    def _still_fits(self, path: object, world: ObstacleMap) -> bool:
        """True if a holding circle's swept annulus still clears every buffer of ``world``."""
        if not isinstance(path, HoldingReference):
            return False
        free = float(free_distance_m(path.centre_m[None, :], world.keep_out)[0])
        return free >= path.radius_m + self.holding_settings.tracking_allowance_m

    def _plan_on_lane(
        self, lane: int, pi: FloatArray, target: FloatArray, world: ObstacleMap, dynamic: Sequence[ConvexPolygon]
    ) -> PlanResult:
        graph = world.lanes[lane].graph
        for poly in dynamic:
            graph = graph.add_obstacle(poly)
        return plan(graph, pi, target, self.planner)

    def _replan(
        self, i: int, pi: FloatArray, t_s: float, world: ObstacleMap, avoid: tuple[int, ...], p: FloatArray, v: FloatArray
    ) -> None:
        u = self._uav[i]
        assert u is not None
        dynamic = self._dynamic(i, avoid, p, v)
        map_changed = u.plan_version >= 0 and (world.version != u.plan_version or avoid != u.avoiding)
        if map_changed:
            u.target_m = self._target(i, pi, world, dynamic, keep_lateral_of=u.target_m)  # the field changed
        res0 = self._plan_on_lane(0, pi, u.target_m, world, dynamic)
        # in single file with a lane-0 path the own lane's plan would not be used
        res = res0 if i == 0 or (u.single_file and res0.ok) else self._plan_on_lane(i, pi, u.target_m, world, dynamic)
        if i > 0:
            # Narrow passage (Section IV-C-1): this UAV's lane is closed or makes a long
            # detour where the innermost lane passes, i.e. the gap is narrower than the
            # formation.  Fly single file on lane 0; the deconfliction orders the UAVs.
            # Lane 0 is planned afresh from this UAV's own position on every re-plan
            # (once a shared, stale lane-0 result was reused: a UAV in single file
            # kept a path planned before a pop-up obstacle, or from another UAV's position).
            len0 = float(res0.length_m) if res0.ok else float("inf")
            if res0.ok and (u.single_file or not res.ok or res.length_m > self.settings.narrow_detour_ratio * len0):
                if not u.single_file:
                    log.info("t=%.1f s: UAV %d: narrow passage, single file", t_s, i)
                    self.single_file_log.append((t_s, i))
                u.single_file = True
                res = res0
        u.last_plan_s, u.plan_version, u.avoiding = t_s, world.version, avoid
        self.events.append(PlanEvent(t_s, i, str(res.status), res.waypoints_m.copy(), world.version, float(res.length_m),
                                     res.fallback_from, res.fallback_reason))
        st = self.settings
        speed = float(self.speeds_m_s[i])
        if res.ok:
            if u.holding is not None:
                log.info("t=%.1f s: UAV %d: a path again; holding released", t_s, i)
                self.holding_log.append((t_s, i, "release"))
                u.holding = None
            # curvature-limited (fillet) guidance inside the lane's corridor (docs/danger_mode.md)
            lane = 0 if res is res0 else i
            u.path = GuidanceReference(res.waypoints_m, speed, self.dt_s, self.horizon_steps,
                                       self.turn_accel_m_s2, st.guidance_lookahead_m,
                                       corridor_m=world.lanes[lane].margin_m, speed_min_m_s=self.speed_min_m_s)
        elif u.path is not None and u.holding is None and not map_changed and str(res.status) not in UNREACHABLE:
            # e.g. start_blocked while skimming a lane margin: the previous path is still valid
            log.debug("UAV %d: re-plan %s; keeping the previous path", i, res.status)
        else:
            # No path (enclosed, goal walled in): never hold a course into an obstacle, never fly a
            # circle that does not fit: the fitted holding pattern, else retrace (sticky, see step)
            held = u.holding is not None and isinstance(u.path, HoldingReference)
            keep = held and self._still_fits(u.path, world)
            if not keep:
                vi = v[i] if float(np.linalg.norm(v[i])) > 1e-6 else self.course_dirs[i] * speed
                self._enter_holding(i, pi, vi, t_s, world, p)
            else:
                u.hold_version = world.version
            u.hold_sticky = str(res.status) in UNREACHABLE

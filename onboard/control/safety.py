"""Safety filter between the MPC and the autopilot: separation and clearance as constraints, every mode.

The MPC (:mod:`onboard.control.mpc`) plans against *soft* obstacle half-planes and knows no
other UAV; the paper's priority box (Section IV-C) acts only in danger mode.  This filter
is the last step of every control cycle, in every mode (assembly, safe, danger, single
file, loiter, 2-D and 3-D): it returns the command closest to the MPC's that keeps a set of
*control barrier functions* (CBFs) non-decreasing fast enough, and the MPC's command itself
whenever that already does (then it is bit-identical, and the filter costs a few vector
operations).

Method: discrete-time CBFs (Agrawal and Sreenath, RSS 2017) on the barrier functions below,
in a QP (Ames et al., "Control barrier function based quadratic programs", 2017)::

    min |u - u_mpc|^2   s.t.  h(x_{k+1}(u)) >= (1 - gamma) h(x_k)   for every barrier h,
                              |u| <= a_max (the MPC's inscribed polygon),
                              speed band at x_{k+1} (the MPC's linearised rows),

with ``x_{k+1}(u)`` the double integrator over one control period, each barrier linearised
about the current candidate and the QP re-solved (at most :attr:`SafetySettings.iterations`
times) until the true barriers hold.  If they cannot all hold (the limits leave no
command), quadratic slack penalties (weights 1e4 separation, 1e8 walls) give the least violation, spread
over the violated pairs rather than put on one of them, and the step is counted
(:attr:`SafetyFilter.slack_steps`): the last resort is recorded, never silent.

Barriers: *backup* barriers (Gurriet et al., "Scalable safety-critical control of robotic
systems", 2020; Chen et al., "Backup control barrier functions", 2021): the barrier is the
clearance left if the UAV flew a fixed backup manoeuvre from the state, maximised over a few
backups; ``m`` is :attr:`SafetySettings.margin_m`, a tracking allowance.

* **Separation** from each neighbour: the pair's smallest distance over
  :attr:`SafetySettings.backup_horizon_s` if *both* fly the same backup, minus
  ``separation_min_m + m``.  Backups: both brake to a stop (multicopters, braking at
  ``a_turn``), else both turn right at ``a_turn`` at constant speed (the rules of the air) or
  both hold course (exact over all future time).  The first is preferred near a tie
  (:data:`_OPTION_BIAS_M`) so that both members of a pair pick the same.  Decentralised as in
  Wang, Ames and Egerstedt ("Safety barrier certificates for collisions in multirobot systems",
  IEEE T-RO 2017): each UAV takes its share of the constraint, assuming the neighbour does the
  same (every UAV runs this filter); the shares sum to :attr:`SafetySettings.share_sum` (> 1: a
  margin for neighbour states extrapolated over the link).  A fixed-wing UAV is never asked to
  slow below ``speed_min_m_s``: its backups turn.
* **Clearance**, one joint barrier for all keep-out polygons (2-D; in 3-D the cuboids at the
  UAV's height, as prisms): the best of a full circle to the right, one to the left (radius
  ``|v|^2 / a_turn``: flown forever, it never meets an obstacle), holding course over the range
  a circle at ``v_max`` spans, and (multicopters) braking to a stop: its clearance from the
  nearest buffer, minus ``m``.  One barrier for all obstacles, so a gap between two walls is not
  left by turning away from one into the other.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray

from onboard.control.constraints import ball_normals
from onboard.control.escape import (
    SWING_TOL_RAD,
    EscapePlan,
    plan_command,
    plan_track,
    remaining_swing_rad,
    search_plan,
    swing_ends_within,
)
from onboard.control.mpc import VehicleLimits
from onboard.geometry.planar import ConvexPolygon
from onboard.settings import SettingError, require_int_range, require_nonnegative, require_positive

__all__ = [
    "SafetySettings", "SafetyFilter", "SafetyStep", "separation_barrier", "backup_positions", "min_distance_along",
    "backup_options", "closest_approach", "polygon_gap", "segment_gap", "circle_gap",
]

FloatArray = NDArray[np.float64]
#: a point of the plane: a 2-vector (or its first two components)
Vector2 = FloatArray | tuple[float, float]

#: weights of the barriers' slacks: a wall outranks the separation margin (a lexicographic order in practice)
_SLACK_WEIGHT = 1.0e4
_OBSTACLE_WEIGHT = 1.0e8
#: handicap of every joint backup but the first (right turn), m: a tie goes the same way for both UAVs
_OPTION_BIAS_M = 2.0
_BIG = 1.0e9
#: a searched escape is committed at the first that clears the buffers by this much more than the margin, m (else the
#: one that clears most): one at the barrier's zero would be lost at the next step's linearisation
_PLAN_RESERVE_M = 2.0
#: with every escape violated, a searched escape replaces the best one only if it is better by this much, m
_RECOVER_HYSTERESIS_M = 1.0
#: footprints whose edge normals the searched escape's clearance keeps (a map's worth; cleared when full)
_NORMALS_CACHE_SIZE = 256


@dataclass(frozen=True)
class SafetySettings:
    """The safety filter's settings (scenario key ``safety:``).

    Attributes
    ----------
    enabled:
        Off: the MPC's command goes to the autopilot unfiltered (for comparisons only).
    separation_min_m:
        No two UAVs closer than this, m (default 8 m: the paper's fixed-wing UAVs).
    margin_m:
        Tracking allowance added to the separation and to every keep-out buffer, m.
    decay:
        Discrete-time CBF rate ``gamma`` in (0, 1]: how fast a barrier may fall towards 0
        per control period (smaller: earlier and gentler).
    share_sum:
        Sum of the two UAVs' shares of a separation constraint (>= 1; above 1 each does more
        than half, a margin for extrapolated neighbour states).
    neighbour_range_m, obstacle_range_m:
        Neighbours and obstacles farther than this get no constraint, m.
    turn_accel_fraction:
        ``a_turn`` of the turn-away barrier as a fraction of ``accel_max_m_s2``.
    brake_speed_fraction:
        An airframe whose ``speed_min_m_s`` is at most this fraction of ``speed_max_m_s`` can
        brake (multicopter) and also uses the braking barrier.
    iterations:
        Re-linearisations of the barriers per step (each one small QP).
    backup_horizon_s, backup_samples:
        How long the pair backup manoeuvre is checked, s, and at how many instants (the
        distance between instants is the exact closest approach of the linear interpolation).
    obstacle_decay:
        ``gamma`` of the clearance barrier (1: the filter acts only where the MPC's command would leave no
        escape; the MPC's own obstacle constraints and the curvature-limited guidance keep the clearance
        before that).
    spiral_escapes:
        Fixed wings faster than ``speed_min_m_s`` also escape obstacles by turning while slowing to it (a
        spiral into the circle at ``v_min``, the tightest): the escape of a UAV that enters an enclosure at
        cruise speed.
    barrier_cap_m:
        The separation barriers are saturated at this value, m (``min(h, cap)``: the same safe set; a pair
        whose escapes all keep more than this is not looked at further).
    qp_iter_limit:
        DAQP's iteration cap per QP (a QP stopped at it flies the MPC's command and counts as a slack step).
    ray_escape:
        Offer the obstacle backup "hold course" (below), a heuristic: it is not a whole escape (nothing is
        checked after its ray), so a UAV may fly on it into a dead end; without it every obstacle backup is a
        whole escape.  On by default: measured on the campaign's field family (20 scenes, seed 0) 90 % pass
        with it, 60 % without (the whole escapes alone keep the UAVs off the lanes the planner found).
    ray_turn_radii:
        The obstacle backup "hold course" needs this many turn radii (at the current speed) of clear course
        ahead (a heuristic: nothing is checked after the ray; the "ahead" backup is the whole escape).
    ahead_escape:
        Offer the obstacle backup "ahead" (below); off in the ``486`` profile (its search does not fit the
        cycle's operation budget).
    ahead_turn_radii:
        The obstacle backup "ahead": hold course for up to this many turn radii (at the current speed),
        then circle (right or left) forever.  The turn point is committed once chosen (a point in the map),
        so the backup of the next state, holding course, is the rest of the same one (an invariant family, as
        the plain circles are): a gap narrower than a turn circle is entered only with room to circle beyond.
    searched_escape:
        Fixed wings: when no other obstacle backup is clear, search a *swing, brake-turn, floor circle* escape
        (:mod:`onboard.control.escape`) at ``hard_turn_fraction`` of ``accel_max_m_s2`` and commit it as one more
        backup (a policy of the state: an invariant family): the escape of a UAV at cruise speed in a box or a
        dead end narrower than the ``a_turn`` circles.  Off in the ``486`` profile (its search does not fit the
        cycle's operation budget).
    hard_turn_fraction:
        The searched escape's acceleration as a fraction of ``accel_max_m_s2`` (at most the acceleration polygon's
        inscribed radius); its floor circle has the radius ``v_min^2 / (fraction a_max)``.
    """

    enabled: bool = True
    separation_min_m: float = 8.0
    margin_m: float = 0.5
    decay: float = 0.5
    share_sum: float = 1.2
    neighbour_range_m: float = 400.0
    obstacle_range_m: float = 200.0
    turn_accel_fraction: float = 0.8
    brake_speed_fraction: float = 0.15
    iterations: int = 3
    backup_horizon_s: float = 5.0
    backup_samples: int = 10
    ray_escape: bool = True
    ray_turn_radii: float = 1.0
    ahead_escape: bool = True
    ahead_turn_radii: float = 6.0
    obstacle_decay: float = 1.0
    qp_iter_limit: int = 100
    barrier_cap_m: float = 8.0
    spiral_escapes: bool = True
    searched_escape: bool = True
    hard_turn_fraction: float = 0.95

    def __post_init__(self) -> None:
        require_nonnegative(self, "separation_min_m", "margin_m")
        require_positive(self, "neighbour_range_m", "obstacle_range_m", "backup_horizon_s", "ray_turn_radii", "ahead_turn_radii",
                         "barrier_cap_m")
        require_int_range(self, "backup_samples", 4, 400)
        if not 0.0 < self.decay <= 1.0:
            raise SettingError("decay", f"expected 0 < decay <= 1, got {self.decay}")
        if not 0.0 < self.obstacle_decay <= 1.0:
            raise SettingError("obstacle_decay", f"expected 0 < obstacle_decay <= 1, got {self.obstacle_decay}")
        if not 1.0 <= self.share_sum <= 2.0:
            raise SettingError("share_sum", f"expected 1 <= share_sum <= 2, got {self.share_sum}")
        if not 0.0 < self.hard_turn_fraction <= 1.0:
            raise SettingError("hard_turn_fraction", f"expected (0, 1], got {self.hard_turn_fraction}")
        if not 0.0 < self.turn_accel_fraction <= 1.0:
            raise SettingError("turn_accel_fraction", f"expected (0, 1], got {self.turn_accel_fraction}")
        if not 0.0 <= self.brake_speed_fraction < 1.0:
            raise SettingError("brake_speed_fraction", f"expected [0, 1), got {self.brake_speed_fraction}")
        require_int_range(self, "qp_iter_limit", 4, 10_000)
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 10):
            raise SettingError("iterations", f"expected an integer 1..10, got {self.iterations}")


@dataclass(frozen=True)
class SafetyStep:
    """What one filter step did.

    Attributes
    ----------
    accel_m_s2:
        The command to fly.
    changed:
        The MPC's command was modified.
    slack:
        The barriers could not all hold (least violation flown).
    min_barrier:
        The smallest barrier value after the step (m for clearance, m/s for separation; < 0: violated).
    """

    accel_m_s2: FloatArray
    changed: bool
    slack: bool
    min_barrier: float


def backup_positions(p: FloatArray, v: FloatArray, times_s: FloatArray, turn_accel_m_s2: float,
                     brake_accel_m_s2: float | None, turn: int = -1) -> FloatArray:
    """Positions of UAVs flying a backup manoeuvre from ``p``, ``v`` (K, dim) at ``times_s`` (T,): (T, K, dim).

    Backups: brake to a stop at ``brake_accel_m_s2`` (when given: multicopters); else a level turn at
    ``turn_accel_m_s2`` and constant speed, to the right (``turn=-1``), to the left (``+1``), or
    straight on (``0``).  In 3-D the vertical speed brakes to zero at half the turn acceleration.
    """
    t = times_s[:, None, None]
    dim = p.shape[1]
    if brake_accel_m_s2 is not None:
        speed = np.linalg.norm(v, axis=1)
        t_stop = speed / brake_accel_m_s2
        tt = np.minimum(t, t_stop[None, :, None])
        unit = v / np.maximum(speed, 1e-9)[:, None]
        out: FloatArray = p[None] + v[None] * tt - 0.5 * brake_accel_m_s2 * unit[None] * tt * tt
        return out
    if turn == 0:
        out = p[None] + v[None] * t
        if dim == 3:
            out[:, :, 2] = _vertical_brake(p[:, 2], v[:, 2], times_s, 0.5 * turn_accel_m_s2)
        return out
    vh = v[:, :2]
    speed = np.linalg.norm(vh, axis=1)
    omega = turn_accel_m_s2 / np.maximum(speed, 1e-3)  # rad/s
    wt = omega[None, :] * times_s[:, None]  # (T, K)
    sin_t, one_cos = np.sin(wt), (1.0 - np.cos(wt)) * turn
    inv = 1.0 / omega[None, :]
    # the integral of the rotation by turn * wt applied to the horizontal velocity
    dx = inv * (sin_t * vh[None, :, 0] - one_cos * vh[None, :, 1])
    dy = inv * (one_cos * vh[None, :, 0] + sin_t * vh[None, :, 1])
    out = np.repeat(p[None], len(times_s), axis=0)
    out[:, :, 0] += dx
    out[:, :, 1] += dy
    if dim == 3:
        out[:, :, 2] = _vertical_brake(p[:, 2], v[:, 2], times_s, 0.5 * turn_accel_m_s2)
    return out


def _vertical_brake(z: FloatArray, vz: FloatArray, times_s: FloatArray, a_z: float) -> FloatArray:
    tz = np.minimum(times_s[:, None], (np.abs(vz) / a_z)[None, :])
    out: FloatArray = z[None, :] + vz[None, :] * tz - 0.5 * np.sign(vz)[None, :] * a_z * tz * tz
    return out


def min_distance_along(rel_m: FloatArray) -> FloatArray:
    """Smallest distance from the origin of the piecewise-linear relative tracks ``rel_m`` (T, ..., dim): (...)."""
    a, b = rel_m[:-1], rel_m[1:]
    e = b - a
    ee = np.einsum("...d,...d->...", e, e)
    s = np.clip(-np.einsum("...d,...d->...", a, e) / np.maximum(ee, 1e-12), 0.0, 1.0)
    q = a + s[..., None] * e
    out: FloatArray = np.sqrt(np.einsum("...d,...d->...", q, q)).min(axis=0)
    return out


def backup_options(brake_accel_m_s2: float | None) -> tuple[int, ...]:
    """The joint backups of a pair: both brake (multicopters), else both turn right (the rules of the air) or both
    hold course (checked over all future time, :func:`closest_approach`).

    A left turn is not offered: a UAV with two neighbours would be asked to turn right for one pair
    and left for the other (measured: the 3- and 5-UAV swaps of tests/test_safety_filter.py then pass
    within 5-8 m).
    """
    return (0,) if brake_accel_m_s2 is not None else (-1, 0)


def closest_approach(dp: FloatArray, dv: FloatArray) -> FloatArray:
    """Closest approach over all future time of pairs holding their velocities, m: (..., dim) -> (...)."""
    vv = np.einsum("...d,...d->...", dv, dv)
    t = np.maximum(0.0, -np.einsum("...d,...d->...", dp, dv) / np.maximum(vv, 1e-12))
    q = dp + dv * t[..., None]
    out: FloatArray = np.sqrt(np.einsum("...d,...d->...", q, q))
    return out


def separation_barrier(
    p: FloatArray, v: FloatArray, others_p: FloatArray, others_v: FloatArray, d_min_m: float, times_s: FloatArray,
    turn_accel_m_s2: float, brake_accel_m_s2: float | None,
) -> FloatArray:
    """Backup barrier of pairs, m: the best joint backup's smallest distance over ``times_s``, minus ``d_min_m``.

    ``p``, ``v`` (dim,): this UAV; ``others_p``, ``others_v`` (K, dim): the neighbours.  The joint
    backups (:func:`backup_options`) are the same manoeuvre for both UAVs, so both members of a pair
    compute the same barrier from the same states.
    """
    best = np.full(others_p.shape[0], -np.inf)
    for turn in backup_options(brake_accel_m_s2):
        if turn == 0 and brake_accel_m_s2 is None:
            best = np.maximum(best, closest_approach(p[None, :] - others_p, v[None, :] - others_v))
            continue
        own = backup_positions(p[None, :], v[None, :], times_s, turn_accel_m_s2, brake_accel_m_s2, turn)
        nb = backup_positions(others_p, others_v, times_s, turn_accel_m_s2, brake_accel_m_s2, turn)
        best = np.maximum(best, min_distance_along(own - nb))
    out: FloatArray = best - d_min_m
    return out


def polygon_gap(point_m: Vector2, vertices_m: FloatArray) -> float:
    """Signed distance from a point to a convex polygon (counter-clockwise vertices), m: < 0 inside.

    Scalar arithmetic over the few vertices of a footprint (numpy's per-call overhead was most of the filter's
    time near walls); the same operations in the same order as the vectorised form, so the same bits."""
    px, py = float(point_m[0]), float(point_m[1])
    vs = vertices_m.tolist()
    n = len(vs)
    best = math.inf
    inside = True
    x1, y1 = vs[0]
    for i in range(n):
        x0, y0 = x1, y1
        x1, y1 = vs[i + 1] if i + 1 < n else vs[0]
        ex, ey = x1 - x0, y1 - y0
        rx, ry = px - x0, py - y0
        t = (rx * ex + ry * ey) / max(ex * ex + ey * ey, 1e-12)
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        dx, dy = px - (x0 + t * ex), py - (y0 + t * ey)
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
        if ex * ry - ey * rx < 0.0:
            inside = False
    d = math.sqrt(best)
    return -d if inside else d


def segment_gap(a_m: Vector2, b_m: Vector2, vertices_m: FloatArray) -> float:
    """Signed distance from the segment a-b to a convex polygon, m (< 0: it crosses; minus the deepest point's depth)."""
    ax, ay = float(a_m[0]), float(a_m[1])
    bx, by = float(b_m[0]), float(b_m[1])
    dx, dy = bx - ax, by - ay
    vs = vertices_m.tolist()
    n = len(vs)
    # Cyrus-Beck: the part of the segment inside every edge's half-plane (left of each CCW edge)
    t_in, t_out = 0.0, 1.0
    crosses = True
    for k in range(n):
        x0, y0 = vs[k]
        x1, y1 = vs[k + 1] if k + 1 < n else vs[0]
        ex, ey = x1 - x0, y1 - y0
        num = ex * (ay - y0) - ey * (ax - x0)  # >= 0: a inside edge k
        den = ex * dy - ey * dx
        if abs(den) < 1e-12:
            if num < 0.0:
                crosses = False
                break
            continue
        t = -num / den
        if den > 0.0:
            t_in = max(t_in, t)
        else:
            t_out = min(t_out, t)
        if t_in > t_out:
            crosses = False
            break
    if crosses:
        s = 0.5 * (t_in + t_out)
        return polygon_gap((ax + s * dx, ay + s * dy), vertices_m)  # < 0: the chord's middle, about its deepest point
    best = min(polygon_gap((ax, ay), vertices_m), polygon_gap((bx, by), vertices_m))
    # the vertices' projections onto the segment, as a numpy product (BLAS: kept as it was, bit for bit)
    d = np.array((dx, dy))
    dd = max(float(d @ d), 1e-12)
    ts = np.clip((vertices_m - np.array((ax, ay))) @ d / dd, 0.0, 1.0).tolist()
    m2 = math.inf
    for (x0, y0), t in zip(vs, ts, strict=True):
        qx, qy = x0 - (ax + t * dx), y0 - (ay + t * dy)
        d2 = qx * qx + qy * qy
        if d2 < m2:
            m2 = d2
    return min(best, math.sqrt(m2))


def circle_gap(centre_m: Vector2, radius_m: float, vertices_m: FloatArray) -> float:
    """Clearance of a full circle from a convex polygon, m (< 0: they intersect)."""
    dc = polygon_gap(centre_m, vertices_m)
    if dc >= 0.0:
        return dc - radius_m
    cx, cy = float(centre_m[0]), float(centre_m[1])
    far = 0.0
    for x0, y0 in vertices_m.tolist():
        dx, dy = x0 - cx, y0 - cy
        d2 = dx * dx + dy * dy
        if d2 > far:
            far = d2
    return radius_m - math.sqrt(far)  # the circle around the whole polygon: clear if it encloses it


class SafetyFilter:
    """One UAV's safety filter (lifecycle: construct, then :meth:`step` every control period).

    Parameters
    ----------
    index:
        This UAV's row in the fleet state.
    dim:
        2 or 3.
    dt_s:
        Control period, s.
    limits:
        The vehicle limits (the MPC's).
    settings:
        :class:`SafetySettings`.
    polygon_sides:
        Sides of the acceleration/speed polygons (the MPC's, so the filter never asks for more).
    """

    def __init__(self, index: int, dim: int, dt_s: float, limits: VehicleLimits, settings: SafetySettings,
                 polygon_sides: int = 16) -> None:
        self.index, self.dim, self.dt_s = index, dim, float(dt_s)
        self.limits, self.settings = limits, settings
        self._normals, kf = ball_normals(dim, polygon_sides if dim == 2 else 32)
        self._a_in = limits.accel_max_m_s2 * kf
        self._v_in = limits.speed_max_m_s * kf
        self._turn = settings.turn_accel_fraction * limits.accel_max_m_s2
        can_brake = limits.speed_min_m_s <= settings.brake_speed_fraction * limits.speed_max_m_s
        self._brake = self._turn if can_brake else None
        self._d_min = settings.separation_min_m + settings.margin_m
        self._times = np.linspace(0.0, settings.backup_horizon_s, settings.backup_samples + 1)
        # obstacle backups: turn right, left, hold course (and brake): a full circle at v_max spans 2 R_max
        ray = ("straight",) if settings.ray_escape else ()
        ahead = ("ahead",) if settings.ahead_escape else ()
        self._obs_opts: tuple[str, ...] = ("right", "left") + ray + ahead + (("brake",) if self._brake is not None else ())
        if settings.spiral_escapes and self._brake is None and limits.speed_min_m_s > 0.0:
            self._obs_opts += ("spiral_right", "spiral_left")
        if settings.searched_escape and self._brake is None and limits.speed_min_m_s > 0.0:
            self._obs_opts += ("searched",)
        self._k_searched = self._obs_opts.index("searched") if "searched" in self._obs_opts else None
        self._normals_cache: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}
        #: the searched escape's acceleration (inside the polygon the QP keeps), its committed plan, its swing latch
        self._a_hard = min(settings.hard_turn_fraction * limits.accel_max_m_s2, self._a_in)
        self._plan: EscapePlan | None = None
        #: the swing latch now, and for the states after this step (the swing ends at the step where what is left of
        #: it is flown within the step: plan_command then finishes it, and the next state starts the turn)
        self._swing_done = False
        self._row_latch = False
        #: plans committed (searches that found one) and searches that found none
        self.plans_committed = 0
        self.plan_searches_failed = 0
        # slowing while turning: the rest of the acceleration polygon, with the filter's 10 % reserve
        self._spiral_decel = 0.9 * math.sqrt(max(limits.accel_max_m_s2**2 - self._turn**2, 0.0))
        # obstacles within reach of any backup: the longest leg ahead, then a full circle (2 R), at the speed
        # after one step at most (_reach_m)
        #: the "ahead" backup's legs to try when committing, in turn radii (shortest first)
        self._ahead_legs = tuple(0.5 * k for k in range(1, int(2.0 * settings.ahead_turn_radii) + 1))
        #: the committed "ahead" backup: its turn point (ENU, m) and side (+1 left, -1 right)
        self._commit: tuple[float, float, float] | None = None
        #: steps whose command was modified / that needed the slack (no command kept every barrier)
        self.interventions = 0
        self.slack_steps = 0
        #: smallest barrier value seen (after the step)
        self.min_barrier = math.inf
        self.last_detail: dict[str, FloatArray] = {}
        self._last_escape = 0
        #: the backup last shown clear: (option, its shape then, its clearance then, the polygons)
        self._escape_cert: tuple[int, tuple[float, ...], float, list[FloatArray]] | None = None
        self._keep: Sequence[ConvexPolygon] | None = None
        self._keep_boxes = np.zeros((0, 4))

    # ------------------------------------------------------------------ barriers
    def _next(self, p: FloatArray, v: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        dt = self.dt_s
        return p + v * dt + 0.5 * dt * dt * u, v + u * dt

    def _sep_batch(self, own: FloatArray, nb_now: FloatArray, nb_next: FloatArray, with_now: bool,
                   only: set[int] | None = None) -> FloatArray:
        """Pair barriers of own states ``own`` (B, 2 dim) against the neighbours (K, 2 dim), per joint backup: (O, B, K).

        With ``with_now`` the first own row is the state now (against ``nb_now``), the rest are next
        states (against ``nb_next``); else all rows are next states.  Every backup but the first (the
        right turn, or braking) is handicapped by :data:`_OPTION_BIAS_M`, so that near a tie both members
        of a pair take the same one.
        """
        d = self.dim
        opts = backup_options(self._brake)
        out = np.empty((len(opts), own.shape[0], nb_now.shape[0]))
        if nb_now.shape[0] == 0:
            return out
        t = self._times
        for o, turn in enumerate(opts):
            if only is not None and o not in only:  # not needed (the finite differences of the chosen backups)
                out[o] = -np.inf
                continue
            if turn == 0 and self._brake is None:  # holding course: exact, over all future time
                dp = own[:, None, :d] - nb_next[None, :, :d]
                dv = own[:, None, d:] - nb_next[None, :, d:]
                if with_now:
                    dp[0] = own[0, :d] - nb_now[:, :d]
                    dv[0] = own[0, d:] - nb_now[:, d:]
                out[o] = closest_approach(dp, dv)
            else:
                mine = backup_positions(own[:, :d], own[:, d:], t, self._turn, self._brake, turn)  # (T, B, d)
                theirs = backup_positions(nb_next[:, :d], nb_next[:, d:], t, self._turn, self._brake, turn)
                rel = mine[:, :, None, :] - theirs[:, None, :, :]  # (T, B, K, d)
                if with_now:
                    rel[:, 0] = mine[:, 0, None, :] - backup_positions(nb_now[:, :d], nb_now[:, d:], t, self._turn,
                                                                       self._brake, turn)
                out[o] = min_distance_along(rel)
            out[o] -= self._d_min + (_OPTION_BIAS_M if o else 0.0)
        # saturated (a barrier min(h, cap) has the same safe set): pairs far from any conflict constrain nothing
        np.minimum(out, self.settings.barrier_cap_m, out=out)
        return out

    def _obstacle_options(self, p: FloatArray, v: FloatArray, footprints: Sequence[FloatArray],
                          only: int | None = None, boxes: FloatArray | None = None, now: bool = False) -> FloatArray:
        """Clearance of each backup from the nearest obstacle, m: (O,) (turn right, turn left, ahead[, brake][, spirals]).

        Every backup is a whole escape, flown forever without meeting an obstacle: the turns are full circles at
        the current speed; "ahead" holds course to the committed turn point (:meth:`_commit_ahead`), then
        circles; braking (multicopters) to the stop point; the spirals slow to ``v_min`` while turning.  Saturated at
        :attr:`SafetySettings.barrier_cap_m` (the same safe set): obstacles are visited nearest bounding box
        first and the search stops where no farther one can matter.  ``now``: the state is this step's (the searched
        escape's swing latch of now, else the one of the states after the step).
        """
        cap = self.settings.barrier_cap_m + self.settings.margin_m
        vh = v[:2]
        sp = float(np.linalg.norm(vh))
        ph = p[:2]
        if boxes is None:
            boxes = _boxes_of(footprints)
        if sp < 1e-3:
            g = _min_gap(partial(polygon_gap, ph), footprints, _box_gap(ph, boxes), cap)
            return np.full(len(self._obs_opts), g) - self.settings.margin_m
        r = sp * sp / self._turn
        left = np.array([-vh[1], vh[0]]) / sp
        out = []
        for k, opt in enumerate(self._obs_opts):
            if only is not None and k != only:
                out.append(-math.inf)
                continue
            if opt.startswith("spiral"):
                out.append(self._spiral_gap(ph, vh, 1.0 if opt == "spiral_left" else -1.0, footprints, boxes, cap))
                continue
            if opt == "searched":
                out.append(-math.inf if self._plan is None else
                           self._plan_gap(ph, vh, self._plan, self._swing_done if now else self._row_latch, footprints,
                                          boxes, cap))
                continue
            if opt == "ahead":
                cm = self._commit
                if cm is None:
                    out.append(-math.inf)
                    continue
                out.append(self._ahead_gap(ph, vh, cm, footprints, boxes, cap))
                continue
            if opt in ("brake", "straight"):
                if opt == "brake":
                    assert self._brake is not None
                    end = ph + vh * (sp / (2.0 * self._brake))
                else:
                    end = ph + vh / sp * (self.settings.ray_turn_radii * r + self.settings.margin_m)
                length = float(np.linalg.norm(end - ph))
                out.append(_min_gap(partial(segment_gap, ph, end), footprints, _box_gap(ph, boxes) - length, cap))
            else:
                c = ph + (left if opt == "left" else -left) * r
                out.append(_min_gap(partial(circle_gap, c, r), footprints, _box_gap(c, boxes) - r, cap))
        return np.asarray(out) - self.settings.margin_m

    def _backup_command(self, p: FloatArray, v: FloatArray, k: int) -> FloatArray:
        """The command that flies obstacle escape ``k`` from ``p``, ``v``: a turn at ``a_turn`` (the circles), the
        arc's own turn rate (``ahead``), a turn while slowing (the spirals), braking, holding course; level (3-D:
        the climb rate braked)."""
        d = self.dim
        vh = v[:2]
        sp = float(np.hypot(vh[0], vh[1]))
        u = np.zeros(d)
        if d == 3:
            u[2] = float(np.clip(-v[2] / self.dt_s, -0.5 * self._turn, 0.5 * self._turn))
        if sp < 1e-3:
            return u
        unit = vh / sp
        left = np.array([-unit[1], unit[0]])
        opt = self._obs_opts[k]
        if opt in ("right", "left"):
            u[:2] = (1.0 if opt == "left" else -1.0) * self._turn * left
        elif opt.startswith("spiral"):
            u[:2] = (1.0 if opt == "spiral_left" else -1.0) * self._turn * left - self._spiral_decel * unit
        elif opt == "brake":
            assert self._brake is not None
            u[:2] = -min(self._brake, sp / self.dt_s) * unit
        elif opt == "straight":
            pass  # hold course (level)
        elif opt == "searched" and self._plan is not None:
            lat, lon = plan_command(self._plan, vh, self.dt_s, self._swing_done)
            u[:2] = lat * left + lon * unit
        elif opt == "ahead" and self._commit is not None:
            cx, cy = self._commit[0] - float(p[0]), self._commit[1] - float(p[1])
            dist = math.hypot(cx, cy)
            if dist < 1e-6:  # at the turn point: the circle
                u[:2] = self._commit[2] * self._turn * left
            else:
                th = math.atan2(float(unit[0]) * cy - float(unit[1]) * cx, float(unit[0]) * cx + float(unit[1]) * cy)
                # the arc's curvature 2 sin(th) / dist, its centripetal acceleration v^2 times that
                u[:2] = sp * sp * 2.0 * math.sin(th) / dist * left
        return u

    def _reach_m(self, speed_m_s: float) -> float:
        """How far from the UAV an obstacle can meet a backup of the next state, m: the longest "ahead" leg and a
        full circle (2 R) at the speed after one step at full acceleration, plus the margins (at least
        :attr:`SafetySettings.obstacle_range_m`)."""
        st = self.settings
        v1 = min(speed_m_s + self.limits.accel_max_m_s2 * self.dt_s, self.limits.speed_max_m_s)
        return max(st.obstacle_range_m, (st.ahead_turn_radii * 1.6 + 2.0) * v1 * v1 / self._turn + 2.0 * st.margin_m
                   + v1 * self.dt_s)

    def _ahead_gap(self, ph: FloatArray, vh: FloatArray, target: tuple[float, float, float],
                   footprints: Sequence[FloatArray], boxes: FloatArray, cap: float, floor_m: float = -math.inf) -> float:
        """Clearance (capped, before the margin) of the "ahead" backup to ``target`` = (x, y, side) from ``ph``,
        ``vh``: the circular arc tangent to the velocity through the point (a straight leg when it lies on the
        course), flown at constant speed, then the turn circle to ``side`` (+1 left) at the point, m.

        The arc is checked as 8 chords, less their sagitta (a lower bound); -inf where the point is behind, or
        the arc is tighter than the turn circle.  Where the circle alone is below ``floor_m`` the leg is not
        looked at (the result is then only an upper bound, below the floor)."""
        sp = math.hypot(float(vh[0]), float(vh[1]))
        ux, uy = float(vh[0]) / sp, float(vh[1]) / sp
        x0, y0 = float(ph[0]), float(ph[1])
        cx, cy = target[0] - x0, target[1] - y0
        dist = math.hypot(cx, cy)
        r = sp * sp / self._turn
        if dist < 1e-6:
            ex, ey, dx, dy, pts, sag = x0, y0, ux, uy, None, 0.0
        else:
            th = math.atan2(ux * cy - uy * cx, ux * cx + uy * cy)  # from the course to the point, rad
            if abs(th) >= 0.5 * math.pi or dist < 2.0 * r * abs(math.sin(th)):
                return -math.inf  # behind, or an arc tighter than the turn circle
            ex, ey = target[0], target[1]
            c2, s2 = math.cos(2.0 * th), math.sin(2.0 * th)
            dx, dy = c2 * ux - s2 * uy, s2 * ux + c2 * uy  # the arc's end direction
            if abs(th) < 1e-9:
                pts, sag = np.array([[x0, y0], [ex, ey]]), 0.0
            else:
                ra = dist / (2.0 * abs(math.sin(th)))
                sg = 1.0 if th > 0.0 else -1.0
                ccx, ccy = x0 - sg * ra * uy, y0 + sg * ra * ux  # the arc's centre
                a = np.linspace(0.0, 2.0 * th, 9)
                rx, ry = x0 - ccx, y0 - ccy
                pts = np.stack([ccx + np.cos(a) * rx - np.sin(a) * ry, ccy + np.sin(a) * rx + np.cos(a) * ry], axis=1)
                sag = ra * (1.0 - math.cos(th / 8.0))
        side = target[2]
        centre = np.array([ex - side * r * dy, ey + side * r * dx])
        g = _min_gap(partial(circle_gap, centre, r), footprints, _box_gap(centre, boxes) - r, cap)
        if pts is not None and g > floor_m:  # (below the floor the leg cannot help)
            lower = _box_box_gap(pts.min(axis=0) - sag, pts.max(axis=0) + sag, boxes)
            g = min(g, _min_gap(partial(_chain_gap, pts), footprints, lower, g + sag) - sag)
        return g

    def _commit_ahead(self, p: FloatArray, v: FloatArray, footprints: Sequence[FloatArray], boxes: FloatArray,
                      lane_m: FloatArray | None) -> bool:
        """Commit the "ahead" backup from ``p``, ``v``: the nearest turn point (right turn first) whose whole escape
        clears every footprint by the margin, among points on the course and on the planned path ``lane_m``
        (polyline, ENU m) at 0.5, 1, ... :attr:`SafetySettings.ahead_turn_radii` turn radii ahead; False (nothing
        committed) when none does."""
        vh = v[:2]
        sp = float(np.hypot(vh[0], vh[1]))
        if sp < 1e-3:
            return False
        r = sp * sp / self._turn
        cap = self.settings.barrier_cap_m + self.settings.margin_m
        legs = [frac * r for frac in self._ahead_legs]
        points = [p[:2] + vh / sp * leg for leg in legs]
        if lane_m is not None and len(lane_m) >= 2:
            points = _along_polyline(lane_m, p[:2], legs) + points
        for q, side in ((q, side) for q in points for side in (-1.0, 1.0)):
            if math.hypot(float(q[0] - p[0]), float(q[1] - p[1])) > self.settings.ahead_turn_radii * r:
                continue  # beyond the reach the obstacles were gathered for (_reach_m)
            t = (float(q[0]), float(q[1]), side)
            if self._ahead_gap(p[:2], vh, t, footprints, boxes, cap, self.settings.margin_m) - self.settings.margin_m >= 0.0:
                self._commit = t
                return True
        return False

    def _pairs_at_cap(self, three: list[list[float]], nb: list[list[float]], nb1: list[list[float]]) -> list[bool]:
        """Per neighbour: whether its pair barrier is at the cap in all three rows (now / coasting / MPC), judged
        by the hold-course escape (exact) or a lower bound of the first backup: both flying it, the relative
        displacement after ``t`` is at most ``t |dv|`` plus, for turns at rates ``w = a_turn / |v|``,
        ``min(|v_i|, |v_j|) |w_i - w_j| t^2 / 2``; the vertical braking and the braking backup are 1-Lipschitz
        in the velocity."""
        d, t = self.dim, self.settings.backup_horizon_s
        cap = self.settings.barrier_cap_m + self._d_min
        turn, fixed_wing = self._turn, self._brake is None
        out = []
        three_d = d == 3
        for j in range(len(nb)):
            ok = True
            for r, own in enumerate(three):
                o = nb[j] if r == 0 else nb1[j]
                px, py, vx, vy = own[0] - o[0], own[1] - o[1], own[d] - o[d], own[d + 1] - o[d + 1]
                pz, vz = (own[2] - o[2], own[5] - o[5]) if three_d else (0.0, 0.0)
                vv = vx * vx + vy * vy + vz * vz
                tc = max(0.0, -(px * vx + py * vy + pz * vz) / vv) if vv > 1e-12 else 0.0
                if math.sqrt((px + vx * tc) ** 2 + (py + vy * tc) ** 2 + (pz + vz * tc) ** 2) - _OPTION_BIAS_M >= cap:
                    continue
                disp = t * (math.sqrt(vx * vx + vy * vy) + abs(vz))
                if fixed_wing:
                    s_own = max(math.hypot(own[d], own[d + 1]), 1e-3)
                    s_nb = max(math.hypot(o[d], o[d + 1]), 1e-3)
                    disp += min(s_own, s_nb) * abs(turn / s_own - turn / s_nb) * t * t / 2.0
                if math.sqrt(px * px + py * py + pz * pz) - disp >= cap:
                    continue
                ok = False
                break
            out.append(ok)
        return out

    def _spiral(self, ph: FloatArray, vh: FloatArray, side: float) -> tuple[FloatArray, FloatArray, float] | None:
        """The spiral escape: track points while turning to ``side`` (+1 left) and slowing to ``v_min`` (K, 2),
        and the final circle's centre and radius; None when already at ``v_min`` (the plain circle)."""
        v0 = float(math.hypot(vh[0], vh[1]))
        vmin = self.limits.speed_min_m_s
        if v0 <= 1.02 * vmin or self._spiral_decel <= 0.0:
            return None
        a_l, a_d = self._turn, self._spiral_decel
        t_d = (v0 - vmin) / a_d
        n = 16
        h0 = math.atan2(vh[1], vh[0])
        x, y = float(ph[0]), float(ph[1])
        pts = [(x, y)]
        dt = t_d / n
        for k in range(n):
            tm = (k + 0.5) * dt
            vm = v0 - a_d * tm
            hm = h0 + side * (a_l / a_d) * math.log(v0 / vm)
            x += vm * math.cos(hm) * dt
            y += vm * math.sin(hm) * dt
            pts.append((x, y))
        he = h0 + side * (a_l / a_d) * math.log(v0 / vmin)
        r = vmin * vmin / a_l
        centre = np.array([x - side * r * math.sin(he), y + side * r * math.cos(he)])
        return np.array(pts), centre, r

    def _spiral_gap(self, ph: FloatArray, vh: FloatArray, side: float, footprints: Sequence[FloatArray],
                    boxes: FloatArray, cap: float) -> float:
        """Clearance of the spiral escape (its track and its final circle) from the footprints, capped, m."""
        sp = self._spiral(ph, vh, side)
        if sp is None:
            return -math.inf  # the plain circle stands for it
        pts, c, r = sp
        length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        track = _min_gap(partial(_chain_gap, pts), footprints, _box_gap(ph, boxes) - length, cap)
        return min(track, _min_gap(partial(circle_gap, c, r), footprints, _box_gap(c, boxes) - r, cap))

    def _plan_gap(self, ph: FloatArray, vh: FloatArray, plan: EscapePlan, swing_done: bool,
                  footprints: Sequence[FloatArray], boxes: FloatArray, cap: float,
                  stop_below: float = -math.inf) -> float:
        """Clearance (capped, before the margin) of the searched escape ``plan`` flown from ``ph``, ``vh``: its
        track as chords less their sagitta (branch and bound: the track's bounding box, then each chord's
        half-plane bound), then its floor circle, flown forever, m.

        ``stop_below``: the caller needs the value only if it is at least this; once an upper bound of it (the
        clearance of a part of the escape) is below, that bound is returned (:func:`search_plan`'s ``bound``)."""
        tr = plan_track(plan, ph, vh, swing_done)
        if tr is None:
            return -math.inf
        pts, kappa, (cx, cy, r) = tr
        centre = np.array([cx, cy])
        best = _min_gap(partial(circle_gap, centre, r), footprints, _box_gap(centre, boxes) - r, cap)
        if len(pts) < 2 or best < stop_below:
            return best
        chords = np.hypot(*np.diff(pts, axis=0).T)
        sag = float(np.max(chords)) ** 2 * kappa / 8.0  # an arc of curvature <= kappa leaves its chord by <= L^2 k / 8
        lower = _box_box_gap(pts.min(axis=0) - sag, pts.max(axis=0) + sag, boxes)
        for k in np.argsort(lower).tolist():
            if lower[k] > 0.0 and lower[k] >= best + sag:  # (a box distance bounds a clearance only where it is > 0)
                break
            f = footprints[k]
            n, off = self._edge_normals(f)
            # <= each point's signed distance (outward normals): a lower bound outside, exactly minus the depth inside
            hp = (pts @ n.T - off).max(axis=1)
            best = min(best, float(hp.min()))  # (segment_gap reports a chord's depth at its middle, not its deepest)
            lb = np.minimum(hp[:-1], hp[1:]) - 0.5 * chords  # the distance is 1-Lipschitz along a chord
            for j in np.argsort(lb).tolist():
                if lb[j] - sag >= best:
                    break
                best = min(best, segment_gap(pts[j], pts[j + 1], f) - sag)
            if best < stop_below:
                return best
        return best

    def _edge_normals(self, footprint: FloatArray) -> tuple[FloatArray, FloatArray]:
        """A footprint's outward unit edge normals (K, 2) and offsets (K,), computed once per footprint array (the
        cache holds the array, so its id stays its own while cached)."""
        hit = self._normals_cache.get(id(footprint))
        if hit is not None and hit[0] is footprint:
            return hit[1], hit[2]
        e = np.roll(footprint, -1, axis=0) - footprint
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-12)[:, None]
        off = np.einsum("ij,ij->i", n, footprint)
        if len(self._normals_cache) >= _NORMALS_CACHE_SIZE:
            self._normals_cache.clear()
        self._normals_cache[id(footprint)] = (footprint, n, off)
        return n, off

    def _search_plan(self, p: FloatArray, v: FloatArray, footprints: Sequence[FloatArray], boxes: FloatArray,
                     is_now: bool = False, need_m: float | None = None) -> bool:
        """Search a searched escape from ``p``, ``v`` and commit it (:mod:`onboard.control.escape`): the first that
        clears every footprint by the margin plus :data:`_PLAN_RESERVE_M`, else the one that clears most, if it clears
        by ``need_m`` (default: the margin); False (the plan kept) when none does.

        With every escape violated now (best value ``h``), ``need_m`` = ``h`` + margin + :data:`_RECOVER_HYSTERESIS_M`
        commits only a better one (an escape switched every step is no escape); the filter then holds that one, "no
        worse", and its own command is the fallback: the least violation, not the MPC's command held at the old one."""
        cap = self.settings.barrier_cap_m + self.settings.margin_m
        m = self.settings.margin_m
        found = search_plan(v[:2], self._a_hard, self.limits.speed_min_m_s, m if need_m is None else need_m,
                            lambda plan, bound: self._plan_gap(p[:2], v[:2], plan, False, footprints, boxes, cap,
                                                               stop_below=bound),
                            good_m=m + _PLAN_RESERVE_M if need_m is None else m)
        if found is None:
            self.plan_searches_failed += int(need_m is None)
            return False
        self._commit_plan(found[0], v, is_now)
        return True

    def _commit_plan(self, plan: EscapePlan, v: FloatArray, is_now: bool) -> None:
        """Commit ``plan``, found from a state with velocity ``v`` (``is_now``: this step's state, else a state after it):
        a plan without a swing starts with its turn, latched (else turning would look like a swing to undo)."""
        self._plan = plan
        done = remaining_swing_rad(plan, math.atan2(float(v[1]), float(v[0]))) <= SWING_TOL_RAD
        self._swing_done = done
        self._row_latch = swing_ends_within(plan, v[:2], self.dt_s, done) if is_now else done
        self.plans_committed += 1

    def _escape_exists(self, p: FloatArray, v: FloatArray, footprints: Sequence[FloatArray],
                       boxes: FloatArray | None = None, lane_m: FloatArray | None = None,
                       now: tuple[FloatArray, FloatArray] | None = None) -> bool:
        """Whether some obstacle backup from ``p``, ``v`` clears every footprint by the margin (one backup at a
        time, the one that worked last time first).

        A backup shown clear earlier is shown clear again without a search while its geometry has moved less
        than its clearance then (:meth:`_escape_still_clear`).  With none, a new "ahead" turn point; then, unless
        the committed searched escape still holds from ``now`` (the state now: the QP keeps it), a searched
        escape from ``p``, ``v``, else one from ``now``, for the QP to keep."""
        if self._escape_still_clear(p, v, footprints):
            return True
        if boxes is None:
            boxes = _boxes_of(footprints)
        for k in sorted(range(len(self._obs_opts)), key=lambda k: k != self._last_escape):
            g = float(self._obstacle_options(p, v, footprints, k, boxes)[k])
            if g >= 0.0:
                self._last_escape = k
                geom = self._escape_geometry(p, v, k)
                if geom is not None and len(geom) == 3 and bool(np.any(_box_gap(np.array(geom[:2]), boxes) <= 0.0)):
                    geom = None  # a circle around a polygon: its clearance is not the outside distance (circle_gap)
                self._escape_cert = None if geom is None else (k, geom, g, list(footprints))
                return True
        self._escape_cert = None
        if self.settings.ahead_escape and self._commit_ahead(p, v, footprints, boxes, lane_m):
            self._last_escape = self._obs_opts.index("ahead")  # a new turn point ahead, its escape clear
            return True
        ks = self._k_searched
        if ks is not None:
            if now is not None and self._plan is not None and \
                    float(self._obstacle_options(now[0], now[1], footprints, ks, boxes, now=True)[ks]) >= 0.0:
                return False  # the committed escape holds now: the QP keeps it (no new search)
            if self._search_plan(p, v, footprints, boxes):
                self._last_escape = ks
                return True
            if now is not None:
                self._search_plan(now[0], now[1], footprints, boxes, is_now=True)
        return False

    def _escape_geometry(self, p: FloatArray, v: FloatArray, k: int) -> tuple[float, ...] | None:
        """Backup ``k``'s shape from ``p``, ``v``: a circle ``(x, y, r)`` or a segment ``(x0, y0, x1, y1)`` (None:
        the spirals and a UAV at rest, which are not certified)."""
        opt = self._obs_opts[k]
        vx, vy = float(v[0]), float(v[1])
        sp = math.hypot(vx, vy)
        if sp < 1e-3 or opt.startswith("spiral") or opt == "searched":
            return None
        x, y = float(p[0]), float(p[1])
        r = sp * sp / self._turn
        if opt == "brake":
            assert self._brake is not None
            f = sp / (2.0 * self._brake)
            return (x, y, x + vx * f, y + vy * f)
        if opt == "straight":
            f = (self.settings.ray_turn_radii * r + self.settings.margin_m) / sp
            return (x, y, x + vx * f, y + vy * f)
        if opt == "ahead":
            return None  # an arc to the committed point: checked afresh each time
        side = 1.0 if opt == "left" else -1.0
        return (x - side * vy / sp * r, y + side * vx / sp * r, r)

    def _escape_still_clear(self, p: FloatArray, v: FloatArray, footprints: Sequence[FloatArray]) -> bool:
        """Whether the backup certified last (:meth:`_escape_exists`) is still clear, by a bound: the clearance of a
        circle from a polygon is 1-Lipschitz in its centre and its radius, that of a segment in its farther-moved
        end, and a minimum over polygons and the cap keep that.  So a backup whose clearance was ``g`` (capped,
        minus the margin) is still clear while its shape has moved by less than ``g``, against the same polygons.
        (A circle is certified only with its centre outside every polygon's bounding box: then each polygon's
        :func:`circle_gap` is its outside distance, which the bound covers.)"""
        cert = self._escape_cert
        if cert is None:
            return False
        k, geom, g, fps = cert
        if len(fps) != len(footprints) or any(a is not b for a, b in zip(fps, footprints, strict=True)):
            return False
        now = self._escape_geometry(p, v, k)
        if now is None:
            return False
        if len(geom) == 3:
            moved = math.hypot(now[0] - geom[0], now[1] - geom[1]) + abs(now[2] - geom[2])
        else:
            moved = max(math.hypot(now[0] - geom[0], now[1] - geom[1]), math.hypot(now[2] - geom[2], now[3] - geom[3]))
        return g - moved > 1e-9

    # ------------------------------------------------------------------ the step
    def step(
        self,
        fleet_state: FloatArray,
        accel_m_s2: FloatArray,
        *,
        keep_out: Sequence[ConvexPolygon] = (),
        keep_out_boxes: tuple[FloatArray, FloatArray] | None = None,
        active: Sequence[bool] | None = None,
        lane_m: FloatArray | None = None,
    ) -> SafetyStep:
        """Filter this UAV's command ``accel_m_s2`` (ENU, m/s^2).

        Parameters
        ----------
        fleet_state:
            Every UAV's ``[p, v]`` (N, 2 dim), this one's at :attr:`index`.
        keep_out:
            Buffered obstacles (2-D polygons; in 3-D vertical prisms of unbounded height).
        keep_out_boxes:
            3-D: buffered cuboids ``(lo (K, 3), hi (K, 3))``.
        active:
            Per UAV: False for a row to ignore (no state known yet).
        lane_m:
            The planned path this UAV follows (polyline, ENU m), if any: where the "ahead" escape looks for
            its turn point besides the course (a narrow passage is entered along its lane).
        """
        u0 = np.asarray(accel_m_s2, dtype=float)
        if not self.settings.enabled:
            return SafetyStep(u0, False, False, math.inf)
        d, st = self.dim, self.settings
        fleet = np.asarray(fleet_state, dtype=float)
        p, v = fleet[self.index, :d], fleet[self.index, d:]
        rel = fleet[:, :d] - p
        near = np.einsum("ij,ij->i", rel, rel) <= st.neighbour_range_m * st.neighbour_range_m
        near[self.index] = False
        if active is not None:
            near &= np.asarray(active, dtype=bool)
        nb = fleet[near]
        reach = self._reach_m(float(np.hypot(v[0], v[1])))
        if keep_out:
            if self._keep is not keep_out:  # the map's polygons, stacked once per map
                self._keep = keep_out
                self._keep_boxes = np.array([[q.vertices_m[:, 0].min(), q.vertices_m[:, 1].min(),
                                              q.vertices_m[:, 0].max(), q.vertices_m[:, 1].max()] for q in keep_out])
            near_k = np.flatnonzero(_box_gap(p[:2], self._keep_boxes) <= reach).tolist()
            footprints = [keep_out[j].vertices_m for j in near_k]
            box_rows = [self._keep_boxes[j] for j in near_k]
        else:
            footprints, box_rows = [], []
        if keep_out_boxes is not None and keep_out_boxes[0].shape[0]:
            # 3-D: the cuboids at this UAV's height, as prisms (their footprints); the backups are level
            lo, hi = keep_out_boxes
            m = st.margin_m
            for bl, bh in zip(lo, hi, strict=True):
                if bl[2] - m <= p[2] <= bh[2] + m and _box_distance(p[:2], bl, bh) <= reach:
                    footprints.append(np.array([[bl[0], bl[1]], [bh[0], bl[1]], [bh[0], bh[1]], [bl[0], bh[1]]]))
                    box_rows.append(np.array([bl[0], bl[1], bh[0], bh[1]]))
        if nb.shape[0] == 0 and not footprints:
            return SafetyStep(u0, False, False, math.inf)
        fboxes = np.array(box_rows) if box_rows else np.zeros((0, 4))

        # Decentralised split (Wang, Ames and Egerstedt 2017): with both UAVs at zero acceleration over the
        # step the pair's barrier would be h_bar; each UAV's own command must raise it by its share of
        # (1 - gamma) h_now - h_bar, measured with the neighbour at zero acceleration.  The two shares sum
        # to share_sum >= 1 where the pair must act, to exactly 1 where it has room.
        dt = self.dt_s
        # the neighbours coasting one step, and this UAV now / coasting / under the MPC's command, as lists first
        # (the common case below is scalar arithmetic: the same operations in the same order as on the arrays)
        nb_l = nb.tolist()
        nb1_l = [[q[i] + q[d + i] * dt for i in range(d)] + q[d:] for q in nb_l]
        x0_l = fleet[self.index].tolist()
        u_l = u0.tolist()
        half_dt2 = 0.5 * dt * dt
        three_l = [x0_l, [x0_l[i] + x0_l[d + i] * dt for i in range(d)] + x0_l[d:],
                   [x0_l[i] + x0_l[d + i] * dt + half_dt2 * u_l[i] for i in range(d)]
                   + [x0_l[d + i] + u_l[i] * dt for i in range(d)]]
        nb1 = np.array(nb1_l).reshape(-1, 2 * d)
        x0 = np.array(x0_l)

        best_now = [0]

        def values(us: FloatArray, with_now: bool = False,
                   option: NDArray[np.intp] | None = None) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
            """Barriers after one step under each command of ``us`` (B, dim): (B, K) and (B, M) (+ the row of now).

            The pair barrier is the best joint backup of the first row (``option``: that backup, per neighbour).
            """
            x1 = np.concatenate([p + v * dt + 0.5 * dt * dt * us, v + us * dt], axis=1)
            own = np.vstack([x0[None, :], x1]) if with_now else x1
            k = nb.shape[0]
            per = self._sep_batch(own, nb, nb1, with_now, None if option is None else set(option[:k].tolist()))
            if footprints:  # one joint barrier: the best backup against every obstacle at once
                only = None if option is None else int(option[k])
                opts = np.array([self._obstacle_options(x[:d], x[d:], footprints, only, fboxes, now=with_now and j == 0)
                                 for j, x in enumerate(own)])  # (B, O)
                obs_per = opts.T[:, :, None]  # (O_obs, B, 1)
            else:
                obs_per = np.zeros((1, len(own), 0))
            if option is None:  # the best backups of the last row
                if with_now and footprints:  # and the best obstacle escape now (the fallback's, below)
                    best_now[0] = int(np.argmax(obs_per[:, 0, 0]))
                option = np.concatenate([np.argmax(per[:, -1, :], axis=0), np.argmax(obs_per[:, -1, :], axis=0)])
                return per.max(axis=0), obs_per.max(axis=0), option
            sep = np.take_along_axis(per, option[None, None, :k], axis=0)[0]
            obs = np.take_along_axis(obs_per, option[None, None, k:], axis=0)[0]
            return sep, obs, option

        # the common case, cheaply: every pair keeps its share and some obstacle escape survives the MPC's command
        need_now = (1.0 - st.decay)
        rows = None
        sep_ok = True
        if nb.shape[0]:
            # a pair is at the cap (nothing to check) when, in each row, its hold-course escape or a lower bound
            # of its first backup stays above the cap (scalar arithmetic: a few neighbours, called every cycle)
            far = np.array(self._pairs_at_cap(three_l, nb_l, nb1_l))
            if not far.all():
                close = ~far
                rows = self._sep_batch(np.array(three_l), nb[close], nb1[close], True).max(axis=0)
                room = need_now * rows[0] - rows[1]
                sep_ok = bool(np.all(rows[2] >= rows[1] + np.where(room > 0.0, 0.5 * st.share_sum, 0.5) * room - 1e-12))
        if self._plan is not None:  # the committed escape's swing latch: now (the last step's rows), and after this step
            self._swing_done = self._row_latch or remaining_swing_rad(self._plan, math.atan2(v[1], v[0])) <= SWING_TOL_RAD
            self._row_latch = swing_ends_within(self._plan, v[:2], self.dt_s, self._swing_done)
        quick_obs = not footprints or (st.obstacle_decay == 1.0 and  # then the barrier need only stay >= 0
                                       self._escape_exists(np.array(three_l[2][:d]), np.array(three_l[2][d:]),
                                                           footprints, fboxes, lane_m, now=(p, v)))
        if sep_ok and quick_obs:
            if rows is not None:
                self._note(float(np.min(rows[2])))
            return SafetyStep(u0, False, False, self.min_barrier)

        per_now = values(np.stack([np.zeros(d), u0]), with_now=True)
        h_best = float(np.min(per_now[1][0])) if footprints else math.inf
        if self._k_searched is not None and h_best < 0.0 and self._search_plan(
                p, v, footprints, fboxes, is_now=True, need_m=h_best + st.margin_m + _RECOVER_HYSTERESIS_M):
            per_now = values(np.stack([np.zeros(d), u0]), with_now=True)  # with the better escape
        sep, obs = per_now[0], per_now[1]
        h_sep0, h_bar, s0 = sep
        h_obs0, o0 = obs[0], obs[2]
        # obstacles: the last resort only (obstacle_decay 1: no step may take away the last escape), and where
        # no backup is clear any more, no step may make it worse
        target_obs = np.where(h_obs0 >= 0.0, (1.0 - st.obstacle_decay) * h_obs0, h_obs0)
        need = (1.0 - st.decay) * h_sep0 - h_bar
        target_sep = h_bar + np.where(need > 0.0, 0.5 * st.share_sum, 0.5) * need
        if np.all(s0 >= target_sep - 1e-12) and np.all(o0 >= target_obs):
            self._note(float(min(np.min(s0, initial=math.inf), np.min(o0, initial=math.inf))))
            return SafetyStep(u0, False, False, self.min_barrier)

        #: why the last intervention happened (diagnostics): barrier values now, coasting, under the MPC's command
        self.last_detail = {"sep_now": h_sep0, "sep_coast": h_bar, "sep_mpc": s0, "sep_target": target_sep,
                            "obs_now": h_obs0, "obs_mpc": o0, "obs_target": target_obs}
        u = u0.copy()
        slack = True
        eps = 1e-4
        probes = np.vstack([np.zeros((1, d)), eps * np.eye(d)])
        option = per_now[2]  # the best backups under the MPC's command
        s1, o1 = s0[None, :], o0[None, :]
        for _ in range(st.iterations):
            sep, obs, _ = values(u[None, :] + probes, option=option)  # the chosen backups only
            g_s = (sep[1:] - sep[0]).T / eps  # (K, dim)
            g_o = (obs[1:] - obs[0]).T / eps
            g = np.vstack([g_s, g_o])
            h = np.concatenate([sep[0], obs[0]])
            tgt = np.concatenate([target_sep, target_obs])
            w = np.concatenate([np.full(len(target_sep), _SLACK_WEIGHT), np.full(len(target_obs), _OBSTACLE_WEIGHT)])
            u, _ = self._solve(u0, v, g, tgt - h + g @ u, w)  # g.u' >= tgt - h(u) + g.u
            s1, o1, option = values(u[None, :])
            if np.all(s1[0] >= target_sep - 1e-6) and np.all(o1[0] >= target_obs - 1e-6):
                slack = False
                break
        searched_best = footprints and self._obs_opts[best_now[0]] == "searched"
        if slack and footprints and (np.all(h_obs0 >= -1e-6) or searched_best) and not np.all(o1[0] >= target_obs - 1e-6):
            # the linearised QP lost the last obstacle escape: fly that escape itself (its own command keeps it,
            # the backup-CBF's fallback); walls outrank the separation margin
            u = self._backup_command(p, v, best_now[0])
            o1 = np.atleast_1d(h_obs0)[None, :]  # the escape flown keeps its value (to first order)
        self.interventions += 1
        self.slack_steps += int(slack)
        self._note(float(min(np.min(s1, initial=math.inf), np.min(o1, initial=math.inf))))
        return SafetyStep(u, True, slack, self.min_barrier)

    def _note(self, value: float) -> None:
        self.min_barrier = min(self.min_barrier, value)

    def _solve(self, u0: FloatArray, v: FloatArray, g: FloatArray, b: FloatArray, w: FloatArray) -> tuple[FloatArray, bool]:
        """``min |u - u0|^2 + sum_i w_i s_i^2`` s.t. ``g u + s >= b``, ``s >= 0``, the accel polygon and the speed
        band; ``(u, whether a slack was used)``.

        First without slacks (``s = 0``: a QP in ``u`` alone); only if that is infeasible with the slacks.  The
        penalty is quadratic: two pairs that cannot both hold share the violation (a linear penalty is
        indifferent between putting it all on one pair or the other, and the solver's vertex then did: a
        12-UAV assembly whose UAV 3 had two conflicts at the start passed its neighbour at 7.98 m, 8.01 m with
        the quadratic penalty; docs/safety.md).  The order of walls over separation is no longer exact: where
        a wall row and a separation row conflict, the wall takes about 1e-4 of the separation's shortfall.
        With the linear penalty DAQP's answer left the acceleration polygon by up to 1.5 m/s^2 (measured); with
        the quadratic one it stayed inside to 7e-12 over 2264 random slack QPs, and the pull-back into the
        polygon is kept as a guard.  This QP also runs when the first one stops at its iteration cap: there a
        feasible command may exist and the answer keeps small slacks."""
        import daqp

        d, dt = self.dim, self.dt_s
        # the hard rows: |u| <= a_max (inscribed polygon), |v + u dt| <= v_max, the speed floor along the heading
        hard: list[FloatArray] = []
        h_lo: list[float] = []
        h_hi: list[float] = []
        for nk in self._normals:
            hard.append(nk)
            h_lo.append(-_BIG)
            h_hi.append(self._a_in)
            hard.append(nk * dt)
            h_lo.append(-_BIG)
            h_hi.append(max(self._v_in - float(nk @ v), -self._a_in * dt))
        vh = v[:2]
        sp = float(np.linalg.norm(vh))
        # (a multicopter's speed floor is its MPC's band, not its airframe's: its backup brakes to a stop, so a floor
        # here made that backup unflyable; four copters at the 0.5 m/s floor met 1.98 m apart, criterion 2 m)
        if self._brake is None and self.limits.speed_min_m_s > 0.0 and sp > 0.5 * self.limits.speed_min_m_s:
            c = np.zeros(d)
            c[:2] = vh / sp
            hard.append(c * dt)
            h_lo.append(min(self.limits.speed_min_m_s - float(c @ v), 0.0) if sp < self.limits.speed_min_m_s
                        else self.limits.speed_min_m_s - float(c @ v))
            h_hi.append(_BIG)
        m = g.shape[0]
        a1 = np.ascontiguousarray(np.vstack([g, np.asarray(hard)]))
        x, _, flag, _ = daqp.solve(np.ascontiguousarray(2.0 * np.eye(d)), -2.0 * u0, a1,
                                   np.concatenate([np.full(m, _BIG), h_hi]), np.concatenate([b, h_lo]),
                                   iter_limit=self.settings.qp_iter_limit)
        if flag == 1 and np.all(np.isfinite(x)):
            return np.asarray(x, dtype=float), False
        n_var = d + m
        h_mat = np.zeros((n_var, n_var))
        h_mat[:d, :d] = 2.0 * np.eye(d)
        h_mat[d:, d:] = np.diag(2.0 * w)
        f = np.concatenate([-2.0 * u0, np.zeros(m)])
        a2 = np.zeros((2 * m + len(hard), n_var))
        a2[:m, :d] = g
        a2[np.arange(m), d + np.arange(m)] = 1.0  # g u + s >= b
        a2[m + np.arange(m), d + np.arange(m)] = 1.0  # s >= 0
        a2[2 * m:, :d] = np.asarray(hard)
        x, _, flag, _ = daqp.solve(np.ascontiguousarray(h_mat), f, a2, np.concatenate([np.full(2 * m, _BIG), h_hi]),
                                   np.concatenate([b, np.zeros(m), h_lo]), iter_limit=self.settings.qp_iter_limit)
        if flag < 0 or not np.all(np.isfinite(x)):
            return u0.copy(), True
        u = np.asarray(x[:d], dtype=float)
        worst = float(np.max(self._normals @ u)) / self._a_in
        if worst > 1.0:
            u = u / worst
        return u, True


def _along_polyline(lane_m: FloatArray, p_m: FloatArray, distances_m: Sequence[float]) -> list[FloatArray]:
    """Points of the polyline ``lane_m`` (K, 2) at ``distances_m`` beyond the point nearest ``p_m`` (clipped to its end)."""
    a, b = lane_m[:-1, :2], lane_m[1:, :2]
    e = b - a
    ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", p_m - a, e) / ee, 0.0, 1.0)
    k = int(np.argmin(np.einsum("ij,ij->i", a + t[:, None] * e - p_m, a + t[:, None] * e - p_m)))
    seg = np.sqrt(ee)
    start = float(np.sum(seg[:k])) + float(t[k]) * float(seg[k])
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    out = []
    for d in distances_m:
        s = min(start + d, float(cum[-1]))
        j = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
        out.append(a[j] + e[j] * ((s - cum[j]) / seg[j] if seg[j] > 0.0 else 0.0))
    return out


def _chain_gap(points_m: FloatArray, vertices_m: FloatArray) -> float:
    """Smallest :func:`segment_gap` of a polyline's segments to a polygon, m."""
    return min(segment_gap(points_m[k], points_m[k + 1], vertices_m) for k in range(len(points_m) - 1))


def _boxes_of(footprints: Sequence[FloatArray]) -> FloatArray:
    """Bounding boxes ``[x_min, y_min, x_max, y_max]`` of polygons (K, 4)."""
    if not footprints:
        return np.zeros((0, 4))
    return np.array([[f[:, 0].min(), f[:, 1].min(), f[:, 0].max(), f[:, 1].max()] for f in footprints])


def _min_gap(gap: Callable[[FloatArray], float], footprints: Sequence[FloatArray], lower: FloatArray,
             cap: float) -> float:
    """``min(cap, min_k gap(footprints[k]))`` visiting the footprints by their lower bounds ``lower``, stopping
    where the next lower bound is above the minimum so far (branch and bound)."""
    best = cap
    for k in np.argsort(lower).tolist():
        if lower[k] >= best:
            break
        best = min(best, gap(footprints[k]))
    return best


def _box_box_gap(lo: FloatArray, hi: FloatArray, boxes: FloatArray) -> FloatArray:
    """Distance from the axis-aligned box ``lo``-``hi`` to each box ``[x_min, y_min, x_max, y_max]`` (K, 4), m: (K,)."""
    dx = np.maximum(0.0, np.maximum(boxes[:, 0] - hi[0], lo[0] - boxes[:, 2]))
    dy = np.maximum(0.0, np.maximum(boxes[:, 1] - hi[1], lo[1] - boxes[:, 3]))
    out: FloatArray = np.hypot(dx, dy)
    return out


def _box_gap(c: FloatArray, boxes: FloatArray) -> FloatArray:
    """Distance from a point to each axis-aligned box ``[x_min, y_min, x_max, y_max]`` (K, 4), m: (K,)."""
    dx = np.maximum(0.0, np.maximum(boxes[:, 0] - c[0], c[0] - boxes[:, 2]))
    dy = np.maximum(0.0, np.maximum(boxes[:, 1] - c[1], c[1] - boxes[:, 3]))
    out: FloatArray = np.hypot(dx, dy)
    return out


def _box_distance(p: FloatArray, lo: FloatArray, hi: FloatArray) -> float:
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lo[:2] - p, p - hi[:2]))))

"""A lone UAV's wall escape, searched (pure): can it keep out of every buffer from its start state at all?

The enclosure family's oracle says whether the *goal* is reachable (it is not: the goal is walled in).
Whether the walls can be avoided is another question. A fleet that starts at 25 m/s in a box or a
dead-end corridor must first slow towards ``speed_min_m_s`` and turn, and a fixed-wing UAV cannot stop.
If no manoeuvre keeps a single UAV, flying alone, out of the buffers, the scene tests physics, not the stack.

:func:`lone_escape_clearance_m` searches a family of manoeuvres and returns the best clearance it finds,
a **lower bound** of the best possible:

* a *swing* of ``tau1`` seconds turning away from the side chosen, then the turn to that side;
* while above ``speed_min_m_s``, the acceleration ``accel_max_m_s2`` split between braking and turning
  (the braking share at angle ``theta``); at the floor, all of it turning (a circle of ``v_min^2 / a_max``);
* a box (``reverse_only`` False): the turn at constant speed (the floor, or with no braking share at the
  start speed) is flown through 360 degrees plus a margin, after which the circle repeats; a strategy
  that has not done so within ``horizon_s`` counts as no escape; a dead-end (``reverse_only`` True): until
  the heading is reversed, then straight on back along the corridor (checked over ``horizon_s``).

The UAV is a unicycle (speed and heading as states, the speed never below ``speed_min_m_s``), so a turn
at constant speed is a circle of ``v^2 / a_lat`` exactly.

Clearances are the largest outward half-plane distance of each convex polygon, from
:class:`~onboard.geometry.planar.ConvexPolygon`'s half-plane form: exact inside, at most the true distance
outside, so the bound stays a bound. A clearance >= 0 certifies that an escape exists. A negative one
certifies nothing (a better manoeuvre may exist). Used by :mod:`sitl_scenarios.campaign.score` to flag
failing enclosure scenes: ``escape_certified`` (every UAV that entered a buffer had an escape alone) or
``escape_not_found``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from onboard.geometry.planar import ConvexPolygon

__all__ = ["lone_escape_clearance_m", "halfplane_clearance_m"]

FloatArray = NDArray[np.float64]


def halfplane_clearance_m(points_m: FloatArray, polygons: Sequence[ConvexPolygon]) -> FloatArray:
    """Per point (S, 2): the smallest over the convex polygons of the largest outward half-plane distance
    (:attr:`ConvexPolygon.normals`, :attr:`~ConvexPolygon.offsets_m`), m; < 0 inside one.  A lower bound of the
    Euclidean clearance."""
    best = np.full(points_m.shape[0], np.inf)
    for q in polygons:
        best = np.minimum(best, (points_m @ q.normals.T - q.offsets_m).max(axis=1))
    return best


def lone_escape_clearance_m(
    position_m: Sequence[float], velocity_m_s: Sequence[float], keep_out: Sequence[ConvexPolygon], accel_max_m_s2: float,
    speed_min_m_s: float, *, reverse_only: bool, dt_s: float = 0.1, horizon_s: float = 40.0,
    swings_s: Sequence[float] = tuple(np.arange(0.0, 6.01, 0.5)), brake_angles: int = 7,
) -> float:
    """Best clearance (m) from ``keep_out`` (the buffered polygons) over the searched manoeuvres of one UAV.

    >= 0: an escape exists (this manoeuvre family found one); < 0: none was found.
    """
    polys = list(keep_out)
    if not polys:
        return math.inf
    sides, thetas, taus = np.meshgrid([1.0, -1.0], np.linspace(0.0, 0.5 * math.pi, brake_angles),
                                      np.asarray(swings_s, dtype=float), indexing="ij")
    side, theta, tau = sides.ravel(), thetas.ravel(), taus.ravel()
    n = side.size
    p = np.tile(np.asarray(position_m, dtype=float)[:2], (n, 1))
    v0 = np.asarray(velocity_m_s, dtype=float)[:2]
    # a unicycle: speed and heading as states (exact: a turn at constant speed keeps its speed, no Euler creep)
    speed = np.full(n, max(float(np.hypot(*v0)), speed_min_m_s))
    psi = np.full(n, math.atan2(v0[1], v0[0]))
    psi0 = float(psi[0])
    turned = np.zeros(n)  # heading turned at constant speed (the floor, or no braking), after the swing, rad
    clear = halfplane_clearance_m(p, polys)
    done = np.zeros(n, dtype=bool)  # dead end: heading reversed, flying straight on; box: the circle repeats
    need = 2.0 * math.pi + 0.3
    a = accel_max_m_s2
    for k in range(int(round(horizon_s / dt_s))):
        t = k * dt_s
        swinging = t < tau
        turn_side = np.where(swinging, -side, side)
        fast = speed > speed_min_m_s
        a_lon = np.where(fast, -a * np.sin(theta), 0.0)
        a_lat = np.where(fast, a * np.cos(theta), a)
        if reverse_only:
            rel = np.angle(np.exp(1j * (psi - psi0)))  # heading relative to the start, (-pi, pi]
            done |= ~swinging & (np.abs(rel) >= math.pi - 1e-3)
            a_lat = np.where(done, 0.0, a_lat)
            a_lon = np.where(done, 0.0, a_lon)
        dpsi = turn_side * a_lat / speed * dt_s
        new_speed = np.maximum(speed + a_lon * dt_s, speed_min_m_s)
        if reverse_only:  # stop the turn exactly at the reversal
            to_go = np.where(rel * turn_side >= 0.0, math.pi - np.abs(rel), math.pi + np.abs(rel))
            dpsi = np.where(done, 0.0, np.sign(dpsi) * np.minimum(np.abs(dpsi), np.maximum(to_go, 0.0)))
        mid_psi, mid_speed = psi + 0.5 * dpsi, 0.5 * (speed + new_speed)
        p = p + (mid_speed * dt_s)[:, None] * np.stack([np.cos(mid_psi), np.sin(mid_psi)], axis=1)
        steady = ~swinging & (a_lon == 0.0)
        turned += np.where(steady, np.abs(dpsi), 0.0)
        psi, speed = psi + dpsi, new_speed
        if not reverse_only:
            done |= turned >= need
        clear = np.minimum(clear, halfplane_clearance_m(p, polys))
        if not reverse_only and bool(np.all(done)):
            break
    if not reverse_only:
        clear = np.where(done, clear, -np.inf)  # a turn not flown to the repeating circle certifies nothing
    return float(np.max(clear))

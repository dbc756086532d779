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
* a box (``reverse_only`` False): the turn is flown through 360 degrees plus a margin, after which the
  circle at the floor repeats; a dead-end (``reverse_only`` True): until the heading is reversed, then
  straight on back along the corridor.

Clearances are the largest outward half-plane distance of each convex polygon (exact inside, at most the
true distance outside): the bound stays a bound. A clearance >= 0 certifies that an escape exists. A
negative one certifies nothing (a better manoeuvre may exist). Used by :mod:`sitl_scenarios.campaign.score`
to flag failing enclosure scenes: ``escape_certified`` (every UAV that entered a buffer had an escape
alone) or ``escape_not_found``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["lone_escape_clearance_m", "halfplane_clearance_m"]

FloatArray = NDArray[np.float64]


def halfplane_clearance_m(points_m: FloatArray, polygons_m: Sequence[FloatArray]) -> FloatArray:
    """Per point (S, 2): the smallest over the convex polygons (each (K, 2), counter-clockwise) of the largest
    outward half-plane distance, m; < 0 inside one.  A lower bound of the Euclidean clearance."""
    best = np.full(points_m.shape[0], np.inf)
    for v in polygons_m:
        e = np.roll(v, -1, axis=0) - v
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]  # outward for CCW
        d = np.einsum("skj,kj->sk", points_m[:, None, :] - v[None, :, :], n)
        best = np.minimum(best, d.max(axis=1))
    return best


def _ccw(v: FloatArray) -> FloatArray:
    area2 = float(np.dot(v[:, 0], np.roll(v[:, 1], -1)) - np.dot(v[:, 1], np.roll(v[:, 0], -1)))
    return v if area2 > 0 else v[::-1].copy()


def lone_escape_clearance_m(
    position_m: Sequence[float], velocity_m_s: Sequence[float], keep_out_m: Sequence[FloatArray], accel_max_m_s2: float,
    speed_min_m_s: float, *, reverse_only: bool, dt_s: float = 0.1, horizon_s: float = 40.0,
    swings_s: Sequence[float] = tuple(np.arange(0.0, 6.01, 0.5)), brake_angles: int = 7,
) -> float:
    """Best clearance (m) from ``keep_out_m`` (buffered convex polygons) over the searched manoeuvres of one UAV.

    >= 0: an escape exists (this manoeuvre family found one); < 0: none was found.
    """
    polys = [_ccw(np.asarray(q, dtype=float)) for q in keep_out_m]
    if not polys:
        return math.inf
    sides, thetas, taus = np.meshgrid([1.0, -1.0], np.linspace(0.0, 0.5 * math.pi, brake_angles),
                                      np.asarray(swings_s, dtype=float), indexing="ij")
    side, theta, tau = sides.ravel(), thetas.ravel(), taus.ravel()
    s = side.size
    p = np.tile(np.asarray(position_m, dtype=float)[:2], (s, 1))
    v = np.tile(np.asarray(velocity_m_s, dtype=float)[:2], (s, 1))
    d0 = v[0] / max(float(np.linalg.norm(v[0])), 1e-9)
    turned = np.zeros(s)
    clear = halfplane_clearance_m(p, polys)
    done = np.zeros(s, dtype=bool)  # the turn is flown: straight on (dead end) or the repeating circle (box)
    need = math.pi if reverse_only else 2.0 * math.pi + 0.3
    a = accel_max_m_s2
    for k in range(int(round(horizon_s / dt_s))):
        t = k * dt_s
        sp = np.linalg.norm(v, axis=1)
        d = v / sp[:, None]
        swinging = t < tau
        turn_side = np.where(swinging, -side, side)
        nrm = turn_side[:, None] * np.stack([-d[:, 1], d[:, 0]], axis=1)
        fast = sp > speed_min_m_s + 1e-9
        a_lon = np.where(fast, -a * np.sin(theta), 0.0)
        a_lat = np.where(fast, a * np.cos(theta), a)
        if reverse_only:
            done |= ~swinging & (d @ d0 < -0.999)
        else:
            done |= ~swinging & (turned >= need)
        a_lat = np.where(done & reverse_only, 0.0, a_lat)
        a_lon = np.where(done & reverse_only, 0.0, a_lon)
        acc = a_lon[:, None] * d + a_lat[:, None] * nrm
        v1 = v + acc * dt_s
        sp1 = np.linalg.norm(v1, axis=1)
        v1 = np.where((sp1 < speed_min_m_s)[:, None], v1 / sp1[:, None] * speed_min_m_s, v1)
        p = p + 0.5 * (v + v1) * dt_s
        cross = d[:, 0] * v1[:, 1] - d[:, 1] * v1[:, 0]
        turned += np.where(swinging, 0.0, np.abs(np.arctan2(cross, np.einsum("ij,ij->i", d, v1))))
        v = v1
        clear = np.minimum(clear, halfplane_clearance_m(p, polys))
        if not reverse_only and bool(np.all(done)):
            break
    return float(np.max(clear))

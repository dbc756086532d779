"""Searched wall escapes of a fixed-wing UAV (pure): swing, turn while braking to the floor, circle there.

The safety filter's fixed escapes (:mod:`onboard.control.safety`) start turning *now*, at
``a_turn`` = 0.8 ``accel_max_m_s2``.  A fixed-wing UAV that starts at cruise speed in a box or a dead-end
corridor narrower than those turns may still have an escape, but only one that first *swings* away
from the side it will circle to (to make room for the circle), then turns at the hard limit while
braking to ``speed_min_m_s``, and circles at the floor, where the circle is tightest
(``v_min^2 / a``).  Measured on the campaign's enclosure failures (docs/campaign.md): seven of eight had
such an escape for every UAV that entered a buffer.

An :class:`EscapePlan` is that manoeuvre as a *policy of the state* (a backup policy in the sense of
Chen et al., "Backup control barrier functions", ACC 2021), so that the plan from the next state, after
flying the plan's own command, is the rest of the same plan (an invariant family, as the filter's
circles are):

* the swing: turn to ``-side`` until the heading reaches :attr:`EscapePlan.swing_end_heading_rad`
  (the remaining swing angle is read from the heading, and the filter latches it once done);
* while faster than ``v_min``: the acceleration ``accel_m_s2`` split between turning (``cos theta``) and
  braking (``sin theta``); at the floor all of it turns;
* after the swing: the turn to ``side``, braking the same way, and the circle at the floor (with
  ``theta`` = 0, the circle at the current speed) flown forever.

:func:`plan_track` is the plan flown from a state (track points, their largest curvature, the final circle:
what a clearance check needs); :func:`search_plan` searches sides, braking angles and swing angles for a plan
whose clearance (the caller's) reaches a margin;
:func:`plan_command` is the plan's own command at a state.

Frame: local ENU, metres, seconds, radians (headings counter-clockwise from east).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["EscapePlan", "plan_track", "plan_command", "search_plan", "remaining_swing_rad",
           "swing_ends_within", "SWING_ANGLES_RAD", "BRAKE_ANGLES_RAD", "SWING_TOL_RAD"]

FloatArray = NDArray[np.float64]
#: a 2-vector (or the first two components of a longer one), ENU
Vector = Sequence[float] | NDArray[np.floating[Any]]

#: the swing angles the search tries, rad (least first)
SWING_ANGLES_RAD: tuple[float, ...] = tuple(0.15 * k for k in range(0, 11))
#: the braking angles theta the search tries, rad (a balanced split first)
BRAKE_ANGLES_RAD: tuple[float, ...] = tuple(math.radians(a) for a in (45.0, 30.0, 60.0, 15.0, 75.0, 0.0, 90.0))
#: points per braking turn (midpoint rule, as the filter's spirals), and the angle between points of a constant-speed arc
_BRAKE_POINTS = 16
_ARC_STEP_RAD = math.radians(12.0)
#: a swing with less than this left is done, rad
SWING_TOL_RAD = 1e-6


@dataclass(frozen=True)
class EscapePlan:
    """A searched escape, a policy of the state (see the module docstring).

    Attributes
    ----------
    side:
        +1: the final circle turns left (counter-clockwise); -1: right.  The swing turns the other way.
    brake_angle_rad:
        ``theta``: above the floor, ``accel cos(theta)`` turns and ``accel sin(theta)`` brakes.
    swing_end_heading_rad:
        The heading at which the swing ends (the committed point of the plan).
    accel_m_s2:
        The plan's total acceleration (the filter's hard-turn limit).
    speed_min_m_s:
        The airframe's floor.
    """

    side: float
    brake_angle_rad: float
    swing_end_heading_rad: float
    accel_m_s2: float
    speed_min_m_s: float


def remaining_swing_rad(plan: EscapePlan, heading_rad: float) -> float:
    """The swing still to fly from ``heading_rad``, rad (<= 0: done).  The swing turns to ``-side``, so the
    heading falls (in ``side``'s sense) towards :attr:`EscapePlan.swing_end_heading_rad`."""
    d = plan.side * (heading_rad - plan.swing_end_heading_rad)
    return (d + math.pi) % (2.0 * math.pi) - math.pi


def _split(plan: EscapePlan, speed: float) -> tuple[float, float]:
    """(lateral, braking) acceleration of the plan at ``speed``, m/s^2."""
    if speed > plan.speed_min_m_s * (1.0 + 1e-9):
        return plan.accel_m_s2 * math.cos(plan.brake_angle_rad), plan.accel_m_s2 * math.sin(plan.brake_angle_rad)
    return plan.accel_m_s2, 0.0


def _braking_turn(x: float, y: float, v: float, psi: float, turn: float, a_l: float, a_d: float, v_end: float,
                  pts: list[tuple[float, float]]) -> tuple[float, float, float, float, float]:
    """Fly a turn to ``turn`` at lateral ``a_l`` while braking at ``a_d`` > 0 from ``v`` to ``v_end`` (midpoint
    rule, :data:`_BRAKE_POINTS` steps); appends the points, returns the end state and the largest curvature."""
    t_d = (v - v_end) / a_d
    dt = t_d / _BRAKE_POINTS
    for k in range(_BRAKE_POINTS):
        tm = (k + 0.5) * dt
        vm = v - a_d * tm
        hm = psi + turn * (a_l / a_d) * math.log(v / vm) if a_l > 0.0 else psi
        x += vm * math.cos(hm) * dt
        y += vm * math.sin(hm) * dt
        pts.append((x, y))
    psi_end = psi + turn * (a_l / a_d) * math.log(v / v_end) if a_l > 0.0 else psi
    return x, y, v_end, psi_end, a_l / (v_end * v_end)


def _arc(x: float, y: float, v: float, psi: float, turn: float, a_l: float, angle: float,
         pts: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    """Fly ``angle`` rad of a constant-speed turn to ``turn`` at lateral ``a_l`` (exact points on the circle)."""
    r = v * v / a_l
    cx, cy = x - turn * r * math.sin(psi), y + turn * r * math.cos(psi)
    n = max(1, int(math.ceil(angle / _ARC_STEP_RAD)))
    for k in range(1, n + 1):
        h = psi + turn * angle * k / n
        pts.append((cx + turn * r * math.sin(h), cy - turn * r * math.cos(h)))
    h = psi + turn * angle
    return pts[-1][0], pts[-1][1], h, r


def plan_track(plan: EscapePlan, position_m: Vector, velocity_m_s: Vector,
               swing_done: bool = False) -> tuple[FloatArray, float, tuple[float, float, float]] | None:
    """The plan flown from a state: its track points (K, 2) up to the final circle, the track's largest
    curvature (1/m), and the final circle ``(x, y, r)``; None for a UAV at rest."""
    x, y = float(position_m[0]), float(position_m[1])
    vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
    v = math.hypot(vx, vy)
    if v < 1e-3:
        return None
    psi = math.atan2(vy, vx)
    vmin = plan.speed_min_m_s
    v = max(v, vmin)
    pts: list[tuple[float, float]] = [(x, y)]
    kappa = 0.0
    rho = 0.0 if swing_done else remaining_swing_rad(plan, psi)
    if rho > SWING_TOL_RAD:  # the swing, to -side
        a_l, a_d = _split(plan, v)
        if a_d > 0.0:
            # the braking turn until the swing's angle is flown or the floor is reached
            v_swing = v * math.exp(-rho * a_d / a_l) if a_l > 0.0 else 0.0
            v_end = max(v_swing, vmin)
            x, y, v_new, psi_new, k = _braking_turn(x, y, v, psi, -plan.side, a_l, a_d, v_end, pts)
            kappa = max(kappa, k)
            rho -= abs(psi_new - psi)
            v, psi = v_new, psi_new
        if rho > 1e-9:  # the rest of the swing at constant speed (the floor, or theta = 0)
            a_l = _split(plan, v)[0]
            x, y, psi, _ = _arc(x, y, v, psi, -plan.side, a_l, rho, pts)
            kappa = max(kappa, a_l / (v * v))
    a_l, a_d = _split(plan, v)
    if a_d > 0.0:  # the turn to side while braking to the floor
        x, y, v, psi, k = _braking_turn(x, y, v, psi, plan.side, a_l, a_d, vmin, pts)
        kappa = max(kappa, k)
        a_l = _split(plan, v)[0]
    r = v * v / a_l
    kappa = max(kappa, 1.0 / r)
    centre = (x - plan.side * r * math.sin(psi), y + plan.side * r * math.cos(psi), r)
    return np.array(pts), kappa, centre


def _step_accel(plan: EscapePlan, v: float, dt_s: float) -> tuple[float, float]:
    """(lateral, braking) acceleration of the plan's command over a step of ``dt_s`` at speed ``v``: the split, with the
    braking cut to reach the floor exactly (and the rest of ``accel_m_s2`` turning) when the floor is within the step."""
    a_l, a_d = _split(plan, v)
    to_floor = max(v - plan.speed_min_m_s, 0.0) / dt_s
    if a_d >= to_floor:  # the floor within this step: brake onto it and turn with the rest (the floor's circle next)
        a_d = to_floor
        a_l = math.sqrt(max(plan.accel_m_s2**2 - a_d * a_d, 0.0))
    return a_l, a_d


def plan_command(plan: EscapePlan, velocity_m_s: Vector, dt_s: float, swing_done: bool = False) -> tuple[float, float]:
    """The plan's own command at a state: ``(lateral, along)`` acceleration, m/s^2 (lateral > 0 to the left,
    along < 0 braking, never below the floor within ``dt_s``).  Where the swing ends within the step
    (:func:`swing_ends_within`), the step's mean turn rate is the rest of the swing, then the turn to ``side``, so
    the next state starts the plan's own turn (the caller latches the swing done)."""
    vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
    v = math.hypot(vx, vy)
    rho = 0.0 if swing_done else remaining_swing_rad(plan, math.atan2(vy, vx))
    a_l, a_d = _step_accel(plan, v, dt_s)
    if rho <= SWING_TOL_RAD:
        return plan.side * a_l, -a_d
    omega = a_l / max(v, 1e-3)
    if rho <= omega * dt_s + SWING_TOL_RAD:
        return v * plan.side * (omega * dt_s - 2.0 * rho) / dt_s, -a_d
    return -plan.side * a_l, -a_d


def swing_ends_within(plan: EscapePlan, velocity_m_s: Vector, dt_s: float, swing_done: bool) -> bool:
    """Whether the swing is done after a step of ``dt_s`` from a state with velocity ``velocity_m_s`` under the plan's
    command: done already, or what is left of it is flown within the step (:func:`plan_command`)."""
    if swing_done:
        return True
    vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
    v = math.hypot(vx, vy)
    rho = remaining_swing_rad(plan, math.atan2(vy, vx))
    return rho <= _step_accel(plan, v, dt_s)[0] / max(v, 1e-3) * dt_s + SWING_TOL_RAD


def search_plan(velocity_m_s: Vector, accel_m_s2: float, speed_min_m_s: float, need_m: float,
                clearance_m: Callable[[EscapePlan, float], float], *, good_m: float | None = None,
                swings_rad: Sequence[float] = SWING_ANGLES_RAD,
                brake_angles_rad: Sequence[float] = BRAKE_ANGLES_RAD) -> tuple[EscapePlan, float] | None:
    """A plan from a state with velocity ``velocity_m_s`` whose ``clearance_m(plan, bound)`` is at least ``need_m``,
    with that clearance; None if none is.  The first (least swing first, then the braking angles of
    :data:`BRAKE_ANGLES_RAD`, right before left) that clears by ``good_m`` (default ``need_m``) is taken; if none
    does, the one that clears most.

    ``bound``: a plan whose clearance is below it can be neither taken nor the best so far, so ``clearance_m`` may
    return any value below ``bound`` (e.g. an upper bound of the clearance, once that is below) instead of the
    exact one; the result is the same."""
    vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
    if math.hypot(vx, vy) < 1e-3:
        return None
    good = need_m if good_m is None else max(good_m, need_m)
    psi = math.atan2(vy, vx)
    best: tuple[EscapePlan, float] | None = None
    for swing in swings_rad:
        for theta in brake_angles_rad:
            for side in (-1.0, 1.0):
                plan = EscapePlan(side, theta, psi - side * swing, accel_m_s2, speed_min_m_s)
                # irrelevant below: taken needs g >= good; the best needs g >= need_m and g > the best so far
                bound = need_m if best is None else min(good, math.nextafter(best[1], math.inf))
                g = clearance_m(plan, bound)
                if g >= good:
                    return plan, g
                if g >= need_m and (best is None or g > best[1]):
                    best = plan, g
    return best

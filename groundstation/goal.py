"""The operator's goal: the formation flies to a point, then holds there (``goal X Y``, issue 14).

The formation's course is part of its safe-mode gains (the LQR's desired state, paper Sec. III-A), the
same for every UAV, so the ground steers it: the goal sets the course to the bearing from the fleet's
centre to the goal (the next gains version), and :meth:`GoalTracker.tick` re-aims when that bearing has
drifted from the commanded course by more than :attr:`GoalSettings.reaim_deg` (at most every
:attr:`GoalSettings.reaim_period_s`).  Within :attr:`GoalSettings.arrive_turn_radii` turn radii of the goal
(the radius ``v^2 / (turn_accel_fraction * a_max)`` at the commanded speed; a fixed-wing UAV cannot stop
on a point) every UAV is put in HOLD, its autopilot's loiter or hold, and the tracker ends.  Danger mode is
unchanged: obstacles on the way are planned round, the target lying on the course line.

Pure: no I/O, no clock; the ground core calls it with its time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from onboard.autopilot.frames import wrap_pi
from onboard.link.dialect import uavf_mavlink as mavlink
from onboard.settings import require_positive

if TYPE_CHECKING:
    from groundstation.core import GroundCore

__all__ = ["GoalSettings", "GoalTracker", "bearing_deg", "fleet_centre_m"]


@dataclass(frozen=True)
class GoalSettings:
    """How the ground steers the formation to the operator's goal."""

    #: re-aim when the bearing to the goal differs from the commanded course by more than this, deg
    reaim_deg: float = 3.0
    #: at most one re-aim (a gains version) this often, s
    reaim_period_s: float = 5.0
    #: arrived within this many turn radii of the goal (fleet centre)
    arrive_turn_radii: float = 2.0
    #: ... but at least this far, m
    arrive_min_m: float = 20.0

    def __post_init__(self) -> None:
        require_positive(self, "reaim_deg", "reaim_period_s", "arrive_turn_radii", "arrive_min_m")


def bearing_deg(from_m: tuple[float, float], to_m: tuple[float, float]) -> float:
    """Compass bearing (0 north, 90 east) from ``from_m`` to ``to_m``, ENU m."""
    return math.degrees(math.atan2(to_m[0] - from_m[0], to_m[1] - from_m[1])) % 360.0


def fleet_centre_m(core: GroundCore) -> tuple[float, float] | None:
    """Mean horizontal position of the UAVs the ground has a state of and has not lost (None: none)."""
    pts = [(u.state_enu[0], u.state_enu[1]) for u in (core.uav(s) for s in core.uav_ids)
           if u.state_enu is not None and not u.lost]
    if not pts:
        return None
    return (sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))


def _angle_deg(a: float, b: float) -> float:
    return abs(math.degrees(wrap_pi(math.radians(a - b))))


class GoalTracker:
    """One goal, from the operator's command to the arrival (then :attr:`active` is False)."""

    def __init__(self, goal_m: tuple[float, float], t_s: float, settings: GoalSettings | None = None) -> None:
        self.goal_m = goal_m
        self.settings = settings or GoalSettings()
        self.active = True
        self.reaims = 0
        self._last_aim_s = t_s

    def arrive_radius_m(self, core: GroundCore) -> float:
        """The arrival radius at the commanded speed, m."""
        f, lim = core.commanded.formation, core.mission.limits
        turn = core.mission.danger.turn_accel_fraction * lim.accel_max_m_s2
        return max(self.settings.arrive_min_m, self.settings.arrive_turn_radii * f.speed_m_s**2 / turn)

    def tick(self, core: GroundCore, t_s: float) -> None:
        """Re-aim or arrive (only once the mission flies)."""
        if not self.active or core.t_start_s is None or t_s < core.t_start_s:
            return
        centre = fleet_centre_m(core)
        if centre is None:
            return
        if math.dist(centre, self.goal_m) <= self.arrive_radius_m(core):
            self.active = False
            away = (mavlink.UAVF_FLIGHT_MODE_RTL, mavlink.UAVF_FLIGHT_MODE_LAND)  # the autopilot flies those home / down
            here = [s for s in core.uav_ids if core.uav(s).last_status.get("flight_mode") not in away]
            core.set_flight_mode(mavlink.UAVF_FLIGHT_MODE_HOLD, t_s, here)
            core._event(t_s, None, "goal", f"goal ({self.goal_m[0]:g}, {self.goal_m[1]:g}) reached: every UAV in HOLD",
                        severity=mavlink.MAV_SEVERITY_NOTICE)  # noqa: SLF001 - the core's event log
            return
        want = bearing_deg(centre, self.goal_m)
        if (_angle_deg(want, core.commanded.formation.course_deg) > self.settings.reaim_deg
                and t_s - self._last_aim_s >= self.settings.reaim_period_s):
            from groundstation.operator import new_formation

            self._last_aim_s = t_s
            self.reaims += 1
            new_formation(core, t_s, course_deg=round(want, 1))

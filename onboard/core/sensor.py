"""A simulated obstacle sensor: the mission's pop-up obstacles, seen within ``danger.sensor_range_m``.

A real UAV feeds its own sensor's detections to
:meth:`onboard.core.autonomy.AutonomyCore.on_detection`; in simulation (``uavf sim``,
and ``uavf onboard --simulate-sensor`` behind built-in vehicles) this class does.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from onboard.geometry.planar import ConvexPolygon, distance_point_polygon
from onboard.mission.schema import Scenario

__all__ = ["SimulatedSensor"]


class SimulatedSensor:
    """Hidden obstacles, each reported once when first within ``range_m`` of the sensor.

    Parameters
    ----------
    hidden:
        ``(obstacle id, polygon)`` not yet seen.
    range_m:
        Detection range (distance to the polygon), m.
    """

    def __init__(self, hidden: list[tuple[str, ConvexPolygon]], range_m: float) -> None:
        self.range_m = float(range_m)
        self._hidden = list(hidden)
        # bounding circle (centre x, y, radius) of each: the per-cycle test is one distance unless near
        self._circles = []
        for _, poly in self._hidden:
            c = poly.vertices_m.mean(axis=0)
            self._circles.append((float(c[0]), float(c[1]), float(np.max(np.hypot(*(poly.vertices_m - c).T)))))

    @classmethod
    def popups_of(cls, mission: Scenario) -> SimulatedSensor:
        """The sensor that sees the mission file's pop-up obstacles."""
        polys = mission.obstacle_polygons()
        return cls([(o.id, p) for p, o in zip(polys, mission.obstacles, strict=False) if o.popup], mission.danger.sensor_range_m)

    @property
    def remaining(self) -> int:
        """Obstacles not yet seen."""
        return len(self._hidden)

    def sense(self, position_m: ArrayLike) -> list[tuple[str, ConvexPolygon]]:
        """The obstacles first seen from ``position_m`` (its first two components are used)."""
        if not self._hidden:
            return []
        p = np.asarray(position_m, dtype=float)[:2]
        x, y = float(p[0]), float(p[1])
        seen = []
        for j in range(len(self._hidden) - 1, -1, -1):
            cx, cy, radius = self._circles[j]
            if math.hypot(x - cx, y - cy) - radius > self.range_m:
                continue
            oid, poly = self._hidden[j]
            if distance_point_polygon(p, poly) <= self.range_m:
                seen.append((oid, poly))
                del self._hidden[j]
                del self._circles[j]
        return seen

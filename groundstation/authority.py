"""Map and gains authority of the ground station (the heavy, scipy-using work).

* :class:`MapAuthority` holds the world map: known obstacles from the mission
  file, buffered and with every lane's visibility graph
  (:func:`onboard.danger.modes.build_map`), and grows it incrementally
  (:func:`onboard.danger.modes.add_obstacle`) when a UAV reports a pop-up obstacle;
  every change is a new map version, turned into link content with
  :func:`onboard.link.content.ground_map_from_obstacle_map` -- per UAV only the
  lanes it flies on (:meth:`MapAuthority.content_for`) -- and, for a pop-up
  obstacle, an :class:`~onboard.link.mapcodec.ObstacleDelta` the UAV
  derives the new version from (:attr:`MapAuthority.last_change`).  Obstacle
  corners are rounded to float32 first (what the link carries), so the ground
  and the UAV buffer exactly the same polygons.
* :func:`mission_gains` solves the safe-mode LQR for the mission's formation
  (:func:`onboard.control.lqr.safe_mode_gains`).
* :class:`GainsSender` repeats one gains version to one UAV (as a scheduler
  source) until the UAV's UAVF_LINK_STATUS reports it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from onboard.control.lqr import SafeModeGains
from onboard.core.identity import SAME_OBSTACLE_TOL_M, holds_obstacle
from onboard.geometry.planar import ConvexPolygon
from onboard.link.content import float32_polygon, gains_messages, ground_map_from_obstacle_map, lanes_for_uav
from onboard.link.mapcodec import GroundMap, ObstacleDelta

__all__ = ["MapAuthority", "GainsSender", "mission_gains", "DUPLICATE_TOL_M"]

_log = logging.getLogger(__name__)

#: Kept for old imports: the identity rule's tolerance (:data:`onboard.core.identity.SAME_OBSTACLE_TOL_M`), m.
DUPLICATE_TOL_M = SAME_OBSTACLE_TOL_M


def mission_gains(mission: Any) -> SafeModeGains:
    """Safe-mode gains of ``mission`` (a :class:`onboard.mission.schema.Scenario`)."""
    from onboard.control.lqr import safe_mode_gains

    return safe_mode_gains(mission.formation_model(), mission.controller.safe_mode, mission.controller.dt_s)


class MapAuthority:
    """The world map and its versions.

    Parameters
    ----------
    mission:
        The mission scenario; its non-pop-up obstacles are the known map.
    """

    def __init__(self, mission: Any) -> None:
        from onboard.danger.modes import build_map

        self.mission = mission
        self.settings = mission.danger
        polys = mission.obstacle_polygons()
        known = [float32_polygon(p) for p, o in zip(polys, mission.obstacles, strict=True) if not o.popup]
        self.world = build_map(known, self.settings, self.settings.buffer_m, mission.n_vehicles, version=1)
        self.version = 1
        #: every lane (reports, tests); the UAVs get :meth:`content_for`
        self.content: GroundMap = ground_map_from_obstacle_map(self.world, self.version)
        #: the obstacles that made the current version from the previous one (None for v1)
        self.last_change: ObstacleDelta | None = None
        self._per_uav: dict[int, GroundMap] = {}
        #: (version, obstacle count) history, for reports
        self.history: list[tuple[int, int]] = [(1, len(known))]

    def is_known(self, poly: ConvexPolygon) -> bool:
        """Whether ``poly`` is an obstacle of the map by the one identity rule (:func:`onboard.core.identity.holds_obstacle`)."""
        return holds_obstacle((o.vertices_m for o in self.world.obstacles), poly.vertices_m)

    def add_obstacle(self, corners_m: Sequence[Sequence[float]]) -> GroundMap | None:
        """Add a reported obstacle; returns the new content, or None if it is already known.

        Raises
        ------
        GeometryError
            The corners are not a valid convex polygon.
        """
        from onboard.danger.modes import add_obstacle
        from onboard.geometry.planar import convex_hull

        poly = float32_polygon(convex_hull(np.asarray(corners_m, dtype=float)))
        if self.is_known(poly):
            return None
        self.world = add_obstacle(self.world, poly, self.settings, self.settings.buffer_m)
        self.version += 1
        self.content = ground_map_from_obstacle_map(self.world, self.version)
        self.last_change = ObstacleDelta(self.version - 1, self.version, (poly.vertices_m.copy(),))
        self._per_uav = {}
        self.history.append((self.version, len(self.world.obstacles)))
        _log.info("map v%d: obstacle added (%d obstacles)", self.version, len(self.world.obstacles))
        return self.content

    def content_for(self, index: int) -> GroundMap:
        """The current map as UAV ``index`` (0-based) receives it: only its lanes' graphs."""
        m = self._per_uav.get(index)
        if m is None:
            m = self._per_uav[index] = ground_map_from_obstacle_map(self.world, self.version, lanes_for_uav(index))
        return m


class GainsSender:
    """Scheduler source repeating one gains version to one UAV until it reports it.

    Parameters
    ----------
    target_system:
        The UAV's system id.
    repeat_s:
        Re-send the whole set this long after the last round, s.
    """

    def __init__(self, target_system: int, repeat_s: float = 1.0) -> None:
        self.target_system = target_system
        self.repeat_s = repeat_s
        self.version = 0
        self.acked_version = 0
        self._msgs: list[Any] = []
        self._queue: list[Any] = []
        self._last_round_s = -np.inf
        self.rounds = 0

    def set_gains(self, version: int, gains: SafeModeGains) -> None:
        """Start sending ``gains`` as ``version``."""
        self.version = version
        self._msgs = gains_messages(version, gains.k_w, gains.u_ff, self.target_system)
        self._queue = []
        self._last_round_s = -np.inf

    def on_status(self, gains_version: int) -> None:
        """The UAV's UAVF_LINK_STATUS reported ``gains_version``."""
        self.acked_version = max(self.acked_version, int(gains_version))

    @property
    def done(self) -> bool:
        """The UAV flies on the newest gains."""
        return self.version > 0 and self.acked_version >= self.version

    def pull_idle(self) -> bool:
        """:meth:`next_message` would return None and change nothing, whatever the time (the scheduler's idle fast path)."""
        return self.done or not self._msgs

    def next_message(self, now_s: float) -> Any | None:
        """Next UAVF_GAINS message due, or None."""
        if self.done or not self._msgs:
            return None
        if not self._queue and now_s - self._last_round_s >= self.repeat_s:
            self._queue = list(self._msgs)
            self._last_round_s = now_s
            self.rounds += 1
        return self._queue.pop(0) if self._queue else None

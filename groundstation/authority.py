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

  An obstacle is checked *before* anything changes (issue 12): finite corners
  within the link codec's :data:`~onboard.link.mapcodec.MAX_COORD_M`, at most
  255 hull corners, a valid convex polygon, and content the map codec can
  encode; a refusal (:class:`ObstacleRefused`) leaves the map and its version
  as they were.  An obstacle whose buffer covers a UAV's last known position
  (:meth:`MapAuthority.note_position`, at first the mission's start positions)
  is refused (:class:`ObstacleCoversUav`) unless ``confirm=True``.

  With a :class:`~groundstation.journal.MapJournal`, every version is
  journalled (fsync'd) before it exists, and a restarted ground station
  rebuilds its world from the journal and continues numbering above every
  version the journal holds (:meth:`MapAuthority.renumber_above` issues the
  same world under a newer version when a UAV holds a version the ground does
  not know).
* :func:`mission_gains` solves the safe-mode LQR for the mission's formation
  (:func:`onboard.control.lqr.safe_mode_gains`).
* :class:`GainsSender` repeats one gains version to one UAV (as a scheduler
  source) until the UAV's UAVF_LINK_STATUS reports it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from onboard.control.lqr import SafeModeGains
from onboard.core.identity import SAME_OBSTACLE_TOL_M, holds_obstacle
from onboard.errors import UavfError
from onboard.geometry.planar import ConvexPolygon
from onboard.link.content import float32_polygon, gains_messages, ground_map_from_obstacle_map, lanes_for_uav
from onboard.link.mapcodec import MAX_COORD_M, GroundMap, MapFormatError, ObstacleDelta, encode_map, encode_obstacle_delta

if TYPE_CHECKING:
    from groundstation.journal import MapJournal

__all__ = ["MapAuthority", "GainsSender", "mission_gains", "DUPLICATE_TOL_M", "ObstacleRefused", "ObstacleCoversUav",
           "MAX_OBSTACLE_CORNERS"]

#: Most corners an obstacle may have (the map codec's one-byte polygon size).
MAX_OBSTACLE_CORNERS = 255


class ObstacleRefused(UavfError):
    """An obstacle was not added (the map and its version are unchanged); the message says why."""


class ObstacleCoversUav(ObstacleRefused):
    """The obstacle's buffer covers UAVs (:attr:`uav_ids`); add it with ``confirm`` if that is meant."""

    def __init__(self, uav_ids: Sequence[int], message: str) -> None:
        self.uav_ids = tuple(uav_ids)
        super().__init__(message)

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
    journal:
        Where versions are persisted (None: nothing is); if it holds versions, the world is
        rebuilt from it (obstacles added and removed in order) and numbering continues above them.
    """

    def __init__(self, mission: Any, journal: MapJournal | None = None) -> None:
        from onboard.danger.modes import build_map

        self.mission = mission
        self.settings = mission.danger
        self.journal = journal
        polys = mission.obstacle_polygons()
        known = [float32_polygon(p) for p, o in zip(polys, mission.obstacles, strict=True) if not o.popup]
        self.world = build_map(known, self.settings, self.settings.buffer_m, mission.n_vehicles, version=1)
        self.version = 1
        #: the obstacles that made the current version from the previous one (None for v1 and after a restart)
        self.last_change: ObstacleDelta | None = None
        self._per_uav: dict[int, GroundMap] = {}
        #: (version, obstacle count) history, for reports
        self.history: list[tuple[int, int]] = [(1, len(known))]
        #: last known horizontal position per UAV id, ENU m (the mission's start positions at first)
        self.positions_m: dict[int, tuple[float, float]] = {
            int(v.id): (float(v.position_m[0]), float(v.position_m[1])) for v in mission.vehicles}
        #: the version restored from the journal (0: none)
        self.restored_version = 0
        if journal is not None and journal.maps:
            self._restore(journal)
        else:
            #: every lane (reports, tests); the UAVs get :meth:`content_for`
            self.content: GroundMap = ground_map_from_obstacle_map(self.world, self.version)
            if journal is not None:
                journal.record_map(1, self._crc(), "mission", obstacles=len(known))

    # ------------------------------------------------------------- journal
    def _crc(self) -> int:
        from onboard.link.mapcodec import map_crc32

        return map_crc32(self.content)

    def _restore(self, journal: MapJournal) -> None:
        """Rebuild the world from ``journal``'s map records; a CRC mismatch issues it above them."""
        from onboard.danger.modes import add_obstacle, build_map
        from onboard.geometry.planar import ConvexPolygon

        world = self.world
        for rec in journal.maps:
            if rec.reason == "mission":
                continue
            try:
                if rec.removed:
                    gone = set(rec.removed)
                    kept = [o for i, o in enumerate(world.obstacles) if i not in gone]
                    world = build_map(kept, self.settings, self.settings.buffer_m, self.mission.n_vehicles, rec.version)
                for poly in rec.added:
                    world = add_obstacle(world, float32_polygon(ConvexPolygon(np.asarray(poly, dtype=float))),
                                         self.settings, self.settings.buffer_m)
            except (UavfError, ValueError) as exc:
                from groundstation.journal import JournalError

                raise JournalError(journal.path, f"map v{rec.version} cannot be rebuilt: {exc}") from None
            self.history.append((rec.version, len(world.obstacles)))
        last = journal.maps[-1]
        self.world, self.version = world, last.version
        self.content = ground_map_from_obstacle_map(self.world, self.version)
        if self._crc() != last.crc32:
            _log.warning("map journal %s: rebuilt v%d has CRC 0x%08x, the journal says 0x%08x; issuing it as v%d",
                         journal.path, last.version, self._crc(), last.crc32, last.version + 1)
            self._new_version(last.version + 1, "restore")
        self.restored_version = self.version
        _log.info("map restored from %s: v%d, %d obstacles; next version v%d", journal.path, self.version,
                  len(self.world.obstacles), self.version + 1)

    def _new_version(
        self, version: int, reason: str, added: Sequence[np.ndarray] = (), content: GroundMap | None = None,
        removed: Sequence[int] = (),
    ) -> None:
        """Make the current world ``version`` (its every-lane ``content`` if known): journal first (durable), then switch."""
        if content is None:
            content = ground_map_from_obstacle_map(self.world, version)
        if self.journal is not None:
            from onboard.link.mapcodec import map_crc32

            self.journal.record_map(version, map_crc32(content), reason, [a.tolist() for a in added],
                                    removed=removed, obstacles=len(self.world.obstacles))
        self.version, self.content = version, content
        self._per_uav = {}
        self.history.append((version, len(self.world.obstacles)))

    def renumber_above(self, version: int) -> GroundMap:
        """Issue the current world again under a version above both ``version`` and every one issued.

        For a UAV that holds ``version`` although the ground did not issue it last (a ground restart
        without its journal, or a conflict): the UAV then takes the ground's map as newer.
        """
        new = max(int(version), self.version, self.journal.max_version if self.journal is not None else 0) + 1
        self.last_change = None
        self._new_version(new, "renumber")
        _log.warning("map v%d: the same world issued above v%d (a UAV held v%d)", new, version, version)
        return self.content

    def record_ack(self, uav_id: int, index: int, version: int) -> None:
        """UAV ``uav_id`` (lane ``index``) applied ``version``: journal it (the current version only)."""
        if self.journal is not None and version == self.version:
            from onboard.link.mapcodec import map_crc32

            self.journal.record_ack(uav_id, version, map_crc32(self.content_for(index)))

    def note_position(self, uav_id: int, x_m: float, y_m: float) -> None:
        """Latest horizontal position of ``uav_id``, ENU m (for the covering check of :meth:`add_obstacle`)."""
        if uav_id in self.positions_m and np.isfinite(x_m) and np.isfinite(y_m):
            self.positions_m[uav_id] = (float(x_m), float(y_m))

    def is_known(self, poly: ConvexPolygon) -> bool:
        """Whether ``poly`` is an obstacle of the map by the one identity rule (:func:`onboard.core.identity.holds_obstacle`)."""
        return holds_obstacle((o.vertices_m for o in self.world.obstacles), poly.vertices_m)

    def add_obstacle(
        self, corners_m: Sequence[Sequence[float]], *, confirm: bool = False, check_cover: bool = False
    ) -> GroundMap | None:
        """Add an obstacle; returns the new content, or None if it is already known.

        Everything is checked before anything changes: on a refusal the map and its version are
        as before, and later obstacles are unaffected.

        Parameters
        ----------
        corners_m:
            ENU corners, m (their convex hull is the obstacle).
        check_cover:
            Refuse an obstacle whose buffer covers a UAV's last known position (operator obstacles).
        confirm:
            Add it even so (the operator confirmed).

        Raises
        ------
        ObstacleRefused
            Corners not finite, beyond the link codec's limit of |coordinate| <= 1e7 m, more than
            255 hull corners, or content the map codec cannot carry.
        ObstacleCoversUav
            ``check_cover`` and the buffer covers UAVs, without ``confirm``.
        GeometryError
            The corners are not a valid convex polygon.
        """
        from onboard.danger.modes import add_obstacle
        from onboard.geometry.planar import buffer_polygon, convex_hull, distance_point_polygon

        try:
            pts = np.asarray(corners_m, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ObstacleRefused(f"obstacle corners are not numbers: {exc}") from None
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ObstacleRefused(f"an obstacle needs at least 3 corners (x, y), got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ObstacleRefused("obstacle corners must be finite numbers")
        far = float(np.max(np.abs(pts)))
        if far > MAX_COORD_M:
            raise ObstacleRefused(f"obstacle corner coordinate {far:g} m is beyond the link's limit of {MAX_COORD_M:g} m")
        poly = float32_polygon(convex_hull(pts))
        if len(poly.vertices_m) > MAX_OBSTACLE_CORNERS:
            raise ObstacleRefused(f"obstacle has {len(poly.vertices_m)} corners (hull); the link carries at most "
                                  f"{MAX_OBSTACLE_CORNERS}")
        if self.is_known(poly):
            return None
        if check_cover:
            keep = buffer_polygon(poly, self.settings.buffer_m)
            covered = [u for u, xy in sorted(self.positions_m.items()) if distance_point_polygon(xy, keep) == 0.0]
            if covered and not confirm:
                what = "the whole fleet" if len(covered) == len(self.positions_m) else f"UAV(s) {covered}"
                raise ObstacleCoversUav(covered, f"the obstacle's {self.settings.buffer_m:g} m buffer covers {what} "
                                                 "(last known positions); repeat with 'confirm' to add it anyway")
            if covered:
                _log.warning("obstacle over UAV(s) %s added on the operator's confirmation", covered)
        world = add_obstacle(self.world, poly, self.settings, self.settings.buffer_m)
        version = self.version + 1
        change = ObstacleDelta(self.version, version, (poly.vertices_m.copy(),))
        try:  # what the link must carry: every lane's content and the obstacle delta
            content = ground_map_from_obstacle_map(world, version)
            encode_map(content)
            encode_obstacle_delta(change)
        except (MapFormatError, UavfError, ValueError, OverflowError) as exc:  # struct.error is a ValueError
            raise ObstacleRefused(f"the map with this obstacle cannot be sent: {exc}") from None
        old_world = self.world
        self.world = world
        try:
            self._new_version(version, "obstacle", (poly.vertices_m,), content)
        except UavfError:
            self.world = old_world  # the journal refused: nothing changed
            raise
        self.last_change = change
        _log.info("map v%d: obstacle added (%d obstacles)", self.version, len(self.world.obstacles))
        return self.content

    def remove_obstacle(self, index: int) -> GroundMap:
        """Remove obstacle ``index`` (0-based, in the map's order); returns the new content.

        The UAVs get the next version (a map delta or the full map: the removal is not an obstacle
        delta).  A real obstacle a UAV senses again is reported and added again.

        Raises
        ------
        ObstacleRefused
            No obstacle ``index``.
        """
        from onboard.danger.modes import build_map

        n = len(self.world.obstacles)
        if not 0 <= index < n:
            raise ObstacleRefused(f"no obstacle {index + 1} (the map has {n})")
        kept = [o for i, o in enumerate(self.world.obstacles) if i != index]
        version = self.version + 1
        world = build_map(kept, self.settings, self.settings.buffer_m, self.mission.n_vehicles, version=version)
        old_world, old_change = self.world, self.last_change
        self.world, self.last_change = world, None
        try:
            self._new_version(version, "remove", removed=(index,))
        except UavfError:
            self.world, self.last_change = old_world, old_change  # the journal refused: nothing changed
            raise
        _log.info("map v%d: obstacle %d removed (%d obstacles)", self.version, index + 1, len(self.world.obstacles))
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

"""When two obstacle descriptions are the same obstacle (used by both ends of the ground link).

A UAV's own detection, a ground map's obstacle and an operator's obstacle are
compared by their corners' centroids: within :data:`SAME_OBSTACLE_TOL_M` they
are one obstacle.  The ground's :class:`groundstation.authority.MapAuthority`
uses it to drop duplicate reports, the autonomy core to stop re-reporting a
detection and to drop its local copy once the ground's map holds it.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["SAME_OBSTACLE_TOL_M", "same_obstacle", "holds_obstacle"]

#: Centroid distance within which two obstacle descriptions are one obstacle, m.
SAME_OBSTACLE_TOL_M = 10.0


def same_obstacle(corners_a_m: ArrayLike, corners_b_m: ArrayLike, tol_m: float = SAME_OBSTACLE_TOL_M) -> bool:
    """Whether two corner lists (``(k, 2)``, m) describe the same obstacle."""
    ca = np.asarray(corners_a_m, dtype=float).reshape(-1, 2).mean(axis=0)
    cb = np.asarray(corners_b_m, dtype=float).reshape(-1, 2).mean(axis=0)
    return bool(np.hypot(*(ca - cb)) < tol_m)


def holds_obstacle(known_corners_m: Iterable[ArrayLike], corners_m: ArrayLike, tol_m: float = SAME_OBSTACLE_TOL_M) -> bool:
    """Whether any of ``known_corners_m`` is the same obstacle as ``corners_m``."""
    return any(same_obstacle(k, corners_m, tol_m) for k in known_corners_m)

"""Random obstacle scenes for property tests and planner benchmarks (no I/O).

A scene is a 1000 m x 600 m field (x east 0..1000, y north 0..600) with
uniformly placed axis-aligned rectangles of side 30-150 m, start on the west
edge (x = 0) and target on the east edge (x = 1000), both with y in the middle
band 200..400 m, and a 4 m buffer (paper Section IV-C).  An obstacle whose
buffer would contain the start or the target is redrawn, so start and target
are never blocked (the scene may still have no path).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.geometry.planar import ConvexPolygon, buffer_polygon, point_in_interior

__all__ = ["Scene", "random_scene"]


@dataclass(frozen=True, eq=False)
class Scene:
    """A planning problem.

    Attributes
    ----------
    obstacles:
        Raw obstacles (rectangles), metres.
    buffered:
        The same obstacles with the buffer zone.
    start_m, target_m:
        ``(2,)`` start and target, metres.
    buffer_m:
        Buffer width, metres.
    """

    obstacles: tuple[ConvexPolygon, ...]
    buffered: tuple[ConvexPolygon, ...]
    start_m: NDArray[np.float64]
    target_m: NDArray[np.float64]
    buffer_m: float


def random_scene(
    rng: np.random.Generator,
    n_obstacles: int,
    field_m: tuple[float, float] = (1000.0, 600.0),
    size_range_m: tuple[float, float] = (30.0, 150.0),
    band_m: tuple[float, float] = (200.0, 400.0),
    buffer_m: float = 4.0,
) -> Scene:
    """Draw a random scene.

    Parameters
    ----------
    rng:
        Random generator (the scene is a pure function of its state).
    n_obstacles:
        Number of rectangles, >= 0.
    field_m:
        Field size (east, north), metres; obstacle centres are uniform in it.
    size_range_m:
        Range of each rectangle side, metres (uniform, independent per side).
    band_m:
        Range of the start's and target's y, metres.
    buffer_m:
        Buffer width, metres.

    Returns
    -------
    Scene
        Start and target are outside every buffer.
    """
    w, h = field_m
    start = np.array([0.0, rng.uniform(*band_m)])
    target = np.array([w, rng.uniform(*band_m)])
    obstacles: list[ConvexPolygon] = []
    buffered: list[ConvexPolygon] = []
    while len(obstacles) < n_obstacles:
        centre = rng.uniform((0.0, 0.0), (w, h))
        size = rng.uniform(size_range_m[0], size_range_m[1], size=2)
        rect = ConvexPolygon.from_rectangle(centre - size / 2, centre + size / 2)
        buf = buffer_polygon(rect, buffer_m)
        if point_in_interior(start, buf) or point_in_interior(target, buf):
            continue
        obstacles.append(rect)
        buffered.append(buf)
    return Scene(tuple(obstacles), tuple(buffered), start, target, buffer_m)

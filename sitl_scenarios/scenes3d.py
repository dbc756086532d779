"""Random cuboid scenes for 3-D planner property tests and benchmarks (no I/O).

A scene is a 1000 m x 600 m field (x east 0..1000, y north 0..600) with
``n`` buildings: axis-aligned cuboids standing on the ground (``z_min = 0``)
with footprint sides uniform in 30-150 m, heights uniform in 20-150 m and
footprint centres uniform in the field; a fraction ``floating_fraction`` of
them are instead "roofs" (``z_min`` uniform in 20-80 m, thickness 10-40 m).
The start is on the west edge (x = 0) and the target on the east edge
(x = 1000 m), both with y uniform in 200..400 m and z uniform in 5..60 m.
Buffer 4 m (paper Section IV-C).  A cuboid whose buffer would contain the
start or the target is redrawn, so neither endpoint is blocked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.geometry.cuboids import AltitudeLimits, Cuboid, PointStatus, buffer_cuboid, classify_point

__all__ = ["Scene3d", "random_scene3d"]


@dataclass(frozen=True, eq=False)
class Scene3d:
    """A 3-D planning problem.

    Attributes
    ----------
    cuboids:
        Raw obstacles, metres.
    buffered:
        The same obstacles with the buffer zone.
    start_m, target_m:
        ``(3,)`` start and target (x east, y north, z up), metres.
    buffer_m:
        Buffer width, metres.
    limits:
        Ground (z = 0) and optional ceiling.
    """

    cuboids: tuple[Cuboid, ...]
    buffered: tuple[Cuboid, ...]
    start_m: NDArray[np.float64]
    target_m: NDArray[np.float64]
    buffer_m: float
    limits: AltitudeLimits


def random_scene3d(
    rng: np.random.Generator,
    n_cuboids: int,
    field_m: tuple[float, float] = (1000.0, 600.0),
    footprint_range_m: tuple[float, float] = (30.0, 150.0),
    height_range_m: tuple[float, float] = (20.0, 150.0),
    endpoint_z_range_m: tuple[float, float] = (5.0, 60.0),
    band_m: tuple[float, float] = (200.0, 400.0),
    buffer_m: float = 4.0,
    floating_fraction: float = 0.0,
    ceiling_z_m: float | None = None,
) -> Scene3d:
    """Draw a random cuboid scene (see the module docstring for the distribution).

    Parameters
    ----------
    rng:
        Random generator (the scene is a pure function of its state).
    n_cuboids:
        Number of obstacles.
    field_m:
        Field size (east, north), metres.
    footprint_range_m, height_range_m:
        Uniform ranges of footprint sides and heights, metres.
    endpoint_z_range_m:
        Uniform range of the start and target altitude, metres.
    band_m:
        Uniform range of the start and target y, metres.
    buffer_m:
        Buffer width, metres.
    floating_fraction:
        Probability that an obstacle is a floating roof instead of a building.
    ceiling_z_m:
        Optional ceiling, metres (must be above every endpoint).

    Returns
    -------
    Scene3d
        The scene.
    """
    limits = AltitudeLimits(0.0, ceiling_z_m)
    start = np.array([0.0, rng.uniform(*band_m), rng.uniform(*endpoint_z_range_m)])
    target = np.array([field_m[0], rng.uniform(*band_m), rng.uniform(*endpoint_z_range_m)])
    cuboids: list[Cuboid] = []
    while len(cuboids) < n_cuboids:
        sx, sy = rng.uniform(*footprint_range_m, size=2)
        cx, cy = rng.uniform(0.0, field_m[0]), rng.uniform(0.0, field_m[1])
        if rng.uniform() < floating_fraction:
            z0 = rng.uniform(20.0, 80.0)
            z1 = z0 + rng.uniform(10.0, 40.0)
        else:
            z0, z1 = 0.0, rng.uniform(*height_range_m)
        c = Cuboid(cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2, z0, z1)
        b = [buffer_cuboid(c, buffer_m)]
        if any(classify_point(p, b, limits)[0] is not PointStatus.FREE for p in (start, target)):
            continue
        cuboids.append(c)
    return Scene3d(
        cuboids=tuple(cuboids),
        buffered=tuple(buffer_cuboid(c, buffer_m) for c in cuboids),
        start_m=start,
        target_m=target,
        buffer_m=buffer_m,
        limits=limits,
    )

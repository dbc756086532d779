"""Polygonal (2-D) and polyhedral (3-D) inner approximations of the MPC's norm constraints (eq. 18, [18]).

``|u| <= r`` (a disc) is replaced by the regular ``M``-gon inscribed in it,
``n_k . u <= r cos(pi/M)`` for the ``M`` outward unit normals ``n_k``.  Every
point of the polygon lies inside the disc, so the approximation is safe; it
gives away at most ``1 - cos(pi/M)`` of the radius (1.9 % for M = 16).

The non-convex lower bound ``|v| >= v_min`` is linearised about a direction
``c``: ``c . v >= v_min`` implies ``|v| >= v_min``.  To keep the QP matrix
constant (so OSQP never refactorises), ``c`` is taken from the same polygon
normals as the upper speed bound: the normal closest to the linearisation
direction (the previously planned velocity, see :mod:`onboard.control.mpc`), at most
``pi/M`` away.

In 3-D the ball is replaced by the polytope of ``M`` planes with normals
spread evenly over the sphere (a Fibonacci lattice), ``n_k . x <= f r`` with
``f = min_u max_k n_k . u`` (the polytope's inscribed-ness, computed on a dense
sample and rounded down): for M = 32, f ≈ 0.90, i.e. at most 10 % of the
radius is given away in the worst direction.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "polygon_normals",
    "inner_radius_factor",
    "sphere_normals",
    "polyhedron_inner_factor",
    "ball_normals",
    "closest_normals",
]

FloatArray = NDArray[np.float64]


def polygon_normals(sides: int) -> FloatArray:
    """Outward unit normals ``(M, 2)`` of a regular ``M``-gon, the first pointing along +x."""
    if sides < 3:
        raise ValueError(f"a polygon needs at least 3 sides, got {sides}")
    ang = 2.0 * math.pi * np.arange(sides) / sides
    return np.column_stack([np.cos(ang), np.sin(ang)])


def inner_radius_factor(sides: int) -> float:
    """Apothem / circumradius of the regular ``M``-gon: ``cos(pi/M)``."""
    return math.cos(math.pi / sides)



def sphere_normals(count: int) -> FloatArray:
    """``count`` unit normals ``(M, 3)`` spread evenly over the sphere (Fibonacci lattice)."""
    if count < 6:
        raise ValueError(f"a polyhedron needs at least 6 faces, got {count}")
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (1.0 + math.sqrt(5.0)) * k
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def polyhedron_inner_factor(normals: FloatArray, samples: int = 40000) -> float:
    """Largest ``f`` such that ``{x : n_k . x <= f r}`` lies inside the ball of radius ``r``.

    The polytope ``{x : n_k . x <= c}`` reaches farthest, in direction ``u``,
    to ``c / max_k n_k . u``; so the factor is ``min_u max_k n_k . u`` over
    unit ``u``.  It is computed on a dense Fibonacci sample of directions and
    reduced by the sample's angular spacing, so it is never too large.
    """
    u = sphere_normals(samples)
    worst = float(np.min(np.max(u @ normals.T, axis=1)))
    spacing = math.sqrt(4.0 * math.pi / samples)  # rad, about the gap between samples
    return worst * math.cos(spacing)


def ball_normals(dim: int, count: int) -> tuple[FloatArray, float]:
    """Normals and inner factor of the inscribed polygon (2-D) or polyhedron (3-D) of a ball.

    Returns ``(normals (M, dim), f)``: ``n_k . x <= f r`` for all ``k`` implies ``|x| <= r``.
    """
    if dim == 2:
        return polygon_normals(count), inner_radius_factor(count)
    if dim == 3:
        n = sphere_normals(count)
        return n, polyhedron_inner_factor(n)
    raise ValueError(f"dim must be 2 or 3, got {dim}")


def closest_normals(directions: FloatArray, normals: FloatArray) -> NDArray[np.int64]:
    """Index of the normal with the largest dot product with each row of ``directions``."""
    idx: NDArray[np.int64] = np.argmax(directions @ normals.T, axis=1)
    return idx

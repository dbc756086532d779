"""Relative formation dynamics (paper Section II-B/C, eq. 7-11).

The relative state of the consecutive pair ``(i, i+1)`` is
``x_r^i = x^i - x^{i+1}`` (positions and velocities), so
``x_r = C_agg x_w``.  The relative controls are ``u_r^i = u^i - u^{i+1}``; the
last block row of ``D_agg`` is the reference vehicle's (vehicle N's) own
control, which makes ``D_agg`` square and invertible (eq. 11).
"""

from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import NDArray

__all__ = ["c_agg", "d_agg", "d_agg_inverse", "relative_states"]

FloatArray = NDArray[np.float64]


def c_agg(n_vehicles: int, dim: int) -> FloatArray:
    """State aggregation matrix ``C_agg`` of shape ``((N-1) 2dim, N 2dim)`` (eq. 10-11)."""
    if n_vehicles < 2:
        raise ValueError(f"a formation needs at least 2 vehicles, got {n_vehicles}")
    s = 2 * dim
    c = np.zeros(((n_vehicles - 1) * s, n_vehicles * s))
    for i in range(n_vehicles - 1):
        c[i * s:(i + 1) * s, i * s:(i + 1) * s] = np.eye(s)
        c[i * s:(i + 1) * s, (i + 1) * s:(i + 2) * s] = -np.eye(s)
    return c


def d_agg(n_vehicles: int, dim: int) -> FloatArray:
    """Control aggregation matrix ``D_agg`` of shape ``(N dim, N dim)`` (eq. 11)."""
    if n_vehicles < 2:
        raise ValueError(f"a formation needs at least 2 vehicles, got {n_vehicles}")
    d = np.eye(n_vehicles * dim)
    for i in range(n_vehicles - 1):
        d[i * dim:(i + 1) * dim, (i + 1) * dim:(i + 2) * dim] = -np.eye(dim)
    return d


def d_agg_inverse(n_vehicles: int, dim: int) -> FloatArray:
    """Closed-form inverse of :func:`d_agg`: ``u^i = sum_{j>=i} v^j`` (upper block ones)."""
    # numpy's stubs type kron() as floating[Any]; the operands are float64
    return cast(FloatArray, np.kron(np.triu(np.ones((n_vehicles, n_vehicles))), np.eye(dim)))


def relative_states(states_w: FloatArray, dim: int) -> FloatArray:
    """``x_r = C_agg x_w`` without forming the matrix; ``states_w`` has shape ``(N, 2dim)``."""
    s = np.asarray(states_w, dtype=np.float64)
    return (s[:-1] - s[1:]).reshape(-1)

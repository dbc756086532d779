"""Vehicle model (paper Section II-A, eq. 1-6): unit-mass double integrators.

One UAV's state is ``[p (dim), v (dim)]`` in local ENU (metres, m/s); its input
is the acceleration (force on a unit mass) ``u (dim)`` in m/s^2.  ``dim`` is 2
for the paper's constant-altitude case and 3 for the cuboid extension: the
same code serves both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "continuous_model",
    "discrete_model",
    "fleet_model",
    "DoubleIntegrator",
]

FloatArray = NDArray[np.float64]


def continuous_model(dim: int) -> tuple[FloatArray, FloatArray]:
    """Continuous-time ``(A, B)`` of one UAV (eq. 4's diagonal block ``iA``, ``iB``).

    Parameters
    ----------
    dim:
        Number of spatial axes (2 or 3).
    """
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    a = np.zeros((2 * dim, 2 * dim))
    a[:dim, dim:] = np.eye(dim)
    b = np.zeros((2 * dim, dim))
    b[dim:, :] = np.eye(dim)
    return a, b


def discrete_model(dim: int, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation of the double integrator.

    ``Ad = expm(A dt) = [[I, dt I], [0, I]]`` and
    ``Bd = int_0^dt expm(A s) ds B = [[dt^2/2 I], [dt I]]`` (closed form because
    ``A`` is nilpotent, ``A^2 = 0``).

    Parameters
    ----------
    dim:
        Number of spatial axes (2 or 3).
    dt_s:
        Sample time in seconds (> 0).
    """
    if not (dt_s > 0.0 and np.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive finite number, got {dt_s}")
    eye = np.eye(dim)
    ad = np.block([[eye, dt_s * eye], [np.zeros((dim, dim)), eye]])
    bd = np.vstack([0.5 * dt_s * dt_s * eye, dt_s * eye])
    return ad, bd


def fleet_model(n_vehicles: int, dim: int) -> tuple[FloatArray, FloatArray]:
    """Block-diagonal ``(A_w, B_w)`` of ``n_vehicles`` uncoupled UAVs (eq. 4-6)."""
    if n_vehicles < 1:
        raise ValueError(f"n_vehicles must be >= 1, got {n_vehicles}")
    a, b = continuous_model(dim)
    # numpy's stubs type kron() as floating[Any]; the operands are float64
    return cast(FloatArray, np.kron(np.eye(n_vehicles), a)), cast(FloatArray, np.kron(np.eye(n_vehicles), b))


@dataclass
class DoubleIntegrator:
    """A simulated UAV: exact ZOH propagation of one double integrator.

    Attributes
    ----------
    position_m, velocity_m_s:
        Current state, local ENU.
    """

    position_m: FloatArray
    velocity_m_s: FloatArray

    def __post_init__(self) -> None:
        self.position_m = np.asarray(self.position_m, dtype=float).copy()
        self.velocity_m_s = np.asarray(self.velocity_m_s, dtype=float).copy()
        if self.position_m.shape != self.velocity_m_s.shape or self.position_m.ndim != 1:
            raise ValueError("position_m and velocity_m_s must be 1-D arrays of equal length")

    @property
    def dim(self) -> int:
        return int(self.position_m.shape[0])

    @property
    def state(self) -> FloatArray:
        """``[p, v]`` as one vector (a copy)."""
        return np.concatenate([self.position_m, self.velocity_m_s])

    def step(self, accel_m_s2: FloatArray, dt_s: float) -> None:
        """Advance by ``dt_s`` holding ``accel_m_s2`` constant (exact)."""
        a = np.asarray(accel_m_s2, dtype=float)
        self.position_m = self.position_m + self.velocity_m_s * dt_s + 0.5 * a * dt_s * dt_s
        self.velocity_m_s = self.velocity_m_s + a * dt_s

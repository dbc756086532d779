"""Safe-mode upper layer gains (paper Section III-A-1, eq. 12-14), corrected.

The formation system has the state ``z = [x_r ; v_N]``: the relative states of
consecutive pairs (eq. 8) and the reference vehicle's velocity, and the
control ``v = D_agg u_w`` (eq. 10-11: relative forces plus the reference
vehicle's own force).  Its dynamics are block-diagonal double (and single)
integrators, ``z' = A_z z + B_z v``.

The infinite-horizon tracking cost (eq. 12)
``J = int (z - z_d)' Q (z - z_d) + v' R v dt`` gives ``v = -R^-1 B' (P z + h)``
with (see ``docs/safe_mode.md`` for the derivation; the printed eq. 14 has
``R`` where ``R^-1`` belongs, in both lines; its second line is already the
closed-loop form)::

    P A + A' P - P B R^-1 B' P + Q = 0
    (A - B R^-1 B' P)' h = Q z_d

This module is run where the gains are computed (scenario set-up, later the
ground station); it uses scipy.  The onboard reference generator
(:mod:`onboard.control.reference`) only multiplies by the matrices produced here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from onboard.errors import SolverError
from onboard.model.formation import Formation
from onboard.model.relative import c_agg, d_agg_inverse
from onboard.model.vehicle import fleet_model
from onboard.settings import require_nonnegative, require_positive

__all__ = [
    "LqrWeights",
    "SafeModeGains",
    "solve_care",
    "solve_tracking_lqr",
    "formation_system",
    "safe_mode_gains",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LqrWeights:
    """Diagonal weights of eq. 12 (per axis).

    Attributes
    ----------
    q_position:
        Weight on relative position error, 1/m^2.
    q_velocity:
        Weight on relative velocity error, s^2/m^2.
    q_reference_velocity:
        Weight on the reference vehicle's velocity error, s^2/m^2.
    r_relative:
        Weight on relative forces, s^4/m^2.
    r_reference:
        Weight on the reference vehicle's own force, s^4/m^2.
    """

    q_position: float = 0.001
    q_velocity: float = 0.05
    q_reference_velocity: float = 0.05
    r_relative: float = 1.0
    r_reference: float = 1.0

    def __post_init__(self) -> None:
        require_nonnegative(self, "q_velocity")
        require_positive(self, "q_position", "q_reference_velocity", "r_relative", "r_reference")


def solve_care(a: FloatArray, b: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
    """Stabilising solution of ``P A + A' P - P B R^-1 B' P + Q = 0`` (Laub's Schur method).

    Raises
    ------
    SolverError
        If the Hamiltonian has eigenvalues on the imaginary axis (no
        stabilising solution) or the result fails the residual check.
    """
    from scipy.linalg import schur  # ground-side only

    n = a.shape[0]
    r_inv = np.linalg.inv(r)
    ham = np.block([[a, -b @ r_inv @ b.T], [-q, -a.T]])
    t, z, sdim = schur(ham, sort="lhp")
    if sdim != n:
        raise SolverError(f"Riccati equation has no stabilising solution ({sdim} of {n} stable modes)")
    u1, u2 = z[:n, :n], z[n:, :n]
    try:
        p = np.linalg.solve(u1.T, u2.T).T
    except np.linalg.LinAlgError:
        raise SolverError("Riccati equation has no stabilising solution (system not stabilisable)") from None
    p = 0.5 * (p + p.T)
    res = p @ a + a.T @ p - p @ b @ r_inv @ b.T @ p + q
    scale = max(1.0, float(np.max(np.abs(q))), float(np.max(np.abs(p))))
    if not np.all(np.isfinite(p)) or np.max(np.abs(res)) > 1e-8 * scale:
        raise SolverError(f"Riccati residual too large: {np.max(np.abs(res)):.3g}")
    return p


def solve_tracking_lqr(
    a: FloatArray, b: FloatArray, q: FloatArray, r: FloatArray, z_d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Corrected eq. 14: return ``(P, K, h, v_ff)`` with ``v = -K z + v_ff``.

    ``K = R^-1 B' P``, ``h = (A_cl')^-1 Q z_d`` with ``A_cl = A - B K``, and
    ``v_ff = -R^-1 B' h``.
    """
    p = solve_care(a, b, q, r)
    r_inv = np.linalg.inv(r)
    k = r_inv @ b.T @ p
    a_cl = a - b @ k
    # numpy's stubs type solve() as floating[Any]; the operands are float64
    h = cast(FloatArray, np.linalg.solve(a_cl.T, q @ z_d))
    v_ff: FloatArray = -r_inv @ b.T @ h
    return p, k, h, v_ff


def formation_system(n_vehicles: int, dim: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(A_z, B_z, T)`` of the formation system, with ``z = T x_w``.

    ``T`` stacks ``C_agg`` (relative states) and the selector of the
    reference (last) vehicle's velocity.
    """
    s = 2 * dim
    n_rel = (n_vehicles - 1) * s
    nz = n_rel + dim
    a = np.zeros((nz, nz))
    b = np.zeros((nz, n_vehicles * dim))
    for i in range(n_vehicles - 1):
        a[i * s:i * s + dim, i * s + dim:(i + 1) * s] = np.eye(dim)
        b[i * s + dim:(i + 1) * s, i * dim:(i + 1) * dim] = np.eye(dim)
    b[n_rel:, (n_vehicles - 1) * dim:] = np.eye(dim)
    sel = np.zeros((dim, n_vehicles * s))
    sel[:, (n_vehicles - 1) * s + dim:] = np.eye(dim)
    t = np.vstack([c_agg(n_vehicles, dim), sel])
    return a, b, t


@dataclass(frozen=True)
class SafeModeGains:
    """Everything the onboard reference generator needs (what the ground station sends).

    Attributes
    ----------
    k_w:
        World-frame feedback ``u_w = -k_w x_w + u_ff`` (``(N dim, N 2dim)``).
    u_ff:
        World-frame feedforward, m/s^2.
    phi:
        Exact discrete closed-loop transition of ``x_w`` over ``dt_s``.
    gamma:
        Exact discrete closed-loop constant term over ``dt_s``.
    dt_s:
        Sample time of ``phi``/``gamma``.
    n_vehicles, dim:
        Fleet size and spatial dimension.
    """

    k_w: FloatArray
    u_ff: FloatArray
    phi: FloatArray
    gamma: FloatArray
    dt_s: float
    n_vehicles: int
    dim: int


def _weights_matrices(n: int, dim: int, w: LqrWeights) -> tuple[FloatArray, FloatArray]:
    q_pair = np.concatenate([np.full(dim, w.q_position), np.full(dim, w.q_velocity)])
    q = np.diag(np.concatenate([np.tile(q_pair, n - 1), np.full(dim, w.q_reference_velocity)]))
    r = np.diag(np.concatenate([np.full((n - 1) * dim, w.r_relative), np.full(dim, w.r_reference)]))
    return q, r


def safe_mode_gains(formation: Formation, weights: LqrWeights, dt_s: float) -> SafeModeGains:
    """Solve the corrected eq. 12-14 for ``formation`` and map the law to every UAV.

    The formation-system law ``v = -K z + v_ff`` becomes, through
    ``z = T x_w`` and ``u_w = D_agg^-1 v``, ``u_w = -D^-1 K T x_w + D^-1 v_ff``.
    The closed loop ``x_w' = (A_w - B_w D^-1 K T) x_w + B_w D^-1 v_ff`` is
    discretised exactly (matrix exponential of the affine system).
    """
    from scipy.linalg import expm  # ground-side only

    n, dim = formation.n_vehicles, formation.dim
    a_z, b_z, t = formation_system(n, dim)
    q, r = _weights_matrices(n, dim, weights)
    _, k, _, v_ff = solve_tracking_lqr(a_z, b_z, q, r, formation.desired_z())
    d_inv = d_agg_inverse(n, dim)
    k_w = d_inv @ k @ t
    u_ff = d_inv @ v_ff
    a_w, b_w = fleet_model(n, dim)
    nx = a_w.shape[0]
    aug = np.zeros((nx + 1, nx + 1))
    aug[:nx, :nx] = a_w - b_w @ k_w
    aug[:nx, nx] = b_w @ u_ff
    e = expm(aug * dt_s)
    return SafeModeGains(k_w=k_w, u_ff=u_ff, phi=e[:nx, :nx], gamma=e[:nx, nx], dt_s=dt_s, n_vehicles=n, dim=dim)

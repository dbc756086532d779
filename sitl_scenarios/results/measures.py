"""Measurements of the report that are not flights: eq. 14 as printed against the corrected form.

The paper prints eq. 14 as ``P A + A' P - P B R B' P + Q = 0`` and ``A' H - P B R B' H - Q x_d = 0``: the
second line is already the closed-loop form ``(A - B R^-1 B' P)' H = Q x_d`` up to the same typo, ``R`` where
``R^-1`` belongs, in both lines.  The printed Riccati equation is the true one with ``R`` replaced by
``R^-1``, so its solution is :func:`onboard.control.lqr.solve_care` with ``inv(R)``.  With ``R = I`` (the
paper's square) the typo is invisible; with ``R != I`` the printed ``P`` leaves a residual in the true
equation and the gain is off by a factor.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from onboard.control.lqr import LqrWeights, _weights_matrices, formation_system, solve_care

__all__ = ["eq14_printed_vs_corrected"]


def eq14_printed_vs_corrected(n_vehicles: int, dim: int, weights: LqrWeights, r_scales: tuple[float, ...] = (1.0, 4.0)
                              ) -> list[dict[str, Any]]:
    """For each ``R`` scale: the printed equation's relative residual in the true CARE and its gain ratio."""
    a, b, _ = formation_system(n_vehicles, dim)
    q, r0 = _weights_matrices(n_vehicles, dim, weights)
    out = []
    for s in r_scales:
        r = s * r0
        r_inv = np.asarray(np.linalg.inv(r), dtype=np.float64)
        p_true = solve_care(a, b, q, r)
        p_printed = solve_care(a, b, q, r_inv)  # the printed P B R B' P term: the true CARE with R^-1 for R
        res = p_printed @ a + a.T @ p_printed - p_printed @ b @ r_inv @ b.T @ p_printed + q
        k_true, k_printed = r_inv @ b.T @ p_true, r_inv @ b.T @ p_printed
        out.append({
            "r_scale": float(s),
            "care_residual_relative": float(np.linalg.norm(res) / np.linalg.norm(q)),
            "gain_ratio": float(np.linalg.norm(k_printed) / np.linalg.norm(k_true)),
        })
    return out

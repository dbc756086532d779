"""The identification step sequence (pure): acceleration commands in scenario ENU, 10 Hz."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["StepProgram", "step_program"]


@dataclass(frozen=True)
class StepProgram:
    """Commands ``accel_enu_m_s2[k]`` at ``t_s[k]`` (s from the start of the program), 2-D."""

    t_s: NDArray[np.float64]
    accel_enu_m_s2: NDArray[np.float64]


def step_program(accel_m_s2: float, dt_s: float = 0.1, hold_s: float = 2.0) -> StepProgram:
    """Steps of ``accel_m_s2`` along east, then north, then a fast doublet (the MPC's reversals), then small
    north pulses (0.3 x, 0.5 s on, 0.5 s off).

    Each leg: accelerate for ``hold_s``, coast as long, brake as long, settle as long; the doublet
    reverses the acceleration every 0.5 s, the weaving the real-SITL runs showed.  Net velocity change of
    every leg is zero, so the vehicle ends near hover and within a few tens of metres of where it began.
    """
    if not (accel_m_s2 > 0 and dt_s > 0 and hold_s > 0):
        raise ValueError(f"step_program: accel, dt and hold must be > 0, got {accel_m_s2}, {dt_s}, {hold_s}")
    n = int(round(hold_s / dt_s))
    rows: list[tuple[float, float]] = [(0.0, 0.0)] * n
    for axis in ((1.0, 0.0), (0.0, 1.0)):
        a = (accel_m_s2 * axis[0], accel_m_s2 * axis[1])
        rows += [a] * n + [(0.0, 0.0)] * n + [(-a[0], -a[1])] * n + [(0.0, 0.0)] * n
    m = int(round(0.5 / dt_s))
    for sign in (1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0):
        rows += [(sign * accel_m_s2, 0.0)] * m
    small = 0.3 * accel_m_s2  # below the jerk and acceleration limits: the lag and delay alone
    for sign in (1.0, -1.0, -1.0, 1.0):
        rows += [(0.0, sign * small)] * m + [(0.0, 0.0)] * m
    rows += [(0.0, 0.0)] * n
    acc = np.array(rows, dtype=float)
    return StepProgram(np.arange(len(acc)) * dt_s, acc)

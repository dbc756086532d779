"""Fit the built-in multicopter to a recording (pure): replay the recorded setpoints into its dynamics.

The model is the built-in vehicle's own (:class:`sitl_scenarios.builtin_vehicle.dynamics.Multicopter`, the same
class the vehicle process flies): the setpoint (position, velocity, acceleration reference, as the adapter sent
it) takes effect ``delay_s`` after it was sent; the position controller ``a = a_ref + kv (v_ref + kp (p_ref - p)
- v)`` is limited to the autopilot's acceleration limit and rate-limited to ``jerk_max_m_s3``; the achieved
acceleration follows through a first-order lag ``tau_s``.  :func:`fit` chooses those five numbers to minimise
the RMS horizontal velocity error against what the autopilot reported, by Nelder-Mead from the built-in
defaults.  :func:`replay` is also what the replay test bounds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import differential_evolution, minimize

from sitl_scenarios.builtin_vehicle.dynamics import Multicopter, MulticopterLimits

__all__ = ["ModelParams", "FitResult", "replay", "velocity_rms", "fit", "accel_limit_of", "PHYSICS_HZ"]

PHYSICS_HZ = 50.0
G_M_S2 = 9.80665


@dataclass(frozen=True)
class ModelParams:
    """The fitted numbers (the built-in multicopter's :class:`MulticopterLimits` fields of the same names)."""

    tau_s: float
    delay_s: float
    jerk_max_m_s3: float
    kp_1_s: float
    kv_1_s: float

    @classmethod
    def builtin_default(cls) -> ModelParams:
        """The built-in vehicle as it was before any fit (no delay, no jerk limit)."""
        d = MulticopterLimits()
        return cls(d.tau_s, d.delay_s, d.jerk_max_m_s3, d.kp_1_s, d.kv_1_s)

    def limits(self, accel_max_m_s2: float, base: MulticopterLimits | None = None,
               extrapolate: bool = False) -> MulticopterLimits:
        """``base`` with these numbers, this acceleration limit and the setpoint extrapolation."""
        return replace(base or MulticopterLimits(), max_accel_m_s2=accel_max_m_s2, max_speed_xy_m_s=100.0,
                       extrapolate_setpoint=extrapolate, **asdict(self))


@dataclass(frozen=True)
class FitResult:
    """A fit: the parameters, the RMS velocity error before (built-in defaults) and after, m/s."""

    params: ModelParams
    accel_max_m_s2: float
    rms_default_m_s: float
    rms_fitted_m_s: float
    evaluations: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (inf jerk as None)."""
        p = asdict(self.params)
        p["jerk_max_m_s3"] = None if not math.isfinite(p["jerk_max_m_s3"]) else p["jerk_max_m_s3"]
        return {"params": p, "accel_max_m_s2": self.accel_max_m_s2, "rms_velocity_error_m_s":
                {"builtin_default": self.rms_default_m_s, "fitted": self.rms_fitted_m_s}, "evaluations": self.evaluations}


def extrapolates(recording: dict[str, Any]) -> bool:
    """Whether the recording's autopilot advances its target between setpoints (ArduPilot: yes, PX4: no)."""
    return str(recording.get("profile", "")).startswith("ardupilot")


def accel_limit_of(recording: dict[str, Any]) -> float:
    """The autopilot's horizontal acceleration limit from the recording's parameters, m/s^2."""
    p = recording.get("params", {})
    if "WPNAV_ACCEL" in p:
        return float(p["WPNAV_ACCEL"]) / 100.0
    if "MPC_TILTMAX_AIR" in p:
        return G_M_S2 * math.tan(math.radians(float(p["MPC_TILTMAX_AIR"])))
    return MulticopterLimits().max_accel_m_s2


def _columns(recording: dict[str, Any]) -> dict[str, NDArray[np.float64]]:
    arr = np.asarray(recording["rows"], dtype=float)
    return {name: arr[:, i] for i, name in enumerate(recording["columns"])}


def replay(recording: dict[str, Any], params: ModelParams, accel_max_m_s2: float | None = None) -> NDArray[np.float64]:
    """The model's horizontal position and velocity at the recording's rows: ``(n, 4)`` = pe, pn, ve, vn."""
    c = _columns(recording)
    t = c["t_s"]
    a_lim = accel_max_m_s2 if accel_max_m_s2 is not None else accel_limit_of(recording)
    model = Multicopter(limits=params.limits(a_lim, extrapolate=extrapolates(recording)), pos_ned_m=[c["pe"][0], c["pn"][0], 0.0],
                        vel_ned_m_s=[c["ve"][0], c["vn"][0], 0.0])
    dt = 1.0 / PHYSICS_HZ
    out = np.empty((len(t), 4))
    n = len(t)
    k_sp = 0  # the setpoint in effect: the newest row sent at least delay_s ago
    time = float(t[0])
    for i in range(n):
        while time < t[i] - 1e-12:
            while k_sp + 1 < n and t[k_sp + 1] + params.delay_s <= time + 1e-12:
                k_sp += 1
            switch = t[k_sp + 1] + params.delay_s if k_sp + 1 < n else math.inf
            # steps of at most 1/PHYSICS_HZ that end where the setpoint changes: the cost is continuous in delay_s
            h = min(dt, t[i] - time, switch - time)
            a = model.accel_for([c["ref_pe"][k_sp], c["ref_pn"][k_sp], 0.0], [c["ref_ve"][k_sp], c["ref_vn"][k_sp], 0.0],
                                [c["ref_ae"][k_sp], c["ref_an"][k_sp], 0.0], time - params.delay_s - t[k_sp])
            a[2] = 0.0
            model.step(a, h, armed=True)
            model.pos_ned_m[2] = 0.0
            time += h
        out[i] = (model.pos_ned_m[0], model.pos_ned_m[1], model.vel_ned_m_s[0], model.vel_ned_m_s[1])
    return out


def velocity_rms(recording: dict[str, Any], params: ModelParams, accel_max_m_s2: float | None = None) -> float:
    """RMS of the horizontal velocity difference model - autopilot over the recording, m/s."""
    c = _columns(recording)
    sim = replay(recording, params, accel_max_m_s2)
    d = np.hypot(sim[:, 2] - c["ve"], sim[:, 3] - c["vn"])
    return float(np.sqrt(np.mean(d * d)))


#: search box: lag, delay, log10 of the jerk limit, kp, kv
_BOUNDS = ((0.02, 1.5), (0.0, 0.8), (math.log10(0.5), math.log10(300.0)), (0.1, 6.0), (0.2, 12.0))


def _params(y: NDArray[np.float64]) -> ModelParams:
    return ModelParams(float(y[0]), float(y[1]), float(10.0 ** y[2]), float(y[3]), float(y[4]))


def fit(recording: dict[str, Any], max_evaluations: int = 1500, seed: int = 0) -> FitResult:
    """Fit :class:`ModelParams` to ``recording`` (see the module docstring).

    The cost has local minima (a longer lag trades against a lower jerk limit, and the accel limit clips
    differently), which defeat a local search from the defaults: a seeded differential evolution over the box
    ``_BOUNDS`` (about ``max_evaluations`` replays) finds the basin, Nelder-Mead polishes it.  Deterministic for a
    seed; never reports a fit worse than the built-in defaults.
    """
    a_lim = accel_limit_of(recording)
    default = ModelParams.builtin_default()
    rms0 = velocity_rms(recording, default, a_lim)

    def cost(y: NDArray[np.float64]) -> float:
        return velocity_rms(recording, _params(y), a_lim)

    popsize = 8
    gens = max(5, max_evaluations // (popsize * len(_BOUNDS)) - 1)
    de = differential_evolution(cost, _BOUNDS, maxiter=gens, popsize=popsize, seed=seed, tol=1e-8, polish=False,
                                init="sobol")
    lo, hi = np.array([b[0] for b in _BOUNDS]), np.array([b[1] for b in _BOUNDS])
    nm = minimize(lambda y: cost(np.clip(y, lo, hi)), de.x, method="Nelder-Mead",
                  options={"maxfev": 400, "xatol": 1e-5, "fatol": 1e-8})
    y, f = (np.clip(nm.x, lo, hi), float(nm.fun)) if nm.fun < de.fun else (de.x, float(de.fun))
    if f < rms0:
        return FitResult(_params(y), a_lim, rms0, f, int(de.nfev + nm.nfev))
    return FitResult(default, a_lim, rms0, rms0, int(de.nfev + nm.nfev))

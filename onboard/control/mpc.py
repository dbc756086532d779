"""Lower-layer MPC tracker (paper Section III-A-2, eq. 15-18).

Control-increment form: the decision variable is
``dU = [du(k|k) ... du(k+H_z-1|k)]`` and the predicted outputs are
``Z = Theta dU + psi x(k) + Gamma u(k-1)`` (eq. 17).  The output is the whole
state ``y = [p, v]`` so both the reference positions and velocities of the
upper layer are tracked.  The cost is eq. 18,
``(Z - w)' Q_k (Z - w) + dU' R_k dU``.

Constraints on every predicted step (see :mod:`onboard.control.constraints`): total
acceleration inside an inscribed polygon of radius ``a_max``; total speed
inside an inscribed polygon of radius ``v_max``; and ``c . v >= v_min`` with
``c`` the polygon normal closest to the previously planned velocity — a lower bound
on one of the speed rows, so only the bound vectors change between steps.

The QP is built once (:meth:`MpcTracker.setup`); each step only updates
``q``, ``l``, ``u`` and warm-starts OSQP.  A step whose QP is not solved never
applies the solver output: it returns a safe fallback command and the reason.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from onboard.control.constraints import ball_normals, closest_normals
from onboard.model.vehicle import discrete_model
from onboard.settings import SettingError, require_int_range, require_nonnegative, require_positive

__all__ = ["VehicleLimits", "MpcSettings", "MpcResult", "MpcTracker", "QP_SOLVERS", "prediction_matrices"]

#: Fraction of the acceleration limit the speed floor's ramp assumes reachable (a UAV below ``v_min``).
REACH_RESERVE = 0.9

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class _OsqpSolver(Protocol):
    """The part of ``osqp.OSQP`` this module uses (osqp ships no type stubs, so its results are ``Any``)."""

    def setup(self, **settings: Any) -> Any: ...

    def update(self, **data: Any) -> Any: ...

    def warm_start(self, **start: Any) -> Any: ...

    def solve(self, raise_error: bool = ...) -> Any: ...


#: The QP solvers :class:`MpcTracker` can use (``MpcSettings.solver``).
QP_SOLVERS = ("daqp", "osqp")
#: DAQP's exit flags that mean an optimum (1: optimal; 2: optimal with soft constraints relaxed, unused here).
_DAQP_OPTIMAL = (1, 2)
#: The status string of each DAQP exit flag (daqp's api.h).
_DAQP_STATUS = {1: "solved", 2: "solved", -1: "primal infeasible", -2: "cycling", -3: "unbounded",
                -4: "maximum iterations reached", -5: "nonconvex", -6: "overdetermined initial active set",
                -7: "time limit reached"}
#: DAQP's infinity: bounds beyond +-this are treated as absent.
_DAQP_INF = 1e30
#: Obstacle normals the DAQP form keeps rows for between steps (see :meth:`MpcTracker.setup`).
_NORMAL_SLOTS = 8
#: OSQP's infinity: ``OSQP.update()`` clips the bounds to +-this before passing them on.
_OSQP_INFTY = 1e30


def _direct_solver(solver: Any) -> Any:
    """The extension object behind an ``osqp.OSQP`` (osqp >= 1.0), or None.

    :meth:`MpcTracker.step` passes its vectors to it directly, as ``OSQP.update()``,
    ``warm_start()`` and ``solve()`` do, without their per-call Python work (the
    cache of data for derivatives, which this module never asks for, and the
    result namespace).  Any other osqp goes through the public methods.
    """
    import osqp

    ext = getattr(solver, "_solver", None)
    infty = getattr(solver, "constant", lambda _name: None)("OSQP_INFTY")
    if (ext is None or infty != _OSQP_INFTY or not getattr(osqp, "__version__", "0").startswith("1.")
            or not all(hasattr(ext, a) for a in ("update_data_vec", "update_data_mat", "warm_start", "solve",
                                                   "info", "solution"))):
        return None
    return ext


@dataclass(frozen=True)
class VehicleLimits:
    """Vehicle limits (paper Section IV: 17.9-35.7 m/s, 4.9 m/s^2).

    Attributes
    ----------
    speed_min_m_s, speed_max_m_s:
        Total (ground) speed band.
    accel_max_m_s2:
        Bound on the total acceleration.
    climb_max_m_s, descent_max_m_s:
        3-D only: bounds on the vertical speed (up, down).
    altitude_min_m, altitude_max_m:
        3-D only: the UAV stays between these heights above the ground
        (z = 0); no ceiling when ``altitude_max_m`` is None.
    """

    speed_min_m_s: float = 17.9
    speed_max_m_s: float = 35.7
    accel_max_m_s2: float = 4.9
    climb_max_m_s: float = 6.0
    descent_max_m_s: float = 4.0
    altitude_min_m: float = 5.0
    altitude_max_m: float | None = None

    def __post_init__(self) -> None:
        require_positive(self, "speed_min_m_s", "speed_max_m_s", "accel_max_m_s2", "climb_max_m_s", "descent_max_m_s")
        require_nonnegative(self, "altitude_min_m")
        if self.altitude_max_m is not None and not self.altitude_max_m > self.altitude_min_m:
            raise SettingError(
                "altitude_max_m", f"must be above altitude_min_m ({self.altitude_min_m}), got {self.altitude_max_m}"
            )
        if self.speed_min_m_s >= self.speed_max_m_s:
            raise SettingError(
                "speed_min_m_s",
                f"must be below speed_max_m_s ({self.speed_min_m_s} >= {self.speed_max_m_s})",
            )


@dataclass(frozen=True)
class MpcSettings:
    """MPC weights and solver settings.

    Attributes
    ----------
    horizon_steps:
        Prediction horizon ``H_z`` (samples).
    q_position:
        Weight on position tracking error, 1/m^2.
    q_velocity:
        Weight on velocity tracking error, s^2/m^2.
    r_delta_u:
        Weight on control increments, s^4/m^2.
    polygon_sides:
        Sides of the inscribed polygons approximating the norm constraints (2-D).
    polyhedron_faces:
        Faces of the inscribed polyhedra approximating them in 3-D.
    max_iter:
        OSQP iteration cap (the bound on the QP's work per step: a 486-class
        onboard computer needs it small, see ``onboard.core.autonomy.MPC_PROFILES``).
    inexact_residual:
        A QP stopped by ``max_iter`` is still used when OSQP's primal
        residual (its largest constraint violation, in each row's unit:
        m/s^2, m/s, m) is at most this and so is every obstacle slack
        (how far the plan enters a buffer, m); 0 = never (the step falls
        back).  The inscribed polygons keep ``(1 - cos(pi / sides))`` of the
        speed and acceleration limits in reserve (8 sides: 0.37 m/s^2 of 4.9,
        2.7 m/s of 35.7), so later steps of the plan may violate the QP rows
        by this much and still respect the true limits; the applied (first)
        command is saturated at ``a_max`` and its next speed checked against
        the speed band (3-D: and the climb/descent limits, which have no
        reserve).
    solver:
        The QP solver: ``daqp`` (a dual active-set method: the exact optimum
        of the QP within ``primal_tol`` 1e-6, its factorisation kept between
        steps and warm-started from the last active set) or ``osqp`` (ADMM to
        ``eps_abs``/``eps_rel``: the reference, and the one whose iterations
        can be capped with a usable iterate, ``inexact_residual``).  Measured
        side by side on the QPs of paper_obstacles: docs/safe_mode.md.
    eps_abs, eps_rel:
        OSQP tolerances.
    check_termination:
        OSQP checks convergence every this many iterations.
    rho_update_interval:
        OSQP's ``adaptive_rho_interval``: iterations between step-size (rho)
        updates, each a refactorisation; 0 = OSQP's default (50 in OSQP 1.1).
        With a small ``max_iter`` it must be below it, or rho never adapts and
        a cold start never converges (every later step then stops at the cap).
    speed_margin_m_s:
        Added to ``v_min`` in the QP so OSQP's tolerance never lets the
        speed fall below the true limit (the polygons already give margin
        on the upper bounds).
    """

    horizon_steps: int = 20
    q_position: float = 1.0
    q_velocity: float = 1.0
    r_delta_u: float = 1.0
    polygon_sides: int = 16
    polyhedron_faces: int = 32
    max_iter: int = 4000
    inexact_residual: float = 0.0
    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    check_termination: int = 5
    rho_update_interval: int = 0
    speed_margin_m_s: float = 0.05
    obstacle_slack_weight: float = 1.0e4
    solver: str = "daqp"

    def __post_init__(self) -> None:
        if self.solver not in QP_SOLVERS:
            raise SettingError("solver", f"must be one of {', '.join(QP_SOLVERS)}, got {self.solver!r}")
        if self.solver == "daqp" and self.inexact_residual > 0:
            raise SettingError("inexact_residual", "needs solver 'osqp' (an active-set iterate stopped early is "
                               "not a usable plan); got solver 'daqp'")
        require_int_range(self, "horizon_steps", 1, 500)
        require_positive(self, "q_position", "q_velocity", "r_delta_u", "eps_abs", "eps_rel")
        require_nonnegative(self, "speed_margin_m_s", "inexact_residual")
        require_positive(self, "obstacle_slack_weight")
        require_int_range(self, "polygon_sides", 6, 64)
        require_int_range(self, "polyhedron_faces", 8, 200)
        require_int_range(self, "max_iter", 1, 1_000_000)
        require_int_range(self, "check_termination", 1, 1000)
        require_int_range(self, "rho_update_interval", 0, 1_000_000)
        if self.inexact_residual > 0 and not 0 < self.rho_update_interval < self.max_iter:
            raise SettingError("rho_update_interval", f"must be in 1..max_iter-1 ({self.max_iter - 1}) when inexact_residual "
                               f"is set, or a capped cold start never adapts rho; got {self.rho_update_interval}")


@dataclass(frozen=True)
class MpcResult:
    """Outcome of one MPC step.

    Attributes
    ----------
    accel_m_s2:
        Command to apply (ENU), m/s^2.
    solved:
        True when the QP was solved and its first input is applied.
    status:
        OSQP status string, or the reason for the fallback.
    iterations:
        OSQP iterations used.
    inexact:
        True when the QP stopped at ``max_iter`` and its iterate was used
        (``solved`` is then True too; see ``MpcSettings.inexact_residual``).
    """

    accel_m_s2: FloatArray
    solved: bool
    status: str
    iterations: int
    inexact: bool = False


def prediction_matrices(
    a: FloatArray, b: FloatArray, c: FloatArray, horizon: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(Theta, psi, Gamma)`` of eq. 17 for ``x+ = A x + B u``, ``y = C x``.

    ``psi = [CA; CA^2; ...; CA^H]``, ``Gamma = [C S_0; ...; C S_{H-1}]`` and
    ``Theta[i, l] = C S_{i-l}`` for ``l <= i``, with ``S_j = sum_{l=0}^{j} A^l B``.
    """
    n, m = b.shape
    p = c.shape[0]
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(a @ powers[-1])
    s_sum = []
    acc = np.zeros((n, m))
    for j in range(horizon):
        acc = acc + powers[j] @ b
        s_sum.append(c @ acc)
    psi = np.vstack([c @ powers[i + 1] for i in range(horizon)])
    gamma = np.vstack(s_sum)
    theta = np.zeros((horizon * p, horizon * m))
    for i in range(horizon):
        for col in range(i + 1):
            theta[i * p:(i + 1) * p, col * m:(col + 1) * m] = s_sum[i - col]
    return theta, psi, gamma


class MpcTracker:
    """MPC tracking one UAV's reference under speed and acceleration limits (2-D or 3-D).

    Lifecycle: construct → :meth:`setup` (builds and factorises the QP) →
    :meth:`step` every control period.
    """

    def __init__(
        self, dim: int, dt_s: float, limits: VehicleLimits, settings: MpcSettings, *, obstacle_constraints: bool = False
    ) -> None:
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        self.dim = dim
        self.dt_s = dt_s
        self.limits = limits
        self.settings = settings
        #: Build the QP with one soft obstacle half-plane per step (danger mode).
        #: Off for obstacle-free flights: the slack variables worsen OSQP's conditioning.
        self.obstacle_constraints = obstacle_constraints
        self._solver: _OsqpSolver | None = None
        self.fallbacks = 0
        #: Steps whose QP stopped at ``max_iter`` and whose iterate was used.
        self.inexact = 0
        self._reasons_logged: set[str] = set()

    def setup(self) -> None:
        """Build ``Theta, psi, Gamma``, the QP matrices, and set up the QP solver once."""
        from scipy import sparse

        st, d = self.settings, self.dim
        h, m = st.horizon_steps, d
        a, b = discrete_model(d, self.dt_s)
        n = a.shape[0]
        theta, psi, gamma = prediction_matrices(a, b, np.eye(n), h)
        qw = np.tile(np.concatenate([np.full(d, st.q_position), np.full(d, st.q_velocity)]), h)
        p_hess = 2.0 * (theta.T @ (qw[:, None] * theta) + st.r_delta_u * np.eye(h * m))
        self._g = 2.0 * theta.T * qw[None, :]  # q = G (f - w)
        self._psi, self._gamma, self._theta = psi, gamma, theta
        vel_rows = np.concatenate([np.arange(i * n + d, (i + 1) * n) for i in range(h)])
        self._theta_v = theta[vel_rows]
        self._psi_v, self._gamma_v = psi[vel_rows], gamma[vel_rows]

        self._normals, self._kf = ball_normals(d, st.polygon_sides if d == 2 else st.polyhedron_faces)
        self._sides = self._normals.shape[0]
        big_n = np.kron(np.eye(h), self._normals)  # (H M, H d)
        cum = np.kron(np.tril(np.ones((h, h))), np.eye(m))  # U = 1 u_prev + cum dU
        a_acc = big_n @ cum
        a_spd = big_n @ self._theta_v
        # 3-D: vertical speed and altitude rows (v_z and p_z of every step)
        pos_rows = np.concatenate([np.arange(i * n, i * n + d) for i in range(h)])
        if d == 3:
            vz_rows = np.array([i * n + d + 2 for i in range(h)])
            pz_rows = np.array([i * n + 2 for i in range(h)])
            a_vert = np.vstack([theta[vz_rows], theta[pz_rows]])
            self._vert_rows = np.concatenate([vz_rows, pz_rows])
        else:
            a_vert = np.zeros((0, h * m))
            self._vert_rows = np.zeros(0, dtype=int)
        a_spd = np.vstack([a_spd, a_vert])
        # Obstacle half-planes (danger mode): n_i . p(k+i) + s_i >= c_i, one per step,
        # softened by slacks s_i >= 0.  The normals change, so these rows' values are
        # updated in place (fixed sparsity pattern: both axes of every dU up to step i).
        self._theta_p = theta[pos_rows]
        self._psi_p, self._gamma_p = psi[pos_rows], gamma[pos_rows]
        n_du = h * m
        ho = h if self.obstacle_constraints else 0  # obstacle rows = slack variables
        self._ho = ho
        a_obs_pattern = np.zeros((ho, n_du + ho))
        for i in range(ho):
            a_obs_pattern[i, : (i + 1) * m] = 1.0
            a_obs_pattern[i, n_du + i] = 1.0
        zeros = np.zeros((a_acc.shape[0] + a_spd.shape[0], ho))
        a_con = np.vstack([np.hstack([np.vstack([a_acc, a_spd]), zeros]), a_obs_pattern,
                           np.hstack([np.zeros((ho, n_du)), np.eye(ho)])])
        self._n_acc = a_acc.shape[0]
        self._vmin_row0 = self._n_acc + np.arange(h) * self._sides  # first speed row of each step
        #: (k+1) dt kf REACH_RESERVE per step: the speed gain the polygon-bounded acceleration allows by step k, per m/s^2
        self._reach_steps = np.arange(1, h + 1) * self.dt_s * self._kf * REACH_RESERVE
        self._n_spd = a_spd.shape[0] - a_vert.shape[0]
        self._n_vert = a_vert.shape[0]
        self._obs_row0 = self._n_acc + self._n_spd + self._n_vert
        a_csc = sparse.csc_matrix(a_con)
        a_csc.sort_indices()
        col_of = np.repeat(np.arange(a_csc.shape[1]), np.diff(a_csc.indptr))  # column of each entry
        ent_rows = a_csc.indices
        sel = (ent_rows >= self._obs_row0) & (ent_rows < self._obs_row0 + ho) & (col_of < n_du)
        self._obs_idx = np.flatnonzero(sel)
        self._obs_step = ent_rows[sel] - self._obs_row0
        self._obs_axis = col_of[sel] % m
        # coefficient of dU column c in position axis a of step i
        tp = self._theta_p.reshape(h, d, n_du)
        self._obs_coef = tp[self._obs_step, self._obs_axis, col_of[sel]]
        self._a_data = a_csc.data.copy()
        self._obs_normals = np.ones((h, d)) / np.sqrt(d)
        self._a_data[self._obs_idx] = self._obs_normals[self._obs_step, self._obs_axis] * self._obs_coef
        n_rows = a_con.shape[0]
        self._l = np.full(n_rows, -np.inf)
        self._u = np.full(n_rows, np.inf)
        self._l[self._obs_row0 + ho:] = 0.0  # slacks >= 0
        p_full = np.zeros((n_du + ho, n_du + ho))
        p_full[:n_du, :n_du] = p_hess
        p_full[n_du:, n_du:] = 2.0 * st.obstacle_slack_weight * np.eye(ho)
        self._q = np.zeros(n_du + ho)
        self._q[n_du:] = st.obstacle_slack_weight
        self._n_du = n_du
        a_csc.data = self._a_data.copy()
        self._daqp: Any = None
        self._daqp_free: Any = None
        self._solver = None
        self._ext = None
        if st.solver == "daqp":
            import daqp

            # Dense data (60 columns at most in 2-D).  Obstacle half-planes: besides the H_z rows of the
            # common layout (whose normals are written in place, a refactorisation each time), H_z rows for
            # each of _NORMAL_SLOTS normals kept between steps.  The keep-out polygons do not change between
            # map versions, so neither do the normals their separating edges have: a step's half-plane goes
            # to the rows of its normal's slot (a bound only), and the matrix changes only when a normal is
            # seen first.  Unused rows are free (-inf..inf) and cannot change the optimum.
            base = a_csc.toarray()
            self._n_base = n_rows
            nv = n_du + ho
            self._tp = self._theta_p.reshape(h, d, n_du)
            self._slot_rows = np.zeros((_NORMAL_SLOTS * ho, nv))
            self._slot_key: dict[bytes, int] = {}
            self._slot_used = 0
            if ho:
                for k in range(_NORMAL_SLOTS):  # every slot starts as the x axis (no zero rows for DAQP)
                    self._fill_slot(k, np.eye(d)[0])
            self._a_dense = np.ascontiguousarray(np.vstack([base, self._slot_rows]))
            self._obs_entry_rc = (ent_rows[self._obs_idx], col_of[self._obs_idx])
            self._h_dense = np.ascontiguousarray(p_full)
            self._slot_lower = np.full(_NORMAL_SLOTS * ho, -_DAQP_INF)
            self._daqp = daqp.Model()
            m_rows = self._a_dense.shape[0]
            self._l_buf = np.full(m_rows, -_DAQP_INF)
            self._u_buf = np.full(m_rows, _DAQP_INF)
            self._l_buf[:n_rows] = np.maximum(self._l, -_DAQP_INF)
            self._u_buf[:n_rows] = np.minimum(self._u, _DAQP_INF)
            flag, _ = self._daqp.setup(self._h_dense, self._q.copy(), self._a_dense, self._u_buf.copy(),
                                       self._l_buf.copy())
            if flag < 0:
                raise RuntimeError(f"DAQP could not set up the MPC's QP (exit flag {flag})")
            self._daqp.settings = {"iter_limit": st.max_iter}
            #: per DAQP model: its last solve failed, so the next starts from an empty active set
            self._daqp_reset = {"full": False, "free": False}
            # Steps without an active half-plane (most of a flight) solve the obstacle-free QP: the same
            # optimum (every obstacle row free, so each slack is 0 at the optimum, its cost being
            # w s + w s^2 with s >= 0), at two thirds of the columns and three quarters of the rows.
            if ho:
                m0 = self._obs_row0
                self._free_rows = m0
                self._daqp_free = daqp.Model()
                flag, _ = self._daqp_free.setup(np.ascontiguousarray(p_full[:n_du, :n_du]), self._q[:n_du].copy(),
                                                np.ascontiguousarray(base[:m0, :n_du]), self._u_buf[:m0].copy(),
                                                self._l_buf[:m0].copy())
                if flag < 0:
                    raise RuntimeError(f"DAQP could not set up the MPC's obstacle-free QP (exit flag {flag})")
                self._daqp_free.settings = {"iter_limit": st.max_iter}
        else:
            self._setup_osqp(p_full, a_csc)
        self._du_prev: FloatArray | None = None
        self._v_pred: FloatArray | None = None
        # per-step work, precomputed (step() only fills these buffers; the arithmetic is unchanged)
        self._vel_rows, self._pos_rows = vel_rows, pos_rows
        self._acc_upper = self._u[: self._n_acc].reshape(h, self._sides)  # a view: one row per step
        if self._daqp is None:
            self._l_buf = np.empty(n_rows)
            self._u_buf = np.empty(n_rows)
        self._ws = np.zeros(n_du + ho)  # warm start: the shifted plan, zeros after it
        #: The last solved ``dU`` (for inspection and tests), or None.
        self.last_delta_u: FloatArray | None = None
        #: The last solution's obstacle slacks, metres (0 = constraints held).
        self.last_slack_m: FloatArray | None = None

    def _setup_osqp(self, p_full: FloatArray, a_csc: Any) -> None:
        import osqp
        from scipy import sparse

        st = self.settings
        self._solver = osqp.OSQP()
        self._solver.setup(
            P=sparse.triu(sparse.csc_matrix(p_full), format="csc"),
            q=self._q,
            A=a_csc,
            l=self._l,
            u=self._u,
            verbose=False,
            warm_starting=True,
            polishing=False,
            max_iter=st.max_iter,
            eps_abs=st.eps_abs,
            eps_rel=st.eps_rel,
            check_termination=st.check_termination,
            **({"adaptive_rho_interval": st.rho_update_interval} if st.rho_update_interval else {}),
        )
        self._ext = _direct_solver(self._solver)

    def step(
        self,
        state: FloatArray,
        u_prev_m_s2: FloatArray,
        reference: FloatArray,
        halfplanes: tuple[FloatArray, FloatArray, NDArray[np.bool_]] | None = None,
    ) -> MpcResult:
        """One MPC step.

        Parameters
        ----------
        state:
            ``[p, v]`` of this UAV now (ENU, m and m/s).
        u_prev_m_s2:
            Acceleration applied during the last period, ``u(k-1)``.
        reference:
            ``(H_z, 2dim)`` future references ``[p, v]`` for ``k+1 .. k+H_z``.
        halfplanes:
            Optional obstacle constraints ``(normals (H_z, dim), offsets (H_z,), active (H_z,))``:
            the predicted position at step i must satisfy ``normals[i] . p >= offsets[i]``
            where ``active[i]`` (softened by a heavily weighted slack).
        """
        if self._solver is None and self._daqp is None:
            raise RuntimeError("MpcTracker.setup() must be called before step()")
        st, lim, d = self.settings, self.limits, self.dim
        h = st.horizon_steps
        x = np.asarray(state, dtype=float)
        u_prev = np.asarray(u_prev_m_s2, dtype=float)
        w = np.asarray(reference, dtype=float).reshape(-1)
        # a finite sum means every element is finite (NaN and inf propagate); only a non-finite
        # sum (a non-finite element, or an overflow) needs the element-wise check
        if not math.isfinite(float(x.sum()) + float(u_prev.sum()) + float(w.sum())) and not (
                np.all(np.isfinite(x)) and np.all(np.isfinite(u_prev)) and np.all(np.isfinite(w))):
            return self._fallback(x, "non-finite state, input or reference")
        f = self._psi @ x + self._gamma @ u_prev
        f_v = f[self._vel_rows]  # = psi_v x + gamma_v u_prev: the same rows of the same products
        q = self._q
        n_du = self._n_du
        np.matmul(self._g, f - w, out=q[:n_du])
        n_u = self._normals @ u_prev
        upper = self._u
        np.subtract(lim.accel_max_m_s2 * self._kf, n_u, out=self._acc_upper)  # every step's rows alike
        spd = (f_v.reshape(h, d) @ self._normals.T).ravel()  # (H M,) normal components of the free response
        s0, s1 = self._n_acc, self._n_acc + self._n_spd
        np.subtract(lim.speed_max_m_s * self._kf, spd, out=upper[s0:s1])
        lower = self._l
        # inactive obstacle rows are loose (-inf..inf); OSQP refactorises when a row turns
        # active or inactive (its step size changes), counted in bench_onboard_footprint.py.
        # (A finite far bound instead avoids that but slowed convergence: 3x more steps at the cap.)
        lower[: self._obs_row0 + self._ho] = -np.inf
        if self._n_vert:
            fz = f[self._vert_rows]  # the free response's vertical speeds and heights
            vz, pz = fz[:h], fz[h:]
            upper[s1:s1 + h] = lim.climb_max_m_s - vz
            lower[s1:s1 + h] = -lim.descent_max_m_s - vz
            top = np.inf if lim.altitude_max_m is None else lim.altitude_max_m
            upper[s1 + h:s1 + 2 * h] = top - pz
            lower[s1 + h:s1 + 2 * h] = lim.altitude_min_m - pz
        a_changed = False
        any_obstacle = False
        if halfplanes is None and self._daqp is not None and self._ho:
            self._slot_lower.fill(-_DAQP_INF)  # no half-plane this step: every slot row free
        if halfplanes is not None:
            if not self._ho:
                raise ValueError("this MpcTracker was built without obstacle_constraints")
            normals, offsets, active = halfplanes
            any_obstacle = bool(np.any(active))
            if self._daqp is not None:
                normals, offsets, active, a_changed = self._place_in_slots(f, normals, offsets, active)
                # an inactive row is free (-inf..inf): its matrix entries cannot change the optimum, so they
                # keep their old values and only a change in an active row's normal costs a new factorisation
                normals = np.where(active[:, None], normals, self._obs_normals)
            if not np.array_equal(normals, self._obs_normals):
                self._obs_normals = np.array(normals, dtype=float)
                vals = self._obs_normals[self._obs_step, self._obs_axis] * self._obs_coef
                if self._daqp is not None:
                    self._a_dense[self._obs_entry_rc] = vals
                    a_changed = True
                elif self._ext is not None:
                    self._ext.update_data_mat(P_x=None, P_i=None, A_x=vals, A_i=self._obs_idx)
                elif self._solver is not None:
                    self._solver.update(Ax=vals, Ax_idx=self._obs_idx)
            f_p = f[self._pos_rows].reshape(h, d)  # = psi_p x + gamma_p u_prev
            rows = self._obs_row0 + np.flatnonzero(active)
            lower[rows] = (offsets - np.sum(normals * f_p, axis=1))[active]
        dirs = self._linearisation_directions(x[d:], w[self._vel_rows].reshape(h, d))
        k_idx = closest_normals(dirs, self._normals)
        rows = self._vmin_row0 + k_idx
        # the floor each step can reach from the current speed (a copter taking off below v_min, a UAV slowed by its
        # autopilot): n . v0 + (k+1) dt a_max, with a reserve; a floor out of reach made the QP infeasible (fallbacks)
        reach = self._normals[k_idx] @ x[d:] + self._reach_steps * lim.accel_max_m_s2
        lower[rows] = np.minimum(lim.speed_min_m_s + st.speed_margin_m_s, reach) - spd[rows - self._n_acc]
        if self._daqp is not None:
            if self._daqp_free is not None and not any_obstacle and not a_changed:
                return self._solve_daqp_free(x, u_prev, f_v, lower, upper)
            return self._solve_daqp(x, u_prev, f_v, lower, upper, a_changed)
        assert self._solver is not None
        ext = self._ext
        if ext is not None:  # what OSQP.update() passes on: the bounds clipped to +-OSQP_INFTY
            ext.update_data_vec(q=q, l=np.maximum(lower, -_OSQP_INFTY, out=self._l_buf),
                                u=np.minimum(upper, _OSQP_INFTY, out=self._u_buf))
        else:
            self._solver.update(q=q, l=lower, u=upper)
        if self._du_prev is not None:
            ws = self._ws
            ws[: n_du - d] = self._du_prev[d:n_du]
            if ext is not None:
                ext.warm_start(ws, None)
            else:
                self._solver.warm_start(x=ws)
        if ext is not None and "solve" not in vars(self._solver):  # (tests wrap OSQP.solve to count)
            ext.solve()
            info = ext.info
            status, iters, x_sol = str(info.status), int(info.iter), ext.solution.x
        else:
            res = self._solver.solve(raise_error=False)
            info = res.info
            status, iters, x_sol = str(info.status), int(info.iter), res.x
        finite = x_sol is not None and (math.isfinite(float(x_sol.sum())) or bool(np.all(np.isfinite(x_sol))))
        inexact = (status in ("maximum iterations reached", "solved inaccurate") and finite and st.inexact_residual > 0.0
                   and float(info.prim_res) <= st.inexact_residual)
        if inexact:
            # the bounded-time iterate: usable only if its first command keeps the speed band
            du0 = np.asarray(x_sol)[:d]
            u0 = u_prev + du0
            mag0 = float(np.linalg.norm(u0))
            if mag0 > lim.accel_max_m_s2:
                u0 = u0 * (lim.accel_max_m_s2 / mag0)
            v1 = x[d:] + self.dt_s * u0
            nxt = float(np.linalg.norm(v1))
            inexact = lim.speed_min_m_s <= nxt <= lim.speed_max_m_s
            if d == 3:  # the vertical rows have no polygon reserve: check the first step's climb rate
                inexact &= -lim.descent_max_m_s <= float(v1[2]) <= lim.climb_max_m_s
            if self._ho:  # soft obstacle rows: a slack is how far the plan enters a buffer, m
                inexact &= float(np.max(np.asarray(x_sol)[self._n_du:], initial=0.0)) <= st.inexact_residual
        if (status != "solved" and not inexact) or not finite:
            self._du_prev = None
            self._v_pred = None
            return self._fallback(x, f"QP not solved: {status}", iters)
        if inexact:
            self.inexact += 1
        return self._accept(np.asarray(x_sol), u_prev, f_v, status, iters, inexact)

    def _fill_slot(self, k: int, normal: FloatArray) -> None:
        """Rows of normal slot ``k``: ``normal . p(k+i) + s_i`` for every step i (dU and slack columns)."""
        h, n_du = self.settings.horizon_steps, self._n_du
        rows = self._slot_rows[k * h:(k + 1) * h]
        rows[:, :n_du] = np.einsum("j,ijc->ic", normal, self._tp)
        rows[np.arange(h), n_du + np.arange(h)] = 1.0

    def _place_in_slots(
        self, f: FloatArray, normals: FloatArray, offsets: FloatArray, active: NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], bool]:
        """Put this step's active half-planes in their normals' slots (DAQP); returns what is left for the
        common obstacle rows (the normals that found no slot) and whether the matrix changed."""
        h, d = self.settings.horizon_steps, self.dim
        normals = np.ascontiguousarray(normals, dtype=float)
        lower = self._slot_lower
        lower.fill(-_DAQP_INF)
        idx = np.flatnonzero(active)
        if not idx.size:
            return normals, offsets, active, False
        keys = [normals[i].tobytes() for i in idx]
        new = [key for key in dict.fromkeys(keys) if key not in self._slot_key]
        changed = False
        if new and self._slot_used + len(new) > _NORMAL_SLOTS:  # full: start again with this step's normals
            self._slot_key.clear()
            self._slot_used = 0
            new = list(dict.fromkeys(keys))
        for key in new[: _NORMAL_SLOTS - self._slot_used]:
            k = self._slot_used
            self._slot_used += 1
            self._slot_key[key] = k
            self._fill_slot(k, np.frombuffer(key, dtype=float))
            changed = True
        if changed:
            self._a_dense[self._n_base:] = self._slot_rows
        f_p = f[self._pos_rows].reshape(h, d)
        rhs = offsets - np.sum(normals * f_p, axis=1)
        rest = active.copy()
        for i, key in zip(idx, keys, strict=True):
            slot = self._slot_key.get(key)
            if slot is not None:
                lower[slot * h + i] = rhs[i]
                rest[i] = False
        return normals, offsets, rest, changed

    def _solve_daqp(self, x: FloatArray, u_prev: FloatArray, f_v: FloatArray, lower: FloatArray, upper: FloatArray,
                    a_changed: bool) -> MpcResult:
        """Solve this step's QP with DAQP (warm-started from the last active set) and accept or fall back."""
        model = self._daqp
        n = self._n_base
        lo, hi = self._l_buf, self._u_buf
        np.maximum(lower, -_DAQP_INF, out=lo[:n])
        np.minimum(upper, _DAQP_INF, out=hi[:n])
        if self._ho:
            lo[n:] = self._slot_lower
        data: dict[str, Any] = {"f": self._q, "bupper": hi, "blower": lo}
        if a_changed:
            data["A"] = self._a_dense
        x_sol, iters, status, info = self._daqp_solve(model, data, "full")
        if x_sol is None:
            return self._fallback(x, f"QP not solved: {status}", iters)
        #: DAQP's multipliers of the last solved QP, one per row (positive: upper bound active; negative: lower).
        self.last_duals = info["lam"]
        return self._accept(np.asarray(x_sol, dtype=float), u_prev, f_v, "solved", iters, False)

    def _solve_daqp_free(self, x: FloatArray, u_prev: FloatArray, f_v: FloatArray, lower: FloatArray,
                         upper: FloatArray) -> MpcResult:
        """:meth:`_solve_daqp` for a step without an active obstacle row: the obstacle-free QP (slacks 0)."""
        m0, n_du = self._free_rows, self._n_du
        data: dict[str, Any] = {"f": self._q[:n_du], "bupper": np.minimum(upper[:m0], _DAQP_INF),
                                "blower": np.maximum(lower[:m0], -_DAQP_INF)}
        x_sol, iters, status, _info = self._daqp_solve(self._daqp_free, data, "free")
        if x_sol is None:
            return self._fallback(x, f"QP not solved: {status}", iters)
        sol = np.zeros(n_du + self._ho)
        sol[:n_du] = x_sol
        self.last_duals = None
        return self._accept(sol, u_prev, f_v, "solved", iters, False)

    def _daqp_solve(self, model: Any, data: dict[str, Any], which: str) -> tuple[Any, int, str, Any]:
        """Update and solve one DAQP model; ``(solution, iterations, status, info)``, the solution None when
        the QP was not solved (then the plan is dropped and the model's next solve starts cold)."""
        if self._daqp_reset[which]:
            data["sense"] = np.zeros(data["bupper"].shape[0], dtype=np.int32)
            self._daqp_reset[which] = False
        model.update(**data)
        x_sol, _fval, flag, info = model.solve()
        iters = int(info["iterations"])
        status = _DAQP_STATUS.get(int(flag), f"daqp exit flag {flag}")
        finite = x_sol is not None and (math.isfinite(float(x_sol.dot(x_sol))) or bool(np.all(np.isfinite(x_sol))))
        if int(flag) not in _DAQP_OPTIMAL or not finite:
            self._du_prev = None
            self._v_pred = None
            self._daqp_reset[which] = True
            return None, iters, status, info
        return x_sol, iters, status, info

    def _accept(self, sol: FloatArray, u_prev: FloatArray, f_v: FloatArray, status: str, iters: int,
                inexact: bool) -> MpcResult:
        """Keep a solved plan (for the next warm start and linearisation) and return its first command."""
        lim, d, h, n_du = self.limits, self.dim, self.settings.horizon_steps, self._n_du
        self._du_prev = sol
        du = sol[:n_du]
        self.last_slack_m = sol[n_du:]
        self.last_delta_u = du
        z_pred = (self._theta_v @ du + f_v).reshape(h, d)
        self._v_pred = z_pred
        u_cmd = u_prev + du[:d]
        mag = math.sqrt(float(u_cmd.dot(u_cmd)))  # = np.linalg.norm (its 1-D form)
        if mag > lim.accel_max_m_s2:  # only OSQP's tolerance (eps) can put it here: saturate
            u_cmd = u_cmd * (lim.accel_max_m_s2 / mag)
        return MpcResult(accel_m_s2=u_cmd, solved=True, status=status, iterations=iters, inexact=inexact)

    def _linearisation_directions(self, v_now: FloatArray, v_ref: FloatArray) -> FloatArray:
        """Directions ``(H_z, dim)`` about which ``|v| >= v_min`` is linearised at each step.

        The previous solution's predicted velocities, shifted one step (as in
        sequential convex programming): this keeps the shifted previous plan
        feasible, so a reference that turns faster than the UAV can does not
        make the QP infeasible.  Without a previous solution (first step, after
        a fallback) the current velocity direction is used at every step, or,
        below the speed floor (a copter after take-off), the reference's
        velocity ``v_ref`` of each step: the floor then ramps up along the way
        the UAV is asked to go, not along an arbitrary axis.
        """
        h = self.settings.horizon_steps
        if self._v_pred is None:
            if float(np.linalg.norm(v_now)) < self.limits.speed_min_m_s and float(np.min(np.linalg.norm(v_ref, axis=1))) > 0.0:
                return np.asarray(v_ref, dtype=float)
            return np.repeat(v_now[None, :], h, axis=0)
        dirs = np.empty_like(self._v_pred)
        dirs[:-1] = self._v_pred[1:]
        dirs[-1] = self._v_pred[-1]
        return dirs

    def predict(self, state: FloatArray, u_prev_m_s2: FloatArray, delta_u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Predicted ``(Z, U)`` over the horizon for increments ``delta_u`` (eq. 17).

        Returns the outputs ``(H_z, 2dim)`` and the inputs ``(H_z, dim)``.
        """
        h, d = self.settings.horizon_steps, self.dim
        z = self._theta @ delta_u + self._psi @ state + self._gamma @ u_prev_m_s2
        u = np.asarray(u_prev_m_s2)[None, :] + np.cumsum(np.asarray(delta_u).reshape(h, d), axis=0)
        return z.reshape(h, 2 * d), u

    def _fallback(self, x: FloatArray, reason: str, iterations: int = 0) -> MpcResult:
        """Safe command: no turn; accelerate along the velocity only to re-enter the speed band."""
        self.fallbacks += 1
        # the first fallback of each kind is a warning, repeats are debug (no log flood at 10 Hz)
        level = logging.DEBUG if reason in self._reasons_logged else logging.WARNING
        self._reasons_logged.add(reason)
        log.log(level, "MPC fallback: %s", reason)
        d, lim = self.dim, self.limits
        v = x[d:] if np.all(np.isfinite(x)) else np.zeros(d)
        speed = float(np.linalg.norm(v))
        a = np.zeros(d)
        if speed > 1e-9:
            lo = lim.speed_min_m_s + self.settings.speed_margin_m_s
            hi = lim.speed_max_m_s * self._kf
            target = min(max(speed, lo), hi)
            mag = np.clip((target - speed) / self.dt_s, -lim.accel_max_m_s2 * self._kf, lim.accel_max_m_s2 * self._kf)
            a = v / speed * mag
        if d == 3:
            # level off: cancel the vertical speed within the acceleration budget
            a[2] = float(np.clip(-v[2] / self.dt_s, -lim.accel_max_m_s2 * self._kf * 0.7, lim.accel_max_m_s2 * self._kf * 0.7))
            a[:2] *= 0.7
        return MpcResult(accel_m_s2=a, solved=False, status=reason, iterations=iterations)

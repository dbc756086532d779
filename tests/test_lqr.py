import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from onboard.control.lqr import LqrWeights, formation_system, safe_mode_gains, solve_care, solve_tracking_lqr
from onboard.control.reference import SafeModeReference
from onboard.errors import SolverError
from onboard.model.formation import Formation, shape_offsets
from onboard.model.vehicle import fleet_model


def test_scalar_integrator_closed_form() -> None:
    # x' = u, J = int q (x - xd)^2 + r u^2: P = sqrt(q r), K = sqrt(q / r), h = -P xd.
    q, r, xd = 3.0, 0.5, 7.0
    p, k, h, v_ff = solve_tracking_lqr(np.zeros((1, 1)), np.ones((1, 1)), np.array([[q]]), np.array([[r]]), np.array([xd]))
    assert p[0, 0] == pytest.approx(math.sqrt(q * r), rel=1e-10)
    assert k[0, 0] == pytest.approx(math.sqrt(q / r), rel=1e-10)
    assert h[0] == pytest.approx(-math.sqrt(q * r) * xd, rel=1e-10)
    assert v_ff[0] == pytest.approx(math.sqrt(q / r) * xd, rel=1e-10)  # u = -K (x - xd)


def test_double_integrator_closed_form() -> None:
    # Q = diag(q1, q2), R = r: K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))].
    q1, q2, r = 0.004, 0.3, 2.0
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    p = solve_care(a, b, np.diag([q1, q2]), np.array([[r]]))
    k = b.T @ p / r
    np.testing.assert_allclose(k[0], [math.sqrt(q1 / r), math.sqrt(q2 / r + 2 * math.sqrt(q1 / r))], rtol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_care_matches_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m = 5, 2
    a = rng.normal(size=(n, n))
    b = rng.normal(size=(n, m))
    g = rng.normal(size=(n, n))
    q = g @ g.T + 0.1 * np.eye(n)
    h = rng.normal(size=(m, m))
    r = h @ h.T + 0.5 * np.eye(m)
    np.testing.assert_allclose(solve_care(a, b, q, r), solve_continuous_are(a, b, q, r), rtol=1e-7, atol=1e-9)


def test_formation_system_care_matches_scipy() -> None:
    a, b, _ = formation_system(4, 2)
    q = np.diag(np.linspace(0.01, 1.0, a.shape[0]))
    r = np.diag(np.linspace(0.5, 2.0, b.shape[1]))
    np.testing.assert_allclose(solve_care(a, b, q, r), solve_continuous_are(a, b, q, r), rtol=1e-7, atol=1e-10)


def test_printed_eq14_typo_is_wrong() -> None:
    # With R != I the printed equation (R in place of R^-1) gives a P that violates the true CARE.
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    q, r = np.diag([1.0, 1.0]), np.array([[4.0]])
    p_typo = solve_continuous_are(a, b, q, np.linalg.inv(r))  # solves P A + A'P - P B R B' P + Q = 0
    residual = p_typo @ a + a.T @ p_typo - p_typo @ b @ np.linalg.inv(r) @ b.T @ p_typo + q
    assert np.max(np.abs(residual)) > 0.1
    p = solve_care(a, b, q, r)
    res = p @ a + a.T @ p - p @ b @ np.linalg.inv(r) @ b.T @ p + q
    assert np.max(np.abs(res)) < 1e-9


def test_h_is_closed_loop_solution_and_tracks() -> None:
    a, b, _ = formation_system(3, 2)
    q = np.eye(a.shape[0])
    r = np.eye(b.shape[1])
    zd = np.random.default_rng(3).normal(size=a.shape[0])
    zd[2:4] = zd[6:8] = 0.0  # relative velocities zero: an equilibrium
    p, k, h, v_ff = solve_tracking_lqr(a, b, q, r, zd)
    a_cl = a - b @ k
    np.testing.assert_allclose(a_cl.T @ h, q @ zd, atol=1e-10)
    np.testing.assert_allclose(h, -p @ zd, atol=1e-9)  # achievable reference: h = -P z_d
    z_ss = np.linalg.solve(a_cl, -b @ v_ff)
    np.testing.assert_allclose(z_ss, zd, atol=1e-9)


def test_no_stabilising_solution_raises() -> None:
    a = np.array([[1.0]])  # unstable and uncontrollable
    with pytest.raises(SolverError):
        solve_care(a, np.zeros((1, 1)), np.eye(1), np.eye(1))


def test_discrete_propagator_matches_ode() -> None:
    form = Formation(shape_offsets("square", 4, 20.0), math.radians(90), 25.0, 2)
    dt = 0.1
    g = safe_mode_gains(form, LqrWeights(), dt)
    aw, bw = fleet_model(4, 2)
    x0 = np.random.default_rng(5).normal(scale=30, size=16)
    f = lambda t, x: aw @ x + bw @ (-g.k_w @ x + g.u_ff)  # noqa: E731
    sol = solve_ivp(f, (0, 2.0), x0, rtol=1e-11, atol=1e-11, t_eval=[2.0])
    x = x0.copy()
    for _ in range(20):
        x = g.phi @ x + g.gamma
    np.testing.assert_allclose(x, sol.y[:, -1], rtol=1e-7, atol=1e-6)
    # the reference generator returns exactly those propagated states, per vehicle
    ref = SafeModeReference(g, 20, 2).step(x0)
    np.testing.assert_allclose(ref[-1], x[8:12], atol=1e-9)


def test_closed_loop_reaches_formation() -> None:
    form = Formation(shape_offsets("wedge", 5, 30.0), math.radians(45), 25.0, 2)
    g = safe_mode_gains(form, LqrWeights(), 0.1)
    rng = np.random.default_rng(7)
    x = np.concatenate([np.concatenate([rng.normal(scale=80, size=2), [20.0, 15.0]]) for _ in range(5)])
    for _ in range(4000):
        x = g.phi @ x + g.gamma
    s = x.reshape(5, 4)
    assert form.error_m(s[:, :2]) < 1e-3
    np.testing.assert_allclose(s[:, 2:], np.tile(form.velocity_enu_m_s(), (5, 1)), atol=1e-4)

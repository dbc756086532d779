import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.control.mpc import MpcSettings, MpcTracker, VehicleLimits, prediction_matrices
from onboard.model.vehicle import discrete_model

LIM = VehicleLimits(17.9, 35.7, 4.9)
TOL = 2e-3  # m/s, m/s^2: applied commands and next speeds
PRED_TOL = 0.005  # relative: OSQP's eps on the predicted horizon


def test_prediction_matrices_match_simulation() -> None:
    a, b = discrete_model(2, 0.1)
    h = 7
    theta, psi, gamma = prediction_matrices(a, b, np.eye(4), h)
    rng = np.random.default_rng(0)
    x0, u_prev, du = rng.normal(size=4), rng.normal(size=2), rng.normal(size=(h, 2))
    z = theta @ du.reshape(-1) + psi @ x0 + gamma @ u_prev
    x, u, sim = x0.copy(), u_prev.copy(), []
    for i in range(h):
        u = u + du[i]
        x = a @ x + b @ u
        sim.append(x)
    np.testing.assert_allclose(z.reshape(h, 4), np.array(sim), atol=1e-12)


@pytest.fixture(scope="module")
def tracker() -> MpcTracker:
    m = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=15))
    m.setup()
    return m


def _ref(x: np.ndarray, heading: float, speed: float, offset: np.ndarray, h: int) -> np.ndarray:
    d = np.array([math.cos(heading), math.sin(heading)])
    t = 0.1 * np.arange(1, h + 1)[:, None]
    return np.hstack([x[:2] + offset + speed * t * d, np.tile(speed * d, (h, 1))])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    speed=st.floats(18.5, 34.5),
    vel_angle=st.floats(-math.pi, math.pi),
    ref_angle=st.floats(-math.pi, math.pi),
    ref_speed=st.floats(0.0, 60.0),
    off_x=st.floats(-300, 300),
    off_y=st.floats(-300, 300),
    u_mag=st.floats(0.0, 4.4),
    u_angle=st.floats(-math.pi, math.pi),
)
def test_constraints_hold_over_the_whole_horizon(
    tracker, speed, vel_angle, ref_angle, ref_speed, off_x, off_y, u_mag, u_angle
) -> None:
    v = speed * np.array([math.cos(vel_angle), math.sin(vel_angle)])
    x = np.concatenate([[100.0, -50.0], v])
    u_prev = u_mag * np.array([math.cos(u_angle), math.sin(u_angle)])
    tracker._v_pred = None  # every example starts cold
    res = tracker.step(x, u_prev, _ref(x, ref_angle, ref_speed, np.array([off_x, off_y]), 15))
    assert np.linalg.norm(res.accel_m_s2) <= LIM.accel_max_m_s2 + TOL
    if res.solved:
        z, u = tracker.predict(x, u_prev, tracker.last_delta_u)
        assert np.all(np.linalg.norm(u, axis=1) <= LIM.accel_max_m_s2 * (1 + PRED_TOL))
        spd = np.linalg.norm(z[:, 2:], axis=1)
        assert np.all(spd <= LIM.speed_max_m_s * (1 + PRED_TOL))
        assert np.all(spd >= LIM.speed_min_m_s * (1 - PRED_TOL))
        nxt = np.linalg.norm(v + 0.1 * res.accel_m_s2)
        assert LIM.speed_min_m_s - TOL <= nxt <= LIM.speed_max_m_s + TOL
    else:
        # fallback: never turns, keeps the speed band
        nxt = v + 0.1 * res.accel_m_s2
        assert abs(v[0] * res.accel_m_s2[1] - v[1] * res.accel_m_s2[0]) < 1e-9
        assert LIM.speed_min_m_s - TOL <= np.linalg.norm(nxt) <= LIM.speed_max_m_s + TOL


def test_cold_start_from_inside_the_band_is_solved(tracker) -> None:
    # Starting inside the inner speed band with a reference anywhere, the QP is feasible.
    rng = np.random.default_rng(4)
    for _ in range(50):
        ang = rng.uniform(-math.pi, math.pi)
        v = rng.uniform(19.0, 34.0) * np.array([math.cos(ang), math.sin(ang)])
        x = np.concatenate([[0.0, 0.0], v])
        tracker._v_pred = None
        res = tracker.step(x, np.zeros(2), _ref(x, rng.uniform(-3, 3), 25.0, rng.normal(scale=100, size=2), 15))
        assert res.solved, res.status


def test_tracks_a_feasible_reference_closely() -> None:
    m = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=20))
    m.setup()
    x, u = np.array([0.0, 5.0, 25.0, 0.0]), np.zeros(2)
    a, b = discrete_model(2, 0.1)
    for k in range(300):
        t = 0.1 * (k + np.arange(1, 21))
        ref = np.column_stack([25 * t, np.zeros(20), np.full(20, 25.0), np.zeros(20)])
        r = m.step(x, u, ref)
        assert r.solved
        u = r.accel_m_s2
        x = a @ x + b @ u
    assert abs(x[1]) < 0.05 and abs(x[0] - 25 * 30.0) < 0.5


def test_unsolvable_step_falls_back_and_never_applies_solver_output() -> None:
    m = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=10))
    m.setup()
    # far above v_max: the speed band cannot be regained within the horizon (below v_min the floor ramps up instead)
    x = np.array([0.0, 0.0, 60.0, 0.0])
    r = m.step(x, np.zeros(2), _ref(x, 0.0, 25.0, np.zeros(2), 10))
    assert not r.solved and "not solved" in r.status
    np.testing.assert_allclose(r.accel_m_s2, [-LIM.accel_max_m_s2 * math.cos(math.pi / 16), 0.0])
    assert m.fallbacks == 1
    r = m.step(x, np.zeros(2), np.full((10, 4), np.nan))
    assert not r.solved and "non-finite" in r.status


def test_settings_are_validated() -> None:
    from onboard.settings import SettingError

    with pytest.raises(SettingError, match="horizon_steps"):
        MpcSettings(horizon_steps=0)
    with pytest.raises(SettingError, match="speed_min_m_s"):
        VehicleLimits(30.0, 20.0, 4.9)
    with pytest.raises(SettingError, match="accel_max_m_s2"):
        VehicleLimits(17.9, 35.7, -1.0)


BOUNDED = MpcSettings(horizon_steps=8, polygon_sides=8, max_iter=15, inexact_residual=0.1, rho_update_interval=10,
                      solver="osqp")


def _fly_turn(settings: MpcSettings, steps: int = 300, turn_m_s2: float = 3.0, offset_m: float = 10.0):
    """Track a 25 m/s reference circle (``turn_m_s2``) from a cold start ``offset_m`` off it."""
    m = MpcTracker(2, 0.1, LIM, settings)
    m.setup()
    m.rho_updates = []  # OSQP's step-size updates per solve (each a refactorisation)
    if settings.solver == "osqp":
        solve = m._solver.solve

        def counting_solve(*a, **k):  # type: ignore[no-untyped-def]
            r = solve(*a, **k)
            m.rho_updates.append(int(r.info.rho_updates))
            return r

        m._solver.solve = counting_solve
    a, b = discrete_model(2, 0.1)
    h = settings.horizon_steps
    x, u = np.array([0.0, offset_m, 25.0, 0.0]), np.zeros(2)
    out = []
    for k in range(steps):
        t = 0.1 * (k + np.arange(1, h + 1))
        w = turn_m_s2 / 25.0 * t  # heading along the circle
        r = 25.0 ** 2 / turn_m_s2
        ref = np.column_stack([r * np.sin(w), r * (1 - np.cos(w)), 25 * np.cos(w), 25 * np.sin(w)])
        res = m.step(x, u, ref)
        out.append((res, x.copy()))
        u = res.accel_m_s2
        x = a @ x + b @ u
    return m, out, x, ref[0]


def test_bounded_iterations_use_the_iterate_and_recover() -> None:
    # The 486 profile's QP: at most 15 OSQP iterations per step.  The cold start stops at the
    # cap; iterates within the residual are used, a few others fall back, and once the
    # warm-started QP has caught up it converges within the cap again.
    m, out, x, _ = _fly_turn(BOUNDED)
    iters = np.array([r.iterations for r, _ in out])
    assert iters.max() <= 15 and iters[0] == 15  # the cold start needs ~55 uncapped
    assert max(m.rho_updates) <= 15 // 10 and m.rho_updates[0] == 1  # rho adapts inside the cap
    assert out[0][0].inexact and out[0][0].solved
    assert m.fallbacks <= 0.05 * len(out) and 0 < m.inexact < 0.15 * len(out)
    assert all(r.solved and not r.inexact for r, _ in out[100:]), "the warm-started QP should converge within the cap"
    for r, xs in out:  # the applied commands keep the true limits
        assert np.linalg.norm(r.accel_m_s2) <= LIM.accel_max_m_s2 + TOL
        assert LIM.speed_min_m_s - TOL <= np.linalg.norm(xs[2:] + 0.1 * r.accel_m_s2) <= LIM.speed_max_m_s + TOL


def test_bounded_iterations_track_like_the_converged_qp() -> None:
    _, _, x_capped, ref = _fly_turn(BOUNDED)
    _, _, x_full, _ = _fly_turn(MpcSettings(horizon_steps=8, polygon_sides=8))
    assert np.linalg.norm(x_capped[:2] - x_full[:2]) < 0.5
    assert np.linalg.norm(x_full[:2] - ref[:2]) < 3.0  # both are on the circle (one step ahead)


def test_without_inexact_acceptance_a_capped_qp_falls_back() -> None:
    m, out, _, _ = _fly_turn(MpcSettings(horizon_steps=8, polygon_sides=8, max_iter=15, rho_update_interval=10, solver="osqp"),
                            steps=5)
    first = out[0][0]
    assert not first.solved and ("maximum iterations" in first.status or "inaccurate" in first.status)
    assert m.fallbacks >= 1 and m.inexact == 0


def test_bounded_settings_are_validated() -> None:
    from onboard.settings import SettingError

    with pytest.raises(SettingError, match="inexact_residual"):
        MpcSettings(inexact_residual=-0.1)
    with pytest.raises(SettingError, match="rho_update_interval"):
        MpcSettings(rho_update_interval=-1)
    with pytest.raises(SettingError, match="rho_update_interval"):  # rho would never adapt inside the cap
        MpcSettings(max_iter=15, inexact_residual=0.1, rho_update_interval=0, solver="osqp")
    with pytest.raises(SettingError, match="rho_update_interval"):
        MpcSettings(max_iter=15, inexact_residual=0.1, rho_update_interval=15, solver="osqp")
    with pytest.raises(SettingError, match="inexact_residual"):  # an early-stopped active-set iterate is no plan
        MpcSettings(max_iter=15, inexact_residual=0.1, rho_update_interval=10, solver="daqp")
    with pytest.raises(SettingError, match="solver"):
        MpcSettings(solver="gurobi")


def _turn_reference(k: int, h: int) -> np.ndarray:
    t = 0.1 * (k + np.arange(1, h + 1))
    w = 3.0 / 25.0 * t
    r = 25.0 ** 2 / 3.0
    return np.column_stack([r * np.sin(w), r * (1 - np.cos(w)), 25 * np.cos(w), 25 * np.sin(w)])


def _tilting_wall(k: int, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wall on the circle's inside whose normal turns every step, closing in: it binds."""
    ang = 0.02 * k
    n = np.tile([-np.sin(ang), np.cos(ang)], (h, 1))
    return n, np.full(h, 12.0 - 0.05 * k), np.ones(h, dtype=bool)


def test_daqp_and_osqp_give_the_same_commands() -> None:
    # The two solvers on the same QP sequence (the turn above, closed through DAQP's commands):
    # DAQP's optimum is exact, OSQP's within eps_abs = eps_rel, so the commands agree to that order.
    settings = {"horizon_steps": 15, "eps_abs": 1e-5, "eps_rel": 1e-5}
    trackers = {s: MpcTracker(2, 0.1, LIM, MpcSettings(solver=s, **settings)) for s in ("daqp", "osqp")}
    for m in trackers.values():
        m.setup()
    a, b = discrete_model(2, 0.1)
    x, u = np.array([0.0, 10.0, 25.0, 0.0]), np.zeros(2)
    worst = 0.0
    for k in range(150):
        out = {s: m.step(x, u, _turn_reference(k, 15)) for s, m in trackers.items()}
        assert out["daqp"].solved and out["osqp"].solved
        worst = max(worst, float(np.abs(out["daqp"].accel_m_s2 - out["osqp"].accel_m_s2).max()))
        u = out["daqp"].accel_m_s2
        x = a @ x + b @ u
    assert worst < 2e-3, worst


def test_daqp_plans_satisfy_the_optimality_conditions() -> None:
    # The exact oracle for a convex QP: its KKT conditions, checked on every step of a danger-mode
    # flight (a tilting wall, soft half-planes with slacks, the matrix updated each step).  OSQP cannot
    # serve: with the slack weight (1e4) its answers here are 0.1-1 m/s^2 off at eps 1e-4..1e-3.
    h = 15
    m = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=h), obstacle_constraints=True)
    m.setup()
    hess = m._h_dense
    a, b = discrete_model(2, 0.1)
    x, u = np.array([0.0, 10.0, 25.0, 0.0]), np.zeros(2)
    bound = 0
    for k in range(150):
        res = m.step(x, u, _turn_reference(k, h), _tilting_wall(k, h))
        assert res.solved, res.status
        z, lam = m._du_prev, m.last_duals
        ax = m._a_dense @ z
        lo, hi = m._l_buf, m._u_buf
        assert np.all(ax >= lo - 1e-6) and np.all(ax <= hi + 1e-6)  # primal feasible
        grad = hess @ z + m._q
        assert np.abs(grad + m._a_dense.T @ lam).max() <= 1e-6 * max(1.0, np.abs(grad).max())  # stationary
        upper_act, lower_act = lam > 1e-9, lam < -1e-9  # a multiplier only on a bound that holds with equality
        assert np.allclose(ax[upper_act], hi[upper_act], atol=1e-6)
        assert np.allclose(ax[lower_act], lo[lower_act], atol=1e-6)
        bound += int(np.any(lower_act[m._obs_row0:m._obs_row0 + h]) or np.any(lower_act[m._n_base:]))
        u = res.accel_m_s2
        x = a @ x + b @ u
    assert bound > 50  # the wall's rows were active: the test exercised them


def test_daqp_falls_back_on_an_infeasible_qp_and_recovers() -> None:
    # v_max and a_max cannot both hold at 60 m/s within the horizon: DAQP reports infeasibility, the step falls
    # back (the solver output is never applied), and the next feasible step is solved from scratch.
    m = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=10))
    m.setup()
    ref = np.column_stack([25.0 * 0.1 * np.arange(1, 11), np.zeros(10), np.full(10, 25.0), np.zeros(10)])
    bad = m.step(np.array([0.0, 0.0, 60.0, 0.0]), np.zeros(2), ref)
    assert not bad.solved and "infeasible" in bad.status and m.fallbacks == 1
    good = m.step(np.array([0.0, 0.0, 25.0, 0.0]), np.zeros(2), ref)
    assert good.solved and np.linalg.norm(good.accel_m_s2) <= LIM.accel_max_m_s2 + 1e-9


def test_daqp_obstacle_free_steps_equal_the_full_qp() -> None:
    # Steps without an active half-plane solve the QP without obstacle rows and slacks; the full QP
    # (every obstacle row free) has the same optimum, slacks 0: the commands agree to round-off.
    h = 15
    fast = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=h), obstacle_constraints=True)
    full = MpcTracker(2, 0.1, LIM, MpcSettings(horizon_steps=h), obstacle_constraints=True)
    fast.setup()
    full.setup()
    full._daqp_free = None  # always the full QP
    a, b = discrete_model(2, 0.1)
    x, u = np.array([0.0, 10.0, 25.0, 0.0]), np.zeros(2)
    worst = 0.0
    for k in range(150):
        wall = _tilting_wall(k, h) if 40 <= k < 80 else None  # a danger-mode stretch in the middle
        r1 = fast.step(x, u, _turn_reference(k, h), wall)
        r2 = full.step(x, u, _turn_reference(k, h), wall)
        assert r1.solved and r2.solved
        worst = max(worst, float(np.abs(r1.accel_m_s2 - r2.accel_m_s2).max()))
        assert np.all(full.last_slack_m >= -1e-9) and (wall is not None or np.abs(full.last_slack_m).max() < 1e-9)
        u = r1.accel_m_s2
        x = a @ x + b @ u
    assert worst < 1e-6, worst


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("heading", [0.0, math.pi / 2, -2.5])
def test_a_copter_below_the_speed_floor_ramps_up_the_way_it_is_asked_to_go(solver: str, heading: float) -> None:
    """From a hover (a copter after take-off, v = 0 < v_min) the floor was out of reach at the first steps: the QP was
    infeasible and the MPC fell back (issue 16: 3-4 fallbacks per copter at the start).  The floor now ramps up from the
    current speed along the reference's direction: the QP is solved and the UAV accelerates that way."""
    lim = VehicleLimits(0.5, 8.0, 2.5)
    m = MpcTracker(2, 0.1, lim, MpcSettings(horizon_steps=20, solver=solver))
    m.setup()
    x = np.array([0.0, 0.0, 0.0, 0.0])
    u = np.zeros(2)
    d = np.array([math.cos(heading), math.sin(heading)])
    for k in range(30):
        res = m.step(x, u, _ref(x, heading, 5.0, np.zeros(2), 20))
        assert res.solved, (k, res.status)
        assert np.linalg.norm(res.accel_m_s2) <= lim.accel_max_m_s2 + 1e-6
        if k == 0:
            assert float(res.accel_m_s2 @ d) > 0.5 * lim.accel_max_m_s2  # off the way it is asked to go
        u = res.accel_m_s2
        x = np.concatenate([x[:2] + 0.1 * x[2:] + 0.005 * u, x[2:] + 0.1 * u])
    assert float(np.linalg.norm(x[2:])) >= lim.speed_min_m_s  # in the band within 3 s

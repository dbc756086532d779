import numpy as np
import pytest
from scipy.linalg import expm

from onboard.model.vehicle import DoubleIntegrator, continuous_model, discrete_model, fleet_model


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("dt_s", [0.01, 0.1, 0.7])
def test_zoh_is_exact(dim: int, dt_s: float) -> None:
    a, b = continuous_model(dim)
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    e = expm(aug * dt_s)
    ad, bd = discrete_model(dim, dt_s)
    np.testing.assert_allclose(ad, e[:n, :n], atol=1e-12)
    np.testing.assert_allclose(bd, e[:n, n:], atol=1e-12)


def test_step_matches_discrete_model() -> None:
    ad, bd = discrete_model(3, 0.1)
    x = np.array([1.0, -2.0, 3.0, 4.0, 5.0, -6.0])
    u = np.array([0.3, -0.2, 0.1])
    v = DoubleIntegrator(x[:3], x[3:])
    v.step(u, 0.1)
    np.testing.assert_allclose(v.state, ad @ x + bd @ u, atol=1e-12)


def test_fleet_model_is_block_diagonal() -> None:
    aw, bw = fleet_model(4, 2)
    assert aw.shape == (16, 16) and bw.shape == (16, 8)
    a, b = continuous_model(2)
    np.testing.assert_array_equal(aw[4:8, 4:8], a)
    np.testing.assert_array_equal(bw[12:16, 6:8], b)
    assert np.count_nonzero(aw[:4, 4:]) == 0


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        discrete_model(2, 0.0)
    with pytest.raises(ValueError):
        continuous_model(4)

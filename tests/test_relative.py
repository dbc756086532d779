import numpy as np
import pytest

from onboard.model.relative import c_agg, d_agg, d_agg_inverse, relative_states

I2 = np.eye(2)
Z2 = np.zeros((2, 2))
I4 = np.eye(4)
Z4 = np.zeros((4, 4))

# Paper eq. 11, N = 4, written out by hand.
PAPER_C = np.block([[I4, -I4, Z4, Z4], [Z4, I4, -I4, Z4], [Z4, Z4, I4, -I4]])
PAPER_D = np.block([[I2, -I2, Z2, Z2], [Z2, I2, -I2, Z2], [Z2, Z2, I2, -I2], [Z2, Z2, Z2, I2]])


def test_paper_n4_matrices() -> None:
    np.testing.assert_array_equal(c_agg(4, 2), PAPER_C)
    np.testing.assert_array_equal(d_agg(4, 2), PAPER_D)


def test_relations_on_random_fleet() -> None:
    rng = np.random.default_rng(1)
    xw = rng.normal(size=16)
    uw = rng.normal(size=8)
    xr = c_agg(4, 2) @ xw
    s = xw.reshape(4, 4)
    # x_r = [12x 12y 12xdot 12ydot 23x ...] (eq. 8)
    np.testing.assert_allclose(xr[:4], s[0] - s[1])
    np.testing.assert_allclose(xr[8:], s[2] - s[3])
    np.testing.assert_allclose(relative_states(s, 2), xr)
    ur = d_agg(4, 2) @ uw
    np.testing.assert_allclose(ur[:2], uw[:2] - uw[2:4])
    np.testing.assert_allclose(ur[6:], uw[6:])  # last block row: reference vehicle's own control


@pytest.mark.parametrize("n", [2, 3, 5, 8, 16])
@pytest.mark.parametrize("dim", [2, 3])
def test_d_agg_invertible_any_n(n: int, dim: int) -> None:
    d = d_agg(n, dim)
    assert d.shape == (n * dim, n * dim)
    np.testing.assert_allclose(d_agg_inverse(n, dim) @ d, np.eye(n * dim), atol=1e-12)
    assert c_agg(n, dim).shape == ((n - 1) * 2 * dim, n * 2 * dim)


def test_needs_two_vehicles() -> None:
    with pytest.raises(ValueError):
        c_agg(1, 2)

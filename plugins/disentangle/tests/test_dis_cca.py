"""The canonical correlation routine against answers known in closed form."""

import numpy as np
import pytest

from domadapt_disentangle.cca import CCA, canonical_correlations, pearson_matrix


def _rng(seed=0):
    return np.random.default_rng(seed)


def test_linear_map_gives_correlations_of_one():
    x = _rng().standard_normal((500, 4))
    a = _rng(1).standard_normal((4, 4)) + 4 * np.eye(4)
    cc = canonical_correlations(x, x @ a + 3.0)
    assert cc.shape == (4,)
    np.testing.assert_allclose(cc, 1.0, atol=1e-10)


def test_rank_of_the_smaller_block_bounds_the_count():
    x = _rng().standard_normal((400, 5))
    y = x[:, :2] @ _rng(2).standard_normal((2, 3))  # 3 columns, rank 2
    cc = canonical_correlations(x, y)
    assert cc.shape == (2,)
    np.testing.assert_allclose(cc, 1.0, atol=1e-10)


def test_independent_blocks_give_near_zero():
    x = _rng().standard_normal((20000, 3))
    y = _rng(3).standard_normal((20000, 3))
    cc = canonical_correlations(x, y)
    assert cc.max() < 0.05


def test_known_correlations_are_recovered_and_ordered():
    n, rho = 50000, np.array([0.9, 0.5, 0.2])
    rng = _rng(4)
    z = rng.standard_normal((n, 3))
    y = rho * z + np.sqrt(1 - rho ** 2) * rng.standard_normal((n, 3))
    # Mix both blocks by invertible maps: canonical correlations do not change.
    x = z @ rng.standard_normal((3, 3)) + 1.0
    y = y @ rng.standard_normal((3, 3)) - 2.0
    cc = canonical_correlations(x, y)
    np.testing.assert_allclose(cc, rho, atol=0.01)
    assert np.all(np.diff(cc) <= 0)


def test_agrees_with_the_covariance_eigenproblem():
    rng = _rng(5)
    x = rng.standard_normal((300, 4))
    y = x[:, :3] @ rng.standard_normal((3, 3)) + rng.standard_normal((300, 3))
    xc, yc = x - x.mean(0), y - y.mean(0)
    sxx, syy, sxy = xc.T @ xc, yc.T @ yc, xc.T @ yc
    m = np.linalg.solve(sxx, sxy) @ np.linalg.solve(syy, sxy.T)
    expected = np.sqrt(np.sort(np.linalg.eigvals(m).real)[::-1][:3])
    np.testing.assert_allclose(canonical_correlations(x, y), expected, atol=1e-10)


def test_held_out_score_and_transform():
    rng = _rng(6)
    z = rng.standard_normal((4000, 2))
    x = np.c_[z, rng.standard_normal((4000, 1))]
    y = z @ np.array([[1.0, 2.0], [0.5, -1.0]])
    fitted = CCA.fit(x[:3000], y[:3000])
    u, v = fitted.transform(x[:3000], y[:3000])
    np.testing.assert_allclose(np.cov(u.T, bias=True) * 3000, np.eye(2), atol=1e-8)  # unit variates (sum scale)
    np.testing.assert_allclose(fitted.score(x[3000:], y[3000:]), 1.0, atol=1e-8)
    # On independent blocks the in-sample correlations are small, and held out they vanish (no overfitting gain).
    other = CCA.fit(rng.standard_normal((3000, 3)), rng.standard_normal((3000, 2)))
    assert other.correlations.max() < 0.1
    assert other.score(rng.standard_normal((20000, 3)), rng.standard_normal((20000, 2))).max() < 0.05


def test_constant_columns_and_empty_blocks():
    rng = _rng(7)
    x = np.c_[rng.standard_normal((200, 2)), np.ones(200)]
    cc = canonical_correlations(x, x[:, :2])
    np.testing.assert_allclose(cc, 1.0, atol=1e-10)
    assert canonical_correlations(np.ones((10, 2)), rng.standard_normal((10, 2))).size == 0
    fitted = CCA.fit(np.ones((10, 2)), rng.standard_normal((10, 2)))
    assert fitted.score(rng.standard_normal((5, 2)), rng.standard_normal((5, 2))).size == 0
    with pytest.raises(ValueError, match="paired rows"):
        CCA.fit(np.ones((3, 1)), np.ones((4, 1)))


def test_pearson_matrix_matches_numpy():
    rng = _rng(8)
    x, y = rng.standard_normal((100, 3)), rng.standard_normal((100, 2))
    expected = np.corrcoef(x.T, y.T)[:3, 3:]
    np.testing.assert_allclose(pearson_matrix(x, y), expected, atol=1e-12)
    assert np.all(pearson_matrix(np.c_[x[:, :1], np.zeros(100)], y)[1] == 0.0)

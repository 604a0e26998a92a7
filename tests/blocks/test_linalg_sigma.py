"""Batched Cholesky with per-run failure detection, triangular inverses, exact symmetry, sigma rules."""

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.linalg import cholesky, inv_from_cholesky, sym, tri_inv
from dcukf.blocks.sigma import EqualWeight, ScaledSymmetric, get_rule


def _spd(rng, B, n):
    A = rng.standard_normal((B, n, n))
    return sym(A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(n))


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_cholesky_flags_exactly_the_broken_runs(n):
    rng = np.random.default_rng(n)
    P = _spd(rng, 8, n)
    P[1] = -np.eye(n)  # negative definite
    P[3] = np.full((n, n), np.nan)  # NaN
    P[5, 0, 0] = np.inf  # infinite diagonal
    if n > 1:
        P[6] = np.ones((n, n)) * 2.0 - 3.0 * np.eye(n)  # indefinite (eigenvalues 2n - 3 and -3)
    L, ok = cholesky(P)
    expect = np.ones(8, bool)
    expect[[1, 3, 5]] = False
    if n > 1:
        expect[6] = False
    np.testing.assert_array_equal(ok, expect)
    good = np.flatnonzero(expect)
    np.testing.assert_allclose(L[good] @ np.swapaxes(L[good], 1, 2), P[good], atol=1e-12)
    assert np.all(np.isfinite(L))
    np.testing.assert_array_equal(L[~expect], np.broadcast_to(np.eye(n), L[~expect].shape))
    # skipped runs are not factorized and count as fine
    L2, ok2 = cholesky(P, skip=~expect)
    assert ok2.all()


@pytest.mark.parametrize("B,n", [(1, 6), (500, 6), (500, 2), (50, 4)])
def test_triangular_inverse_and_spd_inverse(B, n):
    rng = np.random.default_rng(0)
    P = _spd(rng, B, n)
    L, ok = cholesky(P)
    assert ok.all()
    Li = tri_inv(L)
    np.testing.assert_allclose(Li @ L, np.broadcast_to(np.eye(n), (B, n, n)), atol=1e-10)
    np.testing.assert_array_equal(np.triu(Li, 1), 0)
    Pi = inv_from_cholesky(L)
    np.testing.assert_array_equal(Pi, np.swapaxes(Pi, 1, 2))
    np.testing.assert_allclose(Pi @ P, np.broadcast_to(np.eye(n), (B, n, n)), atol=1e-8)


def test_sym_is_exactly_symmetric():
    A = np.random.default_rng(1).standard_normal((10, 5, 5))
    S = sym(A)
    np.testing.assert_array_equal(S, np.swapaxes(S, 1, 2))


@pytest.mark.parametrize(
    "rule,N",
    [
        (ScaledSymmetric(), lambda n: 2 * n + 1),
        (EqualWeight(), lambda n: 2 * n),
        (ScaledSymmetric(alpha=0.5, beta=2.0, kappa=0.0), lambda n: 2 * n + 1),
    ],
)
@pytest.mark.parametrize("n", [1, 2, 6])
def test_sigma_rules_reproduce_mean_and_covariance(rule, N, n):
    rng = np.random.default_rng(n)
    x = rng.standard_normal((3, n))
    P = _spd(rng, 3, n)
    L, _ = cholesky(P)
    X = rule.points(x, L)
    lay = rule.layout(n)
    assert X.shape == (3, N(n), n) and lay.N == N(n)
    np.testing.assert_allclose(lay.Wm.sum(), 1.0)
    np.testing.assert_allclose(np.einsum("k,bkn->bn", lay.Wm, X), x, atol=1e-12)
    D = X - x[:, None]
    W = lay.Wc if not (isinstance(rule, ScaledSymmetric) and rule.beta) else lay.Wm
    np.testing.assert_allclose(np.einsum("k,bki,bkj->bij", W, D, D), P, atol=1e-12)


def test_paper_rule_weights():
    lay = ScaledSymmetric().layout(6)
    assert lay.N == 13 and lay.Wm[0] == pytest.approx(-1.0) and lay.s == pytest.approx(np.sqrt(3))
    lay = ScaledSymmetric().layout(2)
    assert lay.Wm[0] == pytest.approx(1 / 3) and lay.Wm[1] == pytest.approx(1 / 6)
    assert EqualWeight().layout(3).Wm.tolist() == [1 / 6] * 6
    assert isinstance(get_rule("equal"), EqualWeight)
    with pytest.raises(BlockError, match="valid are 'scaled', 'equal'"):
        get_rule("spherical")
    with pytest.raises(BlockError, match="must be > 0"):
        ScaledSymmetric(kappa=-5.0).layout(2)


def test_cholesky_of_inverse_is_the_cholesky_factor_of_the_inverse():
    from dcukf.blocks.linalg import cholesky_of_inverse

    rng = np.random.default_rng(3)
    for n in (1, 2, 6):
        Om = _spd(rng, 50, n)
        Om[7] = -np.eye(n)
        P, M, Mi, ok = cholesky_of_inverse(Om)
        assert not ok[7] and ok.sum() == 49
        good = ok
        Pref = np.linalg.inv(Om[good])
        np.testing.assert_allclose(P[good], Pref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(M[good], np.linalg.cholesky(Pref), rtol=1e-8, atol=1e-12)
        np.testing.assert_array_equal(np.triu(M, 1), 0)
        np.testing.assert_allclose(Mi[good] @ M[good], np.broadcast_to(np.eye(n), (49, n, n)), atol=1e-10)
        np.testing.assert_array_equal(P, np.swapaxes(P, 1, 2))

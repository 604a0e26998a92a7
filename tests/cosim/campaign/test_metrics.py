"""Hand-computed and independently computed checks of cosim.metrics."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg

from dcukf import quotient
from dcukf.cosim.campaign import accuracy, communication, consistency, observability
from dcukf.plants.three_inertia import twin

V3 = twin.INVISIBLE  # [1, 0, 1, 0, 1, 0]
ROWS = [[0], [1], [2], [3, 4]]  # three_inertia channels held by nodes 1..4
NEIGHBOURS = [[0, 1, 2], [0, 1, 2], [0, 1, 2, 3], [2, 3]]  # edges 1-2, 1-3, 2-3, 3-4, self included
PERIODS = [2, 3, 2, 3]  # multi-rate 3:2 schedule


# ------------------------------------------------------------------------------------------------- RMSE
def test_network_rmse_hand_example():
    err = np.zeros((1, 2, 2, 2))
    err[0, 0, 0] = [3.0, 4.0]  # |e|^2 = 25
    err[0, 0, 1] = [0.0, 1.0]  # |e|^2 = 1
    err[0, 1, 0] = [1.0, 1.0]  # 2
    err[0, 1, 1] = [1.0, -1.0]  # 2
    out = accuracy.network_rmse(err)
    assert out.shape == (1, 2)
    np.testing.assert_allclose(out, [[np.sqrt(13.0), np.sqrt(2.0)]], rtol=0, atol=1e-15)


def _campaign() -> np.ndarray:
    """5 runs, 30 ticks, 2 nodes, n = 1, with known divergence status."""
    R, T, L = 5, 30, 2
    err = np.zeros((R, T, L, 1))
    err[0] = 0.3  # converged, constant error
    err[1] = 0.3
    err[1, 25, 1, 0] = 1.5e3  # exceeds 1e3 after step 20 at one node: divergent
    err[2] = 0.3
    err[2, 5, 0, 0] = np.nan  # non-finite (even early): divergent
    err[3, :, 1, 0] = 0.4  # large only for t <= 20: a transient, NOT divergent
    err[3, :21, 0, 0] = 2e3
    err[3, 21:, 0, 0] = 0.4
    err[4] = 0.3
    err[4, 29, 0, 0] = -np.inf  # non-finite at the last tick: divergent
    return err


def test_divergence_flags():
    err = _campaign()
    np.testing.assert_array_equal(accuracy.divergence(err), [False, True, True, False, True])


def test_divergence_boundaries():
    err = np.zeros((4, 30, 1, 2))
    err[0, 20, 0] = [2e3, 0.0]  # at step 20 exactly: not after step 20
    err[1, 21, 0] = [2e3, 0.0]  # step 21: divergent
    err[2, 25, 0] = [1e3, 0.0]  # equal to the threshold: does not exceed
    err[3, 25, 0] = [800.0, 800.0]  # norm 1131 > 1e3 although each component is below
    np.testing.assert_array_equal(accuracy.divergence(err), [False, True, False, True])
    np.testing.assert_array_equal(accuracy.divergence(err, after=25), [False, False, False, False])


def test_steady_state_excludes_and_counts_divergent_runs():
    err = _campaign()
    ss = accuracy.steady_state_rmse(err)
    # converged runs 0 (0.3 everywhere) and 3 (0.4 everywhere for t > 20)
    assert ss.n_diverged == 3 and ss.n_runs == 5
    assert ss.value == pytest.approx(np.sqrt((0.09 + 0.16) / 2), rel=1e-14)
    value, n_div, n_runs = ss  # tuple protocol
    assert (n_div, n_runs) == (3, 5)


def test_rmse_over_time_hand_values():
    err = _campaign()
    d = accuracy.divergence(err)
    r = accuracy.rmse_over_time(err, d)
    assert r.shape == (30,)
    # tick 10: run 0 mean-square 0.09; run 3 ((2e3)^2 + 0.4^2)/2
    assert r[10] == pytest.approx(np.sqrt((0.09 + (4e6 + 0.16) / 2) / 2), rel=1e-14)
    assert r[25] == pytest.approx(np.sqrt((0.09 + 0.16) / 2), rel=1e-14)
    # the steady-state value is the RMS over t > 20 of the curve
    assert np.sqrt(np.mean(r[21:] ** 2)) == pytest.approx(accuracy.steady_state_rmse(err).value, rel=1e-14)


def test_all_divergent_gives_nan():
    err = np.full((3, 25, 2, 2), np.nan)
    ss = accuracy.steady_state_rmse(err)
    assert np.isnan(ss.value) and ss.n_diverged == 3 and ss.n_runs == 3
    assert np.all(np.isnan(accuracy.rmse_over_time(err, accuracy.divergence(err))))


def test_rmse_bad_input():
    with pytest.raises(ValueError, match="diverged"):
        accuracy.rmse_over_time(np.zeros((3, 5, 2, 1)), np.zeros(2, dtype=bool))
    with pytest.raises(ValueError, match="ticks"):
        accuracy.steady_state_rmse(np.zeros((3, 21, 2, 1)))


# ------------------------------------------------------------------------------------------- quotient
def test_projector_removes_exactly_v():
    Pi = quotient.projector(V3)
    np.testing.assert_allclose(Pi @ V3, 0.0, atol=1e-15)
    np.testing.assert_allclose(Pi @ Pi, Pi, atol=1e-15)
    np.testing.assert_array_equal(Pi, Pi.T)
    np.testing.assert_allclose(Pi, np.eye(6) - np.outer(V3, V3) / 3.0, atol=1e-15)
    u = np.array([1.0, 2.0, -1.0, 0.5, 0.0, 3.0])
    u -= V3 * (u @ V3) / (V3 @ V3)  # u ⊥ v is left untouched
    np.testing.assert_allclose(Pi @ u, u, atol=1e-14)

    rng = np.random.default_rng(1)
    err = rng.standard_normal((3, 4, 2, 6))
    shifted = err + rng.standard_normal((3, 4, 2, 1)) * V3
    np.testing.assert_allclose(accuracy.project_errors(shifted, Pi), accuracy.project_errors(err, Pi), atol=1e-13)
    assert not np.allclose(accuracy.project_errors(err, Pi), err)  # it does change errors with a v component

    A = rng.standard_normal((2, 6, 6))
    P = A @ np.swapaxes(A, -1, -2) + np.eye(6)
    P2 = P + 5.0 * np.outer(V3, V3)
    np.testing.assert_allclose(accuracy.project_covariances(P2, Pi), accuracy.project_covariances(P, Pi), atol=1e-12)


def test_projector_general_basis_and_trivial():
    V = np.array([[1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])  # non-orthonormal basis of span{e1, e2}
    np.testing.assert_allclose(quotient.projector(V), np.diag([0.0, 0.0, 1.0]), atol=1e-15)
    np.testing.assert_array_equal(quotient.projector(None, n=3), np.eye(3))
    np.testing.assert_array_equal(quotient.projector(np.zeros((3, 0))), np.eye(3))
    with pytest.raises(ValueError, match="dependent"):
        quotient.projector(np.array([[1.0, 2.0], [1.0, 2.0], [0.0, 0.0]]))


def test_max_projected_eigenvalue_hand_example():
    Pi = quotient.projector(np.array([1.0, 0.0]))  # diag(0, 1)
    P = np.zeros((2, 2, 2, 2))  # (T, L, n, n)
    P[0, 0] = [[5.0, 1.0], [1.0, 2.0]]  # Π P Π = diag(0, 2)
    P[0, 1] = [[1.0, 0.0], [0.0, 3.0]]  # diag(0, 3)
    P[1, 0] = [[100.0, 0.0], [0.0, 0.5]]  # the large V direction is ignored
    P[1, 1] = [[1.0, 0.0], [0.0, 0.25]]
    np.testing.assert_allclose(accuracy.max_projected_eigenvalue(P, Pi), [3.0, 0.5], atol=1e-15)
    Pr = np.stack([P, 2.0 * P])  # (R, T, L, n, n)
    np.testing.assert_allclose(accuracy.max_projected_eigenvalue(Pr, Pi), [[3.0, 0.5], [6.0, 1.0]], atol=1e-14)
    Pr[1, 1, 0, 0, 0] = np.nan
    out = accuracy.max_projected_eigenvalue(Pr, Pi)
    assert np.isnan(out[1, 1]) and np.isfinite(out[1, 0])


# -------------------------------------------------------------------------------------------- Gramian
def test_collective_information_hand_example():
    L, n = 3, 1
    J = np.array([1.0, 10.0, 100.0]).reshape(1, L, n, n).repeat(2, axis=0)  # (T=2, L, 1, 1)
    nb = [[0, 1], [0, 1, 2], [1, 2]]
    Jc = observability.collective_information(J, nb)
    np.testing.assert_allclose(Jc[..., 0, 0], [[11.0, 111.0, 110.0]] * 2)
    sampled = np.array([[True, True, True], [False, True, True]])
    J_nan = J.copy()
    J_nan[1, 0] = np.nan  # no sample: ignored
    np.testing.assert_allclose(
        observability.collective_information(J_nan, nb, sampled=sampled)[1, :, 0, 0], [10.0, 110.0, 110.0]
    )
    delivered = np.ones((2, L, L), dtype=bool)
    delivered[0, 1, 2] = False  # node 2's packet to node 1 lost at tick 0
    np.testing.assert_allclose(
        observability.collective_information(J, nb, delivered=delivered)[0, :, 0, 0], [11.0, 11.0, 110.0]
    )
    A = np.array([[1, 1, 0], [1, 1, 1], [0, 1, 1]])
    np.testing.assert_allclose(observability.collective_information(J, A), Jc)
    with pytest.raises(ValueError, match="non-finite"):
        observability.collective_information(J_nan, nb)


def test_gramian_scalar_indexing_hand_example():
    # F[t] linearizes the prediction t-1 -> t (paper F_{t-1}); Φ(n,k) = F[n]···F[k+1].
    F = np.array([np.nan, 2.0, 3.0, 5.0]).reshape(4, 1, 1)  # F[0] is never used
    J = np.array([1.0, 10.0, 100.0, 1000.0]).reshape(4, 1, 1)
    G = observability.windowed_gramian(F, J, 2)[:, 0, 0]
    assert np.isnan(G[0])
    assert G[1] == pytest.approx(10.0 + 1.0 / 4.0)
    assert G[2] == pytest.approx(100.0 + 10.0 / 9.0)
    assert G[3] == pytest.approx(1000.0 + 100.0 / 25.0)
    G3 = observability.windowed_gramian(F, J, 3)[:, 0, 0]
    assert np.all(np.isnan(G3[:2]))
    assert G3[2] == pytest.approx(100.0 + 10.0 / 9.0 + 1.0 / 36.0)
    assert G3[3] == pytest.approx(1000.0 + 100.0 / 25.0 + 10.0 / 225.0)
    np.testing.assert_array_equal(observability.windowed_gramian(F, J, 1), J)


def _obsv_window(Binv: np.ndarray, Cw: np.ndarray, N: int) -> np.ndarray:
    """[Cw; Cw B; ...; Cw B^{N-1}] from control.obsv, which caps its horizon at n: for N > n the next blocks
    are control.obsv(B, Cw B^n, ...)."""
    n = Binv.shape[0]
    blocks, C0, left = [], Cw, N
    while left > 0:
        t = min(left, n)
        blocks.append(np.asarray(control.obsv(Binv, C0, t=t)))
        C0, left = C0 @ np.linalg.matrix_power(Binv, t), left - t
    return np.vstack(blocks)


@pytest.mark.parametrize("N", [1, 4, 6, 8])
def test_gramian_lti_equals_python_control_obsv(N):
    """Constant F = A_d, J = CᵀR⁻¹C every tick: G = Σ_j (A_d^{-j})ᵀ CᵀR⁻¹C A_d^{-j} = OᵀO with
    O = [C_w; C_w A_d⁻¹; ...; C_w A_d^{-(N-1)}] built by control.obsv(A_d⁻¹, C_w = R^{-1/2} C) from an explicit
    inverse and its powers, whereas windowed_gramian uses per-tick linear solves of F."""
    _, _, C = twin.matrices()
    Ad, _, _ = twin.discretize(0.05)
    Rm = np.diag([0.02, 0.03, 0.02, 0.05, 0.04]) ** 2
    T = 20
    J = C.T @ np.linalg.solve(Rm, C)
    G = observability.windowed_gramian(np.broadcast_to(Ad, (T, 6, 6)), np.broadcast_to(J, (T, 6, 6)), N)
    O = _obsv_window(np.linalg.inv(Ad), np.diag(np.diag(Rm) ** -0.5) @ C, N)
    assert O.shape == (N * 5, 6)
    ref = O.T @ O
    assert np.all(np.isnan(G[: N - 1]))
    for t in range(N - 1, T):
        np.testing.assert_allclose(G[t], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_gramian_lti_equals_lyapunov_window():
    """Independent route 2: for B = A⁻¹ stable, W = Σ_{j≥0} (Bʲ)ᵀQBʲ solves W = BᵀWB + Q (scipy Lyapunov),
    and the N-window Gramian is W - (Bᴺ)ᵀ W Bᴺ."""
    rng = np.random.default_rng(7)
    n, N, T = 4, 6, 10
    Qm, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Qm @ np.diag([1.5, -1.6, 2.0, 1.4]) @ Qm.T + 0.02 * rng.standard_normal((n, n))  # anti-stable
    B = np.linalg.inv(A)
    assert np.max(np.abs(np.linalg.eigvals(B))) < 1.0
    C = rng.standard_normal((2, n))
    J = C.T @ C
    W = scipy.linalg.solve_discrete_lyapunov(B.T, J)
    BN = np.linalg.matrix_power(B, N)
    ref = W - BN.T @ W @ BN
    G = observability.windowed_gramian(np.broadcast_to(A, (T, n, n)), np.broadcast_to(J, (T, n, n)), N)
    np.testing.assert_allclose(G[N - 1 :], np.broadcast_to(ref, (T - N + 1, n, n)), rtol=1e-9, atol=1e-10)


def test_gramian_time_varying_matches_brute_force():
    rng = np.random.default_rng(3)
    lead, T, n, N = (2,), 9, 3, 4
    F = np.eye(n) + 0.4 * rng.standard_normal(lead + (T, n, n))
    H = rng.standard_normal(lead + (T, 2, n))
    J = np.swapaxes(H, -1, -2) @ H
    J[:, ::3] = 0.0  # ticks without samples
    G = observability.windowed_gramian(F, J, N)
    for b in range(lead[0]):
        for t in range(N - 1, T):
            ref = np.zeros((n, n))
            for k in range(t - N + 1, t + 1):
                Phi = np.eye(n)
                for i in range(k + 1, t + 1):  # Φ(t,k) = F[t]···F[k+1]
                    Phi = F[b, i] @ Phi
                Pinv = np.linalg.inv(Phi)
                ref += Pinv.T @ J[b, k] @ Pinv
            np.testing.assert_allclose(G[b, t], ref, rtol=1e-10, atol=1e-10)


def _three_inertia_J(T: int) -> np.ndarray:
    """Per-node realized increments CᵀR⁻¹C at the node's sampling ticks, (T, L, 6, 6)."""
    _, _, C = twin.matrices()
    J = np.zeros((T, 4, 6, 6))
    for l, (rows, k) in enumerate(zip(ROWS, PERIODS)):
        J[::k, l] = C[rows].T @ C[rows] / 0.02**2
    return J


def test_gramian_floor_three_inertia():
    T, N = 40, 8
    Ad, _, _ = twin.discretize(0.05)
    J = _three_inertia_J(T)
    Jc = np.moveaxis(observability.collective_information(J, NEIGHBOURS), 1, 0)  # (L, T, n, n)
    F = np.broadcast_to(Ad, (4, T, 6, 6))
    G = observability.windowed_gramian(F, Jc, N)
    Pi = quotient.projector(V3)
    scale = np.abs(G[:, N:]).max()
    np.testing.assert_allclose(G[:, N:] @ V3, 0.0, atol=1e-12 * scale)  # v is invisible: G v = 0
    floor = observability.gramian_floor(G, Pi, N)
    assert floor.shape == (4,)
    assert np.all(floor > 1e-6 * scale)  # collectively detectable on V^⊥
    assert np.all(observability.gramian_floor(G, np.eye(6), N) < 1e-12 * scale)  # but not on the full space
    # each node on its own (no neighbourhood) is not detectable on V^⊥: floor ~ 0
    G_local = observability.windowed_gramian(F, np.moveaxis(J, 1, 0), N)
    assert np.all(observability.gramian_floor(G_local, Pi, N) < 1e-12 * scale)
    # per-tick floor is NaN before the window is full
    lam = observability.projected_min_eigenvalue(G, Pi)
    assert lam.shape == (4, T) and np.all(np.isnan(lam[:, : N - 1])) and np.all(np.isfinite(lam[:, N - 1 :]))
    np.testing.assert_allclose(floor, lam[:, N:].min(axis=1))


def test_gramian_floor_starts_at_tick_N():
    # scalar, F = 1: G_t = J_t + J_{t-1} for N = 2; the tick n = N-1 = 1 (G = 1.1) is not part of the floor
    F = np.ones((5, 1, 1))
    J = np.array([0.1, 1.0, 1.0, 3.0, 1.0]).reshape(5, 1, 1)
    G = observability.windowed_gramian(F, J, 2)
    np.testing.assert_allclose(G[1:, 0, 0], [1.1, 2.0, 4.0, 4.0])
    assert observability.gramian_floor(G, np.eye(1), 2) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="ticks"):
        observability.gramian_floor(G[:2], np.eye(1), 2)


def test_gramian_bad_input():
    F = np.broadcast_to(np.eye(2), (5, 2, 2)).copy()
    J = np.zeros((5, 2, 2))
    F[3] = 0.0
    with pytest.raises(ValueError, match="singular"):
        observability.windowed_gramian(F, J, 3)
    with pytest.raises(ValueError, match="N"):
        observability.windowed_gramian(F, J, 0)
    with pytest.raises(ValueError, match="shapes"):
        observability.windowed_gramian(F, J[:4], 2)
    with pytest.raises(ValueError, match="projector"):
        observability.gramian_floor(np.zeros((10, 2, 2)), np.ones((2, 2)), 3)


# ------------------------------------------------------------------------------------------ observability
@pytest.mark.parametrize("discrete", [False, True])
def test_three_inertia_ranks(discrete):
    A, _, C = twin.matrices()
    if discrete:
        A, _, _ = twin.discretize(0.05)
    local, collective = observability.local_and_collective_ranks(A, [C[r] for r in ROWS], rtol=1e-9)
    assert local == [4, 3, 4, 5]
    assert collective == 5
    ns = observability.nullspace(A, C, rtol=1e-9)
    assert ns.shape == (6, 1)
    np.testing.assert_allclose(np.abs(ns[:, 0]), V3 / np.linalg.norm(V3), atol=1e-8)


def test_rank_tolerance_matters():
    A = np.diag([1.0, 2.0])
    C = np.array([[1.0, 1e-12]])  # second mode is barely visible
    assert observability.observability_rank(A, C, rtol=1e-9) == 1
    assert observability.observability_rank(A, C, rtol=1e-14) == 2
    assert observability.observability_rank(A, np.zeros((1, 2))) == 0
    assert observability.observability_rank(A, 1e-12 * np.array([[1.0, 1.0]])) == 2  # relative, not absolute, tolerance
    np.testing.assert_allclose(np.abs(observability.nullspace(A, C, rtol=1e-9)[:, 0]), [0.0, 1.0], atol=1e-9)


# -------------------------------------------------------------------------------------------- consistency
def test_nees_nis_hand():
    assert consistency.nees(np.array([1.0, 2.0]), np.diag([1.0, 4.0])) == pytest.approx(2.0)
    P = np.array([[2.0, 1.0], [1.0, 2.0]])  # P⁻¹ = [[2,-1],[-1,2]]/3
    e = np.array([1.0, 1.0])
    assert consistency.nees(e, P) == pytest.approx(2.0 / 3.0)
    assert consistency.nis(np.array([[3.0], [0.0]]), np.array([[[9.0]], [[1.0]]])) == pytest.approx([1.0, 0.0])
    with pytest.raises(ValueError, match="positive definite"):
        consistency.nees(e, np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="non-finite"):
        consistency.nees(np.array([np.nan, 0.0]), np.eye(2))


def test_average_nees_of_consistent_gaussian_errors():
    rng = np.random.default_rng(2024)
    R, T, n = 40, 50, 3
    A = rng.standard_normal((R, T, n, n))
    P = A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(n)
    Lc = np.linalg.cholesky(P)
    err = (Lc @ rng.standard_normal((R, T, n, 1)))[..., 0]  # e ~ N(0, P) exactly
    band = consistency.average_nees(consistency.nees(err, P), dof=n)
    assert band.mean.shape == (T,) and band.runs == R and band.dof == n
    assert band.lower < n < band.upper
    inside = (band.mean >= band.lower) & (band.mean <= band.upper)
    assert inside.mean() >= 0.85  # ~95% of ticks expected inside
    assert abs(band.mean.mean() - n) < 0.15  # grand mean of 2000 chi2(3) draws
    # the interval is the chi-square one: R * mean ~ chi2(R n)
    from scipy.stats import chi2

    assert band.lower == pytest.approx(chi2.ppf(0.025, R * n) / R)
    assert band.upper == pytest.approx(chi2.ppf(0.975, R * n) / R)
    # an overconfident filter (P too small by 2x) is caught
    over = consistency.average_nees(consistency.nees(err, 0.5 * P), dof=n)
    assert ((over.mean >= over.lower) & (over.mean <= over.upper)).mean() < 0.2


def test_scalars_per_node_per_tick():
    counts = np.array([[5, 5, 0, 2], [5, 5, 0, 2], [0, 0, 0, 0]])  # (T=3, L=4)
    assert communication.scalars_per_node_per_tick(counts) == pytest.approx(24.0 / 12.0)
    with pytest.raises(ValueError, match="counts"):
        communication.scalars_per_node_per_tick(np.array([[-1, 2]]))

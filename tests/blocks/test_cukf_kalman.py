"""The CUKF is exact on linear-Gaussian models (= Kalman filter), and its statistical linearization obeys
the paper's identities (eqs. Ppred, Jinc) on nonlinear models too."""

import numpy as np
import pytest

from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.models import LinearModel
from dcukf.blocks.sensors import SensorModel
from blocks_test_driver import run, simulate, measurements
from blocks_test_networks import configs, kalman, priors, three_inertia, wac


@pytest.mark.parametrize("rule", ["scaled", "equal"])
def test_cukf_equals_kalman_filter_three_inertia(rule):
    model, sensors, _, _ = three_inertia()
    B, T = 3, 60
    rng = np.random.default_rng(5)
    nodes = configs({1: ("s1", "s4")}, edges=())
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    x0[1] = rng.standard_normal((B, 6))
    U = rng.standard_normal((T, B, 3)) * 0.3
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s4": 3}, rng)
    blk = build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"rule": rule})
    h = run(blk, T, samples, u=lambda k: U[k])
    xk, Pk = kalman(model, sensors, ("s1", "s4"), x0[1], P0[1], T, samples, u=lambda k: U[k])
    np.testing.assert_allclose(h.x[1], xk, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h.P[1], Pk, rtol=0, atol=1e-10)
    # the filter really assimilated something: the covariance contracted in the observed directions
    assert np.trace(h.P[1][-1, 0]) < 0.5 * np.trace(P0[1][0])


@pytest.mark.parametrize("rule", ["scaled", "equal"])
def test_cukf_equals_kalman_filter_random_linear(rule):
    rng = np.random.default_rng(11)
    n, B, T = 3, 2, 40
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    G = rng.standard_normal((n, n))
    model = LinearModel(A, 0.01 * G @ G.T + 1e-3 * np.eye(n), 0.1)
    sensors = {
        "a": SensorModel.linear("a", rng.standard_normal((1, n)), [[0.05]]),
        "b": SensorModel.linear("b", rng.standard_normal((2, n)), np.diag([0.1, 0.2])),
    }
    nodes = configs({1: ("a", "b")}, edges=())
    x0, P0 = priors(nodes, np.ones(n), 2.0 * np.eye(n), B)
    truth = simulate(lambda x: model.propagate(x), np.zeros((B, n)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"a": 1, "b": 4}, rng)
    h = run(
        build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"rule": rule}),
        T,
        samples,
    )
    xk, Pk = kalman(model, sensors, ("a", "b"), x0[1], P0[1], T, samples)
    np.testing.assert_allclose(h.x[1], xk, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h.P[1], Pk, rtol=0, atol=1e-10)


def test_linear_diagnostics_are_the_model_matrices():
    model, sensors, _, _ = three_inertia()
    nodes = configs({1: ("s4",)}, edges=())
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), 2)
    blk = build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)[0]
    blk.predict(1, None)
    blk.update(1, {"s4": np.array([[0.1, 0.0], [0.0, 0.2]])})
    d = blk.diagnostics()
    C = sensors["s4"].jacobian(np.zeros(6))
    R = sensors["s4"].R
    np.testing.assert_allclose(d["F"], np.broadcast_to(model.A_d, (2, 6, 6)), atol=1e-12)
    np.testing.assert_allclose(d["H"], np.broadcast_to(C, (2, 2, 6)), atol=1e-12)
    np.testing.assert_allclose(d["Sigma_f"], 0, atol=1e-12)
    np.testing.assert_allclose(d["Sigma"], 0, atol=1e-12)
    J = C.T @ np.linalg.inv(R) @ C
    np.testing.assert_allclose(d["J"], np.broadcast_to(J, (2, 6, 6)), rtol=0, atol=1e-10 * np.abs(J).max())
    assert d["innovation"].shape == (2, 2) and d["S"].shape == (2, 2, 2) and d["nis"].shape == (2,)
    e, S = d["innovation"], d["S"]
    np.testing.assert_allclose(d["nis"], np.einsum("bi,bij,bj->b", e, np.linalg.inv(S), e), rtol=1e-10)


@pytest.mark.parametrize("rule", ["scaled", "equal"])
def test_statistical_linearization_identities_nonlinear(rule):
    """On the nonlinear wac model (m = 2 sub-steps, points carried through both: the per-period reading):
    P^- = F P F^T + Q + Sigma^f (eq. Ppred) and (P^+)^{-1} = (P^-)^{-1} + J (eq. Jinc), with F, J, Sigma^f as
    the block reports them. (The per-sub-step reading: tests/blocks/test_comminution.py.)"""
    model, sensors, _, _ = wac()
    model.comminution = "per_period"
    nodes = configs({1: ("h1",)}, edges=())
    rng = np.random.default_rng(2)
    B = 5
    x0, P0 = priors(nodes, np.zeros(2), np.eye(2), B)
    x0[1] = rng.standard_normal((B, 2))
    A = rng.standard_normal((B, 2, 2))
    P0[1] = 0.3 * A @ np.swapaxes(A, 1, 2) + 0.2 * np.eye(2)
    blk = build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"rule": rule})[
        0
    ]
    P_prev = blk.P.copy()
    blk.predict(1, None)
    P_pred = blk.P.copy()
    blk.update(1, {"h1": rng.standard_normal((B, 1))})
    d = blk.diagnostics()
    F = d["F"]
    np.testing.assert_allclose(F @ P_prev @ np.swapaxes(F, 1, 2) + model.Q + d["Sigma_f"], P_pred, atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(blk.P), np.linalg.inv(P_pred) + d["J"], rtol=1e-8, atol=1e-8)
    # Sigma^f and Sigma are positive semidefinite for the positive-weight rules at n = 2
    assert np.linalg.eigvalsh(d["Sigma_f"]).min() > -1e-12
    assert np.linalg.eigvalsh(d["Sigma"]).min() > -1e-12
    # the nonlinearity is real: the residuals are not zero
    assert np.abs(d["Sigma_f"]).max() > 1e-8
    # H is the regression of the measurement on the state: Sigma = S - R - H P^- H^T
    H = d["H"]
    np.testing.assert_allclose(d["Sigma"], d["S"] - sensors["h1"].R - H @ P_pred @ np.swapaxes(H, 1, 2), atol=1e-12)


def test_an_nis_beyond_float64_is_inf_without_an_overflow_warning():
    """Issue 21 item 9: a plant that blows up gave innovations of ~1e200 and an overflow RuntimeWarning at the
    NIS; it saturates to +inf now, and an ordinary NIS is the plain formula, bit for bit."""
    import warnings

    from dcukf.blocks.cukf import _nis

    e = np.array([[3.0, -1.0], [1e200, 0.0], [np.nan, 1.0]])
    Sinv = np.broadcast_to(np.array([[2.0, 0.5], [0.5, 1.0]]), (3, 2, 2)).copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nis = _nis(e, Sinv)
    assert nis[0] == e[0] @ Sinv[0] @ e[0] and nis[1] == np.inf and np.isnan(nis[2])
    scalar = _nis(np.array([[2.0], [1e160]]), np.array([[[0.25]], [[4.0]]]))
    assert scalar.tolist() == [1.0, np.inf]

"""The two readings of the comminuted prediction (blocks.models.comminution, blocks.cukf): both are the exact
Kalman prediction on a linear model, the same computation at m = 1, and converge together on the pendulum as m
grows; the sub-step noise satisfies sum_i A_s^i Q_s A_s^iT = Q."""

import numpy as np
import pytest
import scipy.linalg

from dcukf.blocks import cukf
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.linalg import Factor, cholesky
from dcukf.blocks.models import LinearModel, TwinModel, noise_covariance
from dcukf.blocks.models.comminution import COMMINUTIONS, noise_sum, split_noise, substep_noise
from dcukf.blocks.sensors import SensorModel
from dcukf.blocks.sigma import get_rule
from dcukf.plants.wac.twin import SPEC as WAC
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import configs, kalman, priors


def _factor(P):
    return Factor(P, cholesky(P)[0])


def _random_linear(rng, n=4, dt=0.1, m=4, comminution="per_substep", n_u=2):
    A = 0.5 * rng.standard_normal((n, n)) - 0.3 * np.eye(n)
    Bu = rng.standard_normal((n, n_u))
    G = rng.standard_normal((n, 2))
    return LinearModel.from_continuous(A, dt, sigma_w=[0.3, 0.1], B_w=G, B=Bu, m=m, comminution=comminution)


def _random_P(rng, B, n):
    M = rng.standard_normal((B, n, n))
    return M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(n)


def test_split_noise_solves_the_period_sum():
    rng = np.random.default_rng(1)
    model = _random_linear(rng)
    for m in (2, 3, 8):
        A_s = scipy.linalg.expm(model.A_c * model.dt / m)
        Qs = split_noise(A_s, model.Q, m)
        np.testing.assert_allclose(noise_sum(A_s, Qs, m), model.Q, rtol=0, atol=1e-14 * np.abs(model.Q).max())
        np.testing.assert_array_equal(Qs, Qs.T)
    # the same noise model taken over dt/m with independent values per sub-step is NOT the split: the noise
    # held over a base period is correlated across its sub-steps
    A_s = scipy.linalg.expm(model.A_c * model.dt / 4)
    naive = noise_covariance(model.A_c, model.dt / 4, [0.3, 0.1], np.ones((4, 2)))
    assert np.abs(noise_sum(A_s, naive, 4) - model.Q).max() > 1e-3 * np.abs(model.Q).max()
    # m = 1: Q itself; no transition (nonlinear model): Q / m
    assert substep_noise(model.Q, 1, A_s) is model.Q
    np.testing.assert_array_equal(substep_noise(model.Q, 4), model.Q / 4)
    # large n: the Stein route gives the same solution as the Kronecker one
    n = 45
    A = scipy.linalg.expm(0.02 * rng.standard_normal((n, n)) - 0.05 * np.eye(n))
    G = rng.standard_normal((n, n))
    Q = G @ G.T
    Qs = split_noise(A, Q, 3)
    np.testing.assert_allclose(noise_sum(A, Qs, 3), Q, rtol=0, atol=1e-10 * np.abs(Q).max())


def test_split_noise_reports_a_singular_sum():
    # a rotation by 2 pi / 4 per sub-step: eigenvalue products i, -1, -i are 4th roots of unity != 1
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    A = np.array([[c, -s], [s, c]])
    with pytest.raises(BlockError, match="per_period"):
        split_noise(A, np.eye(2), 4)


@pytest.mark.parametrize("comminution", COMMINUTIONS)
@pytest.mark.parametrize("rule", ["scaled", "equal"])
def test_both_readings_are_the_exact_kalman_prediction_on_a_linear_model(comminution, rule):
    """m = 4 sub-steps of a continuous linear model with known inputs: x^- = A_d x + B_d u and
    P^- = A_d P A_d^T + Q (the per-period Q) to rounding, and the diagnostics F = A_d, Sigma^f = 0."""
    rng = np.random.default_rng(2)
    model = _random_linear(rng, comminution=comminution)
    B, n = 5, model.n
    x = 10.0 * rng.standard_normal((B, n))
    P = _random_P(rng, B, n)
    u = rng.standard_normal((B, 1, model.n_u))
    pr = cukf.predict_model(model, u, get_rule(rule), x, _factor(P), True)
    x_ref = x @ model.A_d.T + u[:, 0] @ model.B_d.T
    P_ref = model.A_d @ P @ model.A_d.T + model.Q
    np.testing.assert_allclose(pr.x, x_ref, rtol=1e-12, atol=1e-12 * np.abs(x_ref).max())
    np.testing.assert_allclose(pr.P, P_ref, rtol=1e-12, atol=1e-12 * np.abs(P_ref).max())
    np.testing.assert_allclose(pr.F, np.broadcast_to(model.A_d, (B, n, n)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(pr.Sigma_f, 0.0, atol=1e-12 * np.abs(P_ref).max())
    np.testing.assert_array_equal(pr.P, np.swapaxes(pr.P, 1, 2))


@pytest.mark.parametrize("comminution", COMMINUTIONS)
def test_filter_with_substeps_equals_kalman_filter(comminution):
    """An isolated node over 40 ticks (m = 4, both readings) follows the exact Kalman filter (A_d, Q)."""
    rng = np.random.default_rng(3)
    model = _random_linear(rng, n=3, m=4, comminution=comminution, n_u=1)
    C = rng.standard_normal((2, 3))
    sensors = {"y": SensorModel.linear("y", C, 0.05 * np.eye(2))}
    B, T = 3, 40
    U = 0.3 * rng.standard_normal((T, B, 1))
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 3)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"y": 2}, rng)
    nodes = configs({1: ("y",)}, edges=())
    x0, P0 = priors(nodes, np.zeros(3), np.eye(3), B)
    blk = build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={})
    h = run(blk, T, samples, u=lambda k: U[k])
    xk, Pk = kalman(model, sensors, ("y",), x0[1], P0[1], T, samples, u=lambda k: U[k])
    np.testing.assert_allclose(h.x[1], xk, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h.P[1], Pk, rtol=0, atol=1e-10)


@pytest.mark.parametrize("kind", ["twin", "linear"])
def test_one_substep_is_the_same_computation_in_both_readings(kind):
    rng = np.random.default_rng(4)
    if kind == "twin":
        make = lambda c: TwinModel.from_plant(WAC, 0.1, 1e-4 * np.eye(2), m=1, comminution=c)  # noqa: E731
        x = rng.standard_normal((6, 2))
    else:
        make = lambda c: _random_linear(np.random.default_rng(9), m=1, comminution=c)  # noqa: E731
        x = rng.standard_normal((6, 4))
    a, b = make("per_substep"), make("per_period")
    P = _random_P(rng, 6, x.shape[1])
    u = None if kind == "twin" else rng.standard_normal((6, 1, 2))
    pa = cukf.predict_model(a, u, get_rule("scaled"), x, _factor(P), True)
    pb = cukf.predict_model(b, u, get_rule("scaled"), x, _factor(P), True)
    for f in ("x", "P", "F", "Sigma_f"):
        np.testing.assert_array_equal(getattr(pa, f), getattr(pb, f))
    assert a.Q_substep is a.Q


def _pendulum(P0, Q, m, comminution):
    model = TwinModel.from_plant(WAC, 0.1, Q, m=m, comminution=comminution)
    x = np.array([[1.0, 0.5], [-0.4, 1.2]])
    P = P0 * np.array([[[1.0, 0.3], [0.3, 0.8]], [[0.5, -0.1], [-0.1, 1.0]]])
    return cukf.predict_model(model, None, get_rule("scaled"), x, _factor(P), True)


def test_both_readings_converge_together_on_the_pendulum():
    """As m grows each reading converges (per-period: RK4's 4th order; per-sub-step: first order, the
    recombination every sub-step), and their limits agree to the unscented transform's own second-order
    term: the gap shrinks in proportion to P0."""
    zero = np.zeros((2, 2))
    ms = (1, 2, 4, 8, 16, 32, 64)
    gaps = {}
    for P0 in (0.1, 0.01):
        pred = {(m, c): _pendulum(P0, zero, m, c) for m in ms for c in COMMINUTIONS}
        for c in COMMINUTIONS:
            ref = pred[64, c].P
            err = [np.abs(pred[m, c].P - ref).max() / np.abs(ref).max() for m in ms[:-1]]
            assert all(b < a for a, b in zip(err, err[1:])), (c, err)  # monotone convergence in m
            assert err[-1] < (1e-12 if c == "per_period" else 1e-4), (c, err)
        gaps[P0] = (
            np.abs(pred[64, "per_substep"].P - pred[64, "per_period"].P).max() / np.abs(pred[64, "per_period"].P).max()
        )
        np.testing.assert_allclose(pred[64, "per_substep"].x, pred[64, "per_period"].x, rtol=0, atol=1e-5 * P0)
    assert gaps[0.1] < 1e-3 and gaps[0.01] < 0.2 * gaps[0.1], gaps


def test_pendulum_noise_split_is_first_order():
    """On a nonlinear model Q_s = Q / m: the noise reaching the end of the period differs from Q by O(Δ |df/dx|),
    the order of the derived Q = Δ^2 diag(σ^2) itself; per sub-step Sigma^f stays positive semidefinite and
    P^- - F P F^T - Sigma^f (the noise carried through the chain) is within 10 % of Q."""
    Q = 0.01 * np.diag([0.01**2, 0.1**2])
    P0 = 1e-4
    pr = _pendulum(P0, Q, 8, "per_substep")
    model = TwinModel.from_plant(WAC, 0.1, Q, m=8)
    np.testing.assert_array_equal(model.Q_substep, Q / 8)
    P = P0 * np.array([[[1.0, 0.3], [0.3, 0.8]], [[0.5, -0.1], [-0.1, 1.0]]])
    Q_eff = pr.P - pr.F @ P @ np.swapaxes(pr.F, 1, 2) - pr.Sigma_f
    assert np.abs(Q_eff - Q).max() < 0.1 * np.abs(Q).max()
    assert np.abs(Q_eff - Q).max() > 1e-4 * np.abs(Q).max()  # not exact: the split is an approximation here
    assert np.linalg.eigvalsh(pr.Sigma_f).min() > -1e-15


def test_failing_intermediate_covariance_diverges_that_run():
    """A sub-step whose P is not positive definite (here: an indefinite Q_s) gives a NaN P^- in that run, so the
    node group marks it diverged at that tick and keeps its last estimate."""
    rng = np.random.default_rng(5)
    model = _random_linear(rng, n=3, m=2, n_u=1)
    bad = np.diag([-0.3, 0.0, 0.0])
    model.__dict__["_Q_substep"] = (model.Q, model.m, bad)  # the cached split, poisoned
    x = rng.standard_normal((3, 3))
    P = np.stack([np.eye(3), 1e-3 * np.eye(3), np.eye(3)])
    pr = cukf.predict_model(model, None, get_rule("scaled"), x, _factor(P), False)
    assert np.isnan(pr.P[1]).all() and np.isfinite(pr.P[[0, 2]]).all()
    nodes = configs({1: ()}, edges=())
    x0, P0 = priors(nodes, np.zeros(3), np.eye(3), 3)
    P0[1] = P
    blk = build_estimator("isolated", nodes=nodes, model=model, sensors={}, x0=x0, P0=P0, options={})[0]
    blk.predict(1, np.zeros((3, 1)))
    est = blk.estimate()
    np.testing.assert_array_equal(est.diverged, [False, True, False])
    np.testing.assert_array_equal(est.P[1], P[1])  # frozen at its last accepted estimate
    assert [(f.tick, f.run, f.matrix) for f in blk.failures] == [(1, 1, "P_pred")]


def test_substeps_without_a_step_name_the_fix():
    from dcukf.blocks.models.base import ProcessModel

    class Plain(ProcessModel):
        n, n_u, dt, m, Q, name = 2, 0, 0.1, 3, np.eye(2), "plain"

        def propagate(self, X, u=None):
            return np.array(X, dtype=float)

    with pytest.raises(BlockError, match="comminution = 'per_period'"):
        cukf.predict_model(Plain(), None, get_rule("scaled"), np.zeros((1, 2)), _factor(np.eye(2)[None]), False)
    plain = Plain()
    plain.comminution = "per_period"
    pr = cukf.predict_model(plain, None, get_rule("scaled"), np.zeros((1, 2)), _factor(np.eye(2)[None]), False)
    np.testing.assert_allclose(pr.P[0], 2 * np.eye(2), rtol=0, atol=1e-15)


def test_model_options_are_checked():
    with pytest.raises(BlockError, match="comminution = 'sometimes'"):
        TwinModel.from_plant(WAC, 0.1, np.eye(2), m=2, comminution="sometimes")
    with pytest.raises(BlockError, match="continuous matrix A"):
        LinearModel(np.eye(2), np.eye(2), 0.1, m=2)
    LinearModel(np.eye(2), np.eye(2), 0.1, m=2, comminution="per_period")  # m not used: fine


def _reduced_kalman(model, C, R, U, W, x0, P0, T, samples, name, U_in, sub_blocks):
    """The subspace filter's algebra on a linear model, one run at a time (plain loops): the observable
    coordinates z = U^T x by the exact Kalman filter of the pair (U^T A_d U, C U) with U^T Q U; z_uo = W^T x by
    prediction only; P_uu by the fixed blocks of Theta A Theta^T, over the period (per_period) or over each of
    the m sub-steps with the sub-step blocks and W^T Q_s W (per_substep, ``sub_blocks``). Returns x (T, B, n)
    and P = U P_ob U^T + W P_uu W^T (T, B, n, n)."""
    A, Bd, Q = model.A_d, model.B_d, model.Q
    A_oo, Q_ob = U.T @ A @ U, U.T @ Q @ U
    steps = sub_blocks if sub_blocks is not None else [(W.T @ A @ U, W.T @ A @ W, W.T @ Q @ W)]
    B, n = x0.shape
    xs, Ps = np.zeros((T, B, n)), np.zeros((T, B, n, n))
    for b in range(B):
        x, P_ob, P_uu = x0[b].copy(), U.T @ P0[b] @ U, W.T @ P0[b] @ W
        for k in range(T):
            if k > 0:
                x = A @ x + Bd @ U_in[k][b]
                Pk = P_ob
                for F_uo, F_uu, Q_uu in steps:
                    P_uu = F_uo @ Pk @ F_uo.T + F_uu @ P_uu @ F_uu.T + Q_uu
                    if sub_blocks is not None:  # the reduced covariance at the next sub-step's start
                        A_s_oo = U.T @ model.A_s @ U
                        Pk = A_s_oo @ Pk @ A_s_oo.T + U.T @ model.Q_substep @ U
                P_ob = A_oo @ P_ob @ A_oo.T + Q_ob
            s = samples(k)
            if name in s:
                Co = C @ U
                S = Co @ P_ob @ Co.T + R
                K = np.linalg.solve(S, Co @ P_ob).T
                x = x + U @ (K @ (s[name][b] - C @ x))
                P_ob = P_ob - K @ S @ K.T
            xs[k, b] = x
            Ps[k, b] = U @ P_ob @ U.T + W @ P_uu @ W.T
    return xs, Ps


@pytest.mark.parametrize("comminution", COMMINUTIONS)
def test_subspace_with_substeps_equals_reduced_kalman_filter(comminution):
    """``subspace`` at m = 4 in both readings (per_substep: fresh reduced sigma points and U^T Q_s U every
    sub-step, Appendix A in reduced coordinates) on the three-inertia plant, node 1 alone with sensor s1 (rank 4
    of 6): the estimate is the exact Kalman filter of the observable coordinates plus prediction of the
    unobservable ones, P_ob the exact reduced Riccati recursion, P_uu the readings' fixed-block recursion."""
    from blocks_test_networks import three_inertia
    from dcukf.plants.three_inertia.twin import matrices

    rng = np.random.default_rng(6)
    A_c, Bu, _ = matrices()
    base, sensors, _, _ = three_inertia()
    model = LinearModel.from_continuous(A_c, base.dt, sigma_w=0.02, B=Bu, m=4, comminution=comminution)
    B, T = 2, 40
    U_in = 0.3 * rng.standard_normal((T, B, model.n_u))
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2}, rng)
    nodes = configs({1: ("s1",)}, edges=())
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    blk = build_estimator("subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={})
    dec = blk[0].decomposition
    assert dec.rank == 4
    U, W = dec.U, dec.W
    h = run(blk, T, samples, u=lambda k: U_in[k])
    sub = None
    if comminution == "per_substep":
        A_s = model.A_s
        sub = [(W.T @ A_s @ U, W.T @ A_s @ W, W.T @ model.Q_substep @ W)] * 4
    C = sensors["s1"].jacobian(np.zeros(6))
    xk, Pk = _reduced_kalman(model, C, sensors["s1"].R, U, W, x0[1], P0[1], T, samples, "s1", U_in, sub)
    np.testing.assert_allclose(h.x[1], xk, rtol=0, atol=1e-10 * max(1.0, np.abs(xk).max()))
    np.testing.assert_allclose(h.P[1], Pk, rtol=0, atol=1e-10)
    assert np.abs(h.x[1][-1] - h.x[1][0]).max() > 1e-2  # the filter moved


@pytest.mark.parametrize("comminution", COMMINUTIONS)
def test_subspace_with_full_rank_is_the_full_state_reading(comminution):
    """Where the reduction is the identity (a fully observable node: Theta = I), ``subspace`` at m = 4 is the
    full-state CUKF in the same reading: on a linear model the exact Kalman filter (both readings), and on the
    nonlinear WAC twin (m = 2) the isolated node's per_substep/per_period prediction to rounding."""
    rng = np.random.default_rng(3)
    model = _random_linear(rng, n=3, m=4, comminution=comminution, n_u=1)
    C = rng.standard_normal((2, 3))
    sensors = {"y": SensorModel.linear("y", C, 0.05 * np.eye(2))}
    B, T = 3, 40
    U = 0.3 * rng.standard_normal((T, B, 1))
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 3)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"y": 2}, rng)
    nodes = configs({1: ("y",)}, edges=())
    x0, P0 = priors(nodes, np.zeros(3), np.eye(3), B)
    blk = build_estimator("subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={})
    np.testing.assert_array_equal(blk[0].decomposition.Theta, np.eye(3))
    h = run(blk, T, samples, u=lambda k: U[k])
    xk, Pk = kalman(model, sensors, ("y",), x0[1], P0[1], T, samples, u=lambda k: U[k])
    np.testing.assert_allclose(h.x[1], xk, rtol=0, atol=1e-10)
    np.testing.assert_allclose(h.P[1], Pk, rtol=0, atol=1e-10)

    # nonlinear: the WAC twin at m = 2, where the readings differ, against the isolated node in the same reading
    from blocks_test_networks import wac

    tw, tsens, _, _ = wac(m=2)
    tw.comminution = comminution
    nodes = configs({1: ("h2", "h3")}, edges=())
    truth = simulate(lambda x: tw.propagate(x), np.tile([1.0, 0.0], (B, 1)), T, tw.Q, rng)
    samples = measurements(truth, tsens, {"h2": 2, "h3": 3}, rng)
    x0, P0 = priors(nodes, [0.5, 0.5], np.eye(2), B)
    ref = run(build_estimator("isolated", nodes=nodes, model=tw, sensors=tsens, x0=x0, P0=P0), T, samples)
    got = run(build_estimator("subspace", nodes=nodes, model=tw, sensors=tsens, x0=x0, P0=P0), T, samples)
    np.testing.assert_allclose(got.x[1], ref.x[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.P[1], ref.P[1], rtol=0, atol=1e-12)


def test_subspace_readings_differ_on_a_nonlinear_model():
    """Control: the two readings are not the same computation at m = 2 on the WAC twin, in ``subspace`` as in
    the full-state filter (the per_substep reading is not ignored)."""
    from blocks_test_networks import wac

    out = {}
    for c in COMMINUTIONS:
        tw, tsens, _, _ = wac(m=2)
        tw.comminution = c
        nodes = configs({1: ("h2", "h3")}, edges=())
        rng = np.random.default_rng(12)
        truth = simulate(lambda x: tw.propagate(x), np.tile([1.0, 0.0], (2, 1)), 20, tw.Q, rng)
        samples = measurements(truth, tsens, {"h2": 2, "h3": 3}, rng)
        x0, P0 = priors(nodes, [0.5, 0.5], np.eye(2), 2)
        out[c] = run(build_estimator("subspace", nodes=nodes, model=tw, sensors=tsens, x0=x0, P0=P0), 20, samples)
    assert np.abs(out["per_substep"].P[1] - out["per_period"].P[1]).max() > 1e-8

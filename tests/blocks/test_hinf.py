"""hinf: Assumption 2's constants and finite-prefix check, and the ill-posed update along an invisible mode
(Remark hinfquot) detected per run."""

import math

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_estimator, hinf_constants, prefix_check
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import priors, three_inertia, wac


def test_constants_follow_assumption_2():
    c = hinf_constants(
        theta=20.0, P0_inv_max=1.0, q_low=1e-4, q_high=1e-2, f_check=1.2, h_bar=2.0, r_low=0.01, d_bar=4, N=8, beta=0.5
    )
    p_H = max(1.0 + 20.0**-2, 1e4 + 4 * 4.0 / 0.01)
    a = 1.0 / (1.0 + p_H * 1e-2 * 1.44)
    assert c.p_H == pytest.approx(p_H) and c.alpha_H == pytest.approx(a)
    assert c.p0 == pytest.approx((a / 2) ** 7 * 0.5)
    assert c.attenuation_ok == (20.0**-2 < c.p0 / 2)
    g = a / 1.1**2
    assert c.sufficient_initialization(1.1) == pytest.approx(g**-7 * (c.p0 + 20.0**-2 * g / (1 - g)))
    with pytest.raises(BlockError, match="beta = -1"):
        hinf_constants(
            theta=20.0,
            P0_inv_max=1.0,
            q_low=1e-4,
            q_high=1e-2,
            f_check=1.2,
            h_bar=2.0,
            r_low=0.01,
            d_bar=4,
            N=8,
            beta=-1,
        )


def _wac_hinf_prefix(theta, T=8, B=3):
    model, sensors, nodes, pri = wac()
    rng = np.random.default_rng(12)
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.0], (B, 1)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"h1": 2, "h3": 2, "h2": 3, "h4": 3}, rng)
    x0 = {l: np.tile(pri[l], (B, 1)) for l in pri}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    blocks = build_estimator("hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": theta})
    h = run(blocks, T, samples)
    return {l: np.stack([d["M"] for d in h.diag[l]]) for l in h.diag}, h


def test_prefix_check_reports_the_margin():
    theta = 10.0
    M, h = _wac_hinf_prefix(theta)
    lam = min(np.linalg.eigvalsh(Ml)[..., 0].min() for Ml in M.values())
    # M = P^-1 + theta^-2 I with P the stored covariance
    for l, Ml in M.items():
        np.testing.assert_allclose(Ml, np.linalg.inv(h.P[l]) + theta**-2 * np.eye(2), rtol=1e-8, atol=1e-8)
    res = prefix_check(M, theta, p0=0.05)
    assert res.margin == pytest.approx(lam - 0.05) and res.feasible
    node, tick, b = res.worst
    assert np.linalg.eigvalsh(M[node][tick, b])[0] == pytest.approx(lam)
    res = prefix_check(M, theta, p0=2 * lam)
    assert not res.feasible and res.margin == pytest.approx(-lam)
    with pytest.raises(BlockError, match="attenuation infeasible.*theta > "):
        prefix_check(M, theta, p0=1.5 * theta**-2)


def test_prefix_check_raises_when_ill_posed():
    M = np.tile(np.eye(2), (4, 2, 1, 1))
    M[2, 1] = np.diag([1.0, 0.001])  # lambda_min(P^-1) = 0.001 - 0.01 < 0
    with pytest.raises(BlockError, match="ill-posed at node 3, tick 2, run 1"):
        prefix_check({3: M}, theta=10.0, p0=0.1)
    M[2, 1] = np.nan
    with pytest.raises(BlockError, match="M is not finite"):
        prefix_check({3: M}, theta=10.0, p0=0.1)


def test_invisible_mode_makes_the_update_ill_posed_and_it_is_caught():
    """three_inertia has a collectively invisible rigid-body mode: the predicted information along it decays
    while theta^-2 I is subtracted every tick, so P^-1 stops being positive definite (Remark hinfquot). The
    block marks each run diverged with matrix 'P_inv_hinf' and keeps the estimates finite."""
    model, sensors, nodes, _ = three_inertia()
    B, T = 2, 300
    rng = np.random.default_rng(3)
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s3": 2, "s2": 3, "s4": 3}, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    blocks = build_estimator(
        "hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": 3.0, "diagnostics": False}
    )
    h = run(blocks, T, samples)
    for b in blocks:
        assert b.estimate().diverged.all()
        assert {f.matrix for f in b.failures} == {"P_inv_hinf"}
        assert all(np.isfinite(h.x[b.node]).ravel()) and all(np.isfinite(h.P[b.node]).ravel())
    # with no attenuation the same network stays well posed
    blocks = build_estimator(
        "hinf",
        nodes=nodes,
        model=model,
        sensors=sensors,
        x0=x0,
        P0=P0,
        options={"theta": math.inf, "diagnostics": False},
    )
    h = run(blocks, T, samples)
    assert not any(b.estimate().diverged.any() for b in blocks)

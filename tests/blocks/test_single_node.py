"""With a single node (no neighbours) every distributed estimator reduces to ``isolated``; ``hinf`` with
theta -> infinity reduces to the information update."""

import math

import numpy as np
import pytest

from dcukf.blocks.estimators import build_estimator
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import configs, priors, three_inertia, wac


def _wac_single(B=3, T=40):
    model, sensors, _, _ = wac()
    nodes = configs({1: ("h2", "h3")}, edges=())
    rng = np.random.default_rng(3)
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.0], (B, 1)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"h2": 2, "h3": 3}, rng)
    x0, P0 = priors(nodes, [0.5, 0.5], np.eye(2), B)
    x0[1] = x0[1] + 0.3 * rng.standard_normal((B, 2))
    return model, sensors, nodes, x0, P0, samples, T


@pytest.mark.parametrize(
    "kind,opts,tol",
    [
        ("state_diffusion", {}, 0.0),
        ("state_diffusion", {"fusion_weights": "ci"}, 0.0),
        ("info_diffusion", {"mean": "diffusion"}, 1e-9),
        ("info_diffusion", {"mean": "information"}, 1e-9),
        ("wac_ukf", {}, 0.0),
        ("subspace", {}, 1e-12),
        ("state_diffusion", {"rule": "equal"}, 0.0),
    ],
)
def test_single_node_reduces_to_isolated(kind, opts, tol):
    model, sensors, nodes, x0, P0, samples, T = _wac_single()
    rule = {"rule": opts["rule"]} if "rule" in opts else {}
    ref = run(
        build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=rule), T, samples
    )
    if kind == "centralized":
        x0 = {0: x0[1], 1: x0[1]}
        P0 = {0: P0[1], 1: P0[1]}
    h = run(build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts), T, samples)
    got = next(iter(h.x))
    np.testing.assert_allclose(h.x[got], ref.x[1], rtol=tol, atol=tol)
    np.testing.assert_allclose(h.P[got], ref.P[1], rtol=tol, atol=tol)
    assert np.abs(ref.x[1][-1] - ref.x[1][0]).max() > 1e-3  # the filter moved


def test_hinf_theta_infinite_single_node_linear_is_kalman():
    model, sensors, _, _ = three_inertia()
    nodes = configs({1: ("s1", "s4")}, edges=())
    B, T = 2, 40
    rng = np.random.default_rng(4)
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s4": 3}, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    ref = run(build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0), T, samples)
    h = run(
        build_estimator("hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": math.inf}),
        T,
        samples,
    )
    np.testing.assert_allclose(h.x[1], ref.x[1], atol=1e-9)
    np.testing.assert_allclose(h.P[1], ref.P[1], atol=1e-9)


def test_hinf_theta_to_infinity_is_the_information_update_nonlinear():
    """Tick 0 from the prior: P+^{-1} = P0^{-1} + H^T R^{-1} H, x+ = x0 + P+ H^T R^{-1} (y - h(x0)), with H the
    statistical linearization reported by the isolated CUKF at the same prior; and theta -> inf converges."""
    model, sensors, nodes, x0, P0, samples, T = _wac_single()
    s0 = samples(0)
    iso = build_estimator("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)[0]
    iso.update(0, s0)
    H = iso.diagnostics()["H"]  # (B, p, n)
    from dcukf.blocks.sensors import stack

    sm = stack([sensors["h2"], sensors["h3"]])
    Ri = np.linalg.inv(sm.R)
    Ht = np.swapaxes(H, 1, 2)
    Om = np.linalg.inv(P0[1]) + Ht @ Ri @ H
    y = np.concatenate([s0["h2"], s0["h3"]], axis=-1)
    x_ref = x0[1] + np.linalg.solve(Om, (Ht @ Ri @ (y - sm.h(x0[1]))[..., None]))[..., 0]

    def tick0(theta):
        blk = build_estimator(
            "hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": theta}
        )[0]
        h = run([blk], 1, samples)
        return h.x[1][0], h.P[1][0]

    x_inf, P_inf = tick0(math.inf)
    np.testing.assert_allclose(x_inf, x_ref, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(np.linalg.inv(P_inf), Om, rtol=1e-9, atol=1e-9)
    # the information update differs from the UKF update here (Sigma > 0): the comparison is not vacuous
    assert np.abs(iso.x - x_ref).max() > 1e-6
    errs = []
    for th in (10.0, 100.0, 1000.0):
        x_th, P_th = tick0(th)
        errs.append(np.abs(np.linalg.inv(P_th) - Om).max())
        np.testing.assert_allclose(np.linalg.inv(P_th), Om - th**-2 * np.eye(2), rtol=1e-9, atol=1e-9)
    assert errs[0] > errs[1] > errs[2]
    # over a whole run, theta = 1e6 is indistinguishable from theta = inf at the 1e-8 level
    h1 = run(
        build_estimator("hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": 1e6}),
        T,
        samples,
    )
    h2 = run(
        build_estimator("hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": math.inf}),
        T,
        samples,
    )
    np.testing.assert_allclose(h1.x[1], h2.x[1], atol=1e-8)

"""A batch of B runs gives exactly the results of B separate runs, for every estimator."""

import numpy as np
import pytest

from dcukf.blocks.estimators import build_estimator
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import wac

CASES = [
    ("isolated", {}),
    ("state_diffusion", {}),
    ("state_diffusion", {"fusion_weights": "ci"}),
    ("subspace", {}),
    ("info_diffusion", {"mean": "diffusion"}),
    ("info_diffusion", {"mean": "information"}),
    ("hinf", {"theta": 5.0}),
    ("wac_ukf", {"rounds": 3}),
    ("centralized", {}),
    ("info_diffusion", {"rule": "equal"}),
    ("state_diffusion", {"fusion_weights": "ci_trace"}),
    ("info_diffusion", {"fusion_weights": "ci_det"}),
    ("wac_ukf", {"rounds": 2, "fusion_weights": "ci_det"}),
    ("hinf", {"theta": 5.0, "fusion_weights": "innovation"}),
]


@pytest.fixture(scope="module")
def setup():
    model, sensors, nodes, pri = wac()
    B, T = 4, 25
    rng = np.random.default_rng(7)
    truth = simulate(
        lambda x: model.propagate(x), np.tile([1.0, 0.0], (B, 1)) + 0.1 * rng.standard_normal((B, 2)), T, model.Q, rng
    )
    samples = measurements(truth, sensors, {"h1": 2, "h3": 2, "h2": 3, "h4": 3}, rng)
    x0 = {l: np.array(pri[l]) + 0.2 * rng.standard_normal((B, 2)) for l in pri}
    A = rng.standard_normal((B, 2, 2))
    P0 = {l: 0.2 * A @ np.swapaxes(A, 1, 2) + np.eye(2) for l in pri}
    return model, sensors, nodes, x0, P0, samples, B, T


@pytest.mark.parametrize("kind,opts", CASES)
def test_batch_equals_separate_runs(setup, kind, opts):
    model, sensors, nodes, x0, P0, samples, B, T = setup
    h = run(build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts), T, samples)
    for b in range(B):
        sb = lambda k, b=b: {s: y[b : b + 1] for s, y in samples(k).items()}
        hb = run(
            build_estimator(
                kind,
                nodes=nodes,
                model=model,
                sensors=sensors,
                x0={l: v[b : b + 1] for l, v in x0.items()},
                P0={l: v[b : b + 1] for l, v in P0.items()},
                options=opts,
            ),
            T,
            sb,
        )
        for l in h.x:
            np.testing.assert_allclose(h.x[l][:, b], hb.x[l][:, 0], rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(h.P[l][:, b], hb.P[l][:, 0], rtol=1e-12, atol=1e-13)
    # runs differ from each other (the comparison is not between identical copies)
    l = next(iter(h.x))
    assert np.abs(h.x[l][-1, 0] - h.x[l][-1, 1]).max() > 1e-6

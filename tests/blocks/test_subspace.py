"""``subspace`` on three_inertia: Theta_l block-triangularizes A_d with the local ranks 4, 3, 4, 5, and the
reduced covariances stay bounded over 60 s of multi-rate operation."""

import numpy as np

from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.observability import decompose
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import priors, three_inertia

PERIODS = {"s1": 2, "s3": 2, "s2": 3, "s4": 3}


def test_theta_block_triangularizes_A_d():
    model, sensors, nodes, _ = three_inertia()
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), 1)
    blocks = build_estimator("subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    assert [b.r for b in blocks] == [4, 3, 4, 5]
    v = np.array([1.0, 0, 1.0, 0, 1.0, 0]) / np.sqrt(3)
    for b in blocks:
        T = b.decomposition.Theta
        np.testing.assert_allclose(T @ T.T, np.eye(6), atol=1e-12)
        Z = T @ model.A_d @ T.T
        r = b.r
        assert np.abs(Z[:r, r:]).max() < 1e-12 * np.abs(Z).max()  # [[A_oo, 0], [A_uo, A_uu]]
        # the node's sensors see nothing of the unobservable coordinates
        C = np.vstack([sensors[s].jacobian(np.zeros(6)) for s in b.sensors])
        assert np.abs(C @ b.decomposition.W).max() < 1e-12
        # the rigid-body mode is unobservable for every node
        np.testing.assert_allclose(np.linalg.norm(b.decomposition.W.T @ v), 1.0, atol=1e-9)


def test_a_wrong_rank_is_not_triangular():
    """Control: with too loose a tolerance (rank 3 at node 1) the decomposition is not invariant."""
    model, sensors, nodes, _ = three_inertia()
    C = sensors["s1"].jacobian(np.zeros(6))
    dec = decompose(model.A_d, C, dt=model.dt, tol=0.2)
    assert dec.rank < 4
    Z = dec.Theta @ model.A_d @ dec.Theta.T
    assert np.abs(Z[: dec.rank, dec.rank :]).max() > 1e-3


def test_reduced_covariances_bounded_over_60_s():
    model, sensors, nodes, _ = three_inertia()
    B, T = 2, 1200  # 60 s at 0.05 s
    rng = np.random.default_rng(8)
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, PERIODS, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    blocks = build_estimator(
        "subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"diagnostics": False}
    )
    lam = {b.node: [] for b in blocks}
    h = run(
        blocks, T, samples, after_tick=lambda n: [lam[b.node].append(np.linalg.eigvalsh(b.P_ob)[:, -1]) for b in blocks]
    )
    for b in blocks:
        l = np.array(lam[b.node])  # (T, B)
        assert np.all(np.isfinite(l))
        assert l.max() <= 1.5, (b.node, l.max())  # bounded (prior P0 = I)
        late, mid = l[-200:].max(), l[400:600].max()
        assert late <= 1.05 * mid  # settled, not growing
        assert late < 1e-2  # and contracted well below the prior
        assert not h.diverged[b.node].any()
    # the full-state covariance is not bounded in the unobservable directions: the rigid-body mode grows
    v = np.array([1.0, 0, 1.0, 0, 1.0, 0]) / np.sqrt(3)
    P4 = h.P[4]
    assert v @ P4[-1, 0] @ v > v @ P4[0, 0] @ v

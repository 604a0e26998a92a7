"""Combination weights: Metropolis (the benchmark table), uniform, explicit matrices, validation errors, and
the per-run renormalization over delivered messages."""

from fractions import Fraction

import numpy as np
import pytest

from dcukf.blocks import weights as bw
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.ports import Delivery
from blocks_test_driver import measurements, simulate
from blocks_test_networks import neighbourhoods, wac

ORDER = (1, 2, 3, 4)


def test_metropolis_is_the_benchmark_matrix():
    C = bw.as_matrix(bw.metropolis(neighbourhoods()), ORDER)
    F = Fraction
    table = np.array(
        [
            [F(5, 12), F(1, 3), F(1, 4), 0],
            [F(1, 3), F(5, 12), F(1, 4), 0],
            [F(1, 4), F(1, 4), F(1, 4), F(1, 4)],
            [0, 0, F(1, 4), F(3, 4)],
        ],
        dtype=float,
    )
    np.testing.assert_allclose(C, table, rtol=1e-15)
    np.testing.assert_allclose(C.sum(axis=0), 1.0)


def test_uniform_and_matrix_round_trip():
    nb = neighbourhoods()
    U = bw.as_matrix(bw.uniform(nb), ORDER)
    np.testing.assert_allclose(U[:, 3], [0, 0, 0.5, 0.5])
    np.testing.assert_allclose(U.sum(axis=0), 1.0)
    w = bw.from_matrix(U, ORDER, nb)
    np.testing.assert_allclose(bw.as_matrix(w, ORDER), U)


def test_invalid_weights_are_rejected_clearly():
    nb = neighbourhoods()
    C = bw.as_matrix(bw.metropolis(nb), ORDER)
    bad = C.copy()
    bad[0, 3], bad[3, 3] = 0.25, 0.5  # node 1 -> node 4 is not a link
    with pytest.raises(BlockError, match=r"c\[1,4\].*not a neighbour of node 4"):
        bw.from_matrix(bad, ORDER, nb)
    bad = C.copy()
    bad[0, 0] += 0.1
    with pytest.raises(BlockError, match="into node 1 sum to 1.1"):
        bw.from_matrix(bad, ORDER, nb)
    bad = C.copy()
    bad[1, 0], bad[0, 0] = -0.1, C[0, 0] + C[1, 0] + 0.1
    with pytest.raises(BlockError, match=r"c\[2,1\] = -0.1 must be finite and >= 0"):
        bw.from_matrix(bad, ORDER, nb)
    with pytest.raises(BlockError, match=r"must be \(4, 4\)"):
        bw.from_matrix(np.eye(3), ORDER, nb)
    with pytest.raises(BlockError, match="undirected"):
        bw.metropolis({1: (1, 2), 2: (2,)})
    with pytest.raises(BlockError, match="valid are 'metropolis'"):
        bw.resolve("maximum", ORDER, nb, None)


def test_renormalize_over_delivered():
    c = np.array([0.5, 0.3, 0.2])
    delivered = np.array([[True, True, True], [True, False, False], [False, True, False]])
    w = bw.renormalize(c, delivered, own=0)
    np.testing.assert_allclose(w[:, 0], [0.5 / 0.8, 0.3 / 0.8, 0])
    np.testing.assert_allclose(w[:, 1], [0.5 / 0.7, 0, 0.2 / 0.7])
    np.testing.assert_allclose(w[:, 2], [1, 0, 0])
    # own weight zero and nothing else delivered: own message alone
    w = bw.renormalize(np.array([0.0, 1.0]), np.array([[True], [False]]), own=0)
    np.testing.assert_allclose(w[:, 0], [1, 0])


def test_blocks_renormalize_per_run_when_messages_are_lost():
    """Node 3 (neighbours 1, 2, 3, 4) loses node 4's message in run 0 only: its fused state equals the
    renormalized combination of what arrived, per run."""
    model, sensors, nodes, pri = wac()
    B = 2
    x0 = {l: np.tile(pri[l], (B, 1)) for l in pri}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    blocks = build_estimator("state_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    rng = np.random.default_rng(1)
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.0], (B, 1)), 1, model.Q, rng)
    samples = measurements(truth, sensors, {}, rng)
    psis = {}
    for b in blocks:
        b.update(0, samples(0))
        psis[b.node] = b.x.copy()
    out = {b.node: b.outbox(0, 0) for b in blocks}
    blk3 = blocks[2]
    lost_4_to_3 = np.array([True, False])
    blk3.receive(0, 0, [Delivery(out[j], ~lost_4_to_3 if j == 4 else np.ones(B, bool)) for j in blk3.neighbours])
    c = bw.as_matrix(bw.metropolis(neighbourhoods()), ORDER)[:, 2]  # weights into node 3 from 1, 2, 3, 4
    run0 = sum(c[i] * psis[j][0] for i, j in enumerate(ORDER) if j != 4) / (1 - c[3])
    run1 = sum(c[i] * psis[j][1] for i, j in enumerate(ORDER))
    np.testing.assert_allclose(blk3.x[0], run0, rtol=1e-14)
    np.testing.assert_allclose(blk3.x[1], run1, rtol=1e-14)
    assert np.abs(run0 - sum(c[i] * psis[j][0] for i, j in enumerate(ORDER))).max() > 1e-3

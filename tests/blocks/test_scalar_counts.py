"""Scalars per node per tick as the paper counts them: n (state only), n(n+3)/2 (psi + P^-1),
L (n + n(n+1)/2) (WAC-UKF): 2, 5 and 25 for n = 2, L = 5."""

import math

import numpy as np
import pytest

from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.ports import Message
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import three_inertia, wac


def _run(kind, opts, periods=None, T=7):
    model, sensors, nodes, pri = wac()
    B = 2
    rng = np.random.default_rng(0)
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.0], (B, 1)), T, model.Q, rng)
    samples = measurements(truth, sensors, periods or {}, rng)
    x0 = {l: np.tile(pri[l], (B, 1)) for l in pri}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    return run(build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts), T, samples)


@pytest.mark.parametrize(
    "kind,opts,count",
    [
        ("isolated", {}, 0),
        ("state_diffusion", {}, 2),
        ("subspace", {}, 2),
        ("state_diffusion", {"fusion_weights": "ci"}, 3),
        ("info_diffusion", {"mean": "diffusion"}, 5),
        ("info_diffusion", {"mean": "information"}, 5),
        ("wac_ukf", {"rounds": 5}, 25),
        ("wac_ukf", {"rounds": 2}, 10),
    ],
)
def test_scalars_per_node_per_tick(kind, opts, count):
    h = _run(kind, opts, periods={"h1": 2, "h3": 2, "h2": 3, "h4": 3})
    for l, s in h.scalars.items():
        assert s.tolist() == [count] * len(s), (l, s)


def test_hinf_counts_what_it_sends():
    """hinf: y_s and G_s (p_s (n + 1) scalars) at the node's sampling ticks, then psi (n) every tick."""
    h = _run("hinf", {"theta": math.inf}, periods={"h1": 2, "h3": 2, "h2": 3, "h4": 3})
    for l, period in ((1, 2), (2, 3), (3, 2), (4, 3)):
        expect = [5 if k % period == 0 else 2 for k in range(len(h.scalars[l]))]
        assert h.scalars[l].tolist() == expect


def test_counts_n6_and_symmetric_fields():
    model, sensors, nodes, _ = three_inertia()
    n = 6
    m = Message(1, 0, {"psi": np.zeros((3, n)), "Omega": np.zeros((3, n, n))}, symmetric=frozenset({"Omega"}))
    assert m.scalars == n * (n + 3) // 2 == 27
    x0 = {l: np.zeros((1, n)) for l in range(5)}
    P0 = {l: np.eye(n)[None] for l in range(5)}
    for kind, opts, c in (("info_diffusion", {}, 27), ("wac_ukf", {}, 5 * (6 + 21)), ("state_diffusion", {}, 6)):
        blk = build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)[0]
        blk.update(0, {})
        assert sum(blk.outbox(0, r).scalars for r in range(blk.rounds)) == c

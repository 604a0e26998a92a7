"""build_estimator: kinds, options, and clear errors for bad input."""

import math

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_estimator, estimator_kind, estimator_kinds
from dcukf.blocks.ports import NodeBlock


@pytest.mark.parametrize("kind", estimator_kinds())
def test_every_kind_builds_node_blocks(net, kind):
    opts = {"theta": 10.0} if kind == "hinf" else {}
    blocks = build_estimator(kind, options=opts, **net)
    assert all(isinstance(b, NodeBlock) for b in blocks)
    if kind == "centralized":
        assert [b.node for b in blocks] == [0] and blocks[0].sensors == ("h1", "h2", "h3", "h4")
    else:
        assert [b.node for b in blocks] == [1, 2, 3, 4]
        assert blocks[2].neighbours[0] == 3 and set(blocks[2].neighbours) == {1, 2, 3, 4}
    for b in blocks:
        assert b.n == 2 and b.batch == 2 and b.estimate().x.shape == (2, 2)


def test_unknown_option_names_key_and_lists_valid(net):
    with pytest.raises(BlockError) as e:
        build_estimator("info_diffusion", options={"means": "information"}, **net)
    msg = str(e.value)
    assert "unknown info_diffusion option 'means'" in msg and "did you mean 'mean'" in msg
    for p in estimator_kind("info_diffusion").params:
        assert p.name in msg
    with pytest.raises(BlockError, match="unknown isolated option 'weights'; valid: rule, diagnostics"):
        build_estimator("isolated", options={"weights": "uniform"}, **net)


def test_bad_kinds_and_values(net):
    with pytest.raises(BlockError, match="unknown estimator kind 'info_difusion'; did you mean 'info_diffusion'"):
        build_estimator("info_difusion", **net)
    with pytest.raises(BlockError, match="estimator 'hinf': missing required hinf option 'theta'"):
        build_estimator("hinf", **net)
    with pytest.raises(BlockError, match=r"option 'theta': must be > 0, got -1; valid: a number > 0 \(inf allowed\)"):
        build_estimator("hinf", options={"theta": -1}, **net)
    with pytest.raises(BlockError, match="option 'theta': got nan"):
        build_estimator("hinf", options={"theta": math.nan}, **net)
    with pytest.raises(BlockError, match="option 'theta': expected a number > 0"):
        build_estimator("hinf", options={"theta": "10"}, **net)
    with pytest.raises(BlockError, match="option 'mean': 'median' is not valid; valid: diffusion, information"):
        build_estimator("info_diffusion", options={"mean": "median"}, **net)
    with pytest.raises(BlockError, match="option 'rounds': must be >= 1, got 0"):
        build_estimator("wac_ukf", options={"rounds": 0}, **net)
    with pytest.raises(BlockError, match="option 'rounds': expected an integer, got float 2.5"):
        build_estimator("wac_ukf", options={"rounds": 2.5}, **net)
    with pytest.raises(BlockError, match="option 'fusion_weights': 'tr' is not valid"):
        build_estimator("state_diffusion", options={"fusion_weights": "tr"}, **net)
    with pytest.raises(BlockError, match="option 'rule': 'cubature' is not valid"):
        build_estimator("isolated", options={"rule": "cubature"}, **net)
    with pytest.raises(BlockError, match="option 'diagnostics': expected true or false, got integer 1"):
        build_estimator("isolated", options={"diagnostics": 1}, **net)
    with pytest.raises(BlockError, match="option 'rank_tol': must be < 1, got 2"):
        build_estimator("subspace", options={"rank_tol": 2}, **net)
    build_estimator("hinf", options={"theta": math.inf}, **net)
    build_estimator("hinf", options={"theta": np.float64(10.0)}, **net)
    build_estimator("wac_ukf", options={"rounds": np.int64(2)}, **net)


def test_bad_priors_and_configs(net):
    bad = dict(net)
    P0 = dict(net["P0"])
    P0[3] = P0[3].copy()
    P0[3][1] = -np.eye(2)
    bad["P0"] = P0
    with pytest.raises(BlockError, match=r"P0\[3\] is not positive definite in runs \[1\]"):
        build_estimator("isolated", **bad)
    bad = dict(net)
    bad["x0"] = {k: v for k, v in net["x0"].items() if k != 0}
    with pytest.raises(BlockError, match=r"x0 has no entry for centralized.*key 0"):
        build_estimator("centralized", **bad)
    bad = dict(net)
    bad["x0"] = dict(net["x0"])
    bad["x0"][2] = np.zeros((2, 3))
    with pytest.raises(BlockError, match=r"x0\[2\] must be \(B, 2\)"):
        build_estimator("isolated", **bad)
    bad = dict(net)
    bad["sensors"] = {k: v for k, v in net["sensors"].items() if k != "h3"}
    with pytest.raises(BlockError, match="node 3: sensor 'h3' is not in 'sensors'"):
        build_estimator("isolated", **bad)
    with pytest.raises(BlockError, match="not positive definite|sum to"):
        build_estimator("state_diffusion", options={"weights": np.eye(4) * 0.5}, **net)


def test_protocol_misuse_is_reported(net):
    blk = build_estimator("info_diffusion", **net)[0]
    with pytest.raises(BlockError, match="tick 0 starts from the prior"):
        blk.predict(0, None)
    with pytest.raises(BlockError, match="update\\(tick=3\\)"):
        blk.update(3, {})
    with pytest.raises(BlockError, match="sample of sensor 'h1' at tick 0 has shape \\(3,\\)"):
        blk.update(0, {"h1": np.zeros(3)})
    from dcukf.blocks.ports import Delivery

    other = build_estimator("info_diffusion", **net)[3]  # node 4 is not a neighbour of node 1
    with pytest.raises(BlockError, match="message from node 4, which is not in its neighbourhood"):
        blk.receive(0, 0, [Delivery(other.outbox(0, 0), np.ones(2, bool))])


def test_weights_option_forms(net):
    C = np.array(
        [[5 / 12, 1 / 3, 1 / 4, 0], [1 / 3, 5 / 12, 1 / 4, 0], [1 / 4, 1 / 4, 1 / 4, 1 / 4], [0, 0, 1 / 4, 3 / 4]]
    )
    a = build_estimator("state_diffusion", options={"weights": C}, **net)
    b = build_estimator("state_diffusion", **net)  # Metropolis by default
    assert a[2].weights == pytest.approx(b[2].weights)
    u = build_estimator("state_diffusion", options={"weights": "uniform"}, **net)
    assert u[3].weights == pytest.approx({3: 0.5, 4: 0.5})
    ids = [1, 2, 3, 4]  # a table l -> {j: c_jl}, keys as a TOML file gives them (strings)
    table = {str(l): {str(j): C[ids.index(j), ids.index(l)] for j in ids if C[ids.index(j), ids.index(l)]} for l in ids}
    t = build_estimator("state_diffusion", options={"weights": table}, **net)
    assert [x.weights for x in t] == [x.weights for x in a]
    with pytest.raises(BlockError, match="a table of weights maps node ids"):
        build_estimator("state_diffusion", options={"weights": {"one": {"1": 1.0}}}, **net)

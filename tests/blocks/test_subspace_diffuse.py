"""Option ``diffuse`` of ``subspace`` (Step 5 of Algorithm 2): "full" (the paper's), "none" (disabled) and
"common" (only the coordinates observable at both ends of a link), on the three-inertia network whose local
ranks 4, 3, 4, 5 give observable subspaces that are not nested."""

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_estimator, build_group
from dcukf.blocks.estimators.subspace import common_projector, diffuse_mode
from dcukf.declare import ParamError
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import priors, three_inertia
from test_group import lost_every, run_group

PERIODS = {"s1": 2, "s3": 2, "s2": 3, "s4": 3}
B, T = 3, 40


@pytest.fixture(scope="module")
def net():
    model, sensors, nodes, _ = three_inertia()
    rng = np.random.default_rng(21)
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, PERIODS, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    # different priors per node, so that fusion visibly moves the estimates from the first tick on
    for l in (1, 2, 3, 4):
        x0[l] = x0[l] + 0.3 * l * np.ones(6)
    return model, sensors, nodes, x0, P0, samples


def group_of(net, **opts):
    model, sensors, nodes, x0, P0, _ = net
    return build_group(
        "subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"diagnostics": False, **opts}
    )


def test_full_is_the_default_bit_for_bit(net):
    samples = net[5]
    lost = lost_every(4)
    a = run_group(group_of(net), T, samples, lost)
    b = run_group(group_of(net, diffuse="full"), T, samples, lost)
    c = run_group(group_of(net, diffuse=True), T, samples, lost)
    for u, v, w in zip(a[:3] + (a[4],), b[:3] + (b[4],), c[:3] + (c[4],)):
        np.testing.assert_array_equal(u, v)
        np.testing.assert_array_equal(u, w)


def test_none_equals_each_node_filtering_alone(net):
    """diffuse = "none": no message is sent, and every node's estimate equals the same node's subspace filter
    run alone on a network of one (no neighbours at all)."""
    model, sensors, nodes, x0, P0, samples = net
    g = group_of(net, diffuse="none")
    assert g.rounds == 0
    x, P, div, _, scalars = run_group(g, T, samples, lost_every(4))
    assert (scalars == 0).all()
    for i, c in enumerate(nodes):
        alone = type(c)(node=c.node, neighbours=(c.node,), weights={c.node: 1.0}, sensors=c.sensors)
        one = build_group(
            "subspace",
            nodes=[alone],
            model=model,
            sensors=sensors,
            x0={c.node: x0[c.node], 0: x0[0]},
            P0={c.node: P0[c.node], 0: P0[0]},
            options={"diagnostics": False},
        )
        xa, Pa, _, _, _ = run_group(one, T, samples, lost_every(4))
        np.testing.assert_array_equal(x[:, :, i], xa[:, :, 0], err_msg=f"node {c.node}")
        np.testing.assert_array_equal(P[:, :, i], Pa[:, :, 0], err_msg=f"node {c.node}")
    # control: with diffusion the estimates differ (the comparison above can fail)
    xf = run_group(group_of(net), T, samples, lost_every(4))[0]
    assert np.abs(xf - x).max() > 1e-3


def test_none_node_blocks_send_nothing(net):
    model, sensors, nodes, x0, P0, samples = net
    blocks = build_estimator(
        "subspace",
        nodes=nodes,
        model=model,
        sensors=sensors,
        x0=x0,
        P0=P0,
        options={"diffuse": False, "diagnostics": False},
    )
    h = run(blocks, T, samples)
    assert all((h.scalars[b.node] == 0).all() for b in blocks)
    x = run_group(group_of(net, diffuse="none"), T, samples, lost_every(4))[0]
    for i, b in enumerate(blocks):
        np.testing.assert_array_equal(h.x[b.node], x[:, :, i])


def test_common_projector_is_the_intersection():
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    Ua, Ub = Q[:, [0, 1, 2, 3]], Q[:, [2, 3, 4]]  # common: span of columns 2, 3
    P = common_projector(Ua, Ub)
    np.testing.assert_allclose(P, Q[:, 2:4] @ Q[:, 2:4].T, atol=1e-12)
    np.testing.assert_allclose(common_projector(Ub, Ua), P, atol=1e-12)
    assert np.abs(common_projector(Q[:, :2], Q[:, 2:5])).max() == 0.0  # no common direction
    np.testing.assert_allclose(common_projector(Ua, Ua), Ua @ Ua.T, atol=1e-12)
    # a rotated basis of the same subspace gives the same projector
    R, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    np.testing.assert_allclose(common_projector(Ua @ R, Ub), P, atol=1e-12)


def test_common_changes_only_commonly_observable_coordinates(net):
    """One fusion of "common" moves node l's estimate only inside the sum of the subspaces S_jl =
    span U_l ∩ span U_j of its neighbours, never its unobservable coordinates W_l^T x, and it uses only the
    neighbours' filtered coordinates (changing a neighbour's unobservable block changes nothing)."""
    samples = net[5]
    g = group_of(net, diffuse="common")
    assert sorted(g.ranks.tolist()) == [3, 4, 4, 5]
    g.update(0, samples(0))
    ids, valid = g.neighbour_table()
    K, L = ids.shape[1], g.L
    before = g.estimate()[0].copy()
    g.exchange(0, 0, np.ones((K, B, L), dtype=bool))
    after = g.estimate()[0]
    moved = False
    for l in range(L):
        d = after[:, l] - before[:, l]
        W = g.decompositions[l].W
        assert np.abs(d @ W).max() < 1e-12, l
        S = sum(g.common[k, l] for k in range(1, K) if valid[l, k])
        # d lies in the range of the summed pair projectors
        Ur, s, _ = np.linalg.svd(S)
        span = Ur[:, s > 1e-9]
        np.testing.assert_allclose(d - (d @ span) @ span.T, 0.0, atol=1e-12)
        moved |= np.abs(d).max() > 1e-3
    assert moved
    # full diffusion does change unobservable coordinates (the control)
    f = group_of(net)
    f.update(0, samples(0))
    b0 = f.estimate()[0].copy()
    f.exchange(0, 0, np.ones((K, B, L), dtype=bool))
    assert (
        max(
            np.abs((f.estimate()[0][:, l] - b0[:, l]) @ f.decompositions[l].W).max()
            for l in range(L)
            if f.decompositions[l].W.shape[1]
        )
        > 1e-3
    )


def test_common_ignores_the_neighbours_unobservable_blocks(net):
    samples = net[5]
    outs = []
    for shift in (0.0, 50.0):
        g = group_of(net, diffuse="common")
        g.update(0, samples(0))
        if shift:
            x = g._x.copy()
            for l in range(g.L):
                W = g.decompositions[l].W
                x[:, l] += shift * W.sum(axis=1)  # move only each node's own unobservable coordinates
            g._x = x
        own_uo = [g._x[:, l] @ g.decompositions[l].W for l in range(g.L)]
        ids, _ = g.neighbour_table()
        g.exchange(0, 0, np.ones((ids.shape[1], B, g.L), dtype=bool))
        outs.append([g.estimate()[0][:, l] @ g.decompositions[l].U for l in range(g.L)])
        for l in range(g.L):
            np.testing.assert_allclose(g.estimate()[0][:, l] @ g.decompositions[l].W, own_uo[l], atol=1e-12)
    for l in range(len(outs[0])):
        np.testing.assert_allclose(outs[0][l], outs[1][l], atol=1e-9)


def test_common_runs_and_differs_from_full(net):
    samples = net[5]
    xc, _, dvc, _, sc = run_group(group_of(net, diffuse="common"), T, samples, lost_every(4))
    xf = run_group(group_of(net), T, samples, lost_every(4))[0]
    assert np.isfinite(xc).all() and not dvc.any()
    assert (sc == 6).all()
    assert np.abs(xc - xf).max() > 1e-3


def test_common_needs_the_whole_network(net):
    model, sensors, nodes, x0, P0, _ = net
    with pytest.raises(BlockError, match="diffuse.*common.*build_group"):
        build_estimator(
            "subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"diffuse": "common"}
        )


@pytest.mark.parametrize("bad", ["partial", "Full", 1, None])
def test_bad_values_are_clear_errors(net, bad):
    model, sensors, nodes, x0, P0, _ = net
    with pytest.raises((ParamError, BlockError), match="diffuse"):
        build_group("subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"diffuse": bad})
    with pytest.raises(BlockError, match="'full', 'none', 'common'"):
        diffuse_mode(bad)


def test_scenario_validator_names_the_key():
    from dcukf.cosim.errors import ScenarioError
    from dcukf.cosim.run.resolve import load_scenario, parse_scenario

    text = load_scenario("power_grid_14").text
    old = 'name = "subspace"\nkind = "subspace"\n'
    assert old in text
    with pytest.raises(ScenarioError, match=r"options\.diffuse.*valid"):
        parse_scenario(text.replace(old, old + 'options = { diffuse = "some" }\n'))

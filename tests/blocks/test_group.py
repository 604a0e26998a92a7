"""A node stepped alone through its ports and the same node inside its estimator's vectorized group give
identical numbers (rtol = atol = 0): every kind, on the multi-rate three-inertia network (linear sensors of
different output dimensions) and on the WAC network (a nonlinear sensor per node), with lost messages."""

from __future__ import annotations

import numpy as np
import pytest

from blocks_test_driver import measurements, run, run_group, simulate
from blocks_test_networks import priors, three_inertia, wac
from dcukf.blocks.estimators import BlocksGroup, NodeGroup, build_estimator, build_group

KINDS = [
    ("isolated", {}),
    ("state_diffusion", {}),
    ("state_diffusion", {"fusion_weights": "ci"}),
    ("subspace", {}),
    ("info_diffusion", {"mean": "information"}),
    ("info_diffusion", {"mean": "diffusion"}),
    ("hinf", {"theta": 30.0}),
    ("wac_ukf", {"rounds": 3}),
    ("centralized", {}),
    ("info_diffusion", {"diagnostics": False}),
    # fusion-weight rules (blocks.fusion): the optimized CI is solved per receiver and run
    ("state_diffusion", {"fusion_weights": "ci_det"}),
    ("info_diffusion", {"fusion_weights": "ci_trace"}),
    ("info_diffusion", {"fusion_weights": "inverse_trace"}),
    ("hinf", {"theta": 30.0, "fusion_weights": "ci_trace"}),
    ("subspace", {"fusion_weights": "innovation"}),
    ("wac_ukf", {"rounds": 2, "fusion_weights": "innovation", "fusion_params": {"window": 3}}),
]


@pytest.fixture(autouse=True)
def numpy_kernel(monkeypatch):
    """The exact identity of a node alone and in its group is a property of the numpy reference groups (the
    compiled kernels are compared with them in test_compiled_kernel.py)."""
    monkeypatch.setenv("DCUKF_KERNEL", "numpy")


def lost_every(seed: int):
    """A loss pattern (tick, round, sender, receiver) -> (B,) bool, about one message in four lost."""

    def lost(tick, round, sender, receiver, B=3):
        g = np.random.default_rng([seed, tick, round, sender, receiver])
        return g.random(B) < 0.25

    return lost


def networks():
    model, sensors, nodes, _ = three_inertia()
    rng = np.random.default_rng(3)
    B, T = 3, 16
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s3": 2, "s2": 3, "s4": 3}, rng)
    yield "three_inertia", model, sensors, nodes, priors(nodes, np.zeros(6), np.eye(6), B), samples, T
    model, sensors, nodes, pri = wac()
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.5], (B, 1)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"h1": 1, "h2": 2, "h3": 1, "h4": 3}, rng)
    x0 = {l: np.tile(np.asarray(v, dtype=float), (B, 1)) for l, v in pri.items()}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    yield "wac", model, sensors, nodes, (x0, P0), samples, T


NETS = list(networks())


@pytest.mark.parametrize("net", NETS, ids=[n[0] for n in NETS])
@pytest.mark.parametrize(
    "kind,opts", KINDS, ids=[k + "-" + ",".join(f"{a}={b}" for a, b in o.items()) for k, o in KINDS]
)
def test_node_alone_equals_node_in_group(net, kind, opts):
    name, model, sensors, nodes, (x0, P0), samples, T = net
    if kind == "subspace" and name == "wac":
        opts = {**opts, "linearize_at": [0.0, 0.0]}
    lost = lost_every(11)
    blocks = build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    h = run(blocks, T, samples, lost=lambda n, r, j, l: lost(n, r, j, l))
    group = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    assert isinstance(group, NodeGroup) and not isinstance(group, BlocksGroup)
    assert group.nodes == tuple(b.node for b in blocks)
    x, P, div, diag, scalars = run_group(group, T, samples, lost)
    for i, b in enumerate(blocks):
        np.testing.assert_array_equal(x[:, :, i], h.x[b.node], err_msg=f"{kind} node {b.node}: x")
        np.testing.assert_array_equal(P[:, :, i], h.P[b.node], err_msg=f"{kind} node {b.node}: P")
        np.testing.assert_array_equal(div[:, :, i], h.diverged[b.node])
        np.testing.assert_array_equal(scalars[:, i], h.scalars[b.node])
        for t in range(T):
            alone, inside = h.diag[b.node][t], diag[t][i]
            assert sorted(alone) == sorted(inside), (kind, b.node, t)
            for key in alone:
                np.testing.assert_array_equal(inside[key], alone[key], err_msg=f"{kind} node {b.node} tick {t}: {key}")
    assert np.isfinite(x).all() and not div.any()
    # the comparison can fail: the estimates move with the measurements
    assert not np.allclose(x[-1], x[0])


def test_group_update_skips_nodes_without_a_sample():
    """At a tick where only some nodes sample, the others keep their prediction: no update diagnostics, and
    the same x and P as an isolated node fed no measurement."""
    model, sensors, nodes, _ = three_inertia()
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), 2)
    group = build_group("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    y = {"s1": np.full((2, 1), 0.3), "s4": np.full((2, 2), -0.1)}  # nodes 1 and 4 sample, 2 and 3 do not
    group.update(0, y)
    x, P, _ = group.estimate()
    d = group.diagnostics()
    assert "innovation" in d[0] and "innovation" in d[3] and "innovation" not in d[1] and "innovation" not in d[2]
    assert d[3]["H"].shape == (2, 2, 6) and d[0]["H"].shape == (2, 1, 6)
    np.testing.assert_array_equal(x[:, 1:3], 0.0)
    np.testing.assert_array_equal(P[:, 1:3], np.broadcast_to(np.eye(6), (2, 2, 6, 6)))
    assert not np.allclose(x[:, 0], 0.0) and not np.allclose(x[:, 3], 0.0)


def test_blocks_group_adapter_runs_node_by_node_kinds():
    """A kind that declares no group of its own (written node by node) is built as its node blocks behind
    BlocksGroup, with the same numbers as the blocks driven one by one."""
    from dcukf.blocks.estimators import FilterNode, register_estimator, unregister_estimator

    class Shy(FilterNode):
        """Updates only every other tick (a node-by-node override of update)."""

        def update(self, tick, samples):
            if tick % 2 == 0:
                super().update(tick, samples)

    register_estimator("shy_test", fuses=False)(Shy)
    try:
        model, sensors, nodes, _ = three_inertia()
        rng = np.random.default_rng(1)
        truth = simulate(lambda x: model.propagate(x), rng.standard_normal((2, 6)), 6, model.Q, rng)
        samples = measurements(truth, sensors, {}, rng)
        x0, P0 = priors(nodes, np.zeros(6), np.eye(6), 2)
        group = build_group("shy_test", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
        assert isinstance(group, BlocksGroup)
        x, P, _, diag, _ = run_group(group, 6, samples, lambda *a: np.zeros(2, dtype=bool))
        h = run(build_estimator("shy_test", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0), 6, samples)
        for i, c in enumerate(nodes):
            np.testing.assert_array_equal(x[:, :, i], h.x[c.node])
            np.testing.assert_array_equal(P[:, :, i], h.P[c.node])
        assert all("innovation" in d for d in diag[2]) and not any("innovation" in d for d in diag[1])
    finally:
        unregister_estimator("shy_test")


@pytest.mark.parametrize(
    "kind,opts",
    [
        ("info_diffusion", {}),
        ("hinf", {"theta": 30.0}),
        ("wac_ukf", {"rounds": 2}),
        ("state_diffusion", {"fusion_weights": "ci"}),
        ("subspace", {}),
    ],
)
def test_python_work_per_tick_does_not_grow_with_the_network(kind, opts):
    """No Python loop over nodes in the tick path: a ring of 10 nodes and a ring of 400 nodes (same
    neighbourhood size, one linear sensor per node, half of them sampling every other tick) make exactly the
    same number of Python function calls per tick (cProfile)."""
    import cProfile
    import pstats

    from dcukf.blocks.ports import NodeConfig, SampleFrame, SensorLayout
    from dcukf.blocks.sensors import SensorModel
    from dcukf.plants.three_inertia.twin import matrices

    model, _, _, _ = three_inertia()
    _, _, C = matrices()

    def calls(N: int) -> list[int]:
        ids = list(range(1, N + 1))
        sensors = {f"s{v}": SensorModel.linear(f"s{v}", C[v % 5][None], [[4e-4]]) for v in ids}
        nodes = [NodeConfig(v, (v, ids[(i - 1) % N], ids[(i + 1) % N]), {}, (f"s{v}",)) for i, v in enumerate(ids)]
        x0, P0 = priors(nodes, np.zeros(6), np.eye(6), 2)
        group = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
        lay = SensorLayout(list(sensors), [1] * N)
        Y = np.random.default_rng(0).standard_normal((2, N)) * 0.1
        ids_t, _ = group.neighbour_table()
        d = np.ones((ids_t.shape[1], 2, N), dtype=bool)
        out = []
        for n in range(6):
            smp = np.ones(N, dtype=bool) if n % 2 == 0 else np.arange(N) % 2 == 0
            pr = cProfile.Profile()
            pr.enable()
            if n > 0:
                group.predict(n, None)
            group.update(n, SampleFrame(lay, Y, smp))
            for r in range(group.rounds):
                group.exchange(n, r, d)
            group.estimate()
            group.diagnostics()
            pr.disable()
            out.append(sum(v[1] for v in pstats.Stats(pr).stats.values()))
        return out

    small, large = calls(10), calls(400)
    assert small[1:] == large[1:], (small, large)


def mixed_network():
    """Three-inertia nodes where node 4 has two sensors of different periods (s4 every 3rd tick, s5 every
    2nd), node 2 also a nonlinear sensor (every 4th tick), and a fifth node without any sensor."""
    from dcukf.blocks.ports import NodeConfig
    from dcukf.blocks.sensors import SensorModel

    model, sensors, nodes, _ = three_inertia()
    sensors = dict(sensors)
    sensors["s5"] = SensorModel.linear("s5", [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]], [[4e-4]])
    sensors["q2"] = SensorModel("q2", lambda x: np.sin(x[..., 1:2]) + 0.1 * x[..., 0:1] ** 2, np.array([[1e-3]]))
    own = {1: ("s1",), 2: ("s2", "q2"), 3: ("s3",), 4: ("s4", "s5"), 5: ()}
    edges = ((1, 2), (1, 3), (2, 3), (3, 4), (4, 5))
    nb = {l: {l} for l in own}
    for a, b in edges:
        nb[a].add(b)
        nb[b].add(a)
    nodes = [NodeConfig(l, tuple(sorted(nb[l])), {}, own[l]) for l in own]
    return model, sensors, nodes


@pytest.mark.parametrize(
    "kind,opts",
    [
        ("isolated", {}),
        ("info_diffusion", {}),
        ("hinf", {"theta": 30.0}),
        ("state_diffusion", {"fusion_weights": "ci"}),
        ("wac_ukf", {"rounds": 2}),
        ("subspace", {}),
        ("centralized", {}),
    ],
)
def test_partial_sampling_and_mixed_sensors_alone_equals_group(kind, opts):
    """A node whose sensors sample at different ticks (so its stacked update changes from tick to tick), a
    nonlinear sensor next to linear ones, a node without a sensor: still the same numbers alone and grouped."""
    model, sensors, nodes = mixed_network()
    rng = np.random.default_rng(5)
    B, T = 2, 13
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s3": 2, "s2": 3, "s4": 3, "s5": 2, "q2": 4}, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    lost = lost_every(3)
    blocks = build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    h = run(blocks, T, samples, lost=lambda n, r, j, l: lost(n, r, j, l, B=B))
    group = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    x, P, div, diag, scalars = run_group(group, T, samples, lambda n, r, j, l: lost(n, r, j, l, B=B))
    for i, b in enumerate(blocks):
        np.testing.assert_array_equal(x[:, :, i], h.x[b.node], err_msg=f"{kind} node {b.node}")
        np.testing.assert_array_equal(P[:, :, i], h.P[b.node], err_msg=f"{kind} node {b.node}")
        np.testing.assert_array_equal(scalars[:, i], h.scalars[b.node])
        for t in range(T):
            for key, v in h.diag[b.node][t].items():
                np.testing.assert_array_equal(diag[t][i][key], v, err_msg=f"{kind} node {b.node} tick {t} {key}")
    if kind != "centralized":  # node 4 stacks s4 (p = 2) and s5 at ticks 0 and 6, s5 alone at 2, 4, s4 alone at 3
        i4 = [b.node for b in blocks].index(4)
        got = [diag[t][i4]["innovation"].shape[-1] if "innovation" in diag[t][i4] else 0 for t in range(7)]
        assert got == [3, 0, 1, 2, 1, 0, 3], got


@pytest.mark.parametrize(
    "kind,opts", [("info_diffusion", {}), ("hinf", {"theta": 30.0}), ("wac_ukf", {"rounds": 2}), ("isolated", {})]
)
def test_run_chunks_equal_one_group(kind, opts):
    """A batch split over its runs (RunChunks) gives the numbers of one group, failures at the right runs."""
    from dcukf.blocks.estimators import RunChunks

    model, sensors, nodes = mixed_network()
    rng = np.random.default_rng(2)
    B, T = 5, 8
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s2": 3, "s5": 2, "q2": 4}, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    one = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts)
    split = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=opts, chunk=10)
    assert isinstance(split, RunChunks) and [b - a for a, b in split.bounds] == [2, 2, 1]
    lost = lost_every(9)
    a = run_group(one, T, samples, lambda n, r, j, l: lost(n, r, j, l, B=B))
    b = run_group(split, T, samples, lambda n, r, j, l: lost(n, r, j, l, B=B))
    for u, v in zip(a[:3], b[:3]):
        np.testing.assert_array_equal(u, v)
    np.testing.assert_array_equal(a[4], b[4])
    for t in range(T):
        for i in range(len(nodes)):
            assert sorted(a[3][t][i]) == sorted(b[3][t][i])
            for key in a[3][t][i]:
                np.testing.assert_array_equal(a[3][t][i][key], b[3][t][i][key])

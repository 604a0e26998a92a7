"""Time-varying graphs: topology schedule, Bernoulli and Markov edge switching, node membership, the combination
weights recomputed on the edges that are up, the scenario keys and their errors, the check report."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from dcukf.blocks import weights as bw
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.cosim.campaign import accuracy
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.topology import Topology, TopologyState
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.streams import SOURCE_TOPOLOGY, run_streams
from dcukf.cosim.run.resolve import parse_scenario
from dcukf.cosim.run.wiring import topology_for

EDGES = [[1, 2], [1, 3], [2, 3], [3, 4]]
BASE = resources.files("dcukf.scenarios").joinpath("wac_single_rate.toml").read_text()


def scenario_text(extra: str, *, network: str = "", estimators: str | None = None) -> str:
    """wac_single_rate with ``extra`` TOML after its [network] table (``network``: more [network] keys)."""
    text = BASE.replace('links = { model = "ideal" }', 'links = { model = "ideal" }\n' + network + "\n" + extra)
    if estimators is not None:
        text = text[: text.index("[[estimators]]")] + estimators + "\n" + text[text.index("[metrics]") :]
    return text


def load(extra: str, **kw):
    return parse_scenario(scenario_text(extra, **kw))


SCHEDULE = """
[network.topology]
model = "schedule"
[[network.topology.schedule]]
start = 0.0
edges = [[1, 2], [1, 3], [2, 3], [3, 4]]
[[network.topology.schedule]]
start = 0.25
edges = [[1, 2]]
[[network.topology.schedule]]
start = 0.7
edges = [[2, 3], [3, 4]]
"""


def graph() -> Graph:
    return Graph.from_edges([1, 2, 3, 4], EDGES)


def states(topo: Topology, runs) -> TopologyState:
    return topo.start([run_streams(7, k, SOURCE_TOPOLOGY) for k in runs])


# ------------------------------------------------------------------------------------------------ weights
def _random_case(seed: int, B: int = 5):
    """A neighbour table of the 4-node graph (own slot first, padded) with random up masks (K, B, L)."""
    g = graph()
    nodes = list(g.nodes)
    nb = [g.neighbours(v) for v in nodes]
    K = max(len(t) for t in nb)
    pos = np.zeros((4, K), dtype=np.int64)
    valid = np.zeros((4, K), dtype=bool)
    for l, v in enumerate(nodes):
        t = (v,) + tuple(j for j in nb[l] if j != v)
        for k, j in enumerate(t):
            pos[l, k], valid[l, k] = nodes.index(j), True
    edge_up = np.random.default_rng(seed).random((len(g.edges), B)) < 0.5
    up = np.zeros((K, B, 4), dtype=bool)
    for l in range(4):
        for k in range(1, K):
            if valid[l, k]:
                e = g.edges.index(tuple(sorted((nodes[l], nodes[pos[l, k]]))))
                up[k, :, l] = edge_up[e]
    return g, pos, valid, up, edge_up


@pytest.mark.parametrize("rule", ["metropolis", "uniform"])
@pytest.mark.parametrize("seed", range(6))
def test_current_weights_are_column_stochastic_and_zero_off_the_current_graph(rule, seed):
    g, pos, valid, up, edge_up = _random_case(seed)
    W = bw.current_weights(rule, up, pos)
    assert W.shape == up.shape
    np.testing.assert_allclose(W.sum(axis=0), 1.0, rtol=0, atol=1e-15)
    assert (W >= 0).all()
    off = ~up.copy()
    off[0] = False  # the own slot always carries weight
    assert (W[off] == 0).all()
    # each run's column equals the static rule on that run's graph
    for b in range(up.shape[1]):
        gb = Graph(g.nodes, tuple(e for e, u in zip(g.edges, edge_up[:, b]) if u))
        neigh = {v: gb.neighbours(v) for v in gb.nodes}
        ref = bw.metropolis(neigh) if rule == "metropolis" else bw.uniform(neigh)
        for l, v in enumerate(g.nodes):
            for k in range(W.shape[0]):
                if valid[l, k]:
                    j = g.nodes[pos[l, k]]
                    assert W[k, b, l] == pytest.approx(ref[v].get(j, 0.0), abs=1e-15)


def test_current_weights_on_the_full_graph_equal_the_nominal_ones_exactly():
    g, pos, valid, up, _ = _random_case(0)
    full = np.broadcast_to(valid.T[:, None, :], up.shape)
    W = bw.current_weights("metropolis", full, pos)
    nominal = bw.metropolis({v: g.neighbours(v) for v in g.nodes})
    for l, v in enumerate(g.nodes):
        for k in range(W.shape[0]):
            if valid[l, k]:
                assert (W[k, :, l] == nominal[v][g.nodes[pos[l, k]]]).all()


def test_a_matrix_rule_cannot_be_recomputed():
    _, pos, _, up, _ = _random_case(0)
    with pytest.raises(BlockError, match="cannot be recomputed"):
        bw.current_weights("matrix", up, pos)


# --------------------------------------------------------------------------------------------- edge models
def test_schedule_switches_at_the_exact_ticks():
    sc = load(SCHEDULE)
    topo = topology_for(sc)
    assert [t for t, _ in topo.schedule] == [0, 3, 7]  # 0.25 s -> tick 3 (first n with 0.1 n >= 0.25), 0.7 s -> 7
    st = states(topo, [0, 1])
    g = sc.network.graph
    expect = {0: set(g.edges), 2: set(g.edges), 3: {(1, 2)}, 6: {(1, 2)}, 7: {(2, 3), (3, 4)}, 30: {(2, 3), (3, 4)}}
    for tick in range(31):
        up = st.edges_up(tick)
        if tick in expect:
            assert {e for e, u in zip(g.edges, up[:, 0]) if u} == expect[tick], tick
        assert (up[:, 0] == up[:, 1]).all()


def test_bernoulli_switching_is_per_run_and_has_the_right_up_rate():
    topo = Topology(graph(), "bernoulli", p=0.7)
    T = 4000
    big = states(topo, range(6))
    alone = states(topo, [4])
    a = np.stack([big.edges_up(t) for t in range(T)])  # (T, E, B)
    b = np.stack([alone.edges_up(t) for t in range(T)])
    np.testing.assert_array_equal(a[:, :, 4], b[:, :, 0])
    rate = a.mean()
    assert abs(rate - 0.7) < 4 * np.sqrt(0.7 * 0.3 / a.size)
    assert not np.array_equal(a[:, :, 0], a[:, :, 1])  # runs draw independently


def test_markov_switching_starts_up_is_per_run_and_has_the_stationary_up_rate():
    p_fail, p_repair = 0.1, 0.3
    topo = Topology(graph(), "markov", p_fail=p_fail, p_repair=p_repair)
    T = 6000
    big = states(topo, range(5))
    alone = states(topo, [2])
    a = np.stack([big.edges_up(t) for t in range(T)])
    b = np.stack([alone.edges_up(t) for t in range(T)])
    assert a[0].all()
    np.testing.assert_array_equal(a[:, :, 2], b[:, :, 0])
    stationary = p_repair / (p_fail + p_repair)
    assert abs(a[200:].mean() - stationary) < 0.03
    # transitions: an up edge stays up with probability 1 - p_fail
    prev, nxt = a[:-1], a[1:]
    assert abs(nxt[prev].mean() - (1 - p_fail)) < 0.02
    assert abs(nxt[~prev].mean() - p_repair) < 0.03


def test_membership_takes_an_absent_nodes_edges_down():
    topo = Topology(graph(), "static", presence=((4, 5, 9),))
    st = states(topo, [0])
    g = topo.graph
    e34 = g.edges.index((3, 4))
    for tick in range(12):
        up = st.edges_up(tick)[:, 0]
        assert up[e34] == (5 <= tick < 9)
        assert np.delete(up, e34).all()
    assert topo.joining(5) == [4] and topo.joining(4) == []


# ---------------------------------------------------------------------------------------------- in the loop
def _spy_weights(monkeypatch):
    seen = []
    orig = NodeGroup.set_current_weights

    def spy(self, W):
        seen.append((self.kind, None if W is None else np.array(W), self.nbr_ids.copy(), self.nbr_valid.copy()))
        return orig(self, W)

    monkeypatch.setattr(NodeGroup, "set_current_weights", spy)
    return seen


def test_run_weights_follow_the_edges_that_are_up_every_tick_and_run(monkeypatch, tmp_path):
    sc = load('[network.topology]\nmodel = "bernoulli"\np = 0.6\n').with_overrides(runs=3, duration="2.5")
    setup = assemble(sc)
    seen = _spy_weights(monkeypatch)
    try:
        res = run_batch(setup, [0, 1, 2], log_dir=tmp_path, log_level="estimates")
    finally:
        setup.close()
    assert seen
    from dcukf import logs

    kinds = [e.kind for e in sc.estimators if e.kind not in ("isolated", "centralized")]
    assert len(seen) == sc.grid.ticks * len(kinds)  # every fusing estimator, every tick
    name = "state_diffusion"
    data = [logs.read(p) for p in res.logs]
    ups = [d.get(f"/estimators/{name}/network", "up") for d in data]  # (T, n_links) per run
    links = [tuple(x) for x in data[0].get(f"/estimators/{name}/network", "links")[0]]
    sd = [s for s in seen if s[0] == "state_diffusion"]
    assert len(sd) == sc.grid.ticks
    for tick, (_, W, ids, valid) in enumerate(sd):
        np.testing.assert_allclose(W.sum(axis=0), 1.0, rtol=0, atol=1e-15)
        for b in range(3):
            for l in range(ids.shape[0]):
                for k in range(1, ids.shape[1]):
                    if not valid[l, k] or ids[l, k] == ids[l, 0]:
                        assert W[k, b, l] == 0
                        continue
                    link = links.index((int(ids[l, k]), int(ids[l, 0])))
                    if not ups[b][tick, link]:
                        assert W[k, b, l] == 0, (tick, b, l, k)
                    else:
                        assert W[k, b, l] > 0
    # the edges really switch, the up-rate is near p, and both directions of an edge agree
    allup = np.concatenate([u for u in ups])
    assert 0.45 < allup.mean() < 0.75
    rev = [links.index((r, s)) for s, r in links]
    np.testing.assert_array_equal(allup, allup[:, rev])


def test_run_with_switching_is_the_same_whatever_the_batch():
    sc = load('[network.topology]\nmodel = "markov"\np_fail = 0.2\np_repair = 0.4\n').with_overrides(
        runs=3, duration="2.5"
    )
    setup = assemble(sc)
    try:
        together = run_batch(setup, [0, 1, 2], log_level="none")
        alone = run_batch(setup, [2], log_level="none")
    finally:
        setup.close()
    for name in together.estimates:
        np.testing.assert_array_equal(together.estimates[name]["x"][2], alone.estimates[name]["x"][0])


def test_static_model_and_bernoulli_p1_reproduce_the_static_graph_bit_for_bit():
    runs = [0, 1]
    plain = assemble(load("").with_overrides(runs=2, duration="2.5"))
    static = assemble(load('[network.topology]\nmodel = "static"\n').with_overrides(runs=2, duration="2.5"))
    always = assemble(load('[network.topology]\nmodel = "bernoulli"\np = 1.0\n').with_overrides(runs=2, duration="2.5"))
    try:
        a, b, c = (run_batch(s, runs, log_level="none") for s in (plain, static, always))
    finally:
        for s in (plain, static, always):
            s.close()
    assert static.network.topology is None and always.network.topology is not None
    for name in a.estimates:
        np.testing.assert_array_equal(a.estimates[name]["x"], b.estimates[name]["x"])
        np.testing.assert_array_equal(a.estimates[name]["x"], c.estimates[name]["x"])
        np.testing.assert_array_equal(a.estimates[name]["P"], c.estimates[name]["P"])


def test_a_joining_node_restarts_from_its_prior_and_an_absent_node_counts_nowhere(monkeypatch):
    # node 4 samples every 0.2 s (even ticks) and joins at 1.1 s = tick 11: no sample at its join tick, so the
    # isolated filter's estimate there is exactly its [estimate] prior
    text = scenario_text("[[network.membership]]\nnode = 4\njoin = 1.1\nleave = 2.0\n")
    text = text.replace(
        'outputs = ["h4"]       # x2\nstd = 0.4\nperiod = 0.1', 'outputs = ["h4"]       # x2\nstd = 0.4\nperiod = 0.2'
    )
    sc = parse_scenario(text).with_overrides(runs=2, duration="2.5")
    seen = _spy_weights(monkeypatch)
    setup = assemble(sc)
    try:
        res = run_batch(setup, [0, 1], log_level="none")
    finally:
        setup.close()
    prior = sc.estimates[4]
    for name in ("isolated",):
        x = res.estimates[name]["x"][:, 11, 3]
        P = res.estimates[name]["P"][:, 11, 3]
        np.testing.assert_array_equal(x, np.broadcast_to(prior.mean, x.shape))
        np.testing.assert_array_equal(P, np.broadcast_to(prior.cov, P.shape))
        assert not np.array_equal(res.estimates[name]["x"][:, 10, 3], x)
    pres = res.present["state_diffusion"]
    assert pres[:, :3].all() and pres[:, 3].tolist() == [11 <= t < 20 for t in range(sc.grid.ticks)]
    # while node 4 is absent nobody gives it weight (it neither sends nor receives): node 3's slot of node 4
    sd = [s for s in seen if s[0] == "state_diffusion"]
    for tick, (_, W, ids, valid) in enumerate(sd):
        l3 = 2
        k4 = list(ids[l3]).index(4)
        own4 = W[1:, :, 3]
        if pres[tick, 3]:
            assert (W[k4, :, l3] > 0).all()
        else:
            assert (W[k4, :, l3] == 0).all() and (own4 == 0).all(), tick
    # metrics: the RMSE averages over the members only
    from dcukf.cosim.campaign.reductions import reduce_batch

    red = reduce_batch(sc, res)
    err = res.estimates["isolated"]["x"] - res.x_true[:, :, None, :]
    sq = (err**2).sum(-1)
    expect = np.sqrt(np.where(pres[None], sq, 0).sum(-1) / pres.sum(-1))
    np.testing.assert_allclose(red["isolated"]["rmse"], expect, rtol=1e-12)


def test_member_rmse_ignores_absent_nodes():
    err = np.zeros((1, 2, 2, 1))
    err[0, :, 0, 0] = 3.0
    err[0, :, 1, 0] = 1e9  # garbage at an absent node
    present = np.array([[True, False], [True, True]])
    r = accuracy.member_rmse(err, present)
    assert r[0, 0] == 3.0 and r[0, 1] == pytest.approx(np.sqrt((9 + 1e18) / 2))


# ----------------------------------------------------------------------------------------- scenario errors
def _entry(start, edges):
    return f"[[network.topology.schedule]]\nstart = {start}\nedges = {edges}\n"


@pytest.mark.parametrize(
    "extra, key, match",
    [
        (
            '[network.topology]\nmodel = "schedule"\n' + _entry(0.0, [[1, 9]]),
            "network.topology.schedule[0].edges[0]",
            r"node 9 in edge \[1, 9\] is not in the graph; valid nodes: \[1, 2, 3, 4\]",
        ),
        (
            '[network.topology]\nmodel = "schedule"\n' + _entry(0.0, [[1, 4]]),
            "network.topology.schedule[0].edges[0]",
            r"\[1, 4\] is not an edge of the network graph",
        ),
        (
            '[network.topology]\nmodel = "schedule"\n'
            + _entry(0.0, [[1, 2]])
            + _entry(2.0, [[1, 3]])
            + _entry(1.0, [[1, 2]]),
            "network.topology.schedule[2].start",
            r"strictly increasing: 1.0 s is not after the previous entry's 2.0 s",
        ),
        (
            '[network.topology]\nmodel = "schedule"\n' + _entry(0.5, [[1, 2]]),
            "network.topology.schedule[0].start",
            "must start at 0",
        ),
        (
            '[network.topology]\nmodel = "schedule"\n'
            + _entry(0.0, [[1, 2]])
            + _entry(0.21, [[1, 3]])
            + _entry(0.25, [[1, 2]]),
            "network.topology.schedule[2].start",
            "same tick",
        ),
        (
            '[network.topology]\nmodel = "schedule"\n' + _entry(0.0, [[1, 2], [2, 1]]),
            "network.topology.schedule[0].edges[1]",
            "listed twice",
        ),
        (
            '[network.topology]\nmodel = "bernoulli"\np = 1.5\n',
            "network.topology.p",
            r"1.5 is not a probability: valid values are numbers in \[0, 1\]",
        ),
        ('[network.topology]\nmodel = "bernoulli"\np = -0.1\n', "network.topology.p", "not a probability"),
        (
            '[network.topology]\nmodel = "markov"\np_fail = 0.1\np_repair = 2\n',
            "network.topology.p_repair",
            "not a probability",
        ),
        ('[network.topology]\nmodel = "markov"\np_fail = 0.1\n', "network.topology.p_repair", "needs 'p_repair'"),
        ('[network.topology]\nmodel = "bernoulli"\n', "network.topology.p", "needs 'p'"),
        (
            '[network.topology]\nmodel = "bernoulli"\np = 0.5\np_fail = 0.1\n',
            "network.topology.p_fail",
            "belongs to topology model 'markov'",
        ),
        (
            '[network.topology]\nmodel = "flaky"\n',
            "network.topology.model",
            "valid: static, schedule, bernoulli, markov",
        ),
        ('[network.topology]\nmodel = "bernoulli"\nprob = 0.5\n', "network.topology.prob", "unknown key 'prob'"),
        (
            "[[network.membership]]\nnode = 3\njoin = 5.0\nleave = 2.0\n",
            "network.membership[0].leave",
            r"leave = 2.0 s must be after join = 5.0 s",
        ),
        (
            "[[network.membership]]\nnode = 3\njoin = 5.01\nleave = 5.05\n",
            "network.membership[0].leave",
            "never be a member",
        ),
        (
            "[[network.membership]]\nnode = 7\njoin = 1.0\n",
            "network.membership[0].node",
            r"node 7 is not in the graph; valid nodes: \[1, 2, 3, 4\]",
        ),
        ("[[network.membership]]\nnode = 3\n", "network.membership[0]", "join = <time> and/or leave"),
        (
            "[[network.membership]]\nnode = 3\njoin = 1.0\n[[network.membership]]\nnode = 3\nleave = 5.0\n",
            "network.membership[1].node",
            "has a membership entry already",
        ),
        ("[[network.membership]]\nnode = 3\njoin = -1.0\n", "network.membership[0].join", ">= 0"),
    ],
)
def test_bad_topology_values_name_the_key_and_what_is_valid(extra, key, match):
    with pytest.raises(ScenarioError, match=match) as e:
        load(extra)
    assert e.value.key == key


def test_a_given_weight_matrix_is_refused_with_switching():
    M = "[[0.5, 0.25, 0.25, 0.0], [0.25, 0.5, 0.25, 0.0], [0.25, 0.25, 0.25, 0.25], [0.0, 0.0, 0.25, 0.75]]"
    text = scenario_text('[network.topology]\nmodel = "bernoulli"\np = 0.9\n').replace(
        'weights = "metropolis"', f'weights = "matrix"\nmatrix = {M}'
    )
    with pytest.raises(
        ScenarioError,
        match="weights = 'matrix' cannot be used with a time-varying graph "
        r"\(network.topology.model = 'bernoulli'\).*'metropolis' or 'uniform'",
    ) as e:
        parse_scenario(text)
    assert e.value.key == "network.weights"
    # the same matrix on a static graph is fine
    parse_scenario(BASE.replace('weights = "metropolis"', f'weights = "matrix"\nmatrix = {M}'))
    est = f'[[estimators]]\nname = "sd"\nkind = "state_diffusion"\noptions = {{ weights = {M} }}\n'
    with pytest.raises(ScenarioError, match="estimator 'sd': weights = a matrix cannot be used") as e:
        load("[[network.membership]]\nnode = 4\njoin = 1.0\n", estimators=est)
    assert e.value.key == "estimators[0].options.weights"
    ok = load(
        '[network.topology]\nmodel = "bernoulli"\np = 0.9\n',
        estimators='[[estimators]]\nname = "sd"\nkind = "state_diffusion"\noptions = { weights = "uniform" }\n',
    )
    setup = assemble(ok)
    try:
        assert setup.estimators[0].switch_rule == "uniform"
    finally:
        setup.close()


# -------------------------------------------------------------------------------------------------- check
def test_check_reports_detectability_per_topology(tmp_path):
    from dcukf.studies.detectability import check_scenario

    path = tmp_path / "sched.toml"
    path.write_text(scenario_text(SCHEDULE))
    rep = check_scenario(str(path), error_map=False)
    labels = [t.label for t in rep.topologies]
    assert labels == ["union graph", "topology 1 (from tick 0)", "topology 2 (from tick 3)", "topology 3 (from tick 7)"]
    union, full, only12, chain = rep.topologies
    assert union.floor == pytest.approx(rep.floor) and full.floor == pytest.approx(rep.floor)
    assert only12.edges == ((1, 2),) and only12.components == 3
    # node 1 (x1 sin x1: blind at the default estimate) and node 3 alone see nothing; node 1 sees node 2
    assert only12.floor[3] <= 1e-9 and only12.floor[1] > 1 and only12.floor[4] > 1
    assert chain.floor[1] <= 1e-9 and chain.floor[3] > 1
    text = rep.format()
    assert "schedule of 3 entries, 3 distinct topologies" in text
    assert "topology 2 (from tick 3): 1 edges, 3 connected parts; NOT detectable at nodes [3]" in text
    path2 = tmp_path / "bern.toml"
    path2.write_text(scenario_text('[network.topology]\nmodel = "bernoulli"\np = 0.8\n'))
    rep2 = check_scenario(str(path2), error_map=False)
    assert [t.label for t in rep2.topologies] == ["union graph"]
    assert "per-tick graphs vary" in rep2.format()
    static = tmp_path / "static.toml"
    static.write_text(BASE)
    assert check_scenario(str(static), error_map=False).topologies == []


def test_presence_table_matches_present_per_tick():
    topo = Topology(graph(), "static", presence=((2, 3, 7), (4, 0, 5)))
    table = topo.presence_table(10)
    for t in range(10):
        np.testing.assert_array_equal(table[t], topo.present(t))
    assert table[:, 1].tolist() == [3 <= t < 7 for t in range(10)]


def test_message_counter_skips_links_that_are_down():
    from dcukf.cosim.core.links import MessageCounter

    g = graph()
    c = MessageCounter(g.links, 2)
    mask = np.ones((len(g.links), 2), dtype=bool)
    up = np.ones_like(mask)
    up[0, 1] = False
    mask[0, 1] = False
    mask[1, 0] = False  # a real loss on an edge that is up
    c.record_array(mask, np.ones(len(g.links), dtype=bool), up)
    assert c.lost_array[0, 1] == 0 and c.delivered_array[0, 1] == 0
    assert c.lost_array[1, 0] == 1


def test_delays_and_a_time_varying_graph_are_refused_together_but_zero_delay_runs():
    topo = '\n[network.topology]\nmodel = "bernoulli"\np = 0.9\n'
    text = scenario_text(topo).replace('links = { model = "ideal" }', 'links = { model = "delay", ticks = 2 }')
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text)
    assert err.value.key == "network.links.model" and "time-varying graph" in str(err.value)
    zero = scenario_text(topo).replace('links = { model = "ideal" }', 'links = { model = "delay", ticks = 0 }')
    assert parse_scenario(zero).network.switching

"""Graph, NodeConfigs and link models: ideal links, Bernoulli loss, outages, per-run determinism, the link
model registry."""

from fractions import Fraction

import numpy as np
import pytest

from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.core.grid import Grid
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.links import (
    LINK_MODELS,
    BernoulliLinks,
    IdealLinks,
    LinkModel,
    MessageCounter,
    NetworkLinks,
    Outage,
    link_model,
)
from dcukf.declare import ParamError
from dcukf.cosim.run.wiring import node_configs

EDGES = [[1, 2], [1, 3], [2, 3], [3, 4]]
# The paper's Metropolis matrix for this graph (docs/benchmarks.md), [j, l] = c_{j,l}.
METROPOLIS = np.array(
    [[5 / 12, 1 / 3, 1 / 4, 0], [1 / 3, 5 / 12, 1 / 4, 0], [1 / 4, 1 / 4, 1 / 4, 1 / 4], [0, 0, 1 / 4, 3 / 4]]
)


@pytest.fixture
def graph() -> Graph:
    return Graph.from_edges([1, 2, 3, 4], EDGES)


def rngs(seed: int, runs) -> list[np.random.Generator]:
    return [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k, 100))) for k in runs]


def links(graph: Graph, p: float | None = None, outages=()) -> NetworkLinks:
    """Ideal links (p None) or Bernoulli loss p, with outages."""
    return NetworkLinks(graph, IdealLinks() if p is None else BernoulliLinks(p=p), tuple(outages))


def counts(state, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """(delivered, lost) (n_links, B) tick counts over ticks 0..ticks-1."""
    up = np.stack([state.mask_array(n) for n in range(ticks)])
    return up.sum(axis=0), (~up).sum(axis=0)


def test_neighbourhoods_include_the_node(graph):
    assert graph.neighbours(1) == (1, 2, 3)
    assert graph.neighbours(3) == (1, 2, 3, 4)
    assert graph.neighbours(4) == (3, 4)
    assert [graph.degree(v) for v in graph.nodes] == [2, 2, 3, 1]
    assert len(graph.links) == 8 and (4, 3) in graph.links and (3, 4) in graph.links and (1, 4) not in graph.links
    A = graph.adjacency()
    assert A.dtype == bool and np.array_equal(A, A.T) and A.diagonal().all() and A.sum() == 4 + 8


def test_edges_are_normalized_and_isolated_nodes_allowed():
    g = Graph.from_edges([3, 1, 2, 5], [[2, 1], [3, 2]])
    assert g.nodes == (1, 2, 3, 5) and g.edges == ((1, 2), (2, 3))
    assert g.neighbours(5) == (5,)


@pytest.mark.parametrize(
    "nodes, edges, match, key",
    [
        ([1, 2, 3], [[1, 4]], "node 4 is not in the graph", "network.edges[0]"),
        ([1, 2], [[1, 1]], "self-loop", "network.edges[0]"),
        ([1, 2], [[1, 2], [2, 1]], "listed twice", "network.edges[1]"),
        ([1, 2, 2], [], "more than once", "network.nodes"),
        ([1, 2, 3], [[1, 2, 3]], "pair", "network.edges[0]"),
    ],
)
def test_bad_graphs(nodes, edges, match, key):
    with pytest.raises(ScenarioError, match=match) as e:
        Graph.from_edges(nodes, edges)
    assert e.value.key == key


def test_node_configs_take_column_l_of_the_weights(graph):
    W = METROPOLIS.copy()
    W[:, 3] = [0.0, 0.0, 0.4, 0.6]  # make the matrix asymmetric to see the orientation
    cfg = node_configs(graph, W, {1: ("s1",), 4: ("s4a", "s4b")})
    assert [c.node for c in cfg] == [1, 2, 3, 4]
    c1, c4 = cfg[0], cfg[3]
    assert c1.neighbours == (1, 2, 3) and c1.weights == pytest.approx({1: 5 / 12, 2: 1 / 3, 3: 1 / 4})
    assert c4.neighbours == (3, 4) and c4.weights == pytest.approx({3: 0.4, 4: 0.6})
    assert c1.sensors == ("s1",) and c4.sensors == ("s4a", "s4b") and cfg[1].sensors == ()


def test_metropolis_weights_from_blocks_match_the_paper(graph):
    from dcukf.cosim.run.wiring import combination_weights

    np.testing.assert_allclose(combination_weights(graph, "metropolis"), METROPOLIS, atol=1e-15)


def test_ideal_links_deliver_everything(graph):
    state = links(graph).start(rngs(0, range(3)))
    for n in range(5):
        m = state.masks(n)
        assert set(m) == set(graph.links) | {(v, v) for v in graph.nodes}
        assert all(v.shape == (3,) and v.dtype == bool and v.all() for v in m.values())
    assert NetworkLinks(graph).model == IdealLinks()


def test_loss_one_loses_every_link_but_self_delivery(graph):
    state = links(graph, 1.0).start(rngs(0, range(4)))
    for n in range(10):
        m = state.masks(n)
        for link in graph.links:
            assert not m[link].any()
        for v in graph.nodes:
            assert m[(v, v)].all()


def test_loss_zero_delivers_everything(graph):
    state = links(graph, 0.0).start(rngs(1, range(2)))
    assert all(state.masks(n)[link].all() for n in range(20) for link in graph.links)


def test_bernoulli_loss_statistics(graph):
    p, B, T = 0.3, 50, 200
    state = links(graph, p).start(rngs(7, range(B)))
    delivered, lost_per_link = counts(state, T)
    N = B * T * len(graph.links)
    lost = lost_per_link.sum()
    assert delivered.sum() + lost == N
    sd = np.sqrt(N * p * (1 - p))
    assert abs(lost - N * p) < 5 * sd
    # per link, losses are independent of the other links: each link's rate is also near p
    rate = lost_per_link.sum(axis=1) / (B * T)
    assert np.all(np.abs(rate - p) < 5 * np.sqrt(p * (1 - p) / (B * T)))


def test_run_k_losses_do_not_depend_on_batch_size(graph):
    model = links(graph, 0.4)
    big = model.start(rngs(11, range(6)))
    alone = model.start(rngs(11, [4]))
    pair = model.start(rngs(11, [2, 4]))
    for n in range(30):
        mb, ma, mp = big.mask_array(n), alone.mask_array(n), pair.mask_array(n)
        np.testing.assert_array_equal(mb[:, 4], ma[:, 0])
        np.testing.assert_array_equal(mb[:, [2, 4]], mp)
    # another seed gives other losses
    other, again = model.start(rngs(12, [4])), model.start(rngs(11, [4]))
    assert not all(np.array_equal(other.mask_array(n), again.mask_array(n)) for n in range(30))


def test_same_seed_same_losses_and_skipping_ticks_draws_them(graph):
    model = links(graph, 0.5)
    a, b = model.start(rngs(3, range(3))), model.start(rngs(3, range(3)))
    seq = [a.mask_array(n).copy() for n in range(8)]
    np.testing.assert_array_equal(b.mask_array(7), seq[7])  # tick 7 is the 8th draw either way
    np.testing.assert_array_equal(b.mask_array(7), seq[7])  # asking twice gives the same mask
    with pytest.raises(ValueError, match="tick order"):
        b.mask_array(3)
    c = model.start(rngs(4, range(3)))
    assert not all(np.array_equal(c.mask_array(n), seq[n]) for n in range(8))


def test_link_outage_silences_both_directions_for_start_le_t_lt_stop(graph):
    grid = Grid(Fraction(1, 10), 100)
    o = Outage.from_times(grid, Fraction(1), Fraction(2), link=(1, 3))
    assert (o.start_tick, o.stop_tick) == (10, 20)
    state = links(graph, outages=(o,)).start(rngs(0, range(2)))
    for n in range(30):
        m = state.masks(n)
        down = 10 <= n < 20
        assert m[(1, 3)].all() != down and m[(3, 1)].all() != down
        assert m[(1, 2)].all() and m[(3, 4)].all() and m[(1, 1)].all() and m[(3, 3)].all()
    delivered, lost = counts(links(graph, outages=(o,)).start(rngs(0, range(2))), 30)
    i = graph.links.index((1, 3))
    assert (lost[i] == 10).all() and (delivered[i] == 20).all()


def test_outage_times_convert_exactly():
    grid = Grid(Fraction(1, 10), 100)
    o = Outage.from_times(grid, Fraction(3, 20), Fraction(3, 10), node=2)  # 0.15 s .. 0.3 s
    assert (o.start_tick, o.stop_tick) == (2, 3)  # ticks at t = 0.2 only (0.3 excluded)
    o = Outage.from_times(grid, Fraction(0), None, node=2)
    assert (o.start_tick, o.stop_tick) == (0, 101)


def test_node_outage_silences_what_the_node_sends(graph):
    grid = Grid(Fraction(1, 20), 40)
    o = Outage.from_times(grid, Fraction(1, 2), Fraction(1), node=3)  # ticks 10..19
    state = links(graph, 0.0, outages=(o,)).start(rngs(0, [0]))
    for n in range(25):
        m = state.masks(n)
        down = 10 <= n < 20
        for j in (1, 2, 4):
            assert bool(m[(3, j)][0]) != down  # 3 sends nothing
            assert m[(j, 3)][0]  # 3 still receives
        assert m[(3, 3)][0]


def test_outage_combines_with_loss(graph):
    grid = Grid(Fraction(1, 10), 50)
    o = Outage.from_times(grid, Fraction(0), Fraction(1), link=(3, 4))
    model = links(graph, 0.2, outages=(o,))
    with_out, without = model.start(rngs(5, range(4))), links(graph, 0.2).start(rngs(5, range(4)))
    i, k = graph.links.index((4, 3)), graph.links.index((1, 2))
    for n in range(20):
        a, b = with_out.mask_array(n), without.mask_array(n)
        if n < 10:
            assert not a[i].any()
        else:
            np.testing.assert_array_equal(a[i], b[i])  # the outage does not shift the loss stream
        np.testing.assert_array_equal(a[k], b[k])


def test_message_counter_counts_only_sent_messages(graph):
    state = links(graph, 1.0).start(rngs(0, range(2)))
    cnt = MessageCounter(graph.links, 2)
    m = state.masks(0)
    cnt.record(m, senders=[3])
    for link in graph.links:
        assert (cnt.delivered[link] == 0).all()
        assert (cnt.lost[link] == (1 if link[0] == 3 else 0)).all()
    ideal = links(graph).start(rngs(0, range(2)))
    cnt2 = MessageCounter(graph.links, 2)
    for n in range(3):
        cnt2.record(ideal.masks(n), senders=graph.nodes)
    assert all((cnt2.delivered[link] == 3).all() for link in graph.links)


def test_loss_probability_validated():
    with pytest.raises(ParamError, match=r"must be <= 1, got 1.5; valid: a number in \[0, 1\]") as e:
        BernoulliLinks(p=1.5)
    assert e.value.key == "p"
    with pytest.raises(ParamError, match="missing required bernoulli link-model key 'p'"):
        BernoulliLinks()
    with pytest.raises(ParamError, match="unknown ideal link-model key 'p'"):
        IdealLinks(p=0.1)


def test_link_model_registry(graph):
    assert LINK_MODELS.kinds()[:2] == ("ideal", "bernoulli")
    assert link_model("bernoulli", {"p": 0.25}) == BernoulliLinks(p=0.25) and link_model("ideal") == IdealLinks()
    with pytest.raises(ParamError, match="unknown link model 'bernouli'; did you mean 'bernoulli'"):
        link_model("bernouli")
    assert LINK_MODELS.owners_of("p") == ("bernoulli", "delay", "random_delay")


def test_a_link_model_returning_the_wrong_shape_is_reported(graph):
    class Broken(LinkModel):
        def draw(self, tick, links, rngs, memory):
            return np.ones(3, dtype=bool)

    with pytest.raises(ValueError, match=r"draw returned shape \(3,\) at tick 0, expected \(n_links, B\) = \(8, 2\)"):
        NetworkLinks(graph, Broken()).start(rngs(0, range(2))).mask_array(0)

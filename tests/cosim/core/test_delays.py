"""Delayed links: the link models 'delay' and 'random_delay' (ages, loss on top, per-run determinism, the
delay law), their scenario keys and errors, the estimator options stale/horizon, and the master's delayed
exchange with its accounting (delivered, lost, in flight, dropped, ages) in the results and the logs."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from dcukf import logs
from dcukf.cosim.core.delays import FixedDelay, RandomDelay
from dcukf.cosim.core.graph import Graph
from dcukf.cosim.core.links import BernoulliLinks, NetworkLinks, link_model
from dcukf.cosim.errors import ScenarioError, ScenarioWarning
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import parse_scenario
from dcukf.declare import ParamError

EDGES = [[1, 2], [1, 3], [2, 3], [3, 4]]
TEXT = resources.files("dcukf.scenarios").joinpath("wac_single_rate.toml").read_text()
IDEAL = 'links = { model = "ideal" }'


def rngs(runs, seed: int = 0):
    return [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k, 100))) for k in runs]


@pytest.fixture
def graph() -> Graph:
    return Graph.from_edges([1, 2, 3, 4], EDGES)


def scenario_text(links: str | None = None, estimators: dict | None = None) -> str:
    text = TEXT if links is None else TEXT.replace(IDEAL, f"links = {links}")
    assert links is None or f"links = {links}" in text
    for name, opts in (estimators or {}).items():
        head = f'name = "{name}"\nkind = "{name}"\n'
        assert head in text, name
        text = text.replace(head, head + f"options = {opts}\n", 1)
    return text


def batch(
    links: str | None,
    runs=(0, 1),
    estimators=("state_diffusion", "wac_ukf", "info_diffusion_im"),
    options: dict | None = None,
    log_dir=None,
    duration: str = "1",
):
    sc = parse_scenario(scenario_text(links, options)).with_overrides(
        runs=4, duration=duration, estimators=list(estimators)
    )
    setup = assemble(sc)
    try:
        return run_batch(setup, list(runs), log_dir=log_dir, log_level="full" if log_dir else "none")
    finally:
        setup.close()


# ------------------------------------------------------------------------------------------ link models
def test_fixed_delay_gives_every_message_its_age(graph):
    model = FixedDelay(ticks=2, per_link={"3-4": 0, "1-2": 1})
    assert model.max_delay == 2
    state = NetworkLinks(graph, model).start(rngs(range(3)))
    want = {lk: 0 if set(lk) == {3, 4} else 1 if set(lk) == {1, 2} else 2 for lk in graph.links}
    for n in range(6):
        age = state.age_array(n)
        for i, lk in enumerate(graph.links):
            assert (age[i] == (want[lk] if n >= want[lk] else -1)).all(), (n, lk)
        assert (state.delay_array(n) == np.array([want[lk] for lk in graph.links])[:, None]).all()


def test_delay_zero_is_bernoulli_bit_for_bit(graph):
    a = NetworkLinks(graph, FixedDelay(ticks=0, p=0.3)).start(rngs(range(4)))
    b = NetworkLinks(graph, BernoulliLinks(p=0.3)).start(rngs(range(4)))
    for n in range(20):
        np.testing.assert_array_equal(a.mask_array(n), b.mask_array(n))
        np.testing.assert_array_equal(a.age_array(n), np.where(b.mask_array(n), 0, -1))


def test_random_delays_are_the_same_per_run_whatever_the_batch(graph):
    model = RandomDelay(q=0.4, max=4, p=0.2)
    together = NetworkLinks(graph, model).start(rngs([0, 1, 2, 3]))
    alone = NetworkLinks(graph, model).start(rngs([2]))
    for n in range(30):
        np.testing.assert_array_equal(together.mask_array(n)[:, 2], alone.mask_array(n)[:, 0])
        np.testing.assert_array_equal(together.delay_array(n)[:, 2], alone.delay_array(n)[:, 0])
        np.testing.assert_array_equal(together.age_array(n)[:, 2], alone.age_array(n)[:, 0])


def test_age_is_that_of_the_freshest_message_arriving(graph):
    """Recomputed from the drawn delays: the age at n is n - max{s : s + d_s = n, not lost}, -1 if none."""
    model = RandomDelay(q=0.3, max=3, p=0.1)
    state = NetworkLinks(graph, model).start(rngs(range(5)))
    T = 40
    up, d, age = [], [], []
    for n in range(T):
        up.append(state.mask_array(n).copy())
        d.append(state.delay_array(n).copy())
        age.append(state.age_array(n).copy())
    up, d, age = np.stack(up), np.stack(d), np.stack(age)
    ref = np.full_like(age, -1)
    for s in range(T):
        arrive = s + d[s]
        for i, b in zip(*np.nonzero(up[s] & (arrive < T))):
            n = arrive[i, b]
            ref[n, i, b] = max(ref[n, i, b], n - s) if ref[n, i, b] < 0 else min(ref[n, i, b], n - s)
    np.testing.assert_array_equal(age, ref)
    assert (age > 0).any() and (age == -1).any()


def test_random_delay_law():
    """Geometric truncated to [0, max] (P(d = k) ~ q (1 - q)^k) and a given pmf, as drawn over many messages."""
    g = Graph.from_edges(range(1, 21), [[i, i + 1] for i in range(1, 20)])
    for model, want in (
        (RandomDelay(q=0.5, max=3), np.array([8, 4, 2, 1]) / 15),
        (RandomDelay(distribution="pmf", pmf=[0.2, 0.0, 0.8]), np.array([0.2, 0.0, 0.8])),
    ):
        np.testing.assert_allclose(model.probabilities(), want, rtol=1e-12)
        state = NetworkLinks(g, model).start(rngs(range(50)))
        d = np.concatenate([state.delay_array(n).ravel() for n in range(50)])  # 38 * 50 * 50 messages
        freq = np.bincount(d, minlength=len(want)) / d.size
        np.testing.assert_allclose(freq, want, atol=0.01)


@pytest.mark.parametrize(
    "kind, values, key, text",
    [
        ("delay", {"ticks": -1}, "ticks", "must be >= 0, got -1; valid: an integer in [0, 100000]"),
        ("delay", {"ticks": 1_000_000_000}, "ticks", "must be <= 100000, got 1000000000"),  # issue 21 item 4
        ("random_delay", {"max": 100_000_000}, "max", "must be <= 100000, got 100000000"),  # issue 21 item 3
        ("delay", {"ticks": 1.5}, "ticks", "expected an integer, got float 1.5"),
        ("delay", {"per_link": {"1_2": 1}}, "per_link", "edge '1_2' must be written 'a-b'"),
        ("delay", {"per_link": {"1-2": 0.5}}, "per_link", "delay of edge '1-2' must be an integer from 0 to 100,000"),
        ("delay", {"p": 2}, "p", "must be <= 1, got 2"),
        ("random_delay", {"q": 0}, "q", "must be > 0, got 0; valid: a number in (0, 1]"),
        ("random_delay", {"distribution": "poisson"}, "distribution", "'poisson' is not valid; valid: geometric, pmf"),
        ("random_delay", {"distribution": "pmf"}, "pmf", "needs the key 'pmf'"),
        ("random_delay", {"distribution": "pmf", "pmf": [0.5, 0.4]}, "pmf", "summing to 1, got [0.5, 0.4]"),
        ("random_delay", {"pmf": [1.0]}, "pmf", "only with distribution = 'pmf'"),
        ("random_delay", {"max": -3}, "max", "must be >= 0, got -3"),
    ],
)
def test_bad_link_values_name_the_key(kind, values, key, text):
    with pytest.raises(ParamError) as exc:
        link_model(kind, values)
    assert exc.value.key == key and text in exc.value.detail


# ------------------------------------------------------------------------------------------------ scenarios
@pytest.mark.parametrize(
    "links, options, key, text",
    [
        ('{ model = "delay", ticks = -2 }', None, "network.links.ticks", "must be >= 0, got -2"),
        (
            '{ model = "delay", ticks = 1, per_link = { "1-4" = 2 } }',
            None,
            "network.links.per_link",
            "edge '1-4' is not an edge of the network; edges: 1-2, 1-3, 2-3, 3-4",
        ),
        ('{ model = "random_delay", q = 1.5 }', None, "network.links.q", "must be <= 1, got 1.5"),
        ('{ model = "random_delay", distribution = "pmf", pmf = [0.3] }', None, "network.links.pmf", "summing to 1"),
        ('{ model = "delay", tick = 2 }', None, "network.links.tick", "ticks"),
        (
            '{ model = "delay", ticks = 1 }',
            {"state_diffusion": '{ stale = "late" }'},
            "estimators[1].options.stale",
            "'late' is not valid; valid: propagate, naive",
        ),
        (
            '{ model = "delay", ticks = 1 }',
            {"wac_ukf": "{ rounds = 5, horizon = -1 }"},
            "estimators[2].options.horizon",
            "must be >= 0, got -1",
        ),
    ],
)
def test_bad_scenario_values_are_clear_errors(links, options, key, text):
    t = scenario_text(links)
    if options:
        for name, opts in options.items():
            head = f'name = "{name}"\nkind = "{name}"\n'
            t = t.replace(head + "options = { rounds = 5 }", head, 1).replace(head, head + f"options = {opts}\n", 1)
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(t)
    msg = str(exc.value)
    assert key in msg and text in msg, msg


def test_isolated_and_centralized_have_no_stale_options():
    t = scenario_text(None, {"isolated": '{ stale = "naive" }'})
    with pytest.raises(ScenarioError, match=r"estimators\[0\]\.options\.stale.*unknown isolated option 'stale'"):
        parse_scenario(t)


# ------------------------------------------------------------------------------------------------- master
def test_delay_zero_reproduces_ideal_and_bernoulli_results(monkeypatch):
    """Exactly with the numpy groups; with the compiled kernels (the default) to rounding: they fuse the rounds
    of a delayed link model through the numpy code (blocks.estimators.compiled)."""
    for kernel, rtol in (("numpy", 0.0), ("auto", 1e-10)):
        monkeypatch.setenv("DCUKF_KERNEL", kernel)
        ideal = batch(None)
        zero = batch('{ model = "delay", ticks = 0 }')
        lossy = batch('{ model = "bernoulli", p = 0.3 }')
        lossy0 = batch('{ model = "delay", ticks = 0, p = 0.3 }')
        for name in ideal.estimates:
            for a, b in ((ideal, zero), (lossy, lossy0)):
                for key in ("x", "P"):
                    np.testing.assert_allclose(
                        b.estimates[name][key],
                        a.estimates[name][key],
                        rtol=rtol,
                        atol=0,
                        err_msg=f"{kernel} {name} {key}",
                    )


def test_delays_change_the_estimates_and_policies_differ():
    ideal = batch(None)
    prop = batch('{ model = "delay", ticks = 2 }')
    naive = batch('{ model = "delay", ticks = 2 }', options={"state_diffusion": '{ stale = "naive" }'})
    for name in ("state_diffusion", "info_diffusion_im"):
        assert np.abs(prop.estimates[name]["x"] - ideal.estimates[name]["x"]).max() > 1e-3
    assert np.abs(prop.estimates["state_diffusion"]["x"] - naive.estimates["state_diffusion"]["x"]).max() > 1e-3


def test_random_delays_deterministic_per_run_whatever_the_batch():
    links = '{ model = "random_delay", q = 0.5, max = 3, p = 0.1 }'
    together = batch(links, runs=(0, 1, 2))
    alone = batch(links, runs=(2,))
    for name in together.estimates:
        np.testing.assert_array_equal(together.estimates[name]["x"][2], alone.estimates[name]["x"][0])


def test_accounting_and_logged_ages(tmp_path):
    """Fixed delay 2, no loss: from tick 2 on every link delivers one message of age 2 per round, and two
    ticks' messages are in flight; before, nothing arrives. Horizon 1 drops them all instead."""
    with pytest.warns(ScenarioWarning, match="drops every message"):  # issue 21 item 8
        res = batch(
            '{ model = "delay", ticks = 2 }',
            runs=(0,),
            estimators=("state_diffusion", "wac_ukf"),
            options={"state_diffusion": "{ horizon = 1 }"},
            log_dir=tmp_path,
        )
    data = logs.read(res.logs[0])
    T = 11
    for name, rounds, fused in (("wac_ukf", 5, True), ("state_diffusion", 1, False)):
        net = data.topics[f"/estimators/{name}/network"]
        age, dl, ifl, dr, lost = net["age"], net["delivered"], net["in_flight"], net["dropped"], net["lost"]
        assert age.shape == (T, 8) and (lost == 0).all()
        assert np.isnan(age[:2]).all() and (dl[:2] == 0).all() and (dr[:2] == 0).all()
        assert (ifl[0] == rounds).all() and (ifl[1:] == 2 * rounds).all()
        if fused:
            assert (age[2:] == 2).all() and (dl[2:] == rounds).all() and (dr[2:] == 0).all()
        else:  # horizon 1 < delay 2: every message arrives and is dropped
            assert np.isnan(age).all() and (dl == 0).all() and (dr[2:] == rounds).all()
    # horizon 1 drops everything: state diffusion is then the isolated filter
    iso = batch(None, runs=(0,), estimators=("isolated",))
    np.testing.assert_allclose(res.estimates["state_diffusion"]["x"], iso.estimates["isolated"]["x"], rtol=0, atol=0)


def test_undelayed_logs_record_age_zero(tmp_path):
    res = batch('{ model = "bernoulli", p = 0.5 }', runs=(0,), estimators=("state_diffusion",), log_dir=tmp_path)
    net = logs.read(res.logs[0]).topics["/estimators/state_diffusion/network"]
    dl, age = net["delivered"], net["age"]
    assert (dl == 0).any() and (dl == 1).any()
    assert (age[dl == 1] == 0).all() and np.isnan(age[dl == 0]).all()
    assert (net["in_flight"] == 0).all() and (net["dropped"] == 0).all()


def test_helics_engine_refuses_delayed_links(tmp_path):
    pytest.importorskip("helics")
    from dcukf.cosim.distributed.launch import run_helics
    from dcukf.cosim.errors import CosimError

    path = tmp_path / "delayed.toml"
    path.write_text(scenario_text('{ model = "delay", ticks = 1 }'))
    with pytest.raises(CosimError, match="delays messages, which the HELICS engine does not model"):
        run_helics(path, overrides={"runs": 1, "duration": "0.3"})


def test_result_store_counts_messages_in_flight_and_mean_ages():
    """The BatchResult (and the run metrics 'messages', 'message_age'): per tick the messages delivered, lost,
    in flight and dropped over all directed links (8 here, 5 rounds of wac_ukf) and the mean age."""
    from dcukf.cosim.campaign.reductions import RUN_METRICS

    assert "messages" in RUN_METRICS and "message_age" in RUN_METRICS
    res = batch('{ model = "delay", ticks = 2 }', runs=(0, 1), estimators=("wac_ukf",))
    m, age = res.estimates["wac_ukf"]["messages"], res.estimates["wac_ukf"]["age"]
    assert m.shape == (2, 11, 4) and age.shape == (2, 11)
    assert (m[:, 0] == [0, 0, 40, 0]).all() and (m[:, 1] == [0, 0, 80, 0]).all()
    assert (m[:, 2:] == [40, 0, 80, 0]).all()
    assert np.isnan(age[:, :2]).all() and (age[:, 2:] == 2).all()
    ideal = batch(None, runs=(0,), estimators=("wac_ukf",))
    assert (ideal.estimates["wac_ukf"]["messages"] == [40, 0, 0, 0]).all()
    assert (ideal.estimates["wac_ukf"]["age"] == 0).all()

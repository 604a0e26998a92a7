"""Scenario files: the built-ins load, and every bad scenario fails on load naming the file and the key path."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import zipfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.config.files import SCENARIO_DIR, list_builtin
from dcukf.blocks.estimators import estimator_kinds, estimator_options
from dcukf.cosim.run.resolve import load_scenario, model_f, model_h
from dcukf.cosim.run.wiring import link_model_for, node_configs_for
from dcukf.plants.build import build_fmu

BUILTINS = ("wac_single_rate", "wac_multirate", "three_inertia_single_rate", "three_inertia_multirate")

BASE = textwrap.dedent("""\
    name = "tiny"
    description = "test scenario"
    duration = 1.0
    runs = 2
    seed = 5

    [plant]
    builtin = "wac"
    parameters = { a = 1.0 }

    [plant.noise]
    w1 = 0.01
    w2 = 0.1

    [model]
    kind = "twin"

    [initial]
    mean = [1.0, 0.0]
    cov = 0.0

    [estimate]
    mean = [0.0, 0.0]
    cov = 1.0

    [[sensors]]
    node = 1
    outputs = ["h1"]
    std = 0.1
    period = 0.1

    [[sensors]]
    node = 2
    outputs = ["h2"]
    std = 0.2
    period = 0.1

    [[sensors]]
    node = 3
    outputs = ["h3"]
    std = 0.3
    period = 0.2

    [[sensors]]
    node = 4
    outputs = ["h4"]
    std = 0.4
    period = 0.3

    [network]
    nodes = [1, 2, 3, 4]
    edges = [[1, 2], [1, 3], [2, 3], [3, 4]]

    [[estimators]]
    kind = "isolated"

    [[estimators]]
    name = "im"
    kind = "info_diffusion"
    options = { mean = "information" }
    """)


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def edit(text: str, old: str, new: str) -> str:
    assert old in text, f"test setup: {old!r} not in the scenario"
    return text.replace(old, new, 1)


def fails(tmp_path: Path, text: str, key: str, *fragments: str) -> ScenarioError:
    """Load ``text`` from a file; it must fail with one line ``<file>: <key>: ...`` containing every fragment."""
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: {key}: "), msg
    assert "\n" not in msg, msg
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return e.value


# ------------------------------------------------------------------------------------------------- built-ins
def test_builtins_are_listed_with_descriptions():
    listed = dict(list_builtin())
    assert set(BUILTINS) <= set(listed)
    for name in BUILTINS:
        assert "reconstructed" in listed[name]


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_by_name_and_by_path(name):
    a = load_scenario(name)
    b = load_scenario(SCENARIO_DIR / f"{name}.toml")
    assert a.name == name and a.hash == b.hash and a.text == (SCENARIO_DIR / f"{name}.toml").read_text()
    assert "RECONSTRUCTION" in a.text and "reconstructed" in a.description
    assert a.network.graph.edges == ((1, 2), (1, 3), (2, 3), (3, 4)) and a.network.weight_rule == "metropolis"
    np.testing.assert_allclose(
        a.network.weights,
        [[5 / 12, 1 / 3, 1 / 4, 0], [1 / 3, 5 / 12, 1 / 4, 0], [1 / 4, 1 / 4, 1 / 4, 1 / 4], [0, 0, 1 / 4, 3 / 4]],
        atol=1e-15,
    )
    every = {s.node: s.every for s in a.sensors}
    if name.endswith("multirate"):
        assert every == {1: 2, 2: 3, 3: 2, 4: 3}
    else:
        assert every == {1: 1, 2: 1, 3: 1, 4: 1}
    assert all(s.offset == 0 for s in a.sensors)


def test_wac_builtins():
    for name in ("wac_single_rate", "wac_multirate"):
        s = load_scenario(name)
        assert s.delta == Fraction(1, 10) and s.grid.steps == 100 and s.runs == 30
        np.testing.assert_array_equal(s.initial.mean, [1, 0])
        np.testing.assert_array_equal(s.initial.cov, np.zeros((2, 2)))
        assert [list(s.estimates[v].mean) for v in (1, 2, 3, 4)] == [[1, 1], [-1, 1], [1, -1], [-1, -1]]
        assert all(np.array_equal(s.estimates[v].cov, np.eye(2)) for v in (0, 1, 2, 3, 4))
        assert [float(x.std[0]) for x in s.sensors] == [0.1, 0.2, 0.3, 0.4]
        assert [x.outputs for x in s.sensors] == [("h1",), ("h2",), ("h3",), ("h4",)]
        assert dict(s.plant.noise) == {"w1": 0.01, "w2": 0.1}
        np.testing.assert_allclose(s.model.Q, 0.01 * np.diag([0.01**2, 0.1**2]), rtol=1e-15)
        kinds = [(e.kind, dict(e.options)) for e in s.estimators]
        assert kinds == [
            ("isolated", {}),
            ("state_diffusion", {}),
            ("wac_ukf", {"rounds": 5}),
            ("info_diffusion", {"mean": "diffusion"}),
            ("info_diffusion", {"mean": "information"}),
            ("centralized", {}),
        ]


def test_three_inertia_builtins():
    from dcukf.plants.three_inertia.twin import discretize

    for name in ("three_inertia_single_rate", "three_inertia_multirate"):
        s = load_scenario(name)
        assert s.delta == Fraction(1, 20) and s.grid.steps == 1200 and s.runs == 20
        np.testing.assert_array_equal(s.initial.cov, np.eye(6))
        assert all(
            np.array_equal(g.mean, np.zeros(6)) and np.array_equal(g.cov, np.eye(6)) for g in s.estimates.values()
        )
        assert s.sensors[3].outputs == ("h_th13", "h_omega3") and s.sensors[3].node == 4
        assert all(np.all(x.std == 0.02) for x in s.sensors)
        assert set(e.kind for e in s.estimators) == set(estimator_kinds())
        np.testing.assert_array_equal(s.metrics.invisible[:, 0], [1, 0, 1, 0, 1, 0])
        assert s.model.kind == "linear" and s.model.get("C") is not None
        np.testing.assert_allclose(s.model.Q, discretize(0.05, 0.02)[2], rtol=1e-14)
        assert "Gamma" in s.model.Q_source
        hinf = s.estimator("hinf")
        assert hinf.options["theta"] == 100.0


def test_multirate_schedule_from_a_builtin():
    s = load_scenario("three_inertia_multirate")
    T = 61
    n = np.arange(T)
    for x in s.sensors:
        got = np.array([x.samples_at(k) for k in range(T)])
        np.testing.assert_array_equal(got, n % (2 if x.node in (1, 3) else 3) == 0)


def test_node_configs_and_initial_estimates():
    s = load_scenario("wac_single_rate")
    cfg = node_configs_for(s)
    assert [c.node for c in cfg] == [1, 2, 3, 4]
    assert cfg[3].neighbours == (3, 4) and cfg[3].weights == pytest.approx({3: 0.25, 4: 0.75})
    assert cfg[0].sensors == ("s1",)
    x0, P0 = s.initial_estimates(3)
    assert set(x0) == {0, 1, 2, 3, 4} and x0[2].shape == (3, 2) and P0[2].shape == (3, 2, 2)
    np.testing.assert_array_equal(x0[2], [[-1, 1]] * 3)
    x0[2][0, 0] = 99.0  # the caller's copy, not the scenario
    assert s.estimates[2].mean[0] == -1.0
    lm = link_model_for(s)
    assert lm.model.kind == "ideal" and lm.outages == ()


def test_unknown_builtin_name_suggests():
    with pytest.raises(
        ScenarioError, match=r"unknown built-in scenario 'wac_multi_rate'; did you mean 'wac_multirate'"
    ):
        load_scenario("wac_multi_rate")


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.toml")


# ------------------------------------------------------------------------------------------------ the base
def test_base_scenario_loads(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    assert s.delta == Fraction(1, 10) and s.grid.ticks == 11
    assert [x.every for x in s.sensors] == [1, 1, 2, 3]
    assert [x.name for x in s.sensors] == ["s1", "s2", "s3", "s4"]
    assert [e.name for e in s.estimators] == ["isolated", "im"]
    assert s.plant.builtin == "wac" and s.plant.fmi_version == 2 and s.plant.state == ("x1", "x2")
    assert s.model.parameters == {"a": 1.0, "b": 0.2}
    assert s.hash == __import__("hashlib").sha256(BASE.encode()).hexdigest()


def test_documented_example_loads(tmp_path):
    doc = (Path(__file__).resolve().parents[3] / "docs" / "scenarios.md").read_text()
    block = re.search(r"## A complete annotated example.*?```toml\n(.*?)```", doc, re.S).group(1)
    s = load_scenario(write(tmp_path, block))
    assert s.network.links == "bernoulli" and dict(s.network.link_values) == {"p": 0.1}
    assert link_model_for(s).model.p == 0.1
    assert s.estimates[4].cov[5, 5] == 2.0 and s.estimates[1].cov[5, 5] == 1.0
    lm = link_model_for(s)
    assert [(o.start_tick, o.stop_tick, o.node, o.link) for o in lm.outages] == [
        (400, 600, 4, None),
        (30, 1201, None, (1, 3)),
    ]
    assert s.plant.parameters["max_step"] == 0.01 and s.model.parameters["J2"] == 2.0


def test_overrides(tmp_path):
    s = load_scenario(write(tmp_path, BASE))
    o = s.with_overrides(runs=7, seed=9, estimators=["im"], duration="3/2", log="none")
    assert (o.runs, o.seed, o.log, [e.name for e in o.estimators]) == (7, 9, "none", ["im"])
    assert o.grid.steps == 15 and o.text == s.text and o.hash == s.hash
    assert dict(o.overrides) == {"runs": 7, "seed": 9, "log": "none", "estimators": ("im",), "duration": "3/2"}
    assert s.runs == 2 and len(s.estimators) == 2  # the original is unchanged
    with pytest.raises(ScenarioError, match=r"s.toml: estimators: unknown estimator 'imm'; did you mean 'im'\?"):
        s.with_overrides(estimators=["imm"])
    with pytest.raises(ScenarioError, match="duration: 1.05 s is not a whole number of base periods"):
        s.with_overrides(duration=1.05)
    with pytest.raises(ScenarioError, match="runs: must be >= 1"):
        s.with_overrides(runs=0)


# ----------------------------------------------------------------------------------- bad scenarios: generic
def test_toml_syntax_error_names_the_file(tmp_path):
    p = write(tmp_path, BASE + "\n[broken\n")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(p))}: not valid TOML"):
        load_scenario(p)


def test_unknown_top_level_key(tmp_path):
    fails(tmp_path, edit(BASE, "[network]", "[netwrok]"), "netwrok", "unknown key 'netwrok'", "did you mean 'network'?")


def test_unknown_nested_key(tmp_path):
    fails(tmp_path, edit(BASE, "period = 0.2", "perod = 0.2"), "sensors[2].perod", "did you mean 'period'?")
    fails(tmp_path, edit(BASE, "[model]\n", "[model]\nsubstep = 2\n"), "model.substep", "did you mean 'substeps'?")
    fails(tmp_path, edit(BASE, "cov = 1.0", "cov = 1.0\nnode = { }"), "estimate.node", "did you mean 'nodes'?")


def test_wrong_types(tmp_path):
    fails(tmp_path, edit(BASE, "runs = 2", 'runs = "two"'), "runs", "expected an integer", "string")
    fails(tmp_path, edit(BASE, "runs = 2", "runs = true"), "runs", "expected an integer")
    fails(tmp_path, edit(BASE, "std = 0.2", 'std = "0.2"'), "sensors[1].std", "expected a number")
    fails(tmp_path, edit(BASE, 'outputs = ["h1"]', 'outputs = "h1"'), "sensors[0].outputs", "expected an array")
    fails(tmp_path, edit(BASE, "mean = [1.0, 0.0]", 'mean = [1.0, "x"]'), "initial.mean[1]", "expected a number")
    fails(tmp_path, edit(BASE, "[plant.noise]\nw1", "[plant.nois]\nw1"), "plant.nois", "did you mean 'noise'?")


def test_missing_values(tmp_path):
    fails(tmp_path, edit(BASE, "node = 2\n", ""), "sensors[1]", "missing required key 'node'")
    fails(tmp_path, edit(BASE, "duration = 1.0\n", ""), "duration", "missing required key 'duration'")
    fails(tmp_path, edit(BASE, 'kind = "twin"', ""), "model", "missing required key 'kind'")
    fails(tmp_path, edit(BASE, "cov = 1.0\n", ""), "estimate", "missing required key 'cov'")
    fails(
        tmp_path,
        BASE.replace("[network]", "[networkx]")
        .replace("[networkx]\n", "")
        .replace("nodes = [1, 2, 3, 4]\nedges = [[1, 2], [1, 3], [2, 3], [3, 4]]\n", ""),
        "network",
        "missing required table [network]",
    )
    no_est = BASE[: BASE.index("[[estimators]]")]
    fails(tmp_path, no_est, "estimators", "missing required array of tables [[estimators]]")


def test_unknown_fmu_variable_suggests_closest(tmp_path):
    e = fails(tmp_path, edit(BASE, 'outputs = ["h3"]', 'outputs = ["h5"]'), "sensors[2].outputs[0]")
    assert str(e).endswith("sensors[2].outputs[0]: unknown FMU variable 'h5'; did you mean 'h4'? valid: h1, h2, h3, h4")
    fails(
        tmp_path,
        edit(BASE, "a = 1.0", "c = 1.0"),
        "plant.parameters.c",
        "unknown FMU variable 'c'",
        "valid: a, b, max_step",
    )
    fails(tmp_path, edit(BASE, "w2 = 0.1", "w3 = 0.1"), "plant.noise.w3", "did you mean 'w2'?", "valid: w1, w2")


def test_wrong_causality_on_builtin(tmp_path):
    fails(tmp_path, edit(BASE, "w2 = 0.1", "x2 = 0.1"), "plant.noise.x2", "'x2' is not an input", "valid here: w1, w2")
    fails(tmp_path, edit(BASE, 'outputs = ["h4"]', 'outputs = ["w1"]'), "sensors[3].outputs[0]", "not an output")
    fails(tmp_path, edit(BASE, "a = 1.0", "h1 = 1.0"), "plant.parameters.h1", "not a parameter")


def test_sensor_on_a_node_not_in_the_graph(tmp_path):
    fails(
        tmp_path,
        edit(BASE, "node = 4", "node = 7"),
        "sensors[3].node",
        "node 7 is not in the graph",
        "valid nodes: [1, 2, 3, 4]",
    )


def test_node_without_sensor(tmp_path):
    three = edit(BASE, 'node = 4\noutputs = ["h4"]', 'node = 3\noutputs = ["h4"]')
    fails(
        tmp_path,
        three,
        "estimators[0].kind",
        "'isolated' (isolated) needs a sensor at every node",
        "nodes without one: [4]",
    )
    sub = edit(three, 'kind = "isolated"', 'kind = "subspace"')
    fails(tmp_path, sub, "estimators[0].kind", "(subspace)")
    relay = edit(three, '[[estimators]]\nkind = "isolated"\n\n', "")
    s = load_scenario(write(tmp_path, relay))  # a relay node is fine for information diffusion
    assert node_configs_for(s)[3].sensors == ()


def test_bad_graph_in_scenario(tmp_path):
    fails(tmp_path, edit(BASE, "[3, 4]]", "[3, 5]]"), "network.edges[3]", "node 5 is not in the graph")
    fails(tmp_path, edit(BASE, "[3, 4]]", "[3, 4], [4, 3]]"), "network.edges[4]", "listed twice")
    fails(tmp_path, edit(BASE, "nodes = [1, 2, 3, 4]", "nodes = [0, 1, 2, 3, 4]"), "network.nodes[0]", ">= 1")


WEIGHTS = 'weights = "matrix"\nmatrix = {}\n'
GOOD_MATRIX = "[[0.5, 0.25, 0.25, 0.0], [0.25, 0.5, 0.25, 0.0], [0.25, 0.25, 0.25, 0.25], [0.0, 0.0, 0.25, 0.75]]"


def test_weight_matrix(tmp_path):
    net = "edges = [[1, 2], [1, 3], [2, 3], [3, 4]]\n"
    ok = edit(BASE, net, net + WEIGHTS.format(GOOD_MATRIX))
    s = load_scenario(write(tmp_path, ok))
    np.testing.assert_allclose(s.network.weights, eval(GOOD_MATRIX))
    not_stochastic = GOOD_MATRIX.replace("[0.0, 0.0, 0.25, 0.75]", "[0.0, 0.0, 0.25, 0.5]")
    fails(tmp_path, edit(BASE, net, net + WEIGHTS.format(not_stochastic)), "network.matrix", "sum to", "node 4")
    off_graph = "[[0.5, 0.25, 0.25, 0.1], [0.25, 0.5, 0.25, 0.0], [0.25, 0.25, 0.25, 0.15], [0.0, 0.0, 0.25, 0.75]]"
    fails(tmp_path, edit(BASE, net, net + WEIGHTS.format(off_graph)), "network.matrix", "not a neighbour of node 4")
    fails(tmp_path, edit(BASE, net, net + WEIGHTS.format("[[1.0]]")), "network.matrix", "expected 4 rows")
    fails(tmp_path, edit(BASE, net, net + 'weights = "matrix"\n'), "network", "missing required key 'matrix'")
    fails(tmp_path, edit(BASE, net, net + 'weights = "metropolys"\n'), "network.weights", "did you mean 'metropolis'?")
    fails(tmp_path, edit(BASE, net, net + f"matrix = {GOOD_MATRIX}\n"), "network.matrix", "weights = 'metropolis'")


def test_links_and_outages(tmp_path):
    net = "edges = [[1, 2], [1, 3], [2, 3], [3, 4]]\n"
    ok = edit(
        BASE,
        net,
        net + 'links = { model = "bernoulli", p = 0.25 }\n'
        '[[network.outages]]\nlink = [4, 3]\nstart = 0.25\nstop = "1/2"\n',
    )
    s = load_scenario(write(tmp_path, ok))
    lm = link_model_for(s)
    assert lm.model.kind == "bernoulli" and lm.model.p == 0.25
    assert (lm.outages[0].start_tick, lm.outages[0].stop_tick) == (3, 5)
    fails(
        tmp_path,
        edit(BASE, net, net + 'links = { model = "bernoulli", p = 1.5 }\n'),
        "network.links.p",
        "must be <= 1, got 1.5; valid: a number in [0, 1]",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + 'links = { model = "bernoulli", p = "high" }\n'),
        "network.links.p",
        "expected a number in [0, 1], got string 'high'",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + 'links = { model = "bernoulli" }\n'),
        "network.links",
        "missing required bernoulli link-model key 'p' (loss probability",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + 'links = { model = "ideal", p = 0.1 }\n'),
        "network.links.p",
        "unknown ideal link-model key 'p'",
        "('p' belongs to link model 'bernoulli', 'delay', 'random_delay')",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + 'links = { model = "bernouli", p = 0.1 }\n'),
        "network.links.model",
        "unknown link model 'bernouli'; did you mean 'bernoulli'? valid: ideal, bernoulli",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + 'links = { model = "lossy" }\n'),
        "network.links.model",
        "valid: ideal, bernoulli",
    )
    fails(tmp_path, edit(BASE, net, net + "links = { model = 3 }\n"), "network.links.model", "expected a string")
    fails(tmp_path, edit(BASE, net, net + 'links = "bernoulli"\n'), "network.links", "expected a table")
    out = "[[network.outages]]\n{}\n"
    fails(
        tmp_path,
        edit(BASE, net, net + out.format("link = [1, 4]\nstart = 0")),
        "network.outages[0].link",
        "not an edge",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + out.format("node = 9\nstart = 0")),
        "network.outages[0].node",
        "node 9 is not in the graph",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + out.format("node = 1\nlink = [1, 2]\nstart = 0")),
        "network.outages[0]",
        "exactly one of",
    )
    fails(
        tmp_path,
        edit(BASE, net, net + out.format("node = 1\nstart = 0.5\nstop = 0.5")),
        "network.outages[0].stop",
        "must be after start",
    )


def test_estimators(tmp_path):
    fails(
        tmp_path,
        edit(BASE, 'kind = "isolated"', 'kind = "isolatd"'),
        "estimators[0].kind",
        "unknown estimator kind 'isolatd'; did you mean 'isolated'?",
        "centralized",
    )
    fails(
        tmp_path,
        edit(BASE, 'kind = "info_diffusion"', 'kind = "infodiff"'),
        "estimators[1].kind",
        "unknown estimator kind 'infodiff'; did you mean 'info_diffusion'? valid: isolated, state_diffusion,",
    )
    fails(tmp_path, edit(BASE, 'kind = "isolated"', "kind = 3"), "estimators[0].kind", "expected a string")
    fails(tmp_path, edit(BASE, 'name = "im"', 'name = "isolated"'), "estimators[1].name", "already used")
    fails(
        tmp_path,
        edit(BASE, 'options = { mean = "information" }', 'options = "information"'),
        "estimators[1].options",
        "expected a table",
    )
    fails(tmp_path, edit(BASE, 'name = "im"', 'name = "a/b"'), "estimators[1].name", "without '/'")
    fails(
        tmp_path,
        edit(BASE, 'options = { mean = "information" }', 'options = { maen = "information" }'),
        "estimators[1].options.maen",
        "unknown info_diffusion option 'maen'",
        "did you mean 'mean'?",
    )
    fails(
        tmp_path,
        edit(BASE, 'options = { mean = "information" }', 'options = { mean = "median" }'),
        "estimators[1].options.mean",
        "'median' is not valid; valid: diffusion, information",
    )
    fails(
        tmp_path,
        edit(BASE, 'options = { mean = "information" }', "options = { theta = 10.0 }"),
        "estimators[1].options.theta",
        "unknown info_diffusion option 'theta'",
        "('theta' belongs to estimator kind 'hinf')",
    )
    hinf = edit(BASE, 'kind = "info_diffusion"\noptions = { mean = "information" }', 'kind = "hinf"\noptions = {}')
    fails(
        tmp_path,
        hinf,
        "estimators[1].options",
        "missing required hinf option 'theta'",
        "valid: a number > 0 (inf allowed)",
    )
    fails(
        tmp_path,
        edit(hinf, "options = {}", "options = { theta = 0 }"),
        "estimators[1].options.theta",
        "must be > 0, got 0; valid: a number > 0 (inf allowed)",
    )
    fails(tmp_path, edit(hinf, "options = {}", "options = { theta = nan }"), "estimators[1].options.theta", "got nan")
    assert load_scenario(write(tmp_path, edit(hinf, "options = {}", "options = { theta = inf }"))).estimators[
        1
    ].options["theta"] == float("inf")
    wac = edit(BASE, 'kind = "info_diffusion"\noptions = { mean = "information" }', 'kind = "wac_ukf"\noptions = {}')
    fails(
        tmp_path,
        edit(wac, "options = {}", "options = { rounds = 2.0 }"),
        "estimators[1].options.rounds",
        "expected an integer, got float 2.0",
    )
    fails(
        tmp_path,
        edit(wac, "options = {}", "options = { rounds = 0 }"),
        "estimators[1].options.rounds",
        "must be >= 1, got 0",
    )
    fails(
        tmp_path,
        edit(BASE, 'options = { mean = "information" }', 'options = { diagnostics = "yes" }'),
        "estimators[1].options.diagnostics",
        "expected true or false, got string 'yes'",
    )


def test_model_shared_keys_match_blocks():
    """The [model] keys the parser checks for every kind are the registry's shared keys (cosim.config may not
    import blocks: one list, checked); the kinds declare the rest and none redeclares a shared key."""
    from dcukf.blocks.models import PROCESS_MODELS, process_model_kinds
    from dcukf.blocks.models.registry import SHARED_KEYS
    from dcukf.cosim.config import parse

    assert parse._MODEL_SHARED == SHARED_KEYS
    assert process_model_kinds()[:4] == ("twin", "linear", "fmu", "python")
    assert not [p.name for k in PROCESS_MODELS for p in k.params if p.name in SHARED_KEYS]


def test_builtin_estimator_options_are_accepted_by_blocks():
    for name in BUILTINS:
        for e in load_scenario(name).estimators:
            estimator_options(e.kind, e.options)  # raises BlockError on an unknown or missing option


def test_periods_and_duration(tmp_path):
    fails(
        tmp_path,
        edit(BASE, "period = 0.3", "period = 0.30001"),
        "sensors[2].period",
        "not commensurate",
        "sensors[3].period = 0.30001 s (30001 ticks)",
        "sensors[2].period = 0.2 s (20000 ticks)",
    )
    fails(tmp_path, edit(BASE, "duration = 1.0", "duration = 1.05"), "duration", "not a whole number of base periods")
    fails(
        tmp_path,
        edit(BASE, "duration = 1.0", "duration = 1.0\nbase_period = 0.075"),
        "base_period",
        "does not divide every sampling period",
        "sensors[0].period",
    )
    fails(tmp_path, edit(BASE, "period = 0.2", 'period = "1/0"'), "sensors[2].period", "exact rational")
    fails(tmp_path, edit(BASE, "period = 0.2", "period = -0.2"), "sensors[2].period", "must be > 0")
    s = load_scenario(write(tmp_path, edit(BASE, "period = 0.2", 'period = "3/20"\noffset = 1')))
    assert s.delta == Fraction(1, 20) and [x.every for x in s.sensors] == [2, 2, 3, 6]
    assert s.sensors[2].offset == 1 and s.grid.steps == 20
    fails(tmp_path, edit(BASE, "period = 0.2", "period = 0.2\noffset = -1"), "sensors[2].offset", ">= 0")


def test_sensor_noise_std(tmp_path):
    fails(tmp_path, edit(BASE, "std = 0.3", "std = 0.0"), "sensors[2].std", "must be > 0")
    fails(tmp_path, edit(BASE, "std = 0.3", "std = [0.3, 0.1]"), "sensors[2].std", "2 stds for 1 outputs")
    s = load_scenario(
        write(tmp_path, edit(BASE, 'outputs = ["h4"]\nstd = 0.4', 'outputs = ["h4", "h2"]\nstd = [0.4, 0.5]'))
    )
    np.testing.assert_allclose(s.sensors[3].R, np.diag([0.16, 0.25]), rtol=1e-15)


def test_distributions(tmp_path):
    fails(tmp_path, edit(BASE, "mean = [1.0, 0.0]", "mean = [1.0]"), "initial.mean", "expected 2 numbers")
    fails(tmp_path, edit(BASE, "cov = 1.0", "cov = [[1.0, 2.0], [2.0, 1.0]]"), "estimate.cov", "positive definite")
    fails(tmp_path, edit(BASE, "cov = 1.0", "cov = [[1.0, 0.1], [0.0, 1.0]]"), "estimate.cov", "not symmetric")
    fails(tmp_path, edit(BASE, "cov = 0.0", "cov = -1.0"), "initial.cov", "positive semidefinite")
    fails(
        tmp_path,
        edit(BASE, "cov = 1.0", "cov = 1.0\nnodes = { 9 = { cov = 2.0 } }"),
        "estimate.nodes.9",
        "node 9 is not in the graph",
    )
    fails(
        tmp_path,
        edit(BASE, "cov = 1.0", "cov = 1.0\nnodes = { 1 = { meen = [0, 0] } }"),
        "estimate.nodes.1.meen",
        "did you mean 'mean'?",
    )
    s = load_scenario(write(tmp_path, edit(BASE, "cov = 1.0", "cov = [1.0, 2.0]\nnodes = { 3 = { mean = [5, 6] } }")))
    np.testing.assert_array_equal(s.estimates[3].mean, [5, 6])
    np.testing.assert_array_equal(s.estimates[3].cov, np.diag([1.0, 2.0]))
    np.testing.assert_array_equal(s.estimates[0].mean, [0, 0])


@pytest.mark.filterwarnings("ignore:.*the filter's Q is zero:dcukf.cosim.errors.ScenarioWarning")  # expected here
def test_plant_section(tmp_path):
    fails(tmp_path, edit(BASE, 'builtin = "wac"', 'builtin = "wacc"'), "plant.builtin", "did you mean 'wac'?")
    fails(
        tmp_path, edit(BASE, 'builtin = "wac"', 'builtin = "wac"\nfmi_version = 4'), "plant.fmi_version", "valid: 2, 3"
    )
    fails(tmp_path, edit(BASE, 'builtin = "wac"', 'builtin = "wac"\nfmu = "x.fmu"'), "plant", "exactly one of")
    fails(tmp_path, edit(BASE, 'builtin = "wac"', 'builtin = "wac"\nstate = ["x2", "x1"]'), "plant.state", "fixed")
    fails(tmp_path, edit(BASE, "w1 = 0.01", "w1 = -0.01"), "plant.noise.w1", ">= 0")
    s = load_scenario(write(tmp_path, edit(BASE, "[plant.noise]\nw1 = 0.01\nw2 = 0.1\n", "")))
    assert s.plant.noise == {} and not s.model.Q.any() and "zero" in s.model.Q_source


def test_model_section(tmp_path):
    fails(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "twins"'), "model.kind", "did you mean 'twin'?")
    fails(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "linear"'), "model.kind", "has no linear model")
    fails(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "twin"\nA = [[0.0]]'), "model.A", "belongs to a linear model")
    fails(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "twin"\nQ = [1.0]'), "model.Q", "expected 2 numbers")
    fails(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "python"'), "model", "missing required 'python' model key 'f'")
    fails(
        tmp_path,
        edit(BASE, 'kind = "twin"', 'kind = "python"\nf = "no_such_mod_xyz:f"'),
        "model.f",
        "cannot import module 'no_such_mod_xyz'",
    )
    fails(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "python"\nf = "nocolon"'), "model.f", "package.module:function")
    s = load_scenario(write(tmp_path, edit(BASE, 'kind = "twin"', 'kind = "twin"\nQ = [1e-4, 2e-4]\nsubsteps = 4')))
    np.testing.assert_array_equal(s.model.Q, np.diag([1e-4, 2e-4]))
    assert s.model.substeps == 4 and s.model.Q_source.startswith("given")


def test_python_entry_point_next_to_the_scenario(tmp_path):
    (tmp_path / "dcukf_test_dyn_a.py").write_text(
        "def f(x, u, w, params):\n    return x\n\ndef h(x, params):\n    return {'h1': x[..., 0]}\n"
    )
    text = edit(BASE, 'kind = "twin"', 'kind = "python"\nf = "dcukf_test_dyn_a:f"\nh = "dcukf_test_dyn_a:h"')
    s = load_scenario(write(tmp_path, text))
    assert model_f(s.model)(1.0, None, None, {}) == 1.0 and model_h(s.model) is not None
    fails(
        tmp_path,
        edit(text, 'f = "dcukf_test_dyn_a:f"', 'f = "dcukf_test_dyn_a:g"'),
        "model.f",
        "unknown function in module 'dcukf_test_dyn_a' 'g'",
        "valid: f, h",
    )


def test_three_inertia_linear_with_explicit_matrices(tmp_path):
    from dcukf.plants.three_inertia.twin import discretize, matrices

    text = (SCENARIO_DIR / "three_inertia_single_rate.toml").read_text()
    A, Bu, C = matrices()
    rows = ", ".join(
        f"{n} = {C[i].tolist()}" for i, n in enumerate(["h_th12", "h_omega2", "h_th23", "h_th13", "h_omega3"])
    )
    text = edit(text, 'kind = "linear" ', f'kind = "linear"\nA = {A.tolist()}\nB = {Bu.tolist()}\nC = {{ {rows} }} ')
    s = load_scenario(write(tmp_path, text))
    np.testing.assert_allclose(s.model.Q, discretize(0.05, 0.02)[2], rtol=1e-12)
    fails(tmp_path, edit(text, "h_omega3 = ", "h_omega4 = "), "model.C.h_omega4", "did you mean 'h_omega3'?")
    no_row = text.replace(", h_omega3 = " + str(C[4].tolist()), "")
    fails(tmp_path, no_row, "sensors[3].outputs[1]", "no row for output 'h_omega3'")
    fails(tmp_path, edit(text, "B = ", "B = [[1.0]] #"), "model.B", "expected 6 rows")


# -------------------------------------------------------------------------------- FMU files (third party)
MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Syn" guid="{{00000000-0000-0000-0000-000000000001}}">
  {interfaces}
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="local" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="1" causality="local" variability="continuous"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="v" valueReference="2" causality="local" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="der(v)" valueReference="3" causality="local" variability="continuous"><Real derivative="3"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="4" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="w" valueReference="5" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="6" causality="parameter" variability="fixed"><Real start="2"/></ScalarVariable>
    <ScalarVariable name="loc" valueReference="7" causality="local" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="8" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="5"/></Outputs>
    <Derivatives><Unknown index="2"/><Unknown index="4"/></Derivatives>
  </ModelStructure>
</fmiModelDescription>
"""
CS = '<CoSimulation modelIdentifier="Syn"/>'
ME = '<ModelExchange modelIdentifier="Syn"/>'


def synthetic_fmu(path: Path, *, me: bool = True, cs: bool = True, platform: str = "linux64") -> Path:
    """A structurally valid FMU archive with a hand-written description (2 continuous states x, v; output y;
    input w; parameter k) and a placeholder binary: the loader only reads the description and the file list."""
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", MD.format(interfaces=(ME if me else "") + (CS if cs else "")))
        ext = {"linux64": "so", "win64": "dll", "darwin64": "dylib"}[platform]
        z.writestr(f"binaries/{platform}/Syn.{ext}", b"\0placeholder")
    return path


FMU_SCENARIO = textwrap.dedent("""\
    duration = 1.0
    [plant]
    fmu = "{fmu}"
    state = ["x", "v"]
    parameters = {{ k = 2.0 }}
    [plant.noise]
    w = 0.1
    [model]
    kind = "fmu"
    [initial]
    mean = [1.0, 0.0]
    [estimate]
    cov = 1.0
    [[sensors]]
    node = 1
    outputs = ["y"]
    std = 0.1
    period = 0.1
    [network]
    nodes = [1]
    [[estimators]]
    kind = "isolated"
    """)


def test_synthetic_me_fmu_loads(tmp_path):
    synthetic_fmu(tmp_path / "syn.fmu")
    text = FMU_SCENARIO.format(fmu="syn.fmu")
    fails(tmp_path, text, "model", "cannot derive Q")  # 1 noise input for 2 states
    s = load_scenario(write(tmp_path, edit(text, 'kind = "fmu"', 'kind = "fmu"\nQ = [1e-4, 1e-4]')))
    assert s.plant.fmu == (tmp_path / "syn.fmu").resolve() and s.plant.model_exchange
    assert s.plant.state == ("x", "v") and s.plant.initial_state == ("x", "v") and s.plant.outputs == ("y",)
    assert s.plant.fmi_version == 2 and dict(s.plant.parameters) == {"k": 2.0}
    bare = load_scenario(
        write(
            tmp_path,
            edit(
                edit(text, "parameters = { k = 2.0 }\n", ""),
                'kind = "fmu"',
                'kind = "fmu"\nQ = 1e-4\nparameters = { k = 3.5 }',
            ),
        )
    )
    assert dict(bare.plant.parameters) == {} and dict(bare.model.parameters) == {"k": 3.5}
    assert dict(
        load_scenario(
            write(
                tmp_path, edit(text, "parameters = { k = 2.0 }\n", "").replace('kind = "fmu"', 'kind = "fmu"\nQ = 1e-4')
            )
        ).model.parameters
    ) == {"k": 2.0}  # the FMU's start value


def test_fmu_file_problems(tmp_path):
    text = FMU_SCENARIO.format(fmu="m.fmu")
    fails(tmp_path, text, "plant.fmu", "FMU file not found", "relative to the scenario file")
    (tmp_path / "m.fmu").write_text("not a zip")
    fails(tmp_path, text, "plant.fmu", "is not an FMU")
    with zipfile.ZipFile(tmp_path / "m.fmu", "w") as z:
        z.writestr("readme.txt", "hello")
    fails(tmp_path, text, "plant.fmu", "no modelDescription.xml")
    with zipfile.ZipFile(tmp_path / "m.fmu", "w") as z:
        z.writestr("modelDescription.xml", "<notfmi/>")
    fails(tmp_path, text, "plant.fmu", "cannot read the modelDescription.xml")
    synthetic_fmu(tmp_path / "m.fmu", platform="win64")
    fails(tmp_path, text, "plant.fmu", "no binary for this platform (linux64)", "it has: win64")
    synthetic_fmu(tmp_path / "m.fmu", cs=False)
    fails(tmp_path, text, "plant.fmu", "no Co-Simulation interface")
    synthetic_fmu(tmp_path / "m.fmu", me=False)
    fails(tmp_path, text, "model.kind", "Model Exchange", "only Co-Simulation")
    fails(
        tmp_path,
        edit(BASE, 'builtin = "wac"', 'builtin = "wac"\nfmi_versio = 2'),
        "plant.fmi_versio",
        "did you mean 'fmi_version'?",
    )
    fails(
        tmp_path,
        edit(text, 'fmu = "m.fmu"', 'fmu = "m.fmu"\nfmi_version = 2'),
        "plant.fmi_version",
        "only for built-in plants",
    )


def test_fmu_variables_and_causality(tmp_path):
    synthetic_fmu(tmp_path / "syn.fmu")
    text = edit(FMU_SCENARIO.format(fmu="syn.fmu"), 'kind = "fmu"', 'kind = "fmu"\nQ = 1e-4')
    load_scenario(write(tmp_path, text))
    fails(
        tmp_path,
        edit(text, 'outputs = ["y"]', 'outputs = ["yy"]'),
        "sensors[0].outputs[0]",
        "unknown FMU variable 'yy'; did you mean 'y'? valid: y",
    )
    fails(
        tmp_path,
        edit(text, 'outputs = ["y"]', 'outputs = ["w"]'),
        "sensors[0].outputs[0]",
        "'w' is not an output",
        "causality 'input'",
    )
    fails(tmp_path, edit(text, "w = 0.1", "k = 0.1"), "plant.noise.k", "'k' is not an input", "causality 'parameter'")
    fails(tmp_path, edit(text, "k = 2.0", "w = 2.0"), "plant.parameters.w", "not a parameter")
    fails(tmp_path, edit(text, "w = 0.1", "mode = 0.1"), "plant.noise.mode", "type Integer")
    fails(
        tmp_path, edit(text, 'state = ["x", "v"]', 'state = ["x", "loc"]'), "plant.state[1]", "not a continuous state"
    )
    fails(
        tmp_path,
        edit(edit(text, 'state = ["x", "v"]', 'state = ["x"]'), "mean = [1.0, 0.0]", "mean = [1.0]"),
        "plant.state",
        "lacks ['v']",
    )
    fails(
        tmp_path, edit(text, 'state = ["x", "v"]', 'state = ["x", "vv"]'), "plant.state[1]", "unknown FMU variable 'vv'"
    )
    fails(
        tmp_path,
        edit(text, 'state = ["x", "v"]', 'state = ["x", "y"]\ninitial_state = ["x", "v"]'),
        "plant.state[1]",
        "'y' is not a continuous state",
    )
    no_state = "\n".join(ln for ln in text.splitlines() if not ln.startswith("state ="))
    fails(tmp_path, no_state, "plant", "missing required key 'state'")
    fails(tmp_path, edit(text, 'kind = "fmu"', 'kind = "twin"'), "model.kind", "needs a built-in plant")
    # a linear model may use any Real variables as state; y has no start value, so x0 cannot be set on it
    lin = edit(text, 'kind = "fmu"', 'kind = "linear"\nA = [[0.0, 1.0], [-1.0, 0.0]]\nC = { y = [1.0, 0.0] }')
    lin = lin.replace('state = ["x", "v"]', 'state = ["x", "y"]')
    fails(tmp_path, lin, "plant.state[1]", "'y' cannot take the true initial state", "plant.initial_state")
    ok = load_scenario(
        write(tmp_path, lin.replace('state = ["x", "y"]', 'state = ["x", "y"]\ninitial_state = ["x", "loc"]'))
    )
    assert ok.plant.initial_state == ("x", "loc")


def test_fmu_linear_model_derives_q(tmp_path):
    synthetic_fmu(tmp_path / "syn.fmu")
    text = edit(
        FMU_SCENARIO.format(fmu="syn.fmu"),
        'kind = "fmu"',
        'kind = "linear"\nA = [[0.0, 1.0], [-1.0, -0.1]]\nC = { y = [1.0, 0.0] }\nG = [[0.0], [1.0]]',
    )
    s = load_scenario(write(tmp_path, text))
    # Γ G for G = e2, compared with a fine Riemann sum of e^{Aτ} e2 over [0, Δ]
    import scipy.linalg

    A, dt = np.array([[0.0, 1.0], [-1.0, -0.1]]), 0.1
    taus = (np.arange(400) + 0.5) * dt / 400
    g = sum(scipy.linalg.expm(A * t)[:, 1] for t in taus) * dt / 400
    np.testing.assert_allclose(s.model.Q, 0.01 * np.outer(g, g), rtol=1e-6)
    fails(
        tmp_path, edit(text, "G = [[0.0], [1.0]]", "G = [[0.0, 1.0], [1.0, 0.0]]"), "model.G[0]", "expected 1 columns"
    )


@pytest.fixture(scope="module")
def pythonfmu_fmu(tmp_path_factory) -> Path:
    """A real third-party FMU built by pythonfmu (Co-Simulation only; outputs without start values)."""
    d = tmp_path_factory.mktemp("pyfmu")
    (d / "Decay.py").write_text(
        textwrap.dedent("""\
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

        class Decay(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.x = 1.0
                self.x0 = 1.0
                self.w = 0.0
                self.a = 0.5
                self.register_variable(Real("x", causality=Fmi2Causality.output))
                self.register_variable(Real("w", causality=Fmi2Causality.input))
                self.register_variable(Real("a", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
                self.register_variable(Real("x0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))

            def do_step(self, t, dt):
                self.x += dt * (-self.a * self.x + self.w)
                return True
        """)
    )
    r = subprocess.run(
        [sys.executable, "-m", "pythonfmu", "build", "-f", str(d / "Decay.py"), "-d", str(d)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if r.returncode != 0 or not (d / "Decay.fmu").exists():
        pytest.fail(f"pythonfmu build failed: {r.stderr or r.stdout}")
    return d / "Decay.fmu"


def test_pythonfmu_fmu(tmp_path, pythonfmu_fmu):
    text = textwrap.dedent(f"""\
        duration = 1.0
        [plant]
        fmu = "{pythonfmu_fmu}"
        state = ["x"]
        parameters = {{ a = 0.5 }}
        noise = {{ w = 0.05 }}
        [model]
        kind = "fmu"
        [initial]
        mean = [1.0]
        [estimate]
        cov = 1.0
        [[sensors]]
        node = 1
        outputs = ["x"]
        std = 0.1
        period = 0.1
        [network]
        nodes = [1]
        [[estimators]]
        kind = "centralized"
        """)
    fails(tmp_path, text, "plant.state[0]", "'x' cannot take the true initial state", "no start value")
    fails(
        tmp_path,
        edit(text, 'state = ["x"]', 'state = ["x"]\ninitial_state = ["x0"]'),
        "model.kind",
        "Model Exchange",
        "only Co-Simulation",
    )
    lin = edit(text, 'kind = "fmu"', 'kind = "linear"\nA = [[-0.5]]\nC = { x = [1.0] }')
    fails(tmp_path, lin, "plant.state[0]", "'x' cannot take the true initial state", "no start value")
    lin = edit(lin, 'state = ["x"]', 'state = ["x"]\ninitial_state = ["x0"]')
    s = load_scenario(write(tmp_path, lin))
    assert s.plant.initial_state == ("x0",) and not s.plant.model_exchange
    gamma = (1 - np.exp(-0.05)) / 0.5  # ∫_0^0.1 e^{-0.5 τ} dτ
    np.testing.assert_allclose(s.model.Q, [[0.05**2 * gamma**2]], rtol=1e-12)
    py = edit(
        edit(text, 'kind = "fmu"', 'kind = "python"\nf = "math:exp"'),
        'state = ["x"]',
        'state = ["x"]\ninitial_state = ["x0"]',
    )
    fails(tmp_path, py, "model", "needs h", "no Model Exchange interface")
    s = load_scenario(write(tmp_path, edit(py, 'f = "math:exp"', 'f = "math:exp"\nh = "math:sin"')))
    assert s.model.kind == "python" and s.model.Q.shape == (1, 1)


@pytest.mark.parametrize("version", [2, 3])
def test_builtin_fmu_file_as_a_third_party_fmu(tmp_path, version):
    """Our own built FMU named by path: its real model description gives the states, outputs and inputs."""
    fmu = build_fmu("wac", fmi_version=version)
    text = edit(edit(BASE, 'builtin = "wac"', f'fmu = "{fmu}"\nstate = ["x1", "x2"]'), 'kind = "twin"', 'kind = "fmu"')
    s = load_scenario(write(tmp_path, text))
    assert s.plant.fmu == fmu.resolve() and s.plant.fmi_version == version and s.plant.model_exchange
    assert set(s.plant.outputs) >= {"h1", "h2", "h3", "h4"}
    np.testing.assert_allclose(s.model.Q, 0.01 * np.diag([0.01**2, 0.1**2]), rtol=1e-15)
    fails(
        tmp_path,
        edit(text, 'state = ["x1", "x2"]', 'state = ["x1", "h1"]'),
        "plant.state[1]",
        "'h1' cannot take the true initial state",
        "no start value",
    )
    fails(
        tmp_path,
        edit(text, 'state = ["x1", "x2"]', 'state = ["x1", "h1"]\ninitial_state = ["x1", "x2"]'),
        "plant.state[1]",
        "'h1' is not a continuous state",
    )
    fails(
        tmp_path,
        edit(text, 'outputs = ["h4"]', 'outputs = ["h44"]'),
        "sensors[3].outputs[0]",
        "unknown FMU variable 'h44'; did you mean 'h4'?",
    )
    fails(tmp_path, edit(text, "w2 = 0.1", "a = 0.1"), "plant.noise.a", "'a' is not an input")


def test_model_comminution_key(tmp_path):
    """[model] comminution: per_substep by default, per_period when given, passed to the process model; a bad
    value and a discrete map split per sub-step are refused with the key."""
    from dcukf.blocks.models.comminution import COMMINUTIONS
    from dcukf.cosim.config.schema import COMMINUTIONS as SCHEMA_COMMINUTIONS
    from dcukf.cosim.run.assembly import process_model

    assert SCHEMA_COMMINUTIONS == COMMINUTIONS  # cosim.config may not import blocks: one list, checked
    s = load_scenario(write(tmp_path, BASE))
    assert s.model.comminution == "per_substep"
    text = BASE.replace('kind = "twin"\n', 'kind = "twin"\nsubsteps = 4\ncomminution = "per_period"\n', 1)
    s = load_scenario(write(tmp_path, text))
    assert (s.model.substeps, s.model.comminution) == (4, "per_period")
    model = process_model(s, None)
    assert (model.m, model.comminution) == (4, "per_period")
    fails(
        tmp_path,
        BASE.replace('kind = "twin"\n', 'kind = "twin"\ncomminution = "per_step"\n', 1),
        "model.comminution",
        "'per_step' is not valid",
        "per_substep",
        "per_period",
    )
    discrete = BASE.replace(
        'kind = "twin"\n',
        'kind = "linear"\ndiscrete = true\nsubsteps = 2\n'
        "A = [[1.0, 0.1], [0.0, 1.0]]\n"
        "C = { h1 = [1.0, 0.0], h2 = [1.0, 1.0], h3 = [0.0, 1.0], h4 = [0.0, 1.0] }\n"
        "Q = 1e-4\n",
        1,
    )
    fails(tmp_path, discrete, "model.comminution", "continuous A", "per_period")

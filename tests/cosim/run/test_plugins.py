"""Plugins: an estimator kind, a link model and metrics defined outside dcukf (``cosim_toy_plugins``),
registered from here, are validated, built and run through the normal path (load_scenario + run_campaign,
and the CLI with worker processes importing the scenario's ``plugins``), with no edit to dcukf's files."""

from __future__ import annotations

import json
import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import cosim_toy_plugins as toy
from dcukf.blocks.estimators import ESTIMATORS
from dcukf.blocks.models import PROCESS_MODELS
from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.campaign.reductions import RUN_METRICS, SUMMARY_METRICS
from dcukf.commands.cli import main
from dcukf.cosim.core.links import LINK_MODELS
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.run.resolve import load_scenario
from dcukf.logs import read

REGISTRIES = (ESTIMATORS, LINK_MODELS, RUN_METRICS, SUMMARY_METRICS, PROCESS_MODELS)

SCENARIO = textwrap.dedent("""\
    name = "toys"
    duration = 1.0
    runs = 3
    seed = 4
    {plugins}

    [plant]
    builtin = "wac"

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
    period = 0.1

    [network]
    nodes = [1, 2, 3]
    edges = [[1, 2], [2, 3]]
    links = {{ model = "every_other", phase = 1 }}

    [[estimators]]
    name = "toy"
    kind = "toy_predict"
    options = {{ inflate = 4.0 }}

    [[estimators]]
    name = "sd"
    kind = "state_diffusion"

    [[estimators]]
    kind = "isolated"
    """)


@pytest.fixture
def clean_registries():
    """Whatever a test registers is removed afterwards (the other tests see the built-ins only)."""
    before = [set(r.kinds()) for r in REGISTRIES]
    yield
    for r, kinds in zip(REGISTRIES, before):
        for k in set(r.kinds()) - kinds:
            r.remove(k)
    sys.modules.pop("toy_plugin_mod", None)


@pytest.fixture
def toys(clean_registries):
    toy.register()
    yield toy
    toy.unregister()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "toys.toml"
    p.write_text(text)
    return p


def check_logs(logs: Path, runs: int) -> None:
    """What the toys leave in the logs: the toy estimator never uses a measurement, so its estimates are the
    same in every run and at every node, from P0 = 4 I; the link model loses everything at odd ticks."""
    xs = []
    for k in range(runs):
        d = read(logs / f"run{k:04d}.mcap")
        x, P = d.get("/estimators/toy/estimate", "x"), d.get("/estimators/toy/estimate", "P")  # (T, L, n)
        np.testing.assert_array_equal(P[0], np.broadcast_to(4.0 * np.eye(2), (3, 2, 2)))
        assert np.all(x == x[:, :1])  # every node: the same prediction
        xs.append(x)
        assert (d.get("/estimators/toy/network", "scalars") == 0).all()
        net = "/estimators/sd/network"
        ticks, delivered, lost = d.get(net, "tick"), d.get(net, "delivered"), d.get(net, "lost")
        odd = ticks % 2 == 1
        assert delivered.shape == (11, 4) and odd.sum() == 5  # 4 directed links, ticks 0..10
        assert (delivered[odd] == 0).all() and (lost[odd] == 1).all()
        assert (delivered[~odd] == 1).all() and (lost[~odd] == 0).all()
        iso = d.get("/estimators/isolated/estimate", "x")
        assert not np.array_equal(iso[1:], x[1:])
    for x in xs[1:]:
        np.testing.assert_array_equal(x, xs[0])  # measurements differ, estimates do not


def test_toy_plugins_run_through_load_scenario_and_run_campaign(toys, tmp_path):
    path = write(tmp_path, SCENARIO.format(plugins=""))
    sc = load_scenario(path)
    assert [e.kind for e in sc.estimators] == ["toy_predict", "state_diffusion", "isolated"]
    res = run_campaign(path, out=tmp_path / "out", workers=1)
    assert not res.failed and len(res.records) == 3
    s = res.summary()
    assert s["toy"]["kind"] == "toy_predict" and s["toy"]["scalars_per_node_per_tick"] == 0
    assert s["sd"]["scalars_per_node_per_tick"] == 2  # psi (n = 2) every tick, lost or not
    for name in ("toy", "sd", "isolated"):  # the toy metrics reach records and summary
        finals = [r.data[name]["final_rmse"] for r in res.records]
        np.testing.assert_array_equal(finals, [r.data[name]["rmse"][-1] for r in res.records])
        assert s[name]["worst_final_rmse"] == max(finals)
    assert list(s["toy"])[-1] == "worst_final_rmse"
    check_logs(tmp_path / "out" / "logs", 3)


def test_toy_declarations_validate_the_scenario(toys, tmp_path):
    text = SCENARIO.format(plugins="")
    for old, new, key, msg in [
        (
            "inflate = 4.0",
            "inflate = 0.5",
            "estimators[0].options.inflate",
            "must be >= 1, got 0.5; valid: a number >= 1",
        ),
        ("inflate = 4.0", "inflat = 4.0", "estimators[0].options.inflat", "did you mean 'inflate'?"),
        ("phase = 1", "phase = 2", "network.links.phase", "must be <= 1, got 2; valid: an integer in [0, 1]"),
        (
            '"every_other"',
            '"every_othr"',
            "network.links.model",
            "did you mean 'every_other'? valid: ideal, bernoulli, delay, random_delay, every_other",
        ),
    ]:
        with pytest.raises(ScenarioError) as e:
            load_scenario(write(tmp_path, text.replace(old, new)))
        assert str(e.value).startswith(f"{tmp_path / 'toys.toml'}: {key}: ") and msg in str(e.value), str(e.value)


def test_unregistered_toys_are_unknown(clean_registries, tmp_path):
    with pytest.raises(ScenarioError, match=r"estimators\[0\]\.kind: unknown estimator kind 'toy_predict'"):
        load_scenario(write(tmp_path, SCENARIO.format(plugins="")))


def test_the_estimator_listing_shows_a_registered_kind(toys, capsys):
    assert main(["estimators"]) == 0
    out = capsys.readouterr().out
    assert "toy_predict: Predicts only: never assimilates a measurement, no messages." in out
    assert "inflate" in out and "every_other: Loses every message" in out
    assert main(["estimators", "toy_predict"]) == 0
    assert "state_diffusion" not in capsys.readouterr().out


def test_scenario_plugins_are_imported_by_every_worker(clean_registries, tmp_path, capsys):
    """``plugins = [...]``: the module lies next to the scenario; the CLI and each spawned worker process
    import it while resolving the scenario, so the toys run with --workers 2 too."""
    source = Path(toy.__file__).read_text()
    (tmp_path / "toy_plugin_mod.py").write_text(source + "\n\nregister()\n")
    path = write(tmp_path, SCENARIO.format(plugins='plugins = ["toy_plugin_mod"]'))
    out = tmp_path / "out"
    code = main(["run", str(path), "--workers", "2", "--batch", "2", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())["estimators"]
    assert summary["toy"]["kind"] == "toy_predict" and "worst_final_rmse" in summary["sd"]
    check_logs(out / "logs", 3)
    bad = write(tmp_path, SCENARIO.format(plugins='plugins = ["no_such_plugin_xyz"]'))
    with pytest.raises(ScenarioError, match=r"plugins\[0\]: cannot import module 'no_such_plugin_xyz'"):
        load_scenario(bad)


# ------------------------------------------------------------------ one file per kind, installed as a package
TOY_ESTIMATOR = textwrap.dedent('''\
    """An estimator kind outside dcukf: the isolated filter with its prior covariance scaled."""
    from dcukf.blocks.estimators import FilterNode, register_estimator
    from dcukf.declare import Param


    @register_estimator("toy_scaled", fuses=False, params=(
        Param("scale", "number", 1.0, "factor applied to the prior covariance P0", lo=0.0, lo_open=True),))
    class ScaledPrior(FilterNode):
        """The isolated filter from a scaled prior covariance."""

        def __init__(self, *, scale=1.0, **kw):
            kw["P0"] = scale * kw["P0"]
            super().__init__(**kw)
    ''')

TOY_MODEL = textwrap.dedent('''\
    """A process-model kind outside dcukf: every state decays, dx/dt = -rate x, integrated by RK4."""
    from dcukf.blocks.models import ProcessModelKind, TwinModel, register_process_model
    from dcukf.declare import REQUIRED, Param, ParamError


    @register_process_model("toy_decay")
    class Decay(ProcessModelKind):
        """dx/dt = -rate x on every state (RK4)."""

        params = (Param("rate", "number", REQUIRED, "decay rate [1/s]", lo=0.0, lo_open=True),)

        def check(self, values, ctx):
            if ctx.plant is None:
                raise ParamError("'toy_decay' needs a built-in plant (its sensors' h)", "kind")
            return values

        def build(self, inputs):
            rate = inputs.values["rate"]
            return TwinModel(lambda x, u: -rate * x, len(inputs.state_names), inputs.dt, inputs.Q,
                             m=inputs.substeps, n_u=len(inputs.input_names), state_names=inputs.state_names,
                             name="toy_decay", comminution=inputs.comminution)
    ''')

TOY_LINKS = textwrap.dedent('''\
    """A link model outside dcukf: every message is lost from a given tick on."""
    import numpy as np

    from dcukf.cosim.core.links import LinkModel, register_link_model
    from dcukf.declare import Param


    @register_link_model("toy_cut")
    class CutAt(LinkModel):
        """Every message arrives before tick 'at', none from it on."""

        params = (Param("at", "integer", 5, "the first tick that loses every message", lo=0),)

        def draw(self, tick, links, rngs, memory):
            return np.full((len(links), len(rngs)), tick < self.at)
    ''')


@pytest.fixture
def installed_toys(clean_registries, tmp_path, monkeypatch):
    """Three one-file plugins (an estimator, a process model, a link model) in a folder with the
    dist-info of a package registering them in the entry-point group ``dcukf.plugins``."""
    from dcukf.cosim.run import entry_points

    site = tmp_path / "site"
    site.mkdir()
    for name, text in (("toy_est", TOY_ESTIMATOR), ("toy_model", TOY_MODEL), ("toy_links", TOY_LINKS)):
        (site / f"{name}.py").write_text(text)
    info = site / "dcukf_toys-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: dcukf-toys\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[dcukf.plugins]\ntoy_est = toy_est\ntoy_model = toy_model\ntoy_links = toy_links\n"
    )
    monkeypatch.syspath_prepend(str(site))
    yield site
    for name in ("toy_est", "toy_model", "toy_links"):
        sys.modules.pop(name, None)
        entry_points._LOADED.pop(name, None)


TOY_SCENARIO = (
    SCENARIO.format(plugins="")
    .replace('kind = "twin"', 'kind = "toy_decay"\nrate = 0.5')
    .replace('model = "every_other", phase = 1', 'model = "toy_cut", at = 4')
    .replace(
        'kind = "toy_predict"\noptions = {{ inflate = 4.0 }}'.replace("{{", "{").replace("}}", "}"),
        'kind = "toy_scaled"\noptions = { scale = 4.0 }',
    )
)


def test_installed_plugins_are_validated_run_and_listed(installed_toys, tmp_path, capsys):
    """A toy estimator, process model and link model, each one file outside dcukf, registered through the
    entry-point group ``dcukf.plugins`` of an installed package: the scenario (which does not name them in
    ``plugins``) is validated against their declarations, runs, and ``dcukf estimators`` lists all three."""
    assert "toy_scaled" not in ESTIMATORS  # nothing imported yet: resolving the scenario loads them
    sc = load_scenario(write(tmp_path, TOY_SCENARIO))
    assert (sc.model.kind, dict(sc.model.values)) == ("toy_decay", {"rate": 0.5})
    assert sc.estimators[0].kind == "toy_scaled" and sc.network.links == "toy_cut"
    res = run_campaign(sc, out=tmp_path / "out", workers=1)
    assert not res.failed and len(res.records) == 3
    d = read(tmp_path / "out" / "logs" / "run0000.mcap")
    # the isolated filter from P0 = 4 I ends tick 0 less certain than from P0 = I, at every node
    gap = d.get("/estimators/toy/estimate", "P")[0] - d.get("/estimators/isolated/estimate", "P")[0]
    assert (np.linalg.eigvalsh(gap) >= -1e-12).all() and (np.linalg.eigvalsh(gap)[:, -1] > 1e-6).all()
    delivered = d.get("/estimators/sd/network", "delivered")
    assert (delivered[:4] == 1).all() and (delivered[4:] == 0).all()  # toy_cut at = 4
    for old, new, key, msg in [
        ("rate = 0.5", "rate = -1.0", "model.rate", "must be > 0, got -1; valid: a number > 0"),
        ("rate = 0.5", "rat = 0.5", "model.rat", "did you mean 'rate'?"),
        ("rate = 0.5", "", "model", "missing required 'toy_decay' model key 'rate' (decay rate [1/s])"),
        ("scale = 4.0", "scale = 0.0", "estimators[0].options.scale", "must be > 0, got 0"),
        ("at = 4", "at = -1", "network.links.at", "must be >= 0, got -1"),
    ]:
        with pytest.raises(ScenarioError) as e:
            load_scenario(write(tmp_path, TOY_SCENARIO.replace(old, new)))
        assert str(e.value).startswith(f"{tmp_path / 'toys.toml'}: {key}: ") and msg in str(e.value), str(e.value)
    assert main(["estimators"]) == 0
    out = capsys.readouterr().out
    assert "\ntoy_scaled: The isolated filter from a scaled prior covariance." in out
    assert re.search(r"\n    scale +number, default 1; valid: a number > 0", out)
    assert "\ntoy_decay: dx/dt = -rate x on every state (RK4)." in out
    assert re.search(r"\n    rate +number, default required; valid: a number > 0", out)
    assert "\ntoy_cut: Every message arrives before tick 'at', none from it on." in out


def test_estimators_lists_a_plugin_module_given_on_the_command_line(clean_registries, tmp_path, monkeypatch, capsys):
    (tmp_path / "toy_links_cli.py").write_text(TOY_LINKS.replace('"toy_cut"', '"toy_cut_cli"'))
    monkeypatch.chdir(tmp_path)
    try:
        assert main(["estimators", "--plugin", "toy_links_cli"]) == 0
        assert "\ntoy_cut_cli: Every message arrives before tick 'at'" in capsys.readouterr().out
        assert main(["estimators", "--plugin", "no_such_toy_xyz"]) == 2
        assert "cannot import module 'no_such_toy_xyz'" in capsys.readouterr().err
    finally:
        sys.modules.pop("toy_links_cli", None)

"""The shipped Foxglove layout on real logs: for every built-in scenario a short run is logged, and every
message path of its layout resolves to a number when evaluated on the messages as the protobuf runtime
decodes them (mcap + mcap-protobuf-support); the layout from the scenario equals the layout from its log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from dcukf.cosim.campaign.engines import run_campaign
from dcukf.commands.cli import main
from dcukf.commands.layout import layout_json, source_from_scenario
from dcukf.cosim.config.files import list_builtin
from dcukf.cosim.run.resolve import load_scenario
from dcukf.logs import read
from dcukf.logs.errors import LogError
from dcukf.logs.layout import foxglove_layout, message_paths, panel_ids
from dcukf.logs.paths import evaluate, is_number, split_path
from dcukf.logs.protospec import field_names

BUILTINS = [name for name, _ in list_builtin()]


@pytest.fixture(scope="module")
def real_logs(tmp_path_factory):
    """One short full-log run of every built-in scenario: name -> log path."""
    out = {}
    for name in BUILTINS:
        folder = tmp_path_factory.mktemp(name)
        sc = load_scenario(name)
        res = run_campaign(name, overrides={"runs": 1, "duration": str(sc.delta * 12)}, out=folder, workers=1)
        assert not res.failed
        out[name] = res.logs[0]
    return out


def _decoded(path):
    """topic -> decoded messages (protobuf runtime; JSON for the events)."""
    from mcap_protobuf.decoder import DecoderFactory

    class Json:
        def decoder_for(self, encoding, schema):
            return json.loads if encoding == "json" else None

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory(), Json()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


@pytest.mark.parametrize("name", BUILTINS)
def test_every_layout_path_resolves_to_a_number_in_a_real_log(name, real_logs):
    path = real_logs[name]
    layout = json.loads(layout_json(path))
    assert layout == foxglove_layout(source_from_scenario(load_scenario(name)))  # same from the scenario
    messages = _decoded(path)
    paths = message_paths(layout)
    sc = load_scenario(name)
    fields = field_names(sc.plant.state)
    assert {f"/truth.x.{f}" for f in fields} <= set(paths)  # every state, by its name
    for e in sc.estimators:
        assert f"/estimators/{e.name}/diagnostics.nodes[0].nis" in paths
        assert f"/estimators/{e.name}/network.total_scalars" in paths
    for p in paths:
        topic, steps = split_path(p)
        assert topic in messages, f"{p}: no topic {topic} in the log"
        values = [evaluate(m, steps) for m in messages[topic]]
        assert all(is_number(v) for v in values), p
        assert any(math.isfinite(v) for v in values), f"{p}: no finite value in the log"
    # the panels: one tab per estimator, every panel of a tab is configured
    config = layout["configById"]
    tabs = config[layout["layout"]]["tabs"]
    plant_tab = ["plant"] if sc.plant.ssp is not None else []  # an SSP system's connections
    assert [t["title"] for t in tabs] == [e.name for e in sc.estimators] + plant_tab
    if plant_tab:
        assert "/plant/connections" in messages
        k = len(messages["/plant/connections"][0].connections)
        assert k > 0 and {f"/plant/connections.value[{i}]" for i in range(k)} <= set(paths)
    leaves = panel_ids(layout["layout"], config)
    assert set(leaves) == set(config) and len(leaves) == len(set(leaves))
    per_state = [k for k in config if k.startswith(f"Plot!{sc.estimators[0].name}_state_")]
    assert len(per_state) == sc.n


def test_a_layout_path_value_is_the_logged_value(real_logs):
    """One path per kind, checked against logs.read of the same log."""
    path = real_logs["three_inertia_multirate"]
    data, messages = read(path), _decoded(path)
    cases = [
        ("/truth.x.omega2", data.topics["/truth"]["x"][:, 3]),
        ("/estimators/hinf/estimate.nodes[2].upper.th3", data.topics["/estimators/hinf/estimate"]["upper"][:, 2, 4]),
        ("/estimators/subspace/diagnostics.nodes[1].nis", data.topics["/estimators/subspace/diagnostics"]["nis"][:, 1]),
        ("/estimators/isolated/network.nodes[3].scalars", data.topics["/estimators/isolated/network"]["scalars"][:, 3]),
    ]
    for p, expected in cases:
        topic, steps = split_path(p)
        got = np.array([evaluate(m, steps) for m in messages[topic]], dtype=float)
        np.testing.assert_array_equal(got, expected, err_msg=p)
    est = data.topics["/estimators/hinf/estimate"]
    np.testing.assert_array_equal(est["upper"], est["x"] + 3 * est["sigma"])


def test_paths_are_parsed_strictly():
    assert split_path("/estimators/a/estimate.nodes[2].x.th1") == ("/estimators/a/estimate", ["nodes", 2, "x", "th1"])
    assert split_path("/truth") == ("/truth", [])
    for bad in ("truth.x", "/truth.x[:]", "/truth.nodes[0]{id==1}", "/truth.x.@abs"):
        with pytest.raises(LogError):
            split_path(bad)
    with pytest.raises(LogError, match=r"step '\.nodes\[7\]' does not resolve"):
        evaluate({"nodes": [{}]}, ["nodes", 7])


def test_layout_command_writes_json(real_logs, tmp_path, capsys):
    assert main(["layout", "wac_multirate"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["layout"] in printed["configById"]
    assert main(["layout", str(real_logs["wac_multirate"]), "--out", str(tmp_path / "l.json")]) == 0
    assert json.loads((tmp_path / "l.json").read_text()) == printed
    assert main(["layout", str(tmp_path / "missing.mcap")]) == 2


def test_layout_axes_and_a_real_log_carry_the_fmu_units(real_logs):
    """The three-inertia FMU declares th in rad and omega in rad/s: the log records them, the layout's state
    axes show them (from the log and from the scenario alike)."""
    path = real_logs["three_inertia_multirate"]
    assert read(path, topics=()).metadata["units"].startswith("th1=rad,omega1=rad/s,")
    config = json.loads(layout_json(path))["configById"]
    assert config["Plot!hinf_state_omega2"]["yAxisLabel"] == "omega2 [rad/s]"
    assert config["Plot!hinf_state_th1"]["yAxisLabel"] == "th1 [rad]"

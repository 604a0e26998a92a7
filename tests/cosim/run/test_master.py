"""End-to-end tests of the co-simulation master on short built-in scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf import logs
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import load_scenario


def _setup(name: str, **overrides):
    return assemble(load_scenario(name).with_overrides(**overrides))


@pytest.fixture(scope="module")
def wac_short():
    setup = _setup("wac_multirate", runs=3, duration="2")
    yield setup
    setup.close()


def test_multirate_sampling_ticks_in_log(tmp_path):
    """3:2 regime: nodes 1, 3 sample exactly at n mod 2 = 0, nodes 2, 4 exactly at n mod 3 = 0."""
    setup = _setup("three_inertia_multirate", runs=1, duration="0.6", estimators=["isolated"])
    assert setup.scenario.delta == pytest.approx(0.05) and setup.scenario.grid.ticks == 13
    res = run_batch(setup, [0], log_dir=tmp_path, log_level="full")
    data = logs.read(res.logs[0])
    for node, every in ((1, 2), (2, 3), (3, 2), (4, 3)):
        ticks = data.get(f"/sensors/{node}", "tick")
        assert ticks.tolist() == [n for n in range(13) if n % every == 0], node
    assert data.get("/truth", "tick").tolist() == list(range(13))
    assert data.get("/truth", "t")[-1] == pytest.approx(0.6)
    setup.close()


def test_same_seed_same_results_other_seed_differs(wac_short):
    a = run_batch(wac_short, [0, 1], log_level="none")
    b = run_batch(wac_short, [0, 1], log_level="none")
    np.testing.assert_array_equal(a.x_true, b.x_true)
    for name in a.estimates:
        np.testing.assert_array_equal(a.estimates[name]["x"], b.estimates[name]["x"])
    other = assemble(load_scenario("wac_multirate").with_overrides(runs=3, duration="2", seed=99))
    c = run_batch(other, [0, 1], log_level="none")
    assert not np.allclose(a.estimates["isolated"]["x"], c.estimates["isolated"]["x"])
    other.close()


def test_run_is_independent_of_batch(wac_short):
    """Run k gives the same truth and estimates alone or inside a batch."""
    together = run_batch(wac_short, [0, 1, 2], log_level="none")
    alone = run_batch(wac_short, [2], log_level="none")
    np.testing.assert_array_equal(together.x_true[2], alone.x_true[0])
    for name in together.estimates:
        np.testing.assert_allclose(
            together.estimates[name]["x"][2], alone.estimates[name]["x"][0], rtol=1e-12, atol=1e-12
        )


def test_estimators_share_truth_and_measurements(tmp_path):
    """Two estimators of the same kind and options in one run produce identical estimates: they saw the same
    truth, initial estimates and noise."""
    path = tmp_path / "twice.toml"
    text = load_scenario("wac_single_rate").text
    text += '\n[[estimators]]\nname = "isolated_again"\nkind = "isolated"\n'
    path.write_text(text)
    setup = assemble(
        load_scenario(path).with_overrides(runs=2, duration="2", estimators=["isolated", "isolated_again"])
    )
    res = run_batch(setup, [0, 1], log_level="none")
    np.testing.assert_array_equal(res.estimates["isolated"]["x"], res.estimates["isolated_again"]["x"])
    setup.close()


def test_total_packet_loss_makes_info_diffusion_isolated(tmp_path):
    text = load_scenario("wac_multirate").text.replace(
        'links = { model = "ideal" }', 'links = { model = "bernoulli", p = 1.0 }'
    )
    assert "bernoulli" in text
    path = tmp_path / "lossy.toml"
    path.write_text(text)
    setup = assemble(
        load_scenario(path).with_overrides(
            runs=2, duration="3", estimators=["isolated", "info_diffusion_im", "info_diffusion_dm"]
        )
    )
    res = run_batch(setup, [0, 1], log_level="none")
    iso = res.estimates["isolated"]
    for name in ("info_diffusion_im", "info_diffusion_dm"):
        np.testing.assert_allclose(res.estimates[name]["x"], iso["x"], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(res.estimates[name]["P"], iso["P"], rtol=1e-10, atol=1e-12)
    setup.close()


def test_logs_roundtrip_with_schemas(tmp_path, wac_short):
    import jsonschema
    import orjson
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    res = run_batch(wac_short, [0], log_dir=tmp_path, log_level="full")
    counts: dict[str, int] = {}
    decode = DecoderFactory()
    with open(res.logs[0], "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["dcukf"]["scenario"] == "wac_multirate" and meta["dcukf"]["run"] == "0"
        sha = [v for k, v in meta["dcukf"].items() if k.startswith("fmu.") and k.endswith(".sha256")]
        assert len(sha) == 1 and len(sha[0]) == 64
        assert meta["dcukf"]["states"] == "x1,x2" and meta["dcukf"]["base_period"] == "1/10"
        attachments = [a.name for a in reader.iter_attachments()]
        assert attachments == ["wac_multirate.toml"]
        for schema, channel, message in reader.iter_messages():  # log format 2: protobuf, JSON events
            if channel.topic == "/events":
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                jsonschema.validate(orjson.loads(message.data), orjson.loads(schema.data))
            else:
                assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
                if counts.get(channel.topic, 0) < 3:
                    msg = decode.decoder_for("protobuf", schema)(message.data)
                    assert msg.tick * 100_000_000 == message.log_time  # Δ = 1/10 s
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    T = wac_short.scenario.grid.ticks
    assert counts["/truth"] == T
    for name in ("isolated", "info_diffusion_im", "centralized"):
        assert counts[f"/estimators/{name}/estimate"] == T
        assert counts[f"/estimators/{name}/network"] == T
    data = logs.read(res.logs[0])
    np.testing.assert_allclose(data.get("/truth", "x"), res.x_true[0])
    est = data.get("/estimators/info_diffusion_im/estimate", "x")
    np.testing.assert_allclose(est, res.estimates["info_diffusion_im"]["x"][0])


def test_interrupted_run_leaves_valid_log(tmp_path, wac_short, monkeypatch):
    """Ctrl-C in the middle of a run still leaves a finalized, readable MCAP file saying so."""
    from dcukf.cosim.run.exchange import ImmediateExchange

    calls = {"n": 0}
    original = ImmediateExchange.rounds

    def interrupt(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 25:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(ImmediateExchange, "rounds", interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_batch(wac_short, [0], log_dir=tmp_path, log_level="full")
    path = tmp_path / "run0000.mcap"
    data = logs.read(path)
    assert data.complete
    ticks = data.get("/truth", "tick")
    assert 0 < len(ticks) < wac_short.scenario.grid.ticks
    texts = [str(t) for t in data.get("/events", "text")]
    assert any("interrupted" in t for t in texts)
    assert data.status["status"] == "interrupted"
    assert data.status["detail"].startswith("interrupted by the user (Ctrl-C) at tick ")


def test_a_run_stopped_by_sigterm_names_the_signal_in_its_log(tmp_path, wac_short, monkeypatch):
    """A run that SIGTERM stops (``Stopped``, from cosim.campaign.signals) says so, not "Ctrl-C"."""
    import signal

    from dcukf.cosim.run.exchange import ImmediateExchange
    from dcukf.cosim.run.interruption import Stopped

    calls = {"n": 0}
    original = ImmediateExchange.rounds

    def stop(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 25:
            raise Stopped(signal.SIGTERM)
        return original(*args, **kwargs)

    monkeypatch.setattr(ImmediateExchange, "rounds", stop)
    with pytest.raises(Stopped):
        run_batch(wac_short, [0], log_dir=tmp_path, log_level="full")
    data = logs.read(tmp_path / "run0000.mcap")
    assert data.complete and data.status["status"] == "interrupted"
    assert data.status["detail"].startswith("interrupted by SIGTERM at tick "), data.status
    texts = [str(t) for t in data.get("/events", "text")]
    assert any(t.startswith("interrupted by SIGTERM at tick ") for t in texts) and not any("Ctrl-C" in t for t in texts)


def test_fmu_failure_stops_that_run_and_keeps_its_log(tmp_path, capsys):
    """A plant that blows up (negative damping) makes the FMU return non-finite outputs: that run stops with
    an error naming the FMU, the call and the tick; its log so far stays valid; the CLI says so."""
    import re

    from dcukf.commands.cli import main

    text = re.sub(
        r"parameters = \{[^}]*\}", "parameters = { a = 1.0, b = -80.0 }", load_scenario("wac_single_rate").text, count=1
    )
    path = tmp_path / "unstable.toml"
    path.write_text(text)
    setup = assemble(load_scenario(path).with_overrides(runs=1, estimators=["isolated"]))
    res = run_batch(setup, [0], log_dir=tmp_path / "logs", log_level="full")
    setup.close()
    assert res.plant_failed.tolist() == [True]
    fail = [e for e in res.events[0] if e.startswith("FMU ")]
    assert len(fail) == 1 and "wac-fmi2" in fail[0] and "getReal" in fail[0]
    tick = int(re.search(r"at tick (\d+)", fail[0]).group(1))
    data = logs.read(res.logs[0])
    assert data.complete
    assert data.get("/truth", "tick").tolist() == list(range(tick))
    assert np.isnan(res.x_true[0, tick:]).all() and np.isfinite(res.x_true[0, :tick]).all()
    code = main(["run", str(path), "--runs", "1", "--estimators", "isolated", "--out", str(tmp_path / "cli")])
    assert code == 1
    assert "stopped: FMU" in capsys.readouterr().err


def test_master_steps_every_builtin_estimator_as_one_vectorized_group(wac_short, monkeypatch):
    """Each estimator is one node group (no per-node blocks in the tick loop): the per-node port methods are
    never called by run_batch for the built-in kinds."""
    from dcukf.blocks.estimators import FilterNode, NodeGroup

    for spec in wac_short.estimators:
        group = spec.build(2)
        assert isinstance(group, NodeGroup), spec.name
        assert list(group.nodes) == ([0] if spec.kind == "centralized" else [1, 2, 3, 4])

    def forbidden(self, *a, **k):
        raise AssertionError("a per-node block was stepped in the master")

    for name in ("predict", "update", "outbox", "receive", "estimate"):
        monkeypatch.setattr(FilterNode, name, forbidden)
    res = run_batch(wac_short, [0, 1], log_level="none")
    assert np.isfinite(res.estimates["info_diffusion_im"]["x"]).all()


def test_kept_diagnostics_from_the_group_view_equal_the_per_node_mappings(wac_short):
    """keep = F, J: the result store takes the group's stacked (B, L, ...) view; the values are those of the
    per-node mappings, NaN where a node did not compute them (J only at its sampling ticks)."""
    from dcukf.cosim.run.observers import ResultStore

    res = run_batch(wac_short, [0, 1], log_level="none", keep=("F", "J"))
    seen = {}

    class Slow(ResultStore):
        def estimator(self, tick, step):
            seen.setdefault(step.name, []).append([dict(d) for d in step.diagnostics])

    run_batch(wac_short, [0, 1], log_level="none", observers=[Slow([0, 1], wac_short.scenario.grid.ticks, 2, {}, ())])
    for name in ("info_diffusion_im", "isolated"):
        J = res.estimates[name]["J"]
        for t, per_node in enumerate(seen[name]):
            for li, d in enumerate(per_node):
                if "J" in d:
                    np.testing.assert_array_equal(J[:, t, li], d["J"])
                else:
                    assert np.isnan(J[:, t, li]).all()
                np.testing.assert_array_equal(
                    res.estimates[name]["F"][:, t, li], d["F"] if "F" in d else np.full((2, 2, 2), np.nan)
                )
        assert np.isnan(J).any() and np.isfinite(J).any()  # wac_multirate: not every node samples every tick

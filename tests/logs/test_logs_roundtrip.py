"""Writer -> plain ``mcap`` reader with the protobuf runtime and JSON Schema validation, writer -> ``logs.read``
arrays, format-1 logs read like format 2, and no array of arrays in any message schema."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader

from dcukf import logs
from dcukf.logs import messages as M
from dcukf.logs.errors import LogError
from dcukf.logs.reader import read, stack
from dcukf.logs.schemas import EVENTS, KINDS, kind_for_topic
from dcukf.logs.writer import RunLog
from logs_synthetic import LINKS, NODES, N_STATE, PLANT_CONNECTIONS, PLANT_UNITS, SCENARIO_TOML, STATES, write_run


def _descriptor_pool(data: bytes):
    from google.protobuf import descriptor_pb2, descriptor_pool

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(f)
    return pool


def test_every_schema_is_valid_and_topics_match(run_log) -> None:
    """The events' JSON Schema is valid draft 2020-12; the FileDescriptorSet of every protobuf kind loads into
    the official protobuf runtime and holds its message, with the state names as the State fields."""
    path, _ = run_log
    Draft202012Validator.check_schema(json.loads(EVENTS.schema_bytes()))
    assert json.loads(EVENTS.schema_bytes())["type"] == "object"  # Foxglove requires an object schema
    for kind in KINDS:
        assert kind_for_topic(kind.example) is kind
    with open(path, "rb") as f:
        schemas = {s.name: s for s in make_reader(f).get_summary().schemas.values()}
    for kind in KINDS:
        if kind.message is None:
            assert schemas[kind.name].encoding == "jsonschema"
            continue
        assert schemas[kind.name].encoding == "protobuf"
        pool = _descriptor_pool(schemas[kind.name].data)
        assert pool.FindMessageTypeByName(kind.name).name == kind.message
        assert [f.name for f in pool.FindMessageTypeByName("dcukf.State").fields] == STATES.split(",")
    assert kind_for_topic("/sensors/node7").name == "dcukf.Sensor"
    assert kind_for_topic("/estimators/hinf/network").name == "dcukf.Network"
    with pytest.raises(LogError, match=r"'/estimators/x/estimates'.*valid topics: /truth"):
        kind_for_topic("/estimators/x/estimates")


def _arrays_of_arrays_json(schema: dict, where: str = "") -> list[str]:
    """Every place in a JSON Schema where an array's items are arrays."""
    bad = []
    if isinstance(schema, dict):
        items = schema.get("items")
        if schema.get("type") == "array" and isinstance(items, dict):
            kinds = items.get("type")
            if kinds == "array" or (isinstance(kinds, list) and "array" in kinds) or "$ref" in items:
                ref = items.get("$ref", "")
                if kinds == "array" or "vector" in ref or "matrix" in ref:
                    bad.append(where or "/")
        for k, v in schema.items():
            bad += _arrays_of_arrays_json(v, f"{where}/{k}")
    elif isinstance(schema, list):
        for i, v in enumerate(schema):
            bad += _arrays_of_arrays_json(v, f"{where}/{i}")
    return bad


def _arrays_of_arrays_proto(pool, name: str, seen: set[str] | None = None) -> list[str]:
    """Repeated message fields whose message is only a list (one repeated field and nothing else): an array of
    arrays in disguise, which Foxglove's message paths could not name either."""
    seen = set() if seen is None else seen
    if name in seen:
        return []
    seen.add(name)
    bad = []
    for f in pool.FindMessageTypeByName(name).fields:
        if f.message_type is None:
            continue
        sub = f.message_type
        is_list = len(sub.fields) == 1 and sub.fields[0].is_repeated
        if f.is_repeated and is_list:
            bad.append(f"{name}.{f.name}")
        bad += _arrays_of_arrays_proto(pool, sub.full_name, seen)
    return bad


def test_no_message_schema_has_an_array_of_arrays(run_log) -> None:
    path, _ = run_log
    with open(path, "rb") as f:
        schemas = list(make_reader(f).get_summary().schemas.values())
    assert len(schemas) == len(KINDS)
    for schema in schemas:
        if schema.encoding == "jsonschema":
            assert _arrays_of_arrays_json(json.loads(schema.data)) == [], schema.name
        else:
            assert _arrays_of_arrays_proto(_descriptor_pool(schema.data), schema.name) == [], schema.name
    # the check can fail: format 1's per-node vectors and a list-of-lists message are caught
    assert _arrays_of_arrays_json({"type": "array", "items": {"type": "array", "items": {"type": "number"}}})
    from google.protobuf import descriptor_pb2, descriptor_pool

    fd = descriptor_pb2.FileDescriptorProto(name="t.proto", package="t", syntax="proto3")
    row = fd.message_type.add(name="Row")
    row.field.add(name="v", number=1, type=1, label=3)
    top = fd.message_type.add(name="Top")
    top.field.add(name="rows", number=1, type=11, type_name=".t.Row", label=3)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fd)
    assert _arrays_of_arrays_proto(pool, "t.Top") == ["t.Top.rows"]


def test_plain_mcap_reader_with_the_protobuf_runtime_decodes_every_message(run_log) -> None:
    """The mcap package with mcap-protobuf-support (the official protobuf runtime) decodes every message as
    written; the JSON events validate against their JSON Schema."""
    from mcap_protobuf.decoder import DecoderFactory

    class JsonDecoders:
        def decoder_for(self, message_encoding, schema):
            return json.loads if message_encoding == "json" else None

    path, written = run_log
    counts: dict[str, int] = {}
    seen: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory(), JsonDecoders()])
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes  # indexed file
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert schema.name == kind_for_topic(channel.topic).name
            assert message.log_time == message.publish_time
            if schema.encoding == "jsonschema":
                Draft202012Validator(json.loads(schema.data)).validate(json.loads(message.data))
            else:
                assert message.log_time == decoded.tick * 10_000_000  # Δ = 10 ms
                seen.setdefault(channel.topic, []).append(decoded)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    assert counts == {topic: len(msgs) for topic, msgs in written.items()}
    assert summary.statistics.message_count == sum(counts.values())
    names = STATES.split(",")
    truth = seen["/truth"][7]
    assert [getattr(truth.x, s) for s in names] == list(written["/truth"][7]["x"])
    est, est_w = seen["/estimators/isolated/estimate"][11], written["/estimators/isolated/estimate"][11]
    node = est.nodes[2]
    assert node.id == NODES[2] and getattr(node.x, "omega2") == est_w["nodes"][2]["x"][3]
    assert list(node.P) == list(est_w["nodes"][2]["P"]) and len(node.P) == N_STATE * N_STATE
    assert getattr(node.upper, "th3") == pytest.approx(est_w["nodes"][2]["x"][4] + 3 * est_w["nodes"][2]["sigma"][4])
    diag, diag_w = seen["/estimators/isolated/diagnostics"][6], written["/estimators/isolated/diagnostics"][6]
    F = diag.nodes[0].F
    assert (F.rows, F.cols) == (N_STATE, N_STATE) and list(F.data) == list(np.ravel(diag_w["nodes"][0]["F"]))
    assert diag.nodes[3].H.rows == 2 and diag.nodes[3].nis == diag_w["nodes"][3]["nis"]
    quiet = seen["/estimators/isolated/diagnostics"][4].nodes[1]  # node 2 does not sample at tick 4
    assert not quiet.HasField("H") and np.isnan(quiet.nis) and quiet.HasField("F")
    plant, plant_w = seen["/plant/connections"][5], written["/plant/connections"][5]
    assert list(plant.connections) == list(PLANT_CONNECTIONS) and list(plant.units) == list(PLANT_UNITS)
    assert list(plant.value) == list(plant_w["value"])
    net = seen["/estimators/isolated/network"][0]
    assert [(lk.sender, lk.receiver) for lk in net.links] == list(LINKS)
    assert net.total_scalars == sum(n.scalars for n in net.nodes) == 27 * len(NODES)
    assert metadata["dcukf"]["scenario"] == "synthetic" and metadata["dcukf"]["seed"] == "0"
    assert metadata["dcukf"]["log_format"] == "2"
    assert metadata["dcukf.status"]["status"] == "complete"
    assert attachments == {"synthetic.toml": SCENARIO_TOML}


def test_read_returns_stacked_arrays_equal_to_what_was_written(run_log) -> None:
    path, written = run_log
    data = logs.read(path)  # the package-level entry point
    assert data.complete and data.loss is None
    ticks = len(written["/truth"])
    truth = data.topics["/truth"]
    np.testing.assert_array_equal(truth["x"], np.stack([m["x"] for m in written["/truth"]]))  # exact float64
    assert truth["u"].shape == (ticks, 0)
    est = data.topics["/estimators/isolated/estimate"]
    ew = written["/estimators/isolated/estimate"]
    assert est["x"].shape == (ticks, len(NODES), N_STATE)
    assert est["P"].shape == (ticks, len(NODES), N_STATE, N_STATE)  # unflattened from row-major
    for field in ("x", "sigma", "error", "lower", "upper", "P"):
        expect = np.stack([[np.ravel(nd[field]) for nd in m["nodes"]] for m in ew])
        np.testing.assert_array_equal(est[field].reshape(ticks, len(NODES), -1), expect)
    np.testing.assert_array_equal(est["nees"], [[nd["nees"] for nd in m["nodes"]] for m in ew])
    np.testing.assert_array_equal(est["sigma"], np.sqrt(np.diagonal(est["P"], axis1=-2, axis2=-1)))
    np.testing.assert_allclose(est["error"], est["x"] - truth["x"][:, None, :], rtol=0, atol=1e-15)
    assert est["diverged"].dtype == bool and not est["diverged"].any()
    np.testing.assert_array_equal(est["nodes"][0], NODES)
    # diagnostics: H only at update ticks (nodes 1, 3 every 2nd tick, nodes 2, 4 every 3rd), NaN elsewhere,
    # padded to the largest innovation (node 4 measures 2 outputs)
    diag = data.topics["/estimators/isolated/diagnostics"]
    assert diag["H"].shape == (ticks, 4, 2, N_STATE)
    updated = np.isfinite(diag["nis"])
    n = np.arange(ticks)[:, None]
    np.testing.assert_array_equal(updated, np.hstack([n % 2 == 0, n % 3 == 0, n % 2 == 0, n % 3 == 0]))
    assert np.isnan(diag["H"][1, 1]).all() and np.isfinite(diag["H"][3, 1, 0]).all()
    assert np.isnan(diag["H"][0, 0, 1]).all()  # node 1 has a single output: second row is padding
    np.testing.assert_array_equal(diag["H"][0, 3], written["/estimators/isolated/diagnostics"][0]["nodes"][3]["H"])
    assert np.isfinite(diag["F"]).all()  # F every tick at every node
    assert diag["sensors"][0] == [["s1"], ["s2"], ["s3"], ["s4"]] and diag["sensors"][1] == [None] * 4
    # sensors at their own ticks only, with the log time of their tick
    s2 = data.topics["/sensors/2"]
    np.testing.assert_array_equal(s2["tick"], np.arange(0, ticks, 3))
    np.testing.assert_array_equal(s2["log_time"], s2["tick"] * 10_000_000)
    net = data.topics["/estimators/isolated/network"]
    assert net["delivered"].shape == (ticks, 8) and (net["delivered"] + net["lost"] == 1).all()
    np.testing.assert_array_equal(net["links"][0], LINKS)
    assert (net["total_scalars"] == 27 * 4).all()
    assert data.topics["/events"]["text"][0] == "halfway"
    plant = data.topics["/plant/connections"]  # an SSP plant's connections, (ticks, K), names and units
    np.testing.assert_array_equal(plant["value"], np.stack([m["value"] for m in written["/plant/connections"]]))
    np.testing.assert_array_equal(plant["value"][:, 0], truth["x"][:, 0] - truth["x"][:, 2])
    assert list(plant["connections"][3]) == list(PLANT_CONNECTIONS) and list(plant["units"][0]) == list(PLANT_UNITS)
    # channel information
    info = data.channels["/sensors/1"]
    assert info.schema == "dcukf.Sensor" and info.message_count == ticks // 2
    assert info.rate_hz == pytest.approx(50.0)
    assert data.channels["/truth"].rate_hz == pytest.approx(100.0)
    assert data.metadata["states"].startswith("th1") and data.status["status"] == "complete"
    assert data.attachments["synthetic.toml"] == SCENARIO_TOML


FORMAT1 = Path(__file__).parent / "data" / "format1_wac_multirate.mcap"
# the format-2 log of the same run, recorded by the same code as FORMAT1 (the wac_multirate golden fixture of that
# time, kept here: the fixture itself is re-recorded when the numbers move, this pair must stay one run)
FORMAT2 = Path(__file__).parent / "data" / "format2_wac_multirate.mcap"


def test_format_1_logs_read_as_the_same_arrays_as_format_2() -> None:
    """A log written in format 1 (JSON) and the format-2 log of the same run (recorded from the same scenario,
    seed and code) give the same arrays for every field format 1 has."""
    old, new = logs.read(FORMAT1), logs.read(FORMAT2)
    assert old.metadata["log_format"] == "1" and new.metadata["log_format"] == "2"
    assert set(old.topics) == set(new.topics)
    for topic, fields in old.topics.items():
        for name, arr in fields.items():
            other = new.topics[topic][name]
            if arr.dtype == object:
                assert list(arr) == list(other), (topic, name)
            else:
                np.testing.assert_array_equal(arr, other, err_msg=f"{topic} {name}")
    est = new.topics["/estimators/isolated/estimate"]
    assert {"sigma", "error", "lower", "upper", "nees"} <= set(est) - set(old.topics["/estimators/isolated/estimate"])
    report = logs.diff(FORMAT2, FORMAT1, rtol=0, atol=0)
    assert report.ok, report.format()
    assert sorted(report.topics["/estimators/isolated/estimate"].skipped) == [
        "error",
        "lower",
        "nees",
        "sigma",
        "upper",
    ]
    assert "not in the format-1 log" in report.format()
    # the other way round too, and two format-2 logs never skip a field
    assert logs.diff(FORMAT1, FORMAT2, rtol=0, atol=0).ok
    assert not logs.diff(FORMAT2, FORMAT2).topics["/estimators/isolated/estimate"].skipped


def test_read_only_selected_topics(run_log) -> None:
    path, written = run_log
    data = read(path, topics=["/truth", "/sensors/4"])
    assert set(data.topics) == {"/truth", "/sensors/4"}
    assert data.topics["/sensors/4"]["y"].shape == (len(written["/sensors/4"]), 2)
    assert data.channels["/estimators/isolated/estimate"].message_count == len(written["/truth"])  # counted
    with pytest.raises(LogError, match="no field 'z'.*fields: tick, t, x"):
        data.get("/truth", "z")


def test_nonfinite_values_are_kept_exactly(tmp_path) -> None:
    path = tmp_path / "nan.mcap"
    x = np.zeros((2, 3))
    x[1, 2] = np.inf
    P = np.tile(np.eye(3), (2, 1, 1))
    P[0, 0, 0] = np.nan
    with RunLog(path, metadata={}) as log:
        log.write("/estimators/e/estimate", 0, M.estimate(0, 0.0, [1, 2], x, P, [False, True]))
    est = read(path).topics["/estimators/e/estimate"]
    assert est["x"][0, 1, 2] == np.inf and np.isnan(est["P"][0, 0, 0, 0]) and est["P"][0, 0, 1, 1] == 1.0
    assert np.isnan(est["sigma"][0, 0, 0]) and est["sigma"][0, 0, 1] == 1.0
    assert np.isnan(est["error"]).all() and np.isnan(est["nees"]).all()  # no truth given
    assert est["diverged"].tolist() == [[False, True]]
    with open(path, "rb") as f:  # no state names given: the State fields are x0, x1, x2
        schema = next(iter(make_reader(f).get_summary().schemas.values()))
    assert [f.name for f in _descriptor_pool(schema.data).FindMessageTypeByName("dcukf.State").fields] == [
        "x0",
        "x1",
        "x2",
    ]


def test_same_content_gives_identical_bytes(tmp_path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_run(a, ticks=40, chunk_size=8192)
    write_run(b, ticks=40, chunk_size=8192, background=False)
    assert a.read_bytes() == b.read_bytes()


def test_many_small_chunks_read_back_completely(tmp_path) -> None:
    path = tmp_path / "chunks.mcap"
    written = write_run(path, ticks=60, chunk_size=4096)
    with open(path, "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) > 10
    data = read(path)
    assert {t: len(v["log_time"]) for t, v in data.topics.items()} == {t: len(m) for t, m in written.items()}


def test_stack_types_and_nan_padding() -> None:
    assert stack([1, 2]).dtype == np.int64 and stack([0, 0.5]).tolist() == [0.0, 0.5]  # ints mixed with floats
    assert stack([[True, False], [False, False]]).dtype == bool
    assert stack(["a", None]).tolist() == ["a", None]
    assert np.isnan(stack([1.0, None])[1])
    ragged = stack([[None, [[1, 2], [3, 4]]], [[[5]], None], [None, None], None])
    assert ragged.shape == (4, 2, 2, 2)
    np.testing.assert_array_equal(ragged[0, 1], [[1, 2], [3, 4]])
    assert ragged[1, 0, 0, 0] == 5 and np.isnan(ragged[1, 0, 0, 1]) and np.isnan(ragged[1, 0, 1]).all()
    assert np.isnan(ragged[0, 0]).all() and np.isnan(ragged[2:]).all()
    assert np.isnan(stack([[1.0, "x"], [2.0, 3.0]])[0, 1])  # a stray string counts as absent

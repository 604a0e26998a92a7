"""RunLog: finalization when the body raises, bad input, close semantics."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from dcukf.logs.errors import LogError
from dcukf.logs.reader import read
from dcukf.logs.writer import RunLog
from logs_synthetic import write_run


def _summary(path):
    with open(path, "rb") as f:
        return make_reader(f, validate_crcs=True).get_summary()


@pytest.mark.parametrize("exc, status", [(RuntimeError("fmu exploded"), "error"), (KeyboardInterrupt(), "interrupted")])
def test_file_written_in_a_body_that_raises_is_finalized_and_readable(tmp_path, exc, status) -> None:
    path = tmp_path / "interrupted.mcap"
    with pytest.raises(type(exc)):
        write_run(path, ticks=200, fail_at=37, exc=exc, chunk_size=8192)
    summary = _summary(path)
    assert summary is not None and summary.statistics.channel_message_counts  # summary + index present
    data = read(path)  # no loss: the file is complete
    assert data.complete
    np.testing.assert_array_equal(data.topics["/truth"]["tick"], np.arange(37))
    assert data.status["status"] == status
    if status == "error":
        assert "RuntimeError: fmu exploded" in data.status["detail"]
    assert int(data.status["messages"]) == sum(c.message_count for c in data.channels.values())


def test_close_is_idempotent_and_writing_after_close_fails(tmp_path) -> None:
    path = tmp_path / "c.mcap"
    log = RunLog(path, metadata={"seed": "3"})
    log.write("/truth", 0, {"tick": 0, "t": 0.0, "x": [1.0], "w": [], "u": []})
    log.close()
    size = path.stat().st_size
    log.close()
    with log:  # entering/exiting a closed log does nothing either
        pass
    assert path.stat().st_size == size
    with pytest.raises(LogError, match="closed"):
        log.write("/truth", 1, {"tick": 1, "t": 0.1, "x": [1.0], "w": [], "u": []})
    assert read(path).metadata["seed"] == "3"


def test_explicit_status_on_close(tmp_path) -> None:
    path = tmp_path / "d.mcap"
    log = RunLog(path, metadata={})
    log.event(5, "node 2 diverged", kind="divergence", tick=0, node=2)
    log.close("diverged", "node 2 at tick 0")
    data = read(path)
    assert data.status == {"status": "diverged", "detail": "node 2 at tick 0", "messages": "1", "last_log_time_ns": "5"}
    ev = data.topics["/events"]
    assert ev["kind"][0] == "divergence" and ev["node"][0] == 2 and ev["t"][0] == 5e-9


@pytest.mark.parametrize(
    "topic, msg, match",
    [
        ("/truths", {"tick": 0}, "not a dcukf log topic"),
        ("/truth", {"tick": 0, "t": 0.0, "x": [1.0]}, "lacks required field.*w"),
        ("/truth", {"tick": 0, "t": 0.0, "x": [1.0], "w": [], "u": [], "X": 1}, "unknown field.*X"),
        (
            "/sensors/1",
            {"tick": 0, "t": 0.0, "y": [1.0], "y_clean": [1.0], "sensors": ["a"], "z": object()},
            "unknown field",
        ),
    ],
)
def test_bad_messages_are_rejected_with_the_topic_named(tmp_path, topic, msg, match) -> None:
    with RunLog(tmp_path / "bad.mcap", metadata={"states": "a"}) as log:
        with pytest.raises(LogError, match=match):
            log.write(topic, 0, msg)


def test_a_protobuf_channel_needs_the_state_names(tmp_path) -> None:
    with RunLog(tmp_path / "s.mcap", metadata={}) as log:
        with pytest.raises(LogError, match="state names are unknown.*RunLog\\(states=...\\)"):
            log.write("/sensors/1", 0, {"tick": 0, "t": 0.0, "y": [1.0], "y_clean": [1.0], "sensors": ["a"]})


def test_bad_time_and_metadata_are_rejected(tmp_path) -> None:
    with RunLog(tmp_path / "t.mcap", metadata={"states": "a"}) as log:
        with pytest.raises(LogError, match="integer number of nanoseconds"):
            log.write("/truth", 0.5, {"tick": 0, "t": 0.0, "x": [1.0], "w": [], "u": []})
        with pytest.raises(LogError, match="outside 0"):
            log.write("/truth", -1, {"tick": 0, "t": 0.0, "x": [1.0], "w": [], "u": []})
        with pytest.raises(LogError, match="cannot be encoded"):
            log.write("/events", 0, {"t": 0.0, "text": "x", "bad": object()})
        log.write("/truth", np.int64(7), {"tick": 0, "t": 0.0, "x": [1.0], "w": [], "u": []})  # numpy int is fine
    with pytest.raises(LogError, match="metadata key 'seed'.*must be str"):
        RunLog(tmp_path / "m.mcap", metadata={"seed": 3})
    (tmp_path / "plain_file").write_text("not a directory")
    with pytest.raises(LogError, match="cannot create log file"):
        RunLog(tmp_path / "plain_file" / "x.mcap", metadata={})


def test_noncontiguous_arrays_and_numpy_scalars_encode(tmp_path) -> None:
    path = tmp_path / "nc.mcap"
    x = np.arange(12.0).reshape(3, 4)
    with RunLog(path, metadata={}) as log:
        log.write("/truth", 0, {"tick": np.int64(0), "t": np.float64(0.0), "x": x[:, 1], "w": x.T[0], "u": []})
    truth = read(path).topics["/truth"]
    np.testing.assert_array_equal(truth["x"][0], [1.0, 5.0, 9.0])
    np.testing.assert_array_equal(truth["w"][0], [0.0, 4.0, 8.0])


def test_an_index_entry_left_without_its_record_is_dropped_at_flush() -> None:
    """What an interrupt between ``index.extend`` and ``buf += record`` in ``add_message`` leaves behind."""
    import io

    from dcukf.logs.mcap_writer import ChunkedWriter

    stream = io.BytesIO()
    w = ChunkedWriter(stream, background=False)
    ch = w.register_channel("/events", "json", w.register_schema("s", "jsonschema", b"{}"))
    for k in range(3):
        w.add_message(ch, k, b'{"t": 0, "text": "x"}')
    w._index[ch].extend((99, len(w._buf)))  # the dangling entry
    w.finish()
    stream.seek(0)
    reader = make_reader(stream, validate_crcs=True)
    messages = list(reader.iter_messages())
    assert [m.sequence for _, _, m in messages] == [0, 1, 2]
    assert reader.get_summary().statistics.channel_message_counts == {ch: 3}


def test_event_rejects_reserved_fields(tmp_path) -> None:
    with RunLog(tmp_path / "e.mcap", metadata={}) as log:
        with pytest.raises(LogError, match="event field 't' is set by event"):
            log.event(0, "x", t=1.0)

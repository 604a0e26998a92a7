"""``RunLog``: the MCAP file of one run in log format 2 (protobuf messages for the signals, JSON for the events,
zstd chunks).

Usage::

    with RunLog("run0.mcap", metadata={"scenario": "wac_multirate", "seed": "1", "run": "0", "states": "x1,x2"},
                attachments={"wac_multirate.toml": text.encode()}) as log:
        log.write("/truth", t_ns, messages.truth(n, t, x, w, u))    # a message dict, encoded here
        log.write_encoded("/truth", t_ns, data)                      # or bytes from protowire.BatchEncoder
        log.event(t_ns, "node 3 diverged", kind="divergence", tick=n, node=3)

The state names (``states=`` or the metadata key ``states``, comma-separated) name the fields of the state
vector message (``logs.protospec``).

The file is always finalized (summary and index written), also when the body raises, Ctrl-C included; the
metadata record ``dcukf.status`` then says ``interrupted`` or ``error`` with the exception.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import orjson

from .errors import LogError
from .mcap_writer import ChunkedWriter
from .protospec import Protocol, protocol
from .protowire import encode
from .schemas import EVENTS, MESSAGE_ENCODING, PROTO_ENCODING, SCHEMA_ENCODING, Kind, kind_for_topic

LOG_FORMAT_VERSION = "2"
METADATA_NAME = "dcukf"
STATUS_NAME = "dcukf.status"
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY
_MEDIA_TYPES = {
    ".toml": "application/toml",
    ".json": "application/json",
    ".txt": "text/plain",
    ".csv": "text/csv",
    ".fmu": "application/zip",
}


def _default(obj: Any) -> Any:
    """orjson fallback: non-contiguous numpy arrays, numpy scalars of odd types, tuples of arrays."""
    if isinstance(obj, np.ndarray):
        return np.ascontiguousarray(obj, dtype=np.float64 if obj.dtype.kind == "f" else None)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__} in a log message")


class RunLog:
    """One run's MCAP log file.

    Parameters
    ----------
    path : file to create (parent directories are created).
    metadata : written as the metadata record ``"dcukf"`` (str -> str): scenario name, seed, run index,
        versions, FMU hashes, ... (see docs/log-format.md for the documented keys).
    attachments : name -> bytes, e.g. the scenario file; media type guessed from the name's suffix.
    chunk_size : uncompressed bytes per zstd chunk. level : zstd level (default -1, zstd's fast mode: on these
        logs 20 % less CPU than level 1 for the same size). background : compress in a thread.
    states : the state names (default: the metadata key ``states``, else ``x0``, ``x1``, ... from the first
        message that holds a state vector).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str],
        attachments: Mapping[str, bytes] | None = None,
        chunk_size: int = 1 << 20,
        level: int = -1,
        background: bool = True,
        states: Sequence[str] | None = None,
    ) -> None:
        self.path = Path(path)
        meta = {}
        for key, value in metadata.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise LogError(
                    f"{self.path}: metadata key {key!r} has value {value!r} of type "
                    f"{type(value).__name__}; metadata keys and values must be str"
                )
            meta[key] = value
        meta["log_format"] = LOG_FORMAT_VERSION
        if states is None and meta.get("states"):
            states = [x.strip() for x in meta["states"].split(",")]
        self._states = None if states is None else tuple(str(x) for x in states)
        files = dict(attachments or {})
        for name, data in files.items():
            if not isinstance(name, str) or not isinstance(data, (bytes, bytearray, memoryview)):
                raise LogError(
                    f"{self.path}: attachment {name!r} must map a str name to bytes, got {type(data).__name__}"
                )
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise LogError(f"cannot create log file {self.path}: {exc.strerror or exc}") from exc
        self._writer = ChunkedWriter(self._file, chunk_size=chunk_size, level=level, background=background)
        self._add = self._writer.add_message
        self._channels: dict[str, int] = {}
        self._kinds: dict[str, Kind] = {}
        self._schema_ids: dict[str, int] = {}
        self._protocol: Protocol | None = None
        self._closed = False
        self._last_time = 0
        self._writer.add_metadata(METADATA_NAME, meta)
        for name, data in files.items():
            media = _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")
            self._writer.add_attachment(name, media, bytes(data))

    # ---------------------------------------------------------------- writing
    def write(self, topic: str, t_ns: int, msg: Mapping[str, Any]) -> None:
        """Append ``msg`` (a message dict as ``logs.messages`` builds it; numpy arrays allowed) to ``topic`` at
        log time ``t_ns`` (integer nanoseconds of simulated time). The topic's schema is registered, and the
        message checked for its required fields, on its first write."""
        channel = self._channels.get(topic)
        if channel is None or self._closed:
            channel = self._register(topic, msg)
        kind = self._kinds[topic]
        try:
            if kind.message is not None:
                data = encode(self._protocol.messages, self._protocol.messages[kind.message], msg)
            else:
                data = orjson.dumps(msg, default=_default, option=_OPTIONS)
        except (TypeError, LogError) as exc:  # orjson.JSONEncodeError is a TypeError
            raise LogError(f"{self.path}: message on {topic!r} at t_ns={t_ns} cannot be encoded: {exc}") from exc
        self._append(topic, channel, t_ns, data)

    def write_encoded(self, topic: str, t_ns: int, data: bytes) -> None:
        """Append an already encoded message (``protowire.BatchEncoder``, or JSON bytes for ``/events``) to
        ``topic``. The channel is registered on its first write; the bytes are not checked."""
        channel = self._channels.get(topic)
        if channel is None or self._closed:
            channel = self._register(topic, None)
        self._append(topic, channel, t_ns, data)

    def _append(self, topic: str, channel: int, t_ns: int, data: bytes) -> None:
        if t_ns.__class__ is not int or t_ns < 0:
            t_ns = self._check_time(topic, t_ns)
        if t_ns > self._last_time:
            self._last_time = t_ns
        try:
            self._add(channel, t_ns, data)
        except Exception as exc:
            raise self._write_error(exc) from exc

    @property
    def protocol(self) -> Protocol | None:
        """The protobuf messages of this log (None until the state names are known)."""
        if self._protocol is None and self._states is not None:
            self._protocol = protocol(self._states)
        return self._protocol

    def event(self, t_ns: int, text: str, **fields: Any) -> None:
        """Write a free-form event on ``/events`` (``kind="divergence"|"error"|"interruption"|...``,
        ``tick=...`` and any other JSON-encodable fields)."""
        if "t" in fields:
            raise LogError(f"{self.path}: event field 't' is set by event() from t_ns; got fields {sorted(fields)}")
        msg = {"t": int(t_ns) / 1e9, "text": str(text), **fields}
        self.write(EVENTS.example, int(t_ns), msg)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an extra metadata record ``name`` (str -> str) now."""
        if self._closed:
            raise LogError(f"{self.path}: log is closed; cannot add metadata {name!r}")
        try:
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        except Exception as exc:
            raise self._write_error(exc) from exc

    @property
    def messages_written(self) -> int:
        return self._writer.message_count

    # ---------------------------------------------------------------- closing
    def close(self, status: str = "complete", detail: str = "") -> None:
        """Finalize the file: write the ``dcukf.status`` metadata record (``status``, ``detail``, message
        count), the summary, the index and the footer. Idempotent: later calls do nothing."""
        if self._closed:
            return
        self._closed = True
        interrupt: BaseException | None = None
        try:
            while True:  # finish even if Ctrl-C arrives meanwhile; re-raise it afterwards
                try:
                    self._writer.flush_chunk()
                    self._writer.add_metadata(
                        STATUS_NAME,
                        {
                            "status": status,
                            "detail": detail,
                            "messages": str(self._writer.message_count),
                            "last_log_time_ns": str(self._last_time),
                        },
                    )
                    self._writer.finish()
                    break
                except KeyboardInterrupt as exc:
                    interrupt = exc
        except Exception as exc:
            self._writer.abandon()
            raise LogError(f"{self.path}: could not finalize the log: {exc}") from exc
        finally:
            self._file.close()
        if interrupt is not None:
            raise interrupt

    def __enter__(self) -> RunLog:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted", "KeyboardInterrupt")
        else:
            self.close("error", f"{exc_type.__name__}: {exc}")

    # ---------------------------------------------------------------- internals
    def _register(self, topic: str, msg: Mapping[str, Any] | None) -> int:
        if self._closed:
            raise LogError(f"{self.path}: log is closed; cannot write to {topic!r}")
        if not isinstance(topic, str):
            raise LogError(f"{self.path}: topic must be a str, got {topic!r}")
        kind = kind_for_topic(topic)
        if msg is not None:
            if not isinstance(msg, Mapping):
                raise LogError(f"{self.path}: message on {topic!r} must be a mapping, got {type(msg).__name__}")
            missing = [k for k in kind.required if msg.get(k) is None]
            if missing:
                raise LogError(
                    f"{self.path}: first message on {topic!r} ({kind.name}) lacks required field(s) "
                    f"{', '.join(missing)}; required: {', '.join(kind.required)}"
                )
        if kind.message is not None and self.protocol is None:
            n = _state_dim(msg)
            if n is None:
                raise LogError(
                    f"{self.path}: the state names are unknown when {topic!r} is first written; give "
                    "RunLog(states=...) or the metadata key 'states'"
                )
            self._states = tuple(f"x{i}" for i in range(n))
        schema_id = self._schema_ids.get(kind.name)
        try:
            if schema_id is None:
                if kind.message is not None:
                    schema_id = self._writer.register_schema(kind.name, PROTO_ENCODING, self.protocol.descriptor_set())
                else:
                    schema_id = self._writer.register_schema(kind.name, SCHEMA_ENCODING, kind.schema_bytes())
                self._schema_ids[kind.name] = schema_id
            encoding = PROTO_ENCODING if kind.message is not None else MESSAGE_ENCODING
            channel = self._writer.register_channel(topic, encoding, schema_id)
        except Exception as exc:
            raise self._write_error(exc) from exc
        self._channels[topic] = channel
        self._kinds[topic] = kind
        return channel

    def _check_time(self, topic: str, t_ns: Any) -> int:
        if isinstance(t_ns, (bool, np.bool_)) or not isinstance(t_ns, (int, np.integer)):
            raise LogError(
                f"{self.path}: log time of a message on {topic!r} must be an integer number of "
                f"nanoseconds, got {t_ns!r} ({type(t_ns).__name__})"
            )
        t_ns = int(t_ns)
        if not 0 <= t_ns < 2**64:
            raise LogError(f"{self.path}: log time {t_ns} ns on {topic!r} is outside 0 .. 2**64-1")
        return t_ns

    def _write_error(self, exc: BaseException) -> LogError:
        if self._closed:
            return LogError(f"{self.path}: log is closed; nothing more can be written")
        return LogError(f"{self.path}: writing the log failed: {exc}")


def _state_dim(msg: Mapping[str, Any] | None) -> int | None:
    """The length of the first state vector in ``msg`` (truth ``x`` or the first node's ``x``), if any."""
    if msg is None:
        return None
    x = msg.get("x")
    if x is None and msg.get("nodes"):
        node = msg["nodes"][0]
        x = node.get("x") if isinstance(node, Mapping) else None
    return None if x is None else int(np.size(x))


def write_batch(logs: Sequence[RunLog | None], topic: str, t_ns: int, data: Sequence[bytes]) -> None:
    """Append ``data[b]`` (encoded messages) to ``logs[b]`` on ``topic`` at ``t_ns``, skipping the logs that
    are None: ``RunLog.write_encoded`` for a whole batch, with the per-message work kept to the framing."""
    if t_ns.__class__ is not int or t_ns < 0:
        for log in logs:
            if log is not None:
                t_ns = log._check_time(topic, t_ns)
                break
    for log, msg in zip(logs, data):
        if log is None:
            continue
        channel = log._channels.get(topic)
        if channel is None or log._closed:
            log.write_encoded(topic, t_ns, msg)
        else:
            log._append(topic, channel, t_ns, msg)

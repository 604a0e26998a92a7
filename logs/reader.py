"""``read(path)``: a dcukf MCAP log as numpy arrays per topic and field, with recovery of damaged files.

The file is walked once in file order with the ``mcap`` package's linear ``StreamReader`` (chunks are
decompressed and their records parsed here), every message is JSON-decoded once per topic, and each field is
stacked over messages into one array (axis 0 = message). A damaged file is read as far as possible:

* a chunk whose data is corrupt (zstd or CRC failure) is skipped; the message-index records that follow it
  say how many messages of which topic it held;
* a record that cannot be parsed (truncated file, corrupt length) ends the linear walk; if the file's summary
  section is intact, reading resumes at the next chunk listed in the chunk index;
* with an intact summary the number of lost messages per topic is exact (statistics record), otherwise the
  messages of the chunk being written when the file was cut are lost and their number is unknown.

``read`` raises :class:`logs.errors.CorruptLogError` (carrying the partial data) for a damaged file unless
``recover=True``, in which case the returned ``LogData.loss`` describes what was lost.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader

from .errors import CorruptLogError, LogError
from .protospec import protocol_from_descriptor_set
from .protowire import decode_many
from .schemas import NETWORK, PROTO_ENCODING, Kind, kind_by_name
from .writer import METADATA_NAME, STATUS_NAME

MAGIC = b"\x89MCAP0\r\n"
_REC_HEAD = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQQ")
_FOOTER = struct.Struct("<BQQQI")  # opcode, length (20), summary_start, summary_offset_start, crc
LOG_TIME = "log_time"  # the extra field every topic carries: MCAP log time, int64 ns


@dataclass(frozen=True)
class ChannelInfo:
    """One channel as read: topic, schema name, messages read, first and last log time (ns)."""

    topic: str
    schema: str
    message_encoding: str
    message_count: int
    first_ns: int
    last_ns: int

    @property
    def rate_hz(self) -> float:
        """Average message rate, 1/s (NaN with fewer than two messages or zero time span)."""
        span = self.last_ns - self.first_ns
        return (self.message_count - 1) / (span * 1e-9) if self.message_count > 1 and span > 0 else float("nan")


@dataclass
class Loss:
    """What could not be read from a damaged file."""

    path: Path
    file_size: int
    bytes_read: int  # end of the last record read before the linear walk stopped (= file_size when it did not)
    finalized: bool  # the file has its footer (the writer finished)
    fatal: str | None = None  # why the linear walk stopped early
    damaged_chunks: list[str] = field(default_factory=list)  # one description per skipped chunk
    lost_messages: dict[str, int] = field(default_factory=dict)  # topic -> messages known to be lost
    lost_unknown: bool = False  # some messages were lost but their number is unknown
    messages_read: int = 0
    resumed_chunks: int = 0  # chunks read through the index after the walk stopped

    @property
    def lost_total(self) -> int:
        return sum(self.lost_messages.values())

    def describe(self) -> str:
        """A few lines saying what was read and what was lost."""
        lines = [
            f"{self.path}: damaged MCAP log: read {self.messages_read} messages, linear read stopped at "
            f"byte {self.bytes_read} of {self.file_size}"
            + ("" if self.bytes_read < self.file_size else " (end of file)")
        ]
        if not self.finalized:
            lines.append("  the file has no footer/summary: the writer did not finish (process killed or disk full?)")
        if self.fatal:
            lines.append(f"  stopped by: {self.fatal}")
        if self.resumed_chunks:
            lines.append(f"  resumed through the chunk index: {self.resumed_chunks} more chunk(s) read")
        for d in self.damaged_chunks:
            lines.append(f"  skipped {d}")
        if self.lost_messages:
            per = ", ".join(f"{t}: {n}" for t, n in sorted(self.lost_messages.items()))
            lines.append(f"  lost {self.lost_total} message(s): {per}")
        if self.lost_unknown:
            lines.append("  messages after the last complete chunk are lost; their number is unknown")
        if not self.lost_messages and not self.lost_unknown:
            lines.append("  no message was lost")
        return "\n".join(lines)


@dataclass
class LogData:
    """A run log read into memory.

    ``topics[topic][field]``: numpy array stacked over the topic's messages in file order (axis 0); every
    topic also has ``log_time`` (int64 ns). ``metadata``: the ``dcukf`` metadata record; ``status``: the
    ``dcukf.status`` record written at close (empty if the writer never finished); ``other_metadata``: any
    other metadata records by name; ``attachments``: name -> bytes; ``channels``: topic -> ChannelInfo;
    ``loss``: None when the whole file was read, else what was lost.
    """

    path: Path
    metadata: dict[str, str]
    status: dict[str, str]
    other_metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    topics: dict[str, dict[str, np.ndarray]]
    channels: dict[str, ChannelInfo]
    loss: Loss | None = None

    @property
    def complete(self) -> bool:
        return self.loss is None

    def kind(self, topic: str) -> Kind | None:
        """The dcukf channel kind of ``topic`` (from its schema name), None for a foreign channel."""
        info = self.channels.get(topic)
        return kind_by_name(info.schema) if info else None

    def get(self, topic: str, name: str) -> np.ndarray:
        """``topics[topic][name]`` with an error naming the valid topics / fields."""
        if topic not in self.topics:
            raise LogError(f"{self.path}: no topic {topic!r}; topics read: {', '.join(self.topics) or 'none'}")
        fields = self.topics[topic]
        if name not in fields:
            raise LogError(f"{self.path}: topic {topic!r} has no field {name!r}; fields: {', '.join(fields)}")
        return fields[name]


def read(path: str | os.PathLike[str], topics: Iterable[str] | None = None, *, recover: bool = False) -> LogData:
    """Read the run log at ``path``: all topics, or only ``topics`` (exact names).

    Raises LogError for a file that is missing or not MCAP, CorruptLogError (with ``.partial`` and
    ``.loss``) for a truncated or corrupt one unless ``recover`` is True.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    scan = _Scan(path, wanted)
    scan.run()
    data = LogData(
        path=path,
        metadata=dict(scan.metadata.get(METADATA_NAME, {})),
        status=dict(scan.metadata.get(STATUS_NAME, {})),
        other_metadata={k: v for k, v in scan.metadata.items() if k not in (METADATA_NAME, STATUS_NAME)},
        attachments=scan.attachments,
        topics=scan.decode(),
        channels=scan.channel_infos(),
        loss=scan.loss(),
    )
    if data.loss is not None and not recover:
        raise CorruptLogError(data.loss.describe(), partial=data, loss=data.loss)
    return data


def scan_messages(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
) -> tuple[dict[str, ChannelInfo], dict[str, list[bytes]], Loss | None, dict, dict]:
    """Walk the file without decoding: (channels, raw JSON messages of ``topics`` (all if None), loss,
    metadata records by name, attachments). Used by inspection, which decodes only what it needs."""
    scan = _Scan(Path(path), None if topics is None else set(topics))
    scan.run()
    raw = {scan.channels[c].topic: d for c, d in scan.data.items()}
    return scan.channel_infos(), raw, scan.loss(), scan.metadata, scan.attachments


# ------------------------------------------------------------------------------------------------ scanning
class _Scan:
    def __init__(self, path: Path, wanted: set[str] | None) -> None:
        self.path = path
        self.wanted = wanted
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.keep: dict[int, bool] = {}
        self.times: dict[int, list[int]] = {}
        self.data: dict[int, list[bytes]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.stats: Statistics | None = None
        self.summary = None
        self.size = 0
        self.bytes_read = 0
        self.fatal: str | None = None
        self.finalized = False
        self.data_end = False  # the Data End record was read: the data section is complete
        self.damaged: list[str] = []
        self.index_lost: dict[int, int] = {}
        self.orphans = 0  # messages on channels never defined
        self.resumed = 0
        self._after_bad_chunk = False
        self._seen_chunks: set[int] = set()
        self._dctx = zstandard.ZstdDecompressor()

    # --------------------------------------------------------------------------------- walk
    def run(self) -> None:
        try:
            self.size = self.path.stat().st_size
            f = open(self.path, "rb")
        except OSError as exc:
            raise LogError(f"cannot open log file {self.path}: {exc.strerror or exc}") from exc
        with f:
            head = f.read(len(MAGIC))
            if head != MAGIC:
                what = "empty" if not head else f"starts with {head!r}"
                raise LogError(f"{self.path} is not an MCAP file ({what}; expected the MCAP magic {MAGIC!r})")
            self.summary = self._read_summary(f)
            f.seek(0)
            reader = StreamReader(f, emit_chunks=True, record_size_limit=self.size)
            pos = len(MAGIC)
            try:
                for record in reader.records:
                    end = f.tell()
                    self._handle(record, pos)
                    pos = end
                self.bytes_read = self.size
            except Exception as exc:  # any parse failure ends the linear walk; report where and why
                self.bytes_read = pos
                self.fatal = self._describe_failure(f, pos, exc)
                self._resume(f, pos)

    def _handle(self, record: Any, offset: int) -> None:
        if isinstance(record, MessageIndex):
            if self._after_bad_chunk:
                self.index_lost[record.channel_id] = self.index_lost.get(record.channel_id, 0) + len(record.records)
            return
        self._after_bad_chunk = False
        if isinstance(record, Chunk):
            self._chunk(record, offset)
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self._channel(record)
        elif isinstance(record, Message):
            self._message(record.channel_id, record.log_time, record.data)
        elif isinstance(record, Metadata):
            self.metadata.setdefault(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            self.attachments[record.name] = bytes(record.data)
        elif isinstance(record, Statistics):
            self.stats = record
        elif isinstance(record, Footer):
            self.finalized = True
        elif isinstance(record, DataEnd):
            self.data_end = True

    def _channel(self, channel: Channel) -> None:
        if channel.id not in self.channels:
            self.channels[channel.id] = channel
            self.keep[channel.id] = self.wanted is None or channel.topic in self.wanted
            self.times[channel.id] = []
            if self.keep[channel.id]:
                self.data[channel.id] = []

    def _message(self, channel_id: int, log_time: int, data: bytes) -> None:
        times = self.times.get(channel_id)
        if times is None:
            self.orphans += 1
            return
        times.append(log_time)
        if self.keep[channel_id]:
            self.data[channel_id].append(data)

    def _chunk(self, chunk: Chunk, offset: int) -> bool:
        """Take the messages of one chunk; False (and a note in ``damaged``) if it is damaged."""
        self._seen_chunks.add(offset)
        try:
            records = self._chunk_records(chunk)
        except Exception as exc:
            t0, t1 = chunk.message_start_time * 1e-9, chunk.message_end_time * 1e-9
            self.damaged.append(f"damaged chunk at byte {offset} (messages from t={t0:.6g} s to t={t1:.6g} s): {exc}")
            self._after_bad_chunk = True
            return False
        for record in records:
            if record[0] == Opcode.MESSAGE:
                self._message(record[1], record[2], record[3])
            elif record[0] == Opcode.SCHEMA:
                self.schemas[record[1].id] = record[1]
            else:
                self._channel(record[1])
        return True

    def _chunk_records(self, chunk: Chunk) -> list[tuple]:
        """Decompress, check the CRC and parse a chunk completely (so a damaged one yields nothing)."""
        if chunk.compression == "zstd":
            data = self._dctx.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "":
            data = chunk.data
        elif chunk.compression == "lz4":
            import lz4.frame  # optional, only for foreign files

            data = lz4.frame.decompress(chunk.data)
        else:
            raise LogError(f"unsupported chunk compression {chunk.compression!r}")
        if len(data) != chunk.uncompressed_size:
            raise LogError(f"decompressed to {len(data)} bytes, expected {chunk.uncompressed_size}")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise LogError("CRC mismatch of the uncompressed records")
        out: list[tuple] = []
        pos, n = 0, len(data)
        unpack_head, unpack_msg = _REC_HEAD.unpack_from, _MSG_HEAD.unpack_from
        keep, channels = self.keep, self.channels
        while pos < n:
            op, length = unpack_head(data, pos)
            body = pos + 9
            end = body + length
            if end > n:
                raise LogError(f"record at chunk offset {pos} overruns the chunk")
            if op == Opcode.MESSAGE:
                channel_id, _seq, log_time, _pub = unpack_msg(data, body)
                payload = data[body + 22 : end] if keep.get(channel_id, channel_id not in channels) else b""
                out.append((Opcode.MESSAGE, channel_id, log_time, payload))
            elif op == Opcode.SCHEMA:
                out.append((Opcode.SCHEMA, Schema.read(ReadDataStream(io.BytesIO(data[body:end])))))
            elif op == Opcode.CHANNEL:
                channel = Channel.read(ReadDataStream(io.BytesIO(data[body:end])))
                out.append((Opcode.CHANNEL, channel))
                if channel.id not in channels:  # defined in this chunk: decide now whether to keep payloads
                    keep[channel.id] = self.wanted is None or channel.topic in self.wanted
            pos = end
        return out

    # --------------------------------------------------------------------------------- damage handling
    def _read_summary(self, f: io.BufferedReader) -> Any:
        """The summary section if the footer is present and its CRC checks out, else None."""
        tail = len(MAGIC) + _FOOTER.size
        if self.size < 2 * len(MAGIC) + _FOOTER.size:
            return None
        try:
            f.seek(self.size - tail)
            footer = f.read(tail)
            if footer[-len(MAGIC) :] != MAGIC:
                return None
            op, length, start, offset_start, crc = _FOOTER.unpack_from(footer)
            if op != Opcode.FOOTER or length != 20 or start == 0 or start >= self.size - tail:
                return None
            if crc:
                f.seek(start)
                body = f.read(self.size - tail - start)
                if zlib.crc32(footer[: -len(MAGIC) - 4], zlib.crc32(body)) != crc:
                    return None
            f.seek(0)
            summary = SeekingReader(f, record_size_limit=self.size).get_summary()
        except Exception:
            return None
        finally:
            f.seek(0)
        return summary

    def _describe_failure(self, f: io.BufferedReader, pos: int, exc: Exception) -> str:
        try:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                return f"the file ends {self.size - pos} byte(s) into a record header (truncated)"
            op, length = _REC_HEAD.unpack(head)
            try:
                name = Opcode(op).name
            except ValueError:
                return f"invalid record opcode 0x{op:02x} at byte {pos} (corrupt data)"
            have = self.size - pos - 9
            if length > have:
                return (
                    f"the file ends inside a {name} record at byte {pos}: {have} of {length} bytes present (truncated)"
                )
            return f"cannot parse the {name} record at byte {pos}: {type(exc).__name__}: {exc}"
        except Exception:  # pragma: no cover - describing must never fail
            return f"{type(exc).__name__}: {exc} at byte {pos}"

    def _resume(self, f: io.BufferedReader, pos: int) -> None:
        """After a fatal parse error, read the chunks, metadata and attachments that the (intact) summary
        indexes beyond the failure point."""
        if self.summary is None:
            return
        for schema in self.summary.schemas.values():
            self.schemas.setdefault(schema.id, schema)
        for channel in self.summary.channels.values():
            self._channel(channel)
        self.stats = self.summary.statistics
        self.finalized = True
        for index in self.summary.chunk_indexes:
            if index.chunk_start_offset < pos or index.chunk_start_offset in self._seen_chunks:
                continue
            try:
                f.seek(index.chunk_start_offset + 9)
                chunk = Chunk.read(ReadDataStream(f))
            except Exception as exc:
                self.damaged.append(f"unreadable chunk at byte {index.chunk_start_offset}: {exc}")
                continue
            self.resumed += self._chunk(chunk, index.chunk_start_offset)
        for kind, indexes in (
            ("metadata", self.summary.metadata_indexes),
            ("attachment", self.summary.attachment_indexes),
        ):
            for index in indexes:
                if index.offset < pos:
                    continue
                try:
                    f.seek(index.offset + 9)
                    stream = ReadDataStream(f)
                    record = Metadata.read(stream) if kind == "metadata" else Attachment.read(stream)
                    self._handle(record, index.offset)
                except Exception as exc:
                    self.damaged.append(f"unreadable {kind} record at byte {index.offset}: {exc}")

    def loss(self) -> Loss | None:
        read_counts = {c: len(t) for c, t in self.times.items()}
        damaged = bool(self.fatal or self.damaged or not self.finalized or self.orphans)
        if not damaged:
            return None
        lost: dict[str, int] = {}
        unknown = False
        if self.stats is not None:
            for cid, expected in self.stats.channel_message_counts.items():
                missing = expected - read_counts.get(cid, 0)
                if missing > 0:
                    topic = self.channels[cid].topic if cid in self.channels else f"<channel {cid}>"
                    lost[topic] = missing
        else:
            for cid, count in self.index_lost.items():
                topic = self.channels[cid].topic if cid in self.channels else f"<channel {cid}>"
                lost[topic] = lost.get(topic, 0) + count
            unknown = (bool(self.fatal) or not self.finalized) and not self.data_end
        if self.orphans and self.stats is None:
            lost["<messages on undefined channels>"] = self.orphans
        return Loss(
            path=self.path,
            file_size=self.size,
            bytes_read=self.bytes_read,
            finalized=self.finalized,
            fatal=self.fatal,
            damaged_chunks=list(self.damaged),
            lost_messages=lost,
            lost_unknown=unknown,
            messages_read=sum(read_counts.values()),
            resumed_chunks=self.resumed,
        )

    # --------------------------------------------------------------------------------- results
    def channel_infos(self) -> dict[str, ChannelInfo]:
        out = {}
        for cid, channel in self.channels.items():
            times = self.times[cid]
            schema = self.schemas.get(channel.schema_id)
            out[channel.topic] = ChannelInfo(
                topic=channel.topic,
                schema=schema.name if schema else "",
                message_encoding=channel.message_encoding,
                message_count=len(times),
                first_ns=min(times) if times else 0,
                last_ns=max(times) if times else 0,
            )
        return out

    def decode(self) -> dict[str, dict[str, np.ndarray]]:
        out: dict[str, dict[str, np.ndarray]] = {}
        for cid, raw in self.data.items():
            channel = self.channels[cid]
            schema = self.schemas.get(channel.schema_id)
            kind = kind_by_name(schema.name) if schema else None
            where = f"{self.path}: {channel.topic}"
            if channel.message_encoding == "json":
                out[channel.topic] = decode_messages(raw, self.times[cid], kind, where)
            elif channel.message_encoding == PROTO_ENCODING and schema is not None:
                try:
                    out[channel.topic] = decode_protobuf(raw, self.times[cid], schema.name, schema.data, kind, where)
                except LogError:
                    if kind is not None:
                        raise
                    # another writer's protobuf channel with types dcukf does not decode: left out, as other
                    # message encodings are
        return out


# ------------------------------------------------------------------------------------------------ decoding
def decode_protobuf(
    raw: list[bytes], times: list[int], schema_name: str, schema_data: bytes, kind: Kind | None, where: str
) -> dict[str, np.ndarray]:
    """Decode protobuf messages of schema ``schema_name`` (a FileDescriptorSet in ``schema_data``) and stack
    every field over messages: numbers by the message layout of ``logs.protowire``, with the dcukf kinds mapped
    to the fields of format 1 (``nodes`` ids, per-node ``x``, ``P`` (n, n), ...; see docs/log-format.md)."""
    types, why = _descriptor_types(schema_data)
    if why is not None or schema_name not in types:
        raise LogError(
            f"{where}: cannot decode the protobuf schema {schema_name!r}: "
            f"{why or 'the message is not in its FileDescriptorSet'}"
        )
    try:
        leaves, m = decode_many(types, types[schema_name], raw)
    except LogError as exc:
        raise LogError(f"{where}: {exc}") from None
    fields = _stack_leaves(leaves, m, kind)
    if kind is not None:
        for name in ("w", "u") if kind.message == "Truth" else ():
            fields.setdefault(name, np.zeros((m, 0)))
    fields[LOG_TIME] = np.asarray(times, dtype=np.int64)
    if kind is not None:
        for name in kind.square:
            _unflatten_square(fields, name)
    return fields


_TYPES_CACHE: dict[bytes, tuple[dict, str | None]] = {}


def _descriptor_types(data: bytes) -> tuple[dict, str | None]:
    hit = _TYPES_CACHE.get(data)
    if hit is None:
        hit = _TYPES_CACHE[data] = protocol_from_descriptor_set(data)
    return hit


def _field_name(path: tuple[str, ...], kind: Kind | None) -> tuple[str, int | None]:
    """The stacked field of a leaf path, and for the links of a network message the column (0 sender,
    1 receiver) of ``links``."""
    if kind is not None and kind.message is not None:
        if path == ("nodes", "id"):
            return "nodes", None
        if kind is NETWORK and path[0] == "links":
            if path[1] in ("sender", "receiver"):
                return "links", 0 if path[1] == "sender" else 1
            return path[1], None
        if path[0] == "nodes" and len(path) > 1:
            return ".".join(path[1:]), None
    return ".".join(path), None


def _stack_leaves(leaves: dict, m: int, kind: Kind | None) -> dict[str, np.ndarray]:
    """Dense arrays (axis 0 = message) from the decoded leaves; NaN (or None for strings) where a message
    lacks a value; integers and booleans stay exact when every message has them."""
    groups: dict[str, list[tuple[np.ndarray, np.ndarray, str, np.ndarray]]] = {}
    per_node: set[str] = set()
    n_nodes = 1 + max((int(base[0]) for _, base, _, _, _ in leaves.get(("nodes", "id"), ())), default=-1)
    for path, parts in leaves.items():
        name, column = _field_name(path, kind)
        if path[0] == "nodes" and len(path) > 1:
            per_node.add(name)
        for rows, base, tail, code, vals in parts:
            k = vals.shape[1]
            full = np.hstack([np.broadcast_to(np.asarray(base, dtype=np.intp), (k, len(base))), tail])
            if column is not None:
                full = np.hstack([full, np.full((k, 1), column, dtype=np.intp)])
            groups.setdefault(name, []).append((rows, full, code, vals))
    out: dict[str, np.ndarray] = {}
    for name, parts in groups.items():
        depth = max(ix.shape[1] for _, ix, _, _ in parts)
        dims = [0] * depth
        for _, ix, _, _ in parts:
            if ix.size:
                top = ix.max(axis=0) + 1
                for a in range(ix.shape[1]):
                    dims[a] = max(dims[a], int(top[a]))
        if name in per_node and depth:  # every node of the message has an entry, NaN where it lacks the field
            dims[0] = max(dims[0], n_nodes)
        codes = {c for _, _, c, _ in parts}
        if "s" in codes:
            out[name] = _string_field(parts, m, depth, n_nodes if name in per_node else 0)
            continue
        shape = (m, *dims)
        values = np.full(shape, np.nan)
        filled = np.zeros(shape, dtype=bool)
        for rows, ix, _, vals in parts:
            if ix.shape[1] < depth:
                ix = np.hstack([ix, np.zeros((ix.shape[0], depth - ix.shape[1]), dtype=np.intp)])
            where = (rows[:, None], *(ix[:, a][None, :] for a in range(depth)))
            values[where] = vals
            filled[where] = True
        if codes <= {"I", "i"} and filled.all():
            out[name] = values.astype(np.int64)
        elif codes == {"b"} and filled.all():
            out[name] = values.astype(bool)
        else:
            out[name] = values
    return out


def _string_field(parts: list, m: int, depth: int, n_nodes: int) -> np.ndarray:
    """Strings as an object array (m,): a list per message (repeated strings), per node a list of lists (None
    for a node without them)."""
    cells: list[dict] = [{} for _ in range(m)]
    for rows, ix, _, vals in parts:
        key = tuple(int(v) for v in ix[0])
        for r, v in zip(rows.tolist(), vals[:, 0]):
            cells[r][key] = v
    out = np.empty(m, dtype=object)
    for r, cell in enumerate(cells):
        if not cell:
            out[r] = [None] * n_nodes if n_nodes else None
        elif depth == 1:
            out[r] = [cell[k] for k in sorted(cell)]
        elif depth == 0:
            out[r] = cell[()]
        else:
            nodes = max(n_nodes, 1 + max(k[0] for k in cell))
            per = [[cell[k] for k in sorted(cell) if k[0] == i] or None for i in range(nodes)]
            out[r] = per
    return out


def decode_messages(raw: list[bytes], times: list[int], kind: Kind | None, where: str) -> dict[str, np.ndarray]:
    """JSON-decode ``raw`` messages once and stack every field over messages (see ``stack``)."""
    try:
        messages = orjson.loads(b"[" + b",".join(raw) + b"]")
    except orjson.JSONDecodeError:
        for i, item in enumerate(raw):
            try:
                orjson.loads(item)
            except orjson.JSONDecodeError as exc:
                raise LogError(f"{where}: message {i} (log time {times[i]} ns) is not valid JSON: {exc}") from exc
        raise
    keys: dict[str, None] = {}
    for m in messages:
        if not isinstance(m, dict):
            raise LogError(f"{where}: a message is a JSON {type(m).__name__}, expected an object")
        keys.update(dict.fromkeys(m))
    fields = {k: stack([m.get(k) for m in messages]) for k in keys}
    fields[LOG_TIME] = np.asarray(times, dtype=np.int64)
    if kind is not None:
        for name in kind.square:
            _unflatten_square(fields, name)
    return fields


def _unflatten_square(fields: dict[str, np.ndarray], name: str) -> None:
    """Reshape a row-major flattened n x n field (..., n*n) to (..., n, n), n from the last axis of x."""
    arr, x = fields.get(name), fields.get("x")
    if arr is None or x is None or arr.dtype.kind != "f" or x.ndim < 1:
        return
    n = x.shape[-1]
    if arr.shape[-1] == n * n:
        fields[name] = arr.reshape(arr.shape[:-1] + (n, n))


def stack(values: list[Any]) -> np.ndarray:
    """Stack decoded JSON values (one per message) into an array with axis 0 = message.

    Booleans -> bool, integers -> int64, numbers -> float64 with NaN for null / absent entries; ragged numeric
    values are padded with NaN to the largest shape (e.g. per-node diagnostics present at some nodes only);
    strings and other values -> object array of the decoded values.
    """
    leaf = _first_leaf(values)
    if isinstance(leaf, str) or isinstance(leaf, dict):
        out = np.empty(len(values), dtype=object)
        for i, v in enumerate(values):
            out[i] = v
        return out
    if isinstance(leaf, bool):
        try:
            arr = np.array(values, dtype=bool)
            if arr.dtype == bool and _no_none(values):
                return arr
        except (ValueError, TypeError):
            pass
        return _float_stack(values)  # booleans with gaps: 1.0 / 0.0 / NaN
    if isinstance(leaf, int):
        try:
            arr = np.array(values)  # ints -> int64; ints mixed with floats -> float64; gaps -> object
            if arr.dtype.kind in "if":
                return arr.astype(np.int64 if arr.dtype.kind == "i" else np.float64, copy=False)
        except (ValueError, TypeError, OverflowError):
            pass
    return _float_stack(values)


def _float_stack(values: list[Any]) -> np.ndarray:
    # per-node lists with null entries (diagnostics) cannot be rectangular: skip the doomed attempt
    gaps = any(v.__class__ is list and None in v for v in values)
    if not gaps:
        try:
            return np.array(values, dtype=np.float64)
        except (ValueError, TypeError):
            pass
    trees = [_tree(v) for v in values]  # each value converted once, as deep as needed
    shape: tuple[int, ...] = ()
    for tree in trees:
        shape = _merge(shape, _tree_shape(tree))
    out = np.full((len(values),) + shape, np.nan)
    for i, tree in enumerate(trees):
        _assign(out, i, tree)
    return out


def _tree(v: Any) -> Any:
    """A value as an ndarray where it is rectangular, else a list of subtrees (None stays None)."""
    if v is None:
        return None
    if not isinstance(v, list):
        try:
            return np.asarray(float(v))
        except (ValueError, TypeError):
            return None  # a non-number where numbers are expected counts as absent
    try:
        return np.asarray(v, dtype=np.float64)
    except (ValueError, TypeError):
        return [_tree(item) for item in v]


def _tree_shape(tree: Any) -> tuple[int, ...]:
    if tree is None:
        return ()
    if isinstance(tree, np.ndarray):
        return tree.shape
    shapes = [_tree_shape(item) for item in tree if item is not None]
    if not shapes:
        return (len(tree),)
    rank = len(shapes[0])
    if all(len(sh) == rank for sh in shapes):
        return (len(tree),) + tuple(map(max, *shapes)) if rank and len(shapes) > 1 else (len(tree),) + shapes[0]
    inner: tuple[int, ...] = ()
    for sh in shapes:
        inner = _merge(inner, sh)
    return (len(tree),) + inner


def _first_leaf(values: Any) -> Any:
    stack_ = [values]
    while stack_:
        v = stack_.pop()
        if isinstance(v, list):
            stack_.extend(reversed(v))
        elif v is not None:
            return v
    return None


def _no_none(values: list[Any]) -> bool:
    return all(v is not None and (not isinstance(v, list) or _no_none(v)) for v in values)


def _merge(a: tuple[int, ...], b: tuple[int, ...]) -> tuple[int, ...]:
    """Elementwise max of two shapes; the shorter one counts as a prefix (its entries were null)."""
    if len(a) < len(b):
        a, b = b, a
    return tuple(max(x, y) for x, y in zip(a, b)) + a[len(b) :]


def _assign(dst: np.ndarray, i: int, tree: Any) -> None:
    """Write ``tree`` into ``dst[i]`` (leaving NaN where it has no entry)."""
    if tree is None:
        return
    if isinstance(tree, np.ndarray):
        room = dst.ndim - 1
        if tree.ndim == room:
            dst[(i,) + tuple(slice(0, s) for s in tree.shape)] = tree
        elif tree.ndim < room and not np.isnan(tree).all():  # numbers where arrays were expected
            dst[(i,) + tuple(slice(0, s) for s in tree.shape) + (0,) * (room - tree.ndim)] = tree
        return
    sub = dst[i]
    for j, item in enumerate(tree):
        if j < sub.shape[0]:
            _assign(sub, j, item)

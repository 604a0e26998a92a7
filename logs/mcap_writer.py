"""A fast writer of chunked, zstd-compressed, fully indexed MCAP files.

The record layouts follow the MCAP specification (https://mcap.dev/spec). Rare records (header, schema,
channel, metadata, attachment, summary) are serialized with the ``mcap`` package's record classes; the hot
path (message records inside a chunk and their message index) is packed here with ``struct`` so that a message
costs about a microsecond of Python. Filled chunks are compressed and written by a background thread (zstd
releases the GIL), so compression overlaps with the caller's work.

Every chunk starts with the Schema and Channel records of every channel registered so far (identical
duplicates are allowed by the spec), so a reader that has to skip a damaged chunk still knows every channel.
"""

from __future__ import annotations

import queue
import struct
import sys
import threading
import zlib
from array import array
from typing import IO, Any

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MSG = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, uncompressed size, crc, len("zstd")
_MSG_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel id, byte length of the entries
_LITTLE = sys.byteorder == "little"


def _record_bytes(record: Any) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class ChunkedWriter:
    """Write one MCAP file: ``register_schema`` / ``register_channel`` / ``add_message`` / ``add_metadata`` /
    ``add_attachment``, then ``finish`` (writes the summary, index and footer; idempotent).

    ``chunk_size``: uncompressed bytes per chunk (a chunk is compressed once it reaches this size);
    ``level``: zstd level; ``background``: compress and write chunks in a helper thread.
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        chunk_size: int = 1 << 20,
        level: int = -1,
        background: bool = True,
        library: str = "dcukf.logs",
    ) -> None:
        self._f = stream
        self._chunk_size = int(chunk_size)
        self._level = int(level)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._definitions = bytearray()  # schema + channel records prefixed to every chunk
        self._counts: dict[int, int] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_count = 0
        self._attachment_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._new_chunk()
        self._finished = False
        self._error: BaseException | None = None
        self._f.write(MAGIC)
        self._f.write(_record_bytes(Header(profile="", library=library)))
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._compressor = zstandard.ZstdCompressor(level=self._level)
        if background:
            self._queue = queue.Queue(maxsize=2)
            self._thread = threading.Thread(target=self._work, name="mcap-chunk-writer", daemon=True)
            self._thread.start()

    # ---------------------------------------------------------------- registration and messages
    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record; returns its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        rec = _record_bytes(schema)
        self._definitions += rec
        self._buf += rec
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        """Add a Channel record; returns its id (1, 2, ...)."""
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels.append(channel)
        self._counts[channel.id] = 0
        rec = _record_bytes(channel)
        self._definitions += rec
        self._buf += rec
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes) -> None:
        """Append one message (publish time = log time, sequence = per-channel counter) to the open chunk.

        Ordered so that an exception (Ctrl-C) at any point leaves the chunk consistent: the record is appended
        in one step after its index entry; ``flush_chunk`` drops an index entry whose record never arrived.
        """
        buf = self._buf
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        size = len(buf)
        record = (
            _MSG.pack(
                5,
                22 + len(data),
                channel_id,
                (self._counts[channel_id] + (len(index) >> 1)) & 0xFFFFFFFF,
                log_time,
                log_time,
            )
            + data
        )
        index.append(log_time)
        index.append(size)
        buf += record
        if size + len(record) >= self._chunk_size:
            self.flush_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (outside chunks)."""
        self._submit(("metadata", name, dict(data)))

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        """Write an Attachment record (outside chunks; create time 0 so files are reproducible)."""
        self._submit(("attachment", name, media_type, bytes(data), int(log_time)))

    def flush_chunk(self) -> None:
        """Close the open chunk (if it holds messages) and hand it to the compressor."""
        size = len(self._buf)
        for channel_id, entries in list(self._index.items()):
            if entries[-1] >= size:  # interrupted between the index entry and its record
                del entries[-2:]
            if not entries:
                del self._index[channel_id]
        if not self._index:
            return
        for channel_id, entries in self._index.items():
            self._counts[channel_id] += len(entries) >> 1
        tmin = min(min(a[0::2]) for a in self._index.values())
        tmax = max(max(a[0::2]) for a in self._index.values())
        item = ("chunk", self._buf, tmin, tmax, self._index)
        if self._start_time is None or tmin < self._start_time:
            self._start_time = tmin
        self._end_time = max(self._end_time, tmax)
        self._new_chunk()
        self._submit(item)

    @property
    def message_count(self) -> int:
        """Messages added so far (flushed chunks and the open one)."""
        return sum(self._counts.values()) + sum(len(a) >> 1 for a in self._index.values())

    # ---------------------------------------------------------------- finishing
    def finish(self) -> None:
        """Flush, write Data End, the summary (schemas, channels, statistics, chunk/attachment/metadata
        indexes, summary offsets), the footer and the closing magic. Idempotent. Does not close the stream."""
        if self._finished:
            return
        self._finished = True
        self.flush_chunk()
        if self._thread is not None:
            assert self._queue is not None
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        if self._error is not None:
            raise self._error
        f = self._f
        f.write(_record_bytes(DataEnd(data_section_crc=0)))
        summary_start = f.tell()
        summary = bytearray()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[Any]) -> None:
            if not records:
                return
            start = len(summary)
            for r in records:
                summary.extend(_record_bytes(r))
            offsets.append(
                SummaryOffset(group_opcode=opcode, group_start=summary_start + start, group_length=len(summary) - start)
            )

        stats = Statistics(
            message_count=self.message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=self._attachment_count,
            metadata_count=self._metadata_count,
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_time or 0,
            message_end_time=self._end_time,
            channel_message_counts={k: v for k, v in self._counts.items() if v},
        )
        group(Opcode.SCHEMA, list(self._schemas))
        group(Opcode.CHANNEL, list(self._channels))
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, list(self._chunk_indexes))
        group(Opcode.ATTACHMENT_INDEX, list(self._attachment_indexes))
        group(Opcode.METADATA_INDEX, list(self._metadata_indexes))
        offset_start = summary_start + len(summary)
        for o in offsets:
            summary.extend(_record_bytes(o))
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), crc)
        f.write(summary)
        f.write(_record_bytes(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc)))
        f.write(MAGIC)
        f.flush()

    def abandon(self) -> None:
        """Stop the helper thread without finishing (used when the file cannot be completed)."""
        if self._thread is not None and self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        self._finished = True

    # ---------------------------------------------------------------- internals
    def _new_chunk(self) -> None:
        self._buf = bytearray(self._definitions)
        self._index: dict[int, array] = {}

    def _submit(self, item: tuple) -> None:
        if self._error is not None:
            raise self._error
        if self._queue is None:
            self._emit(item)
        else:
            self._queue.put(item)

    def _work(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue  # keep draining so the producer never blocks
            try:
                self._emit(item)
            except BaseException as exc:  # reported to the producer at its next call
                self._error = exc

    def _emit(self, item: tuple) -> None:
        kind = item[0]
        f = self._f
        if kind == "chunk":
            _, buf, tmin, tmax, index = item
            compressed = self._compressor.compress(buf)
            start = f.tell()
            head = _CHUNK_HEAD.pack(
                Opcode.CHUNK, 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(compressed), tmin, tmax, len(buf), zlib.crc32(buf), 4
            )
            f.write(head)
            f.write(b"zstd")
            f.write(struct.pack("<Q", len(compressed)))
            f.write(compressed)
            chunk_length = f.tell() - start
            index_start = f.tell()
            offsets: dict[int, int] = {}
            for channel_id, entries in index.items():
                if not _LITTLE:
                    entries.byteswap()
                payload = entries.tobytes()
                offsets[channel_id] = f.tell()
                f.write(_MSG_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(payload), channel_id, len(payload)))
                f.write(payload)
            self._chunk_indexes.append(
                ChunkIndex(
                    message_start_time=tmin,
                    message_end_time=tmax,
                    chunk_start_offset=start,
                    chunk_length=chunk_length,
                    message_index_offsets=offsets,
                    message_index_length=f.tell() - index_start,
                    compression="zstd",
                    compressed_size=len(compressed),
                    uncompressed_size=len(buf),
                )
            )
        elif kind == "metadata":
            _, name, data = item
            offset = f.tell()
            rec = _record_bytes(Metadata(name=name, metadata=data))
            f.write(rec)
            self._metadata_count += 1
            self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))
        elif kind == "attachment":
            _, name, media_type, data, log_time = item
            offset = f.tell()
            rec = _record_bytes(
                Attachment(create_time=0, log_time=log_time, name=name, media_type=media_type, data=data)
            )
            f.write(rec)
            self._attachment_count += 1
            self._attachment_indexes.append(
                AttachmentIndex(
                    offset=offset,
                    length=len(rec),
                    create_time=0,
                    log_time=log_time,
                    data_size=len(data),
                    name=name,
                    media_type=media_type,
                )
            )
        else:  # pragma: no cover - internal misuse
            raise ValueError(f"unknown item {kind!r}")

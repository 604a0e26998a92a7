"""Protobuf wire format of log format 2: encoding a message (``encode``), encoding a whole batch of runs from
arrays through a per-structure template (``BatchEncoder``), and decoding many messages at once into arrays
(``decode_many``).

Messages are described by ``logs.protospec`` (``MessageSpec``). Conventions of the message values (Python side):
a ``State`` field takes a vector (n,) in state order, a ``Matrix`` field a 2-D array, the ``extra`` field of
diagnostics a mapping name -> array (each becomes an ``Array``), a repeated number field a 1-D array, a
repeated message field a list of dicts, a message field a dict. Absent (missing or None) fields are not
written. Numbers are written in full: doubles as their 8 IEEE bytes (NaN and infinities included), fixed32 /
sfixed32 as 4 bytes, bool as one byte, so all messages of one *structure* (which fields are present, the
lengths of arrays and strings) have the same bytes outside their values.

``BatchEncoder`` uses that: the first time it sees a structure it encodes one message and records where every
number goes (its *slots*); afterwards a batch of B messages of that structure is one template copy and one
vectorized store per number type. ``decode_many`` does the reverse: messages of equal length are parsed once,
the others of the group are checked against the first one's structure bytes, and every number is gathered
with one vectorized load.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import LogError
from .protospec import ARRAY, MATRIX, STATE, FieldSpec, MessageSpec

# wire types
_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5
_WIRE = {"double": _I64, "fixed32": _I32, "sfixed32": _I32, "bool": _VARINT, "string": _LEN}
_NUMBER_CODE = {"double": "d", "fixed32": "I", "sfixed32": "i", "bool": "b"}
_CODE_DTYPE = {"d": np.dtype("<f8"), "I": np.dtype("<u4"), "i": np.dtype("<i4"), "b": np.dtype("u1")}
_CODE_SIZE = {"d": 8, "I": 4, "i": 4, "b": 1}
_PACK = {"d": struct.Struct("<d").pack, "I": struct.Struct("<I").pack, "i": struct.Struct("<i").pack}


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        bits = value & 0x7F
        value >>= 7
        if value:
            out.append(bits | 0x80)
        else:
            out.append(bits)
            return bytes(out)


def _tag(number: int, wire: int) -> bytes:
    return _varint((number << 3) | wire)


Types = Mapping[str, MessageSpec]  # message specs by the name fields use in ``FieldSpec.type``
Slot = tuple[str, int]  # (number code d/I/i/b, byte offset)


# ------------------------------------------------------------------------------------------------ encoding
def encode(types: Types, spec: MessageSpec, msg: Mapping[str, Any]) -> bytes:
    """The protobuf encoding of ``msg`` (see the module docstring for the value conventions)."""
    return bytes(_encode(types, spec, msg, None))


def encode_with_slots(types: Types, spec: MessageSpec, msg: Mapping[str, Any]) -> tuple[bytes, list[Slot]]:
    """``encode`` and, in encoding order, the (type code, byte offset) of every number written."""
    slots: list[Slot] = []
    return bytes(_encode(types, spec, msg, slots)), slots


def _numbers(value: Any, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise LogError(f"{what}: expected numbers, got {type(value).__name__} ({exc})") from None


def _put_scalar(out: bytearray, code: str, value: Any, slots: list[Slot] | None, what: str) -> None:
    if slots is not None:
        slots.append((code, len(out)))
    if code == "b":
        out.append(1 if value else 0)
        return
    try:
        if code == "d":
            out += _PACK["d"](float(value))
        else:
            out += _PACK[code](int(value))
    except (TypeError, ValueError, struct.error, OverflowError) as exc:
        raise LogError(f"{what}: cannot encode {value!r} as {code}: {exc}") from None


def _encode(types: Types, spec: MessageSpec, msg: Mapping[str, Any], slots: list[Slot] | None) -> bytearray:
    if not isinstance(msg, Mapping):
        raise LogError(f"{spec.name}: expected a mapping of fields, got {type(msg).__name__}")
    known = {f.name for f in spec.fields}
    unknown = [k for k in msg if k not in known]
    if unknown:
        raise LogError(
            f"{spec.name}: unknown field(s) {', '.join(map(str, unknown))}; valid: {', '.join(f.name for f in spec.fields)}"
        )
    out = bytearray()
    for f in spec.fields:
        value = msg.get(f.name)
        if value is None:
            continue
        what = f"{spec.name}.{f.name}"
        if f.scalar:
            _encode_scalar_field(out, f, value, slots, what)
        elif f.type == ARRAY or types[f.type].name == ARRAY:
            if not isinstance(value, Mapping):
                raise LogError(f"{what}: expected a mapping name -> array, got {type(value).__name__}")
            for name, arr in value.items():
                _encode_sub(out, f.number, _array_body(str(name), arr, what, slots), slots)
        elif f.repeated:
            for item in value:
                _encode_sub(out, f.number, _message_body(types, f, item, slots, what), slots)
        else:
            _encode_sub(out, f.number, _message_body(types, f, value, slots, what), slots)
    return out


def _encode_scalar_field(out: bytearray, f: FieldSpec, value: Any, slots: list[Slot] | None, what: str) -> None:
    if f.type == "string":
        items = [value] if not f.repeated else list(value)
        for s in items:
            data = str(s).encode("utf-8")
            out += _tag(f.number, _LEN) + _varint(len(data)) + data
        return
    code = _NUMBER_CODE[f.type]
    if not f.repeated:
        out += _tag(f.number, _WIRE[f.type])
        _put_scalar(out, code, value, slots, what)
        return
    if code == "d":
        arr = _numbers(value, what)
        if arr.size == 0:
            return
        out += _tag(f.number, _LEN) + _varint(8 * arr.size)
        if slots is not None:
            slots.extend(("d", len(out) + 8 * i) for i in range(arr.size))
        out += arr.astype("<f8").tobytes()
        return
    values = np.asarray(value).reshape(-1)
    if values.size == 0:
        return
    out += _tag(f.number, _LEN) + _varint(_CODE_SIZE[code] * values.size)
    for v in values.tolist():
        _put_scalar(out, code, v, slots, what)


def _message_body(types: Types, f: FieldSpec, value: Any, slots: list[Slot] | None, what: str) -> tuple:
    sub = types[f.type]
    if sub.name == STATE:
        arr = _numbers(value, what)
        if arr.size != len(sub.fields):
            raise LogError(
                f"{what}: expected a state vector of {len(sub.fields)} values "
                f"({', '.join(s.name for s in sub.fields)}), got {arr.size}"
            )
        body, rel = bytearray(), []
        for fs, v in zip(sub.fields, arr.tolist()):
            body += _tag(fs.number, _I64)
            rel.append(("d", len(body)))
            body += _PACK["d"](v)
        return body, rel
    if sub.name == MATRIX:
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim != 2:
            raise LogError(f"{what}: expected a matrix (2-D array), got shape {arr.shape}")
        return _shaped_body(None, arr, slots)
    rel = [] if slots is not None else None
    return _encode(types, sub, value, rel), rel


def _array_body(name: str, value: Any, what: str, slots: list[Slot] | None) -> tuple:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise LogError(f"{what}[{name!r}]: expected a numeric array: {exc}") from None
    return _shaped_body(name, arr, slots)


def _shaped_body(name: str | None, arr: np.ndarray, slots: list[Slot] | None) -> tuple:
    """A Matrix (name None: rows, cols, data) or an Array (name, shape, data) body."""
    body = bytearray()
    if name is None:
        rows, cols = arr.shape
        body += _tag(1, _I32) + _PACK["I"](rows) + _tag(2, _I32) + _PACK["I"](cols)
    else:
        data = name.encode("utf-8")
        body += _tag(1, _LEN) + _varint(len(data)) + data
        if arr.ndim:
            body += _tag(2, _LEN) + _varint(4 * arr.ndim) + b"".join(_PACK["I"](s) for s in arr.shape)
    rel = []
    if arr.size:
        body += _tag(3, _LEN) + _varint(8 * arr.size)
        rel = [("d", len(body) + 8 * i) for i in range(arr.size)]
        body += np.ascontiguousarray(arr, dtype="<f8").tobytes()
    return body, (rel if slots is not None else None)


def _encode_sub(out: bytearray, number: int, body_rel: tuple, slots: list[Slot] | None) -> None:
    body, rel = body_rel
    out += _tag(number, _LEN) + _varint(len(body))
    if slots is not None and rel:
        base = len(out)
        slots.extend((code, base + off) for code, off in rel)
    out += body


# ------------------------------------------------------------------------------------------------ batches
Column = tuple[bool, Any]  # (batched, values): batched (B, k) array, or the constant value(s) of every run


def flatten(
    types: Types, spec: MessageSpec, msg: Mapping[str, Any], batch: int, columns: dict[str, list[Column]]
) -> None:
    """Append to ``columns[code]`` the numbers of the batched message ``msg`` in encoding order. A leaf that
    varies by run is an ndarray with leading axis ``batch``: (B,) for a single number, (B, k...) for a repeated
    number (flattened), (B, n) for a state, (B, r, c) for a matrix; anything else is a constant shared by the
    B messages (a Python number, or a 1-D array for a repeated field)."""
    for name, action, arg in _plan(types, spec):
        value = msg.get(name)
        if value is None:
            continue
        if action == 0:  # single number
            if value.__class__ is np.ndarray and value.ndim == 1 and value.shape[0] == batch:
                columns[arg].append((True, value.reshape(batch, 1)))
            else:
                columns[arg].append((False, value))
        elif action == 1:  # repeated number
            if value.__class__ is np.ndarray and value.ndim >= 2 and value.shape[0] == batch:
                columns[arg].append((True, value.reshape(batch, -1)))
            else:
                columns[arg].append((False, np.asarray(value).reshape(-1)))
        elif action == 2:  # state vector or matrix
            columns["d"].append((True, value.reshape(batch, -1)))
        elif action == 3:  # name -> array
            for arr in value.values():
                columns["d"].append((True, np.asarray(arr, dtype=np.float64).reshape(batch, -1)))
        elif action == 4:  # repeated message
            for item in value:
                flatten(types, arg, item, batch, columns)
        else:  # message
            flatten(types, arg, value, batch, columns)


_PLANS: dict[int, tuple[Any, list]] = {}


def _plan(types: Types, spec: MessageSpec) -> list[tuple[str, int, Any]]:
    """(field name, action, code or sub-spec) for every number-carrying field of ``spec`` (cached)."""
    hit = _PLANS.get(id(spec))
    if hit is not None and hit[0] is spec:
        return hit[1]
    plan = []
    for f in spec.fields:
        if f.type == "string":
            continue
        if f.type in _NUMBER_CODE:
            plan.append((f.name, 1 if f.repeated else 0, _NUMBER_CODE[f.type]))
            continue
        sub = types[f.type]
        if sub.name == ARRAY:
            plan.append((f.name, 3, None))
        elif sub.name in (STATE, MATRIX):
            plan.append((f.name, 2, None))
        else:
            plan.append((f.name, 4 if f.repeated else 5, sub))
    _PLANS[id(spec)] = (spec, plan)
    return plan


@dataclass
class _Template:
    data: np.ndarray  # (length,) uint8: the encoded first message
    offsets: dict[str, np.ndarray]  # code -> byte offset of each of its numbers, in encoding order
    plan: dict[str, tuple] = field(default_factory=dict)  # code -> (const byte index, batched segments)


def _byte_index(offsets: np.ndarray, code: str) -> np.ndarray:
    return (offsets[:, None] + np.arange(_CODE_SIZE[code])).reshape(-1)


def _segments(offsets: np.ndarray, size: int, length: int) -> list[tuple[int, int, int, int]]:
    """Runs of adjacent numbers: (first byte offset, count, stride (= size), index of the first number); a
    packed array is one run."""
    out: list[tuple[int, int, int, int]] = []
    i, n = 0, len(offsets)
    while i < n:
        j = i + 1
        stride = int(offsets[j] - offsets[i]) if j < n else size
        if stride != size:  # only packed arrays form runs
            stride = size
        while j < n and offsets[j] - offsets[j - 1] == stride:
            j += 1
        if j - i == 1:
            stride = size
        out.append((int(offsets[i]), j - i, stride, i))
        i = j
    return out


class BatchEncoder:
    """Encodes B messages of one kind at once from batched arrays (see the module docstring).

    ``encode(structure, first, batched, batch)``: ``structure`` is a hashable key of everything that is not a
    number (which fields are present, array lengths, strings) and of which leaves vary by run; ``first``
    builds the message of run 0 as plain values (called only for a structure not seen before); ``batched`` is
    the message with its leaves as ``flatten`` takes them. Returns B byte strings."""

    def __init__(self, types: Types, spec: MessageSpec) -> None:
        self.types, self.spec = types, spec
        self._templates: dict[Any, _Template] = {}

    def template(self, structure: Any, first: Callable[[], Mapping[str, Any]]) -> _Template:
        tpl = self._templates.get(structure)
        if tpl is None:
            data, slots = encode_with_slots(self.types, self.spec, first())
            offsets = {code: np.array([off for c, off in slots if c == code], dtype=np.intp) for code in _CODE_SIZE}
            tpl = self._templates[structure] = _Template(np.frombuffer(data, np.uint8).copy(), offsets)
        return tpl

    def encode(
        self,
        structure: Any,
        first: Callable[[], Mapping[str, Any]],
        batched: Mapping[str, Any] | Mapping[str, list[Column]],
        batch: int,
    ) -> list[bytes]:
        """B messages: ``batched`` is the batched message (walked by ``flatten``) or already its columns
        (code -> [(varies by run, values)] in encoding order, as ``columns`` returns them)."""
        tpl = self.template(structure, first)
        cols_by_code = batched if _is_columns(batched) else columns(self.types, self.spec, batched, batch)
        row = tpl.data.copy()
        stores = []
        for code, cols in cols_by_code.items():
            if not cols:
                continue
            plan = tpl.plan.get(code)
            if plan is None:
                plan = tpl.plan[code] = self._plan(code, cols, tpl.offsets[code], tpl.data.size)
            const_idx, batch_idx, segments = plan
            dtype = _CODE_DTYPE[code]
            if const_idx.size:
                consts = [np.asarray(v, dtype=dtype).reshape(-1) for varies, v in cols if not varies]
                row[const_idx] = (np.concatenate(consts) if len(consts) > 1 else consts[0]).view(np.uint8)
            if batch_idx.size:
                parts = [v for varies, v in cols if varies]
                vals = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
                vals = np.ascontiguousarray(vals, dtype=dtype if code != "b" else np.uint8)
                if vals.shape[1] * _CODE_SIZE[code] != batch_idx.size:
                    raise LogError(
                        f"{self.spec.name}: {vals.shape[1]} numbers of type {code} for a structure with "
                        f"{batch_idx.size // _CODE_SIZE[code]}; the structure key does not match the "
                        "message"
                    )
                stores.append((_CODE_SIZE[code], batch_idx, segments, vals.view(np.uint8).reshape(batch, -1)))
        buf = np.empty((batch, row.size), np.uint8)
        buf[:] = row
        for size, batch_idx, segments, raw in stores:
            if segments is None:
                buf[:, batch_idx] = raw
                continue
            for off, count, stride, src in segments:
                a = src * size
                if stride == size:
                    buf[:, off : off + count * size] = raw[:, a : a + count * size]
                else:
                    block = buf[:, off : off + count * stride].reshape(batch, count, stride)
                    block[:, :, :size] = raw[:, a : a + count * size].reshape(batch, count, size)
        return [r.tobytes() for r in buf]

    def _plan(self, code: str, cols: list[Column], offs: np.ndarray, length: int) -> tuple:
        """The constants' byte indices, the varying numbers' byte indices and, when they come in a few long
        runs, those runs as segments (copied slice by slice; else one indexed store)."""
        widths = [(b, v.shape[1] if b else np.asarray(v).size) for b, v in cols]
        if sum(w for _, w in widths) != offs.size:
            raise LogError(
                f"{self.spec.name}: {sum(w for _, w in widths)} numbers of type {code} for a structure "
                f"with {offs.size}; the structure key does not match the message"
            )
        const, batched, pos = [], [], 0
        for b, w in widths:
            (batched if b else const).append(offs[pos : pos + w])
            pos += w
        const_off = np.concatenate(const) if const else np.zeros(0, np.intp)
        batch_off = np.concatenate(batched) if batched else np.zeros(0, np.intp)
        size = _CODE_SIZE[code]
        segments = []
        for off, count, stride, src in _segments(batch_off, size, length):
            if stride != size and off + count * stride > length:  # the last value ends the message
                if count > 1:
                    segments.append((off, count - 1, stride, src))
                segments.append((off + (count - 1) * stride, 1, size, src + count - 1))
            else:
                segments.append((off, count, stride, src))
        # measured on three_inertia_multirate at B = 20: slice copies beat one indexed store by about a third
        # for diagnostics (matrices, runs of ~65 bytes on average); estimates (state vectors: a tag before
        # every value, so runs of 8 bytes) go faster through the indexed store
        contiguous = all(stride == size for _, _, stride, _ in segments)
        use = contiguous and segments and batch_off.size * size >= 32 * len(segments)
        return _byte_index(const_off, code), _byte_index(batch_off, code), segments if use else None


def _is_columns(obj: Mapping[str, Any]) -> bool:
    return bool(obj) and all(k in _CODE_SIZE for k in obj) and all(isinstance(v, list) for v in obj.values())


def columns(types: Types, spec: MessageSpec, batched: Mapping[str, Any], batch: int) -> dict[str, list[Column]]:
    """The numbers of a batched message by type code, in encoding order (see ``flatten``)."""
    out: dict[str, list[Column]] = {c: [] for c in _CODE_SIZE}
    flatten(types, spec, batched, batch, out)
    return out


# ------------------------------------------------------------------------------------------------ decoding
@dataclass
class _Layout:
    """The parse of one message: number blocks (name path, base index, code, byte offsets (k,), index tail
    (k, d) of each number), strings (name path, index, offset, size) and the structure byte ranges."""

    blocks: list[tuple[tuple[str, ...], tuple[int, ...], str, np.ndarray, np.ndarray]] = field(default_factory=list)
    strings: list[tuple[tuple[str, ...], tuple[int, ...], int, int]] = field(default_factory=list)
    structure: list[tuple[int, int]] = field(default_factory=list)  # (start, end) byte ranges
    counts: dict[tuple, int] = field(default_factory=dict)  # repeated entries seen per (path, index)

    def block(
        self, name: tuple[str, ...], base: tuple[int, ...], code: str, offsets: Sequence[int], tail: np.ndarray
    ) -> None:
        self.blocks.append((name, base, code, np.asarray(offsets, dtype=np.intp), tail))

    def next_index(self, name: tuple[str, ...], base: tuple[int, ...], count: int = 1) -> int:
        """The position of the next ``count`` entries of repeated field ``name`` under ``base``."""
        k = self.counts.get((name, base), 0)
        self.counts[(name, base)] = k + count
        return k


def _read_varint(buf: bytes, pos: int, end: int) -> tuple[int, int]:
    result, shift = 0, 0
    while True:
        if pos >= end:
            raise LogError("varint runs past the end of the message")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise LogError("varint longer than 10 bytes")


_NO_TAIL = np.zeros((1, 0), dtype=np.intp)


def _column(values: Sequence[int]) -> np.ndarray:
    return np.asarray(values, dtype=np.intp).reshape(-1, 1)


def _parse(
    types: Types,
    spec: MessageSpec,
    buf: bytes,
    pos: int,
    end: int,
    path: tuple[str, ...],
    index: tuple[int, ...],
    lay: _Layout,
) -> None:
    by_number = {f.number: f for f in spec.fields}
    while pos < end:
        start = pos
        key, pos = _read_varint(buf, pos, end)
        number, wire = key >> 3, key & 7
        f = by_number.get(number)
        if f is None:  # unknown field: skip it, its bytes count as structure
            pos = _skip(buf, pos, end, wire)
            lay.structure.append((start, pos))
            continue
        if f.scalar:
            pos = _parse_scalar(f, wire, buf, start, pos, end, path, index, lay)
            continue
        if wire != _LEN:
            raise LogError(f"{spec.name}.{f.name}: wire type {wire} for a message field")
        length, body = _read_varint(buf, pos, end)
        stop = body + length
        if stop > end:
            raise LogError(f"{spec.name}.{f.name}: length {length} runs past the end of the message")
        lay.structure.append((start, body))
        sub = types.get(f.type)
        if sub is None:
            raise LogError(f"{spec.name}.{f.name}: message type {f.type!r} is not in the schema")
        name = path + (f.name,)
        if sub.name == ARRAY:
            _parse_shaped(buf, body, stop, path, index, lay, matrix=False)
        else:
            idx = index + (lay.next_index(name, index),) if f.repeated else index
            if sub.name == STATE:
                _parse_vector(sub, buf, body, stop, name, idx, lay)
            elif sub.name == MATRIX:
                _parse_shaped(buf, body, stop, name, idx, lay, matrix=True)
            else:
                _parse(types, sub, buf, body, stop, name, idx, lay)
        pos = stop


def _parse_scalar(
    f: FieldSpec,
    wire: int,
    buf: bytes,
    start: int,
    pos: int,
    end: int,
    path: tuple[str, ...],
    index: tuple[int, ...],
    lay: _Layout,
) -> int:
    name = path + (f.name,)
    if f.type == "string":
        length, body = _read_varint(buf, pos, end)
        lay.structure.append((start, body))
        idx = index + (lay.next_index(name, index),) if f.repeated else index
        lay.strings.append((name, idx, body, length))
        return body + length
    code = _NUMBER_CODE.get(f.type)
    if code is None:
        raise LogError(f"field {'.'.join(name)}: unsupported type {f.type}")
    size = _CODE_SIZE[code]
    if wire == _LEN:  # packed
        length, body = _read_varint(buf, pos, end)
        lay.structure.append((start, body))
        if code == "b":
            raise LogError(f"field {'.'.join(name)}: packed bools are not supported")
        if length % size:
            raise LogError(f"field {'.'.join(name)}: packed length {length} is not a multiple of {size}")
        k = length // size
        k0 = lay.next_index(name, index, k)
        lay.block(name, index, code, range(body, body + length, size), _column(range(k0, k0 + k)))
        return body + length
    if wire != _WIRE[f.type]:
        raise LogError(f"field {'.'.join(name)}: wire type {wire}, expected {_WIRE[f.type]} ({f.type})")
    lay.structure.append((start, pos))
    tail = _column([lay.next_index(name, index)]) if f.repeated else _NO_TAIL
    if code == "b":
        value, stop = _read_varint(buf, pos, end)
        if stop != pos + 1:
            lay.structure.append((pos, stop))  # a bool of several bytes: keep it exact, decode it alone
        lay.block(name, index, "b", [pos], tail)
        return stop
    if pos + size > end:
        raise LogError(f"field {'.'.join(name)}: value runs past the end of the message")
    lay.block(name, index, code, [pos], tail)
    return pos + size


def _parse_vector(
    sub: MessageSpec, buf: bytes, pos: int, end: int, path: tuple[str, ...], index: tuple[int, ...], lay: _Layout
) -> None:
    order = {f.number: i for i, f in enumerate(sub.fields)}
    offsets, positions = [], []
    while pos < end:
        start = pos
        key, pos = _read_varint(buf, pos, end)
        number, wire = key >> 3, key & 7
        if number not in order or wire != _I64:
            pos = _skip(buf, pos, end, wire)
            lay.structure.append((start, pos))
            continue
        lay.structure.append((start, pos))
        if pos + 8 > end:
            raise LogError(f"field {'.'.join(path)}: value runs past the end of the message")
        offsets.append(pos)
        positions.append(order[number])
        pos += 8
    if offsets:
        lay.block(path, index, "d", offsets, _column(positions))


def _parse_shaped(
    buf: bytes, pos: int, end: int, path: tuple[str, ...], index: tuple[int, ...], lay: _Layout, matrix: bool
) -> None:
    """A Matrix (rows 1, cols 2, data 3) or an Array (name 1, shape 2, data 3): the shape is structure, every
    datum a number indexed by its position in the shape."""
    shape: list[int] = []
    name = None
    data: list[int] = []
    while pos < end:
        start = pos
        key, pos = _read_varint(buf, pos, end)
        number, wire = key >> 3, key & 7
        if matrix and number in (1, 2) and wire == _I32:
            shape.append(struct.unpack_from("<I", buf, pos)[0])
            pos += 4
        elif not matrix and number == 1 and wire == _LEN:
            length, body = _read_varint(buf, pos, end)
            name = bytes(buf[body : body + length]).decode("utf-8", errors="replace")
            pos = body + length
        elif not matrix and number == 2 and wire == _LEN:
            length, body = _read_varint(buf, pos, end)
            shape = [v for (v,) in struct.iter_unpack("<I", bytes(buf[body : body + length]))]
            pos = body + length
        elif number == 3 and wire == _LEN:
            length, body = _read_varint(buf, pos, end)
            lay.structure.append((start, body))
            data.extend(range(body, body + length, 8))
            pos = body + length
            continue
        elif number == 3 and wire == _I64:
            lay.structure.append((start, pos))
            data.append(pos)
            pos += 8
            continue
        else:
            pos = _skip(buf, pos, end, wire)
        lay.structure.append((start, pos))
    if not matrix:
        if name is None:
            return
        path = path + (name,)
    if matrix and len(shape) != 2:
        shape = [1, len(data)] if data else [0, 0]
    dims = tuple(shape) if shape and int(np.prod(shape)) == len(data) else (len(data),)
    if data:
        tail = np.stack(np.unravel_index(np.arange(len(data)), dims), axis=1) if dims else _NO_TAIL
        lay.block(path, index, "d", data, tail.astype(np.intp))


def _skip(buf: bytes, pos: int, end: int, wire: int) -> int:
    if wire == _VARINT:
        return _read_varint(buf, pos, end)[1]
    if wire == _I64:
        return pos + 8
    if wire == _I32:
        return pos + 4
    if wire == _LEN:
        length, body = _read_varint(buf, pos, end)
        return body + length
    raise LogError(f"unsupported wire type {wire}")


def parse_layout(types: Types, spec: MessageSpec, data: bytes) -> _Layout:
    """The numbers, strings and structure bytes of one encoded message."""
    lay = _Layout()
    _parse(types, spec, data, 0, len(data), (), (), lay)
    return lay


#: per name path: (message rows (m,), base index, index tail (k, d), code, values (m, k)); strings have code
#: "s" and an object array of values (m, 1)
Leaves = dict[tuple[str, ...], list[tuple[np.ndarray, tuple[int, ...], np.ndarray, str, np.ndarray]]]


def decode_many(types: Types, spec: MessageSpec, raw: Sequence[bytes]) -> tuple[Leaves, int]:
    """Decode ``raw`` messages of ``spec`` into their numbers and strings by name path (``Leaves``); returns
    (leaves, number of messages). Messages of equal length and structure bytes are parsed once."""
    out: Leaves = {}
    by_len: dict[int, list[int]] = {}
    for i, m in enumerate(raw):
        by_len.setdefault(len(m), []).append(i)
    for length, rows in by_len.items():
        if length == 0:
            continue
        rows_arr = np.asarray(rows)
        block = np.frombuffer(b"".join(raw[i] for i in rows), np.uint8).reshape(len(rows), length)
        todo = np.arange(len(rows))
        while todo.size:
            first = int(todo[0])
            try:
                lay = parse_layout(types, spec, raw[rows[first]])
            except LogError as exc:
                raise LogError(f"message {rows[first]}: {exc}") from None
            ranges = [np.arange(a, b) for a, b in lay.structure if b > a]
            if ranges and todo.size > 1:
                pos = np.concatenate(ranges)
                sub = block[todo] if todo.size < len(rows) else block
                same = np.all(sub[:, pos] == block[first, pos], axis=1)
            else:
                same = np.ones(todo.size, bool)
            same[0] = True
            take = todo[same]
            _gather(out, lay, block[take] if take.size < len(rows) else block, rows_arr[take])
            todo = todo[~same]
    return out, len(raw)


def _gather(out: Leaves, lay: _Layout, block: np.ndarray, rows: np.ndarray) -> None:
    m = len(rows)
    by_code: dict[str, list[int]] = {}
    for k, (_, _, code, _, _) in enumerate(lay.blocks):
        by_code.setdefault(code, []).append(k)
    for code, ks in by_code.items():
        size = _CODE_SIZE[code]
        offs = np.concatenate([lay.blocks[k][3] for k in ks])
        raw = np.ascontiguousarray(block[:, (offs[:, None] + np.arange(size)).reshape(-1)])
        vals = raw.view(_CODE_DTYPE[code]).reshape(m, offs.size)
        if code == "b":
            vals = vals != 0
        start = 0
        for k in ks:
            name, base, _, offsets, tail = lay.blocks[k]
            out.setdefault(name, []).append((rows, base, tail, code, vals[:, start : start + offsets.size]))
            start += offsets.size
    for name, index, off, size in lay.strings:
        vals = np.empty((m, 1), dtype=object)
        for r in range(m):
            vals[r, 0] = bytes(block[r, off : off + size]).decode("utf-8", errors="replace")
        out.setdefault(name, []).append((rows, index, _NO_TAIL, "s", vals))

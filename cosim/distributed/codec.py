"""The bytes of a HELICS message: a tree of dicts, lists and JSON scalars whose leaves may be numpy arrays,
encoded exactly (arrays as their raw little-endian bytes, dtype and shape in a JSON header), so a float64
travels bit for bit. No pickle: a federate never runs code that arrived over the network.

Layout: 4-byte big-endian header length, the JSON header, then the arrays' bytes, each starting at a
multiple of 8 from the start of the data part. Decoded arrays are read-only views of the message bytes.
"""

from __future__ import annotations

import struct

import numpy as np
import orjson

from dcukf.cosim.errors import CosimError

_ARRAY = "__nd"
_ALIGN = 8


def encode(tree: object) -> bytes:
    """``tree`` (dict with str keys / list / tuple / str / int / float / bool / None / ndarray leaves) as bytes."""
    buffers: list[bytes] = []
    offset = 0

    def walk(v: object) -> object:
        nonlocal offset
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            if a.dtype.byteorder == ">":
                a = a.astype(a.dtype.newbyteorder("<"))
            if a.dtype.kind not in "biuf":
                raise CosimError(f"cannot send an array of dtype {a.dtype} (only bool, int, float)")
            raw = a.tobytes()
            pad = (-len(raw)) % _ALIGN
            ref = {_ARRAY: [offset, a.dtype.str, list(a.shape)]}
            buffers.append(raw + b"\0" * pad)
            offset += len(raw) + pad
            return ref
        if isinstance(v, dict):
            return {str(k): walk(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [walk(x) for x in v]
        if isinstance(v, np.generic):
            return v.item()
        if v is None or isinstance(v, (str, int, float, bool)):
            return v
        raise CosimError(f"cannot send a value of type {type(v).__name__}")

    header = orjson.dumps(walk(tree))
    return struct.pack(">I", len(header)) + header + b"".join(buffers)


def decode(data: bytes) -> object:
    """The tree that ``encode`` wrote; CosimError for bytes that are not such a message."""
    try:
        (n,) = struct.unpack_from(">I", data, 0)
        header = orjson.loads(data[4 : 4 + n])
    except (struct.error, orjson.JSONDecodeError) as exc:
        raise CosimError(f"a HELICS message is not a dcukf message ({exc})") from None
    body = memoryview(data)[4 + n :]

    def walk(v: object) -> object:
        if isinstance(v, dict):
            ref = v.get(_ARRAY)
            if ref is not None and len(v) == 1:
                off, dt, shape = ref
                dtype = np.dtype(dt)
                count = int(np.prod(shape, dtype=np.int64))
                return np.frombuffer(body, dtype=dtype, count=count, offset=off).reshape(shape)
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v

    return walk(header)

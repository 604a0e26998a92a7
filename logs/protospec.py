"""The protobuf messages of log format 2 (see ``docs/log-format.md``) as plain data, and their descriptors.

A ``MessageSpec`` lists its ``FieldSpec``s (name, field number, type, repeated, one-line doc). The same specs
drive the schema records of a log (``descriptor_set``: a serialized ``google.protobuf.FileDescriptorSet``, what
Foxglove, the ``mcap`` CLI and ``mcap-protobuf-support`` read), the encoder and the decoder
(``logs.protowire``). The state vector is a message whose fields are the scenario's state names
(``state_message``), so a Foxglove path reads ``/truth.x.th1`` and ``.nodes[0].sigma.omega2``.

Scalar types: ``double`` (float64), ``fixed32`` (uint32), ``sfixed32`` (int32), ``bool``, ``string``. The fixed
width integer types keep every message of one structure the same length, which the writer's templates and the
reader's vectorized decoding rely on (``logs.protowire``). Repeated numbers are packed.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

from .errors import LogError

PACKAGE = "dcukf"
FILE_NAME = "dcukf/log_format_2.proto"
SCALARS = ("double", "fixed32", "sfixed32", "bool", "string")
STATE = "State"  # the state vector: one double per state, named by the scenario
MATRIX = "Matrix"  # rows, cols, data (row-major): a matrix with its shape given once
ARRAY = "Array"  # name, shape, data: a strategy-specific diagnostics array


@dataclass(frozen=True)
class FieldSpec:
    """One field: ``type`` is a scalar type name or the name of another message of the same file."""

    name: str
    number: int
    type: str
    repeated: bool = False
    doc: str = ""

    @property
    def scalar(self) -> bool:
        return self.type in SCALARS


@dataclass(frozen=True)
class MessageSpec:
    """One message type: ``name`` (without the package), its fields and a doc line."""

    name: str
    fields: tuple[FieldSpec, ...]
    doc: str = ""

    @property
    def full_name(self) -> str:
        return f"{PACKAGE}.{self.name}"

    def field(self, name: str) -> FieldSpec:
        for f in self.fields:
            if f.name == name:
                return f
        raise LogError(
            f"message {self.full_name} has no field {name!r}; fields: {', '.join(f.name for f in self.fields)}"
        )


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def field_names(states: Sequence[str]) -> list[str]:
    """Protobuf field names for the state names ``states``: each non-identifier character becomes ``_``, a
    leading digit gets a ``_`` in front, and a name taken already gets ``_2``, ``_3``, ... appended."""
    out: list[str] = []
    for s in states:
        name = re.sub(r"[^A-Za-z0-9_]", "_", str(s).strip()) or "x"
        if not _IDENT.match(name):
            name = "_" + name
        base, k = name, 2
        while name in out:
            name, k = f"{base}_{k}", k + 1
        out.append(name)
    return out


def _tick(n: int = 1) -> FieldSpec:
    return FieldSpec("tick", n, "fixed32", doc="base tick n (t = n * base period)")


def _t(n: int = 2) -> FieldSpec:
    return FieldSpec("t", n, "double", doc="simulated time n * base period, s (the log time, in ns)")


def state_message(states: Sequence[str]) -> MessageSpec:
    """The state vector: field i + 1 is state i, named after it (``field_names``)."""
    names = field_names(states)
    return MessageSpec(
        STATE,
        tuple(FieldSpec(f, i + 1, "double", doc=f"state {i}: {s}") for i, (f, s) in enumerate(zip(names, states))),
        doc="state vector, one field per state in the scenario's order: " + ", ".join(map(str, states)),
    )


def _fixed_messages() -> tuple[MessageSpec, ...]:
    matrix = MessageSpec(
        MATRIX,
        (
            FieldSpec("rows", 1, "fixed32", doc="number of rows"),
            FieldSpec("cols", 2, "fixed32", doc="number of columns"),
            FieldSpec("data", 3, "double", True, doc="rows * cols values, row-major: data[i * cols + j] = M_ij"),
        ),
        doc="a matrix, flat row-major with its shape",
    )
    array = MessageSpec(
        ARRAY,
        (
            FieldSpec("name", 1, "string", doc="diagnostics key"),
            FieldSpec("shape", 2, "fixed32", True, doc="shape of the array (empty for a scalar)"),
            FieldSpec("data", 3, "double", True, doc="values, row-major"),
        ),
        doc="a strategy-specific diagnostics array without a field of its own",
    )
    truth = MessageSpec(
        "Truth",
        (
            _tick(),
            _t(),
            FieldSpec("x", 3, STATE, doc="true state x(t), plant units"),
            FieldSpec("w", 4, "double", True, doc="process-noise inputs applied over [t, t + base period)"),
            FieldSpec("u", 5, "double", True, doc="known inputs applied over [t, t + base period); empty if none"),
        ),
        doc="true plant state at every base tick and the inputs applied over the tick",
    )
    sensor = MessageSpec(
        "Sensor",
        (
            _tick(),
            _t(),
            FieldSpec(
                "y",
                3,
                "double",
                True,
                doc="noisy measurement (p,): every output of the node; NaN where "
                "that output's sensor did not sample at this tick",
            ),
            FieldSpec("y_clean", 4, "double", True, doc="noise-free output h(x) (p,)"),
            FieldSpec("sensors", 5, "string", True, doc="names of the sensors that sampled at this tick"),
            FieldSpec("outputs", 6, "string", True, doc="name of every component of y (p,)"),
        ),
        doc="what a node's sensors delivered, at that node's sampling ticks only",
    )
    node_estimate = MessageSpec(
        "NodeEstimate",
        (
            FieldSpec("id", 1, "sfixed32", doc="node id (centralized: 0)"),
            FieldSpec("x", 2, STATE, doc="post-fusion state estimate"),
            FieldSpec("sigma", 3, STATE, doc="standard deviation sqrt(P_ii) of every state"),
            FieldSpec(
                "error", 4, STATE, doc="x - truth, projected onto V^perp when the scenario declares [metrics] invisible"
            ),
            FieldSpec("lower", 5, STATE, doc="x - 3 sigma (lower edge of the 3-sigma band)"),
            FieldSpec("upper", 6, STATE, doc="x + 3 sigma (upper edge of the 3-sigma band)"),
            FieldSpec("P", 7, "double", True, doc="covariance (n, n), row-major: P[i * n + j] = P_ij"),
            FieldSpec(
                "nees",
                8,
                "double",
                doc="normalized estimation error squared e' P^-1 e (on the quotient "
                "when [metrics] invisible is set); NaN if P is not positive definite",
            ),
            FieldSpec(
                "diverged",
                9,
                "bool",
                doc="the node diverged: its covariance failed, or its error passed "
                "metrics.diverge_threshold (see /events)",
            ),
        ),
        doc="one node's estimate",
    )
    estimate = MessageSpec(
        "Estimate",
        (_tick(), _t(), FieldSpec("nodes", 3, "NodeEstimate", True, doc="one entry per node, fixed order")),
        doc="every node's post-fusion estimate of one estimator at one tick",
    )
    node_diag = MessageSpec(
        "NodeDiagnostics",
        (
            FieldSpec("id", 1, "sfixed32", doc="node id"),
            FieldSpec("F", 2, MATRIX, doc="statistical linearization of the process over one base period (r, r)"),
            FieldSpec("H", 3, MATRIX, doc="measurement pseudo-matrix (p, r)"),
            FieldSpec("J", 4, MATRIX, doc="information increment (r, r)"),
            FieldSpec("Sigma_f", 5, MATRIX, doc="linearization-error covariance of the process (r, r)"),
            FieldSpec("Sigma", 6, MATRIX, doc="linearization-error covariance of the measurement (p, p)"),
            FieldSpec("innovation", 7, "double", True, doc="y - y_predicted (p,)"),
            FieldSpec("S", 8, MATRIX, doc="innovation covariance (p, p)"),
            FieldSpec("nis", 9, "double", doc="normalized innovation squared; NaN when the node did not update"),
            FieldSpec("sensors", 10, "string", True, doc="sensors stacked, in this order, into innovation, H, S"),
            FieldSpec("M", 11, MATRIX, doc="hinf: P^-1 + theta^-2 I (n, n)"),
            FieldSpec("P_ob", 12, MATRIX, doc="subspace: covariance of the reduced filter (r, r)"),
            FieldSpec("extra", 15, ARRAY, True, doc="any other diagnostics array, by name"),
        ),
        doc="one node's filter diagnostics; a field is absent where the node did not compute it at this tick "
        "(r = the filter's state dimension, n except for subspace; p = the innovation's dimension)",
    )
    diagnostics = MessageSpec(
        "Diagnostics",
        (_tick(), _t(), FieldSpec("nodes", 3, "NodeDiagnostics", True, doc="one entry per node, fixed order")),
        doc="per-node filter diagnostics of one estimator at one tick",
    )
    node_net = MessageSpec(
        "NodeNetwork",
        (
            FieldSpec("id", 1, "sfixed32", doc="node id"),
            FieldSpec("scalars", 2, "fixed32", doc="scalars the node broadcast this tick (summed over rounds)"),
        ),
        doc="one node's communication at one tick",
    )
    link = MessageSpec(
        "Link",
        (
            FieldSpec("sender", 1, "sfixed32", doc="sending node"),
            FieldSpec("receiver", 2, "sfixed32", doc="receiving node"),
            FieldSpec("delivered", 3, "fixed32", doc="messages delivered this tick (summed over rounds)"),
            FieldSpec("lost", 4, "fixed32", doc="messages lost this tick"),
            FieldSpec(
                "age",
                5,
                "double",
                doc="age in ticks of the message delivered this tick (0: of this tick; NaN: none delivered)",
            ),
            FieldSpec(
                "in_flight",
                6,
                "fixed32",
                doc="messages sent, not lost, still travelling at the end of the tick (delayed links)",
            ),
            FieldSpec(
                "dropped",
                7,
                "fixed32",
                doc="messages that arrived this tick but were not fused (older than the horizon, or superseded)",
            ),
            FieldSpec(
                "up", 8, "bool", doc="time-varying graphs: the link's edge is up this tick (absent on a static graph)"
            ),
        ),
        doc="one directed link at one tick",
    )
    network = MessageSpec(
        "Network",
        (
            _tick(),
            _t(),
            FieldSpec("nodes", 3, "NodeNetwork", True, doc="one entry per node, fixed order"),
            FieldSpec("links", 4, "Link", True, doc="one entry per directed link, fixed order"),
            FieldSpec("total_scalars", 5, "fixed32", doc="scalars broadcast by all nodes together this tick"),
        ),
        doc="communication of one estimator at one tick, summed over its exchange rounds",
    )
    plant = MessageSpec(
        "Plant",
        (
            _tick(),
            _t(),
            FieldSpec(
                "value",
                3,
                "double",
                True,
                doc="value every connection of an SSP system carries at this tick, converted to its input's unit (K,)",
            ),
            FieldSpec(
                "connections", 4, "string", True, doc="every connection (K,): 'component.output -> component.input'"
            ),
            FieldSpec("units", 5, "string", True, doc="unit of every value (K,), the input's (empty: none given)"),
        ),
        doc="the connections of a plant made of several FMUs (an SSP system), at every base tick",
    )
    return (
        matrix,
        array,
        truth,
        sensor,
        node_estimate,
        estimate,
        node_diag,
        diagnostics,
        node_net,
        link,
        network,
        plant,
    )


@dataclass(frozen=True)
class Protocol:
    """Every message of one log (they depend on the state names only): ``messages`` by name."""

    states: tuple[str, ...]
    messages: dict[str, MessageSpec]

    def __hash__(self) -> int:
        return hash(self.states)

    def spec(self, full_name: str) -> MessageSpec:
        name = full_name.removeprefix(PACKAGE + ".")
        if name not in self.messages:
            raise LogError(
                f"no protobuf message {full_name!r} in log format 2; messages: "
                f"{', '.join(PACKAGE + '.' + m for m in self.messages)}"
            )
        return self.messages[name]

    def descriptor_set(self) -> bytes:
        """The serialized FileDescriptorSet of every message (the data of each protobuf Schema record)."""
        return _descriptor_set(self.states)

    def proto_source(self) -> str:
        """The messages as ``.proto`` text (what ``descriptor_set`` describes), with their doc comments."""
        lines = ['syntax = "proto3";', f"package {PACKAGE};", ""]
        for msg in self.messages.values():
            lines.append(f"// {msg.doc}")
            lines.append(f"message {msg.name} {{")
            for f in msg.fields:
                label = "repeated " if f.repeated else ""
                lines.append(f"  {label}{f.type} {f.name} = {f.number};  // {f.doc}")
            lines.append("}")
            lines.append("")
        return "\n".join(lines)


@lru_cache(maxsize=64)
def protocol(states: tuple[str, ...]) -> Protocol:
    """The messages of a log whose state vector has the names ``states``."""
    if not states:
        raise LogError("log format 2 needs at least one state name")
    specs = (state_message(states), *_fixed_messages())
    return Protocol(states=tuple(states), messages={m.name: m for m in specs})


_TYPES = {"double": 1, "fixed32": 7, "sfixed32": 15, "bool": 8, "string": 9}  # FieldDescriptorProto.Type
_TYPE_MESSAGE = 11
_LABEL_OPTIONAL, _LABEL_REPEATED = 1, 3


@lru_cache(maxsize=64)
def _descriptor_set(states: tuple[str, ...]) -> bytes:
    from google.protobuf import descriptor_pb2

    proto = protocol(states)
    fds = descriptor_pb2.FileDescriptorSet()
    f = fds.file.add(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    info = f.source_code_info
    for mi, msg in enumerate(proto.messages.values()):
        d = f.message_type.add(name=msg.name)
        if msg.doc:
            info.location.add(path=[4, mi], span=[0, 0, 0], leading_comments=" " + msg.doc)
        for fi, fs in enumerate(msg.fields):
            fd = d.field.add(
                name=fs.name,
                number=fs.number,
                json_name=fs.name,
                label=_LABEL_REPEATED if fs.repeated else _LABEL_OPTIONAL,
            )
            if fs.scalar:
                fd.type = _TYPES[fs.type]
            else:
                fd.type = _TYPE_MESSAGE
                fd.type_name = f".{PACKAGE}.{fs.type}"
            if fs.doc:
                info.location.add(path=[4, mi, 2, fi], span=[0, 0, 0], leading_comments=" " + fs.doc)
    return fds.SerializeToString(deterministic=True)


def protocol_from_descriptor_set(data: bytes) -> tuple[dict[str, MessageSpec], str | None]:
    """The message specs of a serialized FileDescriptorSet (keyed by full name, as their fields' ``type`` names
    them; each spec's ``name`` is the short name) and None; or ({}, why) when it cannot be parsed."""
    from google.protobuf import descriptor_pb2
    from google.protobuf.message import DecodeError

    fds = descriptor_pb2.FileDescriptorSet()
    try:
        fds.ParseFromString(data)
    except DecodeError as exc:
        return {}, f"not a FileDescriptorSet: {exc}"
    names = {v: k for k, v in _TYPES.items()}
    out: dict[str, MessageSpec] = {}
    for f in fds.file:
        prefix = f.package + "." if f.package else ""
        for d in f.message_type:
            fields = []
            for fd in d.field:
                if fd.type == _TYPE_MESSAGE:
                    typ = fd.type_name.lstrip(".")
                elif fd.type in names:
                    typ = names[fd.type]
                else:
                    typ = f"unsupported:{fd.type}"
                fields.append(FieldSpec(fd.name, fd.number, typ, fd.label == _LABEL_REPEATED))
            out[prefix + d.name] = MessageSpec(d.name, tuple(fields))
    return out, None

"""Estimators (fusion strategies) as node blocks, and the factory that builds a network of them.

``build_estimator(kind, *, nodes, model, sensors, x0, P0, options) -> list[NodeBlock]``: one node block per node
(the port protocol of ``blocks/ports.py``: unit tests, a master of one's own);
``build_group(kind, ...)`` (same arguments): the estimator as one node group (the protocol of
``blocks.estimators.protocol``, implemented by ``blocks.estimators.group.NodeGroup``), what the co-simulation
master steps: the kind's vectorized group when its class declares ``group_class``, else the
per-node blocks behind ``BlocksGroup`` (a kind written node by node outside dcukf).

Every kind is registered with its options and capabilities (:mod:`blocks.estimators.registry`); the factory
reads those declarations, so a kind registered outside dcukf is built the same way. ``estimator_kinds()``
lists the kinds, ``estimator_kind(kind)`` gives one's declaration; ``dcukf estimators`` prints them all and
``docs/scenarios.md`` holds the same table (generated from the declarations).

Built-in kinds, in this order: ``isolated``, ``state_diffusion``, ``subspace``, ``info_diffusion``,
``hinf``, ``wac_ukf``, ``centralized``. Options common to every kind: ``rule`` ('scaled', 'equal' or a
:class:`blocks.sigma.SigmaRule`), ``diagnostics``; every kind that fuses also takes ``weights``:
'metropolis', 'uniform', 'config' (the NodeConfig weights), a matrix C (L, L) with C[j, l] = c_jl in the
order of ``nodes``, or a mapping l -> {j: c_jl}; default: the NodeConfig weights when every node has them,
else Metropolis; and ``stale`` ('propagate' or 'naive') and ``horizon`` (ticks): what the kind's group does
with a message that arrives late over a delayed link (``NodeGroup.set_stale_policy``).
else Metropolis. Kinds that fuse by a declared type (``state_diffusion``, ``subspace``, ``hinf``,
``wac_ukf``: states; ``info_diffusion``: information pairs) also take ``fusion_weights`` (a rule of
:mod:`blocks.fusion`; ``accepted_fusion_rules(kind)`` lists the ones a kind accepts) and ``fusion_params``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.blocks_group import BlocksGroup
from dcukf.blocks.estimators.chunks import RunChunks
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.protocol import NodeGroupProtocol

# registration order is the listing order
from dcukf.blocks.estimators.isolated import IsolatedNode
from dcukf.blocks.estimators.state_diffusion import StateDiffusionNode
from dcukf.blocks.estimators.subspace import SubspaceNode
from dcukf.blocks.estimators.info_diffusion import InfoDiffusionNode
from dcukf.blocks.estimators.hinf import HinfNode, hinf_constants, prefix_check
from dcukf.blocks.estimators.wac_ukf import WACNode
from dcukf.blocks.estimators.centralized import CentralizedNode
from dcukf.blocks.estimators.compiled import select_kernel
from dcukf.blocks.estimators.registry import (
    ESTIMATORS,
    EstimatorKind,
    accepted_fusion_rules,
    estimator_kind,
    estimator_kinds,
    fusion_acceptance,
    register_estimator,
    unregister_estimator,
)
from dcukf.blocks.linalg import cholesky
from dcukf.blocks.ports import NodeBlock, NodeConfig
from dcukf.blocks.sensors import SensorModel
from dcukf.blocks.sigma import get_rule
from dcukf.blocks.weights import resolve
from dcukf.declare import ParamError


def estimator_options(kind: str, options: Mapping[str, object] | None) -> dict[str, object]:
    """Every option of ``kind``: the given ones validated against its declarations, the rest at their
    defaults. ``BlockError`` names the kind, the option and what is valid."""
    entry = estimator_kind(kind)
    try:
        return entry.options(options)
    except ParamError as exc:
        where = f"estimator '{kind}', option '{exc.key}'" if exc.key else f"estimator '{kind}'"
        raise BlockError(f"{where}: {exc.detail}") from None


def _prior(name: str, key: int, x0: Mapping, P0: Mapping, n: int) -> tuple[np.ndarray, np.ndarray]:
    if key not in x0 or key not in P0:
        missing = "x0" if key not in x0 else "P0"
        raise BlockError(
            f"{missing} has no entry for {name} (key {key}); keys given: {sorted(x0 if missing == 'x0' else P0)}"
        )
    x = np.asarray(x0[key], dtype=np.float64)
    P = np.asarray(P0[key], dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != n:
        raise BlockError(f"x0[{key}] must be (B, {n}), got shape {x.shape}")
    B = x.shape[0]
    if P.shape != (B, n, n):
        raise BlockError(f"P0[{key}] must be ({B}, {n}, {n}), got shape {P.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
        raise BlockError(f"x0[{key}] / P0[{key}] must be finite")
    if not np.allclose(P, np.swapaxes(P, -1, -2), rtol=1e-10, atol=1e-14):
        raise BlockError(f"P0[{key}] must be symmetric")
    _, ok = cholesky(0.5 * (P + np.swapaxes(P, -1, -2)))
    if not ok.all():
        raise BlockError(f"P0[{key}] is not positive definite in runs {np.flatnonzero(~ok).tolist()}")
    return x.copy(), 0.5 * (P + np.swapaxes(P, -1, -2))


def _int_keys(table: Mapping) -> dict[int, dict[int, float]]:
    try:
        return {int(l): {int(j): c for j, c in dict(row).items()} for l, row in table.items()}
    except (TypeError, ValueError):
        raise BlockError(
            f"option 'weights': a table of weights maps node ids to {{neighbour id: weight}}, got {dict(table)!r}"
        ) from None


def _prepare(
    kind: str,
    nodes: Sequence[NodeConfig],
    model,
    sensors: Mapping[str, SensorModel],
    x0: Mapping[int, np.ndarray],
    P0: Mapping[int, np.ndarray],
    options: Mapping[str, object] | None,
):
    """Validated pieces of an estimator: (entry, common kwargs, own options, node list of (id, neighbours,
    weights, sensor names, x0, P0))."""
    entry = estimator_kind(kind)
    opts = estimator_options(kind, options)
    rule = get_rule(opts["rule"])
    n = int(model.n)
    for s, sm in sensors.items():
        if not isinstance(sm, SensorModel):
            raise BlockError(f"sensors['{s}'] must be a blocks.sensors.SensorModel, got {type(sm).__name__}")
    ids = [int(c.node) for c in nodes]
    if not ids:
        raise BlockError("build_estimator: 'nodes' is empty")
    if len(set(ids)) != len(ids):
        raise BlockError(f"build_estimator: node ids must be unique, got {ids}")
    neigh: dict[int, tuple[int, ...]] = {}
    idset = set(ids)
    for c in nodes:
        for s in c.sensors:
            if s not in sensors:
                raise BlockError(f"node {c.node}: sensor '{s}' is not in 'sensors'; valid: {sorted(sensors)}")
        N = tuple(dict.fromkeys([int(c.node)] + [int(j) for j in c.neighbours]))
        for j in N:
            if j not in idset:
                raise BlockError(f"node {c.node}: neighbour {j} is not a node; nodes: {ids}")
        neigh[int(c.node)] = N
    common = dict(model=model, rule=rule, diagnostics=opts["diagnostics"])
    stale = (opts["stale"], opts["horizon"]) if entry.fuses else ("propagate", 0)
    own = {p.name: opts[p.name] for p in entry.own}
    if entry.fusion is not None:
        own["fusion_weights"] = opts["fusion_weights"]
        own["fusion_params"] = opts["fusion_params"]
    if entry.network_sensors:
        own["network_sensors"] = dict(sensors)

    if entry.centralized:
        names = list(dict.fromkeys(s for c in nodes for s in c.sensors)) or list(sensors)
        x, P = _prior(f"{kind} (the scenario default)", 0, x0, P0, n)
        return entry, common, own, [(0, (0,), {0: 1.0}, tuple(names), x, P)], stale

    if entry.fuses:
        configured = {int(c.node): dict(c.weights) for c in nodes}
        spec = opts["weights"]
        if spec is None:
            spec = "config" if all(configured[l] for l in ids) else "metropolis"
        elif isinstance(spec, Mapping):  # a table l -> {j: c_jl}; TOML keys are strings
            spec = _int_keys(spec)
        weights = resolve(spec, ids, neigh, configured)
    else:
        weights = {l: {l: 1.0} for l in ids}

    out = []
    batch = None
    for c in nodes:
        l = int(c.node)
        x, P = _prior(f"node {l}", l, x0, P0, n)
        if batch is not None and x.shape[0] != batch:
            raise BlockError(f"x0[{l}] has batch {x.shape[0]} but other nodes have {batch}")
        batch = x.shape[0]
        out.append((l, neigh[l], weights[l], tuple(c.sensors), x, P))
    return entry, common, own, out, stale


def build_estimator(
    kind: str,
    *,
    nodes: Sequence[NodeConfig],
    model,
    sensors: Mapping[str, SensorModel],
    x0: Mapping[int, np.ndarray],
    P0: Mapping[int, np.ndarray],
    options: Mapping[str, object] | None = None,
) -> list[NodeBlock]:
    """Build the node blocks of one estimator over the network ``nodes``.

    model: a process model (``blocks.models``); sensors: every sensor model by name; x0 / P0: per node id
    (and key 0 for a centralized kind) the prior estimate (B, n) / covariance (B, n, n). Returns one block
    per node in the order of ``nodes`` (a centralized kind: a single block, node 0, holding every node's
    sensors). ``options`` are checked against the kind's declarations (``estimator_options``).
    """
    entry, common, own, specs, _ = _prepare(kind, nodes, model, sensors, x0, P0, options)
    return [
        entry.cls(node=l, neighbours=nb, weights=w, sensors={s: sensors[s] for s in ss}, x0=x, P0=P, **common, **own)
        for l, nb, w, ss, x, P in specs
    ]


#: node-runs per part of a vectorized group (blocks.estimators.chunks.RunChunks): bounds the memory of a step
CHUNK = 16384


def build_group(
    kind: str,
    *,
    nodes: Sequence[NodeConfig],
    model,
    sensors: Mapping[str, SensorModel],
    x0: Mapping[int, np.ndarray],
    P0: Mapping[int, np.ndarray],
    options: Mapping[str, object] | None = None,
    chunk: int | None = None,
):
    """The estimator ``kind`` over the network ``nodes`` as one group (arguments as ``build_estimator``).

    A kind whose class declares its own ``group_class`` is built as that vectorized group over every node
    (numbers identical to its node blocks); any other kind (written node by node) as its node blocks behind
    :class:`blocks.estimators.blocks_group.BlocksGroup`. A batch of more than ``chunk`` (default ``CHUNK``) node-runs
    is split over its runs into parts (``RunChunks``) when the group class allows it (``chunkable``)."""
    entry = estimator_kind(kind)
    if not entry.vectorized:
        return BlocksGroup(
            build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=options)
        )
    entry, common, own, specs, stale = _prepare(kind, nodes, model, sensors, x0, P0, options)
    configs = [NodeConfig(l, nb, w, ss) for l, nb, w, ss, _, _ in specs]
    used = {s: sensors[s] for _, _, _, ss, _, _ in specs for s in ss}
    x = np.stack([sp[4] for sp in specs], axis=1)
    P = np.stack([sp[5] for sp in specs], axis=1)
    chosen = estimator_options(kind, options)["kernel"]
    cls, kernel, note = select_kernel(kind, model, used, {**own, "kernel": chosen}, entry.cls.group_class)
    B, L = x.shape[0], x.shape[1]
    per = max(1, int(CHUNK if chunk is None else chunk) // L)
    if B <= per or not getattr(cls, "chunkable", True):
        parts, bounds = [cls(configs=configs, sensors=used, x0=x, P0=P, **common, **own)], [(0, B)]
    else:
        bounds = [(a, min(B, a + per)) for a in range(0, B, per)]
        parts = [cls(configs=configs, sensors=used, x0=x[a:b], P0=P[a:b], **common, **own) for a, b in bounds]
    for g in parts:
        g.set_stale_policy(*stale)
        g.kernel, g.kernel_note = kernel, note
    if len(parts) == 1:
        return parts[0]
    chunks = RunChunks(parts, bounds)
    chunks.kernel, chunks.kernel_note = kernel, note
    return chunks


__all__ = [
    "build_estimator",
    "build_group",
    "NodeGroup",
    "NodeGroupProtocol",
    "BlocksGroup",
    "RunChunks",
    "estimator_options",
    "estimator_kind",
    "estimator_kinds",
    "accepted_fusion_rules",
    "fusion_acceptance",
    "register_estimator",
    "unregister_estimator",
    "EstimatorKind",
    "ESTIMATORS",
    "FilterNode",
    "IsolatedNode",
    "StateDiffusionNode",
    "SubspaceNode",
    "InfoDiffusionNode",
    "HinfNode",
    "WACNode",
    "CentralizedNode",
    "hinf_constants",
    "prefix_check",
]

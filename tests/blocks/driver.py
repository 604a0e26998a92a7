"""A minimal tick-by-tick driver for node blocks (the real master lives in cosim/), plus truth simulation.

``run`` follows the protocol of ``blocks/ports.py``: predict for tick > 0, update with the samples of the
tick, the estimator's exchange rounds over one-hop links (ideal delivery unless a ``lost`` function says
otherwise), then estimate and diagnostics.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from dcukf.blocks.ports import Delivery, NodeBlock


@dataclass
class History:
    """x[node]: (T, B, n); P[node]: (T, B, n, n); diverged[node]: (T, B); diag[node]: list of dicts per tick;
    scalars[node]: (T,) scalars sent per run per tick (all rounds)."""

    x: dict[int, np.ndarray] = field(default_factory=dict)
    P: dict[int, np.ndarray] = field(default_factory=dict)
    diverged: dict[int, np.ndarray] = field(default_factory=dict)
    diag: dict[int, list] = field(default_factory=dict)
    scalars: dict[int, np.ndarray] = field(default_factory=dict)


def run(
    blocks: Sequence[NodeBlock],
    ticks: int,
    samples: Callable[[int], Mapping[str, np.ndarray]],
    u: Callable[[int], np.ndarray | None] | None = None,
    lost: Callable[[int, int, int, int], np.ndarray] | None = None,
    after_tick: Callable[[int], None] | None = None,
) -> History:
    """Drive ``blocks`` for ticks 0..ticks-1. samples(tick) -> {sensor: (B, p)}; u(tick) -> (B, n_u) or None;
    lost(tick, round, sender, receiver) -> (B,) bool of lost messages (ideal links when None)."""
    by_id = {b.node: b for b in blocks}
    B = blocks[0].batch
    xs = {b.node: [] for b in blocks}
    Ps = {b.node: [] for b in blocks}
    dv = {b.node: [] for b in blocks}
    dg = {b.node: [] for b in blocks}
    sc = {b.node: [] for b in blocks}
    rounds = max(b.rounds for b in blocks)
    for n in range(ticks):
        s = samples(n)
        for b in blocks:
            if n > 0:
                b.predict(n, None if u is None else u(n))
            b.update(n, s)
        sent = {b.node: 0 for b in blocks}
        for r in range(rounds):
            out = {b.node: (b.outbox(n, r) if r < b.rounds else None) for b in blocks}
            for nd, m in out.items():
                if m is not None:
                    sent[nd] += m.scalars
            for b in blocks:
                if r >= b.rounds:
                    continue
                inbox = []
                for j in b.neighbours:
                    m = out.get(j)
                    if m is None:
                        continue
                    d = np.ones(B, dtype=bool)
                    if lost is not None and j != b.node:
                        d = ~np.asarray(lost(n, r, j, b.node), dtype=bool)
                    inbox.append(Delivery(m, d))
                b.receive(n, r, inbox)
        for b in blocks:
            e = b.estimate()
            xs[b.node].append(np.array(e.x))
            Ps[b.node].append(np.array(e.P))
            dv[b.node].append(np.array(e.diverged))
            dg[b.node].append(b.diagnostics())
            sc[b.node].append(sent[b.node])
        if after_tick is not None:
            after_tick(n)
    h = History()
    for nd in by_id:
        h.x[nd] = np.stack(xs[nd])
        h.P[nd] = np.stack(Ps[nd])
        h.diverged[nd] = np.stack(dv[nd])
        h.diag[nd] = dg[nd]
        h.scalars[nd] = np.array(sc[nd])
    return h


def simulate(
    step: Callable[[np.ndarray, np.ndarray], np.ndarray],
    x0: np.ndarray,
    ticks: int,
    Q: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Truth x_0..x_{T-1} (T, B, n): x_{k+1} = step(x_k) + w_k, w_k ~ N(0, Q) (Q may be singular)."""
    B, n = x0.shape
    ev, V = np.linalg.eigh(Q)
    S = V * np.sqrt(np.clip(ev, 0, None))
    xs = [x0]
    for _ in range(ticks - 1):
        xs.append(step(xs[-1]) + rng.standard_normal((B, n)) @ S.T)
    return np.stack(xs)


def measurements(
    truth: np.ndarray, sensors: Mapping[str, object], periods: Mapping[str, int], rng: np.random.Generator
) -> Callable[[int], dict[str, np.ndarray]]:
    """samples(tick) for SensorModels with periods k_s (sample when tick % k_s == 0), noise N(0, R_s)."""
    T, B, _ = truth.shape
    data = {}
    for name, sm in sensors.items():
        L = np.linalg.cholesky(sm.R)
        data[name] = np.reshape(sm.h(truth), (T, B, -1)) + rng.standard_normal((T, B, sm.p)) @ L.T

    def samples(n: int) -> dict[str, np.ndarray]:
        return {s: data[s][n] for s in sensors if n % periods.get(s, 1) == 0}

    return samples


def run_group(
    group,
    ticks: int,
    samples: Callable[[int], Mapping[str, np.ndarray]],
    lost: Callable[[int, int, int, int], np.ndarray],
):
    """Drive a node group for ticks 0..ticks-1: predict, update, its exchange rounds with the loss pattern
    ``lost(tick, round, sender, receiver) -> (B,) bool``. Returns x (T, B, L, n), P (T, B, L, n, n), diverged
    (T, B, L), diagnostics (T lists of L dicts), scalars (T, L)."""
    ids, valid = group.neighbour_table()
    K, L, B = ids.shape[1], len(group.nodes), group.batch
    xs, Ps, dv, dg, sc = [], [], [], [], []
    for n in range(ticks):
        if n > 0:
            group.predict(n, None)
        group.update(n, samples(n))
        total = np.zeros(L, dtype=np.int64)
        for r in range(group.rounds):
            d = np.ones((K, B, L), dtype=bool)
            for l, node in enumerate(group.nodes):
                for k in range(K):
                    j = int(ids[l, k])
                    if valid[l, k] and j != node:
                        d[k, :, l] = ~lost(n, r, j, node)
            sent, s = group.exchange(n, r, d)
            total += np.where(sent, s, 0)
        x, P, div = group.estimate()
        xs.append(np.array(x))
        Ps.append(np.array(P))
        dv.append(np.array(div))
        dg.append([dict(m) for m in group.diagnostics()])
        sc.append(total)
    return np.stack(xs), np.stack(Ps), np.stack(dv), dg, np.stack(sc)

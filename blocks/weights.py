"""Combination weights c_{j,l} (sender j, receiver l) for diffusion and consensus (eq. Adiff).

Valid weights are left-stochastic and compatible with the graph: c_{j,l} >= 0, c_{j,l} = 0 unless
j in N_l, sum_{j in N_l} c_{j,l} = 1. Neighbourhoods include the node itself.
Weights are held per receiver: ``weights[l][j] = c_{j,l}``. As a matrix C, C[j, l] = c_{j,l} with rows and
columns in the given node order, so the columns sum to one.

At run time a receiver renormalizes its weights over the messages that were actually delivered
(:func:`renormalize`), per run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks.errors import BlockError

Neighbourhoods = Mapping[int, Sequence[int]]
Weights = dict[int, dict[int, float]]


def _check_graph(neigh: Neighbourhoods, symmetric: bool, who: str) -> None:
    for l, N in neigh.items():
        if l not in N:
            raise BlockError(f"{who}: neighbourhood of node {l} must include the node itself, got {list(N)}")
        for j in N:
            if j not in neigh:
                raise BlockError(f"{who}: node {l} lists neighbour {j}, which is not a node; nodes: {sorted(neigh)}")
            if symmetric and l not in neigh[j]:
                raise BlockError(f"{who}: the graph must be undirected: {j} is a neighbour of {l} but not vice versa")


def metropolis(neigh: Neighbourhoods) -> Weights:
    """Metropolis weights c_{j,l} = 1/(1 + max(d_j, d_l)) for neighbours j != l, c_{l,l} = 1 - sum of the
    others; d = number of neighbours other than the node itself. Needs an undirected graph."""
    _check_graph(neigh, True, "metropolis weights")
    deg = {l: len(set(N) - {l}) for l, N in neigh.items()}
    out: Weights = {}
    for l, N in neigh.items():
        row = {j: 1.0 / (1.0 + max(deg[j], deg[l])) for j in N if j != l}
        row[l] = 1.0 - sum(row.values())
        out[l] = row
    return out


def uniform(neigh: Neighbourhoods) -> Weights:
    """Uniform weights c_{j,l} = 1/|N_l| over each neighbourhood."""
    _check_graph(neigh, False, "uniform weights")
    return {l: {j: 1.0 / len(set(N)) for j in set(N)} for l, N in neigh.items()}


def from_matrix(C, order: Sequence[int], neigh: Neighbourhoods) -> Weights:
    """Weights from a matrix C (L, L) with C[j, l] = c_{j,l}, rows/columns in ``order``; validated."""
    C = np.asarray(C, dtype=np.float64)
    L = len(order)
    if C.shape != (L, L):
        raise BlockError(f"weights matrix must be ({L}, {L}) for nodes {list(order)} (C[j, l] = c_jl), got {C.shape}")
    idx = {node: i for i, node in enumerate(order)}
    for l in order:
        for j in order:
            c = C[idx[j], idx[l]]
            if c != 0.0 and j not in neigh[l]:
                raise BlockError(
                    f"weights matrix: c[{j},{l}] = {c:g} but node {j} is not a neighbour of node {l} "
                    f"(graph-compatible weights are zero outside N_{l} = {sorted(neigh[l])})"
                )
    w = {l: {j: float(C[idx[j], idx[l]]) for j in neigh[l]} for l in order}
    validate(w, neigh)
    return w


def validate(weights: Mapping[int, Mapping[int, float]], neigh: Neighbourhoods, tol: float = 1e-9) -> Weights:
    """Check weights[l][j] = c_{j,l}: finite, >= 0, only for j in N_l, summing to 1 over N_l. Returns a copy."""
    _check_graph(neigh, False, "combination weights")
    out: Weights = {}
    for l, N in neigh.items():
        if l not in weights:
            raise BlockError(f"combination weights: none given for node {l}")
        row = dict(weights[l])
        for j, c in row.items():
            if j not in N:
                raise BlockError(f"combination weights: c[{j},{l}] given but {j} is not in N_{l} = {sorted(N)}")
            if not (np.isfinite(c) and c >= 0):
                raise BlockError(f"combination weights: c[{j},{l}] = {c!r} must be finite and >= 0")
        total = sum(row.values())
        if abs(total - 1.0) > tol:
            raise BlockError(
                f"combination weights: the weights into node {l} sum to {total:.12g}; "
                f"left-stochastic weights sum to 1 over N_{l} = {sorted(N)}"
            )
        out[l] = {j: float(row.get(j, 0.0)) for j in N}
    return out


def as_matrix(weights: Mapping[int, Mapping[int, float]], order: Sequence[int]) -> np.ndarray:
    """C (L, L) with C[j, l] = c_{j,l} in ``order``."""
    idx = {node: i for i, node in enumerate(order)}
    C = np.zeros((len(order), len(order)))
    for l, row in weights.items():
        for j, c in row.items():
            C[idx[j], idx[l]] = c
    return C


def resolve(
    spec, order: Sequence[int], neigh: Neighbourhoods, configured: Mapping[int, Mapping[int, float]] | None
) -> Weights:
    """Weights from an option value: 'metropolis', 'uniform', 'config' (the NodeConfig weights), a matrix
    C[j, l], or a mapping l -> {j: c_jl}. Always validated."""
    if isinstance(spec, str):
        if spec == "metropolis":
            return validate(metropolis(neigh), neigh)
        if spec == "uniform":
            return validate(uniform(neigh), neigh)
        if spec == "config":
            if not configured or any(not configured.get(l) for l in order):
                raise BlockError("option 'weights' = 'config' but some NodeConfig has no weights")
            return validate(configured, neigh)
        raise BlockError(
            f"option 'weights' = {spec!r}: valid are 'metropolis', 'uniform', 'config', "
            f"a matrix C[j, l] = c_jl, or a mapping node -> {{neighbour: weight}}"
        )
    if isinstance(spec, Mapping):
        return validate(spec, neigh)
    return from_matrix(spec, order, neigh)


def renormalize(c: np.ndarray, delivered: np.ndarray, own: int) -> np.ndarray:
    """Per-run weights over the delivered messages.

    c: (k,) nominal weights of the k messages at hand, or (k, M) per receiver-run column; delivered: (k, M)
    bool (M: runs, or runs x receivers of a node group); own: index of the receiver's own message (always
    counted as delivered). Returns (k, M), each column summing to 1; a column in which every delivered weight
    is zero falls back to its own message alone. The totals are summed in message order (elementwise), so each
    column's numbers do not depend on M.
    """
    d = np.asarray(delivered).astype(bool).copy()
    d[own] = True
    c = np.asarray(c, dtype=np.float64)
    w = (c[:, None] if c.ndim == 1 else c) * d
    tot = w[0].copy()
    for j in range(1, w.shape[0]):
        tot += w[j]
    zero = tot <= 0
    if zero.any():
        w[:, zero] = 0.0
        w[own, zero] = 1.0
        tot = np.where(zero, 1.0, tot)
    return w / tot


#: the rules :func:`current_weights` can recompute on a time-varying graph (a given matrix cannot be)
SWITCHING_RULES = ("metropolis", "uniform")


def current_weights(rule: str, up: np.ndarray, nbr_pos: np.ndarray, own: int = 0) -> np.ndarray:
    """Combination weights recomputed on the graph that is up, per run and receiver.

    up: (K, B, L) bool, slot k of receiver l is a neighbour joined to it by an edge that is up in run b (the
    own slot ``own`` is always counted, padding slots must be False); nbr_pos: (L, K) int, the receiver
    index (0..L-1) of the node in slot k of receiver l (any index where the slot is never up). With
    d_l = the number of up neighbours of l in that run:
    ``metropolis``: c_{j,l} = 1 / (1 + max(d_j, d_l)) on up slots j != l, c_{l,l} = 1 - sum of the others;
    ``uniform``: c_{j,l} = 1 / (1 + d_l) on up slots and the own slot.
    Returns (K, B, L) float64: every column (b, l) sums to 1 and is zero on the slots that are not up. The
    sums run in slot order (elementwise), so each run's numbers do not depend on B.
    """
    if rule not in SWITCHING_RULES:
        raise BlockError(
            f"weights on a time-varying graph: rule {rule!r} cannot be recomputed per tick; valid: "
            f"{', '.join(SWITCHING_RULES)}"
        )
    u = np.asarray(up, dtype=bool).copy()
    K, B, L = u.shape
    u[own] = True
    deg = np.zeros((B, L), dtype=np.int64)
    for k in range(K):
        if k != own:
            deg += u[k]
    w = np.zeros((K, B, L))
    if rule == "uniform":
        share = 1.0 / (1.0 + deg)
        w[u] = np.broadcast_to(share, (K, B, L))[u]
        return w
    pos = np.asarray(nbr_pos, dtype=np.int64)
    own_total = np.zeros((B, L))
    for k in range(K):
        if k == own:
            continue
        dj = deg[:, np.clip(pos[:, k], 0, L - 1)]  # (B, L): degree of slot k's node
        wk = np.where(u[k], 1.0 / (1.0 + np.maximum(dj, deg)), 0.0)
        w[k] = wk
        own_total += wk
    w[own] = 1.0 - own_total
    return w

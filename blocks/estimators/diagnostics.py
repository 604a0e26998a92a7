"""The per-node diagnostics of a node group for one tick, built on access (:class:`GroupDiagnostics`), and
those of a group split over its runs (:class:`ChunkedDiagnostics`, ``blocks.estimators.chunks``).

Item l is node l's mapping key -> (B, ...) (``blocks.ports.NodeBlock.diagnostics``); ``stacked(key)`` gives
(B, L, ...) over every node without a loop over nodes (what the result store reads).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


class GroupDiagnostics(Sequence):
    """Per-node diagnostics of one tick, built on access: item l is node l's mapping key -> (B, ...), NaN in
    the runs where node l has diverged."""

    def __init__(self, L: int, chunks: list[tuple[np.ndarray | None, dict[str, np.ndarray]]], diverged: np.ndarray):
        self._L, self._chunks, self._div = L, chunks, diverged
        self._where = [None if idx is None else _positions(idx, L) for idx, _ in chunks]
        self._built: dict[int, dict[str, np.ndarray]] = {}

    def __len__(self) -> int:
        return self._L

    def __getitem__(self, l):
        if isinstance(l, slice):
            return [self[i] for i in range(*l.indices(self._L))]
        if not -self._L <= l < self._L:
            raise IndexError(l)
        l = l % self._L
        if l in self._built:
            return self._built[l]
        out: dict[str, np.ndarray] = {}
        for (idx, d), where in zip(self._chunks, self._where):
            g = l if where is None else where[l]
            if g < 0:
                continue
            for k, v in d.items():
                out[k] = v[:, g]
        div = self._div[:, l]
        if div.any():
            for k, v in out.items():
                v = np.array(v, dtype=np.float64)
                v[div] = np.nan
                out[k] = v
        self._built[l] = out
        return out

    def stacked(self, key: str) -> np.ndarray | None:
        """(B, L, ...) of ``key`` over every node, NaN for the nodes that did not compute it this tick and in
        diverged runs; None when no node computed it. ValueError when nodes computed it with different shapes
        (e.g. ``subspace``'s reduced F)."""
        parts = [(idx, d[key]) for idx, d in self._chunks if key in d]
        if not parts:
            return None
        shape = parts[0][1].shape[2:]
        if any(v.shape[2:] != shape for _, v in parts):
            raise ValueError(f"diagnostics key '{key}' has different shapes at different nodes")
        B = self._div.shape[0]
        out = np.full((B, self._L) + shape, np.nan)
        for idx, v in parts:
            if idx is None:
                out[:] = v
            else:
                out[:, idx] = v
        out[self._div] = np.nan
        return out


def _positions(idx: np.ndarray, L: int) -> np.ndarray:
    pos = np.full(L, -1, dtype=np.int64)
    pos[idx] = np.arange(len(idx))
    return pos


class ChunkedDiagnostics(Sequence):
    """Per-node diagnostics of a chunked group: item l joins the parts' item l along the runs."""

    def __init__(self, parts: Sequence[Sequence[Mapping[str, np.ndarray]]]):
        self._parts = list(parts)
        self._built: dict[int, dict[str, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self._parts[0])

    def __getitem__(self, l):
        if isinstance(l, slice):
            return [self[i] for i in range(*l.indices(len(self)))]
        if not -len(self) <= l < len(self):
            raise IndexError(l)
        l = l % len(self)
        if l not in self._built:
            ds = [p[l] for p in self._parts]
            self._built[l] = {k: np.concatenate([d[k] for d in ds], axis=0) for k in ds[0]}
        return self._built[l]

    def stacked(self, key: str) -> np.ndarray | None:
        """As ``GroupDiagnostics.stacked``, the parts joined along the runs."""
        parts = [p.stacked(key) for p in self._parts]
        if all(v is None for v in parts):
            return None
        if any(v is None for v in parts):
            raise ValueError(f"diagnostics key '{key}' is missing in some runs")
        return np.concatenate(parts, axis=0)

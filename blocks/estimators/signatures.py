"""The sensors of a node group: sensor families, the nodes' sensor slots, and the signature groups of a tick.

Nodes whose sampled sensors have the same *families* are updated together: linear sensors of the same output
dimension form one family, evaluated as one stacked product with each node's C; the sensors whose outputs are
columns of one shared vectorized function (``blocks.sensors.SharedOutputs``, e.g. every machine's
electrical power) form one family per output dimension, evaluated by one call of the function over the
points of all their nodes, each node picking its columns; any other sensor is its own family. At a tick, the nodes that sampled are grouped by the families of their sampled sensors (a
:class:`SignatureGroup`); each signature group is one batched CUKF update, and a node without a sample is
simply in no group (masking, not a branch per node).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.ports import NodeConfig, SensorLayout
from dcukf.blocks.sensors import SensorModel


def family(sm: SensorModel) -> tuple:
    """Nodes whose sampled sensors have the same families are updated together: the linear sensors of one
    output dimension p; the sensors of one shared function (``blocks.sensors.SharedOutputs``) and p; any
    other sensor alone."""
    if sm.is_linear:
        return ("linear", sm.p)
    if sm.is_shared:
        return ("shared", sm.shared.key, sm.p)
    return ("function", sm.name)


@dataclass
class SignatureGroup:
    """Nodes ``idx`` (Lg,) updated together this tick with the sensors ``sens`` (Lg, q) (group sensor indices,
    one column per sampled position, each column of one family)."""

    idx: np.ndarray
    sens: np.ndarray


class StackedNames:
    """The stacked sensor name of each node of a signature group, built only when asked (failure messages):
    ``names[g]`` -> 's1+s2'; ``tagged('y')[g]`` -> 'y[s1+s2]'."""

    def __init__(self, names: Sequence[str], sens: np.ndarray, tag: str = ""):
        self._names, self._sens, self._tag = names, sens, tag

    def __getitem__(self, g: int) -> str:
        s = "+".join(self._names[j] for j in self._sens[g])
        return f"{self._tag}[{s}]" if self._tag else s

    def __len__(self) -> int:
        return len(self._sens)

    def tagged(self, tag: str) -> "StackedNames":
        return StackedNames(self._names, self._sens, tag)


class SensorTables:
    """The sensors of the L nodes ``configs`` (state dimension n): ``sensor_models`` and ``layout`` (every
    sensor of the nodes, in order of first use), ``slot`` (L, S) each node's sensors as layout indices (-1:
    padding), ``node_class`` (L,) the index of each node's tuple of families; per output dimension p every
    sensor's R, C (its linear rows; zero where not of that p / not linear) and shared-function columns (-1
    where not shared), so a signature group gathers its nodes' matrices in one indexing."""

    def __init__(self, configs: Sequence[NodeConfig], sensors: Mapping[str, SensorModel], n: int):
        self.configs = list(configs)
        self.L, self.n = len(self.configs), int(n)
        names: list[str] = []
        for c in self.configs:
            for s in c.sensors:
                if s not in sensors:
                    raise BlockError(f"node {c.node}: sensor '{s}' is not in 'sensors'; valid: {sorted(sensors)}")
                if s not in names:
                    names.append(s)
        self.sensor_models = {s: sensors[s] for s in names}
        self.layout = SensorLayout(names, [sensors[s].p for s in names])
        S = max((len(c.sensors) for c in self.configs), default=0)
        self.slot = np.full((self.L, S), -1, dtype=np.int64)
        families: dict[tuple, int] = {}
        self.node_class = np.zeros(self.L, dtype=np.int64)
        self._class_families: list[tuple] = []
        for l, c in enumerate(self.configs):
            fam = []
            for i, s in enumerate(c.sensors):
                self.slot[l, i] = self.layout.index[s]
                fam.append(family(sensors[s]))
            key = tuple(fam)
            if key not in families:
                families[key] = len(families)
                self._class_families.append(key)
            self.node_class[l] = families[key]
        self._pow2 = 1 << np.arange(S, dtype=np.int64)
        self._models = [self.sensor_models[s] for s in names]
        # per output dimension p, every sensor's R (S, p, p) and C (S, p, n) (zero where not of that p / not
        # linear), so a signature group gathers its nodes' matrices in one indexing
        n = self.n
        self._R_by_p: dict[int, np.ndarray] = {}
        self._C_by_p: dict[int, np.ndarray] = {}
        self._cols_by_p: dict[int, np.ndarray] = {}
        for p in sorted(set(int(m.p) for m in self._models)):
            R = np.zeros((len(names), p, p))
            C = np.zeros((len(names), p, n))
            cols = np.full((len(names), p), -1, dtype=np.int64)
            for i, m in enumerate(self._models):
                if m.p == p:
                    R[i] = m.R
                    if m.is_linear:
                        C[i] = m.C
                    elif m.is_shared:
                        cols[i] = m.columns
                        if m.rows is not None:
                            C[i] = m.rows
            self._R_by_p[p], self._C_by_p[p], self._cols_by_p[p] = R, C, cols
        self._frame_maps: dict[int, tuple[SensorLayout, np.ndarray]] = {}

    def signature_groups(self, sampled: np.ndarray) -> list[SignatureGroup]:
        """The nodes with a sample this tick, grouped by the families of their sampled sensors."""
        if self.slot.shape[1] == 0 or not sampled.any():
            return []
        ext = np.append(sampled, False)
        smp = ext[self.slot]  # (L, S): slot -1 -> the appended False
        code = smp.astype(np.int64) @ self._pow2
        key = self.node_class * (1 << self.slot.shape[1]) + code
        out = []
        for k in np.unique(key[code > 0]):
            idx = np.flatnonzero(key == k)
            c = int(code[idx[0]])
            pos = [i for i in range(self.slot.shape[1]) if c >> i & 1]
            out.append(SignatureGroup(idx, self.slot[idx][:, pos]))
        return out

    def stacked_h(self, sens: np.ndarray, B: int):
        """h over the stacked sensors ``sens`` (Lg, q) of Lg nodes in B runs: points (B*Lg, N, n) ->
        (B*Lg, N, p); and R (Lg, p, p), the column offsets (Lg, p) into the layout row, and each node's stacked
        name (lazily)."""
        Lg, q = sens.shape
        n = self.n
        lp = self.layout.p
        parts = []
        for i in range(q):
            col = sens[:, i]
            first = self._models[col[0]]
            Ct = np.swapaxes(self._C_by_p[first.p][col], -1, -2)  # (Lg, n, p_i)
            if first.is_linear:
                parts.append(("linear", Ct, first.p))
            elif first.is_shared:
                parts.append(("shared", _SharedPart(first.shared, self._cols_by_p[first.p][col], Ct), first.p))
            else:
                parts.append(("function", first, first.p))

        def h(X: np.ndarray) -> np.ndarray:
            N = X.shape[-2]
            Xg = X.reshape(B, Lg, N, n)
            outs = []
            for kind, obj, p in parts:
                if kind == "linear":
                    outs.append(np.matmul(Xg, obj[None]))
                elif kind == "shared":
                    outs.append(obj(Xg))
                else:
                    outs.append(np.reshape(obj.h(Xg), (B, Lg, N, p)))
            Z = outs[0] if len(outs) == 1 else np.concatenate(outs, axis=-1)
            return Z.reshape(B * Lg, N, -1)

        if any(kind == "linear" or (kind == "shared" and obj.linear is not None) for kind, obj, _ in parts):

            def deviations(x: np.ndarray, dX: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                """(h(x) (B*Lg, p), h(x + dX) - h(x) (B*Lg, N, p)): the linear parts (and linear outputs of a
                shared part) as C x and C dX (no cancellation against a large x), the others as 0 and
                h(x + dX) (their old numbers)."""
                N = dX.shape[-2]
                dXg = dX.reshape(B, Lg, N, n)
                xg = x.reshape(B, Lg, 1, n)
                z0s, outs = [], []
                for kind, obj, p in parts:
                    if kind == "linear":
                        z0s.append(np.matmul(xg, obj[None]))
                        outs.append(np.matmul(dXg, obj[None]))
                    elif kind == "shared":
                        z0, dz = obj.deviations(xg, dXg)
                        z0s.append(z0)
                        outs.append(dz)
                    else:
                        z0s.append(np.zeros((B, Lg, 1, p)))
                        outs.append(np.reshape(obj.h(dXg + xg), (B, Lg, N, p)))
                Z0 = z0s[0] if len(z0s) == 1 else np.concatenate(z0s, axis=-1)
                Z = outs[0] if len(outs) == 1 else np.concatenate(outs, axis=-1)
                return Z0.reshape(B * Lg, -1), Z.reshape(B * Lg, N, -1)

            h.deviations = deviations  # read by cukf.update

        ps = [int(lp[sens[0, i]]) for i in range(q)]
        if q == 1:
            R = self._R_by_p[ps[0]][sens[:, 0]]
        else:
            R = np.zeros((Lg, sum(ps), sum(ps)))
            o = 0
            for i, p in enumerate(ps):
                R[:, o : o + p, o : o + p] = self._R_by_p[p][sens[:, i]]
                o += p
        off = self.layout.offsets
        cols = (
            off[sens[:, 0]][:, None] + np.arange(ps[0])[None, :]
            if q == 1
            else np.concatenate([off[sens[:, i]][:, None] + np.arange(ps[i])[None, :] for i in range(q)], axis=1)
        )
        return h, R, cols, StackedNames(self.layout.names, sens)


class _SharedPart:
    """One column of a signature group whose sensors are columns of one shared function: ``fn``
    (``SharedOutputs``), ``cols`` (Lg, p) each node's columns of it (-1: a linear output, row in ``Ct``
    (Lg, n, p))."""

    def __init__(self, fn, cols: np.ndarray, Ct: np.ndarray):
        self.fn = fn
        self.mask = cols >= 0
        self.linear = None if self.mask.all() else Ct
        self.same = bool((cols == cols[:1]).all())  # every node takes the same columns
        self.cols = np.maximum(cols, 0)

    def _pick(self, X: np.ndarray) -> np.ndarray:
        """The nodes' shared outputs at points X (B, Lg, N, n) -> (B, Lg, N, p), one call of the function."""
        B, Lg, N, _ = X.shape
        F = np.reshape(np.asarray(self.fn(X), dtype=np.float64), (B, Lg, N, self.fn.k))
        if self.same:
            return F[..., self.cols[0]]
        return np.take_along_axis(
            F, np.broadcast_to(self.cols[None, :, None, :], (B, Lg, N, self.cols.shape[1])), axis=-1
        )

    def __call__(self, X: np.ndarray) -> np.ndarray:
        Z = self._pick(X)
        if self.linear is not None:
            Z = np.where(self.mask[None, :, None, :], Z, np.matmul(X, self.linear[None]))
        return Z

    def deviations(self, xg: np.ndarray, dXg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(z0 (B, Lg, 1, p), dz (B, Lg, N, p)): the linear outputs as C x and C dX, the shared ones as 0 and
        their values at x + dX."""
        Z = self._pick(dXg + xg)
        B, Lg, _, p = Z.shape
        if self.linear is None:
            return np.zeros((B, Lg, 1, p)), Z
        return np.matmul(xg, self.linear[None]), np.where(
            self.mask[None, :, None, :], Z, np.matmul(dXg, self.linear[None])
        )

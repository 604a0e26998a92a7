"""Messages inside a node group: what every node broadcasts in one round (:class:`Outgoing`) and what the
receivers got (:class:`Inbox`: a whole group's, :class:`GroupInbox`; a single node's, :class:`PortInbox`).

A receiver gathers its neighbours' entries through the padded neighbour table ``nbr_idx`` (L, K) of its
group (own message first, padding marked invalid), with the per-run delivery mask of the link model
(K, B, L), and combines them with its weights renormalized over what was delivered
(``blocks.weights.renormalize``), summed in neighbour order (``Inbox.wsum``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dcukf.blocks.linalg import cholesky, inv_from_cholesky
from dcukf.blocks.ports import Message
from dcukf.blocks.weights import renormalize

if TYPE_CHECKING:
    from dcukf.blocks.estimators.group import NodeGroup


@dataclass
class Outgoing:
    """What every node of a group broadcasts in one round: ``fields`` name -> (B, L, ...), ``sent`` (L,) which
    nodes send at all, ``scalars`` (L,) scalars each sending node broadcasts per run."""

    fields: dict[str, np.ndarray]
    sent: np.ndarray
    scalars: np.ndarray
    symmetric: frozenset[str] = frozenset()


def field_scalars(fields: Mapping[str, np.ndarray], symmetric: frozenset[str]) -> int:
    """Scalars per node per run of group fields (B, L, ...) (symmetric (B, L, k, k) fields: k(k+1)/2)."""
    total = 0
    for name, arr in fields.items():
        if name in symmetric:
            k = arr.shape[-1]
            total += k * (k + 1) // 2
        else:
            total += int(np.prod(arr.shape[2:], dtype=np.int64))
    return total


class Inbox:
    """What the L receivers of a group got in one round, slot k = 0..K-1 of each receiver's neighbourhood.

    ``delivered`` (K, B, L): the message of slot k reached the receiver in that run (own slot always True when
    the receiver sent; False for padding and for neighbours that sent nothing); ``c`` (K, L) the nominal
    weights c_{j,l} of the slots; ``own`` the receiver's own slot. ``field(name, k)`` -> (B, L, ...) the
    slot-k senders' field; ``senders`` (K, L) node ids (-1 for padding)."""

    K: int
    delivered: np.ndarray
    c: np.ndarray
    own: int
    senders: np.ndarray

    def field(self, name: str, k: int) -> np.ndarray:
        raise NotImplementedError

    def _tiled_c(self, B: int) -> np.ndarray:
        return np.tile(self.c, (1, B))

    def weights(self) -> np.ndarray:
        """(K, B, L) weights renormalized per run over the delivered slots (columns sum to one)."""
        K, B, L = self.delivered.shape
        w = renormalize(self._tiled_c(B), self.delivered.reshape(K, B * L), self.own)
        return w.reshape(K, B, L)

    def wsum(self, w: np.ndarray, name: str) -> np.ndarray:
        """sum_k w_k field_k per receiver and run, summed in slot order: w (K, B, L) -> (B, L, ...)."""
        out = None
        for k in range(self.K):
            A = self.field(name, k)
            wk = w[k].reshape(w.shape[1:] + (1,) * (A.ndim - 2))
            if out is None:
                out = wk * A
            else:
                out += wk * A
        return out


class GroupInbox(Inbox):
    """The inbox of a whole group: slot k of receiver l is node ``nbr_idx[l, k]`` of the same group."""

    def __init__(self, group: NodeGroup, out: Outgoing, delivered: np.ndarray):
        self.group, self.out = group, out
        self.K = group.K
        d = np.asarray(delivered, dtype=bool) & group.nbr_valid.T[:, None, :] & out.sent[group.nbr_idx].T[:, None, :]
        self.delivered = d
        self.c = group.C.T
        self.own = 0

    @property
    def senders(self) -> np.ndarray:
        return np.where(self.group.nbr_valid, self.group.nbr_ids, -1).T

    def _tiled_c(self, B: int) -> np.ndarray:
        return self.group.slot_weights(B)

    def field(self, name: str, k: int) -> np.ndarray:
        arr = self.out.fields[name]
        idx = self.group.nbr_idx[:, k]
        if k == 0:  # own slot: every receiver's own entry
            return arr
        return arr[:, idx]


class PortInbox(Inbox):
    """The inbox of a single node (a group of one) built from the ``Message`` objects it received."""

    def __init__(self, messages: Sequence[Message], delivered: np.ndarray, c: np.ndarray, own: int):
        self.messages = list(messages)
        self.K = len(self.messages)
        self.delivered = np.asarray(delivered, dtype=bool)[:, :, None]
        self.c = np.asarray(c, dtype=np.float64)[:, None]
        self.own = own
        self.senders = np.array([[m.sender] for m in self.messages], dtype=np.int64).reshape(self.K, 1)

    def field(self, name: str, k: int) -> np.ndarray:
        return self.messages[k].fields[name][:, None]


def _trace(A: np.ndarray) -> np.ndarray:
    return np.trace(A, axis1=-2, axis2=-1)


def _inverse(A: np.ndarray) -> np.ndarray:
    """A^{-1} (..., n, n) of symmetric positive definite matrices (NaN where the factorization fails)."""
    n = A.shape[-1]
    Lc, ok = cholesky(A.reshape(-1, n, n))
    return np.where(ok[:, None, None], inv_from_cholesky(Lc), np.nan).reshape(A.shape)


def _trace_of_inverse(A: np.ndarray) -> np.ndarray:
    return _trace(_inverse(A))


#: quantities of ``blocks.fusion.QUANTITIES`` a receiver computes from a field the message carries anyway
#: (so they cost no scalars): quantity -> ((field, function of the slot's field), ...) in order of preference
DERIVED = {"trP": (("P", _trace), ("Omega", _trace_of_inverse)), "Omega": (("P", _inverse),)}


class DerivedInbox(Inbox):
    """An inbox with some fusion quantities computed at the receiver from other fields (``DERIVED``)."""

    def __init__(self, inbox: Inbox, derived: Mapping[str, tuple]):
        self._inbox, self._derived = inbox, derived
        self.K, self.delivered, self.c, self.own = inbox.K, inbox.delivered, inbox.c, inbox.own

    @property
    def senders(self) -> np.ndarray:
        return self._inbox.senders

    def weights(self) -> np.ndarray:
        return self._inbox.weights()

    def field(self, name: str, k: int) -> np.ndarray:
        if name in self._derived:
            src, fn = self._derived[name]
            return fn(self._inbox.field(src, k))
        return self._inbox.field(name, k)

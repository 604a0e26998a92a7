"""Stale messages: what a node group does with a message that arrives d > 0 ticks after the tick it describes
(a delayed link model; see ``docs/scenarios.md``, "Message delays").

- ``History``: the last ``horizon`` + 1 outgoing messages of a group, per exchange round (references to the
  arrays the group sent; a group never changes a sent array in place).
- ``StaleInbox``: the inbox of one round when some messages are stale: slot k of receiver l in run b holds
  the round's message of node ``nbr_idx[l, k]`` from tick n - age[k, b, l] (own slot: the receiver's own
  message of this tick), with the stale policy applied:

  - ``naive``: the stale message is fused as received;
  - ``propagate``: the stale message is first predicted age steps forward with the receiver's process model
    and Q (``NodeGroup.propagate_message``; vectorized over all stale slots of the round, one model call per
    step): a (mean, covariance) pair by the unscented prediction, an information pair (psi, Omega =
    P^{-1}) converted to moments, predicted, and converted back, a mean without covariance by the point
    prediction x <- f(x, u) (the mean of the linear filter exactly).

  Messages older than the horizon, or from a sender that did not send at that tick, are not delivered.
- ``predict_mean``, ``predict_moments``, ``predict_information``: those predictions over M rows, each row by
  its own number of steps.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping

import numpy as np

from dcukf.blocks import cukf
from dcukf.blocks.linalg import Factor, cholesky, cholesky_of_inverse, inv_from_cholesky, sym
from dcukf.blocks.estimators.messages import Inbox

POLICIES = ("propagate", "naive")


class History:
    """The outgoing messages of the last ``depth`` ticks, per round: ``get(round, tick)`` -> the Outgoing the
    group sent in that round at that tick (None: nobody sent, or too old)."""

    def __init__(self, depth: int):
        self.depth = int(depth)
        self._rounds: dict[int, deque] = {}

    def add(self, round: int, tick: int, out) -> None:
        q = self._rounds.setdefault(round, deque(maxlen=self.depth))
        q.append((tick, out))

    def get(self, round: int, tick: int):
        for t, out in reversed(self._rounds.get(round, ())):
            if t == tick:
                return out
            if t < tick:
                return None
        return None


def _steps(
    x: np.ndarray,
    steps: np.ndarray,
    u: np.ndarray | None,
    one: Callable[[np.ndarray, np.ndarray, np.ndarray | None], None],
) -> None:
    """Apply ``one(sel, x_sel, u_sel)`` for s = 1..max(steps) to the rows still to be advanced."""
    for s in range(1, int(steps.max(initial=0)) + 1):
        sel = np.flatnonzero(steps >= s)
        if sel.size:
            one(sel, x[sel], None if u is None else u[sel])


def predict_mean(model, x: np.ndarray, steps: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
    """x (M, n) advanced steps[m] base periods each by the point prediction x <- f(x, u) (u (M, n_u) or None)."""
    x = np.array(x, dtype=np.float64)

    def one(sel, xs, us):
        x[sel] = model.propagate(xs[:, None, :], None if us is None else us[:, None, :])[:, 0]

    _steps(x, steps, u, one)
    return x


def predict_moments(
    model, rule, x: np.ndarray, P: np.ndarray, steps: np.ndarray, u: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x (M, n), P (M, n, n)) advanced steps[m] unscented predictions each with the model and its Q.
    Returns (x, P, ok (M,)): ok False where a covariance was not positive definite (the row is then
    meaningless)."""
    x = np.array(x, dtype=np.float64)
    P = np.array(P, dtype=np.float64)
    ok = np.ones(len(x), dtype=bool)
    Q = model.Q

    def one(sel, xs, us):
        Lc, good = cholesky(sym(P[sel]))
        ok[sel] &= good
        uu = None if us is None else us[:, None, :]
        pr = cukf.predict(lambda X: model.propagate(X, uu), Q, rule, xs, Factor(P[sel], Lc), False)
        x[sel] = pr.x
        P[sel] = pr.P

    _steps(x, steps, u, one)
    return x, P, ok & np.isfinite(x).all(axis=-1)


def predict_information(
    model, rule, psi: np.ndarray, Omega: np.ndarray, steps: np.ndarray, u: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An information pair (psi (M, n), Omega = P^{-1} (M, n, n)) advanced steps[m] unscented predictions:
    P = Omega^{-1}, predicted as ``predict_moments``, Omega' = P'^{-1}. Returns (psi', Omega', ok (M,))."""
    P, _, _, ok0 = cholesky_of_inverse(np.asarray(Omega, dtype=np.float64))
    x, P2, ok = predict_moments(model, rule, psi, P, steps, u)
    Lc, ok2 = cholesky(P2)
    Om = inv_from_cholesky(Lc)
    moved = steps > 0
    Om = np.where(moved[:, None, None], Om, Omega)
    return x, Om, ok0 & ok & ok2


class StaleInbox(Inbox):
    """The inbox of one round with stale messages (see the module docstring). ``delivered`` (K, B, L), ``c``
    (K, L), ``own`` = 0, ``ages`` (K, B, L) (-1: nothing delivered), ``field(name, k)`` -> (B, L, ...)."""

    def __init__(self, group, tick: int, round: int, out, delivered: np.ndarray, ages: np.ndarray, history: History):
        K, B, L = ages.shape
        self.group, self.out = group, out
        self.K, self.own = K, 0
        self.c = group.C.T
        idx = group.nbr_idx  # (L, K)
        a = np.where(np.asarray(delivered, dtype=bool), np.asarray(ages, dtype=np.int64), -1)
        a[a > group.horizon] = -1
        if not group.stale_usable(round):
            a[a > 0] = -1
        a[0] = np.where(a[0] >= 0, 0, -1)
        A = int(a.max(initial=0))
        outs = [out] + [history.get(round, tick - s) for s in range(1, A + 1)]
        sent = np.stack([o.sent if o is not None else np.zeros(L, dtype=bool) for o in outs])  # (A+1, L)
        ac = np.maximum(a, 0)
        ok = (a >= 0) & group.nbr_valid.T[:, None, :] & sent[ac, idx.T[:, None, :]]
        self._fields: dict[str, list[np.ndarray]] = {}
        stale = [(k, a_, np.nonzero(ac[k] == a_)) for k in range(1, K) for a_ in range(1, A + 1)]
        stale = [(k, a_, bl) for k, a_, bl in stale if bl[0].size]
        for name, arr in out.fields.items():
            per_slot = [arr] + [arr[:, idx[:, k]] for k in range(1, K)]  # gathered copies (age 0)
            for k, a_, (b, l) in stale:  # the slots of age a_ hold the sender's field of tick n - a_
                old = outs[a_]
                per_slot[k][b, l] = old.fields[name][b, idx[l, k]] if (old is not None and name in old.fields) else 0.0
            self._fields[name] = per_slot
        if group.stale == "propagate":
            ok = self._propagate(round, ok, a)
        self.delivered = ok
        self.ages = np.where(ok, a, -1)

    def _propagate(self, round: int, ok: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Predict every stale delivered slot (age > 0) forward to this tick, all slots in one batch."""
        stale = ok & (a > 0)
        stale[0] = False
        if not stale.any() or not self._fields:
            return ok
        where = [np.nonzero(stale[k]) for k in range(self.K)]
        rows = {name: np.concatenate([f[k][where[k]] for k in range(1, self.K)]) for name, f in self._fields.items()}
        steps = np.concatenate([a[k][where[k]] for k in range(1, self.K)])
        runs = np.concatenate([where[k][0] for k in range(1, self.K)])
        moved, good = self.group.propagate_message(round, rows, steps, runs)
        ok = ok.copy()
        pos = 0
        for k in range(1, self.K):
            b, l = where[k]
            m = len(b)
            if not m:
                continue
            for name in self._fields:
                if name in moved:
                    f = self._fields[name][k].copy()
                    f[b, l] = moved[name][pos : pos + m]
                    self._fields[name][k] = f
            ok[k, b, l] = good[pos : pos + m]
            pos += m
        return ok

    @property
    def senders(self) -> np.ndarray:
        return np.where(self.group.nbr_valid, self.group.nbr_ids, -1).T

    def field(self, name: str, k: int) -> np.ndarray:
        return self._fields[name][k]


def default_propagation(
    group, round: int, fields: Mapping[str, np.ndarray], steps: np.ndarray, runs: np.ndarray
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The propagation of a message by its field names: an information pair ('psi', 'Omega'), a moment pair
    ('x' or 'psi' with 'P'), or a mean alone ('x' or 'psi'); any other field is kept as received. ``runs``
    (M,): the run of each row (for the known input u). Returns (the moved fields, ok (M,))."""
    model, rule = group.model, group.rule
    u = group.last_input()
    uu = None if u is None else u[runs]
    mean = "psi" if "psi" in fields else ("x" if "x" in fields else None)
    if mean is None:
        return {}, np.ones(len(steps), dtype=bool)
    if "Omega" in fields:
        x, Om, ok = predict_information(model, rule, fields[mean], fields["Omega"], steps, uu)
        return {mean: x, "Omega": Om}, ok
    if "P" in fields:
        x, P, ok = predict_moments(model, rule, fields[mean], fields["P"], steps, uu)
        return {mean: x, "P": P}, ok
    x = predict_mean(model, fields[mean], steps, uu)
    return {mean: x}, np.isfinite(x).all(axis=-1)

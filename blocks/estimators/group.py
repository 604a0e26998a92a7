"""The node group: every node of one estimator advancing B runs together, as one unit of arrays.

A :class:`NodeGroup` holds the L nodes of an estimator: states x (B, L, n), covariances (B*L matrices, run-major:
matrix b*L + l is node l of run b), divergence flags (B, L). Each stage (prediction, update, fusion) is a
handful of batched numpy calls over all nodes at once:

- prediction: the sigma points of every node and run are propagated together (one model call);
- update: the nodes that sampled at this tick are grouped by *sensor signature* (``blocks.estimators
  .signatures``); each signature group is one batched CUKF update;
- exchange: every node's message is an array over nodes (``blocks.estimators.messages``); a receiver gathers
  its neighbours' entries through the padded neighbour table ``nbr_idx`` (L, K) and combines them with its
  weights renormalized over what was delivered.

It implements the protocol the master drives (``blocks.estimators.protocol.NodeGroupProtocol``) with every
optional capability. The per-node :class:`blocks.ports.NodeBlock` protocol stays the logical unit:
:class:`blocks.estimators.base.FilterNode` is a group of one node whose inbox is built from the
:class:`blocks.ports.Message` objects it receives. Every computation works per matrix and per entry (stacked
products, elementwise sums in a fixed order), so a node gives the same numbers alone as inside its group, and
run k the same whatever the batch.

Failures: a run whose covariance fails its factorization (or whose state is not finite) is marked diverged
for that node, a :class:`blocks.ports.Failure` is recorded, and that node keeps its last accepted estimate in
that run (see ``blocks/estimators/base.py``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.blocks import cukf
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.diagnostics import GroupDiagnostics
from dcukf.blocks.estimators.messages import DERIVED, DerivedInbox, GroupInbox, Inbox, Outgoing, PortInbox
from dcukf.blocks.estimators.signatures import SensorTables, SignatureGroup
from dcukf.blocks.fusion import FusionRule, make_rule
from dcukf.blocks.linalg import Factor, cholesky
from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.ports import Failure, Message, NodeConfig, SampleFrame, SensorLayout
from dcukf.blocks.sensors import SensorModel
from dcukf.blocks.sigma import SigmaRule


class NodeGroup:
    """The L nodes of one estimator over B runs (the ``isolated`` estimator; the base of every other).

    configs: one ``NodeConfig`` per node (neighbourhood, weights c_{j,l} for j in it, sensor names);
    sensors: sensor models by name (every sensor of the nodes); model: process model; rule: sigma rule;
    x0 (B, L, n), P0 (B, L, n, n): the priors; diagnostics: compute F, H, Sigma^f, Sigma, J every step;
    fusion_weights / fusion_params: the fusion-weight rule (``blocks.fusion``) of a group that fuses
    (``fusion_type`` "state" or "information"; None: the group does not fuse and takes only 'fixed').
    """

    kind = ""
    rounds = 0
    fusion_type: str | None = None

    def __init__(
        self,
        *,
        configs: Sequence[NodeConfig],
        sensors: Mapping[str, SensorModel],
        model: ProcessModel,
        rule: SigmaRule,
        x0: np.ndarray,
        P0: np.ndarray,
        diagnostics: bool = True,
        fusion_weights: str = "fixed",
        fusion_params: Mapping[str, object] | None = None,
    ):
        self.configs = list(configs)
        self.nodes = tuple(int(c.node) for c in self.configs)
        L = self.L = len(self.nodes)
        self.model, self.rule, self.n = model, rule, int(model.n)
        x0 = np.asarray(x0, dtype=np.float64)
        P0 = np.asarray(P0, dtype=np.float64)
        B = self.batch = x0.shape[0]
        n = self.n
        if x0.shape != (B, L, n) or P0.shape != (B, L, n, n):
            raise BlockError(
                f"node group: x0 must be (B, L, n) = ({B}, {L}, {n}) and P0 (B, L, n, n); got {x0.shape} and {P0.shape}"
            )
        self.with_diagnostics = bool(diagnostics)
        self._neighbour_table()
        self._sensor_tables(sensors)
        P0f = P0.reshape(B * L, n, n).copy()
        L0, ok = cholesky(P0f)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            raise BlockError(
                f"node {self.nodes[bad[0] % L]}: P0 is not positive definite in runs "
                f"{sorted({int(i // L) for i in bad})}"
            )
        self._x = x0.copy()
        self._fac = Factor(P0f, L0)
        self.diverged = np.zeros((B, L), dtype=bool)
        self._failures: list[Failure] = []
        self._taken = 0
        self._tick = 0
        self._chunks: list[tuple[np.ndarray | None, dict[str, np.ndarray]]] = []
        self._c_tiled: np.ndarray | None = None
        self._c_current: np.ndarray | None = None
        self.stale, self.horizon = "propagate", 5
        self._history = None
        self._history_depth: int | None = None
        self._u_last: np.ndarray | None = None
        self.fusion_weights = fusion_weights
        self.fusion_rule: FusionRule | None = None
        self._fusion_tracker = None
        self._derived: dict[str, tuple] = {}
        if self.fusion_type is not None or fusion_weights != "fixed" or fusion_params:
            who = f"estimator '{self.kind or type(self).__name__}'"
            self.fusion_rule = make_rule(fusion_weights, fusion_params, self.fusion_type, who)
            self._fusion_tracker = self.fusion_rule.tracker(B, L)

    # ----------------------------------------------------------------------------------------- tables
    def _neighbour_table(self) -> None:
        pos = {v: i for i, v in enumerate(self.nodes)}
        nb = [tuple(dict.fromkeys([int(c.node)] + [int(j) for j in c.neighbours])) for c in self.configs]
        K = self.K = max(len(t) for t in nb)
        L = self.L
        self.nbr_ids = np.empty((L, K), dtype=np.int64)
        self.nbr_idx = np.empty((L, K), dtype=np.int64)
        self.nbr_valid = np.zeros((L, K), dtype=bool)
        self.C = np.zeros((L, K))
        for l, (c, t) in enumerate(zip(self.configs, nb)):
            self.nbr_ids[l] = t[0]
            self.nbr_idx[l] = l
            for k, j in enumerate(t):
                self.nbr_ids[l, k] = j
                self.nbr_idx[l, k] = pos.get(j, -1)
                self.nbr_valid[l, k] = True
                self.C[l, k] = float(dict(c.weights).get(j, 0.0))
        self.neighbours = nb

    def _sensor_tables(self, sensors: Mapping[str, SensorModel]) -> None:
        tables = self.sensing = SensorTables(self.configs, sensors, self.n)
        self.sensor_models, self.layout, self.slot = tables.sensor_models, tables.layout, tables.slot
        self._frame_maps: dict[int, tuple[SensorLayout, np.ndarray]] = {}

    def neighbour_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids (L, K), valid (L, K)): each node's neighbourhood, own id first, padded (valid False)."""
        return self.nbr_ids, self.nbr_valid

    # ------------------------------------------------------------------------------- stale messages
    def set_stale_policy(self, stale: str = "propagate", horizon: int = 5) -> "NodeGroup":
        """What this group does with a message that arrives late (``blocks.estimators.stale``): ``stale``
        'propagate' or 'naive', ``horizon`` the oldest age (ticks) still fused. Returns the group."""
        from dcukf.blocks.estimators.stale import POLICIES

        if stale not in POLICIES:
            raise BlockError(f"option 'stale' = {stale!r}: valid are {', '.join(repr(p) for p in POLICIES)}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 0:
            raise BlockError(f"option 'horizon' = {horizon!r} must be an integer >= 0 (ticks)")
        self.stale, self.horizon = stale, int(horizon)
        self._history = None
        self._history_depth = None
        return self

    def limit_history(self, max_age: int) -> None:
        """No message will be older than ``max_age`` ticks (the link model's largest delay): keep only the last
        min(horizon, max_age) + 1 ticks of messages."""
        self._history_depth = min(self.horizon, int(max_age)) + 1
        self._history = None

    def stale_usable(self, round: int) -> bool:
        """Whether a stale message of ``round`` may be fused at all (else only fresh ones are); True here."""
        return True

    def last_input(self) -> np.ndarray | None:
        """The known input u (B, n_u) of the last prediction (None: no input), used to propagate stale
        messages."""
        if self._u_last is None or self.model.n_u == 0:
            return None
        return self._u_last

    def propagate_message(
        self, round: int, fields: Mapping[str, np.ndarray], steps: np.ndarray, runs: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Predict M stale messages of ``round`` forward: ``fields`` name -> (M, ...) (one row per stale slot),
        row m by ``steps[m]`` base periods, ``runs[m]`` its run. Returns (the moved fields, ok (M,): False
        drops the row). The default recognizes the field names (``blocks.estimators.stale
        .default_propagation``): information pair psi/Omega, moment pair x (or psi)/P, mean x or psi."""
        from dcukf.blocks.estimators.stale import default_propagation

        return default_propagation(self, round, fields, steps, runs)

    # ------------------------------------------------------------------------------------ tick checks
    def _check_tick(self, tick: int, what: str) -> None:
        if tick != self._tick:
            who = (
                f"node {self.nodes[0]}"
                if self.L == 1
                else f"node group {list(self.nodes[:4])}{'...' if self.L > 4 else ''}"
            )
            raise BlockError(
                f"{who}: {what}(tick={tick}) but the block is at tick {self._tick} "
                f"(call predict(tick) once for every tick n >= 1 first)"
            )

    def _begin_tick(self, tick: int) -> None:
        if tick < 1 or tick != self._tick + 1:
            who = f"node {self.nodes[0]}" if self.L == 1 else "node group"
            raise BlockError(
                f"{who}: predict(tick={tick}) but the block is at tick {self._tick}; "
                f"tick 0 starts from the prior without a prediction, then predict(n) for n = 1, 2, ..."
            )
        self._tick = tick
        self._chunks = []

    # -------------------------------------------------------------------------------- state and commit
    def _flat(self, idx: np.ndarray | None) -> np.ndarray | None:
        """Flat matrix indices (B*Lg,) of the nodes ``idx`` (run-major), None for all nodes."""
        if idx is None:
            return None
        return (np.arange(self.batch)[:, None] * self.L + idx[None, :]).reshape(-1)

    def _sub(self, idx: np.ndarray | None) -> tuple[np.ndarray, Factor]:
        """x (B*Lg, n) and the covariance factor of the nodes ``idx`` (all when None)."""
        if idx is None:
            return self._x.reshape(-1, self.n), self._fac
        return self._x[:, idx].reshape(-1, self.n), self._fac.take(self._flat(idx))

    def _fail(self, tick: int, matrix, bad: np.ndarray, detail: str, idx: np.ndarray | None = None) -> None:
        """Record failures for the (run, node) pairs ``bad`` (B, Lg) not yet diverged. ``matrix``: a name, or
        one name per node of ``idx``."""
        if not bad.any():
            return
        div = self.diverged if idx is None else self.diverged[:, idx]
        new = bad & ~div
        if not new.any():
            return
        for b, g in np.argwhere(new):
            l = int(g) if idx is None else int(idx[g])
            name = matrix if isinstance(matrix, str) else matrix[int(g)]
            self._failures.append(Failure(self.nodes[l], int(tick), int(b), name, detail))
        D = self.diverged.copy()
        if idx is None:
            D |= new
        else:
            D[:, idx] |= new
        self.diverged = D

    def _commit(
        self,
        tick: int,
        x: np.ndarray,
        P: np.ndarray | None = None,
        Pinv: np.ndarray | None = None,
        pmask: np.ndarray | None = None,
        stage: str = "",
        checks: Sequence[tuple] = (),
        factor: Factor | None = None,
        idx: np.ndarray | None = None,
    ) -> None:
        """Accept new estimates of the nodes ``idx`` (all when None) per run: x (B, Lg, n), P (B*Lg, n, n)
        (or ``factor``, whose failures come through ``checks``); runs failing a check or the Cholesky
        factorization of P diverge and keep their last values. checks: (matrix name(s), ok (B, Lg), detail)."""
        B = self.batch
        for name, ok, detail in checks:
            self._fail(tick, name, ~ok, detail, idx)
        self._fail(tick, f"x_{stage}" if stage else "x", ~np.isfinite(x).all(axis=-1), "non-finite state", idx)
        new = None
        if factor is not None:
            new = factor
        elif P is not None:
            skip = (self.diverged if idx is None else self.diverged[:, idx]).reshape(-1)
            Lc, ok = cholesky(P, skip=skip)
            self._fail(
                tick,
                f"P_{stage}" if stage else "P",
                ~ok.reshape(B, -1),
                "Cholesky factorization failed: covariance not positive definite or not finite",
                idx,
            )
            new = Factor(P, Lc, Pinv, pmask=pmask)
        div = self.diverged if idx is None else self.diverged[:, idx]
        old_x = self._x if idx is None else self._x[:, idx]
        flat = self._flat(idx)
        if div.any():
            x = np.where(div[..., None], old_x, x)
            if new is not None:
                new = new.select(~div.reshape(-1), self._fac if idx is None else self._fac.take(flat))
        if idx is None:
            self._x = np.ascontiguousarray(x)
            if new is not None:
                self._fac = new
        else:
            X = self._x.copy()
            X[:, idx] = x
            self._x = X
            if new is not None:
                self._fac = self._fac.put(flat, new)

    def _diag(self, idx: np.ndarray | None, **values: np.ndarray) -> None:
        self._chunks.append((idx, values))

    # ------------------------------------------------------------------------------------- prediction
    def _input(self, u: np.ndarray | None) -> np.ndarray | None:
        """Known inputs (B, n_u) -> one row per sigma-point set (B*L, 1, n_u)."""
        if u is None or self.model.n_u == 0:
            return None
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (self.batch, self.model.n_u):
            who = f"node {self.nodes[0]}" if self.L == 1 else "node group"
            raise BlockError(f"{who}: input u has shape {u.shape}, expected ({self.batch}, {self.model.n_u})")
        return np.repeat(u, self.L, axis=0)[:, None, :]

    def predict(self, tick: int, u: np.ndarray | None = None) -> None:
        """Advance every node over one base period, from tick-1 to tick."""
        self._begin_tick(tick)
        uu = self._input(u)
        self._u_last = None if uu is None else np.asarray(u, dtype=np.float64)
        B, L, n = self.batch, self.L, self.n
        pr = cukf.predict_model(self.model, uu, self.rule, self._x.reshape(-1, n), self._fac, self.with_diagnostics)
        if pr.F is not None:
            self._diag(None, F=pr.F.reshape(B, L, n, n), Sigma_f=pr.Sigma_f.reshape(B, L, n, n))
        self._commit(tick, pr.x.reshape(B, L, n), pr.P, stage="pred")

    # ----------------------------------------------------------------------------------------- update
    def _frame(self, tick: int, samples) -> tuple[np.ndarray, np.ndarray]:
        """(Y (B, width) in this group's sensor layout, sampled (S,)) from a SampleFrame or a mapping."""
        lay, B = self.layout, self.batch
        if isinstance(samples, SampleFrame):
            key = id(samples.layout)
            got = self._frame_maps.get(key)
            if got is None or got[0] is not samples.layout:
                src = samples.layout
                where = np.array([src.index.get(s, -1) for s in lay.names], dtype=np.int64)
                for s, i in zip(lay.names, where):
                    if i >= 0 and src.p[i] != lay.p[lay.index[s]]:
                        raise BlockError(
                            f"sensor '{s}' has {src.p[i]} outputs in the sample frame, the model "
                            f"has {lay.p[lay.index[s]]}"
                        )
                cols = (
                    np.concatenate(
                        [
                            np.arange(src.offsets[i], src.offsets[i] + p) if i >= 0 else np.zeros(p, dtype=np.int64)
                            for i, p in zip(where, lay.p)
                        ]
                    )
                    if len(where)
                    else np.zeros(0, dtype=np.int64)
                )
                got = (src, where, cols.astype(np.int64))
                self._frame_maps[key] = got
            _, where, cols = got
            sampled = (
                np.where(where >= 0, samples.sampled[np.maximum(where, 0)], False)
                if len(where)
                else np.zeros(0, dtype=bool)
            )
            return samples.Y[:, cols], sampled
        Y = np.zeros((B, lay.width))
        sampled = np.zeros(len(lay.names), dtype=bool)
        for i, s in enumerate(lay.names):
            if s not in samples or samples[s] is None:
                continue
            p = int(lay.p[i])
            y = np.asarray(samples[s], dtype=np.float64)
            if y.shape == (B,) and p == 1:
                y = y[:, None]
            if y.shape != (B, p):
                who = f"node {self.nodes[0]}" if self.L == 1 else "node group"
                raise BlockError(
                    f"{who}: sample of sensor '{s}' at tick {tick} has shape {y.shape}, expected ({B}, {p})"
                )
            Y[:, lay.offsets[i] : lay.offsets[i + 1]] = y
            sampled[i] = True
        return Y, sampled

    def _signature_groups(self, sampled: np.ndarray) -> list[SignatureGroup]:
        """The nodes with a sample this tick, grouped by the families of their sampled sensors."""
        return self.sensing.signature_groups(sampled)

    def _stacked_h(self, sens: np.ndarray):
        """``SensorTables.stacked_h`` over this group's runs: (h, R, cols, names)."""
        return self.sensing.stacked_h(sens, self.batch)

    def _local_update(self, tick: int, Y: np.ndarray, grp: SignatureGroup) -> cukf.Correction:
        """CUKF update of the nodes ``grp.idx`` with their stacked sampled sensors; commits and records the
        diagnostics."""
        B, n = self.batch, self.n
        idx = grp.idx
        Lg = len(idx)
        h, R, cols, names = self._stacked_h(grp.sens)
        y = Y[:, cols]  # (B, Lg, p)
        p = y.shape[-1]
        yfin = np.isfinite(y).all(axis=-1)
        if not yfin.all():
            y = np.where(yfin[..., None], y, 0.0)
        x, fac = self._sub(idx if Lg < self.L else None)
        Rb = np.broadcast_to(R[None], (B, Lg, p, p)).reshape(B * Lg, p, p)
        cor = cukf.update(h, Rb, self.rule, x, fac, y.reshape(B * Lg, p), self.with_diagnostics)
        self._record_update(idx if Lg < self.L else None, cor, Lg)
        self._commit(
            tick,
            cor.x.reshape(B, Lg, n),
            cor.P,
            Pinv=cor.Pinv,
            pmask=cor.Pinv_ok,
            stage="post",
            checks=[
                (names.tagged("y"), yfin, "non-finite measurement"),
                (names.tagged("S"), cor.ok.reshape(B, Lg), "innovation covariance not positive definite"),
            ],
            idx=idx if Lg < self.L else None,
        )
        return cor

    def _record_update(self, idx: np.ndarray | None, cor: cukf.Correction, Lg: int) -> None:
        B = self.batch

        def r(a):
            return a.reshape((B, Lg) + a.shape[1:])

        d = dict(innovation=r(cor.innovation), S=r(cor.S), nis=r(cor.nis))
        if self._fusion_tracker is not None:
            self._fusion_tracker.observe(idx, d["nis"] / cor.innovation.shape[-1])
        if cor.H is not None:
            d.update(H=r(cor.H), Sigma=r(cor.Sigma), J=r(cor.J))
        self._diag(idx, **d)

    def update(self, tick: int, samples) -> None:
        """Assimilate the samples taken at ``tick`` (a SampleFrame or a mapping {sensor: (B, p)}; sensors of
        no node of this group are ignored); nodes without a sample skip the update."""
        self._check_tick(tick, "update")
        Y, sampled = self._frame(tick, samples)
        for grp in self._signature_groups(sampled):
            self._local_update(tick, Y, grp)

    # ----------------------------------------------------------------------------------- fusion weights
    def _information(self) -> np.ndarray:
        """P^{-1} (B, L, n, n) of the committed covariances."""
        return self._fac.Pinv.reshape(self.batch, self.L, self.n, self.n)

    def _fusion_quantity(self, name: str) -> np.ndarray:
        """A quantity of ``blocks.fusion.QUANTITIES`` for every node: (B, L) or (B, L, n, n)."""
        if name == "trP":
            return np.trace(self.P, axis1=-2, axis2=-1)
        if name == "Omega":
            return self._information()
        if name == "nis":
            return self._fusion_tracker.mean()
        raise BlockError(
            f"estimator '{self.kind}': fusion rule '{self.fusion_weights}' needs quantity {name!r}, "
            f"which this group does not provide"
        )

    def _with_fusion_fields(
        self, fields: dict[str, np.ndarray], symmetric: frozenset[str] = frozenset()
    ) -> tuple[dict[str, np.ndarray], frozenset[str]]:
        """``fields`` plus what the fusion rule needs that the message neither carries (same name) nor lets the
        receiver compute (``DERIVED``: tr P and P^{-1} from a field ``P``, tr P from ``Omega``)."""
        if self.fusion_rule is None:
            return fields, symmetric
        for q in self.fusion_rule.needs:
            if q in fields:
                continue
            src = next(((f, fn) for f, fn in DERIVED.get(q, ()) if f in fields), None)
            if src is not None:
                self._derived[q] = src
                continue
            fields[q] = self._fusion_quantity(q)
            if q == "Omega":
                symmetric = symmetric | {"Omega"}
        return fields, symmetric

    def fusion_weights_of(self, inbox: Inbox) -> np.ndarray:
        """(K, B, L) weights of this fusion by the group's rule (the baseline ``inbox.weights()`` for 'fixed')."""
        if self.fusion_rule is None:
            return inbox.weights()
        return self.fusion_rule.weights(DerivedInbox(inbox, self._derived) if self._derived else inbox)

    # --------------------------------------------------------------------------------------- exchange
    def outgoing(self, tick: int, round: int) -> Outgoing | None:
        """Every node's message of round ``round`` (None: nobody sends)."""
        return None

    def fuse(self, tick: int, round: int, inbox: Inbox) -> None:
        """Combine what arrived in round ``round``."""

    def exchange(
        self, tick: int, round: int, delivered: np.ndarray, ages: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Run exchange round ``round`` inside the group: ``delivered`` (K, B, L) is the link model's mask per
        slot of the neighbour table (self slot True). Returns (sent (L,) bool, scalars (L,) per node).

        ``ages`` (K, B, L) int (a delayed link model; None: every message is of this tick): the delivered
        message of slot k is the sender's message of this round from tick ``tick - ages[k, b, l]``; the group
        then keeps its last ``horizon`` + 1 messages and applies its stale policy
        (``blocks.estimators.stale``). Ages all 0 give exactly the numbers of ``ages = None``."""
        out = self.outgoing(tick, round)
        if ages is not None:
            from dcukf.blocks.estimators.stale import History

            if self._history is None:
                self._history = History(self._history_depth or self.horizon + 1)
            self._history.add(round, tick, out)
        if out is None:
            return np.zeros(self.L, dtype=bool), np.zeros(self.L, dtype=np.int64)
        if ages is not None and (np.asarray(ages) > 0).any():
            if self.stale_usable(round) and self.horizon > 0:
                from dcukf.blocks.estimators.stale import StaleInbox

                self.fuse(tick, round, StaleInbox(self, tick, round, out, delivered, ages, self._history))
                return out.sent, out.scalars
            delivered = np.asarray(delivered, dtype=bool) & (np.asarray(ages) == 0)
        self.fuse(tick, round, GroupInbox(self, out, delivered))
        return out.sent, out.scalars

    def message_of(self, out: Outgoing, node_pos: int, round: int) -> Message | None:
        """The port message of node ``node_pos`` in ``out`` (a single node's outbox)."""
        if not out.sent[node_pos]:
            return None
        return Message(
            self.nodes[node_pos], round, {k: v[:, node_pos] for k, v in out.fields.items()}, symmetric=out.symmetric
        )

    def port_inbox(self, messages: Sequence[Message], delivered: np.ndarray, c: np.ndarray, own: int) -> Inbox:
        """The inbox of a single node from received messages (delivered (k, B), weights (k,), own slot)."""
        return PortInbox(messages, delivered, c, own)

    # ------------------------------------------------------------------------------ time-varying graphs
    def slot_weights(self, B: int) -> np.ndarray:
        """(K, B*L) the weight of every slot of the neighbour table per run and receiver (run-major): this
        tick's weights on a time-varying graph (``set_current_weights``), else the nominal ones tiled."""
        if self._c_current is not None:
            return self._c_current
        cache = self._c_tiled
        if cache is None or cache.shape[1] != B * self.L:
            cache = self._c_tiled = np.tile(self.C.T, (1, B))
        return cache

    def set_current_weights(self, W: np.ndarray | None) -> None:
        """This tick's combination weights on a time-varying graph: W (K, B, L), slot k of receiver l in run
        b (``blocks.weights.current_weights``), used in place of the nominal ones (and still renormalized over
        what was delivered); None: back to the nominal weights."""
        if W is None:
            self._c_current = None
            return
        W = np.asarray(W, dtype=np.float64)
        if W.shape != (self.K, self.batch, self.L):
            raise BlockError(
                f"node group: current weights must be (K, B, L) = ({self.K}, {self.batch}, {self.L}), got {W.shape}"
            )
        self._c_current = W.reshape(self.K, self.batch * self.L)

    def restart(self, idx: Sequence[int], x0: np.ndarray, P0: np.ndarray) -> None:
        """Restart the nodes at positions ``idx`` (a node joining the network) from x0 (B, Lg, n), P0
        (B, Lg, n, n) in every run: their state, covariance and divergence flag are replaced."""
        idx = np.asarray(idx, dtype=np.int64)
        if idx.size == 0:
            return
        B, n = self.batch, self.n
        x0 = np.asarray(x0, dtype=np.float64).reshape(B, len(idx), n)
        P0 = np.asarray(P0, dtype=np.float64).reshape(B * len(idx), n, n)
        Lc, ok = cholesky(P0)
        if not ok.all():
            raise BlockError(f"node {self.nodes[int(idx[0])]}: restart covariance is not positive definite")
        X = self._x.copy()
        X[:, idx] = x0
        self._x = X
        self._fac = self._fac.put(self._flat(idx), Factor(P0.copy(), Lc))
        D = self.diverged.copy()
        D[:, idx] = False
        self.diverged = D

    # ---------------------------------------------------------------------------------------- outputs
    def estimate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x (B, L, n), P (B, L, n, n), diverged (B, L))."""
        return self._x, self.P, self.diverged.copy()

    @property
    def P(self) -> np.ndarray:
        """Committed covariances (B, L, n, n)."""
        return self._fac.P.reshape(self.batch, self.L, self.n, self.n)

    def diagnostics(self) -> GroupDiagnostics:
        """This tick's per-node diagnostics (see ``NodeBlock.diagnostics``), NaN in diverged runs."""
        return GroupDiagnostics(self.L, list(self._chunks), self.diverged.copy())

    @property
    def failures(self) -> list[Failure]:
        return self._failures

    def take_failures(self) -> list[Failure]:
        """The failures recorded since the last call, in node order (then in the order they happened)."""
        new = self._failures[self._taken :]
        self._taken = len(self._failures)
        pos = {v: i for i, v in enumerate(self.nodes)}
        return sorted(new, key=lambda f: pos[f.node])

"""``hinf`` (Algorithm 4): the distributed nonlinear H-infinity information filter with a fixed attenuation
theta (eqs. hinfI-hinfpsi), and the finite-prefix feasibility check of Assumption 2.

Per tick, at node l:

1. CUKF prediction (x_{l,n|n-1}, P_{l,n|n-1}).
2. Round 0: every node j that sampled sends, per sampled sensor s, its measurement y_s and the calibrated
   gain G_s = P_j^{-1} P^xy_s R_s^{-1} (n x p_s, from its own predicted sigma points). Node l forms
   I_l = sum_j G_j R_j G_j^T (= eq. hinfI, since G R G^T = P^{-1} P^xy R^{-1} (P^xy)^T P^{-1}) and
   T_l = sum_j G_j (y_j - h_j(x_{l,n|n-1})) (eq. hinfT: the innovation at node l's own prediction; the
   sensor models of the neighbourhood are known offline), then
   P_{l,n|n}^{-1} = P_{l,n|n-1}^{-1} + I_l - theta^{-2} I (eq. hinfup), applied at every tick, and
   psi_l = x_{l,n|n-1} + (P_{l,n|n}^{-1} + theta^{-2} I)^{-1} T_l (eq. hinfpsi).
3. Round 1: state diffusion x_l <- sum_j c_jl psi_j (eq. diffusion); P stays P_{l,n|n}. The weights are those
   of the state fusion-weight rule (option ``fusion_weights``; 'fixed': the combination weights), whose
   extra quantities go into the round-1 message.

Scalars sent per node per tick (what is really sent): round 0, only at the node's sampling ticks,
sum over sampled sensors of p_s (n + 1) (y_s and G_s); round 1, n (psi). For n = 2 and one scalar sensor:
3 + 2 = 5 at a sampling tick, 2 otherwise. (Sending G instead of the symmetric increment H^T R^{-1} H and
the vector P^-1 P^xy R^-1 (y - h) is required because T_l needs the innovation at the receiver's estimate.)

Diagnostics add ``M`` (B, n, n) = P_{l,n|n}^{-1} + theta^{-2} I, the regularized information of Assumption 2.
The update is ill-posed for a run when P_{l,n|n}^{-1} is not positive definite: the block then marks the
run diverged (matrix ``P_inv_hinf``). :func:`prefix_check` verifies Assumption 2 on recorded M's.

Vectorized form (``HinfGroup``): the received contributions are arranged per receiver as a padded list of
(neighbour slot, sensor) pairs, one list per output dimension p of the sensors, in neighbour order then the
sender's sensor order; I_l and T_l are summed over that list (a single node builds the same lists from its
messages). h_s(x_l) is one stacked product for linear sensors, one call per sensor function otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from dcukf.blocks import cukf
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.messages import GroupInbox, Inbox, Outgoing, PortInbox, field_scalars
from dcukf.blocks.estimators.registry import register_estimator
from dcukf.blocks.linalg import Factor, cholesky, cholesky_of_inverse, inv_from_cholesky, sym
from dcukf.blocks.ports import Message
from dcukf.blocks.sensors import SensorModel
from dcukf.declare import REQUIRED, Param


def _theta_m2(theta: float) -> float:
    if isinstance(theta, bool) or not isinstance(theta, (int, float, np.floating, np.integer)) or not theta > 0:
        raise BlockError(f"option 'theta' = {theta!r} must be a positive number (math.inf allowed: no attenuation)")
    return 0.0 if math.isinf(theta) else 1.0 / float(theta) ** 2


@dataclass
class _Pairs:
    """The contributions of one output dimension p, per receiver: G (B, L, Q, n, p), y (B, L, Q, p),
    active (B, L, Q) (sent, delivered and not padding), sensor (L, Q) network sensor index (-1: padding)."""

    p: int
    G: np.ndarray
    y: np.ndarray
    active: np.ndarray
    sensor: np.ndarray


class _HinfPortInbox(PortInbox):
    """A single hinf node's inbox; round 0 keeps the (message, sensor) pairs of the G[s] fields."""


class HinfGroup(NodeGroup):
    """Fixed-attenuation H-infinity information updates over the neighbourhoods, then state diffusion."""

    kind = "hinf"
    rounds = 2
    fusion_type = "state"

    def __init__(self, *, theta: float, network_sensors: Mapping[str, SensorModel], **kw):
        super().__init__(**kw)
        self.theta = theta
        self._tm2 = _theta_m2(theta)
        self._network = dict(network_sensors)
        self._net_names = list(self._network)
        for s in self.layout.names:
            if s not in self._network:
                self._net_names.append(s)
                self._network[s] = self.sensor_models[s]
        self._net_index = {s: i for i, s in enumerate(self._net_names)}
        net = [self._network[s] for s in self._net_names]
        self._net_p = np.array([m.p for m in net], dtype=np.int64)
        self._net_linear = np.array([m.is_linear for m in net], dtype=bool)
        # the shared functions of the network's sensors (blocks.sensors.SharedOutputs): one call per function
        keys = {m.shared.key: m.shared for m in net if m.is_shared}
        self._shared_fns = list(keys.values())
        order = {k: i for i, k in enumerate(keys)}
        self._net_shared = np.array([order[m.shared.key] if m.is_shared else -1 for m in net], dtype=np.int64)
        self._net_cols: dict[int, np.ndarray] = {}
        self._info_tick = -1
        self._sampled = np.zeros(len(self.layout.names), dtype=bool)
        lay = self.layout
        B, n = self.batch, self.n
        # per output dimension p: this tick's G_s (B, S_p, n, p) and y_s (B, S_p, p) of the group's sensors,
        # and R_s, C_s (zero for a nonlinear sensor), linear flags of the network's sensors of that p
        self._pos = np.zeros(len(lay.names), dtype=np.int64)
        self._G: dict[int, np.ndarray] = {}
        self._y: dict[int, np.ndarray] = {}
        for p in sorted(set(int(q) for q in lay.p)):
            members = np.flatnonzero(lay.p == p)
            self._pos[members] = np.arange(len(members))
            self._G[p] = np.zeros((B, len(members), n, p))
            self._y[p] = np.zeros((B, len(members), p))
        self._net_pos = np.zeros(len(net), dtype=np.int64)
        self._net_R: dict[int, np.ndarray] = {}
        self._net_C: dict[int, np.ndarray] = {}
        for p in sorted(set(int(q) for q in self._net_p)):
            members = np.flatnonzero(self._net_p == p)
            self._net_pos[members] = np.arange(len(members))
            self._net_R[p] = np.stack([net[i].R for i in members])
            self._net_C[p] = np.stack(
                [
                    net[i].C if net[i].is_linear else net[i].rows if net[i].rows is not None else np.zeros((p, n))
                    for i in members
                ]
            )
            self._net_cols[p] = np.array(
                [net[i].columns if net[i].is_shared else (-1,) * p for i in members], dtype=np.int64
            ).reshape(len(members), p)
        self._pair_tables()

    def _pair_tables(self) -> None:
        """Static (slot, sensor) lists per output dimension for every receiver of the group."""
        L, lay = self.L, self.layout
        rows: dict[int, list[list[tuple[int, int]]]] = {}
        for l in range(L):
            for k in range(self.K):
                j = self.nbr_idx[l, k]
                if not self.nbr_valid[l, k] or j < 0:
                    continue
                for sig in self.slot[j]:
                    if sig < 0:
                        continue
                    rows.setdefault(int(lay.p[sig]), [[] for _ in range(L)])[l].append((k, int(sig)))
        self._tables = {}
        for p, per in sorted(rows.items()):
            Q = max(len(r) for r in per)
            ks = np.zeros((L, Q), dtype=np.int64)
            sig = np.full((L, Q), -1, dtype=np.int64)
            for l, r in enumerate(per):
                for q, (k, g) in enumerate(r):
                    ks[l, q], sig[l, q] = k, g
            net = np.array(
                [[self._net_index[lay.names[g]] if g >= 0 else -1 for g in row] for row in sig], dtype=np.int64
            ).reshape(L, Q)
            self._tables[p] = (ks, sig, net)

    # ------------------------------------------------------------------------------------------ update
    def update(self, tick: int, samples) -> None:
        """Compute every sampled node's calibrated contributions (G_s, y_s) from its predicted sigma points;
        the information update itself happens when round 0 is received."""
        self._check_tick(tick, "update")
        Y, sampled = self._frame(tick, samples)
        self._sampled = sampled.copy()
        B, n = self.batch, self.n
        for grp in self._signature_groups(sampled):
            idx = grp.idx
            Lg = len(idx)
            whole = None if Lg == self.L else idx
            h, R, cols, names = self._stacked_h(grp.sens)
            y = Y[:, cols]
            p = y.shape[-1]
            yfin = np.isfinite(y).all(axis=-1)
            self._fail(tick, names.tagged("y"), ~yfin, "non-finite measurement", whole)
            y = np.where(yfin[..., None], y, 0.0)
            x, fac = self._sub(whole)
            Rb = np.broadcast_to(R[None], (B, Lg, p, p)).reshape(B * Lg, p, p)
            cor = cukf.update(h, Rb, self.rule, x, fac, y.reshape(B * Lg, p), self.with_diagnostics)
            self._record_update(whole, cor, Lg)
            Ri = np.broadcast_to(np.linalg.inv(R)[None], (B, Lg, p, p)).reshape(B * Lg, p, p)
            G = np.matmul(np.matmul(fac.Pinv, cor.Pxy), Ri).reshape(B, Lg, n, p)  # P^-1 P^xy R^-1
            i = 0
            for col in grp.sens.T:
                pi = int(self.layout.p[col[0]])
                Gp, yp = self._G[pi].copy(), self._y[pi].copy()
                Gp[:, self._pos[col]] = G[..., i : i + pi]
                yp[:, self._pos[col]] = y[..., i : i + pi]
                self._G[pi], self._y[pi] = Gp, yp
                i += pi

    # ---------------------------------------------------------------------------------------- messages
    def outgoing(self, tick: int, round: int) -> Outgoing:
        if round == 0:
            smp = np.append(self._sampled, False)[self.slot]  # (L, S)
            p = np.append(self.layout.p, 0)[self.slot]
            scalars = ((p * (self.n + 1)) * smp).sum(axis=1)
            return Outgoing({}, smp.any(axis=1), scalars.astype(np.int64))
        fields, sym = self._with_fusion_fields({"psi": self._x})
        k = field_scalars(fields, sym)
        return Outgoing(fields, np.ones(self.L, dtype=bool), np.full(self.L, k, dtype=np.int64), sym)

    def message_of(self, out: Outgoing, node_pos: int, round: int) -> Message | None:
        if round != 0:
            return super().message_of(out, node_pos, round)
        if not out.sent[node_pos]:
            return None
        fields = {}
        for sig in self.slot[node_pos]:
            if sig >= 0 and self._sampled[sig]:
                s = self.layout.names[sig]
                p, i = int(self.layout.p[sig]), self._pos[sig]
                fields[f"y[{s}]"] = self._y[p][:, i]
                fields[f"G[{s}]"] = self._G[p][:, i]
        return Message(self.nodes[node_pos], 0, fields)

    def port_inbox(self, messages: Sequence[Message], delivered: np.ndarray, c: np.ndarray, own: int) -> Inbox:
        return _HinfPortInbox(messages, delivered, c, own)

    def stale_usable(self, round: int) -> bool:
        """Round 0 (measurements y_s and gains G_s) is fused only when fresh, whatever the stale policy: a
        measurement of tick n - d cannot enter the information update of tick n (it would need its own
        prediction); round 1 (psi) follows the policy (propagate: the point prediction of psi)."""
        return round != 0

    # ------------------------------------------------------------------------------------------- fusion
    def _pairs(self, inbox: Inbox) -> list[_Pairs]:
        L = self.L
        out = []
        if isinstance(inbox, GroupInbox):
            smp = np.append(self._sampled, False)
            for p, (ks, sig, net) in self._tables.items():
                valid = sig >= 0
                act = inbox.delivered[ks, :, np.arange(L)[:, None]]  # (L, Q, B)
                act = np.moveaxis(act, -1, 0) & (valid & smp[sig])[None]
                pos = self._pos[np.maximum(sig, 0)]
                out.append(_Pairs(p, self._G[p][:, pos], self._y[p][:, pos], act, np.where(valid, net, -1)))
            return out
        rows: dict[int, list[tuple[int, str]]] = {}
        for k, m in enumerate(inbox.messages):
            for key in m.fields:
                if not key.startswith("G["):
                    continue
                s = key[2:-1]
                if s not in self._net_index:
                    raise BlockError(
                        f"node {self.nodes[0]}: message from node {m.sender} names sensor '{s}', "
                        f"which is not a sensor of the network; valid: {sorted(self._network)}"
                    )
                rows.setdefault(self._network[s].p, []).append((k, s))
        for p, r in sorted(rows.items()):
            G = np.stack([inbox.messages[k].fields[f"G[{s}]"] for k, s in r], axis=1)[:, None]
            y = np.stack([inbox.messages[k].fields[f"y[{s}]"] for k, s in r], axis=1)[:, None]
            act = np.stack([inbox.delivered[k, :, 0] for k, _ in r], axis=1)[:, None]
            net = np.array([[self._net_index[s] for _, s in r]], dtype=np.int64)
            out.append(_Pairs(p, G, y, act, net))
        return out

    def _h_pairs(self, x: np.ndarray, pr: _Pairs) -> np.ndarray:
        """h_s(x_l) for every pair: x (B, L, n) -> (B, L, Q, p); one stacked product for the linear sensors,
        one call per shared function (``blocks.sensors.SharedOutputs``), one call per other nonlinear sensor."""
        B, L, n = x.shape
        Q, p = pr.sensor.shape[1], pr.p
        sens = pr.sensor
        valid = sens >= 0
        lin = valid & self._net_linear[np.maximum(sens, 0)]
        hx = np.zeros((B, L, Q, p))
        if lin.any():
            C = self._net_C[p][self._net_pos[np.maximum(sens, 0)]] * lin[..., None, None]  # (L, Q, p, n)
            hx = np.matmul(C[None], x[:, :, None, :, None])[..., 0]
        fam = np.where(valid & ~lin, self._net_shared[np.maximum(sens, 0)], -1)
        for f in np.unique(fam[fam >= 0]):
            ll, qq = np.nonzero(fam == f)
            fn = self._shared_fns[f]
            F = np.reshape(np.asarray(fn(x), dtype=np.float64), (B, L, fn.k))  # every receiver, one call
            at = self._net_pos[sens[ll, qq]]
            cols = self._net_cols[p][at]  # (M, p), -1: a linear output
            vals = F[:, ll[:, None], np.maximum(cols, 0)]  # (B, M, p)
            if (cols < 0).any():
                rows = self._net_C[p][at]  # (M, p, n)
                vals = np.where(cols >= 0, vals, np.einsum("mpn,bmn->bmp", rows, x[:, ll]))
            hx[:, ll, qq] = vals
        for s in np.unique(sens[valid & ~lin & (fam < 0)]):
            ll, qq = np.nonzero(sens == s)
            vals = self._network[self._net_names[s]].h(x[:, ll])
            hx[:, ll, qq] = np.reshape(vals, (B, len(ll), p))
        return hx

    def _info_update(self, tick: int, pairs: Sequence[_Pairs]) -> None:
        B, L, n = self.batch, self.L, self.n
        I = np.zeros((B, L, n, n))
        T = np.zeros((B, L, n))
        for pr in pairs:
            valid = pr.sensor >= 0
            R = self._net_R[pr.p][self._net_pos[np.maximum(pr.sensor, 0)]] * valid[..., None, None]
            hx = self._h_pairs(self._x, pr)
            for q in range(pr.sensor.shape[1]):
                Gd = pr.G[:, :, q] * pr.active[:, :, q, None, None]
                I += np.matmul(np.matmul(Gd, R[None, :, q]), np.swapaxes(Gd, -1, -2))
                e = pr.y[:, :, q] - hx[:, :, q]
                T += np.matmul(Gd, e[..., None])[..., 0]
        Om_pred = self._fac.Pinv
        M = sym(Om_pred + I.reshape(-1, n, n))
        skip = self.diverged.reshape(-1)
        LM, okM = cholesky(M, skip=skip)
        psi = self._x.reshape(-1, n) + np.matmul(inv_from_cholesky(LM), T.reshape(-1, n)[..., None])[..., 0]
        Om = M - self._tm2 * np.eye(n) if self._tm2 else M
        P, Lc, Linv, okO = cholesky_of_inverse(Om, skip=skip)
        self._diag(None, M=M.reshape(B, L, n, n))
        self._commit(
            tick,
            psi.reshape(B, L, n),
            factor=Factor(P, Lc, Pinv=Om, Linv=Linv),
            stage="hinf",
            checks=[
                ("M", okM.reshape(B, L), "regularized information P^-1 + I not positive definite"),
                (
                    "P_inv_hinf",
                    okO.reshape(B, L),
                    "H-infinity update ill-posed: P^-1 - theta^-2 I + I_l not positive definite (theta too small)",
                ),
            ],
        )
        self._info_tick = tick

    def fuse(self, tick: int, round: int, inbox: Inbox) -> None:
        if round == 0:
            self._info_update(tick, self._pairs(inbox))
            return
        if self._info_tick != tick:  # round 0 skipped by the master: nothing arrived, still subtract theta^-2
            self._info_update(tick, [])
        self._commit(tick, inbox.wsum(self.fusion_weights_of(inbox), "psi"), stage="fused")


@register_estimator(
    "hinf",
    network_sensors=True,
    params=(
        Param(
            "theta",
            "number",
            REQUIRED,
            "fixed attenuation level theta (inf: no attenuation)",
            lo=0,
            lo_open=True,
            allow_inf=True,
        ),
    ),
)
class HinfNode(FilterNode):
    """Fixed-attenuation H-infinity information update over the neighbourhood, then state diffusion."""

    group_class = HinfGroup

    @property
    def theta(self) -> float:
        return self._g.theta

    @classmethod
    def assumption_report(cls, bounds, options) -> str | None:
        """Assumption 2: its constants from the nominal ``bounds``, then the finite-prefix margin of the
        recorded ``M`` over the first N ticks of run 0."""
        theta = float(options.get("theta", math.inf))
        if not bounds.beta > 0:
            return (
                f"theta = {theta:g}: Assumption 2 cannot hold: the full-space Gramian floor is {bounds.beta:.3g} "
                f"(V != {{0}}: the H-infinity construction is not covered on the full state, Remark 2 of the "
                f"paper)"
            )
        try:
            k = hinf_constants(
                theta=theta,
                P0_inv_max=bounds.P0_inv_max,
                q_low=bounds.q_low,
                q_high=bounds.q_high,
                f_check=bounds.f_check,
                h_bar=bounds.h_bar,
                r_low=bounds.r_low,
                d_bar=bounds.d_bar,
                N=bounds.window,
                beta=bounds.beta,
            )
        except BlockError as exc:
            return f"theta = {theta:g}: constants not available: {exc}"
        try:
            m = prefix_check(bounds.prefix("M"), theta, k.p0)
        except BlockError as exc:
            return f"theta = {theta:g}, p0 = {k.p0:.3g}: {exc}"
        return (
            f"theta = {theta:g}, p_H = {k.p_H:.3g}, alpha_H = {k.alpha_H:.3g}, p0 = {k.p0:.3g}; finite-prefix "
            f"margin min lambda(M) - p0 = {m.margin:.3g} ({'feasible' if m.feasible else 'NOT feasible'}; "
            f"worst at node {m.worst[0]}, tick {m.worst[1]})"
        )


# --------------------------------------------------------------------------------------- Assumption 2
@dataclass(frozen=True)
class HinfConstants:
    """Constants of Assumption 2: p_H (upper margin), alpha_H, p0 = (alpha_H/2)^(N-1) beta (lower margin)."""

    theta: float
    p_H: float
    alpha_H: float
    p0: float
    N: int

    @property
    def attenuation_ok(self) -> bool:
        """theta^-2 < p0 / 2."""
        return _theta_m2(self.theta) < self.p0 / 2

    def sufficient_initialization(self, f_bar: float) -> float:
        """The conservative initialization bound g^{-(N-1)} (p0 + theta^-2 g / (1 - g)), g = alpha_H / f_bar^2;
        M_{l,0} >= this * I suffices for the finite prefix. Raises if g is not in (0, 1)."""
        g = self.alpha_H / f_bar**2
        if not 0 < g < 1:
            raise BlockError(f"sufficient initialization needs g = alpha_H / f_bar^2 in (0, 1), got {g:.6g}")
        return g ** (-(self.N - 1)) * (self.p0 + _theta_m2(self.theta) * g / (1 - g))


def hinf_constants(
    *,
    theta: float,
    P0_inv_max: float,
    q_low: float,
    q_high: float,
    f_check: float,
    h_bar: float,
    r_low: float,
    d_bar: int,
    N: int,
    beta: float,
) -> HinfConstants:
    """Assumption 2's constants from the bounds of Assumption 1.

    P0_inv_max: max_l lambda_max(P_{l,0}^{-1}); q_low/q_high: bounds of Q (+ Sigma^f); f_check: bound on
    ||F^{-1}||; h_bar: bound on ||H||; r_low: lower bound of R; d_bar: max neighbourhood size; N, beta: the
    window and floor of the collective-detectability Gramian (eq. gramian).
    """
    tm2 = _theta_m2(theta)
    vals = dict(P0_inv_max=P0_inv_max, q_low=q_low, q_high=q_high, f_check=f_check, h_bar=h_bar, r_low=r_low, beta=beta)
    for k, v in vals.items():
        if not (np.isfinite(v) and v > 0):
            raise BlockError(f"hinf_constants: {k} = {v!r} must be a positive finite number")
    if not (isinstance(N, (int, np.integer)) and N >= 1) or not (isinstance(d_bar, (int, np.integer)) and d_bar >= 1):
        raise BlockError(f"hinf_constants: N = {N!r} and d_bar = {d_bar!r} must be integers >= 1")
    p_H = max(P0_inv_max + tm2, 1.0 / q_low + d_bar * h_bar**2 / r_low)
    alpha_H = 1.0 / (1.0 + p_H * q_high * f_check**2)
    p0 = (alpha_H / 2) ** (N - 1) * beta
    return HinfConstants(float(theta), p_H, alpha_H, p0, int(N))


@dataclass(frozen=True)
class HinfMargin:
    """Finite-prefix check of Assumption 2: margin = min over nodes, prefix ticks and runs of
    lambda_min(M_{l,n}) - p0 (feasible when >= 0); ``lambda_min`` maps node -> (T, B); ``worst`` is
    (node, tick, run) of the minimum."""

    theta: float
    p0: float
    margin: float
    feasible: bool
    worst: tuple[int, int, int]
    lambda_min: dict[int, np.ndarray]


def prefix_check(M: Mapping[int, np.ndarray], theta: float, p0: float) -> HinfMargin:
    """Verify M_{l,n} = P_{l,n}^{-1} + theta^{-2} I >= p0 I on a recorded prefix 0 <= n < N.

    M: node -> (T, B, n, n) (or (T, n, n)) the ``M`` diagnostics of the hinf blocks over the first T ticks.
    Raises BlockError when the attenuation violates theta^{-2} < p0/2 or when the update is ill-posed
    (P^{-1} = M - theta^{-2} I not positive definite, or M not finite) at some node, tick and run; otherwise
    returns the margin (negative margin: Assumption 2 fails, though the updates were well posed).
    """
    tm2 = _theta_m2(theta)
    if not (np.isfinite(p0) and p0 > 0):
        raise BlockError(f"prefix_check: p0 = {p0!r} must be a positive finite number")
    if not tm2 < p0 / 2:
        raise BlockError(
            f"prefix_check: attenuation infeasible: theta^-2 = {tm2:.6g} must be < p0/2 = {p0 / 2:.6g} "
            f"(choose theta > {math.sqrt(2 / p0):.6g})"
        )
    if not M:
        raise BlockError("prefix_check: no recorded M given (node -> (T, B, n, n))")
    lam: dict[int, np.ndarray] = {}
    worst, best = (0, 0, 0), math.inf
    for node, Ml in M.items():
        Ml = np.asarray(Ml, dtype=np.float64)
        if Ml.ndim == 3:
            Ml = Ml[:, None]
        if Ml.ndim != 4 or Ml.shape[-1] != Ml.shape[-2]:
            raise BlockError(f"prefix_check: M of node {node} must be (T, B, n, n), got {Ml.shape}")
        if not np.all(np.isfinite(Ml)):
            t, b = np.argwhere(~np.isfinite(Ml).all(axis=(-2, -1)))[0]
            raise BlockError(f"prefix_check: update ill-posed at node {node}, tick {t}, run {b}: M is not finite")
        ev = np.linalg.eigvalsh(sym(Ml))[..., 0]  # (T, B)
        lam[node] = ev
        bad = ev <= tm2
        if bad.any():
            t, b = np.argwhere(bad)[0]
            raise BlockError(
                f"prefix_check: update ill-posed at node {node}, tick {t}, run {b}: "
                f"lambda_min(P^-1) = {ev[t, b] - tm2:.6g} <= 0 (theta = {theta})"
            )
        t, b = np.unravel_index(np.argmin(ev), ev.shape)
        if ev[t, b] < best:
            best, worst = float(ev[t, b]), (int(node), int(t), int(b))
    margin = best - p0
    return HinfMargin(float(theta), float(p0), margin, margin >= 0, worst, lam)

"""``subspace`` (Algorithm 2): a reduced CUKF on each node's locally observable coordinates.

Offline, node l builds Theta_l = [U W]^T from the observability decomposition (Lemma 1,
:mod:`blocks.observability`) of its pair (F, H): F = model.linearize(x_lin) (A_d for linear models; the
continuous A is used for the rank test when the model has one), H the stacked Jacobians of its own sensors
at x_lin. Online, with z_ob = U^T x and z_uo = W^T x:

- prediction: reduced sigma points in z_ob (the z_uo coordinates held at their estimate), mapped to full
  states x = U z_ob + W z_uo, propagated by the model; z_ob^- and P_ob^- from the propagated points' U^T
  parts plus U^T Q U; z_uo is propagated by prediction only (sigma-weighted mean of the W^T parts). A model
  with ``deviations`` (linear) propagates the mean state and the deviations U dZ apart, and the update hands
  U dZ to the sensors' deviation form, so a large estimate does not cancel the points' spread
  (docs/comminution.md). In the model's ``per_substep`` reading with m > 1 (Appendix A in reduced
  coordinates) this is done m times per base period with one sub-step each (``model.step``): fresh reduced
  sigma points from the current (z_ob, P_ob), z_uo the previous sub-step's, P_ob <- P_f^sigma + U^T Q_s U;
  where the reduction is the identity (Theta = I) it is the full-state per_substep prediction
  (:func:`blocks.cukf.predict_substeps`); in ``per_period`` the points are carried through the whole period
  and U^T Q U is added once;
- update: the reduced CUKF update of (z_ob, P_ob) with h(U z_ob + W z_uo); z_uo is not updated;
- reconstruction psi = U z_ob + W z_uo and state diffusion x <- sum_j c_jl psi_j (n scalars per tick, plus
  what the state fusion-weight rule ``fusion_weights`` needs, computed from the full P below);
  P_ob stays local.

Option ``diffuse`` (Step 5 of Algorithm 2):

- ``"full"`` (default, also ``true``): the full-coordinate diffusion above, as the paper states Algorithm 2.
- ``"none"`` (also ``false``): Step 5 disabled. Nothing is sent (0 scalars per tick, no exchange round); every
  node is its own reduced filter, x_l = psi_l (the "diffusion step disabled" check of Corollary alg2err).
- ``"common"``: diffusion restricted to the commonly observable coordinates, the variant the paper leaves as
  future work (section 5, after Corollary alg2err: "restricting the diffusion to commonly observable
  coordinates would relax it, at the price of per-pair coordinate maps"). For a pair (j, l) let S_jl =
  span U_j ∩ span U_l (both observable subspaces; U orthonormal) and Pi_jl the orthogonal projector onto
  S_jl (the offline per-pair map). Then x_l <- psi_l + sum_j w_jl Pi_jl (psi_j - psi_l) with w_jl the
  combination weights renormalized over the delivered messages: inside S_jl the pair averages, every other
  coordinate keeps node l's own reconstruction. Since S_jl lies in span U_j and U_j ⊥ W_j, Pi_jl psi_j =
  Pi_jl U_j z_ob_j: only neighbour j's filtered coordinates enter, never its prediction-only block; and the
  change lies in span U_l, so l's unobservable coordinates W_l^T x_l are never changed by fusion. S_jl is
  found from the singular values of (I - U_l U_l^T) U_j (sines of the principal angles): the directions with
  sine <= ``COMMON_TOL``. The projectors are built from every node's decomposition, so ``"common"`` needs the
  estimator as one group over the network (``build_group``, what the master runs); a node block built alone
  (``build_estimator``) does not know its neighbours' bases and refuses it. n scalars per tick as ``"full"``
  (the bases are fixed and agreed offline, Step 1).

The reduced covariance P_ob is the filter's covariance (Prop. 1 bounds it). For the ``estimate`` port the
unobservable block gets a prediction-only covariance P_uu <- F_uo P_ob F_uo^T + F_uu P_uu F_uu^T + W^T Q W with
the fixed blocks of Theta F Theta^T (exact for linear models; the cross-covariance between the blocks is not
tracked; in ``per_substep`` once per sub-step with the blocks of the sub-step Jacobian
(``model.linearize_substep``), W^T Q_s W and the P_ob each sub-step started from), and
P = U P_ob U^T + W P_uu W^T. Diagnostics F, H, J, Sigma_f are those of the reduced filter
(shapes with r = rank instead of n); ``P_ob`` (B, r, r) is added.

Vectorized form (``SubspaceGroup``): the nodes are grouped by their rank r; each rank group holds its nodes'
bases U (L_r, n, r), W (L_r, n, n - r) and reduced covariances and advances as one batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dcukf.blocks import cukf
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.messages import Inbox, Outgoing, field_scalars
from dcukf.blocks.estimators.registry import register_estimator
from dcukf.blocks.linalg import Factor, cholesky, inv_from_cholesky, sym
from dcukf.blocks.observability import Decomposition, decompose
from dcukf.declare import Param

#: the values of option ``diffuse``; booleans map to them (true -> "full", false -> "none")
DIFFUSE = ("full", "none", "common")
#: largest sine of a principal angle between two observable subspaces counted as a common direction
COMMON_TOL = 1e-6


def diffuse_mode(value: object) -> str:
    """The ``diffuse`` option as one of ``DIFFUSE`` (True -> "full", False -> "none"); BlockError otherwise."""
    if value is True or value is False:
        return "full" if value else "none"
    if isinstance(value, str) and value in DIFFUSE:
        return value
    raise BlockError(
        f"option 'diffuse' = {value!r} is not valid; valid: {', '.join(map(repr, DIFFUSE))}, "
        f"true (= 'full') or false (= 'none')"
    )


def common_projector(U_l: np.ndarray, U_j: np.ndarray, tol: float = COMMON_TOL) -> np.ndarray:
    """Orthogonal projector (n, n) onto span U_l ∩ span U_j for orthonormal bases U_l (n, r_l), U_j (n, r_j).

    The intersection is spanned by U_j v for the right singular vectors v of (I - U_l U_l^T) U_j whose singular
    value (the sine of a principal angle) is <= ``tol``."""
    n = U_l.shape[0]
    if U_l.shape[1] == 0 or U_j.shape[1] == 0:
        return np.zeros((n, n))
    R = U_j - U_l @ (U_l.T @ U_j)
    _, s, Vt = np.linalg.svd(R)
    s = np.concatenate([s, np.zeros(U_j.shape[1] - len(s))])
    V = Vt[s <= tol].T
    if V.shape[1] == 0:
        return np.zeros((n, n))
    Q, _ = np.linalg.qr(U_j @ V)
    return Q @ Q.T


def _T(A: np.ndarray) -> np.ndarray:
    return np.swapaxes(A, -1, -2)


def _rows(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x (B, Lr, k) times each node's M (Lr, k, m) -> (B, Lr, m), one row product per run and node."""
    return np.matmul(x[..., None, :], M)[..., 0, :]


@dataclass
class _Rank:
    """The nodes ``idx`` of one rank r: bases, fixed blocks of Theta F Theta^T, noise blocks, and the reduced
    covariances (``ob``: factor of P_ob over B*L_r matrices; ``P_uu`` (B, L_r, n-r, n-r)); ``sub`` the same
    blocks of one sub-step (``per_substep`` reading)."""

    r: int
    idx: np.ndarray
    U: np.ndarray
    W: np.ndarray
    F_uo: np.ndarray
    F_uu: np.ndarray
    Q_ob: np.ndarray
    Q_uu: np.ndarray
    ob: Factor
    P_uu: np.ndarray
    #: the ``per_substep`` reading's sub-step blocks: F_uo, F_uu of Theta F_s Theta^T (F_s the sub-step
    #: Jacobian at x_lin) and U^T Q_s U, W^T Q_s W; None in the per-period reading
    sub: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None


class SubspaceGroup(NodeGroup):
    """Reduced CUKFs on each node's observable coordinates, state diffusion of the full reconstructions."""

    kind = "subspace"
    rounds = 1
    fusion_type = "state"
    chunkable = False  # each part would repeat every node's decomposition

    def __init__(self, *, rank_tol: float = 1e-9, linearize_at=None, diffuse: object = "full", **kw):
        super().__init__(**kw)
        n, B, L = self.n, self.batch, self.L
        self.diffuse = diffuse_mode(diffuse)
        if self.diffuse == "none":
            self.rounds = 0
        self.decompositions: list[Decomposition] = []
        for l, c in enumerate(self.configs):
            xl = self._x[:, l]
            if linearize_at is None:
                # the runs' common prior (the scenario's estimate), taken as is: a mean over identical rows is not
                # always exact, and the decomposition must not depend on which runs share the batch. Priors that
                # differ per run (a direct use of the block) are averaged: then give linearize_at for a
                # batch-independent decomposition of a nonlinear model (a linear model's does not depend on it).
                same = (xl == xl[:1]).all()
                x_lin = xl[0].copy() if same else xl.mean(axis=0)
            else:
                x_lin = np.asarray(linearize_at, dtype=np.float64)
            if x_lin.shape != (n,) or not np.all(np.isfinite(x_lin)):
                raise BlockError(f"option 'linearize_at' must be a finite ({n},) state, got shape {x_lin.shape}")
            F = np.asarray(self.model.linearize(x_lin), dtype=np.float64)
            if c.sensors:
                H = np.concatenate(
                    [np.asarray(self.sensor_models[s].jacobian(x_lin)).reshape(-1, n) for s in c.sensors]
                )
            else:
                H = np.zeros((0, n))
            dec = decompose(F, H, dt=self.model.dt, A_c=getattr(self.model, "A_c", None), tol=rank_tol)
            self.decompositions.append(dec)
            self._F_lin = getattr(self, "_F_lin", []) + [F]
            self._lin = getattr(self, "_lin", []) + [x_lin]
        self.ranks = np.array([d.rank for d in self.decompositions], dtype=np.int64)
        Q = self.model.Q
        #: the Appendix A reading (fresh reduced sigma points every sub-step, U^T Q_s U per sub-step)
        self.per_substep = (
            int(getattr(self.model, "m", 1)) > 1 and getattr(self.model, "comminution", "per_period") == "per_substep"
        )
        if self.per_substep:
            Q_s = self.model.Q_substep
            F_sub = [np.asarray(self.model.linearize_substep(self._lin[l]), dtype=np.float64) for l in range(L)]
        P0 = self.P_full0 = self._fac.P.reshape(B, L, n, n)
        self._groups: list[_Rank] = []
        self._where = np.zeros(L, dtype=np.int64)  # rank group of each node
        self._pos = np.zeros(L, dtype=np.int64)  # position inside it
        for gi, r in enumerate(sorted(set(self.ranks.tolist()))):
            idx = np.flatnonzero(self.ranks == r)
            self._where[idx], self._pos[idx] = gi, np.arange(len(idx))
            U = np.stack([self.decompositions[l].U for l in idx])
            W = np.stack([self.decompositions[l].W for l in idx])
            Fz = np.stack([self.decompositions[l].Theta @ self._F_lin[l] @ self.decompositions[l].Theta.T for l in idx])
            Q_ob = sym(_T(U) @ Q @ U)
            Q_uu = sym(_T(W) @ Q @ W)
            P_ob = sym(_T(U)[None] @ P0[:, idx] @ U[None])
            Lc, ok = cholesky(P_ob.reshape(B * len(idx), r, r))
            P_uu = sym(_T(W)[None] @ P0[:, idx] @ W[None])
            sub = None
            if self.per_substep:
                Fs = np.stack([self.decompositions[l].Theta @ F_sub[l] @ self.decompositions[l].Theta.T for l in idx])
                sub = (Fs[:, r:, :r], Fs[:, r:, r:], sym(_T(U) @ Q_s @ U), sym(_T(W) @ Q_s @ W))
            self._groups.append(
                _Rank(
                    r,
                    idx,
                    U,
                    W,
                    Fz[:, r:, :r],
                    Fz[:, r:, r:],
                    Q_ob,
                    Q_uu,
                    Factor(P_ob.reshape(B * len(idx), r, r), Lc),
                    P_uu,
                    sub,
                )
            )

        self.common: np.ndarray | None = None
        if self.diffuse == "common":
            self.common = self._common_projectors()

    def _common_projectors(self) -> np.ndarray:
        """(K, L, n, n): slot k of receiver l -> projector onto the common observable subspace of l and its
        slot-k neighbour (zeros for padding)."""
        K, L, n = self.K, self.L, self.n
        missing = [
            (self.nodes[l], int(self.nbr_ids[l, k]))
            for l in range(L)
            for k in range(K)
            if self.nbr_valid[l, k] and self.nbr_idx[l, k] < 0
        ]
        if missing:
            l, j = missing[0]
            raise BlockError(
                f"option 'diffuse' = 'common': node {l} does not know the observable basis of its "
                f"neighbour {j} (it is not in this group); build the estimator as one group over the "
                f"network (blocks.estimators.build_group), as the master does"
            )
        out = np.zeros((K, L, n, n))
        for l in range(L):
            for k in range(K):
                if self.nbr_valid[l, k]:
                    j = int(self.nbr_idx[l, k])
                    out[k, l] = common_projector(self.decompositions[l].U, self.decompositions[j].U)
        return out

    @property
    def decomposition(self) -> Decomposition:
        """The decomposition of the first node (a group of one node: its own)."""
        return self.decompositions[0]

    @property
    def linearizations(self) -> list[np.ndarray]:
        """F (n, n) of every node, the one-period Jacobian at its x_lin that its decomposition was built from."""
        return list(self._F_lin)

    @property
    def r(self) -> int:
        return int(self.ranks[0])

    # -------------------------------------------------------------------------------------------- commit
    def _commit_reduced(
        self,
        tick: int,
        g: _Rank,
        x: np.ndarray,
        P_ob: np.ndarray | None,
        P_uu: np.ndarray | None,
        stage: str,
        checks=(),
        sub: np.ndarray | None = None,
    ) -> None:
        """Accept x (B, m, n), P_ob (B*m, r, r), P_uu (B, m, n-r, n-r) for the nodes ``sub`` (positions in the
        rank group; all when None) per run."""
        B = self.batch
        nodes = g.idx if sub is None else g.idx[sub]
        for name, ok, detail in checks:
            self._fail(tick, name, ~ok, detail, nodes)
        self._fail(tick, f"x_{stage}", ~np.isfinite(x).all(axis=-1), "non-finite state", nodes)
        flat = None if sub is None else (np.arange(B)[:, None] * len(g.idx) + sub[None, :]).reshape(-1)
        old_ob = g.ob if flat is None else g.ob.take(flat)
        new = None
        if P_ob is not None:
            L, ok = cholesky(P_ob, skip=self.diverged[:, nodes].reshape(-1))
            self._fail(
                tick,
                f"P_ob_{stage}",
                ~ok.reshape(B, -1),
                "Cholesky factorization failed: reduced covariance not positive definite or not finite",
                nodes,
            )
            new = Factor(P_ob, L)
        if P_uu is not None:
            self._fail(tick, f"P_uu_{stage}", ~np.isfinite(P_uu).all(axis=(-2, -1)), "non-finite covariance", nodes)
        div = self.diverged[:, nodes]
        old_uu = g.P_uu if sub is None else g.P_uu[:, sub]
        if div.any():
            x = np.where(div[..., None], self._x[:, nodes], x)
            if new is not None:
                new = new.select(~div.reshape(-1), old_ob)
            if P_uu is not None:
                P_uu = np.where(div[..., None, None], old_uu, P_uu)
        X = self._x.copy()
        X[:, nodes] = x
        self._x = X
        if new is not None:
            g.ob = new if flat is None else g.ob.put(flat, new)
        if P_uu is not None:
            if sub is None:
                g.P_uu = P_uu
            else:
                Pu = g.P_uu.copy()
                Pu[:, sub] = P_uu
                g.P_uu = Pu

    def _P_ob(self, g: _Rank) -> np.ndarray:
        return g.ob.P.reshape(self.batch, len(g.idx), g.r, g.r)

    @property
    def P(self) -> np.ndarray:
        B, L, n = self.batch, self.L, self.n
        out = np.empty((B, L, n, n))
        for g in self._groups:
            out[:, g.idx] = sym(g.U[None] @ self._P_ob(g) @ _T(g.U)[None] + g.W[None] @ g.P_uu @ _T(g.W)[None])
        return out

    @property
    def P_ob(self) -> np.ndarray:
        """Reduced covariance (B, r, r) of the first node's observable coordinates (a group of one node)."""
        g = self._groups[self._where[0]]
        return self._P_ob(g)[:, self._pos[0]]

    def estimate(self):
        return self._x, self.P, self.diverged.copy()

    # ------------------------------------------------------------------------------------------ protocol
    def _node_inputs(self, u, idx: np.ndarray):
        if u is None or self.model.n_u == 0:
            return None
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (self.batch, self.model.n_u):
            raise BlockError(f"node group: input u has shape {u.shape}, expected ({self.batch}, {self.model.n_u})")
        return np.repeat(u, len(idx), axis=0)[:, None, :]

    def predict(self, tick: int, u: np.ndarray | None = None) -> None:
        self._begin_tick(tick)
        self._u_last = None if u is None or self.model.n_u == 0 else np.asarray(u, dtype=np.float64)
        B, n = self.batch, self.n
        for g in self._groups:
            m, r = len(g.idx), g.r
            uu = self._node_inputs(u, g.idx)
            x = self._x[:, g.idx]
            z_uo = _rows(x, g.W)
            whole = None if m == self.L else g.idx
            if r == 0:
                xp = self.model.propagate(x.reshape(B * m, 1, n), uu)[:, 0].reshape(B, m, n)
                ms = int(self.model.m) if self.per_substep else 1
                self._commit_reduced(tick, g, xp, None, self._uu_prior(g, [self._P_ob(g)] * ms), "pred")
                self._diag(whole, P_ob=self._P_ob(g))
                continue
            # the map of the reduced points z -> U^T phi(U z + W z_uo) over a period (per_period) or one
            # sub-step (per_substep); z_uo (held["uo"]) is the sigma-weighted mean of the images' W^T parts,
            # and each call starts from the z_uo the previous one left (the sub-steps of the period)
            held = {"uo": z_uo}
            lay = self.rule.layout(r)
            fwd, fwd_dev = (
                (self.model.step, self.model.step_deviations)
                if self.per_substep
                else (self.model.propagate, self.model.propagate_deviations)
            )

            def prop(Z, g=g, uu=uu, m=m, fwd=fwd):
                N = Z.shape[-2]
                base = _rows(held["uo"], _T(g.W))[:, :, None, :]
                X = (Z.reshape(B, m, N, g.r) @ _T(g.U)[None] + base).reshape(B * m, N, n)
                Xp = fwd(X, uu).reshape(B, m, N, n)
                held["uo"] = np.matmul(lay.Wm, Xp @ g.W[None])
                return (Xp @ g.U[None]).reshape(B * m, N, g.r)

            def deviations(z, dZ, g=g, uu=uu, m=m, fwd_dev=fwd_dev):
                # x = U z + W z_uo and its deviations U dZ, propagated apart (a linear model: A_d x + B_d u and
                # A_d U dZ), so that a large x (a diverging run) does not cancel the points' small spread
                N = dZ.shape[-2]
                base = _rows(held["uo"], _T(g.W))[:, :, None, :]
                x0 = (z.reshape(B, m, 1, g.r) @ _T(g.U)[None] + base).reshape(B * m, n)
                dX = (dZ.reshape(B, m, N, g.r) @ _T(g.U)[None]).reshape(B * m, N, n)
                xp0, D = fwd_dev(x0, dX, uu)
                xp0, D = xp0.reshape(B, m, 1, n), np.reshape(D, (B, m, N, n))
                held["uo"] = (xp0 @ g.W[None])[:, :, 0] + np.matmul(lay.Wm, D @ g.W[None])
                return (xp0 @ g.U[None]).reshape(B * m, g.r), (D @ g.U[None]).reshape(B * m, N, g.r)

            dev = deviations if getattr(self.model, "deviations", False) else None
            z0 = _rows(x, g.U).reshape(B * m, r)
            starts = [g.ob.P]
            if self.per_substep:
                Q_s = np.broadcast_to(g.sub[2][None], (B, m, r, r)).reshape(B * m, r, r)
                starts = []
                pr = cukf.predict_substeps(
                    prop, Q_s, int(self.model.m), self.rule, z0, g.ob, self.with_diagnostics, dev, starts=starts
                )
            else:
                Q_ob = np.broadcast_to(g.Q_ob[None], (B, m, r, r)).reshape(B * m, r, r)
                pr = cukf.predict(prop, Q_ob, self.rule, z0, g.ob, self.with_diagnostics, dev)
            P_uu = self._uu_prior(g, [P.reshape(B, m, r, r) for P in starts])
            z_uo_p = held["uo"]
            if pr.F is not None:
                self._diag(whole, F=pr.F.reshape(B, m, r, r), Sigma_f=pr.Sigma_f.reshape(B, m, r, r))
            self._commit_reduced(
                tick, g, _rows(pr.x.reshape(B, m, r), _T(g.U)) + _rows(z_uo_p, _T(g.W)), pr.P, P_uu, "pred"
            )
            self._diag(whole, P_ob=self._P_ob(g))

    def _uu_prior(self, g: _Rank, starts: list[np.ndarray]) -> np.ndarray:
        """The prediction-only P_uu (B, L_r, n-r, n-r) over one period: P_uu <- F_uo P_ob F_uo^T + F_uu P_uu
        F_uu^T + W^T Q W once (per_period), or with the sub-step blocks and W^T Q_s W once per sub-step, P_ob
        the reduced covariance (B, L_r, r, r) that sub-step started from (``starts``; per_substep)."""
        if g.sub is None:
            F_uo, F_uu, Q_uu = g.F_uo, g.F_uu, g.Q_uu
        else:
            F_uo, F_uu, _, Q_uu = g.sub
        P_uu = g.P_uu
        for P_ob in starts:
            P_uu = sym(F_uo[None] @ P_ob @ _T(F_uo)[None] + F_uu[None] @ P_uu @ _T(F_uu)[None]) + Q_uu[None]
        return P_uu

    def update(self, tick: int, samples) -> None:
        self._check_tick(tick, "update")
        Y, sampled = self._frame(tick, samples)
        B, n = self.batch, self.n
        for sg in self._signature_groups(sampled):
            for gi in np.unique(self._where[sg.idx]):
                g = self._groups[gi]
                if g.r == 0:
                    continue
                keep = self._where[sg.idx] == gi
                idx, sens = sg.idx[keep], sg.sens[keep]
                sub = self._pos[idx]
                m, r = len(idx), g.r
                all_g = m == len(g.idx)
                h0, R, cols, names = self._stacked_h(sens)
                y = Y[:, cols]
                p = y.shape[-1]
                yfin = np.isfinite(y).all(axis=-1)
                if not yfin.all():
                    y = np.where(yfin[..., None], y, 0.0)
                U, W = g.U[sub], g.W[sub]
                x = self._x[:, idx]
                z_uo = _rows(x, W)
                base = _rows(z_uo, _T(W))[:, :, None, :]

                def h(Z, U=U, base=base, m=m, h0=h0):
                    N = Z.shape[-2]
                    return h0((Z.reshape(B, m, N, U.shape[-1]) @ _T(U)[None] + base).reshape(B * m, N, n))

                h0_dev = getattr(h0, "deviations", None)
                if h0_dev is not None:

                    def h_deviations(z, dZ, U=U, base=base, m=m, h0_dev=h0_dev):
                        # as h, with the sensors' deviation form (linear channels: C x and C U dZ apart)
                        N, k = dZ.shape[-2], U.shape[-1]
                        x0 = (z.reshape(B, m, 1, k) @ _T(U)[None] + base).reshape(B * m, n)
                        return h0_dev(x0, (dZ.reshape(B, m, N, k) @ _T(U)[None]).reshape(B * m, N, n))

                    h.deviations = h_deviations  # read by cukf.update

                flat = None if all_g else (np.arange(B)[:, None] * len(g.idx) + sub[None, :]).reshape(-1)
                fac = g.ob if all_g else g.ob.take(flat)
                Rb = np.broadcast_to(R[None], (B, m, p, p)).reshape(B * m, p, p)
                cor = cukf.update(
                    h, Rb, self.rule, _rows(x, U).reshape(B * m, r), fac, y.reshape(B * m, p), self.with_diagnostics
                )
                whole = None if m == self.L else idx
                self._record_update(whole, cor, m)
                self._commit_reduced(
                    tick,
                    g,
                    _rows(cor.x.reshape(B, m, r), _T(U)) + _rows(z_uo, _T(W)),
                    cor.P,
                    None,
                    "post",
                    checks=[
                        (names.tagged("y"), yfin, "non-finite measurement"),
                        (names.tagged("S"), cor.ok.reshape(B, m), "innovation covariance not positive definite"),
                    ],
                    sub=None if all_g else sub,
                )
                Pob = self._P_ob(g)
                self._diag(whole, P_ob=Pob if all_g else Pob[:, sub])

    def _information(self) -> np.ndarray:
        """P^{-1} (B, L, n, n) of the full covariance of the ``estimate`` port (U P_ob U^T + W P_uu W^T)."""
        B, L, n = self.batch, self.L, self.n
        Lc, ok = cholesky(self.P.reshape(B * L, n, n))
        return np.where(ok[:, None, None], inv_from_cholesky(Lc), np.nan).reshape(B, L, n, n)

    def outgoing(self, tick: int, round: int) -> Outgoing | None:
        if self.diffuse == "none":
            return None
        fields, sym = self._with_fusion_fields({"psi": self._x})
        k = field_scalars(fields, sym)
        return Outgoing(fields, np.ones(self.L, dtype=bool), np.full(self.L, k, dtype=np.int64), sym)

    def fuse(self, tick: int, round: int, inbox: Inbox) -> None:
        if self.diffuse == "none":
            return
        w = self.fusion_weights_of(inbox)
        if self.diffuse == "common":
            own = inbox.field("psi", inbox.own)
            x = own.copy()
            for k in range(inbox.K):
                if k == inbox.own:
                    continue
                d = _rows(inbox.field("psi", k) - own, self.common[k])  # Pi symmetric: rows times Pi
                x += w[k][..., None] * d
        else:
            x = inbox.wsum(w, "psi")
        for g in self._groups:
            self._commit_reduced(tick, g, x[:, g.idx], None, None, "fused")


@register_estimator(
    "subspace",
    needs_own_sensor=True,
    params=(
        Param(
            "rank_tol",
            "number",
            1e-9,
            "relative singular-value tolerance of the observability rank",
            lo=0,
            hi=1,
            lo_open=True,
            hi_open=True,
        ),
        Param(
            "linearize_at",
            "vector",
            None,
            "state x_lin (n,) where F and H are linearized for the decomposition",
            derived="the runs' common prior (their mean if they differ)",
        ),
        Param(
            "diffuse",
            ("string", "boolean"),
            "full",
            "Step 5: 'full' diffuses the full reconstructions (the "
            "paper's Algorithm 2), 'none' disables it (no messages), 'common' averages only the coordinates "
            "observable at both ends of each link (true = 'full', false = 'none')",
            choices=DIFFUSE,
        ),
    ),
)
class SubspaceNode(FilterNode):
    """Reduced CUKF on the node's observable coordinates, state diffusion of the full reconstruction."""

    group_class = SubspaceGroup

    @property
    def decomposition(self) -> Decomposition:
        return self._g.decomposition

    @property
    def r(self) -> int:
        return self._g.r

    @property
    def P_ob(self) -> np.ndarray:
        """Reduced covariance (B, r, r) of the observable coordinates."""
        return self._g.P_ob

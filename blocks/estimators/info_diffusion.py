"""``info_diffusion`` (Algorithm 3): exchange (psi, P^{-1}); fuse the information matrices convexly,
P_l^{-1} <- sum_j c_jl P_j^{-1}, and the mean by either

- ``mean = "diffusion"`` (eq. fusemeana): x_l <- sum_j c_jl psi_j, or
- ``mean = "information"`` (eq. fusemeanb): x_l <- P_l sum_j c_jl P_j^{-1} psi_j.

The message carries psi (n) and P^{-1} (symmetric, n(n+1)/2): n(n+3)/2 scalars per tick. The weights c_jl
are those of the information fusion-weight rule (option ``fusion_weights``, :mod:`blocks.fusion`): 'fixed'
(the combination weights), 'inverse_trace' (tr P computed by the receiver from P^{-1}: no extra scalar),
'ci_trace' / 'ci_det' (optimized covariance intersection: with the information mean this is n-ary CI with
the weights optimized per fusion; no extra scalar), 'innovation' (+1 scalar, the mean NIS).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.base import FilterNode
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.estimators.messages import GroupInbox, Inbox, Outgoing, field_scalars
from dcukf.blocks.estimators.registry import register_estimator
from dcukf.blocks.linalg import Factor, cholesky_of_inverse, wsum
from dcukf.declare import Param

MEANS = ("diffusion", "information")


@dataclass
class Fused:
    """x (B, n), Omega = fused P^{-1} (B, n, n), P = Omega^{-1}, ok (B,) False where Omega is not positive
    definite (x and P are then meaningless for that run); factor: P with its Cholesky factor (obtained from
    the one factorization of Omega, :func:`blocks.linalg.cholesky_of_inverse`)."""

    x: np.ndarray
    Omega: np.ndarray
    P: np.ndarray
    ok: np.ndarray
    factor: Factor | None = None


def _check_mean(mean: str) -> None:
    if mean not in MEANS:
        raise BlockError(f"option 'mean' = {mean!r}: valid are {', '.join(repr(m) for m in MEANS)}")


def combine(Om: np.ndarray, psi_part: np.ndarray, mean: str) -> Fused:
    """The fused estimate from the fused information Om (M, n, n) and, for the information mean, the fused
    information vector sum_j w_j P_j^{-1} psi_j (M, n) (for the diffusion mean: the fused psi (M, n))."""
    P, L, Linv, ok = cholesky_of_inverse(Om)
    x = psi_part if mean == "diffusion" else np.matmul(P, psi_part[..., None])[..., 0]
    return Fused(x, Om, P, ok, Factor(P, L, Pinv=Om, Linv=Linv))


def fuse(psi: Sequence[np.ndarray], Omega: Sequence[np.ndarray], w: np.ndarray, mean: str = "information") -> Fused:
    """Convex information fusion of k estimates: psi k arrays (B, n), Omega k arrays (B, n, n) = P_j^{-1}
    (symmetric), weights w (k, B) with columns summing to one. Omega_l = sum_j w_j Omega_j is exactly
    symmetric (the same operations for (i, j) and (j, i))."""
    _check_mean(mean)
    Om = wsum(w, Omega)
    part = (
        wsum(w, psi)
        if mean == "diffusion"
        else wsum(w, [np.matmul(O, p[..., None])[..., 0] for O, p in zip(Omega, psi)])
    )
    return combine(Om, part, mean)


class InfoDiffusionGroup(NodeGroup):
    """Local CUKFs, then one round exchanging (psi, P^{-1}) and the convex information fusion."""

    kind = "info_diffusion"
    rounds = 1
    fusion_type = "information"

    def __init__(self, *, mean: str = "information", **kw):
        super().__init__(**kw)
        _check_mean(mean)
        self.mean = mean

    def outgoing(self, tick: int, round: int) -> Outgoing:
        B, L, n = self.batch, self.L, self.n
        fields, sym = self._with_fusion_fields(
            {"psi": self._x, "Omega": self._fac.Pinv.reshape(B, L, n, n)}, frozenset({"Omega"})
        )
        k = field_scalars(fields, sym)
        return Outgoing(fields, np.ones(L, dtype=bool), np.full(L, k, dtype=np.int64), sym)

    def fuse(self, tick: int, round: int, inbox: Inbox) -> None:
        B, L, n = self.batch, self.L, self.n
        w = self.fusion_weights_of(inbox)
        Om = inbox.wsum(w, "Omega")
        if self.mean == "diffusion":
            part = inbox.wsum(w, "psi")
        else:  # sum_k w_k Omega_k psi_k; in a group each sender's product once (the same numbers per sender)
            if isinstance(inbox, GroupInbox):
                out = inbox.out.fields
                q_all = np.matmul(out["Omega"], out["psi"][..., None])[..., 0]  # (B, L, n)

                def q(k):
                    return q_all if k == 0 else q_all[:, self.nbr_idx[:, k]]
            else:

                def q(k):
                    return np.matmul(inbox.field("Omega", k), inbox.field("psi", k)[..., None])[..., 0]

            part = None
            for k in range(inbox.K):
                t = w[k][..., None] * q(k)
                part = t if part is None else part + t
        f = combine(Om.reshape(-1, n, n), part.reshape(-1, n), self.mean)
        self._commit(
            tick,
            f.x.reshape(B, L, n),
            factor=f.factor,
            stage="fused",
            checks=[("Omega_fused", f.ok.reshape(B, L), "fused information matrix not positive definite")],
        )


@register_estimator(
    "info_diffusion",
    params=(
        Param(
            "mean",
            "string",
            "information",
            "fused mean: 'information' x = P sum_j c_jl P_j^-1 psi_j (eq. fusemeanb) "
            "or 'diffusion' x = sum_j c_jl psi_j (eq. fusemeana)",
            choices=MEANS,
        ),
    ),
)
class InfoDiffusionNode(FilterNode):
    """Local CUKF, then one round exchanging (psi, P^{-1}) and the convex information fusion."""

    group_class = InfoDiffusionGroup

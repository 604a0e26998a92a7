"""The shared body of the optimized covariance-intersection rules (``ci_trace``, ``ci_det``): gather the
neighbours' information matrices, solve n-ary CI per receiver and run (:func:`blocks.fusion.simplex
.optimize_ci`), starting from the best of the baseline, inverse-trace and uniform weights."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from dcukf.blocks.fusion.base import FUSION_TYPES, FusionRule, normalize, stack_field, support
from dcukf.blocks.fusion.simplex import optimize_ci
from dcukf.blocks.linalg import cholesky, tri_inv
from dcukf.declare import Param

PARAMS = (
    Param("iterations", "integer", 30, "Newton iterations at most per fusion", lo=1, hi=1000),
    Param("tol", "number", 1e-10, "stop when the predicted decrease is below tol * |f|", lo=0, hi=1, lo_open=True),
)


class OptimizedCI(FusionRule):
    """Weights minimizing ``criterion`` of the CI covariance (sum_j w_j P_j^-1)^-1 over the delivered
    neighbourhood."""

    criterion: ClassVar[str] = ""
    applies_to = frozenset(FUSION_TYPES)
    params = PARAMS
    needs = ("Omega",)

    def weights(self, inbox) -> np.ndarray:
        base = inbox.weights()  # (K, B, L)
        K, B, L = base.shape
        S = base > 0
        Om = stack_field(inbox, "Omega")  # (K, B, L, n, n)
        n = Om.shape[-1]
        Om = np.moveaxis(Om, 0, 2).reshape(B * L, K, n, n)
        Sm = np.moveaxis(S, 0, 2).reshape(B * L, K)
        bm = np.moveaxis(base, 0, 2).reshape(B * L, K)
        # tr(Omega_k^-1) of every slot for the inverse-trace start, one call (inf where Omega_k is unusable)
        Lk, ok = cholesky(np.where(Sm[..., None, None], Om, np.eye(n)).reshape(B * L * K, n, n))
        Li = tri_inv(Lk)
        trP = np.where(ok, (Li * Li).sum(axis=(-2, -1)), np.inf).reshape(B * L, K)
        inv = np.where(Sm, 1.0 / trP, 0.0)
        inv = np.where(inv.sum(axis=1, keepdims=True) > 0, inv, Sm.astype(np.float64))
        starts = [bm, normalize(inv.T).T, normalize(Sm.astype(np.float64).T).T]
        w = optimize_ci(Om, Sm, starts, self.criterion, self.iterations, self.tol)  # (B*L, K)
        return np.moveaxis(w.reshape(B, L, K), 2, 0)

"""Batched small-matrix linear algebra for the filters.

Every function takes a leading batch axis B of Monte Carlo runs: matrices are (B, n, n). Covariances are
kept symmetric by construction (:func:`sym` averages a matrix with its transpose, which is exactly
symmetric in IEEE arithmetic). :func:`cholesky` reports, per run, whether the factorization succeeded, so a
caller can mark exactly the runs whose covariance stopped being positive definite.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def sym(A: np.ndarray) -> np.ndarray:
    """The symmetric part 0.5 (A + A^T) of A (..., n, n); exactly symmetric."""
    out = A + A.swapaxes(-1, -2)
    out *= 0.5
    return out


def _cholesky_2x2(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = A[:, 0, 0], A[:, 1, 0], A[:, 1, 1]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        l11 = np.sqrt(a)
        l21 = b / l11
        d = c - l21 * l21
        l22 = np.sqrt(d)
    ok = (a > 0) & (d > 0) & np.isfinite(l11) & np.isfinite(l21) & np.isfinite(l22)
    U = np.zeros_like(A)
    U[:, 0, 0] = np.where(ok, l11, 1.0)
    U[:, 0, 1] = np.where(ok, l21, 0.0)
    U[:, 1, 1] = np.where(ok, l22, 1.0)
    return np.swapaxes(U, -1, -2), ok


def cholesky(A: np.ndarray, skip: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factors of a batch of symmetric matrices.

    A: (B, n, n) symmetric (only the lower triangle is read); skip: (B,) bool, runs not to factorize.
    Returns (L (B, n, n), ok (B,) bool). Where the factorization fails (not positive definite, or not finite)
    ``ok`` is False and L is the identity; skipped runs get L = I and ok True. The fast path is one batched
    LAPACK call (closed form for n <= 2); only when it fails are the runs factorized one by one to find
    which ones failed.
    """
    A = np.asarray(A, dtype=np.float64)
    B, n, _ = A.shape
    eye = np.eye(n)
    if skip is not None and skip.any():
        A = np.where(skip[:, None, None], eye, A)
    if n == 0:
        return np.zeros_like(A), np.ones(B, dtype=bool)
    if n == 1:
        with np.errstate(invalid="ignore"):
            l = np.sqrt(A[:, 0, 0])
        ok = (A[:, 0, 0] > 0) & np.isfinite(l)
        return np.where(ok, l, 1.0)[:, None, None], ok
    if n == 2:
        return _cholesky_2x2(A)
    # The upper factor U = L^T is computed (contiguous) and L returned as its transposed view, so the
    # sigma-point rows s * L_i^T = s * U[i] are contiguous (see blocks.sigma).
    try:
        U = np.linalg.cholesky(A, upper=True)
        ok = np.ones(B, dtype=bool)
    except np.linalg.LinAlgError:
        ok = np.ones(B, dtype=bool)
        for b in range(B):  # failure path only: find the runs that failed ...
            try:
                np.linalg.cholesky(A[b], upper=True)
            except np.linalg.LinAlgError:
                ok[b] = False
        # ... then factorize the others in one batched call, bit-identical to the fast path
        U = np.linalg.cholesky(np.where(ok[:, None, None], A, eye), upper=True)
    # potrf accepts an infinite diagonal; every other non-finite entry makes it fail (see the tests)
    fin = np.isfinite(np.diagonal(U, axis1=-2, axis2=-1)).all(axis=-1)
    if not fin.all():
        ok &= fin
        U = np.where(fin[:, None, None], U, eye)
    return np.swapaxes(U, -1, -2), ok


def tri_inv(L: np.ndarray) -> np.ndarray:
    """Inverse of lower-triangular matrices L (B, n, n) with nonzero diagonal -> (B, n, n), lower triangular.

    The method depends on n only (never on the batch size), so each matrix's inverse is the same number
    whatever batch or node group it is computed in: forward substitution, one row per step, each step a
    stacked product over the batch."""
    L = np.ascontiguousarray(L)  # the same products whatever the layout of the input
    B, n, _ = L.shape
    if n == 0:
        return np.zeros_like(L)
    if n == 1:
        return 1.0 / L
    X = np.zeros_like(L)
    d = 1.0 / np.diagonal(L, axis1=-2, axis2=-1)
    X[:, 0, 0] = d[:, 0]
    for i in range(1, n):  # forward substitution, one row per step, vectorized over the batch
        X[:, i, :i] = -d[:, i, None] * np.matmul(L[:, i : i + 1, :i], X[:, :i, :i])[:, 0, :]
        X[:, i, i] = d[:, i]
    return X


def inv_from_cholesky(L: np.ndarray) -> np.ndarray:
    """A^{-1} = L^{-T} L^{-1} from the Cholesky factor L (B, n, n) of A; exactly symmetric."""
    if L.shape[-1] == 1:
        return 1.0 / (L * L)
    Li = tri_inv(L)
    return sym(np.matmul(np.swapaxes(Li, -1, -2), Li))


def cholesky_of_inverse(
    Om: np.ndarray, skip: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The covariance P = Om^{-1} of information matrices Om (B, n, n) with its lower Cholesky factor, from a
    single factorization of Om.

    With J the reversal permutation and K = chol(J Om J), M = J K^{-T} J is lower triangular with positive
    diagonal and M M^T = Om^{-1}, so M is the Cholesky factor of P (uniqueness). Returns (P, M, M^{-1} =
    J K^T J, ok (B,)); where Om is not positive definite ok is False and P = M = I. skip: (B,) runs not to
    factorize (as in :func:`cholesky`).
    """
    K, ok = cholesky(Om[..., ::-1, ::-1], skip=skip)
    Ki = tri_inv(K)
    fin = np.isfinite(Ki).all(axis=(-2, -1))
    if not fin.all():
        ok = ok & fin
        Ki = np.where(fin[:, None, None], Ki, np.eye(Om.shape[-1]))
        K = np.where(fin[:, None, None], K, np.eye(Om.shape[-1]))
    M = np.ascontiguousarray(np.swapaxes(Ki, -1, -2)[..., ::-1, ::-1])
    Mi = np.swapaxes(K, -1, -2)[..., ::-1, ::-1]
    return sym(np.matmul(M, np.swapaxes(M, -1, -2))), M, Mi, ok


def _lower_layout(L: np.ndarray) -> np.ndarray:
    """L (M, n, n) as the transposed view of a C-contiguous array (the layout ``cholesky`` returns)."""
    U = np.swapaxes(L, -1, -2)
    return L if U.flags.c_contiguous else np.swapaxes(np.ascontiguousarray(U), -1, -2)


class Factor:
    """Committed covariances P (M, n, n) with their Cholesky factors L and, on demand, L^{-1} and P^{-1}.

    ``Pinv`` / ``Linv`` may be handed in when already known (information-form fusion) and are then not
    recomputed. Which of them are known is tracked per matrix (``has_Pinv``, ``has_Linv``: (M,) bool), and a
    missing one is computed for the matrices that lack it only, so every matrix's numbers depend on its own
    history alone, not on the batch or node group it shares.
    """

    __slots__ = ("P", "L", "_Linv", "_Pinv", "_lm", "_pm")

    def __init__(
        self,
        P: np.ndarray,
        L: np.ndarray,
        Pinv: np.ndarray | None = None,
        Linv: np.ndarray | None = None,
        pmask: np.ndarray | None = None,
        lmask: np.ndarray | None = None,
    ):
        # one memory layout for every array (L: the transposed view of a contiguous upper factor, so sigma-point
        # rows are contiguous; the others contiguous): a product's rounding can depend on the operands' layout,
        # and a subset taken from a group must compute exactly like the same matrices alone
        self.P = np.ascontiguousarray(P)
        self.L = _lower_layout(L)
        Pinv = None if Pinv is None else np.ascontiguousarray(Pinv)
        Linv = None if Linv is None else np.ascontiguousarray(Linv)
        M = P.shape[0]
        self._Pinv = Pinv
        self._Linv = Linv
        self._pm = (np.ones(M, dtype=bool) if pmask is None else pmask) if Pinv is not None else np.zeros(M, dtype=bool)
        self._lm = (np.ones(M, dtype=bool) if lmask is None else lmask) if Linv is not None else np.zeros(M, dtype=bool)

    @property
    def has_Pinv(self) -> np.ndarray:
        """(M,) bool: P^{-1} known for this matrix."""
        return self._pm

    @property
    def has_Linv(self) -> np.ndarray:
        """(M,) bool: L^{-1} known for this matrix."""
        return self._lm

    @property
    def Linv(self) -> np.ndarray:
        """L^{-1} (M, n, n), lower triangular (computed for the matrices lacking it)."""
        if self._Linv is None:
            self._Linv = tri_inv(self.L)
            self._lm = np.ones(self.P.shape[0], dtype=bool)
        elif not self._lm.all():
            miss = np.flatnonzero(~self._lm)
            Li = self._Linv.copy()
            Li[miss] = tri_inv(self.L[miss])
            self._Linv, self._lm = Li, np.ones(self.P.shape[0], dtype=bool)
        return self._Linv

    @property
    def Pinv(self) -> np.ndarray:
        """P^{-1} = L^{-T} L^{-1} (M, n, n), exactly symmetric, unless given (computed for the matrices
        lacking it, from their L^{-1})."""
        if self._Pinv is not None and self._pm.all():
            return self._Pinv
        M = self.P.shape[0]
        if self._Pinv is None:
            Li = self.Linv
            self._Pinv = sym(np.matmul(np.swapaxes(Li, -1, -2), Li))
        else:
            miss = np.flatnonzero(~self._pm)
            sub = self.take(miss)
            Li = sub.Linv
            Pi = self._Pinv.copy()
            Pi[miss] = sym(np.matmul(np.swapaxes(Li, -1, -2), Li))
            self._Pinv = Pi
            Lf = self._Linv.copy() if self._Linv is not None else np.zeros_like(self.L)
            Lf[miss] = Li
            lm = self._lm.copy()
            lm[miss] = True
            self._Linv, self._lm = Lf, lm
        self._pm = np.ones(M, dtype=bool)
        return self._Pinv

    def take(self, idx: np.ndarray) -> "Factor":
        """The matrices ``idx`` (an index array) as a new Factor (with what is known of them)."""
        Pinv = None if self._Pinv is None else self._Pinv[idx]
        Linv = None if self._Linv is None else self._Linv[idx]
        return Factor(self.P[idx], self.L[idx], Pinv, Linv, self._pm[idx], self._lm[idx])

    def put(self, idx: np.ndarray, sub: "Factor") -> "Factor":
        """A new Factor: this one with the matrices ``idx`` replaced by ``sub`` (this one is not changed)."""

        def merge(a, am, b, bm):
            if a is None and b is None:
                return None, None
            out = a.copy() if a is not None else np.zeros_like(self.P)
            mask = am.copy() if a is not None else np.zeros(self.P.shape[0], dtype=bool)
            if b is not None:
                out[idx] = b
                mask[idx] = bm
            else:
                mask[idx] = False
            return out, mask

        P = self.P.copy()
        P[idx] = sub.P
        L = self.L.copy()
        L[idx] = sub.L
        Pinv, pm = merge(self._Pinv, self._pm, sub._Pinv, sub._pm)
        Linv, lm = merge(self._Linv, self._lm, sub._Linv, sub._lm)
        return Factor(P, L, Pinv, Linv, pm, lm)

    def select(self, keep: np.ndarray, other: "Factor") -> "Factor":
        """Per matrix: this factor where ``keep`` (M,) is True, ``other`` elsewhere."""
        k = keep[:, None, None]

        def pick(a, am, b, bm):
            if a is None and b is None:
                return None, None
            M = self.P.shape[0]
            a_ = a if a is not None else np.zeros_like(self.P)
            b_ = b if b is not None else np.zeros_like(self.P)
            am_ = am if a is not None else np.zeros(M, dtype=bool)
            bm_ = bm if b is not None else np.zeros(M, dtype=bool)
            return np.where(k, a_, b_), np.where(keep, am_, bm_)

        Pinv, pm = pick(self._Pinv, self._pm, other._Pinv, other._pm)
        Linv, lm = pick(self._Linv, self._lm, other._Linv, other._lm)
        # select on the upper factors and transpose back, so L keeps the memory layout of the fast path
        # (a different layout could change the rounding of later products in the runs that are kept)
        U = np.where(k, np.swapaxes(self.L, -1, -2), np.swapaxes(other.L, -1, -2))
        return Factor(np.where(k, self.P, other.P), np.swapaxes(U, -1, -2), Pinv, Linv, pm, lm)


def per_run(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x (B, k) @ M (k, m) -> (B, m) as B stacked row products, so each run's numbers are the same whatever
    the batch size (a single (B, k) @ (k, m) product may take another BLAS path for B = 1 than for B > 1)."""
    return np.matmul(x[:, None, :], M)[:, 0, :]


def block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    """Block-diagonal (p, p) matrix from square blocks (p_i, p_i)."""
    p = sum(b.shape[0] for b in blocks)
    out = np.zeros((p, p))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i : i + k, i : i + k] = b
        i += k
    return out


def wsum(w: np.ndarray, A: Sequence[np.ndarray]) -> np.ndarray:
    """sum_j w_j A_j per run: w (k, B...), A k arrays (B..., ...) -> (B..., ...), summed in the order j = 0,
    1, ... (elementwise, so each entry is the same number whatever the batch)."""
    shape = w.shape[1:] + (1,) * (A[0].ndim - (w.ndim - 1))
    out = w[0].reshape(shape) * A[0]
    for j in range(1, len(A)):
        out += w[j].reshape(shape) * A[j]
    return out

"""Small dense factorizations and solves, one matrix at a time, written out for numba (n up to a few dozen).

Every function works on one (n, n) matrix (n its first argument) and writes into arrays the caller owns (no
allocation in a kernel's loop over node-runs). They are inlined into the kernels, which read n from the
length of a tuple argument ``dims`` = (0,) * n: numba types a tuple with its length, so n is a compile-time
constant there (one compiled specialization per state dimension, cached like any other) and the small loops
are unrolled; measured here, that halves the time of a prediction at n = 6. Output dimensions p stay
run-time values. They compute what :mod:`blocks.linalg` computes for a batch:

- :func:`chol` the lower Cholesky factor (False where A is not positive definite or not finite; L = I then),
  as LAPACK's potrf: the pivot d_j = a_jj - sum_k l_jk^2 must be > 0;
- :func:`tri_inv` the inverse of a lower-triangular matrix by forward substitution;
- :func:`inv_from_chol` A^{-1} = L^{-T} L^{-1}, exactly symmetric;
- :func:`chol_of_inverse` P = Om^{-1} with its Cholesky factor M and M^{-1} from one factorization of Om
  (the reversal trick of :func:`blocks.linalg.cholesky_of_inverse`);
- :func:`gauss_inv` a general inverse by Gauss-Jordan elimination with partial pivoting (the fallback of
  :func:`blocks.cukf._spd_inverse` for a symmetric matrix that is not positive definite), False when singular.
"""

from __future__ import annotations

import math

import numpy as np

from dcukf.blocks.kernels.jit import njit


@njit(inline=True)
def symmetrize(n, A):
    """A <- 0.5 (A + A^T) in place (exactly symmetric)."""
    for i in range(n):
        for j in range(i):
            v = 0.5 * (A[i, j] + A[j, i])
            A[i, j] = v
            A[j, i] = v


@njit(inline=True)
def chol(n, A, L):
    """Lower Cholesky factor of symmetric A (n, n) into L (only A's lower triangle is read). Returns ok; where
    A is not positive definite or not finite, L = I and False."""
    for i in range(n):
        for j in range(n):
            L[i, j] = 0.0
    ok = True
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not (d > 0.0) or not math.isfinite(d):
            ok = False
            break
        ljj = math.sqrt(d)
        L[j, j] = ljj
        inv = 1.0 / ljj
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v * inv
    if ok:
        for i in range(n):
            for j in range(i):
                if not math.isfinite(L[i, j]):
                    ok = False
    if not ok:
        for i in range(n):
            for j in range(n):
                L[i, j] = 1.0 if i == j else 0.0
    return ok


@njit(inline=True)
def tri_inv(n, L, X):
    """X = L^{-1} of lower-triangular L (n, n) with a nonzero diagonal (X lower triangular)."""
    for i in range(n):
        for j in range(n):
            X[i, j] = 0.0
    for i in range(n):
        d = 1.0 / L[i, i]
        for j in range(i):
            v = 0.0
            for k in range(j, i):
                v += L[i, k] * X[k, j]
            X[i, j] = -d * v
        X[i, i] = d


@njit(inline=True)
def gram_t(n, Li, Out):
    """Out = Li^T Li (n, n), exactly symmetric (only the lower triangle is summed, then mirrored)."""
    for i in range(n):
        for j in range(i + 1):
            v = 0.0
            for k in range(max(i, j), n):  # Li lower triangular: Li[k, i] = 0 for k < i
                v += Li[k, i] * Li[k, j]
            Out[i, j] = v
            Out[j, i] = v


@njit(inline=True)
def inv_from_chol(n, L, Li, Out):
    """Out = A^{-1} = L^{-T} L^{-1} from the Cholesky factor L of A; Li receives L^{-1}."""
    tri_inv(n, L, Li)
    gram_t(n, Li, Out)


@njit(inline=True)
def chol_of_inverse(n, Om, K, Ki, M, Mi, P):
    """P = Om^{-1} with its lower Cholesky factor M and M^{-1} (Mi), from one factorization: K = chol(J Om J)
    (J the reversal), M = J K^{-T} J, Mi = J K^T J, P = M M^T. K, Ki are work arrays. Returns ok (False where
    Om is not positive definite, or K^{-1} is not finite; then P = M = Mi = I)."""
    for i in range(n):
        for j in range(n):
            Ki[i, j] = Om[n - 1 - i, n - 1 - j]
    ok = chol(n, Ki, K)
    if ok:
        tri_inv(n, K, Ki)
        for i in range(n):
            for j in range(n):
                if not math.isfinite(Ki[i, j]):
                    ok = False
    if not ok:
        for i in range(n):
            for j in range(n):
                v = 1.0 if i == j else 0.0
                M[i, j] = v
                Mi[i, j] = v
                P[i, j] = v
        return False
    for i in range(n):
        for j in range(n):
            M[i, j] = Ki[n - 1 - j, n - 1 - i]
            Mi[i, j] = K[n - 1 - j, n - 1 - i]
    for i in range(n):  # P = M M^T, M lower triangular
        for j in range(i + 1):
            v = 0.0
            for k in range(j + 1):
                v += M[i, k] * M[j, k]
            P[i, j] = v
            P[j, i] = v
    return True


@njit(inline=True)
def gauss_inv(n, A, W, Out):
    """Out = A^{-1} (n, n) by Gauss-Jordan elimination with partial pivoting (W (n, n) a work array).
    Returns False when A is singular (Out is then NaN)."""
    for i in range(n):
        for j in range(n):
            W[i, j] = A[i, j]
            Out[i, j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        best = abs(W[col, col])
        for r in range(col + 1, n):
            if abs(W[r, col]) > best:
                best = abs(W[r, col])
                piv = r
        if not (best > 0.0) or not math.isfinite(best):
            for i in range(n):
                for j in range(n):
                    Out[i, j] = np.nan
            return False
        if piv != col:
            for j in range(n):
                t = W[col, j]
                W[col, j] = W[piv, j]
                W[piv, j] = t
                t = Out[col, j]
                Out[col, j] = Out[piv, j]
                Out[piv, j] = t
        d = 1.0 / W[col, col]
        for j in range(n):
            W[col, j] *= d
            Out[col, j] *= d
        for r in range(n):
            if r != col:
                f = W[r, col]
                if f != 0.0:
                    for j in range(n):
                        W[r, j] -= f * W[col, j]
                        Out[r, j] -= f * Out[col, j]
    return True

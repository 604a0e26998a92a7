"""Covariance intersection with optimized weights: n-ary CI solved per fusion, in batch.

For M independent problems, each with K information matrices Omega_k = P_k^-1 (n x n, symmetric positive
definite) and a support S (the slots that may get weight), find w on the simplex over S minimizing

- ``"trace"``: f(w) = tr((sum_k w_k Omega_k)^-1), or
- ``"det"``:   f(w) = log det((sum_k w_k Omega_k)^-1) = -log det(sum_k w_k Omega_k).

Both are convex in w (X -> tr X^-1 and X -> -log det X are convex on positive definite matrices and
J(w) = sum_k w_k Omega_k is affine), so a local minimum is global. This is the n-ary covariance intersection
of Julier and Uhlmann (1997, "A non-divergent estimation algorithm in the presence of unknown correlations")
with the weights chosen per fusion as in Niehsen (2002, "Information fusion based on fast covariance
intersection filtering") and Reinhardt, Noack and Hanebeck (2012, "Closed-form optimization of covariance
intersection for low-dimensional matrices"); the log-det problem is also the D-optimal design problem
(the facts carry over, the code is written here).

Method (per problem, vectorized over the M problems): start from the best of the given starting weights;
then Newton steps on the face of the simplex spanned by the *free* slots (the equality-constrained KKT system
with the exact Hessian), a ratio test keeping w >= 0 (a slot reaching zero leaves the free set; a slot at
zero whose gradient is below the w-weighted mean gradient enters it again), and an Armijo backtracking line
search, so f never increases. A problem stops when the predicted decrease -g.d falls below ``tol * |f|``
(or no step decreases f); stopped problems are frozen, so each problem's numbers depend on its own data
only, never on the batch. At the end a vertex (one slot alone) replaces the result where it is better.

Gradients and Hessians, with P = J(w)^-1 and A_k = P Omega_k:
trace: g_k = -tr(A_k P), H_kl = 2 tr(A_k P Omega_l P); det: g_k = -tr(A_k), H_kl = tr(A_k A_l).
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.linalg import cholesky, inv_from_cholesky, tri_inv

CRITERIA = ("trace", "det")


def _combine(w: np.ndarray, Om: np.ndarray) -> np.ndarray:
    """J = sum_k w_k Omega_k: w (M, K), Om (M, K, n, n) -> (M, n, n), summed in slot order."""
    J = w[:, 0, None, None] * Om[:, 0]
    for k in range(1, Om.shape[1]):
        J = J + w[:, k, None, None] * Om[:, k]
    return J


def _value(L: np.ndarray, criterion: str) -> np.ndarray:
    """f from the Cholesky factor L (M, n, n) of J."""
    d = np.diagonal(L, axis1=-2, axis2=-1)
    if criterion == "det":
        return -2.0 * np.log(d).sum(axis=-1)
    Li = tri_inv(L)
    return (Li * Li).sum(axis=(-2, -1))


def ci_objective(w: np.ndarray, Om: np.ndarray, criterion: str) -> np.ndarray:
    """f(w) (M,) of weights w (M, K) and information matrices Om (M, K, n, n); inf where J is not positive
    definite."""
    _check(criterion)
    L, ok = cholesky(_combine(w, Om))
    f = _value(L, criterion)
    return np.where(ok, f, np.inf)


def _check(criterion: str) -> None:
    if criterion not in CRITERIA:
        raise BlockError(f"covariance intersection: criterion {criterion!r} is not valid; valid: {', '.join(CRITERIA)}")


def _grad_hess(w: np.ndarray, Om: np.ndarray, criterion: str) -> tuple[np.ndarray, np.ndarray]:
    L, ok = cholesky(_combine(w, Om))
    P = inv_from_cholesky(L)  # (M, n, n)
    A = np.matmul(P[:, None], Om)  # (M, K, n, n): P Omega_k
    if criterion == "det":
        g = -np.trace(A, axis1=-2, axis2=-1)
        H = np.einsum("mkab,mlba->mkl", A, A)
    else:
        Bk = np.matmul(A, P[:, None])  # P Omega_k P
        g = -np.trace(Bk, axis1=-2, axis2=-1)
        H = 2.0 * np.einsum("mkab,mlab->mkl", Bk, A)  # 2 tr(P Om_k P Om_l P)
        H = 0.5 * (H + np.swapaxes(H, -1, -2))
    return g, H


def _newton_direction(g: np.ndarray, H: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The equality-constrained Newton step d (M, K) on the free slots: min g.d + d'Hd/2, sum d = 0."""
    M, K = g.shape
    Ff = free.astype(np.float64)
    both = free[:, :, None] & free[:, None, :]
    scale = np.where(free, np.diagonal(H, axis1=-2, axis2=-1), 0.0).max(axis=1)
    reg = 1e-12 * np.where(scale > 0, scale, 1.0)
    A = np.zeros((M, K + 1, K + 1))
    A[:, :K, :K] = np.where(both, H, 0.0)
    idx = np.arange(K)
    A[:, idx, idx] += np.where(free, reg[:, None], 1.0)
    A[:, :K, K] = Ff
    A[:, K, :K] = Ff
    rhs = np.zeros((M, K + 1))
    rhs[:, :K] = -g * Ff
    try:
        sol = np.linalg.solve(A, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:  # an exactly singular system (degenerate input): no step for that problem
        sol = np.zeros((M, K + 1))
        for m in range(M):
            try:
                sol[m] = np.linalg.solve(A[m], rhs[m])
            except np.linalg.LinAlgError:
                pass
    return np.where(np.isfinite(sol[:, :K]), sol[:, :K], 0.0) * Ff


def optimize_ci(
    Om: np.ndarray,
    support: np.ndarray,
    starts: list[np.ndarray],
    criterion: str,
    iterations: int = 30,
    tol: float = 1e-10,
) -> np.ndarray:
    """Optimized CI weights (M, K) for information matrices Om (M, K, n, n) (symmetric positive definite on
    the support), support (M, K) bool (at least one slot per problem), starting weights ``starts`` (each
    (M, K), on the simplex over the support). f(result) <= f(every start), per problem."""
    _check(criterion)
    M, K = support.shape
    n = Om.shape[-1]
    fin = np.isfinite(Om).all(axis=(-2, -1))
    S = support & fin
    S = np.where(S.any(axis=1)[:, None], S, support)  # nothing usable: keep the starts
    Om = np.where((S & fin)[..., None, None], Om, np.eye(n))  # slots without weight never meet a NaN
    st = np.stack([np.where(S, s, 0.0) for s in starts])  # (Q, M, K), evaluated in one call
    Q = st.shape[0]
    fq = ci_objective(
        st.reshape(Q * M, K), np.broadcast_to(Om[None], (Q,) + Om.shape).reshape((Q * M,) + Om.shape[1:]), criterion
    ).reshape(Q, M)
    w, f_best = st[0].copy(), fq[0].copy()
    for q in range(1, Q):  # the first best start wins ties
        better = fq[q] < f_best
        w = np.where(better[:, None], st[q], w)
        f_best = np.where(better, fq[q], f_best)
    f = f_best
    active = np.isfinite(f) & (S.sum(axis=1) > 1)
    for _ in range(int(iterations)):
        if not active.any():
            break
        a = np.flatnonzero(active)
        wa, fa, Sa, Oa = w[a], f[a], S[a], Om[a]
        g, H = _grad_hess(wa, Oa, criterion)
        lam = (wa * g).sum(axis=1)
        free = Sa & ((wa > 0) | (g < lam[:, None] - 1e-12 * np.abs(lam[:, None])))
        d = _newton_direction(g, H, free)
        stuck = (wa <= 0) & (d < 0)
        if stuck.any():  # a slot entering at zero but pushed below: leave it out
            free = free & ~stuck
            d = _newton_direction(g, H, free)
        slope = (g * d).sum(axis=1)
        neg = d < 0
        ratio = np.where(neg, wa / np.where(neg, -d, 1.0), np.inf)
        tmax = ratio.min(axis=1)
        hit = ratio.argmin(axis=1)
        t = np.minimum(1.0, tmax)
        done = ~(slope < -tol * np.maximum(np.abs(fa), 1e-300)) | ~(t > 0)
        accepted = np.zeros(len(a), dtype=bool)
        pend = ~done
        wn = wa.copy()
        fn = fa.copy()
        for _h in range(40):
            if not pend.any():
                break
            p = np.flatnonzero(pend)
            tp = t[p]
            cand = wa[p] + tp[:, None] * d[p]
            at = tp >= tmax[p]
            cand[at, hit[p][at]] = 0.0
            cand = np.maximum(cand, 0.0)
            cand = cand / cand.sum(axis=1, keepdims=True)
            fc = ci_objective(cand, Oa[p], criterion)
            ok = fc <= fa[p] + 1e-4 * tp * slope[p]
            ok &= fc < fa[p]
            q = p[ok]
            wn[q], fn[q] = cand[ok], fc[ok]
            accepted[q] = True
            pend[q] = False
            t[p[~ok]] *= 0.5
        w[a], f[a] = wn, fn
        active[a] = ~done & accepted
    # a vertex (one slot alone: f of Omega_k) can be the optimum: take it where it is better
    Lv, okv = cholesky(Om.reshape(M * K, n, n))
    fv = np.where(okv, _value(Lv, criterion), np.inf).reshape(M, K)
    fv = np.where(S, fv, np.inf)
    k = fv.argmin(axis=1)
    better = fv[np.arange(M), k] < f
    if better.any():
        e = np.zeros((M, K))
        e[np.arange(M), k] = 1.0
        w = np.where(better[:, None], e, w)
    return w

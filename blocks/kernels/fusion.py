"""One exchange round of the fusing estimators as numba loops over receivers and runs: the weights
renormalized over what was delivered (:func:`blocks.weights.renormalize`), then

- :func:`fuse_state`: x_l <- sum_k w_k psi_k (``state_diffusion`` with fixed weights), and
- :func:`fuse_moments`: x_l <- sum_k w_k x_k, P_l <- sum_k w_k P_k, factorized (``wac_ukf``'s consensus), and
- :func:`fuse_information`: Omega_l <- sum_k w_k Omega_k, and the mean x_l <- P_l sum_k w_k Omega_k psi_k
  (information mean) or sum_k w_k psi_k (diffusion mean), with P_l and its factor from one factorization of
  Omega_l (:func:`blocks.kernels.small.chol_of_inverse`) (``info_diffusion``).

Every kernel's first argument is ``dims`` = (0,) * n (:mod:`blocks.kernels.small`). The neighbour table is the
group's: slot k of receiver l is node ``nbr[l, k]`` (slot 0 the receiver itself);
``delivered`` (K, B, L) already masked by the valid slots and the senders that sent; ``c`` (K, B L) the slot
weights (column b L + l). Sums run in slot order, as the numpy groups sum them.
"""

from __future__ import annotations

import math

import numpy as np

from dcukf.blocks.kernels.jit import njit
from dcukf.blocks.kernels.small import chol, chol_of_inverse, gram_t, tri_inv

#: failure codes of :func:`fuse_information` (``Omega_fused``, ``x_fused``) and :func:`fuse_state` (``x_fused``)
FUSE_OMEGA, FUSE_X = 1, 2


@njit(inline=True)
def _weights(c, delivered, b, l, L, w):
    """w (K,) = the slot weights of receiver l in run b renormalized over the delivered slots (own slot 0
    always counted; all zero -> the own message alone)."""
    K = w.shape[0]
    col = b * L + l
    tot = 0.0
    for k in range(K):
        d = delivered[k, b, l] or k == 0
        w[k] = c[k, col] if d else 0.0
        tot = w[k] if k == 0 else tot + w[k]
    if not (tot > 0.0):
        for k in range(K):
            w[k] = 0.0
        w[0] = 1.0
        tot = 1.0
    for k in range(K):
        w[k] = w[k] / tot


@njit(inline=True)
def _combine_x(n, x, b, l, nbr, w, v):
    """v (n,) = sum_k w_k x of slot k's sender (receiver l, run b), in slot order; returns whether finite."""
    K = w.shape[0]
    fin = True
    for i in range(n):
        s = w[0] * x[b, l, i]
        for k in range(1, K):
            s += w[k] * x[b, nbr[l, k], i]
        v[i] = s
        if not math.isfinite(s):
            fin = False
    return fin


@njit(inline=True)
def _keep4(n, b, l, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio):
    for i in range(n):
        xo[b, l, i] = x[b, l, i]
        for j in range(n):
            Po[b, l, i, j] = P[b, l, i, j]
            Uo[b, l, i, j] = U[b, l, i, j]
            Lio[b, l, i, j] = Li[b, l, i, j]
            Pio[b, l, i, j] = Pi[b, l, i, j]


@njit
def fuse_state(dims, x, nbr, delivered, c, skip, xo, code):
    """x (B, L, n) -> xo: the convex combination of the delivered psi; code (B, L) 2 where not finite (xo keeps
    the old x there and in skipped runs)."""
    B, L = x.shape[0], x.shape[1]
    n = len(dims)
    K = nbr.shape[1]
    w = np.empty(K)
    v = np.empty(n)
    for b in range(B):
        for l in range(L):
            code[b, l] = 0
            if skip[b, l]:
                for i in range(n):
                    xo[b, l, i] = x[b, l, i]
                continue
            _weights(c, delivered, b, l, L, w)
            if _combine_x(n, x, b, l, nbr, w, v):
                for i in range(n):
                    xo[b, l, i] = v[i]
            else:
                code[b, l] = 2
                for i in range(n):
                    xo[b, l, i] = x[b, l, i]


@njit
def fuse_information(dims, x, P, U, Li, Pi, q, nbr, delivered, c, skip, information_mean, xo, Po, Uo, Lio, Pio, code):
    """Convex information fusion of the delivered (psi, Omega) for every receiver and run: x (B, L, n), Pi
    (B, L, n, n); q (B, L, n) receives Omega psi of every sender (information mean, computed once per
    sender); writes the fused x, P, U (= M^T), Li
    (= M^{-1}) and Pi (= Omega_l) of each receiver-run; the old state (x, P, U, Li, Pi) is copied where a
    run is skipped or fails. code (B, L): 1 where Omega_l is not positive definite, 2 where x is not finite."""
    B, L = x.shape[0], x.shape[1]
    n = len(dims)
    K = nbr.shape[1]
    w = np.empty(K)
    Om = np.empty((n, n))
    part = np.empty(n)
    Kw = np.empty((n, n))
    Kiw = np.empty((n, n))
    Mw = np.empty((n, n))
    Miw = np.empty((n, n))
    Pw = np.empty((n, n))
    if information_mean:
        for b in range(B):
            for l in range(L):
                for i in range(n):
                    s = 0.0
                    for k in range(n):
                        s += Pi[b, l, i, k] * x[b, l, k]
                    q[b, l, i] = s
    for b in range(B):
        for l in range(L):
            code[b, l] = 0
            if skip[b, l]:
                _keep4(n, b, l, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            _weights(c, delivered, b, l, L, w)
            for i in range(n):
                for j in range(n):
                    Om[i, j] = w[0] * Pi[b, l, i, j]
                part[i] = w[0] * (q[b, l, i] if information_mean else x[b, l, i])
            for k in range(1, K):
                j0 = nbr[l, k]
                wk = w[k]
                for i in range(n):
                    for j in range(n):
                        Om[i, j] += wk * Pi[b, j0, i, j]
                    part[i] += wk * (q[b, j0, i] if information_mean else x[b, j0, i])
            if not chol_of_inverse(n, Om, Kw, Kiw, Mw, Miw, Pw):
                code[b, l] = 1
                _keep4(n, b, l, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            fin = True
            for i in range(n):
                if information_mean:
                    s = 0.0
                    for k in range(n):
                        s += Pw[i, k] * part[k]
                else:
                    s = part[i]
                xo[b, l, i] = s
                if not math.isfinite(s):
                    fin = False
            if not fin:
                code[b, l] = 2
                _keep4(n, b, l, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            for i in range(n):
                for j in range(n):
                    Po[b, l, i, j] = Pw[i, j]
                    Uo[b, l, i, j] = Mw[j, i]
                    Lio[b, l, i, j] = Miw[i, j]
                    Pio[b, l, i, j] = Om[i, j]


@njit
def fuse_moments(dims, x, P, U, Li, Pi, nbr, delivered, c, skip, xo, Po, Uo, Lio, Pio, code):
    """One consensus round on (x, P) for every receiver and run: the convex combinations of the delivered
    x (B, L, n) and P (B, L, n, n), then the Cholesky factor, L^{-1} and P^{-1} of the new P. code (B, L): 1
    where the new P is not positive definite, 2 where x is not finite (the old state is kept there and in
    skipped runs)."""
    B, L = x.shape[0], x.shape[1]
    n = len(dims)
    K = nbr.shape[1]
    w = np.empty(K)
    xn = np.empty(n)
    Pn = np.empty((n, n))
    Lw = np.empty((n, n))
    Liw = np.empty((n, n))
    for b in range(B):
        for l in range(L):
            code[b, l] = 0
            if skip[b, l]:
                _keep4(n, b, l, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            _weights(c, delivered, b, l, L, w)
            fin = _combine_x(n, x, b, l, nbr, w, xn)
            for i in range(n):
                for j in range(n):
                    s = w[0] * P[b, l, i, j]
                    for k in range(1, K):
                        s += w[k] * P[b, nbr[l, k], i, j]
                    Pn[i, j] = s
            if not fin:
                code[b, l] = 2
            elif not chol(n, Pn, Lw):
                code[b, l] = 1
            if code[b, l] != 0:
                _keep4(n, b, l, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            tri_inv(n, Lw, Liw)
            gram_t(n, Liw, Pio[b, l])
            for i in range(n):
                xo[b, l, i] = xn[i]
                for j in range(n):
                    Po[b, l, i, j] = Pn[i, j]
                    Uo[b, l, i, j] = Lw[j, i]
                    Lio[b, l, i, j] = Liw[i, j]

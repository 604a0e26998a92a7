"""The CUKF prediction and update of :mod:`blocks.cukf` for linear process models and linear sensors, as
numba loops over node-runs (and :func:`predict_images`: the prediction from the sigma points' images that any
other process model computed in Python): one pass per node-run computes the sigma-point deviations, their
images, the moments, the diagnostics (F, Sigma^f; H, Sigma, J) and the Cholesky factor, L^{-1} and P^{-1} of
the result.

Every kernel's first argument is ``dims`` = (0,) * n, the state dimension as a compile-time constant
(:mod:`blocks.kernels.small`). The state of M node-runs is five arrays: x (M, n), P (M, n, n), U (M, n, n) the
*upper* factor L^T (what :class:`blocks.linalg.Factor` keeps contiguous), Li = L^{-1} and Pi = P^{-1} (M, n,
n). A kernel reads one state and writes a new one (the caller's fresh arrays); a node-run that is skipped
(diverged) or fails keeps its old values, and its failure code says why (0: accepted). The formulas are those
of ``blocks/cukf.py`` (deviation form: a linear map's images A dX are computed from the deviations dX = +/- s
L_i alone, each +/- pair taken together, so the centred images are exactly +/- s A L_i; the posterior
information by eq. Jinc, P^{-1} + J, where R + Sigma is positive definite), so the numbers agree with the
numpy groups to rounding (the numpy groups sum the pairs apart and carry a mean of the images of order 1e-16
|A L|).

Sigma rule (``blocks.sigma.Layout``): covariance weights Wc (N,), spread s, c = 1 when point 0 is the centre;
a symmetric rule's off-centre weight is Wc[c] (the centre's image is zero and drops out).
"""

from __future__ import annotations

import math

import numpy as np

from dcukf.blocks.kernels.jit import njit
from dcukf.blocks.kernels.small import chol, gauss_inv, gram_t, tri_inv

#: failure codes of :func:`predict_linear` (the numpy group's matrix names: ``x_pred``, ``P_pred``)
PRED_X, PRED_P = 1, 2
#: failure codes of :func:`update_linear`: measurement, innovation covariance, state, covariance
UPD_Y, UPD_S, UPD_X, UPD_P = 1, 2, 3, 4


@njit(inline=True)
def _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio):
    for i in range(n):
        xo[m, i] = x[m, i]
        for j in range(n):
            Po[m, i, j] = P[m, i, j]
            Uo[m, i, j] = U[m, i, j]
            Lio[m, i, j] = Li[m, i, j]
            Pio[m, i, j] = Pi[m, i, j]


@njit(inline=True)
def _commit_cov(n, m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, Pinv_given):
    """Factorize Pn into the outputs of node-run m (x from xn); P^{-1} from L^{-1} unless ``Pinv_given``
    (then Pio[m] was already written). Returns ok."""
    if not chol(n, Pn, Lw):
        return False
    tri_inv(n, Lw, Liw)
    for i in range(n):
        xo[m, i] = xn[i]
        for j in range(n):
            Po[m, i, j] = Pn[i, j]
            Uo[m, i, j] = Lw[j, i]
            Lio[m, i, j] = Liw[i, j]
    if not Pinv_given:
        gram_t(n, Liw, Pio[m])
    return True


@njit
def predict_linear(dims, x, P, U, Li, Pi, skip, A, drift, Q, Wc, s, c, diag, xo, Po, Uo, Lio, Pio, F, Sf, code):
    """One CUKF prediction through x -> A x + d for M node-runs (d = drift (M, n): B_d u, zeros without
    inputs), in the deviation form: the images of the deviations +/- s L_i are +/- s G_i with G = A L, so the
    mean of the images is A x + d (each +/- pair sums to zero) and P^- = sum_j Wc_j dY_j dY_j^T + Q =
    2 w s^2 G G^T + Q (w = Wc[c] the off-centre weight; the centre image is zero). diag: F = g dX'^T L^{-1}
    = 2 s g G L^{-1} and Sigma^f = P_f - g^2 dX'^T dX' = P_f - (2 s g)^2 G G^T (dX'_i = 2 s G_i, g = 1/(2s))
    into F, Sf (M, n, n)."""
    M = x.shape[0]
    n = len(dims)
    G = np.empty((n, n))
    xn = np.empty(n)
    Pn = np.empty((n, n))
    Lw = np.empty((n, n))
    Liw = np.empty((n, n))
    g = 0.5 / s
    f = 2.0 * Wc[c] * s * s
    h = (2.0 * s * g) * (2.0 * s * g)
    for m in range(M):
        code[m] = 0
        if skip[m]:
            _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            continue
        for r in range(n):  # G = A L, L[k, i] = U[i, k] (zero for k < i)
            for i in range(n):
                v = 0.0
                for k in range(i, n):
                    v += A[r, k] * U[m, i, k]
                G[r, i] = v
        fin = True
        for r in range(n):
            v = drift[m, r]
            for k in range(n):
                v += A[r, k] * x[m, k]
            xn[r] = v
            if not math.isfinite(v):
                fin = False
        if not fin:
            _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 1
            continue
        for a in range(n):
            for b in range(a + 1):
                v = 0.0
                for i in range(n):
                    v += G[a, i] * G[b, i]
                Pn[a, b] = f * v + Q[a, b]
                Pn[b, a] = f * v + Q[b, a]
                if diag:
                    w = f * v - h * v
                    Sf[m, a, b] = w
                    Sf[m, b, a] = w
        if diag:
            t = 2.0 * s * g
            for r in range(n):
                for q in range(n):
                    v = 0.0
                    for i in range(q, n):  # Li lower triangular
                        v += G[r, i] * Li[m, i, q]
                    F[m, r, q] = t * v
        if not _commit_cov(n, m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, False):
            _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 2


@njit
def predict_images(dims, x, P, U, Li, Pi, skip, D, base, Q, Wm, Wc, s, c, diag, xo, Po, Uo, Lio, Pio, F, Sf, code):
    """One CUKF prediction from the sigma points' images D (M, N, n) that the process model computed (any
    model, called from Python on all points at once; D is centred in place): x^- = base + sum_j Wm_j D_j
    (base: zeros, or phi(x) when D holds the images of the deviations), P^- = sum_j Wc_j dY_j dY_j^T + Q with
    dY_j = D_j - sum_i Wm_i D_i; diag: F = g dX'^T L^{-1}, Sigma^f = P_f - g^2 dX'^T dX' (dX'_i = dY_{c+i} -
    dY_{c+n+i}, g = 1/(2s)), as ``blocks.cukf.predict``."""
    M = x.shape[0]
    n = len(dims)
    N = Wm.shape[0]
    mu = np.empty(n)
    xn = np.empty(n)
    Pn = np.empty((n, n))
    Lw = np.empty((n, n))
    Liw = np.empty((n, n))
    g = 0.5 / s
    for m in range(M):
        code[m] = 0
        if skip[m]:
            _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            continue
        fin = True
        for r in range(n):
            v = 0.0
            for j in range(N):
                v += Wm[j] * D[m, j, r]
            mu[r] = v
            xn[r] = base[m, r] + v
            if not math.isfinite(xn[r]):
                fin = False
        if not fin:
            _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 1
            continue
        for j in range(N):
            for r in range(n):
                D[m, j, r] -= mu[r]
        for a in range(n):
            for b in range(a + 1):
                v = 0.0
                for j in range(N):
                    v += Wc[j] * D[m, j, a] * D[m, j, b]
                Pn[a, b] = v + Q[a, b]
                Pn[b, a] = v + Q[b, a]
                if diag:
                    w = 0.0
                    for i in range(n):
                        w += (D[m, c + i, a] - D[m, c + n + i, a]) * (D[m, c + i, b] - D[m, c + n + i, b])
                    Sf[m, a, b] = v - g * g * w
                    Sf[m, b, a] = v - g * g * w
        if diag:
            for r in range(n):
                for q in range(n):
                    v = 0.0
                    for i in range(q, n):  # Li lower triangular
                        v += (D[m, c + i, r] - D[m, c + n + i, r]) * Li[m, i, q]
                    F[m, r, q] = g * v
        if not _commit_cov(n, m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, False):
            _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 2


@njit
def update_linear(
    dims,
    pdims,
    x,
    P,
    U,
    Li,
    Pi,
    idx,
    L,
    C,
    R,
    y,
    skip,
    Wc,
    s,
    c,
    diag,
    xo,
    Po,
    Uo,
    Lio,
    Pio,
    inno,
    S,
    nis,
    H,
    Sig,
    J,
    code,
):
    """One CUKF update with linear sensors y = C x + v of the nodes ``idx`` (Lg,) of a group of L nodes, in
    every run (``pdims`` = (0,) * p: the stacked output dimension p as a compile-time constant, like n):
    node-run m = b L + idx[g]; C (Lg, p, n), R (Lg, p, p), y (B, Lg, p); skip (B, L). The state arrays are the
    whole group's (M = B L); every node-run of ``idx`` is written (the old state where it is skipped or
    fails), the outputs of the other nodes must be filled by the caller (a copy of the inputs). Diagnostics
    (B, Lg, ...): innovation, S, nis, and with ``diag`` H, Sigma, J; the posterior information is P^{-1} + J
    where R + Sigma is positive definite (else from the new factor)."""
    Lg = idx.shape[0]
    B = y.shape[0]
    n = len(dims)
    p = len(pdims)
    Z = np.empty((p, n))
    ZZ = np.empty((p, p))
    e = np.empty(p)
    Sw = np.empty((p, p))
    LS = np.empty((p, p))
    LSi = np.empty((p, p))
    Si = np.empty((p, p))
    RS = np.empty((p, p))
    RSi = np.empty((p, p))
    Wp = np.empty((p, p))
    Pxy = np.empty((n, p))
    K = np.empty((n, p))
    xn = np.empty(n)
    Pn = np.empty((n, n))
    Lw = np.empty((n, n))
    Liw = np.empty((n, n))
    Hw = np.empty((p, n))
    g = 0.5 / s
    f = 2.0 * Wc[c] * s * s
    t2 = 2.0 * s * g
    h = t2 * t2
    for b in range(B):
        for gi in range(Lg):
            l = idx[gi]
            m = b * L + l
            code[b, gi] = 0
            if skip[b, l]:
                _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            yfin = True
            for a in range(p):
                if not math.isfinite(y[b, gi, a]):
                    yfin = False
            if not yfin:
                code[b, gi] = 1
                _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
                continue
            # images of the deviations +/- s L_i: +/- s Z_i with Z = C L (p, n); the mean image is C x
            for a in range(p):
                for i in range(n):
                    v = 0.0
                    for k in range(i, n):
                        v += C[gi, a, k] * U[m, i, k]
                    Z[a, i] = v
            for a in range(p):
                v = 0.0
                for k in range(n):
                    v += C[gi, a, k] * x[m, k]
                e[a] = y[b, gi, a] - v
                inno[b, gi, a] = e[a]
            for a in range(p):
                for q in range(a + 1):
                    v = 0.0
                    for i in range(n):
                        v += Z[a, i] * Z[q, i]
                    ZZ[a, q] = v
                    ZZ[q, a] = v
                    Sw[a, q] = f * v + R[gi, a, q]
                    Sw[q, a] = f * v + R[gi, q, a]
            for a in range(p):
                for q in range(p):
                    S[b, gi, a, q] = Sw[a, q]
            # Pxy = g L dZ with dZ_i = 2 s Z_i: (2 s g) L Z^T (L[r, i] = U[i, r], zero for i > r)
            for r in range(n):
                for a in range(p):
                    v = 0.0
                    for i in range(r + 1):
                        v += U[m, i, r] * Z[a, i]
                    Pxy[r, a] = t2 * v
            okS = chol(p, Sw, LS)
            tri_inv(p, LS, LSi)
            gram_t(p, LSi, Si)
            # K = Pxy S^{-1}; x+ = x + K e; P+ = P - K Pxy^T (symmetrized); nis = e^T S^{-1} e
            for r in range(n):
                for a in range(p):
                    v = 0.0
                    for q in range(p):
                        v += Pxy[r, q] * Si[q, a]
                    K[r, a] = v
            fin = True
            for r in range(n):
                v = x[m, r]
                for a in range(p):
                    v += K[r, a] * e[a]
                xn[r] = v
                if not math.isfinite(v):
                    fin = False
            for r in range(n):
                for q in range(r + 1):
                    v1 = 0.0
                    v2 = 0.0
                    for a in range(p):
                        v1 += K[r, a] * Pxy[q, a]
                        v2 += K[q, a] * Pxy[r, a]
                    w = 0.5 * ((P[m, r, q] - v1) + (P[m, q, r] - v2))
                    Pn[r, q] = w
                    Pn[q, r] = w
            v = 0.0
            for a in range(p):
                t = 0.0
                for q in range(p):
                    t += Si[a, q] * e[q]
                v += e[a] * t
            nis[b, gi] = v
            pinv_given = False
            if diag:
                # H = g dZ^T L^{-1} = (2 s g) Z L^{-1}; Sigma = S - R - (2 s g)^2 Z Z^T; J = H^T (R + Sigma)^{-1} H
                for a in range(p):
                    for q in range(n):
                        v = 0.0
                        for i in range(q, n):
                            v += Z[a, i] * Li[m, i, q]
                        Hw[a, q] = t2 * v
                        H[b, gi, a, q] = t2 * v
                for a in range(p):
                    for q in range(a + 1):
                        hph = h * ZZ[a, q]
                        w1 = 0.5 * ((Sw[a, q] - R[gi, a, q] - hph) + (Sw[q, a] - R[gi, q, a] - hph))
                        Sig[b, gi, a, q] = w1
                        Sig[b, gi, q, a] = w1
                        w2 = 0.5 * ((Sw[a, q] - hph) + (Sw[q, a] - hph))
                        RS[a, q] = w2
                        RS[q, a] = w2
                okRS = chol(p, RS, LS)
                if okRS:
                    tri_inv(p, LS, LSi)
                    gram_t(p, LSi, RSi)
                else:
                    gauss_inv(p, RS, Wp, RSi)
                    for a in range(p):
                        for q in range(a):
                            w = 0.5 * (RSi[a, q] + RSi[q, a])
                            RSi[a, q] = w
                            RSi[q, a] = w
                for r in range(n):
                    for q in range(r + 1):
                        v = 0.0
                        for a in range(p):
                            t = 0.0
                            for a2 in range(p):
                                t += RSi[a, a2] * Hw[a2, q]
                            v += Hw[a, r] * t
                        J[b, gi, r, q] = v
                        J[b, gi, q, r] = v
                if okRS:
                    for r in range(n):
                        for q in range(n):
                            Pio[m, r, q] = Pi[m, r, q] + J[b, gi, r, q]
                    pinv_given = True
            if not okS:
                code[b, gi] = 2
            elif not fin:
                code[b, gi] = 3
            elif not _commit_cov(n, m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, pinv_given):
                code[b, gi] = 4
            if code[b, gi] != 0:
                _keep(n, m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)

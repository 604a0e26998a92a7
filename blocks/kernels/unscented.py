"""The CUKF prediction and update of :mod:`blocks.cukf` for linear process models and linear sensors, as
numba loops over node-runs: one pass per node-run computes the sigma-point deviations, their images, the
moments, the diagnostics (F, Sigma^f; H, Sigma, J) and the Cholesky factor, L^{-1} and P^{-1} of the result.

The state of M node-runs is five arrays: x (M, n), P (M, n, n), U (M, n, n) the *upper* factor L^T (what
:class:`blocks.linalg.Factor` keeps contiguous), Li = L^{-1} and Pi = P^{-1} (M, n, n). A kernel reads one
state and writes a new one (the caller's fresh arrays); a node-run that is skipped (diverged) or fails keeps
its old values, and its failure code says why (0: accepted). The formulas are those of ``blocks/cukf.py``
(deviation form: a linear map's images A dX are computed from the deviations dX = +/- s L_i alone; the
posterior information by eq. Jinc, P^{-1} + J, where R + Sigma is positive definite), so the numbers agree
with the numpy groups to rounding.

Sigma rule: weights Wm, Wc (N,), spread s and c = 1 when point 0 is the centre (``blocks.sigma.Layout``).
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


@njit
def _keep(m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio):
    n = x.shape[1]
    for i in range(n):
        xo[m, i] = x[m, i]
        for j in range(n):
            Po[m, i, j] = P[m, i, j]
            Uo[m, i, j] = U[m, i, j]
            Lio[m, i, j] = Li[m, i, j]
            Pio[m, i, j] = Pi[m, i, j]


@njit
def _commit_cov(m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, Pinv_given):
    """Factorize Pn into the outputs of node-run m (x from xn); P^{-1} from L^{-1} unless ``Pinv_given``
    (then Pio[m] was already written). Returns ok."""
    n = Pn.shape[0]
    if not chol(Pn, Lw):
        return False
    tri_inv(Lw, Liw)
    for i in range(n):
        xo[m, i] = xn[i]
        for j in range(n):
            Po[m, i, j] = Pn[i, j]
            Uo[m, i, j] = Lw[j, i]
            Lio[m, i, j] = Liw[i, j]
    if not Pinv_given:
        gram_t(Liw, Pio[m])
    return True


@njit
def predict_linear(x, P, U, Li, Pi, skip, A, drift, Q, Wm, Wc, s, c, diag,
                   xo, Po, Uo, Lio, Pio, F, Sf, code):
    """One CUKF prediction x^- = A x + d + sum_i Wm_i A dX_i, P^- = sum_i Wc_i dY_i dY_i^T + Q (dY the centred
    images), for M node-runs; d = drift (M, n) (B_d u, zeros without inputs). diag: F = g dX'^T L^{-1} and
    Sigma^f = P_f - g^2 dX'^T dX' (dX' = dY_+ - dY_-, g = 1/(2s)) into F, Sf (M, n, n)."""
    M, n = x.shape
    N = Wm.shape[0]
    D = np.empty((N, n))
    mu = np.empty(n)
    xn = np.empty(n)
    Pn = np.empty((n, n))
    Pf = np.empty((n, n))
    Lw = np.empty((n, n))
    Liw = np.empty((n, n))
    g = 0.5 / s
    for m in range(M):
        if skip[m]:
            _keep(m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 0
            continue
        # deviations' images: row c+i = s A L_i (L_i = row i of U), row c+n+i its negative
        if c == 1:
            for r in range(n):
                D[0, r] = 0.0
        for i in range(n):
            for r in range(n):
                v = 0.0
                for k in range(i, n):   # U[i, k] = L[k, i], zero below the diagonal
                    v += A[r, k] * U[m, i, k]
                D[c + i, r] = s * v
                D[c + n + i, r] = -(s * v)
        for r in range(n):
            v = 0.0
            for j in range(N):
                v += Wm[j] * D[j, r]
            mu[r] = v
        fin = True
        for r in range(n):
            v = drift[m, r]
            for k in range(n):
                v += A[r, k] * x[m, k]
            xn[r] = v + mu[r]
            if not math.isfinite(xn[r]):
                fin = False
        for j in range(N):
            for r in range(n):
                D[j, r] -= mu[r]
        for a in range(n):
            for b in range(a + 1):
                v = 0.0
                for j in range(N):
                    v += Wc[j] * D[j, a] * D[j, b]
                Pf[a, b] = v
                Pf[b, a] = v
        for a in range(n):
            for b in range(n):
                Pn[a, b] = Pf[a, b] + Q[a, b]
        if not fin:
            _keep(m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 1
            continue
        if diag:
            # dX'_i = D[c+i] - D[c+n+i]; F[r, q] = g sum_i dX'_i[r] Li[i, q]; Sf = Pf - g^2 dX'^T dX'
            for r in range(n):
                for q in range(n):
                    v = 0.0
                    for i in range(q, n):   # Li lower triangular
                        v += (D[c + i, r] - D[c + n + i, r]) * Li[m, i, q]
                    F[m, r, q] = g * v
            for a in range(n):
                for b in range(a + 1):
                    v = 0.0
                    for i in range(n):
                        v += (D[c + i, a] - D[c + n + i, a]) * (D[c + i, b] - D[c + n + i, b])
                    w = Pf[a, b] - g * g * v
                    Sf[m, a, b] = w
                    Sf[m, b, a] = w
        if _commit_cov(m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, False):
            code[m] = 0
        else:
            _keep(m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)
            code[m] = 2


@njit
def update_linear(x, P, U, Li, Pi, idx, L, C, R, y, skip, Wm, Wc, s, c, diag,
                  xo, Po, Uo, Lio, Pio, inno, S, nis, H, Sig, J, code):
    """One CUKF update with linear sensors y = C x + v of the nodes ``idx`` (Lg,) of a group of L nodes, in
    every run: node-run m = b L + idx[g]; C (Lg, p, n), R (Lg, p, p), y (B, Lg, p); skip (B, L). The state
    arrays are the whole group's (M = B L); the outputs of the other nodes must be filled by the caller (a
    copy of the inputs). Diagnostics (B, Lg, ...): innovation, S, nis, and with ``diag`` H, Sigma, J; the
    posterior information is P^{-1} + J where R + Sigma is positive definite (else from the new factor)."""
    Lg = idx.shape[0]
    B = y.shape[0]
    n = x.shape[1]
    p = C.shape[1]
    N = Wm.shape[0]
    Dz = np.empty((N, p))
    dZ = np.empty((n, p))
    mu = np.empty(p)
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
    for b in range(B):
        for gi in range(Lg):
            l = idx[gi]
            m = b * L + l
            code[b, gi] = 0
            if skip[b, l]:
                continue
            yfin = True
            for a in range(p):
                if not math.isfinite(y[b, gi, a]):
                    yfin = False
            if not yfin:
                code[b, gi] = 1
                continue
            # images of the deviations: row c+i = s C L_i
            if c == 1:
                for a in range(p):
                    Dz[0, a] = 0.0
            for i in range(n):
                for a in range(p):
                    v = 0.0
                    for k in range(i, n):
                        v += C[gi, a, k] * U[m, i, k]
                    Dz[c + i, a] = s * v
                    Dz[c + n + i, a] = -(s * v)
            for a in range(p):
                v = 0.0
                for j in range(N):
                    v += Wm[j] * Dz[j, a]
                mu[a] = v
            for a in range(p):
                v = 0.0
                for k in range(n):
                    v += C[gi, a, k] * x[m, k]
                e[a] = y[b, gi, a] - (v + mu[a])
            for j in range(N):
                for a in range(p):
                    Dz[j, a] -= mu[a]
            for a in range(p):
                for q in range(a + 1):
                    v = 0.0
                    for j in range(N):
                        v += Wc[j] * Dz[j, a] * Dz[j, q]
                    Sw[a, q] = v + R[gi, a, q]
                    Sw[q, a] = v + R[gi, q, a]
            for a in range(p):
                for q in range(p):
                    S[b, gi, a, q] = Sw[a, q]
                inno[b, gi, a] = e[a]
            for i in range(n):
                for a in range(p):
                    dZ[i, a] = Dz[c + i, a] - Dz[c + n + i, a]
            # Pxy = g L dZ (L[r, i] = U[i, r], zero for i > r)
            for r in range(n):
                for a in range(p):
                    v = 0.0
                    for i in range(r + 1):
                        v += U[m, i, r] * dZ[i, a]
                    Pxy[r, a] = g * v
            okS = chol(Sw, LS)
            tri_inv(LS, LSi)
            gram_t(LSi, Si)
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
                # H = g dZ^T L^{-1}; Sigma = S - R - g^2 dZ^T dZ; J = H^T (R + Sigma)^{-1} H
                for a in range(p):
                    for q in range(n):
                        v = 0.0
                        for i in range(q, n):
                            v += dZ[i, a] * Li[m, i, q]
                        Hw[a, q] = g * v
                        H[b, gi, a, q] = g * v
                for a in range(p):
                    for q in range(a + 1):
                        v = 0.0
                        for i in range(n):
                            v += dZ[i, a] * dZ[i, q]
                        hph = g * g * v
                        w1 = 0.5 * ((Sw[a, q] - R[gi, a, q] - hph) + (Sw[q, a] - R[gi, q, a] - hph))
                        Sig[b, gi, a, q] = w1
                        Sig[b, gi, q, a] = w1
                        w2 = 0.5 * ((Sw[a, q] - hph) + (Sw[q, a] - hph))
                        RS[a, q] = w2
                        RS[q, a] = w2
                okRS = chol(RS, LS)
                if okRS:
                    tri_inv(LS, LSi)
                    gram_t(LSi, RSi)
                else:
                    gauss_inv(RS, Wp, RSi)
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
            elif not _commit_cov(m, Pn, Lw, Liw, xo, xn, Po, Uo, Lio, Pio, pinv_given):
                code[b, gi] = 4
            if code[b, gi] != 0:
                _keep(m, x, P, U, Li, Pi, xo, Po, Uo, Lio, Pio)

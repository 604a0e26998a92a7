"""The comminuted UKF (CUKF) stages as pure, batched functions, with the paper's statistical linearization.

Shapes: x (B, n), P (B, n, n), sigma points (B, N, n), measurements (B, p). Sigma points come from the
Cholesky factor of the committed covariance (:class:`blocks.linalg.Factor`).

Prediction (Appendix A), :func:`predict_model`, in one of the two readings of the model's ``comminution``
(:mod:`blocks.models.comminution`): ``per_substep`` (the default) repeats m times "fresh sigma points, one
sub-step of Δ/m, recombine, P <- P_f^sigma + Q_s" (:func:`predict_substeps`); ``per_period`` carries the points
through all m sub-steps and adds Q once (:func:`predict`; m = 1 is this path in both readings).
Update: z_hat, P^yy (= S, R included), P^xy, K = P^xy S^{-1}, x^+ = x^- + K (y - z_hat), P^+ = P^- - K S K^T.

Deviations: where the model (or a sensor map) can propagate sigma-point deviations dX = +/- s L_i without
forming x + dX (linear maps: A dX), the spread is computed from those images alone and the mean separately
(x^- = phi(x) + sum_i W_i^m dY_i), so P does not lose digits to cancellation against a large |x|.

Statistical linearization (eqs. Fpseudo, Hpseudo, Jinc), for a symmetric rule with points x +/- s L_i and
off-centre weights w = 1/(2 s^2):
  P_{x_{n-1} x_n} = (1/(2s)) L dX, dX_i = phi(x + s L_i) - phi(x - s L_i)  (row i),
  F = P_{x_{n-1} x_n}^T P^{-1},  Sigma^f = P_f^sigma - F P F^T = P_f^sigma - (1/(2s))^2 dX^T dX,
  H = (P^xy)^T (P^-)^{-1},  Sigma = S - R - H P^- H^T,  J = H^T (R + Sigma)^{-1} H.
Per sub-step (``per_substep``), with F_k, Sigma_k those of sub-step k: F = F_m ... F_1 (the regression of x_n on
x_{n-1} through the chain, what eq. Fpseudo's cross-covariance is on a linear model) and
Sigma^f = sum_k (F_m ... F_{k+1}) Sigma_k (F_m ... F_{k+1})^T (positive semidefinite), so that
P^- = F P F^T + Q_eff + Sigma^f with Q_eff the sub-step noise carried through the chain (= Q on a linear model).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dcukf.blocks.linalg import Factor, cholesky, inv_from_cholesky, sym
from dcukf.blocks.sigma import SigmaRule

Map = Callable[[np.ndarray], np.ndarray]
#: (x (B, n), dX (B, N, n)) -> (phi(x) (B, n), phi(x + dX) - phi(x) (B, N, n)), computed without x + dX
DeviationMap = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _T(A: np.ndarray) -> np.ndarray:
    return A.swapaxes(-1, -2)


@dataclass
class Prediction:
    """Predicted x (B, n) and P (B, n, n); F (B, n, n) and Sigma_f (B, n, n) when diagnostics were asked."""

    x: np.ndarray
    P: np.ndarray
    F: np.ndarray | None = None
    Sigma_f: np.ndarray | None = None


#: the largest NIS computed as is; an NIS beyond (an innovation of ~1e150 standard deviations, from a plant
#: that blows up) would overflow float64 and is +inf, the value it saturates to (the divergence watch reports
#: such a run)
NIS_MAX = 1e300


def _nis(e: np.ndarray, Sinv: np.ndarray) -> np.ndarray:
    """(B,) NIS e^T S^-1 e (e (B, p), S^-1 (B, p, p)); +inf where it would exceed ``NIS_MAX`` (bounded by
    p max|e|^2 max|S^-1|, compared in logarithms, so nothing overflows)."""
    m = np.max(np.abs(e), axis=-1)
    s = np.max(np.abs(Sinv), axis=(-2, -1)) * e.shape[-1]
    tiny = np.finfo(np.float64).tiny
    big = 2.0 * np.log(np.maximum(m, tiny)) + np.log(np.maximum(s, tiny)) > np.log(NIS_MAX)
    e = np.where(big[:, None], 0.0, e)
    if e.shape[-1] == 1:
        nis = e[:, 0] * Sinv[:, 0, 0] * e[:, 0]
    else:
        nis = np.matmul(e[:, None, :], np.matmul(Sinv, e[..., None]))[:, 0, 0]
    return np.where(big, np.inf, nis)


def _centred(
    propagate: Map, deviations: DeviationMap | None, rule: SigmaRule, x: np.ndarray, L: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(mean (B, n), deviations of the images from it (B, N, n), a fresh array) of the sigma points of
    (x, L) through a map: from the images of x + dX (``propagate``), or, given ``deviations``, from phi(x)
    and the images of the deviations alone (mean phi(x) + sum_i W_i^m dY_i; no cancellation against x)."""
    lay = rule.layout(x.shape[-1])
    if deviations is None:
        D = propagate(rule.points(x, L))  # a fresh array (ProcessModel.propagate): made the deviations in place
        if not D.flags.writeable:
            D = D.copy()
        xp = np.matmul(lay.Wm, D)
        D -= xp[:, None, :]
        return xp, D
    x0, D = deviations(x, rule.deviations(L))
    D = np.array(D, dtype=np.float64)  # own copy: centred in place
    mu = np.matmul(lay.Wm, D)
    D -= mu[:, None, :]
    return x0 + mu, D


def predict(
    propagate: Map,
    Q: np.ndarray,
    rule: SigmaRule,
    x: np.ndarray,
    fac: Factor,
    diagnostics: bool = True,
    deviations: DeviationMap | None = None,
) -> Prediction:
    """One CUKF prediction through one map (a base period, or one sub-step in :func:`predict_substeps`).

    propagate: sigma points (B, N, n) -> propagated points (B, N, n); Q: (n, n) added noise;
    x: (B, n) with ``fac`` its covariance factor; deviations: the map's deviation form (exact for linear
    maps), used instead of ``propagate`` when given.
    """
    lay = rule.layout(x.shape[-1])
    xp, D = _centred(propagate, deviations, rule, x, fac.L)
    Pf = sym(np.matmul(_T(D) * lay.Wc, D))
    P = Pf + Q
    if not diagnostics:
        return Prediction(xp, P)
    n, c = lay.n, lay.c
    dX = D[:, c : c + n] - D[:, c + n : c + 2 * n]  # = phi(x + s L_i) - phi(x - s L_i): the mean cancels
    g = 0.5 / lay.s
    # F = P_{x_{n-1} x_{n|n-1}}^T P^{-1} with P_{x_{n-1} x_{n|n-1}} = g L dX where P^{-1} is known and L^{-1}
    # is not, else the same as g dX^T L^{-1}; decided per matrix (each one's numbers depend on its own state)
    use_p = fac.has_Pinv & ~fac.has_Linv
    if use_p.all():
        F = np.matmul(_T(g * np.matmul(fac.L, dX)), fac.Pinv)
    elif not use_p.any():
        F = g * np.matmul(_T(dX), fac.Linv)
    else:
        i1, i2 = np.flatnonzero(use_p), np.flatnonzero(~use_p)
        sub1, sub2 = fac.take(i1), fac.take(i2)
        F = np.empty(dX.shape[:1] + (n, n))
        F[i1] = np.matmul(_T(g * np.matmul(sub1.L, dX[i1])), sub1.Pinv)
        F[i2] = g * np.matmul(_T(dX[i2]), sub2.Linv)
    Sigma_f = sym(Pf - (g * g) * np.matmul(_T(dX), dX))
    return Prediction(xp, P, F, Sigma_f)


def predict_substeps(
    step: Map,
    Q_s: np.ndarray,
    m: int,
    rule: SigmaRule,
    x: np.ndarray,
    fac: Factor,
    diagnostics: bool = True,
    deviations: DeviationMap | None = None,
    starts: list | None = None,
) -> Prediction:
    """One CUKF prediction over a base period in the ``per_substep`` reading (Appendix A): m times, sigma
    points from the current (x, P), one sub-step ``step`` (points (B, N, n) -> (B, N, n)), recombine,
    P <- P_f^sigma + Q_s (Q_s (n, n) the sub-step noise). Between sub-steps P is factorized; a run whose
    intermediate P is not positive definite (or x not finite) gets a NaN P^-, so committing it fails.
    F, Sigma_f (diagnostics) over the whole period as in the module docstring. ``starts``, when given, gets
    the covariance (B, n, n) each of the m sub-steps started from appended (a caller tracking a side block)."""
    if starts is not None:
        starts.append(fac.P)
    pr = predict(step, Q_s, rule, x, fac, diagnostics, deviations)
    F, Sig = pr.F, pr.Sigma_f
    bad = None
    for _ in range(1, m):
        if starts is not None:
            starts.append(pr.P)
        L, ok = cholesky(pr.P)
        ok &= np.isfinite(pr.x).all(axis=-1)
        bad = ~ok if bad is None else bad | ~ok
        pr = predict(step, Q_s, rule, pr.x, Factor(pr.P, L), diagnostics, deviations)
        if diagnostics:
            F = np.matmul(pr.F, F)
            Sig = sym(np.matmul(np.matmul(pr.F, Sig), _T(pr.F))) + pr.Sigma_f
    P = pr.P
    if bad is not None and bad.any():
        P = P.copy()
        P[bad] = np.nan
    return Prediction(pr.x, P, F, Sig)


def predict_model(
    model, u: np.ndarray | None, rule: SigmaRule, x: np.ndarray, fac: Factor, diagnostics: bool = True
) -> Prediction:
    """The CUKF prediction over one base period with a process model (``blocks.models.ProcessModel``): its
    ``comminution`` reading (``per_period`` or m = 1: :func:`predict` with ``propagate`` and Q;
    ``per_substep``: :func:`predict_substeps` with ``step`` and ``Q_substep``), propagating deviations
    where the model offers them (``deviations``). u: known inputs broadcastable to (B, 1, n_u), or None."""
    dev = bool(getattr(model, "deviations", False))
    m = int(getattr(model, "m", 1))
    if m == 1 or getattr(model, "comminution", "per_period") == "per_period":
        return predict(
            lambda X: model.propagate(X, u),
            model.Q,
            rule,
            x,
            fac,
            diagnostics,
            (lambda x0, dX: model.propagate_deviations(x0, dX, u)) if dev else None,
        )
    return predict_substeps(
        lambda X: model.step(X, u),
        model.Q_substep,
        m,
        rule,
        x,
        fac,
        diagnostics,
        (lambda x0, dX: model.step_deviations(x0, dX, u)) if dev else None,
    )


@dataclass
class Correction:
    """Result of one CUKF measurement update.

    x (B, n), P (B, n, n) posterior; zhat (B, p) predicted measurement; innovation (B, p) = y - zhat;
    S (B, p, p) innovation covariance P^yy; nis (B,); Pxy (B, n, p); ok (B,) False where S is not positive
    definite (the update is invalid for that run). H (B, p, n), Sigma (B, p, p), J (B, n, n) when diagnostics
    were asked, and then also Pinv = (P^-)^{-1} + J = (P^+)^{-1} (eq. Jinc), valid in the runs where
    ``Pinv_ok`` (B,) (R + Sigma positive definite; None when it is in no run).
    """

    x: np.ndarray
    P: np.ndarray
    zhat: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    nis: np.ndarray
    Pxy: np.ndarray
    ok: np.ndarray
    H: np.ndarray | None = None
    Sigma: np.ndarray | None = None
    J: np.ndarray | None = None
    Pinv: np.ndarray | None = None
    Pinv_ok: np.ndarray | None = None


def _spd_inverse(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of symmetric A (B, p, p): Cholesky where positive definite, LU for the other runs; and the
    positive-definite mask (B,)."""
    L, ok = cholesky(A)
    Ai = inv_from_cholesky(L)
    if not ok.all():
        bad = ~ok
        with np.errstate(all="ignore"):
            try:
                Ai[bad] = sym(np.linalg.inv(A[bad]))
            except np.linalg.LinAlgError:
                Ai[bad] = np.nan  # exactly singular R + Sigma: the diagnostic J is undefined for those runs
    return Ai, ok


def update(
    h: Map, R: np.ndarray, rule: SigmaRule, x: np.ndarray, fac: Factor, y: np.ndarray, diagnostics: bool = True
) -> Correction:
    """One CUKF measurement update with fresh sigma points from the predicted (x, fac).

    h: points (B, N, n) -> (B, N, p) (with a ``deviations`` attribute, a :data:`DeviationMap`, the sensor
    map's deviation form is used: exact for linear sensors whatever |x|); R: (p, p); y: (B, p).
    """
    lay = rule.layout(x.shape[-1])
    z, Dz = _centred(lambda X: np.array(h(X), dtype=np.float64), getattr(h, "deviations", None), rule, x, fac.L)
    S = sym(np.matmul(_T(Dz) * lay.Wc, Dz)) + R
    n, c = lay.n, lay.c
    dZ = Dz[:, c : c + n] - Dz[:, c + n : c + 2 * n]  # (B, n, p); the mean cancels
    g = 0.5 / lay.s
    Pxy = g * np.matmul(fac.L, dZ)
    LS, ok = cholesky(S)
    Sinv = inv_from_cholesky(LS)
    e = y - z
    scalar = S.shape[-1] == 1  # one output: products over a unit inner dimension as plain products
    if scalar:
        K = Pxy * Sinv
        xn = x + K[..., 0] * e
        Pn = sym(fac.P - K * _T(Pxy))
    else:
        K = np.matmul(Pxy, Sinv)
        xn = x + np.matmul(K, e[..., None])[..., 0]
        Pn = sym(fac.P - np.matmul(K, _T(Pxy)))
    nis = _nis(e, Sinv)
    out = Correction(xn, Pn, z, e, S, nis, Pxy, ok)
    if diagnostics:
        H = g * np.matmul(_T(dZ), fac.Linv)  # (P^xy)^T P^{-1} = g dZ^T L^T L^{-T} L^{-1}
        HPH = (g * g) * np.matmul(_T(dZ), dZ)
        out.H = H
        out.Sigma = sym(S - R - HPH)
        RSi, ok_rs = _spd_inverse(sym(S - HPH))
        out.J = sym(_T(H) * (RSi * H) if scalar else np.matmul(_T(H), np.matmul(RSi, H)))
        out.Pinv_ok = ok_rs
        if ok_rs.any():  # eq. Jinc: the posterior information, without inverting P^+ again (where R + Sigma > 0)
            out.Pinv = fac.Pinv + out.J
    return out

"""Run metrics of the ``subspace`` estimator (Algorithm 2) on each node's own observable coordinates.

For node l with the orthonormal observable basis U_l (n, r_l) of its decomposition (the filter's own, rebuilt
here from the scenario exactly as the filter builds it: one group for one run, its ``decompositions``), the
observable-subspace error is z_ob = U_l^T (x̂_l - x) (the paper's z̃^ob of Corollary alg2err; no quotient
projection: every unobservable direction is in W_l) and the reduced covariance P^ob_l = U_l^T P_l U_l (exact:
the filter's P is U P_ob U^T + W P_uu W^T with U^T W = 0). Per run, each an (L,) array in node order:

- ``ob_rank``: r_l;
- ``ob_rmse``: sqrt(mean over the steady ticks t > steady_after of ||z_ob||^2) [state units; rad and rad/s on
  the power grid];
- ``ob_peak``: max over t > steady_after of ||z_ob||_2 (inf when non-finite): the injection test compares it
  with ``metrics.diverge_threshold``;
- ``ob_lam``: max over every tick of lambda_max(P^ob_l) (NaN when P is not finite);
- ``ob_lam_min``: min over every tick of lambda_min(P^ob_l): p̲_2 = 1 / ob_lam and p̄_2 = 1 / ob_lam_min are the
  bounds of Proposition alg2 (underline p_2 I <= (P^ob)^-1 <= bar p_2 I) realized in the run, kappa_2 their ratio;
- ``ob_rho``: the effective per-tick contraction of the reduced filter's noise-free error over the steady window
  in its own metric V = z^T (P^ob)^-1 z (an estimate of rho_loc^(2) of Corollary alg2err, ``window_contraction``),
  from the logged P^ob and the linearized reduced model (U^T F U, U^T Q U at the decomposition's x_lin).

Only estimators of kind ``subspace``; the others get none of these (the metrics return None).
"""

from __future__ import annotations

import numpy as np

from dcukf.cosim.campaign.reductions import EstimatorBatch, run_metric

_BASES: dict[tuple[str, str], tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]] = {}


def _offline(scenario, name: str) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    key = (scenario.hash, name)
    if key not in _BASES:
        from dcukf.cosim.run.assembly import assemble

        setup = assemble(scenario)
        try:
            est = next(e for e in setup.estimators if e.name == name)
            group = est.build(1)
            Us = [d.U for d in group.decompositions]
            Q = np.asarray(setup.model.Q, dtype=np.float64)
            _BASES[key] = (Us, [U.T @ F @ U for U, F in zip(Us, group.linearizations)], [U.T @ Q @ U for U in Us])
        finally:
            setup.close()
    return _BASES[key]


def observable_bases(scenario, name: str) -> list[np.ndarray]:
    """U_l (n, r_l) of every node of the ``subspace`` estimator ``name`` of ``scenario``, in node order: the
    decompositions of the filter itself (built for one run). Cached per scenario hash and estimator."""
    return _offline(scenario, name)[0]


def window_contraction(P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Effective per-tick contraction of the noise-free error of a reduced Kalman filter over a run's window,
    in its own metric V = zᵀ P⁻¹ z: P (B, T, r, r) the posterior covariances at ticks 0..T-1 of the window, F
    (r, r) and Q (r, r) the reduced model. With P⁻_n = F P_{n-1} Fᵀ + Q the update map is P_n (P⁻_n)⁻¹ (= I - K H
    for a Kalman update), the error map over the window Φ = ∏_n P_n (P⁻_n)⁻¹ F, and V_T <= ρ^(T-1) V_0 with
    ρ = ||L_{T-1}⁻¹ Φ L_0||₂^(2/(T-1)) (L the Cholesky factors): returns ρ (B,) (NaN where a P is not
    positive definite). Exact algebra on a linear model; with a linearization of a nonlinear one, an estimate."""
    B, T, r, _ = P.shape
    out = np.full(B, np.nan)
    if T < 2 or r == 0:
        return out
    for b in range(B):
        try:
            Phi = np.eye(r)
            for n in range(1, T):
                Pm = F @ P[b, n - 1] @ F.T + Q
                Phi = (P[b, n] @ np.linalg.solve(Pm, F)) @ Phi
            L0, L1 = np.linalg.cholesky(P[b, 0]), np.linalg.cholesky(P[b, T - 1])
            S = np.linalg.solve(L1, Phi @ L0)
            out[b] = np.linalg.norm(S, 2) ** (2.0 / (T - 1))
        except np.linalg.LinAlgError:
            pass
    return out


def _kind_of(scenario, name: str) -> str | None:
    return next((e.kind for e in scenario.estimators if e.name == name), None)


def _kind(b: EstimatorBatch) -> str | None:
    return _kind_of(b.scenario, b.name)


def _ob(b: EstimatorBatch) -> dict[str, np.ndarray] | None:
    if _kind(b) != "subspace":
        return None
    cached = getattr(b, "_ob_metrics", None)
    if cached is not None:
        return cached
    Us, F_oo, Q_ob = _offline(b.scenario, b.name)
    st = b.store
    err = st["x"] - b.ctx.result.x_true[:, :, None, :]  # (B, T, L, n)
    B, T, L, _ = err.shape
    after = b.scenario.metrics.steady_after
    out = {
        "ob_rank": np.tile(np.array([U.shape[1] for U in Us], dtype=np.int64), (B, 1)),
        "ob_rmse": np.full((B, L), np.nan),
        "ob_peak": np.full((B, L), np.inf),
        "ob_lam": np.full((B, L), np.nan),
        "ob_lam_min": np.full((B, L), np.nan),
        "ob_rho": np.full((B, L), np.nan),
    }
    for l, U in enumerate(Us):
        z = err[:, :, l] @ U  # (B, T, r)
        sq = np.sum(z * z, axis=-1)  # (B, T)
        steady = sq[:, after + 1 :] if after + 1 < T else sq[:, -1:]
        with np.errstate(invalid="ignore", over="ignore"):
            out["ob_rmse"][:, l] = np.sqrt(steady.mean(axis=1))
            peak = np.sqrt(steady.max(axis=1))
        out["ob_peak"][:, l] = np.where(np.isfinite(peak), peak, np.inf)
        P = st["P"][:, :, l]  # (B, T, n, n)
        finite = np.isfinite(P).all(axis=(1, 2, 3))
        if U.shape[1] and finite.any():
            Pob = np.swapaxes(U, 0, 1) @ P[finite] @ U
            ev = np.linalg.eigvalsh(0.5 * (Pob + np.swapaxes(Pob, -1, -2)))
            out["ob_lam"][finite, l] = ev[..., -1].max(axis=1)
            out["ob_lam_min"][finite, l] = ev[..., 0].min(axis=1)
            first = min(after + 1, T - 1)
            out["ob_rho"][finite, l] = window_contraction(Pob[:, first:], F_oo[l], Q_ob[l])
    b._ob_metrics = out
    return out


def _metric(key: str):
    def f(b: EstimatorBatch):
        v = _ob(b)
        return None if v is None else v[key]

    return f


for _key, _doc in (
    ("ob_rank", "(L,) local observable rank r_l of each node (subspace only)"),
    ("ob_rmse", "(L,) steady-state RMSE of the observable-subspace error U_l^T (x̂_l - x) (subspace only)"),
    ("ob_peak", "(L,) max over t > steady_after of ||U_l^T (x̂_l - x)|| (subspace only)"),
    ("ob_lam", "(L,) max over the ticks of λmax(U_l^T P_l U_l) (subspace only)"),
    ("ob_lam_min", "(L,) min over the ticks of λmin(U_l^T P_l U_l) (subspace only)"),
    (
        "ob_rho",
        "(L,) effective per-tick contraction of the reduced filter's noise-free error over "
        "the steady window, in the metric of P^ob (subspace only)",
    ),
):
    run_metric(_key, _doc, states=lambda sc, name: _kind_of(sc, name) == "subspace")(_metric(_key))

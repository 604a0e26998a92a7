"""Estimation accuracy (the paper's section 7 "Numerical Studies"), as pure numpy functions without I/O:
the network-average RMSE, divergence, the steady-state RMSE, and errors and covariances projected onto the
quotient (``dcukf.quotient.projector``).

Array conventions (all float64):

- ``err``: estimation errors x̂ - x of R Monte Carlo runs, T base ticks and L nodes, shape (R, T, L, n), in the
  state's units. Tick t = 0 is the first tick (prior updated and fused, no prediction); "step t" in the paper
  is tick index t here, so "t > 20" means tick indices 21, 22, ...
- ``P``: covariances, (R, T, L, n, n) or (T, L, n, n).
- Gramian inputs are per node along time: ``F``, ``J`` of shape (..., T, n, n) (time on axis -3; use

Reductions over runs are vectorized. Bad input raises ``ValueError`` naming the argument, what was wrong and
what is valid.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dcukf.cosim.campaign.arrays import as_array, check_square


# ------------------------------------------------------------------------------------------- RMSE family
def network_rmse(err: np.ndarray) -> np.ndarray:
    """The paper's network-average RMSE per run and tick.

    err (R, T, L, n) -> (R, T): sqrt( (1/L) * sum_l |e_{r,t,l}|^2 ), |.| the Euclidean norm over the n state
    components (so the squared error *norm* is averaged over nodes, not over components). Any leading axes
    are allowed: (..., L, n) -> (...). Units: those of the state. Non-finite errors give non-finite values.
    """
    e = as_array("err", err, 2)
    return np.sqrt(np.mean(np.sum(e * e, axis=-1), axis=-1))


def member_rmse(err: np.ndarray, present: np.ndarray) -> np.ndarray:
    """``network_rmse`` over the nodes that are members at each tick (time-varying membership).

    err (R, T, L, n), present (T, L) bool -> (R, T): sqrt( (1/L_t) * sum_{l present at t} |e_{r,t,l}|^2 ),
    L_t the number of members at t (NaN at a tick without members). Absent nodes' errors are ignored."""
    e = as_array("err", err, 4)
    pres = np.asarray(present, dtype=bool)
    sq = np.where(pres[None, :, :], np.sum(e * e, axis=-1), 0.0)
    count = pres.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.sum(sq, axis=-1) / np.where(count > 0, count, np.nan))


def divergence(err: np.ndarray, after: int = 20, threshold: float = 1e3) -> np.ndarray:
    """Which runs diverge, err (R, T, L, n) -> (R,) bool.

    Run r diverges if, for any node l, the error norm |e_{r,t,l}| exceeds ``threshold`` at a tick t > ``after``,
    or if any error entry of the run is non-finite (NaN or inf) at any tick. Exceeding the threshold only at
    ticks t <= ``after`` is a transient and does not count. For plants with an invisible subspace pass the
    projected errors (``project_errors``).
    """
    e = as_array("err", err, 4)
    if after < 0:
        raise ValueError(f"after: must be a tick index >= 0, got {after}")
    if not threshold > 0:
        raise ValueError(f"threshold: must be > 0, got {threshold}")
    nonfinite = ~np.all(np.isfinite(e), axis=(1, 2, 3))
    with np.errstate(invalid="ignore", over="ignore"):
        norms = np.linalg.norm(np.where(np.isfinite(e), e, 0.0), axis=-1)  # (R, T, L)
    late = norms[:, after + 1 :, :]
    large = np.any(late > threshold, axis=(1, 2)) if late.size else np.zeros(e.shape[0], dtype=bool)
    return nonfinite | large


def rmse_over_time(err: np.ndarray, diverged: np.ndarray) -> np.ndarray:
    """Network-average RMSE over converged runs per tick, err (R, T, L, n), diverged (R,) bool -> (T,).

    Value at tick t: sqrt( mean over converged runs r of network_rmse(err)[r, t]^2 )
    = sqrt( (1/(R_c L)) * sum_{r converged} sum_l |e_{r,t,l}|^2 ). All NaN when every run diverged.
    """
    e = as_array("err", err, 4)
    d = np.asarray(diverged, dtype=bool)
    if d.shape != (e.shape[0],):
        raise ValueError(f"diverged: expected shape ({e.shape[0]},) (one flag per run), got {d.shape}")
    if np.all(d):
        return np.full(e.shape[1], np.nan)
    ms = network_rmse(e[~d]) ** 2  # (R_c, T)
    return np.sqrt(np.mean(ms, axis=0))


class SteadyState(NamedTuple):
    """Steady-state RMSE over converged runs (NaN when all diverge) and the divergence count."""

    value: float
    n_diverged: int
    n_runs: int


def steady_state_rmse(err: np.ndarray, after: int = 20, threshold: float = 1e3) -> SteadyState:
    """The paper's reported figure: steady-state network-average RMSE over ticks t > ``after``.

    err (R, T, L, n). Runs are classified by ``divergence(err, after, threshold)``; over the R_c converged runs
    and the ticks t > after (T_s of them),
        value = sqrt( (1/(R_c T_s L)) * sum_r sum_{t>after} sum_l |e_{r,t,l}|^2 ),
    i.e. the root of the pooled mean squared network error (equivalently the RMS over t > after of
    ``rmse_over_time``). Returns (value, n_diverged, n_runs); value is NaN when every run diverged.
    """
    e = as_array("err", err, 4)
    if e.shape[1] <= after + 1:
        raise ValueError(f"err: needs more than after + 1 = {after + 1} ticks for a steady state, got T = {e.shape[1]}")
    d = divergence(e, after, threshold)
    n_div, n_runs = int(np.sum(d)), int(e.shape[0])
    if n_div == n_runs:
        return SteadyState(float("nan"), n_div, n_runs)
    ms = network_rmse(e[~d][:, after + 1 :]) ** 2  # (R_c, T_s)
    return SteadyState(float(np.sqrt(np.mean(ms))), n_div, n_runs)


# --------------------------------------------------------------------------------------- quotient metrics
def project_errors(err: np.ndarray, Pi: np.ndarray) -> np.ndarray:
    """Quotient errors Π e, err (..., n), Π (n, n) -> (..., n)."""
    e = as_array("err", err, 1)
    Pi = np.asarray(Pi, dtype=np.float64)
    if Pi.shape != (e.shape[-1], e.shape[-1]):
        raise ValueError(f"Pi: expected shape {(e.shape[-1],) * 2} to match err (..., {e.shape[-1]}), got {Pi.shape}")
    return e @ Pi.T


def project_covariances(P: np.ndarray, Pi: np.ndarray) -> np.ndarray:
    """Quotient covariances Π P Π, P (..., n, n), Π (n, n) -> (..., n, n), symmetrized by construction."""
    Pa = as_array("P", P, 2)
    check_square("P", Pa)
    Pi = np.asarray(Pi, dtype=np.float64)
    if Pi.shape != Pa.shape[-2:]:
        raise ValueError(f"Pi: expected shape {Pa.shape[-2:]} to match P, got {Pi.shape}")
    M = Pi @ Pa @ Pi
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def max_projected_eigenvalue(P: np.ndarray, Pi: np.ndarray) -> np.ndarray:
    """max over nodes of λmax(Π P_l Π) per tick.

    P (R, T, L, n, n) -> (R, T), or (T, L, n, n) -> (T,) (in general the node axis is axis -3 and is reduced).
    Entries whose P (at any node of that tick) is non-finite are NaN, so a divergent run shows as NaN.
    """
    Pa = as_array("P", P, 3)
    check_square("P", Pa)
    M = project_covariances(Pa, Pi)
    finite = np.all(np.isfinite(M), axis=(-1, -2))
    lam = np.full(M.shape[:-2], np.nan)
    if np.any(finite):
        lam[finite] = np.linalg.eigvalsh(M[finite])[..., -1]
    return np.max(lam, axis=-1)

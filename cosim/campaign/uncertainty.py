"""Monte Carlo uncertainty: bootstrap resamples over runs, BCa intervals of a statistic, pooled statistics
over the converged runs, and the exact binomial interval of a count."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.stats


# ------------------------------------------------------------------------------------ Monte Carlo intervals
class Interval(NamedTuple):
    """A statistic over Monte Carlo runs with its bootstrap interval: ``estimate`` on the runs themselves,
    ``lower``/``upper`` the ends of the ``confidence`` interval (NaN when it does not exist), ``method``
    ("BCa", or "percentile" where the BCa correction is undefined), ``resamples`` the number used."""

    estimate: float
    lower: float
    upper: float
    method: str
    resamples: int
    confidence: float = 0.95

    def contains(self, x: float) -> bool:
        """``lower <= x <= upper`` (False when the interval does not exist)."""
        return bool(self.lower <= x <= self.upper)


def bootstrap_indices(
    n_runs: int, resamples: int = 2000, seed: int | Sequence[int] | np.random.SeedSequence = 0
) -> np.ndarray:
    """(resamples, n_runs) run indices drawn uniformly with replacement from ``np.random.default_rng(seed)``
    (``seed``: a ``SeedSequence``, or an int / entropy list for one). One matrix serves every statistic of a campaign, so
    two estimators' statistics are resampled jointly (paired: the same runs, hence the same noise)."""
    if int(n_runs) != n_runs or n_runs < 1:
        raise ValueError(f"n_runs: must be an integer >= 1, got {n_runs}")
    if int(resamples) != resamples or resamples < 10:
        raise ValueError(f"resamples: must be an integer >= 10, got {resamples}")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.default_rng(ss).integers(0, int(n_runs), size=(int(resamples), int(n_runs)))


def leave_one_out(n_runs: int) -> np.ndarray:
    """(n_runs, n_runs - 1) indices: row i holds every run but run i (the jackknife of the BCa correction)."""
    if n_runs < 2:
        raise ValueError(f"n_runs: a jackknife needs at least 2 runs, got {n_runs}")
    full = np.broadcast_to(np.arange(n_runs), (n_runs, n_runs))
    return full[~np.eye(n_runs, dtype=bool)].reshape(n_runs, n_runs - 1)


def bootstrap_interval(statistic, n_runs: int, indices: np.ndarray, confidence: float = 0.95) -> Interval:
    """Bias-corrected and accelerated (BCa, Efron 1987) bootstrap interval of a statistic over runs.

    ``statistic(idx)``: idx (K, m) run indices -> (K,) values (vectorized over resamples; may be NaN, e.g. a
    resample without a converged run). ``indices`` (B, n_runs) from ``bootstrap_indices``. The estimate is the
    statistic on all runs; the interval ends are the quantiles alpha_1, alpha_2 of the finite replicates with
    alpha_{1,2} = Φ(z0 + (z0 + z)/(1 - a (z0 + z))), z = Φ⁻¹((1 ∓ c)/2), z0 = Φ⁻¹(share of replicates below the
    estimate) and a the jackknife acceleration. Where z0 is infinite (every replicate on one side) the plain
    percentile interval is returned (``method`` says which). NaN ends when the estimate is NaN, fewer than
    2 runs, or fewer than half of the replicates are finite.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: must lie in (0, 1), got {confidence}")
    idx = np.asarray(indices)
    if idx.ndim != 2 or idx.shape[1] != n_runs:
        raise ValueError(f"indices: expected (B, {n_runs}) run indices, got shape {idx.shape}")
    theta = float(np.asarray(statistic(np.arange(n_runs)[None, :]), dtype=np.float64)[0])
    nan = float("nan")
    if n_runs < 2 or not math.isfinite(theta):
        return Interval(theta, nan, nan, "BCa", idx.shape[0], confidence)
    boot = np.asarray(statistic(idx), dtype=np.float64)
    boot = boot[np.isfinite(boot)]
    if boot.size < idx.shape[0] / 2:
        return Interval(theta, nan, nan, "BCa", idx.shape[0], confidence)
    lo_q, hi_q = 0.5 * (1.0 - confidence), 0.5 * (1.0 + confidence)
    share = float(np.mean(boot < theta))
    jack = np.asarray(statistic(leave_one_out(n_runs)), dtype=np.float64)
    if 0.0 < share < 1.0 and np.all(np.isfinite(jack)):
        z0 = scipy.stats.norm.ppf(share)
        d = jack.mean() - jack
        den = 6.0 * np.sum(d * d) ** 1.5
        a = float(np.sum(d**3) / den) if den > 0 else 0.0
        z = scipy.stats.norm.ppf([lo_q, hi_q])
        q = scipy.stats.norm.cdf(z0 + (z0 + z) / (1.0 - a * (z0 + z)))
        method = "BCa"
    else:
        q, method = np.array([lo_q, hi_q]), "percentile"
    lo, hi = np.quantile(boot, q)
    return Interval(theta, float(lo), float(hi), method, idx.shape[0], confidence)


def pooled_rmse(mse: np.ndarray, converged: np.ndarray):
    """The statistic ``idx -> sqrt(sum of mse over the converged runs of idx / their number)`` (NaN without a
    converged run): the steady-state RMSE over converged runs, from each run's mean squared network error over
    the window ``mse`` (R,) (every run has the same number of window ticks) and ``converged`` (R,) bool."""
    m = np.where(np.asarray(converged, dtype=bool), np.asarray(mse, dtype=np.float64), 0.0)
    c = np.asarray(converged, dtype=np.float64)

    def stat(idx: np.ndarray) -> np.ndarray:
        k = c[idx].sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(m[idx].sum(axis=-1) / k)

    return stat


def pooled_mean(values: np.ndarray, used: np.ndarray):
    """The statistic ``idx -> mean of values over the used runs of idx`` (NaN without one); values (R,)."""
    v = np.where(np.asarray(used, dtype=bool), np.asarray(values, dtype=np.float64), 0.0)
    c = np.asarray(used, dtype=np.float64)

    def stat(idx: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return v[idx].sum(axis=-1) / c[idx].sum(axis=-1)

    return stat


def binomial_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a proportion: k divergent runs of n (``scipy.stats.binomtest``)."""
    if not (0 <= k <= n and n >= 1):
        raise ValueError(f"k, n: need 0 <= k <= n and n >= 1, got k = {k}, n = {n}")
    ci = scipy.stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)

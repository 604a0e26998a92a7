"""Filter consistency: NEES and NIS, and the chi-square band of a run-averaged NEES."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.stats

from dcukf.cosim.campaign.arrays import as_array, check_square, first_index


# ------------------------------------------------------------------------------------------ consistency
def _mahalanobis(name_v: str, v: np.ndarray, name_S: str, S: np.ndarray) -> np.ndarray:
    va = as_array(name_v, v, 1)
    Sa = as_array(name_S, S, 2)
    check_square(name_S, Sa)
    if Sa.shape[:-1] != va.shape:
        raise ValueError(f"{name_v} {va.shape} and {name_S} {Sa.shape}: expected (..., m) and (..., m, m)")
    bad = ~(np.all(np.isfinite(va), axis=-1) & np.all(np.isfinite(Sa), axis=(-1, -2)))
    if np.any(bad):
        raise ValueError(
            f"{name_v}/{name_S}: non-finite values at index {first_index(bad)}; "
            "leave divergent runs out before computing consistency"
        )
    Sa = 0.5 * (Sa + np.swapaxes(Sa, -1, -2))
    try:
        Lc = np.linalg.cholesky(Sa)
    except np.linalg.LinAlgError:
        lam = np.linalg.eigvalsh(Sa)[..., 0]
        raise ValueError(
            f"{name_S}: not positive definite at index {first_index(lam <= 0.0)} (smallest eigenvalue {lam.min():.3g})"
        ) from None
    z = np.linalg.solve(Lc, va[..., None])[..., 0]  # batched LAPACK; L is triangular, so this is L^-1 e
    return np.sum(z * z, axis=-1)


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Normalized estimation error squared eᵀ P⁻¹ e, err (..., n), P (..., n, n) -> (...) (dimensionless).

    Computed with the Cholesky factor P = L Lᵀ: |L⁻¹ e|² by a batched solve with L. Raises if P is not positive
    definite or any value is non-finite (leave divergent runs out first).
    """
    return _mahalanobis("err", err, "P", P)


def nis(innov: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Normalized innovation squared νᵀ S⁻¹ ν, innov (..., p), S (..., p, p) innovation covariance -> (...)."""
    return _mahalanobis("innov", innov, "S", S)


class ConsistencyBand(NamedTuple):
    """Run-averaged NEES/NIS and its two-sided chi-square acceptance interval."""

    mean: np.ndarray
    lower: float
    upper: float
    runs: int
    dof: int


def average_nees(values: np.ndarray, dof: int, confidence: float = 0.95) -> ConsistencyBand:
    """Average NEES (or NIS) over R runs with its two-sided chi-square interval.

    values (R, ...): NEES (``nees``) or NIS (``nis``) per run, e.g. (R, T) for one node. ``dof``: the state
    dimension n for NEES (the measurement dimension p for NIS). For a consistent filter R * mean is
    chi-square with R * dof degrees of freedom, so the mean lies in
        [chi2.ppf((1-c)/2, R dof) / R,  chi2.ppf((1+c)/2, R dof) / R]
    with probability c = ``confidence`` (0.95: the 95% interval). Returns (mean (...), lower, upper, R, dof).
    """
    v = as_array("values", values, 1)
    if int(dof) != dof or dof < 1:
        raise ValueError(f"dof: must be an integer >= 1 (n for NEES, p for NIS), got {dof}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: must lie in (0, 1), got {confidence}")
    R = v.shape[0]
    if R < 1:
        raise ValueError("values: needs at least one run")
    lo, hi = mean_band(dof, R, confidence)
    return ConsistencyBand(np.mean(v, axis=0), lo, hi, int(R), int(dof))


def mean_band(dof: int, samples: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square interval of a mean of ``samples`` independent NEES (or NIS) values of ``dof``
    degrees of freedom each: [chi2.ppf((1-c)/2, k) / samples, chi2.ppf((1+c)/2, k) / samples], k = samples *
    dof. The band of a per-tick run average is samples = R; of a grand mean over R runs, T ticks and N nodes
    samples = R T N (independence across ticks and nodes assumed: the narrowest band a consistent filter's
    mean can be held to)."""
    if int(dof) != dof or dof < 1:
        raise ValueError(f"dof: must be an integer >= 1 (n for NEES, p for NIS), got {dof}")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples: must be an integer >= 1, got {samples}")
    k = int(samples) * int(dof)
    return (
        float(scipy.stats.chi2.ppf(0.5 * (1.0 - confidence), k)) / samples,
        float(scipy.stats.chi2.ppf(0.5 * (1.0 + confidence), k)) / samples,
    )

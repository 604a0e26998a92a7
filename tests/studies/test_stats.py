"""The NEES reading of ``studies.stats`` (issue 22): the band of the statistic actually reported (the grand mean
over runs, ticks and nodes), the share of ticks above the per-tick band, and a reading that calls a filter
overconfident when most ticks lie above the band whatever the interval of the mean does."""

import numpy as np
import pytest

from dcukf.cosim.campaign import consistency, uncertainty
from dcukf.studies.stats import nees_reading

R, T, N, DOF = 30, 80, 4, 2


def _reading(nees: np.ndarray) -> tuple[str, tuple, tuple, uncertainty.Interval]:
    """nees (R, T) network-average NEES -> (reading, per-tick band, band of the mean, interval of the mean)."""
    per_run = nees.mean(axis=1)
    boot = np.random.default_rng(0).integers(0, R, size=(2000, R))
    iv = uncertainty.bootstrap_interval(uncertainty.pooled_mean(per_run, np.ones(R, bool)), R, boot)
    band = consistency.average_nees(nees, DOF)
    m = band.mean
    share = (
        float(np.mean(m < band.lower)),
        float(np.mean((m >= band.lower) & (m <= band.upper))),
        float(np.mean(m > band.upper)),
    )
    mean_band = consistency.mean_band(DOF, R * T * N)
    return nees_reading(iv, mean_band, share), (band.lower, band.upper), mean_band, iv, share


def test_heavy_tailed_overconfident_filter_reads_overconfident():
    """B1 single-rate `isolated`-like numbers: mean NEES about 69 with a heavy tail of a few runs (interval
    [~2, ~340]) and every tick above the per-tick band: overconfident (the former rule, the interval of the
    mean against the per-tick band, read it "at the band edge")."""
    rng = np.random.default_rng(1)
    scale = np.full(R, 6.0)
    scale[:2] = [900.0, 60.0]  # two runs far off, the rest a few times the band
    chi = rng.chisquare(DOF * N, size=(R, T)) / N  # network average of N nodes' chi2(dof) NEES
    nees = scale[:, None] * chi
    reading, tick_band, mean_band, iv, share = _reading(nees)
    assert 40 < iv.estimate < 100 and iv.upper > 3 * iv.estimate
    assert share[2] == 1.0
    assert reading == "overconfident"
    # the old rule: the interval of the mean overlaps the per-tick band, which is far wider than the band of
    # the grand mean
    assert iv.lower <= tick_band[1] or iv.upper >= tick_band[0]
    assert mean_band[1] - mean_band[0] < 0.1 * (tick_band[1] - tick_band[0])
    # the same reading from the numbers of the issue directly
    assert (
        nees_reading(uncertainty.Interval(69.4, 2.31, 337.0, "BCa", 2000), mean_band, (0.0, 0.0, 1.0))
        == "overconfident"
    )


def test_consistent_filter_reads_consistent_and_a_mild_bias_is_seen_by_the_mean_band():
    rng = np.random.default_rng(2)
    chi = rng.chisquare(DOF, size=(R, T, N)).mean(axis=-1)
    reading, tick_band, mean_band, iv, share = _reading(chi)
    assert share[1] > 0.8 and reading == "consistent"
    assert mean_band[0] < DOF < mean_band[1]
    # 15 % too small a covariance: most ticks stay inside the wide per-tick band, but the mean's interval lies
    # above the band of the mean
    reading, _, mean_band, iv, share = _reading(1.15 * chi)
    assert share[2] < 0.5 and iv.lower > mean_band[1]
    assert reading == "overconfident"
    reading, *_ = _reading(0.3 * chi)
    assert reading == "conservative"


def test_ticks_on_both_sides_and_no_run():
    iv = uncertainty.Interval(2.0, 1.9, 2.1, "BCa", 2000)
    assert nees_reading(iv, (1.99, 2.01), (0.45, 0.1, 0.45)).startswith("inconsistent")
    nan = float("nan")
    assert (
        nees_reading(uncertainty.Interval(nan, nan, nan, "BCa", 0), (1.0, 3.0), (nan, nan, nan)) == "no converged run"
    )


def test_mean_band_is_the_run_average_band_and_narrows_with_samples():
    band = consistency.average_nees(np.ones((7, 5)), 3)
    assert consistency.mean_band(3, 7) == (band.lower, band.upper)
    wide, narrow = consistency.mean_band(2, 30), consistency.mean_band(2, 30 * 80 * 4)
    assert narrow[0] > wide[0] and narrow[1] < wide[1] and narrow[0] < 2 < narrow[1]
    assert narrow[1] - narrow[0] == pytest.approx(2 * 1.96 * np.sqrt(2 * 2 / (30 * 80 * 4)), rel=0.01)
    with pytest.raises(ValueError, match="samples"):
        consistency.mean_band(2, 0)

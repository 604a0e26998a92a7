"""Monte Carlo uncertainty and the error map on the quotient: the bootstrap (against scipy's BCa), paired ratio
intervals and the verdicts they decide, the binomial interval, the quotient spectral radius on maps with a
known answer, and the study's plans (--runs, the P0 variant)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.stats

from dcukf.cosim.campaign import observability
from dcukf import quotient
from dcukf.cosim.campaign import uncertainty
from dcukf.studies.reproduce import study
from dcukf.studies.reproduce.criteria import KINDS, Operand, ratio_interval
from dcukf.studies.reproduce.paper import load_paper
from dcukf.cosim.errors import CosimError


# ----------------------------------------------------------------------------------------------- bootstrap
def test_bca_matches_scipy_on_a_skewed_sample() -> None:
    x = np.random.default_rng(1).lognormal(sigma=1.0, size=25)
    idx = uncertainty.bootstrap_indices(x.size, 40000, seed=5)
    ours = uncertainty.bootstrap_interval(lambda i: x[i].mean(axis=-1), x.size, idx)
    ref = scipy.stats.bootstrap(
        (x,), np.mean, method="BCa", n_resamples=40000, rng=np.random.default_rng(3)
    ).confidence_interval
    assert ours.method == "BCa" and ours.estimate == pytest.approx(x.mean())
    width = ref.high - ref.low
    assert abs(ours.lower - ref.low) < 0.03 * width and abs(ours.upper - ref.high) < 0.03 * width
    # BCa is not the percentile interval on a skewed sample: both ends move up
    pct = np.quantile(x[idx].mean(axis=-1), [0.025, 0.975])
    assert ours.lower > pct[0] and ours.upper > pct[1]


def test_bootstrap_is_seeded_and_covers() -> None:
    a = uncertainty.bootstrap_indices(20, 100, seed=np.random.SeedSequence(7, spawn_key=(2**31 - 1, 0)))
    b = uncertainty.bootstrap_indices(20, 100, seed=np.random.SeedSequence(7, spawn_key=(2**31 - 1, 0)))
    c = uncertainty.bootstrap_indices(20, 100, seed=np.random.SeedSequence(7, spawn_key=(2**31 - 1, 1)))
    assert (a == b).all() and not (a == c).all()
    # coverage of the mean of normal samples: ~95 % of 200 intervals hold the true mean 0
    rng = np.random.default_rng(11)
    idx = uncertainty.bootstrap_indices(30, 1000, seed=2)
    hits = 0
    for _ in range(200):
        x = rng.standard_normal(30)
        hits += uncertainty.bootstrap_interval(lambda i: x[i].mean(axis=-1), 30, idx).contains(0.0)
    assert 0.88 <= hits / 200 <= 0.99


def test_pooled_rmse_leaves_divergent_runs_out() -> None:
    mse = np.array([1.0, 4.0, 9.0, np.nan])
    conv = np.array([True, True, True, False])
    stat = uncertainty.pooled_rmse(mse, conv)
    assert stat(np.arange(4)[None])[0] == pytest.approx(np.sqrt(14 / 3))
    assert np.isnan(stat(np.array([[3, 3, 3, 3]]))[0])  # a resample of divergent runs only
    assert uncertainty.binomial_interval(0, 20) == pytest.approx((0.0, 0.16843347), abs=1e-6)  # 1 - 0.025^(1/20)
    lo, hi = uncertainty.binomial_interval(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 20))


def _operand(name: str, mse: np.ndarray, boot: np.ndarray) -> Operand:
    conv = np.isfinite(mse)
    stat = uncertainty.pooled_rmse(mse, conv)
    return Operand(name, float(stat(np.arange(mse.size)[None])[0]), int((~conv).sum()), mse.size, (), stat, boot)


def test_paired_ratio_is_tighter_than_the_noise_and_decides() -> None:
    """Two estimators on the same runs: a run-to-run spread of 10x, a constant ratio 0.95. The paired interval
    of the ratio is narrow (the shared noise cancels) and decides 'a < b'; the same data unpaired would not."""
    rng = np.random.default_rng(4)
    base = rng.lognormal(sigma=1.2, size=30)
    boot = uncertainty.bootstrap_indices(30, 2000, seed=1)
    a = _operand("a", 0.95**2 * base * rng.uniform(0.99, 1.01, 30), boot)
    b = _operand("b", base, boot)
    iv = ratio_interval(a, b)
    assert iv.upper < 1.0 and iv.lower > 0.9
    assert KINDS.get("less_than").check({"a": a, "b": b}, {}, 1.0).verdict == "holds"
    # unpaired: the per-estimator intervals overlap widely
    ia = uncertainty.bootstrap_interval(a.stat, 30, boot)
    ib = uncertainty.bootstrap_interval(b.stat, 30, boot)
    assert ia.upper > ib.lower
    # the same quantity: a tie; a is worse: does not hold
    assert KINDS.get("at_most").check({"a": b, "b": b}, {}, 1.0).verdict == "tie"
    worse = _operand("w", 1.2**2 * base, boot)
    assert KINDS.get("less_than").check({"a": worse, "b": b}, {}, 1.0).verdict == "does not hold"
    out = KINDS.get("ratio_at_most").check({"a": worse, "b": b}, {"threshold": 1.2}, 1.0)
    assert out.verdict == "tie" and out.derived["factor"] == pytest.approx(1.2)
    assert KINDS.get("smallest").check({"a": a, "among": (a, b, worse)}, {}, 1.0).verdict == "holds"
    fb = KINDS.get("factor_below").check({"better": (a,), "worse": (b, worse)}, {"factor": 1.1}, 1.0)
    assert fb.verdict == "does not hold"  # a/b = 0.95 > 1/1.1


def test_nees_side_verdicts() -> None:
    check = KINDS.get("nees_side").check

    def op(lo, hi):
        return Operand(
            "e",
            (lo + hi) / 2,
            0,
            20,
            interval=uncertainty.Interval((lo + hi) / 2, lo, hi, "BCa", 2000),
            band=(1.0, 3.0),
        )

    assert check({"a": op(4, 5)}, {"side": "above"}, 1.0).verdict == "holds"
    assert check({"a": op(2, 4)}, {"side": "above"}, 1.0).verdict == "tie"
    assert check({"a": op(0.2, 0.5)}, {"side": "above"}, 1.0).verdict == "does not hold"
    assert check({"a": op(0.2, 0.5)}, {"side": "not_above"}, 1.0).verdict == "holds"
    assert check({"a": op(2.0, 3.5)}, {"side": "not_above"}, 1.0).verdict == "tie"
    assert check({"a": op(1.5, 2.5)}, {"side": "within"}, 1.0).verdict == "holds"
    nan = float("nan")
    assert check({"a": op(nan, nan)}, {"side": "above"}, 1.0).verdict == "not decidable"
    # most ticks above the per-tick band decide, whatever a heavy tail does to the interval (issue 22)
    wide = op(0.5, 300)
    assert check({"a": wide}, {"side": "above"}, 1.0).verdict == "tie"
    heavy = Operand(
        "e",
        69.4,
        0,
        20,
        interval=uncertainty.Interval(69.4, 0.5, 300, "BCa", 2000),
        band=(1.0, 3.0),
        share=(0.0, 0.0, 1.0),
    )
    assert check({"a": heavy}, {"side": "above"}, 1.0).verdict == "holds"
    assert check({"a": heavy}, {"side": "not_above"}, 1.0).verdict == "does not hold"


# ------------------------------------------------------------------------------ quotient spectral radius
def _kf_closed_loop(A, H, Q, R):
    P = scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)  # prior covariance of the steady state
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    return (np.eye(A.shape[0]) - K @ H) @ A


def test_radius_of_a_single_node_kalman_filter() -> None:
    A = np.array([[1.0, 0.1], [-0.1, 0.98]])
    Phi = _kf_closed_loop(A, np.array([[1.0, 0.0]]), 0.01 * np.eye(2), np.array([[0.04]]))
    q = observability.quotient_spectral_radius(Phi, np.eye(2), nodes=1)
    assert q.per_tick == pytest.approx(max(abs(np.linalg.eigvals(Phi))), rel=1e-12) and q.invariant_dim == 0
    q3 = observability.quotient_spectral_radius(np.linalg.matrix_power(Phi, 3), np.eye(2), nodes=1, steps=3)
    assert q3.per_tick == pytest.approx(q.per_tick, rel=1e-10)


def test_radius_leaves_out_an_invisible_neutral_mode() -> None:
    """x = [observable pair, invisible neutral mode v]: the filter's map has eigenvalue 1 along v; on the
    quotient only the observable closed loop counts."""
    Phi_o = _kf_closed_loop(
        np.array([[1.0, 0.1], [-0.1, 0.98]]), np.array([[1.0, 0.0]]), 0.01 * np.eye(2), np.array([[0.04]])
    )
    Phi = scipy.linalg.block_diag(Phi_o, 1.0)
    Pi = quotient.projector(np.array([0.0, 0.0, 1.0]), n=3)
    q = observability.quotient_spectral_radius(Phi, Pi, nodes=1)
    assert q.invariant_dim == 1 and q.per_tick == pytest.approx(max(abs(np.linalg.eigvals(Phi_o))), rel=1e-10)


def test_radius_keeps_a_visible_direction_of_a_jordan_block() -> None:
    """Common position v (invisible) and common velocity u (visible) in a Jordan block at 1: u's error is
    neutral on the quotient, so the radius is 1 although the eigenvector of 1 is invisible."""
    Phi = np.array([[1.0, 0.05], [0.0, 1.0]])
    q = observability.quotient_spectral_radius(Phi, quotient.projector(np.array([1.0, 0.0]), n=2), nodes=1)
    assert q.per_tick == pytest.approx(1.0) and q.invariant_dim == 1


@pytest.mark.parametrize("leak,expected", [(0.0, 0.9), (0.3, 0.95)])
def test_radius_of_a_network_sees_a_leaking_spread(leak: float, expected: float) -> None:
    """Two nodes, coordinates (q visible, v invisible). The v-errors mix by a consensus matrix (common mode 1,
    spread 0.95); the spread leaks into q with gain `leak`. Without the leak the spread is unseen (radius
    0.9 from q); with it the spread is seen (0.95); the common mode is never seen."""
    M = np.array([[0.975, 0.025], [0.025, 0.975]])
    Phi = np.zeros((4, 4))  # order: node 1 (q, v), node 2 (q, v)
    Phi[0, 0] = Phi[2, 2] = 0.9
    Phi[np.ix_([1, 3], [1, 3])] = M
    Phi[0, 1], Phi[0, 3] = leak, -leak
    Phi[2, 1], Phi[2, 3] = -leak, leak
    q = observability.quotient_spectral_radius(Phi, quotient.projector(np.array([0.0, 1.0]), n=2), nodes=2)
    assert q.per_tick == pytest.approx(expected, rel=1e-9)
    assert q.invariant_dim == (2 if leak == 0 else 1)


# ------------------------------------------------------------------------------------------- the study
def test_runs_raise_every_campaign_and_the_defaults_are_the_papers() -> None:
    paper = load_paper()
    full, quick = study.plans(paper)
    assert (full.b1_runs, full.b2_runs, full.b2_duration_s, full.b2_long_s, full.b2_long_window_s) == (
        30,
        20,
        60.0,
        300.0,
        60.0,
    )
    full, quick = study.plans(paper, runs=200)
    assert all(full.runs(s.key) == 200 and quick.runs(s.key) == 200 for s in study.SPECS)
    assert full.duration_s("b2.long") == 300.0 and full.duration_s("b2.p0_small") == 60.0
    with pytest.raises(CosimError, match="runs must be an integer >= 2"):
        study.plans(paper, runs=1)
    over = study.campaign_overrides(study.spec("b2.long"), full)
    assert over == {"runs": 200, "duration": "300", "estimators": list(study.LONG_ESTIMATORS)}


def test_the_p0_variant_changes_only_p0() -> None:
    base = study.scenario_for(study.spec("b2"))
    var = study.scenario_for(study.spec("b2.p0_small"))
    assert all(np.array_equal(g.cov, 0.01 * np.eye(6)) for g in var.estimates.values())
    assert all(np.array_equal(g.cov, np.eye(6)) for g in base.estimates.values())
    assert (var.seed, var.runs, var.grid.ticks, [e.name for e in var.estimators]) == (
        base.seed,
        base.runs,
        base.grid.ticks,
        [e.name for e in base.estimators],
    )
    assert np.array_equal(var.initial.cov, base.initial.cov)  # the truth's x0 ~ N(0, I) is unchanged
    with pytest.raises(CosimError, match=r"\[estimate.nodes\] gives per-node covariances"):
        study.variant_text("[estimate]\ncov = 1.0\n[estimate.nodes]\n1 = { cov = 2.0 }\n", 0.01, "x")

"""The 14-bus subspace study (S14 of `dcukf reproduce`): placements, their local ranks, the ob_* run metrics and
the S14 criterion kinds. The quick reproduction's S14 section is checked in test_reproduce.py."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.cosim.campaign import uncertainty
from dcukf.cosim.campaign.reductions import reduce_batch
from dcukf.cosim.campaign.subspace_metrics import observable_bases
from dcukf.studies.reproduce import criteria
from dcukf.studies.reproduce.criteria import FAILS, HOLDS, TIE, UNDECIDABLE, Operand
from dcukf.studies.reproduce.study import S14_SPECS, scenario_for
from dcukf.studies.reproduce.subspace14 import MODES, placement_text, placements
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.resolve import load_scenario

RANKS = {"mixed": [9, 9, 9, 9, 9, 8, 8, 8], "speed": [9] * 8, "no_speed": [8] * 8, "pmu_all": [9] * 8}


def test_the_scenarios_own_block_is_the_mixed_placement():
    base = load_scenario("power_grid_14_subspace").text
    assert placement_text(base, "mixed") == base
    other = placement_text(base, "speed")
    assert other != base and 'cycle = [["h_omega1"], ["h_omega3"], ["h_omega5"]]' in other
    with pytest.raises(CosimError, match="unknown placement 'sped'.*did you mean 'speed'"):
        placement_text(base, "sped")
    with pytest.raises(CosimError, match="placement"):
        placement_text(base.replace("# </placement>\n", ""), "speed")


def test_a_placement_adds_its_plant_noise_to_the_scenario():
    base = load_scenario("power_grid_14_subspace").text
    sc = scenario_for(next(s for s in S14_SPECS if s.placement == "pmu_all"))
    assert dict(sc.plant.noise) == {f"w{i}": 0.5 for i in range(1, 11)}  # the speeds' and now the angles'
    assert dict(load_scenario("power_grid_14_subspace").plant.noise) == {f"w{i}": 0.5 for i in (2, 4, 6, 8, 10)}
    table = {"x": {"label": "x", "sensors": placements()["speed"]["sensors"], "plant_noise": "w1 = 0.5\n"}}
    with pytest.raises(CosimError, match=r"2 '\[plant.noise\]' tables"):
        placement_text(base + "\n[plant.noise]\n", "x", table)


@pytest.mark.parametrize("spec", S14_SPECS, ids=[s.key for s in S14_SPECS])
def test_placements_give_the_documented_ranks(spec):
    sc = scenario_for(spec)
    assert [e.name for e in sc.estimators] == list(MODES.values())
    for est in MODES.values():
        Us = observable_bases(sc, est)
        assert [U.shape[1] for U in Us] == RANKS[spec.placement], (spec.key, est)
        v = np.tile([1.0, 0.0], 5) / np.sqrt(5)  # the common angle: invisible at every node
        # out of every U to the rounding of the decomposition (measured: 1.9e-7 with the numpy swing equations,
        # 1.06e-6 with the compiled ones, whose sums run in another order); an observable direction would be O(1)
        assert max(np.abs(U.T @ v).max() for U in Us) < 1e-5
    assert set(placements()) == {s.placement for s in S14_SPECS}


def test_ob_metrics_are_the_observable_subspace_error_and_covariance():
    from dcukf.cosim.run.assembly import assemble
    from dcukf.cosim.run.master import run_batch

    sc = load_scenario("power_grid_14_subspace").with_overrides(duration="1.2")
    setup = assemble(sc)
    try:
        res = run_batch(setup, [0, 1], log_dir=None, log_level="none")
    finally:
        setup.close()
    values = reduce_batch(sc, res)
    after = sc.metrics.steady_after
    for est in MODES.values():
        v = values[est]
        Us = observable_bases(sc, est)
        st = res.estimates[est]
        err = st["x"] - res.x_true[:, :, None, :]
        for l, U in enumerate(Us):
            z = err[:, after + 1 :, l] @ U
            np.testing.assert_allclose(v["ob_rmse"][:, l], np.sqrt(np.mean(np.sum(z**2, -1), axis=1)), rtol=1e-12)
            np.testing.assert_allclose(v["ob_peak"][:, l], np.linalg.norm(z, axis=-1).max(axis=1), rtol=1e-12)
            ev = np.linalg.eigvalsh(U.T @ st["P"][:, :, l] @ U)
            lam = ev[..., -1].max(axis=1)
            np.testing.assert_allclose(v["ob_lam"][:, l], lam, rtol=1e-10)
            np.testing.assert_allclose(v["ob_lam_min"][:, l], ev[..., 0].min(axis=1), rtol=1e-8)
            # the window contraction from the logged P^ob and the linearized reduced model
            assert np.all(np.isfinite(v["ob_rho"][:, l]) & (v["ob_rho"][:, l] > 0))  # an estimate: may exceed 1
        assert (v["ob_peak"] >= v["ob_rmse"]).all()
        assert (v["ob_rank"] == RANKS["mixed"]).all()


def _op(name, cells=None, injected=0, runs=10):
    value = np.array(cells, dtype=float).reshape(-1, 3) if cells is not None else float("nan")
    return Operand(name=name, value=value, diverged=injected, runs=runs)


def test_band_within_decides_each_cell_on_its_interval():
    check = criteria.KINDS.get("band_within").check
    p = {"lo": 0.035, "hi": 0.092}
    inside = [0.06, 0.05, 0.08]
    assert check({"estimators": (_op("a", [inside, inside]),)}, p, 1.0).verdict == HOLDS
    assert check({"estimators": (_op("a", [inside, [0.2, 0.15, 0.25]]),)}, p, 1.0).verdict == FAILS
    assert check({"estimators": (_op("a", [inside, [0.09, 0.085, 0.1]]),)}, p, 1.0).verdict == TIE
    assert check({"estimators": (_op("a", [inside, [np.nan] * 3]),)}, p, 1.0).verdict == UNDECIDABLE
    # one failing cell decides, whatever the others
    assert check({"estimators": (_op("a", [[0.09, 0.085, 0.1], [0.01, 0.005, 0.02]]),)}, p, 1.0).verdict == FAILS


def test_injection_kinds_count_runs():
    none = criteria.KINDS.get("none_injected").check
    least = criteria.KINDS.get("injected_at_least").check
    assert none({"estimators": (_op("a", injected=0),)}, {}, 1.0).verdict == HOLDS
    assert none({"estimators": (_op("a", injected=1),)}, {}, 1.0).verdict == FAILS
    assert least({"estimators": (_op("a", injected=1),)}, {"count": 1}, 1.0).verdict == HOLDS
    assert least({"estimators": (_op("a", injected=0),)}, {"count": 1}, 1.0).verdict == FAILS


def test_span_compatibility_of_observable_bases():
    from dcukf.studies.reproduce.subspace14 import span_compatible

    e = np.eye(4)
    assert span_compatible(e[:, :2], e[:, :3]) and not span_compatible(e[:, :3], e[:, :2])
    assert not span_compatible(e[:, [0, 3]], e[:, :3])
    R = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))[0]
    assert span_compatible(e[:, :3] @ R[:, :2], e[:, :3])  # any basis of a subspace of span U_j
    assert span_compatible(np.zeros((4, 0)), e[:, :1])


def test_corollary_hypotheses_per_run():
    from dcukf.studies.reproduce.subspace14 import Cell

    iv = uncertainty.Interval(1.0, 0.9, 1.1, "BCa", 2000)
    R = 4
    c = Cell(
        "p",
        2,
        "full",
        [1, 2],
        np.ones(R),
        np.ones(R),
        np.zeros(R, bool),
        np.zeros(R, bool),
        iv,
        iv,
        (0, 1),
        (3, 3),
        np.array([2.0, 5.0, 1.5, np.nan]),
        np.full(R, 0.5),
        np.array([1.0, 2.5, 0.75, np.nan]),
    )
    np.testing.assert_array_equal(c.hypotheses, [False, False, True, False])  # κ₂ρ̂ < 1 strictly, NaN fails
    c.compatible = (2, 3)  # one pair not compatible
    assert not c.hypotheses.any()


def test_corollary_reading_names_the_regime_and_decides_the_band():
    from dcukf.studies.reproduce.subspace14 import Cell, corollary_reading

    iv = uncertainty.Interval(1.0, 0.9, 1.1, "BCa", 2000)
    R = 3

    def cell(mode, rmse, compatible=(4, 4), kr=0.5, injected=0):
        inj = np.zeros(R, bool)
        inj[:injected] = True
        return Cell(
            "p",
            9,
            mode,
            [1],
            np.asarray(rmse, float),
            np.ones(R),
            inj,
            np.zeros(R, bool),
            iv,
            iv,
            (0, 1),
            compatible,
            np.full(R, 2.0),
            np.full(R, kr / 2),
            np.full(R, kr),
        )

    local = cell("none", [0.02, 0.023, 0.022])
    assert corollary_reading(local, None).startswith("no diffusion")
    assert corollary_reading(cell("full", [0.015, 0.014, 0.015]), local).startswith(
        "(a) both hypotheses hold: bound holds"
    )
    assert "bound FAILS" in corollary_reading(cell("full", [0.015, 0.03, 0.015]), local)
    assert "bound FAILS" in corollary_reading(cell("full", [0.015, 0.01, 0.015], injected=1), local)
    assert corollary_reading(cell("full", [1, 1, 1], compatible=(3, 4)), local).startswith("(b) spans incompatible")
    assert corollary_reading(cell("full", [1, 1, 1], kr=1.0), local).startswith(
        "(c) spans compatible, κ₂ρ̂ >= 1 in 3/3 runs"
    )
    away = cell("full", [0.015, 30.0, 0.015], kr=1.0)
    away.runaway = np.array([False, True, False])  # counted apart, named in the reading, not in the band
    assert corollary_reading(away, local).endswith(
        "; 1/3 runaway runs (RMSE > 10 x the local band; out of the band: they amplify rounding)"
    )
    np.testing.assert_array_equal(away.usable, [True, False, True])


def test_regime_a_placement_meets_both_hypotheses_and_stays_in_the_local_band():
    """pmu_all (full PMU set at every node, angle noise on the plant): span-compatible everywhere, κ₂ρ̂ < 1 in
    every run, and the diffused error within the band of the filter without diffusion (2 runs x 1.6 s)."""
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.studies.reproduce.subspace14 import reduce_s14

    spec = next(s for s in S14_SPECS if s.placement == "pmu_all")
    res = run_campaign(scenario_for(spec), overrides={"runs": 2, "duration": "1.6", "log": "none"}, workers=1)
    s14 = reduce_s14({spec.key: res}, [spec.key], 50, 7)
    cells = {c.mode: c for c in s14.cells}
    assert set(cells) == set(MODES) and all(c.rank == 9 for c in cells.values())
    for mode in ("full", "common"):
        c = cells[mode]
        assert c.compatible[0] == c.compatible[1] == 32
        assert c.hypotheses.all() and np.all(c.kappa_rho < 0.95), c.kappa_rho
        assert np.all(c.rmse <= cells["none"].rmse.max()) and not c.injected.any()


def test_window_contraction_is_the_kalman_error_map():
    """On a linear reduced model the window contraction is the exact error map of the Kalman filter: the
    noise-free error after T - 1 ticks satisfies V_T <= rho^(T-1) V_0 with equality for the worst start."""
    from dcukf.cosim.campaign.subspace_metrics import window_contraction

    rng = np.random.default_rng(3)
    r, T = 3, 30
    F = np.eye(r) + 0.05 * rng.standard_normal((r, r))
    Q, H, R = 0.01 * np.eye(r), rng.standard_normal((1, r)), np.array([[0.1]])
    P = [np.eye(r)]
    Phi = np.eye(r)
    for _ in range(1, T):
        Pm = F @ P[-1] @ F.T + Q
        K = Pm @ H.T @ np.linalg.inv(H @ Pm @ H.T + R)
        P.append((np.eye(r) - K @ H) @ Pm)
        Phi = (np.eye(r) - K @ H) @ F @ Phi
    P = np.array(P)[None]
    rho = window_contraction(P, F, Q)[0]
    L0, L1 = np.linalg.cholesky(P[0, 0]), np.linalg.cholesky(P[0, -1])
    w, V = np.linalg.eigh((np.linalg.solve(L1, Phi @ L0)).T @ np.linalg.solve(L1, Phi @ L0))
    z0 = L0 @ V[:, -1]  # the worst start, V_0 = 1
    zT = Phi @ z0
    VT = zT @ np.linalg.solve(P[0, -1], zT)
    assert rho == pytest.approx(VT ** (1 / (T - 1)), rel=1e-9) and 0 < rho < 1


def test_runs_within_judges_every_run():
    """S14-2 / S14-5: one run outside the band is enough to fail (the paper speaks per run), not a mean."""
    check = criteria.KINDS.get("runs_within").check
    p = {"lo": 0.9, "hi": 1.1}

    def op(rows):
        return Operand(name="a", value=np.array(rows, dtype=float), diverged=0, runs=20)

    assert check({"estimators": (op([[0.95, 1.05], [0.92, 1.08]]),)}, p, 1.0).verdict == HOLDS
    assert check({"estimators": (op([[0.95, 1.05], [0.92, 4.54]]),)}, p, 1.0).verdict == FAILS
    assert check({"estimators": (op([[0.53, 0.58]]),)}, p, 1.0).verdict == FAILS
    assert check({"estimators": (op([[float("nan"), float("nan")]]),)}, p, 1.0).verdict == UNDECIDABLE

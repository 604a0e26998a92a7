"""The 14-bus subspace study (S14 of `dcukf reproduce`): placements, their local ranks, the ob_* run metrics and
the S14 criterion kinds. The quick reproduction's S14 section is checked in test_reproduce.py."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.cosim.campaign.reductions import reduce_batch
from dcukf.cosim.campaign.subspace_metrics import observable_bases
from dcukf.studies.reproduce import criteria
from dcukf.studies.reproduce.criteria import FAILS, HOLDS, TIE, UNDECIDABLE, Operand
from dcukf.studies.reproduce.study import S14_SPECS, scenario_for
from dcukf.studies.reproduce.subspace14 import MODES, placement_text, placements
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.resolve import load_scenario

RANKS = {"mixed": [9, 9, 9, 9, 9, 8, 8, 8], "speed": [9] * 8, "no_speed": [8] * 8}


def test_the_scenarios_own_block_is_the_mixed_placement():
    base = load_scenario("power_grid_14_subspace").text
    assert placement_text(base, "mixed") == base
    other = placement_text(base, "speed")
    assert other != base and 'cycle = [["h_omega1"], ["h_omega3"], ["h_omega5"]]' in other
    with pytest.raises(CosimError, match="unknown placement 'sped'.*did you mean 'speed'"):
        placement_text(base, "sped")
    with pytest.raises(CosimError, match="placement"):
        placement_text(base.replace("# </placement>\n", ""), "speed")


@pytest.mark.parametrize("spec", S14_SPECS, ids=[s.key for s in S14_SPECS])
def test_placements_give_the_documented_ranks(spec):
    sc = scenario_for(spec)
    assert [e.name for e in sc.estimators] == list(MODES.values())
    for est in MODES.values():
        Us = observable_bases(sc, est)
        assert [U.shape[1] for U in Us] == RANKS[spec.placement], (spec.key, est)
        v = np.tile([1.0, 0.0], 5) / np.sqrt(5)     # the common angle: invisible at every node
        assert max(np.abs(U.T @ v).max() for U in Us) < 1e-6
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
            z = err[:, after + 1:, l] @ U
            np.testing.assert_allclose(v["ob_rmse"][:, l], np.sqrt(np.mean(np.sum(z ** 2, -1), axis=1)), rtol=1e-12)
            np.testing.assert_allclose(v["ob_peak"][:, l], np.linalg.norm(z, axis=-1).max(axis=1), rtol=1e-12)
            lam = np.linalg.eigvalsh(U.T @ st["P"][:, :, l] @ U)[..., -1].max(axis=1)
            np.testing.assert_allclose(v["ob_lam"][:, l], lam, rtol=1e-10)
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

"""Fusion-weight rules end to end: every rule accepted by an estimator runs in the three-inertia scenario
without divergence or threshold flags where the fixed weights have none, and a scenario with a rule an
estimator cannot use, or with bad rule parameters, is refused naming the key path."""

from __future__ import annotations

from importlib.resources import files

import numpy as np
import pytest

from dcukf.blocks.estimators import fusion_acceptance
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import parse_scenario

EXTRA = {
    "info_diffusion": 'mean = "information", ',
    "hinf": "theta = 100.0, ",
    "wac_ukf": "rounds = 2, ",
    "state_diffusion": "",
    "subspace": "",
}


def _scenario(kinds, rules=None, source="three_inertia_multirate"):
    text = (files("dcukf.scenarios") / f"{source}.toml").read_text()
    head, tail = text[: text.index("[[estimators]]")], text[text.index("[metrics]") :]
    est = []
    for kind in kinds:
        for r in rules or fusion_acceptance()[kind]:
            est.append(
                f'[[estimators]]\nname = "{kind}-{r}"\nkind = "{kind}"\n'
                f'options = {{ {EXTRA[kind]}fusion_weights = "{r}" }}\n'
            )
    return head + "\n".join(est) + "\n" + tail


def test_every_rule_runs_without_new_divergence_flags():
    """info_diffusion, hinf and wac_ukf (the fusing kinds with no flag under fixed weights on this scenario):
    every rule they accept, 2 runs x 3 s. (state_diffusion and subspace already exceed the error threshold
    with fixed weights here: the local pairs are not detectable; see docs/scenarios.md.)"""
    sc = parse_scenario(_scenario(["info_diffusion", "hinf", "wac_ukf"])).with_overrides(runs=2, duration="3")
    setup = assemble(sc)
    try:
        res = run_batch(setup, [0, 1], log_level="none")
    finally:
        setup.close()
    names = list(res.estimates)
    assert len(names) == 15
    for kind in ("info_diffusion", "hinf", "wac_ukf"):
        fixed = res.estimates[f"{kind}-fixed"]
        assert not fixed["diverged"].any() and not fixed["exceeded"].any()
        for r in fusion_acceptance()[kind]:
            e = res.estimates[f"{kind}-{r}"]
            assert not e["diverged"].any() and not e["exceeded"].any(), f"{kind}-{r}"
            assert np.isfinite(e["x"]).all()
            if r != "fixed":  # the rule changes the numbers
                assert not np.array_equal(e["x"], fixed["x"]), f"{kind}-{r}"
    # what a rule adds to the messages: optimized CI in hinf's diffusion of psi sends P^-1 (n(n+1)/2 = 21 scalars)
    n_nodes = 4
    sd = res.estimates["hinf-ci_trace"]["scalars"].sum() - res.estimates["hinf-fixed"]["scalars"].sum()
    assert sd == 21 * n_nodes * res.ticks
    # ... while what the receiver can compute from the message costs nothing: P^-1 and tr P from wac_ukf's P,
    # tr P from info_diffusion's P^-1
    for kind, r in (
        ("info_diffusion", "ci_det"),
        ("info_diffusion", "inverse_trace"),
        ("wac_ukf", "ci_trace"),
        ("wac_ukf", "ci"),
    ):
        assert (res.estimates[f"{kind}-{r}"]["scalars"] == res.estimates[f"{kind}-fixed"]["scalars"]).all(), (kind, r)


def test_a_rule_the_estimator_cannot_use_is_refused_with_its_key_path():
    with pytest.raises(ScenarioError) as e:
        parse_scenario(_scenario(["info_diffusion"], ["ci"]))
    msg = str(e.value)
    assert "estimators[0].options.fusion_weights" in msg
    assert "rule 'ci' applies to 'state' fusion, but this estimator fuses information pairs" in msg
    assert "valid here: fixed, inverse_trace, ci_trace, ci_det, innovation" in msg
    text = _scenario(["wac_ukf"], ["innovation"]).replace(
        'fusion_weights = "innovation"', 'fusion_weights = "innovation", fusion_params = { floor = 2.0 }'
    )
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text)
    msg = str(e.value)
    assert "estimators[0].options.fusion_params" in msg and "'floor' must be <= 1, got 2" in msg
    with pytest.raises(ScenarioError, match=r"estimators\[0\].options.fusion_weights.*'ci_tr' is not valid"):
        parse_scenario(_scenario(["hinf"], ["ci_tr"]))

"""Fusion-weight rules (blocks.fusion): registry and declarations, column-stochastic and graph-compatible
weights for every rule, optimized covariance intersection never worse than fixed or inverse-trace weights
(and as good as a fine grid for two neighbours), the innovation formula, clear errors for bad options."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import accepted_fusion_rules, build_estimator, build_group, estimator_kinds
from dcukf.blocks.estimators.messages import Inbox
from dcukf.blocks.fusion import (
    FUSION_RULES,
    NisWindow,
    ci_objective,
    fusion_rule,
    fusion_rule_names,
    make_rule,
    optimize_ci,
    rules_for,
)
from blocks_test_networks import wac


class FakeInbox(Inbox):
    """An inbox of L receivers with K slots (own slot 0) built from arrays: nominal weights c (K, L) (0 for
    padding), delivered (K, B, L), fields name -> (K, B, L, ...)."""

    def __init__(self, c, delivered, fields):
        self.K = c.shape[0]
        self.c, self.delivered, self.own = c, delivered, 0
        self.fields = fields
        self.senders = np.zeros(c.shape, dtype=np.int64)

    def field(self, name, k):
        return self.fields[name][k]


def _spd(rng, shape, n):
    A = rng.standard_normal(shape + (n, n)) * rng.lognormal(0.0, 1.0, shape + (1, 1))
    return A @ np.swapaxes(A, -1, -2) + 1e-2 * np.eye(n)


def random_inbox(seed, K=4, B=5, L=6, n=3):
    """Random neighbourhoods (some slots padding), random nominal weights, random delivery masks, random
    covariances (fields trP, Omega) and mean NIS values."""
    rng = np.random.default_rng(seed)
    valid = rng.random((K, L)) < 0.75
    valid[0] = True
    c = np.where(valid, rng.random((K, L)) + 0.05, 0.0)
    c /= c.sum(axis=0)
    delivered = (rng.random((K, B, L)) < 0.6) & valid[:, None, :]
    delivered[0] = True
    P = _spd(rng, (K, B, L), n)
    fields = {
        "trP": np.trace(P, axis1=-2, axis2=-1),
        "Omega": np.linalg.inv(P),
        "nis": rng.lognormal(0.0, 1.0, (K, B, L)),
    }
    fields["nis"][1, 0] = np.inf  # a diverged sender
    return FakeInbox(c, delivered, fields), valid, P


def test_registry_lists_the_rules_with_their_fusion_and_parameters():
    assert fusion_rule_names() == ("fixed", "ci", "inverse_trace", "ci_trace", "ci_det", "innovation")
    assert rules_for("state") == ("fixed", "ci", "ci_trace", "ci_det", "innovation")
    assert rules_for("information") == ("fixed", "inverse_trace", "ci_trace", "ci_det", "innovation")
    assert rules_for(None) == ()
    assert [p.name for p in fusion_rule("innovation").params] == ["window", "gain", "floor"]
    assert [p.name for p in fusion_rule("ci_det").params] == ["iterations", "tol"]
    for cls in FUSION_RULES:
        assert cls.summary and cls.applies_to
    acc = {k: accepted_fusion_rules(k) for k in estimator_kinds()}
    assert acc["isolated"] == () and acc["centralized"] == ()
    for k in ("state_diffusion", "subspace", "hinf", "wac_ukf"):
        assert acc[k] == rules_for("state")
    assert acc["info_diffusion"] == rules_for("information")


@pytest.mark.parametrize("name", fusion_rule_names())
@pytest.mark.parametrize("seed", range(4))
def test_weights_are_column_stochastic_and_graph_compatible(name, seed):
    inbox, valid, _ = random_inbox(seed)
    base = inbox.weights()
    fusion = "state" if "state" in fusion_rule(name).applies_to else "information"
    w = make_rule(name, None, fusion).weights(inbox)
    assert w.shape == inbox.delivered.shape and np.isfinite(w).all()
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=0), 1.0, rtol=0, atol=1e-12)
    allowed = inbox.delivered & valid[:, None, :] & (inbox.c[:, None, :] > 0)
    allowed[0] = True
    assert not (w[~allowed] != 0).any(), "weight on a slot that is padding, not delivered or not a neighbour"
    assert not (w[base == 0] != 0).any()
    if name == "fixed":
        np.testing.assert_array_equal(w, base)
    else:  # every rule but 'fixed' really moves the weights on these inputs
        assert np.abs(w - base).max() > 1e-3


def _fused(w, Om, criterion):
    """f of the CI covariance (sum_k w_k Om_k)^-1, computed independently: w (K, M), Om (K, M, n, n)."""
    J = np.einsum("km,kmab->mab", w, Om)
    P = np.linalg.inv(J)
    return np.trace(P, axis1=-2, axis2=-1) if criterion == "trace" else np.linalg.slogdet(P)[1]


@pytest.mark.parametrize("name,criterion", [("ci_trace", "trace"), ("ci_det", "det")])
@pytest.mark.parametrize("seed", range(5))
def test_optimized_ci_never_increases_the_fused_criterion(name, criterion, seed):
    inbox, valid, P = random_inbox(100 + seed, K=5, B=40, L=3, n=4)
    K, B, L = inbox.delivered.shape
    Om = inbox.fields["Omega"].reshape(K, B * L, 4, 4)
    f_opt = _fused(make_rule(name, None, "state").weights(inbox).reshape(K, -1), Om, criterion)
    f_fixed = _fused(inbox.weights().reshape(K, -1), Om, criterion)
    f_inv = _fused(make_rule("inverse_trace", None, "information").weights(inbox).reshape(K, -1), Om, criterion)
    tol = 1e-10 * np.abs(f_fixed)
    assert (f_opt <= f_fixed + tol).all() and (f_opt <= f_inv + tol).all()
    assert (f_opt < f_fixed - 1e-6 * np.abs(f_fixed)).mean() > 0.5  # and usually strictly better


@pytest.mark.parametrize("criterion", ["trace", "det"])
def test_optimized_ci_matches_a_fine_grid_for_two_neighbours(criterion):
    rng = np.random.default_rng(5)
    M, n = 300, 3
    Om = _spd(rng, (M, 2), n)
    w = optimize_ci(Om, np.ones((M, 2), dtype=bool), [np.full((M, 2), 0.5)], criterion)
    f = ci_objective(w, Om, criterion)
    grid = np.linspace(0.0, 1.0, 4001)
    fg = np.min(
        [ci_objective(np.stack([np.full(M, a), np.full(M, 1 - a)], axis=1), Om, criterion) for a in grid], axis=0
    )
    assert (f <= fg + 1e-9 * np.abs(fg)).all()
    interior = (w > 1e-6).all(axis=1)
    assert 0.2 < interior.mean() < 1.0  # both interior optima and vertices occur
    np.testing.assert_array_equal(w.sum(axis=1) - 1 < 1e-15, True)


def test_optimized_ci_meets_the_optimality_conditions():
    """KKT on the simplex: equal gradients on the used slots, not smaller ones on the unused (det criterion:
    tr(P Omega_k) = n on the used slots, <= n on the others)."""
    rng = np.random.default_rng(8)
    M, K, n = 200, 4, 3
    Om = _spd(rng, (M, K), n)
    w = optimize_ci(Om, np.ones((M, K), dtype=bool), [np.full((M, K), 1 / K)], "det", tol=1e-14)
    P = np.linalg.inv(np.einsum("mk,mkab->mab", w, Om))
    t = np.einsum("mab,mkba->mk", P, Om)
    used = w > 1e-8
    np.testing.assert_allclose(t[used], n, rtol=1e-5)
    assert (t[~used] <= n * (1 + 1e-6)).all()


def test_optimized_ci_respects_the_support_and_ignores_unusable_slots():
    rng = np.random.default_rng(9)
    M, K, n = 50, 3, 2
    Om = _spd(rng, (M, K), n)
    S = np.ones((M, K), dtype=bool)
    S[:, 2] = False
    Om[:, 2] = np.nan  # never read where it has no weight
    w = optimize_ci(Om, S, [S / 2.0], "trace")
    assert np.isfinite(w).all() and (w[:, 2] == 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-15)


def test_optimized_ci_is_batch_independent():
    inbox, _, _ = random_inbox(3, K=4, B=6, L=2)
    w = make_rule("ci_trace", None, "state").weights(inbox)
    for b in (0, 4):
        one = FakeInbox(inbox.c, inbox.delivered[:, b : b + 1], {k: v[:, b : b + 1] for k, v in inbox.fields.items()})
        np.testing.assert_array_equal(make_rule("ci_trace", None, "state").weights(one), w[:, b : b + 1])


def test_ci_keeps_its_formula():
    """'ci' (state_diffusion's rule before the registry): w_j = (1/tr P_j) / sum over the delivered slots."""
    inbox, _, _ = random_inbox(4)
    d = inbox.delivered.copy()
    d[0] = True
    old = np.stack([d[k] / inbox.fields["trP"][k] for k in range(inbox.K)])
    tot = old[0].copy()
    for k in range(1, inbox.K):
        tot += old[k]
    np.testing.assert_array_equal(make_rule("ci", None, "state").weights(inbox), old / tot)


def test_innovation_weights_follow_the_documented_formula():
    inbox, _, _ = random_inbox(6)
    rule = make_rule("innovation", {"gain": 2.0, "floor": 0.2}, "information")
    m = inbox.fields["nis"]
    g = np.maximum(0.2, np.where(np.isfinite(m), np.exp(-2.0 * np.maximum(0.0, m - 1.0)), 0.0))
    want = inbox.weights() * g
    np.testing.assert_allclose(rule.weights(inbox), want / want.sum(axis=0), rtol=1e-14, atol=0)
    # a neighbour with a consistent filter (mean NIS <= 1) keeps its baseline weight relative to another
    assert rule.factor(np.array([0.5, 1.0, 3.0, np.inf])).tolist() == [1.0, 1.0, max(0.2, np.exp(-4.0)), 0.2]


def test_nis_window_averages_the_last_updates_of_each_node():
    win = NisWindow(3, batch=2, L=2)
    np.testing.assert_array_equal(win.mean(), 1.0)  # no update yet: neutral
    for v in (1.0, 2.0, 3.0, 4.0):
        win.observe(np.array([0]), np.full((2, 1), v))
    win.observe(None, np.array([[6.0, 2.0], [np.nan, 2.0]]))
    np.testing.assert_allclose(win.mean(), [[(3 + 4 + 6) / 3, 2.0], [np.inf, 2.0]])


def test_group_tracks_nis_and_sends_only_what_the_rule_needs():
    model, sensors, nodes, pri = wac()
    B = 2
    x0 = {l: np.tile(pri[l], (B, 1)) for l in pri}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    net = dict(nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    g = build_group("info_diffusion", options={"fusion_weights": "innovation", "fusion_params": {"window": 2}}, **net)
    assert g.fusion_rule.window == 2
    y = {s: np.full((B, 1), 5.0) for s in sensors}
    g.update(0, y)
    out = g.outgoing(0, 0)
    assert set(out.fields) == {"psi", "Omega", "nis"} and (out.fields["nis"] > 1).all()
    assert out.scalars.tolist() == [2 + 3 + 1] * 4
    out = build_group("info_diffusion", options={"fusion_weights": "ci_det"}, **net).outgoing(0, 0)
    assert set(out.fields) == {"psi", "Omega"}  # P^-1 is sent anyway
    out = build_group("state_diffusion", options={"fusion_weights": "ci_det"}, **net).outgoing(0, 0)
    assert set(out.fields) == {"psi", "Omega"} and out.symmetric == {"Omega"} and out.scalars.tolist() == [5] * 4
    for rule in ("ci_trace", "ci", "innovation"):  # P^-1 and tr P are computed by the receiver from P
        out = build_group("wac_ukf", options={"fusion_weights": rule}, **net).outgoing(0, 0)
        assert set(out.fields) == ({"x", "P", "nis"} if rule == "innovation" else {"x", "P"})
    out = build_group("info_diffusion", options={"fusion_weights": "inverse_trace"}, **net).outgoing(0, 0)
    assert set(out.fields) == {"psi", "Omega"}


def test_receiver_derived_quantities_equal_the_sent_ones():
    """wac_ukf with 'ci' (tr P from the received P) gives the weights of the same rule fed tr P directly."""
    model, sensors, nodes, pri = wac()
    B = 2
    x0 = {l: np.tile(pri[l], (B, 1)) for l in pri}
    P0 = {l: np.stack([np.eye(2) * (1 + l + b) for b in range(B)]) for l in pri}
    g = build_group(
        "wac_ukf", options={"fusion_weights": "ci"}, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0
    )
    out = g.outgoing(0, 0)
    from dcukf.blocks.estimators.messages import GroupInbox

    K = g.K
    inbox = GroupInbox(g, out, np.ones((K, B, g.L), dtype=bool))
    w = g.fusion_weights_of(inbox)
    trP = np.stack([np.trace(inbox.field("P", k), axis1=-2, axis2=-1) for k in range(K)])
    S = inbox.weights() > 0
    want = S / trP
    np.testing.assert_allclose(w, want / want.sum(axis=0), rtol=1e-14)
    assert not np.allclose(w, inbox.weights())


def test_bad_fusion_options_give_clear_errors(net):
    with pytest.raises(
        BlockError,
        match=r"estimator 'info_diffusion', option 'fusion_weights': rule 'ci' applies to "
        r"'state' fusion, but this estimator fuses information pairs \('information'\); "
        r"valid here: fixed, inverse_trace, ci_trace, ci_det, innovation",
    ):
        build_estimator("info_diffusion", options={"fusion_weights": "ci"}, **net)
    with pytest.raises(
        BlockError,
        match=r"option 'fusion_weights': rule 'inverse_trace' applies to 'information' "
        r"fusion, but this estimator fuses states",
    ):
        build_estimator("wac_ukf", options={"fusion_weights": "inverse_trace"}, **net)
    with pytest.raises(BlockError, match=r"option 'fusion_weights': 'ci_tr' is not valid .*did you mean 'ci_trace'"):
        build_estimator("hinf", options={"theta": 10.0, "fusion_weights": "ci_tr"}, **net)
    with pytest.raises(
        BlockError,
        match=r"option 'fusion_params': 'window' must be >= 1, got 0; valid: an integer "
        r"in \[1, 10000\]",
    ):
        build_estimator("subspace", options={"fusion_weights": "innovation", "fusion_params": {"window": 0}}, **net)
    with pytest.raises(
        BlockError,
        match=r"option 'fusion_params': unknown fusion rule 'innovation' parameter "
        r"'windows'; did you mean 'window'\? valid: window, gain, floor",
    ):
        build_estimator(
            "state_diffusion", options={"fusion_weights": "innovation", "fusion_params": {"windows": 3}}, **net
        )
    with pytest.raises(
        BlockError, match=r"option 'fusion_params': unknown fusion rule 'fixed' parameter 'window'; valid: \(none\)"
    ):
        build_estimator("state_diffusion", options={"fusion_params": {"window": 3}}, **net)
    with pytest.raises(BlockError, match=r"option 'fusion_params': expected a table"):
        build_estimator("state_diffusion", options={"fusion_weights": "ci_det", "fusion_params": 3}, **net)
    with pytest.raises(BlockError, match="unknown isolated option 'fusion_weights'"):
        build_estimator("isolated", options={"fusion_weights": "ci"}, **net)
    with pytest.raises(BlockError, match="unknown centralized option 'fusion_weights'"):
        build_estimator("centralized", options={"fusion_weights": "fixed"}, **net)

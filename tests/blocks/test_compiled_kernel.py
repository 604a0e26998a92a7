"""The compiled node-group kernels (blocks/kernels, blocks/estimators/compiled.py) against the numpy reference
groups: the same estimates, covariances, diagnostics and failures to 1e-10 relative over whole runs, on the
three-inertia network (multi-rate, sensors of one and two outputs, lost messages, B = 3) for every kind with a
compiled kernel (isolated, state_diffusion, info_diffusion, wac_ukf, centralized), with the options
that change the math (sigma rule, diagnostics off, both means, time-varying weights, delays, run chunks);
and the selection of the kernel (option, environment variable, clear errors)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from blocks_test_driver import measurements, run_group, simulate
from blocks_test_networks import priors, three_inertia, wac
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import build_group
from dcukf.blocks.estimators.compiled import COMPILED, MAX_N, CompiledStages
from dcukf.blocks.estimators.group import NodeGroup
from dcukf.blocks.models import LinearModel
from dcukf.blocks.ports import NodeConfig
from dcukf.blocks.sensors import SensorModel

RTOL = 1e-10
KINDS = [
    ("isolated", {}),
    ("state_diffusion", {}),
    ("info_diffusion", {"mean": "information"}),
    ("info_diffusion", {"mean": "diffusion"}),
    ("info_diffusion", {"diagnostics": False}),
    ("state_diffusion", {"rule": "equal"}),
    ("info_diffusion", {"rule": "equal"}),
    ("isolated", {"diagnostics": False}),
    ("wac_ukf", {"rounds": 3}),
    ("wac_ukf", {"rounds": 1, "rule": "equal"}),
    ("centralized", {}),
    ("centralized", {"diagnostics": False}),
]
IDS = [k + "-" + ",".join(f"{a}={b}" for a, b in o.items()) for k, o in KINDS]


def lost_quarter(seed: int, B: int = 3):
    def lost(tick, round, sender, receiver):
        return np.random.default_rng([seed, tick, round, sender, receiver]).random(B) < 0.25

    return lost


def no_loss(tick, round, sender, receiver):
    return np.zeros(3, dtype=bool)


def close(a, b, what: str) -> None:
    """a equals the reference b to RTOL relative to b's largest entry (NaN where b is NaN)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=what)
    scale = max(np.nanmax(np.abs(b), initial=0.0), 1e-300)
    err = np.nanmax(np.abs(a - b), initial=0.0) / scale
    assert err <= RTOL, f"{what}: max relative difference {err:.2e} > {RTOL:g}"


def three_inertia_case(B: int = 3, T: int = 60, seed: int = 3):
    model, sensors, nodes, _ = three_inertia()
    rng = np.random.default_rng(seed)
    truth = simulate(lambda x: model.propagate(x), rng.standard_normal((B, 6)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s3": 2, "s2": 3, "s4": 3}, rng)
    return model, sensors, nodes, priors(nodes, np.zeros(6), np.eye(6), B), samples, T


def both(kind, opts, model, sensors, nodes, x0, P0, **kw):
    """(numpy group, compiled group) of one estimator."""
    common = dict(nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, **kw)
    ref = build_group(kind, options={**opts, "kernel": "numpy"}, **common)
    comp = build_group(kind, options={**opts, "kernel": "compiled"}, **common)
    return ref, comp


def assert_same_runs(ref_out, comp_out, what: str) -> None:
    (x0, P0, d0, g0, s0), (x1, P1, d1, g1, s1) = ref_out, comp_out
    close(x1, x0, f"{what}: x")
    close(P1, P0, f"{what}: P")
    np.testing.assert_array_equal(d1, d0, err_msg=f"{what}: diverged")
    np.testing.assert_array_equal(s1, s0, err_msg=f"{what}: scalars")
    for t, (a, b) in enumerate(zip(g1, g0)):
        for l, (da, db) in enumerate(zip(a, b)):
            assert sorted(da) == sorted(db), f"{what}: diagnostics keys at tick {t}, node {l}"
            for key in db:
                assert np.nanmax(np.abs(np.asarray(da[key]) - np.asarray(db[key])), initial=0.0) <= DIAG_RTOL.get(
                    key, RTOL
                ) * diag_scale(key, db[key], x0[t], P0[t]), f"{what}: {key} at tick {t}, node {l}"


#: the normalized innovation squared is e^T S^-1 e with e = y - C x: it cancels y against C x (|e| ~ 50 times
#: smaller than |x| here), so the estimates' 1e-12 relative rounding is about 1e-10 of it
DIAG_RTOL = {"nis": 1e-8}


def diag_scale(key: str, ref: np.ndarray, x: np.ndarray, P: np.ndarray) -> float:
    """The scale a diagnostics entry is compared on: its own largest entry, for the innovation (y - C x) the
    state's, and for F (= A) and Sigma_f (= 0 on a linear model, rounding only) at least the covariance's."""
    own = float(np.nanmax(np.abs(ref), initial=0.0))
    if key == "innovation":
        return max(own, float(np.nanmax(np.abs(x))))
    if key in ("F", "Sigma_f", "Sigma"):
        return max(own, float(np.nanmax(np.abs(P))), 1.0)
    return max(own, 1e-300)


@pytest.mark.parametrize("kind,opts", KINDS, ids=IDS)
def test_compiled_equals_numpy_over_a_whole_run(kind, opts):
    model, sensors, nodes, (x0, P0), samples, T = three_inertia_case()
    ref, comp = both(kind, opts, model, sensors, nodes, x0, P0)
    assert isinstance(comp, CompiledStages) and isinstance(comp, NodeGroup) and comp.kernel == "compiled"
    assert not isinstance(ref, CompiledStages) and ref.kernel == "numpy"
    lost = lost_quarter(5)
    out_ref, out_comp = run_group(ref, T, samples, lost), run_group(comp, T, samples, lost)
    assert_same_runs(out_ref, out_comp, f"{kind} {opts}")
    x = out_ref[0]
    assert np.isfinite(x).all() and not np.allclose(x[-1], x[0])  # the runs move: the comparison can fail


WAC_KINDS = [
    ("isolated", {}),
    ("state_diffusion", {}),
    ("info_diffusion", {"mean": "information"}),
    ("wac_ukf", {"rounds": 2}),
    ("centralized", {}),
]


@pytest.mark.parametrize("kind,opts", WAC_KINDS, ids=[k for k, _ in WAC_KINDS])
def test_a_nonlinear_model_predicts_through_python_and_the_rest_compiled(kind, opts):
    """The WAC twin (RK4, m = 2 sub-steps carried through: per_period) propagates the stacked sigma points
    in Python, the moments and the fusion are compiled, its nonlinear sensors update through the numpy code:
    the numpy numbers to 1e-10 over a whole run."""
    model, sensors, nodes, pri = wac(m=2)
    model.comminution = "per_period"
    B, T = 3, 40
    rng = np.random.default_rng(8)
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.5], (B, 1)), T, model.Q, rng)
    samples = measurements(truth, sensors, {"h1": 1, "h2": 2, "h3": 1, "h4": 3}, rng)
    x0 = {l: np.tile(np.asarray(v, dtype=float), (B, 1)) for l, v in pri.items()}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    ref, comp = both(kind, opts, model, sensors, nodes, x0, P0)
    assert comp.kernel == "compiled" and "not linear" in comp.kernel_note
    lost = lost_quarter(2)
    assert_same_runs(run_group(ref, T, samples, lost), run_group(comp, T, samples, lost), f"wac {kind}")


def test_compiled_with_known_inputs_time_varying_weights_and_run_chunks():
    """u through B_d, this tick's weights (set_current_weights) and a batch split into parts give the numpy
    numbers too."""
    model, sensors, nodes, (x0, P0), samples, T = three_inertia_case(B=3, T=30)
    common = dict(nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, chunk=8)  # 4 nodes: parts of 2 runs
    ref = build_group("info_diffusion", options={"kernel": "numpy"}, **common)
    comp = build_group("info_diffusion", options={"kernel": "compiled"}, **common)
    assert type(comp).__name__ == "RunChunks" and comp.kernel == "compiled"
    rng = np.random.default_rng(9)
    us = rng.standard_normal((T, 3, model.n_u))
    ids, valid = ref.neighbour_table()
    K, L = ids.shape[1], len(nodes)
    W = rng.random((T, K, 3, L)) * valid.T[None, :, None, :]
    out = []
    for g in (ref, comp):
        xs = []
        for t in range(T):
            if t:
                g.predict(t, us[t])
            g.update(t, samples(t))
            g.set_current_weights(W[t] if t % 2 else None)
            g.exchange(t, 0, np.ones((K, 3, L), dtype=bool))
            xs.append(np.array(g.estimate()[0]))
        out.append((np.stack(xs), g.estimate()[1]))
    close(out[1][0], out[0][0], "x")
    close(out[1][1], out[0][1], "P")


def test_delayed_messages_take_the_numpy_stale_path_on_the_same_state():
    """A round with stale messages (ages > 0) is fused by the inherited numpy code on the compiled group's
    state: the same numbers as the numpy group."""
    model, sensors, nodes, (x0, P0), samples, T = three_inertia_case(B=2, T=30)
    ref, comp = both("info_diffusion", {}, model, sensors, nodes, x0, P0)
    ids, valid = ref.neighbour_table()
    K, L = ids.shape[1], len(nodes)
    rng = np.random.default_rng(4)
    ages = rng.integers(0, 3, size=(T, K, 2, L))
    ages[:, 0] = 0
    res = []
    for g in (ref, comp):
        for t in range(T):
            if t:
                g.predict(t, None)
            g.update(t, samples(t))
            g.exchange(t, 0, np.ones((K, 2, L), dtype=bool), ages[t] if t > 2 else None)
        res.append(g.estimate())
    close(res[1][0], res[0][0], "x")
    close(res[1][1], res[0][1], "P")


@pytest.mark.parametrize("kind", ["isolated", "state_diffusion", "info_diffusion", "wac_ukf", "centralized"])
def test_failures_are_detected_and_reported_as_in_numpy(kind):
    """Non-finite measurements (run 1, node 2, tick 6: NaN; run 0, node 1, tick 8: inf) fail those node-runs
    with the same Failure records; the failed runs keep their last estimate (their neighbours still receive
    it), and every other run goes on with the numpy numbers."""
    model, sensors, nodes, (x0, P0), samples, T = three_inertia_case(B=3, T=20)

    def bad(t):
        s = {k: np.array(v, dtype=float) for k, v in samples(t).items()}
        if t == 6:
            s["s2"][1] = np.nan
        if t == 8:
            s["s1"][0] = np.inf
        return s

    ref, comp = both(kind, {}, model, sensors, nodes, x0, P0)
    o_ref, o_comp = run_group(ref, T, bad, no_loss), run_group(comp, T, bad, no_loss)
    f_ref = [(f.node, f.tick, f.run, f.matrix, f.detail) for f in ref.failures]
    f_comp = [(f.node, f.tick, f.run, f.matrix, f.detail) for f in comp.failures]
    assert sorted(f_comp) == sorted(f_ref)
    a, b = (0, 0) if kind == "centralized" else (2, 1)  # centralized: one node 0 holding every sensor
    assert {(a, 6, 1, "y[s2]", "non-finite measurement"), (b, 8, 0, "y[s1]", "non-finite measurement")} <= set(f_ref)
    x_ref, x_comp = o_ref[0], o_comp[0]
    assert np.isfinite(x_comp).all()  # never a silent NaN: the failed runs keep their last estimate
    np.testing.assert_array_equal(o_comp[2], o_ref[2])
    close(x_comp, x_ref, "x")
    close(o_comp[1], o_ref[1], "P")


def test_a_fused_information_matrix_that_is_not_positive_definite_is_a_failure():
    """Weights that make the fused P^{-1} indefinite (node 1 in run 0: 0.5, -3 and 4 for itself and its
    neighbours 2 and 3, which measure other outputs) fail that receiver-run as 'Omega_fused' in both kernels."""
    model, sensors, nodes, (x0, P0), samples, T = three_inertia_case(B=2, T=4)
    fails = []
    for kern in ("numpy", "compiled"):
        g = build_group(
            "info_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"kernel": kern}
        )
        ids, valid = g.neighbour_table()
        K, L = ids.shape[1], len(nodes)
        W = np.where(valid.T[:, None, :], 0.5, 0.0) * np.ones((K, 2, L))
        W[1, 0, 0], W[2, 0, 0] = -3.0, 4.0
        g.update(0, samples(0))
        g.set_current_weights(W)
        g.exchange(0, 0, np.ones((K, 2, L), dtype=bool))
        x, P, div = g.estimate()
        assert div[0, 0] and not div[1].any() and np.isfinite(x).all()
        fails.append([(f.node, f.tick, f.run, f.matrix) for f in g.failures])
    assert fails[0] == fails[1] == [(1, 0, 0, "Omega_fused")]


@pytest.mark.parametrize("kind", ["isolated", "info_diffusion", "centralized"])
def test_a_predicted_covariance_that_is_not_positive_definite_is_a_failure(kind):
    """A process noise made indefinite after construction (Q = -100 I) makes every P^- fail its Cholesky
    factorization at tick 1: 'P_pred' failures in both kernels, the tick-0 estimates kept (finite)."""
    model, sensors, nodes, (x0, P0), samples, T = three_inertia_case(B=2, T=3)
    out = []
    for kern in ("numpy", "compiled"):
        g = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"kernel": kern})
        g.model = copy.copy(model)
        g.model.Q = -100.0 * np.eye(6)
        ids, _ = g.neighbour_table()
        d = np.ones((ids.shape[1], 2, len(nodes)), dtype=bool)
        for t in range(T):
            if t:
                g.predict(t, None)
            g.update(t, samples(t))
            for r in range(g.rounds):
                g.exchange(t, r, d)
            if t == 0:
                x_first = np.array(g.estimate()[0])
        x, P, div = g.estimate()
        assert div.all() and np.isfinite(x).all()
        np.testing.assert_array_equal(x, x_first)
        out.append(sorted((f.node, f.tick, f.run, f.matrix, f.detail) for f in g.failures))
    assert out[0] == out[1] and {f[1:4] for f in out[0]} == {(1, 0, "P_pred"), (1, 1, "P_pred")}


# ------------------------------------------------------------------------------------------- selection
def test_the_default_is_compiled_where_supported_and_numpy_otherwise(monkeypatch):
    monkeypatch.delenv("DCUKF_KERNEL", raising=False)
    model, sensors, nodes, (x0, P0), _, _ = three_inertia_case(B=1, T=1)
    for kind in COMPILED:
        g = build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
        assert g.kernel == "compiled" and isinstance(g, CompiledStages), kind
    g = build_group("hinf", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"theta": 30.0})
    assert g.kernel == "numpy" and "no compiled kernel" in g.kernel_note
    g = build_group(
        "state_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"fusion_weights": "ci"}
    )
    assert g.kernel == "numpy" and "fusion_weights = 'ci'" in g.kernel_note
    wm, ws, wn, pri = wac(m=1)
    wx0 = {l: np.tile(pri[l], (1, 1)) for l in pri}
    wP0 = {l: np.eye(2)[None] for l in pri}
    g = build_group("info_diffusion", nodes=wn, model=wm, sensors=ws, x0=wx0, P0=wP0)  # twin, nonlinear sensors
    assert g.kernel == "compiled" and "update runs the numpy group's code: sensor 'h1' is not linear" in g.kernel_note
    assert "(TwinModel) propagates the sigma points in Python" in g.kernel_note
    g = build_group("info_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    assert g.kernel_note == ""
    n = MAX_N + 2  # a large linear model: LAPACK's and BLAS's job
    big = LinearModel(0.9 * np.eye(n), 0.01 * np.eye(n), 0.1)
    bs = {"y": SensorModel.linear("y", np.eye(n)[:1], [[0.1]])}
    g = build_group(
        "isolated",
        nodes=[NodeConfig(1, (1,), {}, ("y",))],
        model=big,
        sensors=bs,
        x0={1: np.zeros((1, n))},
        P0={1: np.eye(n)[None]},
    )
    assert g.kernel == "numpy" and f"n = {n} > {MAX_N}" in g.kernel_note


def test_the_environment_variable_picks_the_kernel_and_the_option_wins(monkeypatch):
    model, sensors, nodes, (x0, P0), _, _ = three_inertia_case(B=1, T=1)
    kw = dict(nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0)
    monkeypatch.setenv("DCUKF_KERNEL", "numpy")
    assert build_group("isolated", **kw).kernel == "numpy"
    assert build_group("isolated", options={"kernel": "compiled"}, **kw).kernel == "compiled"
    monkeypatch.setenv("DCUKF_KERNEL", "gpu")
    with pytest.raises(BlockError, match="DCUKF_KERNEL = 'gpu': valid are 'auto', 'numpy', 'compiled'"):
        build_group("isolated", **kw)


def test_asking_for_compiled_where_it_is_not_available_is_an_error_naming_why(monkeypatch):
    monkeypatch.delenv("DCUKF_KERNEL", raising=False)
    wm, ws, wn, pri = wac(m=2)
    wm.comminution = "per_substep"  # two sub-steps, fresh points each: not compiled
    wx0 = {l: np.tile(pri[l], (1, 1)) for l in pri}
    wP0 = {l: np.eye(2)[None] for l in pri}
    with pytest.raises(
        BlockError,
        match=r"estimator 'isolated': kernel = 'compiled' is not available here: "
        r"process model with m = 2 sub-steps in the 'per_substep' reading",
    ):
        build_group("isolated", nodes=wn, model=wm, sensors=ws, x0=wx0, P0=wP0, options={"kernel": "compiled"})
    model, sensors, nodes, (x0, P0), _, _ = three_inertia_case(B=1, T=1)
    with pytest.raises(BlockError, match="estimator 'subspace': kernel = 'compiled' .* has no compiled kernel"):
        build_group("subspace", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"kernel": "compiled"})
    with pytest.raises(BlockError, match="option 'kernel'"):
        build_group("isolated", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={"kernel": "fast"})

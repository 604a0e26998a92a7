"""Sigma-point deviations (blocks.cukf): on a linear model with linear sensors the covariance stays that of
exact Kalman algebra however large the estimate grows, because the points' images are formed from A dX and
C dX, never from x + dX. The run is state-only diffusion on the three-inertia network, which diverges (the
estimates pass 1e10 by tick 22 and 1e19 by tick 80) while each node's P follows its own Riccati recursion."""

import numpy as np
import pytest

from dcukf.blocks import cukf
from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.linalg import Factor, cholesky
from dcukf.blocks.models import LinearModel
from dcukf.blocks.sensors import SensorModel
from dcukf.blocks.sigma import get_rule
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import kalman, priors, three_inertia


class AbsolutePoints(LinearModel):
    """The same linear model propagated as whole points x + dX (the arithmetic before deviations)."""

    deviations = False


def _whole_points(base, sensors):
    """The model and sensors of ``three_inertia()`` evaluated at whole points x + dX (no deviation forms)."""
    model = AbsolutePoints(base.A_d, base.Q, base.dt, B_d=base.B_d, A_c=base.A_c)
    return model, {k: SensorModel(s.name, s.h, s.R) for k, s in sensors.items()}  # no C: h(x + dX)


def _three_inertia_run(kind: str, model, sensors, T: int, seed: int, data_scale: float = 1.0):
    """(history, samples, node configs, x0, P0) of estimator ``kind`` over T ticks of a simulated B = 2 run of
    the three-inertia network, every sensor sampling every tick, the measurements scaled by ``data_scale``."""
    base, lin_sensors, nodes, _ = three_inertia()
    B = 2
    rng = np.random.default_rng(seed)
    truth = simulate(lambda x: base.propagate(x), rng.standard_normal((B, 6)), T, base.Q, rng)
    raw = measurements(truth, lin_sensors, {k: 1 for k in lin_sensors}, rng)
    samples = raw if data_scale == 1.0 else (lambda n: {s: data_scale * y for s, y in raw(n).items()})
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    blocks = build_estimator(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options={})
    return run(blocks, T, samples), samples, nodes, x0, P0


def _diverging_state_diffusion(model, sensors, T=80):
    base, lin_sensors, _, _ = three_inertia()
    h, samples, nodes, x0, P0 = _three_inertia_run("state_diffusion", model, sensors, T, seed=7)
    errs, xmax = {}, {}
    for cfg in nodes:
        _, Pk = kalman(base, lin_sensors, cfg.sensors, x0[cfg.node], P0[cfg.node], T, samples)
        scale = np.abs(Pk).max(axis=(2, 3))
        errs[cfg.node] = (np.abs(h.P[cfg.node] - Pk).max(axis=(2, 3)) / scale).max(axis=1)  # (T,)
        xmax[cfg.node] = np.abs(h.x[cfg.node]).max(axis=(1, 2))  # (T,)
    return h, errs, xmax


def test_covariance_is_exact_on_a_diverging_run():
    base, sensors, _, _ = three_inertia()
    h, errs, xmax = _diverging_state_diffusion(base, sensors)
    for l in errs:
        assert xmax[l].max() > 1e18  # the estimates diverge ...
        assert errs[l].max() < 1e-9, (l, errs[l].max())  # ... P stays exact Kalman algebra
        assert not h.diverged[l].any()
    # before: the same model and sensors evaluated at the points x + dX lose P to the cancellation
    h0, errs0, xmax0 = _diverging_state_diffusion(*_whole_points(base, sensors))
    for l in errs0:
        k = int(np.argmax(xmax0[l] >= 1e10))
        assert 1e-7 < errs0[l][k] < 1e-3, (l, errs0[l][k])  # ~1e-6 at |x| = 1e10 (measured)
    assert max(e.max() for e in errs0.values()) > 0.5  # and order one by |x| ~ 1e15
    assert any(d.any() for d in h0.diverged.values())  # where P stops being positive definite


@pytest.mark.parametrize("comminution", ["per_substep", "per_period"])
def test_prediction_of_a_huge_mean_is_exact(comminution):
    """One prediction at |x| = 1e10 with P ~ 1e-6 I: P^- = A_d P A_d^T + Q to 1e-12 relative, both readings,
    and the mean A_d x + B_d u to rounding."""
    rng = np.random.default_rng(8)
    A = 0.4 * rng.standard_normal((4, 4))
    model = LinearModel.from_continuous(
        A, 0.1, Q=1e-8 * np.eye(4), B=rng.standard_normal((4, 1)), m=4, comminution=comminution
    )
    x = 1e10 * rng.standard_normal((3, 4))
    P = 1e-6 * (np.eye(4) + 0.1 * np.ones((4, 4)))[None].repeat(3, axis=0)
    u = rng.standard_normal((3, 1, 1))
    pr = cukf.predict_model(model, u, get_rule("scaled"), x, Factor(P, cholesky(P)[0]), True)
    P_ref = model.A_d @ P @ model.A_d.T + model.Q
    np.testing.assert_allclose(pr.P, P_ref, rtol=0, atol=1e-12 * np.abs(P_ref).max())
    x_ref = x @ model.A_d.T + u[:, 0] @ model.B_d.T
    np.testing.assert_allclose(pr.x, x_ref, rtol=1e-13)
    np.testing.assert_allclose(pr.Sigma_f, 0.0, atol=1e-12 * np.abs(P_ref).max())


def _subspace_covariances(model, sensors, data_scale: float, T=40):
    """(history, max |x| per node) of the subspace filter on the three-inertia network, the measurements
    scaled by ``data_scale`` (0: all zero, so the estimates stay of the priors' size)."""
    h, _, nodes, _, _ = _three_inertia_run("subspace", model, sensors, T, seed=11, data_scale=data_scale)
    return h, {cfg.node: np.abs(h.x[cfg.node]).max() for cfg in nodes}


def test_subspace_filter_keeps_exact_covariances_on_a_diverging_run():
    """The subspace filter (reduced points mapped to x = U z + W z_uo) propagates and measures deviations too:
    its covariance does not depend on the data on a linear model, so the diverging run's P equals the P of
    a run on zero data (whose estimates stay small). The golden traces of the three-inertia scenarios
    depended on the BLAS kernel before (cancellation against |x| ~ 1e10 in the points' images)."""
    base, sensors, _, _ = three_inertia()
    h, xmax = _subspace_covariances(base, sensors, 1.0)
    ref, ref_max = _subspace_covariances(base, sensors, 0.0)
    assert min(xmax.values()) > 1e10 and max(ref_max.values()) < 10.0
    for l in xmax:
        scale = np.abs(ref.P[l]).max(axis=(2, 3), keepdims=True)
        err = (np.abs(h.P[l] - ref.P[l]) / scale).max()
        assert err < 1e-9, (l, err)
    # before: whole points x + dX, the covariance lost to the cancellation
    h0, _ = _subspace_covariances(*_whole_points(base, sensors), 1.0)
    worst = max((np.abs(h0.P[l] - ref.P[l]) / np.abs(ref.P[l]).max(axis=(2, 3), keepdims=True)).max() for l in xmax)
    assert worst > 1e-7, worst

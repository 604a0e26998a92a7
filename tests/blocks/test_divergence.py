"""A covariance that stops being positive definite marks that run diverged, records node / tick / run /
matrix, freezes the run at its last accepted estimate and leaves the other runs untouched."""

import numpy as np
import pytest

from dcukf.blocks.estimators import build_estimator
from dcukf.blocks.linalg import cholesky
from dcukf.blocks.models import LinearModel
from blocks_test_driver import measurements, run, simulate
from blocks_test_networks import priors, three_inertia


class Poisoned(LinearModel):
    """The three-inertia model, except that at call ``at`` the centre sigma point of run ``b`` is thrown far
    away: with the scaled rule at n = 6 the centre weight is -1, so the propagated spread becomes indefinite."""

    def __init__(self, base, b, at, value=1e3):
        super().__init__(base.A_d, base.Q, base.dt, B_d=base.B_d, A_c=base.A_c)
        self.b, self.at, self.value, self.calls = b, at, value, 0

    def propagate_deviations(self, x, dX, u=None):  # the filters propagate a linear model's deviations
        x0, Y = super().propagate_deviations(x, dX, u)
        self.calls += 1
        if self.calls == self.at:
            Y = Y.copy()
            Y[self.b, 0] += self.value
        return x0, Y


@pytest.mark.parametrize(
    "kind,value,matrix",
    [
        ("isolated", 1e3, "P_pred"),
        ("info_diffusion", 1e3, "P_pred"),
        ("wac_ukf", np.nan, "x_pred"),
        ("hinf", 1e3, "P_pred"),
    ],
)
def test_broken_covariance_diverges_that_run_only(kind, value, matrix):
    base, sensors, nodes, _ = three_inertia()
    B, T, bad_tick = 4, 30, 12
    rng = np.random.default_rng(6)
    truth = simulate(lambda x: base.propagate(x), rng.standard_normal((B, 6)), T, base.Q, rng)
    samples = measurements(truth, sensors, {"s1": 2, "s3": 2, "s2": 3, "s4": 3}, rng)
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    opts = {"theta": 50.0} if kind == "hinf" else {}
    ref = run(build_estimator(kind, nodes=nodes, model=base, sensors=sensors, x0=x0, P0=P0, options=opts), T, samples)
    poisoned = Poisoned(base, b=2, at=bad_tick, value=value)  # node 1, its prediction of tick bad_tick, run 2
    # node 1's model is swapped for the poisoned one (weights are resolved over the whole node set)
    blocks = build_estimator(kind, nodes=nodes, model=base, sensors=sensors, x0=x0, P0=P0, options=opts)
    blocks[0].model = poisoned
    h = run(blocks, T, samples)
    b1 = blocks[0]
    fails = b1.failures
    assert len(fails) == 1
    f = fails[0]
    assert (f.node, f.tick, f.run) == (1, bad_tick, 2)
    assert f.matrix == matrix  # a NaN point is caught first as a non-finite predicted state
    # the diverged flag: that run only, from the failing tick on
    np.testing.assert_array_equal(h.diverged[1][:bad_tick], False)
    np.testing.assert_array_equal(h.diverged[1][bad_tick:], np.tile([False, False, True, False], (T - bad_tick, 1)))
    # the frozen estimate is the last accepted one (finite, positive definite) and never changes afterwards
    for l in h.x:
        assert np.all(np.isfinite(h.x[l])) and np.all(np.isfinite(h.P[l]))
    np.testing.assert_array_equal(h.x[1][bad_tick:, 2], np.broadcast_to(h.x[1][bad_tick - 1, 2], (T - bad_tick, 6)))
    assert cholesky(h.P[1][-1])[1].all()
    # the other runs are exactly those of the un-poisoned network
    keep = [0, 1, 3]
    for l in h.x:
        np.testing.assert_allclose(h.x[l][:, keep], ref.x[l][:, keep], rtol=0, atol=0)
        np.testing.assert_allclose(h.P[l][:, keep], ref.P[l][:, keep], rtol=0, atol=0)
    # diagnostics of the diverged run are NaN, the others finite
    d = h.diag[1][bad_tick]
    assert np.all(np.isnan(d["F"][2])) and np.all(np.isfinite(d["F"][[0, 1, 3]]))
    # nobody else failed
    for blk in blocks[1:]:
        assert blk.failures == [] and not blk.estimate().diverged.any()


def test_non_finite_measurement_diverges_that_run():
    base, sensors, nodes, _ = three_inertia()
    B = 3
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    blk = build_estimator("isolated", nodes=nodes, model=base, sensors=sensors, x0=x0, P0=P0)[0]
    y = np.zeros((B, 1))
    y[1] = np.inf
    blk.update(0, {"s1": y})
    assert blk.estimate().diverged.tolist() == [False, True, False]
    assert blk.failures[0].matrix == "y[s1]" and blk.failures[0].run == 1
    np.testing.assert_array_equal(blk.estimate().x[1], x0[1][1])

"""Process models: exact ZOH, python-control StateSpace, RK4 twin, linearization, sensor Jacobians."""

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models import LinearModel, TwinModel, noise_covariance, zoh
from dcukf.blocks.sensors import SensorModel, stack
from dcukf.plants.three_inertia import twin as ti
from dcukf.plants.wac import twin as wac_twin


def test_from_continuous_matches_exact_discretization():
    A, Bu, C = ti.matrices()
    Ad, Gamma, Q = ti.discretize(0.05, sigma_w=0.02)
    m = LinearModel.from_continuous(A, 0.05, sigma_w=0.02, B=Bu)
    np.testing.assert_allclose(m.A_d, Ad, atol=1e-14)
    np.testing.assert_allclose(m.Q, Q, atol=1e-16)
    np.testing.assert_allclose(m.B_d, Gamma @ Bu, atol=1e-14)


def test_from_statespace_picks_known_and_noise_inputs():
    sys = ti.linear_system()
    m = LinearModel.from_statespace(
        sys, 0.05, known_inputs=["u1", "u2", "u3"], noise_inputs=[f"w{i}" for i in range(1, 7)], sigma_w=0.02
    )
    Ad, Gamma, Q = ti.discretize(0.05, sigma_w=0.02)
    np.testing.assert_allclose(m.A_d, Ad, atol=1e-14)
    np.testing.assert_allclose(m.Q, Q, atol=1e-16)
    assert m.n_u == 3 and m.state_names == ti.SPEC.state_names
    with pytest.raises(BlockError, match="'u9' is not an input"):
        LinearModel.from_statespace(sys, 0.05, known_inputs=["u9"], Q=Q)
    import control

    dsys = control.ss(Ad, np.eye(6), np.eye(6), 0, dt=0.05)
    md = LinearModel.from_statespace(dsys, 0.05, Q=Q, known_inputs=[])
    np.testing.assert_allclose(md.A_d, Ad)
    with pytest.raises(BlockError, match="discrete system has dt"):
        LinearModel.from_statespace(dsys, 0.1, Q=Q)


def test_twin_rk4_converges_to_exact_flow():
    A, Bu, _ = ti.matrices()
    dt = 0.05
    Ad, Bd = zoh(A, Bu, dt)
    Q = noise_covariance(A, dt, 0.02)
    rng = np.random.default_rng(0)
    X = rng.standard_normal((4, 13, 6))
    u = rng.standard_normal((4, 1, 3))
    exact = X @ Ad.T + u @ Bd.T
    errs = []
    for m in (1, 2, 4):
        tw = TwinModel.from_plant(ti.SPEC, dt, Q, m=m)
        errs.append(np.abs(tw.propagate(X, u) - exact).max())
    assert errs[2] < 1e-9
    assert errs[0] / errs[1] > 12 and errs[1] / errs[2] > 12  # fourth order: error ratio 2^4 = 16
    tw = TwinModel.from_plant(ti.SPEC, dt, Q, m=4)
    np.testing.assert_allclose(tw.linearize(np.zeros(6)), Ad, atol=1e-8)
    np.testing.assert_allclose(tw.linearize(rng.standard_normal((3, 6))), np.broadcast_to(Ad, (3, 6, 6)), atol=1e-8)


def test_twin_wac_matches_plant_vector_field_and_validates():
    Q = 0.01 * np.diag([1e-4, 1e-2])
    tw = TwinModel.from_plant(wac_twin.SPEC, 0.1, Q, m=1)
    x = np.array([[0.3, -0.2]])
    h = 0.1
    f = lambda x: wac_twin.f(x)
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    np.testing.assert_allclose(tw.propagate(x), x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-15)
    with pytest.raises(BlockError, match="unknown parameters"):
        TwinModel.from_plant(wac_twin.SPEC, 0.1, Q, params={"g": 9.81})
    with pytest.raises(BlockError, match="positive semidefinite"):
        TwinModel.from_plant(wac_twin.SPEC, 0.1, -Q)
    with pytest.raises(BlockError, match=r"Q must be \(2, 2\)"):
        TwinModel.from_plant(wac_twin.SPEC, 0.1, np.eye(3))
    with pytest.raises(BlockError, match="sub-steps m = 0"):
        TwinModel.from_plant(wac_twin.SPEC, 0.1, Q, m=0)


def test_sensor_models_and_jacobians():
    s1 = SensorModel.from_plant(wac_twin.SPEC, "h1", 0.01)
    x = np.array([[0.7, -0.4], [1.2, 0.3]])
    J = s1.jacobian(x)
    np.testing.assert_allclose(J[:, 0, 0], np.sin(x[:, 0]) + x[:, 0] * np.cos(x[:, 0]), rtol=1e-8)
    np.testing.assert_allclose(J[:, 0, 1], 0.0, atol=1e-10)
    st = stack([s1, SensorModel.from_plant(wac_twin.SPEC, "h3", 0.09)])
    assert st.p == 2 and st.name == "h1+h3"
    np.testing.assert_allclose(st.R, np.diag([0.01, 0.09]))
    np.testing.assert_allclose(st.h(x), np.stack([x[:, 0] * np.sin(x[:, 0]), x[:, 1] ** 2], -1))
    np.testing.assert_allclose(st.jacobian(x)[:, 1], np.stack([0 * x[:, 0], 2 * x[:, 1]], -1), atol=1e-8)
    with pytest.raises(BlockError, match="not channels of plant 'wac'"):
        SensorModel.from_plant(wac_twin.SPEC, "h9", 0.01)
    with pytest.raises(BlockError, match="positive definite"):
        SensorModel.linear("bad", [[1.0, 0.0]], [[0.0]])

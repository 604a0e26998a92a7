"""The numpy twins: vectorization over batch shapes, the linear matrices, and the exact ZOH discretization."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from dcukf.plants.registry import builtin_plants, get_plant
from dcukf.plants.errors import PlantError
from dcukf.plants.three_inertia import twin as ti


@pytest.mark.parametrize("name", sorted(builtin_plants()))
def test_vector_field_and_sensors_vectorize(name):
    spec = get_plant(name)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(3, 4, spec.n))
    U = rng.normal(size=(3, 4, len(spec.inputs))) if spec.inputs else None
    W = rng.normal(size=(3, 4, spec.n))
    batch = spec.f(X, U, W, spec.default_params())
    assert batch.shape == X.shape
    for i in range(3):
        for j in range(4):
            one = spec.f(X[i, j], None if U is None else U[i, j], W[i, j], spec.default_params())
            np.testing.assert_allclose(batch[i, j], one, rtol=1e-15, atol=1e-15)
    Y = spec.h(spec.channel_names, X)
    assert Y.shape == (3, 4, len(spec.channels))
    np.testing.assert_allclose(Y[1, 2], spec.h(spec.channel_names, X[1, 2]))


def test_wac_equations():
    spec = get_plant("wac")
    x = np.array([0.7, -0.3])
    np.testing.assert_allclose(spec.f(x, None, None, {"a": 2.0, "b": 0.5}), [-0.3, -2 * np.sin(0.7) + 0.15])
    np.testing.assert_allclose(spec.h(("h1", "h2", "h3", "h4"), x), [0.7 * np.sin(0.7), 0.4, 0.09, -0.3])


def test_three_inertia_linear_system_matches_f():
    sys = ti.linear_system()
    rng = np.random.default_rng(1)
    x, u, w = rng.normal(size=6), rng.normal(size=3), rng.normal(size=6)
    np.testing.assert_allclose(sys.A @ x + sys.B @ np.r_[u, w], ti.f(x, u, w), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(sys.C @ x, ti.SPEC.h(ti.CHANNELS, x), rtol=1e-14, atol=1e-14)
    assert list(sys.output_labels) == list(ti.CHANNELS)


def test_exact_zoh_discretization():
    dt, sigma = 0.05, np.array([0.02, 0.01, 0.03, 0.02, 0.05, 0.02])
    Ad, Gamma, Q = ti.discretize(dt, sigma)
    A = ti.matrices()[0]
    np.testing.assert_allclose(Ad, scipy.linalg.expm(A * dt), rtol=1e-13, atol=1e-15)
    quad = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(A * s), 0.0, dt, epsabs=1e-15)[0]
    np.testing.assert_allclose(Gamma, quad, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(Q, Gamma @ np.diag(sigma**2) @ Gamma.T, rtol=1e-14, atol=1e-20)
    assert np.array_equal(Q, Q.T) and np.linalg.eigvalsh(Q)[0] > 0  # full rank
    # noise held over the period: one exact step equals integrating dx/dt = A x + w
    x0, w = np.arange(6.0) / 10, np.full(6, 0.3)
    sol = scipy.integrate.solve_ivp(lambda t, x: A @ x + w, (0, dt), x0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Ad @ x0 + Gamma @ w, sol.y[:, -1], rtol=1e-9, atol=1e-12)


def test_unknown_plant_names_the_valid_ones():
    with pytest.raises(
        PlantError,
        match=r"unknown built-in plant 'wax'; did you mean 'wac'\? valid: power_grid_14, "
        r"power_grid_39, power_grid_npcc, three_inertia, wac",
    ):
        get_plant("wax")

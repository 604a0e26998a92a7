"""The composed SSP system as the filters' process model (blocks/models/system.py): the drive's five Model
Exchange FMUs, evaluated in the topological order of their connections, give the monolithic three-inertia
vector field, one-period map and sensor outputs to 1e-10, vectorized over sigma points; from a scenario,
model kind 'fmu' on an SSP plant is this model."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.fmu import FMUModel
from dcukf.blocks.models.system import SystemModel
from dcukf.cosim.config.files import read_scenario
from dcukf.cosim.run.assembly import process_model, truth_fmu
from dcukf.cosim.run.resolve import parse_scenario
from dcukf.plants.build import build_fmu
from dcukf.plants.drive.system import build_system
from dcukf.plants.three_inertia import twin

MONO = ["th1", "omega1", "th2", "omega2", "th3", "omega3"]
SYS = [f"inertia{i}.{v}" for i in (1, 2, 3) for v in ("th", "omega")]
Q = 1e-4 * np.eye(6)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    return build_system(cache_dir=tmp_path_factory.mktemp("system_model_cache"))


@pytest.fixture(scope="module")
def points():
    return np.random.default_rng(23).normal(size=(4, 13, 6))  # (nodes, sigma points, n)


def test_composed_model_equals_the_monolithic_twin(archive, points, tmp_path):
    sm = SystemModel(archive, 0.05, Q, m=3)
    mono = FMUModel(build_fmu("three_inertia", cache_dir=tmp_path), 0.05, Q, m=3, states=MONO)
    try:
        assert sm.state_names == tuple(SYS) and sm.n == 6
        dx = sm.derivatives(points)
        assert dx.shape == points.shape
        np.testing.assert_allclose(dx, twin.f(points), rtol=0, atol=1e-10)
        np.testing.assert_allclose(sm.propagate(points), mono.propagate(points), rtol=0, atol=1e-10)
        y = sm.outputs(points, ["shaft1.twist", "inertia2.omega", "shaft2.tau_b"])
        A, _, C = twin.matrices()
        np.testing.assert_allclose(y[..., 0], points @ C[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(y[..., 1], points[..., 3], rtol=0, atol=1e-12)
        # shaft2's torque on inertia 3 is J3 domega3/dt (J3 = 1)
        np.testing.assert_allclose(y[..., 2], points @ A[5], rtol=0, atol=1e-12)
    finally:
        sm.close()
        mono.close()


def test_known_inputs_and_another_state_order(archive, points):
    order = SYS[::-1]
    sm = SystemModel(archive, 0.05, Q, states=order, inputs=["inertia2.u"], params={"inertia2.J": 4.0})
    try:
        u = np.full(points.shape[:-1] + (1,), 0.7)
        dx = sm.derivatives(points[..., ::-1], u)[..., ::-1]  # back to the monolithic order
        want = twin.f(points, np.concatenate([0 * u, u, 0 * u], axis=-1), params={"J2": 4.0})
        np.testing.assert_allclose(dx, want, rtol=0, atol=1e-10)
    finally:
        sm.close()
    with pytest.raises(BlockError, match="every component's continuous states once"):
        SystemModel(archive, 0.05, Q, states=SYS[:5])
    with pytest.raises(BlockError, match="not a free input"):
        SystemModel(archive, 0.05, Q, inputs=["inertia1.tau_r"])


def test_model_kind_fmu_on_an_ssp_plant_is_the_composed_system(points):
    text = read_scenario("three_inertia_ssp").text
    start, end = text.index("[model]"), text.index("[initial]")
    sc = parse_scenario(text[:start] + '[model]\nkind = "fmu"\nsubsteps = 2\nQ = 1e-4\n\n' + text[end:])
    model = process_model(sc, truth_fmu(sc))
    try:
        assert isinstance(model, SystemModel) and model.m == 2
        np.testing.assert_allclose(model.derivatives(points), twin.f(points), rtol=0, atol=1e-10)
    finally:
        model.close()

"""power_grid_14_governor's components (plants/grid_governor): the composed Model Exchange system equals the
numpy composition of its twins (grid = power_grid_14 plus the governor's power on machine 1; governor
T dPg/dt = -Pg - omega1 / (omega_s R)) to 1e-10; with the governor's power held at zero the grid is
power_grid_14; the feedback damps machine 1's speed (a little)."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.blocks.models.system import SystemModel
from dcukf.plants.drive.system import build_system
from dcukf.plants.grid_governor.components import GOVERNOR, OMEGA_S, governor_f, grid_spec
from dcukf.plants.power_grid.twin import spec as power_grid_spec
from dcukf.plants.ssp import read_system

Q = 1e-6 * np.eye(11)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    return build_system("power_grid_14_governor", cache_dir=tmp_path_factory.mktemp("grid_governor_cache"))


def _composed(x: np.ndarray, T: float = 0.5, R: float = 0.05) -> np.ndarray:
    """The numpy twin of the system: x (..., 11) = [grid states (10), Pg]."""
    grid = grid_spec().f(x[..., :10], x[..., 10:11])
    gov = governor_f(x[..., 10:11], x[..., 1:2], params={"T": T, "R": R})
    return np.concatenate([grid, gov], axis=-1)


def test_the_system_reads_two_components_in_feedback(archive):
    system = read_system(archive)
    assert system.component_names == ("grid", "governor")
    assert [c.label for c in system.connections] == ["grid.omega1 -> governor.omega", "governor.Pg -> grid.Pm_gov"]
    assert system.states[-1] == "governor.Pg" and len(system.states) == 11
    assert system.component("governor").parameters == {"T": 0.5, "R": 0.05}


def test_composed_model_equals_the_twins_and_the_grid_is_power_grid_14(archive):
    x0 = np.array([0.483181, 0.0, 0.159868, 0.0, 0.153901, 0.0, 0.037897, 0.0, 0.160882, 0.0, 0.0])
    pts = x0 + 0.05 * np.random.default_rng(14).normal(size=(3, 23, 11))
    sm = SystemModel(archive, 0.02, Q, m=2)
    try:
        assert sm.state_names[-1] == "governor.Pg"
        dx = sm.derivatives(pts)
        np.testing.assert_allclose(dx, _composed(pts), rtol=0, atol=1e-10)
        np.testing.assert_allclose(sm.outputs(pts, ["governor.h_Pg"])[..., 0], pts[..., 10], rtol=0, atol=0)
    finally:
        sm.close()
    # the grid without the governor's power is the power_grid_14 plant; Pg enters omega1's equation only
    base = power_grid_spec("power_grid_14")
    grid = grid_spec()
    x = pts[..., :10]
    np.testing.assert_array_equal(grid.f(x, np.zeros(x.shape[:-1] + (1,))), base.f(x))
    gap = grid.f(x, np.full(x.shape[:-1] + (1,), 0.1)) - base.f(x)
    M1 = base.default_params()["M1"]
    np.testing.assert_allclose(gap[..., 1], OMEGA_S * 0.1 / M1, rtol=1e-14)
    assert not gap[..., [0, *range(2, 10)]].any()
    assert GOVERNOR.feedthrough is False and grid.feedthrough is False


def test_the_governor_damps_machine_1(archive):
    """One 10 s co-simulation from machine 1 off its speed: with the governor (R = 0.05) its speed settles
    faster than with a governor of no gain (R = 1e9): max |omega1| over the last 5 s measured 0.083 against
    0.105 rad/s (machine 1 swings mostly against the others, which the governor damps only a little)."""
    from fractions import Fraction

    from dcukf.cosim.core.coupling import SystemPlant, plan_coupling

    system = read_system(archive)
    x0 = np.array([[0.483181, 0.5, 0.159868, 0.0, 0.153901, 0.0, 0.037897, 0.0, 0.160882, 0.0, 0.0]])
    tails = {}
    for R in (0.05, 1e9):
        with SystemPlant(
            system, plan_coupling(system), 1, Fraction(1, 50), states=system.states, parameters={"governor.R": R}
        ) as plant:
            plant.reset(x0)
            late = []
            for k in range(1, 501):
                plant.step(k, np.zeros((1, 0)))
                if k > 250:
                    late.append(abs(plant.x[0, 1]))
            assert not plant.failed.any()
            tails[R] = max(late)
    assert tails[0.05] < 0.9 * tails[1e9], tails

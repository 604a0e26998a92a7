"""The coupling algorithm on the exact grid (cosim/core/coupling.py): the co-simulated drive converges to the
monolithic three-inertia FMU at first order in Δ for Gauss–Seidel and Jacobi; components with their own
communication steps; derived and declared orders; algebraic loops refused with the loop named."""

from __future__ import annotations

import zipfile
from fractions import Fraction

import numpy as np
import pytest

from dcukf.cosim.core.coupling import SystemPlant, algebraic_loop, plan_coupling
from dcukf.cosim.core.plant_driver import FmuPlant
from dcukf.cosim.errors import CosimError
from dcukf.plants.build import build_fmu
from dcukf.plants.drive.system import SSD_FILE, build_system
from dcukf.plants.ssp import read_system

MONO = ["th1", "omega1", "th2", "omega2", "th3", "omega3"]
X0 = np.array([[0.3, 0.1, -0.2, 0.4, 0.5, -0.3]])
FINE = 0.001  # internal RK4 step of every FMU: the integration error is far below the coupling error


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("coupling_cache")


@pytest.fixture(scope="module")
def drive(cache):
    return read_system(build_system(cache_dir=cache))


def system_plant(drive, dt, algorithm="gauss_seidel", steps=None, order=None, outputs=()):
    return SystemPlant(
        drive,
        plan_coupling(drive, algorithm, order=order, steps=steps),
        1,
        dt,
        states=drive.states,
        outputs=outputs,
        parameters={f"inertia{i}.max_step": FINE for i in (1, 2, 3)},
    )


def coupling_error(drive, cache, dt: Fraction, algorithm: str, duration: float = 5.0, steps=None) -> float:
    """max over the run of |x_system - x_monolithic| (both FMUs stepped at Δ = dt)."""
    with (
        FmuPlant(
            build_fmu("three_inertia", cache_dir=cache), 1, dt, states=MONO, parameters={"max_step": FINE}
        ) as mono,
        system_plant(drive, dt, algorithm, steps) as sp,
    ):
        mono.reset(X0)
        sp.reset(X0)
        err = 0.0
        for k in range(1, int(duration / dt) + 1):
            mono.step(k, None)
            sp.step(k, None)
            err = max(err, float(np.abs(mono.x - sp.x).max()))
        assert not sp.failures
    return err


@pytest.mark.parametrize("algorithm", ["gauss_seidel", "jacobi"])
def test_cosimulated_truth_converges_to_the_monolithic_fmu_at_first_order(drive, cache, algorithm):
    errs = [coupling_error(drive, cache, Fraction(1, d), algorithm) for d in (20, 40, 80)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(1.8 < r < 2.2 for r in ratios), (errs, ratios)  # error ~ C Δ
    assert errs[-1] < 0.1


def test_gauss_seidel_and_jacobi_differ(drive, cache):
    assert coupling_error(drive, cache, Fraction(1, 20), "gauss_seidel", 1.0) != pytest.approx(
        coupling_error(drive, cache, Fraction(1, 20), "jacobi", 1.0), rel=1e-3
    )


def test_initial_exchange_makes_feedthrough_outputs_consistent(drive):
    with system_plant(drive, Fraction(1, 20), outputs=["shaft1.twist", "shaft2.tau_b"]) as sp:
        sp.reset(X0)
        x = X0[0]
        assert sp.y[0, 0] == pytest.approx(x[0] - x[2], abs=1e-15)
        assert sp.y[0, 1] == pytest.approx(1.0 * (x[2] - x[4]) + 0.05 * (x[3] - x[5]), abs=1e-15)
        for k in range(1, 4):
            sp.step(k, None)
            assert sp.y[0, 0] == pytest.approx(sp.x[0, 0] - sp.x[0, 2], abs=1e-15)  # exchanged after the step


def test_a_component_with_a_step_of_two_base_periods_moves_on_even_ticks_only(drive, cache):
    steps = {"inertia3": 2}
    with system_plant(drive, Fraction(1, 20), steps=steps) as sp:
        sp.reset(X0)
        th3 = [sp.x[0, 4]]
        for k in range(1, 7):
            sp.step(k, None)
            th3.append(sp.x[0, 4])
    assert th3[1] == th3[0] and th3[3] == th3[2] and th3[5] == th3[4]
    assert th3[2] != th3[1] and th3[4] != th3[3]
    errs = [coupling_error(drive, cache, Fraction(1, d), "jacobi", steps=steps) for d in (20, 40)]
    assert 1.7 < errs[0] / errs[1] < 2.3  # still first order


def test_derived_and_declared_order(drive):
    plan = plan_coupling(drive)
    assert plan.order == ("inertia1", "inertia2", "inertia3", "shaft1", "shaft2")  # shafts after their inputs
    assert plan.steps == dict.fromkeys(drive.component_names, 1)
    declared = ("shaft2", "inertia3", "shaft1", "inertia2", "inertia1")
    assert plan_coupling(drive, order=declared).order == declared
    # connections into the shafts come before those reading the shafts' torques
    pos = {c.label: i for i, c in enumerate(plan.connections)}
    assert pos["inertia2.th -> shaft1.th_b"] < pos["shaft1.tau_b -> inertia2.tau_l"]


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"algorithm": "newton"}, "valid: gauss_seidel, jacobi"),
        ({"order": ["inertia1", "inertia2"]}, "must name every component once"),
        ({"steps": {"gearbox": 1}}, "not a component"),
        ({"steps": {"shaft1": 0}}, "positive integer"),
        ({"steps": {"shaft1": 1.5}}, "positive integer"),
    ],
)
def test_bad_plans(drive, kwargs, needle):
    with pytest.raises(CosimError, match=needle):
        plan_coupling(drive, **kwargs)


def test_algebraic_loop_is_refused_with_the_loop_named(drive, tmp_path):
    with zipfile.ZipFile(drive.path) as zf:
        zf.extractall(tmp_path)
    text = SSD_FILE.read_text()
    # shaft2's torque into shaft1's angle input and back: direct feed-through all around
    old = '<ssd:Connection startElement="inertia1" startConnector="th" endElement="shaft1" endConnector="th_a"/>'
    new = (
        '<ssd:Connection startElement="shaft2" startConnector="tau_a" endElement="shaft1" endConnector="th_a" '
        'suppressUnitConversion="true"/>'
    )
    old2 = '<ssd:Connection startElement="inertia2" startConnector="th" endElement="shaft2" endConnector="th_a"/>'
    new2 = (
        '<ssd:Connection startElement="shaft1" startConnector="tau_b" endElement="shaft2" endConnector="th_a" '
        'suppressUnitConversion="true"/>'
    )
    (tmp_path / "loop.ssd").write_text(text.replace(old, new).replace(old2, new2))
    looped = read_system(tmp_path / "loop.ssd")
    loop = algebraic_loop(looped)
    assert loop[0] == loop[-1] and {"shaft1.th_a", "shaft2.th_a"} <= set(loop)
    with pytest.raises(CosimError, match=r"algebraic loop .*shaft\d\.\w+ -> shaft\d\.\w+"):
        plan_coupling(looped)
    assert algebraic_loop(drive) is None


def test_set_values_changes_a_free_input_of_a_component(drive):
    # a timed event's torque u on inertia1 from tick 2: omega1 then grows at u / J1 = 0.5 rad/s2 more
    with system_plant(drive, Fraction(1, 20)) as a, system_plant(drive, Fraction(1, 20)) as b:
        zero = np.zeros((1, 6))
        a.reset(zero)
        b.reset(zero)
        for k in range(1, 5):
            if k == 3:
                b.set_values(2, {"inertia1.u": 0.5})
            a.step(k, None)
            b.step(k, None)
        assert a.x[0, 1] == 0.0
        assert 0.0 < b.x[0, 1] <= 0.5 * 0.1 + 1e-12
        with pytest.raises(CosimError, match="no variable 'torque'"):
            b.set_values(4, {"inertia1.torque": 1.0})

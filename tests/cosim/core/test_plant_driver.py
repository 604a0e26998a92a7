"""cosim.core.plant_driver.FmuPlant on the FMI layer: B instances in lockstep equal B single instances, a
failing run stops alone (and comes back at the next reset), and nothing is left behind."""

from __future__ import annotations

import zipfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from dcukf.cosim.core.plant_driver import FmuPlant
from dcukf.plants.build import build_fmu
from dcukf.plants.errors import FmiCallError, PlantError
from dcukf.plants.fmi import open_fmu, read_catalogue

DELTA = Fraction(1, 10)
OUTPUTS = ("h1", "h2", "h3", "h4")


@pytest.fixture(scope="module", params=[2, 3])
def wac(request) -> Path:
    return build_fmu("wac", fmi_version=request.param)


def plant(path: Path, batch: int) -> FmuPlant:
    return FmuPlant(path, batch, DELTA, states=("x1", "x2"), noise=("w1", "w2"), outputs=OUTPUTS, parameters={"a": 1.5})


def test_lockstep_equals_single_instances_and_reset_repeats(wac):
    rng = np.random.default_rng(0)
    B, T = 3, 25
    x0 = rng.normal(size=(B, 2))
    w = rng.normal(size=(B, T, 2)) * np.array([0.01, 0.1])
    with plant(wac, B) as p:
        runs = []
        for _ in range(2):  # the second pass reuses the instances (reset)
            p.reset(x0)
            xs, ys = [p.x.copy()], [p.y.copy()]
            for tick in range(1, T + 1):
                p.step(tick, w[:, tick - 1])
                xs.append(p.x.copy())
                ys.append(p.y.copy())
            assert not p.failed.any() and p.failures == []
            runs.append((np.array(xs), np.array(ys)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    with open_fmu(wac) as fmu:
        states, noise, outputs = fmu.refs(["x1", "x2"]), fmu.refs(["w1", "w2"]), fmu.refs(OUTPUTS)
        for b in range(B):
            with fmu.instantiate("cs", f"alone{b}") as one:
                one.initialize(0.0, {"a": 1.5, "x1": x0[b, 0], "x2": x0[b, 1]})
                for tick in range(1, T + 1):
                    one.set_reals(noise, w[b, tick - 1])
                    one.do_step((tick - 1) * 0.1, 0.1)
                np.testing.assert_array_equal(one.get_reals(states), runs[0][0][-1, b])
                np.testing.assert_array_equal(one.get_reals(outputs), runs[0][1][-1, b])


def test_a_failing_run_stops_alone_and_the_next_reset_revives_it(wac):
    x0 = np.array([[0.1, 0.0], [np.nan, 0.0], [0.2, 0.0], [0.3, 0.0]])
    with plant(wac, 4) as p:
        p.reset(x0)
        assert p.failed.tolist() == [False, True, False, False]
        (init,) = p.failures
        assert (init.run, init.tick, init.call) == (1, 0, "initialization")
        assert "returned status 3 (error) setting ['a', 'w1', 'w2', 'x1', 'x2']" in init.detail
        assert "non-finite value" in init.detail
        assert init.message(p.name).startswith(f"FMU '{p.name}', run 1: initialization failed at tick 0: ")
        p.failures.clear()
        w = np.zeros((4, 2))
        for tick in range(1, 4):
            w[3, 1] = 1e300 if tick == 2 else 0.0  # a huge noise input overflows run 3 only
            p.step(tick, w)
        assert p.failed.tolist() == [False, True, False, True]
        (blow,) = p.failures
        assert (blow.run, blow.tick) == (3, 2) and blow.call in ("doStep", "getReal", "getFloat64")
        assert "non-finite" in blow.detail
        assert np.isnan(p.x[[1, 3]]).all() and np.isnan(p.y[[1, 3]]).all()
        assert np.isfinite(p.x[[0, 2]]).all() and np.isfinite(p.y[[0, 2]]).all()
        p.reset(np.nan_to_num(x0, nan=0.4))  # every instance comes back
        assert not p.failed.any() and p.failures == []
        np.testing.assert_array_equal(p.x[:, 0], [0.1, 0.4, 0.2, 0.3])


def test_nothing_is_left_behind(wac, tmp_path, private_tmp):
    with plant(wac, 3) as p:
        assert len(list(private_tmp.iterdir())) == 1
        p.reset(np.zeros((3, 2)))
    assert list(private_tmp.iterdir()) == []
    with pytest.raises(PlantError, match=r"noise input\(s\) \['w3'\] not found; valid Real/Float64 variables: "):
        FmuPlant(wac, 2, DELTA, states=("x1", "x2"), noise=("w3",))
    assert list(private_tmp.iterdir()) == []
    token = read_catalogue(wac).token
    bad = tmp_path / "wrong_token.fmu"
    with zipfile.ZipFile(wac) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(
                item, data.replace(token.encode(), b"{0}") if item.filename == "modelDescription.xml" else data
            )
    with pytest.raises(
        FmiCallError,
        match=r"FMU 'wrong_token.fmu', instance 'run0': fmi.Instantiate\w* failed "
        r"\(it returned NULL\): .*does not match",
    ):
        plant(bad, 2)
    assert list(private_tmp.iterdir()) == []

"""The Model Exchange FMU process model against the numpy twins (both built-in plants, FMI 2.0 and 3.0), its
configuration errors, and that it leaves no temporary folder behind."""

import re
import tempfile
import zipfile

import numpy as np
import pytest

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models import TwinModel
from dcukf.blocks.models.fmu import FMUModel
from dcukf.plants import build
from dcukf.plants.fmi import read_catalogue
from dcukf.plants.three_inertia import twin as ti
from dcukf.plants.wac import twin as wt


@pytest.fixture(scope="module", params=[2, 3])
def fmus(request):
    return {name: build.build_fmu(name, fmi_version=request.param) for name in ("wac", "three_inertia")}


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """The temporary folder of this test alone (tempfile.tempdir), so leftovers are counted exactly."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def edited_description(src, dst, edit):
    """A copy of the FMU ``src`` whose modelDescription.xml text is passed through ``edit``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, edit(data.decode()).encode() if item.filename == "modelDescription.xml" else data)
    return dst


def test_wac_fmu_matches_twin(fmus):
    Q = np.diag([1e-6, 1e-4])
    rng = np.random.default_rng(0)
    X = rng.standard_normal((3, 5, 2))
    for params in (None, {"a": 1.5, "b": 0.1}):
        fm = FMUModel(fmus["wac"], 0.1, Q, m=3, params=params)
        tw = TwinModel.from_plant(wt.SPEC, 0.1, Q, m=3, params=params)
        np.testing.assert_allclose(fm.propagate(X), tw.propagate(X), rtol=1e-13, atol=1e-14)
        assert fm.evaluations == 4 * 3 * X.shape[0] * X.shape[1]
        fm.close()
    # the parameters really reach the FMU
    a = FMUModel(fmus["wac"], 0.1, Q, params={"a": 3.0}).propagate(X)
    b = FMUModel(fmus["wac"], 0.1, Q).propagate(X)
    assert np.abs(a - b).max() > 1e-3


def test_three_inertia_fmu_with_inputs_and_state_order(fmus):
    A, Bu, _ = ti.matrices()
    Q = 1e-4 * np.eye(6)
    rng = np.random.default_rng(1)
    X = rng.standard_normal((2, 13, 6))
    u = rng.standard_normal((2, 1, 3))
    fm = FMUModel(fmus["three_inertia"], 0.05, Q, m=2, inputs=("u1", "u2", "u3"))
    tw = TwinModel.from_plant(ti.SPEC, 0.05, Q, m=2)
    np.testing.assert_allclose(fm.propagate(X, u), tw.propagate(X, u), rtol=1e-12, atol=1e-13)
    # a permuted state order is mapped onto the FMU's continuous-state order
    order = ("omega3", "th1", "omega1", "th3", "th2", "omega2")
    perm = [ti.SPEC.state_names.index(s) for s in order]
    fp = FMUModel(fmus["three_inertia"], 0.05, Q, m=2, states=order, inputs=("u1", "u2", "u3"))
    np.testing.assert_allclose(fp.propagate(X[..., perm], u), tw.propagate(X, u)[..., perm], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(fm.linearize(np.zeros(6)), tw.linearize(np.zeros(6)), atol=1e-8)


def test_fmu_model_errors(fmus, tmp_path):
    Q = np.eye(2)
    with pytest.raises(BlockError, match="'u7' is not an input"):
        FMUModel(fmus["wac"], 0.1, Q, inputs=("u7",))
    with pytest.raises(BlockError, match="do not match the FMU's continuous states"):
        FMUModel(fmus["wac"], 0.1, Q, states=("x1", "x3"))
    with pytest.raises(BlockError, match="file not found"):
        FMUModel(tmp_path / "none.fmu", 0.1, Q)
    with pytest.raises(BlockError, match=r"Q must be \(2, 2\)"):
        FMUModel(fmus["wac"], 0.1, np.eye(3))


def test_estimator_on_the_fmu_model_equals_the_twin(fmus):
    from dcukf.blocks.estimators import build_estimator
    from blocks_test_driver import measurements, run, simulate
    from blocks_test_networks import wac

    model, sensors, nodes, pri = wac(m=2)
    fm = FMUModel(fmus["wac"], model.dt, model.Q, m=2)
    B, T = 2, 12
    rng = np.random.default_rng(4)
    truth = simulate(lambda x: model.propagate(x), np.tile([1.0, 0.0], (B, 1)), T, model.Q, rng)
    samples = measurements(truth, sensors, {}, rng)
    x0 = {l: np.tile(pri[l], (B, 1)) for l in pri}
    P0 = {l: np.tile(np.eye(2), (B, 1, 1)) for l in pri}
    a = run(build_estimator("info_diffusion", nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0), T, samples)
    b = run(build_estimator("info_diffusion", nodes=nodes, model=fm, sensors=sensors, x0=x0, P0=P0), T, samples)
    for l in a.x:
        np.testing.assert_allclose(b.x[l], a.x[l], rtol=1e-10, atol=1e-12)


def test_fmu_outputs_match_the_twin_channels(fmus):
    fm = FMUModel(fmus["wac"], 0.1, np.eye(2))
    X = np.random.default_rng(5).standard_normal((3, 5, 2))
    y = fm.outputs(X, ["h1", "h2", "h3", "h4"])
    np.testing.assert_allclose(y, wt.SPEC.h(("h1", "h2", "h3", "h4"), X), rtol=1e-14, atol=1e-15)
    with pytest.raises(BlockError, match="not Real/Float64 variables"):
        fm.outputs(X, ["h9"])


def test_fmu_model_leaves_nothing_behind_and_says_what_is_wrong(fmus, tmp_path, private_tmp):
    wac = fmus["wac"]
    fm = FMUModel(wac, 0.1, np.eye(2))
    assert [p.name[:10] for p in private_tmp.iterdir()] == ["dcukf-fmu-"]
    fm.close()
    fm.close()  # idempotent
    assert list(private_tmp.iterdir()) == []
    with pytest.raises(BlockError, match="'u7' is not an input"):
        FMUModel(wac, 0.1, np.eye(2), inputs=("u7",))
    assert list(private_tmp.iterdir()) == []
    cs_only = edited_description(
        wac,
        tmp_path / "cs_only.fmu",
        lambda s: re.sub(r"<ModelExchange\b[^>]*/>|<ModelExchange\b.*?</ModelExchange>", "", s, flags=re.S),
    )
    with pytest.raises(BlockError, match="not a Model Exchange FMU .*; it offers Co-Simulation"):
        FMUModel(cs_only, 0.1, np.eye(2))
    token = read_catalogue(wac).token
    wrong = edited_description(wac, tmp_path / "wrong_token.fmu", lambda s: s.replace(token, "{0}"))
    with pytest.raises(BlockError) as info:
        FMUModel(wrong, 0.1, np.eye(2), instance_name="filter")
    text = str(info.value)
    assert "\n" not in text and re.search(
        r"FMU 'wrong_token.fmu', instance 'filter': fmi.Instantiate\w* failed "
        r"\(it returned NULL\): .*'\{0\}' does not match",
        text,
    ), text
    assert list(private_tmp.iterdir()) == []

"""The drive's component FMUs (plants/drive): built without compiler warnings for FMI 2.0 and 3.0 (CS + ME),
the shaft's outputs declared to depend on its inputs, and both computing their twins' equations."""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from dcukf.plants.build import build_spec_fmu
from dcukf.plants.drive.components import INERTIA, SHAFT, shaft_torques
from dcukf.plants.drive.system import SSD_FILE, build_system
from dcukf.plants.fmi import open_fmu


@pytest.fixture(scope="module")
def component_fmus(tmp_path_factory):
    cache = tmp_path_factory.mktemp("drive_cache")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a compiler warning fails the build
        return {(s.name, v): build_spec_fmu(s, v, cache_dir=cache) for s in (INERTIA, SHAFT) for v in (2, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_shaft_declares_feedthrough_and_inertia_does_not(component_fmus, version):
    def deps(name):
        with zipfile.ZipFile(component_fmus[(name, version)]) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        assert root.find("CoSimulation") is not None and root.find("ModelExchange") is not None
        if version == 2:
            names = [sv.get("name") for sv in root.find("ModelVariables")]
            return {
                names[int(u.get("index")) - 1]: {names[int(i) - 1] for i in u.get("dependencies").split()}
                for u in root.find("ModelStructure/Outputs")
            }
        vr = {v.get("valueReference"): v.get("name") for v in root.find("ModelVariables")}
        return {
            vr[o.get("valueReference")]: {vr[i] for i in o.get("dependencies").split()}
            for o in root.find("ModelStructure").findall("Output")
        }

    shaft = deps("shaft")
    assert set(shaft) == {"tau_a", "tau_b", "twist"}
    assert all(d == {"th_a", "omega_a", "th_b", "omega_b"} for d in shaft.values())
    inertia = deps("inertia")
    assert inertia == {"th": {"th"}, "omega": {"omega"}}


@pytest.mark.parametrize("version", [2, 3])
def test_shaft_outputs_follow_its_inputs_at_once(component_fmus, version):
    u = np.array([0.3, -0.2, -0.1, 0.5])
    with open_fmu(component_fmus[("shaft", version)]) as f:
        inst = f.instantiate("cs").initialize(0.0, {"k": 2.0, "d": 0.1})
        inst.set_reals(f.refs(["th_a", "omega_a", "th_b", "omega_b"]), u)
        y = inst.get_reals(f.refs(["tau_a", "tau_b", "twist"]))
    np.testing.assert_allclose(y, shaft_torques(u, {"k": 2.0, "d": 0.1}), rtol=0, atol=1e-15)
    assert y[1] == pytest.approx(2.0 * 0.4 + 0.1 * (-0.7), abs=1e-15)


@pytest.mark.parametrize("version", [2, 3])
def test_inertia_integrates_constant_torque_exactly(component_fmus, version):
    # RK4 is exact on th(t) = th0 + omega0 t + a t^2 / 2 with a = (tau_l + tau_r + u) / J
    with open_fmu(component_fmus[("inertia", version)]) as f:
        inst = f.instantiate("cs").initialize(
            0.0, {"J": 2.0, "th": 0.1, "omega": -0.3, "tau_l": 0.5, "tau_r": -0.2, "u": 0.1}
        )
        inst.do_step(0.0, 0.5)
        x = inst.get_reals(f.refs(["th", "omega"]))
    a, t = 0.4 / 2.0, 0.5
    np.testing.assert_allclose(x, [0.1 - 0.3 * t + a * t * t / 2, -0.3 + a * t], rtol=0, atol=1e-14)


def test_built_in_system_archive_holds_the_ssd_and_both_fmus(tmp_path):
    path = build_system(cache_dir=tmp_path)
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/inertia.fmu", "resources/shaft.fmu"]
        assert zf.read("SystemStructure.ssd") == SSD_FILE.read_bytes()
    assert build_system(cache_dir=tmp_path) == path  # cached: same name, not rebuilt

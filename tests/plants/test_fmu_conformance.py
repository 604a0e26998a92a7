"""The built FMUs conform to FMI (fmpy's validator, fmutool -check), expose the contract's variable names, and
run in fmpy's simulate_fmu for both interfaces and both FMI versions; plants.fmu_info describes any FMU."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from dcukf.plants.errors import PlantError
from dcukf.plants.fmi import read_catalogue
from dcukf.plants.fmu_info import describe
from dcukf.plants.registry import get_plant
from plants_fmi_helpers import PLANTS, THIRD_PARTY_MD, VERSIONS

# the contract of docs/architecture.md, written out independently of the PlantSpecs
CONTRACT = {
    "wac": {
        "states": ["x1", "x2"],
        "params": ["a", "b"],
        "inputs": [],
        "noise": ["w1", "w2"],
        "outputs": ["h1", "h2", "h3", "h4"],
    },
    "three_inertia": {
        "states": ["th1", "omega1", "th2", "omega2", "th3", "omega3"],
        "params": ["J1", "J2", "J3", "k1", "k2", "d1", "d2"],
        "inputs": ["u1", "u2", "u3"],
        "noise": ["w1", "w2", "w3", "w4", "w5", "w6"],
        "outputs": ["h_th12", "h_omega2", "h_th23", "h_th13", "h_omega3"],
    },
}


def fmutool() -> str:
    exe = Path(sys.executable).parent / "fmutool"
    found = str(exe) if exe.exists() else shutil.which("fmutool")
    if not found:
        pytest.fail("fmutool (PyPI fmu-manipulation-toolbox, test extra) is not installed")
    return found


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", PLANTS)
def test_fmpy_validation_finds_no_problem(fmus, name, version):
    assert validate_fmu(str(fmus[(name, version)])) == []


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", PLANTS)
def test_fmutool_check_passes(fmus, name, version):
    proc = subprocess.run(
        [fmutool(), "-input", str(fmus[(name, version)]), "-check"], capture_output=True, text=True, timeout=120
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert f"This FMU seems to be compliant with FMI-{version}.0" in log, log
    assert f"No semantic error against the FMI-{version} standard" in log, log
    assert "ERROR" not in log, log


def test_fmutool_check_can_fail(fmus, tmp_path):
    """The checker really checks: a model description with a parameter lacking its start value is refused."""
    src = fmus[("wac", 2)]
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'<Real unit="1/s2" start="1.0" />', b'<Real unit="1/s2" />')
                assert b'<Real unit="1/s2" />' in data
            zout.writestr(item, data)
    proc = subprocess.run([fmutool(), "-input", str(broken), "-check"], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert validate_fmu(str(broken)) != []


@pytest.mark.parametrize("name", PLANTS)
def test_variable_names_units_and_descriptions(fmus, name):
    spec = get_plant(name)
    want = CONTRACT[name]
    described = {}
    for version in VERSIONS:
        cat = read_catalogue(fmus[(name, version)])
        by = cat.variables
        assert list(cat.names("output")) == want["states"] + want["outputs"]
        assert list(cat.names("parameter")) == want["params"] + ["max_step"]
        assert list(cat.names("input")) == want["inputs"] + want["noise"]
        assert cat.names("independent") == ("time",)
        assert cat.n_continuous_states == len(want["states"]) and cat.n_event_indicators == 0
        assert [d.name for d in cat.derivatives] == [f"der({s})" for s in want["states"]]
        assert list(cat.states) == want["states"]
        assert [n for n, v in by.items() if v.state] == want["states"]
        assert all(by[d.name].value_reference == d.value_reference for d in cat.derivatives)
        for nm in want["states"] + want["params"] + want["inputs"] + want["noise"] + want["outputs"]:
            assert by[nm].description, nm
        for v in (*spec.states, *spec.params, *spec.inputs):  # start values and units from the twin's SPEC
            assert float(by[v.name].start) == v.default and by[v.name].unit == v.unit
        for c in spec.channels:
            assert by[c.name].unit == c.unit and by[c.name].start is None
        assert by["max_step"].variability == "tunable" and float(by["max_step"].start) == 0.01
        assert all(by[p].variability == "tunable" for p in want["params"])
        assert all(by[s].initial == "exact" for s in want["states"])  # settable start values
        assert all(v.real for v in by.values()) and {v.type for v in by.values()} == {
            "Real" if version == 2 else "Float64"
        }
        described[version] = [
            (v.name, v.value_reference, v.causality, v.variability, v.start, v.unit) for v in by.values()
        ]
    assert described[2] == described[3]  # identical names and value references in both FMI versions


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", PLANTS)
def test_simulate_fmu_runs_both_interfaces(fmus, name, version, interface):
    spec = get_plant(name)
    x0 = np.linspace(0.2, 1.0, spec.n)
    start = dict(zip(spec.state_names, x0))
    res = simulate_fmu(
        str(fmus[(name, version)]),
        fmi_type=interface,
        start_values=start,
        stop_time=5.0,
        output_interval=0.05,
        relative_tolerance=1e-10,
    )
    assert res["time"][-1] == pytest.approx(5.0)
    ref = solve_ivp(lambda t, x: spec.f(x), (0.0, 5.0), x0, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    final = np.array([res[s][-1] for s in spec.state_names])
    np.testing.assert_allclose(final, ref, atol=1e-6)
    np.testing.assert_allclose(
        np.array([res[c][-1] for c in spec.channel_names]), spec.h(spec.channel_names, final), atol=1e-12
    )


# ---------------------------------------------------------------------------------------------- fmu_info


def variable_rows(text: str) -> dict[str, list[str]]:
    """Rows of the 'Variables' table of a description, by variable name (cells split on whitespace)."""
    section = text.split("Variables (", 1)[1].split("Parameters (", 1)[0]
    return {ln.split()[0]: ln.split() for ln in section.splitlines()[3:] if ln.strip()}


@pytest.mark.parametrize("version", VERSIONS)
def test_describe_our_fmus(fmus, version):
    text = describe(fmus[("three_inertia", version)])
    assert f"FMI version: {version}.0" in text
    assert "Co-Simulation (modelIdentifier three_inertia" in text and "Model Exchange (modelIdentifier" in text
    lines = variable_rows(text)
    assert lines["J1"][:6] == ["J1", "Float64" if version == 3 else "Real", "parameter", "tunable", "1.0", "kg.m2"]
    assert lines["h_th13"][1:4] == (["Float64"] if version == 3 else ["Real"]) + ["output", "continuous"]
    assert lines["u2"][2:6] == ["input", "continuous", "0.0", "N.m"]
    assert "Parameters (8):" in text and "Variables (35):" in text


def test_describe_a_third_party_fmu(tmp_path):
    path = tmp_path / "counter.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", THIRD_PARTY_MD)
    text = describe(path)
    assert "FMI version: 2.0" in text and "Model name: Counter" in text and "someone else" in text
    assert "Co-Simulation (modelIdentifier counter)" in text and "Model Exchange" not in text
    rows = variable_rows(text)
    assert rows["n"][:5] == ["n", "Integer", "output", "discrete", "3"]
    assert rows["gain"][:6] == ["gain", "Real", "parameter", "fixed", "2.5", "m"]
    assert rows["on"][:5] == ["on", "Boolean", "input", "discrete", "true"]
    assert "Parameters (1):" in text


def test_describe_refuses_what_is_not_an_fmu(tmp_path):
    with pytest.raises(PlantError, match="FMU file not found: .*missing.fmu"):
        describe(tmp_path / "missing.fmu")
    text_file = tmp_path / "notes.fmu"
    text_file.write_text("hello")
    with pytest.raises(PlantError, match="not an FMU: an FMU is a zip archive"):
        describe(text_file)
    empty_zip = tmp_path / "empty.fmu"
    with zipfile.ZipFile(empty_zip, "w") as zf:
        zf.writestr("readme.txt", "no model description")
    with pytest.raises(PlantError, match="has no modelDescription.xml"):
        describe(empty_zip)
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(broken, "w") as zf:
        zf.writestr("modelDescription.xml", "<fmiModelDescription")
    with pytest.raises(PlantError, match="cannot read the modelDescription.xml"):
        describe(broken)
    with pytest.raises(PlantError, match="directory without modelDescription.xml"):
        describe(tmp_path)

"""``[plant] ssp = ...`` in a scenario: the built-in three_inertia_ssp loads with its system's state names,
noise on free inputs only, sensors on component.variable outputs, the duration from the SSD's default
experiment when the scenario gives none, and every bad key a clear error naming the key."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from dcukf.cosim.config.files import read_scenario
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.run.resolve import load_scenario, parse_scenario
from dcukf.plants.drive.system import SSD_FILE

TEXT = read_scenario("three_inertia_ssp").text


def test_builtin_ssp_scenario_loads():
    sc = load_scenario("three_inertia_ssp")
    pl = sc.plant
    assert pl.ssp is not None and pl.ssp.suffix == ".ssp" and pl.builtin is None and pl.fmu is None
    assert pl.state == tuple(f"inertia{i}.{v}" for i in (1, 2, 3) for v in ("th", "omega"))
    assert pl.noise_names == tuple(f"inertia{i}.w{j}" for i in (1, 2, 3) for j in (1, 2))
    assert (pl.coupling, pl.order, dict(pl.steps)) == ("gauss_seidel", None, {})
    assert [s.outputs for s in sc.sensors] == [
        ("shaft1.twist",),
        ("inertia2.omega",),
        ("shaft2.twist",),
        ("shaft1.twist", "inertia3.omega"),
    ]
    assert pl.label == f"SSP system '{pl.ssp.name}'"


def edited(old: str, new: str) -> str:
    assert re.search(old, TEXT, flags=re.M), old
    return re.sub(old, new, TEXT, count=1, flags=re.M)


@pytest.mark.parametrize(
    "old, new, key, needle",
    [
        (r'^coupling = "gauss_seidel".*$', 'coupling = "newton"', "plant.coupling", "gauss_seidel"),
        (
            r'^coupling = "gauss_seidel".*$',
            'coupling = "jacobi"\norder = ["inertia1"]',
            "plant.order",
            "must name every component of",
        ),
        (r'^coupling = "gauss_seidel".*$', "steps = { gearbox = 2 }", "plant.steps.gearbox", "shaft1"),
        (r'^coupling = "gauss_seidel".*$', "steps = { shaft1 = 0 }", "plant.steps.shaft1", ""),
        (r'^ssp = "three_inertia_drive".*$', 'ssp = "gearbox"', "plant.ssp", "neither a built-in SSP system"),
        (r'^ssp = "three_inertia_drive".*$', 'ssp = "missing.ssp"', "plant.ssp", "SSP file not found"),
        (
            r'^ssp = "three_inertia_drive".*$',
            'ssp = "three_inertia_drive"\nbuiltin = "three_inertia"',
            "plant",
            "exactly one of",
        ),
        (r'^"inertia1.w1" = 0.02$', '"inertia1.tau_r" = 0.02', "plant.noise.inertia1.tau_r", "inertia1.tau_l"),
        (r'^outputs = \["shaft1.twist"\] .*$', 'outputs = ["shaft1.speed"]', "sensors", "shaft1.speed"),
    ],
)
def test_bad_ssp_keys(old, new, key, needle):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(edited(old, new))
    assert info.value.key.startswith(key), (info.value.key, str(info.value))
    assert needle in str(info.value)


def test_coupling_keys_only_for_systems():
    text = read_scenario("three_inertia_multirate").text.replace(
        'builtin = "three_inertia"', 'builtin = "three_inertia"\ncoupling = "jacobi"'
    )
    with pytest.raises(ScenarioError, match="only for SSP systems"):
        parse_scenario(text)


def test_ssd_path_relative_to_the_scenario_default_experiment_and_a_loop_refused(tmp_path):
    sc = load_scenario("three_inertia_ssp")
    with zipfile.ZipFile(sc.plant.ssp) as zf:
        zf.extractall(tmp_path / "drive")
    text = edited(r"^duration = 60.0 .*$", "").replace(
        'ssp = "three_inertia_drive"', 'ssp = "drive/SystemStructure.ssd"'
    )
    path = tmp_path / "mine.toml"
    path.write_text(text)
    mine = load_scenario(path)
    assert mine.plant.ssp == (tmp_path / "drive" / "SystemStructure.ssd").resolve()
    assert float(mine.duration) == 60.0  # the SSD's DefaultExperiment stopTime
    looped = SSD_FILE.read_text().replace(
        '<ssd:Connection startElement="inertia1" startConnector="th" endElement="shaft1" endConnector="th_a"/>',
        '<ssd:Connection startElement="shaft1" startConnector="tau_a" endElement="shaft1" endConnector="th_a" '
        'suppressUnitConversion="true"/>',
    )
    (tmp_path / "drive" / "loop.ssd").write_text(looped)
    path.write_text(text.replace("SystemStructure.ssd", "loop.ssd"))
    with pytest.raises(ScenarioError, match=r"algebraic loop .*shaft1\.tau_a -> shaft1\.th_a -> shaft1\.tau_a"):
        load_scenario(path)
    assert Path(mine.plant.ssp).is_file()

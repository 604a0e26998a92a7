"""A log names its FMU by file name and SHA-256, never by a folder: two copies of the same scenario and FMU in
two different folders give byte-identical MCAP logs (same seed)."""

from __future__ import annotations

import hashlib
import re
import shutil

import pytest

from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.config.files import builtin_source
from dcukf.logs.reader import read


def _copy_of_scenario_and_fmu(folder, fmu):
    folder.mkdir()
    shutil.copyfile(fmu, folder / "plant.fmu")
    text, _ = builtin_source("wac_single_rate")
    text, n = re.subn(r'builtin = "wac"\n(fmi_version = 2\n)?', 'fmu = "plant.fmu"\nstate = ["x1", "x2"]\n', text)
    text, m = re.subn(r'\[model\]\nkind = "twin"', '[model]\nkind = "fmu"', text)  # the FMU's own Model Exchange
    assert n == m == 1
    (folder / "scenario.toml").write_text(text)
    return folder / "scenario.toml"


def test_same_scenario_and_fmu_in_two_folders_give_identical_logs(tmp_path, monkeypatch):
    build = pytest.importorskip("dcukf.plants.build")
    fmu = build.build_fmu("wac", fmi_version=2)
    logs = []
    for name in ("a", "elsewhere/b"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        scenario = _copy_of_scenario_and_fmu(tmp_path / name, fmu)
        monkeypatch.chdir(tmp_path / name)
        res = run_campaign(scenario, overrides={"runs": 2, "duration": "2"}, out=tmp_path / name / "out", workers=1)
        assert not res.failed and sorted(res.logs) == [0, 1]
        logs.append(res.logs)
    for k in (0, 1):
        assert logs[0][k].read_bytes() == logs[1][k].read_bytes(), f"run {k}: the logs differ"
    meta = read(logs[0][0]).metadata
    assert meta["fmu.plant.fmu.sha256"] == hashlib.sha256(fmu.read_bytes()).hexdigest()
    assert not [k for k in meta if k.startswith("fmu.") and not k.endswith(".sha256")]
    assert not [v for v in meta.values() if str(tmp_path) in v or str(fmu.parent) in v]


def test_builtin_plant_log_names_the_fmu_file_only(tmp_path):
    res = run_campaign(
        "wac_single_rate", overrides={"runs": 1, "duration": "1", "estimators": ["isolated"]}, out=tmp_path, workers=1
    )
    meta = read(res.logs[0]).metadata
    (key,) = [k for k in meta if k.startswith("fmu.")]
    assert re.fullmatch(r"fmu\.wac-fmi2-[0-9a-f]{16}\.fmu\.sha256", key) and re.fullmatch(r"[0-9a-f]{64}", meta[key])
    # no folder anywhere: the only values with a '/' are the exact base period and units such as rad/s
    assert not [v for k, v in meta.items() if "/" in v and k not in ("base_period", "units")]
    assert meta["units"] == "x1=rad,x2=rad/s,h1=rad,h3=rad2/s2,h4=rad/s"


def test_same_text_in_two_folders_uses_each_folder_s_fmu(tmp_path, monkeypatch):
    """Identical scenario text (so the same hash) next to two different FMU files: each campaign runs and logs
    its own folder's FMU (nothing assembled for one folder is reused for the other)."""
    build = pytest.importorskip("dcukf.plants.build")
    fmus = {"a": build.build_fmu("wac", fmi_version=2), "b": build.build_fmu("wac", fmi_version=3)}
    for name, fmu in fmus.items():
        scenario = _copy_of_scenario_and_fmu(tmp_path / name, fmu)
        monkeypatch.chdir(tmp_path / name)
        res = run_campaign(
            scenario,
            overrides={"runs": 1, "duration": "1", "estimators": ["isolated"]},
            out=tmp_path / name / "out",
            workers=1,
        )
        meta = read(res.logs[0]).metadata
        assert meta["fmu.plant.fmu.sha256"] == hashlib.sha256(fmu.read_bytes()).hexdigest(), name

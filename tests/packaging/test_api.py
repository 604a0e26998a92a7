"""The public API of ``import dcukf``: scenarios from a name, a file or TOML text with overrides; campaigns of
a ``Scenario`` object (in this process and on worker processes, resumable) with per-run records and log paths;
``dcukf --version``; behaviour outside a checkout."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dcukf
from dcukf.cosim.campaign.engines import ScenarioSource
from dcukf.commands import golden
from dcukf.studies import reproduce
from dcukf.commands.cli import main
from dcukf.cosim.errors import CosimError, ScenarioError

ROOT = Path(__file__).resolve().parents[2]
SHORT = dict(runs=3, duration="2", estimators=["isolated", "info_diffusion_im"])


def _same(a, b) -> None:
    assert [r.run for r in a.records] == [r.run for r in b.records]
    for ra, rb in zip(a.records, b.records):
        assert ra.data.keys() == rb.data.keys()
        for name in ra.data:
            for key, value in ra.data[name].items():
                np.testing.assert_array_equal(value, rb.data[name][key], err_msg=f"run {ra.run} {name} {key}")


@pytest.fixture(scope="module")
def by_name():
    return dcukf.run_campaign("wac_multirate", overrides=SHORT, workers=1, log_level="none")


def test_version(capsys):
    assert isinstance(dcukf.__version__, str) and dcukf.__version__.count(".") == 2
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"dcukf {dcukf.__version__}"


def test_import_dcukf_is_cheap_and_lists_its_api():
    code = "import sys, dcukf; print('numpy' in sys.modules, 'dcukf.cosim' in sys.modules); print(dir(dcukf))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    first, listed = r.stdout.splitlines()
    assert first == "False False"
    for name in ("load_scenario", "run_campaign", "read_log", "list_scenarios", "Scenario", "CampaignResult"):
        assert name in listed
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        dcukf.nope  # noqa: B018


def test_load_scenario_from_name_file_and_text_with_overrides(tmp_path):
    sc = dcukf.load_scenario("wac_multirate")
    path = tmp_path / "mine.toml"
    path.write_text(sc.text)
    from_file = dcukf.load_scenario(path, **SHORT, seed=5, log="none")
    from_text = dcukf.load_scenario(sc.text, **SHORT, seed=5, log="none")
    for s in (from_file, from_text):
        assert (s.hash, s.runs, s.seed, s.log, float(s.duration)) == (sc.hash, 3, 5, "none", 2.0)
        assert [e.name for e in s.estimators] == SHORT["estimators"]
    assert from_file.path == path and from_text.path is None
    with pytest.raises(
        ScenarioError,
        match="valid: power_grid_14, power_grid_14_governor, power_grid_14_subspace, power_grid_39, power_grid_npcc, three_inertia_multirate",
    ):
        dcukf.load_scenario("no_such_scenario")
    with pytest.raises(ScenarioError, match="runs"):
        dcukf.load_scenario("wac_multirate", runs=0)


def test_builtin_name_is_not_hidden_by_a_folder_of_that_name(tmp_path, monkeypatch):
    (tmp_path / "wac_multirate").mkdir()
    monkeypatch.chdir(tmp_path)
    assert dcukf.load_scenario("wac_multirate").name == "wac_multirate"


def test_campaign_of_a_scenario_object_equals_the_campaign_of_its_name(by_name, tmp_path):
    sc = dcukf.load_scenario("wac_multirate", **SHORT)
    res = dcukf.run_campaign(sc, workers=1, out=tmp_path, log_level="estimates")
    _same(by_name, res)
    assert res.scenario.hash == sc.hash and dict(res.scenario.overrides) == dict(sc.overrides)
    assert sorted(res.logs) == [0, 1, 2] and res.logs[1] == tmp_path / "logs" / "run0001.mcap"
    data = dcukf.read_log(res.logs[1])
    assert data.metadata["run"] == "1" and data.topics["/truth"]["x"].shape == (21, 2)
    assert res.record(2).run == 2
    with pytest.raises(KeyError, match="finished runs: \\[0, 1, 2\\]"):
        res.record(7)
    # overrides given to run_campaign apply on top of the object's own
    fewer = dcukf.run_campaign(sc, overrides={"runs": 2}, workers=1, log_level="none")
    assert [r.run for r in fewer.records] == [0, 1] and fewer.scenario.overrides["duration"] == "2"


def test_scenario_object_from_text_on_worker_processes(by_name):
    sc = dcukf.load_scenario(dcukf.load_scenario("wac_multirate").text, **SHORT)
    source = ScenarioSource.of(sc)
    assert source.path is None and source.overrides["estimators"] == tuple(SHORT["estimators"])
    res = dcukf.run_campaign(sc, workers=2, batch=1, log_level="none")
    assert not res.failed
    _same(by_name, res)


def test_resume_with_a_scenario_object(tmp_path):
    sc = dcukf.load_scenario("wac_multirate", **SHORT)
    first = dcukf.run_campaign(sc.with_overrides(runs=2), workers=1, out=tmp_path, log_level="none")
    assert [r.run for r in first.records] == [0, 1]
    ticks = []
    more = dcukf.run_campaign(sc, workers=1, out=tmp_path, log_level="none", resume=True, progress=ticks.append)
    assert [r.run for r in more.records] == [0, 1, 2] and sum(ticks) == sc.grid.ticks  # only run 2 ran
    with pytest.raises(CosimError, match="seed 1 there, 9 here"):  # another seed: refused
        dcukf.run_campaign(sc.with_overrides(seed=9), workers=1, out=tmp_path, log_level="none", resume=True)
    other = dcukf.run_campaign(
        sc.with_overrides(seed=9), workers=1, out=tmp_path, log_level="none", force=True, progress=ticks.append
    )
    assert sum(ticks) == 4 * sc.grid.ticks and other.scenario.seed == 9  # cleared: all ran


def test_text_scenario_run_from_another_folder_is_refused(tmp_path, monkeypatch):
    fmu = pytest.importorskip("dcukf.plants.build").build_fmu("wac", 2)
    text = re.sub(
        r'builtin = "wac"\nfmi_version = 2\n',
        'fmu = "plant.fmu"\nstate = ["x1", "x2"]\n',
        dcukf.load_scenario("wac_single_rate").text,
    ).replace('kind = "twin"', 'kind = "fmu"')
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        shutil.copyfile(fmu, tmp_path / name / "plant.fmu")
    monkeypatch.chdir(tmp_path / "a")
    sc = dcukf.load_scenario(text, runs=1, duration="1", estimators=["isolated"], log="none")
    monkeypatch.chdir(tmp_path / "b")
    with pytest.raises(CosimError, match="loaded in another working directory"):
        dcukf.run_campaign(sc, workers=1)
    monkeypatch.chdir(tmp_path / "a")
    assert not dcukf.run_campaign(sc, workers=1).failed


def test_run_campaign_rejects_other_types():
    with pytest.raises(CosimError, match="needs a Scenario, a built-in scenario name or a path"):
        dcukf.run_campaign(42)  # type: ignore[arg-type]


def test_outside_a_checkout_golden_says_so_and_reproduce_has_no_commit(monkeypatch):
    assert golden.golden_dir() == ROOT / "tests" / "golden"
    monkeypatch.setattr(golden, "checkout_root", lambda: None)
    with pytest.raises(CosimError, match="tests/golden/ of a dcukf checkout"):
        golden.golden_dir()
    assert reproduce._git_commit(None) == "unknown"
    if (ROOT / ".git").exists():
        assert reproduce._git_commit(ROOT) != "unknown"

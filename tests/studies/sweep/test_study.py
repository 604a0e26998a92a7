"""`dcukf study`: the dotted-key setter on a scenario's raw TOML, the study file and what it refuses, the variant
files (rerunnable scenarios; n/a estimators), the verdict rule on synthetic figures, and a tiny study end to
end on three_inertia_multirate (report, plots, intervals, determinism, resume, the CLI)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest
import tomlkit

from dcukf.commands.cli import main
from dcukf.studies.sweep import build_points, parse_study, read_study, set_key, set_keys, study
from dcukf.studies.sweep.definition import builtin_studies, parse_cli_value
from dcukf.studies.sweep.keys import get_key
from dcukf.studies.sweep.runner import Figures, PointResult
from dcukf.studies.sweep.verdict import GRACEFUL, NOT_GRACEFUL, NOT_JUDGED, verdict
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.run.resolve import load_scenario

SCENARIO = "three_inertia_multirate"
TOY = """# a comment that must survive
name = "toy"
runs = 4
[network]
nodes = [1, 2]
links = { model = "ideal" }   # inline
[[estimators]]
name = "a"
kind = "isolated"
[[estimators]]
name = "b"
kind = "state_diffusion"
options = { rule = "scaled" }
"""


# ------------------------------------------------------------------------------------------- key setter
def test_set_nested_and_inline_tables_keep_comments() -> None:
    doc = tomlkit.parse(TOY)
    set_key(doc, "network.links.p", 0.25)  # into an inline table
    set_key(doc, "network.topology.model", "bernoulli")  # a missing table is created
    set_key(doc, "runs", 7)
    set_key(doc, "metrics.steady_after", 3)  # a missing top-level table
    text = tomlkit.dumps(doc)
    data = tomllib.loads(text)
    assert data["network"]["links"] == {"model": "ideal", "p": 0.25}
    assert data["network"]["topology"] == {"model": "bernoulli"}
    assert data["runs"] == 7 and data["metrics"]["steady_after"] == 3
    assert "# a comment that must survive" in text and "# inline" in text


def test_set_on_arrays_of_estimator_tables() -> None:
    doc = tomlkit.parse(TOY)
    assert set_key(doc, "estimators.*.fusion_weights", "ci") == 2  # an option of every estimator
    assert set_key(doc, "estimators[1].options.rule", "julier") == 1
    assert set_key(doc, "estimators.a.options.diagnostics", False) == 1  # by name
    data = tomllib.loads(tomlkit.dumps(doc))
    a, b = data["estimators"]
    assert a["options"] == {"fusion_weights": "ci", "diagnostics": False}
    assert b["options"] == {"rule": "julier", "fusion_weights": "ci"}
    assert a["name"] == "a" and a["kind"] == "isolated"  # own keys untouched
    assert get_key(tomlkit.dumps(doc), "estimators.*.fusion_weights") == ["ci", "ci"]


@pytest.mark.parametrize(
    "path, words",
    [
        ("name.x", ["'name' is the string", "not a table"]),
        ("network.links.model.x", ["'network.links.model'", "not a table"]),
        ("network", ["'network' is a table"]),
        ("estimators[5].kind", ["index 5 out of range", "2 tables"]),
        ("estimators.zzz.options.rule", ["no estimator named 'zzz'", "a, b"]),
        ("network[*].x", ["'network' is not an array of tables"]),
        ("estimators[*]", ["must name a key"]),
        ("a..b", ["not a key step"]),
        ("a.b c", ["not a key step"]),
    ],
)
def test_setter_refuses_impossible_paths(path: str, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as e:
        set_keys(TOY, [(path, 1)])
    assert e.value.key == path
    for w in words:
        assert w in str(e.value), (path, str(e.value))


def test_unknown_scenario_key_is_named_with_the_variant_file(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text(
        f'sweep = "network.links.jitter"\nvalues = [1, 2]\nscenarios = ["{SCENARIO}"]\nruns = 2\n'
        f'[set]\n"network.links.model" = "bernoulli"\n'
    )
    with pytest.raises(ScenarioError) as e:
        build_points(read_study(f), tmp_path / "out")
    msg = str(e.value)
    assert e.value.key == "network.links.jitter" and "unknown bernoulli link-model key 'jitter'" in msg
    assert "00_1/scenario.toml" in msg and "study 's'" in msg
    f.write_text(f'sweep = "network.flavour"\nvalues = [1, 2]\nscenarios = ["{SCENARIO}"]\nruns = 2\n')
    with pytest.raises(ScenarioError, match=r"network\.flavour: unknown key 'flavour'"):
        build_points(read_study(f), tmp_path / "out2")


# ------------------------------------------------------------------------------------------- study file
def test_builtin_studies_parse() -> None:
    assert {"delays", "switching", "weights", "loss"} <= set(builtin_studies())
    d = read_study("delays")
    assert d.key == "network.links.ticks" and d.values == (0, 1, 2, 3, 4, 5)
    assert dict(d.fixed) == {"network.links.model": "delay"}
    assert d.scenarios == ("three_inertia_multirate", "power_grid_14") and d.numeric
    s = read_study("switching")
    assert dict(s.fixed) == {"network.topology.model": "bernoulli"} and s.values[0] == 1.0 and s.values[-1] == 0.5
    w = read_study("weights")
    assert w.key == "estimators.*.fusion_weights" and not w.numeric
    assert w.values == ("fixed", "ci", "ci_trace", "ci_det", "inverse_trace", "innovation")
    q = read_study("loss").quick()
    assert (q.runs, q.duration) == (3, 5.0)


@pytest.mark.parametrize(
    "text, key, words",
    [
        ('sweep = "a.b"\nvalues = [1]\nscenarios = ["x"]\nruns = 2\nbogus = 1\n', "bogus", ["unknown key 'bogus'"]),
        ('values = [1]\nscenarios = ["x"]\nruns = 2\n', "", ["missing required key 'sweep'"]),
        ('sweep = "a.b"\nvalues = [1]\nscenarios = ["x"]\nruns = 1\n', "runs", [">= 2"]),
        ('sweep = "a.b"\nvalues = []\nscenarios = ["x"]\nruns = 2\n', "values", ["at least one value"]),
        ('sweep = "a.b"\nvalues = [1, 1]\nscenarios = ["x"]\nruns = 2\n', "values", ["repeated"]),
        ('sweep = "a.b"\nvalues = [[1]]\nscenarios = ["x"]\nruns = 2\n', "values[0]", ["number, string or boolean"]),
        ('sweep = "a.b"\nvalues = [1]\nscenarios = []\nruns = 2\n', "scenarios", ["at least one scenario"]),
        ('sweep = "a..b"\nvalues = [1]\nscenarios = ["x"]\nruns = 2\n', "sweep", ["dotted scenario key"]),
        ('sweep = "a.b"\nvalues = [1]\nscenarios = ["x"]\nruns = 2\n[set]\n"a.b" = 3\n', "set.a.b", ["swept key"]),
        (
            'sweep = "a.b"\nvalues = [1]\nscenarios = ["x"]\nruns = 2\n[quick]\nsteps = 3\n',
            "quick.steps",
            ["unknown key 'steps'", "runs, duration"],
        ),
        ('sweep = "a.b"\nvalues = [1]\nscenarios = ["x"]\nruns = 2\nduration = -1.0\n', "duration", ["> 0"]),
    ],
)
def test_study_file_errors(text: str, key: str, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as e:
        parse_study(text, "mystudy.toml")
    assert e.value.file == "mystudy.toml"
    if key:
        assert e.value.key == key, str(e.value)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_unknown_builtin_study_lists_the_valid_ones() -> None:
    with pytest.raises(ScenarioError, match=r"unknown built-in study 'delay'; did you mean 'delays'\?.*loss"):
        read_study("delay")


def test_cli_values() -> None:
    assert parse_cli_value("2") == 2 and parse_cli_value("0.5") == 0.5 and parse_cli_value("true") is True
    assert parse_cli_value("ci_det") == "ci_det" and parse_cli_value('"x"') == "x"


# ------------------------------------------------------------------------------------------- points
def test_points_are_rerunnable_scenarios(tmp_path: Path) -> None:
    d = read_study("loss").quick().with_changes(values=(0.0, 0.3), scenarios=(SCENARIO,))
    (sp,) = build_points(d, tmp_path)
    assert [p.value for p in sp.points] == [0.0, 0.3]
    for p in sp.points:
        sc = load_scenario(p.file)  # what `dcukf run <file>` loads
        assert sc.network.links == "bernoulli" and sc.network.link_values["p"] == p.value
        assert sc.runs == 3 and float(sc.grid.duration) == 5.0
        assert p.file.parent == p.folder and p.file.read_text().startswith("# Variant of scenario")
        assert not p.na and p.estimators == sp.estimators


def test_na_marking_for_an_estimator_option(tmp_path: Path) -> None:
    f = tmp_path / "w.toml"
    f.write_text(
        f'sweep = "estimators.*.fusion_weights"\nvalues = ["fixed", "ci", "no_such_rule"]\n'
        f'scenarios = ["{SCENARIO}"]\nruns = 2\nestimators = ["isolated", "state_diffusion"]\n'
    )
    (sp,) = build_points(read_study(f), tmp_path / "out")
    fixed, ci, bogus = sp.points
    assert sp.estimators == ("isolated", "state_diffusion")
    for p in (fixed, ci):
        assert p.estimators == ("state_diffusion",) and set(p.na) == {"isolated"}
        assert "unknown isolated option 'fusion_weights'" in p.na["isolated"]
        data = tomllib.loads(p.file.read_text())
        assert [e["name"] for e in data["estimators"]] == ["state_diffusion"]
        assert data["estimators"][0]["options"]["fusion_weights"] == p.value
    assert bogus.file is None and set(bogus.na) == {"isolated", "state_diffusion"}
    assert "'no_such_rule' is not valid" in bogus.na["state_diffusion"]
    # a key no estimator takes at any value is an error, not a study of n/a
    f.write_text(f'sweep = "estimators.*.fusion_weight"\nvalues = ["fixed"]\nscenarios = ["{SCENARIO}"]\nruns = 2\n')
    with pytest.raises(
        ScenarioError,
        match=r"no estimator of scenario three_inertia_multirate takes any of the "
        r"values",
    ):
        build_points(read_study(f), tmp_path / "out2")


# ------------------------------------------------------------------------------------------- verdict
def _pt(value, index, **figs) -> PointResult:
    return PointResult(value, index, {n: f for n, f in figs.items()}, 0.0, {})


def test_verdict_rule() -> None:
    ok = lambda r, d=0: Figures("e", runs=5, diverged=d, rmse=r)  # noqa: E731
    na = Figures("e", na="not taken")
    g = verdict([_pt(0, 0, e=ok(1.0)), _pt(1, 1, e=ok(3.0)), _pt(2, 2, e=ok(1.9))], "e", 2.0, True)
    assert g.label == GRACEFUL and math.isclose(g.ratio, 1.9) and g.harshest == 2
    bad = verdict([_pt(0, 0, e=ok(1.0)), _pt(1, 1, e=ok(2.5))], "e", 2.0, True)
    assert bad.label == NOT_GRACEFUL and "> 2" in bad.why
    div = verdict([_pt(0, 0, e=ok(1.0)), _pt(1, 1, e=ok(1.1, d=1))], "e", 2.0, True)
    assert div.label == NOT_GRACEFUL and div.diverged == 1
    early = verdict([_pt(0, 0, e=ok(1.0, d=2)), _pt(1, 1, e=ok(1.1))], "e", 2.0, True)
    assert early.label == NOT_JUDGED and "2 of 5 runs diverge already at the nominal value" in early.why
    assert verdict([_pt(0, 0, e=na), _pt(1, 1, e=ok(1.0))], "e", 2.0, True).label == NOT_JUDGED
    assert verdict([_pt(0, 0, e=ok(1.0)), _pt(1, 1, e=na)], "e", 2.0, True).label == NOT_JUDGED
    # a sweep of names: the harshest value is the one with the largest RMSE
    names = verdict([_pt("a", 0, e=ok(1.0)), _pt("b", 1, e=ok(2.5)), _pt("c", 2, e=ok(1.2))], "e", 2.0, False)
    assert names.label == NOT_GRACEFUL and names.harshest == "b"


def test_graceful_needs_a_converged_filter_that_is_not_overconfident_at_nominal() -> None:
    """The issue's cases (`dcukf study loss three_inertia_multirate --quick`): isolated keeps RMSE 1.006 of an
    initial 1.0 (never converges), info_diffusion_dm has mean NEES 857 against the band [2.09, 9.16] of 5
    degrees of freedom: neither is called graceful; a conservative filter (NEES below the band) still is."""
    band = dict(nees_dof=5, band_lo=2.09, band_hi=9.16)

    def fig(rmse, nees, lo, start=1.0):
        return Figures("e", runs=3, rmse=rmse, rmse_start=start, nees=nees, nees_lo=lo, nees_hi=nees * 1.1, **band)

    isolated = verdict([_pt(0.0, 0, e=fig(1.006, 3.96, 3.5)), _pt(0.5, 1, e=fig(1.006, 3.9, 3.4))], "e", 2.0, True)
    assert isolated.label == NOT_JUDGED and isolated.why.startswith("not converged (steady-state RMSE 1.01 against 1")
    dm = verdict([_pt(0.0, 0, e=fig(0.34, 857.0, 800.0)), _pt(0.5, 1, e=fig(0.5, 900.0, 850.0))], "e", 2.0, True)
    assert dm.label == NOT_JUDGED and "overconfident (mean NEES 857 above the 95 % band [2.09, 9.16]" in dm.why
    edge = verdict([_pt(0.0, 0, e=fig(0.34, 12.0, 9.0)), _pt(0.5, 1, e=fig(0.5, 12.0, 9.0))], "e", 2.0, True)
    assert edge.label == GRACEFUL  # its interval reaches into the band: not shown overconfident
    wac = verdict([_pt(0.0, 0, e=fig(0.095, 0.47, 0.4)), _pt(0.5, 1, e=fig(0.12, 0.5, 0.4))], "e", 2.0, True)
    assert wac.label == GRACEFUL  # conservative, converged: judged
    assert (
        verdict([_pt(0.0, 0, e=fig(0.6, 4.0, 3.0)), _pt(0.5, 1, e=fig(0.7, 4.0, 3.0))], "e", 2.0, True).label
        == NOT_JUDGED
    )  # 0.6 of the initial error: above CONVERGED_FRACTION


# ------------------------------------------------------------------------------------------- end to end
TINY = f"""description = "tiny loss sweep for the tests"
sweep = "network.links.p"
values = [0.0, 0.4]
scenarios = ["{SCENARIO}"]
estimators = ["isolated", "state_diffusion_ci", "info_diffusion_im"]
runs = 2
duration = 3.0
[set]
"network.links.model" = "bernoulli"
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("study")
    f = d / "tiny.toml"
    f.write_text(TINY)
    report = study(f, out=d / "out", workers=1, echo=lambda s: None)
    return f, report


def _numbers(out: Path) -> list:
    doc = json.loads((out / "results.json").read_text())
    return [[p["value"], p["estimators"]] for s in doc["scenarios"] for p in s["points"]]


def test_report_tables_plots_and_settings(tiny) -> None:
    f, report = tiny
    out = report.parent
    text = report.read_text()
    assert text.startswith("# Study `tiny`")
    assert "`network.links.p`" in text and '`network.links.model = "bernoulli"`' in text
    assert "2 runs, root seed 2, horizon 3 s" in text and "## Verdict rule" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| 0.0 |") or ln.startswith("| 0.4 |")]
    assert len(rows) == 2 * 3  # one row per value in each of the three tables
    assert "| value | isolated | state_diffusion_ci | info_diffusion_im |" in text
    png = out / f"{SCENARIO}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for v in ("00_0.0", "01_0.4"):
        assert (out / SCENARIO / v / "scenario.toml").is_file()
        assert len(list((out / SCENARIO / v / "records").glob("run*.npz"))) == 2


def test_intervals_contain_the_estimate(tiny) -> None:
    doc = json.loads((tiny[1].parent / "results.json").read_text())
    checked = 0
    for s in doc["scenarios"]:
        for p in s["points"]:
            for n, e in p["estimators"].items():
                assert e["na"] is None and e["runs"] == 2
                assert e["div_lo"] <= e["diverged"] <= e["div_hi"], n
                if e["rmse"] is not None and e["rmse_lo"] is not None:
                    assert e["rmse_lo"] <= e["rmse"] <= e["rmse_hi"], n
                    checked += 1
                if e["nees"] is not None and e["nees_lo"] is not None:
                    assert e["nees_lo"] <= e["nees"] <= e["nees_hi"], n
                    assert e["band_lo"] < e["nees_dof"] < e["band_hi"], n
    assert checked >= 2


def test_same_seed_same_numbers_and_resume(tiny, tmp_path: Path) -> None:
    f, report = tiny
    again = tmp_path / "again"
    assert main(["study", str(f), "--out", str(again), "--workers", "1"]) == 0  # through the CLI
    assert _numbers(again) == _numbers(report.parent)
    rec = again / SCENARIO / "01_0.4" / "records"
    stamps = {p.name: p.stat().st_mtime_ns for p in rec.glob("run*.npz")}
    study(f, out=again, workers=1, resume=True, echo=lambda s: None)
    assert {p.name: p.stat().st_mtime_ns for p in rec.glob("run*.npz")} == stamps  # nothing rerun
    assert _numbers(again) == _numbers(report.parent)


def test_na_in_the_report(tmp_path: Path) -> None:
    f = tmp_path / "w.toml"
    f.write_text(
        f'sweep = "estimators.*.fusion_weights"\nvalues = ["fixed", "ci"]\nscenarios = ["{SCENARIO}"]\n'
        f'runs = 2\nduration = 2.0\nestimators = ["isolated", "state_diffusion"]\n'
    )
    report = study(f, out=tmp_path / "out", workers=1, echo=lambda s: None)
    doc = json.loads((report.parent / "results.json").read_text())
    pts = doc["scenarios"][0]["points"]
    assert all(p["estimators"]["isolated"]["na"] for p in pts)
    assert all(p["estimators"]["state_diffusion"]["na"] is None for p in pts)
    assert doc["scenarios"][0]["verdicts"]["isolated"]["label"] == NOT_JUDGED
    text = report.read_text()
    assert '| "fixed" | n/a |' in text and '| "ci" | n/a |' in text
    assert '- isolated at "fixed", "ci": unknown isolated option \'fusion_weights\'' in text


def test_cli_error_names_the_unknown_key(tmp_path: Path, capsys) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(
        f'sweep = "network.links.ticks"\nvalues = [0, 1]\nscenarios = ["{SCENARIO}"]\nruns = 2\n'
        f'[set]\n"network.links.model" = "no_such_model"\n'
    )
    assert main(["study", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "network.links.model: unknown link model 'no_such_model'" in err and "scenario.toml" in err


@pytest.mark.slow
def test_builtin_loss_study_quick(tmp_path: Path) -> None:
    """The built-in loss study with its [quick] plan on both scenarios, nominal and harshest value (a few
    minutes on 2 loaded cores)."""
    assert main(["study", "loss", "--quick", "--values", "0.0", "0.5", "--out", str(tmp_path), "--workers", "2"]) == 0
    text = (tmp_path / "report.md").read_text()
    for name in ("three_inertia_multirate", "power_grid_14"):
        assert f"## {name}" in text and (tmp_path / f"{name}.png").is_file()
    assert "(quick plan)" in text


@pytest.mark.slow
@pytest.mark.parametrize("name", ["delays", "switching", "weights"])
def test_issue14_study_quick_from_the_cli(name: str, tmp_path: Path) -> None:
    """Each issue-14 study from the CLI (quick, three-inertia, nominal and harshest value)."""
    d = read_study(name)
    values = [str(d.values[0]), str(d.values[-1])]
    assert (
        main(
            ["study", name, SCENARIO, "--quick", "--values", *values, "--out", str(tmp_path / "out"), "--workers", "2"]
        )
        == 0
    )
    text = (tmp_path / "out" / "report.md").read_text()
    assert f"## {SCENARIO}" in text and "### Verdict" in text


def test_scenario_paths_relative_to_the_study_file_or_the_working_directory(tmp_path: Path, monkeypatch) -> None:
    from dcukf.cosim.config.files import builtin_source

    sub = tmp_path / "studies"
    sub.mkdir()
    (tmp_path / "mine.toml").write_text(
        builtin_source(SCENARIO)[0].replace('name = "three_inertia_multirate"', 'name = "mine"')
    )
    f = sub / "s.toml"
    f.write_text(
        'sweep = "network.links.p"\nvalues = [0.1]\nscenarios = ["../mine.toml"]\nruns = 2\n'
        '[set]\n"network.links.model" = "bernoulli"\n'
    )
    d = read_study(f)
    assert Path(d.scenario_source(d.scenarios[0])).resolve() == (tmp_path / "mine.toml").resolve()
    (sp,) = build_points(d, tmp_path / "o1")
    assert sp.name == "mine"
    monkeypatch.chdir(tmp_path)
    (sp,) = build_points(d.with_changes(scenarios=("mine.toml",)), tmp_path / "o2")  # from the command line
    assert sp.name == "mine"

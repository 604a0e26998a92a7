"""``--json`` on every command that prints a report: standard output is one strict JSON document (no NaN:
``json.loads`` with a parse_constant that refuses NaN / Infinity), holding what the text report shows."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dcukf.commands.cli import main
from dcukf.cosim.config.files import list_builtin
from dcukf.commands.golden import golden_dir


def _strict(text: str):
    def refuse(name: str):
        raise AssertionError(f"non-strict JSON constant {name} in the output")

    return json.loads(text, parse_constant=refuse)


def _json_of(capsys, argv: list[str], code: int = 0):
    assert main(argv) == code
    out = capsys.readouterr().out
    return _strict(out)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    """Two short runs of wac_single_rate (run --json), shared by the tests below."""
    return tmp_path_factory.mktemp("json") / "wac"


def test_run_json_is_the_summary_document(campaign, capsys):
    doc = _json_of(
        capsys,
        [
            "run",
            "wac_single_rate",
            "--runs",
            "2",
            "--duration",
            "1",
            "--workers",
            "1",
            "--json",
            "--out",
            str(campaign),
        ],
    )
    assert doc == _strict((campaign / "summary.json").read_text())
    assert doc["scenario"] == "wac_single_rate" and doc["finished_runs"] == 2
    # the steady-state window is empty in a 1 s run: the RMSE is null, not NaN
    assert all(e["steady_state_rmse"] is None for e in doc["estimators"].values())


def test_inspect_and_diff_json(campaign, capsys):
    logs = sorted((campaign / "logs").glob("*.mcap"))
    doc = _json_of(capsys, ["inspect", str(logs[0]), "--json"])
    assert doc["metadata"]["scenario"] == "wac_single_rate" and doc["status"]["status"] == "complete"
    assert doc["units"] and {c["topic"] for c in doc["channels"]} >= {"/truth", "/sensors/1"}
    assert "[plant]" in _json_of(capsys, ["inspect", str(logs[0]), "--scenario", "--json"])["scenario_text"]
    same = _json_of(capsys, ["diff", str(logs[0]), str(logs[0]), "--json"])
    assert same["ok"] is True and same["first"] is None
    other = _json_of(capsys, ["diff", str(logs[0]), str(logs[1]), "--json"], code=1)
    assert other["ok"] is False and other["first"]["topic"] and other["topics"]["/truth"]["differing"] > 0


def test_check_scenarios_and_estimators_json(capsys):
    check = _json_of(capsys, ["check", "wac_single_rate", "--json"])
    assert check["scenario"] == "wac_single_rate" and check["collective_rank"] == check["n"]
    assert set(check["floor"]) == {"1", "2", "3", "4"} and "not linear" in check["radii_note"]
    linear = _json_of(capsys, ["check", "three_inertia_multirate", "--json"])
    assert len(linear["invisible"]) == 1 and len(linear["invisible"][0]) == linear["n"] == 6
    assert linear["radii"] and all(isinstance(r["per_tick"], float) for r in linear["radii"])
    assert {r["name"] for r in linear["radii"]} >= {"state_diffusion", "subspace"}
    scenarios = _json_of(capsys, ["scenarios", "--json"])
    assert [s["name"] for s in scenarios["scenarios"]] == [n for n, _ in list_builtin()]
    registries = _json_of(capsys, ["estimators", "--json"])
    kinds = {e["kind"] for e in registries["estimators"]}
    assert {"isolated", "hinf", "centralized"} <= kinds and registries["link_models"]
    assert all(
        {"name", "type", "default", "valid", "doc"} <= set(o) for e in registries["estimators"] for o in e["options"]
    )
    one = _json_of(capsys, ["estimators", "hinf", "--json"])
    assert [e["kind"] for e in one["estimators"]] == ["hinf"] and "link_models" not in one


def test_golden_check_json(tmp_path, capsys):
    doc = _json_of(
        capsys, ["golden", "check", "wac_single_rate", "--dir", str(golden_dir()), "--json", "--out", str(tmp_path)]
    )
    assert doc["ok"] is True and doc["exit_code"] == 0
    wac = doc["scenarios"]["wac_single_rate"]
    assert wac["ok"] is True and wac["first_difference"] is None and wac["runs"]["0"]["ok"] is True
    bad = _json_of(capsys, ["golden", "check", "no_such_scenario", "--dir", str(golden_dir()), "--json"], code=2)
    assert bad["scenarios"]["no_such_scenario"]["ok"] is False and bad["scenarios"]["no_such_scenario"]["error"]

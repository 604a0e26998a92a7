"""One error root: every layer's family derives from dcukf.errors.DcukfError, which the CLI catches, and one
"did you mean" helper words every unknown-name message the same way."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from dcukf.blocks.errors import BlockError
from dcukf.commands.cli import main
from dcukf.cosim.errors import CosimError, ScenarioError
from dcukf.errors import DcukfError, did_you_mean, unknown
from dcukf.logs.errors import CorruptLogError, LogError
from dcukf.plants.errors import PlantError


@pytest.mark.parametrize("cls", [PlantError, BlockError, LogError, CorruptLogError, ScenarioError, CosimError])
def test_every_family_derives_from_the_root(cls):
    assert issubclass(cls, DcukfError)


@pytest.mark.parametrize("leaf", ["errors.py", "declare.py"])
def test_the_root_leaves_import_only_the_error_root(leaf):
    """dcukf.errors and dcukf.declare sit below every layer: they import nothing of dcukf but dcukf.errors."""
    tree = ast.parse((Path(__file__).resolve().parents[1] / leaf).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    ours = [n for n in names if n.split(".")[0] in ("dcukf", "plants", "blocks", "cosim", "logs")]
    assert set(ours) <= {"dcukf.errors"}, ours


def test_did_you_mean_only_when_close():
    assert did_you_mean("infodiff", ["info_diffusion", "hinf"]) == "; did you mean 'info_diffusion'?"
    assert did_you_mean("zzz", ["info_diffusion", "hinf"]) == ""
    assert (
        unknown("wax", ["three_inertia", "wac"], "built-in plant")
        == "unknown built-in plant 'wax'; did you mean 'wac'? valid: three_inertia, wac"
    )
    assert unknown("x", [], "thing") == "unknown thing 'x'; valid: (none)"


def test_cli_reports_any_family_in_one_line(capsys):
    assert main(["run", "no_such_scenario"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dcukf: error:") and "unknown built-in scenario" in err[0]

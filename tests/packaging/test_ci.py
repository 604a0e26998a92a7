"""CI runs exactly the README's test command, and that command holds the guardrails: ruff (lint and format
check), the type checker (.ci/mypy), the default suite and the slow one; the tools are in the test extra."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _command(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.startswith("python3 -m venv .venv && ")]
    assert len(lines) == 1, lines
    return lines[0]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    cmd = _command((ROOT / ".ci" / "run").read_text())
    assert f"```bash\n{cmd}\n```" in readme
    steps = cmd.split(" && ")
    assert steps[2:] == [
        ".venv/bin/ruff check .",
        ".venv/bin/ruff format --check .",
        ".ci/mypy",
        ".venv/bin/python -m pytest -q",
        ".venv/bin/python -m pytest -q -m slow",
    ]


def test_the_guardrail_tools_are_in_the_test_extra_and_configured():
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())
    test_extra = {re.split(r"[<>=]", r)[0] for r in py["project"]["optional-dependencies"]["test"]}
    assert {"ruff", "mypy", "pytest"} <= test_extra
    assert py["tool"]["ruff"]["line-length"] == 120 and "select" in py["tool"]["ruff"]["lint"]
    assert "format" in py["tool"]["ruff"]
    assert py["tool"]["mypy"]["exclude"] and (ROOT / ".ci" / "mypy").stat().st_mode & 0o111

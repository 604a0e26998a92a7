"""The README's "Python API" section runs as written, from a folder that holds a ``logs/`` package of the
user's, and does what it says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def readme_api_snippets() -> list[str]:
    """The fenced ```python blocks under the README heading "## Python API", in order."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("\n## Python API\n")
    end = text.find("\n## ", start + 1)
    section = text[start : end if end != -1 else None]
    return re.findall(r"^```python\n(.*?)^```", section, re.S | re.M)


def test_readme_has_python_api_snippets():
    blocks = readme_api_snippets()
    assert len(blocks) >= 2
    code = "\n".join(blocks)
    for name in ("load_scenario", "run_campaign", "read_log", "summary()", "record(", ".logs", "list_scenarios"):
        assert name in code, name


def test_readme_python_api_runs(tmp_path):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "__init__.py").write_text("raise ImportError('the user folder logs/ was imported')\n")
    script = tmp_path / "notebook.py"
    script.write_text("\n\n".join(readme_api_snippets()))
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert sorted(p.name for p in (tmp_path / "runs" / "notebook" / "logs").glob("*.mcap")) == [
        f"run{k:04d}.mcap" for k in range(4)
    ]
    assert (tmp_path / "my_scenario.toml").is_file()
    assert "(51,)" in r.stdout and "(31, 2)" in r.stdout and "(31, 4, 2) (31, 4, 2, 2)" in r.stdout
    assert re.search(r"^7 1 complete$", r.stdout, re.M), r.stdout

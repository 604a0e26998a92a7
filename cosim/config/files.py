"""Scenario files: the built-in scenarios (package data ``dcukf.scenarios``, read with ``importlib.resources``,
so they are found wherever dcukf is installed) and reading a scenario from a path or a built-in name."""

from __future__ import annotations

import importlib.resources
import tomllib
from pathlib import Path
from typing import Any

from dcukf.cosim.config.parse import parse_text
from dcukf.cosim.config.schema import Scenario
from dcukf.errors import unknown
from dcukf.cosim.errors import ScenarioError

BUILTIN_PACKAGE = "dcukf.scenarios"  # the built-in scenarios are its package data


def _on_disk(resource: object) -> Path | None:
    """The file-system path of an ``importlib.resources`` resource, None when it is not a plain file or folder
    (a package imported from a zip archive)."""
    return resource if isinstance(resource, Path) else None


#: Folder of the built-in scenarios when the package is on disk (every pip install), else None.
SCENARIO_DIR: Path | None = _on_disk(importlib.resources.files(BUILTIN_PACKAGE))


def _builtin_resources() -> dict[str, Any]:
    """Name -> ``importlib.resources`` resource of every built-in scenario (``dcukf/scenarios/*.toml``)."""
    root = importlib.resources.files(BUILTIN_PACKAGE)
    return {r.name[: -len(".toml")]: r for r in root.iterdir() if r.name.endswith(".toml") and r.is_file()}


def builtin_source(name: str) -> tuple[str, Path]:
    """(TOML text, path) of built-in scenario ``name``; the path is the installed file (only a label,
    ``<name>.toml``, for a package that is not on disk). A ScenarioError lists the valid names otherwise."""
    resources = _builtin_resources()
    if name not in resources:
        raise ScenarioError(
            unknown(name, sorted(resources), "built-in scenario") + " (or give a path to a .toml file)", key="scenario"
        )
    res = resources[name]
    label = _on_disk(res) or Path(f"{name}.toml")
    try:
        return res.read_text(encoding="utf-8"), label
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read the built-in scenario ({exc})", file=label) from None


def read_scenario(path_or_name: str | Path) -> Scenario:
    """Parse a scenario (unresolved): a path to a TOML file, or the name of a built-in scenario (a folder of
    that name in the working directory does not hide it)."""
    p = Path(path_or_name)
    if p.suffix == ".toml" or p.is_file() or len(p.parts) > 1:
        if not p.is_file():
            raise ScenarioError("scenario file not found", file=p)
        try:
            text = p.read_text(encoding="utf-8-sig")  # a byte-order mark some editors write is dropped
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"cannot read the scenario file ({exc})", file=p) from None
    else:
        text, p = builtin_source(str(path_or_name))
    return parse_text(text, p)


def list_builtin() -> list[tuple[str, str]]:
    """(name, description) of every built-in scenario, sorted by name."""
    out = []
    for name, res in sorted(_builtin_resources().items()):
        try:
            desc = tomllib.loads(res.read_text(encoding="utf-8")).get("description", "")
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            desc = "(unreadable)"
        out.append((name, str(desc)))
    return out

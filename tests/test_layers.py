"""The layering of docs/architecture.md, read from the import statements of every module (AST, so a lazy
import inside a function counts too, and a relative import is resolved against the module's package):
plants and logs import nothing else of dcukf, blocks never imports cosim or logs, the scenario config holds
data only (no blocks, no run-time layers), nothing in the framework (plants, blocks, cosim, logs) imports the
applications (``dcukf.studies``) or the command line (``dcukf.commands``), the applications never import the
command line, and nothing imports the bare layer names."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the folders that are packages of dcukf (bare imports of these names are refused)
LAYERS = ("plants", "blocks", "cosim", "logs", "studies", "commands")
#: the root modules of the package (``dcukf.declare``, ``dcukf.api``, ...)
ROOT_MODULES = tuple(sorted(p.stem for p in ROOT.glob("*.py")))
#: what only the command line may import
ABOVE_FRAMEWORK = ("dcukf.studies", "dcukf.commands")

#: package prefix -> dcukf prefixes it must not import
FORBIDDEN = {
    "dcukf.plants": ("dcukf.blocks", "dcukf.cosim", "dcukf.logs", *ABOVE_FRAMEWORK),
    "dcukf.logs": ("dcukf.plants", "dcukf.blocks", "dcukf.cosim", *ABOVE_FRAMEWORK),
    "dcukf.blocks": ("dcukf.cosim", "dcukf.logs", *ABOVE_FRAMEWORK),
    "dcukf.cosim": ABOVE_FRAMEWORK,
    "dcukf.cosim.config": (
        "dcukf.blocks",
        "dcukf.logs",
        "dcukf.cosim.run",
        "dcukf.cosim.campaign",
        "dcukf.cosim.distributed",
    ),
    "dcukf.cosim.core": (
        "dcukf.blocks",
        "dcukf.logs",
        "dcukf.cosim.config",
        "dcukf.cosim.run",
        "dcukf.cosim.campaign",
        "dcukf.cosim.distributed",
    ),
    "dcukf.cosim.run": ("dcukf.cosim.campaign",),
    "dcukf.cosim.campaign": ("dcukf.cosim.distributed",),
    "dcukf.studies": ("dcukf.commands",),
    "dcukf.studies.sweep": ("dcukf.studies.reproduce",),  # what both use is in dcukf.studies.stats
    "dcukf.studies.reproduce": ("dcukf.studies.sweep",),
    "dcukf.studies.stats": ("dcukf.studies.reproduce", "dcukf.studies.sweep"),
    "dcukf.declare": ("dcukf.plants", "dcukf.blocks", "dcukf.cosim", "dcukf.logs", *ABOVE_FRAMEWORK),
    "dcukf.errors": ("dcukf.plants", "dcukf.blocks", "dcukf.cosim", "dcukf.logs", *ABOVE_FRAMEWORK),
    "dcukf.api": ABOVE_FRAMEWORK,
    "dcukf.testing": ABOVE_FRAMEWORK,
    "dcukf.quotient": ABOVE_FRAMEWORK,
}


def _modules():
    for name in ROOT_MODULES:
        yield ("dcukf" if name == "__init__" else f"dcukf.{name}"), ROOT / f"{name}.py"
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            yield "dcukf." + ".".join(rel.parts).removesuffix(".__init__"), path


def _package_of(module: str, path: Path) -> str:
    """The package a relative import in ``module`` (file ``path``) starts from."""
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _imports(module: str, path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file; relative imports resolved."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = _package_of(module, path).split(".")
                base = ".".join(parts[: len(parts) - (node.level - 1)])
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            if name == "dcukf" or node.level and not node.module:  # `from dcukf import x`, `from . import x`
                out += [(node.lineno, f"{name}.{a.name}") for a in node.names]
    return out


MODULES = list(_modules())


def _violations(module: str, path: Path) -> list[str]:
    bad = []
    for line, name in _imports(module, path):
        if name.split(".")[0] in LAYERS:
            bad.append(f"{path.name}:{line}: bare import '{name}' (use dcukf.{name})")
        for prefix, forbidden in FORBIDDEN.items():
            if module == prefix or module.startswith(prefix + "."):
                hits = [f for f in forbidden if name == f or name.startswith(f + ".")]
                bad += [f"{path.name}:{line}: {module} imports {name} ({prefix} must not import {h})" for h in hits]
    return bad


@pytest.mark.parametrize("module,path", MODULES, ids=[m for m, _ in MODULES])
def test_module_respects_the_layers(module, path):
    bad = _violations(module, path)
    assert not bad, "\n".join(bad)


def test_relative_imports_are_resolved(tmp_path):
    """A relative import counts like the absolute one it stands for (so it cannot hide an arrow upward)."""
    pkg = tmp_path / "logs"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .reader import read\nfrom . import writer\n")
    (pkg / "plot.py").write_text("from ..cosim.run import master\nfrom .errors import LogError\n")
    assert _imports("dcukf.logs", pkg / "__init__.py") == [
        (1, "dcukf.logs.reader"),
        (2, "dcukf.logs"),
        (2, "dcukf.logs.writer"),
    ]
    assert [n for _, n in _imports("dcukf.logs.plot", pkg / "plot.py")] == ["dcukf.cosim.run", "dcukf.logs.errors"]
    assert _violations("dcukf.logs.plot", pkg / "plot.py") == [
        "plot.py:1: dcukf.logs.plot imports dcukf.cosim.run (dcukf.logs must not import dcukf.cosim)"
    ]


def test_every_package_folder_is_listed_in_pyproject():
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        "dcukf." + ".".join(p.parent.relative_to(ROOT).parts)
        for layer in (*LAYERS, "scenarios")
        for p in (ROOT / layer).rglob("__init__.py")
    }
    assert found <= listed, f"packages missing from pyproject.toml [tool.setuptools] packages: {sorted(found - listed)}"

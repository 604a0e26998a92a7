"""Shared fixtures of the cosim tests: FMUs from generators other than our own C glue.

``example_dir``: a copy of ``scenarios/examples`` in which the example's own build script (run as the README
says, ``python build_oscillator_fmu.py``) has produced ``oscillator.fmu`` (pythonfmu, FMI 2.0, Co-Simulation
only). ``example_dir_fmi3``: the same folder with ``oscillator3.fmu`` added (pythonfmu3, FMI 3.0, Model Exchange
and Co-Simulation). ``example_dir_vanderpol``: the same folder with ``vanderpol.fmu`` (``--model vanderpol``).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "scenarios" / "examples"


def _run_example_build(folder: Path, *args: str) -> None:
    r = subprocess.run(
        [sys.executable, str(folder / "build_oscillator_fmu.py"), *args], capture_output=True, text=True, timeout=120
    )
    if r.returncode != 0:
        pytest.fail(f"build_oscillator_fmu.py {' '.join(args)} failed: {r.stderr or r.stdout}")


@pytest.fixture(scope="session")
def example_dir(tmp_path_factory) -> Path:
    """A copy of scenarios/examples with oscillator.fmu built next to the scenario by the example's script."""
    d = tmp_path_factory.mktemp("examples")
    for p in EXAMPLES.iterdir():
        if p.suffix in (".py", ".toml"):
            shutil.copy2(p, d / p.name)
    _run_example_build(d)
    assert (d / "oscillator.fmu").is_file()
    return d


@pytest.fixture(scope="session")
def example_dir_fmi3(example_dir) -> Path:
    """``example_dir`` with oscillator3.fmu (pythonfmu3, FMI 3.0 ME + CS) built by ``--fmi 3``."""
    if not (example_dir / "oscillator3.fmu").is_file():
        _run_example_build(example_dir, "--fmi", "3")
    return example_dir


@pytest.fixture(scope="session")
def example_dir_vanderpol(example_dir) -> Path:
    """``example_dir`` with vanderpol.fmu (pythonfmu, FMI 2.0 CS) built by ``--model vanderpol``."""
    if not (example_dir / "vanderpol.fmu").is_file():
        _run_example_build(example_dir, "--model", "vanderpol")
    return example_dir

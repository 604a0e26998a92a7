"""dcukf installed like a real package: the wheel is built from the checkout's files, installed (not editable)
into a fresh virtual environment outside the checkout, and used from a folder that holds a ``logs/`` package
of the user's (and a folder named like a built-in scenario): ``dcukf --version``, ``dcukf scenarios``,
``dcukf run wac_single_rate --runs 2`` and the README's Python API snippets.

The fresh environment gets the wheel and, instead of a download of every dependency from the index, links to
exactly the distributions the wheel declares (its ``Requires-Dist``, followed transitively) taken from this
test's environment: a dependency the wheel forgets to declare is missing there, as on a user's machine. Only
the build backend (setuptools, in pip's isolated build environment) comes from the package index.
"""

from __future__ import annotations

import importlib.metadata as md
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import dcukf
from dcukf.cosim.config.files import list_builtin

#: builds a wheel and a fresh environment (PyPI for the isolated build): the slow step of .ci/run
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SKIP_TOP = {"__pycache__", ""}


def _source_files(root: Path) -> list[Path]:
    """The checkout's files as a fresh clone would have them: tracked plus untracked-but-not-ignored (so no
    local FMU builds, caches or virtual environments)."""
    r = subprocess.run(
        ["git", "-C", str(root), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"not a git checkout, cannot list its files: {r.stderr.strip()}")
    return [root / f for f in r.stdout.split("\0") if f and (root / f).is_file()]


def _build_wheel(tmp: Path) -> Path:
    src = tmp / "src"
    for f in _source_files(ROOT):
        rel = f.relative_to(ROOT)
        if rel.parts[0] in ("tests", "benchmarks", ".ci"):
            continue
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, src / rel)
    dist = tmp / "dist"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, f"pip wheel failed:\n{r.stdout}\n{r.stderr}"
    (wheel,) = dist.glob("dcukf-*.whl")
    return wheel


def _requirements(dist: md.Distribution, extras: set[str]) -> list[Requirement]:
    out = []
    for text in dist.requires or []:
        req = Requirement(text)
        if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in extras | {""}):
            out.append(req)
    return out


def _declared_closure(wheel: Path) -> list[md.Distribution]:
    """The installed distributions the wheel's own metadata requires, followed transitively."""
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        text = z.read(meta).decode()
    reqs = [
        Requirement(line.split(":", 1)[1].strip()) for line in text.splitlines() if line.startswith("Requires-Dist:")
    ]
    todo = [(r, set(r.extras)) for r in reqs if r.marker is None or r.marker.evaluate({"extra": ""})]
    seen: dict[str, md.Distribution] = {}
    while todo:
        req, extras = todo.pop()
        name = canonicalize_name(req.name)
        if name in seen:
            continue
        try:
            dist = md.distribution(req.name)
        except md.PackageNotFoundError:
            pytest.fail(f"the wheel requires {req} but this test environment does not have it")
        seen[name] = dist
        todo += [(r, set(r.extras)) for r in _requirements(dist, extras)]
    return list(seen.values())


def _link_dependencies(dists: list[md.Distribution], target: Path) -> None:
    """Symlink every top-level file or folder of ``dists`` (from their RECORD) into ``target``."""
    target.mkdir()
    for dist in dists:
        site = Path(dist.locate_file(""))
        tops = {Path(str(f)).parts[0] for f in dist.files or [] if not str(f).startswith("..")}
        for top in sorted(tops - SKIP_TOP):
            if (site / top).exists() and not (target / top).exists():
                (target / top).symlink_to(site / top)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """A fresh venv outside the checkout with the built wheel installed; its python, dcukf and environment."""
    tmp = tmp_path_factory.mktemp("install")
    wheel = _build_wheel(tmp)
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, f"installing the wheel failed:\n{r.stdout}\n{r.stderr}"
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    _link_dependencies(_declared_closure(wheel), tmp / "deps")
    (site / "_declared_dependencies.pth").write_text(str(tmp / "deps") + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DCUKF_FMU_CACHE", "VIRTUAL_ENV")}
    env.update(XDG_CACHE_HOME=str(tmp / "user-cache"), PYTHONNOUSERSITE="1")
    work = tmp / "runs" / "wac_multirate"  # a folder dcukf itself makes, holding logs/
    (work / "logs").mkdir(parents=True)
    (work / "logs" / "__init__.py").write_text("raise ImportError('the user folder logs/ was imported')\n")
    (work / "wac_single_rate").mkdir()  # a folder named like a built-in scenario
    return {
        "tmp": tmp,
        "wheel": wheel,
        "python": python,
        "dcukf": venv / "bin" / "dcukf",
        "site": site,
        "env": env,
        "work": work,
    }


def _run(inst: dict, *cmd: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(c) for c in cmd], cwd=inst["work"], env=inst["env"], capture_output=True, text=True, timeout=timeout
    )


def test_wheel_holds_the_package_data_and_no_local_builds(installed):
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    for name, _ in list_builtin():
        assert f"dcukf/scenarios/{name}.toml" in names
    for c in (
        "dcukf/plants/glue/glue_core.c",
        "dcukf/plants/glue/glue.h",
        "dcukf/plants/wac/model.c",
        "dcukf/plants/three_inertia/model.c",
        "dcukf/studies/reproduce/paper.toml",
        "dcukf/studies/reproduce/claims.toml",
        "dcukf/studies/stats.py",
        "dcukf/studies/sweep/runner.py",
        "dcukf/commands/cli.py",
        "dcukf/blocks/models/linear_kind.py",
        "dcukf/cosim/campaign/uncertainty.py",
        "dcukf/plants/drive/three_inertia_drive.ssd",
        "dcukf/plants/drive/inertia/model.c",
        "dcukf/plants/drive/shaft/model.c",
        "dcukf/plants/ssp.py",
        "dcukf/cosim/core/coupling.py",
        "dcukf/plants/grid_governor/power_grid_14_governor.ssd",
        "dcukf/plants/grid_governor/grid/model.c",
        "dcukf/plants/grid_governor/governor/model.c",
    ):
        assert c in names
    # the console script is the CLI layer on top (dcukf.commands), not a module inside cosim
    (eps,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    assert "dcukf = dcukf.commands.cli:main" in zipfile.ZipFile(installed["wheel"]).read(eps).decode()
    assert not [n for n in names if n.endswith(".fmu") or n.startswith(("tests/", "dcukf/tests/"))]


def test_installed_dcukf_is_the_wheel_outside_the_checkout(installed):
    r = _run(
        installed,
        installed["python"],
        "-c",
        "import dcukf, dcukf.plants.build as b; print(dcukf.__file__); print(b.checkout_root()); "
        "print(b.default_cache_dir())",
    )
    assert r.returncode == 0, r.stderr
    file, root, cache = r.stdout.splitlines()
    assert Path(file).is_relative_to(installed["site"]) and not Path(file).is_relative_to(ROOT)
    assert root == "None"
    assert Path(cache) == installed["tmp"] / "user-cache" / "dcukf"


def test_reproduce_reads_its_data_files_installed(installed):
    r = _run(
        installed,
        installed["python"],
        "-c",
        "import dcukf.studies.reproduce as r; print(len(r.CLAIMS.specs), r.FULL.b1_runs, "
        "r.PAPER['b2']['gramian_floor']['node'])",
    )
    assert r.returncode == 0, r.stderr
    import dcukf.studies.reproduce as here  # the checkout's data files

    assert len(here.CLAIMS.specs) >= 15
    assert r.stdout.split() == [str(len(here.CLAIMS.specs)), "30", "4"], r.stdout


def test_version_and_scenarios(installed):
    r = _run(installed, installed["dcukf"], "--version")
    assert r.returncode == 0 and r.stdout.strip() == f"dcukf {dcukf.__version__}", r.stdout + r.stderr
    r = _run(installed, installed["dcukf"], "scenarios")
    assert r.returncode == 0, r.stderr
    listed = [line.split()[0] for line in r.stdout.splitlines() if line.strip()]
    assert listed == [name for name, _ in list_builtin()] and len(listed) >= 4


def test_run_builtin_scenario_gives_the_checkout_s_bytes(installed, tmp_path):
    r = _run(installed, installed["dcukf"], "run", "wac_single_rate", "--runs", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    out = installed["work"] / "runs" / "wac_single_rate"
    logs = sorted((out / "logs").glob("run*.mcap"))
    assert [p.name for p in logs] == ["run0000.mcap", "run0001.mcap"]
    assert (out / "summary.json").is_file() and "centralized" in r.stdout
    fmus = list((installed["tmp"] / "user-cache" / "dcukf").glob("wac-fmi2-*.fmu"))
    assert len(fmus) == 1
    umask = os.umask(0)
    os.umask(umask)
    assert fmus[0].stat().st_mode & 0o777 == 0o666 & ~umask
    # the same campaign from the checkout writes the same bytes: no path of the install or the run is logged
    from dcukf.cosim.campaign.engines import run_campaign

    ref = run_campaign("wac_single_rate", overrides={"runs": 2}, out=tmp_path / "ref", workers=1)
    assert logs[1].read_bytes() == ref.logs[1].read_bytes()


def test_run_the_ssp_scenario_installed(installed):
    """three_inertia_ssp from a wheel install: the component FMUs and the .ssp archive are built into the
    per-user cache from the package data (the .ssd and the C sources)."""
    r = _run(installed, installed["dcukf"], "run", "three_inertia_ssp", "--runs", "1", "--duration", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "centralized" in r.stdout
    cache = installed["tmp"] / "user-cache" / "dcukf"
    assert len(list(cache.glob("three_inertia_drive-fmi2-*.ssp"))) == 1
    assert len(list(cache.glob("inertia-fmi2-*.fmu"))) == 1 and len(list(cache.glob("shaft-fmi2-*.fmu"))) == 1


def test_golden_needs_a_checkout(installed):
    r = _run(installed, installed["dcukf"], "golden", "update", "wac_single_rate")
    assert r.returncode == 2
    assert "tests/golden/ of a dcukf checkout" in r.stderr and "installed without one" in r.stderr


def test_readme_python_api_runs_installed(installed):
    from test_readme_api import readme_api_snippets

    script = installed["work"] / "notebook.py"
    script.write_text("\n\n".join(readme_api_snippets()))
    r = _run(installed, installed["python"], script)  # sys.path[0] is the folder holding logs/
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"^state_diffusion \S+ \d/4 diverged", r.stdout, re.M), r.stdout
    assert (installed["work"] / "runs" / "notebook" / "logs" / "run0003.mcap").is_file()


def test_golden_traces_of_a_users_fmu_scenario(installed):
    """With only the wheel: golden traces of a scenario on the user's own FMU file, recorded and checked from the
    CLI and through dcukf.testing.assert_golden; a changed sensor std fails both with the first difference."""
    from dcukf.plants.build import build_fmu

    user = installed["work"] / "my_project"
    user.mkdir()
    shutil.copyfile(build_fmu("wac", fmi_version=2), user / "plant.fmu")
    text = (ROOT / "scenarios" / "wac_single_rate.toml").read_text()
    text = text.replace('builtin = "wac"\nfmi_version = 2', 'fmu = "plant.fmu"\nstate = ["x1", "x2"]', 1)
    text = text.replace('name = "wac_single_rate"', 'name = "my_plant"', 1).replace('kind = "twin"', 'kind = "fmu"', 1)
    assert 'fmu = "plant.fmu"' in text and 'kind = "fmu"' in text
    (user / "my_plant.toml").write_text(text)
    (user / "changed.toml").write_text(text.replace("std = 0.2", "std = 0.25", 1))
    script = "import sys\nfrom dcukf.testing import assert_golden\nassert_golden(sys.argv[1], 'golden')\n"
    (user / "golden_test.py").write_text(script)

    def run(*cmd):
        return subprocess.run(
            [str(c) for c in cmd], cwd=user, env=installed["env"], capture_output=True, text=True, timeout=300
        )

    r = run(installed["dcukf"], "golden", "record", "my_plant.toml", "--dir", "golden", "--duration", "2")
    assert r.returncode == 0 and "my_plant: new: 2 run(s) of 2 s" in r.stdout, r.stdout + r.stderr
    assert sorted(p.name for p in (user / "golden" / "my_plant").iterdir()) == [
        "manifest.json",
        "run0000.mcap",
        "run0001.mcap",
    ]
    r = run(installed["dcukf"], "golden", "check", "my_plant.toml", "--dir", "golden")
    assert r.returncode == 0 and "my_plant: OK: 2 run(s)" in r.stdout, r.stdout + r.stderr
    r = run(installed["python"], "golden_test.py", "my_plant.toml")
    assert r.returncode == 0, r.stdout + r.stderr
    r = run(installed["dcukf"], "golden", "check", "changed.toml", "--dir", "golden")
    assert r.returncode == 1 and "scenario text differs" in r.stdout, r.stdout + r.stderr
    assert "first difference: run 0: /sensors/2 y[0] at tick 0" in r.stdout, r.stdout
    r = run(installed["python"], "golden_test.py", "changed.toml")
    assert r.returncode == 1 and "AssertionError: my_plant: run 0: /sensors/2 y[0] at tick 0" in r.stderr, r.stderr

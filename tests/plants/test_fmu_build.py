"""dcukf.plants.build: FMU layout, exported API, source FMU rebuilds, the source-hash cache, compiler errors."""

from __future__ import annotations

import ctypes
import dataclasses
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.model_description import read_build_description

from dcukf import plants
import dcukf.plants.build as build
from dcukf.plants.build import build_all, build_fmu, build_spec_fmu, default_cache_dir, source_hash
from dcukf.plants.errors import PlantError
from dcukf.plants.fmi import read_catalogue
from dcukf.plants.registry import get_plant
from plants_fmi_helpers import PLANTS, VERSIONS, instance

HEADERS = Path(fmpy.__file__).parent / "c-code"
REPO = Path(plants.__file__).resolve().parent.parent


def fmi_function_names(version: int) -> list[str]:
    """Every API function of the FMI version, from the header that ships with fmpy."""
    text = (HEADERS / f"fmi{version}Functions.h").read_text()
    names = re.findall(rf"#define\s+(fmi{version}\w+)\s+fmi{version}FullName\(", text)
    assert len(names) > 40
    return names


def binary_folder(version: int) -> str:
    return fmpy.platform if version == 2 else fmpy.platform_tuple


def short_trajectory(unzipdir: Path, name: str) -> np.ndarray:
    spec = get_plant(name)
    h = 0.05
    with instance(unzipdir, "cs") as fmu:
        fmu.initialize(0.0, dict(zip(spec.state_names, np.linspace(0.3, 1.0, spec.n))))
        out = []
        for k in range(40):
            fmu.set(dict(zip(spec.noise_names, 0.01 * np.cos(k + np.arange(spec.n)))))
            fmu.do_step(k * h, h)
            out.append(fmu.get(spec.state_names + spec.channel_names))
    return np.array(out)


@pytest.fixture
def wac_copy(tmp_path) -> plants.spec.PlantSpec:
    """The wac spec with its C sources copied to a temporary directory (the real sources are never touched)."""
    spec = get_plant("wac")
    src = tmp_path / "wac_src"
    src.mkdir()
    shutil.copy(Path(spec.source_dir) / "model.c", src / "model.c")
    return dataclasses.replace(spec, source_dir=src)


@pytest.fixture
def count_compiles(monkeypatch) -> list:
    calls: list = []
    real_run = subprocess.run

    def counting_run(cmd, *args, **kwargs):
        calls.append(cmd)
        return real_run(cmd, *args, **kwargs)

    monkeypatch.setattr(build.subprocess, "run", counting_run)
    return calls


# ---------------------------------------------------------------------------------------------- layout


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", PLANTS)
def test_fmu_layout_and_sources(fmus, name, version):
    path = fmus[(name, version)]
    assert path.parent.is_dir() and re.fullmatch(rf"{name}-fmi{version}-[0-9a-f]{{16}}\.fmu", path.name)
    with zipfile.ZipFile(path) as zf:
        members = set(zf.namelist())
    assert "modelDescription.xml" in members
    assert f"binaries/{binary_folder(version)}/{name}.so" in members
    for src in (
        "model.c",
        "glue.h",
        "glue_core.c",
        f"glue_fmi{version}.c",
        "plant_config.h",
        f"fmi{version}Functions.h",
        f"fmi{version}FunctionTypes.h",
    ):
        assert f"sources/{src}" in members, src
    assert f"sources/glue_fmi{5 - version}.c" not in members  # only the glue of its own FMI version
    cat = read_catalogue(path)
    assert cat.fmi_version == f"{version}.0"
    assert cat.co_simulation.model_identifier == cat.model_exchange.model_identifier == name  # one binary, both
    assert cat.platforms == ("c-code", binary_folder(2))  # fmpy names both FMI versions' binaries this way
    if version == 3:
        assert "sources/buildDescription.xml" in members
        configs = read_build_description(str(path))
    else:  # the source files of <SourceFiles> in both interfaces (build data: not in the catalogue)
        configs = read_model_description(str(path)).buildConfigurations
    listed = configs[0].sourceFileSets[0].sourceFiles
    assert sorted(listed) == sorted(
        m[len("sources/") :] for m in members if m.startswith("sources/") and m.endswith(".c")
    )


@pytest.mark.parametrize("version", VERSIONS)
def test_every_fmi_function_is_exported_and_nothing_else(fmus, version, tmp_path):
    functions = fmi_function_names(version)
    for name in PLANTS:
        lib = tmp_path / f"{name}_{version}.so"  # a private copy: loading it never touches fmpy's library images
        with zipfile.ZipFile(fmus[(name, version)]) as zf:
            lib.write_bytes(zf.read(f"binaries/{binary_folder(version)}/{name}.so"))
        dll = ctypes.CDLL(str(lib))
        missing = [f for f in functions if not hasattr(dll, f)]
        assert missing == []
        if shutil.which("nm") and sys.platform.startswith("linux"):
            out = subprocess.run(
                ["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True
            ).stdout
            exported = {ln.split()[-1] for ln in out.splitlines() if ln.strip()}
            assert exported == set(functions)
            # no global state: the only writable data symbols are the C runtime's own
            out = subprocess.run(["nm", "--defined-only", str(lib)], capture_output=True, text=True, check=True).stdout
            writable = {ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 3 and ln.split()[1] in "bBdD"}
            assert writable <= {
                "_DYNAMIC",
                "_GLOBAL_OFFSET_TABLE_",
                "__TMC_END__",
                "__dso_handle",
                "completed.0",
                "__do_global_dtors_aux_fini_array_entry",
                "__frame_dummy_init_array_entry",
            }, writable


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", PLANTS)
def test_source_fmu_rebuilds_from_its_own_sources(fmus, name, version, tmp_path):
    """Only the files in sources/ (as listed by the FMU) are needed to rebuild a bit-identical binary."""
    original = Path(fmpy.extract(str(fmus[(name, version)]), unzipdir=str(tmp_path / "original")))
    rebuilt = Path(fmpy.extract(str(fmus[(name, version)]), unzipdir=str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    configs = (
        read_build_description(str(rebuilt))
        if version == 3
        else read_model_description(str(rebuilt)).buildConfigurations
    )
    sources = rebuilt / "sources"
    out = rebuilt / "binaries" / binary_folder(version) / f"{name}.so"
    out.parent.mkdir(parents=True)
    cmd = [
        build.find_compiler(),
        *build.CFLAGS,
        "-I",
        str(sources),
        "-o",
        str(out),
        *(str(sources / f) for f in configs[0].sourceFileSets[0].sourceFiles),
        *build.LIBS,
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    np.testing.assert_array_equal(short_trajectory(rebuilt, name), short_trajectory(original, name))


@pytest.mark.skipif(shutil.which("cmake") is None, reason="fmpy's source build needs cmake")
@pytest.mark.parametrize("name, version", [("wac", 3), ("three_inertia", 2)])
def test_fmpy_rebuilds_the_source_fmu_with_cmake(fmus, name, version, tmp_path):
    """An independent tool (fmpy's CMake build) compiles the sources the FMU carries."""
    from fmpy.build import build_platform_binary

    original = Path(fmpy.extract(str(fmus[(name, version)]), unzipdir=str(tmp_path / "original")))
    rebuilt = Path(fmpy.extract(str(fmus[(name, version)]), unzipdir=str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    build_platform_binary(str(rebuilt.resolve()))
    lib = rebuilt / "binaries" / binary_folder(version) / f"{name}.so"
    assert lib.is_file()
    if shutil.which("nm"):  # internal symbols stay hidden even with CMake's default visibility
        out = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
        assert not re.search(r"\b(glue_|model_)\w+", out)
    np.testing.assert_allclose(
        short_trajectory(rebuilt, name), short_trajectory(original, name), rtol=1e-13, atol=1e-15
    )


# ---------------------------------------------------------------------------------------------- cache


def test_cache_rebuilds_only_when_a_source_changes(wac_copy, tmp_path, count_compiles):
    cache = tmp_path / "cache"
    first = build_spec_fmu(wac_copy, 2, cache_dir=cache)
    assert len(count_compiles) == 1
    mtime = first.stat().st_mtime_ns
    again = build_spec_fmu(wac_copy, 2, cache_dir=cache)
    assert again == first and again.stat().st_mtime_ns == mtime and len(count_compiles) == 1  # unchanged: no build

    model = Path(wac_copy.source_dir) / "model.c"
    text = model.read_text()
    changed = text.replace("- p[P_b] * x[X_x2];", "- 2.0 * p[P_b] * x[X_x2];")
    assert changed != text
    model.write_text(changed)
    second = build_spec_fmu(wac_copy, 2, cache_dir=cache)
    assert second != first and len(count_compiles) == 2  # changed C source: rebuilt
    assert not first.exists()  # the stale build of the same plant and version is gone
    # ... and the new binary really runs the new equations: dx2/dt = -a sin(x1) - 2 b x2
    unz = Path(fmpy.extract(str(second), unzipdir=str(tmp_path / "unz")))
    with instance(unz, "me") as fmu:
        fmu.initialize()
        assert fmu.derivatives(np.array([0.0, 1.0]))[1] == pytest.approx(-2.0 * 0.2, abs=1e-15)

    respec = dataclasses.replace(
        wac_copy, params=(wac_copy.params[0], dataclasses.replace(wac_copy.params[1], default=0.3))
    )
    third = build_spec_fmu(respec, 2, cache_dir=cache)
    assert third != second and len(count_compiles) == 3  # a changed default value in the spec: rebuilt
    forced = build_spec_fmu(respec, 2, cache_dir=cache, force=True)
    assert forced == third and len(count_compiles) == 4
    assert sorted(p.name for p in cache.iterdir()) == [third.name]  # no temporary files left behind


def test_glue_change_changes_the_hash(wac_copy, tmp_path, monkeypatch):
    glue = tmp_path / "glue"
    shutil.copytree(build.GLUE_DIR, glue)
    monkeypatch.setattr(build, "GLUE_DIR", glue)
    before = {v: source_hash(wac_copy, v) for v in VERSIONS}
    with open(glue / "glue_core.c", "a") as fh:
        fh.write("\n/* a change */\n")
    after = {v: source_hash(wac_copy, v) for v in VERSIONS}
    assert all(before[v] != after[v] for v in VERSIONS)
    assert before[2] != before[3]


@pytest.mark.slow
def test_concurrent_builds_are_safe(wac_copy, tmp_path):
    cache = tmp_path / "cache"
    script = (
        "import dataclasses, sys; from pathlib import Path; from dcukf.plants.registry import get_plant; "
        "from dcukf.plants.build import build_spec_fmu; "
        "spec = dataclasses.replace(get_plant('wac'), source_dir=Path(sys.argv[1])); "
        "print(build_spec_fmu(spec, 3, cache_dir=Path(sys.argv[2]), force=True))"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(wac_copy.source_dir), str(cache)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    results = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), results
    paths = {out.strip() for out, _ in results}
    assert len(paths) == 1
    assert sorted(p.name for p in cache.iterdir()) == [Path(paths.pop()).name]
    assert fmpy.validation.validate_fmu(str(next(cache.iterdir()))) == []


def test_build_all_uses_the_cache(fmus, fmu_cache, count_compiles):
    paths = build_all(cache_dir=fmu_cache)
    assert sorted(paths) == sorted(fmus.values()) and count_compiles == []


def test_default_cache_dir_and_env_override(monkeypatch, tmp_path, wac_copy):
    monkeypatch.delenv("DCUKF_FMU_CACHE", raising=False)
    assert default_cache_dir() == REPO / "fmus"
    assert (REPO / "fmus" / "README.md").is_file()
    monkeypatch.setenv("DCUKF_FMU_CACHE", str(tmp_path / "elsewhere"))
    assert default_cache_dir() == tmp_path / "elsewhere"
    path = build_spec_fmu(wac_copy, 2)
    assert path.parent == tmp_path / "elsewhere"


# ---------------------------------------------------------------------------------------------- errors


def test_missing_compiler_says_what_to_install(wac_copy, tmp_path, monkeypatch):
    empty = tmp_path / "empty_bin"
    empty.mkdir()
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(empty))
    with pytest.raises(PlantError, match=r"no C compiler found.*apt-get install gcc"):
        build_spec_fmu(wac_copy, 2, cache_dir=tmp_path / "cache")
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(PlantError, match=r"CC='no-such-compiler-xyz'.*apt-get install gcc"):
        build_spec_fmu(wac_copy, 2, cache_dir=tmp_path / "cache")
    assert not (tmp_path / "cache").exists() or list((tmp_path / "cache").iterdir()) == []


def test_compile_error_is_reported_with_the_compiler_output(wac_copy, tmp_path):
    model = Path(wac_copy.source_dir) / "model.c"
    model.write_text(model.read_text().replace("dx[X_x1] = x[X_x2];", "dx[X_x1] = x[X_x3];"))
    with pytest.raises(PlantError, match=r"(?s)plant 'wac'.*failed.*X_x3"):
        build_spec_fmu(wac_copy, 2, cache_dir=tmp_path / "cache")
    assert list((tmp_path / "cache").iterdir()) == []


def test_bad_requests_are_refused(wac_copy, tmp_path):
    with pytest.raises(PlantError, match="unknown built-in plant 'wak'; did you mean 'wac'"):
        build_fmu("wak")
    with pytest.raises(PlantError, match="fmi_version 4 is not supported; valid: 2, 3"):
        build_fmu("wac", 4, cache_dir=tmp_path)
    (Path(wac_copy.source_dir) / "model.c").unlink()
    with pytest.raises(PlantError, match=r"no C equations \(\*\.c\)"):
        build_spec_fmu(wac_copy, 2, cache_dir=tmp_path)
    bad_name = dataclasses.replace(
        get_plant("wac"),
        states=(dataclasses.replace(get_plant("wac").states[0], name="x-1"), get_plant("wac").states[1]),
    )
    with pytest.raises(PlantError, match="'x-1' is not a C identifier"):
        build_spec_fmu(bad_name, 2, cache_dir=tmp_path)

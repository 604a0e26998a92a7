"""Golden traces of a user's own scenario, as a user makes them: the pythonfmu oscillator example recorded and
checked from a folder outside the checkout (``dcukf golden record / check``), a changed sensor std reported as
a scenario change and caught at the first differing tick, another build of an FMU swapped in under the same
file name (reported, and identical traces pass), and ``dcukf.testing.assert_golden`` in a test file that
pytest runs in a subprocess."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import dcukf
from dcukf import logs
from dcukf.cosim.campaign.golden import MANIFEST, MAX_RUNS, MAX_STEPS, Manifest, check, default_settings
from dcukf.commands.cli import main
from dcukf.cosim.run.resolve import load_scenario
from dcukf.plants.build import build_fmu

ROOT = Path(__file__).resolve().parents[3]
STD_OLD, STD_NEW = "std = 0.02", "std = 0.04"  # the 'range' sensor of node 2 (first sample at tick 1)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cli(*args: object, cwd: Path) -> tuple[int, str, str]:
    """``dcukf ARGS`` in-process from ``cwd``; returns (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    old = Path.cwd()
    try:
        os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # a bad flag value, refused by the argument parser
                code = exc.code
    finally:
        os.chdir(old)
    return code, out.getvalue(), err.getvalue()


def user_project(example_dir: Path, dest: Path) -> Path:
    """A user's folder outside the checkout holding the scenario, its FMU and its python model."""
    dest.mkdir(parents=True)
    for name in ("oscillator.toml", "oscillator.fmu", "oscillator_model.py"):
        shutil.copy2(example_dir / name, dest / name)
    assert not dest.resolve().is_relative_to(ROOT)
    return dest


@pytest.fixture(scope="module")
def recorded(example_dir, tmp_path_factory) -> dict:
    """``dcukf golden record oscillator.toml --dir golden`` in a user's project folder."""
    proj = user_project(example_dir, tmp_path_factory.mktemp("user") / "project")
    code, out, err = cli("golden", "record", "oscillator.toml", "--dir", "golden", cwd=proj)
    assert code == 0, out + err
    text = (proj / "oscillator.toml").read_text()
    assert text.count(STD_OLD) == 1
    (proj / "osc_std.toml").write_text(text.replace(STD_OLD, STD_NEW))  # same scenario name, one std changed
    return {"proj": proj, "out": out}


def test_record_writes_capped_runs_and_a_manifest(recorded):
    proj = recorded["proj"]
    folder = proj / "golden" / "oscillator"
    assert sorted(p.name for p in folder.iterdir()) == [MANIFEST, "run0000.mcap", "run0001.mcap"]
    sc = load_scenario(proj / "oscillator.toml")
    assert (sc.runs, sc.grid.steps) == (4, 200)  # the file says 4 runs of 200 steps: capped to keep files small
    m = Manifest.load(folder / MANIFEST)
    assert (m.scenario, m.scenario_file, m.scenario_sha256) == ("oscillator", "oscillator.toml", sc.hash)
    assert (m.runs, m.seed, m.duration, m.ticks) == (MAX_RUNS, 1, "2.5", MAX_STEPS + 1)
    assert m.fmus == {"oscillator.fmu": sha256(proj / "oscillator.fmu")}
    assert m.estimators == ("state_diffusion", "info_diffusion_im", "centralized")
    assert (m.dcukf_version, m.rtol, m.atol) == (dcukf.__version__, 1e-6, 1e-9)
    for k, name in enumerate(m.logs):
        data = logs.read(folder / name)
        assert data.status["status"] == "complete"
        assert (data.metadata["run"], data.metadata["seed"], data.metadata["ticks"]) == (str(k), "1", "51")
        assert data.metadata["log_format"] == m.log_format
        assert data.metadata["fmu.oscillator.fmu.sha256"] == m.fmus["oscillator.fmu"]
        assert len(data.topics["/truth"]["tick"]) == 51
    assert json.loads((folder / MANIFEST).read_text())["manifest_format"] == 1
    assert f"oscillator: new: 2 run(s) of 2.5 s, seed 1 -> golden{'/'}oscillator" in recorded["out"]


def test_check_unchanged_scenario_passes_and_writes_nothing(recorded):
    proj = recorded["proj"]
    folder = proj / "golden" / "oscillator"
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}
    code, out, err = cli("golden", "check", "oscillator.toml", "--dir", "golden", cwd=proj)
    assert code == 0, out + err
    assert "oscillator: OK: 2 run(s) x 13 topics agree within |new - golden| <= 1e-09 + 1e-06 * |golden|" in out
    assert "note:" not in out and not err
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()} == before


def test_changed_sensor_std_is_reported_and_fails_at_its_first_sample(recorded):
    proj = recorded["proj"]
    code, out, err = cli("golden", "check", "osc_std.toml", "--dir", "golden", cwd=proj)
    assert code == 1, out + err
    assert "note: the scenario text differs from the recorded one" in out
    assert f"-{STD_OLD}" in out and f"+{STD_NEW}" in out  # the unified diff of the scenario text
    line = next(ln for ln in out.splitlines() if "first difference" in ln)
    assert "run 0: /sensors/2 y[0] at tick 1 (t=0.05 s): new " in line and ", golden " in line

    # the same through the library: nothing differs before the range sensor's first sample (tick 1), and
    # there the noise is the same draw scaled by the new std
    result = check(proj / "osc_std.toml", proj / "golden")
    assert not result.ok and result.notes and "scenario text" in result.notes[0]
    run, d = result.first
    assert (run, d.topic, d.field, d.tick, d.component) == (0, "/sensors/2", "y", 1, (0,))
    for k, report in result.reports.items():
        assert report.topics["/truth"].ok and report.topics["/sensors/1"].ok and report.topics["/sensors/3"].ok
        assert not report.topics["/sensors/2"].ok
        ticks = [t.first.tick for t in report.topics.values() if t.first is not None]
        assert ticks and min(ticks) == 1
    golden = logs.read(proj / "golden" / "oscillator" / "run0000.mcap", topics=["/sensors/2"])
    clean = golden.topics["/sensors/2"]["y_clean"][d.message, 0]
    assert (d.a - clean) / (d.b - clean) == pytest.approx(0.04 / 0.02, rel=1e-9)


def test_fmu_swapped_for_another_build_is_reported_and_passes(tmp_path):
    """dcukf's three_inertia FMI 2.0 build recorded under the name three_inertia.fmu, then its FMI 3.0 build
    copied over it: the check names the sha256 change and passes (both builds give identical traces). In one
    process, so the new file must really be loaded (not a setup cached for the old one)."""
    fmi2, fmi3 = build_fmu("three_inertia", fmi_version=2), build_fmu("three_inertia", fmi_version=3)
    assert sha256(fmi2) != sha256(fmi3)
    text = (ROOT / "scenarios" / "three_inertia_multirate.toml").read_text()
    for old, new in [
        (
            'builtin = "three_inertia"\nfmi_version = 2',
            'fmu = "three_inertia.fmu"\nstate = ["th1", "omega1", "th2", "omega2", "th3", "omega3"]',
        ),
        ('kind = "linear" ', 'kind = "fmu"\nQ = 1e-6 '),
        ('name = "three_inertia_multirate"', 'name = "ti_user"'),
    ]:
        assert old in text
        text = text.replace(old, new, 1)
    (tmp_path / "ti_user.toml").write_text(text)
    shutil.copyfile(fmi2, tmp_path / "three_inertia.fmu")
    code, out, err = cli(
        "golden", "record", "ti_user.toml", "--dir", "golden", "--runs", 1, "--duration", 1, cwd=tmp_path
    )
    assert code == 0, out + err
    assert Manifest.load(tmp_path / "golden" / "ti_user" / MANIFEST).fmus == {"three_inertia.fmu": sha256(fmi2)}

    shutil.copyfile(fmi3, tmp_path / "three_inertia.fmu")
    code, out, err = cli("golden", "check", "ti_user.toml", "--dir", "golden", "--out", "new", cwd=tmp_path)
    assert code == 0, out + err
    assert (
        f"note: FMU three_inertia.fmu: its sha256 differs from the recorded one (another file under the same "
        f"name): recorded {sha256(fmi2)}, now {sha256(fmi3)}"
    ) in out
    assert "scenario text" not in out and "ti_user: OK: 1 run(s)" in out
    new = logs.read(tmp_path / "new" / "logs" / "run0000.mcap", topics=["/truth"])
    assert new.metadata["fmu.three_inertia.fmu.sha256"] == sha256(fmi3)


def test_cli_errors_exit_2_and_name_the_problem(recorded, tmp_path):
    proj = recorded["proj"]
    code, out, err = cli("golden", "check", "oscillator.toml", "--dir", tmp_path / "empty", cwd=proj)
    assert code == 2 and "no golden traces of scenario 'oscillator'" in err and "does not exist" in err
    assert "dcukf golden record SCENARIO --dir" in err

    bad = tmp_path / "bad"
    shutil.copytree(proj / "golden", bad)
    (bad / "oscillator" / MANIFEST).write_text("{not json")
    code, out, err = cli("golden", "check", "oscillator.toml", "wac_single_rate", "--dir", bad, cwd=proj)
    assert code == 2 and f"{bad / 'oscillator' / MANIFEST}: not a readable golden manifest" in err
    assert "no golden traces of scenario 'wac_single_rate'" in err and "golden sets there: oscillator" in err

    code, out, err = cli("golden", "record", "oscillator.toml", "osc_std.toml", "--dir", tmp_path / "dup", cwd=proj)
    assert code == 2 and "are both scenario 'oscillator'" in err and not (tmp_path / "dup").exists()
    code, out, err = cli("golden", "record", "oscillator.toml", "--dir", tmp_path / "x", "--runs", 0, cwd=proj)
    assert code == 2 and "runs" in err and not (tmp_path / "x").exists()


def test_recording_again_replaces_the_set(recorded, tmp_path):
    """Recording over an existing set rewrites it, and logs of runs beyond the new count go."""
    proj = recorded["proj"]
    shutil.copytree(proj / "golden", tmp_path / "golden")
    code, out, err = cli(
        "golden",
        "record",
        proj / "oscillator.toml",
        "--dir",
        tmp_path / "golden",
        "--runs",
        1,
        "--duration",
        0.5,
        "--seed",
        5,
        "--rtol",
        1e-3,
        cwd=proj,
    )
    assert code == 0 and "oscillator: recorded: 1 run(s) of 0.5 s, seed 5" in out, out + err
    folder = tmp_path / "golden" / "oscillator"
    assert sorted(p.name for p in folder.iterdir()) == [MANIFEST, "run0000.mcap"]
    m = Manifest.load(folder / MANIFEST)
    assert (m.runs, m.duration, m.ticks, m.seed, m.rtol, m.atol) == (1, "0.5", 11, 5, 1e-3, 1e-9)
    assert logs.read(folder / "run0000.mcap", topics=["/truth"]).metadata["seed"] == "5"


def test_keep_unchanged_reports_a_provenance_change_and_writes_nothing(recorded, tmp_path):
    """A comment added to the scenario and another file under the FMU's name with the same behaviour (a copy of
    the FMU with an extra zip member): traces within tolerance, so --keep-unchanged touches no file and says
    what differs; a moved trace (the std change) rewrites the set."""
    import zipfile

    proj = recorded["proj"]
    shutil.copytree(proj / "golden", tmp_path / "golden")
    for name in ("oscillator_model.py",):
        shutil.copy2(proj / name, tmp_path / name)
    shutil.copyfile(proj / "oscillator.fmu", tmp_path / "oscillator.fmu")
    with zipfile.ZipFile(tmp_path / "oscillator.fmu", "a") as z:
        z.writestr("documentation/note.txt", "rebuilt")
    (tmp_path / "oscillator.toml").write_text((proj / "oscillator.toml").read_text() + "# a comment\n")
    folder = tmp_path / "golden" / "oscillator"
    for p in folder.iterdir():
        os.utime(p, ns=(1_000_000_000, 1_000_000_000))
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}
    code, out, err = cli("golden", "record", "oscillator.toml", "--dir", "golden", "--keep-unchanged", cwd=tmp_path)
    assert code == 0, out + err
    assert "oscillator: unchanged (same settings, traces within tolerance)" in out
    assert "note: the scenario text differs" in out and "+# a comment" in out
    assert "note: FMU oscillator.fmu: its sha256 differs" in out
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()} == before

    (tmp_path / "oscillator.toml").write_text((proj / "osc_std.toml").read_text())
    code, out, err = cli("golden", "record", "oscillator.toml", "--dir", "golden", "--keep-unchanged", cwd=tmp_path)
    assert code == 0 and "oscillator: changed:" in out and "run 0 moved beyond tolerance: /" in out, out + err
    assert Manifest.load(folder / MANIFEST).scenario_sha256 == load_scenario(tmp_path / "oscillator.toml").hash


def test_default_settings_cap_runs_and_duration(example_dir):
    sc = load_scenario(example_dir / "oscillator.toml")  # 4 runs, 200 steps of 0.05 s, seed 1
    assert default_settings(sc) == {"runs": 2, "seed": 1, "duration": "2.5", "log": "full"}
    assert default_settings(sc, runs=3, seed=7, duration=20) == {"runs": 3, "seed": 7, "duration": "20", "log": "full"}
    short = sc.with_overrides(runs=1, duration="3/10")
    assert default_settings(short) == {"runs": 1, "seed": 1, "duration": "0.3", "log": "full"}


HELPER_TESTS = """
from pathlib import Path

import pytest

from dcukf.testing import GoldenChangeWarning, assert_golden

HERE = Path(__file__).parent


def test_unchanged_scenario_passes():
    result = assert_golden(HERE / "oscillator.toml", HERE / "golden")
    assert result.ok and not result.notes


def test_changed_std_raises_with_the_first_difference():
    with pytest.raises(AssertionError) as info:
        assert_golden(HERE / "osc_std.toml", HERE / "golden")
    first, *rest = str(info.value).splitlines()
    assert first.startswith("oscillator: run 0: /sensors/2 y[0] at tick 1 (t=0.05 s): new ")
    assert any("scenario text differs" in line for line in rest)


def test_wider_tolerance_passes_with_a_warning():
    with pytest.warns(GoldenChangeWarning, match="scenario text differs"):
        assert_golden(HERE / "osc_std.toml", HERE / "golden", rtol=0, atol=1e6)


def test_left_failing_on_purpose():
    assert_golden(HERE / "osc_std.toml", HERE / "golden")
"""


def test_assert_golden_in_a_users_pytest_run(recorded):
    """A test file of the user's, run by pytest in a subprocess from the user's folder: three tests pass, and the
    one left failing shows the first difference as its AssertionError."""
    proj = recorded["proj"]
    (proj / "test_my_golden.py").write_text(HELPER_TESTS)
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_my_golden.py"],
        cwd=proj,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 1, r.stdout + r.stderr
    assert re.search(r"\b1 failed, 3 passed\b", r.stdout), r.stdout
    assert "FAILED test_my_golden.py::test_left_failing_on_purpose" in r.stdout
    assert "AssertionError: oscillator: run 0: /sensors/2 y[0] at tick 1 (t=0.05 s): new " in r.stdout


def test_importing_dcukf_testing_is_light():
    code = (
        "import sys, dcukf.testing; heavy = [m for m in ('numpy', 'fmpy', 'mcap', 'dcukf.cosim', 'dcukf.logs') "
        "if m in sys.modules]; print(heavy)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr


# ------------------------------------------------------------------------------------------------ README
def readme_section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("\n## Golden-trace tests for your own scenarios\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end != -1 else None]


def test_readme_example_runs_as_written(example_dir, tmp_path):
    """The README section's project layout, commands and test file, exactly as written: the commands record and
    check, and pytest passes the test file."""
    section = readme_section()
    bash = "\n".join(re.findall(r"^```bash\n(.*?)^```", section, re.S | re.M))
    (test_file,) = re.findall(r"^```python\n(.*?)^```", section, re.S | re.M)
    commands = [shlex.split(ln, comments=True) for ln in bash.splitlines() if ln.startswith("dcukf golden ")]
    assert [c[:2] for c in commands] == [["dcukf", "golden"]] * len(commands)
    assert {c[2] for c in commands} >= {"record", "check"}
    assert "assert_golden" in test_file and "pytest" in section

    proj = user_project(example_dir, tmp_path / "my_project")
    (proj / "tests").mkdir()
    for c in commands:
        code, out, err = cli(*c[1:], cwd=proj)
        assert code == 0, f"{' '.join(c)}: {out}{err}"
    assert (proj / "tests" / "golden" / "oscillator" / MANIFEST).is_file()
    (proj / "tests" / "test_golden.py").write_text(test_file)
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
        cwd=proj,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and re.search(r"\b1 passed\b", r.stdout), r.stdout + r.stderr

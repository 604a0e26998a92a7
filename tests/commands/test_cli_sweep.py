"""The sweep of malformed inputs that found issue 21's classes, kept as tests: scenarios generated from
``wac_single_rate`` with one key set to a wrong, out-of-range or huge value (property-based, ``hypothesis``), and
every CLI command given a bad path, value or flag combination. Each input ends in one line (``dcukf: error: ...``
naming the file and key, or argparse's one-line usage error) and exit 2, or runs; never a traceback, never an
``internal error``, never a hang (``dcukf check`` answers within ``CHECK_S``)."""

from __future__ import annotations

import contextlib
import io
import time
import tomllib
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

import tomlkit  # noqa: E402

from dcukf.commands.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BASE_TEXT = (ROOT / "scenarios" / "wac_single_rate.toml").read_text()
BASE = tomllib.loads(BASE_TEXT)
#: seconds `dcukf check` may take on any generated scenario (it answers at once or is bounded by its caps)
CHECK_S = 30.0


def dcukf(argv: list[str]) -> tuple[int, str, float]:
    """``dcukf ARGV`` in this process: (exit code, standard error, seconds)."""
    err, out = io.StringIO(), io.StringIO()
    t0 = time.monotonic()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue(), time.monotonic() - t0


def one_line_or_success(code: int, err: str) -> None:
    """The property every input must have."""
    assert "Traceback" not in err and "internal error" not in err, err
    errors = [line for line in err.splitlines() if "error:" in line]
    if code == 2:
        other = [ln for ln in err.splitlines() if ln.strip() and "warning:" not in ln]
        assert len(errors) == 1 and len(other) == 1, err
    else:
        assert code in (0, 1) and not errors, (code, err)


def leaf_paths(table, prefix=()) -> list[tuple]:
    """Every key path of the base scenario to a value (list items included)."""
    out = []
    if isinstance(table, dict):
        for k, v in table.items():
            out += leaf_paths(v, (*prefix, k)) if isinstance(v, (dict, list)) and v else [(*prefix, k)]
    elif isinstance(table, list):
        for i, v in enumerate(table):
            out += leaf_paths(v, (*prefix, i)) if isinstance(v, (dict, list)) and v else [(*prefix, i)]
    return out


PATHS = leaf_paths(BASE)
#: wrong, degenerate, out-of-range and huge values of every TOML type
VALUES = st.one_of(
    st.sampled_from(
        [
            0,
            -1,
            1,
            2,
            10**9,
            10**15,
            -(10**12),
            0.0,
            -0.5,
            1e300,
            -1e300,
            1e-300,
            float("inf"),
            float("nan"),
            True,
            "",
            "x",
            "../../etc/passwd",
            "/etc/passwd",
            [],
            [[]],
            [0],
            [1, 2, 3],
            {},
            {"model": "delay", "ticks": 10**9},
            {"model": "random_delay", "max": 10**8},
        ]
    ),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.lists(st.integers(min_value=-3, max_value=10), max_size=4),
)


def mutated(path: tuple, value) -> str:
    doc = tomllib.loads(BASE_TEXT)
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return tomlkit.dumps(doc)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PATHS), value=VALUES)
def test_dcukf_check_on_a_scenario_with_one_bad_value_is_one_line_or_runs(tmp_path_factory, path, value):
    folder = tmp_path_factory.mktemp("sweep")
    scenario = folder / "S.toml"
    try:
        scenario.write_text(mutated(path, value))
    except (ValueError, TypeError):  # a value TOML cannot hold at that place
        return
    code, err, took = dcukf(["check", str(scenario)])
    one_line_or_success(code, err)
    assert took < CHECK_S, f"dcukf check took {took:.0f} s on {path} = {value!r}"
    if code == 2:
        assert "S.toml" in err, err  # the file is named


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PATHS), value=VALUES)
def test_dcukf_run_on_a_scenario_with_one_bad_value_is_one_line_or_runs(tmp_path_factory, path, value):
    folder = tmp_path_factory.mktemp("sweep")
    scenario = folder / "S.toml"
    try:
        scenario.write_text(mutated(path, value))
    except (ValueError, TypeError):
        return
    code, err, _ = dcukf(
        [
            "run",
            str(scenario),
            "--runs",
            "1",
            "--duration",
            "0.3",
            "--workers",
            "1",
            "--log",
            "none",
            "--out",
            str(folder / "o"),
        ]
    )
    one_line_or_success(code, err)


TEXTS = {  # whole files that are not scenarios
    "empty": "",
    "binary": "\x00\x01\x02",
    "bom": "\ufeff" + BASE_TEXT,
    "not toml": "[[[",
    "a list": "a = [1,",
    "no plant": 'name = "x"\n',
    "unknown key": BASE_TEXT + "\nbogus = 1\n",
}


@pytest.mark.parametrize("case", list(TEXTS))
def test_whole_files_that_are_not_scenarios(tmp_path, case):
    path = tmp_path / "S.toml"
    path.write_text(TEXTS[case], encoding="utf-8")
    code, err, _ = dcukf(["check", str(path)])
    one_line_or_success(code, err)
    assert code == (0 if case == "bom" else 2), err


@pytest.fixture
def afile(tmp_path) -> Path:
    path = tmp_path / "AFILE"
    path.write_text("not a folder\n")
    return path


def commands(tmp_path: Path, afile: Path) -> dict[str, list[str]]:
    """Command lines that must each be one line and exit 2 (issue 21 items 6, 7, 9)."""
    out = str(tmp_path / "o")
    return {
        "golden record --dir a file": ["golden", "record", "wac_single_rate", "--dir", str(afile)],
        "golden record --dir under a file": ["golden", "record", "wac_single_rate", "--dir", f"{afile}/a/b"],
        "golden record --rtol -1": ["golden", "record", "wac_single_rate", "--dir", out, "--rtol", "-1"],
        "golden check --atol nan": ["golden", "check", "wac_single_rate", "--dir", out, "--atol", "nan"],
        "study --out a file": ["study", "loss", "wac_single_rate", "--quick", "--out", str(afile)],
        "study --runs 0": ["study", "loss", "wac_single_rate", "--runs", "0"],
        "layout --out under a file": ["layout", "wac_single_rate", "--out", f"{afile}/x.json"],
        "layout --out unwritable": ["layout", "wac_single_rate", "--out", "/proc/dcukf-no/x.json"],
        "run --federates without helics": ["run", "wac_single_rate", "--federates", "2", "--out", out],
        "run --timeout without helics": ["run", "wac_single_rate", "--timeout", "5", "--out", out],
        "run --broker without helics": ["run", "wac_single_rate", "--broker", "tcp://127.0.0.1:1", "--out", out],
        "run --timeout -1 with helics": ["run", "wac_single_rate", "--engine", "helics", "--timeout", "-1"],
        "run --live-wait without --live": ["run", "wac_single_rate", "--live-wait", "3", "--out", out],
        "run --live-wait -3": ["run", "wac_single_rate", "--live", "--live-wait", "-3", "--out", out],
        "run --estimators empty": ["run", "wac_single_rate", "--estimators", "", "--out", out],
        "run --estimators a,,b": ["run", "wac_single_rate", "--estimators", "isolated,,centralized", "--out", out],
        "run --live 99999": ["run", "wac_single_rate", "--live", "99999", "--out", out],
        "run --runs -1": ["run", "wac_single_rate", "--runs", "-1", "--out", out],
        "run --seed -1": ["run", "wac_single_rate", "--seed", "-1", "--out", out],
        "run --out a file": ["run", "wac_single_rate", "--runs", "1", "--out", str(afile)],
        "run a missing file": ["run", str(tmp_path / "missing.toml")],
        "run a folder": ["run", str(tmp_path)],
        "check --window 0": ["check", "wac_single_rate", "--window", "0"],
        "check --window huge": ["check", "wac_single_rate", "--window", "100000"],
        "inspect a missing log": ["inspect", str(tmp_path / "missing.mcap")],
        "inspect a text file": ["inspect", str(afile)],
        "export a text file": ["export", str(afile), "--topic", "*", "--csv", out + ".csv"],
        "plot a text file": ["plot", str(afile), "--out", out + ".png"],
        "diff two text files": ["diff", str(afile), str(afile)],
        "diff --rtol -1": ["diff", str(afile), str(afile), "--rtol", "-1"],
        "fmu info a text file": ["fmu", "info", str(afile)],
        "reproduce --runs 0": ["reproduce", "--runs", "0"],
        "reproduce --out a file": ["reproduce", "--quick", "--out", str(afile)],
        "helics broker --federates 0": ["helics", "broker", "--federates", "0"],
        "helics federate without a role": ["helics", "federate", "wac_single_rate"],
        "an unknown command": ["bogus"],
    }


CASES = list(commands(Path("/x"), Path("/x/AFILE")))


@pytest.mark.parametrize("case", CASES)
def test_every_command_turns_a_bad_path_value_or_flag_into_one_line(tmp_path, afile, case):
    code, err, _ = dcukf(commands(tmp_path, afile)[case])
    assert code == 2, (code, err)
    one_line_or_success(code, err)

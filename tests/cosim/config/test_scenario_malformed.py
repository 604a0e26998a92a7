"""Malformed and suspicious scenarios (issue 10): each gets the exact one-line message naming the file and
the key, before anything runs; the suspicious ones load with a one-line ScenarioWarning."""

from __future__ import annotations

import warnings

import pytest

from dcukf.cosim.errors import ScenarioError, ScenarioWarning
from dcukf.cosim.run.resolve import load_scenario
from test_scenario import BASE, edit, fails, write

TI = """\
name = "ti"
duration = 1.0
[plant]
builtin = "three_inertia"
parameters = { J1 = 1.0 }
[model]
kind = "linear"
[initial]
mean = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[estimate]
cov = 1.0
[[sensors]]
node = 1
outputs = ["h_th12"]
std = 0.1
period = 0.1
[network]
nodes = [1]
[[estimators]]
kind = "isolated"
"""

CASES = {
    "name with a path": (
        edit(BASE, 'name = "tiny"', 'name = "../../x"'),
        "name",
        "'../../x' is not a valid name: use letters, digits, '_', '-' and '.', starting with a letter "
        "or digit, at most 100 characters (it names the output folder runs/<name>)",
    ),
    "absolute name": (edit(BASE, 'name = "tiny"', 'name = "/abs"'), "name", "'/abs' is not a valid name"),
    "runs too many": (
        edit(BASE, "runs = 2", "runs = 1000000000000"),
        "runs",
        "must be <= 10,000,000, got 1,000,000,000,000",
    ),
    "duration too long": (
        edit(BASE, "duration = 1.0", "duration = 1e12"),
        "duration",
        "10,000,000,000,000 base periods of 1/10 s is more than dcukf runs (100,000,000 ticks at "
        "most); shorten the duration or lengthen the base period",
    ),
    "disconnected graph": (
        edit(BASE, "edges = [[1, 2], [1, 3], [2, 3], [3, 4]]", "edges = [[1, 2], [3, 4]]"),
        "network.edges",
        "the communication graph is not connected: its parts are [[1, 2], [3, 4]]; add edges joining them",
    ),
    "sensor never samples": (
        edit(BASE, "std = 0.4\nperiod = 0.3", "std = 0.4\nperiod = 0.3\noffset = 11"),
        "sensors[3].offset",
        "the sensor would never sample: its first sample is tick 11 but the run ends at tick "
        "10; valid offsets: 0 .. 10",
    ),
    "steady_after beyond the run": (
        BASE + "[metrics]\nsteady_after = 10\n",
        "metrics.steady_after",
        "the run has 10 steps (duration / base period), so no tick is after "
        "steady_after = 10: the steady-state window would be empty; valid: 0 .. 9",
    ),
    "zero inertia": (edit(TI, "J1 = 1.0", "J1 = 0.0"), "plant.parameters.J1", "must be > 0, got 0.0"),
    "negative inertia in the model": (
        edit(TI, 'kind = "linear"', 'kind = "linear"\nparameters = { J2 = -1.0 }'),
        "model.parameters.J2",
        "must be > 0, got -1.0",
    ),
    "hinf theta zero": (
        BASE + '[[estimators]]\nname = "h"\nkind = "hinf"\noptions = { theta = 0 }\n',
        "estimators[2].options.theta",
        "must be > 0, got 0; valid: a number > 0 (inf allowed)",
    ),
    "negative rounds": (
        BASE + '[[estimators]]\nname = "w"\nkind = "wac_ukf"\noptions = { rounds = -5 }\n',
        "estimators[2].options.rounds",
        "must be >= 1, got -5; valid: an integer in [1, 1000]",
    ),
    "unknown mean": (
        edit(BASE, 'options = { mean = "information" }', 'options = { mean = "median" }'),
        "estimators[1].options.mean",
        "'median' is not valid; valid: diffusion, information",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_scenario_names_file_and_key(tmp_path, case):
    text, key, message = CASES[case]
    fails(tmp_path, text, key, message)


def _loads_with_warning(tmp_path, text) -> tuple[object, list[str]]:
    p = write(tmp_path, text)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        sc = load_scenario(p)
    return sc, [str(x.message) for x in w if issubclass(x.category, ScenarioWarning)]


def test_outage_after_the_end_warns(tmp_path):
    text = BASE + "[[network.outages]]\nlink = [1, 2]\nstart = 5.0\n"
    _, msgs = _loads_with_warning(tmp_path, text)
    assert msgs == [
        f"{tmp_path / 's.toml'}: network.outages[0].start: the outage starts at 5.0 s, at or after the "
        f"end of the run (1 s): it has no effect"
    ]


def test_no_process_noise_warns_that_q_is_zero(tmp_path):
    text = edit(BASE, "[plant.noise]\nw1 = 0.01\nw2 = 0.1\n", "")
    sc, msgs = _loads_with_warning(tmp_path, text)
    assert not sc.model.Q.any()
    assert len(msgs) == 1 and msgs[0].startswith(
        f"{tmp_path / 's.toml'}: model.Q: built-in plant 'wac' has no process-noise inputs"
    )


@pytest.mark.filterwarnings("ignore:.*the filter's Q is zero:dcukf.cosim.errors.ScenarioWarning")  # expected here
def test_built_in_inputs_default_to_their_start_values(tmp_path):
    """A three-inertia scenario without plant.inputs gets every torque at its default (0), in the plant's
    order, so every run has the (1, 3) input the model expects."""
    sc = load_scenario(write(tmp_path, TI))
    assert dict(sc.plant.inputs) == {"u1": 0.0, "u2": 0.0, "u3": 0.0}
    reordered = load_scenario(
        write(
            tmp_path,
            edit(TI, "parameters = { J1 = 1.0 }", "parameters = { J1 = 1.0 }\ninputs = { u3 = 0.5, u1 = 0.1 }"),
            "r.toml",
        )
    )
    assert list(reordered.plant.inputs.items()) == [("u1", 0.1), ("u2", 0.0), ("u3", 0.5)]


def test_short_duration_override_keeps_a_default_window_and_warns_on_a_given_one(tmp_path):
    sc = load_scenario(write(tmp_path, BASE))
    assert not sc.metrics.steady_given and sc.metrics.steady_after == 9  # 10 steps: ticks after 9
    assert sc.with_overrides(duration="0.5").metrics.steady_after == 4
    given = load_scenario(write(tmp_path, BASE + "[metrics]\nsteady_after = 5\n", "g.toml"))
    with pytest.warns(ScenarioWarning, match="steady-state window .* is empty"):
        given.with_overrides(duration="0.3")


def test_fmu_with_event_indicators_is_refused_as_the_fmu_model(tmp_path):
    """A bouncing-ball-like FMU (state events) cannot be the 'fmu' process model: the filter would not see
    its events. The same FMU stays usable as the truth with a python or linear model."""
    import zipfile
    from test_scenario import FMU_SCENARIO, MD, ME, CS

    with zipfile.ZipFile(tmp_path / "ev.fmu", "w") as z:
        z.writestr(
            "modelDescription.xml",
            MD.format(interfaces=ME + CS).replace(
                'guid="{00000000-0000-0000-0000-000000000001}"',
                'guid="{00000000-0000-0000-0000-000000000001}" numberOfEventIndicators="1"',
            ),
        )
        z.writestr("binaries/linux64/Syn.so", b"\0placeholder")
    p = write(tmp_path, edit(FMU_SCENARIO.format(fmu="ev.fmu"), 'kind = "fmu"', 'kind = "fmu"\nQ = 1e-4'))
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(e.value).startswith(
        f"{p}: model.kind: FMU '{tmp_path / 'ev.fmu'}' has 1 event indicator(s): its dynamics switch at state events"
    ), str(e.value)


def test_cli_prints_a_warning_as_one_line(tmp_path, capsys):
    from dcukf.commands.cli import main

    p = write(tmp_path, BASE + "[[network.outages]]\nnode = 4\nstart = 3.0\n")
    assert main(["check", str(p)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err == [
        f"dcukf: warning: {p}: network.outages[0].start: the outage starts at 3.0 s, at or after the end "
        f"of the run (1 s): it has no effect"
    ]


@pytest.mark.parametrize("command", ["check wac_multirate", "inspect {golden}"])
def test_piping_into_head_ends_quietly(command):
    """`dcukf ... | head -n 1`: no BrokenPipeError traceback when the reader closes early."""
    import subprocess
    import sys
    from pathlib import Path

    golden = Path(__file__).resolve().parents[2] / "golden" / "three_inertia_multirate" / "run0000.mcap"
    command = command.format(golden=golden)  # both print only after seconds of work: head has exited by then
    r = subprocess.run(
        f"{sys.executable} -m dcukf.commands.cli {command} | head -n 1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.stdout.count("\n") == 1
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr

"""Third-party FMU plants through the whole path: scenario -> assembly -> master -> MCAP -> logs.read -> diff.

The FMUs come from other generators than our C glue: pythonfmu (FMI 2.0, Co-Simulation only: the filters use
a python or a linear model) and pythonfmu3 (FMI 3.0 with Model Exchange: the filters use the FMU itself, h
included). Our own FMI 3.0 build is also brought in by path, as a user would. Every run goes through
``cosim.cli.main`` like ``dcukf run``; bad scenarios must stop with exit code 2 before anything runs.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import re
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from dcukf import logs
from dcukf.cosim.run.assembly import assemble, sensor_model
from dcukf.commands.cli import main
from dcukf.cosim.run.streams import SOURCE_PROCESS, SOURCE_SENSOR, SOURCE_X0, run_streams
from dcukf.cosim.config.files import list_builtin
from dcukf.cosim.run.resolve import load_scenario
from dcukf.plants.build import build_fmu

ROOT = Path(__file__).resolve().parents[3]
OMEGA, ZETA, D, FORCE = 2.0, 0.1, 1.0, 0.5  # oscillator.toml's plant values


def run(scenario: Path, out: Path, *extra: object) -> int:
    """``dcukf run SCENARIO --out OUT --workers 1 ...``; returns the exit code."""
    return main(["run", str(scenario), "--out", str(out), "--workers", "1", *map(str, extra)])


def diff(a: Path, b: Path, *extra: object) -> int:
    return main(["diff", str(a), str(b), *map(str, extra)])


def edit(text: str, old: str, new: str) -> str:
    assert old in text, f"test setup: {old!r} not in the scenario"
    return text.replace(old, new, 1)


def variant(folder: Path, name: str, text: str) -> Path:
    """Write a scenario variant next to the example (so relative FMU paths and entry points resolve)."""
    p = folder / f"{name}.toml"
    p.write_text(text)
    return p


def zoh(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact one-period map of the oscillator: x+ = Phi x + g (force + w), for inputs held over dt."""
    M = np.zeros((3, 3))
    M[:2, :2] = [[0.0, 1.0], [-(OMEGA**2), -2.0 * ZETA * OMEGA]]
    M[1, 2] = 1.0
    E = scipy.linalg.expm(M * dt)
    return E[:2, :2], E[:2, 2]


# ------------------------------------------------------------------------------------------ shared runs
@pytest.fixture(scope="module")
def osc_a(example_dir, tmp_path_factory) -> Path:
    """The shipped example, exactly as written but shortened: 2 runs of 3 s (seed 1)."""
    out = tmp_path_factory.mktemp("osc_a")
    assert run(example_dir / "oscillator.toml", out, "--runs", 2, "--duration", 3) == 0
    return out


# ------------------------------------------------------------------------------------------ the example
def test_examples_are_not_builtin_scenarios():
    names = [n for n, _ in list_builtin()]
    assert names and not any(n.startswith("oscillator") for n in names)
    assert (ROOT / "scenarios" / "examples" / "oscillator.toml").is_file()


def test_readme_shows_the_shipped_example():
    """The README's example scenario is the shipped file, verbatim, and the build command is the shipped one."""
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Bringing your own FMU") :]
    blocks = re.findall(r"```toml\n(.*?)```", section, re.S)
    shipped = (ROOT / "scenarios" / "examples" / "oscillator.toml").read_text()
    assert shipped in blocks
    assert "python scenarios/examples/build_oscillator_fmu.py" in section
    assert "dcukf run scenarios/examples/oscillator.toml" in section


def test_pythonfmu_run_log_and_truth(example_dir, osc_a):
    """pythonfmu FMU (FMI 2.0 CS) + python model: the logs hold the FMU's truth, noise and sensors exactly."""
    sc = load_scenario(example_dir / "oscillator.toml")
    summary = json.loads((osc_a / "summary.json").read_text())
    assert summary["scenario"] == "oscillator" and summary["runs"] == 2 and summary["ticks"] == 61
    assert all(e["diverged"] == 0 for e in summary["estimators"].values())

    fmu = example_dir / "oscillator.fmu"
    for k in (0, 1):
        data = logs.read(osc_a / "logs" / f"run{k:04d}.mcap")
        assert data.status["status"] == "complete"
        meta = data.metadata
        assert (meta["scenario"], meta["seed"], meta["run"], meta["states"]) == ("oscillator", "1", str(k), "p,v")
        assert meta["fmu.oscillator.fmu.sha256"] == hashlib.sha256(fmu.read_bytes()).hexdigest()
        assert data.attachments["oscillator.toml"].decode() == sc.text

        # truth: x0 from the run's stream, then the exact ZOH solution with the run's noise on input w
        truth = data.topics["/truth"]
        x, T = truth["x"], len(truth["x"])
        np.testing.assert_array_equal(truth["tick"], np.arange(T))
        z = run_streams(1, k, SOURCE_X0).standard_normal(2)
        np.testing.assert_allclose(x[0], sc.initial.mean + sc.initial.chol @ z, rtol=0, atol=1e-15)
        w = run_streams(1, k, SOURCE_PROCESS).standard_normal((T, 1))[:, 0] * 0.05
        Phi, g = zoh(0.05)
        x_ref = x[:-1] @ Phi.T + np.outer(FORCE + w[:-1], g)
        np.testing.assert_allclose(x[1:], x_ref, rtol=0, atol=1e-9)  # the FMU's own RK4, 10 steps/period
        np.testing.assert_array_equal(truth["u"], np.full((T, 1), FORCE))

        # sensors: the FMU's outputs at each sensor's own ticks, plus the run's noise for that sensor
        for i, (topic, ticks, clean, std) in enumerate(
            [
                ("/sensors/1", np.arange(0, T, 2), x[::2, 0], 0.05),
                ("/sensors/2", np.arange(1, T, 3), np.hypot(x[1::3, 0], D), 0.02),
                ("/sensors/3", np.arange(1, T, 2), x[1::2, 1], 0.1),
            ]
        ):
            s = data.topics[topic]
            np.testing.assert_array_equal(s["tick"], ticks)
            np.testing.assert_allclose(s["y_clean"][:, 0], clean, rtol=0, atol=1e-12)
            v = run_streams(1, k, SOURCE_SENSOR + i).standard_normal((T, 1))[ticks, 0] * std
            np.testing.assert_allclose(s["y"][:, 0] - s["y_clean"][:, 0], v, rtol=0, atol=1e-12)

        # the estimators track the truth: the error after 2 s is a fraction of the initial one
        for name in ("state_diffusion", "info_diffusion_im", "centralized"):
            est = data.topics[f"/estimators/{name}/estimate"]["x"]  # (T, N, 2)
            err = np.linalg.norm(est - x[:, None, :], axis=-1).max(axis=1)
            assert err[-20:].max() < 0.25 * err[0], (name, err[0], err[-20:].max())


def test_pythonfmu_diff_same_and_other_seed(example_dir, osc_a, tmp_path, capsys):
    """Two runs with the seed agree (exit 0), whatever the batch; another seed differs (exit 1)."""
    assert run(example_dir / "oscillator.toml", tmp_path / "b", "--runs", 1, "--duration", 3) == 0
    assert run(example_dir / "oscillator.toml", tmp_path / "c", "--runs", 1, "--duration", 3, "--seed", 2) == 0
    capsys.readouterr()
    a0 = osc_a / "logs" / "run0000.mcap"
    assert diff(tmp_path / "b" / "logs" / "run0000.mcap", a0) == 0
    assert "OK:" in capsys.readouterr().out
    assert diff(tmp_path / "c" / "logs" / "run0000.mcap", a0) == 1
    out = capsys.readouterr().out
    assert "/truth" in out and "first difference" in out.lower()


def test_pythonfmu_in_worker_processes(example_dir, osc_a, tmp_path):
    """The default engine (spawned worker processes) loads the pythonfmu FMU in each worker: same logs."""
    out = tmp_path / "w"
    assert (
        main(
            [
                "run",
                str(example_dir / "oscillator.toml"),
                "--out",
                str(out),
                "--runs",
                "2",
                "--duration",
                "3",
                "--workers",
                "2",
                "--batch",
                "1",
            ]
        )
        == 0
    )
    for k in (0, 1):
        assert diff(out / "logs" / f"run{k:04d}.mcap", osc_a / "logs" / f"run{k:04d}.mcap") == 0


@pytest.mark.filterwarnings("ignore:.*the filter's Q is zero:dcukf.cosim.errors.ScenarioWarning")  # expected here
def test_pythonfmu_linear_model_without_noise(example_dir, tmp_path, capsys):
    """Linear filter model (A, B, C) on the CS-only FMU, no process-noise input at all (Q = 0 derived)."""
    text = (example_dir / "oscillator.toml").read_text()
    text = edit(text, "noise = { w = 0.05 }", "")
    model = text[text.index("[model]") : text.index("[initial]")]
    text = text.replace(
        model,
        '[model]\nkind = "linear"\nA = [[0.0, 1.0], [-4.0, -0.4]]\nB = [[0.0], [1.0]]\n'
        "C = { p = [1.0, 0.0], v = [0.0, 1.0] }\n\n",
    )
    p = variant(example_dir, "osc_linear_bad", text)
    assert run(p, tmp_path / "bad", "--runs", 1, "--duration", 1) == 2  # 'dist' is not linear in x
    err = capsys.readouterr().err
    assert f"{p}: sensors[1].outputs[0]: the linear model has no row for output 'dist'" in err
    assert not (tmp_path / "bad").exists()

    p = variant(example_dir, "osc_linear", edit(text, 'outputs = ["dist"]', 'outputs = ["p"]'))
    sc = load_scenario(p)
    assert sc.plant.noise == {} and not sc.model.Q.any() and "zero" in sc.model.Q_source
    assert run(p, tmp_path / "lin", "--runs", 1, "--duration", 3) == 0
    data = logs.read(tmp_path / "lin" / "logs" / "run0000.mcap")
    x = data.topics["/truth"]["x"]
    Phi, g = zoh(0.05)
    np.testing.assert_allclose(x[1:], x[:-1] @ Phi.T + FORCE * g, rtol=0, atol=1e-9)  # no noise entered
    assert data.topics["/truth"]["w"].shape[-1] == 0
    est = data.topics["/estimators/centralized/estimate"]["x"][:, 0]
    assert np.abs(est[-1] - x[-1]).max() < 0.05


def test_fmi3_pythonfmu3_with_its_own_model_exchange(example_dir_fmi3, osc_a, tmp_path):
    """pythonfmu3 FMU (FMI 3.0 ME + CS), model kind 'fmu': f and h come from the FMU. The same physics and
    seed as the FMI 2.0 run with the python model, so the logs agree to rounding."""
    p = example_dir_fmi3 / "oscillator_fmi3.toml"
    sc = load_scenario(p)
    assert sc.plant.fmi_version == 3 and sc.plant.model_exchange and sc.model.kind == "fmu"
    setup = assemble(sc)
    try:
        X = np.random.default_rng(0).standard_normal((3, 5, 2))
        np.testing.assert_allclose(setup.sensor_models["range"](X)[..., 0], np.hypot(X[..., 0], D), rtol=1e-15)
        np.testing.assert_allclose(setup.sensor_models["vel"](X)[..., 0], X[..., 1], rtol=0, atol=0)
        J = setup.sensor_models["range"].jacobian(X[0, 0])
        np.testing.assert_allclose(J, [[X[0, 0, 0] / np.hypot(X[0, 0, 0], D), 0.0]], atol=1e-8)
        dx = setup.model.derivatives(X, np.array([FORCE]))
        np.testing.assert_allclose(
            dx[..., 1], -(OMEGA**2) * X[..., 0] - 2 * ZETA * OMEGA * X[..., 1] + FORCE, rtol=1e-14
        )
        setup.model.outputs(X[0, :1], ["p"], np.array([7.0]))  # known inputs are set before reading
        dx7 = setup.model.derivatives(X[0, :1])  # (u None: the inputs keep their values)
        np.testing.assert_allclose(dx7[0, 1] - dx[0, 0, 1], 7.0 - FORCE, rtol=1e-13)
    finally:
        setup.close()
    assert run(p, tmp_path / "fmi3", "--runs", 2, "--duration", 3) == 0
    for k in (0, 1):
        a = tmp_path / "fmi3" / "logs" / f"run{k:04d}.mcap"
        assert "fmu.oscillator3.fmu.sha256" in logs.read(a).metadata
        assert diff(a, osc_a / "logs" / f"run{k:04d}.mcap", "--rtol", 1e-7, "--atol", 1e-9) == 0


def test_fmi3_python_f_with_h_from_the_fmu(example_dir_fmi3, tmp_path):
    """A python f without h on a Model Exchange FMU: h is read from a separate FMU instance, closed with the
    setup; the run equals the pure 'fmu' model run (same f, same h)."""
    text = (example_dir_fmi3 / "oscillator_fmi3.toml").read_text()
    model = text[text.index('kind = "fmu"') : text.index("# Q per base period")]
    p = variant(example_dir_fmi3, "osc3_python_f", text.replace(model, 'kind = "python"\nf = "oscillator_model:f"\n'))
    sc = load_scenario(p)
    setup = assemble(sc)
    try:
        assert len(setup.extra_models) == 1 and setup.extra_models[0] is not setup.model
        X = np.random.default_rng(1).standard_normal((4, 2))
        np.testing.assert_allclose(setup.sensor_models["range"](X)[:, 0], np.hypot(X[:, 0], D), rtol=1e-15)
    finally:
        setup.close()
    assert setup.extra_models == []
    assert run(p, tmp_path / "py", "--runs", 1, "--duration", 2) == 0
    assert run(example_dir_fmi3 / "oscillator_fmi3.toml", tmp_path / "fmu", "--runs", 1, "--duration", 2) == 0
    assert (
        diff(
            tmp_path / "py" / "logs" / "run0000.mcap",
            tmp_path / "fmu" / "logs" / "run0000.mcap",
            "--rtol",
            1e-9,
            "--atol",
            1e-12,
        )
        == 0
    )


def test_python_entry_points_from_a_package(example_dir):
    """model.f / model.h as package.module:function, found in a package next to the scenario."""
    pkg = example_dir / "dcukf_tp_pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "dyn.py").write_text(
        "from oscillator_model import f as f_osc, h as h_osc\n\n"
        "def f(x, u, w, params):\n    return f_osc(x, u, w, params)\n\n"
        "def h(x, params):\n    return h_osc(x, params)\n"
    )
    text = (example_dir / "oscillator.toml").read_text()
    text = edit(
        edit(text, '"oscillator_model:f"', '"dcukf_tp_pkg.dyn:f"'), '"oscillator_model:h"', '"dcukf_tp_pkg.dyn:h"'
    )
    a, b = (
        assemble(load_scenario(variant(example_dir, "osc_pkg", text))),
        assemble(load_scenario(example_dir / "oscillator.toml")),
    )
    try:
        X = np.random.default_rng(3).standard_normal((4, 7, 2))
        u = np.full((4, 1, 1), FORCE)
        np.testing.assert_array_equal(a.model.propagate(X, u), b.model.propagate(X, u))
        Phi, g = zoh(0.05)  # RK4 with one step per 0.05 s is close to the exact map
        np.testing.assert_allclose(a.model.propagate(X, u), X @ Phi.T + FORCE * g, atol=1e-5)
        for name in ("pos", "range", "vel"):
            np.testing.assert_array_equal(a.sensor_models[name](X), b.sensor_models[name](X))
    finally:
        a.close()
        b.close()


def test_our_fmi3_build_named_by_path(tmp_path):
    """Our FMI 3.0 three_inertia FMU named by path (plant.fmu, states listed, model kind 'fmu'): sensors are
    evaluated by the FMU's Model Exchange outputs, and the run equals the built-in plant's run."""
    fmu = build_fmu("three_inertia", fmi_version=3)
    base = (ROOT / "scenarios" / "three_inertia_multirate.toml").read_text()
    base = edit(base, "fmi_version = 2", "fmi_version = 3")
    base = edit(base, 'kind = "linear" ', 'kind = "fmu"\nQ = 1e-6 ')  # one Q for both routes
    builtin = variant(tmp_path, "ti_builtin", base)
    by_path = variant(
        tmp_path,
        "ti_by_path",
        edit(
            edit(
                base,
                'builtin = "three_inertia"\nfmi_version = 3',
                f'fmu = "{fmu}"\nstate = ["th1", "omega1", "th2", "omega2", "th3", "omega3"]',
            ),
            'name = "three_inertia_multirate"',
            'name = "ti_by_path"',
        ),
    )
    sc = load_scenario(by_path)
    assert sc.plant.builtin is None and sc.plant.fmi_version == 3 and sc.plant.spec is None
    args = ("--runs", 1, "--duration", 0.6, "--estimators", "isolated,info_diffusion_im,centralized")
    assert run(by_path, tmp_path / "p", *args) == 0
    assert run(builtin, tmp_path / "b", *args) == 0
    assert diff(tmp_path / "p" / "logs" / "run0000.mcap", tmp_path / "b" / "logs" / "run0000.mcap") == 0


def test_model_parameters_reach_the_fmu_model(tmp_path):
    """model.parameters (a deliberate model mismatch) are set on the filter's FMU instance of an FMU file."""
    fmu = build_fmu("wac", fmi_version=2)
    from dcukf.plants.wac import twin

    text = (ROOT / "scenarios" / "wac_single_rate.toml").read_text()
    text = re.sub(r'builtin = "wac"\n(fmi_version = 2\n)?', f'fmu = "{fmu}"\nstate = ["x1", "x2"]\n', text)
    text = re.sub(r'\[model\]\nkind = "\w+"', '[model]\nkind = "fmu"\nparameters = { a = 1.7 }', text)
    setup = assemble(load_scenario(variant(tmp_path, "wac_mismatch", text)))
    try:
        X = np.random.default_rng(2).standard_normal((6, 2))
        got = setup.model.derivatives(X)
        np.testing.assert_allclose(
            got, twin.SPEC.f(X, None, None, {**twin.SPEC.default_params(), "a": 1.7}), rtol=1e-13, atol=1e-14
        )
        assert not np.allclose(got, twin.SPEC.f(X, None, None, twin.SPEC.default_params()))
    finally:
        setup.close()


# ------------------------------------------------------------------------------------- clear errors, early
def _platform_moved(src: Path, dst: Path) -> Path:
    """A copy of ``src`` whose only binaries are for another platform (linux64 renamed to darwin64)."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for item in zi.infolist():
            if item.filename.startswith("binaries/linux64/"):
                continue
            zo.writestr(item, zi.read(item.filename))
    return dst


def _errors(example_dir: Path) -> list[tuple[str, str, str, tuple[str, ...]]]:
    """(variant name, scenario text, key, message fragments) of scenarios that must not run."""
    osc = (example_dir / "oscillator.toml").read_text()
    (example_dir / "not_an_fmu.fmu").write_text("just text")
    with zipfile.ZipFile(example_dir / "no_description.fmu", "w") as z:
        z.writestr("readme.txt", "an archive without modelDescription.xml")
    _platform_moved(example_dir / "oscillator.fmu", example_dir / "elsewhere.fmu")
    (example_dir / "dcukf_tp_bad_model.py").write_text(
        "import numpy as np\n"
        "def f_shape(x, u, w, params):\n    return x[..., :1]\n"
        "def f_raises(x, u, w, params):\n    return x + params['no_such_parameter']\n"
        "def h_partial(x, params):\n    return {'p': x[..., 0], 'v': x[..., 1]}\n"
    )
    fmu = 'fmu = "oscillator.fmu"'
    return [
        (
            "missing",
            edit(osc, fmu, 'fmu = "models/missing.fmu"'),
            "plant.fmu",
            ("FMU file not found", "models/missing.fmu", "relative to the scenario file"),
        ),
        ("text", edit(osc, fmu, 'fmu = "not_an_fmu.fmu"'), "plant.fmu", ("is not an FMU", "zip archive")),
        ("nodesc", edit(osc, fmu, 'fmu = "no_description.fmu"'), "plant.fmu", ("no modelDescription.xml",)),
        (
            "platform",
            edit(osc, fmu, 'fmu = "elsewhere.fmu"'),
            "plant.fmu",
            ("no binary for this platform (linux64)", "it has: win64"),
        ),
        (
            "unknown_output",
            edit(osc, 'outputs = ["dist"]', 'outputs = ["dsit"]'),
            "sensors[1].outputs[0]",
            ("unknown FMU variable 'dsit'; did you mean 'dist'?", "valid: p, v, dist"),
        ),
        (
            "unknown_state",
            edit(osc, 'state = ["p", "v"]', 'state = ["p", "vel"]'),
            "plant.state[1]",
            ("unknown FMU variable 'vel'", "did you mean 'v'?"),
        ),
        (
            "noise_on_parameter",
            edit(osc, "noise = { w = 0.05 }", "noise = { omega = 0.05 }"),
            "plant.noise.omega",
            ("'omega' is not an input", "causality 'parameter'", "valid here: force, w"),
        ),
        (
            "output_is_input",
            edit(osc, 'outputs = ["v"]', 'outputs = ["force"]'),
            "sensors[2].outputs[0]",
            ("'force' is not an output", "causality 'input'"),
        ),
        (
            "parameter_is_output",
            edit(osc, "omega = 2.0, ", "p = 2.0, "),
            "plant.parameters.p",
            ("'p' is not a parameter", "causality 'output'"),
        ),
        (
            "no_start_value",
            edit(osc, 'initial_state = ["p0", "v0"]', ""),
            "plant.state[0]",
            ("'p' cannot take the true initial state", "no start value", "plant.initial_state"),
        ),
        (
            "fmu_without_me",
            re.sub(r'\n[fh] = "oscillator_model:[fh]"[^\n]*', "", edit(osc, 'kind = "python"', 'kind = "fmu"')),
            "model.kind",
            ("'fmu' needs the Model Exchange interface", "only Co-Simulation"),
        ),
        (
            "python_without_h",
            re.sub(r'\nh = "oscillator_model:h"[^\n]*', "", osc),
            "model",
            ("needs h", "no Model Exchange interface"),
        ),
        (
            "f_not_importable",
            edit(osc, "oscillator_model:f", "oscillator_modle:f"),
            "model.f",
            ("cannot import module 'oscillator_modle'",),
        ),
        (
            "f_wrong_shape",
            edit(osc, "oscillator_model:f", "dcukf_tp_bad_model:f_shape"),
            "model.f",
            ("returned shape (1, 1) for x of shape (1, 2)",),
        ),
        (
            "f_raises",
            edit(osc, "oscillator_model:f", "dcukf_tp_bad_model:f_raises"),
            "model.f",
            ("failed when called as f(x (1, 2), u, None, params)", "KeyError", "no_such_parameter"),
        ),
        (
            "h_lacks_output",
            edit(osc, "oscillator_model:h", "dcukf_tp_bad_model:h_partial"),
            "model.h",
            ("gives no value for ['dist']", "sensor 'range'"),
        ),
    ]


def _fmi3_errors(example_dir: Path) -> list[tuple[str, str, str, tuple[str, ...]]]:
    osc3 = (example_dir / "oscillator_fmi3.toml").read_text()
    return [
        (
            "state_not_continuous",
            edit(osc3, 'state = ["p", "v"]', 'state = ["p", "dist"]\ninitial_state = ["p", "v"]'),
            "plant.state[1]",
            ("'dist' is not a continuous state", "valid here: p, v"),
        ),
        (
            "state_incomplete",
            edit(
                edit(osc3, 'state = ["p", "v"]', 'state = ["p"]'),
                "mean = [1.0, 0.0]\ncov = [0.01, 0.01]",
                "mean = [1.0]\ncov = 0.01",
            )
            .replace("mean = [0.5, 0.5]", "mean = [0.5]")
            .replace("Q = [[3.90625e-9, 1.5625e-7], [1.5625e-7, 6.25e-6]]", "Q = 1e-6"),
            "plant.state",
            ("propagates every continuous state", "lacks ['v']"),
        ),
        (
            "unknown_parameter",
            edit(osc3, "zeta = 0.1", "zetta = 0.1"),
            "plant.parameters.zetta",
            ("unknown FMU variable 'zetta'; did you mean 'zeta'?",),
        ),
    ]


def _check_error(folder: Path, name: str, text: str, key: str, fragments, tmp_path: Path, capsys) -> None:
    p = variant(folder, f"err_{name}", text)
    out = tmp_path / name
    capsys.readouterr()
    assert run(p, out, "--runs", 1, "--duration", 1) == 2, name
    err = capsys.readouterr().err
    assert err.startswith(f"dcukf: error: {p}: {key}: "), err
    for frag in fragments:
        assert frag in err, f"{name}: {frag!r} not in {err!r}"
    assert not out.exists(), f"{name}: something ran ({out} was created)"


def test_bad_third_party_scenarios_stop_before_running(example_dir, tmp_path, capsys):
    for name, text, key, fragments in _errors(example_dir):
        _check_error(example_dir, name, text, key, fragments, tmp_path, capsys)


def test_bad_fmi3_scenarios_stop_before_running(example_dir_fmi3, tmp_path, capsys):
    for name, text, key, fragments in _fmi3_errors(example_dir_fmi3):
        _check_error(example_dir_fmi3, name, text, key, fragments, tmp_path, capsys)


# ---------------------------------------------------------------------------------- FMUModel.outputs
@pytest.mark.parametrize("version", [2, 3])
def test_fmu_model_outputs_match_the_twins(version):
    """FMUModel.outputs (set continuous states, read outputs) equals the twins' h on our FMUs, over leading
    axes and in any state order."""
    from dcukf.blocks.errors import BlockError
    from dcukf.blocks.models.fmu import FMUModel
    from dcukf.plants.registry import get_plant

    rng = np.random.default_rng(version)
    for name in ("wac", "three_inertia"):
        path = build_fmu(name, fmi_version=version)
        spec = get_plant(name)
        n = len(spec.state_names)
        order = tuple(reversed(spec.state_names))
        m = FMUModel(path, 0.1, np.zeros((n, n)), states=order)
        try:
            X = rng.standard_normal((2, 3, n))
            got = m.outputs(X[..., ::-1], spec.channel_names)
            assert got.shape == (2, 3, len(spec.channel_names))
            np.testing.assert_array_equal(got, spec.h(spec.channel_names, X, None))
            np.testing.assert_array_equal(
                m.outputs(X[0, 0, ::-1], spec.channel_names[:1]), spec.h(spec.channel_names[:1], X[0, 0], None)
            )
            with pytest.raises(BlockError, match=r"\['nope'\] are not Real/Float64 variables"):
                m.outputs(X, ["nope"])
        finally:
            m.close()


def test_python_model_sensors_are_one_family(example_dir):
    """The sensors of a python model (h vectorized, returning every output) are columns of one shared function
    (cosim.run.assembly: one call per signature group instead of one per sensor), with the values of h; an h
    that returns a scalar for some output (not vectorized) keeps one h per sensor."""
    sc = load_scenario(example_dir / "oscillator.toml")
    models = [sensor_model(sc, s) for s in sc.sensors]
    assert all(m.is_shared for m in models)
    assert len({m.shared.key for m in models}) == 1 and models[0].shared.k == 3  # dist, p, v
    assert {m.name: m.columns for m in models} == {"pos": (1,), "range": (0,), "vel": (2,)}
    X = np.random.default_rng(0).normal(size=(4, 5, 2))
    for m in models:
        np.testing.assert_array_equal(m.shared(X)[..., list(m.columns)], m.h(X))
    model_py = example_dir / "oscillator_model.py"
    text = model_py.read_text()
    try:
        model_py.write_text(text.replace('"dist": np.hypot(p, params["d"])', '"dist": 1.0'))
        sys.modules.pop("oscillator_model", None)
        importlib.invalidate_caches()
        plain = [sensor_model(load_scenario(example_dir / "oscillator.toml"), s) for s in sc.sensors]
        assert not any(m.is_shared for m in plain)
    finally:
        model_py.write_text(text)
        sys.modules.pop("oscillator_model", None)

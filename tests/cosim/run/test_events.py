"""Timed scenario events (``[[events]]``): validated at load time, set on the truth FMU as a manipulator of the
tick loop (``cosim.run.events``), logged on ``/events``, and the same in the embedded and the HELICS engines."""

from __future__ import annotations

import importlib.util
from importlib import resources

import numpy as np
import pytest

from dcukf import logs
from dcukf.cosim.config.schema import EventSpec
from dcukf.cosim.errors import ScenarioError
from dcukf.cosim.run.assembly import assemble
from dcukf.cosim.run.events import value_at
from dcukf.cosim.run.master import run_batch
from dcukf.cosim.run.resolve import parse_scenario


def _text(name: str) -> str:
    return resources.files("dcukf.scenarios").joinpath(f"{name}.toml").read_text()


PULSE = """
[[events]]            # a torque pulse on inertia 1: 2 N m over [0.5 s, 0.7 s)
variable = "u1"
kind = "set"
value = 2.0
time = 0.5
stop = 0.7

[[events]]            # the middle inertia's J ramped from 2 to 3 over [1.0 s, 1.5 s]
variable = "J2"
kind = "ramp"
value = 3.0
time = 1.0
stop = 1.5
"""


def _run(text: str, **kw):
    sc = parse_scenario(text).with_overrides(runs=2, duration="2", estimators=["isolated"])
    setup = assemble(sc)
    try:
        return sc, run_batch(setup, [0, 1], **kw)
    finally:
        setup.close()


def test_values_of_set_step_ramp_and_pulse():
    ev = [
        EventSpec("p", "step", 2, 1.0, 5.0),
        EventSpec("p", "set", 4, 0.0, 5.0, stop=6),
        EventSpec("p", "ramp", 8, 10.0, 5.0, stop=12),
    ]
    got = [value_at(ev, 5.0, n) for n in range(14)]
    assert got == [5, 5, 6, 6, 0, 0, 6, 6, 6, 7, 8, 9, 10, 10]


def test_a_torque_pulse_and_a_ramp_change_the_truth_from_their_tick_on_and_are_logged(tmp_path):
    sc, res = _run(_text("three_inertia_multirate") + PULSE, log_dir=tmp_path, log_level="estimates")
    _, plain = _run(_text("three_inertia_multirate"), log_level="none")
    assert [(e.start, e.stop) for e in sc.events] == [(10, 14), (20, 30)]  # Δ = 0.05 s
    differs = np.flatnonzero(np.abs(res.x_true - plain.x_true).max(axis=(0, 2)) > 0)
    assert differs[0] == 11  # the pulse acts on the step 0.5 s -> 0.55 s: the state of tick 11 moves
    np.testing.assert_array_equal(res.x_true[:, :11], plain.x_true[:, :11])
    data = logs.read(tmp_path / "run0001.mcap")
    kinds = [str(k) for k in data.get("/events", "kind")]
    texts = [str(t) for t in data.get("/events", "text")]
    assert kinds.count("scenario") == 4 and data.get("/events", "tick").tolist() == [10, 14, 20, 30]
    assert texts[0] == "scenario event events[0]: u1 set to 2 at t = 0.5 s (now 2)"
    assert texts[3] == "scenario event events[1] reaches its value: J2 at t = 1.5 s (now 3)"
    assert data.get("/events", "value").tolist() == [2.0, 0.0, 2.0, 3.0]
    assert res.events[0][:1] == texts[:1]


def test_a_mechanical_power_step_on_one_machine_of_the_grid():
    text = _text("power_grid_14") + '\n[[events]]\nvariable = "Pm3"\nkind = "step"\nvalue = 0.2\ntime = 0.5\n'
    sc = parse_scenario(text).with_overrides(runs=1, duration="1", estimators=["isolated"])
    setup = assemble(sc)
    try:
        res = run_batch(setup, [0], log_level="none")
        other = parse_scenario(_text("power_grid_14")).with_overrides(runs=1, duration="1", estimators=["isolated"])
        s2 = assemble(other)
        plain = run_batch(s2, [0], log_level="none")
        s2.close()
    finally:
        setup.close()
    n = sc.events[0].start
    assert (
        n == 25
        and sc.events[0].initial == sc.plant.spec.params[[p.name for p in sc.plant.spec.params].index("Pm3")].default
    )
    np.testing.assert_array_equal(res.x_true[:, : n + 1], plain.x_true[:, : n + 1])
    assert np.abs(res.x_true[:, n + 1 :] - plain.x_true[:, n + 1 :]).max() > 0


@pytest.mark.parametrize(
    "entry, key, match",
    [
        ('variable = "w1"\nkind = "set"\nvalue = 1\ntime = 0.5', "events[0].variable", "process-noise input"),
        ('variable = "h_omega2"\nkind = "set"\nvalue = 1\ntime = 0.5', "events[0].variable", "causality 'output'"),
        ('variable = "u9"\nkind = "set"\nvalue = 1\ntime = 0.5', "events[0].variable", "u1"),
        ('variable = "u1"\nkind = "pulse"\nvalue = 1\ntime = 0.5', "events[0].kind", "set, step, ramp"),
        ('variable = "u1"\nkind = "set"\nvalue = 1\ntime = 0.52', "events[0].time", "not on the base grid"),
        ('variable = "u1"\nkind = "set"\nvalue = 1\ntime = 60.0', "events[0].time", "outside the run"),
        ('variable = "u1"\nkind = "ramp"\nvalue = 1\ntime = 0.5', "events[0]", "needs 'stop'"),
        ('variable = "u1"\nkind = "set"\nvalue = 1\ntime = 0.5\nstop = 0.5', "events[0].stop", "after time"),
        ('variable = "J1"\nkind = "set"\nvalue = -1\ntime = 0.5', "events[0].value", "must be > 0"),
        ('variable = "u1"\nkind = "set"\nvalue = 1\ntime = 0.5\nat = 1', "events[0].at", "valid keys here"),
    ],
    ids=["noise", "output", "unknown", "kind", "off_grid", "late", "ramp_stop", "stop_order", "positive", "key"],
)
def test_events_are_validated_with_file_key_and_what_is_valid(entry, key, match, tmp_path):
    path = tmp_path / "ev.toml"
    path.write_text(_text("three_inertia_multirate") + "\n[[events]]\n" + entry + "\n")
    from dcukf.cosim.run.resolve import load_scenario

    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(path)
    assert err.value.key == key and str(path.name) in str(err.value)


needs_helics = pytest.mark.skipif(
    importlib.util.find_spec("helics") is None, reason="needs the helics extra: pip install 'dcukf[helics]'"
)


@needs_helics
def test_the_helics_engine_gives_the_embedded_trace_with_events(tmp_path, monkeypatch):
    from dcukf.cosim.campaign.engines import run_campaign

    # the node federates step node blocks (the numpy groups): the embedded run does the same arithmetic
    monkeypatch.setenv("DCUKF_KERNEL", "numpy")
    from dcukf.cosim.distributed.launch import run_helics

    path = tmp_path / "events.toml"
    path.write_text(_text("three_inertia_multirate") + PULSE)
    short = {"runs": 2, "duration": "1.6", "log": "full"}
    run_campaign(path, overrides=short, out=tmp_path / "e", workers=1)
    run_helics(path, overrides=short, out=tmp_path / "h", federates=2, timeout=60)
    for k in range(2):
        a, b = (logs.read(tmp_path / x / "logs" / f"run{k:04d}.mcap") for x in ("e", "h"))
        np.testing.assert_array_equal(a.get("/truth", "x"), b.get("/truth", "x"))
        assert [str(t) for t in a.get("/events", "text")] == [str(t) for t in b.get("/events", "text")]
        assert sum(str(k) == "scenario" for k in a.get("/events", "kind")) == 4
        est = "/estimators/info_diffusion_im/estimate"
        np.testing.assert_array_equal(a.get(est, "x"), b.get(est, "x"))

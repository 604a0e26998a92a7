"""The HELICS engine (``dcukf.cosim.distributed``): federates in separate processes on 127.0.0.1 give the
embedded master's logs, a HELICS delay filter of one base period makes every fused message one tick old, a
federate that dies stops the run with an error naming it and finalized logs, and the by-hand commands
(``dcukf helics broker`` / ``federate``) make the same federation. Plain-data parts (plan, codec, the
``[engine]`` table) are tested without HELICS."""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dcukf.commands.golden import ATOL, RTOL
from dcukf.cosim.distributed import codec
from dcukf.cosim.distributed.plan import Timeline, federate_name, parse_nodes, split_nodes
from dcukf.cosim.errors import CosimError, ScenarioError
from dcukf.cosim.run.resolve import load_scenario, parse_scenario
from dcukf.logs import read
from dcukf.logs.diff import diff

ROOT = Path(__file__).resolve().parents[3]
BUILTIN = ROOT / "scenarios" / "three_inertia_multirate.toml"
SHORT = {"runs": 2, "duration": "1.5"}  # 31 ticks: 3 s of wall time on the embedded master at most
FAULT = Path(__file__).parent / "helics_fault"  # its sitecustomize makes one filter federate die or raise


# --- plain data: no HELICS needed ---------------------------------------------------------------------------


def test_nodes_split_into_contiguous_groups_of_near_equal_size():
    assert split_nodes([1, 2, 3, 4], None) == [(1,), (2,), (3,), (4,)]
    assert split_nodes([1, 2, 3, 4], 2) == [(1, 2), (3, 4)]
    assert split_nodes(list(range(1, 8)), 3) == [(1, 2, 3), (4, 5), (6, 7)]
    with pytest.raises(CosimError, match="1 .. 4 filter federates"):
        split_nodes([1, 2, 3, 4], 5)
    assert federate_name((3, 4)) == "dcukf_nodes_3_4"
    assert parse_nodes("4,1", (1, 2, 3, 4)) == (1, 4)
    with pytest.raises(CosimError, match=r"no node \[9\]"):
        parse_nodes("1,9", (1, 2, 3, 4))


def test_timeline_puts_stages_inside_a_tick_and_refuses_a_too_short_base_period():
    tl = Timeline(delta_ns=50_000_000, rounds=5, ticks=3)
    assert tl.at(2, 0) == 100_000_000 and tl.at(2, 6) == 100_000_006
    assert tl.end == tl.at(2, 7) < tl.at(3, 0)
    with pytest.raises(CosimError, match="at least 7 ns"):
        Timeline(delta_ns=6, rounds=5, ticks=3)


def test_codec_round_trip_is_bit_exact():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((3, 4, 6))
    x[0, 0, 0] = np.nan
    tree = {
        "tick": 7,
        "x": x,
        "mask": np.array([True, False]),
        "k": np.arange(5, dtype=np.int64),
        "nested": [{"P": x[..., :2].T}, None, "text", 1.5],
        "empty": np.zeros((0, 3)),
    }
    back = codec.decode(codec.encode(tree))
    assert back["tick"] == 7 and back["nested"][1:] == [None, "text", 1.5]
    assert back["x"].dtype == np.float64 and back["x"].tobytes() == x.tobytes()
    assert back["nested"][0]["P"].tobytes() == np.ascontiguousarray(x[..., :2].T).tobytes()
    assert back["mask"].tolist() == [True, False] and back["k"].tolist() == [0, 1, 2, 3, 4]
    assert back["empty"].shape == (0, 3)
    with pytest.raises(CosimError, match="not a dcukf message"):
        codec.decode(b"\x00\x00\x00\x09not json!")


def _with_engine(table: str) -> str:
    return BUILTIN.read_text() + "\n[engine]\n" + table + "\n"


def test_engine_table_is_validated_with_key_paths():
    sc = parse_scenario(
        _with_engine(
            'kind = "helics"\nfederates = 2\ntimeout = 12\n'
            'filters = [{ kind = "delay", delay = 0.05 }, { kind = "random_drop", p = 0.1 }]'
        )
    )
    eng = sc.engine
    assert (eng.kind, eng.federates, eng.timeout, eng.broker) == ("helics", 2, 12.0, None)
    assert [f.kind for f in eng.filters] == ["delay", "random_drop"]
    assert eng.filters[0].values["delay"] == 50_000_000 and eng.filters[1].values["p"] == 0.1
    assert load_scenario("three_inertia_multirate").engine.kind == "embedded"
    bad = {
        'kind = "hla"': "engine.kind",
        'filters = [{ kind = "delay", delay = 1e-10 }]': "engine.filters[0].delay",
        'filters = [{ kind = "delay", wait = 1 }]': "engine.filters[0]",
        'filters = [{ kind = "random_drop", p = 2 }]': "engine.filters[0].p",
        "federates = 0": "engine.federates",
        "colour = 1": "engine.colour",
    }
    for table, key in bad.items():
        with pytest.raises(ScenarioError) as err:
            parse_scenario(_with_engine(table))
        assert key in str(err.value), (table, str(err.value))


def test_helics_is_imported_only_inside_the_engine_package():
    offenders = []
    for layer in ("plants", "blocks", "cosim", "logs"):
        for path in (ROOT / layer).rglob("*.py"):
            if "distributed" in path.parts:
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module or ""]
                    if isinstance(node, ast.ImportFrom)
                    else []
                )
                offenders += [f"{path.relative_to(ROOT)}:{node.lineno}" for n in names if n.split(".")[0] == "helics"]
    assert not offenders
    code = (
        "import sys, dcukf.commands.cli as c, dcukf.commands.run, dcukf.cosim.distributed.plan; "
        "c.build_parser(); print('helics' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr


# --- federations on 127.0.0.1 ---------------------------------------------------------------------------------

needs_helics = pytest.mark.skipif(
    importlib.util.find_spec("helics") is None, reason="needs the helics extra: pip install 'dcukf[helics]'"
)


@pytest.fixture(scope="module")
def embedded(tmp_path_factory) -> Path:
    """The embedded master's logs of three_inertia_multirate, SHORT, with the numpy groups: the node federates
    step node blocks, which are the numpy reference, so both engines do the same arithmetic (the compiled
    kernels equal it to 1e-10, tests/blocks/test_compiled_kernel.py, not to the bit)."""
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.commands.run import write_summary

    out = tmp_path_factory.mktemp("embedded")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DCUKF_KERNEL", "numpy")
        result = run_campaign("three_inertia_multirate", overrides=SHORT, out=out, workers=1)
    write_summary(result, out / "summary.json")
    return out


def _same_logs(a: Path, b: Path, runs: int = 2) -> None:
    for k in range(runs):
        report = diff(a / "logs" / f"run{k:04d}.mcap", b / "logs" / f"run{k:04d}.mcap", rtol=RTOL, atol=ATOL)
        assert report.ok, report.format()


def _summary(out: Path) -> dict:
    doc = json.loads((out / "summary.json").read_text())
    return {name: {k: v for k, v in s.items() if k != "wall_s"} for name, s in doc["estimators"].items()}


@needs_helics
def test_four_node_federates_in_separate_processes_match_the_embedded_master(embedded, tmp_path):
    from dcukf.commands.cli import main

    out = tmp_path / "helics"
    rc = main(
        [
            "run",
            "three_inertia_multirate",
            "--runs",
            "2",
            "--duration",
            "1.5",
            "--engine",
            "helics",
            "--out",
            str(out),
            "--timeout",
            "60",
        ]
    )
    assert rc == 0
    assert sorted(p.name for p in (out / "helics").iterdir()) == [f"dcukf_nodes_{v}.log" for v in (1, 2, 3, 4)]
    _same_logs(embedded, out)
    assert _summary(out) == _summary(embedded)
    assert read(out / "logs" / "run0001.mcap").status["status"] == "complete"


@needs_helics
@pytest.mark.slow
def test_two_federates_of_two_nodes_match_the_embedded_master(embedded, tmp_path):
    from dcukf.cosim.distributed.launch import run_helics

    out = tmp_path / "helics2"
    res = run_helics("three_inertia_multirate", overrides=SHORT, out=out, federates=2, timeout=60)
    assert res.stats.federates == {"dcukf_nodes_1_2": [1, 2], "dcukf_nodes_3_4": [3, 4]}
    _same_logs(embedded, out)


@needs_helics
@pytest.mark.slow
def test_full_length_run_matches_the_embedded_master(tmp_path, monkeypatch):
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.cosim.distributed.launch import run_helics

    # the node federates step node blocks (the numpy groups): the embedded run does the same arithmetic; over
    # the full length the diverging estimators amplify the compiled kernels' last bits beyond the tolerance
    monkeypatch.setenv("DCUKF_KERNEL", "numpy")
    run_campaign("three_inertia_multirate", overrides={"runs": 2}, out=tmp_path / "e", workers=1)
    run_helics("three_inertia_multirate", overrides={"runs": 2}, out=tmp_path / "h", timeout=120)
    _same_logs(tmp_path / "e", tmp_path / "h")


@needs_helics
@pytest.mark.slow
def test_a_helics_delay_of_one_tick_makes_every_fused_message_one_tick_old(tmp_path):
    from dcukf.cosim.distributed.launch import run_helics

    path = tmp_path / "delayed.toml"
    path.write_text(_with_engine('federates = 2\nfilters = [{ kind = "delay", delay = 0.05 }]'))  # Δ = 0.05 s
    res = run_helics(
        path,
        overrides={"runs": 1, "duration": "1.5", "estimators": ["state_diffusion", "wac_ukf"]},
        out=tmp_path / "out",
        timeout=60,
    )
    ticks = 31
    links = [(1, 2), (1, 3), (2, 3), (3, 4)]
    directed = {f"{a}|{b}" for a, b in links} | {f"{b}|{a}" for a, b in links}
    for name, rounds in (("state_diffusion", 1), ("wac_ukf", 5)):
        ages = res.stats.ages[name]
        assert set(ages) == directed
        for link, seen in ages.items():
            assert {age for _, age in seen} == {1}, (name, link)
            # one message per round at every tick but the first: the one of tick 0 arrives at tick 1
            assert sorted(t for t, _ in seen) == sorted(list(range(1, ticks)) * rounds), (name, link)
    net = read(tmp_path / "out" / "logs" / "run0000.mcap").topics["/estimators/state_diffusion/network"]
    assert net["delivered"][0].sum() == 0 and (net["delivered"][1:] == 1).all()


@needs_helics
@pytest.mark.parametrize("mode", ["exit", pytest.param("raise", marks=pytest.mark.slow)])
def test_a_federate_that_dies_stops_the_run_with_its_name_and_finalized_logs(tmp_path, monkeypatch, mode):
    from dcukf.cosim.distributed.launch import run_helics

    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(FAULT), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("DCUKF_TEST_HELICS_FAULT", f"dcukf_nodes_3_4:6:{mode}")
    out = tmp_path / "out"
    t0 = time.monotonic()
    with pytest.raises(CosimError) as err:
        run_helics(
            "three_inertia_multirate",
            overrides={**SHORT, "estimators": ["isolated", "state_diffusion"]},
            out=out,
            federates=2,
            timeout=20,
        )
    assert time.monotonic() - t0 < 60
    text = str(err.value)
    assert "dcukf_nodes_3_4" in text, text
    if mode == "exit":
        assert "exited with code 70" in text
    else:
        assert "injected fault at tick 6" in text
    for k in range(2):
        log = read(out / "logs" / f"run{k:04d}.mcap")
        assert log.complete and log.status["status"] == "interrupted"
        assert "dcukf_nodes_3_4" in log.status["detail"]
        assert log.topics["/estimators/isolated/estimate"]["tick"].max() < 7


def test_stopped_federate_processes_leave_no_temporary_folder(tmp_path, monkeypatch):
    """A filter federate ended by the launcher (terminate, then kill) cannot clean up itself: its temporary
    files live in the launcher's scratch folder, which goes with it."""
    import tempfile

    from dcukf.cosim.distributed.launch import _Children

    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    monkeypatch.setenv("TMPDIR", str(private))
    children = _Children(tmp_path)
    flag = tmp_path / "made"
    code = (
        f"import pathlib, tempfile, time; tempfile.mkdtemp(prefix='dcukf-fmu-'); "
        f"pathlib.Path({str(flag)!r}).touch(); time.sleep(60)"
    )
    children.start("dcukf_nodes_1", (1,), [sys.executable, "-c", code])
    deadline = time.monotonic() + 30
    while not flag.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert flag.exists()
    children.stop()
    assert list(private.iterdir()) == []


def _dcukf(*args: str, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dcukf.commands.cli", *args],
        stdout=open(out, "wb"),
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )


@needs_helics
@pytest.mark.slow
def test_the_by_hand_commands_make_the_same_federation(embedded, tmp_path):
    from dcukf.cosim.distributed import hx

    address = f"tcp://127.0.0.1:{hx.free_port()}"
    common = ["--broker", address, "--runs", "2", "--duration", "1.5", "--timeout", "60"]
    procs = [_dcukf("helics", "broker", "--federates", "3", "--address", address, out=tmp_path / "broker.txt")]
    try:
        time.sleep(0.5)
        procs += [
            _dcukf(
                "helics",
                "federate",
                "three_inertia_multirate",
                "--nodes",
                nodes,
                *common,
                out=tmp_path / f"nodes{nodes}.txt",
            )
            for nodes in ("1,2", "3,4")
        ]
        procs.append(
            _dcukf(
                "helics",
                "federate",
                "three_inertia_multirate",
                "--plant",
                *common,
                "--out",
                str(tmp_path / "hand"),
                out=tmp_path / "plant.txt",
            )
        )
        codes = [p.wait(120) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    assert codes == [0, 0, 0, 0], [(tmp_path / f).read_text()[-2000:] for f in ("plant.txt", "nodes1,2.txt")]
    _same_logs(embedded, tmp_path / "hand")


@needs_helics
@pytest.mark.slow
def test_a_federate_of_another_scenario_is_refused(tmp_path):
    from dcukf.cosim.distributed.launch import run_helics

    with pytest.raises(CosimError, match="start every federate with the same scenario"):
        run_helics(
            "three_inertia_multirate",
            overrides=SHORT,
            out=tmp_path / "o",
            federates=2,
            timeout=30,
            extra_args=["--seed", "99"],
        )


@needs_helics
@pytest.mark.slow
def test_by_hand_a_dead_federate_is_named_by_helics_and_the_plant_finalizes_its_logs(tmp_path):
    from dcukf.cosim.distributed import hx

    address = f"tcp://127.0.0.1:{hx.free_port()}"
    common = [
        "--broker",
        address,
        "--runs",
        "2",
        "--duration",
        "3",
        "--estimators",
        "isolated,state_diffusion",
        "--timeout",
        "30",
    ]
    env = dict(
        os.environ,
        DCUKF_TEST_HELICS_FAULT="dcukf_nodes_3_4:20:exit",
        PYTHONPATH=os.pathsep.join(filter(None, [str(FAULT), os.environ.get("PYTHONPATH")])),
    )
    procs = [_dcukf("helics", "broker", "--federates", "3", "--address", address, out=tmp_path / "broker.txt")]
    try:
        time.sleep(0.5)
        procs.append(
            _dcukf("helics", "federate", "three_inertia_multirate", "--nodes", "1,2", *common, out=tmp_path / "a.txt")
        )
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "dcukf.commands.cli",
                    "helics",
                    "federate",
                    "three_inertia_multirate",
                    "--nodes",
                    "3,4",
                    *common,
                ],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        plant = _dcukf(
            "helics",
            "federate",
            "three_inertia_multirate",
            "--plant",
            *common,
            "--out",
            str(tmp_path / "out"),
            out=tmp_path / "plant.txt",
        )
        procs.append(plant)
        t0 = time.monotonic()
        assert plant.wait(90) == 2
        assert time.monotonic() - t0 < 80
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    err = [ln for ln in (tmp_path / "plant.txt").read_text().splitlines() if ln.startswith("dcukf: error:")]
    assert err, (tmp_path / "plant.txt").read_text()
    # HELICS reports a crashed federate's core as lost (naming it) in about half of the runs here; otherwise
    # nothing arrives and the first federate to wait engine.timeout = 30 s for it stops the run: the plant
    # (tick 21: the reports of tick 20) or the surviving filter federate (tick 20: the dead one's round-0
    # messages, seen once in a fresh-clone CI run); both are documented
    named = "lost comms" in err[0] and "dcukf_nodes_3_4" in err[0]
    waited = re.search(r"federate '(dcukf_plant|dcukf_nodes_1_2)'.*no progress for 30 s while tick 2[01]", err[0])
    assert named or waited, err
    log = read(tmp_path / "out" / "logs" / "run0001.mcap")
    assert log.complete and log.status["status"] == "interrupted"
    assert ("dcukf_nodes_3_4" if named else "no progress for 30 s") in log.status["detail"], log.status


@needs_helics
@pytest.mark.slow
def test_lossy_links_and_outages_applied_at_the_endpoints_give_the_embedded_master_s_losses(tmp_path):
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.cosim.distributed.launch import run_helics

    text = (ROOT / "scenarios" / "wac_multirate.toml").read_text()
    assert 'links = { model = "ideal" }' in text
    path = tmp_path / "lossy.toml"
    path.write_text(
        text.replace(
            'links = { model = "ideal" }',
            'links = { model = "bernoulli", p = 0.3 }\n\n[[network.outages]]\nnode = 2\nstart = 0.5\nstop = 1.0',
        )
    )
    overrides = {"runs": 3, "duration": "2"}
    run_campaign(path, overrides=overrides, out=tmp_path / "e", workers=1)
    run_helics(path, overrides=overrides, out=tmp_path / "h", federates=2, timeout=60)
    _same_logs(tmp_path / "e", tmp_path / "h", runs=3)
    lost = read(tmp_path / "h" / "logs" / "run0002.mcap").topics["/estimators/state_diffusion/network"]["lost"]
    assert lost.sum() > 0  # the losses did happen

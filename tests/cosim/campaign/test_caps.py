"""Every count of a scenario has a cap or enters the memory estimate, and degenerate time-varying networks are
refused as their static equivalents (issue 21 items 3, 4 and 8): each case is one line naming the key, at once,
from ``dcukf check`` and ``dcukf run`` alike (before anything runs)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from dcukf.cosim.campaign.memory import batch_memory, plan_memory
from dcukf.commands.cli import main
from dcukf.cosim.run.resolve import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[3]
BASE = (ROOT / "scenarios" / "wac_single_rate.toml").read_text()
IDEAL = 'links = { model = "ideal" }'


def edit(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


CASES = {  # S.toml = wac_single_rate with one change -> the key named, a part of the message
    "random delay range": (
        edit(IDEAL, 'links = { model = "random_delay", max = 100000000 }'),
        "network.links.max",
        "must be <= 100000",
    ),
    "substeps": (edit("substeps = 1 ", "substeps = 1000000000 "), "model.substeps", "must be <= 10,000"),
    "consensus rounds": (
        edit("rounds = 5 }", "rounds = 1000000000 }"),
        "estimators[2].options.rounds",
        "must be <= 1000",
    ),
    "delay buffer": (
        edit(IDEAL, 'links = { model = "delay", ticks = 1000000000 }'),
        "network.links.ticks",
        "must be <= 100000",
    ),
    "bernoulli p = 0": (
        BASE + '\n[network.topology]\nmodel = "bernoulli"\np = 0.0\n',
        "network.topology.p",
        "no edge is ever up",
    ),
    "schedule without edges": (
        edit(IDEAL, IDEAL + '\ntopology = { model = "schedule", schedule = [ { start = 0.0, edges = [] } ] }'),
        "network.topology.schedule",
        "never connected",
    ),
    "schedule disconnected": (
        edit(IDEAL, IDEAL + '\ntopology = { model = "schedule", schedule = [ { start = 0.0, edges = [[1, 2]] } ] }'),
        "network.topology.schedule",
        "join only [[1, 2], [3], [4]]",
    ),
    "join after the end": (
        BASE + "\n[[network.membership]]\nnode = 2\njoin = 1000.0\n",
        "network.membership[0].join",
        "never a member",
    ),
    "every node leaves at 0": (
        BASE + "".join(f"\n[[network.membership]]\nnode = {k}\nleave = 0.0\n" for k in (1, 2, 3, 4)),
        "network.membership[0].leave",
        "never a member",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_count_without_a_cap_or_a_degenerate_network_is_one_line_at_once(tmp_path, capsys, case):
    text, key, part = CASES[case]
    path = tmp_path / "S.toml"
    path.write_text(text)
    for argv in (["check", str(path)], ["run", str(path), "--runs", "1", "--out", str(tmp_path / "o")]):
        t0 = time.monotonic()
        assert main(argv) == 2
        assert time.monotonic() - t0 < 10
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f"S.toml: {key}: " in err and part in err, err
    assert not (tmp_path / "o").exists()


def test_delays_longer_than_every_horizon_are_warned_once(tmp_path, capsys):
    path = tmp_path / "S.toml"
    path.write_text(edit(IDEAL, 'links = { model = "delay", ticks = 50 }'))
    assert main(["check", str(path)]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if line.startswith("dcukf: warning:")]
    assert warned and all("drops every message" in w for w in warned)
    assert len(warned) == len(set(warned))  # each once


@pytest.mark.filterwarnings("ignore:.*drops every message:dcukf.cosim.errors.ScenarioWarning")
def test_delay_buffers_enter_the_memory_estimate():
    ideal = load_scenario("wac_single_rate")
    delayed = parse_scenario(edit(IDEAL, 'links = { model = "delay", ticks = 100000 }'))
    assert batch_memory(ideal, 10).delays == 0
    need = batch_memory(delayed, 10)
    # pending and arrival counts: 2 x (D + 1) ticks x 8 directed links x 10 runs x int64
    assert need.delays >= 2 * 100_001 * 8 * 10 * 8 and "message delay buffers" in need.describe()


def test_a_batch_larger_than_the_runs_is_sized_as_the_runs():
    sc = load_scenario("wac_single_rate").with_overrides(runs=2)
    plan = plan_memory(sc, 2, workers=1, workers_given=True, batch=1_000_000)
    assert plan.batch == 2 and plan.per_batch.batch == 2

"""What ``dcukf run`` says about divergence: the count, what a '-' in the RMSE column means, and for the
built-in three-inertia scenarios (whose state-only and subspace filters diverge in every run at P0 = I) one
line pointing to where the reproduction shows it is the prior's transient."""

from __future__ import annotations

import math
from types import SimpleNamespace

from dcukf.commands.run import DASH_MEANING, divergence_notes
from dcukf.cosim.run.resolve import load_scenario


def _result(scenario, diverged: dict[str, int], runs: int = 4):
    summary = {
        name: {"kind": name, "steady_state_rmse": math.nan if d == runs else 0.1, "diverged": d, "runs": runs}
        for name, d in diverged.items()
    }
    return SimpleNamespace(scenario=scenario, summary=lambda: summary)


def test_a_builtin_three_inertia_divergence_in_every_run_points_to_the_reproduction():
    sc = load_scenario("three_inertia_multirate")
    notes = divergence_notes(_result(sc, {"isolated": 0, "state_diffusion": 4, "subspace": 4, "hinf": 1}))
    assert (
        notes[0].startswith("note: 9 (run, estimator) pairs diverged") and "'-': state_diffusion, subspace" in notes[0]
    )
    assert notes[1] == f"note: {DASH_MEANING}"
    [pointer] = [n for n in notes if "P0 = I" in n]
    assert "dcukf check three_inertia_multirate" in pointer and "dcukf reproduce" in pointer
    assert "B2 beyond the paper's setting: P0 and the horizon" in pointer and "docs/benchmarks.md" in pointer


def test_no_pointer_for_a_partial_divergence_another_scenario_or_a_users_copy(tmp_path):
    sc = load_scenario("three_inertia_multirate")
    partial = divergence_notes(_result(sc, {"state_diffusion": 3}))
    assert len(partial) == 1 and "every run" not in partial[0]  # no '-', no pointer
    wac = divergence_notes(_result(load_scenario("wac_multirate"), {"isolated": 4}))
    assert not any("P0 = I" in n for n in wac) and any(DASH_MEANING in n for n in wac)
    copy = tmp_path / "three_inertia_multirate.toml"
    copy.write_text(sc.text)
    mine = divergence_notes(_result(load_scenario(str(copy)), {"state_diffusion": 4}))
    assert not any("P0 = I" in n for n in mine)
    assert divergence_notes(_result(sc, {"isolated": 0})) == []

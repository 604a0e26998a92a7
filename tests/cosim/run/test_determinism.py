"""Run k is the same bit for bit whatever batch it shares (docs/architecture.md, "Seeding"): every estimator
of every built-in scenario, at batch sizes 1, 2 and 3, compared log against log with rtol = atol = 0."""

from __future__ import annotations

import pytest

from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.config.files import list_builtin
from dcukf.logs.diff import diff

#: built-ins too large for the default suite (power grids: n = 10, 20 and 96), run in the slow step of .ci/run
SLOW = ("power_grid_14", "power_grid_39", "power_grid_npcc", "power_grid_14_subspace")
#: short enough for the large plants, long enough to pass steady_after and every sampling period
DURATION = {"power_grid_14": "1.2", "power_grid_39": "1.2", "power_grid_npcc": "0.3"}
BUILTINS = [pytest.param(name, marks=pytest.mark.slow) if name in SLOW else name for name, _ in list_builtin()]


@pytest.mark.parametrize("name", BUILTINS)
def test_every_estimator_is_bit_identical_for_every_batch_size(name, tmp_path):
    over = {"runs": 3, "duration": DURATION.get(name, "1.5")}
    logs = {}
    for batch in (1, 2, 3):
        out = tmp_path / f"b{batch}"
        run_campaign(name, overrides=over, out=out, workers=1, batch=batch, log_level="full")
        logs[batch] = out / "logs"
    for run in range(3):
        ref = logs[3] / f"run{run:04d}.mcap"
        for batch in (1, 2):
            report = diff(logs[batch] / f"run{run:04d}.mcap", ref, rtol=0.0, atol=0.0)
            assert report.ok, f"{name} run {run}, batch {batch} vs 3:\n{report.format()}"

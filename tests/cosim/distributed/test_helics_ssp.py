"""The HELICS engine runs an SSP-system plant: its plant federate co-simulates three_inertia_ssp's five
component FMUs, or power_grid_14_governor's grid and governor in feedback, and the federation's logs equal the
embedded master's bit for bit."""

from __future__ import annotations

import importlib.util

import pytest

from dcukf.logs.diff import diff


@pytest.mark.skipif(
    importlib.util.find_spec("helics") is None, reason="needs the helics extra: pip install 'dcukf[helics]'"
)
@pytest.mark.parametrize("name, duration", [("three_inertia_ssp", "1"), ("power_grid_14_governor", "0.2")])
def test_helics_federation_on_an_ssp_plant_matches_the_embedded_master(tmp_path, name, duration, monkeypatch):
    from dcukf.cosim.campaign.engines import run_campaign

    # the node federates step node blocks (the numpy groups): the embedded run does the same arithmetic
    monkeypatch.setenv("DCUKF_KERNEL", "numpy")
    from dcukf.cosim.distributed.launch import run_helics

    over = {"runs": 1, "duration": duration}
    run_campaign(name, overrides=over, out=tmp_path / "e", workers=1)
    run_helics(name, overrides=over, out=tmp_path / "h", timeout=300)
    report = diff(
        tmp_path / "e" / "logs" / "run0000.mcap", tmp_path / "h" / "logs" / "run0000.mcap", rtol=0.0, atol=0.0
    )
    assert report.ok, report.format()
    assert len(report.topics) >= 10
    assert "/plant/connections" in report.topics  # the plant federate logs every connection too

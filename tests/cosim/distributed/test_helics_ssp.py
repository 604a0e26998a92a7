"""The HELICS engine runs an SSP-system plant: its plant federate co-simulates three_inertia_ssp's five
component FMUs, and the federation's logs equal the embedded master's bit for bit."""

from __future__ import annotations

import importlib.util

import pytest

from dcukf.logs.diff import diff


@pytest.mark.skipif(importlib.util.find_spec("helics") is None,
                    reason="needs the helics extra: pip install 'dcukf[helics]'")
def test_helics_federation_on_an_ssp_plant_matches_the_embedded_master(tmp_path):
    from dcukf.cosim.campaign.engines import run_campaign
    from dcukf.cosim.distributed.launch import run_helics
    over = {"runs": 1, "duration": "1"}
    run_campaign("three_inertia_ssp", overrides=over, out=tmp_path / "e", workers=1)
    run_helics("three_inertia_ssp", overrides=over, out=tmp_path / "h", timeout=120)
    report = diff(tmp_path / "e" / "logs" / "run0000.mcap", tmp_path / "h" / "logs" / "run0000.mcap",
                  rtol=0.0, atol=0.0)
    assert report.ok, report.format()
    assert len(report.topics) >= 10

"""The Van der Pol example (scenarios/examples/vanderpol.toml: the Reference FMUs' VanDerPol equations as a
pythonfmu FMU, built by the example script's ``--model vanderpol``): it runs, and the two comminution readings
at m = 2 are both applied (different numbers on the same runs) and agree closely on this plant, as
docs/comminution.md reports."""

from __future__ import annotations

import numpy as np

from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.run.resolve import load_scenario, parse_scenario


def test_vanderpol_readings_differ_by_little(example_dir_vanderpol):
    path = example_dir_vanderpol / "vanderpol.toml"
    base = load_scenario(path)
    assert base.model.substeps == 2 and base.model.comminution == "per_substep"
    rmse = {}
    for reading in ("per_substep", "per_period"):
        sc = parse_scenario(base.text.replace('comminution = "per_substep"', f'comminution = "{reading}"'), path)
        assert sc.model.comminution == reading
        res = run_campaign(sc, overrides={"runs": 6, "log": "none"}, workers=1)
        rec = sorted(res.records, key=lambda r: r.run)
        assert not any(bool(r.data["info_diffusion_im"]["flagged"]) for r in rec)
        rm = np.stack([r.data["info_diffusion_im"]["rmse"] for r in rec])[:, sc.metrics.steady_after + 1 :]
        rmse[reading] = np.sqrt(np.mean(rm**2, axis=1))
    a, b = rmse["per_substep"], rmse["per_period"]
    assert np.all(a < 0.1) and np.all(b < 0.1)  # tracked: sensor std 0.1, states of size 2
    assert not np.array_equal(a, b)  # the reading is applied
    np.testing.assert_allclose(a, b, rtol=0.01)  # and moves each run's RMSE by < 1 % here

"""What the tick loop logs in format 2: the levels (full, estimates, every K-th tick) and their sizes, the error
against the truth on the quotient, the NEES, and byte-identical files for the same run whatever the batch."""

from __future__ import annotations

import numpy as np
import pytest

from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.errors import CosimError, ScenarioError
from dcukf.cosim.run.log_writer import parse_level
from dcukf.cosim.run.resolve import load_scenario
from dcukf.logs import read
from dcukf.quotient import projector


def _run(tmp_path, name, log, runs=1, batch=None, duration="1", estimators=None):
    over = {"runs": runs, "duration": duration, "log": log}
    if estimators:
        over["estimators"] = estimators
    res = run_campaign(name, overrides=over, out=tmp_path, workers=1, batch=batch)
    assert not res.failed
    return res.logs


def test_levels_choose_topics_and_ticks(tmp_path):
    full = _run(tmp_path / "full", "wac_multirate", "full", duration="6")[0]
    est = _run(tmp_path / "est", "wac_multirate", "estimates", duration="6")[0]
    every = _run(tmp_path / "k", "wac_multirate", "full/4", duration="6")[0]
    a, b, c = read(full), read(est), read(every)
    ticks = a.topics["/truth"]["tick"]
    assert not [t for t in b.topics if t.endswith("/diagnostics")]
    assert {t for t in a.topics if not t.endswith("/diagnostics")} == set(b.topics)
    np.testing.assert_array_equal(c.topics["/truth"]["tick"], ticks[ticks % 4 == 0])
    np.testing.assert_array_equal(
        c.topics["/estimators/isolated/estimate"]["x"], a.topics["/estimators/isolated/estimate"]["x"][ticks % 4 == 0]
    )
    s4 = c.topics["/sensors/4"]["tick"]
    assert (s4 % 4 == 0).all() and len(s4) > 0
    assert c.metadata["log_level"] == "full/4" and a.metadata["log_level"] == "full"
    sizes = [p.stat().st_size for p in (full, est, every)]
    assert sizes[0] > 1.5 * sizes[1] and sizes[0] > 2.5 * sizes[2], sizes


def test_bad_levels_are_refused():
    assert parse_level("estimates/10") == ("estimates", 10) and parse_level("none") == ("none", 1)
    for bad in ("none/2", "full/0", "most", "full/x"):
        with pytest.raises(CosimError, match="not valid"):
            parse_level(bad)
    sc = load_scenario("wac_multirate")
    assert sc.with_overrides(log="estimates/07").log == "estimates/7"
    with pytest.raises(ScenarioError, match="whole number of ticks"):
        sc.with_overrides(log="full/0")
    with pytest.raises(ScenarioError, match="not valid"):
        sc.with_overrides(log="fulll")


def test_error_is_projected_on_the_quotient_and_nees_uses_its_coordinates(tmp_path):
    log = _run(tmp_path, "three_inertia_multirate", "full", estimators=["isolated", "centralized"])[0]
    data = read(log)
    sc = load_scenario("three_inertia_multirate")
    Pi = projector(sc.metrics.invisible)
    truth = data.topics["/truth"]["x"]
    for name in ("isolated", "centralized"):
        est = data.topics[f"/estimators/{name}/estimate"]
        e = est["x"] - truth[:, None, :]
        np.testing.assert_allclose(est["error"], e @ Pi, rtol=0, atol=1e-12)
        assert np.abs(est["error"] @ sc.metrics.invisible.ravel()).max() < 1e-9  # nothing along v
        w, vecs = np.linalg.eigh(Pi)
        U = vecs[:, w > 0.5]
        eq, Pq = e @ U, np.swapaxes(U, 0, 1) @ est["P"] @ U
        nees = np.einsum("...i,...i->...", eq, np.linalg.solve(Pq, eq[..., None])[..., 0])
        np.testing.assert_allclose(est["nees"], nees, rtol=1e-9)
        np.testing.assert_array_equal(est["sigma"], np.sqrt(np.diagonal(est["P"], axis1=-2, axis2=-1)))
    wac = read(_run(tmp_path / "wac", "wac_single_rate", "estimates", estimators=["isolated"])[0])
    est = wac.topics["/estimators/isolated/estimate"]
    np.testing.assert_array_equal(est["error"], est["x"] - wac.topics["/truth"]["x"][:, None, :])


def test_same_run_gives_byte_identical_logs_whatever_the_batch(tmp_path):
    one = _run(tmp_path / "a", "three_inertia_multirate", "full", runs=3, batch=1, duration="0.5")
    three = _run(tmp_path / "b", "three_inertia_multirate", "full", runs=3, batch=3, duration="0.5")
    again = _run(tmp_path / "c", "three_inertia_multirate", "full", runs=3, batch=3, duration="0.5")
    for k in range(3):
        assert one[k].read_bytes() == three[k].read_bytes() == again[k].read_bytes(), f"run {k}"
    assert one[0].read_bytes() != one[1].read_bytes()

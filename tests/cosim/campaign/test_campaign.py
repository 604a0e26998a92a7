"""Monte Carlo campaigns: engine independence, resume, crashed workers, the CLI summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dcukf.cosim.campaign.engines import RunRecord, run_campaign
from dcukf.commands.cli import main
from dcukf.cosim.errors import CosimError

SHORT = {"runs": 4, "duration": "2", "estimators": ["isolated", "info_diffusion_im", "wac_ukf"]}


def _same(a, b) -> None:
    assert [r.run for r in a.records] == [r.run for r in b.records]
    for ra, rb in zip(a.records, b.records):
        for name in ra.data:
            for key in ("rmse", "diverged", "scalars", "max_proj_eig"):
                np.testing.assert_array_equal(ra.data[name][key], rb.data[name][key], err_msg=f"{name} {key}")


@pytest.fixture(scope="module")
def serial():
    return run_campaign("wac_multirate", overrides=SHORT, workers=1, batch=4, log_level="none")


def test_two_workers_and_batch_size_give_identical_runs(serial):
    parallel = run_campaign("wac_multirate", overrides=SHORT, workers=2, batch=1, log_level="none")
    assert not parallel.failed
    _same(serial, parallel)


@pytest.mark.dask
def test_dask_local_cluster_gives_identical_runs(serial):
    pytest.importorskip("distributed", reason="the Dask extra is not installed (pip install 'dcukf[dask]')")
    dask = run_campaign("wac_multirate", overrides=SHORT, dask="local", batch=2, log_level="none")
    assert not dask.failed
    _same(serial, dask)


def test_resume_skips_finished_runs(tmp_path, serial):
    out = tmp_path / "c"
    first = run_campaign("wac_multirate", overrides=SHORT, workers=1, out=out, log_level="estimates")
    assert sorted(p.name for p in (out / "records").glob("*.npz")) == [f"run{k:04d}.npz" for k in range(4)]
    _same(serial, first)
    # lose run 2 (as if interrupted before it finished), then resume: only run 2 is simulated again
    (out / "records" / "run0002.npz").unlink()
    stamps = {k: (out / "logs" / f"run{k:04d}.mcap").stat().st_mtime_ns for k in range(4)}
    done = []
    again = run_campaign(
        "wac_multirate", overrides=SHORT, workers=1, out=out, log_level="estimates", resume=True, progress=done.append
    )
    _same(serial, again)
    assert sum(done) == again.scenario.grid.ticks  # one run's worth of ticks
    for k in (0, 1, 3):
        assert (out / "logs" / f"run{k:04d}.mcap").stat().st_mtime_ns == stamps[k]
    # a record made with other settings is refused, naming what differs
    rec = RunRecord.load(out / "records" / "run0000.npz")
    rec.key = dict(rec.key, seed="12345")
    rec.save(out / "records" / "run0000.npz")
    with pytest.raises(CosimError, match="seed 12345 there, 1 here"):
        run_campaign("wac_multirate", overrides=SHORT, workers=1, out=out, log_level="estimates", resume=True)


# a crashed worker: tests/cosim/campaign/test_campaign_reliability.py::test_a_crashed_worker_is_reported_as_a_retry


def test_cli_run_writes_summary(tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(
        [
            "run",
            "wac_single_rate",
            "--runs",
            "2",
            "--duration",
            "3",
            "--out",
            str(out),
            "--estimators",
            "isolated,info_diffusion_im",
            "--workers",
            "1",
        ]
    )
    assert code == 0
    table = capsys.readouterr().out
    assert "info_diffusion_im" in table and "scalars/node/tick" in table
    summary = json.loads((out / "summary.json").read_text())
    est = summary["estimators"]
    assert est["isolated"]["scalars_per_node_per_tick"] == 0
    assert est["info_diffusion_im"]["scalars_per_node_per_tick"] == 5  # n(n+3)/2 for n = 2
    assert est["info_diffusion_im"]["runs"] == 2
    assert len(list((out / "logs").glob("run*.mcap"))) == 2


def test_cli_bad_scenario_exits_with_message(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduraton = 3\n')
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "duraton" in err


def test_quotient_nees_of_centralized_kalman_filter_is_consistent():
    """three_inertia is linear: the centralized UKF is a Kalman filter, so its NEES on the 5 quotient
    coordinates averages to 5 (chi-square with 5 degrees of freedom)."""
    res = run_campaign(
        "three_inertia_single_rate",
        workers=1,
        log_level="none",
        overrides={"runs": 6, "duration": "3", "estimators": ["centralized"]},
    )
    nees = np.stack([r.data["centralized"]["nees"] for r in res.records])[:, 21:]
    assert np.isfinite(nees).all()
    assert 4.0 < nees.mean() < 6.0


def test_realized_gramian_floor_matches_nominal_on_linear_plant():
    """On the linear three_inertia plant the realized F, J of a run equal the nominal pair, so the realized
    floor (eq. gramian, from the run's diagnostics) equals `dcukf check`'s; `subspace`, whose F, J live in
    reduced per-node coordinates, is left out instead of breaking the campaign."""
    from dcukf.studies.detectability import check_scenario

    res = run_campaign(
        "three_inertia_multirate",
        workers=1,
        log_level="none",
        gramian_window=8,
        overrides={"runs": 2, "duration": "2", "estimators": ["subspace", "info_diffusion_im"]},
    )
    assert not res.failed
    nominal = check_scenario("three_inertia_multirate", window=8).floor
    for rec in res.records:
        assert "subspace" not in rec.gramian_floor
        np.testing.assert_allclose(
            rec.gramian_floor["info_diffusion_im"], [nominal[v] for v in (1, 2, 3, 4)], rtol=1e-6
        )

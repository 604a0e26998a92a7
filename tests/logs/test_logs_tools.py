"""Inspection, export, diff and plot on synthetic logs."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from dcukf.logs.diff import diff
from dcukf.logs.errors import LogError
from dcukf.logs.export import export, to_table, write_csv, write_npz
from dcukf.logs.inspect import scenario_text, summary
from dcukf.logs.plot import plot_run
from dcukf.logs.reader import read
from logs_synthetic import LINKS, NODES, N_STATE, SCENARIO_TOML, write_run


# ------------------------------------------------------------------------------------------------ inspect
def test_summary_names_run_versions_hashes_span_and_every_channel(run_log) -> None:
    path, written = run_log
    text = summary(path)
    assert "scenario: synthetic   seed: 0   run: 0" in text
    assert "status: complete" in text and "versions: dcukf 0.1.0, numpy" in text
    assert "three_inertia.sha256: " + "ab" * 32 in text
    assert "ticks: 0 .. 119 (120 truth messages)" in text and "time span: 0 s .. 1.19 s" in text
    for topic, msgs in written.items():
        line = next(l for l in text.splitlines() if l.split() and l.split()[0] == topic)
        assert str(len(msgs)) in line.split()
    sensor_line = next(l for l in text.splitlines() if l.strip().startswith("/sensors/2"))
    assert sensor_line.split()[1:] == ["dcukf.Sensor", "40", "33.3333"]
    assert "synthetic.toml" not in scenario_text(path).splitlines()[1:] and scenario_text(path).endswith(
        SCENARIO_TOML.decode()
    )
    assert summary(path, scenario=True).endswith(SCENARIO_TOML.decode())


# ------------------------------------------------------------------------------------------------ export
def test_export_columns_are_named_per_component_and_node(run_log, tmp_path) -> None:
    path, written = run_log
    data = read(path)
    truth = to_table(data, "/truth")
    assert list(truth)[:9] == ["tick", "t", "x.th1", "x.omega1", "x.th2", "x.omega2", "x.th3", "x.omega3", "w[0]"]
    np.testing.assert_array_equal(truth["x.th2"], [m["x"][2] for m in written["/truth"]])
    est = to_table(data, "/estimators/isolated/estimate")
    assert "node1.x.th1" in est and "node4.x.omega3" in est and "node3.P[1,1]" in est and "node2.diverged" in est
    assert "node2.sigma.th2" in est and "node2.lower.omega1" in est and not any("x[" in c for c in est)
    assert sum(name.startswith("node2.P[") for name in est) == N_STATE * N_STATE
    P_written = np.stack([[nd["P"] for nd in m["nodes"]] for m in written["/estimators/isolated/estimate"]])
    np.testing.assert_array_equal(est["node3.P[1,2]"], P_written[:, NODES.index(3), 1 * N_STATE + 2])
    net = to_table(data, "/estimators/isolated/network")
    assert "link1->2.delivered" in net and "link4->1.lost" in net and "node3.scalars" in net
    assert sum(n.endswith(".delivered") for n in net) == len(LINKS)
    diag = to_table(data, "/estimators/isolated/diagnostics")
    assert "node4.H[1,5]" in diag and "node4.nis" in diag and diag["node1.sensors"][0] == "s1"
    assert np.isnan(diag["node2.nis"][1]) and np.isfinite(diag["node2.nis"][3])
    # several topics: joined on tick, prefixed by topic
    both = to_table(data, "/sensors/*")
    np.testing.assert_array_equal(both["tick"], [n for n in range(120) if n % 2 == 0 or n % 3 == 0])
    assert np.isnan(both["sensors/2:y[0]"][1]) and np.isfinite(both["sensors/1:y[0]"][1])  # tick 2
    with pytest.raises(LogError, match="no topic matches '/nope'"):
        to_table(data, "/nope")


def test_csv_and_npz_round_trip_the_table(run_log, tmp_path) -> None:
    path, _ = run_log
    table = to_table(read(path), "/estimators/info_diffusion/diagnostics")
    csv_path = write_csv(table, tmp_path / "d.csv")
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(table) and len(rows) == 121
    col = rows[0].index("node4.S[0,1]")
    np.testing.assert_array_equal([float(r[col]) for r in rows[1:]], table["node4.S[0,1]"])  # exact, NaN too
    npz = np.load(write_npz(table, tmp_path / "d.npz"), allow_pickle=False)
    assert set(npz.files) == set(table)
    np.testing.assert_array_equal(npz["node1.F[2,3]"], table["node1.F[2,3]"])
    assert npz["node1.sensors"][0] == "s1"


def test_export_command_writes_files_and_lists_columns(run_log, tmp_path) -> None:
    path, _ = run_log
    text = export(path, "/truth", csv=tmp_path / "t.csv", npz=tmp_path / "t.npz")
    assert "t.csv: 120 rows, 15 columns" in text  # tick, t, x[0..5], w[0..5], log_time and "t.npz: 120 rows" in text
    assert (tmp_path / "t.csv").read_text().splitlines()[0].startswith("tick,t [s],x.th1 [rad],x.omega1 [rad/s],")
    listing = export(path, "/sensors/4")
    assert "y[1]" in listing and "--csv FILE" in listing


def test_csv_header_carries_the_units_the_log_records(run_log, tmp_path) -> None:
    path, _ = run_log
    export(path, "/estimators/*/estimate", csv=tmp_path / "e.csv")
    with open(tmp_path / "e.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header[:2] == ["tick", "estimators/isolated/estimate:t [s]"]
    assert "estimators/isolated/estimate:node1.x.th1 [rad]" in header
    assert "estimators/info_diffusion/estimate:node4.sigma.omega3 [rad/s]" in header
    assert "estimators/isolated/estimate:node1.nees" in header  # dimensionless: no unit
    units: dict[str, str] = {}
    table = to_table(read(path), "/truth", units)
    assert units["x.omega2"] == "rad/s" and units["t"] == "s" and "w[0]" not in units and "x.omega2" in table


def test_inspect_lists_the_units(run_log) -> None:
    path, _ = run_log
    assert "  units: th1 [rad], omega1 [rad/s], th2 [rad]," in summary(path)


# ------------------------------------------------------------------------------------------------ diff
def _tweak(topic: str, tick: int, node: int, component: int, delta: float):
    def tweak(t, n, msg):
        if t == topic and n == tick:
            k = NODES.index(node)
            x = np.array(msg["nodes"][k]["x"], dtype=float)
            x[component] += delta
            nodes = list(msg["nodes"])
            nodes[k] = {**nodes[k], "x": x}
            msg = {**msg, "nodes": nodes}
        return msg

    return tweak


@pytest.fixture(scope="module")
def short_pair(tmp_path_factory):
    base = tmp_path_factory.mktemp("diff")
    ref = base / "ref.mcap"
    write_run(ref, ticks=60)
    return base, ref


def test_diff_of_identical_runs_is_ok(short_pair) -> None:
    base, ref = short_pair
    again = base / "again.mcap"
    write_run(again, ticks=60)
    report = diff(again, ref)
    assert report.ok and report.first is None
    assert "OK" in report.format()
    # tick, t, nodes, x sigma error lower upper, P, nees, diverged, log_time
    assert report.topics["/estimators/isolated/estimate"].compared == 60 * (1 + 1 + 4 + 5 * 4 * 6 + 4 * 36 + 4 + 4 + 1)


def test_diff_names_topic_field_node_tick_and_both_values_of_a_single_change(short_pair) -> None:
    base, ref = short_pair
    changed = base / "changed.mcap"
    write_run(changed, ticks=60, tweak=_tweak("/estimators/info_diffusion/estimate", 37, 3, 2, 1e-6))
    report = diff(changed, ref, rtol=1e-9, atol=1e-12)
    assert not report.ok
    first = report.first
    assert (first.topic, first.field, first.node, first.component, first.tick) == (
        "/estimators/info_diffusion/estimate",
        "x",
        3,
        (2,),
        37,
    )
    assert first.a - first.b == pytest.approx(1e-6, rel=1e-6)
    topic = report.topics["/estimators/info_diffusion/estimate"]
    assert topic.differing == 1 and topic.largest.deviation == pytest.approx(1e-6, rel=1e-6)
    assert all(t.ok for name, t in report.topics.items() if name != "/estimators/info_diffusion/estimate")
    text = report.format()
    assert "DIFFERENT: 1 of 13 topic(s) differ" in text  # /plant/connections is the 13th
    assert "first difference: /estimators/info_diffusion/estimate node3 x[2] at tick 37 (t=0.37 s)" in text
    assert f"A={first.a!r} B={first.b!r}" in text


def test_diff_passes_within_tolerance_and_fails_outside(short_pair) -> None:
    base, ref = short_pair
    tiny = base / "tiny.mcap"
    write_run(tiny, ticks=60, tweak=_tweak("/estimators/isolated/estimate", 10, 1, 0, 1e-13))
    assert not diff(tiny, ref, rtol=0.0, atol=0.0).ok  # bitwise comparison sees it
    assert diff(tiny, ref, rtol=1e-9, atol=1e-12).ok
    only = diff(tiny, ref, rtol=0.0, atol=0.0, topics=["/truth", "/sensors/*"])
    assert only.ok and set(only.topics) == {"/truth", "/sensors/1", "/sensors/2", "/sensors/3", "/sensors/4"}


def test_diff_reports_structural_differences(short_pair) -> None:
    base, ref = short_pair
    shorter, fewer = base / "shorter.mcap", base / "fewer.mcap"
    write_run(shorter, ticks=50)
    write_run(fewer, ticks=60, estimators=("isolated",))
    report = diff(shorter, ref)
    assert not report.ok and "50 messages in A, 60 in B" in report.format()
    report = diff(fewer, ref)
    assert not report.ok
    assert report.topics["/estimators/info_diffusion/estimate"].structural[0].kind == "missing-topic"
    assert "topic missing in A" in report.format()
    missing = diff(ref, ref, topics=["/estimators/nope/estimate"])
    assert not missing.ok


# ------------------------------------------------------------------------------------------------ plot
def test_plot_writes_one_png_per_estimator(run_log, tmp_path) -> None:
    path, _ = run_log
    [one] = plot_run(path, tmp_path / "iso.png", estimators=["isolated"])
    assert one == tmp_path / "iso.png"
    assert one.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and one.stat().st_size > 50_000
    with pytest.raises(LogError, match="no estimator 'ukf'.*estimators: isolated, info_diffusion"):
        plot_run(path, tmp_path / "x.png", estimators=["ukf"])


def test_plot_marks_a_diverged_node(tmp_path) -> None:
    path = tmp_path / "div.mcap"
    write_run(path, ticks=40, estimators=("hinf",), diverge=("hinf", 2, 25))
    files = plot_run(path, tmp_path / "div.png")
    assert files == [tmp_path / "div.png"] and files[0].stat().st_size > 20_000


def test_plot_labels_carry_the_state_units(run_log) -> None:
    from dcukf.logs.plot import estimator_figure

    path, _ = run_log
    fig = estimator_figure(read(path), "isolated")
    labels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert labels[:3] == ["th1 error [rad]", "omega1 error [rad/s]", "th2 error [rad]"]
    assert labels[-1] == "NIS"


def test_plot_judges_every_update_by_the_band_of_its_own_innovation_dimension(tmp_path) -> None:
    from scipy.stats import chi2

    from dcukf.logs.plot import estimator_figure

    path = tmp_path / "central.mcap"
    write_run(path, ticks=24, estimators=("centralized",))  # the centre stacks 1+1+1+2 outputs at tick 0,
    data = read(path)  # 1+1 at ticks 2, 4 (mod 6), 1+2 at ticks 3, 9
    fig = estimator_figure(data, "centralized")
    nis_ax = fig.axes[-1]
    diag = data.topics["/estimators/centralized/diagnostics"]
    updated = np.isfinite(diag["nis"][:, 0])
    ticks = diag["tick"][updated]
    want_p = np.array([5 if n % 6 == 0 else 2 if n % 2 == 0 else 3 for n in ticks])
    bands = [line for line in nis_ax.get_lines() if line.get_marker() == "_"]
    assert len(bands) == 2
    lo, hi = (np.asarray(b.get_ydata()) for b in bands)
    np.testing.assert_allclose(lo, chi2.ppf(0.025, want_p))
    np.testing.assert_allclose(hi, chi2.ppf(0.975, want_p))
    nis = diag["nis"][updated, 0]
    share = 100.0 * np.mean((nis >= lo) & (nis <= hi))
    [text] = [t.get_text() for t in nis_ax.texts]
    assert f"{share:.0f}% in 95% χ²(p) band" in text and "dimension ∈ {2, 3, 5}" in text
    assert f"E = {want_p.mean():.3g}" in text

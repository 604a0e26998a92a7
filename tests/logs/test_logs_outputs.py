"""Where the log tools write (issue 10): ``-`` as standard output, figure formats from the suffix, missing
folders, directories given as files; plots on the quotient of an invisible subspace and titles that fit."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.text import Text

from dcukf.commands.cli import main
from dcukf.logs.errors import LogError
from dcukf.logs.export import export, to_table, write_csv
from dcukf.logs.plot import estimator_figure, plot_run
from dcukf.logs.quotient import log_quotient, projector
from dcukf.logs.reader import read
from logs_synthetic import N_STATE, SCENARIO_TOML, write_run

V = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
INVISIBLE_TOML = SCENARIO_TOML + b"[metrics]\ninvisible = [[1.0, 0.0, 1.0, 0.0, 1.0, 0.0]]   # v\n"


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dcukf.commands.cli", *args], cwd=cwd, capture_output=True, timeout=120
    )


# ------------------------------------------------------------------------------------------ export to '-'
def test_export_csv_dash_writes_standard_output_not_a_file(run_log, tmp_path, monkeypatch, capsys) -> None:
    path, _ = run_log
    monkeypatch.chdir(tmp_path)
    report = export(path, "/truth", csv="-")
    out = capsys.readouterr().out
    assert not (tmp_path / "-").exists()
    assert "wrote standard output: 120 rows" in report
    units: dict[str, str] = {}
    table = to_table(read(path), "/truth", units)
    with open(write_csv(table, tmp_path / "ref.csv", units), newline="") as f:
        assert out == f.read()  # the same bytes as the file, RFC 4180 line ends included


def test_cli_export_csv_dash_keeps_the_report_off_the_table(run_log, tmp_path) -> None:
    path, written = run_log
    done = _cli("export", str(path), "--topic", "/truth", "--csv", "-", cwd=tmp_path)
    assert done.returncode == 0, done.stderr.decode()
    assert not (tmp_path / "-").exists()
    rows = list(csv.reader(io.StringIO(done.stdout.decode())))
    assert rows[0][:3] == ["tick", "t [s]", "x.th1 [rad]"] and len(rows) == 1 + len(written["/truth"])
    assert float(rows[5][rows[0].index("x.th2 [rad]")]) == written["/truth"][4]["x"][2]
    assert b"wrote standard output: 120 rows" in done.stderr


def test_cli_export_npz_dash_writes_the_bytes_to_a_pipe(run_log, tmp_path) -> None:
    path, _ = run_log
    done = _cli("export", str(path), "--topic", "/sensors/4", "--npz", "-", cwd=tmp_path)
    assert done.returncode == 0, done.stderr.decode()
    z = np.load(io.BytesIO(done.stdout), allow_pickle=False)
    table = to_table(read(path), "/sensors/4")
    assert set(z.files) == set(table)
    np.testing.assert_array_equal(z["y[1]"], table["y[1]"])


def test_npz_dash_is_refused_on_a_terminal_before_the_log_is_read(tmp_path, monkeypatch) -> None:
    class Terminal(io.TextIOWrapper):
        def isatty(self) -> bool:
            return True

    terminal = Terminal(io.BytesIO())
    monkeypatch.setattr(sys, "stdout", terminal)
    with pytest.raises(LogError, match="refusing to write binary NPZ data to a terminal"):
        export(tmp_path / "missing.mcap", "/truth", npz="-")
    assert terminal.buffer.getvalue() == b""


def test_only_one_table_can_go_to_standard_output(run_log) -> None:
    with pytest.raises(LogError, match="both name standard output"):
        export(run_log[0], "/truth", csv="-", npz="-")


# ------------------------------------------------------------------------------------- folders and files
def test_export_creates_missing_folders_and_writes_npz_under_the_given_name(run_log, tmp_path) -> None:
    path, _ = run_log
    text = export(path, "/truth", csv=tmp_path / "a" / "b" / "t.csv", npz=tmp_path / "c" / "t.table")
    assert (tmp_path / "a" / "b" / "t.csv").is_file() and (tmp_path / "c" / "t.table").is_file()
    assert not (tmp_path / "c" / "t.table.npz").exists()
    assert f"wrote {tmp_path / 'c' / 't.table'}: 120 rows" in text
    z = np.load(tmp_path / "c" / "t.table", allow_pickle=False)
    np.testing.assert_array_equal(z["tick"], np.arange(120))


def test_export_into_a_directory_or_under_a_file_is_a_one_line_error(run_log, tmp_path, capsys) -> None:
    path, _ = run_log
    (tmp_path / "dir").mkdir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(LogError, match=r"CSV file .*dir: it is an existing directory"):
        export(path, "/truth", csv=tmp_path / "dir")
    with pytest.raises(LogError, match=r"file/sub/t.csv: .*file is a file, not a folder, so the folder "):
        export(path, "/truth", csv=tmp_path / "file" / "sub" / "t.csv")
    capsys.readouterr()
    assert main(["export", str(path), "--topic", "/truth", "--npz", str(tmp_path / "dir")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dcukf: error: cannot write the NPZ file ") and err.count("\n") == 1, err


def test_plot_creates_missing_folders_and_refuses_a_directory(run_log, tmp_path, capsys) -> None:
    path, _ = run_log
    [one] = plot_run(path, tmp_path / "new" / "deeper" / "iso.png", estimators=["isolated"])
    assert one.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "dir").mkdir()
    assert main(["plot", str(path), "--out", str(tmp_path / "dir")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dcukf: error: cannot write the plot ") and "existing directory" in err
    assert err.count("\n") == 1 and list((tmp_path / "dir").iterdir()) == []


# ------------------------------------------------------------------------------------------ figure formats
@pytest.mark.parametrize(("suffix", "magic"), [(".svg", b"<?xml"), (".pdf", b"%PDF-"), (".PNG", b"\x89PNG")])
def test_plot_format_follows_the_suffix_and_keeps_it_per_estimator(run_log, tmp_path, suffix, magic) -> None:
    path, _ = run_log
    files = plot_run(path, tmp_path / f"p{suffix}")
    assert files == [tmp_path / f"p.isolated{suffix}", tmp_path / f"p.info_diffusion{suffix}"]
    for f in files:
        assert f.read_bytes()[: len(magic)] == magic, f
    if suffix == ".svg":
        assert b"<svg" in files[0].read_bytes()[:2000]


@pytest.mark.parametrize("name", ["p.jpg", "p"])
def test_plot_refuses_an_unknown_format_before_reading_the_log(tmp_path, name) -> None:
    with pytest.raises(LogError, match=r"valid: \.png, \.svg, \.pdf"):
        plot_run(tmp_path / "missing.mcap", tmp_path / name)
    assert not (tmp_path / name).exists()


# ----------------------------------------------------------------------------------------------- quotient
def _error_lines(fig, n: int) -> np.ndarray:
    """The plotted error lines (T, nodes, n): the first line of each state panel."""
    axes = np.array(fig.axes).reshape(n + 1, -1)
    return np.stack(
        [[axes[i, k].lines[0].get_ydata() for i in range(n)] for k in range(axes.shape[1])], axis=0
    ).transpose(2, 0, 1)


def _errors(data, name: str) -> np.ndarray:
    est = data.topics[f"/estimators/{name}/estimate"]
    return est["x"] - data.topics["/truth"]["x"][:, None, :]


def test_plot_shows_errors_modulo_the_declared_invisible_direction(tmp_path) -> None:
    path = tmp_path / "q.mcap"
    write_run(path, ticks=40, estimators=("isolated", "centralized"), scenario_toml=INVISIBLE_TOML, bias=5.0 * V)
    data = read(path)
    Pi = np.eye(N_STATE) - np.outer(V, V) / (V @ V)
    for name in ("isolated", "centralized"):
        fig = estimator_figure(data, name)
        lines = _error_lines(fig, N_STATE)
        raw = _errors(data, name)
        np.testing.assert_allclose(lines, raw @ Pi, rtol=0, atol=1e-12)
        assert np.all(np.abs(lines @ V) < 1e-9)  # nothing left along v, the offset 5 v included
        assert abs(np.mean(raw[..., 0]) - 5.0) < 1.0 and abs(np.mean(lines[..., 0])) < 1.0
        title = fig.get_suptitle().replace("\n", " ").replace("\u00a0", " ")
        assert "modulo the invisible v = [1, 0, 1, 0, 1, 0] (projected onto v⊥" in title
        assert "ΠPΠ" in fig.get_suptitle()


def test_the_bands_are_from_the_projected_covariance(tmp_path) -> None:
    path = tmp_path / "q.mcap"
    write_run(path, ticks=30, estimators=("isolated",), scenario_toml=INVISIBLE_TOML)
    data = read(path)
    fig = estimator_figure(data, "isolated")
    Pi = projector(V[:, None])
    P = data.topics["/estimators/isolated/estimate"]["P"]
    s3 = 3 * np.sqrt(np.diagonal(Pi @ P @ Pi, axis1=-2, axis2=-1))  # (T, nodes, n)
    band = fig.axes[0].collections[0].get_paths()[0].vertices[:, 1]  # node 1, first state
    assert np.isclose(band.max(), s3[:, 0, 0].max(), rtol=1e-12)
    assert not np.isclose(band.max(), 3 * np.sqrt(P[:, 0, 0, 0]).max(), rtol=1e-3)


def test_without_a_declaration_the_errors_are_raw_and_a_bad_one_is_named(tmp_path) -> None:
    path = tmp_path / "raw.mcap"
    write_run(path, ticks=30, estimators=("isolated",), bias=0.55 * V)
    data = read(path)
    fig = estimator_figure(data, "isolated")
    np.testing.assert_allclose(_error_lines(fig, N_STATE), _errors(data, "isolated"), rtol=0, atol=1e-12)
    assert "modulo" not in fig.get_suptitle() and "Not projected" not in fig.get_suptitle()
    bad = tmp_path / "bad.mcap"
    write_run(bad, ticks=30, estimators=("isolated",), scenario_toml=SCENARIO_TOML + b"[metrics]\ninvisible = [1, 0]\n")
    quotient, why = log_quotient(read(bad), N_STATE)
    assert quotient is None and "vectors of length 2, the states have n = 6" in why
    title = estimator_figure(read(bad), "isolated").get_suptitle()
    assert "Not projected: [metrics] invisible of the embedded scenario (attachment synthetic.toml)" in title


def test_projector_matches_the_campaign_metrics() -> None:
    from dcukf import quotient

    W = np.array([[1.0, 0, 1, 0, 1, 0], [0, 1, 0, 2, 0, 0]]).T
    for basis in (V[:, None], W):
        np.testing.assert_allclose(projector(basis), quotient.projector(basis), rtol=0, atol=1e-14)


def test_plot_of_a_real_campaign_shows_what_the_summary_rmse_measures(tmp_path) -> None:
    from dcukf.cosim.campaign.engines import run_campaign

    res = run_campaign(
        "three_inertia_multirate",
        overrides={"runs": 1, "duration": "2", "estimators": ["centralized", "info_diffusion_im"]},
        out=tmp_path,
        workers=1,
        log_level="full",
    )
    data = read(tmp_path / "logs" / "run0000.mcap")
    after = res.scenario.metrics.steady_after
    for name in ("centralized", "info_diffusion_im"):
        lines = _error_lines(estimator_figure(data, name), N_STATE)  # (T, L, n)
        rmse = np.sqrt(np.mean(np.sum(lines[after + 1 :] ** 2, axis=-1)))
        expected = res.summary()[name]["steady_state_rmse"]
        assert np.isclose(rmse, expected, rtol=1e-9), name
        raw = _errors(data, name)
        assert not np.isclose(np.sqrt(np.mean(np.sum(raw[after + 1 :] ** 2, axis=-1))), expected, rtol=1e-3)


# -------------------------------------------------------------------------------------------------- titles
def _inside(fig) -> list[str]:
    """Texts of the title, panel titles, axis labels and panel notes that reach outside the figure."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [t for t in fig.texts] + [
        t for ax in fig.axes for t in (ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts)
    ]
    W, H = fig.bbox.width, fig.bbox.height
    out = []
    for t in texts:
        if isinstance(t, Text) and t.get_visible() and t.get_text():
            bb = t.get_window_extent(renderer)
            if bb.x0 < -0.5 or bb.y0 < -0.5 or bb.x1 > W + 0.5 or bb.y1 > H + 0.5:
                out.append(t.get_text())
    return out


@pytest.mark.parametrize("estimators", [("centralized",), ("isolated",)])
def test_titles_fit_the_figure_for_one_node_and_for_several(tmp_path, estimators) -> None:
    path = tmp_path / "t.mcap"
    write_run(
        path,
        ticks=30,
        estimators=estimators,
        scenario_toml=INVISIBLE_TOML,
        diverge=(estimators[0], 0 if estimators == ("centralized",) else 2, 20),
    )
    data = read(path)
    fig = estimator_figure(data, estimators[0])
    assert _inside(fig) == []
    title = fig.get_suptitle()
    assert title.replace("\n", " ").startswith(f"synthetic, run 0, seed 0: estimator {estimators[0]}. Lines:")
    assert title.rstrip().endswith("bands: ±3σ from ΠPΠ.")

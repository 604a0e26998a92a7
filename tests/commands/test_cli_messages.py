"""The smaller classes of issue 21 (items 6 and 9), each reproduced: warnings printed once, the scenario's
engine.federates named as such, a huge noise std one line without numpy warnings, a UTF-8 byte-order mark
accepted, a non-edge-list file not echoed, an export with nothing readable an error, metrics.invisible
spanning the whole state refused by check as by run."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import pytest

from dcukf.commands.cli import main

ROOT = Path(__file__).resolve().parents[2]
BASE = (ROOT / "scenarios" / "wac_single_rate.toml").read_text()


def write(tmp_path: Path, text: str, encoding: str = "utf-8") -> Path:
    path = tmp_path / "S.toml"
    path.write_text(text, encoding=encoding)
    return path


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("dcukf: error: "), err
    return err


def test_a_warning_is_printed_once(tmp_path, capsys):
    assert (
        main(
            ["run", "wac_single_rate", "--runs", "1", "--duration", "1", "--log", "none", "--out", str(tmp_path / "o")]
        )
        == 0
    )
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("dcukf: warning:")]
    assert len(lines) == 1 and "steady-state window" in lines[0], lines


@pytest.mark.skipif(importlib.util.find_spec("helics") is None, reason="needs dcukf[helics]")
def test_engine_federates_of_the_scenario_is_named_as_such(tmp_path, capsys):
    path = write(tmp_path, BASE + '\n[engine]\nkind = "helics"\nfederates = 100\n')
    assert main(["run", str(path), "--runs", "1", "--out", str(tmp_path / "o")]) == 2
    err = error_line(capsys)
    assert "engine.federates = 100" in err and "--federates" not in err, err


def test_a_huge_noise_std_is_one_line_without_numpy_warnings(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("w1 = 0.01", "w1 = 1e300"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert main(["run", str(path), "--runs", "1", "--out", str(tmp_path / "o")]) == 2
    assert "plant.noise.w1: must be <= 1e+50" in error_line(capsys)


def test_a_byte_order_mark_is_accepted(tmp_path, capsys):
    path = write(tmp_path, BASE, encoding="utf-8-sig")
    assert path.read_bytes()[:3] == b"\xef\xbb\xbf"
    assert main(["check", str(path)]) == 0


def test_a_file_that_is_not_an_edge_list_is_not_echoed(tmp_path, capsys):
    secret = tmp_path / "secret.txt"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    path = write(tmp_path, BASE.replace("edges = [[1, 2], [1, 3], [2, 3], [3, 4]]", f'edge_list = "{secret}"'))
    assert main(["check", str(path)]) == 2
    err = error_line(capsys)
    assert "network.edge_list" in err and "root:" not in err and "not an edge" in err, err


def test_metrics_invisible_spanning_the_state_is_refused_by_check_and_run(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("[metrics]\n", "[metrics]\ninvisible = [[1.0, 0.0], [0.0, 1.0]]\n"))
    for argv in (["check", str(path)], ["run", str(path), "--runs", "1", "--out", str(tmp_path / "o")]):
        assert main(argv) == 2
        assert "metrics.invisible: 2 vectors span the whole state space" in error_line(capsys)


def test_exporting_a_log_with_nothing_readable_is_an_error(tmp_path, capsys):
    from mcap.reader import make_reader

    out = tmp_path / "o"
    assert (
        main(
            ["run", "wac_single_rate", "--runs", "1", "--duration", "1", "--estimators", "isolated", "--out", str(out)]
        )
        == 0
    )
    log = out / "logs" / "run0000.mcap"
    with open(log, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) == 1
    data = bytearray(log.read_bytes())
    c = chunks[0]
    data[c.chunk_start_offset + 9 : c.chunk_start_offset + c.chunk_length] = bytes(c.chunk_length - 9)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    capsys.readouterr()
    assert main(["export", str(bad), "--topic", "/truth", "--csv", str(tmp_path / "t.csv")]) == 2
    assert "no message of '/truth' could be read" in error_line(capsys)
    assert not (tmp_path / "t.csv").exists()

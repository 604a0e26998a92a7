"""Nothing left behind: a `dcukf run` (with the filter on the FMU's Model Exchange interface too) leaves its
temporary folder as it found it, on success, on an error and on Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def _scenario(tmp_path: Path, duration: str) -> Path:
    text = (ROOT / "scenarios" / "wac_single_rate.toml").read_text()
    assert 'kind = "twin"' in text
    text = text.replace('kind = "twin"', 'kind = "fmu"', 1).replace('name = "wac_single_rate"', 'name = "wac_fmu"')
    text = text.replace("duration = 10.0", f"duration = {duration}")
    p = tmp_path / "wac_fmu.toml"
    p.write_text(text)
    return p


def _cli(args: list[str], tmp: Path, **kw) -> subprocess.Popen:
    env = dict(os.environ, TMPDIR=str(tmp))
    return subprocess.Popen(
        [sys.executable, "-m", "dcukf.commands.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def test_run_leaves_no_temporary_folders(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    p = _cli(
        [
            "run",
            str(_scenario(tmp_path, "3.0")),
            "--runs",
            "2",
            "--workers",
            "2",
            "--batch",
            "1",
            "--out",
            str(tmp_path / "out"),
        ],
        tmp,
    )
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert sorted(os.listdir(tmp)) == [], "left in TMPDIR"


def test_error_leaves_no_temporary_folders(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    bad = _scenario(tmp_path, "3.0")
    bad.write_text(bad.read_text().replace('outputs = ["h1"]', 'outputs = ["h9"]', 1))
    p = _cli(["run", str(bad), "--out", str(tmp_path / "out")], tmp)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and "h9" in err
    assert sorted(os.listdir(tmp)) == []


def test_ctrl_c_leaves_no_temporary_folders(tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    p = _cli(
        ["run", str(_scenario(tmp_path, "2000.0")), "--runs", "2", "--workers", "1", "--out", str(tmp_path / "out")],
        tmp,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not any((tmp_path / "out").rglob("*.mcap")):
        time.sleep(0.2)  # the run is under way once its logs exist
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=120)
    assert p.returncode != 0
    assert sorted(os.listdir(tmp)) == []

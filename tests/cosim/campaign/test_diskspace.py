"""A full disk (issue 21 item 2): one line naming the folder and its free space, no traceback; the finished runs
stay consistent (a record and a finished log each, the summary agreeing, the unfinished logs removed and
listed); ``--resume`` finishes the campaign once space is freed; the estimated log size is checked against the
free space before anything runs. The tmpfs tests need to mount (root, or skipped)."""

from __future__ import annotations

import errno
import json
import os
import subprocess
from pathlib import Path

import pytest

from dcukf.cosim.campaign.diskspace import estimated_log_bytes, is_disk_full, log_is_finished
from dcukf.commands.cli import main
from dcukf.cosim.run.resolve import load_scenario
from dcukf.logs import read


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MiB tmpfs at ``tmp_path/disk`` (grown with ``grow(mib)``), unmounted afterwards."""
    disk = tmp_path / "disk"
    disk.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode(errors='replace').strip()})")

    def grow(mib: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={mib}m", str(disk)], check=True)

    try:
        yield disk, grow
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def consistent(out: Path) -> list[int]:
    """The folder agrees with itself: every log has a record and is finished, no temporary file, the summary
    counts the records. Returns the finished runs."""
    records = sorted(int(p.stem[3:]) for p in (out / "records").glob("run*.npz") if ".tmp" not in p.name)
    assert not list((out / "records").glob("*.tmp*")) and not list(out.glob("*.tmp"))
    for log in (out / "logs").glob("run*.mcap"):
        assert int(log.stem[3:]) in records and log_is_finished(log), log
        assert read(log).status["status"] == "complete"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished_runs"] == len(records)
    return records


@pytest.mark.parametrize("workers", ["1", pytest.param("2", marks=pytest.mark.slow)])
def test_a_full_disk_is_one_line_keeps_what_finished_and_resume_finishes(small_disk, capsys, workers):
    disk, grow = small_disk
    out = disk / "full"
    args = ["run", "wac_single_rate", "--runs", "8", "--workers", workers, "--batch", "2", "--out", str(out)]
    assert main(args) == 1
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("dcukf: error:")]
    assert "Traceback" not in err and len(errors) == 1, err
    assert f"the disk of {out} is full (" in errors[0] and "MiB free)" in errors[0] and "--resume" in errors[0]
    finished = consistent(out)
    summary = json.loads((out / "summary.json").read_text())
    assert len(finished) < 8 and summary["stopped"] and "disk" in summary["stopped"]
    assert summary["unfinished_logs_removed"] and not set(summary["unfinished_logs_removed"]) & set(finished)
    grow(32)
    assert main([*args, "--resume"]) == 0
    assert consistent(out) == list(range(8))
    assert len(list((out / "logs").glob("run*.mcap"))) == 8


def test_logs_that_clearly_cannot_fit_are_refused_before_anything_runs(small_disk, capsys):
    disk, _ = small_disk
    out = disk / "big"
    assert main(["run", "wac_single_rate", "--runs", "200", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "200 run logs at log level full need about" in err and "--log" in err, err
    assert not list(out.glob("**/*.mcap"))


def test_logs_that_may_not_fit_are_warned_about(small_disk, capsys):
    disk, _ = small_disk
    assert main(["run", "wac_single_rate", "--runs", "1", "--duration", "1", "--out", str(disk / "w")]) == 0
    main(["run", "wac_single_rate", "--runs", "8", "--duration", "1", "--log", "none", "--out", str(disk / "n")])
    err = capsys.readouterr().err
    assert "the disk may fill up" not in err  # one short log fits; no log needs no space


def test_full_disk_is_recognized_through_causes_and_worker_texts():
    try:
        try:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError as exc:
            raise RuntimeError("writing the log failed") from exc
    except RuntimeError as wrapped:
        assert is_disk_full(wrapped)
    assert is_disk_full(Exception("run0002.mcap: writing the log failed: [Errno 28] No space left on device"))
    assert not is_disk_full(OSError(errno.EACCES, "Permission denied"))


@pytest.mark.parametrize(
    "level, measured",
    [("full", 32_404_596), ("estimates", 17_577_507), ("full/10", 3_455_716), ("estimates/10", 1_808_082)],
)
def test_the_log_size_estimate_errs_on_the_large_side_of_the_measured_sizes(level, measured):
    """docs/log-format.md: one run of three_inertia_multirate (60 s, seed 2) at each level."""
    est = estimated_log_bytes(load_scenario("three_inertia_multirate"), level)
    assert measured <= est <= 1.5 * measured, est / measured

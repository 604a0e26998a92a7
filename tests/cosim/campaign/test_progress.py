"""Progress of a campaign off a terminal: one line per finished run from every worker, one line per campaign of
a sequence (reproduce, study); on a terminal the bars name the campaign."""

from __future__ import annotations

import io
import re
import subprocess
import sys

from dcukf.cosim.campaign.progress import OverallProgress, RunProgress


def test_a_two_worker_campaign_off_a_terminal_prints_a_line_per_finished_run(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "dcukf.commands.cli",
            "run",
            "wac_single_rate",
            "--runs",
            "4",
            "--workers",
            "2",
            "--batch",
            "1",
            "--duration",
            "1",
            "--log",
            "none",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    lines = re.findall(
        r"^wac_single_rate \(4 runs\): run (\d) finished \((\d)/4 runs, [\d.]+ s\)$", done.stderr, re.MULTILINE
    )
    assert sorted(int(k) for k, _ in lines) == [0, 1, 2, 3]  # every run, whichever worker ran it
    assert [int(n) for _, n in lines] == [1, 2, 3, 4]  # counted in the order they finished
    assert "\r" not in done.stderr  # no bar in a log


def test_overall_progress_names_each_campaign_and_counts_them():
    out = io.StringIO()
    with OverallProgress("reproduce", 2, file=out) as overall:
        for name in ("b1.single_rate", "b2"):
            overall.start(name)
            with overall.inner(name, 3, 10) as bar:
                bar.ticks(30)
                bar.finished([0, 1, 2], 3, 3)
            overall.done()
    text = out.getvalue().splitlines()
    assert text[0] == "reproduce: campaign 1/2: b1.single_rate"
    assert text[1].startswith("b1.single_rate: run 0 finished (1/3 runs, ") and text[3].startswith(
        "b1.single_rate: run 2"
    )
    assert text[4] == "reproduce: campaign 2/2: b2" and len(text) == 8


def test_on_a_terminal_the_bars_name_the_campaign_and_print_no_lines():
    out = io.StringIO()
    with OverallProgress("study loss", 1, file=out, tty=True) as overall:
        overall.start("three_inertia_multirate = 0.2")
        with overall.inner("p", 2, 5) as bar:
            bar.ticks(10)
            bar.finished([0, 1], 2, 2)
        overall.done()
    text = out.getvalue()
    assert "study loss: three_inertia_multirate = 0.2" in text and "finished" not in text
    assert RunProgress("x", 1, 1, file=io.StringIO()).bar is None  # StringIO is no terminal

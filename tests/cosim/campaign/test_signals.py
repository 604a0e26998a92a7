"""SIGTERM and SIGHUP meet Ctrl-C's contract (issue 21 items 1 and 5): every worker, federate and broker
stopped, the finished runs kept, the running runs' logs finalized as interrupted, ``summary.json`` marked
interrupted, exit 143 (SIGTERM) / 129 (SIGHUP), nothing left in the process's session; the same for Ctrl-C
under Dask and HELICS."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dcukf.cosim.campaign.interrupts import ctrl_c_deferred
from dcukf.cosim.campaign.progress import RUN_LINE
from dcukf.cosim.campaign.signals import Stopped, exit_code, stop_signals_as_interrupt
from dcukf.logs import read

DCUKF = [sys.executable, "-m", "dcukf.commands.cli"]
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc to list processes")
needs_helics = pytest.mark.skipif(importlib.util.find_spec("helics") is None, reason="needs dcukf[helics]")
needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="needs dcukf[dask]")


def session(sid: int) -> list[tuple[int, str]]:
    """(pid, command) of every live process of session ``sid`` (zombies left out: they have exited)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[3]) == sid and fields[0] != "Z":
            out.append((int(d), cmd[:120]))
    return out


def settled(sid: int, seconds: float = 15.0) -> list[tuple[int, str]]:
    """The processes of session ``sid`` once none is left, or after ``seconds``."""
    deadline = time.monotonic() + seconds
    while (left := session(sid)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def stop_when(
    args: list[str], cwd: Path, ready, sig: int, *, group: bool = True, limit: float = 240.0
) -> tuple[subprocess.Popen, str, float]:
    """Start ``dcukf ARGS`` in its own session, send ``sig`` (to its whole process group, as ``timeout``,
    ``kill -- -PGID``, a terminal and a container stop do; else to it alone) once ``ready()`` holds; returns
    the process, its standard error and the seconds it took to stop."""
    p = subprocess.Popen(
        [*DCUKF, *args],
        cwd=cwd,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    deadline = time.monotonic() + limit
    while not ready() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert p.poll() is None, p.communicate()
    t0 = time.monotonic()
    (os.killpg if group else os.kill)(p.pid, sig)
    _, err = p.communicate(timeout=120)
    return p, err, time.monotonic() - t0


def finished_records(out: Path) -> list[int]:
    return sorted(int(f.stem[3:]) for f in (out / "records").glob("run*.npz"))


def check_logs(out: Path, finished: list[int] | None, sig: int | None = None) -> None:
    """Every log on disk is finalized: complete for a finished run, interrupted for another (``finished``
    None: only finalized); ``sig``: an interrupted log names that signal (Ctrl-C for SIGINT)."""
    for path in sorted((out / "logs").glob("run*.mcap")):
        log = read(path)
        k = int(path.stem[3:])
        assert log.complete, path
        if finished is not None:
            assert log.status["status"] == ("complete" if k in finished else "interrupted"), (path, log.status)
        if sig is not None and log.status["status"] == "interrupted":
            said = "the user (Ctrl-C)" if sig == signal.SIGINT else signal.Signals(sig).name
            assert log.status["detail"].startswith(f"interrupted by {said} at tick "), (path, log.status)


# ------------------------------------------------------------------------------------------------ in-process
def test_sigterm_and_sighup_raise_keyboard_interrupt_with_their_exit_code():
    for sig, code in ((signal.SIGTERM, 143), (signal.SIGHUP, 129)):
        with pytest.raises(Stopped), stop_signals_as_interrupt():
            signal.raise_signal(sig)
            time.sleep(1)
        assert exit_code() == code
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # restored


def test_an_ignored_sighup_stays_ignored():
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # what nohup does
    try:
        with stop_signals_as_interrupt():
            signal.raise_signal(signal.SIGHUP)
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)


def test_a_sigterm_while_a_record_is_saved_waits_for_the_end_of_the_section():
    done = []
    with pytest.raises(Stopped), stop_signals_as_interrupt():
        with ctrl_c_deferred():
            signal.raise_signal(signal.SIGTERM)
            done.append("saved")
    assert done == ["saved"]


# ------------------------------------------------------------------------------------------------ local workers
@needs_proc
@pytest.mark.parametrize("sig,code,group", [(signal.SIGTERM, 143, True), (signal.SIGHUP, 129, False)])
def test_a_stop_signal_with_two_workers_keeps_finished_runs_and_leaves_no_process(tmp_path, sig, code, group):
    """Issue 21 item 1: ``timeout 25 dcukf run ... --workers 2`` left two orphaned workers writing logs, no
    summary and no message."""
    out = tmp_path / "T"
    p, err, took = stop_when(
        [
            "run",
            "wac_single_rate",
            "--runs",
            "40",
            "--duration",
            "5",
            "--batch",
            "1",
            "--workers",
            "2",
            "--log",
            "estimates",
            "--out",
            str(out),
        ],
        tmp_path,
        lambda: bool(list((out / "records").glob("run*.npz"))),
        sig,
        group=group,
    )
    assert p.returncode == code, err
    assert took < 30, f"took {took:.1f} s to stop"
    lines = [line for line in err.splitlines() if line.strip() and not RUN_LINE.fullmatch(line)]
    name = signal.Signals(sig).name
    assert len(lines) == 1 and lines[0].startswith(f"interrupted by {name}: "), err
    assert settled(p.pid) == []
    summary = json.loads((out / "summary.json").read_text())
    records = finished_records(out)
    assert summary["interrupted"] is True and summary["finished_runs"] == len(records) >= 1
    check_logs(out, records, sig)


@needs_proc
def test_workers_of_a_killed_campaign_stop_by_themselves(tmp_path):
    """SIGKILL cannot be handled: the workers notice that their parent is gone and stop (logs finalized)."""
    out = tmp_path / "K"
    p, _, _ = stop_when(
        [
            "run",
            "wac_single_rate",
            "--runs",
            "40",
            "--duration",
            "5",
            "--batch",
            "1",
            "--workers",
            "2",
            "--log",
            "estimates",
            "--out",
            str(out),
        ],
        tmp_path,
        lambda: bool(list((out / "records").glob("run*.npz"))),
        signal.SIGKILL,
        group=False,
    )
    assert settled(p.pid, 30) == []
    check_logs(out, None)  # a run may have finished after its parent died: its log is complete, unrecorded


@needs_proc
def test_sigterm_stops_a_study_with_a_partial_summary(tmp_path):
    out = tmp_path / "S"
    point = out / "wac_single_rate" / "00_0.0"
    p, err, _ = stop_when(
        ["study", "loss", "wac_single_rate", "--quick", "--workers", "2", "--out", str(out)],
        tmp_path,
        lambda: bool(list((point / "records").glob("run*.npz"))),
        signal.SIGTERM,
    )
    assert p.returncode == 143, err
    assert "Traceback" not in err and "interrupted by SIGTERM" in err, err
    assert settled(p.pid) == []
    summary = json.loads((point / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["finished_runs"] == len(finished_records(point))


@needs_proc
def test_sigterm_stops_golden_record_with_exit_143(tmp_path):
    out = tmp_path / "G"
    start = time.monotonic()  # its logs appear only when the set is complete: stop it mid-way
    p, err, _ = stop_when(
        ["golden", "record", "three_inertia_multirate", "--dir", str(out), "--duration", "60"],
        tmp_path,
        lambda: time.monotonic() - start > 8,
        signal.SIGTERM,
    )
    assert p.returncode == 143, err
    assert "Traceback" not in err and "interrupted by SIGTERM" in err, err
    assert settled(p.pid) == []
    assert not list(out.glob("**/*.mcap"))  # no half-recorded set


# ------------------------------------------------------------------------------------------------ HELICS, Dask
@needs_proc
@needs_helics
@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow)])
def test_a_stop_signal_under_helics_stops_federates_and_broker_with_a_summary(tmp_path, sig, code):
    """Issue 21 item 5: Ctrl-C with ``--engine helics`` wrote no summary and printed HELICS errors."""
    out = tmp_path / "H"
    p, err, took = stop_when(
        [
            "run",
            "three_inertia_multirate",
            "--runs",
            "2",
            "--duration",
            "20",
            "--engine",
            "helics",
            "--federates",
            "2",
            "--out",
            str(out),
        ],
        tmp_path,
        lambda: len(list((out / "logs").glob("run*.mcap"))) == 2,
        sig,
    )
    assert p.returncode == code, err
    lines = [line for line in err.splitlines() if line.strip() and not RUN_LINE.fullmatch(line)]
    assert len(lines) == 1 and lines[0].startswith("interrupted"), err
    assert settled(p.pid) == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["finished_runs"] == 0
    check_logs(out, [], sig)


@needs_proc
@needs_dask
@pytest.mark.slow
@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stop_signal_under_dask_finalizes_the_running_logs(tmp_path, sig, code):
    """Issue 21 item 5: Ctrl-C with ``--dask local --batch 1`` left both running logs unfinished."""
    out = tmp_path / "D"
    p, err, took = stop_when(
        [
            "run",
            "wac_single_rate",
            "--runs",
            "8",
            "--duration",
            "20",
            "--batch",
            "1",
            "--dask",
            "local",
            "--log",
            "estimates",
            "--out",
            str(out),
        ],
        tmp_path,
        lambda: len(list((out / "logs").glob("run*.mcap"))) >= 2,
        sig,
    )
    assert p.returncode == code, err
    assert "Traceback" not in err, err
    assert settled(p.pid) == []
    summary = json.loads((out / "summary.json").read_text())
    records = finished_records(out)
    assert summary["interrupted"] is True and summary["finished_runs"] == len(records) < 8
    check_logs(out, records)

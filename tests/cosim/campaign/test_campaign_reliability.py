"""Campaign reliability (issue 10): memory planned before anything runs, streamed batches and records kept out
of memory, resume keyed on every setting, output folders not silently reused, Ctrl-C, crashed workers,
leftover processes, unreachable Dask schedulers, argument checks, the plant FMU preflight, strict JSON and the
exit status of divergence."""

from __future__ import annotations

import gc
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
import types
import zipfile
from pathlib import Path

import pytest

from dcukf.cosim.campaign import memory
from dcukf.cosim.campaign.progress import RUN_LINE
from dcukf.cosim.campaign.engines import (
    CampaignInterrupted,
    RunRecord,
    ScenarioSource,
    _setup_for,
    run_batch_task,
    run_campaign,
)
from dcukf.cosim.campaign.outcomes import Outcomes
from dcukf.cosim.campaign.records import record_path
from dcukf.cosim.campaign.processes import run_on_processes, sequence_batches
from dcukf.cosim.campaign.reductions import summarize
from dcukf.commands.cli import main
from dcukf.cosim.errors import CosimError, ScenarioError
from dcukf.cosim.run.resolve import load_scenario

DCUKF = [sys.executable, "-m", "dcukf.commands.cli"]
CRASH_WORKER = Path(__file__).parent / "crash_worker"
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc to list processes")


def _group(pgid: int) -> list[tuple[int, str, str]]:
    """(pid, state, command) of every process in process group ``pgid`` (zombies included)."""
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
        if int(fields[2]) == pgid:
            out.append((int(d), fields[0], cmd[:120]))
    return out


def _run_cli(args: list[str], cwd: Path) -> subprocess.Popen:
    """``dcukf ARGS`` in its own session (so its process group can be signalled and inspected)."""
    return subprocess.Popen(
        [*DCUKF, *args], cwd=cwd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


# ------------------------------------------------------------------------------------------------ memory
def test_batch_memory_estimate_bounds_what_a_batch_allocates():
    """The estimate of a batch (without the process base and the log buffers) is at least the traced peak
    of running and reducing it (numpy arrays and Python objects), and not wildly above."""
    sc = load_scenario("three_inertia_multirate").with_overrides(runs=2, duration="5", log="none")
    source = ScenarioSource.of(sc)
    _setup_for(source.load(), source.overrides)  # assembled once per process, before the batch
    # the compiled kernels are loaded (imported, compiled or read from numba's cache) once per process too:
    # part of the process base, not of a batch
    run_batch_task(source, [0, 1], None, "none", 8)  # the same shapes: every specialization is loaded
    tracemalloc.start()
    try:
        run_batch_task(source, [0, 1], None, "none", 8)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    est = memory.batch_memory(sc, 2, log_level="none", gramian_window=8)
    counted = est.total - est.process - est.logs
    assert peak <= counted <= 3 * peak, (peak, est)
    # affine in the batch size, and the parts are named
    totals = [memory.batch_memory(sc, b, log_level="full").total for b in (3, 6, 9)]
    assert totals[2] - totals[1] == totals[1] - totals[0] > 0
    assert "estimator results" in est.describe()


def test_plan_picks_a_batch_that_fits_or_refuses_with_what_to_change():
    sc = load_scenario("three_inertia_single_rate")
    one = memory.batch_memory(sc, 1).total
    per_run = memory.batch_memory(sc, 2).total - one
    budget_bytes = 2 * (one + 9 * per_run) + per_run // 2  # two workers of 10-run batches
    avail = int(budget_bytes / memory.BUDGET_FRACTION)
    plan = memory.plan_memory(sc, 1000, workers=2, workers_given=True, batch=None, available=avail)
    assert plan.batch == 10 and plan.total <= plan.budget
    with pytest.raises(memory.CampaignMemoryError, match="at most 10 runs per batch fit with 2 workers"):
        memory.plan_memory(sc, 1000, workers=2, workers_given=True, batch=11, available=avail)
    with pytest.raises(memory.CampaignMemoryError, match="one run needs about .* shorten the duration"):
        memory.plan_memory(sc, 10, workers=1, workers_given=True, batch=None, available=one // 2)
    # workers left to the default shrink to what fits instead
    fewer = memory.plan_memory(sc, 1000, workers=8, workers_given=False, batch=None, available=avail)
    assert 1 <= fewer.workers < 8 and fewer.total <= fewer.budget


def test_a_campaign_larger_than_memory_is_refused_before_its_folder_is_made(tmp_path, monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 64 << 20)
    out = tmp_path / "big"
    with pytest.raises(memory.CampaignMemoryError, match="wac_single_rate.*needs about .*MiB usable"):
        run_campaign("wac_single_rate", overrides={"runs": 2, "duration": "1"}, out=out, workers=1)
    assert not out.exists()


def test_ten_million_runs_start_without_a_run_list(tmp_path):
    """The run list is streamed: a campaign of MAX_RUNS runs holds a bitmap, not 10^7 indices and batches."""
    ticks = []

    def stop_at_once(n: int) -> None:
        ticks.append(n)
        raise KeyboardInterrupt

    tracemalloc.start()
    try:
        with pytest.raises(KeyboardInterrupt) as info:
            run_campaign(
                "wac_single_rate",
                overrides={"runs": 10_000_000, "duration": "1", "estimators": ["isolated"]},
                out=tmp_path / "c",
                workers=1,
                log_level="none",
                progress=stop_at_once,
            )
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert ticks and isinstance(info.value, CampaignInterrupted) and info.value.result.interrupted
    assert peak < 48 << 20, f"{peak / 2**20:.0f} MiB"


def test_ctrl_c_while_a_record_is_saved_waits_until_it_is_saved_and_counted(tmp_path, monkeypatch):
    """Ctrl-C in the middle of writing a finished run's record (seen in CI: inside np.savez's ZipFile) is
    acted on once the record is written and counted: the folder's records and the result agree and no
    temporary file is left."""
    real_save = RunRecord.save

    def save_with_ctrl_c(self, path):
        real_save(self, path)
        if self.run == 1:  # written, not yet counted: the worst moment
            signal.raise_signal(signal.SIGINT)  # what the terminal does

    monkeypatch.setattr(RunRecord, "save", save_with_ctrl_c)
    out = tmp_path / "c"
    with pytest.raises(KeyboardInterrupt) as info:
        run_campaign(
            "wac_single_rate",
            overrides={"runs": 5, "duration": "1", "estimators": ["isolated"]},
            out=out,
            workers=1,
            batch=1,
            log_level="none",
        )
    assert isinstance(info.value, CampaignInterrupted)
    files = sorted(f.name for f in (out / "records").iterdir())
    assert files == [record_path(out, k).name for k in (0, 1)]
    assert sorted(r.run for r in info.value.result.records) == [0, 1]


def test_a_stopped_worker_does_not_print_what_the_stop_interrupted(tmp_path):
    """A worker stopped (SIGTERM) while it constructs an object (a ZipFile opening an FMU) must not print
    that object's failing __del__; before a stop, such errors are printed as usual."""
    script = textwrap.dedent("""
        import os, signal, sys
        from dcukf.cosim.campaign import processes

        class Half:
            def __init__(self, stop):
                if stop:
                    os.kill(os.getpid(), signal.SIGTERM)
                    for _ in range(1000):
                        pass
                self.ready = True
            def __del__(self):
                self.ready

        processes._worker_init(None)
        processes._busy = True
        half = Half(stop=False)
        half.__dict__.clear()
        del half                                       # an ordinary failing __del__: printed
        try:
            Half(stop=True)
        except KeyboardInterrupt:
            print("stopped")
        """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == "stopped", p
    assert p.stderr.count("Exception ignored") == 1 and p.stderr.count("AttributeError") == 1, p.stderr


def _records_reachable(root: object, limit: int = 300_000) -> int:
    """RunRecord objects reachable from ``root`` (modules, functions and classes not followed)."""
    seen, todo, found = set(), [root], 0
    skip = (types.ModuleType, types.FunctionType, type, types.BuiltinFunctionType, types.MethodType)
    while todo and len(seen) < limit:
        o = todo.pop()
        if id(o) in seen or isinstance(o, skip):
            continue
        seen.add(id(o))
        if isinstance(o, RunRecord):
            found += 1
        todo.extend(gc.get_referents(o))
    return found


def test_records_stay_on_disk_and_the_summary_is_folded(tmp_path):
    over = {"runs": 5, "duration": "3", "estimators": ["isolated", "info_diffusion_im"]}
    res = run_campaign("wac_multirate", overrides=over, out=tmp_path / "c", workers=1, batch=2, log_level="none")
    assert _records_reachable(res) == 0  # the result holds no record, only where they are
    assert len(res.records) == 5 and res.record(3).run == 3 and [r.run for r in res.records] == list(range(5))
    loaded = list(res.records)
    for name, row in res.summary().items():  # the fold equals the summary over every record at once
        assert row == {"kind": row["kind"], **summarize(res.scenario, name, loaded)}
    # the same runs split into other batches give exactly the same summary (sums are exact)
    other = run_campaign("wac_multirate", overrides=over, workers=1, batch=3, log_level="none")

    def timeless(summary):
        return {n: {k: v for k, v in row.items() if k != "wall_s"} for n, row in summary.items()}

    assert timeless(other.summary()) == timeless(res.summary())


# ------------------------------------------------------------------------------------------------ streaming
def _idle_task(runs, delay):
    time.sleep(delay)
    return []


def test_processes_pull_batches_one_per_free_worker():
    pulled, done = [], []
    outcomes = Outcomes(lambda recs: None)
    outcomes.done = lambda runs, recs: done.append(runs[0])  # type: ignore[method-assign]

    def batches():
        for k in range(6):
            pulled.append(len(pulled) - len(done))  # batches in flight when the next one is taken
            yield [k]

    run_on_processes(_idle_task, batches(), lambda b: (b, 0.1), outcomes, 2)
    assert sorted(done) == list(range(6))
    assert max(pulled) < 2  # fewer than the 2 workers in flight whenever the next batch is taken
    assert [list(b) for b in sequence_batches(iter(range(5)), 2)] == [[0, 1], [2, 3], [4]]


def test_a_ctrl_c_another_thread_receives_waits_for_the_end_of_the_block():
    """The kernel may hand the terminal's SIGINT to any thread that does not block it (a BLAS worker): it
    must not raise KeyboardInterrupt in the middle of starting a worker, only once the block ends."""
    import threading

    from dcukf.cosim.campaign import processes

    go, sent = threading.Event(), threading.Event()

    def other_thread():  # started before the block: SIGINT is not blocked here
        go.wait(10)
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)
        sent.set()

    t = threading.Thread(target=other_thread)
    t.start()
    finished = []
    with pytest.raises(KeyboardInterrupt):
        with processes.sigint_blocked():
            go.set()
            assert sent.wait(10)
            for _ in range(1000):  # bytecode boundaries where a raised handler would strike
                time.sleep(0)
            finished.append(True)
    t.join()
    assert finished == [True]


def _temp_then_crash(runs, _):
    import tempfile

    tempfile.mkdtemp(prefix="dcukf-fmu-")  # what opening an FMU does
    os._exit(3)  # dies without running any cleanup


def test_a_crashed_worker_leaves_no_temporary_folder(tmp_path, monkeypatch):
    import tempfile

    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    monkeypatch.setenv("TMPDIR", str(private))  # the workers' default too
    outcomes = Outcomes(lambda recs: None)
    run_on_processes(_temp_then_crash, iter([[0], [1]]), lambda b: (b, None), outcomes, 2)
    assert sorted(outcomes.failed) == [0, 1] and all("crashed" in r for r in outcomes.failed.values())
    assert list(private.iterdir()) == []


def test_ctrl_c_held_back_while_a_worker_starts_leaves_no_process(monkeypatch):
    """A Ctrl-C that arrives while ``submit`` starts a worker is raised as the SIGINT block ends: that worker
    and the resource tracker are still stopped and reaped (not orphaned, where a container's init may leave
    them as zombies)."""
    import contextlib
    import multiprocessing as mp

    from dcukf.cosim.campaign import processes

    real = processes.sigint_blocked
    calls = []

    @contextlib.contextmanager
    def interrupted_block():
        with real():
            yield
        calls.append(1)
        if len(calls) == 2:  # the second submit: its worker is starting
            raise KeyboardInterrupt

    real_signal, stopped = processes._signal, set()

    def recorded_signal(p, sig):
        if sig == signal.SIGTERM:
            stopped.add(p.pid)
        real_signal(p, sig)

    monkeypatch.setattr(processes, "sigint_blocked", interrupted_block)
    monkeypatch.setattr(processes, "_signal", recorded_signal)
    tracker_before = processes.tracker_pid()
    with pytest.raises(KeyboardInterrupt):
        run_on_processes(_idle_task, iter([[0], [1], [2]]), lambda b: (b, 5.0), Outcomes(lambda recs: None), 2)
    assert len(calls) == 2
    assert len(stopped) == 2, "the worker started by the interrupted submit was not stopped"
    assert mp.active_children() == []
    if tracker_before is None:
        assert processes.tracker_pid() is None, "the resource tracker this engine started is still running"


# ------------------------------------------------------------------------------------------------ resume / reuse
def test_resume_refuses_other_settings_and_extends_runs(tmp_path, capsys):
    out = str(tmp_path / "R")
    assert (
        main(
            [
                "run",
                "wac_single_rate",
                "--runs",
                "2",
                "--duration",
                "5",
                "--out",
                out,
                "--workers",
                "1",
                "--log",
                "none",
            ]
        )
        == 0
    )
    capsys.readouterr()
    # another duration: refused, naming it (it used to end in a ValueError traceback)
    assert main(["run", "wac_single_rate", "--runs", "4", "--out", out, "--resume", "--log", "none"]) == 2
    err = capsys.readouterr().err
    assert "duration [s] 5 there, 10 here" in err and "Traceback" not in err
    # another estimator set and log level: refused, naming both (they used to be mixed into one summary)
    out2 = str(tmp_path / "R2")
    assert (
        main(
            [
                "run",
                "wac_single_rate",
                "--runs",
                "2",
                "--out",
                out2,
                "--estimators",
                "centralized",
                "--log",
                "none",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["run", "wac_single_rate", "--runs", "4", "--out", out2, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "estimators centralized there" in err and "log level none there, full here" in err
    # the same settings with more runs: only the new runs are simulated
    ticks = []
    res = run_campaign(
        "wac_single_rate",
        overrides={"runs": 4, "duration": "5", "log": "none"},
        out=out,
        workers=1,
        resume=True,
        progress=ticks.append,
    )
    assert sum(ticks) == 2 * res.scenario.grid.ticks and len(res.records) == 4
    assert {n: s["runs"] for n, s in res.summary().items()} == {e.name: 4 for e in res.scenario.estimators}


def test_reusing_an_output_folder_needs_resume_or_force(tmp_path, capsys):
    out = tmp_path / "R"
    base = [
        "run",
        "wac_single_rate",
        "--runs",
        "2",
        "--duration",
        "2",
        "--out",
        str(out),
        "--workers",
        "1",
        "--estimators",
        "isolated",
    ]
    assert main(base) == 0
    capsys.readouterr()
    assert main([*base, "--seed", "5"]) == 2
    err = capsys.readouterr().err
    assert "already holds an earlier campaign (2 run records, 2 logs)" in err and "--force" in err
    (out / "mine.txt").write_text("kept")
    assert main([*base, "--seed", "5", "--runs", "1", "--force"]) == 0
    assert sorted(p.name for p in (out / "records").iterdir()) == ["run0000.npz"]
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["run0000.mcap"]
    assert RunRecord.load(out / "records" / "run0000.npz").key["seed"] == "5"
    assert (out / "mine.txt").read_text() == "kept"  # only what a campaign writes is cleared
    with pytest.raises(SystemExit) as e:
        main([*base, "--resume", "--force"])
    assert e.value.code == 2


def test_out_naming_a_file_is_a_clear_error(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    for out in (f, f / "sub"):
        assert main(["run", "wac_single_rate", "--runs", "1", "--duration", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"{f} is a file, not a folder" in err and "Traceback" not in err


@pytest.mark.parametrize("args", [["--batch", "-1"], ["--batch", "0"], ["--workers", "0"], ["--workers", "-2"]])
def test_batch_and_workers_must_be_positive(tmp_path, capsys, args):
    with pytest.raises(SystemExit) as e:
        main(["run", "wac_single_rate", "--out", str(tmp_path / "x"), *args])
    assert e.value.code == 2 and "expected an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_run_campaign_checks_batch_and_workers():
    for kw in ({"batch": 0}, {"batch": -1}, {"workers": 0}, {"workers": -2}):
        with pytest.raises(CosimError, match="must be an integer >= 1"):
            run_campaign("wac_single_rate", overrides={"runs": 1}, **kw)


def test_runs_beyond_the_bound_are_refused_at_load(tmp_path, capsys):
    assert main(["run", "wac_single_rate", "--runs", "1000000000000", "--out", str(tmp_path / "x")]) == 2
    assert "runs" in capsys.readouterr().err and not (tmp_path / "x").exists()


# ------------------------------------------------------------------------------------------------ Ctrl-C


@needs_proc
def test_ctrl_c_stops_queued_batches_and_writes_a_partial_summary(tmp_path):
    out = tmp_path / "I"
    p = _run_cli(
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
    )
    deadline = time.monotonic() + 180
    while not list((out / "records").glob("run*.npz")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)  # what the terminal does: the whole group
    _, err = p.communicate(timeout=60)
    took = time.monotonic() - t0
    assert p.returncode == 130
    assert took < 20, f"took {took:.1f} s to stop"
    # off a terminal the progress is a line per finished run (cosim.campaign.progress); besides them, one line
    lines = [line for line in err.splitlines() if line.strip() and not RUN_LINE.fullmatch(line)]
    assert len(lines) == 1 and lines[0].startswith("interrupted: "), err
    summary = json.loads((out / "summary.json").read_text())
    records = sorted(int(f.stem[3:]) for f in (out / "records").glob("run*.npz"))
    assert summary["interrupted"] is True and summary["runs"] == 40
    assert summary["finished_runs"] == len(records) >= 1 and len(records) < 40
    assert _group(p.pid) == []


@needs_proc
def test_ctrl_c_while_workers_start_prints_no_traceback(tmp_path):
    p = _run_cli(
        [
            "run",
            "wac_single_rate",
            "--runs",
            "8",
            "--batch",
            "1",
            "--workers",
            "2",
            "--log",
            "none",
            "--out",
            str(tmp_path / "I"),
        ],
        tmp_path,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if any("multiprocessing.spawn" in cmd for _, _, cmd in _group(p.pid)):
            break
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert _group(p.pid) == []


# ------------------------------------------------------------------------------------------------ workers
def test_a_crashed_worker_is_reported_as_a_retry(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(CRASH_WORKER), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("DCUKF_TEST_CRASH_RUN", "1")
    monkeypatch.setenv("DCUKF_TEST_SLOW_RUN", "0")  # in flight (its first time) when run 1 crashes
    monkeypatch.setenv("DCUKF_TEST_MARKER_DIR", str(tmp_path))
    out = tmp_path / "c"
    code = main(
        [
            "run",
            "wac_single_rate",
            "--runs",
            "4",
            "--duration",
            "2",
            "--workers",
            "2",
            "--batch",
            "1",
            "--log",
            "none",
            "--estimators",
            "isolated,centralized",
            "--out",
            str(out),
        ]
    )
    assert code == 1
    err = capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["failed_runs"]) == ["1"] and "crashed" in summary["failed_runs"]["1"]
    # run 0 was in flight beside run 1 when its worker died: rerun alone, and said so
    assert list(summary["retried_runs"]) == ["0"] and "died" in summary["retried_runs"]["0"], (summary, err)
    assert "a worker process died; runs [0" in err and "were rerun" in err
    assert summary["finished_runs"] == 3


LEFTOVER_SCRIPT = """
import sys
from dcukf.cosim.campaign.engines import run_campaign

def fail_after_first(n):
    raise RuntimeError("stop here")

if __name__ == "__main__":
    mode = sys.argv[1]
    res = run_campaign("wac_single_rate", overrides={{"runs": 4, "duration": "2", "estimators": ["isolated"]}},
                       workers=2, batch=1, log_level="none", progress=fail_after_first if mode == "error" else None)
    print(len(res.records))
"""


@needs_proc
@pytest.mark.parametrize("mode", ["ok", "error"])
def test_no_process_is_left_in_the_group(tmp_path, mode):
    script = tmp_path / "leftover.py"
    script.write_text(textwrap.dedent(LEFTOVER_SCRIPT.format()))
    p = subprocess.Popen(
        [sys.executable, str(script), mode],
        cwd=tmp_path,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err = p.communicate(timeout=300)
    if mode == "ok":
        assert p.returncode == 0 and out.strip() == "4", err
    else:
        assert p.returncode == 1 and "RuntimeError: stop here" in err
    assert _group(p.pid) == []


# ------------------------------------------------------------------------------------------------ Dask
def test_unreachable_dask_scheduler_is_one_line_at_once(tmp_path, capsys):
    t0 = time.monotonic()
    assert (
        main(["run", "wac_single_rate", "--runs", "1", "--dask", "tcp://127.0.0.1:1", "--out", str(tmp_path / "d")])
        == 2
    )
    err = capsys.readouterr().err
    assert time.monotonic() - t0 < 10
    assert [line for line in err.splitlines() if line.strip()] == [
        "dcukf: error: --dask tcp://127.0.0.1:1: no Dask scheduler reachable there (Connection refused); start "
        "one (`dask scheduler`) and give its address, or use --dask local"
    ]
    assert not (tmp_path / "d").exists()


# ------------------------------------------------------------------------------------------------ preflight
WAC_MODEL = """
import numpy as np

def f(x, u, w, params):
    dx = np.empty_like(x)
    dx[..., 0] = x[..., 1]
    dx[..., 1] = -params["a"] * np.sin(x[..., 0]) - params["b"] * x[..., 1]
    return dx

def h(x, params):
    return {"h1": x[..., 0] * np.sin(x[..., 0]), "h2": x[..., 0] + x[..., 1], "h3": x[..., 1] ** 2,
            "h4": x[..., 1]}
"""


def test_wrong_instantiation_token_is_a_scenario_error_before_any_folder(tmp_path, capsys):
    """A third-party plant FMU whose token does not match, with a python model (which never opens the FMU
    itself): refused while loading, naming plant.fmu; it used to fail every run and leave a folder."""
    from dcukf.plants.build import build_fmu
    from dcukf.plants.fmi import read_catalogue

    wac = build_fmu("wac", 2)
    token = read_catalogue(wac).token.encode()
    with zipfile.ZipFile(wac) as zin, zipfile.ZipFile(tmp_path / "plant.fmu", "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, data.replace(token, b"{0}") if item.filename == "modelDescription.xml" else data)
    text = load_scenario("wac_single_rate").text
    text = text.replace('builtin = "wac"\nfmi_version = 2\n', 'fmu = "plant.fmu"\nstate = ["x1", "x2"]\n')
    text = re.sub(
        r'kind = "twin".*\nsubsteps = 1.*\n',
        'kind = "python"\nf = "wac_model:f"\nh = "wac_model:h"\nQ = [[1e-6, 0.0], [0.0, 1e-4]]\n',
        text,
    )
    assert 'kind = "python"' in text
    (tmp_path / "s.toml").write_text(text)
    (tmp_path / "wac_model.py").write_text(WAC_MODEL)
    with pytest.raises(ScenarioError, match=r"s\.toml: plant\.fmu: .*cannot be instantiated.*does not match"):
        run_campaign(tmp_path / "s.toml", overrides={"runs": 1, "duration": "1"}, out=tmp_path / "o", workers=1)
    assert main(["run", str(tmp_path / "s.toml"), "--runs", "2", "--duration", "1", "--out", str(tmp_path / "o")]) == 2
    assert "plant.fmu" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------------ summary / exit
@pytest.fixture
def always_diverging(tmp_path) -> Path:
    """wac_single_rate with a divergence threshold every run exceeds."""
    text = load_scenario("wac_single_rate").text.replace("diverge_threshold = 1e3", "diverge_threshold = 1e-9")
    assert "1e-9" in text
    path = tmp_path / "diverging.toml"
    path.write_text(text)
    return path


def _no_nan(token: str):
    raise AssertionError(f"summary.json holds {token}, which is not JSON")


def test_divergence_everywhere_gives_strict_json_and_exit_zero(always_diverging, tmp_path, capsys):
    out = tmp_path / "d"
    base = [
        "run",
        str(always_diverging),
        "--runs",
        "2",
        "--duration",
        "3",
        "--estimators",
        "isolated,centralized",
        "--workers",
        "1",
        "--log",
        "none",
        "--out",
        str(out),
    ]
    assert main(base) == 0  # divergence is a result
    captured = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text(), parse_constant=_no_nan)
    assert summary["estimators"]["isolated"]["steady_state_rmse"] is None
    assert summary["estimators"]["isolated"]["diverged"] == 2
    assert "isolated, centralized diverged in every run" in captured.err
    assert "no logs (log level none)" in captured.out and "logs in" not in captured.out
    assert main([*base, "--force", "--fail-on-divergence"]) == 1


def test_run_help_states_the_exit_status(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--fail-on-divergence" in text and "including runs in which filters diverged" in text
    assert "130 interrupted" in text

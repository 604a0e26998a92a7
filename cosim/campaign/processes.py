"""The local-process engine of a campaign: batches on K spawned worker processes.

- Streaming: at most K batches are in flight (one per worker, none queued), the next one is taken from the
  batch iterator when one finishes, so a campaign of any size holds K batches of arguments, and Ctrl-C has
  nothing queued to wait for.
- A worker that dies (segfault, killed) breaks the pool and every batch in flight with it: those batches are
  rerun alone, one at a time, in a fresh pool (so a batch that kills its worker again is known and reported
  as failed, the others finish), and reported as retried; then the campaign goes on K-wide.
- Ctrl-C: the workers are started with SIGINT blocked (the terminal's SIGINT reaches the whole process
  group, and a worker interrupted while it starts up prints a traceback), so only this process sees it;
  it then stops the workers' batches with SIGTERM (which a worker turns into KeyboardInterrupt, so its
  logs are finalized as interrupted), joins every worker and re-raises. SIGTERM and SIGHUP to this process
  do the same (``signals``); a worker that gets one itself (``kill`` of the process group) stops its batch the
  same way, and a worker whose parent died stops by itself.
- Every worker process is joined (or killed after a grace period) whatever happens, and the multiprocessing
  resource tracker this engine started is stopped, so nothing is left in the process group.
- The workers' temporary files (FMU extractions) go to one scratch folder of this engine, removed when the
  workers are gone: a worker that is killed or crashes cannot leave its temporary folders behind.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import resource_tracker
from multiprocessing.connection import wait as wait_sentinels

from dcukf.cosim.campaign.diskspace import is_disk_full
from dcukf.cosim.campaign.interrupts import sigint_blocked
from dcukf.cosim.campaign.outcomes import Outcomes
from dcukf.cosim.campaign.signals import STOP_SIGNALS, request_stop
from dcukf.cosim.run.interruption import interrupt_for

#: seconds the workers get to stop their batch and exit before they are killed
GRACE_S = 10.0
#: seconds between checks that every worker is still alive while batches run
WATCH_S = 1.0


_busy = False  # in a worker: a batch is running
_stops = 0  # in a worker: stop signals received during the running batch


def _worker_init(scratch: str | None = None, reason=None) -> None:
    """In each worker: SIGTERM stops the running batch as Ctrl-C would (the master finalizes its logs);
    between batches it ends the worker at once, as it would without this handler. ``scratch``: the worker's
    temporary folder (FMU extractions go there), which the parent removes once every worker is gone, so a
    worker that is killed, crashes or is ended between batches leaves nothing behind. ``reason``: a shared
    integer in which the parent puts the signal that stopped the campaign before it signals its workers (their
    logs name that signal, not the SIGTERM it forwards: a worker never gets SIGINT, ``sigint_blocked``)."""
    if scratch is not None:
        tempfile.tempdir = scratch
    stopped: list[int] = []

    def stop(signum, frame):
        if _busy:
            told = (reason.value if reason is not None else 0) or signum
            stopped.append(told)
            if request_stop(told):  # the tick loop is running: it stops at its next tick, logs finalized
                return
            global _stops
            _stops += 1
            if _stops == 1:  # a second signal (the group's, then the parent's) must not cut the logs short
                raise interrupt_for(told, " (a worker)")
            return
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGHUP, stop)  # a closed terminal: the same as SIGTERM
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True, name="dcukf-parent-watch").start()
    default_hook = sys.unraisablehook

    def unraisable(info):
        # once stopped, an object the stop interrupted mid-construction (a ZipFile opening an FMU) fails in
        # its __del__: that is the stop, already reported, not an error of its own to print
        if not stopped:
            default_hook(info)

    sys.unraisablehook = unraisable


def _watch_parent(parent: int) -> None:
    """In each worker: once the parent process is gone (killed with SIGKILL, so it could not stop its
    workers), stop as on SIGTERM (the running batch's logs are finalized), and exit after ``GRACE_S`` at the
    latest: a worker never outlives its campaign."""
    while os.getppid() == parent:
        time.sleep(WATCH_S)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(GRACE_S)
    os._exit(1)


def _call(task: Callable, *args):
    """Run one batch in a worker (marked busy meanwhile, see ``_worker_init``)."""
    global _busy, _stops
    _busy, _stops = True, 0
    try:
        return task(*args)
    finally:
        _busy = False


def failure_detail(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


class _Pool:
    """One ProcessPoolExecutor and the worker processes it started (joined by ``close``)."""

    def __init__(self, workers: int, ctx, scratch: str | None = None):
        self.reason = ctx.Value("i", 0, lock=False)  # the stop signal, for the workers (``_worker_init``)
        self.executor: ProcessPoolExecutor | None = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(scratch, self.reason)
        )
        self.processes: dict[int, mp.Process] = {}

    def submit(self, fn: Callable, *args) -> Future:
        try:
            with sigint_blocked():
                fut = self.executor.submit(_call, fn, *args)
        finally:  # a Ctrl-C held back by the block is raised as it ends: the worker just started is ours too
            self._know_workers()
        self.wake()
        return fut

    def _know_workers(self) -> None:
        self.processes.update(getattr(self.executor, "_processes", None) or {})

    def wake(self) -> None:
        """Wake the executor's manager thread so that it watches every worker. ``submit`` wakes it before it
        starts the new worker, so a worker that dies early could go unnoticed until the next result arrives
        (seen here: a crash at 3 s reported at 120 s, when the other worker's batch finished)."""
        wakeup = getattr(self.executor, "_executor_manager_thread_wakeup", None)
        if wakeup is not None:
            try:
                wakeup.wakeup()
            except (OSError, ValueError):
                pass

    def close(self, *, stop: bool = False, grace: float = GRACE_S, reason: int | None = None) -> None:
        """Shut the pool down and join every worker; ``stop``: end their running batches first (SIGTERM; their
        logs name ``reason``, the signal that stopped the campaign, when given). A worker still alive after
        ``grace`` seconds is killed. Closing twice does nothing."""
        if self.executor is None:
            return
        self._know_workers()
        procs = list(self.processes.values())
        manager = getattr(self.executor, "_executor_manager_thread", None)  # shutdown(wait=False) forgets it
        if stop:
            if reason is not None:
                self.reason.value = reason
            for p in procs:
                _signal(p, signal.SIGTERM)
        self.executor.shutdown(wait=False, cancel_futures=True)
        pending = [p.sentinel for p in procs if p.exitcode is None]
        deadline = time.monotonic() + grace
        while pending and time.monotonic() < deadline:
            ready = wait_sentinels(pending, timeout=max(0.0, deadline - time.monotonic()))
            pending = [s for s in pending if s not in ready]
        for p in procs:
            if p.sentinel in pending:
                _signal(p, signal.SIGKILL)
        if manager is not None:
            manager.join(timeout=grace)  # it joins the workers and closes the queues
            if manager.is_alive():
                # stuck reading a result that a killed worker left half written (seen once after SIGTERM to
                # the group: the process then hung at exit, joining this thread): every worker is gone, so
                # closing our end of the result pipe ends its read with EOF, and the thread with it
                writer = getattr(getattr(self.executor, "_result_queue", None), "_writer", None)
                if writer is not None:
                    try:
                        writer.close()
                    except OSError:
                        pass
                manager.join(timeout=grace)
        for p in procs:
            p.join(timeout=1.0)
        self.processes.clear()
        # a Ctrl-C raised inside ``submit`` keeps this object alive in its traceback: let go of the executor
        # so that its queues' semaphores are freed and the resource tracker can be stopped (not orphaned)
        self.executor = None


def _signal(p: mp.Process, sig: int) -> None:
    try:
        if p.pid is not None and p.exitcode is None:
            os.kill(p.pid, sig)
    except (ProcessLookupError, ValueError):
        pass


def tracker_pid() -> int | None:
    return getattr(getattr(resource_tracker, "_resource_tracker", None), "_pid", None)


def stop_tracker() -> None:
    """Stop the resource tracker (it is restarted on demand by the next multiprocessing user)."""
    gc.collect()  # the pools' queues unregister their semaphores when collected
    from multiprocessing.synchronize import SemLock

    if any(isinstance(o, SemLock) and getattr(o._semlock, "name", None) is not None for o in gc.get_objects()):
        return  # a named semaphore it tracks is still in use here: it ends when this process does
    tracker = getattr(resource_tracker, "_resource_tracker", None)
    stop = getattr(tracker, "_stop", None)
    if stop is not None:
        try:
            stop()
        except Exception:
            pass


def run_on_processes(
    task: Callable,
    batches: Iterator[list[int]],
    args_of: Callable[[list[int]], tuple],
    outcomes: Outcomes,
    workers: int,
) -> None:
    """Run ``task(*args_of(batch))`` for every batch on ``workers`` spawned processes, reporting to
    ``outcomes``; see the module docstring. Re-raises KeyboardInterrupt after stopping and joining every
    worker."""
    ctx = mp.get_context("spawn")  # FMU libraries and threads do not survive fork safely
    tracker_before = tracker_pid()
    if threading.current_thread() is threading.main_thread():
        resource_tracker.ensure_running()  # started now, outside the SIGINT block it would undo
    suspects: deque[list[int]] = deque()
    waiting: deque[list[int]] = deque()  # taken from the source but refused by a pool that had just broken
    in_flight: dict[Future, tuple[list[int], bool]] = {}
    source = iter(batches)
    pool: _Pool | None = None
    interrupted = stopping = False
    reason: int | None = None  # the stop signal, when one stopped the campaign
    scratch = tempfile.mkdtemp(prefix="dcukf-workers-")
    try:
        pool = _Pool(workers, ctx, scratch)
        while True:
            refused = False
            while len(in_flight) < workers:
                if suspects:  # a suspect runs alone
                    if not in_flight:
                        b = suspects.popleft()
                        try:
                            in_flight[pool.submit(task, *args_of(b))] = (b, True)
                        except BrokenProcessPool:
                            suspects.appendleft(b)
                            refused = True
                    break
                b = waiting.popleft() if waiting else next(source, None)
                if b is None:
                    break
                try:
                    in_flight[pool.submit(task, *args_of(b))] = (b, False)
                except BrokenProcessPool:  # broke after the last wait: b never ran
                    waiting.appendleft(b)
                    refused = True
                    break
            if not in_flight and not refused:
                break
            finished: set = set()
            while in_flight and not finished:
                finished = wait(in_flight, timeout=WATCH_S, return_when=FIRST_COMPLETED)[0]
                if not finished and any(p.exitcode is not None for p in pool.processes.values()):
                    pool.wake()  # a worker is gone: let the executor notice (and break the pool)
            broken = _collect(finished, in_flight, outcomes)
            if broken or refused:
                # the pool is dead: every batch still in flight went with it
                rest, _ = wait(list(in_flight))
                broken += _collect(rest, in_flight, outcomes)
                pool.close()
                pool = _Pool(workers, ctx, scratch)
                for b, alone in broken:
                    if alone:
                        outcomes.fail(b, f"worker process crashed on runs {b} (again when rerun alone)")
                    else:
                        suspects.append(b)
    except BaseException as exc:  # Ctrl-C, or an error here: the batches still running are abandoned
        interrupted = isinstance(exc, KeyboardInterrupt)
        reason = getattr(exc, "signum", signal.SIGINT) if interrupted else None  # Stopped: SIGTERM, SIGHUP
        stopping = True
        raise
    finally:
        if pool is not None:
            old = None
            if interrupted and threading.current_thread() is threading.main_thread():
                # a second Ctrl-C (or SIGTERM, SIGHUP) must not stop the cleanup
                old = {s: signal.signal(s, signal.SIG_IGN) for s in STOP_SIGNALS}
            try:
                pool.close(stop=stopping, reason=reason)
                if interrupted:  # batches that finished while the workers stopped are kept (their logs are)
                    _keep_finished(in_flight, outcomes)
            finally:
                for s, h in (old or {}).items():
                    signal.signal(s, h)
            pool = None
        if tracker_before is None and tracker_pid() is not None:
            stop_tracker()
        shutil.rmtree(scratch, ignore_errors=True)


def _keep_finished(in_flight: dict[Future, tuple[list[int], bool]], outcomes: Outcomes) -> None:
    """Report the batches in flight that finished after all (the others are dropped: their runs did not)."""
    for fut, (b, _) in list(in_flight.items()):
        if fut.done() and not fut.cancelled() and fut.exception() is None:
            outcomes.done(b, fut.result())


def _collect(
    finished, in_flight: dict[Future, tuple[list[int], bool]], outcomes: Outcomes
) -> list[tuple[list[int], bool]]:
    """Report the finished futures; returns the batches lost to a broken pool (with their ``alone`` flag)."""
    broken = []
    for fut in finished:
        b, alone = in_flight.pop(fut)
        try:
            records = fut.result()
        except BrokenProcessPool:
            broken.append((b, alone))
            continue
        except KeyboardInterrupt:  # the worker got SIGTERM from someone else
            outcomes.fail(b, f"worker process was stopped by a signal while running runs {b}")
            continue
        except Exception as exc:  # the batch raised: report its runs, the others go on
            if is_disk_full(exc):  # except on a full disk: every batch would fail so, the campaign stops
                raise
            outcomes.fail(b, f"batch of runs {b} failed: {failure_detail(exc)}")
            continue
        outcomes.done(b, records)
        if alone:
            outcomes.retry(b, f"a worker process died while runs {b} were in progress; rerun alone, they finished")
    return broken


def sequence_batches(runs: Sequence[int] | Iterator[int], size: int) -> Iterator[list[int]]:
    """Consecutive batches of at most ``size`` runs from ``runs`` (consumed lazily)."""
    batch: list[int] = []
    for k in runs:
        batch.append(int(k))
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch

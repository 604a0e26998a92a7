"""The Dask engine of a campaign: each batch is one task on a Dask cluster (a scheduler address, or
``local`` for a ``LocalCluster`` of two worker processes on this machine).

At most twice the cluster's threads of batches are in flight (the next is submitted when one finishes), so
Ctrl-C (or SIGTERM / SIGHUP) cancels little: the running batches are stopped through a Dask event
(``batch_stop``), their logs finalized as interrupted, before the cluster is closed; an unreachable scheduler
is one clear error within ``CONNECT_S`` seconds (a refused TCP connection at once); a batch larger than a
worker's memory limit is refused before anything runs.
"""

from __future__ import annotations

import logging
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from multiprocessing import resource_tracker
from urllib.parse import urlsplit

from dcukf.cosim.campaign.memory import CampaignMemoryError, human_bytes
from dcukf.cosim.campaign.outcomes import Outcomes
from dcukf.cosim.campaign.batch_stop import DaskStop
from dcukf.cosim.campaign.diskspace import is_disk_full
from dcukf.cosim.campaign.interrupts import ctrl_c_deferred, sigint_blocked, stop_signals_blocked
from dcukf.cosim.campaign.processes import GRACE_S, WATCH_S, failure_detail, stop_tracker, tracker_pid
from dcukf.cosim.errors import CosimError

#: seconds to wait for a Dask scheduler before giving up
CONNECT_S = 10.0


def _stop_running(client, stop: DaskStop, futures: dict, outcomes: Outcomes) -> None:
    """Set the stop event, give the batches in flight ``GRACE_S`` to stop (their logs finalized as
    interrupted), keep those that finished meanwhile, cancel the rest."""
    from distributed import Event, wait

    try:
        Event(stop.name, client=client).set()
        wait(list(futures), timeout=GRACE_S)
    except Exception:
        pass
    for fut, b in list(futures.items()):
        if fut.status == "finished":
            try:
                outcomes.done(b, fut.result())
            except Exception:  # its record could not be kept: the run is rerun by --resume
                pass
    try:
        client.cancel(list(futures))
    except Exception:
        pass


def check_reachable(address: str) -> None:
    """A plain TCP address (``tcp://host:port`` or ``host:port``) that refuses or times out: CosimError now."""
    text = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(text)
    if parts.scheme != "tcp" or not parts.hostname or parts.port is None:
        return
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=min(5.0, CONNECT_S)):
            pass
    except OSError as exc:
        raise CosimError(
            f"--dask {address}: no Dask scheduler reachable there ({exc.strerror or exc}); start "
            f"one (`dask scheduler`) and give its address, or use --dask local"
        ) from None


def run_on_dask(
    address: str,
    task: Callable,
    batches: Iterator[list[int]],
    args_of: Callable[[list[int]], tuple],
    outcomes: Outcomes,
    batch_bytes: int,
) -> None:
    """Run ``task(*args_of(batch))`` for every batch on the Dask cluster at ``address`` (``local``: a
    LocalCluster), reporting to ``outcomes``. ``batch_bytes``: the estimate of one batch, checked against
    the workers' memory limits. Re-raises KeyboardInterrupt after cancelling every task."""
    # the threads distributed starts spawn the LocalCluster's processes: with SIGINT blocked in them, the
    # terminal's Ctrl-C reaches only this process. The resource tracker is started first: starting it
    # unblocks SIGINT in the calling thread.
    tracker_before = tracker_pid()
    resource_tracker.ensure_running()
    try:
        with sigint_blocked():
            from distributed import Client, LocalCluster, wait as dask_wait
    except ImportError:
        from dcukf.cosim.install_hint import install_hint

        raise CosimError(f"--dask needs the Dask extra: {install_hint('dask')}") from None
    cluster = client = stop = None
    futures: dict = {}
    try:
        if address == "local":
            with stop_signals_blocked():
                cluster = LocalCluster(
                    n_workers=2,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )  # failures come back with the tasks
                client = Client(cluster)
        else:
            check_reachable(address)
            t0 = time.monotonic()
            try:
                client = Client(address, timeout=CONNECT_S)
            except (OSError, TimeoutError) as exc:
                raise CosimError(
                    f"--dask {address}: could not connect to a Dask scheduler within "
                    f"{time.monotonic() - t0:.0f} s ({exc}); check the address, or use --dask local"
                ) from None
        workers = client.scheduler_info().get("workers", {})
        threads = sum(int(w.get("nthreads", 1)) for w in workers.values()) or 1
        for addr, w in workers.items():
            limit = int(w.get("memory_limit") or 0)
            need = int(w.get("nthreads", 1)) * batch_bytes
            if limit and need > limit:
                raise CampaignMemoryError(
                    f"--dask {address}: worker {addr} has a memory limit of {human_bytes(limit)}, and "
                    f"{w.get('nthreads', 1)} batch(es) at once need about {human_bytes(need)}; use a smaller --batch"
                )
        source = iter(batches)
        stop = DaskStop(f"dcukf-stop-{uuid.uuid4().hex}")

        def submit_next() -> bool:
            b = next(source, None)
            if b is None:
                return False
            futures[client.submit(task, *args_of(b), observers=stop, pure=False)] = b
            return True

        for _ in range(2 * threads):
            if not submit_next():
                break
        while futures:
            # a bounded wait: a signal the kernel hands to another thread is acted on within WATCH_S
            # (iterating ``as_completed`` blocks the main thread without a timeout, and Ctrl-C then waits for
            # the next batch to finish)
            try:
                dask_wait(list(futures), timeout=WATCH_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for fut in [f for f in futures if f.done()]:
                b = futures.pop(fut)
                try:
                    outcomes.done(b, fut.result())
                except Exception as exc:
                    if is_disk_full(exc):  # every batch would fail so: the campaign stops
                        raise
                    outcomes.fail(b, f"Dask task failed on runs {b}: {failure_detail(exc)}")
                submit_next()
    except KeyboardInterrupt:
        if client is not None and futures and stop is not None:
            with ctrl_c_deferred():  # a second Ctrl-C must not cut the running batches' logs short
                _stop_running(client, stop, futures, outcomes)
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if tracker_before is None:
            stop_tracker()

"""The Dask engine of a campaign: each batch is one task on a Dask cluster (a scheduler address, or
``local`` for a ``LocalCluster`` of two worker processes on this machine).

At most twice the cluster's threads of batches are in flight (the next is submitted when one finishes), so
Ctrl-C cancels little; an unreachable scheduler is one clear error within ``CONNECT_S`` seconds (a refused
TCP connection at once); a batch larger than a worker's memory limit is refused before anything runs.
"""

from __future__ import annotations

import logging
import socket
import time
from collections.abc import Callable, Iterator
from multiprocessing import resource_tracker
from urllib.parse import urlsplit

from dcukf.cosim.campaign.memory import CampaignMemoryError, human_bytes
from dcukf.cosim.campaign.outcomes import Outcomes
from dcukf.cosim.campaign.interrupts import sigint_blocked
from dcukf.cosim.campaign.processes import _detail, _stop_tracker, _tracker_pid
from dcukf.cosim.errors import CosimError

#: seconds to wait for a Dask scheduler before giving up
CONNECT_S = 10.0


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
        raise CosimError(f"--dask {address}: no Dask scheduler reachable there ({exc.strerror or exc}); start "
                         f"one (`dask scheduler`) and give its address, or use --dask local") from None


def run_on_dask(address: str, task: Callable, batches: Iterator[list[int]], args_of: Callable[[list[int]], tuple],
                outcomes: Outcomes, batch_bytes: int) -> None:
    """Run ``task(*args_of(batch))`` for every batch on the Dask cluster at ``address`` (``local``: a
    LocalCluster), reporting to ``outcomes``. ``batch_bytes``: the estimate of one batch, checked against
    the workers' memory limits. Re-raises KeyboardInterrupt after cancelling every task."""
    # the threads distributed starts spawn the LocalCluster's processes: with SIGINT blocked in them, the
    # terminal's Ctrl-C reaches only this process. The resource tracker is started first: starting it
    # unblocks SIGINT in the calling thread.
    tracker_before = _tracker_pid()
    resource_tracker.ensure_running()
    try:
        with sigint_blocked():
            from distributed import Client, LocalCluster, as_completed
    except ImportError:
        from dcukf.cosim.install_hint import install_hint
        raise CosimError(f"--dask needs the Dask extra: {install_hint('dask')}") from None
    cluster = client = None
    futures: dict = {}
    try:
        if address == "local":
            with sigint_blocked():
                cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.CRITICAL)  # failures come back with the tasks
                client = Client(cluster)
        else:
            check_reachable(address)
            t0 = time.monotonic()
            try:
                client = Client(address, timeout=CONNECT_S)
            except (OSError, TimeoutError) as exc:
                raise CosimError(f"--dask {address}: could not connect to a Dask scheduler within "
                                 f"{time.monotonic() - t0:.0f} s ({exc}); check the address, or use --dask local") \
                    from None
        workers = client.scheduler_info().get("workers", {})
        threads = sum(int(w.get("nthreads", 1)) for w in workers.values()) or 1
        for addr, w in workers.items():
            limit = int(w.get("memory_limit") or 0)
            need = int(w.get("nthreads", 1)) * batch_bytes
            if limit and need > limit:
                raise CampaignMemoryError(
                    f"--dask {address}: worker {addr} has a memory limit of {human_bytes(limit)}, and "
                    f"{w.get('nthreads', 1)} batch(es) at once need about {human_bytes(need)}; use a smaller --batch")
        source = iter(batches)

        def submit_next(ac=None) -> bool:
            b = next(source, None)
            if b is None:
                return False
            fut = client.submit(task, *args_of(b), pure=False)
            futures[fut] = b
            if ac is not None:
                ac.add(fut)
            return True

        for _ in range(2 * threads):
            if not submit_next():
                break
        ac = as_completed(list(futures))
        for fut in ac:
            b = futures.pop(fut)
            try:
                outcomes.done(b, fut.result())
            except Exception as exc:
                outcomes.fail(b, f"Dask task failed on runs {b}: {_detail(exc)}")
            submit_next(ac)
    except KeyboardInterrupt:
        if client is not None and futures:
            try:
                client.cancel(list(futures))
            except Exception:
                pass
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if tracker_before is None:
            _stop_tracker()

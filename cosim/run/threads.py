"""BLAS threads of a batch: one per process by default, so K workers on K cores do not fight.

A campaign's parallelism is its worker processes (one batch each); the BLAS calls inside a batch are small
(n x n with n <= 96, sigma-point blocks of at most a few thousand rows), too small for OpenBLAS's threads to
pay, and with its default of one thread per core, K workers on K cores start K x K threads that contend (the
issue-19 NPCC run under load took 213 s of CPU where the quiet run took 52). So every batch runs inside
:func:`blas_threads`, which limits the BLAS libraries numpy and scipy loaded (``threadpoolctl``) and restores
them after, in the master process (``workers = 1``), in a local worker and in a Dask worker alike: the batch
task ``cosim.campaign.engines.run_batch_task`` and the campaign's option check ``cosim.run.assembly
.check_options`` (it builds every node group once) are decorated with :func:`blas_limited`. Seen on
power_grid_npcc under load (cProfile): the option check took 12.3 s with OpenBLAS's default threads, mostly the
subspace filter's SVDs, the same seven builds inside the limited batch 0.8 s (part of that gap is first calls).

- ``DCUKF_BLAS_THREADS=N`` sets the limit (``0``: leave the BLAS libraries alone);
- a user who set ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` or ``MKL_NUM_THREADS`` is left alone too (their
  choice, read by the libraries when they load).
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable, Iterator

from dcukf.cosim.errors import CosimError

#: the environment variable that sets the BLAS threads of a batch (default 1; 0 leaves them alone)
ENV = "DCUKF_BLAS_THREADS"
#: the libraries' own variables: when one is set, the user has chosen and nothing is limited
USER_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
DEFAULT = 1


def batch_blas_threads() -> int | None:
    """The BLAS thread limit of a batch (None: leave the libraries alone), from the environment."""
    if any(os.environ.get(v) for v in USER_VARIABLES):
        return None
    given = os.environ.get(ENV, "").strip()
    if not given:
        return DEFAULT
    try:
        n = int(given)
    except ValueError:
        n = -1
    if n < 0:
        raise CosimError(
            f"environment variable {ENV} = {given!r}: give a whole number of BLAS threads per batch "
            f"process (1 is the default, 0 leaves the BLAS libraries' own setting)"
        )
    return n or None


@contextlib.contextmanager
def blas_threads(limit: int | None = None) -> Iterator[None]:
    """Run the body with at most ``limit`` BLAS threads (default :func:`batch_blas_threads`); restored after."""
    limit = batch_blas_threads() if limit is None else limit
    if not limit:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=limit, user_api="blas"):
        yield


def blas_limited(task: Callable) -> Callable:
    """``task`` run inside :func:`blas_threads` (the limit read from the environment at each call)."""

    @functools.wraps(task)
    def limited(*args, **kwargs):
        with blas_threads():
            return task(*args, **kwargs)

    return limited

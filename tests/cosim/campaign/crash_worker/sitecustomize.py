"""Test-only fault injection, loaded by every Python process started with this folder on PYTHONPATH: when
DCUKF_TEST_CRASH_RUN = k is set, a campaign worker that is handed a batch containing run k dies at once like a
segfaulting worker (os._exit), before doing any work. With DCUKF_TEST_SLOW_RUN = j and DCUKF_TEST_MARKER_DIR
also set, the first batch containing run j (only the first, anywhere: a marker file records it) never
finishes (it sleeps until the broken pool ends its worker), so it is surely in flight when a worker dies on
run k. dcukf itself holds no fault-injection code."""

import os
import time
from pathlib import Path

_RUN = os.environ.get("DCUKF_TEST_CRASH_RUN")
if _RUN is not None:
    from dcukf.cosim.campaign import engines

    _task = engines.run_batch_task
    _SLOW = os.environ.get("DCUKF_TEST_SLOW_RUN")
    _MARKERS = os.environ.get("DCUKF_TEST_MARKER_DIR")

    def _crashing_task(source, runs, *args, **kwargs):
        if int(_RUN) in runs:
            os._exit(70)
        if _SLOW is not None and _MARKERS and int(_SLOW) in runs:
            try:
                (Path(_MARKERS) / f"slow{_SLOW}").touch(exist_ok=False)
            except FileExistsError:
                pass
            else:  # the first attempt never finishes: the crash breaks the pool, which ends this worker
                time.sleep(120)
        return _task(source, runs, *args, **kwargs)

    engines.run_batch_task = _crashing_task

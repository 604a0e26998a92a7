"""Disk space of a campaign's output folder: the log size a campaign will write, checked against the free
space before it starts (``check_log_space``: a warning when it may not fit, a refusal with what to change
when it clearly cannot), and a full disk met while running turned into one ``DiskFullError`` naming the
folder and its free space (``is_disk_full``). After a full disk the folder is made consistent
(``tidy_unfinished_logs``): a log that could not be finished (no MCAP footer) and whose run has no record is
removed, so records, logs and summary agree and ``--resume`` reruns exactly those runs once space is freed.

The log size estimate (``estimated_log_bytes``) is per logged tick and estimator node: the estimate message
(x and P, ``ESTIMATE_FACTOR`` x 8 bytes a scalar after compression) and with ``full`` the diagnostics (F, J,
Σ_f, ``DIAGNOSTICS_FACTOR`` x 8 bytes a scalar), ``MESSAGE_BYTES`` of framing each, and per logged tick the
truth, sensors and network messages (``TICK_BYTES`` per node). Calibrated on the sizes of
``docs/log-format.md`` (three_inertia_multirate: 17.6 MB estimates / 32.4 MB full a run, estimated 21 / 39
MB), so it errs on the large side; the refusal needs twice the free space.
"""

from __future__ import annotations

import errno
import shutil
from pathlib import Path

from dcukf.cosim.campaign.memory import estimator_nodes, human_bytes
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.errors import CosimError, warn_scenario

ESTIMATE_FACTOR = 1.3
DIAGNOSTICS_FACTOR = 0.45
MESSAGE_BYTES = 60
TICK_BYTES = 200
#: the refusal's margin: refuse only when the estimate is this many times the free space
REFUSE_FACTOR = 2.0
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_FULL = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(CosimError):
    """The disk of a campaign's output folder filled up (or would, for the refusal before the start)."""


def free_bytes(folder: Path) -> int:
    """Free bytes for an unprivileged writer in ``folder`` (or its nearest existing parent)."""
    p = Path(folder).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return int(shutil.disk_usage(p).free)
    except OSError:
        return 1 << 62


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` (or what caused it) is a full disk or quota: errno ENOSPC / EDQUOT, or, for an error that
    came back from a worker process without its cause, its text."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in _FULL:
            return True
        if "No space left on device" in str(e) or "Disk quota exceeded" in str(e):
            return True
        e = e.__cause__ or e.__context__
    return False


def disk_full_error(folder: Path, what: str = "") -> DiskFullError:
    """The one-line error of a full disk under ``folder``."""
    return DiskFullError(
        f"the disk of {folder} is full ({human_bytes(free_bytes(folder))} free)" + (f" {what}" if what else "")
    )


def estimated_log_bytes(scenario: Scenario, log_level: str) -> int:
    """Bytes of one run's MCAP log at ``log_level`` (see the module docstring; 0 for ``none``)."""
    from dcukf.cosim.run.log_writer import parse_level

    content, every = parse_level(log_level)
    if content == "none":
        return 0
    n = scenario.n
    ticks = -(-scenario.grid.ticks // every)
    per_node = ESTIMATE_FACTOR * 8 * (n + n * n) + MESSAGE_BYTES
    if content == "full":
        per_node += DIAGNOSTICS_FACTOR * 8 * 3 * n * n + MESSAGE_BYTES
    nodes = sum(estimator_nodes(scenario).values())
    return int(ticks * (nodes * per_node + TICK_BYTES * (len(scenario.nodes) + 2)))


def check_log_space(scenario: Scenario, runs: int, log_level: str, folder: Path) -> None:
    """Compare the logs of ``runs`` runs with the free space of ``folder``: DiskFullError when they clearly
    cannot fit (``REFUSE_FACTOR``), a ScenarioWarning when they may not."""
    need = runs * estimated_log_bytes(scenario, log_level)
    if need <= 0:
        return
    free = free_bytes(folder)
    text = (
        f"{runs} run logs at log level {log_level} need about {human_bytes(need)}, and {folder} has "
        f"{human_bytes(free)} free"
    )
    advice = (
        "use --log estimates (no diagnostics), --log full/10 (every 10th tick) or --log none (records "
        "only), fewer --runs, or another --out"
    )
    if need > REFUSE_FACTOR * free:
        raise DiskFullError(f"{text}; {advice}")
    if need > free:
        warn_scenario(f"{text}: the disk may fill up ({advice})")


def log_is_finished(path: Path) -> bool:
    """Whether an MCAP file ends with its footer magic (the writer finished it)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            if f.tell() < 2 * len(_MCAP_MAGIC):
                return False
            f.seek(-len(_MCAP_MAGIC), 2)
            return f.read() == _MCAP_MAGIC
    except OSError:
        return False


def tidy_unfinished_logs(out: Path, finished: set[int]) -> list[int]:
    """Remove the logs in ``out/logs`` that could not be finished and whose run has no record (they are
    rerun by ``--resume``), and leftover temporary record files; returns the runs whose logs were removed."""
    from dcukf.cosim.campaign.folder import log_files

    removed = []
    for k, path in sorted(log_files(out).items()):
        if k not in finished and not log_is_finished(path):
            path.unlink(missing_ok=True)
            removed.append(k)
    records = Path(out) / "records"
    if records.is_dir():
        for p in records.glob("run*.tmp.npz"):
            p.unlink(missing_ok=True)
    return removed

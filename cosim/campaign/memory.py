"""What a campaign will allocate, estimated from the scenario before anything runs, and the batch size that
fits the machine.

One lockstep batch of B runs holds (``cosim.run.master.BatchResult``; T ticks, n states, L_e nodes of
estimator e, float64): per estimator x (B, T, L, n), P (B, T, L, n, n), ``diverged`` (B, T, L) bool,
``scalars`` (T, L) and, with a Gramian window, the kept diagnostics F and J (B, T, L, n, n) each; the truth
(B, T, n) and the drawn noise (B, T, n_w + sum of sensor outputs). Reducing an estimator to its records
(``cosim.campaign.reductions``) needs temporaries of a few times its x and P (errors, projected
covariances, the Gramian), one estimator at a time. Each open MCAP log buffers its chunks (about
``LOG_BYTES_PER_RUN``); the log hand-off keeps two Python numbers per tick. A worker process costs
``PROCESS_BYTES`` on top (interpreter, numpy, fmpy, the assembled scenario).

``cosim.campaign.engines.run_campaign`` compares ``workers`` x the batch estimate (+ the records a campaign
without an output folder keeps in memory) with ``BUDGET_FRACTION`` of the memory available now
(``available_memory``) and picks the batch size, or refuses with ``CampaignMemoryError``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.errors import CosimError

F64 = 8
#: bytes an open MCAP log holds (its open chunk of 1 MiB, two queued for compression, the compressor)
LOG_BYTES_PER_RUN = 6 << 20
#: bytes of Python objects the log hand-off keeps per tick (tick times in ns and s)
LOG_BYTES_PER_TICK = 96
#: bytes of one worker process before its first batch (measured RSS is about 150 MB; rounded up)
PROCESS_BYTES = 256 << 20
#: bytes of a batch's Python objects besides its arrays (node blocks, link state, per-tick messages);
#: measured 2-3 MB on the built-in scenarios, rounded up
BATCH_FIXED_BYTES = 8 << 20
#: reduction temporaries, in units of one estimator's x and P (errors and their projection; P copies for
#: the projected eigenvalues and the NEES), plus with a Gramian window in units of P (F, J copies, the
#: collective information, the windowed Gramian)
REDUCE_X, REDUCE_P, REDUCE_GRAMIAN_P = 3, 5, 6
#: share of the available memory a campaign may plan to use
BUDGET_FRACTION = 0.8
#: default runs per batch (at most)
DEFAULT_BATCH = 50


class CampaignMemoryError(CosimError):
    """A campaign that would not fit in memory (the message says what it needs, what there is, and what to
    change)."""


def human_bytes(nbytes: float) -> str:
    """``nbytes`` as MiB, GiB or TiB (binary units), for messages."""
    if nbytes >= 1 << 40:
        return f"{nbytes / (1 << 40):.1f} TiB"
    if nbytes >= 1 << 30:
        return f"{nbytes / (1 << 30):.1f} GiB"
    return f"{nbytes / (1 << 20):.0f} MiB"


def estimator_nodes(scenario: Scenario) -> dict[str, int]:
    """Estimator name -> number of node blocks it runs (1 for a centralized kind, else the graph's nodes)."""
    from dcukf.blocks.estimators.registry import ESTIMATORS

    out = {}
    for e in scenario.estimators:
        central = e.kind in ESTIMATORS and ESTIMATORS.get(e.kind).centralized
        out[e.name] = 1 if central else len(scenario.nodes)
    return out


@dataclass(frozen=True)
class BatchMemory:
    """Bytes one batch of ``batch`` runs allocates, by part: ``results`` (every estimator's arrays),
    ``truth`` (true states and drawn noise), ``reduction`` (the largest estimator's temporaries), ``logs``
    (open MCAP logs and the per-tick hand-off), ``setup`` (the batch's other Python objects), ``process``
    (the worker itself), ``delays`` (the in-flight and message-history buffers of delayed links)."""

    batch: int
    results: int
    truth: int
    reduction: int
    logs: int
    setup: int
    process: int
    delays: int = 0

    @property
    def total(self) -> int:
        return self.results + self.truth + self.reduction + self.logs + self.setup + self.process + self.delays

    def describe(self) -> str:
        """The parts in words, largest first."""
        parts = {
            "estimator results (x, P per tick and node)": self.results,
            "truth and noise": self.truth,
            "metric reduction": self.reduction,
            "logs": self.logs,
            "blocks and messages": self.setup,
            "process": self.process,
            "message delay buffers": self.delays,
        }
        return ", ".join(f"{k} {human_bytes(v)}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]))


def batch_memory(
    scenario: Scenario, batch: int, *, log_level: str | None = None, gramian_window: int | None = None
) -> BatchMemory:
    """The bytes one lockstep batch of ``batch`` runs of ``scenario`` allocates in its process (see the
    module docstring for what is counted)."""
    B, T, n = int(batch), scenario.grid.ticks, scenario.n
    level = log_level or scenario.log
    results = reduction = 0
    for L in estimator_nodes(scenario).values():
        x, P = B * T * L * n * F64, B * T * L * n * n * F64
        kept = 2 * P if gramian_window else 0
        results += x + P + B * T * L + T * L * F64 + kept
        reduction = max(reduction, REDUCE_X * x + REDUCE_P * P + (REDUCE_GRAMIAN_P * P if gramian_window else 0))
    outputs = sum(s.p for s in scenario.sensors)
    truth = B * T * (n + len(scenario.plant.noise) + outputs) * F64 + B * n * F64
    logs = T * LOG_BYTES_PER_TICK + (B * LOG_BYTES_PER_RUN if level != "none" else 0)
    return BatchMemory(
        batch=B,
        results=results,
        truth=truth,
        reduction=reduction,
        logs=logs,
        setup=BATCH_FIXED_BYTES,
        process=PROCESS_BYTES,
        delays=delay_bytes(scenario, B),
    )


def delay_bytes(scenario: Scenario, batch: int) -> int:
    """Bytes of a batch's delayed-link buffers (``cosim.run.delayed``, ``cosim.core.links``): per directed link
    and run, the arrival and in-flight counts of the last ``max_delay`` + 1 ticks (int64 each), and per
    estimator node the message history it keeps, min(horizon, max_delay) + 1 ticks of (x, P) per run."""
    from dcukf.cosim.core.links import link_model

    net = scenario.network
    try:
        D = int(getattr(link_model(net.links, net.link_values), "max_delay", 0) or 0)
    except Exception:  # a bad link model is reported by the scenario checks, not here
        return 0
    if D <= 0:
        return 0
    B, n, links = int(batch), scenario.n, 2 * len(net.graph.edges)
    total = 2 * (D + 1) * links * B * 8
    for e, L in zip(scenario.estimators, estimator_nodes(scenario).values()):
        horizon = e.options.get("horizon", 5)
        depth = min(int(horizon) if isinstance(horizon, int) else 5, D) + 1
        total += depth * L * B * (n + n * n) * F64
    return total


def record_bytes(scenario: Scenario, *, gramian_window: int | None = None) -> int:
    """Bytes of one run's record (per estimator: the (T,) RMSE, eigenvalue and NEES series, (T, L) scalars,
    (L,) Gramian floor), what a campaign without an output folder keeps in memory per run."""
    T = scenario.grid.ticks
    total = 0
    for L in estimator_nodes(scenario).values():
        total += (3 * T + T * L + (L if gramian_window else 0) + 4) * F64 + 512
    return total + 1024


def available_memory() -> int:
    """Bytes of memory available to this process now: ``MemAvailable`` of /proc/meminfo (else free pages
    from ``os.sysconf``), capped by a cgroup memory limit minus its usage where one is set."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 1 << 62  # unknown: do not refuse on a guess
    for limit_file, usage_file in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes"),
    ):
        try:
            limit_text = Path(limit_file).read_text().strip()
            if limit_text == "max":
                continue
            limit, usage = int(limit_text), int(Path(usage_file).read_text().strip())
        except (OSError, ValueError):
            continue
        if limit < (1 << 60):
            avail = min(avail, max(0, limit - usage))
    return int(avail)


@dataclass(frozen=True)
class Plan:
    """The batch size and worker count a campaign runs with, and the estimate behind them."""

    batch: int
    workers: int
    per_batch: BatchMemory
    main: int
    budget: int

    @property
    def total(self) -> int:
        """Bytes the campaign plans to hold at once: ``workers`` batches and the main process's share."""
        return self.workers * self.per_batch.total + self.main


def plan_memory(
    scenario: Scenario,
    todo: int,
    *,
    workers: int,
    workers_given: bool,
    batch: int | None,
    log_level: str | None = None,
    gramian_window: int | None = None,
    keep_records: bool = False,
    available: int | None = None,
) -> Plan:
    """Choose the batch size (``batch`` when given, else the ``todo`` runs split evenly over the workers,
    at most ``DEFAULT_BATCH``, made smaller until the batches fit) so that ``workers`` batches at once fit
    in ``BUDGET_FRACTION`` of ``available`` bytes (default: ``available_memory()``). Fewer workers are used
    when ``workers`` was not given and even one-run batches do not fit. ``keep_records``: the records stay
    in this process (no output folder), ``todo`` x ``record_bytes`` more.

    Raises ``CampaignMemoryError`` naming the need, the memory available and what to change."""
    avail = available_memory() if available is None else int(available)
    budget = int(avail * BUDGET_FRACTION)
    main = todo * record_bytes(scenario, gramian_window=gramian_window) if keep_records else 0
    kw = dict(log_level=log_level, gramian_window=gramian_window)
    one = batch_memory(scenario, 1, **kw)
    per_run = batch_memory(scenario, 2, **kw).total - one.total  # the estimate is affine in B
    fixed = one.total - per_run
    what = (
        f"scenario '{scenario.name}' ({scenario.grid.ticks:,} ticks, {len(scenario.estimators)} "
        f"estimators, n = {scenario.n})"
    )
    avail_text = f"{human_bytes(budget)} usable ({BUDGET_FRACTION:.0%} of the {human_bytes(avail)} available)"

    def fits(k: int, b: int) -> bool:
        return k * (fixed + b * per_run) + main <= budget

    if not fits(1, 1):
        extra = f" plus {human_bytes(main)} of records kept in memory (give an output folder)" if main else ""
        raise CampaignMemoryError(
            f"{what}: one run needs about {human_bytes(one.total)} ({one.describe()}){extra}, more than the "
            f"{avail_text}; shorten the duration, select fewer estimators or lower the log level"
        )
    k = workers
    if not workers_given:
        while k > 1 and not fits(k, 1):
            k -= 1
    if batch is not None:
        batch = max(1, min(int(batch), todo))  # a batch holds at most the runs there are
        if not fits(k, batch):
            most = max(0, (budget - main) // k - fixed) // per_run
            need = batch_memory(scenario, batch, **kw)
            hint = (
                f"at most {most} runs per batch fit with {k} worker{'s' if k > 1 else ''}"
                if most >= 1
                else "not even one run per batch fits with this many workers; use fewer workers"
            )
            raise CampaignMemoryError(
                f"{what}: a batch of {batch} runs needs about {human_bytes(need.total)} per worker ({need.describe()}), "
                f"x {k} worker{'s' if k > 1 else ''} more than the {avail_text}; {hint}"
            )
        size = batch
    else:
        size = max(1, min(DEFAULT_BATCH, math.ceil(max(todo, 1) / k)))
        while size > 1 and not fits(k, size):
            size = max(1, min(size - 1, int(((budget - main) // k - fixed) // per_run)))
        if not fits(k, size):
            raise CampaignMemoryError(
                f"{what}: one run needs about {human_bytes(one.total)} per worker ({one.describe()}), x {k} workers more "
                f"than the {avail_text}; use fewer workers, shorten the duration or select fewer estimators"
            )
    return Plan(batch=size, workers=k, per_batch=batch_memory(scenario, size, **kw), main=main, budget=budget)

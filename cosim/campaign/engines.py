"""Monte Carlo campaigns: split R runs into lockstep batches and run them in this process, on K local worker
processes (``processes``), or on a Dask cluster (``cluster``); reduce every run to its record (errors,
divergence, communication) in the worker, keep one record file per finished run (so an interrupted campaign
can ``resume``: ``folder``) and fold the records into the summary as they arrive (``summary``).

Nothing of size R is built: the runs are taken from a generator batch by batch, and with an output folder the
main process keeps the run indices and the summary's fold states, not the records (``records.RecordList``
reads them back). Before anything runs, ``run_campaign`` checks the plant FMU (``preflight``), the estimator
options and the memory the batches need (``memory``).

Run k is the same whatever the batch size, worker count or engine: its randomness comes from
``SeedSequence(seed, spawn_key=(k, source))`` (see ``cosim.master``).
"""

from __future__ import annotations

import gc
import os
import time
import warnings
from array import array
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dcukf.cosim.campaign import folder as campaign_folder
from dcukf.cosim.campaign.batch_stop import TickStop
from dcukf.cosim.campaign.diskspace import (
    DiskFullError,
    check_log_space,
    disk_full_error,
    is_disk_full,
    tidy_unfinished_logs,
)
from dcukf.cosim.campaign.interrupts import ctrl_c_deferred
from dcukf.cosim.campaign.signals import end_batch
from dcukf.cosim.campaign.memory import plan_memory
from dcukf.cosim.campaign.outcomes import Outcomes
from dcukf.cosim.campaign.preflight import check_plant_fmu
from dcukf.cosim.campaign.processes import run_on_processes, sequence_batches
from dcukf.cosim.campaign.records import RecordList, RunRecord, record_path
from dcukf.cosim.campaign.reductions import reduce_batch
from dcukf.cosim.campaign.summary import SummaryAccumulator
from dcukf.cosim.run.threads import blas_limited
from dcukf.cosim.errors import CosimError, ScenarioWarning
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.run.resolve import load_scenario, parse_scenario


def batch_records(
    scenario: Scenario, result, gramian_window: int | None, ticked: Mapping | None = None
) -> list[RunRecord]:
    """Per-run records of a ``BatchResult`` (in the worker: only reductions travel back), holding every
    registered run metric (``cosim.campaign.reductions``); ``ticked``: the per-tick metrics of the estimators
    whose states the store did not keep (``TickMetrics.ticked``)."""
    values = reduce_batch(scenario, result, gramian_window, ticked)
    records = []
    for b, k in enumerate(result.runs):
        rec = RunRecord(
            run=k,
            seed=scenario.seed,
            scenario_hash=scenario.hash,
            data={},
            nodes=dict(result.nodes),
            plant_failed=bool(result.plant_failed[b]),
            events=list(result.events.get(k, [])),
            wall={n: w / len(result.runs) for n, w in result.wall.items()},
        )
        rec.data = {name: {m: v[b] for m, v in per.items()} for name, per in values.items()}
        records.append(rec)
    return records


@dataclass(frozen=True)
class ScenarioSource:
    """What a worker needs to rebuild the campaign's scenario exactly (a ``Scenario`` itself does not pickle):
    its TOML ``text``, the ``path`` that anchors its relative paths (None: the working directory) and the
    ``overrides`` applied on top (``Scenario.overrides``)."""

    text: str
    path: str | None
    overrides: dict

    @classmethod
    def of(cls, scenario: Scenario) -> "ScenarioSource":
        path = None if scenario.path is None else str(Path(scenario.path).resolve())  # any worker's cwd
        return cls(text=scenario.text, path=path, overrides=dict(scenario.overrides))

    def load(self) -> Scenario:
        """The scenario rebuilt; its warnings were shown when the campaign loaded it, so none here."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ScenarioWarning)
            sc = parse_scenario(self.text, self.path)
            return sc.with_overrides(**self.overrides) if self.overrides else sc


@blas_limited  # one BLAS thread per batch process by default, in every engine (cosim/run/threads.py)
def run_batch_task(
    source: ScenarioSource,
    runs: Sequence[int],
    log_dir: str | None,
    log_level: str,
    gramian_window: int | None = None,
    progress: Callable[[int], None] | None = None,
    observers: Callable | None = None,
) -> list[RunRecord]:
    """One task: a lockstep batch of ``runs`` of the scenario (re-built in the worker from ``source``).
    Writes the MCAP logs and returns the run records. ``observers(setup, runs)``: more observers of the batch."""
    from dcukf.cosim.campaign.tick_metrics import TickMetrics, stateless_estimators
    from dcukf.cosim.run.master import run_batch

    scenario = source.load()
    setup = _setup_for(scenario, source.overrides)
    stateless = stateless_estimators(scenario)  # their per-tick metrics are computed as the run goes
    ticked = TickMetrics(scenario, runs, setup.ticks, stateless)
    try:  # from here to the end of the tick loop a stop signal stops the batch at a tick (batch_stop)
        more = list(observers(setup, list(runs))) if observers is not None else []
        result = run_batch(
            setup,
            runs,
            log_dir=Path(log_dir) if log_dir else None,
            log_level=log_level,
            keep=("F", "J") if gramian_window else (),
            progress=None if progress is None else (lambda k: progress(k * len(runs))),
            observers=[TickStop(), ticked, *more],
            states=[e.name for e in setup.estimators if e.name not in stateless],
        )
    finally:
        end_batch()
    return batch_records(scenario, result, gramian_window, ticked.ticked)


_setup_cache: dict[str, object] = {}


def _setup_for(scenario: Scenario, overrides: dict):
    """The process's ``RunSetup`` of this scenario and overrides, assembled once (FMU instances reused)."""
    from dcukf.cosim.run.assembly import assemble, sha256_file

    # the same text in two folders may name two different FMU files or model modules (relative paths), and the
    # file at one path may be replaced by another build between two campaigns (so its content is in the key)
    fmu = scenario.plant.fmu
    content = sha256_file(fmu) if fmu is not None and Path(fmu).is_file() else None
    key = repr((scenario.hash, sorted(overrides.items()), fmu, content, scenario.model.base_dir))
    if key not in _setup_cache:
        _setup_cache[key] = assemble(scenario)
    return _setup_cache[key]


def _campaign_scenario(scenario: Scenario | str | Path, overrides: dict) -> tuple[Scenario, ScenarioSource]:
    """The campaign's scenario rebuilt from its source exactly as every worker will rebuild it, and that source.
    A ``Scenario`` object must resolve its FMU and python model to the same files here as when it was loaded."""
    if not isinstance(scenario, (Scenario, str, os.PathLike)):
        raise CosimError(
            f"run_campaign needs a Scenario, a built-in scenario name or a path to a .toml file; got "
            f"{type(scenario).__name__}"
        )
    given = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if overrides:
        given = given.with_overrides(**overrides)
    source = ScenarioSource.of(given)
    rebuilt = source.load() if isinstance(scenario, Scenario) else given
    if (rebuilt.plant.fmu, rebuilt.model.base_dir) != (given.plant.fmu, given.model.base_dir):
        raise CosimError(
            f"scenario '{given.name}' was loaded in another working directory: rebuilt here, its "
            f"plant FMU / model folder are {rebuilt.plant.fmu} / {rebuilt.model.base_dir} instead of "
            f"{given.plant.fmu} / {given.model.base_dir}; load it from a file by absolute path, or "
            "run from the folder it was loaded in"
        )
    return rebuilt, source


@dataclass
class CampaignResult:
    """Records of every finished run (``records``, in run order; read from the output folder one at a time
    when there is one), failures of the runs that did not finish (``failed``: run index -> reason), runs that
    were rerun because a worker process died (``retried``: run index -> why), the wall time (``wall``, s),
    the output folder (``out``), the folder of the MCAP logs (``log_dir``, None when nothing was logged),
    ``interrupted`` (Ctrl-C stopped the campaign: the records are those finished by then), ``runs``, the
    number of runs the campaign was asked for (None: the scenario's), ``stopped`` why the campaign stopped
    early otherwise (a full disk; None: it did not) and ``unfinished_logs_removed`` the runs whose logs could
    not be finished and were removed then (``diskspace.tidy_unfinished_logs``)."""

    scenario: Scenario
    records: Sequence[RunRecord]
    failed: dict[int, str]
    wall: float
    out: Path | None
    log_dir: Path | None = None
    retried: dict[int, str] = field(default_factory=dict)
    interrupted: bool = False
    runs: int | None = None
    stopped: str | None = None
    unfinished_logs_removed: list[int] = field(default_factory=list)
    _facts: SummaryAccumulator | None = field(default=None, repr=False)
    _summary: dict[str, dict] | None = field(default=None, repr=False)

    def _run_indices(self) -> list[int]:
        return self.records.runs if isinstance(self.records, RecordList) else [r.run for r in self.records]

    def _accumulated(self) -> SummaryAccumulator:
        if self._facts is None:
            acc = SummaryAccumulator(self.scenario)
            for r in self.records:
                acc.add([r])
            self._facts = acc
        return self._facts

    @property
    def logs(self) -> dict[int, Path]:
        """Run index -> MCAP log of every finished run that has one (``<log_dir>/run<k:04d>.mcap``)."""
        if self.log_dir is None:
            return {}
        paths = {k: self.log_dir / f"run{k:04d}.mcap" for k in self._run_indices()}
        return {k: p for k, p in paths.items() if p.is_file()}

    @property
    def plant_failed(self) -> list[int]:
        """Finished runs whose plant FMU failed (their records end where it failed)."""
        return sorted(self._accumulated().plant_failed)

    @property
    def events(self) -> dict[int, list[str]]:
        """Run index -> the event texts of every finished run that has some."""
        return dict(sorted(self._accumulated().events.items()))

    def record(self, run: int) -> RunRecord:
        """The record of run ``run``; KeyError naming the finished runs otherwise."""
        if isinstance(self.records, RecordList):
            return self.records.record(run)
        for r in self.records:
            if r.run == run:
                return r
        raise KeyError(f"run {run} has no record; finished runs: {self._run_indices()}")

    def summary(self) -> dict[str, dict]:
        """Per estimator: its kind and every registered summary metric (``cosim.campaign.reductions``:
        steady-state network-average RMSE over converged runs, divergent-run count, runs, scalars per node
        per tick, filter wall time in s summed over runs)."""
        if self._summary is None:
            self._summary = self._accumulated().finish(self.records)
        return self._summary


class CampaignDiskFull(DiskFullError):
    """The disk of the output folder filled up: the campaign stopped, its finished runs kept, the logs it could
    not finish removed. ``result`` holds the runs finished until then (``stopped`` says why)."""

    def __init__(self, message: str, result: CampaignResult):
        super().__init__(message)
        self.result = result


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a campaign: queued batches were cancelled, running ones stopped (their logs marked
    interrupted), every worker joined. ``result`` holds the runs finished until then (``interrupted``)."""

    def __init__(self, result: CampaignResult):
        super().__init__(f"campaign '{result.scenario.name}' interrupted after {len(result.records)} runs")
        self.result = result


def _positive(value: int | None, what: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
        raise CosimError(f"{what} must be an integer >= 1 (or None for the default), got {value!r}")


def run_campaign(
    scenario: Scenario | str | Path,
    *,
    overrides: dict | None = None,
    out: Path | str | None = None,
    workers: int | None = 1,
    dask: str | None = None,
    batch: int | None = None,
    log_level: str | None = None,
    resume: bool = False,
    force: bool = False,
    gramian_window: int | None = None,
    progress: Callable[[int], None] | None = None,
    observers: Callable | None = None,
    on_runs: Callable[[list[int], int, int], None] | None = None,
) -> CampaignResult:
    """Run every run of ``scenario`` (a ``Scenario``, a built-in scenario name or a path to a TOML file) and
    return the records.

    ``overrides`` are ``Scenario.with_overrides`` keywords (``runs``, ``seed``, ``estimators``, ``duration`` [s],
    ``log``). ``workers`` 1 runs in this process; K > 1 uses K local processes (None: one per core); ``dask``
    an address (or ``local``) sends each batch to a Dask scheduler. ``batch`` runs per lockstep batch
    (default: the runs split evenly over the workers, at most 50 a batch, fewer when that would not fit in
    memory: ``cosim.campaign.memory``). ``out`` receives ``logs/run*.mcap`` and ``records/run*.npz``; a
    folder that already holds runs needs ``resume`` (keep the runs made with the same settings, refuse
    others: ``cosim.campaign.folder``) or ``force`` (delete them first). Without ``out`` the records stay in
    memory. ``progress`` is called with the number of run-ticks done (per tick in this process, per run
    elsewhere); ``on_runs(runs, done, total)`` after every batch that finished, with its runs and the runs
    of the campaign done now (resumed ones included) of ``total`` (``cosim.campaign.progress``). ``observers(setup, runs)`` returns more observers of each batch
    (``cosim.run.observers.Observer``, e.g. the live view); they need the batches in this process, so they
    require ``workers=1`` and no ``dask``.

    Before anything runs (and before ``out`` is made): the estimator options are built once, the plant FMU
    is instantiated once, the memory the batches need is compared with what the machine has. Ctrl-C raises
    ``CampaignInterrupted`` (a KeyboardInterrupt) carrying the partial result.
    """
    from dcukf.cosim.run.assembly import check_options

    if observers is not None and (dask is not None or (workers or os.cpu_count() or 1) > 1):
        raise CosimError(
            "observers of the tick loop (e.g. the live view) need the campaign in this process: "
            "use workers=1 and no dask"
        )
    _positive(workers, "workers")
    _positive(batch, "batch")
    if gramian_window is not None:
        _positive(gramian_window, "gramian_window")
    scenario, source = _campaign_scenario(scenario, dict(overrides or {}))
    check_plant_fmu(scenario)
    setup = _setup_for(scenario, source.overrides)
    check_options(setup)  # bad estimator options stop everything before any run
    level = log_level or scenario.log
    key = campaign_folder.campaign_key(
        scenario, log_level=level, gramian_window=gramian_window, fmu_sha256=setup.fmu_sha256
    )
    out = Path(out) if out is not None else None
    k_workers = 2 if dask == "local" else (workers or os.cpu_count() or 1)

    def plan(todo: int):
        return plan_memory(
            scenario,
            todo,
            workers=k_workers,
            workers_given=workers is not None or dask is not None,
            batch=batch,
            log_level=level,
            gramian_window=gramian_window,
            keep_records=out is None,
            available=None if dask in (None, "local") else 1 << 62,
        )

    plan(scenario.runs)  # refuse what cannot fit before the output folder is touched
    if dask not in (None, "local"):
        from dcukf.cosim.campaign.cluster import check_reachable

        check_reachable(dask)
    if out is not None:
        campaign_folder.prepare(out, key, resume=resume, force=force)
    t0 = time.perf_counter()
    acc = SummaryAccumulator(scenario)
    finished = array("q")
    memory: dict[int, RunRecord] | None = None if out is not None else {}
    is_done = np.zeros(scenario.runs, dtype=bool)
    if out is not None and resume:
        for rec in campaign_folder.finished(out, key, scenario.runs):
            acc.add([rec])
            finished.append(rec.run)
            is_done[rec.run] = True
    todo_count = scenario.runs - len(finished)
    chosen = plan(todo_count)
    if out is not None:
        check_log_space(scenario, todo_count, level, out)
    log_dir = out / "logs" if (out is not None and level != "none") else None

    def accept(recs: list[RunRecord], ticks_reported: bool = False) -> None:
        # Ctrl-C waits for the end: a record saved is a record counted (and none is left half written)
        with ctrl_c_deferred():
            for r in recs:
                r.key = key
                if out is not None:
                    r.save(record_path(out, r.run))
                else:
                    memory[r.run] = r
                finished.append(r.run)
            acc.add(recs)
        if progress is not None and not ticks_reported:
            progress(scenario.grid.ticks * len(recs))
        if on_runs is not None and recs:
            on_runs([r.run for r in recs], len(finished), scenario.runs)

    outcomes = Outcomes(accept)
    todo: Iterator[int] = (k for k in range(scenario.runs) if not is_done[k])
    batches = sequence_batches(todo, chosen.batch)

    def args_of(b: list[int]) -> tuple:
        return (source, b, None if log_dir is None else str(log_dir), level, gramian_window)

    interrupted = False
    full = False
    try:
        if dask is not None:
            from dcukf.cosim.campaign.cluster import run_on_dask

            run_on_dask(dask, run_batch_task, batches, args_of, outcomes, chosen.per_batch.total)
        elif chosen.workers == 1 or todo_count <= chosen.batch:
            for b in batches:
                try:
                    accept(run_batch_task(*args_of(b), progress=progress, observers=observers), ticks_reported=True)
                except (KeyboardInterrupt, CosimError):
                    raise
                except Exception as exc:
                    if is_disk_full(exc):
                        raise
                    outcomes.fail(b, f"{type(exc).__name__}: {exc}")
        else:
            run_on_processes(
                run_batch_task, batches, args_of, outcomes, min(chosen.workers, -(-todo_count // chosen.batch))
            )
    except KeyboardInterrupt:
        interrupted = True
    except Exception as exc:
        if out is None or not is_disk_full(exc):
            raise
        full = True  # not the exception: its traceback holds the batch's open log files (their space)
    records = RecordList(finished, folder=out) if out is not None else RecordList(finished, memory=memory)
    result = CampaignResult(
        scenario=scenario,
        records=records,
        failed=outcomes.failed,
        wall=time.perf_counter() - t0,
        out=out,
        log_dir=log_dir,
        retried=outcomes.retried,
        interrupted=interrupted,
        runs=scenario.runs,
        _facts=acc,
    )
    result._summary = acc.finish(records)
    if interrupted:
        raise CampaignInterrupted(result)
    if full:
        gc.collect()  # the failed batch's log files are closed, so that removing them frees their space
        error = disk_full_error(out)  # the free space when it filled up
        result.unfinished_logs_removed = tidy_unfinished_logs(out, set(result._run_indices()))
        removed = result.unfinished_logs_removed
        error = DiskFullError(
            f"{error} while the campaign ran: {len(records)} of {scenario.runs} runs finished and "
            f"are kept"
            + (f", the unfinished logs of runs {removed} were removed" if removed else "")
            + "; free space and rerun with --resume to finish"
        )
        result.stopped = str(error)
        raise CampaignDiskFull(str(error), result) from None
    return result

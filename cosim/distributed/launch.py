"""``dcukf run --engine helics`` on one machine: a broker (unless the scenario or the caller names one), K
filter federates in their own processes (``dcukf helics federate ... --nodes``), and the plant federate in
this process, which writes the logs. Every wait is bounded by the engine timeout; a filter process that
exits early stops the run with an error naming it, the logs finalized; the processes started here are
stopped on the way out.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from dcukf.cosim.campaign.engines import CampaignInterrupted, CampaignResult, RunRecord, batch_records
from dcukf.cosim.campaign.interrupts import ctrl_c_deferred
from dcukf.cosim.campaign.records import record_path
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.distributed.plan import federate_name, split_nodes
from dcukf.cosim.distributed.plant import FederationStats
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.resolve import load_scenario

#: the overrides a federate process is started with, as ``dcukf helics federate`` options
OVERRIDE_FLAGS = {
    "runs": "--runs",
    "seed": "--seed",
    "duration": "--duration",
    "estimators": "--estimators",
    "log": "--log",
}


@dataclass
class HelicsRun:
    """A finished HELICS run: the campaign result (records, logs), the federation's statistics and the plant
    federate's ``timing`` [s]: ``startup`` (until every federate had joined), ``wait`` (HELICS grants),
    ``plant``, ``logging``, ``messaging`` (assembling the reports), ``total``."""

    campaign: CampaignResult
    stats: FederationStats
    timing: dict[str, float]


def override_args(overrides: Mapping[str, object]) -> list[str]:
    """``Scenario.with_overrides`` keywords as command-line options of ``dcukf helics federate``."""
    args: list[str] = []
    for key, value in overrides.items():
        if value is None:
            continue
        if key not in OVERRIDE_FLAGS:
            raise CosimError(f"override '{key}' cannot be passed to a federate; valid: {', '.join(OVERRIDE_FLAGS)}")
        text = ",".join(value) if isinstance(value, (list, tuple)) else str(value)
        args += [OVERRIDE_FLAGS[key], text]
    return args


def scenario_ref(scenario: str | Path) -> str:
    """How a child process finds the scenario: a built-in name as is, a file by absolute path."""
    p = Path(scenario)
    return str(p.resolve()) if p.suffix == ".toml" or p.exists() else str(scenario)


class _Children:
    """The filter federate processes started here, their output files, and the check that none died. Their
    temporary files (FMU extractions) go to one scratch folder, removed by ``stop``: a federate that is
    terminated or killed leaves none behind."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.procs: dict[str, tuple[subprocess.Popen, Path, tuple[int, ...]]] = {}
        self.scratch = tempfile.mkdtemp(prefix="dcukf-federates-")

    def start(self, name: str, nodes: tuple[int, ...], cmd: list[str]) -> None:
        out = self.folder / f"{name}.log"
        env = {**os.environ, "TMPDIR": self.scratch}
        with open(out, "wb") as fh:
            # in a session of its own: the terminal's Ctrl-C / SIGHUP and a `timeout` or `kill` of our process
            # group reach only this process, which stops the federation (``stop``)
            proc = subprocess.Popen(
                cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True
            )
        self.procs[name] = (proc, out, nodes)

    def last_line(self, name: str) -> str:
        _, out, _ = self.procs[name]
        try:
            lines = [ln for ln in out.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        errors = [ln for ln in lines if ln.startswith("dcukf: error:")]
        return (errors or lines or [""])[-1]

    def check(self) -> None:
        """CosimError naming the first filter federate whose process exited with an error."""
        for name, (proc, out, nodes) in self.procs.items():
            rc = proc.poll()
            if rc is not None and rc != 0:
                why = self.last_line(name)
                raise CosimError(
                    f"filter federate '{name}' (nodes {', '.join(map(str, nodes))}) exited with code "
                    f"{rc}{': ' + why if why else ''} (its output: {out})"
                )

    def wait(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for name, (proc, _, _) in self.procs.items():
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass

    def stop(self) -> None:
        """Terminate (then kill) every process started here that is still running."""
        for proc, _, _ in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc, _, _ in self.procs.values():
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        shutil.rmtree(self.scratch, ignore_errors=True)


def run_helics(
    scenario: str | Path,
    *,
    overrides: Mapping[str, object] | None = None,
    out: Path | str | None = None,
    federates: int | None = None,
    broker: str | None = None,
    timeout: float | None = None,
    progress: Callable[[int], None] | None = None,
    python: str = sys.executable,
    extra_args: Sequence[str] = (),
) -> HelicsRun:
    """Run every run of ``scenario`` (a built-in name or a TOML path) as one lockstep batch on HELICS.

    ``federates``: filter federates (node groups; default ``[engine] federates``, else one per node);
    ``broker``: join this broker instead of starting one on 127.0.0.1 (default ``[engine] broker``);
    ``timeout`` [s]: the longest wait for any HELICS step (default ``[engine] timeout``). ``out`` receives
    ``logs/run*.mcap``, ``records/run*.npz`` and ``helics/<federate>.log`` (each filter process's output).
    """
    from dcukf.cosim.distributed import hx
    from dcukf.cosim.distributed.plant import run_plant_federate
    from dcukf.cosim.run.assembly import assemble, check_options

    overrides = {k: v for k, v in dict(overrides or {}).items() if v is not None}
    sc: Scenario = load_scenario(scenario)
    if overrides:
        sc = sc.with_overrides(**overrides)
    if sc.network.switching:
        raise CosimError(
            f"scenario '{sc.name}': the HELICS engine runs static graphs only; network.topology / "
            f"network.membership (a time-varying graph) need the in-process engine (dcukf run)"
        )
    eng = sc.engine
    timeout = float(timeout if timeout is not None else eng.timeout)
    groups = split_nodes(
        sc.nodes,
        federates if federates is not None else eng.federates,
        "--federates" if federates is not None else f"{sc.path or sc.name}: engine.federates",
    )
    setup = assemble(sc)
    check_options(setup)
    if getattr(setup.network.model.model, "max_delay", 0):
        setup.close()
        raise CosimError(
            f"network.links.model = '{sc.network.links}' delays messages, which the HELICS engine does "
            f"not model (its filters hold messages by HELICS time instead); run it with the "
            f"in-process or processes engine"
        )
    t_start = time.perf_counter()
    out = Path(out) if out is not None else None
    tmp = None
    if out is not None:
        (out / "records").mkdir(parents=True, exist_ok=True)
        folder = out / "helics"
    else:
        tmp = tempfile.TemporaryDirectory(prefix="dcukf-helics-")
        folder = Path(tmp.name)
    folder.mkdir(parents=True, exist_ok=True)
    log_dir = out / "logs" if (out is not None and sc.log != "none") else None
    address = broker or eng.broker
    own_broker = None
    children = _Children(folder)
    try:  # Ctrl-C, SIGTERM, SIGHUP: every process stopped, the logs finalized as interrupted
        try:
            if address is None:
                own_broker = hx.Broker(len(groups) + 1, "127.0.0.1", hx.free_port(), timeout)
                address = own_broker.address
            ref = scenario_ref(scenario)
            for group in groups:
                cmd = [
                    python,
                    "-m",
                    "dcukf.commands.cli",
                    "helics",
                    "federate",
                    ref,
                    "--nodes",
                    ",".join(map(str, group)),
                    "--broker",
                    address,
                    "--timeout",
                    f"{timeout:g}",
                    *override_args(overrides),
                    *extra_args,
                ]
                children.start(federate_name(group), group, cmd)
            try:
                batch, stats = run_plant_federate(
                    setup,
                    range(sc.runs),
                    address,
                    timeout=timeout,
                    log_dir=log_dir,
                    progress=progress,
                    check=children.check,
                )
            except CosimError as exc:
                time.sleep(0.2)  # a filter process that died: its own exit is the better reason
                try:
                    children.check()
                except CosimError as child:
                    if str(child) not in str(exc):
                        raise CosimError(f"{child} (the plant federate then stopped: {exc})") from exc
                raise
            children.wait(timeout)
            children.check()
        finally:
            with ctrl_c_deferred():  # a second Ctrl-C must not leave a process running
                children.stop()
                if own_broker is not None:
                    own_broker.wait(min(timeout, 5.0))
                    own_broker.close()
                if tmp is not None:
                    tmp.cleanup()
                setup.close()
    except KeyboardInterrupt:
        camp = CampaignResult(
            scenario=sc,
            records=[],
            failed={},
            wall=time.perf_counter() - t_start,
            out=out,
            log_dir=log_dir,
            interrupted=True,
            runs=sc.runs,
        )
        raise CampaignInterrupted(camp) from None
    records = batch_records(sc, batch, None)
    if out is not None:
        save_records(out, records)
    camp = CampaignResult(
        scenario=sc,
        records=sorted(records, key=lambda r: r.run),
        failed={},
        wall=time.perf_counter() - t_start,
        out=out,
        log_dir=log_dir,
    )
    return HelicsRun(campaign=camp, stats=stats, timing=dict(batch.timing))


def save_records(out: Path, records: Sequence[RunRecord]) -> None:
    """Write each run's record to ``out/records`` (``--resume`` of the embedded engines reads them)."""
    (out / "records").mkdir(parents=True, exist_ok=True)
    for r in records:
        r.save(record_path(out, r.run))

"""``dcukf helics broker`` and ``dcukf helics federate``: start the parts of a HELICS federation by hand
(on one machine or several), and the campaign step of ``dcukf run --engine helics``."""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from pathlib import Path

from dcukf.cosim.errors import CosimError


def run_helics_campaign(
    scenario: str,
    *,
    overrides: Mapping[str, object],
    out: Path,
    federates: int | None,
    broker: str | None,
    timeout: float | None,
    progress: Callable[[int], None] | None,
):
    """``dcukf run --engine helics``: the whole federation from this process; returns the ``CampaignResult``."""
    from dcukf.cosim.distributed.launch import run_helics

    return run_helics(
        scenario, overrides=overrides, out=out, federates=federates, broker=broker, timeout=timeout, progress=progress
    ).campaign


def broker_command(*, federates: int, address: str, timeout: float) -> int:
    """Run a broker for ``federates`` federates (the filter federates + 1 for the plant) until they leave."""
    from dcukf.cosim.distributed import hx

    host, port = hx.parse_address(address)
    broker = hx.Broker(federates, host, port, timeout)
    print(
        f"HELICS broker for {federates} federates at {broker.address}; waiting for them to finish (Ctrl-C stops it)",
        flush=True,
    )
    try:
        while not broker.wait(1.0):
            pass
    finally:
        broker.close()
        hx.close_library()
    print("the federation has finished", flush=True)
    return 0


def federate_command(
    scenario: str,
    *,
    nodes: str | None,
    plant: bool,
    broker: str | None,
    timeout: float | None,
    overrides: Mapping[str, object],
    out: str | None,
) -> int:
    """One federate of a federation started by hand: the filter federate of ``nodes`` (``1,2``), or with
    ``plant`` the plant federate, which writes the logs, the records and ``summary.json`` to ``out``."""
    from dcukf.cosim.distributed import hx
    from dcukf.cosim.distributed.plan import parse_nodes
    from dcukf.cosim.run.assembly import assemble, check_options
    from dcukf.cosim.run.resolve import load_scenario

    if plant == (nodes is not None):
        raise CosimError("dcukf helics federate: give either --nodes (a filter federate) or --plant")
    sc = load_scenario(scenario)
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if overrides:
        sc = sc.with_overrides(**overrides)
    address = broker or sc.engine.broker or hx.address("127.0.0.1", hx.DEFAULT_PORT)
    wait = float(timeout if timeout is not None else sc.engine.timeout)
    setup = assemble(sc)
    try:
        if not plant:
            from dcukf.cosim.distributed.nodes import run_filter_federate

            group = parse_nodes(nodes or "", sc.nodes)
            run_filter_federate(setup, group, address, timeout=wait)
            return 0
        check_options(setup)
        return _plant(setup, address, wait, Path(out) if out else Path("runs") / sc.name)
    finally:
        setup.close()
        hx.close_library()


def _plant(setup, address: str, timeout: float, out: Path) -> int:
    import time

    from dcukf.commands.run import format_summary, write_summary
    from dcukf.cosim.campaign.engines import CampaignResult, batch_records
    from dcukf.cosim.distributed.launch import save_records
    from dcukf.cosim.distributed.plant import run_plant_federate

    sc = setup.scenario
    t0 = time.perf_counter()
    log_dir = out / "logs" if sc.log != "none" else None
    out.mkdir(parents=True, exist_ok=True)
    batch, stats = run_plant_federate(setup, range(sc.runs), address, timeout=timeout, log_dir=log_dir)
    records = batch_records(sc, batch, None)
    save_records(out, records)
    result = CampaignResult(
        scenario=sc, records=records, failed={}, wall=time.perf_counter() - t0, out=out, log_dir=log_dir
    )
    write_summary(result, out / "summary.json")
    print(format_summary(result))
    print(
        f"\n{len(records)} runs on HELICS ({len(stats.federates)} filter federates) in {result.wall:.1f} s; logs "
        f"in {log_dir}, summary in {out / 'summary.json'}",
        file=sys.stdout,
    )
    return 1 if any(r.plant_failed for r in records) else 0

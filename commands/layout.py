"""``dcukf layout SCENARIO_OR_LOG``: the Foxglove layout (``logs.layout``) of a scenario's runs or of a run log,
as JSON on standard output or in a file; ``dcukf run`` writes it beside the logs (``write_layout``)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from dcukf.cosim.config.schema import Scenario
from dcukf.logs.layout import LayoutSource, foxglove_layout, source_from_log


def source_from_scenario(sc: Scenario) -> LayoutSource:
    """The layout source of a resolved scenario: its state names, every estimator with its nodes (a
    centralized estimator has the single node 0), diagnostics unless the log level leaves them out, the states'
    units from its truth FMU, and an SSP plant's connections."""
    from dcukf.blocks.estimators.registry import estimator_kind
    from dcukf.cosim.run.assembly import scenario_units

    nodes = {e.name: ((0,) if estimator_kind(e.kind).centralized else tuple(sc.nodes)) for e in sc.estimators}
    with_diag = str(sc.log).split("/")[0] == "full"
    connections: tuple[tuple[str, str], ...] = ()
    if sc.plant.ssp is not None:  # an SSP system: its connections are logged on /plant/connections
        from dcukf.plants.ssp import read_system

        connections = tuple((c.label, c.unit) for c in read_system(sc.plant.ssp).connections)
    return LayoutSource(
        name=sc.name,
        states=tuple(sc.plant.state),
        estimators=nodes,
        diagnostics=frozenset(nodes) if with_diag else frozenset(),
        network=frozenset(nodes),
        units=scenario_units(sc),
        connections=connections,
    )


def layout_json(target: str | os.PathLike[str]) -> str:
    """The layout of ``target``: an ``.mcap`` run log, or a scenario (built-in name or TOML path)."""
    path = Path(target)
    if path.suffix.lower() == ".mcap":
        src = source_from_log(path)
    else:
        from dcukf.cosim.run.resolve import load_scenario

        src = source_from_scenario(load_scenario(str(target)))
    return json.dumps(foxglove_layout(src), indent=1, ensure_ascii=False) + "\n"


def write_layout(sc: Scenario, path: Path) -> Path:
    """Write the layout of scenario ``sc`` to ``path``; returns it."""
    path.write_text(
        json.dumps(foxglove_layout(source_from_scenario(sc)), indent=1, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    return path


def layout_command(target: str, out: str | None = None) -> int:
    """Print (or write to ``out``) the layout of ``target``."""
    text = layout_json(target)
    if out is None or out == "-":
        sys.stdout.write(text)
    else:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text, encoding="utf-8")
        print(f"wrote {out}: import it in Foxglove with Layouts → Import from file", file=sys.stderr)
    return 0

"""Checks a campaign makes while loading, before any output folder is made or any run starts."""

from __future__ import annotations

from pathlib import Path

from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.errors import ScenarioError
from dcukf.plants.errors import PlantError


def check_plant_fmu(scenario: Scenario) -> None:
    """Instantiate the scenario's own plant FMU (``plant.fmu``) once for Co-Simulation, then free it: a
    wrong instantiation token, a missing binary or interface fails here as a ScenarioError naming
    ``plant.fmu`` instead of in every run. A built-in plant needs no check."""
    if scenario.plant.fmu is None:
        return
    from dcukf.plants.fmi import open_fmu

    path = Path(scenario.plant.fmu)
    try:
        with open_fmu(path) as fmu:
            fmu.instantiate("cs", "dcukf-preflight").close()
    except PlantError as exc:
        raise ScenarioError(
            f"the plant FMU {path} cannot be instantiated for Co-Simulation: {exc}",
            file=scenario.path or "<scenario>",
            key="plant.fmu",
        ) from None

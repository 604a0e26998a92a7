"""Look up built-in plants by name: ``wac``, ``three_inertia`` and one ``power_grid_<case>`` per power-grid case
(``power_grid_14``, ``power_grid_39``, ``power_grid_npcc``: the state count depends on the case)."""

from __future__ import annotations


from dcukf.errors import unknown
from dcukf.plants.errors import PlantError
from dcukf.plants.spec import PlantSpec


def builtin_plants() -> dict[str, PlantSpec]:
    """All built-in plants by name."""
    from dcukf.plants.power_grid.twin import specs as power_grid_specs
    from dcukf.plants.three_inertia.twin import SPEC as THREE_INERTIA
    from dcukf.plants.wac.twin import SPEC as WAC

    return {WAC.name: WAC, THREE_INERTIA.name: THREE_INERTIA, **power_grid_specs()}


def get_plant(name: str) -> PlantSpec:
    """The built-in plant ``name``; a clear error lists the valid names otherwise."""
    plants = builtin_plants()
    if name not in plants:
        raise PlantError(unknown(name, sorted(plants), "built-in plant"))
    return plants[name]

"""Process-model kind ``twin``: the built-in plant's numpy twin (continuous f, m RK4 sub-steps per base period)."""

from __future__ import annotations

from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.models.registry import ModelInputs, ProcessModelKind, need, register_process_model
from dcukf.declare import ParamError


@register_process_model("twin")
class TwinKind(ProcessModelKind):
    """The built-in plant's numpy twin (continuous f, m RK4 sub-steps per base period)."""

    def check(self, values, ctx):
        if ctx.plant is None:
            raise ParamError(
                "'twin' needs a built-in plant (its numpy twin); for an FMU file use 'fmu', 'linear' or 'python'",
                "kind",
            )
        return values

    def build(self, inputs: ModelInputs) -> ProcessModel:
        from dcukf.blocks.models.twin import TwinModel

        need("twin", "a built-in plant (its PlantSpec)", inputs.plant is not None)
        return TwinModel.from_plant(
            inputs.plant,
            inputs.dt,
            inputs.Q,
            m=inputs.substeps,
            params=inputs.parameters,
            comminution=inputs.comminution,
        )

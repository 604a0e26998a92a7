"""Process-model kind ``fmu``: the plant FMU's Model Exchange interface integrated by RK4 (needs fmpy); for an
SSP-system plant, the composed system of its components' Model Exchange FMUs (``blocks.models.system``)."""

from __future__ import annotations

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.models.registry import ContextError, ModelInputs, ProcessModelKind, register_process_model
from dcukf.declare import ParamError


@register_process_model("fmu")
class FMUKind(ProcessModelKind):
    """The FMU's Model Exchange interface integrated by RK4 (needs fmpy)."""

    def check(self, values, ctx):
        if not ctx.model_exchange:
            raise ParamError(
                f"'fmu' needs the Model Exchange interface of {ctx.label}, which has only "
                f"Co-Simulation; use 'linear' or 'python'",
                "kind",
            )
        if ctx.event_indicators:
            raise ParamError(
                f"{ctx.label} has {ctx.event_indicators} event indicator(s): its dynamics switch at "
                f"state events (e.g. a bounce), which the 'fmu' process model does not detect or "
                f"handle, so the filter would propagate wrong dynamics; use a 'python' or 'linear' "
                f"model",
                "kind",
            )
        if ctx.plant is None:
            valid = ", ".join(ctx.continuous_states) or "(none)"
            for i, nm in enumerate(ctx.state_names):
                if nm not in ctx.continuous_states:
                    raise ContextError(
                        f"{ctx.label}: '{nm}' is not a continuous state (the 'fmu' model propagates "
                        f"the FMU's continuous states); valid here: {valid}",
                        f"plant.state[{i}]",
                    )
            missing = [s for s in ctx.continuous_states if s not in ctx.state_names]
            if missing:
                raise ContextError(
                    f"the 'fmu' model propagates every continuous state of {ctx.label}; plant.state "
                    f"lacks {missing} (continuous states: {list(ctx.continuous_states)})",
                    "plant.state",
                )
        return values

    def build(self, inputs: ModelInputs) -> ProcessModel:
        from dcukf.blocks.models.fmu import FMUModel

        if inputs.fmu is None:
            raise BlockError("process model 'fmu' needs the FMU file")
        if str(inputs.fmu).lower().endswith((".ssp", ".ssd")):  # an SSP system: the composed model
            from dcukf.blocks.models.system import SystemModel

            return SystemModel(
                inputs.fmu,
                inputs.dt,
                inputs.Q,
                m=inputs.substeps,
                states=inputs.state_names,
                inputs=inputs.input_names,
                params=dict(inputs.parameters),
                comminution=inputs.comminution,
            )
        if inputs.plant is not None:  # a built-in plant: only the parameters its model declares
            params = {k: v for k, v in inputs.parameters.items() if k in inputs.plant.default_params()}
        else:  # an FMU file: its parameter values, the plant's, then the model's own
            params = dict(inputs.parameters)
        return FMUModel(
            inputs.fmu,
            inputs.dt,
            inputs.Q,
            m=inputs.substeps,
            states=inputs.state_names,
            inputs=inputs.input_names,
            params=params,
            comminution=inputs.comminution,
        )

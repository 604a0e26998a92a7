"""Process-model kind ``python``: a vector field f(x, u, w, params) from a python module, integrated by RK4."""

from __future__ import annotations

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.models.registry import ModelInputs, ProcessModelKind, register_process_model
from dcukf.declare import REQUIRED, Param, ParamError


@register_process_model("python")
class PythonKind(ProcessModelKind):
    """A python vector field f(x, u, w, params) (noise-free, w = None) integrated by RK4."""

    params = (
        Param(
            "f",
            "string",
            REQUIRED,
            "the vector field f(x (..., n), u, w, params) -> dx/dt, as "
            "'package.module:function' (found beside the scenario first)",
        ),
        Param(
            "h",
            "string",
            None,
            "the outputs h(x (..., n), params) -> {output: (...,)}, as 'package.module:function'",
            derived="the plant's (twin or Model Exchange FMU)",
        ),
    )

    def check(self, values, ctx):
        if values["h"] is None and ctx.plant is None and not ctx.model_exchange:
            raise ParamError(
                f"a python model needs h (model.h = 'module:function') because {ctx.label} has no "
                f"Model Exchange interface to evaluate its outputs at sigma points"
            )
        if ctx.entry_point is not None:  # importable now, so a typo fails at load time
            for k in ("f", "h"):
                if values[k] is not None:
                    ctx.entry_point(values[k], k)
        return values

    def build(self, inputs: ModelInputs) -> ProcessModel:
        from dcukf.blocks.models.twin import TwinModel

        f, params = inputs.f, dict(inputs.parameters)
        if f is None:
            raise BlockError("process model 'python' needs the vector field f")
        return TwinModel(
            lambda x, u: f(x, u, None, params),
            len(inputs.state_names),
            inputs.dt,
            inputs.Q,
            m=inputs.substeps,
            n_u=len(inputs.input_names),
            state_names=inputs.state_names,
            name=inputs.name or "python",
            comminution=inputs.comminution,
        )

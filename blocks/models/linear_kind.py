"""Process-model kind ``linear``: x' = A x + B u (+ G w), discretized exactly (ZOH), or a given one-period map."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from dcukf.blocks.models.base import ProcessModel
from dcukf.blocks.models.registry import (
    ContextError,
    ModelInputs,
    ProcessModelKind,
    matrix_shape,
    need,
    plant_functions,
    register_process_model,
)
from dcukf.declare import Param, ParamError
from dcukf.errors import unknown

_FROM_PLANT = "the built-in plant's (its twin's matrices)"


@register_process_model("linear")
class LinearKind(ProcessModelKind):
    """A linear model: continuous A, B discretized exactly (ZOH), or the one-period map if discrete."""

    params = (
        Param("A", "matrix", None, "(n, n) continuous dynamics (the one-period map if discrete)", derived=_FROM_PLANT),
        Param("B", "matrix", None, "(n, n_u) how the known inputs enter (with A)", derived=_FROM_PLANT),
        Param(
            "C", "table", None, "output = [row of n numbers]: each measured output as C x (with A)", derived=_FROM_PLANT
        ),
        Param(
            "G",
            "matrix",
            None,
            "(n, n_w) how the noise inputs enter dx/dt, for a derived Q (with A)",
            derived="noise input i on the derivative of state i",
        ),
        Param("discrete", "boolean", False, "A is the one-period map x_{k+1} = A x_k (needs A and model.Q)"),
    )

    def check(self, values, ctx):
        """The matrices checked against the state, inputs, noise inputs and measured outputs; without A, the
        built-in plant's A, B, C. The result also holds ``from_plant`` (whether they came from the plant),
        which :meth:`noise` reads."""
        n = ctx.n
        A, B, C, G = (values[k] for k in ("A", "B", "C", "G"))
        if A is None:
            for k in ("B", "C", "G"):
                if values[k] is not None:
                    raise ParamError(
                        f"'{k}' is given without A; give A, B, C together, or none to take the "
                        f"built-in plant's matrices",
                        k,
                    )
            if ctx.plant is None:
                raise ParamError(
                    f"no matrices given (A, C) and {ctx.label} is not a built-in plant; give A and C, "
                    f"or use another model kind",
                    "kind",
                )
            if values["discrete"]:
                raise ParamError("discrete = true needs A given explicitly", "discrete")
            if "matrices" not in plant_functions(ctx.plant):
                raise ParamError(
                    f"no matrices given (A, C) and {ctx.label} has no linear model; give A and C, or "
                    f"use another model kind",
                    "kind",
                )
            A, B, Cm = (np.asarray(m, dtype=np.float64) for m in plant_functions(ctx.plant)["matrices"](ctx.parameters))
            C = {nm: Cm[i] for i, nm in enumerate(ctx.plant.channel_names)}
            return {**values, "A": A, "B": B if B.size else None, "C": C, "from_plant": True}
        matrix_shape(A, (n, n), "A")
        if B is not None:
            matrix_shape(B, (n, None), "B")
            if B.shape[1] != len(ctx.input_names):
                raise ParamError(
                    f"B has {B.shape[1]} columns; it maps the {len(ctx.input_names)} known inputs "
                    f"{list(ctx.input_names)}",
                    "B",
                )
        if C is None:
            raise ParamError(
                "missing required key 'C': a table output = [row of n numbers] giving each measured output as C x"
            )
        C = {self._output(k, ctx): self._row(r, n, f"C.{k}") for k, r in C.items()}
        for key, o in ctx.sensor_outputs:
            if o not in C:
                raise ContextError(f"the linear model has no row for output '{o}' (model.C gives {sorted(C)})", key)
        if G is not None:
            matrix_shape(G, (n, len(ctx.noise_names)), "G")
        if values["discrete"] and ctx.substeps > 1 and ctx.comminution == "per_substep":
            raise ParamError(
                f"substeps = {ctx.substeps} with comminution = 'per_substep' needs a continuous A (a "
                f"discrete one-period map has no sub-step); use substeps = 1 or comminution = "
                f"'per_period'",
                "comminution",
            )
        return {**values, "C": C, "from_plant": False}

    @staticmethod
    def _output(name: str, ctx) -> str:
        if name not in ctx.outputs:
            raise ParamError(unknown(name, ctx.outputs, "output"), f"C.{name}")
        return name

    @staticmethod
    def _row(row: object, n: int, key: str) -> np.ndarray:
        try:
            r = np.asarray(row, dtype=np.float64)
        except (TypeError, ValueError):
            raise ParamError(f"expected {n} numbers (the state dimension), got {row!r}", key) from None
        if r.shape != (n,) or not np.all(np.isfinite(r)):
            raise ParamError(f"expected {n} finite numbers (the state dimension), got {row!r}", key)
        return r

    def noise(self, values: Mapping, ctx, dt, sigma, G):
        if values.get("from_plant"):
            return None  # the generic rules: the built-in plant's exact discretization
        n = ctx.n
        if values["discrete"]:
            raise ParamError(
                f"cannot derive Q for this model ({len(sigma)} noise inputs, {n} states, discrete map); give model.Q"
            )
        G = values["G"] if values["G"] is not None else G
        if G is None:
            raise ParamError(
                f"cannot derive Q: {len(sigma)} noise inputs for {n} states; give model.G (n x n_w, "
                f"how the noise inputs enter dx/dt) or model.Q"
            )
        from dcukf.blocks.models.linear import noise_covariance

        return noise_covariance(
            values["A"], dt, sigma, B_w=G
        ), "derived: Gamma G diag(sigma_w^2) G^T Gamma^T (exact ZOH)"

    def build(self, inputs: ModelInputs) -> ProcessModel:
        from dcukf.blocks.models.linear import LinearModel

        v = inputs.values
        need("linear", "the matrix A", v.get("A") is not None)
        if v.get("discrete"):
            return LinearModel(
                v["A"],
                inputs.Q,
                inputs.dt,
                B_d=v.get("B"),
                state_names=inputs.state_names,
                m=inputs.substeps,
                comminution=inputs.comminution,
            )
        return LinearModel.from_continuous(
            v["A"],
            inputs.dt,
            Q=inputs.Q,
            B=v.get("B"),
            state_names=inputs.state_names,
            m=inputs.substeps,
            comminution=inputs.comminution,
        )

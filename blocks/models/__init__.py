"""Process models behind one interface (:class:`ProcessModel`): ``propagate(X (..., n), u) -> (..., n)`` over
one base period, ``n``, ``n_u``, ``dt``, ``m``, ``Q`` (n, n) per period, ``linearize(x) -> (..., n, n)``.

Variants: :class:`TwinModel` (continuous numpy f + RK4), :class:`LinearModel` (A_d, exact ZOH) and
:class:`FMUModel` (any Model Exchange FMU; imported lazily because it needs fmpy). The kinds a scenario names
are registered in :mod:`blocks.models.registry` (one file each: ``twin_kind``, ``linear_kind``, ``fmu_kind``,
``python_kind``, with their declared keys): ``build_process_model(kind, ModelInputs(...))``.
"""

from dcukf.blocks.models import twin_kind, linear_kind, fmu_kind, python_kind  # noqa: F401, I001  (registers the kinds, in this order)
from dcukf.blocks.models.base import ProcessModel, rk4
from dcukf.blocks.models.linear import LinearModel, noise_covariance, zoh
from dcukf.blocks.models.registry import (
    PROCESS_MODELS,
    ContextError,
    ModelContext,
    ModelInputs,
    ProcessModelKind,
    build_process_model,
    check_model_values,
    process_model_kind,
    process_model_kinds,
    register_process_model,
    unregister_process_model,
)
from dcukf.blocks.models.twin import TwinModel


def __getattr__(name):
    if name == "FMUModel":
        from dcukf.blocks.models.fmu import FMUModel

        return FMUModel
    raise AttributeError(name)


__all__ = [
    "ProcessModel",
    "rk4",
    "LinearModel",
    "TwinModel",
    "FMUModel",
    "zoh",
    "noise_covariance",
    "PROCESS_MODELS",
    "ContextError",
    "ModelContext",
    "ModelInputs",
    "ProcessModelKind",
    "build_process_model",
    "check_model_values",
    "process_model_kind",
    "process_model_kinds",
    "register_process_model",
    "unregister_process_model",
]

"""The process-model registry: kind -> a :class:`ProcessModelKind` with declared parameters.

A scenario's ``[model]`` table names a ``kind`` and gives the keys every kind shares (``substeps``,
``comminution``, ``Q``, ``parameters``: checked by the scenario parser) plus the kind's own keys, which the
kind declares as ``params`` (``dcukf.declare.Param``). ``cosim.run.resolve`` validates those against the
declaration (:func:`check_model_values`: types, ranges, unknown keys, then the kind's :meth:`check` against
the plant, in a neutral :class:`ModelContext`), and ``cosim.run.assembly`` builds the model with
:func:`build_process_model` from neutral :class:`ModelInputs`.

Built-in kinds, one file each: ``twin`` (:mod:`.twin_kind`), ``linear`` (:mod:`.linear_kind`), ``fmu``
(:mod:`.fmu_kind`), ``python`` (:mod:`.python_kind`). A new kind is one file: a subclass of
:class:`ProcessModelKind` decorated with :func:`register_process_model`; ``dcukf estimators`` lists it.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.models.base import ProcessModel
from dcukf.declare import Param, ParamError, Registry, check_params
from dcukf.errors import unknown

#: the keys of ``[model]`` every kind shares (validated by the scenario parser, not declared per kind)
SHARED_KEYS = ("kind", "substeps", "comminution", "Q", "parameters")


@dataclass(frozen=True, eq=False)
class ModelInputs:
    """Everything a process model may be built from; each kind reads what it needs.

    ``dt`` base period [s]; ``Q`` (n, n) process noise per base period; ``substeps`` m RK4 sub-steps;
    ``parameters`` the model's parameter values; ``state_names`` (n,) and ``input_names`` (n_u,) the state
    and known-input variables; ``plant`` the built-in ``PlantSpec`` (None for an FMU file); ``values`` the
    kind's own declared keys, validated (e.g. ``A`` (n, n) and ``B`` (n, n_u) of a linear model); ``f`` a
    python vector field f(x (..., n), u, w, params) -> dx/dt (the entry point ``values['f']``, imported);
    ``fmu`` the FMU file of the plant; ``name`` a label; ``comminution`` how the prediction uses the
    sub-steps (``"per_substep"`` or ``"per_period"``, :mod:`blocks.models.comminution`).
    """

    dt: float
    Q: np.ndarray
    substeps: int = 1
    parameters: Mapping[str, float] = field(default_factory=dict)
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    plant: Any = None
    values: Mapping[str, Any] = field(default_factory=dict)
    f: Callable | None = None
    fmu: Path | None = None
    name: str = ""
    comminution: str = "per_substep"


@dataclass(frozen=True, eq=False)
class ModelContext:
    """What a kind may check its values against (filled by ``cosim.run.resolve`` from the scenario).

    ``n`` state dimension; ``state_names`` (n,), ``input_names`` (n_u,) known inputs, ``noise_names``
    (n_w,) process-noise inputs; ``outputs`` the plant's outputs; ``sensor_outputs`` (key, output) of every
    measured output (key: where the scenario names it); ``plant`` the built-in ``PlantSpec`` or None;
    ``label`` the plant in messages; ``model_exchange`` whether the FMU has that interface;
    ``event_indicators`` its count; ``continuous_states`` the FMU's continuous states; ``parameters`` the
    model's parameter values; ``substeps`` and ``comminution`` the shared keys; ``entry_point(ref, key)``
    imports a ``module:function`` named at the model key ``key``.
    """

    n: int
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    noise_names: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    sensor_outputs: tuple[tuple[str, str], ...] = ()
    plant: Any = None
    label: str = "the plant"
    model_exchange: bool = False
    event_indicators: int = 0
    continuous_states: tuple[str, ...] = ()
    parameters: Mapping[str, float] = field(default_factory=dict)
    substeps: int = 1
    comminution: str = "per_substep"
    entry_point: Callable[[str, str], Callable] | None = None


class ContextError(ParamError):
    """A model check that fails on the plant or the sensors rather than on a model key: ``key`` is the full
    scenario key path (``plant.state[1]``, ``sensors[0].outputs[2]``)."""


class ProcessModelKind(ABC):
    """One process-model kind: its declared keys (``params``), checks and builder.

    Subclasses set ``params`` and implement :meth:`build`; :func:`register_process_model` gives them their
    ``kind`` and their one-line ``summary`` (the docstring's first line)."""

    kind: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()

    def check(self, values: dict[str, Any], ctx: ModelContext) -> dict[str, Any]:
        """The validated ``values`` (every declared key, defaults filled) checked against the plant in
        ``ctx``, possibly completed (e.g. matrices taken from the plant); raises ``ParamError`` with the key
        (``None`` or ``'kind'``: the kind itself does not fit) or ``ContextError`` with a full key path."""
        return values

    def noise(
        self, values: Mapping[str, Any], ctx: ModelContext, dt: float, sigma: np.ndarray, G: np.ndarray | None
    ) -> tuple[np.ndarray, str] | None:
        """Q (n, n) per base period derived from the noise stds ``sigma`` (n_w,) entering dx/dt through
        ``G`` (n, n_w) or None, and how; None: the kind has no rule of its own (the generic ones apply)."""
        return None

    @abstractmethod
    def build(self, inputs: ModelInputs) -> ProcessModel:
        """The process model over one base period."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


PROCESS_MODELS: Registry[ProcessModelKind] = Registry("process model kind")


def register_process_model(kind: str, *, replace: bool = False):
    """Class decorator registering a :class:`ProcessModelKind` subclass as process-model ``kind``."""

    def deco(cls: type[ProcessModelKind]) -> type[ProcessModelKind]:
        if not (isinstance(cls, type) and issubclass(cls, ProcessModelKind)):
            raise BlockError(f"process model kind '{kind}': {cls!r} is not a ProcessModelKind subclass")
        cls.kind = kind
        cls.summary = cls.summary or (cls.__doc__ or "").strip().split("\n")[0].strip()
        try:
            PROCESS_MODELS.add(kind, cls(), replace=replace, same=lambda a, b: type(a) is type(b))
        except ValueError as exc:
            raise BlockError(str(exc)) from None
        return cls

    return deco


def unregister_process_model(kind: str) -> None:
    """Remove ``kind`` (tests, plugins being reloaded)."""
    try:
        PROCESS_MODELS.remove(kind)
    except ParamError as exc:
        raise BlockError(str(exc)) from None


def process_model_kinds() -> tuple[str, ...]:
    return PROCESS_MODELS.kinds()


def process_model_kind(kind: str) -> ProcessModelKind:
    """The registered kind; ``BlockError`` naming the valid kinds otherwise."""
    try:
        return PROCESS_MODELS.get(kind)
    except ParamError as exc:
        raise BlockError(str(exc)) from None


def check_model_values(kind: str, given: Mapping[str, Any], ctx: ModelContext) -> dict[str, Any]:
    """The kind's own keys of a ``[model]`` table (``given``: the keys other than ``SHARED_KEYS``) checked
    against its declaration and the plant. Raises ``ParamError`` (key: the offending key, with a
    ``[i]`` / ``.name`` suffix where it is inside one; ``'kind'``: the kind does not fit the plant)."""
    entry = PROCESS_MODELS.get(kind)
    names = [p.name for p in entry.params]
    for k in given:
        if k not in names:
            owners = [o for o in PROCESS_MODELS.owners_of(k) if o != kind]
            where = (
                (f"; '{k}' belongs to a {' or '.join(owners)} model (model.kind = '{owners[0]}'), not '{kind}'")
                if owners
                else ""
            )
            raise ParamError(unknown(k, [*SHARED_KEYS, *names], f"'{kind}' model key") + where, str(k))
    return entry.check(check_params(entry.params, given, f"'{kind}' model key"), ctx)


def build_process_model(kind: str, inputs: ModelInputs) -> ProcessModel:
    """The process model of ``kind`` built from ``inputs``; ``BlockError`` for an unknown kind."""
    return process_model_kind(kind).build(inputs)


def plant_functions(spec: Any) -> dict[str, Callable]:
    """The optional linear functions of a built-in plant's twin (``matrices(params) -> (A, B, C)``,
    ``discretize(dt, sigma, params)``), from the module of its vector field (one module may serve several
    plants, e.g. the power-grid cases)."""
    mod = importlib.import_module(spec.f.__module__)
    return {k: getattr(mod, k) for k in ("matrices", "discretize") if hasattr(mod, k)}


def need(kind: str, what: str, ok: bool) -> None:
    """``BlockError`` "process model '<kind>' needs <what>" unless ``ok`` (a builder's precondition)."""
    if not ok:
        raise BlockError(f"process model '{kind}' needs {what}")


def matrix_shape(arr: np.ndarray, shape: tuple[int | None, int | None], key: str) -> np.ndarray:
    """``arr`` (a validated matrix) checked to have ``shape`` (None: any); ``ParamError`` at ``key`` (or
    ``key[0]`` for the columns) saying what was expected."""
    r, c = shape
    if r is not None and arr.shape[0] != r:
        raise ParamError(f"expected {r} rows, got {arr.shape[0]}", key)
    if c is not None and arr.shape[1] != c:
        raise ParamError(f"expected {c} columns, got {arr.shape[1]}", f"{key}[0]")
    return arr

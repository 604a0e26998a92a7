"""The estimator registry: kind -> node-block class with its declared options and capabilities.

Each estimator module registers its class with :func:`register_estimator`::

    @register_estimator("wac_ukf", params=(Param("rounds", "integer", 5, "consensus rounds L", lo=1),))
    class WACNode(FilterNode):
        '''Local UKF followed by ``rounds`` consensus rounds on (x, P).'''

The class docstring's first line is the kind's one-line doc. Every kind has the options ``rule`` and
``diagnostics``; a kind that fuses with combination weights (``fuses``, the default) also has ``weights``,
``stale`` and ``horizon`` (what it does with a delayed message, ``docs/scenarios.md`` "Message delays");
and one whose group declares a fusion type (``fusion``: "state" or "information") also ``fusion_weights``
(a rule of ``blocks.fusion`` applying to that type) and ``fusion_params`` (the rule's parameters);
its own ``params`` are passed to the class constructor as keyword arguments, validated. Capabilities:
``needs_own_sensor`` (every node needs a sensor of its own: the scenario validator checks it),
``centralized`` (a single block, node 0, holding every sensor, starting from the default estimate key 0),
``network_sensors`` (the constructor also receives every sensor model of the network).

The optional capabilities of the kind's node group (``blocks.estimators.protocol``) are flags of the entry
too, read by the master instead of probing the group: ``supports_weights`` (combination weights recomputed
per tick on a time-varying graph), ``supports_restart`` (a joining node restarts from its prior),
``supports_delays`` (late messages kept and fused by the stale policy). By default a kind with a group of its
own (``group_class``) has all three and a kind written node by node none; registration checks that the group
class has the methods of each capability it claims (a group class that is not a ``NodeGroup`` declares
what it lacks as False).

``build_estimator`` (``blocks.estimators``), the scenario validator (``cosim.run.resolve``), ``dcukf
estimators`` and the options table of ``docs/scenarios.md`` all read these declarations. A kind defined
outside dcukf registers the same way (and ``unregister_estimator`` removes it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators.protocol import CAPABILITIES, NodeGroupProtocol
from dcukf.blocks.fusion import FUSION_TYPES, check_rule, rules_for
from dcukf.blocks.sigma import RULES, SigmaRule
from dcukf.declare import Param, ParamError, Registry, check_params

RULE = Param(
    "rule",
    "string",
    "scaled",
    "sigma-point rule: 'scaled' (2n+1 points, n + kappa = 3) or 'equal' (2n points)",
    choices=tuple(RULES),
    objects=(SigmaRule,),
    objects_doc="a blocks.sigma.SigmaRule",
)
DIAGNOSTICS = Param(
    "diagnostics",
    "boolean",
    True,
    "compute F, H, Sigma_f, Sigma, J every step (logged and used by the Gramian metrics)",
)
WEIGHTS = Param(
    "weights",
    ("string", "matrix", "table"),
    None,
    "combination weights: 'metropolis', 'uniform', 'config' (the network's), a matrix C[j][l] = "
    "c_jl in node order, or a table l -> {j: c_jl}",
    choices=("metropolis", "uniform", "config"),
    derived="the network's weights",
)
STALE_POLICIES = ("propagate", "naive")
STALE = Param(
    "stale",
    "string",
    "propagate",
    "what a node does with a message that arrives d > 0 ticks late "
    "(delayed links): 'propagate' predicts it d steps with the receiver's process model and Q first, "
    "'naive' fuses it as received",
    choices=STALE_POLICIES,
)
HORIZON = Param(
    "horizon", "integer", 5, "messages older than this many ticks are dropped (delayed links)", lo=0, hi=100_000
)  # the longest link delay (cosim.core.delays.MAX_DELAY_TICKS; blocks do not import cosim)
KERNEL = Param(
    "kernel",
    "string",
    None,
    "node-group implementation: 'compiled' (numba kernels, "
    "blocks.estimators.compiled), 'numpy' (the reference) or 'auto' (compiled where the kind, model, "
    "sensors and fusion rule allow it, else numpy)",
    choices=("auto", "numpy", "compiled"),
    derived="$DCUKF_KERNEL, else 'auto'",
)
COMMON = (RULE, DIAGNOSTICS, KERNEL)
EXCHANGE = (WEIGHTS, STALE, HORIZON)  # the options of every kind that fuses (exchanges messages)

FUSION_NAMES = ("fusion_weights", "fusion_params")


def fusion_params(fusion: str) -> tuple[Param, Param]:
    """The options ``fusion_weights`` and ``fusion_params`` of a kind fusing ``fusion`` ("state" /
    "information"); the choices are the registered rules that apply to it (``blocks.fusion``)."""
    rules = rules_for(fusion)
    what = "states (convex combination of the estimates)" if fusion == "state" else "information pairs"
    return (
        Param(
            "fusion_weights",
            "string",
            "fixed",
            f"fusion-weight rule (blocks.fusion) of a kind fusing {what}; "
            "'fixed' = the combination weights (see the fusion rules table)",
            choices=rules,
        ),
        Param(
            "fusion_params",
            "table",
            None,
            "parameters of the fusion-weight rule, e.g. { window = 5 } for "
            "'innovation' (validated against the rule's declarations)",
            derived="the rule's defaults",
        ),
    )


@dataclass(frozen=True)
class EstimatorKind:
    """One registered estimator kind. ``params``: every option, common ones first; ``own``: the ones passed
    to ``cls`` as keyword arguments."""

    kind: str
    cls: type
    summary: str
    own: tuple[Param, ...]
    fuses: bool = True
    needs_own_sensor: bool = False
    centralized: bool = False
    network_sensors: bool = False
    fusion: str | None = None
    supports_weights: bool = False
    supports_restart: bool = False
    supports_delays: bool = False

    @property
    def vectorized(self) -> bool:
        """Whether the kind declares a node group of its own (``cls.group_class``); else its node blocks run
        behind ``BlocksGroup``."""
        return has_own_group(self.cls)

    @property
    def params(self) -> tuple[Param, ...]:
        return (
            *COMMON,
            *(EXCHANGE if self.fuses else ()),
            *(fusion_params(self.fusion) if self.fusion else ()),
            *self.own,
        )

    def fusion_rules(self) -> tuple[str, ...]:
        """The fusion-weight rules this kind accepts (none when it does not fuse by a declared type)."""
        return rules_for(self.fusion)

    def check_fusion(self, given: Mapping[str, Any] | None) -> None:
        """Check ``fusion_weights`` / ``fusion_params`` in ``given`` for this kind: a registered rule that applies
        to this kind's fusion type, with valid parameters. Raises ``ParamError`` (key = the option name)."""
        given = given or {}
        if self.fusion is None or not any(k in given for k in FUSION_NAMES):
            return
        check_rule(given.get("fusion_weights", "fixed"), given.get("fusion_params"), self.fusion)

    def capabilities(self) -> list[str]:
        """The capabilities in words (for listings)."""
        out = []
        if self.centralized:
            out.append("centralized: a single block (node 0) holding every sensor, from the default estimate")
        if self.needs_own_sensor:
            out.append("needs a sensor at every node")
        if self.network_sensors:
            out.append("knows every sensor model of the network")
        if self.fusion:
            out.append(
                f"fuses {'information pairs' if self.fusion == 'information' else 'states'}: fusion_weights "
                f"= {' | '.join(self.fusion_rules())}"
            )
        flags = {
            "supports_weights": self.supports_weights,
            "supports_restart": self.supports_restart,
            "supports_delays": self.supports_delays,
        }
        out.append("node group: " + ", ".join(f"{k} = {'yes' if v else 'no'}" for k, v in flags.items()))
        return out

    def options(self, given: Mapping[str, Any] | None) -> dict[str, Any]:
        """Every option of this kind, validated, defaults filled in. Raises ``ParamError`` (key = the option
        name, None for a missing required one)."""
        self.check_fusion(given)
        return check_params(self.params, given, f"{self.kind} option")


ESTIMATORS: Registry[EstimatorKind] = Registry("estimator kind")


def has_own_group(cls: type) -> bool:
    """Whether the node-block class ``cls`` declares its own node group (``group_class`` in its own body)."""
    return "group_class" in vars(cls)


def _capability(kind: str, name: str, given: bool | None, cls: type) -> bool:
    """The capability flag ``name`` of kind ``kind`` (``given``; None: whether it has a group of its own),
    checked against what its group class implements."""
    flag = has_own_group(cls) if given is None else bool(given)
    if not flag:
        return False
    if not has_own_group(cls):
        raise BlockError(
            f"estimator '{kind}': {name} = True needs a node group of its own (group_class); a kind "
            f"written node by node runs behind BlocksGroup, which has no such capability"
        )
    proto = CAPABILITIES[name]
    missing = [
        m
        for m in vars(proto)
        if not m.startswith("_")
        and m not in vars(NodeGroupProtocol)
        and callable(vars(proto)[m])
        and not callable(getattr(cls.group_class, m, None))
    ]
    if missing:
        raise BlockError(
            f"estimator '{kind}': its group class {cls.group_class.__name__} has no "
            f"{', '.join(missing)} ({proto.__name__}); register it with {name}=False"
        )
    return True


def register_estimator(
    kind: str,
    *,
    params: Sequence[Param] = (),
    fuses: bool = True,
    needs_own_sensor: bool = False,
    centralized: bool = False,
    network_sensors: bool = False,
    summary: str | None = None,
    fusion: str | None = None,
    replace: bool = False,
    supports_weights: bool | None = None,
    supports_restart: bool | None = None,
    supports_delays: bool | None = None,
):
    """Class decorator registering a node-block class as estimator ``kind`` (sets ``cls.kind``).

    ``params``: the kind's own options (constructor keyword arguments); ``summary``: its one-line doc
    (default: the first line of the class docstring); ``fusion``: the fusion type ("state" / "information")
    its fusion-weight rules must apply to (default: ``cls.group_class.fusion_type``; None: no
    ``fusion_weights`` option); ``supports_*``: the optional capabilities of its node group (None: all of
    them for a kind with its own ``group_class``, none for a kind written node by node). See the module
    docstring.
    """

    def deco(cls: type) -> type:
        names = [p.name for p in params]
        taken = {p.name for p in (*COMMON, *EXCHANGE)} | set(FUSION_NAMES)
        taken &= set(names)
        if taken or len(set(names)) != len(names):
            raise BlockError(f"estimator '{kind}': option names must be unique and not {sorted(taken) or names}")
        doc = summary if summary is not None else (cls.__doc__ or "").strip().split("\n")[0].strip()
        ftype = fusion if fusion is not None else getattr(getattr(cls, "group_class", None), "fusion_type", None)
        if not fuses or centralized:
            ftype = None
        if ftype is not None and ftype not in FUSION_TYPES:
            raise BlockError(
                f"estimator '{kind}': fusion type {ftype!r} is not valid; valid: {', '.join(FUSION_TYPES)}"
            )
        entry = EstimatorKind(
            kind=kind,
            cls=cls,
            summary=doc,
            own=tuple(params),
            fuses=fuses and not centralized,
            needs_own_sensor=needs_own_sensor,
            centralized=centralized,
            network_sensors=network_sensors,
            fusion=ftype,
            supports_weights=_capability(kind, "supports_weights", supports_weights, cls),
            supports_restart=_capability(kind, "supports_restart", supports_restart, cls),
            supports_delays=_capability(kind, "supports_delays", supports_delays, cls),
        )
        try:
            ESTIMATORS.add(kind, entry, replace=replace)
        except ValueError as exc:
            raise BlockError(str(exc)) from None
        cls.kind = kind
        return cls

    return deco


def unregister_estimator(kind: str) -> EstimatorKind:
    """Remove a registered kind (returns its entry)."""
    try:
        return ESTIMATORS.remove(kind)
    except ParamError as exc:
        raise BlockError(str(exc)) from None


def estimator_kind(kind: str) -> EstimatorKind:
    """The registered kind; ``BlockError`` naming the valid kinds otherwise."""
    try:
        return ESTIMATORS.get(kind)
    except ParamError as exc:
        raise BlockError(str(exc)) from None


def estimator_kinds() -> tuple[str, ...]:
    """Every registered kind, in registration order."""
    return ESTIMATORS.kinds()


def accepted_fusion_rules(kind: str) -> tuple[str, ...]:
    """The fusion-weight rules (``fusion_weights`` values) estimator ``kind`` accepts, in registration order;
    () for a kind that does not fuse (isolated, centralized)."""
    return estimator_kind(kind).fusion_rules()


def fusion_acceptance() -> dict[str, tuple[str, ...]]:
    """Every registered kind -> the fusion-weight rules it accepts (what a sweep over rules needs)."""
    return {k: accepted_fusion_rules(k) for k in estimator_kinds()}

"""Fusion-weight rules: how a receiver weighs the messages it fuses (the estimator option ``fusion_weights``).

A rule turns what arrived at every receiver of a node group (an :class:`blocks.estimators.messages.Inbox`:
delivery mask (K, B, L), nominal weights, the senders' fields) into the weights w (K, B, L) of the fusion:
column-stochastic (each receiver's weights over its K slots sum to one, per run) and compatible with the
current graph (zero outside the *support*: the slots whose baseline weight ``inbox.weights()`` is positive,
i.e. the neighbours whose message was delivered this tick, the receiver's own slot always among them).

Each rule says which fusion it applies to (``applies_to``):

- ``"state"``: a convex combination of the neighbours' estimates (x <- sum_j w_j psi_j; ``wac_ukf`` also
  P <- sum_j w_j P_j): ``state_diffusion``, ``subspace``, ``hinf`` (its diffusion round), ``wac_ukf``;
- ``"information"``: sums of information pairs (P^-1 <- sum_j w_j P_j^-1 and the mean): ``info_diffusion``.

and which per-sender quantities it reads from the messages (``needs``, from :data:`QUANTITIES`); a group
adds those fields to its messages unless they are there already (``info_diffusion`` sends ``Omega``) or the
receiver computes them from a field that is (``blocks.estimators.messages.DERIVED``: tr P and P^-1 from ``P``,
tr P from ``Omega``).

Rules are registered classes (:func:`register_fusion_rule`), one module each, with declared parameters
(:class:`dcukf.declare.Param`); :func:`make_rule` validates a rule name and its parameters for one fusion
type, with errors naming the option, the bad value and what is valid.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.declare import Param, ParamError, Registry, check_params
from dcukf.errors import did_you_mean

#: fusion types an estimator may declare
FUSION_TYPES = ("state", "information")

#: per-sender quantities a rule may need in the messages: name -> what it is (shape per run and node)
QUANTITIES = {
    "trP": "tr P_j, the trace of the sender's covariance (1 scalar)",
    "Omega": "P_j^-1, the sender's information matrix (symmetric n x n: n(n+1)/2 scalars)",
    "nis": "the sender's mean normalized innovation squared over its recent updates (1 scalar)",
}


class FusionRule:
    """Base class of a fusion-weight rule. Subclasses set ``name``, ``applies_to``, ``params``, ``needs`` and
    implement :meth:`weights`; the declared parameters arrive validated as attributes (``self.<name>``)."""

    name: ClassVar[str] = ""
    applies_to: ClassVar[frozenset[str]] = frozenset(FUSION_TYPES)
    params: ClassVar[tuple[Param, ...]] = ()
    needs: ClassVar[tuple[str, ...]] = ()
    summary: ClassVar[str] = ""

    def __init__(self, **values: Any):
        for p in self.params:
            setattr(self, p.name, values[p.name])
        self.values = dict(values)

    def weights(self, inbox) -> np.ndarray:
        """(K, B, L) fusion weights of ``inbox``: >= 0, zero outside ``support(inbox)``, columns summing to 1."""
        raise NotImplementedError

    def tracker(self, batch: int, L: int):
        """Per-group state the rule needs across ticks (e.g. a window of innovations), or None."""
        return None

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"{type(self).__name__}({args})"


FUSION_RULES: Registry[type[FusionRule]] = Registry("fusion-weight rule")


def register_fusion_rule(cls: type[FusionRule]) -> type[FusionRule]:
    """Class decorator registering a :class:`FusionRule` subclass under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, FusionRule)) or not cls.name:
        raise BlockError(f"register_fusion_rule: {cls!r} must be a FusionRule subclass with a name")
    bad = set(cls.applies_to) - set(FUSION_TYPES)
    if not cls.applies_to or bad:
        raise BlockError(
            f"fusion rule '{cls.name}': applies_to must be a non-empty subset of {FUSION_TYPES}, "
            f"got {sorted(cls.applies_to)}"
        )
    missing = [q for q in cls.needs if q not in QUANTITIES]
    if missing:
        raise BlockError(
            f"fusion rule '{cls.name}': unknown quantity {missing[0]!r} in needs; valid: {', '.join(QUANTITIES)}"
        )
    if not cls.summary:
        cls.summary = (cls.__doc__ or "").strip().split("\n")[0].strip()
    try:
        FUSION_RULES.add(cls.name, cls)
    except ValueError as exc:
        raise BlockError(str(exc)) from None
    return cls


def fusion_rule(name: str) -> type[FusionRule]:
    """The registered rule class ``name``; ``BlockError`` naming the valid rules otherwise."""
    try:
        return FUSION_RULES.get(name)
    except ParamError as exc:
        raise BlockError(str(exc)) from None


def fusion_rule_names() -> tuple[str, ...]:
    """Every registered rule, in registration order."""
    return FUSION_RULES.kinds()


def rules_for(fusion: str | None) -> tuple[str, ...]:
    """The rules that apply to the fusion type ``fusion`` ("state" / "information"; None: no fusion)."""
    if fusion is None:
        return ()
    return tuple(r.name for r in FUSION_RULES if fusion in r.applies_to)


def check_rule(name: Any, params: Mapping[str, Any] | None, fusion: str | None) -> dict[str, Any]:
    """The validated parameters of rule ``name`` for an estimator fusing ``fusion``. Raises ``ParamError``
    with key ``fusion_weights`` (bad or inapplicable rule) or ``fusion_params`` (bad parameters)."""
    if not isinstance(name, str):
        raise ParamError(
            f"expected a rule name (string), got {name!r}; valid: {', '.join(rules_for(fusion))}", "fusion_weights"
        )
    if name not in FUSION_RULES:
        valid = rules_for(fusion)
        raise ParamError(
            f"'{name}' is not valid (not a registered fusion-weight rule){did_you_mean(name, valid) or ';'}"
            f" valid: {', '.join(valid)}",
            "fusion_weights",
        )
    cls = FUSION_RULES.get(name)
    if fusion not in cls.applies_to:
        what = (
            "does not fuse"
            if fusion is None
            else f"fuses {'information pairs' if fusion == 'information' else 'states'} ('{fusion}')"
        )
        raise ParamError(
            f"rule '{name}' applies to {' and '.join(repr(t) for t in sorted(cls.applies_to))} "
            f"fusion, but this estimator {what}; valid here: {', '.join(rules_for(fusion)) or 'none'}",
            "fusion_weights",
        )
    if params is not None and not isinstance(params, Mapping):
        raise ParamError(f"expected a table of parameters of rule '{name}', got {params!r}", "fusion_params")
    try:
        return check_params(cls.params, params, f"fusion rule '{name}' parameter")
    except ParamError as exc:
        declared = exc.key in {p.name for p in cls.params}
        raise ParamError(f"'{exc.key}' {exc.detail}" if declared else exc.detail, "fusion_params") from None


def make_rule(name: str, params: Mapping[str, Any] | None, fusion: str | None, who: str = "estimator") -> FusionRule:
    """An instance of rule ``name`` with ``params`` for an estimator (``who``) fusing ``fusion``."""
    try:
        values = check_rule(name, params, fusion)
    except ParamError as exc:
        raise BlockError(f"{who}, option '{exc.key}': {exc.detail}") from None
    return FUSION_RULES.get(name)(**values)


# ---------------------------------------------------------------------------------------------- helpers
def support(inbox) -> np.ndarray:
    """(K, B, L) bool: the slots a rule may weigh, those with a positive baseline weight ``inbox.weights()``
    (delivered, own slot included, and graph-compatible)."""
    return inbox.weights() > 0


def normalize(w: np.ndarray) -> np.ndarray:
    """w (K, ...) >= 0 divided by its column sums, summed in slot order (so a column's numbers do not depend
    on the others)."""
    tot = w[0].copy()
    for k in range(1, w.shape[0]):
        tot += w[k]
    return w / tot


def stack_field(inbox, name: str) -> np.ndarray:
    """(K, B, L, ...) of the senders' field ``name`` over every slot."""
    return np.stack([inbox.field(name, k) for k in range(inbox.K)])

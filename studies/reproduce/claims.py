"""The paper's claims (``claims.toml``): read and checked into ``ClaimSpec`` records, then decided on the
reduced study by the criterion kinds of ``criteria`` into ``Claim`` records (verdict and the "ours" text).

Loading resolves everything that does not depend on a run: each number of a check (a ``{ paper = ... }``
reference into ``paper.toml``, a ``{ same_as = ... }`` one to another claim), validated by the kind's declared
``Param``; and the ``text``, ``paper`` and ``criterion`` templates. So a bad file fails before any campaign
runs, with a message naming the file, the claim and the key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dcukf.cosim.errors import CosimError
from dcukf.declare import ParamError, check_params
from dcukf.errors import unknown
from dcukf.studies.reproduce.claimtext import describe
from dcukf.studies.reproduce.criteria import KINDS, MIN_RUNS, RUN_FREE_QUANTITIES, TOO_FEW, UNDECIDABLE, Operand
from dcukf.studies.reproduce.data import fill, lookup, read_toml
from dcukf.studies.reproduce.reduce import Campaign
from dcukf.studies.reproduce.study import CAMPAIGNS

__all__ = ["ClaimSpec", "Claim", "Claims", "load_claims", "check_claims", "verdict_text"]

_CLAIM_KEYS = ("id", "source", "text", "paper", "criterion", "optional", "labels", "check")
_REQUIRED = ("id", "text", "paper", "criterion", "check")


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of ``claims.toml`` with its templates filled and its numbers resolved and validated."""

    id: str
    study: str  # "B1" / "B2", from the campaign
    text: str
    paper: str
    criterion: str
    source: str
    kind: str
    campaign: str  # a key of study.CAMPAIGNS
    quantity: str | None
    operands: dict[str, str | tuple[str, ...]]  # field -> estimator name(s)
    params: dict[str, Any]
    optional: bool = False
    labels: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Claims:
    """The content of ``claims.toml``: the ``ordering`` rule and the claims in file order."""

    ordering: str
    specs: tuple[ClaimSpec, ...]

    def criteria(self) -> dict[str, str]:
        """ "ordering" and claim id -> criterion text (results.json ``criteria``)."""
        return {"ordering": self.ordering, **{s.id: s.criterion for s in self.specs}}


@dataclass
class Claim:
    """One of the paper's claims, checked on our numbers: ``verdict`` is 'holds', 'does not hold', 'tie' (the
    95 % interval contains the claim's boundary) or 'not decidable' (a number the criterion needs does not
    exist, e.g. no converged run) or 'too few runs to decide' (Monte Carlo numbers from fewer than MIN_RUNS runs)."""

    id: str
    study: str
    claim: str
    paper: str
    ours: str
    criterion: str
    verdict: str


def verdict_text(ok: bool | str | None) -> str:
    """The printed verdict: a criterion's verdict string as it is; True/False/None as holds / does not hold /
    not decidable."""
    if isinstance(ok, str):
        return ok
    return UNDECIDABLE if ok is None else ("holds" if ok else "does not hold")


# ----------------------------------------------------------------------------------------------- loading
def _names(v: object, many: bool, where: str) -> str | tuple[str, ...]:
    if many:
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
            raise CosimError(f"{where}: expected a non-empty array of estimator names, got {v!r}")
        return tuple(v)
    if not isinstance(v, str) or not v:
        raise CosimError(f"{where}: expected an estimator name, got {v!r}")
    return v


def _resolve_number(
    v: object,
    key: str,
    cid: str,
    raw: Mapping[str, Mapping[str, Any]],
    paper: Mapping[str, Any],
    where: str,
    seen: tuple[str, ...] = (),
) -> object:
    """A check's number as written, or the number a ``{ paper = ... }`` / ``{ same_as = ... }`` table names."""
    if not isinstance(v, Mapping):
        return v
    if set(v) == {"paper"} and isinstance(v["paper"], str):
        return lookup(paper, v["paper"], f"{where}: paper.toml")
    if set(v) == {"same_as"} and isinstance(v["same_as"], str):
        other = v["same_as"]
        if other not in raw:
            raise CosimError(f"{where}: same_as: {unknown(other, list(raw), 'claim')}")
        if other in seen or other == cid:
            raise CosimError(f"{where}: same_as '{other}' refers back to itself")
        check = raw[other].get("check") or {}
        if key not in check:
            raise CosimError(f"{where}: same_as '{other}': that claim's check has no '{key}'")
        return _resolve_number(check[key], key, other, raw, paper, f"claim '{other}': check.{key}", (*seen, cid))
    raise CosimError(
        f'{where}: a number, {{ paper = "<key path in paper.toml>" }} or {{ same_as = "<claim id>" }}, got {dict(v)!r}'
    )


def _spec(
    c: Mapping[str, Any],
    raw: Mapping[str, Mapping[str, Any]],
    paper: Mapping[str, Any],
    name: str,
    plan: Mapping[str, Any],
) -> ClaimSpec:
    cid = c["id"]
    here = f"{name}: claim '{cid}'"
    for k in c:
        if k not in _CLAIM_KEYS:
            raise CosimError(f"{here}: {unknown(k, _CLAIM_KEYS, 'key')}")
    for k in _REQUIRED:
        if k not in c:
            raise CosimError(f"{here}: missing '{k}'")
    chk = c["check"]
    if not isinstance(chk, Mapping):
        raise CosimError(f"{here}: 'check' must be a table")
    try:
        crit = KINDS.get(chk.get("kind"))
    except ParamError as e:
        raise CosimError(f"{here}: check.kind: {e}") from None
    campaign = chk.get("campaign")
    if campaign not in CAMPAIGNS:
        raise CosimError(f"{here}: check.campaign: {unknown(campaign, CAMPAIGNS, 'campaign')}")
    fields = (
        "kind",
        "campaign",
        *(("quantity",) if crit.quantities else ()),
        *(f for f, _ in crit.operands),
        *(p.name for p in crit.params),
    )
    for k in chk:
        if k not in fields:
            raise CosimError(f"{here}: check.{k}: {unknown(k, fields, f'key of a {crit.kind!r} check')}")
    quantity = None
    if crit.quantities:
        quantity = chk.get("quantity")
        if quantity not in crit.quantities:
            raise CosimError(
                f"{here}: check.quantity: "
                + (
                    unknown(quantity, crit.quantities, f"quantity of a {crit.kind!r} check")
                    if quantity is not None
                    else f"missing; valid: {', '.join(crit.quantities)}"
                )
            )
    operands = {}
    for f, many in crit.operands:
        if f not in chk:
            raise CosimError(f"{here}: check.{f}: missing ({'estimators' if many else 'an estimator'} of the campaign)")
        operands[f] = _names(chk[f], many, f"{here}: check.{f}")
    given = {
        p.name: _resolve_number(chk[p.name], p.name, cid, raw, paper, f"{here}: check.{p.name}")
        for p in crit.params
        if p.name in chk
    }
    try:
        params = check_params(crit.params, given, f"'{crit.kind}' number")
    except ParamError as e:
        raise CosimError(f"{here}: check{'.' + e.key if e.key else ''}: {e.detail}") from None
    optional = c.get("optional", False)
    if not isinstance(optional, bool):
        raise CosimError(f"{here}: 'optional' must be true or false, got {optional!r}")
    labels = c.get("labels", {})
    if not isinstance(labels, Mapping) or not all(isinstance(v, str) for v in labels.values()):
        raise CosimError(f"{here}: 'labels' must be a table of estimator = \"name to print\", got {labels!r}")
    source = c.get("source", "")
    if not isinstance(source, str):
        raise CosimError(f"{here}: 'source' must be a string, got {source!r}")
    ns = {**operands, **params, "paper": paper, "plan": plan}
    text, paper_text, criterion = (fill(c[k], ns, f"{here}: {k}") for k in ("text", "paper", "criterion"))
    return ClaimSpec(
        id=cid,
        study=campaign.split(".")[0].upper(),
        text=text,
        paper=paper_text,
        criterion=criterion,
        source=source,
        kind=crit.kind,
        campaign=campaign,
        quantity=quantity,
        operands=operands,
        params=params,
        optional=optional,
        labels=dict(labels),
    )


def load_claims(
    paper: Mapping[str, Any], path: str | Path | None = None, plan: Mapping[str, Any] | None = None
) -> Claims:
    """Read and check ``claims.toml`` (the packaged file when ``path`` is None) against ``paper`` (the content
    of ``paper.toml``, which its references name). ``plan``: the numbers of the plan that runs, as templates
    read them (``{plan.b2_long_s:g}``; ``Plan.template_numbers``; default: the paper's protocol). CosimError
    naming the file, the claim and the key."""
    if plan is None:
        from dcukf.studies.reproduce.study import plans

        plan = plans(paper)[0].template_numbers()
    f = read_toml(path, "claims.toml")
    data, name = f.data, f.name
    for k in data:
        if k not in ("ordering", "claim"):
            raise CosimError(f"{name}: {unknown(k, ('ordering', 'claim'), 'top-level key')}")
    ordering = data.get("ordering")
    if not isinstance(ordering, str):
        raise CosimError(f"{name}: 'ordering' (the comparison rule for all-divergent estimators) must be a string")
    items = data.get("claim")
    if not isinstance(items, list) or not items:
        raise CosimError(f"{name}: no [[claim]] tables")
    raw: dict[str, Mapping[str, Any]] = {}
    for i, c in enumerate(items):
        cid = c.get("id") if isinstance(c, Mapping) else None
        if not isinstance(cid, str) or not cid:
            raise CosimError(f"{name}: claim[{i}]: 'id' must be a non-empty string, got {cid!r}")
        if cid in raw:
            raise CosimError(f"{name}: claim[{i}]: the id '{cid}' is used twice")
        raw[cid] = c
    return Claims(ordering, tuple(_spec(c, raw, paper, name, plan) for c in raw.values()))


# ---------------------------------------------------------------------------------------------- checking
def _operand(camp: Campaign, est: str, quantity: str | None) -> Operand | None:
    """The numbers of ``est`` in ``camp``; None when the quantity was not computed for it."""
    s = camp.stats[est]
    value: Any = float("nan")
    extra: dict[str, Any] = {}
    if quantity == "mean_nees":
        value = s.nees_ci.estimate
        extra = {"interval": s.nees_ci, "band": s.nees_mean_band, "share": s.nees_share}
    elif quantity is not None:
        value = getattr(s, quantity)
        if value is None:
            return None
        if isinstance(value, np.ndarray):
            value = np.asarray(value, dtype=np.float64)
        stat = s.statistic(quantity)
        if stat is not None:
            extra = {"stat": stat, "boot": s.boot}
    return Operand(name=est, value=value, diverged=s.diverged, runs=s.runs, nodes=tuple(s.nodes), **extra)


def check_claims(
    claims: Claims | Sequence[ClaimSpec], campaigns: Mapping[str, Campaign], runs: Mapping[str, int] | None = None
) -> list[Claim]:
    """Decide every claim on the reduced campaigns (campaign key -> ``Campaign``), in file order. An optional
    claim whose estimator is not in its campaign, or whose quantity was not computed for it, is left out; for
    any other claim that is a CosimError. A claim on Monte Carlo numbers (a quantity not in
    ``RUN_FREE_QUANTITIES``) from fewer than ``MIN_RUNS`` runs per campaign (``runs``: campaign key -> runs of
    the plan; else the fewest runs of its operands) gets the verdict ``TOO_FEW``, its numbers still shown."""
    specs = claims.specs if isinstance(claims, Claims) else tuple(claims)
    out: list[Claim] = []
    for spec in specs:
        if spec.campaign not in campaigns:
            if spec.optional:
                continue
            raise CosimError(
                f"reproduce: claim '{spec.id}' needs campaign '{spec.campaign}', which was not reduced; "
                f"it is not optional in claims.toml"
            )
        camp = campaigns[spec.campaign]
        ops: dict[str, Any] = {}
        missing: list[str] = []
        for f, names in spec.operands.items():
            got = []
            for est in names if isinstance(names, tuple) else (names,):
                op = _operand(camp, est, spec.quantity) if est in camp.stats else None
                if op is None:
                    missing.append(est)
                got.append(op)
            ops[f] = tuple(got) if isinstance(names, tuple) else got[0]
        if missing:
            if spec.optional:
                continue
            what = [
                f"'{e}' ({'not in the campaign' if e not in camp.stats else f'no {spec.quantity}'})" for e in missing
            ]
            raise CosimError(
                f"reproduce: claim '{spec.id}' needs {', '.join(what)} of campaign '{spec.campaign}' "
                f"(scenario {CAMPAIGNS[spec.campaign]}); it is not optional in claims.toml"
            )
        res = KINDS.get(spec.kind).check(ops, spec.params, camp.prior)
        ours = describe(spec.kind, ops, spec.params, camp.prior, res, spec.labels)
        verdict = res.verdict
        if spec.quantity not in RUN_FREE_QUANTITIES:
            n = runs.get(spec.campaign) if runs is not None else None
            if n is None:
                flat = [o for v in ops.values() for o in (v if isinstance(v, tuple) else (v,)) if o is not None]
                n = min((o.runs for o in flat), default=0)
            if n < MIN_RUNS:
                verdict = TOO_FEW
                ours += f" (from {n} runs; a verdict needs at least {MIN_RUNS})"
        out.append(Claim(spec.id, spec.study, spec.text, spec.paper, ours, spec.criterion, verdict_text(verdict)))
    return out

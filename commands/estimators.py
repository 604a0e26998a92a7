"""``dcukf estimators``: every registered estimator kind (one-line doc, capabilities, options), fusion-weight
rule, process-model kind and link model, read from their declarations (``blocks.estimators.registry``,
``blocks.fusion``, ``blocks.models.registry``, ``cosim.core.links``), plugins included.

``markdown_sections()`` renders the same declarations as the tables of ``docs/scenarios.md`` (a test checks
the file holds exactly them; ``dcukf estimators --markdown`` prints them to paste).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

from dcukf.blocks.estimators import ESTIMATORS, EstimatorKind
from dcukf.blocks.estimators.registry import COMMON, EXCHANGE, fusion_params
from dcukf.blocks.fusion import FUSION_RULES
from dcukf.blocks.models import PROCESS_MODELS
from dcukf.cosim.core.links import LINK_MODELS, link_summary
from dcukf.cosim.errors import CosimError
from dcukf.declare import Param

#: the marker line opening each generated section of docs/scenarios.md (closed by ``END``)
BEGIN = "<!-- generated from the declarations by `dcukf estimators --markdown`: {} -->"
END = "<!-- end of generated section -->"


def _param_lines(p: Param, width: int) -> list[str]:
    head = f"    {p.name:<{width}} {p.type_text()}, default {p.default_text()}; valid: {p.valid()}"
    doc = textwrap.wrap(p.doc, 100, initial_indent=" " * (5 + width), subsequent_indent=" " * (5 + width))
    return [head, *doc]


def describe_estimator(e: EstimatorKind) -> str:
    """A kind in text: its one-line doc, capabilities and options (name, type, default, valid, doc)."""
    lines = [f"{e.kind}: {e.summary}"]
    lines += [f"  - {c}" for c in e.capabilities()]
    width = max(len(p.name) for p in e.params)
    lines.append("  options:")
    for p in e.params:
        lines += _param_lines(p, width)
    return "\n".join(lines)


def describe_link_models() -> str:
    """Every link model in text: its one-line doc and keys."""
    lines = ["link models ([network.links] model = '<kind>' plus its keys; outages apply on top of any):"]
    for cls in LINK_MODELS:
        lines.append(f"{cls.kind}: {link_summary(cls)}")
        lines += _param_block(cls.params, "keys")
    return "\n".join(lines)


def describe_process_models() -> str:
    """Every process-model kind in text: its one-line doc and its own keys."""
    lines = [
        "process models ([model] kind = '<kind>' plus its keys; every kind also takes substeps, comminution, "
        "Q, parameters):"
    ]
    for k in PROCESS_MODELS:
        lines.append(f"{k.kind}: {k.summary}")
        lines += _param_block(k.params, "keys")
    return "\n".join(lines)


def _param_block(params, label: str) -> list[str]:
    """The indented listing of declared ``params`` under ``label`` (nothing when there are none)."""
    if not params:
        return []
    width = max(len(p.name) for p in params)
    return [f"  {label}:", *(line for p in params for line in _param_lines(p, width))]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _row(*cells: str) -> str:
    return "| " + " | ".join(_cell(c) for c in cells) + " |"


def _param_cells(p: Param) -> tuple[str, ...]:
    return f"`{p.name}`", p.type_text(), p.default_text(), p.valid(), p.doc


def estimators_markdown() -> str:
    """The estimator kinds and their options as markdown tables."""
    kinds = list(ESTIMATORS)
    out = [_row("kind", "what it does", "capabilities"), "|---|---|---|"]
    out += [_row(f"`{e.kind}`", e.summary.replace("``", "`"), "; ".join(e.capabilities()) or "—") for e in kinds]
    out += ["", _row("kinds", "option", "type", "default", "valid", "meaning"), "|---|---|---|---|---|---|"]
    out += [_row("all", *_param_cells(p)) for p in COMMON]
    fusing = [e.kind for e in kinds if e.fuses]
    if fusing:
        out += [_row(", ".join(f"`{k}`" for k in fusing), *_param_cells(p)) for p in EXCHANGE]
    for ftype in dict.fromkeys(e.fusion for e in kinds if e.fusion):
        names = ", ".join(f"`{e.kind}`" for e in kinds if e.fusion == ftype)
        out += [_row(names, *_param_cells(p)) for p in fusion_params(ftype)]
    for e in kinds:
        out += [_row(f"`{e.kind}`", *_param_cells(p)) for p in e.own]
    return "\n".join(out)


def link_models_markdown() -> str:
    """The link models and their keys as a markdown table."""
    out = [_row("model", "what it does", "key", "type", "default", "valid", "meaning"), "|---|---|---|---|---|---|---|"]
    for cls in LINK_MODELS:
        if not cls.params:
            out.append(_row(f"`{cls.kind}`", link_summary(cls), "—", "", "", "", ""))
        for i, p in enumerate(cls.params):
            out.append(_row(f"`{cls.kind}`" if i == 0 else "", link_summary(cls) if i == 0 else "", *_param_cells(p)))
    return "\n".join(out)


def process_models_markdown() -> str:
    """The process-model kinds and their own keys as a markdown table."""
    out = [_row("kind", "what it does", "key", "type", "default", "valid", "meaning"), "|---|---|---|---|---|---|---|"]
    for k in PROCESS_MODELS:
        if not k.params:
            out.append(_row(f"`{k.kind}`", k.summary, "—", "", "", "", ""))
        for i, p in enumerate(k.params):
            out.append(_row(f"`{k.kind}`" if i == 0 else "", k.summary if i == 0 else "", *_param_cells(p)))
    return "\n".join(out)


def fusion_rules_markdown() -> str:
    """The fusion-weight rules (``fusion_weights``), the fusion they apply to, and their parameters."""
    out = [
        _row("rule", "what it does", "fusion", "parameter", "type", "default", "valid", "meaning"),
        "|---|---|---|---|---|---|---|---|",
    ]
    for cls in FUSION_RULES:
        head = (f"`{cls.name}`", cls.summary, ", ".join(t for t in ("state", "information") if t in cls.applies_to))
        if not cls.params:
            out.append(_row(*head, "—", "", "", "", ""))
        for i, p in enumerate(cls.params):
            out.append(_row(*(head if i == 0 else ("", "", "")), *_param_cells(p)))
    return "\n".join(out)


def describe_fusion_rules() -> str:
    """Every fusion-weight rule in text: its one-line doc, the fusion it applies to, its parameters."""
    lines = ["fusion-weight rules (estimator option fusion_weights = '<rule>', fusion_params = { ... }):"]
    for cls in FUSION_RULES:
        lines.append(
            f"{cls.name} ({' + '.join(t for t in ('state', 'information') if t in cls.applies_to)}): {cls.summary}"
        )
        lines += _param_block(cls.params, "parameters")
    return "\n".join(lines)


def markdown_sections() -> dict[str, str]:
    """Section name -> markdown of the generated sections of ``docs/scenarios.md``."""
    return {
        "estimators": estimators_markdown(),
        "fusion rules": fusion_rules_markdown(),
        "process models": process_models_markdown(),
        "link models": link_models_markdown(),
    }


def markdown_text() -> str:
    """Every generated section with its opening and closing marker lines (what ``--markdown`` prints)."""
    return "\n\n".join(f"{BEGIN.format(name)}\n{body}\n{END}" for name, body in markdown_sections().items())


def param_data(p: Param) -> dict[str, str]:
    """One declared option as plain data: name, type, default, valid values, doc (as the tables show them)."""
    return {"name": p.name, "type": p.type_text(), "default": p.default_text(), "valid": p.valid(), "doc": p.doc}


def registries_data(kinds: Sequence[EstimatorKind]) -> dict:
    """``kinds`` (each with its doc, capabilities and options) and, when every kind is listed, the fusion
    rules, process models and link models, as plain data (``dcukf estimators --json``)."""
    doc: dict = {
        "estimators": [
            {
                "kind": e.kind,
                "summary": e.summary,
                "capabilities": list(e.capabilities()),
                "options": [param_data(p) for p in e.params],
            }
            for e in kinds
        ]
    }
    if len(kinds) == len(list(ESTIMATORS)):
        doc["fusion_rules"] = [
            {
                "name": c.name,
                "summary": c.summary,
                "applies_to": [t for t in ("state", "information") if t in c.applies_to],
                "parameters": [param_data(p) for p in c.params],
            }
            for c in FUSION_RULES
        ]
        doc["process_models"] = [
            {"kind": k.kind, "summary": k.summary, "keys": [param_data(p) for p in k.params]} for k in PROCESS_MODELS
        ]
        doc["link_models"] = [
            {"kind": c.kind, "summary": link_summary(c), "keys": [param_data(p) for p in c.params]} for c in LINK_MODELS
        ]
    return doc


def estimators_command(
    kinds: Sequence[str] = (), markdown: bool = False, plugins: Sequence[str] = (), as_json: bool = False
) -> int:
    """Print the estimator kinds (all, or those named), then the fusion rules, process models and link models,
    the installed plugins' (entry-point group ``dcukf.plugins``) and those of the modules ``plugins``
    (imported, the working directory searched first) included; ``markdown``: the doc tables of the built-in
    ones; ``as_json``: the same as one JSON document (``registries_data``)."""
    if not markdown:
        from pathlib import Path

        from dcukf.cosim.run.entry_points import import_scenario_module, load_installed_plugins

        load_installed_plugins()
        for i, name in enumerate(plugins):
            import_scenario_module(name, Path.cwd(), f"--plugin[{i}]")
    if markdown:
        print(markdown_text())
        return 0
    chosen = []
    for k in kinds:
        if k not in ESTIMATORS:
            from dcukf.errors import unknown

            raise CosimError(unknown(k, ESTIMATORS.kinds(), "estimator kind"))
        chosen.append(ESTIMATORS.get(k))
    if as_json:
        from dcukf.commands.json_output import emit

        emit(registries_data(chosen or list(ESTIMATORS)))
        return 0
    print("\n\n".join(describe_estimator(e) for e in (chosen or list(ESTIMATORS))))
    if not kinds:
        print()
        print(describe_fusion_rules())
        print()
        print(describe_process_models())
        print()
        print(describe_link_models())
    return 0

"""The points of a study: for every scenario and swept value, the variant scenario file (the scenario's own TOML
with the study's keys set, written into the study's output folder next to the point's results, so each point
is an ordinary scenario ``dcukf run`` can rerun), parsed and resolved before anything runs.

A swept key below ``estimators.*`` applies only to the estimators that accept the value; the others are left
out of that point's file and marked n/a (``refusals``: the one place that decides acceptance).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomlkit

from dcukf.cosim.config.files import read_scenario
from dcukf.cosim.errors import ScenarioError, ScenarioWarning
from dcukf.studies.sweep.definition import StudyDef
from dcukf.studies.sweep.keys import apply, get_key, parse_path

__all__ = ["Point", "ScenarioPoints", "build_points", "refusals", "value_slug", "VARIANT_FILE"]

VARIANT_FILE = "scenario.toml"


@dataclass(frozen=True)
class Point:
    """One swept value on one scenario: ``index`` in the study's values, the variant ``file`` (None when no
    estimator accepts the value: nothing runs), ``folder`` (its campaign's output), ``estimators`` that run
    here, ``na`` estimator -> why it does not take the value."""

    value: Any
    index: int
    folder: Path
    file: Path | None
    estimators: tuple[str, ...]
    na: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ScenarioPoints:
    """The points of one scenario: its ``name`` (the scenario's own), the ``source`` it was read from, every
    estimator name in order, the base period [s] and the points in value order."""

    name: str
    source: str
    estimators: tuple[str, ...]
    points: tuple[Point, ...]


def value_slug(value: Any, index: int) -> str:
    """A folder name for swept value number ``index``: ``03_0.2``, ``01_ci_trace`` (file-name safe)."""
    text = re.sub(r"[^A-Za-z0-9_.+-]+", "_", str(value).lower()).strip("_") or "value"
    return f"{index:02d}_{text[:40]}"


def _estimator_sweep(key: str) -> str | None:
    """For ``estimators.*.REST`` / ``estimators[*].REST``: REST (the key set on each accepting estimator), else
    None (a key that is not per estimator, or one naming a single estimator)."""
    steps = parse_path(key)
    if steps[0] == ("estimators", "*") and len(steps) > 1:
        return key.split(".", 2)[2] if key.startswith("estimators.*.") else key.split(".", 1)[1]
    return None


def refusals(text: str, file: Path, rest: str, value: Any, names: tuple[str, ...]) -> dict[str, str]:
    """Which estimators of the variant TOML ``text`` (to be written at ``file``; estimator i is named
    ``names[i]``) refuse ``estimators[i].<rest> = value``: estimator name -> the refusal (the scenario
    resolver's option error). The seam of estimator acceptance: today it sets the key on every estimator,
    resolves the scenario (``cosim.run.resolve``) and takes back the key from an estimator whose options are
    refused, until the rest resolve. A registry of which values an estimator kind accepts (for fusion_weights,
    the rules of its fusion type: ``rules_for`` of the weights branch's ``blocks.fusion``) can replace this body.
    Any error not under an estimator's table is raised."""
    from dcukf.cosim.run.resolve import parse_scenario

    refused: dict[str, str] = {}
    while True:
        keys = [(f"estimators[{i}].{rest}", value) for i, n in enumerate(names) if n not in refused]
        if not keys:
            return refused
        try:
            with warnings.catch_warnings():  # the point's own parse shows them
                warnings.simplefilter("ignore", ScenarioWarning)
                parse_scenario(apply(text, keys), file)
            return refused
        except ScenarioError as exc:
            m = re.match(r"estimators\[(\d+)\]", exc.key or "")
            if not m or int(m.group(1)) >= len(names) or names[int(m.group(1))] in refused:
                raise
            refused[names[int(m.group(1))]] = exc.detail


def _drop_estimators(text: str, keep: tuple[str, ...] | None, where: str) -> str:
    """``text`` with only the estimators named in ``keep`` (None: all), in the file's order."""
    if keep is None:
        return text
    doc = tomlkit.parse(text)
    have = [str(t.get("name", t.get("kind"))) for t in doc.get("estimators", [])]
    missing = [k for k in keep if k not in have]
    if missing:
        raise ScenarioError(
            f"no estimator {missing} in scenario {where}; its estimators: {', '.join(have)}", key="estimators"
        )
    arr = doc["estimators"]
    for i in reversed(range(len(arr))):
        if have[i] not in keep:
            del arr[i]
    return tomlkit.dumps(doc)


def _names(text: str) -> tuple[str, ...]:
    import tomllib

    return tuple(str(t.get("name", t.get("kind"))) for t in tomllib.loads(text).get("estimators", []))


def _header(study: StudyDef, scenario: str, keys: list[tuple[str, Any]], na: dict[str, str]) -> str:
    lines = [
        f"# Variant of scenario {scenario} written by `dcukf study {study.name}` ({study.file}).",
        "# Keys set (the comments beside them may describe the original values):",
    ]
    lines += [f"#   {k} = {tomlkit.item(v).as_string()}" for k, v in keys]
    if na:
        lines.append(f"# Left out (they do not take {study.key} at this value): {', '.join(na)}")
    lines.append(f"# Rerun with: dcukf run {VARIANT_FILE}")
    return "\n".join(lines) + "\n"


def _parse(text: str, file: Path, study: StudyDef, what: str):
    """Resolve the variant (as ``dcukf run`` would); its error names the variant file, the key, and the point."""
    from dcukf.cosim.run.resolve import parse_scenario

    try:
        return parse_scenario(text, file)
    except ScenarioError as exc:
        raise ScenarioError(
            f"{exc.detail} (study '{study.name}': {what})", file=exc.file or file, key=exc.key
        ) from None


def build_points(study: StudyDef, out: Path, echo: Callable[[str], None] = lambda s: None) -> list[ScenarioPoints]:
    """Write and resolve every variant of ``study`` under ``out/<scenario>/<value slug>/scenario.toml``;
    nothing runs. ScenarioError for a key the scenario does not know (naming the key and the variant file),
    or when no estimator of a scenario takes any swept value of an ``estimators.*`` key."""
    out = Path(out)
    result = []
    per_estimator = _estimator_sweep(study.key)
    for source in study.scenarios:
        base = read_scenario(study.scenario_source(source))
        name = base.name
        fixed: list[tuple[str, Any]] = list(study.fixed) + [("runs", study.runs)]
        if study.duration is not None:
            fixed.append(("duration", study.duration))
        if study.seed is not None:
            fixed.append(("seed", study.seed))
        try:
            text = apply(_drop_estimators(base.text, study.estimators, name), fixed)
        except ScenarioError as exc:
            raise ScenarioError(
                f"{exc.detail} (study '{study.name}', scenario {name})", file=study.file, key=exc.key
            ) from None
        names = _names(text)
        folder = out / name
        if per_estimator is not None:  # a refusal must come from the swept key, not from the [set] keys
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ScenarioWarning)
                _parse(text, folder / VARIANT_FILE, study, f"scenario {name} with the [set] keys")
        points = []
        for i, value in enumerate(study.values):
            pdir = folder / value_slug(value, i)
            file = pdir / VARIANT_FILE
            what = f"{study.key} = {tomlkit.item(value).as_string()} on scenario {name}"
            if per_estimator is not None:
                na = refusals(text, file, per_estimator, value, names)
                runs = tuple(n for n in names if n not in na)
                keys = [(f"estimators.{n}.{per_estimator}", value) for n in runs]
                variant = _drop_estimators(text, runs, name) if runs else None
            else:
                na, runs, keys, variant = {}, names, [(study.key, value)], text
            if variant is None:
                points.append(Point(value, i, pdir, None, (), na))
                continue
            try:
                variant = apply(variant, keys)
            except ScenarioError as exc:
                raise ScenarioError(
                    f"{exc.detail} (study '{study.name}': {what})", file=study.file, key=exc.key
                ) from None
            for k, v in keys[:1]:
                got = get_key(variant, k)
                if got != [v]:
                    raise ScenarioError(
                        f"the variant holds {got!r} at this key, not {v!r} (tomlkit wrote it differently)",
                        file=file,
                        key=k,
                    )
            _parse(variant, file, study, what)
            pdir.mkdir(parents=True, exist_ok=True)
            file.write_text(_header(study, name, fixed + keys, na) + variant, encoding="utf-8")
            points.append(Point(value, i, pdir, file, runs, na))
        if per_estimator is not None and all(p.file is None for p in points):
            first = next(iter(points[0].na.items()))
            raise ScenarioError(
                f"no estimator of scenario {name} takes any of the values {list(study.values)} "
                f"(e.g. {first[0]}: {first[1]})",
                file=study.file,
                key="sweep",
            )
        result.append(ScenarioPoints(name, source, names, tuple(points)))
        echo(f"study {study.name}: {name}: {len(points)} points written to {folder}")
    return result

"""A study definition: ``scenarios/studies/<name>.toml`` (or any TOML file) as a frozen ``StudyDef``.

Data only. Keys (``docs/studies.md``):

- ``description`` (str), ``label`` (str, the swept quantity as the plots' axis label; default the key);
- ``sweep`` (str): the dotted scenario key the study varies (``network.links.ticks``; ``estimators.*.KEY``
  sets KEY on every estimator);
- ``values`` (array of TOML values, at least 2, nominal first, harshest last);
- ``scenarios`` (array of built-in scenario names or paths; a path is relative to the study file);
- ``estimators`` (optional array of estimator names: only these of every scenario);
- ``runs`` (int >= 2), ``duration`` (s, optional: default each scenario's), ``seed`` (optional);
- ``graceful_factor`` (float > 1, default 2.0): the verdict's RMSE factor (``verdict``);
- ``[set]``: dotted key -> value set at every point before the swept key;
- ``[quick]``: ``runs`` and/or ``duration`` of the reduced variant (``--quick``).

Every problem raises ``ScenarioError`` naming the study file, the key, what was wrong and what is valid.
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dcukf.cosim.config.values import Table, as_float, as_int, as_list, as_str, type_name
from dcukf.cosim.errors import ScenarioError
from dcukf.errors import unknown

__all__ = ["StudyDef", "parse_study", "read_study", "builtin_studies", "parse_cli_value", "STUDY_KEYS", "QUICK_KEYS"]

STUDY_KEYS = (
    "description",
    "label",
    "sweep",
    "values",
    "scenarios",
    "estimators",
    "runs",
    "duration",
    "seed",
    "graceful_factor",
    "set",
    "quick",
)
QUICK_KEYS = ("runs", "duration")
#: the built-in studies: package data ``dcukf.scenarios`` folder ``studies/``
STUDIES_FOLDER = "studies"


@dataclass(frozen=True)
class StudyDef:
    """One study: sweep ``key`` over ``values`` on every scenario of ``scenarios`` with ``runs`` runs over
    ``duration`` s (None: each scenario's own), the ``fixed`` keys set at every point (dotted key -> value),
    ``quick`` the reduced ``runs`` / ``duration`` (None where the study gives none)."""

    name: str
    file: str
    description: str
    key: str
    values: tuple[Any, ...]
    scenarios: tuple[str, ...]
    runs: int
    fixed: tuple[tuple[str, Any], ...] = ()
    duration: float | None = None
    seed: int | None = None
    estimators: tuple[str, ...] | None = None
    label: str = ""
    graceful_factor: float = 2.0
    quick_runs: int | None = None
    quick_duration: float | None = None
    base_dir: str = field(default=".", repr=False)

    @property
    def numeric(self) -> bool:
        """Every swept value is a number (int or float, not bool): the plots use a numeric axis."""
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.values)

    def quick(self) -> "StudyDef":
        """The reduced variant: ``[quick]`` runs and duration (3 runs over 5 s where the study gives none)."""
        return replace(
            self, runs=self.quick_runs or 3, duration=self.quick_duration if self.quick_duration is not None else 5.0
        )

    def with_changes(
        self,
        *,
        runs: int | None = None,
        values: tuple[Any, ...] | None = None,
        scenarios: tuple[str, ...] | None = None,
    ) -> "StudyDef":
        """The study with ``runs`` (>= 2), ``values`` (>= 1) or ``scenarios`` replaced (None: kept; a scenario path
        given here is relative to the working directory, not to the study file)."""
        out = self
        if runs is not None:
            out = replace(out, runs=_runs(runs, "runs (--runs)"))
        if values is not None:
            out = replace(out, values=_values(list(values), "values (--values)"))
        if scenarios is not None:
            if not scenarios:
                raise ScenarioError("give at least one scenario", key="scenarios")
            out = replace(out, scenarios=tuple(_from_cwd(s) for s in scenarios))
        return out

    def scenario_source(self, scenario: str) -> str:
        """``scenario`` as ``read_scenario`` takes it: a built-in name stays a name, a path is made relative to the
        study file's folder."""
        p = Path(scenario)
        if _is_path(scenario):
            return str(p if p.is_absolute() else Path(self.base_dir) / p)
        return scenario


def _is_path(scenario: str) -> bool:
    """A scenario given as a file path (else a built-in name), as ``read_scenario`` tells them apart."""
    p = Path(scenario)
    return p.suffix == ".toml" or len(p.parts) > 1


def _from_cwd(scenario: str) -> str:
    """A scenario given outside the study file (the command line): a path is relative to the working directory."""
    return str(Path(scenario).resolve()) if _is_path(scenario) else scenario


def _runs(v: object, key: str) -> int:
    n = as_int(v, key)
    if n < 2:
        raise ScenarioError(f"must be >= 2 (a bootstrap interval over runs needs two runs), got {n}", key=key)
    return n


def _duration(v: object, key: str) -> float:
    d = as_float(v, key)
    if not (math.isfinite(d) and d > 0):
        raise ScenarioError(f"must be a duration > 0 [s], got {v!r}", key=key)
    return d


def _values(vals: list, key: str) -> tuple[Any, ...]:
    if not vals:
        raise ScenarioError("give at least one value to sweep", key=key)
    for i, v in enumerate(vals):
        if isinstance(v, (dict, list)):
            raise ScenarioError(
                f"a swept value must be a number, string or boolean, got {type_name(v)} {v!r}", key=f"{key}[{i}]"
            )
    if len({repr(v) for v in vals}) != len(vals):
        raise ScenarioError(f"values repeated in {vals}", key=key)
    return tuple(vals)


def _dotted(v: object, key: str) -> str:
    s = as_str(v, key)
    parts = s.split(".")
    if not s or any(not p for p in parts):
        raise ScenarioError(f"expected a dotted scenario key like 'network.links.p', got {s!r}", key=key)
    return s


def parse_study(text: str, file: str | Path, name: str | None = None) -> StudyDef:
    """The study of TOML ``text`` read from ``file`` (named in errors; relative scenario paths are relative to
    its folder); ``name`` defaults to the file's stem."""
    file = Path(file)
    try:
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"not valid TOML ({exc})") from None
        top = Table(raw, "", STUDY_KEYS)
        key = _dotted(top.get("sweep"), "sweep")
        values = _values(as_list(top.get("values"), "values"), "values")
        scen = [as_str(s, f"scenarios[{i}]") for i, s in enumerate(as_list(top.get("scenarios"), "scenarios"))]
        if not scen:
            raise ScenarioError("give at least one scenario (built-in name or path)", key="scenarios")
        est = None
        if top.has("estimators"):
            est = tuple(
                as_str(s, f"estimators[{i}]") for i, s in enumerate(as_list(top.get("estimators"), "estimators"))
            )
            if not est:
                raise ScenarioError(
                    "give at least one estimator name, or leave the key out (every estimator)", key="estimators"
                )
        fixed = []
        if top.has("set"):
            s = top.get("set")
            if not isinstance(s, dict):
                raise ScenarioError(f"expected a table of dotted keys, got {type_name(s)}", key="set")
            for k, v in _flatten(s):
                if k == key:
                    raise ScenarioError(
                        f"'{k}' is the swept key; it cannot also be set for every point", key=f"set.{k}"
                    )
                fixed.append((_dotted(k, f"set.{k}"), v))
        quick = top.sub("quick", QUICK_KEYS)
        factor = as_float(top.get("graceful_factor", 2.0), "graceful_factor")
        if not (math.isfinite(factor) and factor >= 1.0):
            raise ScenarioError(f"must be a finite factor >= 1, got {factor!r}", key="graceful_factor")
        return StudyDef(
            name=name or file.stem,
            file=str(file),
            description=as_str(top.get("description", ""), "description"),
            key=key,
            values=values,
            scenarios=tuple(scen),
            runs=_runs(top.get("runs"), "runs"),
            fixed=tuple(fixed),
            duration=_duration(top.get("duration"), "duration") if top.has("duration") else None,
            seed=as_int(top.get("seed"), "seed", lo=0) if top.has("seed") else None,
            estimators=est,
            label=as_str(top.get("label", key), "label"),
            graceful_factor=factor,
            quick_runs=_runs(quick.get("runs"), "quick.runs") if quick.has("runs") else None,
            quick_duration=_duration(quick.get("duration"), "quick.duration") if quick.has("duration") else None,
            base_dir=str(file.parent),
        )
    except ScenarioError as exc:
        raise exc.at(file=file) from None


def _flatten(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """``[set]`` as (dotted key, value): a quoted key ``"a.b" = 1`` and a nested table ``a = { b = 1 }`` (or TOML's
    own dotted ``a.b = 1``) both give ('a.b', 1). A table value is descended into, so a whole table cannot be
    set at once (set its keys)."""
    out = []
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.extend(_flatten(v, path))
        else:
            out.append((path, v))
    return out


def builtin_studies() -> dict[str, Any]:
    """Name -> ``importlib.resources`` resource of every built-in study (``dcukf/scenarios/studies/*.toml``)."""
    root = importlib.resources.files("dcukf.scenarios").joinpath(STUDIES_FOLDER)
    if not root.is_dir():
        return {}
    return {r.name[: -len(".toml")]: r for r in root.iterdir() if r.name.endswith(".toml") and r.is_file()}


def read_study(name_or_path: str | Path) -> StudyDef:
    """The study of a path to a TOML file, or of a built-in study name (``builtin_studies``)."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or len(p.parts) > 1:
        if not p.is_file():
            raise ScenarioError("study file not found", file=p)
        try:
            return parse_study(p.read_text(encoding="utf-8"), p)
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"cannot read the study file ({exc})", file=p) from None
    studies = builtin_studies()
    if str(name_or_path) not in studies:
        raise ScenarioError(
            unknown(name_or_path, sorted(studies), "built-in study") + " (or give a path to a .toml study file)",
            key="study",
        )
    res = studies[str(name_or_path)]
    label = res if isinstance(res, Path) else Path(f"studies/{name_or_path}.toml")
    return parse_study(res.read_text(encoding="utf-8"), label, name=str(name_or_path))


def parse_cli_value(text: str) -> Any:
    """A swept value given on the command line: a TOML value (``2``, ``0.5``, ``true``, ``"x"``), else the text
    itself as a string (``ci_det``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text

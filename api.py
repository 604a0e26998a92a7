"""The Python API of dcukf (README section "Python API"), re-exported by ``import dcukf``.

- ``load_scenario(source, *, runs, seed, estimators, duration, log) -> Scenario``: a built-in name, a TOML file
  or TOML text, with fields overridden.
- ``run_campaign(scenario, *, out, workers, ...) -> CampaignResult``: per-estimator summaries
  (``summary()``), per-run records (``records``, ``record(k)``) and log paths (``logs``).
- ``read_log(path) -> LogData``: numpy arrays per topic and field.
- ``list_scenarios() -> [(name, description)]``: the built-in scenarios.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from fractions import Fraction

from dcukf.cosim.campaign.engines import CampaignResult, RunRecord, run_campaign
from dcukf.cosim.config.files import list_builtin
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.run.resolve import load_scenario as _load_file_or_name
from dcukf.cosim.run.resolve import parse_scenario
from dcukf.logs.reader import LogData, read

__all__ = [
    "CampaignResult",
    "LogData",
    "RunRecord",
    "Scenario",
    "list_scenarios",
    "load_scenario",
    "read_log",
    "run_campaign",
]


def load_scenario(
    source: str | os.PathLike[str],
    *,
    runs: int | None = None,
    seed: int | None = None,
    estimators: Sequence[str] | None = None,
    duration: float | str | Fraction | None = None,
    log: str | None = None,
) -> Scenario:
    """Load and validate a scenario, then override some of its fields.

    ``source``: the name of a built-in scenario (``list_scenarios()``), a path to a TOML file, or TOML text (a
    string holding a newline). Relative FMU paths and python model modules are looked up next to the file, or
    in the working directory for text. Overrides: ``runs`` (Monte Carlo runs, >= 1), ``seed`` (root seed,
    >= 0), ``estimators`` (a subset of the scenario's estimator names, run in that order), ``duration``
    (simulated time [s]: a number or an exact string like ``"3/2"``), ``log`` (``"full"``, ``"estimates"``
    or ``"none"``). Raises ``ScenarioError`` naming the file, the key and what is valid.
    """
    if isinstance(source, str) and "\n" in source:
        scenario = parse_scenario(source)
    else:
        scenario = _load_file_or_name(source)
    changes = dict(runs=runs, seed=seed, estimators=estimators, duration=duration, log=log)
    changes = {k: v for k, v in changes.items() if v is not None}
    return scenario.with_overrides(**changes) if changes else scenario


def read_log(path: str | os.PathLike[str], topics: Sequence[str] | None = None, *, recover: bool = False) -> LogData:
    """Read the MCAP log of one run into memory: ``data.topics[topic][field]`` is a numpy array stacked over
    the topic's messages (axis 0, one per logged tick), e.g. ``/truth`` ``x`` (T, n) and
    ``/estimators/<name>/estimate`` ``x`` (T, N, n), ``P`` (T, N, n, n) for N nodes; ``data.metadata`` the run's
    provenance (scenario, seed, run, versions, FMU hash). ``topics`` reads only those topics. A damaged file
    raises ``CorruptLogError`` unless ``recover`` is True. Topics and fields: ``docs/log-format.md``."""
    return read(path, topics, recover=recover)


def list_scenarios() -> list[tuple[str, str]]:
    """``(name, description)`` of every built-in scenario, sorted by name."""
    return list_builtin()

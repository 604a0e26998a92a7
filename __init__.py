"""dcukf: multi-rate distributed unscented Kalman filters on a simulated sensor network, with FMI plants.

This file is the ``dcukf`` package itself: ``pyproject.toml`` maps the repository root to ``dcukf`` and its
four layers to ``dcukf.plants``, ``dcukf.blocks``, ``dcukf.cosim`` and ``dcukf.logs``.

The public API (README section "Python API"; defined in ``dcukf.api``) is imported lazily, so
``import dcukf.blocks`` and ``dcukf --version`` stay cheap:

- ``load_scenario(source, *, runs, seed, estimators, duration, log) -> Scenario``: a built-in name, a TOML
  file or TOML text, with fields overridden.
- ``run_campaign(scenario, ...) -> CampaignResult``: per-estimator summaries, per-run records, log paths.
- ``read_log(path) -> LogData``: numpy arrays per topic and field.
- ``list_scenarios() -> list[(name, description)]``: the built-in scenarios.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.2.0"

_API = {
    name: ("dcukf.api", name)
    for name in (
        "load_scenario",
        "run_campaign",
        "read_log",
        "list_scenarios",
        "Scenario",
        "CampaignResult",
        "RunRecord",
        "LogData",
    )
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'dcukf' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)

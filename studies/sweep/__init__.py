"""``dcukf study NAME``: sweep one scenario key over a list of values on several scenarios, for every
estimator, and write a report of quotient RMSE, divergent runs and NEES against the swept value with 95 %
intervals (``docs/studies.md``).

A study is data (``scenarios/studies/<name>.toml``, or any TOML file): the swept dotted key and its values, the
keys set at every point, the scenarios, runs, duration and a ``[quick]`` variant. Every point is written as an
ordinary scenario file next to its results and run with ``cosim.campaign.run_campaign``; the figures and their
intervals are those the reproduction reports too (``studies.stats.estimator_stats``).

One job per module: ``definition`` (the study file -> ``StudyDef``), ``keys`` (a dotted key set in a scenario's
raw TOML), ``points`` (the variant files, resolved; which estimators take a value), ``runner`` (running and
reducing the points), ``verdict`` (graceful degradation or not), ``plots``, ``report``, ``pipeline`` (``study()``).
"""

from __future__ import annotations

from dcukf.studies.sweep.definition import StudyDef, builtin_studies, parse_study, read_study
from dcukf.studies.sweep.keys import apply as set_keys
from dcukf.studies.sweep.keys import set_key
from dcukf.studies.sweep.pipeline import study
from dcukf.studies.sweep.points import build_points, refusals

__all__ = [
    "study",
    "StudyDef",
    "read_study",
    "parse_study",
    "builtin_studies",
    "set_key",
    "set_keys",
    "build_points",
    "refusals",
]

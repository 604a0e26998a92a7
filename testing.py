"""Helpers for your own test suites (``dcukf.testing``).

``assert_golden(scenario, golden_dir)`` re-runs a scenario whose golden traces were recorded with
``dcukf golden record SCENARIO --dir GOLDEN_DIR`` and fails the test with the first difference when a trace
moved beyond tolerance (README section "Golden-trace tests for your own scenarios")::

    from dcukf.testing import assert_golden

    def test_my_scenario():
        assert_golden("my_scenario.toml", "tests/golden")

Importing this module is cheap: the simulation code is imported when ``assert_golden`` is called.
"""

from __future__ import annotations

import os
import warnings
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dcukf.cosim.campaign.golden import CheckResult
    from dcukf.cosim.config.schema import Scenario

__all__ = ["GoldenChangeWarning", "assert_golden"]


class GoldenChangeWarning(UserWarning):
    """The scenario text, an FMU's sha256, the log format, the estimators or the dcukf version differ from the
    recording (the comparison still ran; often that change is what the test is about)."""


def assert_golden(
    scenario: Scenario | str | os.PathLike[str],
    golden_dir: str | os.PathLike[str],
    *,
    rtol: float | None = None,
    atol: float | None = None,
    out: str | os.PathLike[str] | None = None,
) -> CheckResult:
    """Re-run ``scenario`` (a ``Scenario``, a built-in name or a TOML path) with the runs, seed and duration of
    its golden set in ``golden_dir/<scenario name>/`` and compare every logged value:
    ``|new - golden| <= atol + rtol |golden|`` (default: the tolerances recorded in the manifest).

    Raises ``AssertionError`` whose message starts with the first difference (run, topic, node and field,
    tick, new and golden value), followed by what differs in the provenance. Each provenance change is also
    issued as a ``GoldenChangeWarning`` when the traces agree. A golden set that is missing or unreadable
    raises ``dcukf.cosim.campaign.golden.GoldenError`` (an error of the test, not a failure). ``out`` keeps
    the new runs' logs there. Returns the ``CheckResult``.
    """
    from dcukf.cosim.campaign.golden import check

    result = check(scenario, golden_dir, rtol=rtol, atol=atol, out=out)
    if not result.ok:
        lines = [result.first_difference()]
        lines += [f"note: {n}" for n in result.notes]
        lines.append(f"golden set: {result.folder} (re-record with 'dcukf golden record' if the change is intended)")
        raise AssertionError("\n".join(lines))
    for note in result.notes:
        warnings.warn(f"{result.name}: {note}", GoldenChangeWarning, stacklevel=2)
    return result

"""``dcukf golden record / check / update``: golden traces of any scenario, and dcukf's own test fixtures.

``record`` and ``check`` work on any scenario (built-in name or TOML path) and any folder; the library is
``dcukf.cosim.campaign.golden`` (layout, manifest, tolerances). ``update`` records the built-in scenarios
into ``tests/golden/`` of the dcukf checkout: one run (run 0, the scenario's seed) of ``GOLDEN_DURATIONS``
seconds each, rewriting a set only when its traces moved beyond tolerance or its settings changed, so
unchanged fixtures keep their bytes (another compiler's FMU build or an edited comment in a scenario is
reported, not rewritten). The tests re-run and compare them.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from dcukf.cosim.campaign.golden import ATOL, RTOL, CheckResult, GoldenError, as_scenario, check, record
from dcukf.cosim.config.files import list_builtin
from dcukf.cosim.errors import CosimError
from dcukf.errors import DcukfError, unknown
from dcukf.plants.build import checkout_root

__all__ = [
    "ATOL",
    "GOLDEN_DURATIONS",
    "GOLDEN_EXCLUDED",
    "RTOL",
    "check_command",
    "compare_golden",
    "golden_dir",
    "record_command",
    "update_golden",
]

GOLDEN_DURATIONS = {
    "wac_single_rate": "3",
    "wac_multirate": "3",
    "three_inertia_single_rate": "1",
    "three_inertia_multirate": "1.5",
    "three_inertia_ssp": "1.5",
    "power_grid_14": "0.1",
    "power_grid_14_governor": "0.1",
    "power_grid_39": "0.06",
}
#: built-in scenarios without a golden set, and why
GOLDEN_EXCLUDED = {
    "power_grid_npcc": "its full log holds twelve 96 x 96 covariances per estimator and tick "
    "(several MB per tick), too large for a repository fixture",
    "power_grid_14_subspace": "power_grid_14's plant and sensors (its golden trace) with the three "
    "diffuse modes of subspace, for dcukf reproduce (S14); the modes are "
    "tested in tests/blocks/test_subspace_diffuse.py",
}


def golden_dir() -> Path:
    """``tests/golden/`` of the dcukf checkout; a CosimError when dcukf is installed without its repository
    (dcukf's own golden traces are test fixtures, not part of the package)."""
    root = checkout_root()
    if root is None:
        raise CosimError(
            "golden traces live in tests/golden/ of a dcukf checkout, and this dcukf "
            f"({Path(__file__).resolve().parents[2]}) is installed without one; run 'dcukf golden "
            "update' from a clone of the repository installed with `pip install -e .`, or record "
            "your own scenarios with 'dcukf golden record SCENARIO --dir DIR'"
        )
    return root / "tests" / "golden"


def compare_golden(name: str, work: Path | None = None) -> CheckResult:
    """Re-run built-in scenario ``name`` (new logs in ``work`` if given) and compare it with its fixture."""
    return check(name, golden_dir(), out=work)


def record_command(
    scenarios: list[str],
    directory: str | os.PathLike[str],
    *,
    runs: int | None = None,
    seed: int | None = None,
    duration: str | None = None,
    rtol: float = RTOL,
    atol: float = ATOL,
    keep_unchanged: bool = False,
) -> int:
    """``dcukf golden record``: record each scenario's golden set in ``directory``; prints one line per
    scenario. Returns 0 (errors raise and exit 2)."""
    loaded = [as_scenario(s) for s in scenarios]  # every scenario is valid before anything runs
    _unique_names(loaded, scenarios)
    for sc in loaded:
        result = record(
            sc, directory, runs=runs, seed=seed, duration=duration, rtol=rtol, atol=atol, keep_unchanged=keep_unchanged
        )
        print(result.format(), flush=True)
    return 0


def check_command(
    scenarios: list[str],
    directory: str | os.PathLike[str],
    *,
    rtol: float | None = None,
    atol: float | None = None,
    out: str | None = None,
    verbose: bool = False,
    as_json: bool = False,
) -> int:
    """``dcukf golden check``: re-run and compare every scenario with its golden set. Returns 0 when all agree
    within tolerance, 1 when one differs (its first difference printed), 2 when one could not be checked
    (the error printed; the others are still checked). ``out`` keeps the new logs (``out/<scenario name>/``
    when several scenarios are checked). ``as_json``: one JSON document on standard output, ``ok``, the exit
    code and per scenario its check (``CheckResult.to_dict``) or its error."""
    worst = 0
    checked: dict[str, dict] = {}
    for s in scenarios:
        try:
            sc = as_scenario(s)
            where = None if out is None else (Path(out) / sc.name if len(scenarios) > 1 else Path(out))
            result = check(sc, directory, rtol=rtol, atol=atol, out=where)
        except DcukfError as exc:
            print(f"dcukf: error: {exc}", file=sys.stderr, flush=True)
            worst = 2
            checked[s] = {"ok": False, "error": str(exc)}
            continue
        if as_json:
            checked[s] = result.to_dict()
        else:
            print(result.format(verbose=verbose), flush=True)
        if not result.ok:
            worst = max(worst, 1)
    if as_json:
        from dcukf.commands.json_output import emit

        emit({"ok": worst == 0, "exit_code": worst, "scenarios": checked})
    return worst


def update_golden(names: list[str] | None = None, directory: Path | None = None) -> int:
    """Record the golden sets of the built-in scenarios ``names`` (default: all) in ``directory`` (default:
    the checkout's ``tests/golden/``), rewriting only those that changed; prints per scenario whether it is
    new, unchanged or changed and why. Returns 0."""
    builtins = [n for n, _ in list_builtin()]
    names = names or [n for n in builtins if n not in GOLDEN_EXCLUDED]
    for name in names:
        if name not in builtins:
            raise GoldenError(
                unknown(name, builtins, "built-in scenario") + " ('dcukf golden update' records "
                "dcukf's own fixtures; use 'dcukf golden record' for other scenarios)"
            )
        if name in GOLDEN_EXCLUDED:
            raise GoldenError(
                f"built-in scenario '{name}' has no golden set: {GOLDEN_EXCLUDED[name]}; record one "
                f"elsewhere with 'dcukf golden record {name} --dir DIR --duration SECONDS'"
            )
    directory = golden_dir() if directory is None else Path(directory)
    for name in names:
        result = record(name, directory, runs=1, duration=GOLDEN_DURATIONS.get(name, "1"), keep_unchanged=True)
        print(result.format(), flush=True)
    return 0


def _unique_names(loaded, given: list[str]) -> None:
    seen: dict[str, str] = {}
    for sc, arg in zip(loaded, given):
        if sc.name in seen:
            raise GoldenError(
                f"'{arg}' and '{seen[sc.name]}' are both scenario '{sc.name}': a golden folder holds "
                "one set per scenario name; record them into different --dir folders"
            )
        seen[sc.name] = arg

"""A campaign's output folder: ``records/run<k>.npz`` (one per finished run), ``logs/run<k>.mcap`` and the
``summary.json`` of ``dcukf run``.

Every record carries the campaign key (``campaign_key``): everything that changes a run besides its index
(the scenario text, seed, duration, estimator set, log level, Gramian window, plant FMU, dcukf version).
Reusing a folder that holds runs needs ``resume`` (its records must have this campaign's key, else the
differences are named) or ``force`` (its runs, logs and summary are deleted first); the number of runs may
grow or shrink on resume.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from dcukf.cosim.campaign.records import RunRecord
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.errors import CosimError

_RECORD = re.compile(r"run(\d+)\.npz")
_LOG = re.compile(r"run(\d+)\.mcap")

#: key field -> how the refusal names it
LABELS = {
    "scenario": "scenario",
    "scenario_sha256": "scenario text (SHA-256)",
    "seed": "seed",
    "duration_s": "duration [s]",
    "base_period_s": "base period [s]",
    "estimators": "estimators",
    "log": "log level",
    "gramian_window": "Gramian window",
    "plant_fmu_sha256": "plant FMU (SHA-256)",
    "dcukf": "dcukf version",
}


def campaign_key(scenario: Scenario, *, log_level: str, gramian_window: int | None, fmu_sha256: str) -> dict[str, str]:
    """What makes run k of this campaign what it is (all str): see the module docstring."""
    from dcukf import __version__

    return {
        "scenario": scenario.name,
        "scenario_sha256": scenario.hash,
        "seed": str(scenario.seed),
        "duration_s": str(scenario.duration),
        "base_period_s": str(scenario.delta),
        "estimators": ",".join(e.name for e in scenario.estimators),
        "log": log_level,
        "gramian_window": str(gramian_window) if gramian_window else "none",
        "plant_fmu_sha256": fmu_sha256,
        "dcukf": __version__,
    }


def differences(theirs: dict[str, str], ours: dict[str, str]) -> list[str]:
    """The fields in which two campaign keys differ, in words (``seed 7 there, 9 here``)."""
    out = []
    for k in dict.fromkeys([*ours, *theirs]):
        a, b = theirs.get(k, "(not recorded)"), ours.get(k, "(not recorded)")
        if a != b:
            if k.endswith("sha256"):
                a, b = a[:12], b[:12]
            out.append(f"{LABELS.get(k, k)} {a} there, {b} here")
    return out


def _files(folder: Path, pattern: re.Pattern) -> dict[int, Path]:
    if not folder.is_dir():
        return {}
    out = {}
    for p in folder.iterdir():
        m = pattern.fullmatch(p.name)
        if m and p.is_file():
            out[int(m.group(1))] = p
    return out


def record_files(out: Path) -> dict[int, Path]:
    """Run index -> record file of every ``records/run<k>.npz`` in ``out``."""
    return _files(Path(out) / "records", _RECORD)


def log_files(out: Path) -> dict[int, Path]:
    """Run index -> log file of every ``logs/run<k>.mcap`` in ``out``."""
    return _files(Path(out) / "logs", _LOG)


def _check_is_folder(out: Path) -> None:
    for p in (out, out / "records", out / "logs"):
        if p.exists() and not p.is_dir():
            raise CosimError(
                f"output folder {out}: {p} is a file, not a folder; give --out a folder (missing ones are created)"
            )
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise CosimError(f"output folder {out}: {parent} is a file, not a folder")
            break


def _read_key(path: Path) -> dict[str, str] | None:
    """The campaign key of a record file ({} for a record without one, None for an unreadable file)."""
    try:
        with np.load(path) as z:
            return json.loads(str(z["campaign_key"])) if "campaign_key" in z.files else {}
    except Exception:
        return None


def prepare(out: Path, key: dict[str, str], *, resume: bool, force: bool) -> None:
    """Check and make the output folder before anything runs: refuse a file, refuse a folder that holds
    runs unless ``resume`` (then every record must have ``key``) or ``force`` (then its runs, logs and
    summary are deleted). Creates ``out/records``."""
    out = Path(out)
    if resume and force:
        raise CosimError(
            "resume and force exclude each other: resume continues the campaign in the output folder, force deletes it"
        )
    _check_is_folder(out)
    records, logs = record_files(out), log_files(out)
    if records or logs:
        if force:
            clear(out)
        elif not resume:
            held = ", ".join(f"{len(v)} {what}" for what, v in (("run records", records), ("logs", logs)) if v)
            raise CosimError(
                f"output folder {out} already holds an earlier campaign ({held}); continue it with "
                f"--resume (resume=True), delete it first with --force (force=True), or give "
                f"another --out"
            )
        else:
            for k, path in sorted(records.items()):
                theirs = _read_key(path)
                if theirs is None:
                    continue  # unreadable (a crash while writing): rerun
                if theirs != key:
                    diff = (
                        differences(theirs, key)
                        if theirs
                        else ["its records carry no campaign key (written by an older dcukf)"]
                    )
                    raise CosimError(
                        f"cannot resume in {out}: its runs were made with other settings than this "
                        f"campaign (run {k}: {'; '.join(diff)}); resume continues a campaign with "
                        f"the same settings (only the number of runs may change): use another "
                        f"--out, or --force to delete the earlier runs"
                    )
    try:
        (out / "records").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CosimError(f"cannot create output folder {out}: {exc.strerror or exc}") from None


def clear(out: Path) -> None:
    """Delete what a campaign wrote in ``out``: run records (and their temporary files), run logs,
    ``summary.json``. Nothing else in the folder is touched."""
    out = Path(out)
    for path in [*record_files(out).values(), *log_files(out).values()]:
        path.unlink(missing_ok=True)
    records = out / "records"
    if records.is_dir():
        for p in records.glob("run*.tmp.npz"):
            p.unlink(missing_ok=True)
    (out / "summary.json").unlink(missing_ok=True)


def finished(out: Path, key: dict[str, str], runs: int) -> Iterator[RunRecord]:
    """The records in ``out`` of runs 0..runs-1 that have ``key`` (read one at a time; ``prepare`` already
    refused a folder with other keys; unreadable files are skipped and their runs rerun)."""
    for k, path in sorted(record_files(out).items()):
        if k >= runs:
            continue
        try:
            rec = RunRecord.load(path)
        except Exception:
            continue
        if rec.key == key and rec.run == k:
            yield rec

"""Golden traces of any scenario: record the full MCAP logs of a few short runs with a manifest, later re-run
them with the manifest's settings and compare signal by signal (``dcukf golden record / check``,
``dcukf.testing.assert_golden``).

A golden set of scenario ``name`` is the folder ``<dir>/<name>/`` holding ``manifest.json`` and
``run0000.mcap`` ... (run k of the scenario with the recorded seed, every estimator, full logging). The
manifest (``Manifest``) holds what the check re-runs with (runs, seed, duration) and what the recording was
made from (scenario text hash, FMU file names and sha256, log format, dcukf version), plus the tolerances.
The set is keyed by the scenario's ``name``, not its file name, so an edited copy of a scenario checks against
the original's traces.

Defaults keep the files small: at most ``MAX_RUNS`` runs and ``MAX_STEPS`` base periods unless asked
otherwise. Tolerances: ``|new - golden| <= atol + rtol |golden|`` per logged value (``logs.diff``);
``RTOL`` / ``ATOL`` leave room for last-bit differences across machines (BLAS summation order, libm) that a
filter amplifies over a short trace, while a deliberate change of a filter moves values by far more.
"""

from __future__ import annotations

import difflib
import json
import os
import re
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path

from dcukf.cosim.campaign.engines import run_campaign
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.errors import CosimError, ScenarioWarning
from dcukf.errors import DcukfError
from dcukf.cosim.run.resolve import load_scenario
from dcukf.logs.diff import DiffReport, Difference, diff
from dcukf.logs.reader import LogData, read

RTOL = 1e-6
ATOL = 1e-9
MAX_RUNS = 2  # default cap on the recorded runs
MAX_STEPS = 50  # default cap on the recorded base periods (ticks 0..50)
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1
_LOG_NAME = re.compile(r"run\d{4}\.mcap")


class GoldenError(CosimError):
    """A golden set that cannot be used (missing, unreadable manifest, missing log) or a recording that failed;
    the message names the folder or file and what to do."""


@dataclass(frozen=True)
class Manifest:
    """``manifest.json`` of a golden set. ``duration`` is exact seconds (``"3"``, ``"3/2"``); ``fmus`` maps each
    FMU file name the runs used to its sha256; ``log_format`` is the logs' format version; ``logs`` the log
    files in run order; ``rtol`` / ``atol`` the tolerances a check uses unless given others."""

    scenario: str
    scenario_file: str
    scenario_sha256: str
    estimators: tuple[str, ...]
    seed: int
    runs: int
    duration: str
    ticks: int
    log_format: str
    dcukf_version: str
    fmus: dict[str, str]
    rtol: float
    atol: float
    logs: tuple[str, ...]
    manifest_format: int = MANIFEST_FORMAT

    def to_json(self) -> str:
        """The file's text: keys in a fixed order, so the same manifest is always the same bytes."""
        d = asdict(self)
        d["estimators"], d["logs"] = list(self.estimators), list(self.logs)
        fmt = d.pop("manifest_format")
        return json.dumps({"manifest_format": fmt, **d}, indent=2) + "\n"

    @classmethod
    def load(cls, path: Path) -> "Manifest":
        """Read ``path``; GoldenError naming the file and the key when it is not a manifest of this format."""
        try:
            d = json.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise GoldenError(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise GoldenError(
                f"{path}: not a readable golden manifest ({exc}); record the set again with 'dcukf golden record'"
            ) from None
        if not isinstance(d, dict):
            raise GoldenError(f"{path}: a golden manifest is a JSON object, found {type(d).__name__}")
        if d.get("manifest_format") != MANIFEST_FORMAT:
            raise GoldenError(
                f"{path}: manifest_format {d.get('manifest_format')!r} is not supported (this dcukf "
                f"reads format {MANIFEST_FORMAT}); record the set again with 'dcukf golden record'"
            )
        expected = {
            "scenario": str,
            "scenario_file": str,
            "scenario_sha256": str,
            "estimators": list,
            "seed": int,
            "runs": int,
            "duration": str,
            "ticks": int,
            "log_format": str,
            "dcukf_version": str,
            "fmus": dict,
            "rtol": (int, float),
            "atol": (int, float),
            "logs": list,
        }
        for key, typ in expected.items():
            if key not in d:
                raise GoldenError(f"{path}: key '{key}' is missing; valid manifests have {', '.join(expected)}")
            if isinstance(d[key], bool) or not isinstance(d[key], typ):
                raise GoldenError(f"{path}: key '{key}' has the wrong type {type(d[key]).__name__}")
        logs = tuple(str(x) for x in d["logs"])
        bad = [x for x in logs if not _LOG_NAME.fullmatch(x)]
        if bad or len(logs) != d["runs"]:
            raise GoldenError(f"{path}: key 'logs' must list {d['runs']} file names run0000.mcap, ...; got {logs}")
        return cls(
            scenario=d["scenario"],
            scenario_file=d["scenario_file"],
            scenario_sha256=d["scenario_sha256"],
            estimators=tuple(str(e) for e in d["estimators"]),
            seed=d["seed"],
            runs=d["runs"],
            duration=d["duration"],
            ticks=d["ticks"],
            log_format=d["log_format"],
            dcukf_version=d["dcukf_version"],
            fmus={str(k): str(v) for k, v in d["fmus"].items()},
            rtol=float(d["rtol"]),
            atol=float(d["atol"]),
            logs=logs,
        )

    def settings(self) -> dict:
        """The ``run_campaign`` overrides that reproduce the recorded runs."""
        return {"runs": self.runs, "seed": self.seed, "duration": self.duration, "log": "full"}


@dataclass
class RecordResult:
    """What ``record`` did for one scenario: ``status`` is ``new`` (no set before), ``recorded`` (an existing
    set rewritten), ``changed`` (``keep_unchanged``: rewritten because ``reasons``) or ``unchanged`` (nothing
    written); ``notes`` what differs in the provenance from the previous set (``keep_unchanged`` only);
    ``folder`` the golden set."""

    name: str
    folder: Path
    manifest: Manifest
    status: str
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def format(self) -> str:
        m = self.manifest
        what = f"{m.runs} run(s) of {m.duration} s, seed {m.seed}"
        if self.status == "unchanged":
            head = f"{self.name}: unchanged (same settings, traces within tolerance): {self.folder}"
        else:
            size = sum((self.folder / f).stat().st_size for f in (MANIFEST, *m.logs))
            head = f"{self.name}: {self.status}: {what} -> {self.folder} ({len(m.logs) + 1} files, {size:,} bytes)"
        return "\n".join([head, *(f"  {r}" for r in self.reasons), *(f"  note: {n}" for n in self.notes)])


@dataclass
class CheckResult:
    """The comparison of new runs against a golden set: ``reports`` per run index (new log A against golden
    log B), ``notes`` what differs in the provenance (scenario text, FMU sha256, log format, estimators, dcukf
    version); ``ok`` when every topic of every run agrees within (``rtol``, ``atol``)."""

    name: str
    folder: Path
    manifest: Manifest
    rtol: float
    atol: float
    notes: list[str]
    reports: dict[int, DiffReport]

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.reports.values())

    @property
    def first(self) -> tuple[int, Difference] | None:
        """(run, difference) of the earliest differing value: smallest tick, then the truth before the sensors
        before the estimators (a cause before its effects at the same tick), then the lowest run; a structural
        difference (missing topic or field, message count) only when no value differs."""
        values = [
            (k, t.first)
            for k, r in self.reports.items()
            for t in r.topics.values()
            if t.first is not None and t.first.kind == "value"
        ]
        if values:
            return min(
                values,
                key=lambda kd: (
                    kd[1].tick if kd[1].tick is not None else kd[1].message,
                    _causal_rank(kd[1].topic),
                    kd[0],
                ),
            )
        found = [(k, r.first) for k, r in self.reports.items() if r.first is not None]
        return found[0] if found else None

    @property
    def tolerance(self) -> str:
        return f"|new - golden| <= {self.atol:g} + {self.rtol:g} * |golden|"

    def first_difference(self) -> str:
        """One line: the first difference (run, topic, node and field component, tick, both values)."""
        first = self.first
        if first is None:
            return f"{self.name}: no difference"
        run, d = first
        where = f"{self.name}: run {run}: {d.topic} {d.label}".rstrip()
        if d.kind != "value":
            note = re.sub(r"\bin A\b", "in the new run", re.sub(r"\bin B\b", "in the golden trace", d.note))
            return f"{where}: {note}"
        at = f"tick {d.tick}" if d.tick is not None else f"message {d.message}"
        if d.t is not None:
            at += f" (t={d.t:.9g} s)"
        return (
            f"{where} at {at}: new {_show(d.a)}, golden {_show(d.b)} (|new - golden| = {d.deviation:.3g}; "
            f"tolerance {self.tolerance})"
        )

    def to_dict(self) -> dict:
        """The check as plain data (``dcukf golden check --json``): scenario, folder, tolerances, ``ok``, the
        provenance notes, the manifest, the first difference (its line and the difference) and each run's
        diff report."""
        first = self.first
        return {
            "scenario": self.name,
            "folder": str(self.folder),
            "ok": self.ok,
            "rtol": self.rtol,
            "atol": self.atol,
            "notes": list(self.notes),
            "manifest": asdict(self.manifest),
            "first_difference": None
            if first is None
            else {"run": first[0], "text": self.first_difference(), **first[1].to_dict()},
            "runs": {str(k): r.to_dict() for k, r in self.reports.items()},
        }

    def format(self, verbose: bool = False) -> str:
        """The check's report: provenance notes, then OK or the first difference and the per-run summary;
        ``verbose`` adds every differing run's per-topic report."""
        m = self.manifest
        lines = [
            f"{self.name}: {m.runs} run(s) of {m.duration} s (seed {m.seed}) against {self.folder} "
            f"(recorded with dcukf {m.dcukf_version})"
        ]
        lines += [f"  note: {n}" for n in self.notes]
        if self.ok:
            n_topics = max((len(r.topics) for r in self.reports.values()), default=0)
            lines.append(
                f"{self.name}: OK: {len(self.reports)} run(s) x {n_topics} topics agree within {self.tolerance}"
            )
            return "\n".join(lines)
        lines.append(f"{self.name}: DIFFERENT: first difference: {self.first_difference().split(': ', 1)[1]}")
        for k, r in self.reports.items():
            bad = sum(not t.ok for t in r.topics.values())
            lines.append(
                f"  run {k}: "
                + (
                    "ok"
                    if r.ok
                    else f"{bad} of {len(r.topics)} topic(s) differ: "
                    + ", ".join(sorted((n for n, t in r.topics.items() if not t.ok), key=_causal_rank))
                )
            )
            if verbose and not r.ok:
                lines += ["    " + ln for ln in r.format().splitlines()]
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ helpers
def as_scenario(scenario: Scenario | str | os.PathLike[str]) -> Scenario:
    """``scenario`` itself, or the built-in scenario of that name, or the TOML file at that path."""
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike)):
        raise GoldenError(
            f"a golden trace needs a Scenario, a built-in scenario name or a path to a .toml file; "
            f"got {type(scenario).__name__}"
        )
    return load_scenario(scenario)


def default_settings(
    scenario: Scenario, *, runs: int | None = None, seed: int | None = None, duration: object | None = None
) -> dict:
    """Runs, seed and duration [s] of a recording: the given values, else the scenario's own, capped at
    ``MAX_RUNS`` runs and ``MAX_STEPS`` base periods. Validated like ``Scenario.with_overrides``."""
    with warnings.catch_warnings():  # the run itself shows the scenario's warnings, once
        warnings.simplefilter("ignore", ScenarioWarning)
        sc = scenario.with_overrides(runs=runs, seed=seed, duration=duration)  # validates the given values
        if runs is None:
            sc = sc.with_overrides(runs=min(sc.runs, MAX_RUNS))
        if duration is None and sc.grid.steps > MAX_STEPS:
            sc = sc.with_overrides(duration=sc.delta * MAX_STEPS)
    return {"runs": sc.runs, "seed": sc.seed, "duration": _seconds(Fraction(sc.duration)), "log": "full"}


def _seconds(d: Fraction) -> str:
    """``d`` as a decimal string when that is exact (``"2.5"``, ``"3"``), else as a fraction (``"1/3"``)."""
    text = repr(float(d)).removesuffix(".0")
    return text if Fraction(text) == d else str(d)


def _run(scenario: Scenario, settings: dict, out: Path) -> list[Path]:
    """The scenario's runs 0..K-1 with ``settings`` into ``out``; their MCAP logs in run order."""
    with warnings.catch_warnings():
        # a golden trace is never reduced to steady-state figures: an empty steady-state window is no news
        warnings.filterwarnings("ignore", message=".*steady-state window", category=ScenarioWarning)
        res = run_campaign(scenario, overrides=settings, out=out, workers=1)
    if res.failed:
        detail = "; ".join(f"run {k}: {why}" for k, why in sorted(res.failed.items()))
        raise GoldenError(f"scenario '{scenario.name}': the golden runs did not finish ({detail})")
    logs = res.logs
    missing = [k for k in range(settings["runs"]) if k not in logs]
    if missing:
        raise GoldenError(f"scenario '{scenario.name}': runs {missing} wrote no log in {out / 'logs'}")
    return [logs[k] for k in range(settings["runs"])]


def _fmus(meta: dict[str, str]) -> dict[str, str]:
    """FMU file name -> sha256 from a log's metadata (keys ``fmu.<file name>.sha256``)."""
    return {
        k[len("fmu.") : -len(".sha256")]: v
        for k, v in sorted(meta.items())
        if k.startswith("fmu.") and k.endswith(".sha256")
    }


def _manifest(scenario: Scenario, settings: dict, log0: LogData, rtol: float, atol: float, runs: int) -> Manifest:
    meta = log0.metadata
    return Manifest(
        scenario=scenario.name,
        scenario_file=meta.get("scenario_file", f"{scenario.name}.toml"),
        scenario_sha256=scenario.hash,
        estimators=tuple(e.name for e in scenario.estimators),
        seed=int(settings["seed"]),
        runs=runs,
        duration=str(settings["duration"]),
        ticks=int(meta.get("ticks", 0)),
        log_format=meta.get("log_format", "?"),
        dcukf_version=meta.get("version.dcukf", "?"),
        fmus=_fmus(meta),
        rtol=float(rtol),
        atol=float(atol),
        logs=tuple(f"run{k:04d}.mcap" for k in range(runs)),
    )


def provenance_notes(
    old: Manifest, new: Manifest, old_text: str | None = None, new_text: str | None = None, max_diff_lines: int = 40
) -> list[str]:
    """What differs between the recording ``old`` and the new runs ``new`` besides the traces: the scenario
    text (with a unified diff when both texts are given), each FMU's sha256, the log format, the estimators
    and the dcukf version; one plain sentence each."""
    notes = []
    if old.scenario_sha256 != new.scenario_sha256:
        note = (
            f"the scenario text differs from the recorded one (sha256 {old.scenario_sha256[:16]}... recorded, "
            f"{new.scenario_sha256[:16]}... now)"
        )
        if old_text is not None and new_text is not None:
            lines = list(
                difflib.unified_diff(
                    old_text.splitlines(),
                    new_text.splitlines(),
                    f"recorded {old.scenario_file}",
                    f"now {new.scenario_file}",
                    n=0,
                    lineterm="",
                )
            )
            if len(lines) > max_diff_lines:
                lines = lines[:max_diff_lines] + [f"... ({len(lines) - max_diff_lines} more diff lines)"]
            note += ":\n" + "\n".join("      " + ln for ln in lines)
        notes.append(note)
    gone = {f: h for f, h in old.fmus.items() if f not in new.fmus}
    came = {f: h for f, h in new.fmus.items() if f not in old.fmus}
    for f in sorted(set(old.fmus) & set(new.fmus)):
        if old.fmus[f] != new.fmus[f]:
            notes.append(
                f"FMU {f}: its sha256 differs from the recorded one (another file under the same name): "
                f"recorded {old.fmus[f]}, now {new.fmus[f]}"
            )
    if len(gone) == 1 and len(came) == 1:
        (f0, h0), (f1, h1) = next(iter(gone.items())), next(iter(came.items()))
        notes.append(f"FMU changed: the recording used {f0} (sha256 {h0}), these runs use {f1} (sha256 {h1})")
    else:
        notes += [f"FMU {f} (sha256 {h}) was used by the recording, not by these runs" for f, h in gone.items()]
        notes += [f"FMU {f} (sha256 {h}) is used by these runs, not by the recording" for f, h in came.items()]
    if old.log_format != new.log_format:
        notes.append(
            f"the log format differs: recorded in format {old.log_format}, these runs write format "
            f"{new.log_format} (topics or fields may differ for that reason alone)"
        )
    if old.estimators != new.estimators:
        notes.append(f"the estimators differ: recorded {', '.join(old.estimators)}; now {', '.join(new.estimators)}")
    if old.dcukf_version != new.dcukf_version:
        notes.append(f"recorded with dcukf {old.dcukf_version}, this is dcukf {new.dcukf_version}")
    return notes


def _scenario_text(log: LogData, file_name: str) -> str | None:
    raw = log.attachments.get(file_name)
    if raw is not None:
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            return None
    return log.metadata.get("scenario_text")


def _folder(directory: str | os.PathLike[str], name: str) -> Path:
    return Path(directory) / name


def _settings_changes(old: Manifest, new: Manifest) -> list[str]:
    """Why an existing set cannot stand for a recording with ``new``'s settings: runs, seed, duration or
    tolerances differ (provenance alone, such as the scenario text or an FMU's sha256, is no reason)."""
    reasons = []
    for key in ("seed", "runs", "duration", "rtol", "atol"):
        a, b = getattr(old, key), getattr(new, key)
        if a != b:
            reasons.append(f"{key} {a} recorded, {b} now")
    return reasons


def _write_set(folder: Path, logs: list[Path], manifest: Manifest) -> None:
    """Replace the set in ``folder``: each log and the manifest (last) written to a temporary name then moved
    in place; logs of runs beyond the new count are removed."""
    folder.mkdir(parents=True, exist_ok=True)
    for src, name in zip(logs, manifest.logs):
        tmp = folder / f".{name}.tmp"
        tmp.write_bytes(src.read_bytes())
        os.replace(tmp, folder / name)
    for stale in folder.glob("run*.mcap"):
        if stale.name not in manifest.logs:
            stale.unlink()
    tmp = folder / f".{MANIFEST}.tmp"
    tmp.write_text(manifest.to_json(), encoding="utf-8")
    os.replace(tmp, folder / MANIFEST)


# ------------------------------------------------------------------------------------------------ record
def record(
    scenario: Scenario | str | os.PathLike[str],
    directory: str | os.PathLike[str],
    *,
    runs: int | None = None,
    seed: int | None = None,
    duration: object | None = None,
    rtol: float = RTOL,
    atol: float = ATOL,
    keep_unchanged: bool = False,
) -> RecordResult:
    """Record the golden set of ``scenario`` (a Scenario, built-in name or TOML path) in
    ``<directory>/<scenario name>/``: K runs (``runs``, default the scenario's capped at ``MAX_RUNS``), seed
    ``seed`` (default the scenario's), ``duration`` [s] (default the scenario's capped at ``MAX_STEPS`` base
    periods), full logs, and the manifest with the tolerances ``rtol``/``atol`` a check will use.

    ``keep_unchanged``: when a set is already there with the same settings (runs, seed, duration, tolerances)
    and every new trace agrees with it within its tolerances, write nothing (``status == "unchanged"``); a
    changed scenario text, FMU sha256, log format or dcukf version alone is reported in ``notes`` and the set
    keeps the provenance it was recorded with.
    """
    sc = as_scenario(scenario)
    settings = default_settings(sc, runs=runs, seed=seed, duration=duration)
    folder = _folder(directory, sc.name)
    with tempfile.TemporaryDirectory(prefix="dcukf-golden-") as tmp:
        logs = _run(sc, settings, Path(tmp))
        new_log0 = read(logs[0])
        manifest = _manifest(sc, settings, new_log0, rtol, atol, len(logs))
        status, reasons, notes = ("recorded" if (folder / MANIFEST).exists() else "new"), [], []
        if keep_unchanged and (folder / MANIFEST).exists():
            try:
                old = Manifest.load(folder / MANIFEST)
                old_log0 = read(folder / old.logs[0])
                notes = provenance_notes(old, manifest, _scenario_text(old_log0, old.scenario_file), sc.text)
                reasons = _settings_changes(old, manifest)
                if not reasons:
                    for k, (new, name) in enumerate(zip(logs, old.logs)):
                        report = diff(
                            new_log0 if k == 0 else new,
                            old_log0 if k == 0 else folder / name,
                            rtol=old.rtol,
                            atol=old.atol,
                        )
                        if not report.ok:
                            first = report.first.describe() if report.first is not None else "differs"
                            reasons.append(f"run {k} moved beyond tolerance: {first}")
                            break
            except (DcukfError, OSError) as exc:  # unreadable manifest or golden log: rewrite the set
                reasons = [f"the existing set is unusable: {exc}"]
            if not reasons:
                return RecordResult(sc.name, folder, old, "unchanged", notes=notes)
            status = "changed"
        _write_set(folder, logs, manifest)
    return RecordResult(sc.name, folder, manifest, status, reasons, notes)


# ------------------------------------------------------------------------------------------------ check
def load_manifest(directory: str | os.PathLike[str], name: str) -> Manifest:
    """The manifest of the golden set of scenario ``name`` in ``directory``; GoldenError naming what is there
    when there is none."""
    folder = _folder(directory, name)
    path = folder / MANIFEST
    if not path.is_file():
        d = Path(directory)
        there = sorted(p.parent.name for p in d.glob(f"*/{MANIFEST}")) if d.is_dir() else []
        where = (
            f"golden sets there: {', '.join(there)}"
            if there
            else ("no golden set there" if d.is_dir() else "that folder does not exist")
        )
        raise GoldenError(
            f"no golden traces of scenario '{name}' in {d} (no {path}; {where}); record them with "
            f"'dcukf golden record SCENARIO --dir {d}'"
        )
    manifest = Manifest.load(path)
    if manifest.scenario != name:
        raise GoldenError(
            f"{path}: records scenario '{manifest.scenario}', not '{name}' (the folder of a golden "
            "set is named after its scenario)"
        )
    missing = [f for f in manifest.logs if not (folder / f).is_file()]
    if missing:
        raise GoldenError(
            f"{folder}: the manifest lists {', '.join(missing)}, which is not there; record the set "
            "again with 'dcukf golden record'"
        )
    return manifest


def check(
    scenario: Scenario | str | os.PathLike[str],
    directory: str | os.PathLike[str],
    *,
    rtol: float | None = None,
    atol: float | None = None,
    out: str | os.PathLike[str] | None = None,
) -> CheckResult:
    """Re-run ``scenario`` with the runs, seed and duration of its golden set in ``<directory>/<name>/`` and
    compare every topic of every run with the recorded logs at ``rtol``/``atol`` (default: the manifest's).
    ``out`` keeps the new runs there (``logs/run*.mcap``); by default they go to a temporary folder.
    Provenance changes (scenario text, FMU sha256, log format) are reported in ``notes``, never a reason to
    skip the comparison."""
    sc = as_scenario(scenario)
    manifest = load_manifest(directory, sc.name)
    folder = _folder(directory, sc.name)
    rtol = manifest.rtol if rtol is None else float(rtol)
    atol = manifest.atol if atol is None else float(atol)
    with tempfile.TemporaryDirectory(prefix="dcukf-golden-") as tmp:
        logs = _run(sc, manifest.settings(), Path(out) if out is not None else Path(tmp))
        reports: dict[int, DiffReport] = {}
        notes: list[str] = []
        for k, (new_path, name) in enumerate(zip(logs, manifest.logs)):
            new, golden = read(new_path), read(folder / name)
            if k == 0:
                now = _manifest(sc, manifest.settings(), new, rtol, atol, manifest.runs)
                notes = provenance_notes(manifest, now, _scenario_text(golden, manifest.scenario_file), sc.text)
            reports[k] = diff(new, golden, rtol=rtol, atol=atol)
    return CheckResult(sc.name, folder, manifest, rtol, atol, notes, reports)


def _causal_rank(topic: str) -> int:
    """Order of the topics within one tick: plant, then measurements, then filters, then anything else."""
    if topic == "/truth":
        return 0
    if topic.startswith("/sensors/"):
        return 1
    return 2 if topic.startswith("/estimators/") else 3


def _show(v: object) -> str:
    return repr(v) if isinstance(v, float) else str(v)

"""The ``dcukf`` command line: parses arguments and dispatches to library functions, nothing more."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from dcukf.commands.arguments import (
    names_list,
    non_negative_float,
    non_negative_int,
    path_error,
    port,
    positive_float,
    positive_int,
)
from dcukf.cosim.errors import ScenarioWarning
from dcukf.errors import DcukfError


def _cmd_fmu_build(args: argparse.Namespace) -> int:
    from dcukf.plants.build import build_fmu
    from dcukf.plants.registry import builtin_plants

    names = args.plants or sorted(builtin_plants())
    for name in names:
        for version in args.fmi_version or (2, 3):
            path = build_fmu(name, fmi_version=version, force=args.force)
            print(f"{name} FMI {version}.0: {path}")
    return 0


def _cmd_fmu_info(args: argparse.Namespace) -> int:
    from dcukf.plants.fmu_info import describe

    print(describe(args.path))
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from dcukf.cosim.config.files import list_builtin

    if args.json:
        from dcukf.commands.json_output import emit

        emit({"scenarios": [{"name": n, "description": d} for n, d in list_builtin()]})
        return 0
    for name, description in list_builtin():
        print(f"{name:28s} {description}")
    return 0


def _cmd_estimators(args: argparse.Namespace) -> int:
    from dcukf.commands.estimators import estimators_command

    return estimators_command(args.kinds, markdown=args.markdown, plugins=args.plugin, as_json=args.json)


def _cmd_run(args: argparse.Namespace) -> int:
    try:
        from dcukf.commands.run import run_command
    except KeyboardInterrupt as exc:  # Ctrl-C while loading: nothing ran
        from dcukf.commands.interrupted import report_interrupted

        return report_interrupted(exc)
    from dcukf.cosim.errors import CosimError

    if args.engine == "helics":
        given = [f"--{k}" for k in ("workers", "batch", "dask", "resume") if getattr(args, k)]
        if given:
            raise CosimError(
                f"{', '.join(given)}: not with --engine helics (one federation runs every run as one "
                f"lockstep batch); drop them, or use the embedded engine"
            )
    if args.live is None and args.live_wait is not None:
        raise CosimError("--live-wait holds the first tick for the live view's subscribers: give --live too")
    if args.engine != "helics":  # the scenario's [engine] kind may still be helics: run_command checks it
        args.helics_flags = [f"--{k}" for k in ("federates", "broker", "timeout") if getattr(args, k) is not None]
    return run_command(
        args.scenario,
        runs=args.runs,
        seed=args.seed,
        out=args.out,
        estimators=args.estimators,
        log=args.log,
        workers=args.workers,
        dask=args.dask,
        resume=args.resume,
        force=args.force,
        duration=args.duration,
        batch=args.batch,
        fail_on_divergence=args.fail_on_divergence,
        engine=args.engine,
        federates=args.federates,
        broker=args.broker,
        timeout=args.timeout,
        live=args.live,
        live_wait=args.live_wait or 0.0,
        helics_flags=getattr(args, "helics_flags", []),
        as_json=args.json,
    )


def _cmd_helics_broker(args: argparse.Namespace) -> int:
    from dcukf.commands.helics import broker_command

    return broker_command(federates=args.federates, address=args.address, timeout=args.timeout)


def _cmd_helics_federate(args: argparse.Namespace) -> int:
    from dcukf.commands.helics import federate_command

    overrides = dict(runs=args.runs, seed=args.seed, duration=args.duration, log=args.log, estimators=args.estimators)
    return federate_command(
        args.scenario,
        nodes=args.nodes,
        plant=args.plant,
        broker=args.broker,
        timeout=args.timeout,
        overrides=overrides,
        out=args.out,
    )


def _cmd_layout(args: argparse.Namespace) -> int:
    from dcukf.commands.layout import layout_command

    return layout_command(args.target, out=args.out)


JSON_HELP = "print the report as one strict JSON document (null for a value that does not exist)"

RUN_EPILOG = """exit status: 0 the campaign finished, including runs in which filters diverged (divergence is a
result: the summary counts it; --fail-on-divergence turns it into 1); 1 runs failed or their plant FMU
failed, or the disk filled up (finished runs kept: --resume once space is freed); 2 a bad scenario or argument; 130 interrupted (Ctrl-C: finished runs are kept, summary.json is
written and marked interrupted, --resume finishes the campaign); 143 / 129 the same for SIGTERM / SIGHUP."""


def _cmd_check(args: argparse.Namespace) -> int:
    from dcukf.commands.check import check_command

    return check_command(args.scenario, window=args.window, as_json=args.json)


def _cmd_inspect(args: argparse.Namespace) -> int:
    from dcukf.logs.inspect import scenario_text, summary, summary_data

    if args.json:
        from dcukf.commands.json_output import emit

        doc = summary_data(args.log)
        if args.scenario:
            doc["scenario_text"] = scenario_text(args.log)
        emit(doc)
        return 0
    print(scenario_text(args.log) if args.scenario else summary(args.log))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from dcukf.logs.export import export
    from dcukf.logs.outfiles import STDOUT

    report = export(args.log, args.topic, csv=args.csv, npz=args.npz)
    # with the table on standard output, the report goes to standard error
    print(report, file=sys.stderr if STDOUT in (args.csv, args.npz) else sys.stdout)
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from dcukf.logs.plot import plot_run

    for path in plot_run(args.log, args.out, estimators=args.estimators):
        print(path)
    return 0


def _cmd_diff(args: argparse.Namespace) -> int:
    from dcukf.logs.diff import diff

    report = diff(args.a, args.b, rtol=args.rtol, atol=args.atol, topics=args.topics)
    if args.json:
        from dcukf.commands.json_output import emit

        emit(report.to_dict())
    else:
        print(report.format())
    return 0 if report.ok else 1


def _cmd_golden_record(args: argparse.Namespace) -> int:
    from dcukf.commands.golden import record_command

    return record_command(
        args.scenarios,
        args.dir,
        runs=args.runs,
        seed=args.seed,
        duration=args.duration,
        rtol=args.rtol,
        atol=args.atol,
        keep_unchanged=args.keep_unchanged,
    )


def _cmd_golden_check(args: argparse.Namespace) -> int:
    from dcukf.commands.golden import check_command

    return check_command(
        args.scenarios, args.dir, rtol=args.rtol, atol=args.atol, out=args.out, verbose=args.verbose, as_json=args.json
    )


def _cmd_golden_update(args: argparse.Namespace) -> int:
    from dcukf.commands.golden import update_golden

    return update_golden(names=args.scenarios or None, directory=args.dir)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from dcukf.studies.reproduce import reproduce

    reproduce(
        out=Path(args.out), quick=args.quick, workers=args.workers, log=args.log, runs=args.runs, resume=args.resume
    )
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from dcukf.studies.sweep import study
    from dcukf.studies.sweep.definition import parse_cli_value

    try:
        study(
            args.name,
            args.scenarios or None,
            runs=args.runs,
            quick=args.quick,
            out=args.out,
            workers=args.workers,
            resume=args.resume,
            values=[parse_cli_value(v) for v in args.values] if args.values else None,
        )
    except KeyboardInterrupt as exc:  # the finished runs of every point are kept in --out
        from dcukf.commands.interrupted import report_interrupted

        return report_interrupted(exc, "rerun with --resume to keep the finished runs and run the rest")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with a usage error as one line (``dcukf run: error: ...; see dcukf run --help``), exit 2; its
    subcommand parsers are of this class too."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dcukf`` (every subcommand maps to one library function)."""
    from dcukf import __version__

    p = _Parser(prog="dcukf", description="Multi-rate distributed UKFs on FMU plants.")
    p.add_argument("--version", action="version", version=f"dcukf {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    fmu = sub.add_parser("fmu", help="build or describe FMUs").add_subparsers(dest="fmu_command", required=True)
    b = fmu.add_parser("build", help="build the built-in plant FMUs into the fmus/ cache")
    b.add_argument("plants", nargs="*", help="plant names (default: all)")
    b.add_argument("--fmi-version", type=int, choices=(2, 3), action="append")
    b.add_argument("--force", action="store_true", help="rebuild even if cached")
    b.set_defaults(func=_cmd_fmu_build)
    i = fmu.add_parser("info", help="print an FMU's interfaces, variables and parameters")
    i.add_argument("path")
    i.set_defaults(func=_cmd_fmu_info)

    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.add_argument("--json", action="store_true", help=JSON_HELP)
    s.set_defaults(func=_cmd_scenarios)

    es = sub.add_parser(
        "estimators",
        help="list the estimator kinds (doc, capabilities, options), fusion rules, "
        "process models and link models, plugins included",
    )
    es.add_argument("kinds", nargs="*", help="only these kinds (default: all, and the other registries)")
    es.add_argument("--markdown", action="store_true", help="print the tables of docs/scenarios.md")
    es.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE",
        help="import this plugin module first (the working directory searched first; repeatable); "
        "installed plugins (entry-point group dcukf.plugins) are always loaded",
    )
    es.add_argument("--json", action="store_true", help=JSON_HELP)
    es.set_defaults(func=_cmd_estimators)

    r = sub.add_parser("run", help="run a scenario (built-in name or TOML path)", epilog=RUN_EPILOG)
    r.add_argument("scenario")
    r.add_argument("--runs", type=positive_int)
    r.add_argument("--seed", type=non_negative_int)
    r.add_argument(
        "--out",
        default=None,
        help="output folder (default runs/<scenario>); one that already holds runs needs --resume or --force",
    )
    r.add_argument("--estimators", type=names_list, help="comma-separated subset of the scenario's estimator names")
    r.add_argument(
        "--log",
        metavar="LEVEL",
        help="what the MCAP logs hold: full (default), estimates (no diagnostics), none; full/K or "
        "estimates/K: every K-th tick only (docs/log-format.md lists the size of each)",
    )
    r.add_argument("--duration", type=str, help="override the simulated duration [s]")
    r.add_argument("--workers", type=positive_int, default=None, help="local worker processes (default: cores)")
    r.add_argument(
        "--batch",
        type=positive_int,
        default=None,
        help="runs per lockstep batch (default: the runs split over the workers, at most 50, fewer "
        "when the batches would not fit in memory)",
    )
    r.add_argument("--dask", default=None, help="Dask scheduler address, or 'local' for a LocalCluster")
    again = r.add_mutually_exclusive_group()
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue the campaign in --out: skip its finished runs (they must have been made "
        "with the same scenario, seed, duration, estimators, log level and dcukf version; "
        "--runs may change)",
    )
    again.add_argument(
        "--force", action="store_true", help="delete the runs, logs and summary an earlier campaign left in --out first"
    )
    r.add_argument(
        "--fail-on-divergence",
        action="store_true",
        help="exit 1 when a filter diverged in any run (by default divergence is a result: exit 0)",
    )
    r.add_argument(
        "--engine",
        choices=("embedded", "helics"),
        default=None,
        help="embedded master (default) or HELICS federates in separate processes (needs dcukf[helics]; "
        "default: the scenario's [engine] kind)",
    )
    r.add_argument(
        "--federates",
        type=positive_int,
        default=None,
        help="HELICS: filter federates, each a group of nodes (default: one per node)",
    )
    r.add_argument("--broker", default=None, help="HELICS: join this broker (tcp://HOST:PORT) instead of starting one")
    r.add_argument(
        "--timeout", type=positive_float, default=None, help="HELICS: longest wait for any step [s] (default 30)"
    )
    r.add_argument(
        "--json",
        action="store_true",
        help="print the summary (the document of summary.json) as JSON on standard output instead of "
        "the table; the other lines go to standard error",
    )
    r.set_defaults(func=_cmd_run)

    hx = sub.add_parser(
        "helics", help="start the parts of a HELICS federation by hand (needs dcukf[helics])"
    ).add_subparsers(dest="helics_command", required=True)
    hb = hx.add_parser("broker", help="run a HELICS broker until its federates finish")
    hb.add_argument(
        "--federates",
        type=positive_int,
        required=True,
        help="federates that will join: the filter federates + 1 (the plant federate)",
    )
    hb.add_argument("--address", default="tcp://127.0.0.1:23404", help="listen here (default tcp://127.0.0.1:23404)")
    hb.add_argument("--timeout", type=positive_float, default=30.0, help="connection timeout [s]")
    hb.set_defaults(func=_cmd_helics_broker)
    hf = hx.add_parser("federate", help="run one federate of a scenario: the filter federate of --nodes, or --plant")
    hf.add_argument("scenario")
    who = hf.add_mutually_exclusive_group(required=True)
    who.add_argument("--nodes", help="comma-separated node ids this filter federate holds, e.g. 1,2")
    who.add_argument("--plant", action="store_true", help="the plant federate (FMU, logs, summary)")
    hf.add_argument(
        "--broker",
        default=None,
        help="broker address (default: the scenario's [engine] broker, else tcp://127.0.0.1:23404)",
    )
    hf.add_argument("--timeout", type=positive_float, default=None, help="longest wait for any step [s] (default 30)")
    hf.add_argument("--out", default=None, help="plant: output folder (default runs/<scenario>)")
    hf.add_argument("--runs", type=positive_int)
    hf.add_argument("--seed", type=non_negative_int)
    hf.add_argument("--duration", type=str)
    hf.add_argument("--estimators", type=names_list)
    hf.add_argument("--log", choices=("full", "estimates", "none"))
    hf.set_defaults(func=_cmd_helics_federate)
    r.add_argument(
        "--live",
        type=port,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the running batch to Foxglove over its WebSocket protocol on 127.0.0.1:PORT "
        "(default 8765; needs dcukf[live]); the campaign then runs in this process",
    )
    r.add_argument(
        "--live-wait",
        type=non_negative_float,
        default=None,
        metavar="SECONDS",
        help="with --live: hold the first tick until every channel has a subscriber, at most SECONDS",
    )

    lay = sub.add_parser("layout", help="print the Foxglove layout of a scenario or an MCAP log")
    lay.add_argument("target", metavar="SCENARIO_OR_LOG", help="built-in scenario name, TOML path or .mcap log")
    lay.add_argument("--out", default=None, metavar="FILE", help="write the layout to FILE instead of standard output")
    lay.set_defaults(func=_cmd_layout)

    c = sub.add_parser("check", help="print detectability figures of a scenario without running it")
    c.add_argument("scenario")
    c.add_argument("--window", type=positive_int, default=8, help="Gramian window N [ticks]")
    c.add_argument("--json", action="store_true", help=JSON_HELP)
    c.set_defaults(func=_cmd_check)

    ins = sub.add_parser("inspect", help="summarize an MCAP log")
    ins.add_argument("log")
    ins.add_argument("--scenario", action="store_true", help="print the embedded scenario file")
    ins.add_argument("--json", action="store_true", help=JSON_HELP + " (with --scenario: its text included)")
    ins.set_defaults(func=_cmd_inspect)

    e = sub.add_parser("export", help="export signals of a log as CSV or NPZ")
    e.add_argument("log")
    e.add_argument("--topic", required=True, help="topic or glob pattern")
    e.add_argument(
        "--csv",
        metavar="FILE",
        help="write the table as CSV to FILE ('-': standard output; missing folders are created)",
    )
    e.add_argument(
        "--npz",
        metavar="FILE",
        help="write the table as compressed NPZ to FILE ('-': the bytes to standard output, "
        "refused on a terminal; missing folders are created)",
    )
    e.set_defaults(func=_cmd_export)

    pl = sub.add_parser("plot", help="plot errors, ±3σ bands and NIS of a log")
    pl.add_argument("log")
    pl.add_argument(
        "--estimators", type=names_list, help="comma-separated subset of the log's estimators (default: all)"
    )
    pl.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="figure file; its suffix sets the format: .png, .svg or .pdf. With several "
        "estimators one file each, FILE's stem + .<estimator> + suffix (p.svg -> "
        "p.isolated.svg, ...); missing folders are created",
    )
    pl.set_defaults(func=_cmd_plot)

    d = sub.add_parser("diff", help="compare two logs signal by signal (exit 1 if they differ)")
    d.add_argument("a")
    d.add_argument("b")
    d.add_argument("--rtol", type=non_negative_float, default=1e-9)
    d.add_argument("--atol", type=non_negative_float, default=1e-12)
    d.add_argument("--topics", nargs="*")
    d.add_argument("--json", action="store_true", help=JSON_HELP)
    d.set_defaults(func=_cmd_diff)

    g = sub.add_parser("golden", help="golden traces: record a scenario's runs, check them later").add_subparsers(
        dest="golden_command", required=True
    )
    gr = g.add_parser("record", help="record the golden traces of scenarios (built-in names or TOML paths)")
    gr.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    gr.add_argument("--dir", required=True, help="golden folder; each scenario's set goes to DIR/<scenario name>/")
    gr.add_argument("--runs", type=positive_int, help="runs to record (default: the scenario's, at most 2)")
    gr.add_argument("--seed", type=non_negative_int, help="root seed (default: the scenario's)")
    gr.add_argument(
        "--duration", type=str, help="simulated time [s] (default: the scenario's, at most 50 base periods)"
    )
    gr.add_argument(
        "--rtol", type=non_negative_float, default=1e-6, help="relative tolerance a check uses (default 1e-6)"
    )
    gr.add_argument(
        "--atol", type=non_negative_float, default=1e-9, help="absolute tolerance a check uses (default 1e-9)"
    )
    gr.add_argument(
        "--keep-unchanged",
        action="store_true",
        help="leave a set untouched when its runs, seed, duration and tolerances are the same and its "
        "traces agree within tolerance (other changes, e.g. of an FMU's sha256, are reported)",
    )
    gr.set_defaults(func=_cmd_golden_record)
    gc = g.add_parser("check", help="re-run scenarios and compare with their golden traces (exit 1 if they differ)")
    gc.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    gc.add_argument("--dir", required=True, help="golden folder given to 'golden record'")
    gc.add_argument(
        "--rtol", type=non_negative_float, default=None, help="relative tolerance (default: the manifest's)"
    )
    gc.add_argument(
        "--atol", type=non_negative_float, default=None, help="absolute tolerance (default: the manifest's)"
    )
    gc.add_argument("--out", default=None, help="keep the new runs' logs here (default: a temporary folder)")
    gc.add_argument("-v", "--verbose", action="store_true", help="print every differing run's per-topic report")
    gc.add_argument("--json", action="store_true", help=JSON_HELP)
    gc.set_defaults(func=_cmd_golden_check)
    gu = g.add_parser("update", help="re-record dcukf's own fixtures in tests/golden/ (only those that changed)")
    gu.add_argument("scenarios", nargs="*", help="built-in scenario names (default: all)")
    gu.add_argument("--dir", default=None, help="another folder than the checkout's tests/golden/")
    gu.set_defaults(func=_cmd_golden_update)

    rp = sub.add_parser("reproduce", help="reproduce the paper's studies into a report")
    rp.add_argument("--out", default="reproduction")
    rp.add_argument("--quick", action="store_true", help="a reduced version (few runs), for CI")
    rp.add_argument("--workers", type=positive_int, default=None)
    rp.add_argument("--log", choices=("full", "estimates", "none"), default="full", help="MCAP log level of every run")
    rp.add_argument(
        "--runs",
        type=positive_int,
        default=None,
        metavar="K",
        help="runs of every campaign (default: the paper's 30 for B1, 20 for B2)",
    )
    rp.add_argument(
        "--resume",
        action="store_true",
        help="keep the run records a previous reproduction left in --out; run only the missing ones",
    )
    rp.set_defaults(func=_cmd_reproduce)

    st = sub.add_parser(
        "study",
        help="sweep a scenario key (delays, switching, fusion weights, loss, ...) and "
        "report RMSE, divergences and NEES against it",
    )
    st.add_argument(
        "name",
        metavar="STUDY",
        help="built-in study (scenarios/studies/: delays, switching, weights, loss) or a path to a study TOML file",
    )
    st.add_argument(
        "scenarios", nargs="*", metavar="SCENARIO", help="built-in scenario names or TOML paths (default: the study's)"
    )
    st.add_argument(
        "--runs", type=positive_int, default=None, metavar="K", help="runs per point (>= 2; default: the study's)"
    )
    st.add_argument(
        "--values",
        nargs="+",
        default=None,
        metavar="V",
        help="swept values instead of the study's, each read as a TOML value (2, 0.5, true) or "
        "else as a string (ci_det)",
    )
    st.add_argument("--quick", action="store_true", help="the study's [quick] runs and duration, for CI")
    st.add_argument("--out", default=None, help="output folder (default studies/<name>)")
    st.add_argument("--workers", type=positive_int, default=None, help="local worker processes (default: cores)")
    st.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs an earlier study left in --out for the same variants; run only the missing ones",
    )
    st.set_defaults(func=_cmd_study)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dcukf`` console script; returns the exit code."""
    from dcukf.cosim.campaign.signals import stop_signals_as_interrupt

    args = build_parser().parse_args(argv)
    _warned.clear()  # each text once per command
    with warnings.catch_warnings(), stop_signals_as_interrupt():
        warnings.simplefilter("always", ScenarioWarning)
        warnings.showwarning = _one_line_warning
        try:
            return int(args.func(args) or 0)
        except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM or SIGHUP (signals.stop_signals_as_interrupt)
            from dcukf.commands.interrupted import report_interrupted

            return report_interrupted(exc)
        except DcukfError as exc:
            print(f"dcukf: error: {exc}", file=sys.stderr)
            return 2
        except BrokenPipeError:  # the reader of our output went away (`dcukf inspect LOG | head`)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush does not fail again
            return 128 + signal.SIGPIPE
        except OSError as exc:  # a path that cannot be made, read or written: one line, no traceback
            print(f"dcukf: error: {path_error(exc)}", file=sys.stderr)
            return 2
        except Exception as exc:  # a bug of ours: still one line (DCUKF_TRACEBACK=1 shows where)
            if os.environ.get("DCUKF_TRACEBACK"):
                raise
            print(
                f"dcukf: internal error: {type(exc).__name__}: {exc} (please report it; set DCUKF_TRACEBACK=1 "
                f"for the traceback)",
                file=sys.stderr,
            )
            return 1


_warned: set[str] = set()


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """dcukf's own warnings as one line each, each text once (a scenario is loaded more than once on its way
    to the campaign); others in Python's usual form."""
    if issubclass(category, ScenarioWarning):
        text = f"dcukf: warning: {message}"
        if text not in _warned:
            _warned.add(text)
            print(text, file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line), file=sys.stderr, end="")


if __name__ == "__main__":
    sys.exit(main())

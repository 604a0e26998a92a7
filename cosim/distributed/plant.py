"""The plant federate: the truth FMU of B runs on the base grid, publishing each sensor's samples at its
sampling ticks, and the federation's observer: it receives every filter federate's per-tick report and
hands the tick to the same observers as the embedded master (``ResultStore``, ``LogWriter``, any other),
so the logs are the same MCAP files, written by one process (no merge step).

It is built from the embedded master's parts: the run's streams (``cosim.run.streams``: the same
SeedSequence per run and source), the sampling (``cosim.run.sampling``), the divergence watch
(``cosim.run.divergence``) and the observers (``cosim.run.observers``), called in the master's order per
tick: plant-failure events, truth, sensors, then each estimator (in the scenario's order) with its
divergence and numerical-failure events; the timed scenario events (``cosim.run.events``) are set on the FMU
and announced before each step, as in the master. A tick is handed over once every report of it has
arrived, at the plant's grant of the next tick's time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dcukf.cosim.core.links import MessageCounter
from dcukf.cosim.distributed import codec
from dcukf.cosim.distributed.plan import PLANT_FEDERATE, REPORT_ENDPOINT, Timeline, sensor_key
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.assembly import RunSetup
from dcukf.cosim.run.divergence import DivergenceWatch, announce
from dcukf.cosim.run.interruption import interruption
from dcukf.cosim.run.observers import BatchResult, EstimatorTick, Observer, Observers, ResultStore
from dcukf.cosim.run.sampling import Sampling


@dataclass
class FederationStats:
    """What only the federation knows: ``federates`` (name -> nodes), per estimator and directed link
    ``'j|l'`` the age in ticks of every fused neighbour message by tick (``ages[name][link]``: list of
    (tick, age)), and the wall time spent waiting for HELICS grants (``wait_s``)."""

    federates: dict[str, list[int]] = field(default_factory=dict)
    ages: dict[str, dict[str, list[tuple[int, int]]]] = field(default_factory=dict)
    wait_s: float = 0.0


class _Tick:
    """What the plant saw at one tick, held until the filter federates' reports of it arrive."""

    def __init__(
        self, tick: int, events: list, x: np.ndarray, w: np.ndarray, samples: dict, clean: dict, connections: np.ndarray
    ):
        self.tick, self.events, self.x, self.w, self.samples, self.clean = tick, events, x, w, samples, clean
        self.connections = connections


def run_plant_federate(
    setup: RunSetup,
    runs: Sequence[int],
    broker: str,
    *,
    timeout: float,
    log_dir: Path | None = None,
    log_level: str | None = None,
    keep: Sequence[str] = (),
    progress: Callable[[int], None] | None = None,
    observers: Sequence[Observer] = (),
    check: Callable[[], None] | None = None,
) -> tuple[BatchResult, FederationStats]:
    """Run the plant federate of ``runs`` (one lockstep batch) in the federation at ``broker``; returns the
    batch's results (as ``run_batch`` does) and the federation's statistics. Every log is finalized whatever
    happens; a failure anywhere in the federation stops the run with a ``CosimError`` naming the federate.
    ``check`` is called while waiting (e.g. to notice a filter process that died)."""
    from dcukf.cosim.distributed import hx
    from dcukf.cosim.run.log_writer import LogWriter

    sc = setup.scenario
    runs = list(runs)
    B, T, n = len(runs), sc.grid.ticks, sc.n
    level = log_level or sc.log
    streams = setup.streams(runs)
    sampling = Sampling(setup.sensors, T)
    events_of_scenario = setup.scenario_events()
    order = {spec.name: [b.node for b in spec.build_blocks(1)] for spec in setup.estimators}
    rounds = max((b.rounds for spec in setup.estimators for b in spec.build_blocks(1)), default=0)
    tl = Timeline(sc.grid.delta_ns, rounds, T)
    store = ResultStore(runs, T, n, order, keep)
    result = store.result
    result.wall = {spec.name: 0.0 for spec in setup.estimators}
    writer = LogWriter(setup, runs, log_dir, level) if (log_dir is not None and level != "none") else None
    obs = Observers([store, *([writer] if writer else []), *observers])
    watch = DivergenceWatch(setup.metrics, B, {name: len(nodes) for name, nodes in order.items()})
    stats = FederationStats(ages={name: {} for name in order})
    links = setup.network.directed_links()
    timing = result.timing = {"plant": 0.0, "messaging": 0.0, "logging": 0.0, "wait": 0.0, "startup": 0.0, "total": 0.0}
    clock = time.perf_counter
    loop_start = clock()
    tick = 0
    plant = None
    fed = None

    def hand_over(seen: _Tick, reports: Mapping[str, dict]) -> None:
        """Give tick ``seen.tick`` to the observers, in the embedded master's order."""
        t = seen.tick
        for b, text in seen.events:
            obs.event(b, t, text, "error")
        t0 = clock()
        obs.truth(t, seen.x, seen.w, u)
        if plant.connection_names:
            obs.plant(t, plant.connection_names, plant.connection_units, seen.connections)
        obs.sensors(t, seen.samples, seen.clean)
        timing["logging"] += clock() - t0
        for name, nodes in order.items():
            t0 = clock()
            index = {node: i for i, node in enumerate(nodes)}
            L = len(nodes)
            x = np.full((B, L, n), np.nan)
            P = np.full((B, L, n, n), np.nan)
            div = np.zeros((B, L), dtype=bool)
            scalars = np.zeros(L)
            diags: list[dict] = [{} for _ in range(L)]
            counter = MessageCounter(links, B)
            failures: list[list] = []
            sent: dict[int, int] = {}
            for rep in reports.values():
                part = rep["estimators"][name]
                if not part["nodes"]:
                    continue
                cols = [index[node] for node in part["nodes"]]
                x[:, cols], P[:, cols], div[:, cols] = part["x"], part["P"], part["diverged"]
                scalars[cols] = part["scalars"]
                if part["diagnostics"] is not None:
                    for c, d in zip(cols, part["diagnostics"]):
                        diags[c] = d
                failures += part["failures"]
                result.wall[name] += part["wall"]
                for key, count in part["sent"].items():
                    sent[int(key)] = sent.get(int(key), 0) + int(count)
                for key, d in part["delivered"].items():
                    j, l = map(int, key.split("|"))
                    delivered, lost = counter.delivered[(j, l)], counter.lost[(j, l)]  # rows: in place
                    delivered += d
                    lost += part["lost"][key]
                for key, ages in part["ages"].items():
                    stats.ages[name].setdefault(key, []).extend((t, int(a)) for a in ages)
            for j, l in links:  # what a HELICS filter dropped or is still delaying: sent, not fused
                lost = counter.lost[(j, l)]
                lost += np.maximum(sent.get(j, 0) - counter.delivered[(j, l)] - lost, 0)
            counter.age_array[counter.delivered_array > 0] = 0  # what arrived is fused in the tick it was sent
            step = EstimatorTick(
                name=name,
                nodes=list(nodes),
                x=x,
                P=P,
                diverged=div,
                exceeded=watch.check(name, t, x, seen.x),
                scalars=scalars,
                diagnostics=diags,
                counter=counter,
            )
            t1 = clock()
            timing["messaging"] += t1 - t0
            obs.estimator(t, step)
            announce(obs, watch, t, step, sorted(failures, key=lambda f: index[f[0]]))
            timing["logging"] += clock() - t1
        if progress is not None:
            progress(B)

    def reports_of(t: int, inbox: dict[int, dict[str, dict]]) -> dict[str, dict]:
        for data, _, _ in fed.receive(report_ep):
            rep = codec.decode(data)
            inbox.setdefault(int(rep["tick"]), {})[rep["federate"]] = rep
        got = inbox.pop(t, {})
        if t == 0:
            _check_federation(setup, runs, got, stats)
        missing = [name for name in stats.federates if name not in got]
        if missing:
            raise CosimError(
                f"no report of tick {t} from the filter federate(s) {', '.join(missing)}: they left "
                f"the federation early (see their output)"
            )
        return got

    try:
        plant = setup.plant(B)
        fed = hx.Federate(PLANT_FEDERATE, broker, timeout)
        report_ep = fed.endpoint(REPORT_ENDPOINT)
        pubs = {s.name: fed.publication(sensor_key(s.name)) for s in setup.sensors}
        plant.reset(streams.x0)
        u = setup.known_inputs(B)
        t0 = clock()
        fed.enter(check)
        timing["wait"] += clock() - t0
        timing["startup"] = clock() - loop_start  # until every federate had joined
        inbox: dict[int, dict[str, dict]] = {}
        held: _Tick | None = None
        for tick in range(T):
            if tick > 0:
                t0 = clock()
                fed.request(tl.at(tick, 0), f"tick {tick}: waiting for the reports of tick {tick - 1}", check)
                timing["wait"] += clock() - t0
                hand_over(held, reports_of(tick - 1, inbox))
            t0 = clock()
            if tick > 0:
                for text, fields in events_of_scenario.step_commencing(tick - 1, plant):  # as the master does
                    obs.event_in_every_run(B, tick - 1, text, "scenario", **fields)
                plant.step(tick, streams.process(tick - 1))
            timing["plant"] += clock() - t0
            events = [(f.run, f.message(plant.name)) for f in plant.failures]
            plant.failures.clear()
            samples, clean = sampling.frames(tick, plant.y, streams.sensor(tick), ~plant.failed)
            for name in samples:
                fed.publish(pubs[name], samples[name].ravel())
            held = _Tick(
                tick, events, plant.x.copy(), streams.process(tick), samples, clean, plant.connection_values.copy()
            )
        t0 = clock()
        fed.request(tl.end, f"the end: waiting for the reports of tick {T - 1}", check)
        timing["wait"] += clock() - t0
        hand_over(held, reports_of(T - 1, inbox))
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM or SIGHUP: the text names the signal
        obs.stopped(f"{interruption(exc)} at tick {tick}", tick)
        if fed is not None:
            fed.error(f"the plant federate was {interruption(exc)} at tick {tick}")
        raise
    except BaseException as exc:
        text = str(exc) if isinstance(exc, CosimError) else f"{type(exc).__name__}: {exc}"
        obs.stopped(f"stopped at tick {tick}: {text}", tick)
        if fed is not None:
            fed.error(f"the plant federate stopped at tick {tick}: {text}")
        raise
    finally:
        timing["total"] = clock() - loop_start
        stats.wait_s = timing["wait"]
        if plant is not None:
            result.plant_failed = plant.failed.copy()
        else:
            result.plant_failed = np.zeros(B, dtype=bool)
        obs.close()
        result.logs = writer.paths if writer else []
        if fed is not None:
            fed.close()
    return result, stats


def _check_federation(
    setup: RunSetup, runs: Sequence[int], reports: Mapping[str, dict], stats: FederationStats
) -> None:
    """The first reports: every filter federate runs this scenario and these runs, and together they hold
    every node exactly once."""
    sc = setup.scenario
    held: dict[int, str] = {}
    for name, rep in reports.items():
        info = rep.get("scenario", {})
        if (
            info.get("hash") != sc.hash
            or list(info.get("runs", [])) != list(runs)
            or info.get("ticks") != sc.grid.ticks
            or dict(info.get("overrides", {})) != _plain(sc.overrides)
        ):
            raise CosimError(
                f"filter federate '{name}' runs scenario '{info.get('name')}' (sha256 "
                f"{str(info.get('hash'))[:12]}, runs {info.get('runs')}, {info.get('ticks')} ticks, "
                f"overrides {info.get('overrides')}), but the plant federate runs '{sc.name}' (sha256 "
                f"{sc.hash[:12]}, runs {list(runs)}, {sc.grid.ticks} ticks, overrides "
                f"{_plain(sc.overrides)}); start every federate with the same scenario file and options"
            )
        for node in rep["nodes"]:
            if node in held:
                raise CosimError(f"node {node} is held by two filter federates, '{held[node]}' and '{name}'")
            held[node] = name
        stats.federates[name] = list(rep["nodes"])
    missing = [v for v in sc.nodes if v not in held]
    if missing:
        raise CosimError(
            f"no filter federate holds node(s) {missing} of scenario '{sc.name}'; start "
            f"`dcukf helics federate {sc.name} --nodes {','.join(map(str, missing))}` too"
        )


def _plain(overrides: Mapping) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in overrides.items()}

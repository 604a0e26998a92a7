"""The co-simulation master: advances a batch of B Monte Carlo runs in lockstep on the base grid.

One base tick n (t = nΔ), see ``docs/architecture.md``:
1. plant: the process-noise inputs w_{n-1} are set and every Co-Simulation FMU instance steps (n-1)Δ -> nΔ
   (tick 0 is the initial state);
2. sensors that sample at n add their noise to the FMU outputs;
3. every estimator's node group predicts (n > 0), updates the nodes whose sensors sampled and runs the
   exchange rounds its estimator asks for, messages travelling over one-hop links through the link model
   (``cosim.run.exchange``: one (n_links, B) mask per tick, gathered into each group's neighbour table; a
   delayed link model also gives each message's age, ``cosim.run.delayed``);
4. every signal goes to the observers (``cosim.run.observers``): the result store, one MCAP file per run
   (``LogWriter``), any other.

Manipulators (``cosim.run.manipulators``) may change the tick: a time-varying graph
(``cosim.run.topology_schedule``: links whose edge is down deliver nothing, absent nodes rejoin from their
prior, weights recomputed on the edges that are up). The divergence watch (``cosim.run.divergence``) judges
every estimator tick against the truth. Every estimator of a run sees the same truth, initial estimates and
measurement noise; run k draws all its randomness from its own streams (``cosim.run.streams``), so it is
identical whatever the batch size. The HELICS engine (``cosim.distributed``) is built from the same parts.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Iterator, MutableMapping, Sequence
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

from dcukf.cosim.run.assembly import RunSetup
from dcukf.cosim.run.divergence import DivergenceWatch, announce
from dcukf.cosim.run.estimator_run import EstimatorRun
from dcukf.cosim.run.exchange import exchange_for
from dcukf.cosim.run.interruption import interruption
from dcukf.cosim.run.observers import BatchResult, Observer, Observers, ResultStore
from dcukf.cosim.run.sampling import Sampling


def run_batch(
    setup: RunSetup,
    runs: Sequence[int],
    *,
    log_dir: Path | None = None,
    log_level: str | None = None,
    keep: Sequence[str] = (),
    progress: Callable[[int], None] | None = None,
    observers: Sequence[Observer] = (),
    states: Collection[str] | None = None,
) -> BatchResult:
    """Simulate runs ``runs`` in lockstep and return their results; write one MCAP file per run to
    ``log_dir`` (unless the log level is ``none``). Every log is finalized whatever happens.

    ``keep``: diagnostics keys (e.g. ``F``, ``J``) stored for every tick (``ResultStore``). ``observers``:
    more observers of the loop (e.g. a live viewer), called after the result store and the log writer.
    ``states``: the estimators whose x and P the result store keeps for every tick (None: all).
    Each estimator is one node group (``blocks.estimators.group``): no Python loop over nodes in the tick."""
    from dcukf.cosim.run.log_writer import LogWriter  # logging stays behind one seam

    runs = list(runs)
    B, T, level = len(runs), setup.ticks, log_level or setup.log_level
    streams = setup.streams(runs)
    groups = [(spec, spec.build(B)) for spec in setup.estimators]
    store = ResultStore(runs, T, setup.n, {spec.name: list(g.nodes) for spec, g in groups}, keep, states)
    result = store.result
    writer = LogWriter(setup, runs, log_dir, level) if (log_dir is not None and level != "none") else None
    obs = Observers([store, *([writer] if writer else []), *observers])
    timing = result.timing = {"plant": 0.0, "messaging": 0.0, "logging": 0.0, "total": 0.0}
    links = setup.network.start(B, streams.links)
    estimators = [
        EstimatorRun(spec.name, g, exchange_for(g, spec.kind, setup.network.directed_links(), links, timing))
        for spec, g in groups
    ]
    manipulator = setup.manipulators(streams, groups, {e.name: e.exchange.table for e in estimators})
    watch = DivergenceWatch(setup.metrics, B, {e.name: len(e.nodes) for e in estimators})
    sampling, plant, u = Sampling(setup.sensors, T), setup.plant(B), setup.known_inputs(B)
    timed, tick, start = stopwatch(timing), 0, time.perf_counter()
    try:
        plant.reset(streams.x0)
        for tick in range(T):
            with timed("plant"):
                advance_plant(plant, tick, streams, manipulator, obs)
            samples, clean = sampling.frames(tick, plant.y, streams.sensor(tick), ~plant.failed)
            with timed("logging"):
                obs.truth(tick, plant.x, streams.process(tick), u)  # w: the noise held over [tΔ, (t+1)Δ)
                if plant.connection_names:
                    obs.plant(tick, plant.connection_names, plant.connection_units, plant.connection_values)
                obs.sensors(tick, samples, clean)
            up = manipulator.links_up(tick)
            for est in estimators:
                step = est.tick(tick, u, samples, up, manipulator, watch, plant.x)
                with timed("logging"):
                    obs.estimator(tick, step)
                    announce(obs, watch, tick, step, est.failures())
            if progress is not None:
                progress(1)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM or SIGHUP: the text names the signal
        obs.stopped(f"{interruption(exc)} at tick {tick}", tick)
        raise
    except BaseException as exc:
        obs.stopped(f"stopped at tick {tick} by {type(exc).__name__}: {exc}", tick)
        raise
    finally:
        timing["total"] = time.perf_counter() - start
        result.wall = {e.name: e.wall for e in estimators}
        result.plant_failed = plant.failed.copy()
        obs.close()
        result.logs = writer.paths if writer else []
    return result


def advance_plant(plant, tick: int, streams, manipulator, obs: Observers) -> None:
    """Bring the plant of the batch to tick ``tick`` (tick 0: the initial state): the manipulators' changes at
    the step's start (e.g. a timed event, logged in every run), then the step from ``tick - 1`` with the process
    noise held over it; a run whose plant failed gets its error event (its log is finalized before this tick)."""
    if tick > 0:
        for text, fields in manipulator.step_commencing(tick - 1, plant):
            obs.event_in_every_run(plant.batch, tick - 1, text, "scenario", **fields)
        plant.step(tick, streams.process(tick - 1))
    for f in plant.failures:
        obs.event(f.run, f.tick, f.message(plant.name), "error")
    plant.failures.clear()


def stopwatch(timing: MutableMapping[str, float]) -> Callable[[str], AbstractContextManager[None]]:
    """``with timed(part):`` adds the seconds spent in the block to ``timing[part]``."""

    @contextmanager
    def timed(part: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            timing[part] += time.perf_counter() - t0

    return timed

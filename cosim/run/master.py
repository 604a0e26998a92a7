"""The co-simulation master: advances a batch of B Monte Carlo runs in lockstep on the base grid.

One base tick n (t = nΔ), see ``docs/architecture.md``:
1. plant: the process-noise inputs w_{n-1} are set and every Co-Simulation FMU instance steps (n-1)Δ -> nΔ
   (tick 0 is the initial state);
2. sensors that sample at n add their noise to the FMU outputs;
3. every estimator's node group predicts (n > 0), updates the nodes whose sensors sampled and runs the
   exchange rounds its estimator asks for, messages travelling over one-hop links through the link model
   (one (n_links, B) mask per tick, gathered into each group's neighbour table; a delayed link model also
   gives each message's age, ``cosim.run.delayed``); on a time-varying graph (``cosim.core.topology``) the
   links whose edge is down deliver nothing, absent nodes rejoin from their prior, and the combination
   weights are recomputed on the edges that are up;
4. every signal goes to the observers: the result store, one MCAP file per run (``LogWriter``), any other.

Every estimator of a run sees the same truth, initial estimates and measurement noise. Run k draws all its
randomness from ``SeedSequence(seed, spawn_key=(k, source))`` so it is identical whatever the batch size.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from dcukf.blocks.estimators import estimator_kind
from dcukf.blocks.ports import SampleFrame, SensorLayout
from dcukf.cosim.core.links import MessageCounter
from dcukf.cosim.run.assembly import RunSetup
from dcukf.cosim.run.delayed import DelayedExchange
from dcukf.cosim.run.observers import BatchResult, EstimatorTick, Observer, ResultStore
from dcukf.quotient import projector

# Indices of the per-run random sources (docs/architecture.md, "Seeding").
SOURCE_X0, SOURCE_PROCESS, SOURCE_SENSOR, SOURCE_LINKS = 0, 1, 10, 100
SOURCE_TOPOLOGY = 200   # the edge draws of a random time-varying graph (cosim.core.topology)


def run_streams(seed: int, run: int, source: int) -> np.random.Generator:
    """The random stream of ``source`` in run ``run`` under root ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run, source)))


def _draw_noise(setup: RunSetup, runs: Sequence[int]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list]:
    """Initial states (B, n), process noise (B, T, n_w) and per-sensor noise (B, T, p_s) for the batch."""
    sc = setup.scenario
    T, n, seed, std = sc.grid.ticks, sc.n, sc.seed, sc.plant.noise_std
    x0 = np.empty((len(runs), n))
    w = np.zeros((len(runs), T, len(std)))
    v = [np.empty((len(runs), T, s.p)) for s in setup.sensors]
    link_rngs = []
    L0 = setup.x0_chol
    for b, k in enumerate(runs):
        x0[b] = sc.initial.mean + L0 @ run_streams(seed, k, SOURCE_X0).standard_normal(n)
        if len(std):
            w[b] = run_streams(seed, k, SOURCE_PROCESS).standard_normal((T, len(std))) * std
        for i, s in enumerate(setup.sensors):
            v[i][b] = run_streams(seed, k, SOURCE_SENSOR + i).standard_normal((T, s.p)) * s.std
        link_rngs.append(run_streams(seed, k, SOURCE_LINKS))
    return x0, w, v, link_rngs


class _Delivery:
    """How one estimator's messages travel: ``table`` (K, L) the row of the link mask (n_links + 1 rows, the last
    one always delivered: self and padding) for each slot of the group's neighbour table; ``sender`` (n_links,)
    the position in the group of each link's sender (L: not a node of the group)."""

    def __init__(self, group, links: Sequence[tuple[int, int]]):
        ids, valid = group.neighbour_table()
        pos = {lk: i for i, lk in enumerate(links)}
        nodes = list(group.nodes)
        L, K = ids.shape
        table = np.full((L, K), len(links), dtype=np.int64)
        for l, node in enumerate(nodes):
            for k in range(K):
                j = int(ids[l, k])
                if valid[l, k] and j != node:
                    table[l, k] = pos[(j, node)]
        self.table = np.ascontiguousarray(table.T)
        where = {v: i for i, v in enumerate(nodes)}
        self.sender = np.array([where.get(s, L) for s, _ in links], dtype=np.int64)
        # time-varying graphs: the slots that are real neighbours (K, L), own slot 0 excluded, and the group
        # position of each slot's node (L, K)
        real = np.asarray(valid, dtype=bool) & (np.asarray(ids) != np.array(nodes)[:, None])
        self.neighbour = np.ascontiguousarray(real.T)
        self.pos = np.array([[where.get(int(j), 0) for j in row] for row in ids], dtype=np.int64)


class _Switching:
    """A time-varying graph in the tick loop (``cosim.core.topology``): per tick the directed links whose
    edge is up (n_links, B), each estimator's combination weights recomputed on them, the nodes that join
    (restarted from their ``[estimate]``) and the membership mask of each estimator's nodes."""

    def __init__(self, setup: RunSetup, runs: Sequence[int], estimators, routes: Mapping[str, "_Delivery"]):
        topo = setup.network.topology
        self.topology = topo
        sc = setup.scenario
        rngs = [run_streams(sc.seed, k, SOURCE_TOPOLOGY) for k in runs] if topo.random else \
            [None] * len(runs)
        self.state = topo.start(rngs)
        self.routes = routes
        self.rules = {spec.name: spec.switch_rule for spec, _ in estimators}
        self.batch = len(runs)
        graph = topo.graph
        self.cols = {spec.name: np.array([graph.index(v) if v in graph.nodes else -1 for v in g.nodes], dtype=np.int64)
                     for spec, g in estimators}
        T = sc.grid.ticks
        pres = topo.presence_table(T)
        self.present = {name: np.where(c[None, :] >= 0, pres[:, np.maximum(c, 0)], True)
                        for name, c in self.cols.items()}
        self.scenario = sc
        caps = {spec.name: estimator_kind(spec.kind) for spec, _ in estimators}   # the kinds' capability flags
        self.restarts = {name: c.supports_restart for name, c in caps.items()}
        for spec, g in estimators:
            weights_ok = not g.rounds or caps[spec.name].supports_weights
            if not weights_ok or (topo.presence and not caps[spec.name].supports_restart):
                from dcukf.cosim.errors import CosimError
                raise CosimError(f"estimator '{spec.name}' ({spec.kind}) cannot recompute its weights or restart a "
                                 f"joining node on a time-varying graph (network.topology / network.membership): "
                                 f"its kind lacks supports_weights / supports_restart (a kind written node by "
                                 f"node has neither); use a static graph with it")

    def links_up(self, tick: int) -> np.ndarray:
        return self.state.links_up(tick)

    def weights(self, name: str, group, up: np.ndarray) -> None:
        """Set the group's weights of this tick from the links that are up (n_links, B)."""
        if not group.rounds:
            return
        from dcukf.blocks.weights import current_weights
        route = self.routes[name]
        B = up.shape[1]
        ext = np.concatenate([up, np.zeros((1, B), dtype=bool)])
        slot_up = np.swapaxes(ext[route.table], 1, 2) & route.neighbour[:, None, :]    # (K, B, L)
        group.set_current_weights(current_weights(self.rules[name], slot_up, route.pos))

    def join(self, name: str, group, tick: int) -> None:
        """Restart the nodes of ``group`` that join at ``tick`` from their initial estimate."""
        joining = self.topology.joining(tick)
        if not joining or not self.restarts[name]:
            return
        nodes = list(group.nodes)
        idx = [nodes.index(v) for v in joining if v in nodes]
        if not idx:
            return
        B, n = self.batch, self.scenario.n
        est = self.scenario.estimates
        x0 = np.stack([np.broadcast_to(est[nodes[i]].mean, (B, n)) for i in idx], axis=1)
        P0 = np.stack([np.broadcast_to(est[nodes[i]].cov, (B, n, n)) for i in idx], axis=1)
        group.restart(idx, x0, P0)


def _exchange(group, tick: int, mask: np.ndarray, route: _Delivery, scalars: np.ndarray,
              counter: MessageCounter, timing: dict[str, float], up: np.ndarray | None = None) -> None:
    """Run every exchange round of one estimator's group at ``tick``: one-hop delivery per run through the
    link ``mask`` (n_links, B). Adds the scalars each node broadcasts to ``scalars`` (L,) and the messages
    delivered/lost per directed link to ``counter``; the time spent in delivery and accounting (outside the
    group) goes to ``timing['messaging']``."""
    clock = time.perf_counter
    if not group.rounds:
        return
    t0 = clock()
    B = mask.shape[1]
    ext = np.concatenate([mask, np.ones((1, B), dtype=bool)])
    delivered = np.swapaxes(ext[route.table], 1, 2)     # (K, B, L)
    timing["messaging"] += clock() - t0
    for r in range(group.rounds):
        sent, sc = group.exchange(tick, r, delivered)
        t0 = clock()
        scalars += np.where(sent, sc, 0)
        counter.record_array(mask, np.append(sent, False)[route.sender], up)
        timing["messaging"] += clock() - t0


class _Sampling:
    """The sensors of a scenario as one sample frame per tick: the layout, the output columns (all sensors,
    layout order), the noise (B, T, width) and the schedule (T, S) bool."""

    def __init__(self, setup: RunSetup, v: list[np.ndarray], T: int):
        sensors = setup.sensors
        self.layout = SensorLayout([s.name for s in sensors], [s.p for s in sensors])
        self.columns = np.array([c for s in sensors for c in s.columns], dtype=np.int64)
        B = v[0].shape[0] if v else 0
        self.noise = np.concatenate(v, axis=-1) if v else np.zeros((B, T, 0))
        ticks = np.arange(T)[:, None]
        every = np.array([s.spec.every for s in sensors], dtype=np.int64)
        offset = np.array([s.spec.offset for s in sensors], dtype=np.int64)
        self.schedule = (ticks >= offset) & ((ticks - offset) % np.maximum(every, 1) == 0) if sensors else \
            np.zeros((T, 0), dtype=bool)

    def frames(self, tick: int, y: np.ndarray, alive: np.ndarray) -> tuple[SampleFrame, SampleFrame]:
        """(noisy samples, clean outputs) of ``tick`` from the plant outputs y (B, n_outputs)."""
        yc = y[:, self.columns]
        Y = np.where(alive[:, None], yc + self.noise[:, tick], 0.0)   # a failed run feeds no NaN on
        smp = self.schedule[tick]
        return SampleFrame(self.layout, Y, smp), SampleFrame(self.layout, yc, smp)


def run_batch(setup: RunSetup, runs: Sequence[int], *, log_dir: Path | None = None,
              log_level: str | None = None, keep: Sequence[str] = (),
              progress: Callable[[int], None] | None = None, observers: Sequence[Observer] = ()) -> BatchResult:
    """Simulate runs ``runs`` in lockstep and return their results; write one MCAP file per run to
    ``log_dir`` (unless the log level is ``none``). Every log is finalized whatever happens.

    ``keep``: diagnostics keys (e.g. ``F``, ``J``) stored for every tick (``ResultStore``). ``observers``:
    more observers of the loop (e.g. a live viewer), called after the result store and the log writer.

    Each estimator is one node group (``blocks.estimators.group``): its nodes predict, update and exchange
    as arrays, with no Python loop over nodes in the tick."""
    from dcukf.cosim.run.log_writer import LogWriter  # logging stays behind one seam

    sc = setup.scenario
    runs = list(runs)
    B, T, n = len(runs), sc.grid.ticks, sc.n
    level = log_level or sc.log
    x0, w, v, link_rngs = _draw_noise(setup, runs)
    estimators = [(spec, spec.build(B)) for spec in setup.estimators]
    store = ResultStore(runs, T, n, {spec.name: list(g.nodes) for spec, g in estimators}, keep)
    result = store.result
    result.wall = {spec.name: 0.0 for spec, _ in estimators}
    writer = LogWriter(setup, runs, log_dir, level) if (log_dir is not None and level != "none") else None
    watchers: list[Observer] = [store, *([writer] if writer else []), *observers]
    link_state = setup.network.start(B, link_rngs)
    links = setup.network.directed_links()
    routes = {spec.name: _Delivery(g, links) for spec, g in estimators}
    delayed = {spec.name: DelayedExchange(g, routes[spec.name], link_state,
                                          estimator_kind(spec.kind).supports_delays)
               for spec, g in estimators} if link_state.max_delay > 0 else {}
    sampling = _Sampling(setup, v, T)
    watch = _Threshold(sc, B, {spec.name: len(g.nodes) for spec, g in estimators})
    switching = _Switching(setup, runs, estimators, routes) if setup.network.topology is not None else None
    if switching is not None:
        result.present = {k: v.copy() for k, v in switching.present.items()}

    def event(b: int, tick: int, text: str, kind: str, **fields: object) -> None:
        for o in watchers:
            o.event(b, tick, text, kind, **fields)

    plant = setup.plant(B)
    timing = result.timing = {"plant": 0.0, "messaging": 0.0, "logging": 0.0, "total": 0.0}
    clock = time.perf_counter
    loop_start = clock()
    tick = 0
    try:
        plant.reset(x0)
        u = setup.known_inputs(B)
        for tick in range(T):
            t0 = clock()
            if tick > 0:
                plant.step(tick, w[:, tick - 1])
            timing["plant"] += clock() - t0
            for f in plant.failures:  # that run stops here: its log is finalized before this tick
                event(f.run, f.tick, f.message(plant.name), "error")
            plant.failures.clear()
            alive = ~plant.failed
            x_true = plant.x
            samples, clean = sampling.frames(tick, plant.y, alive)
            t0 = clock()
            for o in watchers:
                o.truth(tick, x_true, w[:, tick], u)  # w: the noise held over [tΔ, (t+1)Δ)
                o.sensors(tick, samples, clean)
            timing["logging"] += clock() - t0
            mask = link_state.mask_array(tick)
            up = None
            if switching is not None:
                up = switching.links_up(tick)
                mask = mask & up
            for spec, group in estimators:
                t0 = clock()
                if tick > 0:
                    group.predict(tick, u)
                if switching is not None:
                    switching.join(spec.name, group, tick)
                    switching.weights(spec.name, group, up)
                group.update(tick, samples)
                counter = MessageCounter(links, B)
                scalars = np.zeros(len(group.nodes))
                if delayed:   # never with a time-varying graph (refused when the scenario is resolved)
                    delayed[spec.name].run(tick, scalars, counter, timing)
                else:
                    _exchange(group, tick, mask, routes[spec.name], scalars, counter, timing, up)
                x, P, diverged = group.estimate()
                present = None if switching is None else switching.present[spec.name][tick]
                if present is not None and not present.all():   # an absent node counts nowhere
                    diverged = diverged & present
                exceeded = watch.check(spec.name, tick, x, x_true, present)
                step = EstimatorTick(name=spec.name, nodes=result.nodes[spec.name], x=x, P=P, diverged=diverged,
                                     exceeded=exceeded, scalars=scalars, diagnostics=group.diagnostics(),
                                     counter=counter, links_up=up)
                t1 = clock()
                result.wall[spec.name] += t1 - t0
                for o in watchers:
                    o.estimator(tick, step)
                for b, li, text in watch.new_events(spec.name, tick, step.nodes):
                    event(b, tick, text, "divergence", estimator=spec.name, node=step.nodes[li])
                for f in group.take_failures():
                    text = (f"{spec.name}: node {f.node} diverged at tick {f.tick}: covariance "
                            f"'{f.matrix}' is not positive definite {f.detail}".rstrip())
                    event(f.run, f.tick, text, "divergence", estimator=spec.name, node=f.node)
                timing["logging"] += clock() - t1
            if progress is not None:
                progress(1)
    except KeyboardInterrupt:
        for o in watchers:
            o.stopped(f"interrupted by the user (Ctrl-C) at tick {tick}", tick)
        raise
    except BaseException as exc:
        for o in watchers:
            o.stopped(f"stopped at tick {tick} by {type(exc).__name__}: {exc}", tick)
        raise
    finally:
        timing["total"] = clock() - loop_start
        result.plant_failed = plant.failed.copy()
        for o in watchers:
            o.close()
        result.logs = writer.paths if writer else []
    return result


class _Threshold:
    """Divergence by the error: node l of run b diverges at the first tick t > ``metrics.steady_after`` where
    its error |Π(x̂ - x)| exceeds ``metrics.diverge_threshold`` (Π: the quotient projector when
    ``metrics.invisible`` is set), as the campaign metrics decide it; sticky from then on."""

    def __init__(self, scenario, batch: int, nodes: Mapping[str, int]):
        m = scenario.metrics
        self.after, self.threshold = m.steady_after, m.diverge_threshold
        self.Pi = None if m.invisible is None else projector(m.invisible)
        self.flags = {name: np.zeros((batch, L), dtype=bool) for name, L in nodes.items()}
        self.fresh: dict[str, np.ndarray] = {}

    def check(self, name: str, tick: int, x: np.ndarray, x_true: np.ndarray,
              present: np.ndarray | None = None) -> np.ndarray:
        """(B, L) bool: which nodes have diverged by the error up to ``tick`` (x (B, L, n), x_true (B, n));
        ``present`` (L,): the nodes that are members at ``tick`` (an absent node is never flagged, and a node
        is judged afresh from its join)."""
        flags = self.flags[name]
        if present is not None and not present.all():
            flags = self.flags[name] = flags & present
        if tick > self.after:
            e = x - x_true[:, None, :]
            if self.Pi is not None:
                e = e @ self.Pi
            with np.errstate(invalid="ignore", over="ignore"):
                norm = np.linalg.norm(np.where(np.isfinite(e), e, 0.0), axis=-1)
            new = (norm > self.threshold) & ~flags
            if present is not None:
                new &= present
            if new.any():
                self.fresh[name] = new
                flags = self.flags[name] = flags | new
        return flags.copy()

    def new_events(self, name: str, tick: int, nodes: Sequence[int]) -> list[tuple[int, int, str]]:
        """(b, l, text) for every node that crossed the threshold at this tick."""
        new = self.fresh.pop(name, None)
        if new is None:
            return []
        return [(int(b), int(li), f"{name}: node {nodes[li]} diverged at tick {tick}: error norm above "
                                  f"metrics.diverge_threshold = {self.threshold:g} after steady_after = {self.after}")
                for b, li in np.argwhere(new)]

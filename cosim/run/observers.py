"""Observers of the tick loop (libcosim's observer idea): the loop hands every signal of a batch to each of
them, tick by tick, and none of them feeds anything back.

``Observer`` is the base: every hook is a no-op, so an observer overrides what it needs (the log writer
``dcukf.cosim.run.log_writer.LogWriter``, the ``ResultStore`` below, a live viewer). Arrays lead with the batch
axis B (runs in batch order); ``b`` indexes a run in the batch.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dcukf.cosim.core.links import MessageCounter


@dataclass(frozen=True)
class EstimatorTick:
    """One estimator at one tick: ``nodes`` (L,) ids; ``x`` (B, L, n), ``P`` (B, L, n, n); ``diverged``
    (B, L) the node reported a numerical failure (its blocks' flag); ``exceeded`` (B, L) its error passed
    ``metrics.diverge_threshold`` after ``steady_after`` (sticky; decided by the master against the truth);
    ``scalars`` (L,) scalars each node broadcast; ``diagnostics`` one mapping per node (key -> (B, ...));
    ``counter`` messages delivered / lost per directed link and run; ``links_up`` (n_links, B) whether each
    directed link's edge is up and ``members`` (L,) which nodes are members (a time-varying graph; None on a
    static graph)."""

    name: str
    nodes: list[int]
    x: np.ndarray
    P: np.ndarray
    diverged: np.ndarray
    exceeded: np.ndarray
    scalars: np.ndarray
    diagnostics: Sequence[Mapping[str, np.ndarray]]
    counter: MessageCounter
    links_up: np.ndarray | None = None  # (n_links, B) the link's edge is up (time-varying graphs; None: static)
    members: np.ndarray | None = None  # (L,) the node is a member (time-varying graphs; None: static)


class Observer:
    """Sees a batch's signals in tick order. Hooks: ``truth``, ``plant``, ``sensors``, ``estimator``, ``event`` (a
    run's event: ``kind`` 'error' means the run's plant failed and the run stops there), ``stopped`` (the whole
    batch ends early: Ctrl-C or an exception) and ``close`` (the batch is over, always called)."""

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> None:
        """True state x (B, n), the process noise w (B, n_w) held over [tΔ, (t+1)Δ), known inputs u (B, n_u)."""

    def plant(self, tick: int, connections: Sequence[str], units: Sequence[str], values: np.ndarray) -> None:
        """A plant made of several FMUs: the value (B, K) every connection carries at ``tick``, in the unit of
        its input; ``connections`` and ``units`` (K,) name them. Not called for a single-FMU plant."""

    def sensors(self, tick: int, samples: Mapping[str, np.ndarray], clean: Mapping[str, np.ndarray]) -> None:
        """Per sensor that sampled: the noisy sample and the clean output, (B, p) each."""

    def estimator(self, tick: int, step: EstimatorTick) -> None:
        """One estimator's estimates, diagnostics and messages after the tick's exchange rounds."""

    def event(self, b: int, tick: int, text: str, kind: str, **fields: object) -> None:
        """Something happened in run ``b`` (``kind``: 'error', 'divergence', ...)."""

    def stopped(self, text: str, tick: int) -> None:
        """The batch stopped at ``tick`` before its end."""

    def close(self) -> None:
        """The batch is over (also after ``stopped``)."""


class Observers(Observer):
    """Several observers as one: each hook calls every observer, in order."""

    def __init__(self, parts: Sequence[Observer]):
        self.parts = list(parts)

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> None:
        for o in self.parts:
            o.truth(tick, x, w, u)

    def plant(self, tick: int, connections: Sequence[str], units: Sequence[str], values: np.ndarray) -> None:
        for o in self.parts:
            o.plant(tick, connections, units, values)

    def sensors(self, tick: int, samples: Mapping[str, np.ndarray], clean: Mapping[str, np.ndarray]) -> None:
        for o in self.parts:
            o.sensors(tick, samples, clean)

    def estimator(self, tick: int, step: EstimatorTick) -> None:
        for o in self.parts:
            o.estimator(tick, step)

    def event(self, b: int, tick: int, text: str, kind: str, **fields: object) -> None:
        for o in self.parts:
            o.event(b, tick, text, kind, **fields)

    def event_in_every_run(self, batch: int, tick: int, text: str, kind: str, **fields: object) -> None:
        """The same event in each of the ``batch`` runs (e.g. a timed scenario event)."""
        for b in range(batch):
            self.event(b, tick, text, kind, **fields)

    def stopped(self, text: str, tick: int) -> None:
        for o in self.parts:
            o.stopped(text, tick)

    def close(self) -> None:
        for o in self.parts:
            o.close()


@dataclass
class BatchResult:
    """What a batch leaves for the metrics (E estimators, B runs, T ticks, L_e nodes, n states).

    ``x_true`` (B, T, n); per estimator name: ``x`` (B, T, L, n), ``P`` (B, T, L, n, n) (only for the
    estimators the store keeps states for, ``ResultStore``), ``diverged``
    (B, T, L) bool (numerical failure reported by the node), ``exceeded`` (B, T, L) bool (error threshold
    passed), ``scalars`` (T, L) scalars sent per node per tick, ``messages`` (B, T, 4) the messages delivered,
    lost, in flight and dropped (summed over the directed links and rounds) and ``age`` (B, T) the mean age
    (ticks) of the links' delivered messages (NaN: none); kept diagnostics (B, T, L, ...);
    ``plant_failed`` (B,) bool with ``events`` (text per run); ``wall`` seconds per estimator (its blocks and
    its message exchange); ``timing`` seconds of the whole batch by part: ``plant`` (FMU stepping and reads),
    ``messaging`` (delivery and accounting outside the blocks), ``logging`` (the observers), ``total``.
    """

    runs: list[int]
    ticks: int
    x_true: np.ndarray
    estimates: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    nodes: dict[str, list[int]] = field(default_factory=dict)
    plant_failed: np.ndarray | None = None
    events: dict[int, list[str]] = field(default_factory=dict)
    wall: dict[str, float] = field(default_factory=dict)
    logs: list[Path] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)
    present: dict[str, np.ndarray] = field(default_factory=dict)  # per estimator (T, L) membership (if any)


class ResultStore(Observer):
    """Keeps what the metrics read of a batch, tick by tick, in a ``BatchResult``.

    Per tick it keeps: the true state x (B, n) (every metric is an error against it); per estimator the
    divergence flags ``diverged`` and ``exceeded`` (B, L) bool (whether and when a node failed), the scalars
    broadcast (L,) (communication cost) and the message totals (B, 4) and mean age (B,). These grow with the
    run by about 10 bytes per node and run per tick. The estimates x (B, L, n) and covariances P (B, L, n, n)
    are kept only for the estimators in ``states`` (None: every estimator): the campaign asks for them only
    where a run metric reads the whole run's states, and computes the others' per-tick metrics as the run
    goes (``cosim.campaign.tick_metrics``), so a long run's memory stays flat.

    ``keep``: diagnostics keys (e.g. ``F``, ``J``) stored for every tick as (B, T, L, ...) arrays, NaN where a
    node did not compute them; left out for an estimator whose nodes report the key with different shapes
    (``subspace`` reports F, J in each node's reduced coordinates)."""

    def __init__(
        self,
        runs: Sequence[int],
        ticks: int,
        n: int,
        estimators: Mapping[str, list[int]],
        keep: Sequence[str] = (),
        states: Collection[str] | None = None,
    ):
        B, T = len(runs), ticks
        self.result = BatchResult(runs=list(runs), ticks=T, x_true=np.full((B, T, n), np.nan))
        self.result.events = {k: [] for k in runs}
        self.keep = tuple(keep)
        self._skipped: dict[str, set[str]] = {}
        for name, nodes in estimators.items():
            L = len(nodes)
            self.result.estimates[name] = {
                "diverged": np.zeros((B, T, L), dtype=bool),
                "exceeded": np.zeros((B, T, L), dtype=bool),
                "scalars": np.zeros((T, L)),
                "messages": np.zeros((B, T, 4), dtype=np.int64),
                "age": np.full((B, T), np.nan),
            }
            if states is None or name in states:
                self.result.estimates[name].update(x=np.full((B, T, L, n), np.nan), P=np.full((B, T, L, n, n), np.nan))
            self.result.nodes[name] = list(nodes)
            self._skipped[name] = set()

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> None:
        self.result.x_true[:, tick] = x

    @staticmethod
    def _messages(store: dict, tick: int, counter) -> None:
        """Totals over the directed links of the tick's messages delivered, lost, in flight and dropped, and the
        mean age of the delivered ones (NaN: none), per run."""
        parts = []
        for name in ("delivered", "lost", "in_flight", "dropped"):
            arr = getattr(counter, f"{name}_array", None)
            parts.append(np.zeros(store["messages"].shape[0], dtype=np.int64) if arr is None else arr.sum(axis=0))
        store["messages"][:, tick] = np.stack(parts, axis=-1)
        age = getattr(counter, "age_array", None)
        if age is not None and age.size:
            got = age >= 0
            n = got.sum(axis=0)
            with np.errstate(invalid="ignore"):
                store["age"][:, tick] = np.where(n > 0, np.where(got, age, 0).sum(axis=0) / np.maximum(n, 1), np.nan)

    def estimator(self, tick: int, step: EstimatorTick) -> None:
        store = self.result.estimates[step.name]
        if "x" in store:
            store["x"][:, tick] = step.x
            store["P"][:, tick] = step.P
        store["diverged"][:, tick] = step.diverged
        store["exceeded"][:, tick] = step.exceeded
        store["scalars"][tick] = step.scalars
        self._messages(store, tick, step.counter)
        B, T, L = store["diverged"].shape
        if step.members is not None:
            self.result.present.setdefault(step.name, np.ones((T, L), dtype=bool))[tick] = step.members
        skipped = self._skipped[step.name]
        stacked = getattr(step.diagnostics, "stacked", None)  # a node group's (B, L, ...) view, no node loop
        for key in self.keep:
            if key in skipped:
                continue
            if stacked is not None:
                try:
                    arr = stacked(key)
                except ValueError:
                    arr = False  # nodes report it in different coordinates: the loop below decides
                if arr is None:
                    continue
                if arr is not False:
                    if key not in store:
                        store[key] = np.full((B, T, L) + arr.shape[2:], np.nan)
                    store[key][:, tick] = arr
                    continue
            for li, d in enumerate(step.diagnostics):
                if key not in d:
                    continue
                shape = np.shape(d[key])[1:]
                if key not in store:
                    store[key] = np.full((B, T, L) + shape, np.nan)
                if store[key].shape[3:] != shape:  # nodes report it in different coordinates
                    skipped.add(key)
                    del store[key]
                    break
                store[key][:, tick, li] = d[key]

    def event(self, b: int, tick: int, text: str, kind: str, **fields: object) -> None:
        self.result.events[self.result.runs[b]].append(text)

    def stopped(self, text: str, tick: int) -> None:
        for k in self.result.runs:
            self.result.events[k].append(text)

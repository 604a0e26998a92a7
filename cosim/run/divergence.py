"""The divergence watch of the tick loop: node l of run b diverges *by the error* at the first tick
t > ``metrics.steady_after`` where its error |Π(x̂ - x)| exceeds ``metrics.diverge_threshold`` (Π: the
quotient projector when ``metrics.invisible`` is set), as the campaign metrics decide it; sticky from then on.
The embedded master and the HELICS plant federate both judge every estimator tick here."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dcukf.quotient import projector


class DivergenceWatch:
    """The watch over one batch of ``batch`` runs, ``nodes`` estimator name -> L, with the scenario's
    ``metrics`` (``cosim.config.schema.Metrics``)."""

    def __init__(self, metrics, batch: int, nodes: Mapping[str, int]):
        self.after, self.threshold = metrics.steady_after, metrics.diverge_threshold
        self.Pi = None if metrics.invisible is None else projector(metrics.invisible)
        self.flags = {name: np.zeros((batch, L), dtype=bool) for name, L in nodes.items()}
        self.fresh: dict[str, np.ndarray] = {}

    def check(
        self, name: str, tick: int, x: np.ndarray, x_true: np.ndarray, present: np.ndarray | None = None
    ) -> np.ndarray:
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
        return [
            (
                int(b),
                int(li),
                f"{name}: node {nodes[li]} diverged at tick {tick}: error norm above "
                f"metrics.diverge_threshold = {self.threshold:g} after steady_after = {self.after}",
            )
            for b, li in np.argwhere(new)
        ]


def failure_text(name: str, node: int, tick: int, matrix: str, detail: str) -> str:
    """The event text of a node's numerical failure (a covariance that stopped being positive definite)."""
    return (
        f"{name}: node {node} diverged at tick {tick}: covariance '{matrix}' is not positive definite {detail}".rstrip()
    )


def announce(observer, watch: DivergenceWatch, tick: int, step, failures: Sequence[tuple]) -> None:
    """Tell ``observer`` (``cosim.run.observers.Observer``) of the divergence events of one estimator tick
    ``step`` (``EstimatorTick``): the nodes that crossed the threshold, then the numerical ``failures``
    (node, tick, run, matrix, detail) in order."""
    for b, li, text in watch.new_events(step.name, tick, step.nodes):
        observer.event(b, tick, text, "divergence", estimator=step.name, node=step.nodes[li])
    for node, ft, run, matrix, detail in failures:
        observer.event(
            int(run),
            int(ft),
            failure_text(step.name, int(node), int(ft), matrix, detail),
            "divergence",
            estimator=step.name,
            node=int(node),
        )

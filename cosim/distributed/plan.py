"""The plan of a HELICS federation for one scenario: who holds which nodes, the federates' and endpoints'
names, and the HELICS times of every stage of every tick. Pure data: nothing of HELICS is imported here.

Time. Tick n is at HELICS time T_n = n Δ (integer ns, exact: a base period that is not a whole number of
ns is refused). Inside a tick the federates pass through stages at T_n + s ns, s = 0 .. R + 1 (R: the most
exchange rounds of any estimator), because HELICS shows a message only to a federate granted a time
*after* the message's time:

- s = 0: the plant federate steps the FMU to n and publishes the samples of the sensors that sample at n;
- s = 1: each filter federate reads its samples, predicts (n > 0), updates and sends its round-0 messages;
- s = r + 2 (r < R): it fuses the round-r messages and sends those of round r + 1;
- s = R + 1: after the last fusion it sends its report (estimates, diagnostics, counts) to the plant
  federate, which writes the logs once every report of the tick has arrived (at its grant of T_{n+1}).

So a HELICS delay of exactly k base periods shifts a round-r message by k ticks onto the same round.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from dcukf.cosim.errors import CosimError

PLANT_FEDERATE = "dcukf_plant"
REPORT_ENDPOINT = "dcukf/reports"
CENTRAL_NODE = 0  # the node id of a centralized estimator's single block


def sensor_key(sensor: str) -> str:
    """The HELICS publication key of a sensor's samples (a vector of B * p doubles, run-major)."""
    return f"dcukf/sensors/{sensor}"


def node_endpoint(node: int) -> str:
    """The global HELICS endpoint of a node: every neighbour message to the node is sent to it."""
    return f"dcukf/node/{node}"


def federate_name(group: Sequence[int]) -> str:
    """The name of the filter federate holding the nodes ``group``: ``dcukf_nodes_1_2``."""
    return "dcukf_nodes_" + "_".join(str(v) for v in group)


def split_nodes(nodes: Sequence[int], federates: int | None, given_as: str = "--federates") -> list[tuple[int, ...]]:
    """``nodes`` in K contiguous groups of sizes differing by at most one (K None: one group per node);
    ``given_as``: where K was given, for the error (``--federates`` or ``engine.federates``)."""
    nodes = list(nodes)
    k = len(nodes) if federates is None else federates
    if not 1 <= k <= len(nodes):
        raise CosimError(
            f"{given_as} = {k}: the network has {len(nodes)} nodes, so 1 .. {len(nodes)} filter federates are possible"
        )
    size, extra = divmod(len(nodes), k)
    out, i = [], 0
    for g in range(k):
        j = i + size + (1 if g < extra else 0)
        out.append(tuple(nodes[i:j]))
        i = j
    return out


def parse_nodes(text: str, nodes: Sequence[int]) -> tuple[int, ...]:
    """``--nodes 1,2`` as node ids of the scenario (in the scenario's node order)."""
    try:
        want = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CosimError(f"--nodes {text!r}: expected comma-separated node ids such as 1,2") from None
    unknown = [v for v in want if v not in nodes]
    if not want or unknown:
        raise CosimError(
            f"--nodes {text!r}: {'no node given' if not want else f'no node {unknown} in the scenario'}"
            f"; its nodes are {list(nodes)}"
        )
    return tuple(v for v in nodes if v in want)


@dataclass(frozen=True)
class Timeline:
    """The HELICS times of a run: ``delta_ns`` (Δ in ns), ``rounds`` R, ``ticks``."""

    delta_ns: int
    rounds: int
    ticks: int

    def __post_init__(self) -> None:
        if self.delta_ns <= self.stages:
            raise CosimError(
                f"the base period is {self.delta_ns} ns, but a tick needs {self.stages + 1} ns of HELICS "
                f"time for its {self.stages} stages (R = {self.rounds} exchange rounds); use a base period "
                f"of at least {self.stages + 1} ns"
            )

    @property
    def stages(self) -> int:
        """Stages per tick after the plant's: 1 .. R + 1."""
        return self.rounds + 1

    def at(self, tick: int, stage: int = 0) -> int:
        """HELICS time [ns] of ``stage`` of ``tick``."""
        return tick * self.delta_ns + stage

    def tick_of(self, t_ns: int) -> int:
        """The tick a HELICS time [ns] falls in."""
        return t_ns // self.delta_ns

    @property
    def end(self) -> int:
        """The plant federate's last time [ns]: after the last tick's reports."""
        return self.at(self.ticks - 1, self.stages + 1)


def to_seconds(t_ns: int) -> float:
    """A HELICS time request from integer ns (HELICS rounds it back to the same ns)."""
    return t_ns / 1e9


def from_seconds(t: float) -> int:
    """A granted HELICS time as integer ns."""
    return int(round(t * 1e9))

"""A filter federate: the node blocks of a group of nodes, for every estimator of the scenario, stepped
through their ports (``blocks.ports``) on the HELICS timeline of ``cosim.distributed.plan``.

Per tick n it reads its sensors' samples (HELICS subscriptions to the plant federate's publications),
predicts and updates each block, then runs the exchange rounds: in round r every node sends ONE HELICS
message to each neighbour's endpoint holding the round-r messages of all its estimators (so a link that
drops or delays a message does so for every estimator alike, as the embedded master's per-link masks do).
A node's own message is delivered locally.

Link models: the scenario's ``[network.links]`` model and outages are applied by the receiver (each run's
mask drawn from the run's own stream, ``cosim.run.streams``, and gathered to each block's neighbour slots by
``cosim.run.exchange``, exactly as the embedded master), so the same seed gives the same losses as the
embedded master. HELICS filters (``[engine] filters``) act on the messages themselves: a
dropped message is missing for every run of the batch, and a delayed one is fused at the first stage of
its round after it arrives (the newest per sender when several are waiting).

Each tick ends with one report to the plant federate: estimates, divergence flags, scalars sent,
diagnostics (log level ``full``), new numerical failures, the messages fused / lost per incoming link and
run, the messages sent, the age in ticks of every fused neighbour message, and the wall time per estimator.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from dcukf.blocks.ports import Delivery, Message, NodeBlock
from dcukf.cosim.config.schema import Scenario
from dcukf.cosim.distributed import codec
from dcukf.cosim.distributed.plan import (
    CENTRAL_NODE,
    REPORT_ENDPOINT,
    Timeline,
    federate_name,
    node_endpoint,
    sensor_key,
)
from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.assembly import RunSetup
from dcukf.cosim.run.exchange import gather, slot_links


def rounds_of(setup: RunSetup) -> int:
    """R: the most exchange rounds of any block of any estimator (every federate computes the same)."""
    return max((b.rounds for spec in setup.estimators for b in spec.build_blocks(1)), default=0)


class FilterFederate:
    """The blocks of ``nodes`` (and of the centralized estimators when ``central``) for B = len(runs) runs."""

    def __init__(self, setup: RunSetup, nodes: Sequence[int], runs: Sequence[int], *, central: bool):
        sc: Scenario = setup.scenario
        self.setup, self.scenario = setup, sc
        self.nodes = tuple(nodes)
        self.runs = list(runs)
        self.name = federate_name(self.nodes)
        B = self.B = len(self.runs)
        self.blocks: dict[str, list[NodeBlock]] = {}
        rounds = 0
        for spec in setup.estimators:
            built = spec.build_blocks(B)
            rounds = max([rounds, *(b.rounds for b in built)])
            self.blocks[spec.name] = [b for b in built if b.node in self.nodes or (central and b.node == CENTRAL_NODE)]
        self.timeline = Timeline(sc.grid.delta_ns, rounds, sc.grid.ticks)
        self.graph = sc.network.graph
        self.sensors = {
            s.name: s for s in setup.sensors if any(s.name in b.sensors for bl in self.blocks.values() for b in bl)
        }
        self.full = sc.log == "full"
        self.u = setup.known_inputs(B)
        self.links = setup.network.start(B, setup.streams(self.runs).links)
        index = {lk: i for i, lk in enumerate(self.links.links)}
        self._index = index
        #: per (estimator, node) the link row of each neighbour slot of the block (blocks that exchange)
        self.slots = {
            (name, b.node): slot_links(index, b.node, b.neighbours)
            for name, bl in self.blocks.items()
            for b in bl
            if b.rounds
        }
        self._seen = {(name, b.node): 0 for name, bl in self.blocks.items() for b in bl}
        self._pending: dict[tuple[int, int], dict[int, tuple[int, dict]]] = {}

    # --- HELICS wiring -----------------------------------------------------------------------------------
    def connect(self, fed) -> None:
        """Register the endpoints, subscriptions and filters on the federate ``fed`` (``hx.Federate``)."""
        self.fed = fed
        self.endpoints = {v: fed.endpoint(node_endpoint(v)) for v in self.nodes}
        for v in self.nodes:
            if self.scenario.engine.filters:
                fed.add_filters(self.scenario.engine.filters, node_endpoint(v))
        self.report_ep = fed.endpoint(f"{self.name}/report")
        self.subs = {s: fed.subscribe(sensor_key(s)) for s in self.sensors}

    # --- one tick ------------------------------------------------------------------------------------------
    def run(self, check=None) -> None:
        """Every tick of the run, then leave the federation."""
        tl = self.timeline
        fed = self.fed
        fed.enter(check)
        for n in range(tl.ticks):
            fed.request(tl.at(n, 1), f"tick {n}: waiting for the samples", check)
            self._collect()
            walls = {name: 0.0 for name in self.blocks}
            state = self._start_tick(n, walls)
            for r in range(tl.rounds):
                fed.request(tl.at(n, r + 2), f"tick {n}: waiting for the round-{r} messages", check)
                self._collect()
                self._fuse(n, r, state, walls)
                if r + 1 < tl.rounds:
                    self._send(n, r + 1, state, walls)
            self._report(n, state, walls)

    def _start_tick(self, n: int, walls: dict[str, float]) -> dict:
        samples: dict[str, np.ndarray] = {}
        for name, s in self.sensors.items():
            if s.samples_at(n):
                sub = self.subs[name]
                if not self.fed.updated(sub):
                    raise CosimError(
                        f"filter federate '{self.name}': no sample of sensor '{name}' from the plant "
                        f"federate at tick {n}"
                    )
                samples[name] = np.asarray(self.fed.vector(sub), dtype=np.float64).reshape(self.B, s.p)
        clock = time.perf_counter
        for name, blocks in self.blocks.items():
            t0 = clock()
            for blk in blocks:
                if n > 0:
                    blk.predict(n, self.u)
                blk.update(n, {s: samples[s] for s in blk.sensors if s in samples})
            walls[name] += clock() - t0
        state = {
            "mask": self.links.mask_array(n),
            "scalars": {name: np.zeros(len(bl)) for name, bl in self.blocks.items()},
            "delivered": {},
            "lost": {},
            "sent": {},
            "ages": {},
            "own": {},
        }
        self._send(n, 0, state, walls)
        return state

    def _send(self, n: int, r: int, state: dict, walls: dict[str, float]) -> None:
        """Round ``r``'s messages: one HELICS message per (node, neighbour), all estimators inside."""
        clock = time.perf_counter
        per_node: dict[int, dict[str, Message]] = {}
        for name, blocks in self.blocks.items():
            t0 = clock()
            for i, blk in enumerate(blocks):
                if r < blk.rounds:
                    msg = blk.outbox(n, r)
                    if msg is not None:
                        per_node.setdefault(blk.node, {})[name] = msg
                        state["scalars"][name][i] += msg.scalars
                        key = f"{name}|{blk.node}"
                        state["sent"][key] = state["sent"].get(key, 0) + 1
            walls[name] += clock() - t0
        state["own"] = per_node
        for v, msgs in per_node.items():
            if v not in self.endpoints:
                continue
            data = codec.encode(
                {
                    "tick": n,
                    "round": r,
                    "sender": v,
                    "msgs": {
                        name: {"fields": dict(m.fields), "symmetric": sorted(m.symmetric)} for name, m in msgs.items()
                    },
                }
            )
            for j in self.graph.neighbours(v):
                if j != v:
                    self.fed.send(self.endpoints[v], node_endpoint(j), data)

    def _collect(self) -> None:
        """Move every arrived neighbour message into the per-(receiver, round) buffer (newest per sender)."""
        for v, ep in self.endpoints.items():
            for data, _, _ in self.fed.receive(ep):
                msg = codec.decode(data)
                slot = self._pending.setdefault((v, int(msg["round"])), {})
                j, tick = int(msg["sender"]), int(msg["tick"])
                if j not in slot or slot[j][0] < tick:
                    slot[j] = (tick, msg)

    def _fuse(self, n: int, r: int, state: dict, walls: dict[str, float]) -> None:
        mask_array, own = state["mask"], state["own"]
        arrived = {v: self._pending.pop((v, r), {}) for v in self.nodes}
        clock = time.perf_counter
        for name, blocks in self.blocks.items():
            t0 = clock()
            inboxes: dict[int, dict[int, Message]] = {}
            for v in self.nodes:
                box: dict[int, Message] = {}
                for j, (tick, msg) in arrived[v].items():
                    m = msg["msgs"].get(name)
                    if m is None:
                        continue
                    box[j] = Message(j, r, m["fields"], frozenset(m["symmetric"]))
                    mask = mask_array[self._index[(j, v)]]
                    key = f"{name}|{j}|{v}"
                    state["delivered"][key] = state["delivered"].get(key, 0) + mask.astype(np.int64)
                    state["lost"][key] = state["lost"].get(key, 0) + (~mask).astype(np.int64)
                    state["ages"].setdefault(key, []).append(n - tick)
                inboxes[v] = box
            for blk in blocks:
                if r >= blk.rounds:
                    continue
                box = inboxes.get(blk.node, {})
                mine = own.get(blk.node, {}).get(name)
                delivered = gather(mask_array, self.slots[(name, blk.node)], True)  # (K, B)
                inbox = []
                for k, j in enumerate(blk.neighbours):
                    if j == blk.node:
                        if mine is not None:
                            inbox.append(Delivery(mine, delivered[k]))
                    elif j in box:
                        inbox.append(Delivery(box[j], delivered[k]))
                blk.receive(n, r, inbox)
            walls[name] += clock() - t0

    def _report(self, n: int, state: dict, walls: dict[str, float]) -> None:
        clock = time.perf_counter
        out: dict[str, dict] = {}
        for name, blocks in self.blocks.items():
            t0 = clock()
            ests = [b.estimate() for b in blocks]
            diags = [b.diagnostics() for b in blocks] if self.full else None
            walls[name] += clock() - t0
            failures = []
            for b in blocks:
                new = b.failures[self._seen[(name, b.node)] :]
                failures += [[f.node, f.tick, f.run, f.matrix, f.detail] for f in new]
                self._seen[(name, b.node)] = len(b.failures)
            pre = f"{name}|"
            out[name] = {
                "nodes": [b.node for b in blocks],
                "x": np.stack([e.x for e in ests], axis=1) if ests else None,
                "P": np.stack([e.P for e in ests], axis=1) if ests else None,
                "diverged": np.stack([e.diverged for e in ests], axis=1) if ests else None,
                "scalars": state["scalars"][name],
                "diagnostics": diags,
                "failures": failures,
                "delivered": {k[len(pre) :]: v for k, v in state["delivered"].items() if k.startswith(pre)},
                "lost": {k[len(pre) :]: v for k, v in state["lost"].items() if k.startswith(pre)},
                "sent": {k[len(pre) :]: v for k, v in state["sent"].items() if k.startswith(pre)},
                "ages": {k[len(pre) :]: v for k, v in state["ages"].items() if k.startswith(pre)},
                "wall": walls[name],
            }
        report = {"tick": n, "federate": self.name, "nodes": list(self.nodes), "estimators": out}
        if n == 0:
            sc = self.scenario
            report["scenario"] = {
                "name": sc.name,
                "hash": sc.hash,
                "runs": self.runs,
                "ticks": sc.grid.ticks,
                "overrides": {k: (list(v) if isinstance(v, tuple) else v) for k, v in sc.overrides.items()},
            }
        self.fed.send(self.report_ep, REPORT_ENDPOINT, codec.encode(report))


def run_filter_federate(setup: RunSetup, nodes: Sequence[int], broker: str, *, timeout: float, check=None) -> None:
    """Join the federation at ``broker`` as the filter federate of ``nodes`` and run every tick of the
    scenario's runs (0 .. runs - 1, one lockstep batch). A failure stops the whole federation with a HELICS
    global error naming this federate, and is raised here as a ``CosimError``."""
    from dcukf.cosim.distributed import hx

    sc = setup.scenario
    central = bool(nodes) and nodes[0] == sc.nodes[0]
    ff = FilterFederate(setup, nodes, range(sc.runs), central=central)
    fed = hx.Federate(ff.name, broker, timeout)
    tick = 0
    try:
        ff.connect(fed)
        ff.run(check)
    except CosimError as exc:
        fed.error(str(exc))
        raise
    except BaseException as exc:
        tick = fed.time_ns // ff.timeline.delta_ns
        text = (
            f"filter federate '{ff.name}' (nodes {', '.join(map(str, ff.nodes))}) failed at tick {tick}: "
            f"{type(exc).__name__}: {exc}"
        )
        fed.error(text)
        raise CosimError(text) from exc
    finally:
        fed.close()

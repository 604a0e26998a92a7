"""A live view of a running campaign: an observer of the tick loop that serves one run of every batch to
Foxglove over its WebSocket protocol (``foxglove-sdk``), on the same channels, schemas and ticks as the file log
(log format 2; the log level's ``LogSelection``: ``estimates/5`` sends no diagnostics and every 5th tick only;
level ``none``, with no file, sends what ``full`` would), so the layout of ``dcukf layout`` works on the live
connection too. Clients may speak ``foxglove.sdk.v1`` or ``foxglove.websocket.v1``: the public port is a
``live_relay.SubprotocolRelay`` in front of the SDK's server on a private loopback port.

``LiveServer(port)`` serves (``foxglove-sdk``, the optional extra ``dcukf[live]``, is imported only here; the
server starts with the first batch, once its channels exist); ``server.observers(setup, runs)`` gives the ``Observer`` of one batch (``run_batch(observers=...)``,
``run_campaign(observers=server.observers)``). It
shows the batch's first run (its lowest run index): simulated time restarts at 0 with each batch, and an
``/events`` message says which run is shown. The campaign runs in this process while a live view is on
(``dcukf run --live`` implies one worker). With ``wait`` seconds, the first batch starts only when every
channel has a subscriber (or the time is up), so a viewer sees a short run from its first tick.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from dcukf.cosim.errors import CosimError
from dcukf.cosim.run.assembly import RunSetup
from dcukf.cosim.run.log_writer import LogSelection, SignalEncoder
from dcukf.cosim.run.observers import EstimatorTick, Observer
from dcukf.logs.schemas import EVENTS, PLANT, PROTO_ENCODING, TRUTH

DEFAULT_PORT = 8765


def _foxglove():
    try:
        import foxglove
    except ImportError as exc:  # pragma: no cover - depends on the installation
        from dcukf.cosim.install_hint import install_hint

        raise CosimError(f"the live view needs foxglove-sdk: {install_hint('live')} (import failed: {exc})") from None
    return foxglove


class _Subscriptions:
    """A foxglove-sdk server listener: the ids of the channels some client subscribed to."""

    def __init__(self) -> None:
        self.channels: set[int] = set()

    def on_subscribe(self, client, channel) -> None:
        self.channels.add(int(channel.id))

    def on_unsubscribe(self, client, channel) -> None:
        self.channels.discard(int(channel.id))


class LiveServer:
    """A Foxglove WebSocket server on ``host``:``port`` (0: any free port; ``port`` then tells which) for the
    batches of one campaign; ``wait``: see ``wait_for_subscribers``; ``backlog``: messages queued per client
    (the oldest are dropped beyond); ``linger``: seconds ``close()`` keeps serving a subscribed client. ``close()``
    stops it (also as a context manager)."""

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        wait: float = 0.0,
        backlog: int = 1 << 16,
        linger: float = 2.0,
        announce=None,
    ) -> None:
        fg = _foxglove()
        self._fg = fg
        self.context = fg.Context()
        self._subscribed = _Subscriptions()
        self.host, self.port = host, int(port)
        self.wait = float(wait)
        self.linger = float(linger)
        self.backlog = int(backlog)
        self.announce = announce
        self.server = None
        self.relay = None
        self._channels: dict[str, object] = {}
        self._waited = False

    def start(self) -> None:
        """Start serving (once): ``observers`` calls it after creating the first batch's channels, so a client
        that connects finds every channel in the server's first advertisement (subscribing to channels while
        they are still being advertised one by one can fail with 'Unknown channel ID' in foxglove-sdk 0.30)."""
        if self.server is not None:
            return
        from dcukf.cosim.run.live_relay import SubprotocolRelay

        try:  # the SDK on a private port; the public one takes both subprotocols (live_relay)
            self.server = self._fg.start_server(
                name="dcukf",
                host="127.0.0.1",
                port=0,
                context=self.context,
                message_backlog_size=self.backlog,
                server_listener=self._subscribed,
            )
            self.relay = SubprotocolRelay(f"ws://127.0.0.1:{int(self.server.port)}", self.host, self.port)
            self.relay.start()
        except Exception as exc:
            if self.server is not None:
                self.server.stop()
                self.server = None
            raise CosimError(f"cannot start the live view on {self.host}:{self.port}: {exc}") from None
        self.port = int(self.relay.port)
        if self.announce is not None:
            self.announce(self.url)

    @property
    def url(self) -> str:
        """ws://host:port (the port is known once the server has started when 0 was asked for)."""
        return f"ws://{self.host}:{self.port}"

    def channel(self, topic: str, schema_name: str, encoding: str, schema_encoding: str, schema: bytes):
        """The channel of ``topic`` (created, and advertised, on first use)."""
        ch = self._channels.get(topic)
        if ch is None:
            fg = self._fg
            ch = self._channels[topic] = fg.Channel(
                topic,
                schema=fg.Schema(name=schema_name, encoding=schema_encoding, data=schema),
                message_encoding=encoding,
                context=self.context,
            )
        return ch

    def wait_for_subscribers(self) -> None:
        """Block until every channel has a subscriber, at most ``wait`` seconds (once per server)."""
        if self._waited or self.wait <= 0:
            return
        self._waited = True
        stop = time.monotonic() + self.wait
        while time.monotonic() < stop and not self.subscribed():
            time.sleep(0.02)

    def observers(self, setup: RunSetup, runs: Sequence[int]) -> list["LiveView"]:
        """The observer of one batch of ``runs`` (as the one item of a list)."""
        return [LiveView(self, setup, runs)]

    def subscribed(self) -> bool:
        """Whether some client subscribed to every channel."""
        ids = {ch.id() for ch in self._channels.values()}
        return bool(ids) and ids <= self._subscribed.channels

    def close(self) -> None:
        """Stop serving; with a subscriber, after ``linger`` seconds, so that it receives the messages still
        queued for it (the server drops them when it stops)."""
        if self.server is not None and self._subscribed.channels and self.linger > 0:
            time.sleep(self.linger)
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        if self.server is not None:
            self.server.stop()
            self.server = None
        if self.relay is not None:
            self.relay.stop()
            self.relay = None

    def __enter__(self) -> "LiveServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Counter:
    """The delivered / lost (and age, in-flight, dropped) counts of one run, as ``MessageCounter`` holds them
    for a batch."""

    def __init__(self, counter, b: int) -> None:
        self.delivered = {k: v[b : b + 1] for k, v in counter.delivered.items()}
        self.lost = {k: v[b : b + 1] for k, v in counter.lost.items()}
        for name in ("age", "in_flight", "dropped"):
            if hasattr(counter, name):
                setattr(self, name, {k: v[b : b + 1] for k, v in getattr(counter, name).items()})


class LiveView(Observer):
    """Publishes the first run of a batch on the server's channels (see the module docstring)."""

    def __init__(self, server: LiveServer, setup: RunSetup, runs: Sequence[int]) -> None:
        self.server = server
        self.run = min(runs) if runs else 0
        self.b = list(runs).index(self.run) if runs else 0
        self.encoder = SignalEncoder(setup)
        level = setup.log_level if str(setup.log_level) != "none" else "full"
        self.selection = LogSelection.of(str(level))  # the file's channels and ticks
        schema = self.encoder.protocol.descriptor_set()
        self._ch = {
            topic: server.channel(topic, kind, PROTO_ENCODING, PROTO_ENCODING, schema)
            for topic, kind in self.selection.topics(setup)
        }
        self._events = server.channel(EVENTS.example, EVENTS.name, "json", "jsonschema", EVENTS.schema_bytes())
        server.start()
        server.wait_for_subscribers()
        self._event(0, f"live view: run {self.run} of the batch of runs {', '.join(map(str, runs))}", "info")

    def _log(self, topic: str, tick: int, data: bytes) -> None:
        self._ch[topic].log(data, log_time=self.encoder.tns[tick])

    def _event(self, tick: int, text: str, kind: str, **fields: object) -> None:
        import json

        tns = self.encoder.tns
        t_ns = tns[min(tick, len(tns) - 1)] if tns else 0
        msg = {
            "t": t_ns / 1e9,
            "text": text,
            "kind": kind,
            "tick": int(tick),
            "run": self.run,
            **{k: (v.item() if isinstance(v, np.generic) else v) for k, v in fields.items()},
        }
        self._events.log(json.dumps(msg).encode(), log_time=t_ns)

    def truth(self, tick: int, x: np.ndarray, w: np.ndarray, u: np.ndarray) -> None:
        b = self.b
        if not self.selection.logged(tick):
            self.encoder.remember_truth(x[b : b + 1])
            return
        self._log(TRUTH.example, tick, self.encoder.truth(tick, x[b : b + 1], w[b : b + 1], u[b : b + 1])[0])

    def plant(self, tick: int, connections: Sequence[str], units: Sequence[str], values: np.ndarray) -> None:
        if PLANT.example in self._ch and self.selection.logged(tick):
            b = self.b
            self._log(PLANT.example, tick, self.encoder.plant(tick, connections, units, values[b : b + 1])[0])

    def sensors(self, tick: int, samples: Mapping[str, np.ndarray], clean: Mapping[str, np.ndarray]) -> None:
        if not self.selection.logged(tick):
            return
        b = self.b
        one = {k: v[b : b + 1] for k, v in samples.items()}
        one_clean = {k: v[b : b + 1] for k, v in clean.items()}
        for topic, data in self.encoder.sensors(tick, one, one_clean, 1):
            self._log(topic, tick, data[0])

    def estimator(self, tick: int, step: EstimatorTick) -> None:
        if not self.selection.logged(tick):
            return
        b = self.b
        one = replace(
            step,
            x=step.x[b : b + 1],
            P=step.P[b : b + 1],
            diverged=step.diverged[b : b + 1],
            exceeded=step.exceeded[b : b + 1],
            diagnostics=[{k: (v if k == "sensors" else v[b : b + 1]) for k, v in d.items()} for d in step.diagnostics],
            counter=_Counter(step.counter, b),
        )
        name = step.name
        self._log(f"/estimators/{name}/estimate", tick, self.encoder.estimate(tick, one)[0])
        diag = self.encoder.diagnostics(tick, one) if self.selection.diagnostics else None
        if diag is not None:
            self._log(f"/estimators/{name}/diagnostics", tick, diag[0])
        self._log(f"/estimators/{name}/network", tick, self.encoder.network(tick, one)[0])

    def event(self, b: int, tick: int, text: str, kind: str, **fields: object) -> None:
        if b == self.b:
            self._event(tick, text, kind, **fields)

    def stopped(self, text: str, tick: int) -> None:
        self._event(tick, text, "interruption")

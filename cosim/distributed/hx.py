"""The one module that imports ``helics``: brokers, federates, endpoints, publications, filters and time
requests, with every wait bounded and every HELICS error turned into a ``CosimError`` that says which
federate and which step.

Addresses are ``tcp://HOST:PORT`` (ZeroMQ core; ``HOST:PORT`` and ``PORT`` are accepted, HOST defaulting to
127.0.0.1). The ZeroMQ broker uses PORT and PORT + 1.
"""

from __future__ import annotations

import atexit
import re
import socket
import threading
import time
from collections.abc import Callable, Sequence

from dcukf.cosim.config.engine import FILTER_KEYS, HelicsFilter
from dcukf.cosim.distributed.plan import from_seconds, to_seconds
from dcukf.cosim.errors import CosimError

try:
    import helics as h
except ImportError:  # pragma: no cover - the [helics] extra is missing
    from dcukf.cosim.install_hint import install_hint

    raise CosimError(f"the HELICS engine needs the helics package: {install_hint('helics')}") from None

DEFAULT_PORT = 23404
HEARTBEAT_MS = 500  # HELICS's tick (heartbeat period)
JOIN_TIMEOUT = 300.0  # s: the longest wait for every federate to join (processes start slowly on a busy machine)


def _timing(timeout: float) -> str:
    """HELICS timing options: heartbeats every HEARTBEAT_MS, a peer silent for min(5 s, timeout / 2) is
    reported lost ('lost comms with <id>', before dcukf's own ``timeout`` fires), and joining may take up
    to ``timeout``."""
    lost = max(1.0, min(5.0, timeout / 2))
    return f"--tick={HEARTBEAT_MS}ms --timeout={int(lost * 1000)}ms --networktimeout={int(timeout * 1000)}ms"


_LOST = re.compile(r"lost comms with (\d+)")


def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of ``tcp://HOST:PORT``, ``HOST:PORT`` or ``PORT``."""
    text = address.strip()
    text = text[len("tcp://") :] if text.startswith("tcp://") else text
    host, _, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise CosimError(
            f"broker address {address!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:{DEFAULT_PORT}"
        ) from None
    if not 1 <= p <= 65534:
        raise CosimError(f"broker address {address!r}: port {p} is not in 1 .. 65534")
    return host or "127.0.0.1", p


def address(host: str, port: int) -> str:
    return f"tcp://{host}:{port}"


def free_port(host: str = "127.0.0.1") -> int:
    """A port p on ``host`` with p and p + 1 free now (the ZeroMQ broker binds both)."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind((host, 0))
            p = s.getsockname()[1]
        if p >= 65534:
            continue
        try:
            with socket.socket() as s2:
                s2.bind((host, p + 1))
            return p
        except OSError:
            continue
    raise CosimError(f"no two consecutive free ports found on {host}")


def _wrap(what: str, exc: Exception) -> CosimError:
    text = str(exc)
    return CosimError(f"HELICS: {what}: {text}")


class Broker:
    """A ZeroMQ broker of ``federates`` federates listening on ``host:port``, in this process."""

    def __init__(self, federates: int, host: str = "127.0.0.1", port: int = DEFAULT_PORT, timeout: float = 30.0):
        init = f"-f {federates} --loglevel=warning --local_interface={host} --port={port} {_timing(timeout)}"
        try:
            self._b = h.helicsCreateBroker("zmq", "", init)
        except h.HelicsException as exc:
            raise _wrap(f"cannot start a broker on {address(host, port)}", exc) from None
        self.address = address(host, port)

    @property
    def connected(self) -> bool:
        return bool(h.helicsBrokerIsConnected(self._b))

    def wait(self, seconds: float) -> bool:
        """Wait up to ``seconds`` for the federation to end; True once it has."""
        return bool(h.helicsBrokerWaitForDisconnect(self._b, int(seconds * 1000)))

    def error(self, text: str) -> None:
        """Stop the whole federation with a global error ``text`` (every federate's next call raises it)."""
        try:
            h.helicsBrokerGlobalError(self._b, 1, text)
        except h.HelicsException:
            pass

    def close(self) -> None:
        try:
            if self.connected:
                h.helicsBrokerDisconnect(self._b)
            h.helicsBrokerFree(self._b)
        except h.HelicsException:
            pass


_library_open = True


def close_library() -> None:
    """Free HELICS's global resources; once per process, also at interpreter exit (idempotent)."""
    global _library_open
    if _library_open:
        _library_open = False
        h.helicsCloseLibrary()


atexit.register(close_library)


class Federate:
    """A combination federate (values and messages) named ``name`` joining the broker at ``broker``.

    Uninterruptible: it is granted exactly the times it requests, and sees every message and value whose
    time is before the granted time. ``timeout`` [s] bounds every wait (``request``, ``enter``)."""

    def __init__(self, name: str, broker: str, timeout: float):
        host, port = parse_address(broker)
        self.name = name
        self.timeout = timeout
        self.time_ns = 0
        fi = h.helicsCreateFederateInfo()
        try:
            h.helicsFederateInfoSetCoreTypeFromString(fi, "zmq")
            h.helicsFederateInfoSetCoreInitString(
                fi, f"--federates=1 --broker={address(host, port)} {_timing(timeout)}"
            )
            h.helicsFederateInfoSetFlagOption(fi, h.HELICS_FLAG_UNINTERRUPTIBLE, True)
            h.helicsFederateInfoSetFlagOption(fi, h.HELICS_FLAG_TERMINATE_ON_ERROR, True)
            h.helicsFederateInfoSetTimeProperty(fi, h.HELICS_PROPERTY_TIME_DELTA, 1e-9)
            h.helicsFederateInfoSetIntegerProperty(fi, h.HELICS_PROPERTY_INT_LOG_LEVEL, h.HELICS_LOG_LEVEL_WARNING)
            self._f = h.helicsCreateCombinationFederate(name, fi)
        except h.HelicsException as exc:
            raise _wrap(
                f"federate '{name}' cannot join the broker at {address(host, port)} within {timeout:g} s "
                f"(is `dcukf helics broker` running there?)",
                exc,
            ) from None
        finally:
            h.helicsFederateInfoFree(fi)
        self._names: dict[str, str] = {}
        self._closed = False
        self._dog: threading.Thread | None = None
        self._since: float | None = None
        self._check: Callable[[], None] | None = None
        self._what = ""
        self._limit = timeout
        self._fired: CosimError | None = None

    # --- interfaces -------------------------------------------------------------------------------------
    def endpoint(self, name: str):
        """A global endpoint ``name``."""
        return h.helicsFederateRegisterGlobalEndpoint(self._f, name, "")

    def publication(self, key: str):
        """A global publication of double vectors."""
        return h.helicsFederateRegisterGlobalTypePublication(self._f, key, "double_vector", "")

    def subscribe(self, key: str):
        return h.helicsFederateRegisterSubscription(self._f, key, "")

    def add_filters(self, filters: Sequence[HelicsFilter], endpoint_name: str) -> None:
        """HELICS's own filters on every message ``endpoint_name`` sends (``cosim.config.engine``)."""
        types = {
            "delay": h.HELICS_FILTER_TYPE_DELAY,
            "random_drop": h.HELICS_FILTER_TYPE_RANDOM_DROP,
            "random_delay": h.HELICS_FILTER_TYPE_RANDOM_DELAY,
        }
        for i, f in enumerate(filters):
            if f.kind not in FILTER_KEYS:
                raise CosimError(f"unknown HELICS filter kind '{f.kind}'; valid: {', '.join(FILTER_KEYS)}")
            filt = h.helicsFederateRegisterFilter(self._f, types[f.kind], f"{endpoint_name}/filter{i}")
            h.helicsFilterAddSourceTarget(filt, endpoint_name)
            if f.kind == "delay":
                h.helicsFilterSet(filt, "delay", to_seconds(f.values["delay"]))
            elif f.kind == "random_drop":
                h.helicsFilterSet(filt, "prob", float(f.values["p"]))
            else:
                h.helicsFilterSetString(filt, "distribution", "uniform")
                h.helicsFilterSet(filt, "min", 0.0)
                h.helicsFilterSet(filt, "max", to_seconds(f.values["max"]))

    # --- time --------------------------------------------------------------------------------------------
    def enter(self, check: Callable[[], None] | None = None) -> None:
        """Enter executing mode (time 0) once every federate of the federation has joined."""
        self._wait(
            "entering executing mode (waiting for every federate to join)",
            lambda: h.helicsFederateEnterExecutingMode(self._f),
            check,
            max(self.timeout, JOIN_TIMEOUT),
        )
        self._names = self._federate_names()

    def request(self, t_ns: int, what: str, check: Callable[[], None] | None = None) -> int:
        """Request HELICS time ``t_ns``; returns the granted time [ns] (== t_ns: uninterruptible)."""
        granted = self._wait(what, lambda: h.helicsFederateRequestTime(self._f, to_seconds(t_ns)), check)
        self.time_ns = from_seconds(granted)
        return self.time_ns

    def _wait(
        self, what: str, call: Callable[[], object], check: Callable[[], None] | None, limit: float | None = None
    ) -> object:
        """``call`` (a blocking HELICS call), bounded: a watchdog thread raises a local HELICS error in this
        federate (which ends the call and, with terminate-on-error, the federation) when the call takes longer
        than ``limit`` (default ``timeout``) or when ``check`` raises."""
        self._check, self._what, self._fired = check, what, None
        self._limit = self.timeout if limit is None else limit
        self._since = time.monotonic()
        if self._dog is None:
            self._dog = threading.Thread(target=self._watch, name=f"{self.name}-watchdog", daemon=True)
            self._dog.start()
        try:
            return call()
        except h.HelicsException as exc:
            if self._fired is not None:
                raise self._fired from None
            raise self._translate(what, exc) from None
        finally:
            self._since = None

    def _watch(self) -> None:
        while not self._closed:
            time.sleep(0.05)
            since, check = self._since, self._check
            if since is None or self._fired is not None:
                continue
            fired = None
            if check is not None:
                try:
                    check()
                except CosimError as exc:
                    fired = exc
            if fired is None and time.monotonic() - since > self._limit:
                fired = CosimError(
                    f"federate '{self.name}': no progress for {self._limit:g} s while {self._what} "
                    f"(engine.timeout; joining: at least {JOIN_TIMEOUT:g} s); a federate of the "
                    f"federation is stuck, gone or was never started"
                )
            if fired is not None and self._since is not None:
                self._fired = fired
                try:
                    h.helicsFederateLocalError(self._f, 2, str(fired))
                except h.HelicsException:
                    pass

    def _federate_names(self) -> dict[str, str]:
        """HELICS ids (cores and federates) -> federate names, from the broker's global state."""
        out: dict[str, str] = {}
        try:
            q = h.helicsCreateQuery("root", "global_state")
            state = h.helicsQueryExecute(q, self._f)
            h.helicsQueryFree(q)
        except h.HelicsException:
            return out

        def walk(node: object) -> None:
            if isinstance(node, dict):
                feds = node.get("federates") or []
                names = [f.get("attributes", {}).get("name") for f in feds if isinstance(f, dict)]
                attrs = node.get("attributes", {})
                if names and "id" in attrs:
                    out[str(attrs["id"])] = ", ".join(n for n in names if n)
                for f in feds:
                    a = f.get("attributes", {}) if isinstance(f, dict) else {}
                    if "id" in a and a.get("name"):
                        out[str(a["id"])] = a["name"]
                for key in ("cores", "brokers"):
                    for child in node.get(key) or []:
                        walk(child)

        walk(state if isinstance(state, dict) else {})
        return out

    def _translate(self, what: str, exc: Exception) -> CosimError:
        text = str(exc)
        m = _LOST.search(text)
        if m and m.group(1) in self._names:
            text += f" (the federate '{self._names[m.group(1)]}': its process stopped or lost the network)"
        return CosimError(f"federate '{self.name}': HELICS error while {what}: {text}")

    # --- data --------------------------------------------------------------------------------------------
    @staticmethod
    def send(endpoint, destination: str, data: bytes) -> None:
        h.helicsEndpointSendBytesTo(endpoint, data, destination)

    @staticmethod
    def receive(endpoint) -> list[tuple[bytes, int, str]]:
        """Every pending message of ``endpoint``: (bytes, time [ns], source endpoint)."""
        out = []
        while h.helicsEndpointHasMessage(endpoint):
            m = h.helicsEndpointGetMessage(endpoint)
            out.append(
                (
                    h.helicsMessageGetBytes(m),
                    from_seconds(h.helicsMessageGetTime(m)),
                    h.helicsMessageGetOriginalSource(m),
                )
            )
            h.helicsMessageFree(m)
        return out

    @staticmethod
    def publish(pub, values: Sequence[float]) -> None:
        h.helicsPublicationPublishVector(pub, list(values))

    @staticmethod
    def updated(sub) -> bool:
        return bool(h.helicsInputIsUpdated(sub))

    @staticmethod
    def vector(sub) -> list[float]:
        return h.helicsInputGetVector(sub)

    def error(self, text: str) -> None:
        """A global error: the whole federation stops, and every federate's next HELICS call raises ``text``."""
        try:
            h.helicsFederateGlobalError(self._f, 1, text)
        except h.HelicsException:
            pass

    def close(self) -> None:
        """Leave the federation and free the federate (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            h.helicsFederateDisconnect(self._f)
        except h.HelicsException:
            pass
        try:
            h.helicsFederateFree(self._f)
        except h.HelicsException:
            pass

"""Builders of the message of every channel kind of log format 2 (see ``docs/log-format.md``), one message at a
time (``truth``, ``sensor``, ``estimate``, ``diagnostics``, ``network``, ``plant``: dicts that ``RunLog.write`` encodes)
or for a batch of B runs at once (``*_batch``: what ``protowire.BatchEncoder`` takes), and the derived
estimate fields (``estimate_fields``: σ, the ±3σ band, the error against the truth and the NEES).

They only arrange arrays into the documented layout; the numbers are not converted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .errors import LogError

# diagnostics keys with a Matrix field of their own; 'innovation', 'nis', 'sensors' have fields of their own too,
# and any other key goes to 'extra' (an Array with its name and shape)
MATRIX_KEYS = ("F", "H", "J", "Sigma_f", "Sigma", "S", "M", "P_ob")
_OWN_KEYS = frozenset(MATRIX_KEYS) | {"innovation", "nis", "sensors"}

Batch = tuple[Any, Callable[[], dict[str, Any]], dict[str, Any]]  # (structure key, first message, batched)


def truth(tick: int, t: float, x: np.ndarray, w: np.ndarray, u: np.ndarray | None = None) -> dict[str, Any]:
    """``/truth``: x (n,) true state, w (n_w,) process-noise inputs, u (n_u,) known inputs (None: none)."""
    return {
        "tick": int(tick),
        "t": float(t),
        "x": np.asarray(x, np.float64),
        "w": np.asarray(w, np.float64),
        "u": None if u is None else np.asarray(u, np.float64),
    }


def sensor(
    tick: int,
    t: float,
    y: np.ndarray,
    y_clean: np.ndarray,
    sensors: Sequence[str],
    outputs: Sequence[str] | None = None,
) -> dict[str, Any]:
    """``/sensors/<node>``: y, y_clean (p,) over every output of the node (NaN where a sensor did not
    sample), ``sensors`` that sampled, optional ``outputs`` naming the p components."""
    msg: dict[str, Any] = {
        "tick": int(tick),
        "t": float(t),
        "y": np.asarray(y, np.float64),
        "y_clean": np.asarray(y_clean, np.float64),
        "sensors": list(sensors),
    }
    if outputs is not None:
        msg["outputs"] = list(outputs)
    return msg


def estimate_fields(
    x: np.ndarray,
    P: np.ndarray,
    truth: np.ndarray | None = None,
    projector: np.ndarray | None = None,
    basis: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The derived fields of estimates x (..., n) with covariances P (..., n, n): ``sigma`` sqrt(diag P)
    (NaN where a variance is negative), ``lower`` / ``upper`` x ∓ 3σ, ``error`` x − truth (truth broadcast
    against x; projected by ``projector`` Π onto V^⊥ when given: Π e), ``nees`` eᵀP⁻¹e on the quotient (with Π:
    in coordinates Uᵀe, UᵀPU where U spans the range of Π), NaN where that covariance is not positive definite
    or a value is not finite; without a truth ``error`` and ``nees`` are NaN. ``basis``: U, if already known
    (``quotient_basis(projector)``)."""
    x = np.asarray(x, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    var = np.diagonal(P, axis1=-2, axis2=-1)
    with np.errstate(invalid="ignore"):
        sigma = np.sqrt(np.where(var >= 0, var, np.nan))
    out = {"sigma": sigma, "lower": x - 3.0 * sigma, "upper": x + 3.0 * sigma}
    if truth is None:
        out["error"] = np.full(x.shape, np.nan)
        out["nees"] = np.full(x.shape[:-1], np.nan)
        return out
    e = x - np.asarray(truth, dtype=np.float64)
    if projector is not None:
        Pi = np.asarray(projector, dtype=np.float64)
        e = e @ Pi  # Π is symmetric: (Π e)ᵀ = eᵀ Π
        U = quotient_basis(Pi) if basis is None else basis
        eq, Pq = e @ U, np.swapaxes(U, 0, 1) @ P @ U
    else:
        eq, Pq = e, P
    out["error"] = e
    out["nees"] = _mahalanobis(eq, Pq)
    return out


def quotient_basis(Pi: np.ndarray) -> np.ndarray:
    """An orthonormal basis U (n, k) of the range of the orthogonal projector Π (its eigenvalue-1 vectors)."""
    w, vecs = np.linalg.eigh(np.asarray(Pi, dtype=np.float64))
    return vecs[:, w > 0.5]


def _mahalanobis(e: np.ndarray, P: np.ndarray) -> np.ndarray:
    """eᵀ P⁻¹ e over the leading axes, by Cholesky; NaN where P is not positive definite or not finite."""
    lead = e.shape[:-1]
    k = e.shape[-1]
    ef, Pf = e.reshape(-1, k), P.reshape(-1, k, k)
    ok = np.isfinite(ef).all(axis=1) & np.isfinite(Pf).all(axis=(1, 2))
    if ok.all():
        try:
            L = np.linalg.cholesky(Pf)
            z = np.linalg.solve(L, ef[..., None])[..., 0]
            return np.sum(z * z, axis=-1).reshape(lead)
        except np.linalg.LinAlgError:
            pass
    out = np.full(ef.shape[0], np.nan)
    for i in np.flatnonzero(ok):  # some are not finite or not positive definite: one by one
        try:
            L = np.linalg.cholesky(Pf[i])
            z = np.linalg.solve(L, ef[i])
            out[i] = float(z @ z)
        except np.linalg.LinAlgError:
            pass
    return out.reshape(lead)


def estimate(
    tick: int,
    t: float,
    nodes: Sequence[int],
    x: np.ndarray,
    P: np.ndarray,
    diverged: np.ndarray,
    truth: np.ndarray | None = None,
    projector: np.ndarray | None = None,
) -> dict[str, Any]:
    """``/estimators/<name>/estimate``: x (N, n), P (N, n, n), diverged (N,) per node; σ, the ±3σ band, the
    error against ``truth`` (n,) (projected by ``projector``) and the NEES are derived (``estimate_fields``)."""
    x = np.asarray(x, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    N = len(nodes)
    if x.ndim != 2 or x.shape[0] != N or P.shape != (N, x.shape[1], x.shape[1]):
        raise LogError(
            f"estimate message at tick {tick}: expected x (N={N}, n) and P (N, n, n), got x {x.shape} and P {P.shape}"
        )
    d = estimate_fields(x, P, truth, projector)
    div = np.asarray(diverged, dtype=bool).reshape(N)
    return {
        "tick": int(tick),
        "t": float(t),
        "nodes": [
            {
                "id": int(k),
                "x": x[i],
                "sigma": d["sigma"][i],
                "error": d["error"][i],
                "lower": d["lower"][i],
                "upper": d["upper"][i],
                "P": P[i].reshape(-1),
                "nees": float(d["nees"][i]),
                "diverged": bool(div[i]),
            }
            for i, k in enumerate(nodes)
        ],
    }


def estimate_batch(
    tick: int,
    t: float,
    nodes: Sequence[int],
    x: np.ndarray,
    P: np.ndarray,
    diverged: np.ndarray,
    derived: Mapping[str, np.ndarray],
) -> Batch:
    """The estimate messages of B runs: x (B, N, n), P (B, N, n, n), diverged (B, N), ``derived`` the
    ``estimate_fields`` of x, P (each (B, N, ...)). Returns the structure key, the first message and the
    columns (per node: x, sigma, error, lower, upper, P, nees in encoding order)."""
    B, N, n = x.shape
    sig, err, lo, hi, nees = (derived[k] for k in ("sigma", "error", "lower", "upper", "nees"))
    values = np.concatenate([x, sig, err, lo, hi, P.reshape(B, N, n * n), nees[..., None]], axis=-1)
    cols = {
        "I": [(False, int(tick))],
        "d": [(False, float(t)), (True, values.reshape(B, -1))],
        "i": [(False, np.asarray(nodes, dtype=np.int32))],
        "b": [(True, np.asarray(diverged))],
    }

    def first() -> dict[str, Any]:
        return {
            "tick": int(tick),
            "t": float(t),
            "nodes": [
                {
                    "id": int(k),
                    "x": x[0, i],
                    "sigma": sig[0, i],
                    "error": err[0, i],
                    "lower": lo[0, i],
                    "upper": hi[0, i],
                    "P": P[0, i].reshape(-1),
                    "nees": float(nees[0, i]),
                    "diverged": bool(diverged[0, i]),
                }
                for i, k in enumerate(nodes)
            ],
        }

    return (N, n), first, cols


def _node_diagnostics(
    node: int, d: Mapping[str, Any] | None, take: Callable[[Any], Any], what: str, lead: int = 0
) -> dict[str, Any]:
    """One node's diagnostics entry; ``take`` converts a value, ``lead`` leading (batch) axes precede it."""
    out: dict[str, Any] = {"id": int(node), "nis": take(np.nan) if not d or d.get("nis") is None else None}
    if not d:
        return out
    extra: dict[str, Any] = {}
    for key, value in d.items():
        if value is None:
            continue
        if key == "sensors":
            out["sensors"] = [str(s) for s in value]
        elif key == "nis":
            out["nis"] = take(value)
        elif key == "innovation":
            out["innovation"] = take(value)
        elif key in MATRIX_KEYS and np.ndim(value) - lead == 2:
            out[key] = take(value)
        else:
            if not isinstance(key, str) or not key:
                raise LogError(f"{what}: diagnostics key {key!r} must be a non-empty str")
            extra[key] = take(value)
    if extra:
        out["extra"] = extra
    return out


def diagnostics(
    tick: int, t: float, nodes: Sequence[int], per_node: Sequence[Mapping[str, Any] | None]
) -> dict[str, Any]:
    """``/estimators/<name>/diagnostics``: per_node[k] holds node k's diagnostics of this tick (F, H, J,
    Sigma_f, Sigma, innovation, S, nis, sensors, M, P_ob, any other key: an array; None or missing keys: not
    computed). Matrices are written with their shape; ``nis`` is NaN where it was not computed."""
    if len(per_node) != len(nodes):
        raise LogError(f"diagnostics message at tick {tick}: {len(per_node)} entries for {len(nodes)} nodes")
    what = f"diagnostics message at tick {tick}"

    def take(v: Any) -> Any:
        return (
            v.item()
            if isinstance(v, np.ndarray) and v.ndim == 0
            else (np.asarray(v, dtype=np.float64) if isinstance(v, (np.ndarray, list, tuple)) else float(v))
        )

    return {
        "tick": int(tick),
        "t": float(t),
        "nodes": [_node_diagnostics(k, d, take, what) for k, d in zip(nodes, per_node)],
    }


def diagnostics_batch(
    tick: int, t: float, nodes: Sequence[int], per_node: Sequence[Mapping[str, np.ndarray]], batch: int
) -> Batch:
    """The diagnostics messages of B runs: per_node[k] maps each key to a (B, ...) array (``sensors``: a list
    of names shared by the runs). The structure key is every node's keys and shapes."""
    key = tuple((int(k), tuple((name, _shape(v)) for name, v in d.items())) for k, d in zip(nodes, per_node))
    what = f"diagnostics message at tick {tick}"
    d_cols: list[tuple[bool, Any]] = [(False, float(t))]
    for d in per_node:
        if not d:
            d_cols.append((False, np.nan))
            continue
        own = {
            k: v
            for k, v in d.items()
            if v is not None and k in _OWN_KEYS and k != "sensors" and (k not in MATRIX_KEYS or np.ndim(v) == 3)
        }
        for name in _DIAG_ORDER:
            if name == "nis" and "nis" not in own:
                d_cols.append((False, np.nan))
            elif name in own:
                d_cols.append((True, np.asarray(own[name], dtype=np.float64).reshape(batch, -1)))
        for k, v in d.items():
            if v is not None and k != "sensors" and k not in own:
                d_cols.append((True, np.asarray(v, dtype=np.float64).reshape(batch, -1)))
    cols = {"I": [(False, int(tick))], "d": d_cols, "i": [(False, np.asarray(nodes, dtype=np.int32))], "b": []}

    def first_take(v: Any) -> Any:
        if isinstance(v, float):
            return v
        arr = np.asarray(v, dtype=np.float64)[0]
        return float(arr) if arr.ndim == 0 else arr

    def first() -> dict[str, Any]:
        return {
            "tick": int(tick),
            "t": float(t),
            "nodes": [_node_diagnostics(k, d, first_take, what, 1) for k, d in zip(nodes, per_node)],
        }

    return key, first, cols


# the numeric fields of NodeDiagnostics in field-number order (logs.protospec)
_DIAG_ORDER = ("F", "H", "J", "Sigma_f", "Sigma", "innovation", "S", "nis", "M", "P_ob")


def _shape(v: Any) -> Any:
    if isinstance(v, (list, tuple)) and v and isinstance(v[0], str):
        return tuple(v)
    return np.shape(v)


def network(
    tick: int,
    t: float,
    nodes: Sequence[int],
    scalars: Sequence[int],
    links: Sequence[tuple[int, int]],
    delivered: Sequence[int],
    lost: Sequence[int],
    age: Sequence[float] | None = None,
    in_flight: Sequence[int] | None = None,
    dropped: Sequence[int] | None = None,
    up: Sequence[bool] | None = None,
) -> dict[str, Any]:
    """``/estimators/<name>/network``: scalars sent per node (and in total); messages delivered / lost per
    directed link (sender, receiver), summed over the tick's exchange rounds; per link the ``age`` (ticks) of
    the message delivered this tick (NaN: none), the messages ``in_flight`` at the end of the tick and those
    ``dropped`` as stale (default: age 0 where delivered, else NaN; 0 in flight, 0 dropped); ``up`` per link
    on a time-varying graph (the link's edge is up this tick), left out on a static one."""
    K = len(links)
    if len(scalars) != len(nodes) or not len(delivered) == len(lost) == K:
        raise LogError(
            f"network message at tick {tick}: expected {len(nodes)} scalars and one delivered/lost "
            f"count per link ({K}), got {len(scalars)}, {len(delivered)}, {len(lost)}"
        )
    if age is None:
        age = [0.0 if d else math.nan for d in delivered]
    in_flight = [0] * K if in_flight is None else in_flight
    dropped = [0] * K if dropped is None else dropped
    if not len(age) == len(in_flight) == len(dropped) == K:
        raise LogError(
            f"network message at tick {tick}: expected one age / in_flight / dropped entry per link ({K}), "
            f"got {len(age)}, {len(in_flight)}, {len(dropped)}"
        )
    sc = [int(s) for s in scalars]
    out = {
        "tick": int(tick),
        "t": float(t),
        "nodes": [{"id": int(k), "scalars": s} for k, s in zip(nodes, sc)],
        "links": [
            {
                "sender": int(a),
                "receiver": int(b),
                "delivered": int(d),
                "lost": int(lo),
                "age": float(ag),
                "in_flight": int(f),
                "dropped": int(dr),
            }
            for (a, b), d, lo, ag, f, dr in zip(links, delivered, lost, age, in_flight, dropped)
        ],
        "total_scalars": sum(sc),
    }
    if up is not None:
        for entry, u in zip(out["links"], up):
            entry["up"] = bool(u)
    return out


def network_batch(
    tick: int,
    t: float,
    nodes: Sequence[int],
    scalars: np.ndarray,
    links: Sequence[tuple[int, int]],
    delivered: np.ndarray,
    lost: np.ndarray,
    age: np.ndarray | None = None,
    in_flight: np.ndarray | None = None,
    dropped: np.ndarray | None = None,
    up: np.ndarray | None = None,
) -> Batch:
    """The network messages of B runs: scalars (L,) shared by the runs (what each node broadcast),
    delivered / lost / in_flight / dropped (B, K) per directed link, age (B, K) float (NaN: nothing
    delivered; default 0 where delivered); ``up`` (B, K) bool on a time-varying graph (None: static)."""
    sc = np.asarray(scalars).reshape(-1).astype(np.uint32)
    delivered, lost = np.asarray(delivered), np.asarray(lost)
    B, K = len(delivered), len(links)
    age = np.where(delivered.reshape(B, K) > 0, 0.0, np.nan) if age is None else np.asarray(age, dtype=np.float64)
    in_flight = np.zeros((B, K)) if in_flight is None else np.asarray(in_flight)
    dropped = np.zeros((B, K)) if dropped is None else np.asarray(dropped)
    ids = np.asarray(nodes, dtype=np.int32)
    ends = np.asarray(links, dtype=np.int32).reshape(-1)
    counts = np.stack([delivered, lost, in_flight, dropped], axis=-1).reshape(B, -1)
    cols = {
        "I": [(False, int(tick)), (False, sc), (True, counts), (False, int(sc.sum()))],
        "d": [(False, float(t)), (True, age.reshape(B, K))],
        "i": [(False, np.concatenate([ids, ends]))],
        "b": [] if up is None else [(True, np.asarray(up, dtype=bool).reshape(B, -1))],
    }

    def first() -> dict[str, Any]:
        return network(
            tick,
            t,
            nodes,
            sc.tolist(),
            links,
            delivered[0],
            lost[0],
            age[0],
            in_flight[0],
            dropped[0],
            None if up is None else np.asarray(up)[0],
        )

    return (len(nodes), len(links), up is not None), first, cols


def truth_batch(tick: int, t: float, x: np.ndarray, w: np.ndarray, u: np.ndarray | None) -> Batch:
    """The truth messages of B runs: x (B, n), w (B, n_w), u (B, n_u) or None."""
    has_u = u is not None and np.shape(u)[-1] > 0
    parts = [x] + ([w] if w.shape[-1] else []) + ([u] if has_u else [])
    cols = {
        "I": [(False, int(tick))],
        "d": [(False, float(t)), (True, np.concatenate(parts, axis=1))],
        "i": [],
        "b": [],
    }

    def first() -> dict[str, Any]:
        return truth(tick, t, x[0], w[0] if w.shape[-1] else np.zeros(0), u[0] if has_u else None)

    return (x.shape[-1], w.shape[-1], np.shape(u)[-1] if has_u else 0), first, cols


def sensor_batch(
    tick: int, t: float, y: np.ndarray, y_clean: np.ndarray, sensors: Sequence[str], outputs: Sequence[str] | None
) -> Batch:
    """The sensor messages of one node in B runs: y, y_clean (B, p); names shared by the runs."""
    cols = {
        "I": [(False, int(tick))],
        "d": [(False, float(t)), (True, np.concatenate([y, y_clean], axis=1))],
        "i": [],
        "b": [],
    }

    def first() -> dict[str, Any]:
        return sensor(tick, t, y[0], y_clean[0], sensors, outputs)

    return (tuple(sensors), None if outputs is None else tuple(outputs), y.shape[-1]), first, cols


def plant(tick: int, t: float, value: np.ndarray, connections: Sequence[str], units: Sequence[str]) -> dict[str, Any]:
    """``/plant/connections``: the value (K,) every connection of an SSP system carries, in its input's unit,
    with the connections' names and units (K,)."""
    value = np.asarray(value, np.float64).reshape(-1)
    if not len(value) == len(connections) == len(units):
        raise LogError(
            f"plant message at tick {tick}: {len(value)} values for {len(connections)} connections "
            f"and {len(units)} units"
        )
    return {"tick": int(tick), "t": float(t), "value": value, "connections": list(connections), "units": list(units)}


def plant_batch(tick: int, t: float, value: np.ndarray, connections: Sequence[str], units: Sequence[str]) -> Batch:
    """The plant messages of B runs: value (B, K); names and units shared by the runs."""
    cols = {
        "I": [(False, int(tick))],
        "d": [(False, float(t)), (True, np.asarray(value, np.float64))],
        "i": [],
        "b": [],
    }

    def first() -> dict[str, Any]:
        return plant(tick, t, value[0], connections, units)

    return (tuple(connections), tuple(units)), first, cols

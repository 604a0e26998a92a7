"""Sensor models y = h(x) + v, v ~ N(0, R), vectorized over leading axes.

``SensorModel(name, h, R)``: ``h`` maps states (..., n) to outputs (..., p); ``R`` (p, p) symmetric positive
definite; ``jacobian(x)`` the (p, n) Jacobian (analytic when given, else central differences).

How a node group evaluates the sensors of many nodes (``blocks.estimators.signatures``) depends on what a
sensor declares about its outputs:

- ``C`` (p, n): the sensor is linear (``SensorModel.linear``); the linear sensors of one output dimension
  are evaluated for every node as one stacked product with each node's C;
- ``shared`` with ``columns`` (p,): output j is column ``columns[j]`` of a vectorized function
  (:class:`SharedOutputs`) that serves every sensor declaring it, or, where ``columns[j]`` is -1, linear
  with row ``rows[j]``; the sensors of one shared function are evaluated for every node in one call of it;
- nothing: ``h`` is called once per sensor (correct whatever it is, just slower on large networks).

``h`` must agree with the declarations (it stays the reference: ``SensorModel.__call__``, the Jacobian).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from dcukf.blocks.errors import BlockError
from dcukf.blocks.linalg import block_diag

Observation = Callable[[np.ndarray], np.ndarray]


def _as_R(name: str, R, p: int | None = None) -> np.ndarray:
    R = np.atleast_2d(np.asarray(R, dtype=np.float64))
    if R.ndim != 2 or R.shape[0] != R.shape[1]:
        raise BlockError(f"sensor '{name}': R must be a square (p, p) matrix, got shape {R.shape}")
    if p is not None and R.shape[0] != p:
        raise BlockError(f"sensor '{name}': R is {R.shape} but the sensor has p = {p} outputs")
    if not np.all(np.isfinite(R)) or not np.allclose(R, R.T, rtol=1e-12, atol=0.0):
        raise BlockError(f"sensor '{name}': R must be finite and symmetric")
    if np.linalg.eigvalsh(R).min() <= 0:
        raise BlockError(f"sensor '{name}': R must be positive definite (eigenvalues {np.linalg.eigvalsh(R)})")
    return 0.5 * (R + R.T)


@dataclass(frozen=True, eq=False)
class SharedOutputs:
    """A vectorized function serving the outputs of many sensors: ``h`` maps states (..., n) to its k outputs
    (..., k), for any leading shape. ``key``: what identifies the function; sensors whose ``shared`` have
    equal keys are evaluated together (one call over the sigma points of all their nodes)."""

    key: Hashable
    h: Observation
    k: int

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """All k outputs at x (..., n) -> (..., k)."""
        return self.h(x)


@dataclass(frozen=True)
class SensorModel:
    """One sensor (or several co-located channels stacked): y = h(x) + v, v ~ N(0, R).

    name: sensor name (the key of its samples); h: (..., n) -> (..., p); R: (p, p) SPD;
    jac: optional analytic Jacobian x (..., n) -> (..., p, n); C (p, n): the sensor is linear, y = C x;
    shared, columns (p,), rows (p, n): output j is column ``columns[j]`` of ``shared``, or (columns[j] = -1)
    linear with row ``rows[j]`` (see the module docstring).
    """

    name: str
    h: Observation
    R: np.ndarray
    jac: Callable[[np.ndarray], np.ndarray] | None = field(default=None, compare=False)
    C: np.ndarray | None = field(default=None, compare=False)
    shared: SharedOutputs | None = field(default=None, compare=False)
    columns: tuple[int, ...] | None = field(default=None, compare=False)
    rows: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "R", _as_R(self.name, self.R))
        p = self.R.shape[0]
        if self.C is not None:
            C = np.atleast_2d(np.asarray(self.C, dtype=np.float64))
            if C.shape[0] != p:
                raise BlockError(f"sensor '{self.name}': C is {C.shape} but R is {self.R.shape}")
            object.__setattr__(self, "C", C)
        if self.shared is None:
            if self.columns is not None or self.rows is not None:
                raise BlockError(f"sensor '{self.name}': columns / rows are given without the shared function")
            return
        if self.C is not None:
            raise BlockError(f"sensor '{self.name}': give either C (a linear sensor) or a shared function")
        cols = tuple(int(c) for c in (self.columns or ()))
        if len(cols) != p or any(not -1 <= c < self.shared.k for c in cols):
            raise BlockError(
                f"sensor '{self.name}': columns must be {p} indices into the {self.shared.k} outputs "
                f"of shared function {self.shared.key!r} (-1: a linear output), got {self.columns}"
            )
        object.__setattr__(self, "columns", cols)
        if min(cols) < 0:
            rows = None if self.rows is None else np.atleast_2d(np.asarray(self.rows, dtype=np.float64))
            if rows is None or rows.ndim != 2 or rows.shape[0] != p:
                raise BlockError(
                    f"sensor '{self.name}': outputs with column -1 are linear and need rows (p, n) "
                    f"with p = {p}, got {None if rows is None else rows.shape}"
                )
            rows = np.where(np.array(cols)[:, None] < 0, rows, 0.0)
            object.__setattr__(self, "rows", rows)
        elif self.rows is not None:
            raise BlockError(f"sensor '{self.name}': rows are given but no output is linear (columns {cols})")

    @property
    def is_linear(self) -> bool:
        """y = C x + v (``C`` (p, n) known): nodes with linear sensors of the same p are updated together."""
        return self.C is not None

    @property
    def is_shared(self) -> bool:
        """Whether the outputs are columns of a shared vectorized function (and linear rows)."""
        return self.shared is not None

    @property
    def p(self) -> int:
        """Output dimension."""
        return self.R.shape[0]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """h(x): (..., n) -> (..., p)."""
        return self.h(x)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """dh/dx at x (..., n) -> (..., p, n); central differences unless ``jac`` was given."""
        x = np.asarray(x, dtype=np.float64)
        if self.jac is not None:
            return np.asarray(self.jac(x), dtype=np.float64)
        n = x.shape[-1]
        step = 1e-6 * np.maximum(1.0, np.abs(x))  # (..., n)
        E = np.eye(n) * step[..., None, :]  # (..., n, n): row i perturbs coordinate i
        xp = self.h(x[..., None, :] + E)
        xm = self.h(x[..., None, :] - E)
        return np.swapaxes((xp - xm) / (2.0 * step[..., :, None]), -1, -2)

    @classmethod
    def linear(cls, name: str, C, R) -> "SensorModel":
        """y = C x + v with C (p, n)."""
        C = np.atleast_2d(np.asarray(C, dtype=np.float64))
        R = _as_R(name, R, C.shape[0])

        def h(x, C=C):
            x = np.asarray(x, dtype=np.float64)
            return (x.reshape(-1, C.shape[1]) @ C.T).reshape(x.shape[:-1] + (C.shape[0],))

        return cls(name, h, R, jac=lambda x, C=C: np.broadcast_to(C, np.shape(x)[:-1] + C.shape), C=C)

    @classmethod
    def from_plant(
        cls, spec, channels: str | Sequence[str], R, name: str | None = None, params: Mapping[str, float] | None = None
    ) -> "SensorModel":
        """Stack the named channels of a ``plants.spec.PlantSpec`` (duck-typed: ``h(names, x, params)``).

        R: measurement-noise covariance (p, p), p = number of channels (a scalar variance when p = 1).
        """
        names = (channels,) if isinstance(channels, str) else tuple(channels)
        valid = getattr(spec, "channel_names", None)
        if valid is not None:
            bad = [c for c in names if c not in valid]
            if bad:
                raise BlockError(f"sensor channels {bad} are not channels of plant '{spec.name}'; valid: {list(valid)}")
        label = name or "+".join(names)
        R = _as_R(label, R, len(names))
        p = dict(params) if params is not None else None
        h = lambda x, names=names, p=p: spec.h(names, np.asarray(x), p)  # noqa: E731
        return cls(label, h, R, **_declared(spec, names, p))


def _declared(spec, names: tuple[str, ...], params: Mapping[str, float] | None) -> dict:
    """What the plant channels ``names`` declare (``plants.spec.Channel``: ``row``, ``family``), as the keyword
    arguments C / jac (every channel linear) or shared / columns / rows (channels of one family, and linear
    ones); {} when a channel declares neither or they come from several families (then h is called as is)."""
    get = getattr(spec, "channel", None)
    if get is None:
        return {}
    chans = [get(c) for c in names]
    rows = [getattr(c, "row", None) for c in chans]
    fams = [getattr(c, "family", None) for c in chans]
    if all(r is not None for r in rows):
        C = np.array(rows, dtype=np.float64)
        return {"C": C, "jac": lambda x, C=C: np.broadcast_to(C, np.shape(x)[:-1] + C.shape)}
    families = {id(f): f for f in fams if f is not None}
    if len(families) != 1 or any(r is None and f is None for r, f in zip(rows, fams)):
        return {}
    fam = next(iter(families.values()))
    defaults = getattr(spec, "default_params", None)
    merged = dict(defaults()) if defaults is not None else {}
    merged.update(params or {})
    key = ("plant channels", id(fam), tuple(sorted(merged.items())))
    shared = SharedOutputs(key, lambda x, fam=fam, p=merged: fam.h(np.asarray(x), p), len(fam.names))
    cols = tuple(-1 if f is None else fam.names.index(c) for c, f in zip(names, fams))
    n = len(next(r for r in rows if r is not None)) if any(r is not None for r in rows) else 0
    lin = None if min(cols) >= 0 else np.array([r if r is not None else np.zeros(n) for r in rows])
    return {"shared": shared, "columns": cols, "rows": lin}


def stack(sensors: Sequence[SensorModel]) -> SensorModel:
    """One model stacking several independent sensors: h concatenated, R block-diagonal, and what they declare
    kept: linear sensors stack their C; sensors that are shared outputs of one function (same ``shared.key``)
    or linear stay one shared sensor (columns concatenated, linear outputs as column -1 with their rows), so a
    stacked PMU sensor is still evaluated with its family. Any other mix is a plain h."""
    if len(sensors) == 1:
        return sensors[0]
    hs = tuple(s.h for s in sensors)

    def h(x):
        return np.concatenate([np.reshape(f(x), np.shape(x)[:-1] + (-1,)) for f in hs], axis=-1)

    jacs = tuple(s.jacobian for s in sensors)
    name, R = "+".join(s.name for s in sensors), block_diag([s.R for s in sensors])
    jac = lambda x: np.concatenate([j(x) for j in jacs], axis=-2)  # noqa: E731
    if all(s.is_linear for s in sensors):
        return SensorModel(name, h, R, jac=jac, C=np.concatenate([s.C for s in sensors]))
    keys = {s.shared.key for s in sensors if s.is_shared}
    if len(keys) == 1 and all(s.is_shared or s.is_linear for s in sensors):
        shared = next(s.shared for s in sensors if s.is_shared)
        widths = [s.C.shape[1] for s in sensors if s.is_linear] + [
            s.rows.shape[1] for s in sensors if s.rows is not None
        ]
        n = widths[0] if widths else 0  # the rows are used only when some output is linear
        cols: list[int] = []
        rows: list[np.ndarray] = []
        for s in sensors:
            if s.is_linear:
                cols += [-1] * s.p
                rows += list(s.C)
            else:
                cols += list(s.columns)
                rows += list(s.rows) if s.rows is not None else [np.zeros(n)] * s.p
        return SensorModel(
            name, h, R, jac=jac, shared=shared, columns=tuple(cols), rows=np.array(rows) if min(cols) < 0 else None
        )
    return SensorModel(name, h, R, jac=jac)

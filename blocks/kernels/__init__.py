"""Compiled kernels (numba) for the node groups: pure functions over node-runs, one module per concept.

- :mod:`blocks.kernels.jit`: numba imported with its cache in the per-user cache folder, the compile
  announcement;
- :mod:`blocks.kernels.small`: small Cholesky factorizations, triangular inverses and solves;
- :mod:`blocks.kernels.unscented`: the CUKF prediction (linear models; any model from its sigma points'
  images) and update (linear sensors);
- :mod:`blocks.kernels.fusion`: renormalized weights, state and information fusion.

The groups that use them are in :mod:`blocks.estimators.compiled`. :func:`warm_kernels` compiles the
kernels of a state dimension n, :func:`warm_update` the update of n with p stacked outputs (or loads them
from numba's cache), once per process, and a compile is announced on stderr (one line with its duration).
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.kernels.jit import available, cache_dir, unavailable_reason, warm


def _state(n: int, M: int = 1) -> list[np.ndarray]:
    """A small state (x, P, U, Li, Pi) of M node-runs (zeros, identities): the kernels' argument types."""
    eye = np.tile(np.eye(n), (M, 1, 1))
    return [np.zeros((M, n)), eye, eye.copy(), eye.copy(), eye.copy()]


def _outputs(n: int, M: int = 1) -> list[np.ndarray]:
    return [np.empty((M, n))] + [np.empty((M, n, n)) for _ in range(4)]


def _node_group_calls(n: int) -> list:
    """Calls of the prediction and fusion kernels for state dimension n on one node-run."""
    from dcukf.blocks.kernels import fusion, unscented

    dims, W = (0,) * n, np.full(2 * n + 1, 1.0 / 3.0)
    skip, code = np.zeros((1, 1), dtype=bool), np.empty((1, 1), dtype=np.int8)
    nbr, dl, c = np.zeros((1, 1), dtype=np.int64), np.ones((1, 1, 1), dtype=bool), np.ones((1, 1))

    def predict():
        unscented.predict_linear(
            dims,
            *_state(n),
            skip[0],
            np.eye(n),
            np.zeros((1, n)),
            np.eye(n),
            W,
            1.5,
            1,
            True,
            *_outputs(n),
            np.empty((1, n, n)),
            np.empty((1, n, n)),
            code[0],
        )

    def fuse():
        st = [a.reshape((1,) + a.shape) for a in _state(n)]
        out = [a.reshape((1,) + a.shape) for a in _outputs(n)]
        fusion.fuse_state(dims, st[0], nbr, dl, c, skip, out[0], code)
        fusion.fuse_information(dims, *st, np.empty((1, 1, n)), nbr, dl, c, skip, True, *out, code)
        fusion.fuse_moments(dims, *st, nbr, dl, c, skip, *out, code)

    def predict_any():
        unscented.predict_images(
            dims,
            *_state(n),
            skip[0],
            np.zeros((1, 2 * n + 1, n)),
            np.zeros((1, n)),
            np.eye(n),
            W,
            W,
            1.5,
            1,
            True,
            *_outputs(n),
            np.empty((1, n, n)),
            np.empty((1, n, n)),
            code[0],
        )

    return [predict, predict_any, fuse]


def _update_calls(n: int, p: int) -> list:
    """A call of the linear update kernel for state dimension n and p stacked outputs on one node-run."""
    from dcukf.blocks.kernels import unscented

    def update():
        unscented.update_linear(
            (0,) * n,
            (0,) * p,
            *_state(n),
            np.zeros(1, dtype=np.int64),
            1,
            np.ones((1, p, n)),
            np.eye(p)[None],
            np.zeros((1, 1, p)),
            np.zeros((1, 1), dtype=bool),
            np.full(2 * n + 1, 1.0 / 3.0),
            1.5,
            1,
            True,
            *_outputs(n),
            np.empty((1, 1, p)),
            np.empty((1, 1, p, p)),
            np.empty((1, 1)),
            np.empty((1, 1, p, n)),
            np.empty((1, 1, p, p)),
            np.empty((1, 1, n, n)),
            np.empty((1, 1), dtype=np.int8),
        )

    return [update]


def warm_kernels(n: int) -> float:
    """Compile (or load from the cache) the prediction and fusion kernels for state dimension n, once per
    process and n; seconds taken (0 when warm)."""
    from dcukf.blocks.kernels import fusion, unscented

    return warm(
        f"node-group (n = {n})",
        _node_group_calls(n),
        [
            unscented.predict_linear,
            unscented.predict_images,
            fusion.fuse_state,
            fusion.fuse_information,
            fusion.fuse_moments,
        ],
    )


def warm_update(n: int, p: int) -> float:
    """As :func:`warm_kernels` for the linear update with p stacked outputs (compiled per (n, p))."""
    from dcukf.blocks.kernels import unscented

    return warm(f"update (n = {n}, p = {p})", _update_calls(n, p), [unscented.update_linear])


__all__ = ["available", "unavailable_reason", "cache_dir", "warm_kernels", "warm_update"]

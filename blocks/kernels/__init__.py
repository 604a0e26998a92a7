"""Compiled kernels (numba) for the node groups: pure functions over node-runs, one module per concept.

- :mod:`blocks.kernels.jit`: numba imported with its cache in the per-user cache folder, the compile
  announcement;
- :mod:`blocks.kernels.small`: small Cholesky factorizations, triangular inverses and solves;
- :mod:`blocks.kernels.unscented`: the CUKF prediction and update for linear models and linear sensors;
- :mod:`blocks.kernels.fusion`: renormalized weights, state and information fusion.

The groups that use them are in :mod:`blocks.estimators.compiled`. :func:`warm_kernels` compiles every
kernel (or loads it from numba's cache) once per process and announces a compile on stderr.
"""

from __future__ import annotations

import numpy as np

from dcukf.blocks.kernels.jit import available, cache_dir, unavailable_reason, warm


def _calls():
    from dcukf.blocks.kernels import fusion, unscented
    n, p, M, B, L, K = 2, 1, 1, 1, 1, 1
    eye = np.tile(np.eye(n), (M, 1, 1))
    Wm = np.full(2 * n + 1, 1.0 / 3.0)
    st = [np.zeros((M, n)), eye.copy(), eye.copy(), eye.copy(), eye.copy()]

    def outs():
        return [np.empty((M, n)), np.empty((M, n, n)), np.empty((M, n, n)), np.empty((M, n, n)), np.empty((M, n, n))]

    def predict():
        unscented.predict_linear(*st, np.zeros(M, dtype=bool), np.eye(n), np.zeros((M, n)), np.eye(n), Wm,
                                 1.5, 1, True, *outs(), np.empty((M, n, n)), np.empty((M, n, n)),
                                 np.empty(M, dtype=np.int8))
        return [unscented.predict_linear]

    def update():
        unscented.update_linear(*st, np.zeros(L, dtype=np.int64), L, np.ones((L, p, n)), np.ones((L, p, p)),
                                np.zeros((B, L, p)), np.zeros((B, L), dtype=bool), Wm, 1.5, 1, True,
                                *outs(), np.empty((B, L, p)), np.empty((B, L, p, p)), np.empty((B, L)),
                                np.empty((B, L, p, n)), np.empty((B, L, p, p)), np.empty((B, L, n, n)),
                                np.empty((B, L), dtype=np.int8))
        return [unscented.update_linear]

    def fuse():
        x, Pi = np.zeros((B, L, n)), np.tile(np.eye(n), (B, L, 1, 1))
        nbr = np.zeros((L, K), dtype=np.int64)
        dl = np.ones((K, B, L), dtype=bool)
        c = np.ones((K, B * L))
        skip = np.zeros((B, L), dtype=bool)
        fusion.fuse_state(x, nbr, dl, c, skip, np.empty_like(x), np.empty((B, L), dtype=np.int8))
        q = np.empty((M, n))
        fusion.information_vectors(x.reshape(M, n), Pi.reshape(M, n, n), q)
        o = [np.empty((B, L, n))] + [np.empty((B, L, n, n)) for _ in range(4)]
        fusion.fuse_information(x, Pi.copy(), Pi.copy(), Pi.copy(), Pi, q.reshape(B, L, n), nbr, dl, c, skip, True, *o,
                                np.empty((B, L), dtype=np.int8))
        o = [np.empty((B, L, n))] + [np.empty((B, L, n, n)) for _ in range(4)]
        fusion.fuse_moments(x, Pi.copy(), Pi.copy(), Pi.copy(), Pi, nbr, dl, c, skip, *o,
                            np.empty((B, L), dtype=np.int8))
        return [fusion.fuse_state, fusion.information_vectors, fusion.fuse_information, fusion.fuse_moments]

    return [predict, update, fuse]


def warm_kernels() -> float:
    """Compile (or load from the cache) every kernel once per process; seconds taken (0 when warm)."""
    return warm("node-group", _calls())


__all__ = ["available", "unavailable_reason", "cache_dir", "warm_kernels"]

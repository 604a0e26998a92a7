"""Input checks the evaluation metrics share (``accuracy``, ``observability``, ``consistency``,
``communication``, ``uncertainty``): each raises ``ValueError`` naming the argument, what was wrong and what
is valid."""

from __future__ import annotations

import numpy as np


def as_array(name: str, a: object, min_ndim: int) -> np.ndarray:
    """``a`` as a float64 array with at least ``min_ndim`` axes; ``ValueError`` naming ``name`` otherwise."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim < min_ndim:
        raise ValueError(f"{name}: expected an array with at least {min_ndim} axes, got shape {arr.shape}")
    return arr


def check_square(name: str, a: np.ndarray) -> None:
    """``ValueError`` naming ``name`` unless the last two axes of ``a`` are square."""
    if a.shape[-1] != a.shape[-2]:
        raise ValueError(f"{name}: the last two axes must be square (n, n), got shape {a.shape}")


def first_index(mask: np.ndarray) -> tuple[int, ...]:
    """The index of the first True entry of ``mask`` (for messages)."""
    return tuple(int(i) for i in np.argwhere(mask)[0])


def range_basis(Pi: np.ndarray) -> np.ndarray:
    """Orthonormal basis U (n, m) of the range of the orthogonal projector ``Pi`` (n, n)."""
    Pi = np.asarray(Pi, dtype=np.float64)
    if Pi.ndim != 2 or Pi.shape[0] != Pi.shape[1]:
        raise ValueError(f"Pi: expected a square (n, n) projector, got shape {Pi.shape}")
    if not np.allclose(Pi, Pi.T, atol=1e-10) or not np.allclose(Pi @ Pi, Pi, atol=1e-10):
        raise ValueError(
            "Pi: not an orthogonal projector (must be symmetric and idempotent, e.g. from dcukf.quotient.projector(V))"
        )
    w, Q = np.linalg.eigh(0.5 * (Pi + Pi.T))
    U = Q[:, w > 0.5]
    if U.shape[1] == 0:
        raise ValueError("Pi: projects onto {0}; the invisible subspace V must not be the whole space")
    return U

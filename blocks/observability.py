"""Observability decomposition of a node's pair (F, H) (the paper's Lemma 1) for the subspace filter.

The unobservable subspace of (F, H) is the null space of O = [H; H M; ...; H M^{n-1}]. With
M = (F - I)/dt the Krylov space, hence the null space, is the same as with M = F (a polynomial change of
basis), and O is far better conditioned at small dt; for a linear model built from continuous matrices the
continuous A is used. With W an orthonormal basis of the null space and U one of its complement,
Theta = [U W]^T is orthogonal and Theta F Theta^T is block lower-triangular ([[F_oo, 0], [F_uo, F_uu]]):
U^T F W = 0 because span W is F-invariant. When the pair is fully observable Theta = I.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dcukf.blocks.errors import BlockError


@dataclass(frozen=True)
class Decomposition:
    """Theta (n, n) = [U W]^T; U (n, r) observable basis, W (n, n - r) unobservable basis; r the rank;
    ``singular_values`` of the (row-normalized) observability matrix."""

    Theta: np.ndarray
    U: np.ndarray
    W: np.ndarray
    rank: int
    singular_values: np.ndarray


def observability_matrix(M: np.ndarray, H: np.ndarray) -> np.ndarray:
    """[H; H M; ...; H M^{n-1}] for M (n, n), H (p, n) -> (n p, n)."""
    n = M.shape[0]
    blocks, Hk = [], np.asarray(H, dtype=np.float64)
    for _ in range(n):
        blocks.append(Hk)
        Hk = Hk @ M
    return np.vstack(blocks) if blocks else np.zeros((0, n))


def decompose(
    F: np.ndarray, H: np.ndarray, dt: float | None = None, A_c: np.ndarray | None = None, tol: float = 1e-9
) -> Decomposition:
    """Observability decomposition of the discrete pair (F (n, n), H (p, n)).

    A_c: continuous matrix (used instead of F when given); dt: base period [s] (M = (F - I)/dt when A_c is
    not given; M = F when dt is None too). tol: relative singular-value tolerance for the rank.
    """
    F = np.asarray(F, dtype=np.float64)
    n = F.shape[0]
    H = np.asarray(H, dtype=np.float64).reshape(-1, n)
    if not (0 < tol < 1):
        raise BlockError(f"option 'rank_tol' = {tol!r} must lie in (0, 1)")
    M = np.asarray(A_c, dtype=np.float64) if A_c is not None else (F if dt is None else (F - np.eye(n)) / dt)
    O = observability_matrix(M, H)
    if O.shape[0] == 0 or not np.any(O):
        return Decomposition(np.eye(n), np.zeros((n, 0)), np.eye(n), 0, np.zeros(0))
    norms = np.linalg.norm(O, axis=1)
    O = O[norms > 0] / norms[norms > 0, None]
    # U of O (n p x n p) is never used: with at least n rows the thin SVD has every right singular vector
    _, s, Vt = np.linalg.svd(O, full_matrices=O.shape[0] < n)
    r = int(np.sum(s > tol * s[0]))
    if r == n:
        return Decomposition(np.eye(n), np.eye(n), np.zeros((n, 0)), n, s)
    U, W = Vt[:r].T, Vt[r:].T
    return Decomposition(np.vstack([U.T, W.T]), U, W, r, s)

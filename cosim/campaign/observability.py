"""Collective detectability: the windowed one-hop collective-detectability Gramian (eq. gramian) and its
projected floor, observability ranks and null spaces, and the spectral radius of a linear error map on the
quotient.

Gramian inputs are per node along time: ``F``, ``J`` of shape (..., T, n, n) (time on axis -3; use
``np.moveaxis`` to bring a (R, T, L, n, n) log into (R, L, T, n, n)). The only Python loops run over the
Gramian window (N) or over nodes. Bad input raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import control
import numpy as np

from dcukf.cosim.campaign.arrays import as_array, check_square, first_index, range_basis


# ------------------------------------------------------------------------------------------------ Gramian
def collective_information(
    J: np.ndarray,
    neighbours: Sequence[Sequence[int]] | np.ndarray,
    sampled: np.ndarray | None = None,
    delivered: np.ndarray | None = None,
) -> np.ndarray:
    """J^col_{l,t} = sum over j in N_l of J_{j,t} (Definition "collective"; an empty sum is zero).

    J (..., T, L, n, n): per-node realized information increments H^T (R + Σ)^{-1} H (zero where the node did
    not sample). neighbours: for each node position l = 0..L-1 the positions of its neighbourhood N_l (include
    l itself, as the benchmarks do), or an (L, L) 0/1 matrix with A[l, j] = 1 for j in N_l.
    sampled (..., T, L) bool, optional: J entries of nodes that did not sample are ignored (may be NaN).
    delivered (..., T, L, L) bool, optional: delivered[..., t, l, j] says node j's increment reached node l at
    tick t (a lost packet is a tick with J = 0). Returns (..., T, L, n, n).
    """
    Ja = as_array("J", J, 4)
    check_square("J", Ja)
    L = Ja.shape[-3]
    if isinstance(neighbours, np.ndarray) and neighbours.ndim == 2:
        A = np.asarray(neighbours, dtype=np.float64)
        if A.shape != (L, L) or not np.all((A == 0) | (A == 1)):
            raise ValueError(f"neighbours: expected an (L, L) = ({L}, {L}) 0/1 matrix, got shape {A.shape}")
    else:
        if len(neighbours) != L:
            raise ValueError(f"neighbours: expected one neighbourhood per node (L = {L}), got {len(neighbours)}")
        A = np.zeros((L, L))
        for l, nb in enumerate(neighbours):
            for j in nb:
                if not 0 <= int(j) < L:
                    raise ValueError(f"neighbours[{l}]: node position {j} out of range 0..{L - 1}")
                A[l, int(j)] = 1.0
    if sampled is not None:
        s = np.asarray(sampled, dtype=bool)
        if s.shape != Ja.shape[:-2]:
            raise ValueError(f"sampled: expected shape {Ja.shape[:-2]} (..., T, L), got {s.shape}")
        Ja = np.where(s[..., None, None], Ja, 0.0)
    if not np.all(np.isfinite(Ja)):
        raise ValueError(
            f"J: non-finite entry at index {first_index(~np.isfinite(Ja))}; pass `sampled` to mask "
            "ticks without a sample, and leave divergent runs out"
        )
    if delivered is None:
        Jc = np.einsum("lj,...jab->...lab", A, Ja)
    else:
        d = np.asarray(delivered, dtype=bool)
        if d.shape != Ja.shape[:-2] + (L,):
            raise ValueError(f"delivered: expected shape {Ja.shape[:-2] + (L,)} (..., T, L, L), got {d.shape}")
        Jc = np.einsum("...lj,...jab->...lab", A * d, Ja)
    return 0.5 * (Jc + np.swapaxes(Jc, -1, -2))


def windowed_gramian(F: np.ndarray, J_col: np.ndarray, N: int) -> np.ndarray:
    """The windowed one-hop collective-detectability Gramian of eq. (17), for every tick.

    F (..., T, n, n): F[..., t, :, :] is the node's realized linearization of the prediction *into* tick t
    (from t-1 to t), i.e. the paper's F_{l,t-1}; F[..., 0, :, :] is never used (tick 0 does not predict).
    J_col (..., T, n, n): the node's collective increments J^col_{l,t} (``collective_information``).
    Returns G (..., T, n, n) with, for n_ >= N-1,
        G_{n_} = sum_{k=n_-N+1}^{n_} Φ(k,n_)ᵀ J^col_k Φ(k,n_),   Φ(k,n_) = Φ(n_,k)⁻¹,
        Φ(n_,k) = F_{n_-1}···F_k (paper indices) = F[n_] F[n_-1] ··· F[k+1] (array indices),
    and NaN for n_ < N-1 (window not yet full). Φ(k,n_) is built by the recursion Φ(k-1,n_) = F[k]⁻¹ Φ(k,n_)
    with linear solves (no explicit inverse), N-1 batched solves in total. Units: those of J (inverse state
    units squared).
    """
    Fa = as_array("F", F, 3)
    Ja = as_array("J_col", J_col, 3)
    check_square("F", Fa)
    check_square("J_col", Ja)
    if Fa.shape != Ja.shape:
        raise ValueError(f"F and J_col: shapes must match (..., T, n, n), got {Fa.shape} and {Ja.shape}")
    if int(N) != N or N < 1:
        raise ValueError(f"N: window length must be an integer >= 1, got {N}")
    N = int(N)
    T, nx = Fa.shape[-3], Fa.shape[-1]
    G = np.full(Fa.shape, np.nan)
    if T < N:
        return G
    if not np.all(np.isfinite(Ja)):
        raise ValueError(f"J_col: non-finite entry at index {first_index(~np.isfinite(Ja))}")
    if N > 1 and not np.all(np.isfinite(Fa[..., 1:, :, :])):
        bad = first_index(~np.isfinite(Fa[..., 1:, :, :]))
        raise ValueError(f"F: non-finite entry at index {bad[:-3] + (bad[-3] + 1,) + bad[-2:]}")
    ticks = np.arange(N - 1, T)
    M = np.broadcast_to(np.eye(nx), Fa.shape[:-3] + (ticks.size, nx, nx)).copy()  # Φ(n_, n_) = I
    acc = Ja[..., ticks, :, :].copy()
    for j in range(1, N):
        # Φ(n_-j, n_) = F[n_-j+1]⁻¹ Φ(n_-j+1, n_)
        try:
            M = np.linalg.solve(Fa[..., ticks - j + 1, :, :], M)
        except np.linalg.LinAlgError:
            raise ValueError(
                "F: a realized linearization is singular, so Φ(k, n) = Φ(n, k)⁻¹ does not exist "
                "(eq. (17) needs invertible F)"
            ) from None
        acc += np.swapaxes(M, -1, -2) @ Ja[..., ticks - j, :, :] @ M
    G[..., ticks, :, :] = 0.5 * (acc + np.swapaxes(acc, -1, -2))
    return G


def projected_min_eigenvalue(G: np.ndarray, Pi: np.ndarray) -> np.ndarray:
    """λmin of G restricted to V^⊥ per matrix: eigenvalues of UᵀGU, U an orthonormal basis of range(Π).

    G (..., n, n) -> (...); NaN where G is non-finite (e.g. ticks before the window is full).
    """
    Ga = as_array("G", G, 2)
    check_square("G", Ga)
    U = range_basis(Pi)
    if U.shape[0] != Ga.shape[-1]:
        raise ValueError(f"Pi: dimension {U.shape[0]} does not match G (..., {Ga.shape[-1]}, {Ga.shape[-1]})")
    M = U.T @ Ga @ U
    M = 0.5 * (M + np.swapaxes(M, -1, -2))
    finite = np.all(np.isfinite(M), axis=(-1, -2))
    out = np.full(M.shape[:-2], np.nan)
    if np.any(finite):
        out[finite] = np.linalg.eigvalsh(M[finite])[..., 0]
    return out


def gramian_floor(G: np.ndarray, Pi: np.ndarray, N: int) -> np.ndarray:
    """Projected eigenvalue floor of eq. (17): min over ticks n_ >= N of λmin(UᵀG_{n_}U).

    G (..., T, n, n) from ``windowed_gramian`` with the same window N; Π the projector onto V^⊥ (``projector``).
    Returns (...) (e.g. one value per node for G (L, T, n, n)): the largest β with G_{n_} ⪰ β Π for all
    n_ >= N in the data. Raises if T <= N or if G is non-finite at a tick n_ >= N.
    """
    Ga = as_array("G", G, 3)
    if Ga.shape[-3] <= N:
        raise ValueError(f"G: needs more than N = {N} ticks for a floor over n >= N, got T = {Ga.shape[-3]}")
    lam = projected_min_eigenvalue(Ga[..., N:, :, :], Pi)
    if not np.all(np.isfinite(lam)):
        raise ValueError(f"G: non-finite Gramian at index {first_index(~np.isfinite(lam))} (ticks counted from N)")
    return np.min(lam, axis=-1)


# ---------------------------------------------------------------------------------------- observability
def _obsv_svd(A: np.ndarray, C: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    Aa = np.asarray(A, dtype=np.float64)
    Ca = np.atleast_2d(np.asarray(C, dtype=np.float64))
    if Aa.ndim != 2 or Aa.shape[0] != Aa.shape[1]:
        raise ValueError(f"A: expected a square (n, n) matrix, got shape {Aa.shape}")
    if Ca.ndim != 2 or Ca.shape[1] != Aa.shape[0]:
        raise ValueError(f"C: expected (p, {Aa.shape[0]}) to match A, got shape {Ca.shape}")
    if not rtol > 0:
        raise ValueError(f"rtol: must be > 0, got {rtol}")
    O = np.asarray(control.obsv(Aa, Ca))
    _, s, Vt = np.linalg.svd(O)
    return s, Vt


def observability_rank(A: np.ndarray, C: np.ndarray, rtol: float = 1e-9) -> int:
    """Rank of the observability matrix O = [C; CA; ...; CA^{n-1}] (``control.obsv``) of the pair (A, C).

    A (n, n) continuous or discrete, C (p, n). The rank counts singular values σ_i of O with
    σ_i > rtol * σ_max (a *relative* tolerance: discretized pairs at small Δ are badly scaled, see
    benchmarks.md; 1e-9 suits the three-inertia pair at Δ = 0.05 s). A zero O has rank 0.
    """
    s, _ = _obsv_svd(A, C, rtol)
    if s.size == 0 or s[0] == 0.0:
        return 0
    return int(np.sum(s > rtol * s[0]))


def nullspace(A: np.ndarray, C: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (n, n - rank) of the unobservable subspace ker O of (A, C), same tolerance rule as
    ``observability_rank`` (right singular vectors of O whose σ_i <= rtol * σ_max, or of zero σ)."""
    s, Vt = _obsv_svd(A, C, rtol)
    nx = Vt.shape[1]
    r = 0 if (s.size == 0 or s[0] == 0.0) else int(np.sum(s > rtol * s[0]))
    return Vt[r:nx].T.copy()


def local_and_collective_ranks(
    A: np.ndarray, C_by_node: Sequence[np.ndarray], rtol: float = 1e-9
) -> tuple[list[int], int]:
    """Local observability ranks of (A, C_l) for every node and the collective rank of (A, [C_1; ...; C_L]).

    C_by_node: one (p_l, n) output matrix per node (the rows of the sensors the node holds).
    Returns (ranks per node, collective rank); tolerance as in ``observability_rank``.
    """
    if len(C_by_node) == 0:
        raise ValueError("C_by_node: needs at least one node's output matrix")
    Cs = [np.atleast_2d(np.asarray(C, dtype=np.float64)) for C in C_by_node]
    local = [observability_rank(A, C, rtol) for C in Cs]
    return local, observability_rank(A, np.vstack(Cs), rtol)


# ------------------------------------------------------------------------------- error map on the quotient
class QuotientRadius(NamedTuple):
    """Spectral radius of a linear error map on the quotient: ``per_tick`` = ``over_steps`` ** (1 / steps),
    ``over_steps`` the spectral radius of the map over ``steps`` ticks restricted to the quotient,
    ``invariant_dim`` the dimension of the largest invariant subspace the projection does not see (left out),
    ``eigenvalues`` those of the quotient map (complex)."""

    per_tick: float
    over_steps: float
    steps: int
    invariant_dim: int
    eigenvalues: np.ndarray


def invariant_subspace_in_kernel(A: np.ndarray, C: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (D, s) of the largest A-invariant subspace contained in ker C: the unobservable
    subspace of the pair (A, C), found as S_0 = ker C, S_{k+1} = {x in S_k : A x in S_k} (SVD null spaces with
    singular values <= rtol * max(1, |A|, |C|) counted as zero) until the dimension stops falling."""
    A = as_array("A", A, 2)
    check_square("A", A)
    C = np.atleast_2d(as_array("C", C, 1))
    if C.shape[1] != A.shape[0]:
        raise ValueError(f"C: expected (p, {A.shape[0]}) to match A, got shape {C.shape}")
    tol = rtol * max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(C, 2)) if C.size else 1.0)

    def null(M: np.ndarray) -> np.ndarray:
        if M.shape[0] == 0:
            return np.eye(M.shape[1])
        _, s, Vt = np.linalg.svd(M)
        r = int(np.sum(s > tol))
        return Vt[r:].T

    Q = null(C)
    while Q.shape[1]:
        R = A @ Q
        N = null(R - Q @ (Q.T @ R))
        if N.shape[1] == Q.shape[1]:
            break
        if N.shape[1] == 0:
            return Q[:, :0]
        Q, _ = np.linalg.qr(Q @ N)
    return Q


def quotient_spectral_radius(
    Phi: np.ndarray, Pi: np.ndarray, nodes: int, steps: int = 1, rtol: float = 1e-6
) -> QuotientRadius:
    """Spectral radius of a network's linear error map on the quotient by the invisible subspace V.

    Phi (L n, L n): the map e_k -> e_{k+steps} of the stacked node errors [e_1; ...; e_L] (node blocks of n)
    over ``steps`` ticks (e.g. one hyperperiod of the sampling schedule, so the map of a periodic steady state
    is time-invariant); Pi (n, n) the projector onto V^⊥ (identity without an invisible subspace); ``nodes``
    L. The reported errors are C e with C = I_L ⊗ Uᵀ (U an orthonormal basis of range Pi). Directions the
    projection never sees form the largest Phi-invariant subspace S in ker C (``invariant_subspace_in_kernel``:
    e.g. a common drift along v at every node); the quotient map is Phi induced on R^{Ln}/S, ZᵀΦZ with Z an
    orthonormal basis of S^⊥, and its spectral radius is the asymptotic growth rate per ``steps`` ticks of the
    projected error. ``per_tick`` = that radius ** (1 / steps): < 1 means the projected error map is
    asymptotically stable. ``rtol``: a direction whose image leaks into the quotient by less than
    rtol * max(1, |Φ|) counts as unseen (on the three-inertia information mean the spread of the nodes' errors
    along v leaks by 1e-7 per hyperperiod: numerically the node-wise V is invariant, and a tolerance near
    rounding, 1e-9, would split that null space at random).
    """
    Phi = as_array("Phi", Phi, 2)
    check_square("Phi", Phi)
    Pi = np.asarray(Pi, dtype=np.float64)
    n = Pi.shape[0]
    if int(nodes) != nodes or nodes < 1 or Phi.shape[0] != nodes * n:
        raise ValueError(
            f"Phi: expected ({nodes} x {n}, {nodes} x {n}) for L = {nodes} nodes of n = {n}, got {Phi.shape}"
        )
    if int(steps) != steps or steps < 1:
        raise ValueError(f"steps: must be an integer >= 1, got {steps}")
    U = range_basis(Pi) if not np.allclose(Pi, np.eye(n)) else np.eye(n)
    C = np.kron(np.eye(int(nodes)), U.T)
    S = invariant_subspace_in_kernel(Phi, C, rtol)
    D = Phi.shape[0]
    if S.shape[1]:
        Qf, _ = np.linalg.qr(S, mode="complete")
        Z = Qf[:, S.shape[1] :]
    else:
        Z = np.eye(D)
    ev = np.linalg.eigvals(Z.T @ Phi @ Z) if Z.shape[1] else np.zeros(0, dtype=complex)
    rho = float(np.max(np.abs(ev))) if ev.size else 0.0
    return QuotientRadius(rho ** (1.0 / steps), rho, int(steps), int(S.shape[1]), ev)

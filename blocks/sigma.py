"""Symmetric sigma-point rules (the paper's Appendix A): points and weights from (x, Cholesky factor of P).

Both rules place points at x +/- s L_i (L_i the i-th column of the lower Cholesky factor of P), every
off-centre point with the same weight w = 1 / (2 s^2), which reproduces mean and covariance exactly:

- :class:`ScaledSymmetric`: 2n+1 points, the scaled unscented set. lambda = alpha^2 (n + kappa) - n,
  s = sqrt(n + lambda), W0m = lambda / (n + lambda), W0c = W0m + 1 - alpha^2 + beta. The paper's choice is
  alpha = 1, beta = 0, n + kappa = 3 (the default), which makes W0 negative for n > 3.
- :class:`EqualWeight`: 2n points x +/- sqrt(n) L_i, each with weight 1 / (2n).

The CUKF core (:mod:`blocks.cukf`) relies on this symmetric layout: point 1..n are the "+" points,
n+1..2n the "-" points, preceded by the centre point when the rule has one.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dcukf.blocks.errors import BlockError


@dataclass(frozen=True)
class Layout:
    """Weights of a symmetric rule at dimension n.

    ``Wm``, ``Wc`` (N,) mean and covariance weights, ``s`` the spread factor, ``w`` the weight of each
    off-centre point, ``c`` 1 if there is a centre point (index 0) else 0.
    """

    n: int
    Wm: np.ndarray
    Wc: np.ndarray
    s: float
    w: float
    c: int

    @property
    def N(self) -> int:
        return self.Wm.shape[0]


class SigmaRule(ABC):
    """A symmetric sigma-point rule; ``layout(n)`` gives weights, ``points(x, L)`` the points."""

    name: str

    @abstractmethod
    def layout(self, n: int) -> Layout:
        """Weights and spread factor at state dimension n."""

    def deviations(self, L: np.ndarray) -> np.ndarray:
        """Sigma-point deviations dX (B, N, n) from the mean (0, +s L_i, -s L_i), L (B, n, n) lower
        Cholesky factors: the points are x + dX."""
        n = L.shape[-1]
        lay = self.layout(n)
        X = np.empty((L.shape[0], lay.N, n))
        c = lay.c
        if c:
            X[:, 0] = 0.0
        np.multiply(np.swapaxes(L, -1, -2), lay.s, out=X[:, c : c + n])  # row i = s * column i of L
        np.negative(X[:, c : c + n], out=X[:, c + n :])
        return X

    def points(self, x: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Sigma points (B, N, n) from means x (B, n) and lower Cholesky factors L (B, n, n)."""
        X = self.deviations(L)
        X += x[:, None, :]
        return X


class ScaledSymmetric(SigmaRule):
    """The scaled symmetric 2n+1 set; default alpha = 1, beta = 0, kappa = 3 - n (n + kappa = 3)."""

    def __init__(self, alpha: float = 1.0, beta: float = 0.0, kappa: float | None = None):
        if not (alpha > 0 and math.isfinite(alpha)):
            raise BlockError(f"sigma rule 'scaled': alpha = {alpha!r} must be a positive finite number")
        if not math.isfinite(beta):
            raise BlockError(f"sigma rule 'scaled': beta = {beta!r} must be finite")
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), kappa
        self.name = "scaled"
        self._layout = lru_cache(maxsize=None)(self._make)

    def __repr__(self) -> str:
        k = "3-n" if self.kappa is None else self.kappa
        return f"ScaledSymmetric(alpha={self.alpha}, beta={self.beta}, kappa={k})"

    def _make(self, n: int) -> Layout:
        kappa = 3.0 - n if self.kappa is None else float(self.kappa)
        c = self.alpha**2 * (n + kappa)
        if not c > 0:
            raise BlockError(f"sigma rule 'scaled': alpha^2 (n + kappa) = {c} must be > 0 (n = {n}, kappa = {kappa})")
        lam = c - n
        w = 1.0 / (2.0 * c)
        Wm = np.full(2 * n + 1, w)
        Wc = Wm.copy()
        Wm[0] = lam / c
        Wc[0] = lam / c + 1.0 - self.alpha**2 + self.beta
        return Layout(n, Wm, Wc, math.sqrt(c), w, 1)

    def layout(self, n: int) -> Layout:
        return self._layout(n)


class EqualWeight(SigmaRule):
    """The equal-weight 2n set x +/- sqrt(n) L_i, weights 1 / (2n)."""

    name = "equal"

    def __init__(self):
        self._layout = lru_cache(maxsize=None)(self._make)

    def __repr__(self) -> str:
        return "EqualWeight()"

    @staticmethod
    def _make(n: int) -> Layout:
        if n < 1:
            raise BlockError("sigma rule 'equal' needs a state dimension n >= 1")
        W = np.full(2 * n, 1.0 / (2 * n))
        return Layout(n, W, W.copy(), math.sqrt(n), 1.0 / (2 * n), 0)

    def layout(self, n: int) -> Layout:
        return self._layout(n)


RULES = {"scaled": ScaledSymmetric, "equal": EqualWeight}


def get_rule(rule: str | SigmaRule) -> SigmaRule:
    """A rule object from its name ('scaled' or 'equal') or the object itself."""
    if isinstance(rule, SigmaRule):
        return rule
    if isinstance(rule, str) and rule in RULES:
        return RULES[rule]()
    raise BlockError(f"option 'rule' = {rule!r}: valid are {', '.join(repr(k) for k in RULES)} or a SigmaRule object")

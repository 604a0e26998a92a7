"""The swing equations compiled with numba: one pass per point, the numpy twin (``twin.SwingEquations``) being the
reference (equal to it to 1e-12; tests/plants/test_power_grid.py).

Why: at n = 96 (NPCC) and for many PMU nodes the filters' cost is their sigma points through the vector field,
and numpy spends it in ``einsum`` over (points, m) arrays (about 5.4 us per point at m = 48, 0.38 us at m = 5,
measured under load) where one compiled loop per point takes 1.6 and 0.11 us. Each point's result is a fixed
sequence of operations on that point alone (no BLAS, no fastmath, so no reassociation), so it is the same to the
last bit whatever batch of points it is computed in, which keeps run k of a campaign identical for every batch
size (tests/cosim/test_determinism.py).

Formulas as in ``twin.py``: with c_j = E_j cos delta_j and s_j = E_j sin delta_j,
P_e,i = c_i (sum_j G_ij c_j - B_ij s_j) + s_i (sum_j G_ij s_j + B_ij c_j), and
d delta_i/dt = omega_i, d omega_i/dt = (omega_s (P_m,i - P_e,i) - D_i omega_i) / M_i.

numba is optional here: :func:`load` returns None (with the reason in :func:`unavailable_reason`) where it cannot
be imported or ``DCUKF_KERNEL=numpy`` asks for the reference, and the twin then runs its numpy code. The kernels are
cached by numba (``cache=True``) in ``$NUMBA_CACHE_DIR``, by default the per-user cache folder that
``dcukf.blocks.kernels`` uses too (``platformdirs.user_cache_dir("dcukf")/numba``), so a read-only install
works; the first compile (about 3 s under load, docs/benchmarks.md) prints one line on stderr.
This module imports nothing of dcukf (plants/ stays below every other layer).
"""

from __future__ import annotations

import math
import os
import sys
import time
from types import SimpleNamespace

import numpy as np

#: the environment variable that selects the reference numpy implementation everywhere (``numpy``)
ENV = "DCUKF_KERNEL"

if "NUMBA_CACHE_DIR" not in os.environ:  # as blocks/kernels: a read-only install still caches (per user)
    import platformdirs

    os.environ["NUMBA_CACHE_DIR"] = os.path.join(platformdirs.user_cache_dir("dcukf", appauthor=False), "numba")

_import_error: str | None = None
try:
    import numba
except Exception as exc:  # no wheel for this platform / Python, or a broken install
    numba = None  # type: ignore[assignment]
    _import_error = f"numba cannot be imported ({type(exc).__name__}: {exc})"

_kernels: SimpleNamespace | None = None
_error: str | None = None

if numba is not None:
    _njit = numba.njit(cache=True, nogil=True, error_model="numpy")

    @_njit
    def electrical_power(X, E, GT, BT, out):  # pragma: no cover - compiled
        """out (P, m) = P_e at the points X (P, 2 m); GT, BT: G and B transposed (row j = column j)."""
        P, n = X.shape
        m = n // 2
        c = np.empty(m)
        s = np.empty(m)
        a = np.empty(m)
        b = np.empty(m)
        for p in range(P):
            for j in range(m):
                d = X[p, 2 * j]
                c[j] = E[j] * math.cos(d)
                s[j] = E[j] * math.sin(d)
                a[j] = 0.0
                b[j] = 0.0
            for j in range(m):
                cj = c[j]
                sj = s[j]
                for i in range(m):
                    a[i] += GT[j, i] * cj - BT[j, i] * sj
                    b[i] += GT[j, i] * sj + BT[j, i] * cj
            for i in range(m):
                out[p, i] = c[i] * a[i] + s[i] * b[i]
        return out

    @_njit
    def field(X, E, GT, BT, omega_s, M, D, Pm, pe, out):  # pragma: no cover - compiled
        """out (P, 2 m) = dx/dt at the points X (P, 2 m); pe (P, m) scratch for P_e."""
        electrical_power(X, E, GT, BT, pe)
        P, n = X.shape
        m = n // 2
        for p in range(P):
            for i in range(m):
                om = X[p, 2 * i + 1]
                out[p, 2 * i] = om
                out[p, 2 * i + 1] = omega_s * (Pm[i] - pe[p, i]) / M[i] - D[i] * om / M[i]
        return out


def load() -> SimpleNamespace | None:
    """The compiled kernels (``electrical_power``, ``field``), compiled or loaded from numba's cache on the first
    call; None where numba is not importable or ``DCUKF_KERNEL=numpy`` (then :func:`unavailable_reason` says
    why)."""
    global _kernels, _error
    if _kernels is not None or _error is not None:
        return _kernels
    if os.environ.get(ENV, "").strip().lower() == "numpy":
        _error = f"{ENV}=numpy selects the numpy reference"
        return None
    if numba is None:
        _error = _import_error
        return None
    k = SimpleNamespace(electrical_power=electrical_power, field=field)
    t0 = time.perf_counter()
    X = np.zeros((1, 2))
    one = np.ones(1)
    k.field(X, one, np.zeros((1, 1)), np.zeros((1, 1)), 1.0, one, one, one, np.empty((1, 1)), np.empty((1, 2)))
    k.electrical_power(X, one, np.zeros((1, 1)), np.zeros((1, 1)), np.empty((1, 1)))
    spent = time.perf_counter() - t0
    if any(sum(d.stats.cache_misses.values()) for d in (electrical_power, field)):  # not from numba's cache
        print(
            f"dcukf: compiled the power-grid swing-equation kernel in {spent:.1f} s (numba caches it)", file=sys.stderr
        )
    _kernels = k
    return k


def unavailable_reason() -> str | None:
    """Why :func:`load` gives None (None when the kernels are there)."""
    load()
    return _error

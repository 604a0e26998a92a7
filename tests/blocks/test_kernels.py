"""blocks/kernels: the small factorizations against numpy/LAPACK, the compile cache in the per-user cache
folder, and the one-line announcement of a compile."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from dcukf.blocks.kernels import jit, small
from dcukf.blocks.linalg import cholesky_of_inverse


def spd(n: int, seed: int) -> np.ndarray:
    A = np.random.default_rng(seed).standard_normal((n, n))
    return A @ A.T + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 6, 9])
def test_small_cholesky_inverse_and_information_factor_match_lapack(n):
    A = spd(n, n)
    L, Li, Ai = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    assert small.chol(n, A, L)
    np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=1e-13, atol=1e-14)
    small.inv_from_chol(n, L, Li, Ai)
    np.testing.assert_allclose(Li, np.linalg.inv(L), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Ai, np.linalg.inv(A), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(Ai, Ai.T)  # exactly symmetric
    work = [np.empty((n, n)) for _ in range(5)]
    assert small.chol_of_inverse(n, A, *work)
    P_ref, M_ref, Mi_ref, ok = cholesky_of_inverse(A[None])
    assert ok.all()
    for got, ref in zip(work[2:], (M_ref[0], Mi_ref[0], P_ref[0])):
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
    G = np.empty((n, n))
    assert small.gauss_inv(n, A - 2 * n * np.eye(n), np.empty((n, n)), G)  # indefinite: Gauss-Jordan
    np.testing.assert_allclose(G, np.linalg.inv(A - 2 * n * np.eye(n)), rtol=1e-10, atol=1e-12)


def test_small_factorizations_report_what_is_not_positive_definite():
    n = 3
    L = np.empty((n, n))
    for bad in (np.diag([1.0, -1.0, 1.0]), np.diag([1.0, 0.0, 1.0]), np.full((n, n), np.nan)):
        assert not small.chol(n, bad, L)
        np.testing.assert_array_equal(L, np.eye(n))  # L = I where it fails
    work = [np.empty((n, n)) for _ in range(5)]
    assert not small.chol_of_inverse(n, np.diag([1.0, 2.0, -3.0]), *work)
    G = np.empty((n, n))
    assert not small.gauss_inv(n, np.zeros((n, n)), np.empty((n, n)), G) and np.isnan(G).all()


def test_the_numba_cache_goes_to_the_per_user_cache_folder(tmp_path):
    """Without NUMBA_CACHE_DIR the kernels cache in platformdirs' user cache folder (a read-only install
    works); a NUMBA_CACHE_DIR of the user's is kept."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = (
        "import os; from dcukf.blocks.kernels import jit; assert jit.available(); "
        "print(os.environ['NUMBA_CACHE_DIR']); print(jit.cache_dir())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**env, "XDG_CACHE_HOME": str(tmp_path)},
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out == [str(tmp_path / "dcukf" / "numba")] * 2
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "mine")},
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert out == [str(tmp_path / "mine")] * 2


class _Stats:
    def __init__(self):
        self.cache_misses, self.cache_hits = Counter(), Counter()


class _Dispatcher:
    """Stands for a numba dispatcher: calling it 'compiles' (a cache miss) the first time only."""

    def __init__(self):
        self.stats = _Stats()

    def __call__(self):
        if not self.stats.cache_misses and not self.stats.cache_hits:
            self.stats.cache_misses["sig"] += 1
        else:
            self.stats.cache_hits["sig"] += 1


def test_a_compile_is_announced_once_on_one_line_and_a_cache_hit_is_not():
    d = _Dispatcher()
    buf = io.StringIO()
    assert jit.warm("test kernels A", [d], [d], stream=buf) >= 0.0
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dcukf: compiled the test kernels A kernels in ")
    assert " s (cached in " in lines[0]
    assert jit.warm("test kernels A", [d], [d], stream=buf) == 0.0  # once per process and name
    buf2 = io.StringIO()
    jit.warm("test kernels B", [d], [d], stream=buf2)  # loaded from the cache: silent
    assert buf2.getvalue() == ""
